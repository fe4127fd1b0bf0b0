"""Kernels of the co-simulation's plant step: plain functions on floats and tuples, compiled by numba where it can.

One explicit-midpoint step of a plant with its motors' rotors on the joints (``hil.cosim.CoupledPlant``), with
the motor torques held and no external force, is the co-simulation's inner loop: 10 000 steps per simulated
second, two evaluations of the dynamics each. The functions here compute it on Python floats exactly as the
float path of ``hil.cosim`` (``midpoint_step_floats`` -> ``Coupling.joint_torques_floats`` ->
``CoupledPlant.forward_dynamics_floats`` -> the plant's ``mass_and_bias_floats``) does: the same operations
in the same order, so the same bits. :func:`plant._jit.kernel` compiles each of them on its first call
unless ``EPOS_HIL_NO_JIT`` is set; uncompiled, they are that pure-Python code (docs/cosim.md, "Compiled
plant step").

Layout
------
- the plant's terms: :func:`rehab_mass_and_bias` (seed 003's platform), built from :func:`rehab_direct`,
  :func:`rehab_pose` and :func:`rehab_reduce`, which :class:`plant.rehab_platform.RehabPlatform`'s float
  methods call too (one definition of the arithmetic); :func:`delta_mass_and_bias` (seed 000's Delta),
  built from :func:`delta_centres`, :func:`delta_sphere3`, :func:`delta_jacobian`,
  :func:`delta_jacobian_dot`, :func:`delta_terms` and the 3 x 3 helpers (:func:`dot3` ... :func:`matvec3`),
  which :class:`plant.delta_robot.DeltaRobot` calls likewise;
- the coupling, system-independent: :func:`joint_effort` (a transmission's effort by power flow),
  :func:`coupled_solve3` (``(M + J_r) qdd = rhs`` by ``L D L^T``), :func:`coupled_accelerations3`, and the
  two stages of the midpoint rule, :func:`midpoint_first_stage` and :func:`midpoint_last_stage`;
- per plant, the step itself: :func:`rehab_midpoint_step`, :func:`delta_midpoint_step`, five lines each
  joining the two.

Why the step is written per plant instead of taking the plant's kernel as an argument: numba compiles a
jitted function passed as an argument, but such a caller (or a closure over it) is compiled afresh in every
process (its cache entries keep growing, one per run) and each call pays about 14 us to type the function
argument, as much as the step saves. Why all the kernels share this one file: numba's on-disk cache is
invalidated only by changes to the source file of the function compiled, not to the files of the kernels it
calls.

Failures are status codes, not exceptions (a compiled kernel cannot build the messages): :data:`OK` or one
of the codes below, each naming the check that failed. The Python callers turn them into the exceptions
with the messages of the pure-Python path (``RehabPlatform`` raises them itself; ``hil.cosim`` re-runs its
float path, which raises).

Conventions: a state ``x = (q0, q1, q2, qd0, qd1, qd2)``, motor torques ``u = (u0, u1, u2)`` (N m), the mass
matrix as its upper triangle ``(m00, m01, m02, m11, m12, m22)`` and the bias ``c + g`` as ``(b0, b1, b2)``.
No ``**`` (Python calls ``pow``, numba may multiply), no ``sum`` or reordered sums: every expression is the
one of the float path it replaces.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from plant._jit import kernel

__all__ = [
    "COUPLED_NOT_FINITE",
    "COUPLED_NOT_POSITIVE_DEFINITE",
    "DELTA_CENTRES_COLLINEAR",
    "DELTA_PARALLEL_SINGULARITY",
    "DELTA_PLANE_VERTICAL",
    "DELTA_SPHERES_APART",
    "OK",
    "REHAB_ARMS_APART",
    "REHAB_CIRCLES_COINCIDE",
    "REHAB_J_E_SINGULAR",
    "REHAB_PARALLELOGRAM_FLAT",
    "REHAB_RODS_PARALLEL",
    "REHAB_RODS_TILTED",
    "REHAB_X_BEYOND_RODS",
    "REHAB_Y_BEYOND_PARALLELOGRAM",
    "coupled_accelerations3",
    "coupled_parameters",
    "coupled_solve3",
    "cross3",
    "delta_centres",
    "delta_jacobian",
    "delta_jacobian_dot",
    "delta_mass_and_bias",
    "delta_midpoint_step",
    "delta_sphere3",
    "delta_terms",
    "dot3",
    "inverse3",
    "joint_effort",
    "matmul3",
    "matvec3",
    "midpoint_first_stage",
    "midpoint_last_stage",
    "rehab_direct",
    "rehab_mass_and_bias",
    "rehab_midpoint_step",
    "rehab_pose",
    "rehab_reduce",
]

# -- status codes -------------------------------------------------------------------------------------------

#: Success.
OK = 0
#: Rehabilitation platform, eq. 10: ``|x*| >= l_2`` (``WorkspaceError``).
REHAB_X_BEYOND_RODS = 1
#: Rehabilitation platform, eq. 13-14: the rods' circles coincide (``SingularityError``).
REHAB_CIRCLES_COINCIDE = 2
#: Rehabilitation platform, eq. 13-14: the arms' tips too far apart for the rods (``WorkspaceError``).
REHAB_ARMS_APART = 3
#: Rehabilitation platform, eq. 22: the rods tilted to ``cos(phi)`` below the singularity margin (``SingularityError``).
REHAB_RODS_TILTED = 4
#: Rehabilitation platform, eq. 17: the rods parallel in the ``y z`` plane (``SingularityError``).
REHAB_RODS_PARALLEL = 5
#: Rehabilitation platform, eq. 31: ``|y_p| >= l_3`` (``WorkspaceError``).
REHAB_Y_BEYOND_PARALLELOGRAM = 6
#: Rehabilitation platform, eq. 31: the parallelogram stretched flat (``SingularityError``).
REHAB_PARALLELOGRAM_FLAT = 7
#: Rehabilitation platform, eq. 40: ``J_e`` singular (``SingularityError``).
REHAB_J_E_SINGULAR = 8
#: Delta robot: the sphere centres are collinear (``SingularityError``).
DELTA_CENTRES_COLLINEAR = 10
#: Delta robot: the three spheres do not meet, the angles cannot be assembled (``WorkspaceError``).
DELTA_SPHERES_APART = 11
#: Delta robot: the plane of the sphere centres is vertical (``SingularityError``).
DELTA_PLANE_VERTICAL = 12
#: Delta robot: ``J_x`` (nearly) singular, a parallel singularity (``SingularityError``).
DELTA_PARALLEL_SINGULARITY = 13
#: The coupled mass matrix ``M + J_r`` is not positive definite, or not finite (``SingularityError``).
COUPLED_NOT_POSITIVE_DEFINITE = 20
#: The new state is not finite (``hil.cosim`` reports a ``PlantError``).
COUPLED_NOT_FINITE = 21

_Z3 = (0.0, 0.0, 0.0)
_Z6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_Z15 = (0.0,) * 15
_Z21 = (0.0,) * 21


# -- seed 003's rehabilitation platform ---------------------------------------------------------------------
#
# The parameter tuple ``prm`` (29 floats) is built once by RehabPlatform (its ``_kernel_params``), in this
# order: l1, a = (b - l) / 2, d, h1, l2, l2^2 (Python's l2 ** 2), l3, l3g, J2, S, k1 = (1 - S) l1, the
# singularity margin, the sign of eq. 13-14 (as a float), the 12 constant entries m0..m11 of the diagonal
# mass matrix of eq. 53, and the gravity weights (-g m_p, -g m_1 l_1g, -g m_2, -g m_3) of eq. 50.


@kernel
def rehab_direct(prm: tuple[float, ...], t1: float, t2: float, x: float) -> tuple[int, float, float, float, float]:
    """Direct kinematics, eq. 10-14: ``(status, y_p, z_p, r^2, |c_2 - c_1|^2)``.

    ``r^2`` and the distance squared are returned for the messages (zero where not yet computed).
    """
    l1, a, d, h1, _, l2sq = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    dk = prm[12]
    r2 = l2sq - x * x
    if not r2 > 0.0:
        return REHAB_X_BEYOND_RODS, 0.0, 0.0, r2, 0.0
    yc1 = l1 * math.cos(t1) - a
    zc1 = l1 * math.sin(t1) + d + h1
    yc2 = l1 * math.cos(t2) + a
    zc2 = l1 * math.sin(t2) + d + h1
    dy, dz = yc2 - yc1, zc2 - zc1
    dist2 = dy * dy + dz * dz
    if dist2 == 0.0:
        return REHAB_CIRCLES_COINCIDE, 0.0, 0.0, r2, dist2
    arg = r2 / dist2 - 0.25
    if arg < 0.0:
        return REHAB_ARMS_APART, 0.0, 0.0, r2, dist2
    lam = dk * math.sqrt(arg)
    return OK, 0.5 * (yc1 + yc2) - lam * dz, 0.5 * (zc1 + zc2) + lam * dy, r2, dist2


@kernel
def rehab_pose(
    prm: tuple[float, ...], t1: float, t2: float, x: float, yp: float, zp: float
) -> tuple[int, float, tuple[float, ...]]:
    """The position-level quantities of a configuration, eq. 22, 28-32: ``(status, diagnostic, pose)``.

    ``pose`` holds 21 floats: ``c1, s1, c2, s2, cb, sb, cf, sf, alpha_1, alpha_2, cos alpha_1, sin alpha_1,
    cos alpha_2, sin alpha_2, v1y, v1z, v2y, v2z, Y_1, Y_2, Z`` (``v_i`` the rod vectors, ``v_ix = x``).
    ``diagnostic`` is the failing check's value (``cos(phi)``, the rods' sine, ``sin(beta)``) for the message.
    """
    l1, a, d, h1, l2 = prm[0], prm[1], prm[2], prm[3], prm[4]
    l3, eps = prm[6], prm[11]
    c1, s1, c2, s2 = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
    big_y1, big_y2, big_z = yp + a, yp - a, zp - d - h1
    v1y, v1z = big_y1 - l1 * c1, big_z - l1 * s1
    v2y, v2z = big_y2 - l1 * c2, big_z - l1 * s2
    sf = -x / l2
    cf2 = 1.0 - sf * sf
    cf = math.sqrt(cf2 if cf2 > 0.0 else 0.0)  # max(0.0, cf2), NaN included
    if cf < eps:
        return REHAB_RODS_TILTED, cf, _Z21
    r_yz = l2 * cf  # length of both rods' projections on the y z plane
    cross = (v1y * v2z - v1z * v2y) / (r_yz * r_yz)
    if abs(cross) < eps:
        return REHAB_RODS_PARALLEL, cross, _Z21
    cb = yp / l3
    if abs(cb) >= 1.0:
        return REHAB_Y_BEYOND_PARALLELOGRAM, cb, _Z21
    sb = math.sqrt(1.0 - cb * cb)  # the parallelogram hangs below its hinge: beta in (0, pi)
    if sb < eps:
        return REHAB_PARALLELOGRAM_FLAT, sb, _Z21
    a1 = math.atan2(v1z, v1y)
    a2 = math.atan2(v2z, v2y)
    pose = (
        c1, s1, c2, s2, cb, sb, cf, sf, a1, a2,
        math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2),
        v1y, v1z, v2y, v2z, big_y1, big_y2, big_z,
    )  # fmt: skip
    return OK, 0.0, pose


@kernel
def rehab_reduce(
    prm: tuple[float, ...], x: float, pose: tuple[float, ...], t1d: float, t2d: float, xd: float
) -> tuple[int, tuple[float, ...], tuple[float, float, float], tuple[float, float, float], tuple[float, ...]]:
    """The actuated-partition reduction by substitution (``RehabPlatform._reduce_actuated_floats``).

    Returns ``(status, mass, c, g, rows)``: ``mass`` the upper triangle of ``M``, ``c`` and ``g`` the velocity
    and gravity terms, and ``rows`` the 15 floats that ``B`` is built from (``b_y``, ``b_z``, ``k_beta``,
    ``l_3g cos(beta)``, ``phi`` per ``x_p``, the two ``alpha`` rows).
    """
    l1, l2, l3, l3g, j2i, s, k1 = prm[0], prm[4], prm[6], prm[7], prm[8], prm[9], prm[10]
    m0, m1, m2, m3, m4, m5 = prm[13], prm[14], prm[15], prm[16], prm[17], prm[18]
    m6, m7, m8, m9, m10, m11 = prm[19], prm[20], prm[21], prm[22], prm[23], prm[24]
    g_p, g_arm, g_rod, g_par = prm[25], prm[26], prm[27], prm[28]
    c1, s1, c2, s2, cb, sb, cf, sf = pose[0], pose[1], pose[2], pose[3], pose[4], pose[5], pose[6], pose[7]
    ca1, sa1, ca2, sa2 = pose[10], pose[11], pose[12], pose[13]
    v1y, v1z, v2y, v2z = pose[14], pose[15], pose[16], pose[17]
    big_y1, big_y2, big_z = pose[18], pose[19], pose[20]
    det = v1y * v2z - v1z * v2y
    if det == 0.0:
        return REHAB_J_E_SINGULAR, _Z6, _Z3, _Z3, _Z15
    j1 = l1 * (big_y1 * s1 - big_z * c1)
    j2 = l1 * (big_y2 * s2 - big_z * c2)
    # Rod equations (rows 1-2 of eq. 36): [v1y v1z; v2y v2z] (y_dot, z_dot) = -(j1 t1_dot + x x_dot, j2 t2_dot + x x_dot)
    inv = 1.0 / det
    by0, by1, by2 = -v2z * j1 * inv, v1z * j2 * inv, (-v2z + v1z) * x * inv
    bz0, bz1, bz2 = v2y * j1 * inv, -v1y * j2 * inv, (v2y - v1y) * x * inv
    r_yz = l2 * cf  # |v_i| in the y z plane: the alpha rows' own coefficient
    kb = -1.0 / (l3 * sb)  # beta = kb y_p (eq. 31)
    l3gcb = l3g * cb  # z_3 = l3gcb beta
    phi2 = -1.0 / r_yz  # phi = phi2 x_p (eq. 22)
    own1 = l1 * (sa1 * s1 + ca1 * c1)
    own2 = l1 * (sa2 * s2 + ca2 * c2)
    a10, a11, a12 = (ca1 * bz0 - sa1 * by0 - own1) / r_yz, (ca1 * bz1 - sa1 * by1) / r_yz, (ca1 * bz2 - sa1 * by2) / r_yz
    a20, a21, a22 = (ca2 * bz0 - sa2 * by0) / r_yz, (ca2 * bz1 - sa2 * by1 - own2) / r_yz, (ca2 * bz2 - sa2 * by2) / r_yz
    # q_full_dot = B q#_dot (eq. 60): the rates the convective terms need.
    yd = by0 * t1d + by1 * t2d + by2 * xd
    zd = bz0 * t1d + bz1 * t2d + bz2 * xd
    bd = kb * yd
    fd = phi2 * xd
    a1d = a10 * t1d + a11 * t2d + a12 * xd
    a2d = a20 * t1d + a21 * t2d + a22 * xd
    # J_full_dot q_full_dot (as RehabPlatform._convective, written out).
    v1yd = yd + l1 * s1 * t1d
    v1zd = zd - l1 * c1 * t1d
    v2yd = yd + l1 * s2 * t2d
    v2zd = zd - l1 * c2 * t2d
    t1d2, t2d2 = t1d * t1d, t2d * t2d
    xd2 = xd * xd
    g0 = xd2 + v1yd * v1yd + v1zd * v1zd + l1 * t1d2 * (v1y * c1 + v1z * s1)
    g1 = xd2 + v2yd * v2yd + v2zd * v2zd + l1 * t2d2 * (v2y * c2 + v2z * s2)
    g9 = a1d * a1d * (ca1 * v1z - sa1 * v1y) + 2.0 * a1d * (ca1 * v1yd + sa1 * v1zd) + l1 * t1d2 * (sa1 * c1 - ca1 * s1)
    g10 = a2d * a2d * (ca2 * v2z - sa2 * v2y) + 2.0 * a2d * (ca2 * v2yd + sa2 * v2zd) + l1 * t2d2 * (sa2 * c2 - ca2 * s2)
    # The same substitution with the right-hand side -J_full_dot q_full_dot: w = B_dot q#_dot, then M_full w
    # plus M_full_dot q_full_dot (eq. 55) and -dT/dq_full (the phi entry of eq. 56).
    wy = (v1z * g1 - v2z * g0) * inv
    wz = (v2y * g0 - v1y * g1) * inv
    wb = (-cb * bd * bd - wy / l3) / sb
    m_alpha = j2i * cf * cf
    sin2f = 2.0 * sf * cf
    w5 = m5 * (s * wy - k1 * c1 * t1d2)
    w6 = m6 * (s * wz - k1 * s1 * t1d2)
    w7 = m7 * (s * wy - k1 * c2 * t2d2)
    w8 = m8 * (s * wz - k1 * s2 * t2d2)
    w10 = m10 * (l3gcb * wb - l3g * sb * bd * bd)
    w11 = m11 * (sf * fd * fd / cf) + 0.5 * j2i * sin2f * (a1d * a1d + a2d * a2d)
    w12 = m_alpha * ((-g9 - sa1 * wy + ca1 * wz) / r_yz) - j2i * sin2f * fd * a1d
    w13 = m_alpha * ((-g10 - sa2 * wy + ca2 * wz) / r_yz) - j2i * sin2f * fd * a2d
    # c = B^T w, grouped by the rows' structure.
    cy = m1 * wy + s * (w5 + w7) + kb * (m9 * wb + l3gcb * w10)
    cz = m2 * wz + s * (w6 + w8)
    cor = (
        cy * by0 + cz * bz0 + k1 * (c1 * w6 - s1 * w5) + a10 * w12 + a20 * w13,
        cy * by1 + cz * bz1 + k1 * (c2 * w8 - s2 * w7) + a11 * w12 + a21 * w13,
        cy * by2 + cz * bz2 + phi2 * w11 + a12 * w12 + a22 * w13,
    )
    # g = B^T dV/dq_full (eq. 50): z_p, theta_1, theta_2, z_1, z_2 and z_3 carry weight.
    gy = kb * l3gcb * g_par
    gz = g_p + s * (g_rod + g_rod)
    grav = (
        gy * by0 + gz * bz0 + g_arm * c1 + k1 * c1 * g_rod,
        gy * by1 + gz * bz1 + g_arm * c2 + k1 * c2 * g_rod,
        gy * by2 + gz * bz2,
    )
    # M = B^T M_full B (eq. 64).
    ay = m1 + s * s * (m5 + m7) + kb * kb * (m9 + m10 * l3gcb * l3gcb)
    az = m2 + s * s * (m6 + m8)
    sk = s * k1
    # the rods' centres' cross terms: u e_0^T + e_0 u^T and t e_1^T + e_1 t^T
    p6, p5, p8, p7 = sk * m6 * c1, sk * m5 * s1, sk * m8 * c2, sk * m7 * s2
    u0, u1, u2 = p6 * bz0 - p5 * by0, p6 * bz1 - p5 * by1, p6 * bz2 - p5 * by2
    t0, t1, t2 = p8 * bz0 - p7 * by0, p8 * bz1 - p7 * by1, p8 * bz2 - p7 * by2
    m00 = ay * by0 * by0 + az * bz0 * bz0 + m_alpha * (a10 * a10 + a20 * a20)
    m00 += m3 + k1 * k1 * (m5 * s1 * s1 + m6 * c1 * c1) + 2.0 * u0
    m11_ = ay * by1 * by1 + az * bz1 * bz1 + m_alpha * (a11 * a11 + a21 * a21)
    m11_ += m4 + k1 * k1 * (m7 * s2 * s2 + m8 * c2 * c2) + 2.0 * t1
    m22 = ay * by2 * by2 + az * bz2 * bz2 + m_alpha * (a12 * a12 + a22 * a22) + m0 + m11 * phi2 * phi2
    m01 = ay * by0 * by1 + az * bz0 * bz1 + m_alpha * (a10 * a11 + a20 * a21) + u1 + t0
    m02 = ay * by0 * by2 + az * bz0 * bz2 + m_alpha * (a10 * a12 + a20 * a22) + u2
    m12 = ay * by1 * by2 + az * bz1 * bz2 + m_alpha * (a11 * a12 + a21 * a22) + t2
    rows = (by0, by1, by2, bz0, bz1, bz2, kb, l3gcb, phi2, a10, a11, a12, a20, a21, a22)
    return OK, (m00, m01, m02, m11_, m12, m22), cor, grav, rows


@kernel
def rehab_mass_and_bias(
    prm: tuple[float, ...], t1: float, t2: float, x: float, t1d: float, t2d: float, xd: float
) -> tuple[int, tuple[float, ...], tuple[float, float, float]]:
    """``(status, M, c + g)`` of the platform at ``q = (t1, t2, x)``, ``qd = (t1d, t2d, xd)``.

    :func:`rehab_direct`, :func:`rehab_pose` and :func:`rehab_reduce` in a row, as
    ``RehabPlatform.mass_and_bias_floats``; ``M`` is its upper triangle ``(m00, m01, m02, m11, m12, m22)``.
    """
    status, yp, zp, _, _ = rehab_direct(prm, t1, t2, x)
    if status != OK:
        return status, _Z6, _Z3
    status, _, pose = rehab_pose(prm, t1, t2, x, yp, zp)
    if status != OK:
        return status, _Z6, _Z3
    status, mass, cor, grav, _ = rehab_reduce(prm, x, pose, t1d, t2d, xd)
    if status != OK:
        return status, _Z6, _Z3
    return OK, mass, (cor[0] + grav[0], cor[1] + grav[1], cor[2] + grav[2])


# -- seed 000's Delta robot ----------------------------------------------------------------------------------
#
# 3-vectors and 3 x 3 matrices (by rows) are tuples, as in plant.delta_robot. The parameter tuple ``prm`` (15
# floats) is built once by DeltaRobot (its ``_kernel_params``): l1, A, l2, the singularity tolerance, l2^3
# (Python's l2 ** 3), m_nt, I_b, g_0, m_b r_gb, and the legs' directions rho_i as (x, y) pairs.


@kernel
def dot3(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    """``a . b``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def cross3(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """``a x b``."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@kernel
def inverse3(rows: tuple[tuple[float, float, float], ...]) -> tuple[tuple[tuple[float, float, float], ...], float]:
    """Inverse and determinant of a 3 x 3 matrix given by rows (adjugate: columns are row cross products).

    A zero determinant gives the zero matrix.
    """
    r0, r1, r2 = rows
    c0, c1, c2 = cross3(r1, r2), cross3(r2, r0), cross3(r0, r1)
    det = dot3(r0, c0)
    if det == 0.0:
        return (_Z3, _Z3, _Z3), 0.0
    k = 1.0 / det
    return (
        (c0[0] * k, c1[0] * k, c2[0] * k),
        (c0[1] * k, c1[1] * k, c2[1] * k),
        (c0[2] * k, c1[2] * k, c2[2] * k),
    ), det


@kernel
def matmul3(
    a: tuple[tuple[float, float, float], ...], b: tuple[tuple[float, float, float], ...]
) -> tuple[tuple[float, float, float], ...]:
    """``a b`` of two 3 x 3 matrices by rows."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    return (
        (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22),
        (a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22),
        (a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22),
    )


@kernel
def matvec3(a: tuple[tuple[float, float, float], ...], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """``a v``, ``a`` by rows."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    x, y, z = v
    return (a00 * x + a01 * y + a02 * z, a10 * x + a11 * y + a12 * z, a20 * x + a21 * y + a22 * z)


@kernel
def delta_sphere3(
    c1: tuple[float, float, float],
    c2: tuple[float, float, float],
    c3: tuple[float, float, float],
    radius: float,
    collinear_tol: float,
) -> tuple[int, tuple[float, float, float], float]:
    """The lower intersection of three spheres of one radius (``plant.delta_robot.three_sphere_intersection``).

    Returns ``(status, p, discriminant)``; the discriminant of the quadratic for the messages (0 where not
    reached).
    """
    # See three_sphere_intersection for the derivation.
    n1 = (2.0 * (c3[0] - c1[0]), 2.0 * (c3[1] - c1[1]), 2.0 * (c3[2] - c1[2]))
    n2 = (2.0 * (c3[0] - c2[0]), 2.0 * (c3[1] - c2[1]), 2.0 * (c3[2] - c2[2]))
    c3sq = dot3(c3, c3)
    k1 = c3sq - dot3(c1, c1)
    k2 = c3sq - dot3(c2, c2)
    d = cross3(n1, n2)
    ad = (abs(d[0]), abs(d[1]), abs(d[2]))
    j = 0 if ad[0] >= ad[1] and ad[0] >= ad[2] else (1 if ad[1] >= ad[2] else 2)
    dj = d[j]
    if abs(dj) <= collinear_tol * math.sqrt(dot3(n1, n1) * dot3(n2, n2)):
        return DELTA_CENTRES_COLLINEAR, _Z3, 0.0
    a, b = (j + 1) % 3, (j + 2) % 3
    p0 = [0.0, 0.0, 0.0]
    p0[a] = (k1 * n2[b] - k2 * n1[b]) / dj
    p0[b] = (n1[a] * k2 - n2[a] * k1) / dj
    e = (d[0] / dj, d[1] / dj, d[2] / dj)
    w = (p0[0] - c1[0], p0[1] - c1[1], p0[2] - c1[2])
    dd = dot3(e, e)
    ee = 2.0 * dot3(e, w)
    ff = dot3(w, w) - radius * radius
    disc = ee * ee - 4.0 * dd * ff
    if disc < 0.0:
        return DELTA_SPHERES_APART, _Z3, disc
    qq = -0.5 * (ee + math.copysign(math.sqrt(disc), ee))
    if qq == 0.0:
        s_low = 0.0  # E = 0 and a double root: both solutions are s = 0
    else:
        if e[2] == 0.0:
            return DELTA_PLANE_VERTICAL, _Z3, disc
        s_a, s_b = qq / dd, ff / qq
        # z = p0_z + s e_z: the lower solution has the smaller s when e_z > 0 (min and max as Python's).
        if e[2] > 0.0:
            s_low = s_b if s_b < s_a else s_a
        else:
            s_low = s_b if s_b > s_a else s_a
    return OK, (p0[0] + s_low * e[0], p0[1] + s_low * e[1], p0[2] + s_low * e[2]), disc


@kernel
def delta_centres(
    prm: tuple[float, ...], q0: float, q1: float, q2: float
) -> tuple[tuple[tuple[float, float, float], ...], tuple[tuple[float, float, float], ...], tuple[tuple[float, float, float], ...]]:
    """``C_i``, ``dC_i/dtheta_i`` and ``d2C_i/dtheta_i^2`` (rows) of the virtual spheres, eq. 5-7."""
    l1, a = prm[0], prm[1]
    r0x, r0y, r1x, r1y, r2x, r2y = prm[9], prm[10], prm[11], prm[12], prm[13], prm[14]
    c0, c1, c2 = math.cos(q0), math.cos(q1), math.cos(q2)
    s0, s1, s2 = l1 * math.sin(q0), l1 * math.sin(q1), l1 * math.sin(q2)
    g0, g1, g2 = a + l1 * c0, a + l1 * c1, a + l1 * c2
    k0, k1, k2 = l1 * c0, l1 * c1, l1 * c2
    centres = ((g0 * r0x, g0 * r0y, -s0), (g1 * r1x, g1 * r1y, -s1), (g2 * r2x, g2 * r2y, -s2))
    first = ((-s0 * r0x, -s0 * r0y, -k0), (-s1 * r1x, -s1 * r1y, -k1), (-s2 * r2x, -s2 * r2y, -k2))
    second = ((-k0 * r0x, -k0 * r0y, s0), (-k1 * r1x, -k1 * r1y, s1), (-k2 * r2x, -k2 * r2y, s2))
    return centres, first, second


@kernel
def delta_jacobian(prm: tuple[float, ...], q0: float, q1: float, q2: float) -> tuple[Any, ...]:
    """``(status, value, p, J, J_x^-1, diag J_q, J_x, C', C'')`` at ``q`` (``DeltaRobot._jacobian``).

    ``value`` is the failing check's number for the message: the discriminant of the spheres, or
    ``det J_x``.
    """
    l2, tol, l2_cubed = prm[2], prm[3], prm[4]
    c, dc, ddc = delta_centres(prm, q0, q1, q2)
    status, p, disc = delta_sphere3(c[0], c[1], c[2], l2, 1e-12)
    if status != OK:
        return status, disc, _Z3, (_Z3, _Z3, _Z3), (_Z3, _Z3, _Z3), _Z3, (_Z3, _Z3, _Z3), dc, ddc
    px, py, pz = p
    jx = (
        (px - c[0][0], py - c[0][1], pz - c[0][2]),
        (px - c[1][0], py - c[1][1], pz - c[1][2]),
        (px - c[2][0], py - c[2][1], pz - c[2][2]),
    )
    jq = (dot3(jx[0], dc[0]), dot3(jx[1], dc[1]), dot3(jx[2], dc[2]))
    inv, det = inverse3(jx)
    if abs(det) <= tol * l2_cubed:
        return DELTA_PARALLEL_SINGULARITY, det, p, (_Z3, _Z3, _Z3), inv, jq, jx, dc, ddc
    j0, j1, j2 = jq
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = inv
    jac = ((i00 * j0, i01 * j1, i02 * j2), (i10 * j0, i11 * j1, i12 * j2), (i20 * j0, i21 * j1, i22 * j2))
    return OK, det, p, jac, inv, jq, jx, dc, ddc


@kernel
def delta_jacobian_dot(
    jac: tuple[tuple[float, float, float], ...],
    inv: tuple[tuple[float, float, float], ...],
    jx: tuple[tuple[float, float, float], ...],
    dc: tuple[tuple[float, float, float], ...],
    ddc: tuple[tuple[float, float, float], ...],
    qd: tuple[float, float, float],
) -> tuple[tuple[float, float, float], ...]:
    """``Jd = J_x^-1 (Jd_q - Jd_x J)`` along ``qd`` (see ``DeltaRobot.jacobian_dot``)."""
    pd = matvec3(jac, qd)
    # d/dt (p - C_i) = pd - C_i' thetad_i: the rows of Jd_x.
    djx = (
        (pd[0] - dc[0][0] * qd[0], pd[1] - dc[0][1] * qd[0], pd[2] - dc[0][2] * qd[0]),
        (pd[0] - dc[1][0] * qd[1], pd[1] - dc[1][1] * qd[1], pd[2] - dc[1][2] * qd[1]),
        (pd[0] - dc[2][0] * qd[2], pd[1] - dc[2][1] * qd[2], pd[2] - dc[2][2] * qd[2]),
    )
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = matmul3(djx, jac)
    rhs = (
        (dot3(djx[0], dc[0]) + dot3(jx[0], ddc[0]) * qd[0] - a00, -a01, -a02),
        (-a10, dot3(djx[1], dc[1]) + dot3(jx[1], ddc[1]) * qd[1] - a11, -a12),
        (-a20, -a21, dot3(djx[2], dc[2]) + dot3(jx[2], ddc[2]) * qd[2] - a22),
    )
    return matmul3(inv, rhs)


@kernel
def delta_terms(
    prm: tuple[float, ...],
    q0: float,
    q1: float,
    q2: float,
    qd: tuple[float, float, float],
    jac: tuple[tuple[float, float, float], ...],
    jac_dot: tuple[tuple[float, float, float], ...],
) -> tuple[tuple[tuple[float, float, float], ...], tuple[float, float, float], tuple[float, float, float]]:
    """``M``, ``c`` and ``g`` of eq. 63-64 from ``J`` and ``Jd`` at ``(q, qd)`` (``DeltaRobot._terms``)."""
    m_nt, i_b, g0, arm = prm[5], prm[6], prm[7], prm[8]
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = jac
    m01 = m_nt * (j00 * j01 + j10 * j11 + j20 * j21)
    m02 = m_nt * (j00 * j02 + j10 * j12 + j20 * j22)
    m12 = m_nt * (j01 * j02 + j11 * j12 + j21 * j22)
    mass = (
        (i_b + m_nt * (j00 * j00 + j10 * j10 + j20 * j20), m01, m02),
        (m01, i_b + m_nt * (j01 * j01 + j11 * j11 + j21 * j21), m12),
        (m02, m12, i_b + m_nt * (j02 * j02 + j12 * j12 + j22 * j22)),
    )
    ax, ay, az = matvec3(jac_dot, qd)  # Jd qd (m/s^2)
    cor = (
        m_nt * (j00 * ax + j10 * ay + j20 * az),
        m_nt * (j01 * ax + j11 * ay + j21 * az),
        m_nt * (j02 * ax + j12 * ay + j22 * az),
    )
    grav = (
        g0 * (m_nt * j20 - arm * math.cos(q0)),
        g0 * (m_nt * j21 - arm * math.cos(q1)),
        g0 * (m_nt * j22 - arm * math.cos(q2)),
    )
    return mass, cor, grav


@kernel
def delta_mass_and_bias(
    prm: tuple[float, ...], q0: float, q1: float, q2: float, qd0: float, qd1: float, qd2: float
) -> tuple[int, tuple[float, ...], tuple[float, float, float]]:
    """``(status, M, c + g)`` of the Delta at ``(q, qd)`` (``DeltaRobot.mass_and_bias_floats``), ``M`` as its upper triangle."""
    jacobian = delta_jacobian(prm, q0, q1, q2)
    if jacobian[0] != OK:
        return jacobian[0], _Z6, _Z3
    qd = (qd0, qd1, qd2)
    jac_dot = delta_jacobian_dot(jacobian[3], jacobian[4], jacobian[6], jacobian[7], jacobian[8], qd)
    mass, cor, grav = delta_terms(prm, q0, q1, q2, qd, jacobian[3], jac_dot)
    upper = (mass[0][0], mass[0][1], mass[0][2], mass[1][1], mass[1][2], mass[2][2])
    return OK, upper, (cor[0] + grav[0], cor[1] + grav[1], cor[2] + grav[2])


# -- the coupling: transmissions, rotors, the L D L^T solve, the midpoint rule -----------------------------


def coupled_parameters(
    float_maps: Sequence[tuple[bool, float, float, int, float]],
    reflected: Sequence[float],
    damping: Sequence[float],
    has_damping: bool,
) -> tuple[float, ...]:
    """The coupling's parameter tuple of :func:`coupled_accelerations3` (19 floats), built once.

    Parameters
    ----------
    float_maps : three tuples ``(multiply, factor, offset, sign, efficiency)``
        ``Coupling``'s scalar maps of its built-in transmissions (the offset is not needed here).
    reflected, damping : three floats each
        The diagonals of ``J_r`` and ``D`` at the joints (``CoupledPlant``).
    has_damping : bool
        Whether ``D`` has a non-zero entry (the float path then subtracts ``D qd``; it does not otherwise).

    Returns
    -------
    tuple of float
        ``(multiply_i, factor_i, sign_i, efficiency_i)`` for each joint (``multiply`` as 1.0 or 0.0), then
        ``J_r`` (3), ``has_damping`` (1.0 or 0.0), ``D`` (3).
    """
    out: list[float] = []
    for multiply, factor, _, sign, efficiency in float_maps:
        out += [1.0 if multiply else 0.0, float(factor), float(sign), float(efficiency)]
    out += [float(v) for v in reflected]
    out.append(1.0 if has_damping else 0.0)
    out += [float(v) for v in damping]
    return tuple(out)


@kernel
def joint_effort(multiply: float, factor: float, sign: float, efficiency: float, motor_torque: float, joint_velocity: float) -> float:
    """The joint effort of one transmission's float map, the efficiency chosen by the power flow.

    ``Coupling.joint_torques_floats`` for one joint: the ideal effort ``factor tau_m`` (``multiply``) or
    ``tau_m / factor``, divided by the efficiency when the power on the motor shaft is negative (the load
    back-drives the gear), multiplied by it otherwise (zero speed or torque counts as driving).
    """
    ideal = factor * motor_torque if multiply != 0.0 else motor_torque / factor
    torque_sign = 1.0 if motor_torque > 0.0 else (-1.0 if motor_torque < 0.0 else 0.0)
    speed_sign = 1.0 if joint_velocity > 0.0 else (-1.0 if joint_velocity < 0.0 else 0.0)
    if torque_sign * speed_sign * sign < 0.0:
        return ideal / efficiency
    return efficiency * ideal


@kernel
def coupled_solve3(
    a00: float, a01: float, a02: float, a11: float, a12: float, a22: float,
    j0: float, j1: float, j2: float, r0: float, r1: float, r2: float,
) -> tuple[int, tuple[float, float, float]]:  # fmt: skip
    """``(M + diag(j))^-1 r`` for a symmetric 3 x 3 ``M`` (its upper triangle) by ``L D L^T``: ``(status, x)``.

    :data:`COUPLED_NOT_POSITIVE_DEFINITE` if a pivot is not positive (``not d > 0`` also catches NaN).
    """
    a00 += j0
    a11 += j1
    a22 += j2
    d0 = a00
    if not d0 > 0.0:
        return COUPLED_NOT_POSITIVE_DEFINITE, _Z3
    l10 = a01 / d0
    l20 = a02 / d0
    d1 = a11 - l10 * a01
    if not d1 > 0.0:
        return COUPLED_NOT_POSITIVE_DEFINITE, _Z3
    l21 = (a12 - l20 * a01) / d1
    d2 = a22 - l20 * a02 - l21 * l21 * d1
    if not d2 > 0.0:
        return COUPLED_NOT_POSITIVE_DEFINITE, _Z3
    y1 = r1 - l10 * r0
    x2 = (r2 - l20 * r0 - l21 * y1) / d2
    x1 = y1 / d1 - l21 * x2
    x0 = r0 / d0 - l10 * x1 - l20 * x2
    return OK, (x0, x1, x2)


@kernel
def coupled_accelerations3(
    cpl: tuple[float, ...],
    mass: tuple[float, ...],
    bias: tuple[float, float, float],
    u: tuple[float, float, float],
    qd0: float,
    qd1: float,
    qd2: float,
) -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """``(status, tau, qdd)``: the joint efforts of the motor torques ``u`` at ``qd`` and the accelerations.

    ``CoupledPlant.forward_dynamics_floats`` without an external force, for the plant terms ``mass`` (upper
    triangle) and ``bias``; ``cpl`` from :func:`coupled_parameters`.
    """
    tau0 = joint_effort(cpl[0], cpl[1], cpl[2], cpl[3], u[0], qd0)
    tau1 = joint_effort(cpl[4], cpl[5], cpl[6], cpl[7], u[1], qd1)
    tau2 = joint_effort(cpl[8], cpl[9], cpl[10], cpl[11], u[2], qd2)
    if cpl[15] != 0.0:
        r0 = tau0 - bias[0] - cpl[16] * qd0
        r1 = tau1 - bias[1] - cpl[17] * qd1
        r2 = tau2 - bias[2] - cpl[18] * qd2
    else:
        r0 = tau0 - bias[0]
        r1 = tau1 - bias[1]
        r2 = tau2 - bias[2]
    status, qdd = coupled_solve3(
        mass[0], mass[1], mass[2], mass[3], mass[4], mass[5], cpl[12], cpl[13], cpl[14], r0, r1, r2
    )
    return status, (tau0, tau1, tau2), qdd


@kernel
def midpoint_first_stage(
    cpl: tuple[float, ...],
    x: tuple[float, ...],
    u: tuple[float, float, float],
    dt: float,
    terms: tuple[int, tuple[float, ...], tuple[float, float, float]],
) -> tuple[int, tuple[float, ...], tuple[float, float, float]]:
    """The midpoint rule's first evaluation at ``x`` (``terms``: the plant's at ``x``): ``(status, x_mid, tau)``.

    ``x_mid = x + dt/2 f(x)``, as ``plant.integrators.midpoint_step_floats``; ``tau`` are the joint efforts
    at the start of the step (what ``hil.cosim`` records).
    """
    status, mass, bias = terms
    if status != OK:
        return status, x, _Z3
    status, tau, qdd = coupled_accelerations3(cpl, mass, bias, u, x[3], x[4], x[5])
    if status != OK:
        return status, x, tau
    h2 = 0.5 * dt
    x_mid = (
        x[0] + h2 * x[3],
        x[1] + h2 * x[4],
        x[2] + h2 * x[5],
        x[3] + h2 * qdd[0],
        x[4] + h2 * qdd[1],
        x[5] + h2 * qdd[2],
    )
    return OK, x_mid, tau


@kernel
def midpoint_last_stage(
    cpl: tuple[float, ...],
    x: tuple[float, ...],
    x_mid: tuple[float, ...],
    u: tuple[float, float, float],
    dt: float,
    tau: tuple[float, float, float],
    terms: tuple[int, tuple[float, ...], tuple[float, float, float]],
) -> tuple[int, tuple[float, ...], tuple[float, float, float]]:
    """The second evaluation at ``x_mid`` (``terms``: the plant's there) and the step: ``(status, x_new, tau)``.

    ``x_new = x + dt f(x_mid)``; :data:`COUPLED_NOT_FINITE` if it has a NaN or an infinity.
    """
    status, mass, bias = terms
    if status != OK:
        return status, x, tau
    status, _, qdd = coupled_accelerations3(cpl, mass, bias, u, x_mid[3], x_mid[4], x_mid[5])
    if status != OK:
        return status, x, tau
    x_new = (
        x[0] + dt * x_mid[3],
        x[1] + dt * x_mid[4],
        x[2] + dt * x_mid[5],
        x[3] + dt * qdd[0],
        x[4] + dt * qdd[1],
        x[5] + dt * qdd[2],
    )
    for v in x_new:
        if not math.isfinite(v):
            return COUPLED_NOT_FINITE, x, tau
    return OK, x_new, tau


# -- the steps, per plant -------------------------------------------------------------------------------------


@kernel
def rehab_midpoint_step(
    prm: tuple[float, ...], cpl: tuple[float, ...], x: tuple[float, ...], u: tuple[float, float, float], dt: float
) -> tuple[int, tuple[float, ...], tuple[float, float, float]]:
    """One midpoint step of the coupled rehabilitation platform: ``(status, x_new, tau)``.

    Parameters
    ----------
    prm : tuple of float
        The platform's parameters (``RehabPlatform._kernel_params``, layout above).
    cpl : tuple of float
        The coupling's (:func:`coupled_parameters`).
    x : tuple of 6 floats
        ``(theta_1, theta_2, x*, theta_1_dot, theta_2_dot, x*_dot)`` at the start of the step.
    u : tuple of 3 floats
        The motor torques held over the step (N m).
    dt : float
        The step (s).

    Returns
    -------
    status : int
        :data:`OK` or the code of the first check that failed (``x_new`` is then ``x``).
    x_new : tuple of 6 floats
        The state at the end of the step.
    tau : tuple of 3 floats
        The joint efforts at the start of the step (N m, N m, N).
    """
    status, x_mid, tau = midpoint_first_stage(cpl, x, u, dt, rehab_mass_and_bias(prm, x[0], x[1], x[2], x[3], x[4], x[5]))
    if status != OK:
        return status, x, tau
    terms = rehab_mass_and_bias(prm, x_mid[0], x_mid[1], x_mid[2], x_mid[3], x_mid[4], x_mid[5])
    return midpoint_last_stage(cpl, x, x_mid, u, dt, tau, terms)


@kernel
def delta_midpoint_step(
    prm: tuple[float, ...], cpl: tuple[float, ...], x: tuple[float, ...], u: tuple[float, float, float], dt: float
) -> tuple[int, tuple[float, ...], tuple[float, float, float]]:
    """One midpoint step of the coupled Delta robot: ``(status, x_new, tau)``, as :func:`rehab_midpoint_step`.

    ``prm`` is ``DeltaRobot._kernel_params``; ``x = (theta_1, theta_2, theta_3, thetad_1, thetad_2, thetad_3)``.
    """
    status, x_mid, tau = midpoint_first_stage(cpl, x, u, dt, delta_mass_and_bias(prm, x[0], x[1], x[2], x[3], x[4], x[5]))
    if status != OK:
        return status, x, tau
    terms = delta_mass_and_bias(prm, x_mid[0], x_mid[1], x_mid[2], x_mid[3], x_mid[4], x_mid[5])
    return midpoint_last_stage(cpl, x, x_mid, u, dt, tau, terms)
