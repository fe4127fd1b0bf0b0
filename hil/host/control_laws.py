"""The seeds' control laws for the host, on the host's own copy of the robot model.

No canopen, no clock: each law is a small class with explicit state and a fixed period, fed one sample at a
time by the cyclic loop (:mod:`hil.host.controller`) or by an offline simulation (``hil.reproduce``)::

    law.reset()
    tau = law.update(t_s, q, qd, reference)      # every period_s

``q``, ``qd`` are the measured actuated joints (rad or m, and their rates), ``reference`` a
:class:`hil.host.trajectories.Reference` in the law's :attr:`space` (``"task"``: end-effector coordinates;
``"joint"``: actuated joints). The result is the vector of joint efforts (N m or N) when ``law.output`` is
``"torque"``, motor terminal voltages (V) for seed 002's voltage-driven motors when it is ``"voltage"``.

The model a law holds is a :class:`plant.Plant`, usually a perturbed copy of the simulated robot
(:func:`perturbed_plant`: masses, lengths), optionally with the friction the host believes in
(:class:`JointFriction`), so a scenario can test robustness.

The laws (docs/control-laws.md gives the equations and the seeds' gains):

- seed 003, sec. 3.3-3.4: :class:`ComputedTorqueIntegral` (eq. 79-81 with the integral term, gains eq. 96-99)
  and :class:`ImpedanceControl` (eq. 84, gains eq. 100) with its force bound :func:`force_bound` (eq. 95),
  both in the platform coordinates of eq. 63;
- seed 000, sec. III.D: :class:`PdComputedTorque` (eq. 65-69, ``Kp = 100``, ``Kd = 20``);
- seed 002, sec. 2.5-2.6 and 3.4-3.5: the left inverse :class:`LeftInverse` (eq. 3.13-3.17) with PD and
  filtered derivative (:class:`LeftInversePd`, eq. 3.24-3.26) or VS-MRAC (:class:`LeftInverseVsMrac`,
  Table 1 and eq. 3.23), and without controller (:class:`LeftInverseOpenLoop`, simulation 02). Their
  building blocks :class:`PdFilteredDerivative` and :class:`VsMrac` also run batched over leading axes
  (shape ``(runs, 3)``), which the vectorised offline reproduction uses.

The laws are numpy, except where a cyclic host pays for it every millisecond: the task-space laws evaluate a
model without task-space dynamics of its own (``hil.cosim.CoupledPlant``, the rotors on the joints) on Python
floats, from one evaluation of the plant's terms and its ``jacobian_dot`` (one pass,
``RehabPlatform.task_terms_floats``, where the plant offers it: the same bits; with the rotors' inertia added,
the terms and the law's arithmetic in one compiled call, ``RehabPlatform.task_law_floats``) (``fast=True``, the default; equal
to the numpy evaluation through :func:`task_space_terms` to rounding, ``fast=False`` gives the latter), and
:class:`PdComputedTorque` forms its ``u`` on floats and hands it to ``CoupledPlant.inverse_dynamics_floats`` where
the model is one (the plant's compiled ``M`` and ``c + g``; the same bits).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant import platform_kernels
from plant.base import Plant, SingularityError
from plant.rrr_arm import VoltageMotor

from .trajectories import Reference, Space

__all__ = [
    "SEED000_KD_1_S",
    "SEED000_KP_1_S2",
    "SEED002_PD",
    "SEED003_EQ96",
    "SEED003_EQ98",
    "SEED003_EQ99",
    "SEED003_IMPEDANCE",
    "VS_MRAC_64",
    "VS_MRAC_PRINTED",
    "ComputedTorqueIntegral",
    "ControlLaw",
    "CtGains",
    "ImpedanceControl",
    "ImpedanceGains",
    "JointFriction",
    "LeftInverse",
    "LeftInverseOpenLoop",
    "LeftInversePd",
    "LeftInverseVsMrac",
    "Output",
    "PdComputedTorque",
    "PdFilteredDerivative",
    "PdGains",
    "TaskSample",
    "TaskTerms",
    "VsMrac",
    "VsMracDesign",
    "amplitude_for_force",
    "force_bound",
    "pd_computed_torque",
    "perturbed",
    "perturbed_plant",
    "task_space_terms",
]

Array = NDArray[np.float64]
Output = Literal["torque", "voltage"]


class ControlLaw(Protocol):
    """What the cyclic loop needs from a control law."""

    #: sampling period (s): the law assumes it is called once per period
    period_s: float
    #: number of actuated joints it drives
    n_joints: int
    #: coordinates of the reference it expects
    space: Space
    #: what :meth:`update` returns: joint efforts or motor voltages
    output: Output

    def reset(self) -> None:
        """Back to the initial state (integrators, filters, adaptive parameters)."""
        ...

    def update(self, t_s: float, q: Array, qd: Array, reference: Reference, /) -> Array:
        """One sample: the efforts (or voltages) to hold over the next period."""
        ...


def _check_period(period_s: float) -> float:
    if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0.0):
        raise ValueError(f"period_s must be finite and > 0, got {period_s!r}")
    return float(period_s)


def _gain_vector(values: ArrayLike, n: int, name: str, *, positive: bool = False) -> Array:
    v = np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(v)) or np.any(v < 0.0) or (positive and np.any(v <= 0.0)):
        raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'} and finite per axis, got {values!r}")
    return v


class _ReadOnlyArray:
    """An array attribute stored as a read-only copy, for a value that a hot path takes as Python numbers.

    Assigning converts to ``dtype`` (None: numpy's own) and copies, makes the copy read-only and sets the
    instance's attribute ``drops`` (where the numbers taken from it are kept) to None, so that they are taken
    again; None is stored as it is. Changing the array in place raises numpy's ``ValueError`` instead of leaving
    the hot path on the old numbers.
    """

    def __init__(self, dtype: Any, *, drops: str) -> None:
        self.dtype = dtype
        self.drops = drops

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = "_" + name

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        return self if obj is None else getattr(obj, self.name)

    def __set__(self, obj: Any, value: ArrayLike | None) -> None:
        if value is not None:
            value = np.array(value, dtype=self.dtype)
            value.flags.writeable = False
        setattr(obj, self.name, value)
        setattr(obj, self.drops, None)


# -- the host's model ---------------------------------------------------------------------------------------

_MASS_SUFFIXES = ("_kg", "_kg_m2")


def _is_mass_field(name: str) -> bool:
    return name.endswith(_MASS_SUFFIXES)


def perturbed(params: Any, *, masses: float = 1.0, **scales: float | Sequence[float]) -> Any:
    """A copy of a plant's parameter dataclass with quantities scaled: the host's belief about the robot.

    Parameters
    ----------
    params : dataclass instance
        ``plant.rehab_platform.RehabParameters``, ``plant.delta_robot.DeltaParameters``,
        ``plant.rrr_arm.RrrParameters`` or any frozen dataclass of floats (and tuples of floats).
    masses : float
        Factor on every mass and inertia (the fields whose names end in ``_kg`` or ``_kg_m2``, payload
        included): all bodies heavier or lighter by the same factor.
    **scales : float or sequence of float
        Factor on one named field (``l1_m=1.02``); for a tuple field one factor for all entries or one per
        entry. Applied after ``masses`` (the two multiply on a mass field named here).

    Returns
    -------
    dataclass instance
        Of the same class, built with :func:`dataclasses.replace` (its validation runs).

    Raises
    ------
    TypeError
        ``params`` is not a dataclass instance, or a name is not one of its fields.
    ValueError
        A factor is not finite and positive, or a named field is not a float or a tuple of floats (signs,
        flags and names cannot be scaled), or the scaled values fail the dataclass's own checks.
    """
    if not dataclasses.is_dataclass(params) or isinstance(params, type):
        raise TypeError(f"perturbed: params must be a dataclass instance, got {type(params).__name__}")
    names = [f.name for f in dataclasses.fields(params)]
    unknown = sorted(set(scales) - set(names))
    if unknown:
        raise TypeError(f"perturbed: {type(params).__name__} has no fields {unknown}; fields: {names}")
    factors: dict[str, Array] = {}
    if masses != 1.0:
        for name in names:
            if _is_mass_field(name):
                factors[name] = np.asarray(masses, dtype=float)
    for name, scale in scales.items():
        factor = np.asarray(scale, dtype=float)
        factors[name] = factors[name] * factor if name in factors else factor
    changes: dict[str, Any] = {}
    for name, factor in factors.items():
        if not (np.all(np.isfinite(factor)) and np.all(factor > 0.0)):
            raise ValueError(f"perturbed: the factor on {name} must be finite and > 0, got {factor.tolist()!r}")
        value = getattr(params, name)
        if isinstance(value, float):
            if factor.ndim:
                raise ValueError(f"perturbed: {name} is a scalar; give one factor, got {factor.tolist()!r}")
            changes[name] = value * float(factor)
        elif isinstance(value, tuple) and value and all(isinstance(v, float) for v in value):
            f = np.broadcast_to(factor, (len(value),)) if factor.ndim <= 1 else factor
            if f.shape != (len(value),):
                raise ValueError(f"perturbed: {name} has {len(value)} entries, got factors {factor.tolist()!r}")
            changes[name] = tuple(float(v) * float(s) for v, s in zip(value, f))
        else:
            raise ValueError(f"perturbed: {name} = {value!r} is not a float or a tuple of floats, it cannot be scaled")
    return dataclasses.replace(params, **changes)


def perturbed_plant(plant: Plant, *, masses: float = 1.0, **scales: float | Sequence[float]) -> Plant:
    """The same kind of plant built from :func:`perturbed` parameters (``type(plant)(new_params)``).

    Works for the plants whose constructor takes their parameter dataclass first and exposes it as
    ``plant.params`` (``RehabPlatform``, ``DeltaRobot``, ``RrrArm``). With no factors the plant is rebuilt
    unchanged (an independent copy).

    Raises
    ------
    TypeError
        The plant has no ``params`` dataclass.
    """
    params = getattr(plant, "params", None)
    if params is None or not dataclasses.is_dataclass(params):
        raise TypeError(f"perturbed_plant: {type(plant).__name__} exposes no parameter dataclass as .params")
    return type(plant)(perturbed(params, masses=masses, **scales))  # type: ignore[call-arg]


@dataclass(frozen=True)
class JointFriction:
    """Joint friction the host believes in and compensates: ``tau_f = F_v qd + F_c sign(qd)``.

    Parameters
    ----------
    viscous : sequence of float
        ``F_v`` per joint (N m s/rad or N s/m).
    coulomb : sequence of float
        ``F_c`` per joint (N m or N); ``sign(0) = 0``.
    """

    viscous: tuple[float, ...]
    coulomb: tuple[float, ...]

    def __post_init__(self) -> None:
        v = np.asarray(self.viscous, dtype=float)
        c = np.asarray(self.coulomb, dtype=float)
        if v.ndim != 1 or v.shape != c.shape or not (np.all(np.isfinite(v)) and np.all(np.isfinite(c))):
            raise ValueError(f"JointFriction: viscous and coulomb must be equal-length vectors, got {self!r}")
        object.__setattr__(self, "viscous", tuple(float(x) for x in v))
        object.__setattr__(self, "coulomb", tuple(float(x) for x in c))

    def torque(self, qd: ArrayLike) -> Array:
        """``F_v qd + F_c sign(qd)``."""
        qdv = np.asarray(qd, dtype=float)
        return np.asarray(self.viscous) * qdv + np.asarray(self.coulomb) * np.sign(qdv)

    def torque_floats(self, qd: Sequence[float]) -> list[float]:
        """:meth:`torque` on Python floats, bit for bit."""
        return [v * x + c * sign_float(x) for v, c, x in zip(self.viscous, self.coulomb, qd)]


def sign_float(x: float) -> float:
    """``numpy.sign`` of one float: -1.0, 0.0 (for either zero) or 1.0, NaN for NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x if x != x else 0.0


def _friction(friction: JointFriction | None, n: int) -> JointFriction | None:
    if friction is not None and len(friction.viscous) != n:
        raise ValueError(f"friction has {len(friction.viscous)} joints, the model {n}")
    return friction


# -- seed 003: task-space laws --------------------------------------------------------------------------------


class TaskTerms(NamedTuple):
    """The model in task coordinates at one state: ``M_bar X_ddot + c_bar + g_bar = F``, ``tau = J^T F``."""

    mass: Array
    coriolis: Array
    gravity: Array
    jacobian: Array
    position: Array


def task_space_terms(model: Plant, q: ArrayLike, qd: ArrayLike) -> TaskTerms:
    """``M_bar``, ``c_bar``, ``g_bar``, ``J`` and ``X = FK(q)`` of a model at ``(q, qd)``.

    A model whose class has ``task_space_dynamics(q, qd)`` (the rehabilitation platform, seed eq. 63) is asked
    for it; for any other :class:`plant.Plant` (square ``J``), a wrapper such as ``hil.cosim.CoupledPlant``
    included, the terms follow from the joint-space model::

        M_bar = J^-T M J^-1,   c_bar = J^-T (c - M J^-1 Jd qd),   g_bar = J^-T g
    """
    # Looked up on the class: a wrapper that forwards unknown attributes to a base plant (hil.cosim's
    # CoupledPlant, which adds the rotors' inertia) must not answer with the base plant's own terms.
    if callable(getattr(type(model), "task_space_dynamics", None)):
        terms = model.task_space_dynamics(q, qd)  # type: ignore[attr-defined]
        return TaskTerms(terms.mass, terms.coriolis, terms.gravity, terms.jacobian, terms.platform_m)
    qv, qdv = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    jac = np.asarray(model.jacobian(qv), dtype=float)
    m = model.mass_matrix(qv)
    j_inv = np.linalg.inv(jac)
    j_inv_t = j_inv.T
    jd_qd = np.asarray(model.jacobian_dot(qv, qdv), dtype=float) @ qdv
    mass = j_inv_t @ m @ j_inv
    coriolis = j_inv_t @ (model.coriolis(qv, qdv) - m @ (j_inv @ jd_qd))
    gravity = j_inv_t @ model.gravity(qv)
    return TaskTerms(mass, coriolis, gravity, jac, np.asarray(model.forward_kinematics(qv), dtype=float))


class TaskSample(NamedTuple):
    """What a task-space law computed in its last update (for records and reports)."""

    position: Array  # X = FK(q) (m)
    velocity: Array  # X_dot = J q_dot (m/s)
    error: Array  # X_d - X (m)
    force: Array  # F on the platform (N)


@dataclass(frozen=True)
class CtGains:
    """Diagonal gains of seed 003's computed torque in platform coordinates (per axis x, y, z).

    ``kp`` in 1/s^2, ``kv`` in 1/s, ``ki`` in 1/s^3: the law imposes ``E_ddot + Kv E_dot + Kp E + Ki int E = 0``
    (seed eq. 97, eq. 81 with the integral term).
    """

    kp: tuple[float, float, float]
    kv: tuple[float, float, float]
    ki: tuple[float, float, float] = (5.0, 5.0, 5.0)


#: Seed 003 eq. 96 with the integral gain ``Ki = 5`` of sec. 3.4.1.
SEED003_EQ96 = CtGains(kp=(0.0, 10.0, 0.0), kv=(10.0, 10.0, 10.0))
#: Seed 003 eq. 98 (the new Kp, Kv of eq. 96 kept).
SEED003_EQ98 = CtGains(kp=(30.0, 130.0, 30.0), kv=(10.0, 10.0, 10.0))
#: Seed 003 eq. 99 (the new Kv, Kp of eq. 98 kept: "repetiu-se a simulação anterior").
SEED003_EQ99 = CtGains(kp=(30.0, 130.0, 30.0), kv=(10.0, 10.0, 40.0))


@dataclass(frozen=True)
class ImpedanceGains:
    """Diagonal stiffness and damping per unit mass of seed 003's impedance law (per axis x, y, z).

    ``kp`` in 1/s^2, ``kv`` in 1/s: ``X_ddot + Kv (X_dot - X_d_dot) + Kp (X - X_d) = M_bar^-1 F_dist`` (eq. 85).
    """

    kp: tuple[float, float, float]
    kv: tuple[float, float, float]

    def scaled(self, factor: float, axes: Sequence[int] = (1,)) -> ImpedanceGains:
        """Both gains of ``axes`` multiplied by ``factor`` (the seed doubles and quadruples y's, Figures 24-25)."""
        kp, kv = list(self.kp), list(self.kv)
        for axis in axes:
            kp[axis] *= factor
            kv[axis] *= factor
        return ImpedanceGains(tuple(kp), tuple(kv))  # type: ignore[arg-type]


#: Seed 003 eq. 100 (with ``X_d = X_i = (0, 0, 0.552)``).
SEED003_IMPEDANCE = ImpedanceGains(kp=(0.0, 10.0, 0.0), kv=(10.0, 10.0, 10.0))


def force_bound(m_yy_kg: float, amplitude_m: float, omega_rad_s: float, kp: float, kv: float) -> float:
    """Seed 003 eq. 95: ``F_y_max = M_yy A sqrt((Kv_y omega)^2 + (Kp_y - omega^2)^2)`` (N).

    Notes
    -----
    With ``y = A cos(omega t)`` imposed and the impedance law ``M (y_ddot + Kv y_dot + Kp y) = F_y``, the force
    is ``M A ((Kp - omega^2) cos - Kv omega sin)``, whose amplitude this is. The seed prints the square root
    of ``K_vy omega^2 + K_py - omega^2``; the squares it lost in typesetting follow from its eq. 94.
    """
    return m_yy_kg * amplitude_m * math.hypot(kv * omega_rad_s, kp - omega_rad_s**2)


def amplitude_for_force(m_yy_kg: float, force_n: float, omega_rad_s: float, kp: float, kv: float) -> float:
    """Inverse of :func:`force_bound`: the amplitude (m) for which eq. 95 gives ``force_n``."""
    return force_n / force_bound(m_yy_kg, 1.0, omega_rad_s, kp, kv)


# The task-space laws on Python floats. On 3 x 3 matrices and 3-vectors numpy's overhead per call (about 1 us)
# costs several times the arithmetic, and the generic path of task_space_terms asks the model for M, c, g, J
# and X one by one (the platform evaluates its pose, or its whole dynamics, for each). The float path asks the
# model once for the terms it offers together, and rearranges the law so that no task-space matrix is formed:
#
#     F = M_bar u + c_bar + g_bar = J^-T (M J^-1 (u - Jd qd) + c + g),    tau = J^T F = M J^-1 (u - Jd qd) + c + g
#
# the same equations; the results differ from the numpy path's by rounding (tests/unit/host hold them to
# 1e-12 of the efforts' scale). The arithmetic is plant.platform_kernels.task_space_effort (its Python function
# here); on the platform with its rotors (CoupledPlant on RehabPlatform) the terms and that arithmetic run as one
# compiled call, RehabPlatform.task_law_floats (the same bits: tests/unit/host/test_s9host_task_law.py).


class _TaskTermsFloats:
    """``M``, ``c + g``, ``J``, ``X`` and ``Jd qd`` of a joint-space host model, as Python floats.

    From one evaluation of the rigid-body plant where it offers its terms together (``dynamics_terms`` with
    ``jacobian`` and ``platform_m``, as ``plant.rehab_platform.RehabPlatform`` does), plus ``jacobian_dot``;
    otherwise from the model's own ``mass_matrix``, ``coriolis``, ``gravity``, ``jacobian`` and
    ``forward_kinematics``, the calls of :func:`task_space_terms`. A model that carries the rotors
    (``hil.cosim.CoupledPlant``, recognised by ``base_plant`` and ``reflected_inertia``) is the equation it
    documents, ``(M + J_r) qdd + c + g + D qd = tau``: its base plant's terms with ``J_r`` added to ``M``
    (``c`` and ``g`` are the base plant's; ``D`` is not in ``c``, as :func:`task_space_terms` has it).
    """

    def __init__(self, model: Plant) -> None:
        self.model = model
        base = getattr(model, "base_plant", None)
        reflected = getattr(model, "reflected_inertia", None)
        self._reflected: list[list[float]] | None = None
        target: Any = model
        if base is not None and reflected is not None:
            self._reflected = np.asarray(reflected, dtype=float).tolist()
            target = base
        # On the class, as task_space_terms looks: a wrapper that forwards unknown attributes to a plant must
        # not answer with that plant's terms.
        self._together: Any = target.dynamics_terms if callable(getattr(type(target), "dynamics_terms", None)) else None
        # All five in one pass over the pose where the plant offers it (RehabPlatform.task_terms_floats: the bits
        # of its dynamics_terms and jacobian_dot), unless a subclass overrides one of those two without it. (A
        # rotors' wrapper forwards jacobian_dot to its plant, as hil.cosim.CoupledPlant does.)
        self._one_pass: Any = None
        #: ``RehabPlatform.task_law_floats`` of the plant, where the law may use it (with :attr:`reflected_rows`).
        self.law_pass: Any = None
        #: ``RehabPlatform.task_law_runner``, set with :attr:`law_pass` (:meth:`ComputedTorqueIntegral.update_floats`).
        self.law_runner: Any = None
        self.reflected_rows: tuple[tuple[float, ...], ...] = ()
        cls = type(target)
        owner = next((c for c in cls.__mro__ if "task_terms_floats" in vars(c)), None)
        if owner is not None and all(
            getattr(cls, name, None) is getattr(owner, name, None) for name in ("dynamics_terms", "jacobian_dot")
        ):
            self._one_pass = target.task_terms_floats
            # With the rotors' inertia to add, the plant's terms and the law's arithmetic in one compiled pass too
            # (RehabPlatform.task_law_floats; law_pass), unless a subclass overrides the terms or that method.
            law_owner = next((c for c in cls.__mro__ if "task_law_floats" in vars(c)), None)
            if self._reflected is not None and law_owner is owner:
                self.law_pass = target.task_law_floats
                self.reflected_rows = tuple(tuple(row) for row in self._reflected)
                # The same pass on the joint state as floats (a host's loop has them as floats), where the class
                # that defines task_law_floats defines it too.
                if "task_law_runner" in vars(law_owner):
                    self.law_runner = target.task_law_runner
            home = getattr(target, "home_configuration", None)
            if callable(home):
                # Its compiled pass loaded now (from numba's cache, some milliseconds), not in a host's first cycle,
                # where a real-time host would miss SYNC slots: one evaluation at the plant's home, not used.
                home_q = np.asarray(home(), dtype=float)
                self._one_pass(home_q, np.zeros(3))
                if self.law_pass is not None:
                    z = (0.0, 0.0, 0.0)
                    self.law_pass(home_q, np.zeros(3), self.reflected_rows, z, z, z, z, z, z, z, True)
                    if self.law_runner is not None:  # and its array form (a runner of its own, not used)
                        self.law_runner(self.reflected_rows, z, z, z, True)(*home_q.tolist(), 0.0, 0.0, 0.0, z, z, z, z)

    def terms(self, q: Array, qd: Array) -> tuple[list[list[float]], list[float], list[list[float]], list[float]]:
        """``(M, c + g, J, X)``: rows of ``M`` and ``J``, the vectors ``c + g`` and ``X``."""
        together = self._together
        if together is not None:
            t = together(q, qd)
            jac = getattr(t, "jacobian", None)
            pose = getattr(t, "platform_m", None)
            if jac is not None and pose is not None:
                mass = np.asarray(t[0], dtype=float).tolist()
                bias = [c + g for c, g in zip(np.asarray(t[1], dtype=float).tolist(), np.asarray(t[2], dtype=float).tolist())]
                if self._reflected is not None:
                    mass = [[m + r for m, r in zip(row, extra)] for row, extra in zip(mass, self._reflected)]
                return mass, bias, np.asarray(jac, dtype=float).tolist(), np.asarray(pose, dtype=float).tolist()
            self._together = None  # the terms come without J and X: ask for each, as task_space_terms does
        model = self.model
        mass = np.asarray(model.mass_matrix(q), dtype=float).tolist()
        coriolis = np.asarray(model.coriolis(q, qd), dtype=float).tolist()
        gravity = np.asarray(model.gravity(q), dtype=float).tolist()
        jac = np.asarray(model.jacobian(q), dtype=float).tolist()
        pose = np.asarray(model.forward_kinematics(q), dtype=float).tolist()
        return mass, [c + g for c, g in zip(coriolis, gravity)], jac, pose

    def all_terms(self, q: Array, qd: Array) -> tuple[Any, Sequence[float], Any, Sequence[float], Sequence[float]]:
        """``(M, c + g, J, X, Jd qd)``: :meth:`terms` and :meth:`jd_qd`, in one pass where the plant offers it."""
        one_pass = self._one_pass
        if one_pass is None:
            mass, bias, jac, pose = self.terms(q, qd)
            return mass, bias, jac, pose, self.jd_qd(q, qd, qd.tolist())
        mass, bias, jac, pose, jd_qd = one_pass(q, qd)
        reflected = self._reflected
        if reflected is not None:  # M + J_r, every entry (as numpy's sum)
            mass = _add_rows3(mass, reflected)
        return mass, bias, jac, pose, jd_qd

    def jd_qd(self, q: Array, qd: Array, qd_floats: Sequence[float]) -> list[float]:
        """``Jd(q, qd) qd``."""
        jd = np.asarray(self.model.jacobian_dot(q, qd), dtype=float).tolist()
        v0, v1, v2 = qd_floats
        return [r0 * v0 + r1 * v1 + r2 * v2 for r0, r1, r2 in jd]


_F64 = np.dtype(np.float64)
_ZERO3 = (0.0, 0.0, 0.0)
# The float path's arithmetic on terms of any model (lists or tuples): the kernel's Python function, whose compiled
# form rehab_task_law runs (the same bits).
_task_space_effort = getattr(platform_kernels.task_space_effort, "py_func", platform_kernels.task_space_effort)
_add_rows3 = getattr(platform_kernels.add_rows3, "py_func", platform_kernels.add_rows3)


def _floats(values: Any) -> list[float]:
    # ``dtype is`` costs a third of ``dtype ==``; a float64 dtype that is another object takes the asarray branch,
    # which returns the array itself.
    return values.tolist() if type(values) is np.ndarray and values.dtype is _F64 else np.asarray(values, dtype=float).tolist()


class _TaskSpaceLaw:
    space: Space = "task"
    output: Output = "torque"
    # Gains per axis: read-only arrays whose floats the float path takes once per assignment (_gain_floats).
    kp = _ReadOnlyArray(float, drops="_gain_floats")
    kv = _ReadOnlyArray(float, drops="_gain_floats")
    _gain_floats: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...] | None] | None = None

    def __init__(
        self, model: Plant, kp: ArrayLike, kv: ArrayLike, *, period_s: float, friction: JointFriction | None, fast: bool
    ) -> None:
        self.model = model
        self.n_joints = int(model.n_joints)
        self.period_s = _check_period(period_s)
        self.kp = _gain_vector(kp, self.n_joints, "kp")
        self.kv = _gain_vector(kv, self.n_joints, "kv")
        self.friction = _friction(friction, self.n_joints)
        self._last: TaskSample | None = None
        self._last_floats: tuple[list[float], ...] | None = None
        # The float path serves the generic branch of task_space_terms (a model without task_space_dynamics of
        # its own, such as hil.cosim.CoupledPlant); a model's own task-space dynamics are used as they are.
        own = callable(getattr(type(model), "task_space_dynamics", None))
        self._floats = _TaskTermsFloats(model) if fast and self.n_joints == 3 and not own else None

    @property
    def fast(self) -> bool:
        """Whether :meth:`update` runs on Python floats (see the module's notes on the float path)."""
        return self._floats is not None

    @property
    def last(self) -> TaskSample | None:
        """``X``, ``X_dot``, ``E`` and ``F`` of the last update; None before the first and after :meth:`reset`."""
        if self._last is None and self._last_floats is not None:
            self._last = TaskSample(*(np.array(v) for v in self._last_floats))
        return self._last

    @last.setter
    def last(self, sample: TaskSample | None) -> None:
        self._last = sample
        self._last_floats = None

    def _torque(self, terms: TaskTerms, force: Array, qd: Array) -> Array:
        tau = terms.jacobian.T @ force
        if self.friction is not None:
            tau = tau + self.friction.torque(qd)
        return tau

    def _update_floats(
        self, q: Array, qd: Array, reference: Reference, integral: list[float] | None
    ) -> tuple[Array, list[float]] | None:
        """The float path of :meth:`update`: ``tau`` and the error ``E``; keeps ``X``, ``X_dot``, ``E``, ``F``.

        None (nothing evaluated) for inputs that are not 3-vectors: the numpy path broadcasts or refuses them.
        """
        floats = self._floats
        assert floats is not None
        qv = q if type(q) is np.ndarray and q.dtype is _F64 else np.asarray(q, dtype=float)
        qdv = qd if type(qd) is np.ndarray and qd.dtype is _F64 else np.asarray(qd, dtype=float)
        rp, rv, ra = _floats(reference.position), _floats(reference.velocity), _floats(reference.acceleration)
        if not (qv.shape == qdv.shape == (3,) and isinstance(rp, list) and isinstance(rv, list) and isinstance(ra, list)
                and len(rp) == len(rv) == len(ra) == 3):  # fmt: skip
            return None
        gains = self._gain_floats
        if gains is None:
            ki = getattr(self, "ki", None)
            gains = self._gain_floats = (
                tuple(self.kp.tolist()), tuple(self.kv.tolist()), None if ki is None else tuple(ki.tolist())
            )
        kp, kv, ki_floats = gains
        # u = X_d_ddot + Kv (X_d_dot - X_dot) + Kp E (+ Ki S), per axis in the numpy expression's order, then
        # F = M J^-1 (u - Jd qd) + c + g and tau = J^T F (plant.platform_kernels.task_space_effort)
        with_integral = integral is not None
        s = tuple(integral) if with_integral else _ZERO3  # type: ignore[arg-type]
        ki = ki_floats if with_integral else kp
        done = None
        if floats.law_pass is not None:  # the terms and the arithmetic in one compiled call
            done = floats.law_pass(qv, qdv, floats.reflected_rows, tuple(rp), tuple(rv), tuple(ra), kp, kv, ki, s,
                                   with_integral)  # fmt: skip
        if done is not None:
            tau, xd, error, force, x = done
        else:
            mass, bias, jac, x, a = floats.all_terms(qv, qdv)
            v0, v1, v2 = qdv.tolist()
            singular, det, tau, xd, error, force = _task_space_effort(
                mass, bias, jac, x, a, v0, v1, v2, rp, rv, ra, kp, kv, ki, s, with_integral
            )
            if singular:
                raise SingularityError(f"the Jacobian is singular (det = {det!r})")
        if self.friction is not None:
            tau = [t + f for t, f in zip(tau, self.friction.torque_floats(qdv.tolist()))]
        self._last = None
        self._last_floats = (x, xd, error, force)
        return np.array(tau), error


class ComputedTorqueIntegral(_TaskSpaceLaw):
    """Seed 003's computed torque with an integral term, in platform coordinates (eq. 79-81, 96-99).

    Parameters
    ----------
    model : plant.Plant
        The host's model (seed 003: ``plant.rehab_platform.RehabPlatform``, possibly perturbed).
    gains : CtGains
        ``Kp``, ``Kv``, ``Ki`` per axis; :data:`SEED003_EQ96` by default.
    period_s : float
        The sampling period ``dt`` (s) of the integral's rectangle rule.
    friction : JointFriction, optional
        Joint friction to compensate (added to ``tau``).

    Notes
    -----
    With ``X = FK(q)``, ``X_dot = J q_dot``, ``E = X_d - X`` and the model in platform coordinates::

        F   = M_bar(q) (X_d_ddot + Kv (X_d_dot - X_dot) + Kp E + Ki S) + c_bar(q, q_dot) + g_bar(q)
        tau = J(q)^T F
        S  <- S + E dt          (after the sample: S_k = sum_{j<k} E_j dt, S_0 = 0)

    For a set-point (``X_d_dot = X_d_ddot = 0``) with the exact model this is ``E_ddot + Kv E_dot + Kp E +
    Ki int E = 0`` (eq. 97). :attr:`last` holds ``X``, ``X_dot``, ``E`` and ``F`` of the last update.

    The gains ``kp``, ``kv``, ``ki`` are read-only arrays (assign new ones to change them: the float path takes
    their floats when they are assigned).
    """

    ki = _ReadOnlyArray(float, drops="_gain_floats")
    # update_floats' runner (RehabPlatform.task_law_runner) with the gains and rows it is bound to.
    _runner: tuple[Any, Any, Any] | None = None

    def __init__(
        self,
        model: Plant,
        gains: CtGains = SEED003_EQ96,
        *,
        period_s: float = 1e-3,
        friction: JointFriction | None = None,
        fast: bool = True,
    ) -> None:
        super().__init__(model, gains.kp, gains.kv, period_s=period_s, friction=friction, fast=fast)
        self.gains = gains
        self.ki = _gain_vector(gains.ki, self.n_joints, "ki")
        self.integral = np.zeros(self.n_joints)

    @property
    def integral(self) -> Array:
        """``S``, the rectangle sum of the errors before the next sample (m s); may be set (or changed in place).

        The float path keeps it as floats between samples; the array is made when it is read, and from then on
        it is the value (the next sample reads it back), so changing it in place works as on any array.
        """
        if self._integral_floats is not None:
            self._integral = np.array(self._integral_floats)
            self._integral_floats = None
        return self._integral

    @integral.setter
    def integral(self, value: Array) -> None:
        self._integral = value
        self._integral_floats: list[float] | None = None

    def reset(self) -> None:
        """Integral back to zero."""
        self.integral = np.zeros(self.n_joints)
        self.last = None

    def update(self, t_s: float, q: Array, qd: Array, reference: Reference) -> Array:
        """Joint efforts (N m, N m, N for the platform) for the measured ``q``, ``qd``; advances the integral."""
        if self._floats is not None:
            integral = self._integral_floats
            if integral is None:
                integral = np.asarray(self._integral, dtype=float).tolist()
            done = self._update_floats(q, qd, reference, integral) if len(integral) == 3 else None
            if done is not None:
                tau, (e0, e1, e2) = done
                dt = self.period_s
                self._integral_floats = [integral[0] + e0 * dt, integral[1] + e1 * dt, integral[2] + e2 * dt]
                return tau
        qdv = np.asarray(qd, dtype=float)
        terms = task_space_terms(self.model, q, qdv)
        x = terms.position
        xd = terms.jacobian @ qdv
        error = reference.position - x
        u = reference.acceleration + self.kv * (reference.velocity - xd) + self.kp * error + self.ki * self.integral
        force = terms.mass @ u + terms.coriolis + terms.gravity
        self.integral = self.integral + error * self.period_s
        self.last = TaskSample(x, xd, error, force)
        return self._torque(terms, force, qdv)


    def update_floats(self, q: Sequence[float], qd: Sequence[float], reference: Reference) -> list[float] | None:
        """:meth:`update` on the joint state as three floats each (a host's loop has them so): the efforts as a list
        of floats, the same bits and the same state after it as ``update(t_s, np.array(q), np.array(qd),
        reference)``; or None, having changed nothing, where :meth:`update` would take a path other than the
        platform's one compiled pass (``RehabPlatform.task_law_runner``): no such pass, friction to add, an
        ``integral`` or a reference that is not three floats, a non-finite joint state, a check of the pass that
        fails. Then call :meth:`update`. For :class:`ComputedTorqueIntegral` itself (a subclass that overrides
        :meth:`update` is not bypassed: :meth:`host_floats`).
        """
        floats = self._floats
        if floats is None or floats.law_pass is None or floats.law_runner is None or self.friction is not None:
            return None
        integral = self._integral_floats
        if integral is None:
            integral = np.asarray(self._integral, dtype=float).tolist()
        if len(q) != 3 or len(qd) != 3 or len(integral) != 3:
            return None
        t1, t2, x = q
        v0, v1, v2 = qd
        if not math.isfinite(t1 + t2 + x + v0 + v1 + v2):
            return None
        rp, rv, ra = reference.position, reference.velocity, reference.acceleration  # _floats of each, inline
        rp = rp.tolist() if type(rp) is np.ndarray and rp.dtype is _F64 else np.asarray(rp, dtype=float).tolist()
        rv = rv.tolist() if type(rv) is np.ndarray and rv.dtype is _F64 else np.asarray(rv, dtype=float).tolist()
        ra = ra.tolist() if type(ra) is np.ndarray and ra.dtype is _F64 else np.asarray(ra, dtype=float).tolist()
        if not (isinstance(rp, list) and isinstance(rv, list) and isinstance(ra, list) and len(rp) == len(rv) == len(ra) == 3):
            return None
        gains = self._gain_floats
        if gains is None:
            gains = self._gain_floats = (tuple(self.kp.tolist()), tuple(self.kv.tolist()), tuple(self.ki.tolist()))
        runner = self._runner
        if runner is None or runner[0] is not gains or runner[1] is not floats.reflected_rows:
            # bound to the gains and the rotors' rows it was made for; made again when either is replaced
            runner = self._runner = (gains, floats.reflected_rows, floats.law_runner(floats.reflected_rows, *gains, True))
        done = runner[2](t1, t2, x, v0, v1, v2, rp, rv, ra, integral)
        if done is None:
            return None
        tau, xd, error, force, pose = done
        self._last = None
        self._last_floats = (pose, xd, error, force)
        e0, e1, e2 = error
        dt = self.period_s
        self._integral_floats = [integral[0] + e0 * dt, integral[1] + e1 * dt, integral[2] + e2 * dt]
        return tau if type(tau) is list else list(tau)  # (the compiled runner's lists are its own, made per call)

    def host_floats(self) -> Callable[[Sequence[float], Sequence[float], Reference], list[float] | None] | None:
        """:meth:`update_floats`, where it stands for this law's :meth:`update` (not overridden on the class or the
        instance); else None."""
        if type(self).update is not ComputedTorqueIntegral.update or "update" in vars(self):
            return None
        return self.update_floats


class ImpedanceControl(_TaskSpaceLaw):
    """Seed 003's impedance control in platform coordinates (eq. 82-86, gains eq. 100, force bound eq. 95).

    Parameters
    ----------
    model : plant.Plant
        The host's model (seed 003: ``plant.rehab_platform.RehabPlatform``).
    gains : ImpedanceGains
        :data:`SEED003_IMPEDANCE` by default.
    period_s : float
        Sampling period (s); the law itself has no state.
    friction : JointFriction, optional
        Joint friction to compensate.

    Notes
    -----
    Eq. 84, with ``X = FK(q)`` and ``X_dot = J q_dot``::

        F_ref = M_bar (X_d_ddot + Kv (X_d_dot - X_dot) + Kp (X_d - X)) + c_bar + g_bar,    tau = J^T F_ref

    With an ideal current loop (``F_control = F_ref``) the platform obeys eq. 85,
    ``(X_ddot - X_d_ddot) + Kv (X_dot - X_d_dot) + Kp (X - X_d) = M_bar^-1 F_dist``: per axis a unit mass on a
    spring ``Kp`` and damper ``Kv`` pushed by the user's force. The seed's study holds ``X_d = X_i`` (eq. 100,
    :class:`hil.host.trajectories.SetPoint`); the force a user needs to move ``y`` by ``A cos(omega t)`` is
    then bounded by eq. 95 (:meth:`force_bound`).
    """

    def __init__(
        self,
        model: Plant,
        gains: ImpedanceGains = SEED003_IMPEDANCE,
        *,
        period_s: float = 1e-3,
        friction: JointFriction | None = None,
        fast: bool = True,
    ) -> None:
        super().__init__(model, gains.kp, gains.kv, period_s=period_s, friction=friction, fast=fast)
        self.gains = gains

    def reset(self) -> None:
        """Nothing to reset but the last sample (the law has no state)."""
        self.last = None

    def force(self, terms: TaskTerms, position: Array, velocity: Array, reference: Reference) -> Array:
        """``F_ref`` of eq. 84 (N) for a platform position and velocity with precomputed model terms."""
        u = reference.acceleration + self.kv * (reference.velocity - velocity) + self.kp * (reference.position - position)
        return terms.mass @ u + terms.coriolis + terms.gravity

    def update(self, t_s: float, q: Array, qd: Array, reference: Reference) -> Array:
        """Joint efforts ``J^T F_ref`` for the measured ``q``, ``qd``."""
        if self._floats is not None:
            done = self._update_floats(q, qd, reference, None)
            if done is not None:
                return done[0]
        qdv = np.asarray(qd, dtype=float)
        terms = task_space_terms(self.model, q, qdv)
        x = terms.position
        xd = terms.jacobian @ qdv
        force = self.force(terms, x, xd, reference)
        self.last = TaskSample(x, xd, reference.position - x, force)
        return self._torque(terms, force, qdv)

    def mass_at(self, q: ArrayLike, axis: int = 1) -> float:
        """``M_bar[axis, axis]`` (kg) of the model at ``q`` (``M_yy`` for ``axis = 1``)."""
        return float(task_space_terms(self.model, q, np.zeros(self.n_joints)).mass[axis, axis])

    def force_bound(self, amplitude_m: float, omega_rad_s: float, q: ArrayLike, axis: int = 1) -> float:
        """Eq. 95 for this law's gains on ``axis`` with ``M_yy`` of the model at ``q`` (N)."""
        return force_bound(self.mass_at(q, axis), amplitude_m, omega_rad_s, self.kp[axis], self.kv[axis])


# -- seed 000: PD computed torque in joint space ---------------------------------------------------------------

#: Seed 000 sec. V: ``Kp = 100 diag(1, 1, 1)`` (1/s^2), ``Kd = 20 diag(1, 1, 1)`` (1/s), so ``omega_n = 10``
#: rad/s and ``zeta = 1`` (eq. 72).
SEED000_KP_1_S2 = 100.0
SEED000_KD_1_S = 20.0


def pd_computed_torque(
    model: Plant, q: Array, qd: Array, q_ref: Array, qd_ref: Array, qdd_ref: Array, kp: ArrayLike, kd: ArrayLike
) -> Array:
    """PD computed-torque law (N m), seed 000 eq. 65-69.

    ``Gamma = M(q) u + C(q, qd) qd + G(q)`` with ``u = qdd_d + Kd (qd_d - qd) + Kp (q_d - q)``. (Eq. 65 prints
    ``C(q, qdd)``; the term is the Coriolis and centrifugal torque ``C(q, qd) qd`` of eq. 64.)
    """
    u = qdd_ref + kd * (qd_ref - qd) + kp * (q_ref - q)
    return model.inverse_dynamics(q, qd, u)


class PdComputedTorque:
    """Seed 000's PD computed torque in joint space (eq. 65-73): the error obeys ``e'' + Kd e' + Kp e = 0``.

    Parameters
    ----------
    model : plant.Plant
        The host's model (seed 000: ``plant.delta_robot.DeltaRobot``, possibly perturbed).
    kp, kd : float or sequence of float
        ``Kp`` (1/s^2) and ``Kd`` (1/s), scalar or per joint; the seed's 100 and 20 by default.
    period_s : float
        Sampling period (s); the law has no state.
    friction : JointFriction, optional
        Joint friction to compensate (added to ``Gamma``).

    Notes
    -----
    The reference is in joint space: seed 000's eq. 74 is Cartesian, so it goes through
    :class:`hil.host.trajectories.JointSpace` with the host's model.
    """

    space: Space = "joint"
    output: Output = "torque"

    def __init__(
        self,
        model: Plant,
        kp: float | Sequence[float] = SEED000_KP_1_S2,
        kd: float | Sequence[float] = SEED000_KD_1_S,
        *,
        period_s: float = 1e-3,
        friction: JointFriction | None = None,
    ) -> None:
        self.model = model
        self.n_joints = int(model.n_joints)
        self.period_s = _check_period(period_s)
        self.kp = float(kp) if np.ndim(kp) == 0 else _gain_vector(kp, self.n_joints, "kp")
        self.kd = float(kd) if np.ndim(kd) == 0 else _gain_vector(kd, self.n_joints, "kd")
        if np.any(np.asarray(self.kp) < 0.0) or np.any(np.asarray(self.kd) < 0.0):
            raise ValueError(f"PdComputedTorque: kp and kd must be >= 0, got {kp!r}, {kd!r}")
        self.friction = _friction(friction, self.n_joints)
        # The model's inverse dynamics on floats where it has one (hil.cosim.CoupledPlant.inverse_dynamics_floats:
        # the bits of its inverse_dynamics), unless a subclass overrides inverse_dynamics without it; kept with the
        # model it belongs to (the attribute ``model`` may be replaced).
        self._inverse_floats: tuple[Plant, Any] | None = None
        cls = type(model)
        owner = next((c for c in cls.__mro__ if "inverse_dynamics_floats" in vars(c)), None)
        if owner is not None and getattr(cls, "inverse_dynamics", None) is getattr(owner, "inverse_dynamics", None):
            self._inverse_floats = (model, model.inverse_dynamics_floats)  # type: ignore[attr-defined]

    def reset(self) -> None:
        """Nothing to reset (the law has no state)."""

    def update(self, t_s: float, q: Array, qd: Array, reference: Reference) -> Array:
        """``Gamma`` (N m) for the measured ``q``, ``qd`` and the joint reference."""
        qv = q if type(q) is np.ndarray and q.dtype == np.float64 else np.asarray(q, dtype=float)
        qdv = qd if type(qd) is np.ndarray and qd.dtype == np.float64 else np.asarray(qd, dtype=float)
        n = self.n_joints
        pr, vr, ar = _floats(reference.position), _floats(reference.velocity), _floats(reference.acceleration)
        if (qv.shape == qdv.shape == (n,) and type(pr) is list and type(vr) is list and type(ar) is list
                and len(pr) == len(vr) == len(ar) == n):  # fmt: skip
            # pd_computed_torque's u on Python floats, element by element in its order (the same bits): on n = 3
            # numpy's overhead per operation costs several times the arithmetic.
            kp, kd = self.kp, self.kd
            kp = [kp] * n if isinstance(kp, float) else np.asarray(kp, dtype=float).tolist()
            kd = [kd] * n if isinstance(kd, float) else np.asarray(kd, dtype=float).tolist()
            ql, qdl = qv.tolist(), qdv.tolist()
            u = [a + gd * (vd - v) + gp * (pd - p) for a, gd, vd, v, gp, pd, p in zip(ar, kd, vr, qdl, kp, pr, ql)]
            inverse = self._inverse_floats
            if inverse is not None and inverse[0] is self.model:
                tau = inverse[1](ql, qdl, np.array(u))
            else:
                tau = self.model.inverse_dynamics(qv, qdv, np.array(u))
        else:
            tau = pd_computed_torque(
                self.model, qv, qdv, reference.position, reference.velocity, reference.acceleration, self.kp, self.kd
            )
        if self.friction is not None:
            tau = tau + self.friction.torque(qdv)
        return np.asarray(tau, dtype=float)

    def update_floats(self, q: Sequence[float], qd: Sequence[float], reference: Reference) -> list[float] | None:
        """:meth:`update` on the joint state as floats (a host's loop has them so): ``Gamma`` as a list of floats, the
        same bits as ``update(t_s, np.array(q), np.array(qd), reference)``; or None where :meth:`update` would
        take a path other than the model's inverse dynamics on floats (``inverse_dynamics_floats``): no such
        method, friction to add, a state or a reference that is not ``n_joints`` floats. Then call :meth:`update`.
        """
        inverse = self._inverse_floats
        n = self.n_joints
        if inverse is None or inverse[0] is not self.model or self.friction is not None or len(q) != n or len(qd) != n:
            return None
        pr, vr, ar = reference.position, reference.velocity, reference.acceleration  # _floats of each, inline
        pr = pr.tolist() if type(pr) is np.ndarray and pr.dtype is _F64 else np.asarray(pr, dtype=float).tolist()
        vr = vr.tolist() if type(vr) is np.ndarray and vr.dtype is _F64 else np.asarray(vr, dtype=float).tolist()
        ar = ar.tolist() if type(ar) is np.ndarray and ar.dtype is _F64 else np.asarray(ar, dtype=float).tolist()
        if not (type(pr) is list and type(vr) is list and type(ar) is list and len(pr) == len(vr) == len(ar) == n):
            return None
        kp, kd = self.kp, self.kd
        kp = [kp] * n if isinstance(kp, float) else np.asarray(kp, dtype=float).tolist()
        kd = [kd] * n if isinstance(kd, float) else np.asarray(kd, dtype=float).tolist()
        u = [a + gd * (vd - v) + gp * (pd - p) for a, gd, vd, v, gp, pd, p in zip(ar, kd, vr, qd, kp, pr, q)]
        return np.asarray(inverse[1](q, qd, np.array(u)), dtype=float).tolist()  # type: ignore[no-any-return]

    def host_floats(self) -> Callable[[Sequence[float], Sequence[float], Reference], list[float] | None] | None:
        """:meth:`update_floats`, where it stands for this law's :meth:`update` (not overridden on the class or the
        instance); else None."""
        if type(self).update is not PdComputedTorque.update or "update" in vars(self):
            return None
        return self.update_floats


# -- seed 002: left inverse with PD or VS-MRAC -----------------------------------------------------------------


@dataclass(frozen=True)
class PdGains:
    """Seed 002 eq. 3.24: ``C(s) = kp + kd N s / (s + N)`` on the error ``e = q_d - q`` (per joint)."""

    kp: float = 0.3
    kd: float = 3.0
    n: float = 10.0


#: Seed 002 sec. 3.5: ``kp = 0.3``, ``kd = 3``, derivative filter ``N = 10``.
SEED002_PD = PdGains()


class PdFilteredDerivative:
    """PD with a filtered derivative, explicit Euler (seed 002 eq. 3.24-3.26); batched over leading axes.

    ``q_u = kp e + kd N (e - x)``, ``x' = N (e - x)`` (``x`` the filter state, zero at the start: a step at
    ``t = 0`` gives the usual derivative kick).

    Parameters
    ----------
    gains : PdGains
    period_s : float
        Euler step (s).
    shape : tuple of int
        Shape of the error it takes: ``(3,)`` for one arm, ``(runs, 3)`` for a batch.
    """

    def __init__(self, gains: PdGains = SEED002_PD, *, period_s: float = 1e-3, shape: tuple[int, ...] = (3,)) -> None:
        self.kp, self.kd, self.n = float(gains.kp), float(gains.kd), float(gains.n)
        self.period_s = _check_period(period_s)
        self.shape = tuple(shape)
        self.x = np.zeros(self.shape)

    def reset(self) -> None:
        """Filter state back to zero."""
        self.x = np.zeros(self.shape)

    def step(self, e: Array) -> Array:
        """``q_u`` for the error ``e``; advances the filter by one step."""
        u = self.kp * e + self.kd * self.n * (e - self.x)
        self.x = self.x + self.period_s * self.n * (e - self.x)
        return u


@dataclass(frozen=True, slots=True)
class VsMracDesign:
    """VS-MRAC of relative degree 2 for ``1/s^2`` (seed 002 Table 1; eq. 3.23 and the values after it).

    ``Wm = km / (s^2 + a1 s + a0)``, ``L = s + delta``; ``kappa_nom = kp / km`` with ``kp = 1``.
    """

    km: float = 16.0
    a1: float = 8.0
    a0: float = 16.0
    delta: float = 4.0
    lam: float = 8.0
    varsigma: float = 8.0
    tau_eq_s: float = 0.0086
    theta_nom: tuple[float, float, float, float] = (-2.0, -192.0, 128.0, 64.0)
    theta_bar_0: tuple[float, float, float, float] = (0.150, 0.150, 0.150, 0.150)
    theta_bar_1: tuple[float, float, float, float] = (0.165, 0.165, 0.165, 0.165)
    kappa_bar: float = 1.0

    @property
    def kappa_nom(self) -> float:
        return 1.0 / self.km


#: As printed (seed 002 eq. 3.23).
VS_MRAC_PRINTED = VsMracDesign()
#: The reference model the printed ``theta_nom`` actually matches, ``Wm = 64/(s+8)^2`` (a diagnostic).
VS_MRAC_64 = VsMracDesign(km=64.0, a1=16.0, a0=64.0)


def _sgn(x: Array) -> Array:
    return np.where(x >= 0.0, 1.0, -1.0)  # seed 002 eq. 2.47: sgn(0) = +1


class VsMrac:
    """VS-MRAC of relative degree 2 (seed 002 Table 1), explicit Euler, batched over leading axes.

    Per joint, with ``y`` the measured angle and ``r`` the set-point::

        sigma1' = -lambda sigma1 + varsigma u        sigma2' = -lambda sigma2 + varsigma y
        mu = [sigma1, y, sigma2, r]                  u_nom = theta_nom . mu
        xi0 = mu / L,  chi0 = u / L                  y_m = Wm r,  e0 = y - y_m
        e0_hat = kappa_nom Wm L [u0 - u1 / L]        eps0 = e0 - e0_hat
        u0 = (kappa_bar |chi0| + theta_bar_0 . |xi0|) sgn(eps0)
        eps1 = (u0)_eq - u1 / L,  (.)_eq = 1 / (tau_eq s + 1)
        u1 = (theta_bar_1 . |mu|) sgn(eps1)          u = -u1 + u_nom

    Parameters
    ----------
    design : VsMracDesign or sequence of VsMracDesign
        One design for every joint, or one per batch row (``shape = (len(design), n)``); rows may differ
        only in the reference model (``km``, ``a1``, ``a0``).
    period_s : float
        Euler step (s).
    shape : tuple of int
        Shape of ``r`` and ``y``: ``(3,)`` for one arm, ``(runs, 3)`` for a batch.
    """

    def __init__(
        self,
        design: VsMracDesign | Sequence[VsMracDesign] = VS_MRAC_PRINTED,
        *,
        period_s: float = 1e-3,
        shape: tuple[int, ...] | None = None,
    ) -> None:
        self.period_s = _check_period(period_s)
        if isinstance(design, VsMracDesign):
            first = design
            self.km: Any = design.km
            self.a1: Any = design.a1
            self.a0: Any = design.a0
            self.kappa_nom: Any = design.kappa_nom
            self.shape = (3,) if shape is None else tuple(shape)
        else:
            designs = list(design)
            first = designs[0] if designs else VS_MRAC_PRINTED
            for d in designs:
                if (d.delta, d.lam, d.varsigma, d.tau_eq_s, d.theta_nom, d.theta_bar_0, d.theta_bar_1, d.kappa_bar) != (
                    first.delta, first.lam, first.varsigma, first.tau_eq_s, first.theta_nom, first.theta_bar_0, first.theta_bar_1, first.kappa_bar,
                ):  # fmt: skip
                    raise ValueError("VsMrac: the designs of a batch may differ only in the reference model (km, a1, a0)")
            self.km = np.array([d.km for d in designs])[:, None]
            self.a1 = np.array([d.a1 for d in designs])[:, None]
            self.a0 = np.array([d.a0 for d in designs])[:, None]
            self.kappa_nom = np.array([d.kappa_nom for d in designs])[:, None]
            self.shape = (len(designs), 3) if shape is None else tuple(shape)
            if self.shape[0] != len(designs):
                raise ValueError(f"VsMrac: {len(designs)} designs for a batch of shape {self.shape}")
        self.design = first
        self.theta_nom = np.asarray(first.theta_nom)
        self.theta_bar_0 = np.asarray(first.theta_bar_0)
        self.theta_bar_1 = np.asarray(first.theta_bar_1)
        self.reset()

    def reset(self) -> None:
        """Every filter, the reference model and the switching filters back to zero."""
        z = np.zeros(self.shape)
        self.sigma1, self.sigma2, self.chi0 = z.copy(), z.copy(), z.copy()
        self.xi0 = np.zeros(self.shape + (4,))
        self.ym, self.ymd = z.copy(), z.copy()
        self.w, self.zf, self.zfd, self.ueq = z.copy(), z.copy(), z.copy(), z.copy()

    def step(self, r: Array, y: Array) -> Array:
        """The plant input ``u`` (``q_u``, rad/s^2) for set-point ``r`` and output ``y``; advances one step."""
        d = self.design
        dt = self.period_s
        mu = np.stack([self.sigma1, y, self.sigma2, r], axis=-1)
        u_nom = mu @ self.theta_nom
        e0 = y - self.ym
        # kappa_nom Wm L [u0 - L^-1 u1], Wm L = km (s + delta) / (s^2 + a1 s + a0), realised by zf
        e0_hat = self.kappa_nom * self.km * (self.zfd + d.delta * self.zf)
        f0 = d.kappa_bar * np.abs(self.chi0) + np.abs(self.xi0) @ self.theta_bar_0
        u0 = f0 * _sgn(e0 - e0_hat)
        f1 = np.abs(mu) @ self.theta_bar_1
        u1 = f1 * _sgn(self.ueq - self.w)
        u = -u1 + u_nom
        self.sigma1 = self.sigma1 + dt * (-d.lam * self.sigma1 + d.varsigma * u)
        self.sigma2 = self.sigma2 + dt * (-d.lam * self.sigma2 + d.varsigma * y)
        self.xi0 = self.xi0 + dt * (-d.delta * self.xi0 + mu)
        self.chi0 = self.chi0 + dt * (-d.delta * self.chi0 + u)
        ym_next = self.ym + dt * self.ymd
        self.ymd = self.ymd + dt * (self.km * r - self.a1 * self.ymd - self.a0 * self.ym)
        self.ym = ym_next
        zf_next = self.zf + dt * self.zfd
        self.zfd = self.zfd + dt * ((u0 - self.w) - self.a1 * self.zfd - self.a0 * self.zf)
        self.zf = zf_next
        self.w = self.w + dt * (-d.delta * self.w + u1)
        self.ueq = self.ueq + dt * (u0 - self.ueq) / d.tau_eq_s
        return u


class LeftInverse:
    """Seed 002's left inverse of the arm and its motors (eq. 3.13-3.17), explicit Euler; batched.

    The inverse system is a double integrator per joint, ``qhat'' = q_u``, whose state ``(qhat, qhat')``
    the host integrates; it asks the model for the torque that gives the arm the acceleration ``q_u``,
    then the motor for the voltage that gives that torque::

        tau_u = M(q_i) q_u + c(q_i, qhat') + g(q_i)                 (eq. 3.17)
        v     = Ra / (kgb kt) tau_u + kb kgb qhat'                  (eq. 3.16)

    at ``q_i`` = the measured angles (the reading the seed's clean runs need; ``hil.reproduce.seed002``
    explains why) or the inverse's own ``qhat`` (eq. 3.17 read literally). With the exact model each joint is
    then ``q'' = q_u``.

    Parameters
    ----------
    model : plant.Plant
        The host's model of the arm (``plant.rrr_arm.RrrArm``, or the printed closed form
        ``RrrClosedForm``). For batches it needs ``inverse_dynamics_batch(q, qd, qdd, payload_kg=...)``.
    motor : plant.rrr_arm.VoltageMotor
        The host's model of the motors (Table 4 by default).
    shape : tuple of int
        ``(3,)``, or ``(runs, 3)`` for a batch.
    """

    def __init__(self, model: Plant, motor: VoltageMotor | None = None, *, shape: tuple[int, ...] = (3,)) -> None:
        self.model = model
        self.motor = VoltageMotor() if motor is None else motor
        self.shape = tuple(shape)
        self.q_hat = np.zeros(self.shape)
        self.qd_hat = np.zeros(self.shape)

    def reset(self, q0: ArrayLike | None = None, qd0: ArrayLike | None = None) -> None:
        """Start the inverse at ``(q0, qd0)`` (zero by default): the arm's state at the start."""
        self.q_hat = np.broadcast_to(np.asarray(0.0 if q0 is None else q0, dtype=float), self.shape).copy()
        self.qd_hat = np.broadcast_to(np.asarray(0.0 if qd0 is None else qd0, dtype=float), self.shape).copy()

    def torque(self, q_at: Array, q_u: Array, *, payload_kg: ArrayLike | None = None) -> Array:
        """``tau_u`` of eq. 3.17 at the angles ``q_at`` with the inverse's velocity ``qhat'`` (N m).

        ``payload_kg`` (per batch row) selects the batched model call; without it a single arm is asked
        through :meth:`plant.Plant.inverse_dynamics` (its own payload).
        """
        if payload_kg is not None or np.ndim(q_at) > 1:
            return self.model.inverse_dynamics_batch(q_at, self.qd_hat, q_u, payload_kg=payload_kg)  # type: ignore[attr-defined,no-any-return]
        return np.asarray(self.model.inverse_dynamics(q_at, self.qd_hat, q_u), dtype=float)

    def voltage(self, tau_u: Array) -> Array:
        """``v`` of eq. 3.16 (V) for the torque ``tau_u`` at the inverse's velocity."""
        return self.motor.voltage_for_torque(tau_u, self.qd_hat)

    def advance(self, q_u: Array, dt_s: float) -> None:
        """One Euler step of ``qhat'' = q_u``: ``qhat += dt qhat'``, ``qhat' += dt q_u``."""
        self.q_hat, self.qd_hat = self.q_hat + dt_s * self.qd_hat, self.qd_hat + dt_s * q_u


class _LeftInverseLaw:
    space: Space = "joint"

    def __init__(
        self,
        model: Plant,
        motor: VoltageMotor | None,
        *,
        period_s: float,
        output: Output,
        voltage_limit_v: float | None,
        evaluate_at: Literal["measured", "own"],
    ) -> None:
        if output not in ("torque", "voltage"):
            raise ValueError(f"output must be 'torque' or 'voltage', got {output!r}")
        if evaluate_at not in ("measured", "own"):
            raise ValueError(f"evaluate_at must be 'measured' or 'own', got {evaluate_at!r}")
        if voltage_limit_v is not None and not (math.isfinite(voltage_limit_v) and voltage_limit_v > 0.0):
            raise ValueError(f"voltage_limit_v must be finite and > 0, got {voltage_limit_v!r}")
        self.model = model
        self.n_joints = int(model.n_joints)
        self.period_s = _check_period(period_s)
        self.output: Output = output
        self.voltage_limit_v = voltage_limit_v
        self.evaluate_at = evaluate_at
        self.inverse = LeftInverse(model, motor, shape=(self.n_joints,))
        self.motor = self.inverse.motor
        self.q_u = np.zeros(self.n_joints)
        self.tau_u = np.zeros(self.n_joints)
        self._started = False

    def _reset_inverse(self) -> None:
        self.inverse.reset()
        self.q_u = np.zeros(self.n_joints)
        self.tau_u = np.zeros(self.n_joints)
        self._started = False

    def _outer(self, t_s: float, q: Array, reference: Reference) -> Array:
        raise NotImplementedError

    def update(self, t_s: float, q: Array, qd: Array, reference: Reference) -> Array:
        """Voltages (V), or the torques ``tau_u`` (N m) with ``output="torque"``; ``qd`` is not used.

        The inverse starts at the first measured angles at rest, unless :meth:`start` set its state.
        """
        qv = np.asarray(q, dtype=float)
        if not self._started:
            self.inverse.reset(qv, None)
            self._started = True
        q_u = self._outer(t_s, qv, reference)
        q_at = qv if self.evaluate_at == "measured" else self.inverse.q_hat
        tau_u = self.inverse.torque(q_at, q_u)
        out = tau_u if self.output == "torque" else self.inverse.voltage(tau_u)
        if self.output == "voltage" and self.voltage_limit_v is not None:
            out = np.clip(out, -self.voltage_limit_v, self.voltage_limit_v)
        self.inverse.advance(q_u, self.period_s)
        self.q_u, self.tau_u = q_u, tau_u
        return np.asarray(out, dtype=float)

    def start(self, q0: ArrayLike, qd0: ArrayLike | None = None) -> None:
        """Set the inverse system's state (``qhat``, ``qhat'``) before the first update."""
        self.inverse.reset(q0, qd0)
        self._started = True

    def joint_torque_from_voltage(self, voltage_v: ArrayLike, qd: ArrayLike) -> Array:
        """The joint torque the host's motor model gives for ``voltage_v`` at ``qd``: ``a v - b qd`` (eq. 3.11).

        The cyclic loop uses it to command a current-mode drive: it makes the drive's motor act as the seed's
        voltage-driven one with ``La = 0``.
        """
        return np.asarray(self.motor.joint_torque(voltage_v, qd), dtype=float)


class LeftInversePd(_LeftInverseLaw):
    """Seed 002's left inverse with PD and filtered derivative (eq. 3.13-3.17, 3.24-3.26).

    ``q_u = kp e + kd N s/(s + N) e`` on ``e = q_d - q`` (measured), then the left inverse
    (:class:`LeftInverse`) gives the voltages.

    Parameters
    ----------
    model : plant.Plant
        The host's model of the arm.
    motor : plant.rrr_arm.VoltageMotor, optional
        The host's model of the motors (Table 4).
    gains : PdGains
        :data:`SEED002_PD` by default.
    period_s : float
        Euler step (s), 1 ms in the seed.
    output : {"voltage", "torque"}
        The seed's motor voltages (eq. 3.16), or the torques ``tau_u`` of eq. 3.17 for a current-mode drive.
    voltage_limit_v : float, optional
        Clip the voltages to +-this (simulation 06: 15 V); the inverse does not know of the clipping.
    evaluate_at : {"measured", "own"}
        Where the model is evaluated: the measured angles, or the inverse's own ``qhat``.
    """

    def __init__(
        self,
        model: Plant,
        motor: VoltageMotor | None = None,
        *,
        gains: PdGains = SEED002_PD,
        period_s: float = 1e-3,
        output: Output = "voltage",
        voltage_limit_v: float | None = None,
        evaluate_at: Literal["measured", "own"] = "measured",
    ) -> None:
        super().__init__(model, motor, period_s=period_s, output=output, voltage_limit_v=voltage_limit_v, evaluate_at=evaluate_at)
        self.pd = PdFilteredDerivative(gains, period_s=self.period_s, shape=(self.n_joints,))

    def reset(self) -> None:
        """Derivative filter and inverse system back to their initial state."""
        self.pd.reset()
        self._reset_inverse()

    def _outer(self, t_s: float, q: Array, reference: Reference) -> Array:
        return self.pd.step(reference.position - q)


class LeftInverseVsMrac(_LeftInverseLaw):
    """Seed 002's left inverse with VS-MRAC (Table 1, eq. 3.23): ``q_u`` from :class:`VsMrac`.

    Parameters as :class:`LeftInversePd`, with ``design`` (:data:`VS_MRAC_PRINTED` by default) in place of
    the PD gains.
    """

    def __init__(
        self,
        model: Plant,
        motor: VoltageMotor | None = None,
        *,
        design: VsMracDesign = VS_MRAC_PRINTED,
        period_s: float = 1e-3,
        output: Output = "voltage",
        voltage_limit_v: float | None = None,
        evaluate_at: Literal["measured", "own"] = "measured",
    ) -> None:
        super().__init__(model, motor, period_s=period_s, output=output, voltage_limit_v=voltage_limit_v, evaluate_at=evaluate_at)
        self.vs_mrac = VsMrac(design, period_s=self.period_s, shape=(self.n_joints,))

    def reset(self) -> None:
        """VS-MRAC filters, reference model and inverse system back to their initial state."""
        self.vs_mrac.reset()
        self._reset_inverse()

    def _outer(self, t_s: float, q: Array, reference: Reference) -> Array:
        return self.vs_mrac.step(reference.position, q)


class LeftInverseOpenLoop(_LeftInverseLaw):
    """Seed 002's simulation 02: the left inverse without a controller, ``q_u`` = the reference's acceleration.

    Use it with :class:`hil.host.trajectories.PiecewiseConstantAcceleration` (Table 6, scenario 1): each
    joint is then a double integrator driven by its own ``q_u``.
    """

    def __init__(
        self,
        model: Plant,
        motor: VoltageMotor | None = None,
        *,
        period_s: float = 1e-3,
        output: Output = "voltage",
        voltage_limit_v: float | None = None,
        evaluate_at: Literal["measured", "own"] = "measured",
    ) -> None:
        super().__init__(model, motor, period_s=period_s, output=output, voltage_limit_v=voltage_limit_v, evaluate_at=evaluate_at)

    def reset(self) -> None:
        """Inverse system back to its initial state."""
        self._reset_inverse()

    def _outer(self, t_s: float, q: Array, reference: Reference) -> Array:
        return np.asarray(reference.acceleration, dtype=float).copy()
