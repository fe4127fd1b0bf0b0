"""Seed 003's rehabilitation platform: a 3-DOF parallel mechanism (two rotary arms and a decoupled x axis).

Seed 003 (USP, 2013), section 3.1.1. Two motors on a fixed base turn the arms ``O_i A_i`` about axes parallel
to ``x``; two rods ``A_i B_i`` carry the platform point ``P``; a third motor drives the decoupled x axis, whose
carriage carries a parallelogram (a link hinged about ``x``) that keeps the platform's orientation. The base is
mounted above the platform and ``z`` points down (gravity along ``+z``, seed eq. 50).

Coordinates (the seed's names):

- actuated joints ``q = (theta_1, theta_2, x_star)``: the angles of arm 1 ("Motor Direita", at ``O_1``, on the
  ``-y`` side) and arm 2 ("Motor Esquerda", at ``O_2``, on the ``+y`` side), measured about ``+x`` from ``+y``
  towards ``+z`` (rad), and the x axis position ``x* = x_p`` (m);
- task space ``X = (x_p, y_p, z_p)``: the platform point ``P`` in the base frame ``O_xyz`` (m);
- redundant coordinates (seed eq. 33): ``q_full = (x_p, y_p, z_p, theta_1, theta_2, y_1, z_1, y_2, z_2, beta,
  z_3, phi, alpha_1, alpha_2)``, with ``C_i = (S x_p, y_i, z_i)`` the rods' centres of mass, ``beta`` and
  ``z_3`` the parallelogram's angle and centre-of-mass height, ``phi`` the rods' common tilt out of the
  ``y z`` plane and ``alpha_i`` the rods' angles in it.

The kinematics follow eq. 1-21 and the dynamics follow the seed's method (eq. 22-64): Lagrange's equations in
the 14 redundant coordinates with 11 constraint multipliers, eliminated by the null-space matrix
``B = [I; -J_e^-1 J_d]``. The reduction is done twice with the same equations: with the actuated joints as
the independent coordinates (the :class:`~plant.base.Plant` interface, ``M, c, g`` in actuator space) and
with the platform coordinates (the seed's own ``M_bar, V_bar, G_bar`` of eq. 63-64, :meth:`task_space_dynamics`).

Where this model departs from the printed equations (each one checked against an independent formulation in
``tests/unit/plant/test_rehab_platform.py``; see ``docs/plant-rehab-platform.md``):

- eq. 2, 32, 35 print ``l_2 s theta_2`` where the arm length ``l_1`` belongs (eq. 1, 9 and 15 have it right);
- eq. 49-53 count the parallelogram's ``m_3 l_3g^2 beta_dot^2 / 2`` twice: once in ``m_3 (y_3_dot^2 +
  z_3_dot^2) / 2`` (its centre of mass moves on a circle of radius ``l_3g``) and again in
  ``(J_3 + m_3 l_3g^2) beta_dot^2 / 2``; here ``J_3`` is the inertia about the centre of mass and the
  parallelogram's energy is ``m_3 |v_D|^2 / 2 + J_3 beta_dot^2 / 2``. Eq. 52-53 also print ``m_1`` for ``m_3``
  there, and eq. 56 ``m_1g g l_1`` for ``m_1 g l_1g``;
- eq. 35 writes the rods' angles as ``tan(alpha_i) (y - ...) - (z - ...) = 0``, which has no derivative at
  ``alpha_i = 90 deg`` (a rod hanging straight down in the ``y z`` plane, a pose the linkage can take); the
  same constraint is used here in the form ``sin(alpha_i) v_iy - cos(alpha_i) v_iz = 0``, regular everywhere.
  The reduced ``M, V, G`` do not depend on how a constraint is written;
- eq. 62 prints ``J_d`` where ``J_d_dot`` belongs; the velocity terms here come from ``J_dot q_dot`` directly;
- eq. 56 puts the rods' centrifugal term ``J_2 sin(2 phi) (alpha_1_dot^2 + alpha_2_dot^2) / 2`` into ``G``;
  here it is part of the velocity terms ``c(q, qd)`` and ``g(q)`` is gravity alone.

Eq. 8's root is a parameter (``ik_root_sign_2``): the shipped file takes the mirror image of eq. 7, which makes
the mechanism symmetric about ``y = 0``; the printed root puts both elbows on one side (the reasons are in the
parameter file and the docs). Geometry and masses come from ``plant/params/rehab_platform.toml``.

The float arithmetic of the kinematics and dynamics (``_direct_floats``, ``_pose_floats``,
``_reduce_actuated_floats``, ``mass_and_bias_floats``) lives in :mod:`plant.kernels`, compiled by numba unless
``EPOS_HIL_NO_JIT`` is set; the methods here turn its status codes into the exceptions and messages, and
:meth:`RehabPlatform.coupled_midpoint_kernel` hands the co-simulation its compiled step (docs/cosim.md,
"Compiled plant step"). :meth:`RehabPlatform.task_terms_floats` gives a host's task-space law everything it
needs per sample in one compiled call (:mod:`plant.platform_kernels`, which also makes the LAPACK and BLAS
calls of :meth:`~RehabPlatform.jacobian_dot`), with the bits of :meth:`~RehabPlatform.dynamics_terms` and
``jacobian_dot``.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import lapack

from plant import kernels, platform_kernels
from plant.base import FloatRows, Matrix, Plant, SingularityError, Vector, WorkspaceError

__all__ = [
    "ACTUATED",
    "FULL_COORDINATES",
    "PARAMETERS_RESOURCE",
    "TASK",
    "DynamicsTerms",
    "RehabParameters",
    "RehabPlatform",
    "default_parameters_text",
    "load_parameters",
    "make_plant",
]

#: Names of the 14 redundant coordinates, in the seed's order (eq. 33).
FULL_COORDINATES: tuple[str, ...] = (
    "x_p",
    "y_p",
    "z_p",
    "theta_1",
    "theta_2",
    "y_1",
    "z_1",
    "y_2",
    "z_2",
    "beta",
    "z_3",
    "phi",
    "alpha_1",
    "alpha_2",
)
#: Indices into :data:`FULL_COORDINATES` of the actuated joints ``(theta_1, theta_2, x* = x_p)``.
ACTUATED: tuple[int, int, int] = (3, 4, 0)
#: Indices into :data:`FULL_COORDINATES` of the platform coordinates ``(x_p, y_p, z_p)`` (the seed's ``q#``).
TASK: tuple[int, int, int] = (0, 1, 2)

_ACTUATED_DEPENDENT = tuple(i for i in range(14) if i not in ACTUATED)
_TASK_DEPENDENT = tuple(i for i in range(14) if i not in TASK)
# Per partition: the columns of J_full in the order (dependent..., independent...) and the row order that
# takes B from that stacked order [-J_e^-1 J_d; I] back to q_full's order.
_PARTITIONS = {
    key: (np.array(dep + ind), np.argsort(np.array(dep + ind)), np.array(dep))
    for key, ind, dep in (("actuated", ACTUATED, _ACTUATED_DEPENDENT), ("task", TASK, _TASK_DEPENDENT))
}
_EYE3 = np.eye(3)
_F64 = np.dtype(np.float64)
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False

#: The parameter file shipped with the package (``plant/params/rehab_platform.toml``).
PARAMETERS_RESOURCE = "params/rehab_platform.toml"


# -- parameters ---------------------------------------------------------------------------------------------


def default_parameters_text() -> str:
    """Text of the shipped parameter file, found with :mod:`importlib.resources`."""
    return resources.files("plant").joinpath(PARAMETERS_RESOURCE).read_text(encoding="utf-8")


def _flatten_toml(data: dict[str, Any], origin: str) -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for section, table in data.items():
        if not isinstance(table, dict):  # a malformed file, reported like every other bad value
            raise ValueError(f"{origin}: top-level key {section!r} must be a table ([{section}])")  # noqa: TRY004
        for key, value in table.items():
            if key in flat:
                raise ValueError(f"{origin}: parameter {key!r} appears in more than one table")
            flat[key] = value
    return flat


def _parse_parameters(text: str, origin: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{origin}: not valid TOML: {exc}") from exc
    return _flatten_toml(data, origin)


_DEFAULTS = _parse_parameters(default_parameters_text(), f"plant/{PARAMETERS_RESOURCE}")


def _default(name: str) -> Any:
    try:
        value = _DEFAULTS[name]
    except KeyError:
        raise ValueError(f"plant/{PARAMETERS_RESOURCE}: parameter {name!r} is missing") from None
    return tuple(value) if isinstance(value, list) else value


@dataclass(frozen=True, slots=True)
class RehabParameters:
    """Geometry and mass data of seed 003's mechanism (SI units; symbols of the seed's Figure 2 and eq. 1-51).

    The defaults are read from ``plant/params/rehab_platform.toml``, the one place where the values and
    their reasons are written down (the seed prints none of them). :func:`load_parameters` reads another
    file of the same layout; :func:`dataclasses.replace` changes single values.

    Parameters
    ----------
    b_m : float
        Distance between the motor axes ``O_1 O_2`` (m); ``O_i = (0, -/+ b/2, h_1)``.
    l_m : float
        Distance between the rods' platform joints ``B_1 B_2`` (m); ``B_i = (x_p, y_p -/+ l/2, z_p - d)``.
    d_m : float
        Height of the joints ``B_i`` above the platform point ``P`` (m).
    h1_m : float
        ``z`` of the motor axes in the base frame (m).
    h2_m : float
        ``z`` of the parallelogram's hinge on the x carriage (m).
    l1_m, l1g_m : float
        Arm length ``O_i A_i`` and distance of the arm's centre of mass from ``O_i`` (m).
    l2_m, l2g_m : float
        Rod length ``A_i B_i`` and distance of the rod's centre of mass from ``A_i`` (m); ``S = l_2g / l_2``.
    l3_m, l3g_m : float
        Parallelogram length (hinge to the end that follows ``y_p``) and distance of its centre of mass ``D``
        from the hinge (m).
    m1_kg, j1_kg_m2 : float
        Mass of one arm and its inertia about its centre of mass, about ``x`` (kg, kg m^2).
    m2_kg, j2_kg_m2 : float
        Mass of one rod and its inertia about its centre of mass, about any axis across it (kg, kg m^2); the
        inertia about the rod's own axis is zero (seed eq. 26).
    m3_kg, j3_kg_m2 : float
        Mass of the parallelogram and its inertia about its centre of mass, about ``x`` (kg, kg m^2).
    mp_kg : float
        Mass of the platform (with the handle the patient holds), which only translates (kg).
    g_m_s2 : float
        Gravitational acceleration, along ``+z`` (m/s^2).
    ik_root_sign_1, ik_root_sign_2 : int
        Sign in front of the square root in eq. 7 and eq. 8 (+1 as printed): picks each arm's assembly mode.
    dk_root_sign : int
        Sign of ``lambda`` in eq. 13-14 (+1 as printed): picks the platform below the arms.
    singularity_sine_min : float
        Smallest sine of the angles that vanish at a singularity (between the rods in the ``y z`` plane,
        between an arm and its rod, of the parallelogram's ``beta``, of the rods' ``cos(phi)``) accepted
        before :class:`~plant.base.SingularityError` is raised.
    home_m : tuple of float
        The home pose ``(x_p, y_p, z_p)`` (m), seed section 3.4: ``(0, 0, 0.552)``.
    workspace_x_m, workspace_y_m, workspace_z_m : tuple of float
        ``(min, max)`` of the operating box (m): every point in it is reachable in the chosen assembly mode
        and away from every singularity (the tests sample it).

    Raises
    ------
    ValueError
        A value out of range; the message names the parameter.
    """

    b_m: float = _default("b_m")
    l_m: float = _default("l_m")
    d_m: float = _default("d_m")
    h1_m: float = _default("h1_m")
    h2_m: float = _default("h2_m")
    l1_m: float = _default("l1_m")
    l1g_m: float = _default("l1g_m")
    l2_m: float = _default("l2_m")
    l2g_m: float = _default("l2g_m")
    l3_m: float = _default("l3_m")
    l3g_m: float = _default("l3g_m")
    m1_kg: float = _default("m1_kg")
    j1_kg_m2: float = _default("j1_kg_m2")
    m2_kg: float = _default("m2_kg")
    j2_kg_m2: float = _default("j2_kg_m2")
    m3_kg: float = _default("m3_kg")
    j3_kg_m2: float = _default("j3_kg_m2")
    mp_kg: float = _default("mp_kg")
    g_m_s2: float = _default("g_m_s2")
    ik_root_sign_1: int = _default("ik_root_sign_1")
    ik_root_sign_2: int = _default("ik_root_sign_2")
    dk_root_sign: int = _default("dk_root_sign")
    singularity_sine_min: float = _default("singularity_sine_min")
    home_m: tuple[float, float, float] = _default("home_m")
    workspace_x_m: tuple[float, float] = _default("workspace_x_m")
    workspace_y_m: tuple[float, float] = _default("workspace_y_m")
    workspace_z_m: tuple[float, float] = _default("workspace_z_m")

    def __post_init__(self) -> None:
        positive = ("b_m", "l_m", "l1_m", "l2_m", "l3_m", "l3g_m", "mp_kg")
        non_negative = ("l1g_m", "l2g_m", "m1_kg", "j1_kg_m2", "m2_kg", "j2_kg_m2", "m3_kg", "j3_kg_m2", "g_m_s2")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"RehabParameters: {name} must be finite and > 0, got {value!r}")
        for name in non_negative + ("d_m", "h1_m", "h2_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"RehabParameters: {name} must be a finite number, got {value!r}")
            if name in non_negative and value < 0.0:
                raise ValueError(f"RehabParameters: {name} must be >= 0, got {value!r}")
        if self.l2g_m > self.l2_m:
            raise ValueError(f"RehabParameters: l2g_m must be <= l2_m = {self.l2_m!r}, got {self.l2g_m!r}")
        if self.l3g_m > self.l3_m:
            raise ValueError(f"RehabParameters: l3g_m must be <= l3_m = {self.l3_m!r}, got {self.l3g_m!r}")
        for name in ("ik_root_sign_1", "ik_root_sign_2", "dk_root_sign"):
            if getattr(self, name) not in (1, -1):
                raise ValueError(f"RehabParameters: {name} must be +1 or -1, got {getattr(self, name)!r}")
        if not 0.0 < self.singularity_sine_min < 1.0:
            raise ValueError(
                f"RehabParameters: singularity_sine_min must be in (0, 1), got {self.singularity_sine_min!r}"
            )
        if len(self.home_m) != 3:
            raise ValueError(f"RehabParameters: home_m must hold 3 coordinates, got {self.home_m!r}")
        for name in ("workspace_x_m", "workspace_y_m", "workspace_z_m"):
            box = getattr(self, name)
            if len(box) != 2 or not box[0] < box[1]:
                raise ValueError(f"RehabParameters: {name} must be (min, max) with min < max, got {box!r}")

    @property
    def s(self) -> float:
        """Seed eq. 30: ``S = l_2g / l_2``, the rods' centre of mass as a fraction of their length."""
        return self.l2g_m / self.l2_m

    @property
    def workspace_box_m(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """The operating box ``((x_min, x_max), (y_min, y_max), (z_min, z_max))`` (m)."""
        return (self.workspace_x_m, self.workspace_y_m, self.workspace_z_m)


def load_parameters(source: str | os.PathLike[str] | None = None) -> RehabParameters:
    """Read a parameter file in the layout of ``plant/params/rehab_platform.toml``.

    Parameters
    ----------
    source : str or path-like, optional
        The TOML file; the shipped one when omitted.

    Returns
    -------
    RehabParameters
        The values of the file; a parameter the file does not give keeps its shipped value.

    Raises
    ------
    ValueError
        The file is not TOML, names an unknown parameter, or gives a value out of range.
    OSError
        The file cannot be read.
    """
    if source is None:
        return RehabParameters()
    path = Path(source)
    values = _parse_parameters(path.read_text(encoding="utf-8"), str(path))
    known = {f.name for f in fields(RehabParameters)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{path}: unknown parameters {unknown}; known: {sorted(known)}")
    converted: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return replace(RehabParameters(), **converted)


# -- the model ----------------------------------------------------------------------------------------------


class DynamicsTerms(NamedTuple):
    """``M qdd + c + g = tau`` in one coordinate set (actuated joints or platform coordinates)."""

    #: mass matrix, shape (3, 3)
    mass: Matrix
    #: Coriolis and centrifugal forces ``c(q, qd)``, shape (3,)
    coriolis: Vector
    #: gravity forces ``g(q)``, shape (3,)
    gravity: Vector
    #: task Jacobian ``dX/dq`` at the configuration, shape (3, 3)
    jacobian: Matrix
    #: platform pose ``X = (x_p, y_p, z_p)`` of the configuration (m), shape (3,)
    platform_m: Vector


class _Pose(NamedTuple):
    """Every position-level quantity of one configuration (redundant coordinates and trigonometry)."""

    q_full: tuple[float, ...]  # the 14 redundant coordinates, seed eq. 33
    c1: float
    s1: float
    c2: float
    s2: float
    cb: float
    sb: float
    cf: float
    sf: float
    ca1: float
    sa1: float
    ca2: float
    sa2: float
    v1: tuple[float, float, float]  # rod vector B_1 - A_1
    v2: tuple[float, float, float]  # rod vector B_2 - A_2
    big_y1: float  # y_p + (b - l) / 2
    big_y2: float  # y_p + (l - b) / 2
    big_z: float  # z_p - d - h_1
    kernel: tuple[float, ...]  # the same quantities as plant.kernels.rehab_pose returns them


def _vector(values: ArrayLike, name: str, size: int = 3) -> Vector:
    if type(values) is np.ndarray and values.dtype == np.float64:
        v = values  # what np.asarray would return
    else:
        v = np.asarray(values, dtype=float)
    if v.shape != (size,):
        raise ValueError(f"RehabPlatform: {name} must have shape ({size},), got {v.shape}")
    # One sum first: any NaN or inf makes it non-finite (an overflowing sum is then checked element by element).
    if not math.isfinite(sum(v.tolist())) and not np.isfinite(v).all():
        raise ValueError(f"RehabPlatform: {name} must be finite, got {v!r}")
    return v


def _state(q: ArrayLike, qd: ArrayLike) -> tuple[Vector, Vector, list[float], list[float]]:
    """``_vector(q, "q")``, ``_vector(qd, "qd")`` and their floats, with one ``tolist`` each for a host's arrays.

    Float arrays of shape (3,) whose six values sum to a finite number are what ``_vector`` returns as they
    are; anything else goes through ``_vector`` (in that order), which accepts (a sum that overflowed) or
    raises.
    """
    if type(q) is np.ndarray and type(qd) is np.ndarray and q.dtype is _F64 and qd.dtype is _F64:
        if q.shape == qd.shape == (3,):
            ql, qdl = q.tolist(), qd.tolist()
            if math.isfinite(ql[0] + ql[1] + ql[2] + qdl[0] + qdl[1] + qdl[2]):
                return q, qd, ql, qdl
    qv, qdv = _vector(q, "q"), _vector(qd, "qd")
    return qv, qdv, qv.tolist(), qdv.tolist()


def _solve(a: Matrix, b: Matrix | Vector, what: str) -> Matrix:
    """``a^-1 b`` by LAPACK's gesv (numpy's solve costs four times as much for these small systems)."""
    _, _, x, info = lapack.dgesv(a, b)
    if info != 0:
        raise SingularityError(f"RehabPlatform: {what} is singular")
    return np.asarray(x)


class RehabPlatform(Plant):
    """Seed 003's 3-DOF rehabilitation platform in its actuated joints ``(theta_1, theta_2, x*)``.

    Parameters
    ----------
    params : RehabParameters
        Geometry and masses; the shipped set by default.

    Notes
    -----
    **Position (eq. 1-3).** With ``a = (b - l) / 2``, ``Y_1 = y_p + a``, ``Y_2 = y_p - a`` and
    ``Z = z_p - d - h_1``, the rods ``v_i = B_i - A_i = (x_p, Y_i - l_1 cos(theta_i), Z - l_1 sin(theta_i))``
    have length ``l_2``, and ``x_p = x*``.

    **Inverse kinematics (eq. 4-9).** ``E_i cos(theta_i) + F_i sin(theta_i) + G_i = 0`` with
    ``E_i = -2 l_1 Y_i``, ``F_i = -2 l_1 Z``, ``G_i = x_p^2 + Y_i^2 + Z^2 + l_1^2 - l_2^2``. The seed's root
    ``theta_i = 2 atan((-F_i + sigma_i sqrt(E_i^2 + F_i^2 - G_i^2)) / (G_i - E_i))`` equals
    ``theta_i = atan2(F_i, E_i) - sigma_i acos(-G_i / sqrt(E_i^2 + F_i^2))`` (the form used, which has no
    special case at ``G_i = E_i``); ``sigma_i`` is ``ik_root_sign_i``.

    **Direct kinematics (eq. 10-14).** The platform lies where two circles of radius
    ``r = sqrt(l_2^2 - x_p^2)`` about ``(y_ci, z_ci) = (l_1 cos(theta_i) -/+ a, l_1 sin(theta_i) + d + h_1)``
    meet: ``(y_p, z_p) = (y_m, z_m) + lambda (-dz, dy)``, ``lambda = sigma sqrt(r^2 / (dy^2 + dz^2) - 1/4)``.

    **Velocities and accelerations (eq. 16-21).** ``J_x X_dot + J_theta q_dot = 0``, so
    ``X_dot = J q_dot`` with ``J = -J_x^-1 J_theta`` and ``J_dot = -J_x^-1 (J_x_dot J + J_theta_dot)``.

    **Dynamics (eq. 22-64).** The kinetic and potential energies of the nine bodies (two arms, two rods, the
    parallelogram, the platform; the x carriage has no mass of its own in the seed) are written in the 14
    redundant coordinates ``q_full`` with the diagonal mass matrix ``M_full(phi)``; the 11 constraints
    ``Phi(q_full) = 0`` (eq. 35) give ``J_full = dPhi/dq_full = [J_d  J_e]``. For an independent set ``q#``
    (here the actuated joints) and ``B = [I; -J_e^-1 J_d]`` (rows permuted to ``q_full``'s order),
    ``q_full_dot = B q#_dot`` and ``q_full_ddot = B q#_ddot + w`` with ``w = [0; -J_e^-1 J_full_dot q_full_dot]``.
    Multiplying Lagrange's equations by ``B^T`` removes the multipliers (``B^T J_full^T = 0``)::

        M = B^T M_full B                                  (kg m^2, kg m, kg)
        c = B^T (M_full w + M_full_dot q_full_dot - dT/dq_full)
        g = B^T dV/dq_full,   V = -g0 (m_1 l_1g (sin theta_1 + sin theta_2) + 2 m_1 h_1
                                       + m_2 (z_1 + z_2) + m_3 z_3 + m_p z_p)    (J)

    and ``B^T`` maps the actuator efforts onto themselves and an end-effector force ``f`` onto ``J^T f``.
    Units of ``tau``: N m for the arms, N for the x axis.
    """

    n_joints = 3
    joint_names = ("theta_1", "theta_2", "x_star")
    #: names of the task-space coordinates
    task_names = ("x_p", "y_p", "z_p")

    def __init__(self, params: RehabParameters = RehabParameters()) -> None:  # frozen: one shared default is safe
        if not isinstance(params, RehabParameters):
            raise TypeError(f"RehabPlatform: params must be RehabParameters, got {type(params).__name__}")
        self._p = params
        p = params
        self._a = 0.5 * (p.b_m - p.l_m)
        self._s = p.s
        # Diagonal of the seed's M (eq. 53), with the parallelogram's J_3 about its centre of mass (see the
        # module docstring). The alpha entries J_2 cos^2(phi) depend on the pose and are set per call.
        self._m_const = np.array(
            [
                2.0 * self._s**2 * p.m2_kg + p.m3_kg + p.mp_kg,  # x_p: both rods' x_i = S x_p, D's x_3 = x_p, P
                p.m3_kg * (p.l3g_m / p.l3_m) ** 2 + p.mp_kg,  # y_p: D's y_3 = (l_3g / l_3) y_p, and P
                p.mp_kg,  # z_p
                p.j1_kg_m2 + p.m1_kg * p.l1g_m**2,  # theta_1: arm about its axis
                p.j1_kg_m2 + p.m1_kg * p.l1g_m**2,  # theta_2
                p.m2_kg,  # y_1
                p.m2_kg,  # z_1
                p.m2_kg,  # y_2
                p.m2_kg,  # z_2
                p.j3_kg_m2,  # beta
                p.m3_kg,  # z_3
                2.0 * p.j2_kg_m2,  # phi: both rods
                0.0,  # alpha_1: J_2 cos^2(phi)
                0.0,  # alpha_2
            ]
        )
        self._m_list: tuple[float, ...] = tuple(self._m_const.tolist())
        self._memo: tuple[bytes, bytes, tuple[Any, ...]] | None = None  # _memoised_terms' last (q, qd, value)
        # gravity() through plant.platform_kernels.rehab_gravity: the float methods it stands for are this class's.
        self._gravity_kernel = all(
            getattr(type(self), name) is getattr(RehabPlatform, name)
            for name in ("_memoised_terms", "_pose_floats", "_direct_floats", "_reduce_actuated_floats", "_reduce_kernel")
        )
        self._k1 = (1.0 - self._s) * p.l1_m  # the rods' centres follow the arms' tips with weight 1 - S
        # dV/dq_full (eq. 50) of z_p, of theta_i (times cos(theta_i)), of z_1 and z_2, of z_3.
        g0 = p.g_m_s2
        self._gravity_weights = (-g0 * p.mp_kg, -g0 * p.m1_kg * p.l1g_m, -g0 * p.m2_kg, -g0 * p.m3_kg)
        # The parameters of the float kernels (plant.kernels, "seed 003's rehabilitation platform"), each value
        # computed as the float path computed it (l2 ** 2 by Python's pow, once here).
        self._kernel_params: tuple[float, ...] = tuple(
            float(v)
            for v in (
                (p.l1_m, self._a, p.d_m, p.h1_m, p.l2_m, p.l2_m**2, p.l3_m, p.l3g_m, p.j2_kg_m2, self._s, self._k1)
                + (p.singularity_sine_min, p.dk_root_sign)
                + self._m_list[:12]
                + self._gravity_weights
            )
        )
        if self._gravity_kernel:
            # Loaded now (from numba's cache, some milliseconds, once per process), not at a host's first cycle, where
            # a real-time host would miss SYNC slots; the value is not used.
            platform_kernels.rehab_gravity(self._kernel_params, 0.0, 0.0, 0.0)

    # -- parameters ---------------------------------------------------------------------------------------

    @property
    def params(self) -> RehabParameters:
        """The geometry and masses."""
        return self._p

    @property
    def home_pose(self) -> Vector:
        """The home pose ``(x_p, y_p, z_p)`` (m)."""
        return np.array(self._p.home_m, dtype=float)

    def home_configuration(self) -> Vector:
        """The actuated joints at the home pose, :meth:`inverse_kinematics` of :attr:`home_pose`."""
        return self.inverse_kinematics(self.home_pose)

    # -- kinematics ---------------------------------------------------------------------------------------

    def inverse_kinematics(self, p: Vector) -> Vector:
        """Actuated joints ``(theta_1, theta_2, x*)`` reaching the platform pose ``p`` (eq. 4-9).

        Parameters
        ----------
        p : array_like, shape (3,)
            Platform pose ``(x_p, y_p, z_p)`` (m).

        Returns
        -------
        numpy.ndarray, shape (3,)
            ``(theta_1, theta_2, x*)`` (rad, rad, m); the angles lie in ``(-2 pi, 2 pi)``, on the branch
            through ``atan2``.

        Raises
        ------
        WorkspaceError
            A rod cannot reach (``|x_p| >= l_2``, or eq. 5 has no real root), the parallelogram cannot follow
            ``y_p`` (``|y_p| >= l_3``), or the joints found put the platform on the other branch of the
            direct kinematics (the pose belongs to the other assembly mode).
        SingularityError
            The pose is at (or within ``singularity_sine_min`` of) a singularity.

        Notes
        -----
        See the class Notes; the root is ``theta_i = atan2(F_i, E_i) - sigma_i acos(-G_i / sqrt(E_i^2 + F_i^2))``.
        """
        x, y, z = _vector(p, "p")
        prm = self._p
        big_z = z - prm.d_m - prm.h1_m
        angles = []
        for arm, big_y, sign in ((1, y + self._a, prm.ik_root_sign_1), (2, y - self._a, prm.ik_root_sign_2)):
            e = -2.0 * prm.l1_m * big_y
            f = -2.0 * prm.l1_m * big_z
            g = x * x + big_y * big_y + big_z * big_z + prm.l1_m**2 - prm.l2_m**2
            radius = math.hypot(e, f)
            if radius == 0.0 or abs(g) > radius:
                raise WorkspaceError(
                    f"RehabPlatform: pose {tuple(map(float, (x, y, z)))} m is out of reach of arm {arm} "
                    f"(eq. {6 + arm}: E^2 + F^2 - G^2 = {e * e + f * f - g * g:.6g} < 0)"
                )
            angles.append(math.atan2(f, e) - sign * math.acos(-g / radius))
        q = np.array([angles[0], angles[1], x])
        pose = self._pose(q, np.array([x, y, z]))
        back = self._direct(q)
        if not np.allclose(back, (x, y, z), rtol=0.0, atol=1e-9):
            raise WorkspaceError(
                f"RehabPlatform: pose {tuple(map(float, (x, y, z)))} m is reachable only with the platform on the "
                f"other branch of the direct kinematics (eq. 13-14 with dk_root_sign = {-prm.dk_root_sign})"
            )
        self._check_serial(pose)
        return q

    def _direct(self, q: Vector) -> Vector:
        """Direct kinematics without the validation of the input (eq. 10-14)."""
        t1, t2, x = q.tolist()
        return np.array(self._direct_floats(t1, t2, x))

    def _direct_floats(self, t1: float, t2: float, x: float) -> tuple[float, float, float]:
        """:meth:`_direct` on Python floats (the arithmetic is :func:`plant.kernels.rehab_direct`)."""
        status, yp, zp, r2, dist2 = kernels.rehab_direct(self._kernel_params, float(t1), float(t2), float(x))
        if status == kernels.REHAB_X_BEYOND_RODS:
            raise WorkspaceError(f"RehabPlatform: |x*| = {abs(x):.6g} m must be < l_2 = {self._p.l2_m} m (eq. 10)")
        if status == kernels.REHAB_CIRCLES_COINCIDE:
            raise SingularityError(f"RehabPlatform: joints {(t1, t2, x)}: the rods' circles coincide")
        if status == kernels.REHAB_ARMS_APART:
            raise WorkspaceError(
                f"RehabPlatform: joints {(t1, t2, x)} put the arms' tips "
                f"{math.sqrt(dist2):.6g} m apart, more than the rods reach (2 r = {2.0 * math.sqrt(r2):.6g} m)"
            )
        return (x, yp, zp)

    def forward_kinematics(self, q: Vector) -> Vector:
        """Platform pose ``(x_p, y_p, z_p)`` (m) of the actuated joints ``q`` (eq. 10-14).

        Parameters
        ----------
        q : array_like, shape (3,)
            ``(theta_1, theta_2, x*)`` (rad, rad, m).

        Returns
        -------
        numpy.ndarray, shape (3,)
            ``(x_p, y_p, z_p)`` (m).

        Raises
        ------
        WorkspaceError
            The rods cannot close the loop, or the parallelogram cannot follow ``y_p``.
        SingularityError
            The rods are (within ``singularity_sine_min``) parallel in the ``y z`` plane, where the two
            branches of eq. 13-14 meet, or another singularity of the linkage.
        """
        qv = _vector(q, "q")
        pose = self._pose(qv)
        return np.array(pose.q_full[:3])

    def _pose(self, q: Vector, platform: Vector | None = None) -> _Pose:
        """All redundant coordinates of ``q`` (eq. 22, 28-32), with the singularity checks of the linkage."""
        t1, t2, x = q.tolist()
        return self._pose_floats(t1, t2, x, None if platform is None else platform.tolist())

    def _pose_floats(
        self, t1: float, t2: float, x: float, platform: Sequence[float] | None = None, full: bool = True
    ) -> _Pose:
        """:meth:`_pose` on Python floats (the platform pose is found by :meth:`_direct_floats` if not given).

        ``full=False`` leaves ``q_full`` as the platform pose alone (what the dynamics need of it). The
        arithmetic and the checks are :func:`plant.kernels.rehab_pose`; the redundant coordinates of
        ``full=True`` are computed here from its results.
        """
        prm = self._p
        _, yp, zp = self._direct_floats(t1, t2, x) if platform is None else platform
        status, value, k = kernels.rehab_pose(self._kernel_params, float(t1), float(t2), float(x), float(yp), float(zp))
        if status == kernels.REHAB_RODS_TILTED:
            raise SingularityError(f"RehabPlatform: x* = {x:.6g} m tilts the rods to cos(phi) = {value:.3g} (eq. 22)")
        if status == kernels.REHAB_RODS_PARALLEL:
            raise SingularityError(
                f"RehabPlatform: joints {(t1, t2, x)}: the rods are parallel in the y z plane "
                f"(sine {value:.3g}; parallel singularity, det J_x = 0 in eq. 17)"
            )
        if status == kernels.REHAB_Y_BEYOND_PARALLELOGRAM:
            raise WorkspaceError(
                f"RehabPlatform: y_p = {yp:.6g} m is beyond the parallelogram's reach l_3 = {prm.l3_m} m (eq. 31)"
            )
        if status == kernels.REHAB_PARALLELOGRAM_FLAT:
            raise SingularityError(
                f"RehabPlatform: y_p = {yp:.6g} m stretches the parallelogram flat (sin beta = {value:.3g})"
            )
        c1, s1, c2, s2, cb, sb, cf, sf, a1, a2, ca1, sa1, ca2, sa2, v1y, v1z, v2y, v2z, big_y1, big_y2, big_z = k
        s = self._s
        q_full = (x, yp, zp) if not full else (
            x,
            yp,
            zp,
            t1,
            t2,
            s * (yp - 0.5 * prm.l_m) + (1.0 - s) * (-0.5 * prm.b_m + prm.l1_m * c1),  # eq. 28
            s * (zp - prm.d_m) + (1.0 - s) * (prm.h1_m + prm.l1_m * s1),
            s * (yp + 0.5 * prm.l_m) + (1.0 - s) * (0.5 * prm.b_m + prm.l1_m * c2),  # eq. 29
            s * (zp - prm.d_m) + (1.0 - s) * (prm.h1_m + prm.l1_m * s2),
            math.atan2(sb, cb),  # eq. 31
            prm.l3g_m * sb + prm.h2_m,
            math.asin(sf),  # eq. 22
            a1,
            a2,
        )
        return _Pose(
            q_full, c1, s1, c2, s2, cb, sb, cf, sf, ca1, sa1, ca2, sa2, (x, v1y, v1z), (x, v2y, v2z), big_y1, big_y2, big_z, k
        )

    def _check_serial(self, pose: _Pose) -> None:
        """Raise at a serial singularity: an arm in line with its rod (``J_theta`` of eq. 18 singular)."""
        eps = self._p.singularity_sine_min
        for arm, (c, s, v) in enumerate(((pose.c1, pose.s1, pose.v1), (pose.c2, pose.s2, pose.v2)), start=1):
            norm = math.hypot(v[1], v[2])
            sine = (c * v[2] - s * v[1]) / norm
            if abs(sine) < eps:
                raise SingularityError(
                    f"RehabPlatform: arm {arm} is in line with its rod (sine {sine:.3g}; serial singularity, "
                    f"J_theta of eq. 18 singular)"
                )

    def redundant_coordinates(self, q: Vector) -> Vector:
        """The 14 redundant coordinates of seed eq. 33 at the joints ``q``, in :data:`FULL_COORDINATES` order."""
        return np.array(self._pose(_vector(q, "q")).q_full)

    def velocity_jacobians(self, q: Vector) -> tuple[Matrix, Matrix]:
        """The seed's ``J_x`` (eq. 17) and ``J_theta`` (eq. 18) at ``q``, with ``J_x X_dot + J_theta q_dot = 0``."""
        pose = self._pose(_vector(q, "q"))
        return self._jx(pose), self._jtheta(pose)

    def _jx(self, pose: _Pose) -> Matrix:
        return np.array([pose.v1, pose.v2, (1.0, 0.0, 0.0)])

    def _jtheta(self, pose: _Pose) -> Matrix:
        l1 = self._p.l1_m
        j11 = l1 * (pose.big_y1 * pose.s1 - pose.big_z * pose.c1)
        j22 = l1 * (pose.big_y2 * pose.s2 - pose.big_z * pose.c2)
        return np.diag([j11, j22, -1.0])

    def jacobian(self, q: Vector) -> Matrix:
        """``J = dX/dq = -J_x^-1 J_theta`` (eq. 16), shape (3, 3): rows ``x_p, y_p, z_p``; columns the joints."""
        pose = self._pose(_vector(q, "q"))
        return -_solve(self._jx(pose), self._jtheta(pose), "J_x (eq. 17)")

    def jacobian_dot(self, q: Vector, qd: Vector) -> Matrix:
        """``J_dot = -J_x^-1 (J_x_dot J + J_theta_dot)`` (eq. 19-21), with ``X_ddot = J q_ddot + J_dot q_dot``.

        Parameters
        ----------
        q, qd : array_like, shape (3,)
            Joints (rad, rad, m) and their rates (rad/s, rad/s, m/s).

        Returns
        -------
        numpy.ndarray, shape (3, 3)
            Units of ``J`` per second.
        """
        qv, qdv = _vector(q, "q"), _vector(qd, "qd")
        return self._jacobian_dot_at(self._pose(qv), qdv)

    def _jacobian_dot_at(self, pose: _Pose, qdv: Vector) -> Matrix:
        """:meth:`jacobian_dot` at a pose already evaluated (any ``full``: it uses the trigonometry alone)."""
        l1 = self._p.l1_m
        jt11 = l1 * (pose.big_y1 * pose.s1 - pose.big_z * pose.c1)  # J_theta of eq. 18 (_jtheta)
        jt22 = l1 * (pose.big_y2 * pose.s2 - pose.big_z * pose.c2)
        return self._jacobian_dot_of(pose.v1[0], pose.kernel, jt11, jt22, qdv)

    def _jacobian_dot_of(self, x: float, k: tuple[float, ...], jt11: float, jt22: float, qdv: Vector) -> Matrix:
        """:meth:`jacobian_dot` from ``x*``, the pose's kernel floats ``k`` (:func:`plant.kernels.rehab_pose`) and
        the diagonal of ``J_theta``.

        The arrays, their values and layouts, and the LAPACK and matrix products are those :meth:`jacobian_dot`
        has always used (the products' bits depend on them); only the scalars are Python floats (the same
        arithmetic). :func:`plant.platform_kernels.rehab_task_terms` makes the same calls on the same values.
        """
        l1 = self._p.l1_m
        c1, s1, c2, s2 = k[0], k[1], k[2], k[3]
        v1y, v1z, v2y, v2z, big_y1, big_y2, big_z = k[14], k[15], k[16], k[17], k[18], k[19], k[20]
        # J_x = [v_1; v_2; e_x] and the diagonal J_theta, given column by column: LAPACK takes them so (it sees
        # the values; a row-major array would be copied into this order).
        jx = np.array((x, x, 1.0, v1y, v2y, 0.0, v1z, v2z, 0.0)).reshape((3, 3), order="F")
        jt = np.array((jt11, 0.0, 0.0, 0.0, jt22, 0.0, 0.0, 0.0, -1.0)).reshape((3, 3), order="F")
        jac = -_solve(jx, jt, "J_x (eq. 17)")
        xd, yd, zd = (jac @ qdv).tolist()
        t1d, t2d = float(qdv[0]), float(qdv[1])
        # J_x_dot (eq. 20) row by row (row-major, as the product below has always had it) and the diagonal
        # J_theta_dot (eq. 21).
        jx_dot = np.array(
            (xd, yd + l1 * s1 * t1d, zd - l1 * c1 * t1d, xd, yd + l1 * s2 * t2d, zd - l1 * c2 * t2d, 0.0, 0.0, 0.0)
        ).reshape(3, 3)
        jt_dot = np.array(
            (
                l1 * (yd * s1 + (big_y1 * c1 + big_z * s1) * t1d - zd * c1), 0.0, 0.0,
                0.0, l1 * (yd * s2 + (big_y2 * c2 + big_z * s2) * t2d - zd * c2), 0.0,
                0.0, 0.0, 0.0,
            )
        ).reshape(3, 3)  # fmt: skip
        return -_solve(jx, jx_dot @ jac + jt_dot, "J_x (eq. 17)")

    def task_velocity(self, q: Vector, qd: Vector) -> Vector:
        """Platform velocity ``X_dot = J q_dot`` (m/s)."""
        return self.jacobian(q) @ _vector(qd, "qd")

    def task_acceleration(self, q: Vector, qd: Vector, qdd: Vector) -> Vector:
        """Platform acceleration ``X_ddot = J q_ddot + J_dot q_dot`` (m/s^2)."""
        qdv = _vector(qd, "qd")
        return self.jacobian(q) @ _vector(qdd, "qdd") + self.jacobian_dot(q, qdv) @ qdv

    def joint_velocity(self, q: Vector, pd: Vector) -> Vector:
        """Joint rates for a platform velocity: ``q_dot = J^-1 X_dot = -J_theta^-1 J_x X_dot`` (eq. 16).

        Raises
        ------
        SingularityError
            At a serial singularity (an arm in line with its rod), where ``J`` has no inverse.
        """
        pose = self._pose(_vector(q, "q"))
        self._check_serial(pose)
        return -_solve(self._jtheta(pose), self._jx(pose) @ _vector(pd, "pd"), "J_theta (eq. 18)")

    def joint_acceleration(self, q: Vector, qd: Vector, pdd: Vector) -> Vector:
        """Joint accelerations for a platform acceleration: ``q_ddot = J^-1 (X_ddot - J_dot q_dot)`` (eq. 19)."""
        qv, qdv = _vector(q, "q"), _vector(qd, "qd")
        pose = self._pose(qv)
        self._check_serial(pose)
        rhs = _vector(pdd, "pdd") - self.jacobian_dot(qv, qdv) @ qdv
        return _solve(-_solve(self._jx(pose), self._jtheta(pose), "J_x (eq. 17)"), rhs, "J (eq. 16)")

    def check_configuration(self, q: Vector) -> None:
        """Raise :class:`WorkspaceError` or :class:`SingularityError` unless ``q`` is a regular configuration.

        Regular means: the loop closes on the assembly branch of eq. 13-14, and no rod, arm or the
        parallelogram is within ``singularity_sine_min`` of a singular alignment (parallel and serial
        singularities included).
        """
        self._check_serial(self._pose(_vector(q, "q")))

    def in_operating_box(self, p: Vector) -> bool:
        """Whether the pose lies in the operating box of the parameters (see :class:`RehabParameters`)."""
        pv = _vector(p, "p")
        return all(lo <= float(c) <= hi for c, (lo, hi) in zip(pv, self._p.workspace_box_m))

    # -- dynamics by the seed's method --------------------------------------------------------------------

    def _constraint_jacobian(self, pose: _Pose) -> Matrix:
        """``J_full = dPhi/dq_full`` (eq. 36-41), shape (11, 14), for the constraints of eq. 35.

        Rows: the two rod lengths (halved), the rods' centres of mass (4), the parallelogram (2), the rods'
        tilt ``phi``, the rods' angles ``alpha_i`` (in the regular sine/cosine form).
        """
        prm = self._p
        l1, s = prm.l1_m, self._s
        jac = np.zeros((11, 14))
        x = pose.v1[0]
        # rod lengths: Phi_i = (|B_i - A_i|^2 - l_2^2) / 2
        jac[0, 0], jac[0, 1], jac[0, 2] = x, pose.v1[1], pose.v1[2]
        jac[0, 3] = l1 * (pose.big_y1 * pose.s1 - pose.big_z * pose.c1)
        jac[1, 0], jac[1, 1], jac[1, 2] = x, pose.v2[1], pose.v2[2]
        jac[1, 4] = l1 * (pose.big_y2 * pose.s2 - pose.big_z * pose.c2)
        # rods' centres of mass, eq. 28-29
        jac[2, 5], jac[2, 1], jac[2, 3] = 1.0, -s, (1.0 - s) * l1 * pose.s1
        jac[3, 6], jac[3, 2], jac[3, 3] = 1.0, -s, -(1.0 - s) * l1 * pose.c1
        jac[4, 7], jac[4, 1], jac[4, 4] = 1.0, -s, (1.0 - s) * l1 * pose.s2
        jac[5, 8], jac[5, 2], jac[5, 4] = 1.0, -s, -(1.0 - s) * l1 * pose.c2
        # parallelogram, eq. 31: cos(beta) - y_p / l_3 = 0 and z_3 - l_3g sin(beta) - h_2 = 0
        jac[6, 9], jac[6, 1] = -pose.sb, -1.0 / prm.l3_m
        jac[7, 10], jac[7, 9] = 1.0, -prm.l3g_m * pose.cb
        # rods' tilt, eq. 22: sin(phi) + x_p / l_2 = 0
        jac[8, 11], jac[8, 0] = pose.cf, 1.0 / prm.l2_m
        # rods' angles: sin(alpha_i) v_iy - cos(alpha_i) v_iz = 0
        for row, col_t, col_a, c, s_t, ca, sa, v in (
            (9, 3, 12, pose.c1, pose.s1, pose.ca1, pose.sa1, pose.v1),
            (10, 4, 13, pose.c2, pose.s2, pose.ca2, pose.sa2, pose.v2),
        ):
            jac[row, col_a] = ca * v[1] + sa * v[2]
            jac[row, 1] = sa
            jac[row, 2] = -ca
            jac[row, col_t] = l1 * (sa * s_t + ca * c)
        return jac

    def _convective(self, pose: _Pose, qd_full: Sequence[float]) -> list[float]:
        """``J_full_dot q_full_dot`` (the velocity-squared part of ``d^2 Phi / dt^2``), 11 floats."""
        prm = self._p
        l1, s = prm.l1_m, self._s
        xd, yd, zd, t1d, t2d, _, _, _, _, bd, _, fd, a1d, a2d = qd_full  # floats: fast scalar arithmetic
        out = [0.0] * 11
        rods = []
        for c, sn, td, v in ((pose.c1, pose.s1, t1d, pose.v1), (pose.c2, pose.s2, t2d, pose.v2)):
            vyd = yd + l1 * sn * td
            vzd = zd - l1 * c * td
            rods.append((vyd, vzd))
            # d^2/dt^2 of |v|^2 / 2 without the accelerations: |v_dot|^2 + v . (convective part of v_ddot)
            out[len(rods) - 1] = xd * xd + vyd * vyd + vzd * vzd + l1 * td * td * (v[1] * c + v[2] * sn)
        out[2] = (1.0 - s) * l1 * pose.c1 * t1d * t1d
        out[3] = (1.0 - s) * l1 * pose.s1 * t1d * t1d
        out[4] = (1.0 - s) * l1 * pose.c2 * t2d * t2d
        out[5] = (1.0 - s) * l1 * pose.s2 * t2d * t2d
        out[6] = -pose.cb * bd * bd
        out[7] = prm.l3g_m * pose.sb * bd * bd
        out[8] = -pose.sf * fd * fd
        for k, (c, sn, td, ad, ca, sa, v, (vyd, vzd)) in enumerate(
            (
                (pose.c1, pose.s1, t1d, a1d, pose.ca1, pose.sa1, pose.v1, rods[0]),
                (pose.c2, pose.s2, t2d, a2d, pose.ca2, pose.sa2, pose.v2, rods[1]),
            )
        ):
            out[9 + k] = (
                ad * ad * (ca * v[2] - sa * v[1]) + 2.0 * ad * (ca * vyd + sa * vzd) + l1 * td * td * (sa * c - ca * sn)
            )
        return out

    def _reduce(self, pose: _Pose, qd_ind: Vector, partition: str) -> tuple[Matrix, Vector, Vector, Matrix]:
        """Eliminate the multipliers (eq. 58-64) with the independent coordinates of ``partition``.

        ``partition`` is ``"actuated"`` (``q# = (theta_1, theta_2, x_p)``) or ``"task"`` (``q# = X``). Returns
        ``(M_bar, c_bar, g_bar, B)`` with ``M_bar q#_ddot + c_bar + g_bar = Q#`` and ``q_full_dot = B q#_dot``.
        """
        prm = self._p
        columns, rows, dependent = _PARTITIONS[partition]
        jac = self._constraint_jacobian(pose)[:, columns]  # [J_e  J_d]
        lu, piv, x, info = lapack.dgesv(jac[:, :11], jac[:, 11:])
        if info != 0:
            raise SingularityError(f"RehabPlatform: J_e of the {partition} partition is singular (eq. 40)")
        b = np.concatenate((-x, _EYE3))[rows]  # eq. 58, rows back in q_full's order
        qd_full = b @ qd_ind  # eq. 60
        gamma, info = lapack.dgetrs(lu, piv, np.array(self._convective(pose, qd_full.tolist())))
        # B_dot q#_dot (eq. 61-62): J_e q_dep_ddot = -J_d q#_ddot - J_full_dot q_full_dot
        w = np.zeros(14)
        w[dependent] = -gamma
        m = self._m_const.copy()
        j2 = prm.j2_kg_m2
        m[12] = m[13] = j2 * pose.cf * pose.cf
        sin2f = 2.0 * pose.sf * pose.cf
        fd, a1d, a2d = qd_full[11:].tolist()
        # M_full w, plus M_full_dot q_full_dot (eq. 55) and -dT/dq_full (the phi entry of eq. 56)
        w *= m
        w[11] += 0.5 * j2 * sin2f * (a1d * a1d + a2d * a2d)
        w[12] -= j2 * sin2f * fd * a1d
        w[13] -= j2 * sin2f * fd * a2d
        bt = b.T
        mass = (bt * m) @ b  # eq. 64
        coriolis = bt @ w
        gravity = bt @ self._potential_gradient(pose)
        return 0.5 * (mass + mass.T), coriolis, gravity, b

    def _reduce_actuated(self, pose: _Pose, qd_ind: Vector) -> tuple[Matrix, Vector, Vector, Matrix]:
        """:meth:`_reduce` for the actuated partition by substitution (:meth:`_reduce_actuated_floats`), as arrays."""
        t1d, t2d, xd = qd_ind.tolist()
        mass, coriolis, gravity, b = self._reduce_actuated_floats(pose, t1d, t2d, xd, rows=True)
        return np.array(mass), np.array(coriolis), np.array(gravity), np.array(b)

    def _reduce_actuated_floats(
        self, pose: _Pose, t1d: float, t2d: float, xd: float, rows: bool = False
    ) -> tuple[FloatRows, tuple[float, float, float], tuple[float, float, float], FloatRows]:
        """:meth:`_reduce` for the actuated partition, applying ``J_e^-1`` by substitution, on Python floats.

        With ``q# = (theta_1, theta_2, x_p)`` the matrix ``J_e`` of eq. 40 is block triangular: the two rod
        equations fix ``(y_p, z_p)`` through the 2 x 2 block of the rods' ``y z`` components; every other row
        then holds a single new dependent coordinate. Solving in that order gives ``B = [I; -J_e^-1 J_d]``
        and ``B_dot q#_dot = [0; -J_e^-1 J_full_dot q_full_dot]`` exactly as the LU solve of :meth:`_reduce`
        does (the tests hold the two to rounding). This path runs at every evaluation of the forward
        dynamics, so it is written out on floats (numpy's per-call overhead on 14 x 3 arrays costs several
        times the arithmetic), in :func:`plant.kernels.rehab_reduce` (compiled by numba where it can), and
        uses the structure of ``B``: with ``b_y``, ``b_z`` its rows of ``y_p``, ``z_p`` and ``e_0``, ``e_1``
        unit rows, the rods' centres are ``s b_y - k e_0`` ... (eq. 28-29), ``beta`` and ``z_3`` are
        multiples of ``b_y`` (eq. 31), ``x_p``, ``theta_i``, ``phi`` are (multiples of) unit rows, so
        ``B^T M_full B`` collapses to a few outer products. The rows of ``B`` are assembled here.

        Returns ``(M, c, g, B)``: ``M`` as 3 rows; ``B`` as 14 rows in :data:`FULL_COORDINATES` order with
        columns ``(theta_1, theta_2, x*)`` if ``rows`` is true, else empty.
        """
        s, k1 = self._s, self._k1
        mass, cor, grav, r = self._reduce_kernel(pose, t1d, t2d, xd)
        if not rows:
            return mass, cor, grav, ()
        by0, by1, by2, bz0, bz1, bz2, kb, l3gcb, phi2, a10, a11, a12, a20, a21, a22 = r
        c1, s1, c2, s2 = pose.c1, pose.s1, pose.c2, pose.s2
        be0, be1, be2 = kb * by0, kb * by1, kb * by2
        b: FloatRows = (
            (0.0, 0.0, 1.0),  # x_p
            (by0, by1, by2),
            (bz0, bz1, bz2),
            (1.0, 0.0, 0.0),  # theta_1
            (0.0, 1.0, 0.0),  # theta_2
            (s * by0 - k1 * s1, s * by1, s * by2),  # y_1, eq. 28
            (s * bz0 + k1 * c1, s * bz1, s * bz2),  # z_1
            (s * by0, s * by1 - k1 * s2, s * by2),  # y_2, eq. 29
            (s * bz0, s * bz1 + k1 * c2, s * bz2),  # z_2
            (be0, be1, be2),  # beta, eq. 31
            (l3gcb * be0, l3gcb * be1, l3gcb * be2),  # z_3
            (0.0, 0.0, phi2),  # phi, eq. 22
            (a10, a11, a12),  # alpha_1
            (a20, a21, a22),  # alpha_2
        )
        return mass, cor, grav, b

    def _reduce_kernel(
        self, pose: _Pose, t1d: float, t2d: float, xd: float
    ) -> tuple[FloatRows, tuple[float, float, float], tuple[float, float, float], tuple[float, ...]]:
        """:func:`plant.kernels.rehab_reduce` with its check raised: ``(M, c, g, r)``, ``M`` as 3 rows, ``r`` the
        15 floats the rows of ``B`` are built from."""
        status, (m00, m01, m02, m11, m12, m22), cor, grav, r = kernels.rehab_reduce(
            self._kernel_params, float(pose.v1[0]), pose.kernel, float(t1d), float(t2d), float(xd)
        )
        if status == kernels.REHAB_J_E_SINGULAR:
            raise SingularityError("RehabPlatform: the rods are parallel in the y z plane (J_e of eq. 40 singular)")
        return ((m00, m01, m02), (m01, m11, m12), (m02, m12, m22)), cor, grav, r

    def _potential_gradient(self, pose: _Pose) -> Vector:
        """``dV/dq_full`` of eq. 50 (``-dL/dq_full`` of eq. 56 without the velocity term), in N or N m."""
        prm = self._p
        g0 = prm.g_m_s2
        grad = np.zeros(14)
        grad[2] = -g0 * prm.mp_kg
        grad[3] = -g0 * prm.m1_kg * prm.l1g_m * pose.c1
        grad[4] = -g0 * prm.m1_kg * prm.l1g_m * pose.c2
        grad[6] = grad[8] = -g0 * prm.m2_kg
        grad[10] = -g0 * prm.m3_kg
        return grad

    def dynamics_terms(self, q: Vector, qd: Vector) -> DynamicsTerms:
        """``M(q)``, ``c(q, qd)``, ``g(q)`` in actuator space and ``J(q)``, from one evaluation.

        Parameters
        ----------
        q, qd : array_like, shape (3,)
            Joints (rad, rad, m) and rates (rad/s, rad/s, m/s).

        Returns
        -------
        DynamicsTerms
            With ``M qdd + c + g = tau + J^T f_ext`` (units: kg m^2 / kg m / kg in ``M``; N m for the arms'
            rows and N for the x axis' row in ``c``, ``g``).

        Raises
        ------
        WorkspaceError, SingularityError
            ``q`` is not a regular configuration (see :meth:`forward_kinematics`).
        """
        mass, coriolis, gravity, jac, platform = self._memoised_terms(_vector(q, "q"), _vector(qd, "qd"))
        return DynamicsTerms(np.array(mass), np.array(coriolis), np.array(gravity), np.array(jac), np.array(platform))

    def _memoised_terms(self, qv: Vector, qdv: Vector | None) -> tuple[Any, ...]:
        """``(M, c, g, J, X)`` as floats, through a one-entry memo keyed on the exact bits of ``q`` and ``qd``.

        A host's law asks for ``M(q)``, ``c(q, qd)`` and ``g(q)`` of one state one after the other. ``M``, ``g``,
        ``J`` and ``X`` do not depend on ``qd`` (``qdv=None``: only they are wanted, and any entry for this
        ``q`` serves). The values are those the evaluation gives; the memo is replaced in one assignment (safe
        between threads).
        """
        q_key = qv.tobytes()
        memo = self._memo
        if memo is not None and memo[0] == q_key and (qdv is None or memo[1] == qdv.tobytes()):
            return memo[2]
        if qdv is None:
            qdv = _ZERO3
        t1, t2, x = qv.tolist()
        t1d, t2d, xd = qdv.tolist()
        pose = self._pose_floats(t1, t2, x, full=False)
        mass, coriolis, gravity, b = self._reduce_actuated_floats(pose, t1d, t2d, xd, rows=True)
        value = (mass, coriolis, gravity, b[:3], pose.q_full[:3])  # rows 0-2 of B: x_p, y_p, z_p
        self._memo = (q_key, qdv.tobytes(), value)
        return value

    def task_terms_floats(
        self, q: Vector, qd: Vector
    ) -> tuple[FloatRows, tuple[float, float, float], FloatRows, tuple[float, float, float], tuple[float, float, float]]:
        """``M(q)``, ``c(q, qd) + g(q)``, ``J(q)``, ``X = FK(q)`` and ``J_dot(q, qd) qd`` from one pose, as floats.

        What a task-space law evaluates per sample (``hil.host.control_laws``), in one pass instead of
        :meth:`dynamics_terms` and :meth:`jacobian_dot` each finding the pose: one call of
        :func:`plant.platform_kernels.rehab_task_terms`, which also makes ``jacobian_dot``'s LAPACK and BLAS
        calls. ``M``, ``J`` (3 rows each), ``X`` and ``c + g`` (summed per element) are the values of
        :meth:`dynamics_terms`, and ``J_dot qd`` is :meth:`jacobian_dot`'s rows times ``qd``, summed left to
        right: the same bits. Leaves the memo of :meth:`dynamics_terms` as that call would.

        Parameters
        ----------
        q, qd : array_like, shape (3,)
            Joints (rad, rad, m) and rates (rad/s, rad/s, m/s).

        Raises
        ------
        ValueError, WorkspaceError, SingularityError
            As :meth:`dynamics_terms` and :meth:`jacobian_dot`, checked in that order.
        """
        qv, qdv, (t1, t2, x), (v0, v1, v2) = _state(q, qd)
        status, mass, cor, grav, bias, jac, platform, jd_qd = platform_kernels.rehab_task_terms(
            self._kernel_params, t1, t2, x, v0, v1, v2
        )
        if status != kernels.OK:
            return self._task_terms_floats_separately(qv, qdv)  # raises the failed check's exception
        self._memo = (qv.tobytes(), qdv.tobytes(), (mass, cor, grav, jac, platform))
        return mass, bias, jac, platform, jd_qd

    def task_law_floats(
        self, q: Vector, qd: Vector, reflected: FloatRows, rp: tuple[float, float, float],
        rv: tuple[float, float, float], ra: tuple[float, float, float], kp: tuple[float, float, float],
        kv: tuple[float, float, float], ki: tuple[float, float, float], s: tuple[float, float, float],
        with_integral: bool,
    ) -> tuple[tuple[float, float, float], ...] | None:
        """A task-space computed-torque law on this model with ``reflected`` added to ``M``, in one compiled call.

        :func:`plant.platform_kernels.rehab_task_law`: the terms of :meth:`task_terms_floats` (the same bits),
        ``M + reflected`` entry by entry, then :func:`plant.platform_kernels.task_space_effort` with the reference
        ``rp``, ``rv``, ``ra``, the gains and (``with_integral``) the integral ``s``. Returns ``(tau, X_dot, E, F,
        X)``, or None where a check fails (a pose out of the workspace, a singular ``J_x`` or ``J``): the caller
        then evaluates :meth:`task_terms_floats` and the law's arithmetic one after the other, which raise that
        check's error. Unlike :meth:`task_terms_floats` it leaves the memo of :meth:`dynamics_terms` as it was (a
        later call evaluates again, to the same values). ``q``, ``qd`` as :meth:`task_terms_floats` takes them; the
        others tuples of three floats (``reflected``: three rows).
        """
        _, _, (t1, t2, x), (v0, v1, v2) = _state(q, qd)
        status, _, tau, xdot, error, force, pose = platform_kernels.rehab_task_law(
            self._kernel_params, reflected, t1, t2, x, v0, v1, v2, rp, rv, ra, kp, kv, ki, s, with_integral
        )
        if status != kernels.OK:
            return None
        return tau, xdot, error, force, pose

    def task_law_runner(
        self, reflected: FloatRows, kp: tuple[float, float, float], kv: tuple[float, float, float],
        ki: tuple[float, float, float], with_integral: bool,
    ) -> Callable[..., tuple[Sequence[float], ...] | None]:
        """:meth:`task_law_floats` with its constants bound, on the joint state as six finite floats:
        ``run(t1, t2, x, v0, v1, v2, rp, rv, ra, s)`` (``q``, ``qd``, then the reference and the integral, three
        floats each) returns ``(tau, X_dot, E, F, X)`` (sequences of three floats) or None, as :meth:`task_law_floats`
        returns them for ``q``, ``qd`` as arrays (the caller has checked the floats' finiteness, which
        :meth:`task_law_floats` checks on its arrays): the same call of :func:`plant.platform_kernels.rehab_task_law`,
        the same bits. Compiled, through :func:`plant.platform_kernels.rehab_task_law_into` (its constants an array
        made here, its results an array of the runner's own: a runner is for one caller at a time).
        """
        prm = self._kernel_params
        if not platform_kernels.COMPILED:
            law = platform_kernels.rehab_task_law

            def run_tuples(t1: float, t2: float, x: float, v0: float, v1: float, v2: float, rp: Sequence[float],
                           rv: Sequence[float], ra: Sequence[float], s: Sequence[float]) -> tuple[Sequence[float], ...] | None:  # fmt: skip
                status, _, tau, xdot, error, force, pose = law(
                    prm, reflected, t1, t2, x, v0, v1, v2, tuple(rp), tuple(rv), tuple(ra), kp, kv, ki, tuple(s),
                    with_integral,
                )  # fmt: skip
                return None if status != kernels.OK else (tau, xdot, error, force, pose)

            return run_tuples
        const = np.array(prm + tuple(v for row in reflected for v in row) + tuple(kp) + tuple(kv) + tuple(ki), dtype=float)
        if const.shape != (platform_kernels.REHAB_TASK_LAW_CONSTANTS,):
            raise ValueError(f"task_law_runner: {const.shape[0]} constants, rehab_task_law_into takes "
                             f"{platform_kernels.REHAB_TASK_LAW_CONSTANTS}")  # fmt: skip
        out = np.zeros(platform_kernels.REHAB_TASK_LAW_RESULTS)
        into = platform_kernels.rehab_task_law_into
        ok = kernels.OK

        def run(t1: float, t2: float, x: float, v0: float, v1: float, v2: float, rp: Sequence[float],
                rv: Sequence[float], ra: Sequence[float], s: Sequence[float]) -> tuple[Sequence[float], ...] | None:  # fmt: skip
            if into(const, t1, t2, x, v0, v1, v2, *rp, *rv, *ra, *s, with_integral, out) != ok:
                return None
            r = out.tolist()
            return r[1:4], r[4:7], r[7:10], r[10:13], r[13:16]

        return run

    def _task_terms_floats_separately(
        self, qv: Vector, qdv: Vector
    ) -> tuple[FloatRows, tuple[float, float, float], FloatRows, tuple[float, float, float], tuple[float, float, float]]:
        """:meth:`task_terms_floats` by the float methods one after the other (they raise a failed check's error)."""
        t1, t2, x = qv.tolist()
        v0, v1, v2 = qdv.tolist()
        pose = self._pose_floats(t1, t2, x, full=False)
        mass, cor, grav, r = self._reduce_kernel(pose, v0, v1, v2)
        jac: FloatRows = ((0.0, 0.0, 1.0), (r[0], r[1], r[2]), (r[3], r[4], r[5]))
        platform = pose.q_full
        self._memo = (qv.tobytes(), qdv.tobytes(), (mass, cor, grav, jac, platform))
        (d00, d01, d02), (d10, d11, d12), (d20, d21, d22) = self._jacobian_dot_at(pose, qdv).tolist()
        jd_qd = (d00 * v0 + d01 * v1 + d02 * v2, d10 * v0 + d11 * v1 + d12 * v2, d20 * v0 + d21 * v1 + d22 * v2)
        return mass, (cor[0] + grav[0], cor[1] + grav[1], cor[2] + grav[2]), jac, platform, jd_qd

    def mass_and_bias_floats(self, q: Sequence[float], qd: Sequence[float]) -> tuple[FloatRows, tuple[float, ...]]:
        """``M(q)`` and ``c(q, qd) + g(q)`` on Python floats (:meth:`Plant.mass_and_bias_floats`), no validation.

        The arithmetic of :meth:`dynamics_terms` without its arrays: the fixed-step loop of a co-simulation
        calls this at every stage of every plant step (twice per 100 us tick with the midpoint rule). It is
        :func:`plant.kernels.rehab_mass_and_bias` (compiled by numba where it can); where that reports a
        failed check, the same kernels are run one by one to raise the exception of that check.

        Raises
        ------
        WorkspaceError, SingularityError
            ``q`` is not a regular configuration (as :meth:`dynamics_terms`).
        """
        t1, t2, x = q
        t1d, t2d, xd = qd
        status, m, bias = kernels.rehab_mass_and_bias(
            self._kernel_params, float(t1), float(t2), float(x), float(t1d), float(t2d), float(xd)
        )
        if status != kernels.OK:
            mass, cor, grav, _ = self._reduce_actuated_floats(self._pose_floats(t1, t2, x, full=False), t1d, t2d, xd)
            return mass, (cor[0] + grav[0], cor[1] + grav[1], cor[2] + grav[2])  # only reached if nothing raised
        return ((m[0], m[1], m[2]), (m[1], m[3], m[4]), (m[2], m[4], m[5])), bias

    def coupled_midpoint_kernel(self) -> tuple[Any, tuple[float, ...]] | None:
        """The compiled plant step of :class:`hil.cosim.CoSimulation` for this platform: ``(step, params)``.

        ``step`` is :func:`plant.kernels.rehab_midpoint_step`, called as ``step(params, coupling_params, x, u,
        dt)`` (see there); ``params`` the platform's parameter tuple. A plant that offers this method lets
        ``hil.cosim.CoupledPlant`` run whole midpoint steps in one call (docs/cosim.md, "Compiled plant step").
        ``None`` for a subclass that overrides :meth:`mass_and_bias_floats`: the kernel would not see it.
        """
        if type(self).mass_and_bias_floats is not RehabPlatform.mass_and_bias_floats:
            return None
        return kernels.rehab_midpoint_step, self._kernel_params

    def task_space_dynamics(self, q: Vector, qd: Vector) -> DynamicsTerms:
        """The seed's platform-space model ``M_bar X_ddot + V_bar X_dot + G_bar = F`` (eq. 63-64).

        Parameters
        ----------
        q, qd : array_like, shape (3,)
            Joints (rad, rad, m) and rates; the platform state is ``X = FK(q)``, ``X_dot = J q_dot``.

        Returns
        -------
        DynamicsTerms
            ``mass`` is ``M_bar`` (kg), ``coriolis`` is ``V_bar X_dot`` with the rods' centrifugal term (N),
            ``gravity`` is the gravity part of ``G_bar`` (N), all in platform coordinates, and ``jacobian``
            is ``J = dX/dq``. ``F`` is the force on the platform that the actuators' efforts ``tau = J^T F``
            are equivalent to.

        Raises
        ------
        SingularityError
            Also at a serial singularity, where the platform coordinates cannot serve as independent
            coordinates (``J_e`` of eq. 40 loses rank).

        Notes
        -----
        The same reduction as :meth:`dynamics_terms` with ``q# = (x_p, y_p, z_p)``, the seed's choice (eq.
        33-34). It equals ``M_bar = J^-T M J^-1``, ``c_bar = J^-T (c - M J^-1 J_dot q_dot)``,
        ``g_bar = J^-T g`` of the actuator-space model.
        """
        qv, qdv = _vector(q, "q"), _vector(qd, "qd")
        pose = self._pose(qv)
        self._check_serial(pose)
        jac = -_solve(self._jx(pose), self._jtheta(pose), "J_x (eq. 17)")
        mass, coriolis, gravity, _ = self._reduce(pose, jac @ qdv, "task")
        return DynamicsTerms(mass, coriolis, gravity, jac, np.array(pose.q_full[:3]))

    def mass_matrix(self, q: Vector) -> Matrix:
        """Symmetric positive-definite ``M(q)`` in actuator space (see the class Notes), shape (3, 3)."""
        return np.array(self._memoised_terms(_vector(q, "q"), None)[0])

    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """Coriolis and centrifugal efforts ``c(q, qd)`` (N m, N m, N)."""
        return self.dynamics_terms(q, qd).coriolis

    def gravity(self, q: Vector) -> Vector:
        """Gravity efforts ``g(q) = dV/dq`` (N m, N m, N).

        The value of :meth:`dynamics_terms`: the memo's when it holds this ``q``, else one call of
        :func:`plant.platform_kernels.rehab_gravity` (the same kernels on the same floats as
        :meth:`_memoised_terms`, which leaves the memo as it was); where a check fails there, or on a subclass
        that overrides :meth:`_memoised_terms`, :meth:`_pose_floats` or :meth:`_reduce_actuated_floats`, through
        :meth:`_memoised_terms` (which raises that check's error).
        """
        qv = _vector(q, "q")
        memo = self._memo
        if self._gravity_kernel and (memo is None or memo[0] != qv.tobytes()):
            t1, t2, x = qv.tolist()
            status, grav = platform_kernels.rehab_gravity(self._kernel_params, t1, t2, x)
            if status == kernels.OK:
                return np.array(grav)
        return np.array(self._memoised_terms(qv, None)[2])

    def potential_energy(self, q: Vector) -> float:
        """Gravitational potential energy (J), eq. 50, zero with every body at the height of ``O`` (``z = 0``).

        ``V = -g (2 m_1 h_1 + m_1 l_1g (sin theta_1 + sin theta_2) + m_2 (z_1 + z_2) + m_3 z_3 + m_p z_p)``.
        """
        prm = self._p
        pose = self._pose(_vector(q, "q"))
        qf = pose.q_full
        heights = (
            prm.m1_kg * (2.0 * prm.h1_m + prm.l1g_m * (pose.s1 + pose.s2))
            + prm.m2_kg * (qf[6] + qf[8])
            + prm.m3_kg * qf[10]
            + prm.mp_kg * qf[2]
        )
        return -prm.g_m_s2 * float(heights)

    def forward_dynamics(self, q: Vector, qd: Vector, tau: Vector, f_ext: Vector | None = None) -> Vector:
        """Joint accelerations ``M^-1 (tau + J^T f_ext - c - g)`` (rad/s^2, rad/s^2, m/s^2), one evaluation."""
        terms = self.dynamics_terms(q, qd)
        rhs = _vector(tau, "tau") - terms.coriolis - terms.gravity
        if f_ext is not None:
            rhs = rhs + terms.jacobian.T @ _vector(f_ext, "f_ext")
        return _solve(terms.mass, rhs, "M")

    def inverse_dynamics(self, q: Vector, qd: Vector, qdd: Vector, f_ext: Vector | None = None) -> Vector:
        """Actuator efforts ``M qdd + c + g - J^T f_ext`` (N m, N m, N), one evaluation."""
        terms = self.dynamics_terms(q, qd)
        tau = terms.mass @ _vector(qdd, "qdd") + terms.coriolis + terms.gravity
        if f_ext is not None:
            tau = tau - terms.jacobian.T @ _vector(f_ext, "f_ext")
        return tau


def make_plant(**overrides: Any) -> RehabPlatform:
    """Build the platform from the shipped parameters with ``overrides`` (names of :class:`RehabParameters`).

    Raises
    ------
    TypeError
        An override names no parameter.
    ValueError
        An override is out of range.
    """
    return RehabPlatform(replace(RehabParameters(), **overrides))
