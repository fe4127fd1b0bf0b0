"""Kernels of the host's model evaluations: what a task-space control law asks of a plant per sample.

A host running seed 003's task-space laws (``hil.host.control_laws``) evaluates its model of the platform
once per 1 ms cycle: ``M``, ``c + g``, ``J`` and ``X`` (``RehabPlatform.dynamics_terms``) and ``J_dot``
(``RehabPlatform.jacobian_dot``), all from one configuration. :func:`rehab_task_terms` gives the float part of
that in one call: the direct kinematics, the pose and the reduction of :mod:`plant.kernels` in a row (as
``plant.kernels.rehab_mass_and_bias`` chains them), plus the two diagonal entries of ``J_theta`` (eq. 18) that
``jacobian_dot`` starts from. The products of ``jacobian_dot`` stay numpy and LAPACK calls in
``RehabPlatform`` (their bits are those libraries'). Like :mod:`plant.kernels`, each function is
:func:`plant._jit.kernel`: compiled by numba unless ``EPOS_HIL_NO_JIT`` is set, the pure-Python source
otherwise, with the same bits (no ``fastmath``: no fused multiply-add, no reordered sums).

numba caches a compiled function by its own file only, and the kernels of :mod:`plant.kernels` called from
here are compiled into these: a change of ``plant/kernels.py`` must be followed by a change of this file.
:data:`PLANT_KERNELS_SHA256` is that file's hash as last compiled against; a test fails when it is stale.

Failures are the status codes of :mod:`plant.kernels` (the caller re-runs its float methods, which raise).
"""

from __future__ import annotations

from typing import Final

from plant._jit import kernel
from plant.kernels import OK, rehab_direct, rehab_pose, rehab_reduce

__all__ = ["PLANT_KERNELS_SHA256", "rehab_task_terms"]

#: sha256 of plant/kernels.py as these kernels were last compiled against (see the module docstring).
PLANT_KERNELS_SHA256: Final = "f4b2472ae785b795de0f1559a99c0806f88d9a7cbb04f4bbde6febe07415ac02"

_Z3 = (0.0, 0.0, 0.0)
_Z6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_Z21 = (0.0,) * 21


@kernel
def rehab_task_terms(
    prm: tuple[float, ...], t1: float, t2: float, x: float, t1d: float, t2d: float, xd: float
) -> tuple[
    int,
    tuple[float, ...],
    tuple[float, float, float],
    tuple[float, float, float],
    float,
    float,
    tuple[float, ...],
    tuple[float, ...],
    float,
    float,
]:
    """The platform's terms at ``q = (t1, t2, x)``, ``qd = (t1d, t2d, xd)``: ``(status, M, c, g, y_p, z_p, b, pose,
    j_1, j_2)``.

    ``M`` is the upper triangle ``(m00, m01, m02, m11, m12, m22)``, ``c`` and ``g`` the velocity and gravity
    terms, ``(x, y_p, z_p)`` the platform pose, ``b`` the rows of ``y_p`` and ``z_p`` in ``B`` (six floats: the
    rows of the Jacobian after its ``x_p`` row ``(0, 0, 1)``), ``pose`` the 21 floats of
    :func:`plant.kernels.rehab_pose` and ``j_i = l_1 (Y_i sin(theta_i) - Z cos(theta_i))`` the diagonal of
    ``J_theta``. ``prm`` is ``RehabPlatform``'s parameter tuple (see :mod:`plant.kernels`).
    """
    status, yp, zp, _, _ = rehab_direct(prm, t1, t2, x)
    if status != OK:
        return status, _Z6, _Z3, _Z3, 0.0, 0.0, _Z6, _Z21, 0.0, 0.0
    status, _, pose = rehab_pose(prm, t1, t2, x, yp, zp)
    if status != OK:
        return status, _Z6, _Z3, _Z3, 0.0, 0.0, _Z6, _Z21, 0.0, 0.0
    status, mass, cor, grav, rows = rehab_reduce(prm, x, pose, t1d, t2d, xd)
    if status != OK:
        return status, _Z6, _Z3, _Z3, 0.0, 0.0, _Z6, _Z21, 0.0, 0.0
    l1 = prm[0]
    c1, s1, c2, s2 = pose[0], pose[1], pose[2], pose[3]
    big_y1, big_y2, big_z = pose[18], pose[19], pose[20]
    j1 = l1 * (big_y1 * s1 - big_z * c1)
    j2 = l1 * (big_y2 * s2 - big_z * c2)
    b = (rows[0], rows[1], rows[2], rows[3], rows[4], rows[5])
    return OK, mass, cor, grav, yp, zp, b, pose, j1, j2
