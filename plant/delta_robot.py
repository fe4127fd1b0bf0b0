"""The Delta robot of seed 000: Williams' kinematics and Codourey's simplified virtual-work dynamics.

Geometry (seed sec. III.A, after Williams). The base frame has its origin at the centre of the fixed
triangle (edge ``s_B``), ``z`` up; the end effector hangs below, ``p_z < 0``. Leg ``i`` acts along the
horizontal unit vector

    rho_1 = (0, -1, 0),   rho_2 = (sqrt(3)/2, 1/2, 0),   rho_3 = (-sqrt(3)/2, 1/2, 0).

Its motor axis passes through ``B_i = w_B rho_i`` (the midpoint of a base edge, ``w_B = s_B sqrt(3)/6``)
and the upper arm of length ``l1`` makes the angle ``theta_i`` with the base plane, positive downwards,
so the knee is at ``B_i + l1 (cos(theta_i) rho_i - sin(theta_i) e_z)``. The forearm parallelogram of
length ``l2`` ends at the platform vertex ``p + u_P rho_i`` (``u_P = s_P sqrt(3)/3``). Shifting each
knee by ``-u_P rho_i`` (the platform vertex's offset from ``p``) gives the virtual sphere centres of eq. 5-7,

    C_i(theta_i) = (A + l1 cos(theta_i)) rho_i - l1 sin(theta_i) e_z,    A = w_B - u_P,

and the closure of leg ``i`` is ``|p - C_i(theta_i)|^2 = l2^2`` (eq. 8-10). Only ``l1``, ``l2`` and ``A``
enter the kinematics.

Dynamics (seed sec. III.C, Codourey's simplifications): the forearms' rotational inertia is neglected
and each forearm's mass ``m_ab`` is split, ``r = 2/3`` at the knee and ``1 - r`` at the platform. The
model is four bodies: the platform with its load as a point mass ``m_nt`` (eq. 46) and three arms turning
about their motor axes with inertia ``I_b`` (eq. 49-50) and weight ``m_b g`` at ``r_gb`` (eq. 47-48). The
virtual-work balance (eq. 51-63) gives, in the actuated joints ``q = (theta_1, theta_2, theta_3)``,

    Gamma = M(q) qdd + c(q, qd) + g(q)                                            (eq. 64)
    M = I_b 1 + m_nt J^T J,   c = m_nt J^T Jd qd,
    g = m_nt g_0 J^T e_z - m_b r_gb g_0 (cos(theta_1), cos(theta_2), cos(theta_3))^T

with ``pd = J qd``. These are exactly the Lagrange equations of the kinetic energy
``T = (I_b |qd|^2 + m_nt |J qd|^2) / 2`` and the potential ``V = m_nt g_0 p_z - m_b g_0 r_gb sum sin(theta_i)``,
so the model conserves ``T + V`` when unforced; :meth:`DeltaRobot.potential_energy` returns that ``V``.

Where the printed equations differ from what they derive (checked by the tests): eq. 25-26 print the
opposite sign on the ``l1 sin(theta_i)`` terms of ``J_x`` and on the ``p_z`` terms of ``J_q``;
eq. 47 reduces to ``r_gb = l1`` for any masses (the uniform upper arm of eq. 50 has its centre at
``l1 / 2``). See ``docs/plant-delta.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from plant import kernels
from plant.base import Matrix, Plant, SingularityError, Vector, WorkspaceError
from plant.delta_workspace import workspace_function

_SQRT3 = math.sqrt(3.0)

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

#: Horizontal unit vectors ``rho_i`` of the three legs (rows), base frame.
LEG_DIRECTIONS: Matrix = np.array([[0.0, -1.0, 0.0], [0.5 * _SQRT3, 0.5, 0.0], [-0.5 * _SQRT3, 0.5, 0.0]])
_ZERO3: Mat3 = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
_RHO_XY_F: tuple[tuple[float, float], ...] = tuple((float(r[0]), float(r[1])) for r in LEG_DIRECTIONS)


@dataclass(frozen=True, slots=True)
class DeltaParameters:
    """Geometry and mass data of the Delta robot (seed 000, Table IV and eq. 46-50).

    Parameters
    ----------
    l1_m : float
        Upper-arm length ``l1`` (m).
    l2_m : float
        Forearm length ``l2`` (m).
    s_b_m : float
        Edge of the base triangle ``s_B`` (m).
    s_p_m : float
        Edge of the platform triangle ``s_P`` (m).
    m_br_kg : float
        Mass of one upper arm ``m_br`` (kg), a uniform rod.
    m_c_kg : float
        Mass of one knee (passive joint) ``m_c`` (kg).
    m_ab_kg : float
        Mass of one forearm pair ``m_ab`` (kg).
    m_n_kg : float
        Mass of the moving platform ``m_n`` (kg).
    m_load_kg : float
        Payload ``m_carga`` (kg).
    i_m_kg_m2 : float
        Motor (and gear) inertia at the joint ``I_m`` (kg m^2). Set it to 0 when a
        :mod:`plant.transmission` adds the reflected rotor inertia, so it is not counted twice.
    r : float
        Share of the forearm mass lumped at the knee (2/3 in the seed).
    g_m_s2 : float
        Gravitational acceleration (m/s^2); the seed uses 9.81.
    arm_com : {"rod", "eq47"}
        Where the arm's weight acts: ``"rod"`` (default) puts the upper arm's own centre at ``l1 / 2``,
        consistent with its inertia ``l1^2 m_br / 3`` in eq. 50; ``"eq47"`` follows the printed eq. 47,
        which puts the whole arm weight at the knee (``r_gb = l1``).

    Raises
    ------
    ValueError
        A length not positive and finite, a mass or inertia negative, ``r`` outside [0, 1], ``s_P`` so
        large that ``A < 0``, or an unknown ``arm_com``; the message names the parameter.
    """

    l1_m: float
    l2_m: float
    s_b_m: float
    s_p_m: float
    m_br_kg: float
    m_c_kg: float
    m_ab_kg: float
    m_n_kg: float
    m_load_kg: float
    i_m_kg_m2: float
    r: float = 2.0 / 3.0
    g_m_s2: float = 9.81
    arm_com: Literal["rod", "eq47"] = "rod"

    def __post_init__(self) -> None:
        for name in ("l1_m", "l2_m", "s_b_m", "s_p_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"DeltaParameters: {name} must be finite and > 0, got {value!r}")
        for name in ("m_br_kg", "m_c_kg", "m_ab_kg", "m_n_kg", "m_load_kg", "i_m_kg_m2", "g_m_s2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"DeltaParameters: {name} must be finite and >= 0, got {value!r}")
        if not 0.0 <= self.r <= 1.0:
            raise ValueError(f"DeltaParameters: r must be in [0, 1], got {self.r!r}")
        if self.arm_com not in ("rod", "eq47"):
            raise ValueError(f"DeltaParameters: arm_com must be 'rod' or 'eq47', got {self.arm_com!r}")
        if self.a_m < 0.0:
            raise ValueError(
                f"DeltaParameters: s_p_m = {self.s_p_m!r} must be at most s_b_m / 2 = {self.s_b_m / 2!r} (A >= 0)"
            )
        if self.i_b_kg_m2 <= 0.0:
            raise ValueError("DeltaParameters: the arm inertia I_b (eq. 49) must be > 0 for M(q) to be invertible")

    @classmethod
    def table_iv(cls, *, arm_com: Literal["rod", "eq47"] = "rod") -> DeltaParameters:
        """The seed's Table IV (sec. V), with ``r = 2/3`` and ``g = 9.81`` m/s^2 (sec. III.C)."""
        return cls(
            l1_m=1.236,
            l2_m=2.364,
            s_b_m=1.559,
            s_p_m=0.407,
            m_br_kg=0.5,
            m_c_kg=0.3,
            m_ab_kg=1.0,
            m_n_kg=0.5,
            m_load_kg=1.0,
            i_m_kg_m2=0.1,
            arm_com=arm_com,
        )

    # -- derived geometry (eq. 4 and the list under Fig. 2) ------------------------------------------------

    @property
    def w_b_m(self) -> float:
        """``w_B = s_B sqrt(3) / 6`` (m): base centre to the midpoint of an edge."""
        return self.s_b_m * _SQRT3 / 6.0

    @property
    def u_b_m(self) -> float:
        """``u_B = s_B sqrt(3) / 3`` (m): base centre to a vertex."""
        return self.s_b_m * _SQRT3 / 3.0

    @property
    def w_p_m(self) -> float:
        """``w_P = s_P sqrt(3) / 6`` (m)."""
        return self.s_p_m * _SQRT3 / 6.0

    @property
    def u_p_m(self) -> float:
        """``u_P = s_P sqrt(3) / 3`` (m)."""
        return self.s_p_m * _SQRT3 / 3.0

    @property
    def a_m(self) -> float:
        """``A = w_B - u_P = (sqrt(3)/3)(s_B / 2 - s_P)`` (m), eq. 4."""
        return self.w_b_m - self.u_p_m

    # -- derived masses (eq. 46-50) -------------------------------------------------------------------------

    @property
    def m_nt_kg(self) -> float:
        """Mass at the platform ``m_nt = m_n + m_carga + 3 (1 - r) m_ab`` (kg), eq. 46."""
        return self.m_n_kg + self.m_load_kg + 3.0 * (1.0 - self.r) * self.m_ab_kg

    @property
    def m_b_kg(self) -> float:
        """Mass of one arm ``m_b = m_br + m_c + r m_ab`` (kg), eq. 48."""
        return self.m_br_kg + self.m_c_kg + self.r * self.m_ab_kg

    @property
    def r_gb_m(self) -> float:
        """Distance of the arm's centre of mass from its motor axis ``r_gb`` (m), eq. 47.

        ``"rod"``: ``l1 (m_br / 2 + m_c + r m_ab) / m_b``; ``"eq47"``: the printed
        ``l1 (m_br + m_c + r m_ab) / m_b``, which is ``l1``.
        """
        if self.m_b_kg == 0.0:
            return 0.0
        arm_share = 0.5 if self.arm_com == "rod" else 1.0
        return self.l1_m * (arm_share * self.m_br_kg + self.m_c_kg + self.r * self.m_ab_kg) / self.m_b_kg

    @property
    def i_br_kg_m2(self) -> float:
        """Arm inertia about the motor axis ``I_br = l1^2 (m_br / 3 + m_c + r m_ab)`` (kg m^2), eq. 50."""
        return self.l1_m**2 * (self.m_br_kg / 3.0 + self.m_c_kg + self.r * self.m_ab_kg)

    @property
    def i_b_kg_m2(self) -> float:
        """``I_b = I_m + I_br`` (kg m^2), eq. 49: the diagonal of eq. 58."""
        return self.i_m_kg_m2 + self.i_br_kg_m2


def _floats(v: Vector) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _vector3(values: ArrayLike, name: str) -> Vector:
    v = np.asarray(values, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"DeltaRobot: {name} must have shape (3,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"DeltaRobot: {name} must be finite, got {v}")
    return v


def _vec3(values: ArrayLike, name: str) -> Vec3:
    """A finite 3-vector as floats (the fast path of :func:`_vector3` for the kernels)."""
    if isinstance(values, np.ndarray) and values.shape == (3,):
        x, y, z = values.tolist()
    elif isinstance(values, (list, tuple)) and len(values) == 3:
        x, y, z = (float(v) for v in values)
    else:
        return _floats(_vector3(values, name))
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"DeltaRobot: {name} must be finite, got {[x, y, z]}")
    return (float(x), float(y), float(z))


# -- scalar kernels ------------------------------------------------------------------------------------------
#
# The model is evaluated several times per integration step, on 3-vectors. Plain floats are about ten times
# faster than numpy at this size, so the kinematics run on tuples and the public methods wrap the results
# in arrays. The arithmetic is in plant.kernels (compiled by numba unless EPOS_HIL_NO_JIT is set; the same
# bits either way); the wrappers here turn its status codes into exceptions.

_dot = kernels.dot3
_cross = kernels.cross3
_inverse3 = kernels.inverse3
_matmul = kernels.matmul3
_matvec = kernels.matvec3
_jacobian_dot = kernels.delta_jacobian_dot


def _sphere3(c1: Vec3, c2: Vec3, c3: Vec3, radius: float, collinear_tol: float) -> Vec3:
    # See three_sphere_intersection for the derivation; the arithmetic is plant.kernels.delta_sphere3.
    status, p, disc = kernels.delta_sphere3(c1, c2, c3, float(radius), float(collinear_tol))
    _raise_for_spheres(status, c1, c2, c3, radius, disc)
    return p


def _raise_for_spheres(status: int, c1: Vec3, c2: Vec3, c3: Vec3, radius: float, disc: float) -> None:
    if status == kernels.DELTA_CENTRES_COLLINEAR:
        raise SingularityError(f"forward kinematics: the sphere centres are collinear: {[c1, c2, c3]}")
    if status == kernels.DELTA_SPHERES_APART:
        raise WorkspaceError(
            f"forward kinematics: the three spheres of radius {radius} m about {[c1, c2, c3]} do not meet "
            f"(discriminant {disc:.3e} m^2 < 0): the joint angles cannot be assembled"
        )
    if status == kernels.DELTA_PLANE_VERTICAL:
        raise SingularityError("forward kinematics: the plane of the sphere centres is vertical")


def three_sphere_intersection(centres: ArrayLike, radius_m: float, *, collinear_tol: float = 1e-12) -> Vector:
    """The lower intersection of three spheres of equal radius: Williams' forward kinematics, eq. 8-19.

    Parameters
    ----------
    centres : array_like, shape (3, 3)
        Sphere centres ``C_1, C_2, C_3`` (rows, m).
    radius_m : float
        Common radius (m): the forearm length ``l2``.
    collinear_tol : float
        Relative threshold below which the centres count as collinear.

    Returns
    -------
    ndarray, shape (3,)
        The intersection with the lower ``z`` (m): the platform hangs below the plane of the centres.

    Raises
    ------
    SingularityError
        The centres are (numerically) collinear, so the three spheres meet in a circle or not at all
        (the seed's ``u_1 = 0`` case), or their plane is vertical, so "lower" picks no solution.
    WorkspaceError
        The spheres have no common point: the joint angles cannot be assembled.

    Notes
    -----
    Subtracting sphere 3 from spheres 1 and 2 leaves two planes (eq. 11)

        (k_3, k_4, k_5) . p = k_1,   (k_6, k_7, k_8) . p = k_2,
        k_3..5 = 2 (C_3 - C_1),  k_6..8 = 2 (C_3 - C_2),  k_1 = |C_3|^2 - |C_1|^2,  k_2 = |C_3|^2 - |C_2|^2,

    which meet in the line ``p = p_0 + s e`` along ``d = (k_3, k_4, k_5) x (k_6, k_7, k_8)``; sphere 1 then
    gives ``D s^2 + E s + F = 0`` (eq. 12-15). The seed takes ``s = p_y`` as the free coordinate and
    eliminates ``z`` by dividing by ``k_5`` and ``k_8`` (eq. 11), which fails when two centres share a
    height (``k_5 = 0`` or ``k_8 = 0``); for all three at one height it switches to ``s = p_z`` with ``x, y``
    from the vertical planes (eq. 16-19). Here the free coordinate is the one along which ``d`` is
    largest and the other two come from Cramer's rule with the determinant ``d_j``: ``s = p_y``
    reproduces eq. 11-15 and ``s = p_z`` eq. 16-19 (exactly, when the centres share a height), and the
    removable singularities ``k_5 = 0``, ``k_8 = 0`` (two centres at one height) disappear. For a Delta the
    centres lie nearly level, so ``s = p_z`` is the usual pivot. The quadratic is solved in the
    cancellation-free form ``s = q / D``, ``s = F / q`` with ``q = -(E + sign(E) sqrt(E^2 - 4 D F)) / 2``.
    """
    c = np.asarray(centres, dtype=float)
    if c.shape != (3, 3):
        raise ValueError(f"three_sphere_intersection: centres must have shape (3, 3), got {c.shape}")
    rows = [(float(r[0]), float(r[1]), float(r[2])) for r in c]
    return np.array(_sphere3(rows[0], rows[1], rows[2], float(radius_m), collinear_tol))


class DeltaRobot(Plant):
    """The Delta robot of seed 000 in its three motor angles (a :class:`~plant.base.Plant`).

    Parameters
    ----------
    params : DeltaParameters
        Geometry and masses; Table IV by default.
    singularity_tol : float
        Relative threshold for the singularity checks: ``|det J_x| / l2^3`` (the volume spanned by the
        three unit forearm directions) for the parallel singularity and ``|J_q,ii| / (l1 l2)`` (the cosine of
        the angle between forearm ``i`` and the direction ``C_i'`` its knee moves in) for the serial one.

    Notes
    -----
    State ``x = [theta_1, theta_2, theta_3, thetad_1, thetad_2, thetad_3]`` (rad, rad/s), task space
    ``p = (p_x, p_y, p_z)`` (m) in the base frame, joint torques ``Gamma`` (N m). The module docstring
    gives the geometry and the equations of motion; the methods cite the seed's equations they follow.
    The model is valid on the knee-out branch of the inverse kinematics (``J_q,ii > 0``), the one the
    seed uses; forward kinematics and dynamics work for any assembled configuration.
    """

    n_joints = 3
    joint_names = ("theta1", "theta2", "theta3")

    def __init__(self, params: DeltaParameters = DeltaParameters.table_iv(), *, singularity_tol: float = 1e-6) -> None:
        if not (math.isfinite(singularity_tol) and 0.0 < singularity_tol < 1.0):
            raise ValueError(f"DeltaRobot: singularity_tol must be in (0, 1), got {singularity_tol!r}")
        self._p = params
        self._tol = singularity_tol
        # (key, value) in one attribute: replaced in one assignment, so a reader in another thread never pairs
        # a new key with an old value.
        self._memo: tuple[tuple[Vec3, Vec3], tuple[Vec3, Mat3, Mat3]] | None = None
        # The derived constants the kernels use at every evaluation, computed once (the parameters are frozen;
        # the same expressions as the properties, so the same bits).
        self._a = params.a_m
        self._m_nt = params.m_nt_kg
        self._i_b = params.i_b_kg_m2
        self._arm = params.m_b_kg * params.r_gb_m
        self._l2_cubed = params.l2_m**3
        # The parameters of the float kernels (plant.kernels, "seed 000's Delta robot"), computed as above.
        self._kernel_params: tuple[float, ...] = tuple(
            float(v)
            for v in (params.l1_m, self._a, params.l2_m, self._tol, self._l2_cubed, self._m_nt, self._i_b)
            + (params.g_m_s2, self._arm)
            + tuple(c for pair in _RHO_XY_F for c in pair)
        )

    @property
    def params(self) -> DeltaParameters:
        """The robot's parameters."""
        return self._p

    # -- geometry -------------------------------------------------------------------------------------------

    def sphere_centres(self, q: ArrayLike) -> Matrix:
        """Centres ``C_i(theta_i)`` of the virtual spheres (rows, m), eq. 5-7.

        ``C_i = (A + l1 cos(theta_i)) rho_i - l1 sin(theta_i) e_z``: eq. 5-7 with ``w_B - u_P = A`` and
        ``(s_P / 2, w_P) = u_P (sqrt(3)/2, 1/2)`` collected.
        """
        return np.array(self._centres(_vec3(q, "q"))[0])

    def _centres(self, q: Vec3) -> tuple[Mat3, Mat3, Mat3]:
        # C_i, dC_i/dtheta_i and d2C_i/dtheta_i^2 (rows): plant.kernels.delta_centres.
        return kernels.delta_centres(self._kernel_params, q[0], q[1], q[2])  # type: ignore[no-any-return]

    def _fk(self, q: Vec3) -> Vec3:
        c = self._centres(q)[0]
        return _sphere3(c[0], c[1], c[2], self._p.l2_m, 1e-12)

    def forward_kinematics(self, q: ArrayLike) -> Vector:
        """Platform position ``p`` (m) from the motor angles ``q`` (rad): three spheres, eq. 5-19.

        Raises
        ------
        WorkspaceError
            The angles cannot be assembled (eq. 12 has no real root).
        SingularityError
            The sphere centres are collinear.

        See Also
        --------
        three_sphere_intersection : the algorithm and how it treats the seed's special cases.
        """
        return np.array(self._fk(_vec3(q, "q")))

    def inverse_kinematics(self, p: ArrayLike) -> Vector:
        """Motor angles ``q`` (rad, in [-pi, pi]) reaching ``p`` (m) with the knees out, eq. 1-4.

        Raises
        ------
        WorkspaceError
            ``p`` is outside the workspace: ``h_i(p) > 0`` for a leg (eq. 40-41); the message names it.

        Notes
        -----
        Eq. 2-3 take the root ``t_i = (-F_i - sqrt(E_i^2 + F_i^2 - G_i^2)) / (G_i - E_i)`` of the tangent
        half-angle substitution and ``theta_i = 2 atan(t_i)`` (the knee-out solution). The same root is
        computed here as

            theta_i = atan2(F_i, E_i) + atan2(sqrt(E_i^2 + F_i^2 - G_i^2), -G_i),

        which avoids the division by ``G_i - E_i`` (zero at ``theta_i = pi``) and the cancellation near
        the workspace boundary. It is the root with ``J_q,ii > 0``.
        """
        return np.array(self._ik(_vec3(p, "p")))

    def _ik(self, p: Vec3) -> Vec3:
        # Eq. 4 written per leg from the sphere centres: with rho_i . p = r_i,
        # E_i = 2 l1 (A - r_i), F_i = 2 l1 p_z, G_i = |p|^2 - 2 A r_i + A^2 + l1^2 - l2^2
        # (the tests check these equal eq. 4 as printed, plant.delta_workspace.ik_coefficients).
        l1, l2, a = self._p.l1_m, self._p.l2_m, self._a
        x, y, z = p
        f = 2.0 * l1 * z
        base = x * x + y * y + z * z + a * a + l1 * l1 - l2 * l2
        theta: list[float] = []
        h: list[float] = []
        for rx, ry in _RHO_XY_F:
            radial = rx * x + ry * y
            e = 2.0 * l1 * (a - radial)
            g = base - 2.0 * a * radial
            disc = e * e + f * f - g * g
            h.append(-disc)
            if disc >= 0.0:
                angle = math.atan2(f, e) + math.atan2(math.sqrt(disc), -g)
                theta.append(math.remainder(angle, 2.0 * math.pi))
        if len(theta) < 3:
            legs = [i + 1 for i in range(3) if h[i] > 0.0]
            raise WorkspaceError(
                f"inverse kinematics: p = {list(p)} m is outside the workspace: h_i = {h} m^4 > 0 for leg(s) "
                f"{legs} (eq. 41)"
            )
        return (theta[0], theta[1], theta[2])

    def workspace_function(self, p: ArrayLike) -> Vector:
        """``h_i(p) = G_i^2 - (E_i^2 + F_i^2)`` (m^4) of the three legs, eq. 41: all negative inside."""
        pv = _vector3(p, "p")
        return np.asarray(workspace_function(self._p.l1_m, self._p.l2_m, self._p.a_m, pv), dtype=float)

    def in_workspace(self, p: ArrayLike) -> bool:
        """Whether ``p`` (m) is strictly inside the workspace (``h_i < 0`` for the three legs)."""
        return bool(np.all(self.workspace_function(p) < 0.0))

    # -- velocities (eq. 20-28) and accelerations (eq. 29-39, 62) --------------------------------------------

    def _parts(self, q: Vec3) -> tuple[Vec3, Mat3, Vec3, Mat3, Mat3]:
        # p, J_x (rows p - C_i), diag of J_q, C_i', C_i'' (a parallel singularity does not matter here).
        _, _, p, _, _, jq, jx, dc, ddc = self._jacobian_kernel(q)
        return p, jx, jq, dc, ddc

    def _jacobian_kernel(self, q: Vec3) -> tuple[Any, ...]:
        # plant.kernels.delta_jacobian, the spheres' failures raised (their messages name the centres).
        result = kernels.delta_jacobian(self._kernel_params, q[0], q[1], q[2])
        status = result[0]
        if status != kernels.OK and status != kernels.DELTA_PARALLEL_SINGULARITY:
            c = self._centres(q)[0]
            _raise_for_spheres(status, c[0], c[1], c[2], self._p.l2_m, result[1])
        return result  # type: ignore[no-any-return]

    def _raise_parallel(self, det: float) -> None:
        # |det J_x| <= tol l2^3 (plant.kernels.delta_jacobian checks it).
        l2_cubed = self._l2_cubed
        raise SingularityError(
            f"parallel (type II) singularity: det J_x / l2^3 = {det / l2_cubed:.3e}, the forearms are "
            "(nearly) coplanar and J_x is not invertible (eq. 27)"
        )

    def _check_serial(self, jq: Vec3) -> None:
        scale = self._p.l1_m * self._p.l2_m
        bad = [i + 1 for i in range(3) if abs(jq[i]) <= self._tol * scale]
        if bad:
            raise SingularityError(
                f"serial (type I) singularity of leg(s) {bad}: J_q,ii / (l1 l2) = {[v / scale for v in jq]}, "
                "the leg is stretched or folded and J_q is not invertible (eq. 28)"
            )

    def _jacobian(self, q: Vec3) -> tuple[Vec3, Mat3, Mat3, Vec3, Mat3, Mat3, Mat3]:
        # p, J = J_x^-1 J_q, J_x^-1, diag J_q, J_x, C', C'': plant.kernels.delta_jacobian.
        status, det, p, jac, inv, jq, jx, dc, ddc = self._jacobian_kernel(q)
        if status == kernels.DELTA_PARALLEL_SINGULARITY:
            self._raise_parallel(det)
        return p, jac, inv, jq, jx, dc, ddc

    def _jacobian_and_dot(self, q: Vec3, qd: Vec3) -> tuple[Vec3, Mat3, Mat3]:
        # A one-entry memo: a computed-torque controller and the plant it drives evaluate the model at the
        # same state one after the other. The result depends on (q, qd) only, so the memo changes no value.
        key = (q, qd)
        memo = self._memo
        if memo is not None and memo[0] == key:
            return memo[1]
        p, jac, inv, _, jx, dc, ddc = self._jacobian(q)
        value = (p, jac, _jacobian_dot(jac, inv, jx, dc, ddc, qd))
        self._memo = (key, value)
        return value

    def jacobian_parts(self, q: ArrayLike) -> tuple[Vector, Matrix, Matrix]:
        """``p``, ``J_x`` and ``J_q`` of eq. 20 (``J_x pd = J_q qd``) at ``q``.

        Returns
        -------
        p : ndarray, shape (3,)
            Platform position (m).
        jx : ndarray, shape (3, 3)
            Row ``i`` is ``(p - C_i)^T`` (m), eq. 21-25 up to the row factors 1, 2, 2 Williams uses.
        jq : ndarray, shape (3, 3)
            ``diag((p - C_i) . dC_i/dtheta_i)`` (m^2), eq. 22 and 26 with the same row factors.

        Notes
        -----
        Differentiating ``|p - C_i(theta_i)|^2 = l2^2`` in time gives
        ``(p - C_i) . pd = (p - C_i) . C_i'(theta_i) thetad_i``, which is eq. 20 row by row. The seed's
        eq. 25-26 carry the opposite sign on the ``l1 sin(theta_i)`` terms of ``J_x`` and on the ``p_z``
        terms of ``J_q``; the forms here agree with finite differences of the forward kinematics.
        """
        p, jx, jq, _, _ = self._parts(_vec3(q, "q"))
        return np.array(p), np.array(jx), np.diag(jq)

    def jacobian(self, q: ArrayLike) -> Matrix:
        """``J = J_x^{-1} J_q`` with ``pd = J qd`` (m/rad), eq. 27.

        Raises
        ------
        SingularityError
            At a parallel singularity (``J_x`` singular), where ``J`` is unbounded.
        """
        return np.array(self._jacobian(_vec3(q, "q"))[1])

    def inverse_jacobian(self, q: ArrayLike) -> Matrix:
        """``J^{-1} = J_q^{-1} J_x`` with ``qd = J^{-1} pd`` (rad/m), eq. 28.

        Raises
        ------
        SingularityError
            At a serial (type I) singularity, ``J_q,ii = 0``: upper arm and forearm of leg ``i`` aligned
            in the arm's plane, on the workspace boundary, where ``J^{-1}`` is unbounded.
        """
        _, jx, jq, _, _ = self._parts(_vec3(q, "q"))
        self._check_serial(jq)
        return np.array(jx) / np.array(jq)[:, None]

    def jacobian_dot(self, q: ArrayLike, qd: ArrayLike) -> Matrix:
        """``Jd = dJ/dt = J_x^{-1} (Jd_q - Jd_x J)`` along ``qd`` (m/rad per s), eq. 62.

        Notes
        -----
        ``Jd_x`` has rows ``(pd - C_i' thetad_i)^T`` and ``Jd_q = diag((pd - C_i' thetad_i) . C_i' +
        (p - C_i) . C_i'' thetad_i)``: the time derivatives of :meth:`jacobian_parts`, the counterparts of
        eq. 30-37. Then ``pdd = J qdd + Jd qd`` (eq. 39).
        """
        qv = _vec3(q, "q")
        qdv = _vec3(qd, "qd")
        return np.array(self._jacobian_and_dot(qv, qdv)[2])

    def cartesian_motion(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> tuple[Vector, Vector, Vector]:
        """Platform position, velocity and acceleration (m, m/s, m/s^2) from the joint motion (eq. 39)."""
        qv, qdv = _vec3(q, "q"), _vec3(qd, "qd")
        qddv = _vec3(qdd, "qdd")
        p, jac, jac_dot = self._jacobian_and_dot(qv, qdv)
        jd_qd = _matvec(jac_dot, qdv)
        pdd = _matvec(jac, qddv)
        return np.array(p), np.array(_matvec(jac, qdv)), np.array(pdd) + np.array(jd_qd)

    def joint_motion(self, p: ArrayLike, pd: ArrayLike, pdd: ArrayLike) -> tuple[Vector, Vector, Vector]:
        """Joint position, velocity and acceleration (rad, rad/s, rad/s^2) from the platform motion.

        ``q`` by :meth:`inverse_kinematics`, ``qd = J^{-1} pd`` (eq. 28) and ``qdd = J^{-1} (pdd - Jd qd)``,
        which equals eq. 38.

        Raises
        ------
        WorkspaceError, SingularityError
            ``p`` unreachable, or a serial or parallel singularity there.
        """
        q = self._ik(_vec3(p, "p"))
        pdv, pddv = _vec3(pd, "pd"), _vec3(pdd, "pdd")
        _, jac, inv, jq, jx, dc, ddc = self._jacobian(q)
        self._check_serial(jq)
        (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = jx
        w0, w1, w2 = jq
        j_inv = ((x0 / w0, y0 / w0, z0 / w0), (x1 / w1, y1 / w1, z1 / w1), (x2 / w2, y2 / w2, z2 / w2))  # eq. 28
        qd = _matvec(j_inv, pdv)
        jd_qd = _matvec(_jacobian_dot(jac, inv, jx, dc, ddc, qd), qd)
        qdd = _matvec(j_inv, (pddv[0] - jd_qd[0], pddv[1] - jd_qd[1], pddv[2] - jd_qd[2]))
        return np.array(q), np.array(qd), np.array(qdd)

    # -- dynamics (eq. 46-64) ---------------------------------------------------------------------------------

    def _terms(self, q: Vec3, qd: Vec3) -> tuple[Mat3, Vec3, Vec3, Mat3]:
        # M, c, g (as tuples) and J: plant.kernels.delta_terms.
        _, jac, jac_dot = self._jacobian_and_dot(q, qd)
        mass, cor, grav = kernels.delta_terms(self._kernel_params, q[0], q[1], q[2], qd, jac, jac_dot)
        return mass, cor, grav, jac

    def dynamics_terms(self, q: ArrayLike, qd: ArrayLike) -> tuple[Matrix, Vector, Vector]:
        """``M(q)``, ``c(q, qd)`` and ``g(q)`` of eq. 63-64 in one pass of the kinematics.

        Returns
        -------
        M : ndarray, shape (3, 3)
            ``I_b 1 + m_nt J^T J`` (kg m^2).
        c : ndarray, shape (3,)
            ``m_nt J^T Jd qd`` (N m): the ``C(q, qd) qd`` of eq. 64 with ``C = m_nt J^T Jd``.
        g : ndarray, shape (3,)
            ``-tau_Gn - tau_Gb = m_nt g_0 J^T e_z - m_b r_gb g_0 cos(theta)`` (N m), eq. 52, 54, 56.

        Raises
        ------
        WorkspaceError, SingularityError
            The angles cannot be assembled, or a parallel singularity (``M`` unbounded).
        """
        mass, cor, grav, _ = self._terms(_vec3(q, "q"), _vec3(qd, "qd"))
        return np.array(mass), np.array(cor), np.array(grav)

    def mass_and_bias_floats(self, q: Sequence[float], qd: Sequence[float]) -> tuple[Mat3, Vec3]:
        """``M(q)`` and ``c(q, qd) + g(q)`` on Python floats (:meth:`Plant.mass_and_bias_floats`), no validation.

        :func:`plant.kernels.delta_mass_and_bias` (compiled by numba where it can); where that reports a failed
        check, :meth:`dynamics_terms`' path raises its exception.
        """
        q0, q1, q2, qd0, qd1, qd2 = float(q[0]), float(q[1]), float(q[2]), float(qd[0]), float(qd[1]), float(qd[2])
        status, m, bias = kernels.delta_mass_and_bias(self._kernel_params, q0, q1, q2, qd0, qd1, qd2)
        if status != kernels.OK:
            mass, cor, grav, _ = self._terms((q0, q1, q2), (qd0, qd1, qd2))
            return mass, (cor[0] + grav[0], cor[1] + grav[1], cor[2] + grav[2])  # only reached if nothing raised
        return ((m[0], m[1], m[2]), (m[1], m[3], m[4]), (m[2], m[4], m[5])), bias

    def mass_and_bias_kernel(self) -> tuple[Any, tuple[float, ...]] | None:
        """``M`` and ``c + g`` in one compiled call for a host's model (:class:`hil.cosim.CoupledPlant`): ``(fn, params)``.

        ``fn(params, q0, q1, q2, qd0, qd1, qd2)`` is :func:`plant.kernels.delta_mass_and_bias`: ``(status, upper
        triangle of M, c + g)`` with the bits of :meth:`dynamics_terms` (and of :meth:`mass_and_bias_floats`) at a
        finite state; where ``status`` is not ``kernels.OK`` the caller takes :meth:`dynamics_terms`, which raises.
        ``None`` for a subclass that overrides either of those two methods: the kernel would not see it.
        """
        cls = type(self)
        if (cls.mass_and_bias_floats is not DeltaRobot.mass_and_bias_floats
                or cls.dynamics_terms is not DeltaRobot.dynamics_terms):  # fmt: skip
            return None
        return kernels.delta_mass_and_bias, self._kernel_params

    def coupled_midpoint_kernel(self) -> tuple[Any, tuple[float, ...]] | None:
        """The compiled plant step of :class:`hil.cosim.CoSimulation` for this robot: ``(step, params)``.

        ``step`` is :func:`plant.kernels.delta_midpoint_step` (see
        :meth:`plant.rehab_platform.RehabPlatform.coupled_midpoint_kernel`). ``None`` for a subclass that
        overrides :meth:`mass_and_bias_floats`: the kernel would not see it.
        """
        if type(self).mass_and_bias_floats is not DeltaRobot.mass_and_bias_floats:
            return None
        return kernels.delta_midpoint_step, self._kernel_params

    def mass_matrix(self, q: ArrayLike) -> Matrix:
        """``M(q) = I_b 1 + m_nt J^T J`` (kg m^2), eq. 63; at least ``I_b`` in every direction."""
        return self.dynamics_terms(q, np.zeros(3))[0]

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> Vector:
        """``c(q, qd) = m_nt J^T Jd qd`` (N m), eq. 63."""
        return self.dynamics_terms(q, qd)[1]

    def gravity(self, q: ArrayLike) -> Vector:
        """``g(q) = m_nt g_0 J^T e_z - m_b r_gb g_0 cos(theta)`` (N m), eq. 63: the gradient of :meth:`potential_energy`."""
        return self.dynamics_terms(q, np.zeros(3))[2]

    def kinetic_energy(self, q: ArrayLike, qd: ArrayLike) -> float:
        """``T = (I_b |qd|^2 + m_nt |J qd|^2) / 2 = qd^T M qd / 2`` (J)."""
        qdv = _vec3(qd, "qd")
        jac = self._jacobian(_vec3(q, "q"))[1]
        vx, vy, vz = _matvec(jac, qdv)
        prm = self._p
        return 0.5 * (prm.i_b_kg_m2 * _dot(qdv, qdv) + prm.m_nt_kg * (vx * vx + vy * vy + vz * vz))

    def potential_energy(self, q: ArrayLike) -> float:
        """``V = m_nt g_0 p_z - m_b g_0 r_gb sum sin(theta_i)`` (J), zero with the platform and arms in the base plane."""
        qv = _vec3(q, "q")
        p = self._fk(qv)
        prm = self._p
        arm = prm.m_b_kg * prm.r_gb_m
        return prm.g_m_s2 * (prm.m_nt_kg * p[2] - arm * (math.sin(qv[0]) + math.sin(qv[1]) + math.sin(qv[2])))

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike, f_ext: ArrayLike | None = None) -> Vector:
        """Joint accelerations ``qdd = M^{-1} (Gamma + J^T f_ext - c - g)`` (rad/s^2), eq. 73.

        Parameters
        ----------
        q, qd : array_like, shape (3,)
            Joint angles (rad) and speeds (rad/s).
        tau : array_like, shape (3,)
            Motor torques ``Gamma`` at the joints (N m).
        f_ext : array_like, shape (3,), optional
            External force on the platform (N), base frame.
        """
        qv, qdv = _vec3(q, "q"), _vec3(qd, "qd")
        fv = None if f_ext is None else _vec3(f_ext, "f_ext")
        return np.array(self._qdd(qv, qdv, _vec3(tau, "tau"), fv))

    def _qdd(self, q: Vec3, qd: Vec3, tau: Vec3, f_ext: Vec3 | None) -> Vec3:
        mass, cor, grav, jac = self._terms(q, qd)
        r0, r1, r2 = tau[0] - cor[0] - grav[0], tau[1] - cor[1] - grav[1], tau[2] - cor[2] - grav[2]
        if f_ext is not None:
            fx, fy, fz = f_ext
            r0 += jac[0][0] * fx + jac[1][0] * fy + jac[2][0] * fz
            r1 += jac[0][1] * fx + jac[1][1] * fy + jac[2][1] * fz
            r2 += jac[0][2] * fx + jac[1][2] * fy + jac[2][2] * fz
        inv, _ = _inverse3(mass)  # M >= I_b 1 > 0: never singular
        return _matvec(inv, (r0, r1, r2))

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, f_ext: ArrayLike | None = None) -> Vector:
        """Motor torques ``Gamma = M qdd + c + g - J^T f_ext`` (N m), eq. 63."""
        qv, qdv = _vec3(q, "q"), _vec3(qd, "qd")
        qddv = _vec3(qdd, "qdd")
        mass, cor, grav, jac = self._terms(qv, qdv)
        m_qdd = _matvec(mass, qddv)
        tau = [m_qdd[k] + cor[k] + grav[k] for k in range(3)]
        if f_ext is not None:
            fv = _vec3(f_ext, "f_ext")
            for k in range(3):
                tau[k] -= jac[0][k] * fv[0] + jac[1][k] * fv[1] + jac[2][k] * fv[2]
        return np.array(tau)

    def derivatives(self, t_s: float, x: Vector, tau: Vector) -> Vector:
        """State derivative ``[qd, qdd]`` for the integrators of :mod:`plant.integrators` (``t_s`` unused)."""
        xv = np.asarray(x, dtype=float)
        if xv.shape != (6,):
            raise ValueError(f"DeltaRobot: x must have shape (6,), got {xv.shape}")
        q0, q1, q2, w0, w1, w2 = xv.tolist()
        qd = (w0, w1, w2)
        if not all(math.isfinite(v) for v in (q0, q1, q2, w0, w1, w2)):
            raise ValueError(f"DeltaRobot: x must be finite, got {xv}")
        a0, a1, a2 = self._qdd((q0, q1, q2), qd, _vec3(tau, "tau"), None)
        return np.array([w0, w1, w2, a0, a1, a2])
