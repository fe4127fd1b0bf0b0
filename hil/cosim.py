"""Co-simulation: emulated drives, transmissions and a robot plant stepped together under the scheduler.

The drives' shafts belong to the plant (:meth:`epos.EposDrive.attach_shaft`): each drive's 10 kHz current
loop produces a motor torque, the transmissions turn the torques into joint efforts, the plant integrates,
and the joint states map back to the motor shafts for the next tick (STYLE 4.1, P5). :class:`CoSimulation`
does this in a fixed order inside the scheduler's step (b), through one :class:`CoupledDrivePort` per drive
that takes the drive's place on the bus, so the same objects run in every time mode:

- lockstep: ``Scheduler(cosim.ports)`` (or :meth:`CoSimulation.make_scheduler`) with a
  :class:`~hil.host.lockstep.LockstepNetwork` host in the same process;
- real time: ``hil.serve.serve_drives(bus, cosim.ports)``;
- SYNC-stepped: :func:`run_sync_stepped` ``(bus, cosim.ports, period_us=...)``: an external host drives
  time, each SYNC it sends advancing the emulation by one communication cycle.

Step order of the coupled tick at ``t`` (the scheduler's step (b), ``T`` = 100 us, ``h`` = the plant step):

1. every drive, in joint order: ``advance_to_port(t)``: frames, SDO, NMT, CiA 402, then its current loop
   steps the winding from ``t`` to ``t + T`` with the voltage and the shaft speed held; its mean torque
   ``k_t i`` over the tick is added to the plant step's torque sum;
2. at the last tick of a plant step (every ``h / T`` ticks; every tick at the default ``h = T``): the mean
   motor torques over the step, held, drive the plant from ``t + T - h`` to ``t + T`` with the fixed-step
   integrator; inside each derivative evaluation the transmissions map them to joint efforts with the
   efficiency chosen by the power flow at that evaluation's joint speed; the plant's mass matrix includes
   the rotors' reflected inertias (:class:`CoupledPlant`); then the joint state maps back to the motor
   angles and speeds, and their change over the step gives the shafts' accelerations. Between plant steps
   the shafts move on with those accelerations;
3. every drive: ``set_shaft_state`` with the shaft angle at ``t + T`` and, as the speed its winding holds over
   the next tick, the mean speed predicted over that tick; then ``finish_tick()``: its 1 kHz tasks
   (at whole milliseconds) sample the encoder there, as a free-shaft drive samples its shaft after the
   tick; then its PDO, EMCY and heartbeat outputs;
4. the plant state at ``t + T`` is recorded (:meth:`CoSimulation.history`).

Equations, the choice of ``h`` and the time modes: ``docs/cosim.md``.
"""

from __future__ import annotations

import math
import operator
import struct
import threading
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from epos.drive import QUIET_LAYOUT, SLOW_TICK_US, TICK_US
from epos.frames import NMT_COB_ID, NMT_ERROR_CONTROL_BASE, SDO_RX_BASE, CanFrame
from epos.motor.dc_motor import MotorParameters
from plant.base import Plant, PlantError, SingularityError
from plant.integrators import FLOAT_INTEGRATORS, INTEGRATORS, midpoint_step
from plant.transmission import (
    SEED003_GEAR_EFFICIENCY,
    SEED003_GEAR_RATIO,
    SEED003_X_AXIS_PITCH_M_PER_REV,
    Coupling,
    GearTransmission,
    LinearTransmission,
)

from .scheduler import FrameSink, Medium, Scheduler, check_whole_ticks

if TYPE_CHECKING:
    from .bus.adapter import BusABC  # python-can stays at the bus edge (imported when serving a bus)

__all__ = [
    "DEFAULT_INTEGRATOR",
    "DEFAULT_PLANT_STEP_US",
    "COSIM_INTEGRATORS",
    "CoSimulation",
    "CoSimulationError",
    "CoupledDrivePort",
    "CoupledPlant",
    "JointHistory",
    "ShaftDrive",
    "run_sync_stepped",
    "seed003_coupling",
]

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

#: The plant step: one current-loop tick, the largest step for which tests/integration/test_cosim_accuracy.py
#: finds every error against scipy's solve_ivp below the resolution of what the drives report (1 qc, 1 rpm,
#: 1 mA), transients included; at 200 us the mean current at a motion onset is off by 1.2-1.8 mA
#: (docs/cosim.md, "The plant step").
DEFAULT_PLANT_STEP_US: Final = TICK_US

#: The plant's fixed-step scheme: the explicit midpoint rule (second order, two derivative evaluations per step).
#: At the default step its results differ from RK4's (four evaluations) by at most 2.5e-5 qc, 8e-6 rpm and 7e-6 mA:
#: under a hundredth of every resolution bound and at most a tenth of the co-simulation's own error against
#: solve_ivp, which the coupling sets (docs/cosim.md, "The scheme"); a first-order scheme (semi-implicit Euler)
#: does not keep the positions within 0.01 qc.
DEFAULT_INTEGRATOR: Final = "midpoint"

#: The schemes :class:`CoSimulation` accepts: :data:`plant.integrators.INTEGRATORS` and the midpoint rule.
COSIM_INTEGRATORS: Final = {**INTEGRATORS, "midpoint": midpoint_step}

_TICK_S: Final = TICK_US * 1e-6
# A record row of the compiled quiet loop: q, qd, the motor torques, the joint efforts of three joints
# (hil.cosim_kernels.RECORD_WIDTH, not imported here, where numba is not loaded yet: _make_quiet_plan checks it);
# its bytes, and where its motor torques start.
_RECORD_COLUMNS: Final = 12
_RECORD_ROW_BYTES: Final = _RECORD_COLUMNS * 8
#: The column of a drive's quiet row that holds the shaft angle after the last tick run (epos.drive.QUIET_LAYOUT).
_ANGLE_COLUMN: Final = QUIET_LAYOUT.index("angle_rad")
_TORQUE_COLUMNS_AT: Final = 6 * 8
# The record rows of a quiet stretch: it ends at the whole millisecond after the next at the latest.
_QUIET_RECORD_ROWS: Final = 2 * SLOW_TICK_US // TICK_US
# From a record row's joint speeds on: those (3) and the rest of that row (6), then the next row's q and qd (6).
_UNPACK_WHOLE_MS_ROWS: Final = struct.Struct("=15d").unpack_from
_SYNC_COB_ID_DEFAULT: Final = 0x080


class CoSimulationError(RuntimeError):
    """The plant could not be stepped (it left its workspace, met a singularity, or a joint limit)."""


@runtime_checkable
class ShaftDrive(Protocol):
    """A drive with a mechanical port (what :class:`CoSimulation` needs; :class:`epos.EposDrive` is one).

    Besides the scheduler's :class:`~hil.scheduler.DriveLike` contract (``node_id``, ``receive``,
    ``advance``, ``next_deadline_us``): the tick split at the port (``advance_to_port`` / ``finish_tick``),
    the torque produced over the tick, the shaft state set from outside, and the motor data whose rotor
    inertia and friction the mechanics takes over.
    """

    node_id: int

    def receive(self, frame: CanFrame) -> None:
        """Latch one frame taken off the bus."""
        ...

    def advance(self, now_us: int) -> list[CanFrame]:
        """Run whole ticks up to ``now_us``."""
        ...

    def next_deadline_us(self) -> int | None:
        """The next tick the drive needs."""
        ...

    @property
    def motor_parameters(self) -> MotorParameters:
        """The motor's data (rotor inertia and viscous friction are used here)."""
        ...

    @property
    def motor_torque_nm(self) -> float:
        """Mean electromagnetic torque over the last tick (N m)."""
        ...

    def attach_shaft(self, angle_rad: float, omega_rad_s: float) -> None:
        """Give the shaft to the external model, with its initial state."""
        ...

    def set_shaft_state(self, angle_rad: float, omega_rad_s: float) -> None:
        """The shaft's angle and speed at the end of the tick just run."""
        ...

    def advance_to_port(self, now_us: int) -> list[CanFrame]:
        """Run the ticks up to ``now_us``, the last one up to its mechanical port."""
        ...

    def finish_tick(self) -> list[CanFrame]:
        """Complete the tick paused at the port."""
        ...


def seed003_coupling() -> Coupling:
    """The transmissions of seed 003's rehabilitation platform, in its joint order ``(theta_1, theta_2, x_star)``.

    Returns
    -------
    Coupling
        Two 43:1 gearheads at efficiency 0.72 on the arms; on the x axis the same gearhead and the belt
        pulley of :data:`plant.transmission.SEED003_X_AXIS_PITCH_M_PER_REV` (0.120 m per turn), the belt
        taken as lossless (seed sec. 3.1.2.1). No gear inertia: ``MotorParameters.maxon_148867`` lumps it
        with the rotor's.
    """
    return Coupling(
        [
            GearTransmission(SEED003_GEAR_RATIO, SEED003_GEAR_EFFICIENCY, name="theta_1"),
            GearTransmission(SEED003_GEAR_RATIO, SEED003_GEAR_EFFICIENCY, name="theta_2"),
            LinearTransmission(
                SEED003_X_AXIS_PITCH_M_PER_REV, SEED003_GEAR_EFFICIENCY, ratio=SEED003_GEAR_RATIO, name="x_star"
            ),
        ]
    )


# -- the plant with the rotors on its joints -------------------------------------------------------------------


class CoupledPlant(Plant):
    """A plant whose joints carry the motors' rotors: their reflected inertia and viscous friction added.

    Parameters
    ----------
    plant : Plant
        The rigid-body model, in actuated-joint coordinates.
    coupling : Coupling
        One transmission per joint, in the plant's joint order.
    rotor_inertias_kg_m2 : float or array_like, shape (n,)
        Inertia on each motor shaft (rotor, and what is lumped with it such as the gearhead), kg m^2.
    rotor_friction_nm_s_rad : float or array_like, shape (n,), default 0.0
        Viscous friction coefficient ``b`` on each motor shaft, N m s/rad.

    Raises
    ------
    ValueError
        If the coupling does not have one transmission per joint, or a value is negative or not finite.

    Notes
    -----
    With ``L_i`` the signed lead of transmission ``i`` (``qd_i = L_i omega_m,i``), the rotors add
    ``J_r = coupling.reflected_inertia_matrix(J)`` (``J_i / L_i^2`` on the diagonal, plus a gear's or
    screw's own inertia) and ``D = diag(b_i / L_i^2)``, both loss-free, to the dynamics::

        (M(q) + J_r) qdd + c(q, qd) + g(q) + D qd = tau + J(q)^T f_ext

    The rotors' inertia is constant in joint space, so it adds no Coriolis terms: :meth:`coriolis` and
    :meth:`gravity` are the plant's, and the friction appears in :meth:`forward_dynamics` and
    :meth:`inverse_dynamics` only. :meth:`kinetic_energy` includes the rotors. The plant's other methods
    (``home_configuration``, its own ``dynamics_terms``, ...) are deliberately not forwarded: a forwarded
    dynamics method would answer without the rotors. Reach them through :attr:`base_plant`.

    Where the plant offers a kernel (``coupled_midpoint_kernel()``, as
    :class:`~plant.rehab_platform.RehabPlatform` does), it has three joints and every transmission is a
    built-in one, :meth:`kernel_midpoint_step` runs a whole midpoint step (transmissions, rotors, the
    ``L D L^T`` solve, both evaluations) in one call of :mod:`plant.kernels`, compiled by numba unless
    ``EPOS_HIL_NO_JIT`` is set, with the bits of :meth:`forward_dynamics_floats` under
    ``plant.integrators.midpoint_step_floats`` (docs/cosim.md, "Compiled plant step").
    """

    def __init__(
        self,
        plant: Plant,
        coupling: Coupling,
        rotor_inertias_kg_m2: ArrayLike,
        rotor_friction_nm_s_rad: ArrayLike = 0.0,
    ) -> None:
        n = plant.n_joints
        if coupling.n_joints != n:
            raise ValueError(f"CoupledPlant: the coupling has {coupling.n_joints} transmissions, the plant {n} joints")
        inertias = np.broadcast_to(np.asarray(rotor_inertias_kg_m2, dtype=float), (n,))
        friction = np.broadcast_to(np.asarray(rotor_friction_nm_s_rad, dtype=float), (n,))
        if not (np.all(np.isfinite(inertias)) and np.all(inertias >= 0.0)):
            raise ValueError(f"CoupledPlant: rotor_inertias_kg_m2 must be finite and >= 0, got {inertias}")
        if not (np.all(np.isfinite(friction)) and np.all(friction >= 0.0)):
            raise ValueError(f"CoupledPlant: rotor_friction_nm_s_rad must be finite and >= 0, got {friction}")
        self._plant = plant
        self._coupling = coupling
        self.n_joints = n
        self.joint_names = plant.joint_names
        joint_motion = getattr(plant, "joint_motion", None)
        if callable(joint_motion):
            # The plant's own joint motion for a task-space one (the Delta's eq. 28 and 38), which
            # hil.host.trajectories.JointSpace asks a model for: the rotors change no kinematics.
            self.joint_motion = joint_motion
        self._reflected: Matrix = coupling.reflected_inertia_matrix(inertias)
        leads = np.array([t.joint_velocity(1.0) for t in coupling.transmissions])
        self._damping: Vector = friction / leads**2
        self._has_damping = bool(np.any(self._damping != 0.0))
        self._reflected_diag: tuple[float, ...] = tuple(np.diag(self._reflected).tolist())
        self._damping_floats: tuple[float, ...] = tuple(self._damping.tolist())
        # plant.kernels: the 3 x 3 L D L^T of forward_dynamics_floats, and whole midpoint steps where the plant
        # offers a kernel (coupled_midpoint_kernel), it has 3 joints and every transmission has a float map in
        # the coupling (docs/cosim.md, "Compiled plant step"). Imported here: only this class needs it.
        from plant import kernels

        self._solve3 = kernels.coupled_solve3
        self._midpoint_kernel: tuple[Callable[..., Any], tuple[float, ...], tuple[float, ...]] | None = None
        offer = getattr(plant, "coupled_midpoint_kernel", None)
        float_maps = getattr(coupling, "_float_maps", ())  # Coupling's scalar maps; None for other transmissions
        if callable(offer) and n == 3 and len(float_maps) == n and all(m is not None for m in float_maps):
            offered = offer()
            if offered is not None:
                step, params = offered
                cpl = kernels.coupled_parameters(float_maps, self._reflected_diag, self._damping_floats, self._has_damping)
                self._midpoint_kernel = (step, params, cpl)
        # The float path (forward_dynamics_floats): the plant's own straight-line terms where it has them.
        own = getattr(type(plant), "mass_and_bias_floats", None)
        self._float_terms: Callable[[Sequence[float], Sequence[float]], tuple[Any, Sequence[float]]]
        if own is not None and own is not Plant.mass_and_bias_floats:
            self._float_terms = plant.mass_and_bias_floats
        else:
            self._float_terms = self._float_terms_from_arrays
        # One evaluation of the plant gives M, c and g together where the model offers it.
        self._terms: Callable[[Vector, Vector], tuple[Matrix, Vector]]
        if callable(getattr(plant, "dynamics_terms", None)):
            self._terms = self._terms_from_dynamics_terms
        elif callable(getattr(plant, "mass_matrix_and_bias", None)):
            self._terms = self._terms_from_mass_and_bias
        else:
            self._terms = self._terms_separately
        # The host's inverse dynamics (a computed-torque law every cycle): the plant's compiled M and c + g where it
        # offers them with the bits of the numpy terms above (mass_and_bias_kernel: DeltaRobot, RrrArm), J_r added
        # entry by entry as numpy adds it; see _inverse_dynamics_kernel.
        self._terms_kernel: tuple[Callable[..., Any], tuple[float, ...]] | None = None
        offer_terms = getattr(plant, "mass_and_bias_kernel", None)
        if callable(offer_terms) and n == 3:
            self._terms_kernel = offer_terms()
        if self._terms_kernel is not None:
            # Loaded now (from numba's cache, some milliseconds), not in a host's first cycle: a real-time host would
            # miss its first SYNC slots. The kernel reports a failed check in its status; the result is not used.
            fn, params = self._terms_kernel
            fn(params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._reflected_rows: tuple[tuple[float, ...], ...] = tuple(tuple(row) for row in self._reflected.tolist())

    @property
    def base_plant(self) -> Plant:
        """The wrapped rigid-body model, without the rotors."""
        return self._plant

    @property
    def reflected_inertia(self) -> Matrix:
        """``J_r``, shape ``(n, n)``: the rotors' inertia at the joints (kg m^2 or kg)."""
        return self._reflected.copy()

    @property
    def reflected_damping(self) -> Vector:
        """Diagonal of ``D``, shape ``(n,)``: the rotors' viscous friction at the joints."""
        return self._damping.copy()

    # -- kinematics: the plant's -----------------------------------------------------------------------

    def forward_kinematics(self, q: Vector) -> Vector:
        """The plant's end-effector coordinates."""
        return self._plant.forward_kinematics(q)

    def inverse_kinematics(self, p: Vector) -> Vector:
        """The plant's inverse kinematics."""
        return self._plant.inverse_kinematics(p)

    def jacobian(self, q: Vector) -> Matrix:
        """The plant's task Jacobian."""
        return self._plant.jacobian(q)

    def jacobian_dot(self, q: Vector, qd: Vector) -> Matrix:
        """The plant's Jacobian derivative."""
        return self._plant.jacobian_dot(q, qd)

    # -- dynamics ---------------------------------------------------------------------------------------

    def _terms_from_dynamics_terms(self, q: Vector, qd: Vector) -> tuple[Matrix, Vector]:
        terms = self._plant.dynamics_terms(q, qd)  # type: ignore[attr-defined]
        return np.asarray(terms[0]), np.asarray(terms[1]) + np.asarray(terms[2])

    def _terms_from_mass_and_bias(self, q: Vector, qd: Vector) -> tuple[Matrix, Vector]:
        mass, bias = self._plant.mass_matrix_and_bias(q, qd)  # type: ignore[attr-defined]
        return np.asarray(mass), np.asarray(bias)

    def _terms_separately(self, q: Vector, qd: Vector) -> tuple[Matrix, Vector]:
        plant = self._plant
        return plant.mass_matrix(q), plant.coriolis(q, qd) + plant.gravity(q)

    def _float_terms_from_arrays(self, q: Sequence[float], qd: Sequence[float]) -> tuple[Any, Sequence[float]]:
        mass, bias = self._terms(np.array(q, dtype=float), np.array(qd, dtype=float))
        return np.asarray(mass, dtype=float).tolist(), np.asarray(bias, dtype=float).tolist()

    def forward_dynamics_floats(
        self, q: Sequence[float], qd: Sequence[float], tau: Sequence[float], f_ext: Vector | None = None
    ) -> list[float]:
        """:meth:`forward_dynamics` on Python floats, for a fixed-step loop (no input validation).

        ``M + J_r`` is factored as ``L D L^T`` (symmetric positive definite); equal to :meth:`forward_dynamics`
        to rounding.

        Raises
        ------
        SingularityError
            If ``M + J_r`` is not positive definite (or not finite).
        PlantError
            As the plant's dynamics.
        """
        mass, bias = self._float_terms(q, qd)
        reflected = self._reflected_diag
        if self._has_damping:
            rhs = [t - b - d * v for t, b, d, v in zip(tau, bias, self._damping_floats, qd)]
        else:
            rhs = [t - b for t, b in zip(tau, bias)]
        if f_ext is not None:
            jt_f = (self._plant.jacobian(np.array(q, dtype=float)).T @ np.asarray(f_ext, dtype=float)).tolist()
            rhs = [r + e for r, e in zip(rhs, jt_f)]
        if self.n_joints == 3:
            (a00, a01, a02), (_, a11, a12), (_, _, a22) = mass
            r0, r1, r2 = rhs
            # L D L^T by hand (plant.kernels.coupled_solve3, the compiled step's own); "not d > 0" rejects NaN too.
            status, qdd = self._solve3(a00, a01, a02, a11, a12, a22, reflected[0], reflected[1], reflected[2], r0, r1, r2)
            if status != 0:
                raise SingularityError(f"the coupled mass matrix is not positive definite at q = {list(q)}")
            return list(qdd)
        full = [list(row) for row in mass]
        for i, j in enumerate(reflected):
            full[i][i] += j
        return _cholesky_solve_floats(full, rhs, q)

    @property
    def has_midpoint_kernel(self) -> bool:
        """Whether :meth:`kernel_midpoint_step` is available (the plant offers a kernel; see :meth:`__init__`)."""
        return self._midpoint_kernel is not None

    def kernel_midpoint_step(
        self, x: Sequence[float], motor_torque: Sequence[float], dt_s: float
    ) -> tuple[list[float], list[float]] | None:
        """One explicit-midpoint step, the motor torques held and no external force, by the plant's kernel.

        The arithmetic of ``midpoint_step_floats`` over ``Coupling.joint_torques_floats`` and
        :meth:`forward_dynamics_floats` in one call of :mod:`plant.kernels` (compiled by numba unless
        ``EPOS_HIL_NO_JIT`` is set), with the same bits.

        Parameters
        ----------
        x : sequence of 6 floats
            ``[q, qd]`` at the start of the step.
        motor_torque : sequence of 3 floats
            The motor torques held over the step (N m), mapped by the transmissions at each evaluation.
        dt_s : float
            The step (s).

        Returns
        -------
        (x_new, tau) or None
            The state at the end of the step and the joint efforts at its start; ``None`` if one of the
            kernel's checks failed (workspace, singularity, a mass matrix not positive definite, a state not
            finite): the float path then raises that check's exception with its message.

        Raises
        ------
        RuntimeError
            If the plant offers no kernel (:attr:`has_midpoint_kernel` is false).
        """
        if self._midpoint_kernel is None:
            raise RuntimeError(f"CoupledPlant: {type(self._plant).__name__} offers no midpoint kernel")
        step, params, coupled = self._midpoint_kernel
        status, x_new, tau = step(params, coupled, tuple(x), tuple(motor_torque), dt_s)
        if status != 0:
            return None
        return list(x_new), list(tau)

    def mass_and_bias(self, q: Vector, qd: Vector) -> tuple[Matrix, Vector]:
        """``M(q) + J_r`` and ``c(q, qd) + g(q) + D qd`` from one evaluation of the plant where it can."""
        mass, bias = self._terms(q, qd)
        mass = mass + self._reflected
        if self._has_damping:
            bias = bias + self._damping * np.asarray(qd, dtype=float)
        return mass, bias

    def mass_matrix(self, q: Vector) -> Matrix:
        """``M(q) + J_r``, shape ``(n, n)``."""
        return self._plant.mass_matrix(q) + self._reflected

    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """The plant's ``c(q, qd)`` (the rotors add none)."""
        return self._plant.coriolis(q, qd)

    def gravity(self, q: Vector) -> Vector:
        """The plant's ``g(q)``."""
        return self._plant.gravity(q)

    def potential_energy(self, q: Vector) -> float:
        """The plant's potential energy (J)."""
        return self._plant.potential_energy(q)

    def forward_dynamics(self, q: Vector, qd: Vector, tau: Vector, f_ext: Vector | None = None) -> Vector:
        """``qdd = (M + J_r)^-1 (tau + J^T f_ext - c - g - D qd)``."""
        mass, bias = self.mass_and_bias(q, qd)
        rhs = np.asarray(tau, dtype=float) - bias
        if f_ext is not None:
            rhs = rhs + self._plant.jacobian(q).T @ np.asarray(f_ext, dtype=float)
        try:
            return np.linalg.solve(mass, rhs)
        except np.linalg.LinAlgError as exc:
            raise SingularityError(f"the coupled mass matrix is singular at q = {q}: {exc}") from exc

    def inverse_dynamics(self, q: Vector, qd: Vector, qdd: Vector, f_ext: Vector | None = None) -> Vector:
        """``tau = (M + J_r) qdd + c + g + D qd - J^T f_ext``.

        Without ``f_ext``, for ``q`` and ``qd`` as float arrays of shape ``(3,)`` and a plant that offers
        ``mass_and_bias_kernel()``, the terms come from that kernel on floats (:meth:`inverse_dynamics_floats`):
        the same bits.
        """
        if (f_ext is None and self._terms_kernel is not None and type(q) is np.ndarray and type(qd) is np.ndarray
                and q.dtype == qd.dtype == np.float64 and q.shape == qd.shape == (3,)):  # fmt: skip
            tau = self._inverse_dynamics_kernel(q.tolist(), qd.tolist(), qdd)
            if tau is not None:
                return tau
        return self._inverse_dynamics_arrays(q, qd, qdd, f_ext)

    def inverse_dynamics_floats(self, q: Sequence[float], qd: Sequence[float], qdd: ArrayLike) -> Vector:
        """:meth:`inverse_dynamics` without an external force for ``q`` and ``qd`` as Python floats: the same bits.

        For a cyclic host's computed-torque law (hil.host.control_laws.PdComputedTorque), which has the state as
        floats already. With the plant's ``mass_and_bias_kernel()`` (n = 3) ``M`` and ``c + g`` come from one call
        of that kernel, ``M + J_r`` and ``+ D qd`` are formed entry by entry as numpy forms them, and only
        ``(M + J_r) qdd`` stays numpy's (its matrix product may fuse multiply-adds, so a float sum would not give
        its bits). Otherwise, or where the kernel reports a failed check or a value is not finite, the numpy path
        runs (and raises what it raises).

        Returns
        -------
        ndarray, shape (n,)
            ``tau``.
        """
        tau = self._inverse_dynamics_kernel(q, qd, qdd) if self._terms_kernel is not None else None
        if tau is None:
            return self._inverse_dynamics_arrays(np.array(q, dtype=float), np.array(qd, dtype=float), qdd, None)
        return tau

    def _inverse_dynamics_arrays(self, q: Vector, qd: Vector, qdd: ArrayLike, f_ext: Vector | None) -> Vector:
        mass, bias = self.mass_and_bias(q, qd)
        tau = mass @ np.asarray(qdd, dtype=float) + bias
        if f_ext is not None:
            tau = tau - self._plant.jacobian(q).T @ np.asarray(f_ext, dtype=float)
        return tau

    def _inverse_dynamics_kernel(self, q: Sequence[float], qd: Sequence[float], qdd: ArrayLike) -> Vector | None:
        """``(M + J_r) qdd + c + g + D qd``, ``M`` and ``c + g`` from the plant's kernel: the numpy path's bits.

        The kernel is ``mass_and_bias_kernel()``'s ``(fn, params)``: ``fn(params, q0, q1, q2, qd0, qd1, qd2)``
        returns ``(status, upper triangle of M, c + g)``. ``None`` (the numpy path then runs) where the state is not
        three finite values each (the plant's numpy methods check that, or differ from a compiled kernel there:
        ``math.cos(inf)`` raises), ``qdd`` is not of shape ``(3,)``, or the kernel reports a failed check (the
        numpy path raises the plant's exception).
        """
        assert self._terms_kernel is not None
        if len(q) != 3 or len(qd) != 3:
            return None
        q0, q1, q2 = q
        w0, w1, w2 = qd
        if not (math.isfinite(q0) and math.isfinite(q1) and math.isfinite(q2)
                and math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2)):  # fmt: skip
            return None
        acc = qdd if type(qdd) is np.ndarray and qdd.dtype == np.float64 else np.asarray(qdd, dtype=float)
        if acc.shape != (3,):
            return None
        fn, params = self._terms_kernel
        status, m, (b0, b1, b2) = fn(params, float(q0), float(q1), float(q2), float(w0), float(w1), float(w2))
        if status != 0:
            return None
        # M + J_r entry by entry, as numpy's mass + reflected (every entry: 0.0 added to -0.0 gives 0.0).
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._reflected_rows
        mass = [
            m[0] + r00, m[1] + r01, m[2] + r02,
            m[1] + r10, m[3] + r11, m[4] + r12,
            m[2] + r20, m[4] + r21, m[5] + r22,
        ]  # fmt: skip
        if self._has_damping:  # bias + D qd, as numpy's bias + damping * qd
            d0, d1, d2 = self._damping_floats
            b0, b1, b2 = b0 + d0 * w0, b1 + d1 * w1, b2 + d2 * w2
        # numpy's (M + J_r) @ qdd + bias: the product by numpy's BLAS (ndarray.dot reaches the same gemv as the
        # operator @ for a matrix and a vector, with less overhead per call; a float sum would not give its bits,
        # as the gemv may fuse multiply-adds), then the sum entry by entry.
        p0, p1, p2 = np.array(mass).reshape(3, 3).dot(acc).tolist()
        return np.array([p0 + b0, p1 + b1, p2 + b2])


def _cholesky_solve_floats(m: list[list[float]], b: list[float], q: Sequence[float]) -> list[float]:
    """``m^-1 b`` for a small symmetric positive-definite ``m`` on Python floats (``m = L L^T``)."""
    n = len(b)
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            acc = m[i][j] - sum(low[i][k] * low[j][k] for k in range(j))
            if i == j:
                if not acc > 0.0:
                    raise SingularityError(f"the coupled mass matrix is not positive definite at q = {list(q)}")
                low[i][i] = math.sqrt(acc)
            else:
                low[i][j] = acc / low[j][j]
    y = [0.0] * n
    for i in range(n):
        y[i] = (b[i] - sum(low[i][k] * y[k] for k in range(i))) / low[i][i]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        x[i] = (y[i] - sum(low[k][i] * x[k] for k in range(i + 1, n))) / low[i][i]
    return x


# -- the record -------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JointHistory:
    """The plant's state at the end of every plant step (every tick at the default plant step).

    Attributes
    ----------
    t_us : ndarray of int64, shape (k,)
        End of the step, simulation time in microseconds.
    q, qd : ndarray, shape (k, n)
        Joint positions and velocities at ``t_us``.
    motor_torque_nm : ndarray, shape (k, n)
        The motor torques held over the step (the drives' mean ``k_t i``).
    joint_torque : ndarray, shape (k, n)
        The joint efforts they gave at the start of the step (the efficiency chosen at its joint speeds).
    """

    t_us: NDArray[np.int64]
    q: Matrix
    qd: Matrix
    motor_torque_nm: Matrix
    joint_torque: Matrix

    @property
    def t_s(self) -> Vector:
        """``t_us`` in seconds."""
        return self.t_us * 1e-6


class _Recorder:
    """Rows of floats appended to compact ``array`` buffers (8 bytes a value, no per-row numpy call)."""

    def __init__(self, width: int) -> None:
        self._width = width
        self._rows = array("d")
        self._times = array("q")

    def append(self, t_us: int, *parts: Sequence[float]) -> None:
        self._times.append(t_us)
        rows = self._rows
        for part in parts:
            rows.extend(part)

    def extend(self, times_us: Sequence[int], rows: NDArray[np.float64]) -> None:
        """Several rows at once: ``rows`` of shape ``(len(times_us), width)``, C-contiguous float64."""
        self._times.extend(times_us)
        self._rows.frombytes(np.ascontiguousarray(rows, dtype=np.float64).tobytes())

    def history(self, n: int) -> JointHistory:
        rows = np.array(self._rows, dtype=float).reshape(-1, self._width)
        return JointHistory(
            t_us=np.array(self._times, dtype=np.int64),
            q=rows[:, :n],
            qd=rows[:, n : 2 * n],
            motor_torque_nm=rows[:, 2 * n : 3 * n],
            joint_torque=rows[:, 3 * n : 4 * n],
        )


# -- the co-simulation -------------------------------------------------------------------------------------------


class CoupledDrivePort:
    """A drive as the scheduler sees it inside a :class:`CoSimulation` (a :class:`~hil.scheduler.DriveLike`).

    Frames go to and come from the drive unchanged; ``advance`` runs the coupled ticks (all drives, the
    transmissions and the plant, once per tick whichever port is advanced first) and returns this drive's
    frames.

    Attributes
    ----------
    node_id : int
        The drive's node ID.
    drive : ShaftDrive
        The drive.
    receive : callable
        ``receive(frame)`` hands a frame taken off the bus to the drive: the drive's own ``receive`` (bound once,
        so that a frame costs no extra call on its way in).
    """

    __slots__ = ("node_id", "drive", "receive", "_cosim", "_index")

    @property
    def quiet_group(self) -> CoSimulation:
        """The co-simulation this port belongs to: a scheduler whose drives all share one runs its quiet ticks
        through :meth:`CoSimulation.run_quiet_ticks`."""
        return self._cosim

    def __init__(self, cosim: CoSimulation, index: int, drive: ShaftDrive) -> None:
        self.node_id = drive.node_id
        self.drive = drive
        self.receive: Callable[[CanFrame], None] = drive.receive
        self._cosim = cosim
        self._index = index

    def advance(self, now_us: int) -> list[CanFrame]:
        """Run the coupled ticks up to ``now_us``; return this drive's frames, in order."""
        return self._cosim._advance_port(self._index, now_us)

    def next_deadline_us(self) -> int | None:
        """The drive's next deadline (every tick)."""
        return self.drive.next_deadline_us()

    def __repr__(self) -> str:
        return f"CoupledDrivePort(node_id={self.node_id})"


class CoSimulation:
    """Drives, their transmissions and a plant, stepped together one 100 us tick at a time.

    Parameters
    ----------
    drives : sequence of ShaftDrive
        One drive per joint, in the plant's joint order (:class:`epos.EposDrive` objects that have not run
        yet); node IDs distinct. Their shafts are attached here.
    coupling : Coupling
        One transmission per joint, in the same order.
    plant : Plant
        The rigid-body model; it is wrapped in a :class:`CoupledPlant` with the drives' rotor inertias and
        viscous friction (``drive.motor_parameters``).
    q0, qd0 : array_like, shape (n,), optional
        Initial joint state. ``q0`` defaults to ``plant.home_configuration()`` where the plant has one,
        ``qd0`` to rest.
    plant_step_us : int, default DEFAULT_PLANT_STEP_US (100 us)
        Fixed plant step ``h``, a whole number of 100 us ticks.
    integrator : str, default DEFAULT_INTEGRATOR ("midpoint")
        A key of :data:`COSIM_INTEGRATORS`: ``"midpoint"``, ``"rk4"``, ``"semi-implicit-euler"``.
    clamped : bool, default False
        Start with the mechanism held (:meth:`clamp`).
    record : bool, default True
        Record the plant state after every plant step (:meth:`history`).
    external_force : callable, optional
        ``f(t_s, x) -> f_ext``: a force on the end effector in task space (a patient's hand, a contact),
        evaluated at the start of each plant step and held over it; it enters as ``J(q)^T f_ext``.

    Attributes
    ----------
    drives : tuple of ShaftDrive
        The drives, in joint order.
    ports : tuple of CoupledDrivePort
        One per drive, in node-ID order: give these to a :class:`~hil.scheduler.Scheduler`,
        :func:`hil.serve.serve_drives` or :func:`run_sync_stepped` in place of the drives.
    coupling : Coupling
    plant : CoupledPlant
        The plant with the rotors.
    plant_step_us : int

    Raises
    ------
    ValueError
        Sizes that do not match, repeated node IDs, a plant step that is not a whole positive number of
        ticks, an unknown integrator, or an initial state outside the joint limits.
    epos.errors.ConfigError
        If a drive has already run (its shaft can no longer be attached).

    Notes
    -----
    The step order is in the module docstring. Run the co-simulation through the ports, under one
    scheduler (one thread), or directly with :meth:`run_until` when no bus is involved. A
    :class:`~plant.base.PlantError` raised while stepping the plant (a workspace or singularity error)
    or a joint limit (``coupling.check_limits``) becomes a :class:`CoSimulationError` naming the time;
    the state is then left at the last good step.
    """

    #: :meth:`run_quiet_ticks` takes a ``segment`` callback (a stretch in parts, frames handed over between them).
    quiet_ticks_in_parts: Final = True

    def __init__(
        self,
        drives: Sequence[ShaftDrive],
        coupling: Coupling,
        plant: Plant,
        *,
        q0: ArrayLike | None = None,
        qd0: ArrayLike | None = None,
        plant_step_us: int = DEFAULT_PLANT_STEP_US,
        integrator: str = DEFAULT_INTEGRATOR,
        clamped: bool = False,
        record: bool = True,
        external_force: Callable[[float, Vector], ArrayLike] | None = None,
    ) -> None:
        items = tuple(drives)
        n = plant.n_joints
        if len(items) != n or coupling.n_joints != n:
            raise ValueError(
                f"CoSimulation: {len(items)} drives and {coupling.n_joints} transmissions for a plant of {n} joints"
            )
        node_ids = [d.node_id for d in items]
        if len(set(node_ids)) != n:
            raise ValueError(f"CoSimulation: drive node IDs repeat: {node_ids}")
        step = check_whole_ticks("plant_step_us", plant_step_us, TICK_US)
        if step == 0:
            raise ValueError("plant_step_us must be at least one 100 us tick")
        if integrator not in COSIM_INTEGRATORS:
            raise ValueError(f"unknown integrator {integrator!r}; known: {', '.join(sorted(COSIM_INTEGRATORS))}")
        if q0 is None:
            home = getattr(plant, "home_configuration", None)
            if not callable(home):
                raise ValueError("CoSimulation: give q0 (the plant has no home_configuration())")
            q0 = home()
        q_init = np.asarray(q0, dtype=float)
        qd_init = np.zeros(n) if qd0 is None else np.asarray(qd0, dtype=float)
        if q_init.shape != (n,) or qd_init.shape != (n,):
            raise ValueError(f"CoSimulation: q0 and qd0 must have shape ({n},), got {q_init.shape}, {qd_init.shape}")
        if not (np.all(np.isfinite(q_init)) and np.all(np.isfinite(qd_init))):
            raise ValueError("CoSimulation: q0 and qd0 must be finite")
        coupling.check_limits(q_init)

        self.drives: tuple[ShaftDrive, ...] = items
        self.coupling = coupling
        params = [d.motor_parameters for d in items]
        self.plant = CoupledPlant(
            plant,
            coupling,
            [p.rotor_inertia_kg_m2 for p in params],
            [p.viscous_friction_nm_s_rad for p in params],
        )
        self.plant_step_us: int = step
        self.integrator = integrator
        self.external_force = external_force
        self._step_fn = COSIM_INTEGRATORS[integrator]
        # The same scheme on lists of floats (same operations, same order): the per-tick path.
        self._float_step_fn = FLOAT_INTEGRATORS.get(integrator)
        # The compiled plant step (docs/cosim.md, "Compiled plant step"): the midpoint rule on a plant with a
        # kernel, in _plant_step whenever there is no external force; the same bits as the float path.
        self._kernel_step: Callable[..., tuple[list[float], list[float]] | None] | None = None
        if integrator == "midpoint" and self.plant.has_midpoint_kernel:
            self._kernel_step = self.plant.kernel_midpoint_step
        self._n = n
        self._ticks_per_step = step // TICK_US
        self._step_s = step * 1e-6
        # The state and the shafts' prediction are kept as lists of Python floats: at 10 kHz, numpy's per-call
        # overhead on 3-vectors costs more than the arithmetic. The properties below hand out arrays.
        self._x: list[float] = q_init.tolist() + qd_init.tolist()
        self._clamped = bool(clamped)
        self._release_us: int | None = None  # the time of release(): plant steps starting before it stay held
        if self._clamped:
            self._x[n:] = [0.0] * n
        theta, omega = coupling.motor_state_floats(self._x[:n], self._x[n:])
        self._theta: list[float] = theta
        self._omega: list[float] = omega
        for drive, angle, speed in zip(items, theta, omega):
            drive.attach_shaft(angle, speed)
        if self._kernel_step is not None:
            # Compile (or load from numba's cache) now, not at the first step after release: a real-time run
            # must not stall there. The result is discarded.
            self._kernel_step(self._x, [0.0] * n, self._step_s)
        self._torque_sum: list[float] = [0.0] * n
        self._alpha: list[float] = [0.0] * n
        self._ticks_in_step = 0
        self._motor_torque: list[float] = [0.0] * n
        self._f_ext: Vector | None = None
        self._next_tick_us = 0
        self._frames: list[list[CanFrame]] = [[] for _ in items]
        self._recorder = _Recorder(4 * n) if record else None
        ports = [CoupledDrivePort(self, i, d) for i, d in enumerate(items)]
        self.ports: tuple[CoupledDrivePort, ...] = tuple(sorted(ports, key=lambda p: p.node_id))
        #: Whether :meth:`run_quiet_ticks` may run: ``None`` (default) when the kernels are compiled, ``True`` or
        #: ``False`` to force it (set before the first tick; the tests compare both ways).
        self.quiet_ticks: bool | None = None
        #: The frames the drives made at the last tick of a quiet stretch (a SYNC's TxPDOs, in a stretch of one
        #: tick; the 1 kHz tasks' and services', at a whole millisecond), as ``(node_id, frame)`` in the drives'
        #: order (:meth:`run_quiet_ticks`); the scheduler sends them as that tick's and empties the list.
        self.last_tick_frames: list[tuple[int, CanFrame]] = []
        #: The frames the drives' intake made at the first tick of a quiet stretch of more than one tick (a SYNC's
        #: TxPDOs, which every other drive only latches: ``past_made``), as :attr:`last_tick_frames`; the scheduler
        #: sends them as that tick's, delivers them to the other drives and empties the list.
        self.first_tick_frames: list[tuple[int, CanFrame]] = []
        #: Whether the drives' (joint) order is ascending node IDs, so that :attr:`last_tick_frames` come in node-ID
        #: order (the scheduler sorts them otherwise).
        self.frames_in_node_order: bool = node_ids == sorted(node_ids)
        # The plant's and the shafts' state after a quiet stretch stays in the compiled loop's arrays until something
        # else needs it (_take_state): (the state array, the record's bytes, where the last row's motor torques start
        # in them); None: the lists above hold it. Consecutive stretches then hand it over without a conversion.
        self._held: tuple[Vector, memoryview, int] | None = None
        # Per quiet plan (built with it, _quiet_drives_for): each drive's begin_quiet_ticks, end_quiet_ticks, node ID
        # and its row of the plan's drive array (a memoryview, kept: a drive writes its constants into a row only when
        # the row object changes); and the plan they belong to.
        self._quiet_drives: tuple[tuple[Callable[..., Any], Callable[..., Any], int, memoryview], ...] = ()
        # and each drive's quiet_whole_ms, for a stretch that passes a whole millisecond
        self._quiet_passes: tuple[Callable[[int, float], None], ...] = ()
        # and the joints' float maps as the plan's loop reads them (for _pass_whole_ms)
        self._quiet_shafts: tuple[tuple[bool, float, float], ...] = ()
        self._quiet_drives_plan: tuple[Any, ...] | None = None
        # With it: each drive, its node ID, its latches_only and looked_at_ids (past_made's check, _made_latched).
        self._quiet_latches: tuple[tuple[Any, int, Callable[[CanFrame], bool], Callable[[], Any]], ...] = ()
        # Built (and compiled, or loaded from numba's cache) now, not at the first quiet tick: a real-time run
        # must not stall there.
        self._quiet_plan: tuple[Any, ...] | tuple[()] | None = self._make_quiet_plan()
        if self._quiet_plan:
            loop, prm, cpl, maps, state, drv, scratch = self._quiet_plan
            loop(prm, cpl, maps, state.copy(), drv.copy(), scratch, np.empty((0, 4 * n)), 0, False, self._step_s, _TICK_S)

    # -- state -------------------------------------------------------------------------------------------

    @property
    def now_us(self) -> int:
        """Time of the next coupled tick, in microseconds."""
        return self._next_tick_us

    @property
    def state(self) -> Vector:
        """The plant state ``x = [q, qd]`` at ``now_us`` as of the last plant step (a copy)."""
        if self._held is not None:
            self._take_state()
        return np.array(self._x)

    @property
    def q(self) -> Vector:
        """Joint positions (a copy)."""
        if self._held is not None:
            self._take_state()
        return np.array(self._x[: self._n])

    @property
    def qd(self) -> Vector:
        """Joint velocities (a copy)."""
        if self._held is not None:
            self._take_state()
        return np.array(self._x[self._n :])

    @property
    def motor_torques_nm(self) -> Vector:
        """The motor torques of the last plant step (a copy)."""
        if self._held is not None:
            self._take_state()
        return np.array(self._motor_torque)

    @property
    def clamped(self) -> bool:
        """Whether the mechanism is held (:meth:`clamp`)."""
        return self._clamped

    def clamp(self) -> None:
        """Hold the mechanism where it is, at rest, as a fixture or a brake would (from the next tick on).

        The joint velocities become 0 and the plant is not integrated; the drives see their shafts at
        rest and their torques go into the fixture. Use it to configure drives without the mechanism
        falling, then :meth:`release` it.
        """
        if self._held is not None:
            self._take_state()
        n = self._n
        self._clamped = True
        self._release_us = None
        self._x[n:] = [0.0] * n
        self._theta, self._omega = self.coupling.motor_state_floats(self._x[:n], self._x[n:])
        self._alpha = [0.0] * n
        self._ticks_in_step = 0
        self._torque_sum[:] = [0.0] * n

    def release(self) -> None:
        """Let the plant move again from the held state, from the next plant-step boundary on.

        With the default plant step that is the next tick; with a longer one the step in progress ends
        held, so the motion never starts before the call.
        """
        if self._clamped:
            self._clamped = False
            self._release_us = self._next_tick_us

    def history(self) -> JointHistory:
        """The plant states recorded so far (copies).

        Raises
        ------
        RuntimeError
            If the co-simulation was built with ``record=False``.
        """
        if self._recorder is None:
            raise RuntimeError("this CoSimulation was built with record=False")
        return self._recorder.history(self._n)

    # -- running -----------------------------------------------------------------------------------------

    def make_scheduler(
        self,
        *,
        sink: FrameSink | None = None,
        medium: Medium | None = None,
        monitor: FrameSink | None = None,
    ) -> Scheduler:
        """A :class:`~hil.scheduler.Scheduler` on the ports, with the drives' 100 us tick."""
        return Scheduler(self.ports, TICK_US, sink=sink, medium=medium, monitor=monitor)

    def run_until(self, t_us: int) -> list[CanFrame]:
        """Run the coupled ticks before ``t_us`` without a bus (for tests and offline runs).

        Parameters
        ----------
        t_us : int
            A whole number of ticks, not before :attr:`now_us`.

        Returns
        -------
        list of CanFrame
            The frames the drives produced, in tick order, then node-ID order within a tick.

        Raises
        ------
        ValueError
            If ``t_us`` is not a whole number of ticks or lies in the past.
        """
        target = check_whole_ticks("t_us", t_us, TICK_US)
        if target < self._next_tick_us:
            raise ValueError(f"t_us = {target} us lies before now_us = {self._next_tick_us} us")
        out: list[CanFrame] = []
        order = [p._index for p in self.ports]
        while self._next_tick_us < target:
            tick_us = self._next_tick_us
            self._tick(tick_us)
            self._next_tick_us = tick_us + TICK_US
            for index in order:
                out.extend(self._frames[index])
                self._frames[index] = []
        return out

    def _advance_port(self, index: int, now_us: int) -> list[CanFrame]:
        while self._next_tick_us <= now_us:
            tick_us = self._next_tick_us
            self._tick(tick_us)
            self._next_tick_us = tick_us + TICK_US
        frames = self._frames[index]
        if not frames:
            return []
        self._frames[index] = []
        return frames

    def _tick(self, t_us: int) -> None:
        if self._held is not None:  # after a quiet stretch: the state back into the lists this tick works on
            self._take_state()
        drives = self.drives
        frames = self._frames
        torque_sum = self._torque_sum
        # 1. the drives up to their mechanical ports: current loops from t to t + T.
        for i, drive in enumerate(drives):
            produced = drive.advance_to_port(t_us)
            if produced:
                frames[i].extend(produced)
            torque_sum[i] += drive.motor_torque_nm
        # 2. the plant at the end of its step; between steps the shafts follow the prediction.
        self._ticks_in_step += 1
        k = self._ticks_in_step
        if k == self._ticks_per_step:
            self._ticks_in_step = k = 0
            per_step = self._ticks_per_step
            motor_torque = [v / per_step for v in torque_sum]
            torque_sum[:] = [0.0] * self._n
            omega_before = self._omega
            self._plant_step(t_us + TICK_US - self.plant_step_us, motor_torque)
            n = self._n
            x = self._x
            self._theta, self._omega = self.coupling.motor_state_floats(x[:n], x[n:])
            # The shafts' mean acceleration over the step just taken predicts the next ticks' speeds.
            step_s = self._step_s
            self._alpha = [(w - w0) / step_s for w, w0 in zip(self._omega, omega_before)]
        # 3. the shafts at t + T (k ticks into the plant step), then the rest of each drive's tick. The speed
        # handed over is the one the winding holds over the next tick: the predicted mean over that tick.
        elapsed_s = k * _TICK_S
        ahead_s = elapsed_s + 0.5 * _TICK_S
        for drive, theta, omega, alpha, produced_at in zip(drives, self._theta, self._omega, self._alpha, frames):
            drive.set_shaft_state(theta + (omega + 0.5 * alpha * elapsed_s) * elapsed_s, omega + alpha * ahead_s)
            produced = drive.finish_tick()
            if produced:
                produced_at.extend(produced)

    def run_quiet_ticks(
        self, now_us: int, max_ticks: int, segment: Callable[[int, int], int] | None = None, past_made: bool = False
    ) -> int:
        """Run up to ``max_ticks`` quiet ticks from ``now_us`` in one compiled call; return how many ran (maybe 0).

        A quiet tick is one in which no drive has more to do with a frame than latch it or send what it made at once
        (a SYNC's TxPDOs), and no 1 kHz task runs before its end (``EposDrive.begin_quiet_ticks``): the scheduler
        calls this when no frame is on its way and those due at ``now_us`` have been delivered, and runs the ticks
        one by one when it returns 0. The frames of a stretch's last tick (those the frames taken in made, in a
        stretch of one tick; those of the 1 kHz tasks and services of a tick at a whole millisecond, run by the
        drives in ``end_quiet_ticks``) are left in :attr:`last_tick_frames` for the scheduler.

        The arithmetic is :meth:`_tick`'s, in the same order, compiled (:mod:`hil.cosim_kernels`): the same bits as
        ticking one by one. It applies to the default plant step (one tick) and midpoint rule, a plant with a
        compiled quiet loop (seed 003's platform, seed 000's Delta), no external force, and :class:`epos.EposDrive`
        drives (the mechanism held or not); it is off when the kernels are not compiled (``EPOS_HIL_NO_JIT``), where
        ticking one by one is faster. The plant's and the shafts' state stays in the loop's arrays after a stretch,
        where the next stretch starts from it; a tick run the ordinary way, :meth:`clamp` and the state properties
        take it back first (``_take_state``). A stretch that passes a whole millisecond (``through_ms``) runs in one
        call, the drives' 1 kHz tasks of that millisecond after it (:meth:`_pass_whole_ms`), or with ``segment`` (or
        from that very millisecond's tick) in two parts with them between (:meth:`_run_quiet_parts`).

        ``segment(start_us, ticks_left)``, if given, is called once the drives have said how many ticks are quiet,
        and again after each part of the stretch: it returns how many of the ``ticks_left`` ticks from ``start_us``
        on the next part may run (0: the stretch ends before ``start_us``). Between the parts the caller may hand
        the drives frames that :meth:`epos.EposDrive.latches_only` accepts (a timed medium's deliveries,
        :meth:`hil.scheduler.Scheduler.run_quiet`); the parts run in the same compiled state, so the ticks are the
        same as in one call. An exception from it ends the stretch after the ticks that ran and propagates.

        ``past_made`` (the ideal medium's scheduler, without ``segment``): the stretch may go on past a first tick
        whose intake made frames (a SYNC's TxPDOs) if every other drive only latches each of them
        (:meth:`epos.EposDrive.latches_only`, asked after every drive's intake); a stretch of more than one tick then
        leaves them in :attr:`first_tick_frames`, stamped with that tick, for the scheduler to send and to deliver
        to the others after the stretch (they latch them then instead of at the second tick: the same).
        """
        plan = self._quiet_plan
        if plan is None or (self.quiet_ticks and not plan):  # forced on after construction: build it now
            plan = self._quiet_plan = self._make_quiet_plan()
        if not plan or self.quiet_ticks is False or max_ticks <= 0 or now_us != self._next_tick_us:
            return 0
        if self._release_us is not None and now_us < self._release_us:
            return 0
        if self.external_force is not None or self._ticks_in_step != 0 or any(self._frames):
            return 0
        loop, prm, cpl, maps, state, drv, scratch = plan
        if self._quiet_drives_plan is not plan:
            self._quiet_drives_for(plan)
        drives = self._quiet_drives
        ticks = max_ticks
        for begin, _, _, row in drives:
            # past_made: past a first tick whose intake made frames; through_ms: the 1 kHz tasks of a whole millisecond
            # passed run after the loop or between two parts of it
            ticks = begin(now_us, ticks, row, past_made, True)
            if ticks <= 0:
                return 0
        made_first = False  # whether the drives' intake made frames (past_made: they may go past them)
        if past_made and ticks > 1:
            made_first, latched = self._made_latched()
            if not latched:
                ticks = 1  # someone does more with them at the next tick: it is delivered as usual
        pack_state, rec, rec_bytes, _ = self._quiet_buffers
        if ticks > _QUIET_RECORD_ROWS:  # never: a stretch ends at the whole millisecond after the next at the latest
            return 0
        held = self._held
        if held is None or held[0] is not state:  # the lists hold the state (or another plan's array does)
            if held is not None:
                self._take_state()
            pack_state(state, 0, *self._x, *self._theta, *self._omega, *self._alpha)  # n == 3: 15 floats
        error: BaseException | None = None
        to_ms = -now_us % SLOW_TICK_US // TICK_US + 1  # the ticks up to the next whole millisecond, that one included
        if to_ms < ticks:  # the stretch passes it: its 1 kHz tasks run there (quiet_whole_ms)
            if segment is None and to_ms > 1:  # in one call, and after it on that tick's record rows
                ran = int(loop(prm, cpl, maps, state, drv, scratch, rec, ticks, self._clamped, self._step_s, _TICK_S))
                if ran >= to_ms:
                    error = self._pass_whole_ms(now_us, to_ms)
            else:  # between two parts of the loop
                ran, error = self._run_quiet_parts(now_us, ticks, segment, to_ms)
        elif segment is None:
            ran = int(loop(prm, cpl, maps, state, drv, scratch, rec, ticks, self._clamped, self._step_s, _TICK_S))
        else:
            ran, error = self._run_quiet_parts(now_us, ticks, segment)
        if ran == 0:  # nothing ran, nothing written: the state is where it was (lists or array)
            if error is not None:
                raise error
            return 0
        recorder = self._recorder
        if recorder is not None:  # the rows the loop left, recorded: _Recorder.extend without its checks (C-contiguous
            if ran == 1:  # float64 rows); a stretch of one tick (a SYNC's): one time, appended (a range costs more)
                recorder._times.append(now_us + TICK_US)
            else:
                recorder._times.extend(range(now_us + TICK_US, now_us + (ran + 1) * TICK_US, TICK_US))
            recorder._rows.frombytes(self._quiet_record_bytes[ran])
        if made_first and ran > 1:  # the first tick's frames, apart from the last tick's (end_quiet_ticks)
            first = self.first_tick_frames
            for drive, node_id, _, _ in self._quiet_latches:
                for frame in drive.take_made_at_intake():
                    first.append((node_id, frame))
        made = self.last_tick_frames
        for _, end, node_id, row in drives:  # the rows the loop left its results in
            frames = end(now_us, ran, row)
            if frames:  # the last tick's: the frames taken in made them, or its 1 kHz tasks and services did
                for frame in frames:
                    made.append((node_id, frame))
        # The state stays in the arrays (the next stretch starts from them); _take_state moves it back to the lists.
        self._held = (state, rec_bytes, (ran - 1) * _RECORD_ROW_BYTES + _TORQUE_COLUMNS_AT)
        self._next_tick_us = now_us + ran * TICK_US
        if error is not None:
            raise error
        return ran

    def _quiet_drives_for(self, plan: tuple[Any, ...]) -> None:
        """The drives' side of ``plan`` (:attr:`_quiet_drives`): their quiet-tick methods, node IDs and rows."""
        rows = [memoryview(plan[5][i]) for i in range(len(self.drives))]
        self._quiet_drives = tuple(
            (drive.begin_quiet_ticks, drive.end_quiet_ticks, drive.node_id, row)  # type: ignore[attr-defined]
            for drive, row in zip(self.drives, rows)
        )
        self._quiet_passes = tuple(drive.quiet_whole_ms for drive in self.drives)  # type: ignore[attr-defined]
        maps = plan[3].tolist()  # each joint's (multiply, factor, offset), as the loop reads them
        self._quiet_shafts = tuple((m[0] != 0.0, m[1], m[2]) for m in maps)
        self._quiet_drives_plan = plan
        self._quiet_latches = tuple(
            (drive, drive.node_id, drive.latches_only, drive.looked_at_ids)  # type: ignore[attr-defined]
            for drive in self.drives
        )

    def _made_latched(self) -> tuple[bool, bool]:
        """Whether the drives' intake at a stretch's first tick made frames, and whether every other drive only
        latches each of them (:meth:`run_quiet_ticks`, ``past_made``): asked only for the identifiers it looks at."""
        checks = self._quiet_latches
        made = [(node_id, frames) for drive, node_id, _, _ in checks if (frames := drive.made_at_intake)]
        if not made:
            return False, True
        for _, other_id, latches_only, looked_at_ids in checks:
            wanted = looked_at_ids()
            for node_id, frames in made:
                if node_id != other_id:
                    for frame in frames:
                        if frame.can_id in wanted and not latches_only(frame):
                            return True, False
        return True, True

    def _take_state(self) -> None:
        """Take the state a quiet stretch left in its arrays (:attr:`_held`) back into the lists the ticks use.

        The plant state, the motor angles, speeds and accelerations (the state array's 15 floats) and the motor
        torques of the stretch's last record row. Called by everything that reads or writes those lists outside
        :meth:`run_quiet_ticks` (a tick run the ordinary way, :meth:`clamp`, the state properties) before it does.
        """
        assert self._held is not None
        state, rec_bytes, torques_at = self._held
        values = state.tolist()
        self._x = values[:6]
        self._theta = values[6:9]
        self._omega = values[9:12]
        self._alpha = values[12:15]
        unpack_torques = self._quiet_buffers[3]
        self._motor_torque = list(unpack_torques(rec_bytes, torques_at))
        self._held = None

    def _run_quiet_parts(
        self, now_us: int, ticks: int, segment: Callable[[int, int], int] | None, to_ms: int | None = None
    ) -> tuple[int, BaseException | None]:
        """The compiled loop of :meth:`run_quiet_ticks` in the parts ``segment`` allows (all ``ticks`` at once without
        it), and split after the first ``to_ms`` ticks if given (the stretch passes the whole millisecond there): the
        ticks run, and the exception ``segment`` or a drive raised. Each part writes its record rows after the previous
        part's (a view of the record buffer from there on), so that the stretch is recorded once, at its end.

        After the tick at the whole millisecond each drive's 1 kHz tasks run (``EposDrive.quiet_whole_ms``, with the
        shaft angle the loop left in its row), as a tick run the ordinary way runs them after its current loop and
        before the next tick (and before ``segment`` hands out the next tick's deliveries)."""
        loop, prm, cpl, maps, state, drv, scratch = self._quiet_plan
        records_from = self._quiet_records_from
        clamped, step_s = self._clamped, self._step_s
        ran = 0
        try:
            part = ticks if segment is None else segment(now_us, ticks)
            while part > 0:
                if to_ms is not None and ran < to_ms < ran + part:
                    part = to_ms - ran  # this part ends with the whole millisecond's tick
                got = int(loop(prm, cpl, maps, state, drv, scratch, records_from[ran], part, clamped, step_s, _TICK_S))
                ran += got
                if got < part or ran >= ticks:
                    break
                if ran == to_ms:
                    ms_us = now_us + (ran - 1) * TICK_US
                    for quiet_whole_ms, (_, _, _, row) in zip(self._quiet_passes, self._quiet_drives):
                        quiet_whole_ms(ms_us, row[_ANGLE_COLUMN])
                    to_ms = None
                part = ticks - ran if segment is None else segment(now_us + ran * TICK_US, ticks - ran)
        except BaseException as exc:  # the ticks that ran are taken back all the same
            return ran, exc
        return ran, None

    def _pass_whole_ms(self, now_us: int, to_ms: int) -> BaseException | None:
        """The 1 kHz tasks of the whole millisecond that a stretch from ``now_us`` ran past in one compiled call, at
        its tick ``to_ms`` (at least the second): each drive's ``EposDrive.quiet_whole_ms``, with the shaft angle the
        loop left in the drive's row after that tick, worked out again from the tick's record row and the one before
        it with :func:`hil.cosim_kernels.commit3`'s arithmetic, in the same order (the same bits); and the exception a
        drive raised. The drives grant such a stretch only when those tasks change nothing the rest of it reads
        (``EposDrive.begin_quiet_ticks``, ``through_ms``), so that running them after its ticks is running them at
        their own. An exception from a drive's tasks (a shaft angle without a count, say) propagates after the
        stretch, the other drives' tasks run all the same (each drive ends the stretch as granted)."""
        # qd of the row before (its columns 3-5), that row's other columns (6), then q and qd of the tick's row
        before = _UNPACK_WHOLE_MS_ROWS(self._quiet_buffers[2], (to_ms - 2) * _RECORD_ROW_BYTES + 3 * 8)
        step_s = self._step_s
        elapsed = 0 * _TICK_S
        ms_us = now_us + (to_ms - 1) * TICK_US
        error: BaseException | None = None
        i = 0
        for quiet_whole_ms, (multiply, factor, offset) in zip(self._quiet_passes, self._quiet_shafts):
            q, qd, qd_before = before[9 + i], before[12 + i], before[i]
            i += 1
            if multiply:  # shaft_state: the motor's angle and speed of the joint's, and those of the tick before
                theta, omega, omega_before = factor * (q - offset), factor * qd, factor * qd_before
            else:
                theta, omega, omega_before = (q - offset) / factor, qd / factor, qd_before / factor
            alpha = (omega - omega_before) / step_s
            try:
                quiet_whole_ms(ms_us, theta + (omega + 0.5 * alpha * elapsed) * elapsed)
            except BaseException as exc:  # the ticks that ran are taken back all the same
                if error is None:
                    error = exc
        return error

    def _make_quiet_plan(self) -> tuple[Any, ...] | tuple[()]:
        """The compiled quiet loop and its buffers, or ``()`` where :meth:`run_quiet_ticks` does not apply."""
        from plant import kernels
        from plant._jit import JIT_ENABLED

        from . import cosim_kernels

        loops = {
            kernels.rehab_midpoint_step: cosim_kernels.rehab_quiet_ticks,
            kernels.delta_midpoint_step: cosim_kernels.delta_quiet_ticks,
        }
        offered = self.plant._midpoint_kernel
        if not (self.quiet_ticks if self.quiet_ticks is not None else JIT_ENABLED):
            return ()
        if offered is None or self._n != 3 or self._ticks_per_step != 1:
            return ()
        if self.integrator != "midpoint" or self.coupling._limits:
            return ()
        if not all(callable(getattr(d, "begin_quiet_ticks", None)) for d in self.drives):
            return ()
        loop = loops.get(offered[0])
        if loop is None:
            from .quiet_loops import quiet_loop_for

            loop = quiet_loop_for(offered[0])  # a generated plant step (the RRR arm's): its loop is generated too
            if loop is None:
                return ()
        from epos.drive import QUIET_FIELDS

        step, prm, cpl = offered
        if JIT_ENABLED:
            # numba types a tuple argument element by element at every call (prm and cpl: some 50 floats, 1 us of
            # the call's 2.5), an array once: the same floats, so the same bits. The Python loop keeps the tuples.
            prm, cpl = np.array(prm), np.array(cpl)
        maps = np.array([[1.0 if m[0] else 0.0, m[1], m[2]] for m in self.coupling._float_maps])
        drv = np.zeros((3, QUIET_FIELDS))
        # For run_quiet_ticks: the plant's state in (x, theta, omega, alpha: 15 floats) in one call; the record rows
        # (a stretch ends at the whole millisecond after the next at the latest: 20 ticks at most), their bytes, and the motor
        # torques of one of them (columns 6-8); for _run_quiet_parts, a view of the rows from each row on (where a
        # part writes after the previous parts' rows); for recording them, the bytes of the first k rows.
        if cosim_kernels.RECORD_WIDTH != _RECORD_COLUMNS:
            raise RuntimeError(f"the quiet loops record {cosim_kernels.RECORD_WIDTH} columns, not {_RECORD_COLUMNS}")
        rec = np.zeros((_QUIET_RECORD_ROWS, _RECORD_COLUMNS))
        self._quiet_buffers = (
            struct.Struct("=15d").pack_into, rec, memoryview(rec).cast("B"), struct.Struct("=3d").unpack_from,
        )  # fmt: skip
        self._quiet_records_from = tuple(rec[k:] for k in range(len(rec)))
        rec_bytes = self._quiet_buffers[2]
        self._quiet_record_bytes = tuple(rec_bytes[: k * _RECORD_ROW_BYTES] for k in range(len(rec) + 1))
        return (loop, prm, cpl, maps, np.zeros(15), drv, np.zeros_like(drv))

    def _derivatives_floats(self, t_s: float, x: list[float], motor_torque: Sequence[float]) -> list[float]:
        """:meth:`_derivatives` on lists of floats (the per-tick path)."""
        n = self._n
        q, qd = x[:n], x[n:]
        tau = self.coupling.joint_torques_floats(motor_torque, qd)
        return qd + self.plant.forward_dynamics_floats(q, qd, tau, self._f_ext)

    def _derivatives(self, t_s: float, x: Vector, motor_torque: Vector) -> Vector:
        """``[qd, qdd]`` with the motor torques held: the transmissions act at this evaluation's speeds."""
        n = self._n
        q, qd = x[:n], x[n:]
        tau = self.coupling.joint_torques(motor_torque, qd)
        return np.concatenate([qd, self.plant.forward_dynamics(q, qd, tau, self._f_ext)])

    def _plant_step(self, start_us: int, motor_torque: list[float]) -> None:
        """Step the plant over ``[start_us, start_us + h]`` with the motor torques held, and record the result.

        The compiled step (:meth:`CoupledPlant.kernel_midpoint_step`) where it applies (see ``__init__``),
        else the float path (``midpoint_step_floats`` etc. over :meth:`_derivatives_floats`), else the numpy
        path; the same bits either way (docs/cosim.md, "Compiled plant step").
        """
        n = self._n
        x = x_start = self._x
        end_us = start_us + self.plant_step_us
        self._motor_torque = motor_torque
        joint_torque: list[float] | None = None  # the efforts at the start of the step, for the record
        if self._release_us is not None and start_us < self._release_us:
            pass  # released in the middle of this step: it ends held
        elif not self._clamped:
            t_s = start_us * 1e-6
            force = self.external_force
            self._f_ext = None if force is None else np.asarray(force(t_s, np.array(x)), dtype=float)
            try:
                if self._kernel_step is not None and force is None:
                    # The compiled step; None if one of its checks failed: the float path then runs the same
                    # arithmetic and raises that check's exception (it gives the step if it does not).
                    stepped = self._kernel_step(x, motor_torque, self._step_s)
                    if stepped is not None:
                        x_new, joint_torque = stepped
                    else:
                        x_new = self._float_step_fn(self._derivatives_floats, t_s, x, motor_torque, self._step_s)  # type: ignore[misc]
                elif self._float_step_fn is not None:
                    x_new = self._float_step_fn(self._derivatives_floats, t_s, x, motor_torque, self._step_s)
                else:
                    x_new = self._step_fn(self._derivatives, t_s, np.array(x), np.array(motor_torque), self._step_s).tolist()
                # One sum first: any NaN or inf makes it non-finite (an overflowing sum is then checked).
                if not math.isfinite(sum(x_new)) and not all(map(math.isfinite, x_new)):
                    raise PlantError(f"the state is not finite: {x_new}")
                self.coupling.check_limits_floats(x_new[:n])
            except PlantError as exc:
                raise CoSimulationError(
                    f"plant step {start_us} -> {end_us} us from q = {x[:n]}, qd = {x[n:]} failed: {exc}"
                ) from exc
            self._x = x = x_new
        if self._recorder is not None:
            if joint_torque is None:
                joint_torque = self.coupling.joint_torques_floats(motor_torque, x_start[n:])
            self._recorder.append(end_us, x[:n], x[n:], motor_torque, joint_torque)


# -- SYNC-stepped time ------------------------------------------------------------------------------------------


def _is_service_request(frame: CanFrame) -> bool:
    """NMT commands, SDO requests and node-guarding requests: frames a drive answers at once."""
    if frame.extended or frame.error:
        return False
    can_id = frame.can_id
    if frame.rtr:
        return NMT_ERROR_CONTROL_BASE < can_id <= NMT_ERROR_CONTROL_BASE + 127
    return can_id == NMT_COB_ID or SDO_RX_BASE < can_id <= SDO_RX_BASE + 127


def run_sync_stepped(
    bus: BusABC,
    system: Scheduler | Sequence[Any],
    *,
    period_us: int,
    sync_cob_id: int = _SYNC_COB_ID_DEFAULT,
    service_ticks: int = 1,
    boot: bool = True,
    max_syncs: int | None = None,
    stop_event: threading.Event | None = None,
    idle_wait_s: float = 0.002,
) -> dict[str, int]:
    """Serve drives on ``bus`` with time driven by the host's SYNCs: each SYNC advances one cycle period.

    Simulation time never follows the wall clock here; it advances only when a frame asks for it:

    - a SYNC (``sync_cob_id``, not remote) is put on the simulated bus together with every frame received
      before it, in arrival order, and the emulation runs ``period_us`` of ticks: the SYNC is delivered at
      the first of them (where the drives apply their synchronous RxPDO data and sample their synchronous
      TxPDOs, which go out at once) and the next SYNC lands exactly one period later;
    - an NMT command, an SDO request (0x601-0x67F) or a node-guarding request runs ``service_ticks`` ticks
      (default one, as :class:`~hil.host.lockstep.LockstepNetwork` does), so the drives answer a host that
      configures them before its cyclic phase;
    - any other frame (RxPDOs, heartbeats) waits, queued, for the next SYNC or service request.

    The simulated time reached is therefore ``start + boot tick + N_sync period_us + N_service
    service_ticks tick``, and every frame is delivered at a tick fixed by the order of the frames the host
    sent, not by when they arrived: a run is deterministic against an external process whatever the
    machine's load. Drives' frames are sent as each tick produces them, stamped with simulation time.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (:func:`hil.bus.open_bus`); the caller shuts it down. It must not echo the emulator's
        own frames.
    system : Scheduler or sequence of DriveLike
        The drives (``cosim.ports`` for a co-simulation, or plain drives), or a scheduler on them (its
        ``sink`` is taken over).
    period_us : int
        The communication-cycle period, a whole positive number of 100 us ticks. The EPOS2 has no
        0x1006, so the period is a parameter of the run; it must match the host's SYNC period.
    sync_cob_id : int, default 0x080
        COB-ID of the SYNC frames (the drives' 0x1005).
    service_ticks : int, default 1
        Ticks run per service request (0: they wait for the next SYNC, like other frames).
    boot : bool, default True
        Run the first tick at once if the scheduler is at time 0, so the drives send their boot-up frames
        before the host's first frame.
    max_syncs : int, optional
        Return after this many SYNCs (frames taken after the last one stay queued in the scheduler).
    stop_event : threading.Event, optional
        Set it from another thread to return; checked while waiting for frames.
    idle_wait_s : float, default 0.002
        Longest wait between two looks at an idle bus (the wait starts at a fiftieth of it and doubles
        while the bus stays quiet). Affects only the wall-clock latency, never the simulation.

    Returns
    -------
    dict
        ``start_us`` and ``now_us`` (simulation time), ``syncs``, ``service_requests``, ``ticks`` (run
        here), ``frames_in`` and ``frames_out`` (at the bus edge), ``send_errors``.

    Raises
    ------
    ValueError
        ``period_us`` not a whole positive number of ticks, ``sync_cob_id`` not an 11-bit identifier,
        ``service_ticks`` negative, ``max_syncs`` negative or ``idle_wait_s`` not positive.
    """
    from .bus.adapter import BusPort  # python-can only when serving a bus

    scheduler = system if isinstance(system, Scheduler) else Scheduler(list(system), TICK_US)
    tick_us = scheduler.tick_us
    period = check_whole_ticks("period_us (the SYNC communication-cycle period)", period_us, tick_us)
    if period == 0:
        raise ValueError("period_us (the SYNC communication-cycle period) must be at least one tick")
    try:
        cob_id = operator.index(sync_cob_id)
    except TypeError:
        raise TypeError(f"sync_cob_id must be an integer, got {sync_cob_id!r}") from None
    if not 0 < cob_id <= 0x7FF:
        raise ValueError(f"sync_cob_id must be an 11-bit identifier 0x001..0x7FF, got {cob_id:#x}")
    if operator.index(service_ticks) < 0:
        raise ValueError(f"service_ticks must not be negative, got {service_ticks}")
    if max_syncs is not None and operator.index(max_syncs) < 0:
        raise ValueError(f"max_syncs must not be negative, got {max_syncs}")
    if not (math.isfinite(idle_wait_s) and idle_wait_s > 0.0):
        raise ValueError(f"idle_wait_s must be positive, got {idle_wait_s}")
    period_ticks = period // tick_us
    port = BusPort(bus)
    scheduler.sink = port.send
    stop = stop_event if stop_event is not None else threading.Event()
    start_us = scheduler.now_us
    ticks = 0
    syncs = 0
    services = 0
    if boot and scheduler.now_us == 0:
        scheduler.step()
        ticks += 1
    shortest_wait_s = idle_wait_s / 50.0
    wait_s = shortest_wait_s
    while (max_syncs is None or syncs < max_syncs) and not stop.is_set():
        batch = port.drain(scheduler.now_us)
        if not batch:
            stop.wait(wait_s)
            wait_s = min(2.0 * wait_s, idle_wait_s)
            continue
        wait_s = shortest_wait_s
        for received in batch:
            frame = received.frame
            scheduler.inject(frame)
            if max_syncs is not None and syncs >= max_syncs:
                continue  # taken off the bus after the last SYNC: left queued in the scheduler
            if frame.can_id == cob_id and not (frame.rtr or frame.extended or frame.error):
                scheduler.step()  # the SYNC's tick, then the rest of the period (quiet ticks at once)
                scheduler.run_until(scheduler.now_us + (period_ticks - 1) * tick_us)
                ticks += period_ticks
                syncs += 1
            elif service_ticks and _is_service_request(frame):
                for _ in range(service_ticks):
                    scheduler.step()
                ticks += service_ticks
                services += 1
    return {
        "start_us": start_us,
        "now_us": scheduler.now_us,
        "syncs": syncs,
        "service_requests": services,
        "ticks": ticks,
        "frames_in": port.frames_in,
        "frames_out": port.frames_out,
        "send_errors": port.send_errors,
    }
