"""The host's cyclic loop on python canopen: SYNC, TxPDO actual values, control law, RxPDO set-points.

:class:`CyclicController` runs one control law (:mod:`hil.host.control_laws`) on a trajectory
(:mod:`hil.host.trajectories`) against EPOS2s in current mode, through canopen's PDO maps, exactly as it
would against real drives. Per SYNC period ``T`` (cycle ``k`` at ``t_k = k T`` from the first SYNC):

1. **SYNC.** ``network.sync.transmit()``. Each drive applies the RxPDO set-points of cycle ``k - 1`` (they
   are synchronous, type 1) and samples its synchronous TxPDOs: statusword 0x6041 and position actual
   0x6064 (qc), velocity actual 0x606C (rpm) and current actual 0x6078 (mA), as the layout
   :data:`hil.host.epos2.CURRENT_MODE_SYNC` maps them. In lockstep they have reached the host when the call
   returns; on a real bus the loop waits for them (at most ``tx_timeout_s``).
2. **Joint state.** Motor angle ``theta_m = 2 pi (qc - qc_0) / cpt + theta_0`` and speed
   ``omega_m = 2 pi rpm / 60``, then ``q``, ``qd`` through the transmissions (``coupling.joint_positions``,
   ``coupling.joint_velocities``). ``cpt`` is the encoder's quadcounts per turn (4 x 0x2210:01);
   ``qc_0``, ``theta_0`` are the count and motor angle at the home pose (0 unless :meth:`configure` homes).
3. **Law.** ``r = trajectory(t_k)``, ``out = law.update(t_k, q, qd, r)``: joint efforts, or for a
   voltage-output law (seed 002) the voltages, turned into the efforts the host's motor model gives at
   ``qd`` (``law.joint_torque_from_voltage``).
4. **Currents.** Motor torques ``tau_m = coupling.motor_torques_for(tau, qd)`` (the gear efficiency by power
   direction: ``L tau / eta`` when the motor drives, ``eta L tau`` when the load drives it), currents
   ``i = tau_m / k_t``, rounded to mA and clipped to the current limit (0x6410:02 unless given).
5. **RxPDO.** ``0x2030 = i`` (mA) with the controlword 0x000F in RxPDO1 of each drive, transmitted; they
   take effect at the SYNC of cycle ``k + 1``. A set-point therefore acts one period after the measurement
   it came from, for one period.
6. **Wait** for ``t_{k+1}``: in lockstep (a network with ``run_for`` and ``now_us``, as
   :class:`hil.host.lockstep.LockstepNetwork`) simulated time is run on to it; on a real bus the loop sleeps
   on the wall clock until it (``clock``/``sleep``, :func:`time.monotonic`/:func:`time.sleep` by default)
   and counts a late cycle as an overrun.

Every cycle is recorded (:class:`ControllerRecord`: time, counts, joint state, reference, law output,
efforts, currents, statuswords, missing PDOs, overruns) in numpy arrays.

What it costs: the loop reads the TxPDO values from canopen's maps and writes the set values into them with
:class:`hil.host.epos2.PdoValues` (the maps' data, decoded and encoded as ``.raw`` does, without its search
and logging), and does the conversion chain of steps 2, 4 and 5 on Python numbers, element by element as the
numpy functions below do it (the same bits; numpy's overhead per call on three joints costs several times
the arithmetic), the built-in transmissions through scalar maps of their own operations, the per-drive constants
(encoder resolution, home, torque constants, current limits) as numbers taken when they are set: they are read-only
arrays, and one assigned anew counts from the next cycle. A law that offers ``host_floats()`` (the computed-torque
laws of :mod:`hil.host.control_laws`) is given the joint state as the loop's floats through the function it returns,
which gives the bits and the state of its ``update`` or declines (None) and then ``update`` runs on arrays. The
record keeps each cycle as three flat tuples and converts them a block of cycles at a time. canopen's own work
stays what it is on a real bus: SYNC, ``PdoMap.on_message`` for every
TxPDO, ``PdoMap.transmit``'s frame for every RxPDO (its one line, the network's ``send_message``, written out while
the map's type has canopen's own).

The real-bus path is deliberately simple: the host produces the SYNC itself from a sleeping loop, so the
period jitters with the operating system's scheduling (docs/host.md: for a steady period, let a separate
SYNC producer pace the bus). Do not start canopen's own periodic services in lockstep: they run on
wall-clock threads.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import operator
import struct
import threading
import time
from collections.abc import Callable, Sequence
from math import floor, isfinite
from dataclasses import dataclass, fields
from typing import Any, Final, NamedTuple

import canopen
import numpy as np
from canopen.sdo import SdoAbortedError, SdoCommunicationError
from numpy.typing import ArrayLike, NDArray

from canopen_dict.indices import MotorDataSub, ODIndex
from canopen_dict.units import TAU, a_to_ma, lines_to_counts_per_turn
from plant.transmission import Coupling, GearTransmission, LinearTransmission

from .control_laws import _F64, ControlLaw, _ReadOnlyArray, sign_float
from .epos2 import (
    CURRENT_MODE_SYNC,
    DriveState,
    Epos2Error,
    MaxonMode,
    PdoLayout,
    PdoValues,
    _tuple_getter,
    apply_pdo_layout,
    decode_state,
    disable,
    enable,
    fault_reset,
    set_operation_mode,
)
from .trajectories import Trajectory

__all__ = [
    "CONTROLWORD_ENABLE",
    "ControllerError",
    "ControllerRecord",
    "CycleSample",
    "CyclicController",
    "currents_for_torques",
    "joint_state_from_actuals",
    "motor_angles_from_counts",
    "motor_speeds_from_rpm",
    "setpoints_ma",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The controlword the RxPDO carries every cycle: Switch On + Enable Voltage + Quick Stop off + Enable Operation.
CONTROLWORD_ENABLE = 0x000F
_SECONDS_PER_MINUTE = 60.0
_MA_PER_A = 1000  # canopen_dict.units.a_to_ma's factor
_CONTROLWORD = int(ODIndex.CONTROLWORD)
_CURRENT_SET_VALUE = int(ODIndex.CURRENT_MODE_SETTING_VALUE)


class ControllerError(RuntimeError):
    """The cyclic loop cannot go on: a drive left Operation Enabled, or the configuration is unusable.

    Attributes
    ----------
    node_id : int or None
        The drive concerned.
    statusword : int or None
        Its statusword, when a state is the cause.
    """

    def __init__(self, message: str, *, node_id: int | None = None, statusword: int | None = None) -> None:
        super().__init__(message)
        self.node_id = node_id
        self.statusword = statusword


# -- the conversion chain -------------------------------------------------------------------------------------


def motor_angles_from_counts(
    position_qc: ArrayLike, counts_per_turn: ArrayLike, *, home_qc: ArrayLike = 0, home_angle_rad: ArrayLike = 0.0
) -> Array:
    """Motor shaft angles (rad) from 0x6064 counts: ``theta_m = 2 pi (qc - qc_0) / cpt + theta_0``.

    ``counts_per_turn`` is 4 x the encoder lines (0x2210:01); ``home_qc`` and ``home_angle_rad`` (per motor)
    tie a count to a known shaft angle (0 and 0: the transmission's offset alone fixes the zero).
    """
    qc = np.asarray(position_qc, dtype=np.int64) - np.asarray(home_qc, dtype=np.int64)
    return qc * TAU / np.asarray(counts_per_turn, dtype=float) + np.asarray(home_angle_rad, dtype=float)


def motor_speeds_from_rpm(velocity_rpm: ArrayLike) -> Array:
    """Motor shaft speeds (rad/s) from 0x606C (rpm): ``omega_m = 2 pi rpm / 60``."""
    return np.asarray(velocity_rpm, dtype=float) * TAU / _SECONDS_PER_MINUTE


def joint_state_from_actuals(
    coupling: Coupling,
    position_qc: ArrayLike,
    velocity_rpm: ArrayLike,
    counts_per_turn: ArrayLike,
    *,
    home_qc: ArrayLike = 0,
    home_angle_rad: ArrayLike = 0.0,
) -> tuple[Array, Array]:
    """Joint positions and velocities from the drives' actual values, through the transmissions.

    Returns
    -------
    q, qd : ndarray, shape (n,)
        ``coupling.joint_positions(theta_m)`` and ``coupling.joint_velocities(omega_m)`` (rad or m, per s).
    """
    theta = motor_angles_from_counts(position_qc, counts_per_turn, home_qc=home_qc, home_angle_rad=home_angle_rad)
    return coupling.joint_positions(theta), coupling.joint_velocities(motor_speeds_from_rpm(velocity_rpm))


def currents_for_torques(
    coupling: Coupling, tau: ArrayLike, qd: ArrayLike, torque_constants_nm_a: ArrayLike
) -> tuple[Array, Array]:
    """Motor torques and currents that deliver the joint efforts ``tau`` at joint velocities ``qd``.

    ``tau_m = coupling.motor_torques_for(tau, qd)``: for a gear of ratio ``N`` and efficiency ``eta``,
    ``tau / (eta N)`` when ``tau qd >= 0`` (the motor drives the load) and ``eta tau / N`` when the load
    drives the motor; then ``i = tau_m / k_t``.

    Returns
    -------
    motor_torque_nm, current_a : ndarray, shape (n,)
    """
    tau_m = coupling.motor_torques_for(tau, qd)
    return tau_m, tau_m / np.asarray(torque_constants_nm_a, dtype=float)


def setpoints_ma(current_a: ArrayLike, limits_ma: ArrayLike) -> tuple[IntArray, NDArray[np.bool_]]:
    """Current set values for 0x2030: nearest mA (ties away from zero), clipped to +-``limits_ma``.

    Returns
    -------
    setpoint_ma : ndarray of int, shape (n,)
    clipped : ndarray of bool, shape (n,)
        Where the limit cut the demand.
    """
    currents = np.asarray(current_a, dtype=float)
    limits = np.broadcast_to(np.asarray(limits_ma, dtype=np.int64), currents.shape)
    raw = np.array([a_to_ma(float(i)) for i in currents.ravel()], dtype=np.int64).reshape(currents.shape)
    clipped = np.abs(raw) > limits
    return np.clip(raw, -limits, limits), clipped


# -- records ------------------------------------------------------------------------------------------------


class CycleSample(NamedTuple):
    """One cycle of the loop (see the module docstring for the order)."""

    k: int
    t_s: float  # nominal time k T of the cycle's SYNC (s)
    bus_time_s: float  # when the SYNC was sent: simulated time in lockstep, wall clock since the start otherwise
    statusword: IntArray
    position_qc: IntArray
    velocity_rpm: IntArray
    current_actual_ma: IntArray
    q: Array
    qd: Array
    reference: Any  # hil.host.trajectories.Reference
    law_output: Array  # efforts (or voltages for a voltage-output law)
    tau: Array  # joint efforts (N m or N)
    motor_torque_nm: Array
    current_demand_a: Array  # before rounding and clipping
    current_setpoint_ma: IntArray  # what 0x2030 carries
    clipped: NDArray[np.bool_]
    missing_pdos: int  # TxPDOs of this SYNC that did not arrive (their last values were used)
    overrun: bool  # the cycle started late (its period was exceeded)


@dataclass
class ControllerRecord:
    """The cycles of a run, row ``k`` = cycle ``k`` (columns: joints, or reference coordinates).

    Units: s, qc, rpm, mA, rad or m (per s, per s^2), N m or N, A.
    """

    t_s: Array
    bus_time_s: Array
    statusword: IntArray
    position_qc: IntArray
    velocity_rpm: IntArray
    current_actual_ma: IntArray
    q: Array
    qd: Array
    reference_position: Array
    reference_velocity: Array
    reference_acceleration: Array
    law_output: Array
    tau: Array
    motor_torque_nm: Array
    current_demand_a: Array
    current_setpoint_ma: IntArray
    clipped: NDArray[np.bool_]
    missing_pdos: IntArray
    overrun: NDArray[np.bool_]

    @classmethod
    def empty(cls, n_cycles: int, n_joints: int, n_reference: int) -> ControllerRecord:
        """Zero-filled arrays for ``n_cycles`` cycles."""
        def f(m: int) -> Array:
            return np.zeros((n_cycles, m))

        def i(m: int) -> IntArray:
            return np.zeros((n_cycles, m), dtype=np.int64)

        n, r = n_joints, n_reference
        return cls(
            t_s=np.zeros(n_cycles), bus_time_s=np.zeros(n_cycles), statusword=i(n), position_qc=i(n),
            velocity_rpm=i(n), current_actual_ma=i(n), q=f(n), qd=f(n), reference_position=f(r),
            reference_velocity=f(r), reference_acceleration=f(r), law_output=f(n), tau=f(n),
            motor_torque_nm=f(n), current_demand_a=f(n), current_setpoint_ma=i(n),
            clipped=np.zeros((n_cycles, n), dtype=bool), missing_pdos=np.zeros(n_cycles, dtype=np.int64),
            overrun=np.zeros(n_cycles, dtype=bool),
        )  # fmt: skip

    def put(self, row: int, sample: CycleSample) -> None:
        """Store ``sample`` in row ``row``."""
        self.t_s[row] = sample.t_s
        self.bus_time_s[row] = sample.bus_time_s
        for name in ("statusword", "position_qc", "velocity_rpm", "current_actual_ma", "q", "qd", "law_output",
                     "tau", "motor_torque_nm", "current_demand_a", "current_setpoint_ma", "clipped"):  # fmt: skip
            getattr(self, name)[row] = getattr(sample, name)
        self.reference_position[row] = sample.reference.position
        self.reference_velocity[row] = sample.reference.velocity
        self.reference_acceleration[row] = sample.reference.acceleration
        self.missing_pdos[row] = sample.missing_pdos
        self.overrun[row] = sample.overrun

    def truncated(self, n: int) -> ControllerRecord:
        """The first ``n`` cycles."""
        return ControllerRecord(**{f.name: getattr(self, f.name)[:n] for f in fields(self)})

    def as_dict(self) -> dict[str, np.ndarray]:
        """Name -> array (for ``numpy.savez``)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


class _Rows:
    """A run's record, filled from :meth:`CyclicController._cycle`'s tuples a block of cycles at a time.

    Converting each cycle's lists into array rows one by one costs more than the cycle's arithmetic; a block of
    :data:`_ROWS_PER_BLOCK` cycles is converted at once, into the record allocated for the whole run (so the
    memory held stays that of the record). Each cycle is kept as three flat tuples, its floats, its integers and its
    flags (:data:`_FLOAT_COLUMNS`, :data:`_INT_COLUMNS`, :data:`_BOOL_COLUMNS`, in their order), so that a block is
    three conversions of a table; numpy's conversion of one nested column costs about as much as that of all. The
    values are those :meth:`ControllerRecord.put` would store (a value that is an array of another shape is
    flattened, as a column's ``reshape`` did); a cycle of another width raises ``ValueError``.
    """

    def __init__(self, n_cycles: int, n_joints: int, n_reference: int) -> None:
        self._record = ControllerRecord.empty(n_cycles, n_joints, n_reference)
        self._n, self._r = n_joints, n_reference
        self._done = 0
        self._floats: list[tuple[float, ...]] = []
        self._ints: list[tuple[int, ...]] = []
        self._bools: list[tuple[bool, ...]] = []
        # Per table: (record field, first column, last column + 1, width of the field: None for one per cycle).
        self._layout: list[tuple[str, list[tuple[str, int, int, int | None]]]] = []
        self._widths: list[int] = []
        for table, columns in (("_floats", _FLOAT_COLUMNS), ("_ints", _INT_COLUMNS), ("_bools", _BOOL_COLUMNS)):
            at, spans = 0, []
            for name, width in columns:
                m = {"1": None, "n": n_joints, "r": n_reference}[width]
                size = 1 if m is None else m
                spans.append((name, at, at + size, m))
                at += size
            self._layout.append((table, spans))
            self._widths.append(at)

    def append(self, cycle: tuple[Any, ...]) -> None:
        (_, t_s, bus_time_s, statusword, position_qc, velocity_rpm, current_actual, _, _, reference, out, tau,
         tau_m, current_a, setpoint, clipped, missing, overrun, q, qd, tau_list) = cycle  # fmt: skip
        # Copies of what the law and the trajectory own (a law may reuse its output array); q, qd and the efforts'
        # list are the cycle's own. (_flat_floats inline for a 1-d float array, the trajectories' references.)
        rp, rv, ra = reference.position, reference.velocity, reference.acceleration
        rp = rp.tolist() if type(rp) is np.ndarray and rp.dtype is _F64 and rp.ndim == 1 else _flat_floats(rp)
        rv = rv.tolist() if type(rv) is np.ndarray and rv.dtype is _F64 and rv.ndim == 1 else _flat_floats(rv)
        ra = ra.tolist() if type(ra) is np.ndarray and ra.dtype is _F64 and ra.ndim == 1 else _flat_floats(ra)
        floats = (
            t_s, bus_time_s, *q, *qd, *rp, *rv, *ra, *(tau_list if tau is out else _flat_floats(out)), *tau_list,
            *tau_m, *current_a,
        )  # fmt: skip
        ints = (*statusword, *position_qc, *velocity_rpm, *current_actual, *setpoint, missing)
        bools = (*clipped, overrun)
        widths = self._widths
        if len(floats) != widths[0] or len(ints) != widths[1] or len(bools) != widths[2]:
            raise ValueError(
                f"a cycle of {len(floats)} floats, {len(ints)} integers and {len(bools)} flags does not fit the record's "
                f"{widths[0]}, {widths[1]} and {widths[2]} ({self._n} joints, {self._r} reference coordinates)"
            )
        self._floats.append(floats)
        self._ints.append(ints)
        self._bools.append(bools)
        if len(self._floats) >= _ROWS_PER_BLOCK:
            self._flush()

    def _flush(self) -> None:
        count = len(self._floats)
        if not count:
            return
        rows = slice(self._done, self._done + count)
        rec = self._record
        for (table, spans), width in zip(self._layout, self._widths):
            target_dtype = getattr(rec, spans[0][0]).dtype
            # The table's values in row order, converted one by one as np.array(table, dtype) converts them (its
            # rows are all of the table's width: append checks), without its look at the nesting.
            values = np.fromiter(_chain(getattr(self, table)), dtype=target_dtype, count=count * width)
            values = values.reshape(count, width)
            for name, first, last, m in spans:
                getattr(rec, name)[rows] = values[:, first] if m is None else values[:, first:last]
            setattr(self, table, [])
        self._done += count

    def record(self) -> ControllerRecord:
        """The cycles so far (a view of the first rows of the run's record)."""
        self._flush()
        return self._record if self._done == len(self._record) else self._record.truncated(self._done)


#: The items of a table's rows, one after the other (_Rows._flush).
_chain = itertools.chain.from_iterable


def _flat_floats(values: Any) -> list[float]:
    """``np.asarray(values, dtype=float).ravel().tolist()``, without the conversions for a 1-d float array."""
    if type(values) is np.ndarray and values.dtype is _F64 and values.ndim == 1:
        return values.tolist()  # type: ignore[no-any-return]
    return np.asarray(values, dtype=float).ravel().tolist()  # type: ignore[no-any-return]


#: The record's fields in :class:`_Rows`'s three tables, with their widths: one per cycle, per joint, per
#: reference coordinate.
_FLOAT_COLUMNS = (
    ("t_s", "1"), ("bus_time_s", "1"), ("q", "n"), ("qd", "n"), ("reference_position", "r"),
    ("reference_velocity", "r"), ("reference_acceleration", "r"), ("law_output", "n"), ("tau", "n"),
    ("motor_torque_nm", "n"), ("current_demand_a", "n"),
)  # fmt: skip
_INT_COLUMNS = (
    ("statusword", "n"), ("position_qc", "n"), ("velocity_rpm", "n"), ("current_actual_ma", "n"),
    ("current_setpoint_ma", "n"), ("missing_pdos", "1"),
)  # fmt: skip
_BOOL_COLUMNS = (("clipped", "n"), ("overrun", "1"))

#: Cycles :class:`_Rows` converts to array rows at once.
_ROWS_PER_BLOCK = 256


# -- pacing -------------------------------------------------------------------------------------------------


class _Lockstep:
    """Simulated time: the network's own clock; waiting is running the simulation."""

    def __init__(self, network: Any) -> None:
        self.network = network
        self.start_us: int | None = None

    def begin_cycle(self, k: int, period_us: int) -> tuple[float, bool]:
        now = int(self.network.now_us)
        if self.start_us is None:
            self.start_us = now
        target = self.start_us + k * period_us
        late = now > target
        if now < target:
            self.network.run_for(target - now)
            now = int(self.network.now_us)
        return (now - self.start_us) * 1e-6, late

    def wait_for(self, done: Callable[[], bool], timeout_s: float) -> bool:
        return done()  # the TxPDOs have arrived inside sync.transmit(), or not at all


class _WallClock:
    """A real bus: the wall clock paces the loop; TxPDOs arrive on canopen's receive thread."""

    def __init__(self, clock: Callable[[], float], sleep: Callable[[float], None], condition: threading.Condition) -> None:
        self.clock = clock
        self.sleep = sleep
        self.condition = condition
        self.start_s: float | None = None

    def begin_cycle(self, k: int, period_us: int) -> tuple[float, bool]:
        now = self.clock()
        if self.start_s is None:
            self.start_s = now
        target = self.start_s + k * period_us * 1e-6
        late = now > target + period_us * 1e-6  # more than a whole period behind: a missed slot
        if now < target:
            self.sleep(target - now)
        return self.clock() - self.start_s, late

    def wait_for(self, done: Callable[[], bool], timeout_s: float) -> bool:
        with self.condition:
            return self.condition.wait_for(done, timeout_s)


# -- the loop -----------------------------------------------------------------------------------------------


def _locate(layout: PdoLayout, index: int, *, rx: bool) -> int:
    for pdo in layout.rx if rx else layout.tx:
        if (index, 0) in pdo.objects:
            return pdo.number
    raise ValueError(f"PDO layout {layout.name!r} maps no 0x{index:04X} in an {'Rx' if rx else 'Tx'}PDO")


def _per_node(values: ArrayLike | None, n: int, name: str) -> Array | None:
    if values is None:
        return None
    v = np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"{name} must be finite and > 0 per drive, got {values!r}")
    return v


def _sdo_read(node: canopen.RemoteNode, index: int, sub: int, what: str) -> int:
    try:
        obj = node.sdo[index]
        var = obj if isinstance(obj, canopen.sdo.SdoVariable) else obj[sub]
        return int(var.raw)
    except (SdoAbortedError, SdoCommunicationError, KeyError) as exc:
        raise Epos2Error(f"node {node.id}: cannot read 0x{index:04X}:{sub:02X} ({what}): {exc}", node_id=node.id) from exc


#: A transmission's scalar maps as the loop applies them: ``(gear, a, b, offset, efficiency)`` with the joint
#: position ``a theta / b + offset`` and speed ``a omega / b`` of a gear (``a`` its sign, ``b`` its ratio), ``a
#: theta + offset`` and ``a omega`` of a screw (``a`` its lead), and the ideal motor torque of an effort ``e``
#: ``a e / b`` or ``a e``; None for another transmission, whose methods are called.
_TransmissionMap = tuple[bool, float, float, float, float]


def _transmission_map(transmission: Any) -> _TransmissionMap | None:
    """The loop's scalar maps of one transmission: the operations of its own methods, in their order.

    ``GearTransmission.joint_position`` is ``sign * theta / ratio + offset_rad``, ``joint_velocity``
    ``sign * omega / ratio`` and ``motor_torque_for`` starts from ``sign * tau / ratio``;
    ``LinearTransmission``'s use ``lead_m_per_rad`` (a property of the frozen fields, computed here once) as
    ``lead * theta + offset_m``, ``lead * omega`` and ``lead * force``. Both are frozen: the maps cannot go
    stale. Any other type (a subclass included) keeps its methods.
    """
    if type(transmission) is GearTransmission:
        return (True, transmission.sign, transmission.ratio, transmission.offset_rad, transmission.efficiency)
    if type(transmission) is LinearTransmission:
        return (False, transmission.lead_m_per_rad, 1.0, transmission.offset_m, transmission.efficiency)
    return None


#: canopen's own ``PdoMap.transmit`` and ``PdoMap.update``: :meth:`_DrivePdos.send` does their work itself for a map
#: whose type has them (``transmit``: ``self.pdo_node.network.send_message(self.cob_id, self.data)``; ``update``:
#: nothing while the map has no periodic task), and calls them otherwise.
_PDO_TRANSMIT: Final = canopen.pdo.base.PdoMap.transmit
_PDO_UPDATE: Final = canopen.pdo.base.PdoMap.update


class _DrivePdos:
    """One drive's canopen PDO maps as the loop uses them, through :class:`hil.host.epos2.PdoValues`.

    :meth:`read` gives the statusword, position, velocity and current actual values of the last TxPDOs
    received (0 for an object the layout does not map), decoding each frame once; :meth:`send` writes the
    controlword 0x000F and a current set value into the RxPDO maps and transmits them with canopen's
    ``PdoMap.transmit``, in PDO number order (on the inline path its one line written out, ``send_message`` of the
    map's network with its COB-ID and data, while the map's type has canopen's own).
    """

    def __init__(
        self,
        node: canopen.RemoteNode,
        tx_numbers: Sequence[int],
        rx_numbers: Sequence[int],
        tx_of: tuple[int | None, int | None, int | None, int | None],
        rx_control: int | None,
        rx_current: int,
    ) -> None:
        objects = (ODIndex.STATUSWORD, ODIndex.POSITION_ACTUAL_VALUE, ODIndex.VELOCITY_ACTUAL_VALUE,
                   ODIndex.CURRENT_ACTUAL_VALUE)  # fmt: skip
        # Per TxPDO: the objects the loop takes from it, read by one PdoValues.reader; then where each of the four
        # lands.
        wanted_of: list[tuple[int, ...]] = []
        order: list[tuple[int, int] | None] = []
        for number in tx_numbers:
            wanted_of.append(tuple(index for index, of in zip(objects, tx_of) if of == number))
        tx_values = [PdoValues(node.tpdo[number]) for number in tx_numbers]
        self._readers = [values.reader(*wanted) for values, wanted in zip(tx_values, wanted_of)]
        #: Per TxPDO: its PdoValues and the objects its reader reads (for _Actuals' reading of the frames).
        self.tx_values = tuple(zip(tx_values, (tuple(w) for w in wanted_of)))
        for index, of in zip(objects, tx_of):
            if of is None:
                order.append(None)
            else:
                which = list(tx_numbers).index(of)
                order.append((which, wanted_of[which].index(index)))
        # read(): the TxPDOs' picked values concatenated (and a 0 for an object not mapped), then one pick.
        starts = [sum(len(w) for w in wanted_of[:i]) for i in range(len(wanted_of))]
        zero = sum(len(w) for w in wanted_of)
        positions = [zero if where is None else starts[where[0]] + where[1] for where in order]
        self._pick = operator.itemgetter(*positions)
        # For _Actuals, which reads the drives together: the readers, what they return in all, and the four picks.
        self.readers = tuple(self._readers)
        self.width = zero
        self.positions = tuple(positions)
        rx = {number: PdoValues(node.rpdo[number]) for number in rx_numbers}
        # send(): the controlword and the set value as PdoValues.write_values writes them, through writers.
        control = rx[rx_control] if rx_control is not None else None
        current = rx[rx_current]
        self._write_both = current.writer(_CONTROLWORD, _CURRENT_SET_VALUE) if control is current else None
        self._write_control = control.writer(_CONTROLWORD) if control is not None and control is not current else None
        self._write_current = current.writer(_CURRENT_SET_VALUE)
        self._rx_maps = [node.rpdo[number] for number in rx_numbers]
        # send() where one RxPDO holds both: the writer's packing inline (PdoValues.packing), while the map is mapped
        # as it was now and the set value passes the writer's check: (map, its variables, their count, pack_into, the
        # offset, the set value's bounds); None: through the writer.
        self._packed: tuple[Any, ...] | None = None
        packing = current.packing(_CONTROLWORD, _CURRENT_SET_VALUE) if control is current else None
        if packing is not None:
            pack_into, at, ((low0, high0, _), (low1, high1, _)) = packing
            if low0 <= CONTROLWORD_ENABLE <= high0:  # an int: the writer's check of the controlword, once
                self._packed = (current.pdo_map, *current.bound_map, pack_into, at, low1, high1)

    def read(self) -> list[int]:
        """``[statusword, position_qc, velocity_rpm, current_ma]`` of the last TxPDOs received."""
        picked: tuple[int, ...] = ()
        for read in self._readers:
            picked += read()  # type: ignore[assignment]
        return list(self._pick(picked + (0,)))

    def send(self, current_ma: int) -> None:
        """Controlword 0x000F and ``current_ma`` into the RxPDOs, then transmit them."""
        packed = self._packed
        if packed is not None:  # the writer's work inline (see __init__), falling back on it
            pdo_map, source, count, pack_into, at, low, high = packed
            if pdo_map.map is source and len(source) == count and type(current_ma) is int and low <= current_ma <= high:
                try:
                    pack_into(pdo_map.data, at, CONTROLWORD_ENABLE, current_ma)
                except (struct.error, TypeError):  # refused before writing (writer): the writer's fallback
                    self._write_both((CONTROLWORD_ENABLE, current_ma))  # type: ignore[misc]
                else:
                    if pdo_map._task is not None or type(pdo_map).update is not _PDO_UPDATE:
                        pdo_map.update()  # (canopen's update does nothing without a periodic task)
                for rx_map in self._rx_maps:
                    if type(rx_map).transmit is _PDO_TRANSMIT:  # canopen's transmit, its one line written out
                        rx_map.pdo_node.network.send_message(rx_map.cob_id, rx_map.data)
                    else:
                        rx_map.transmit()
                return
        if self._write_both is not None:  # one RxPDO holds both (the standard layouts)
            self._write_both((CONTROLWORD_ENABLE, current_ma))
        else:
            if self._write_control is not None:
                self._write_control((CONTROLWORD_ENABLE,))
            self._write_current((current_ma,))
        for pdo_map in self._rx_maps:
            pdo_map.transmit()


class _Actuals:
    """The drives' four actual values of the last TxPDOs received, read together (what :meth:`_DrivePdos.read` gives
    per drive, regrouped by object).

    Calling it gives ``(statusword, position_qc, velocity_rpm, current_ma)``, each a tuple over the drives: every
    drive's readers' values concatenated once, then one pick (0 for an object the layout does not map).

    Where every TxPDO's map is on :class:`hil.host.epos2.PdoValues`' struct path (one struct for its frame), the
    frames are unpacked as the readers unpack them, concatenated, and picked once, without the readers' calls, as long
    as each map is still mapped as it was when this was made (the same variables, as the readers check); otherwise,
    and for a frame the struct refuses, the readers read (and raise what they raise).
    """

    def __init__(self, pdos: Sequence[_DrivePdos]) -> None:
        self._readers = tuple(read for drive in pdos for read in drive.readers)
        zero = sum(drive.width for drive in pdos)
        by_object: list[list[int]] = [[], [], [], []]
        start = 0
        for drive in pdos:
            for which, position in enumerate(drive.positions):
                by_object[which].append(zero if position == drive.width else start + position)
            start += drive.width
        n = len(pdos)
        picks = [p for column in by_object for p in column]
        self._pick = operator.itemgetter(*picks)
        self._n = n
        # The frames' path: per TxPDO (PdoValues, map, its variables' list and count as bound, the frame's unpack),
        # and the pick of the four values per drive from the frames' values concatenated (and a 0).
        self._frames: tuple[tuple[Any, ...], ...] | None = None
        frames, raw_of, at = [], [], 0
        for drive in pdos:
            for values, wanted in drive.tx_values:
                values._current()
                frame = values._frame
                if frame is None or not all(index in values._slots for index in wanted):
                    return
                frames.append((values.pdo_map, values._source, values._count, frame.unpack_from))
                raw_of.extend(at + values._slots[index] for index in wanted)
                at += len(values._variables)
        raw_of.append(at)  # the 0
        self._frames = tuple(frames)
        self._frames_pick = operator.itemgetter(*(raw_of[p] for p in picks))

    def __call__(self) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...], tuple[int, ...]]:
        frames = self._frames
        if frames is not None:
            raw: tuple[int, ...] = ()
            try:
                for pdo_map, source, count, unpack in frames:
                    if pdo_map.map is not source or len(source) != count:  # remapped: the readers bind anew
                        break
                    raw += unpack(pdo_map.data)
                else:
                    values = self._frames_pick(raw + (0,))
                    n = self._n
                    return values[:n], values[n : 2 * n], values[2 * n : 3 * n], values[3 * n :]
            except (struct.error, TypeError):
                pass  # a short frame: the readers' path (.raw raises canopen's error for it)
        picked: tuple[int, ...] = ()
        for read in self._readers:
            picked += read()  # type: ignore[assignment]
        values = self._pick(picked + (0,))
        n = self._n
        return values[:n], values[n : 2 * n], values[2 * n : 3 * n], values[3 * n :]


class _Plan(NamedTuple):
    """What a cycle takes from :class:`CyclicController`'s per-drive attributes, as Python numbers (per joint)."""

    # Per joint (_joint_plan): the transmission, or None where its scalar maps stand for it (_transmission_map),
    # then the drive's constants and the map's (a, b, offset) or (a, b, efficiency) ((1.0, 1.0, 0.0) unused).
    angles: tuple[tuple[Any, ...], ...]  # (transmission, home_qc, counts_per_turn as float, home_angle_rad, a, b, offset)
    currents: tuple[tuple[Any, ...], ...]  # (transmission, torque constant, current limit in mA, a, b, efficiency)
    counts_per_turn: list[float]
    rest_speed: list[float] | None
    # The law of the plan and its float entry (its host_floats(): update on the joint state as floats), or None.
    law: Any
    law_floats: Callable[[Sequence[float], Sequence[float], Any], list[float] | None] | None


class CyclicController:
    """The host's cyclic control loop over canopen PDOs, in lockstep or on a real bus.

    Parameters
    ----------
    network : canopen.Network
        A :class:`hil.host.lockstep.LockstepNetwork` (simulated time) or any canopen Network on a bus.
    nodes : sequence of canopen.RemoteNode
        One drive per joint, in the joints' order (``BaseNode402`` or ``RemoteNode`` with the EPOS2 EDS).
    law : ControlLaw
        The control law (:mod:`hil.host.control_laws`); its ``period_s`` must equal the SYNC period.
    trajectory : Trajectory
        The reference (:mod:`hil.host.trajectories`), in the law's ``space``.
    coupling : plant.transmission.Coupling
        The transmissions between the motors and the joints, as the host believes them.
    period_us : int
        SYNC period (us).
    motors : sequence of motor parameters, or one for all
        Objects with ``torque_constant_nm_a`` (``epos.MotorParameters``, ``plant.rrr_arm.MotorParameters``):
        ``k_t`` turns motor torque into current. The EPOS2 does not hold it.
    mode : MaxonMode
        Only :attr:`MaxonMode.CURRENT` (-3): the laws compute efforts.
    layout : PdoLayout
        The PDO layout (:data:`CURRENT_MODE_SYNC`); the loop finds 0x6041, 0x6064, 0x606C, 0x6078 in its
        TxPDOs and 0x6040, 0x2030 in its RxPDOs.
    counts_per_turn : int or sequence of int, optional
        Encoder quadcounts per motor turn; read from 0x2210:01 (x 4) by :meth:`configure` if not given.
    current_limits_ma : int or sequence of int, optional
        Host-side clipping of the set values; read from 0x6410:02 by :meth:`configure` if not given.
    tx_timeout_s : float, optional
        Real bus: how long to wait for a SYNC's TxPDOs (default: half a period).
    velocity_window : int, default 1
        How the loop measures the motor speeds: 1 takes 0x606C (rpm, the drive's count difference over 1 ms:
        30 rpm per count at 2000 qc/turn) when the layout maps it; ``N > 1``, or a layout without 0x606C,
        differences the positions of the last ``N`` SYNCs,
        ``omega = 2 pi (qc_k - qc_{k-N}) / (cpt (t_k - t_{k-N}))`` with ``t`` the SYNCs' send times
        (``N = 1``: the same resolution as 0x606C; ``N`` times finer and ``(N - 1) T / 2`` later for larger
        ``N``; fewer cycles at the start). A larger window suits laws whose damping acts on a slow motion.
    rest_speed : float or sequence of float, optional
        Joint speeds (rad/s or m/s) below which a joint counts as at rest for the gears' efficiency: there the
        power flow is chosen by the law's intent, ``tau - g(q)`` (the law's model's gravity), instead of the
        measured speed: a gear of efficiency ``eta`` holds any motor torque in ``[eta, 1 / eta] g / N`` at
        rest, and a law that breaks away must ask for the edge of that band. ``None`` (the default): the
        measured speed alone.
    stop_on_fault : bool
        Raise :class:`ControllerError` when a drive's statusword leaves Operation Enabled.
    max_missing_cycles : int or None, default 50
        Raise :class:`ControllerError` (and stop the drives, as for any error of :meth:`run`) when a drive's
        synchronous TxPDOs have not arrived in this many consecutive cycles: the law has been computing on its
        last positions for that long. ``None``: never. A TxPDO lost now and then (counted in
        ``missing_pdos``) does not trip it.
    clock, sleep : callable, optional
        Real bus only: the wall clock (s) and the sleep used to pace the loop.

    Attributes
    ----------
    record : ControllerRecord or None
        The cycles of the last :meth:`run`.
    cycle : int
        Cycles run since :meth:`start` (the next cycle's number).
    counts_per_turn, current_limits_ma, home_qc, home_angle_rad, torque_constants_nm_a, rest_speed : ndarray
        Per drive (None where not known or not used); read-only arrays: assign a new array to change one (it is
        copied). The loop takes their values as Python numbers once, when one of them is assigned, not every
        cycle (:class:`hil.host.control_laws._ReadOnlyArray`).
    """

    # The loop's per-drive constants: the conversions each cycle makes of them (np.asarray(..., dtype).tolist()),
    # made when they are set (None: as given).
    counts_per_turn = _ReadOnlyArray(None, drops="_plan")
    current_limits_ma = _ReadOnlyArray(np.int64, drops="_plan")
    home_qc = _ReadOnlyArray(np.int64, drops="_plan")
    home_angle_rad = _ReadOnlyArray(float, drops="_plan")
    torque_constants_nm_a = _ReadOnlyArray(None, drops="_plan")
    rest_speed = _ReadOnlyArray(None, drops="_plan")
    _plan: _Plan | None = None

    def __init__(
        self,
        network: canopen.Network,
        nodes: Sequence[canopen.RemoteNode],
        law: ControlLaw,
        trajectory: Trajectory,
        coupling: Coupling,
        *,
        period_us: int,
        motors: Any,
        mode: MaxonMode | int = MaxonMode.CURRENT,
        layout: PdoLayout = CURRENT_MODE_SYNC,
        counts_per_turn: int | Sequence[int] | None = None,
        current_limits_ma: int | Sequence[int] | None = None,
        tx_timeout_s: float | None = None,
        velocity_window: int = 1,
        rest_speed: float | Sequence[float] | None = None,
        stop_on_fault: bool = True,
        max_missing_cycles: int | None = 50,
        clock: Callable[[], float] | None = None,
        sleep: Callable[[float], None] | None = None,
    ) -> None:
        if mode != MaxonMode.CURRENT:
            raise ValueError(f"CyclicController runs current mode (MaxonMode.CURRENT = -3) only, got mode {mode!r}")
        if isinstance(period_us, bool) or not isinstance(period_us, int) or period_us <= 0:
            raise ValueError(f"period_us must be a positive integer of microseconds, got {period_us!r}")
        self.nodes = list(nodes)
        n = len(self.nodes)
        if n == 0:
            raise ValueError("CyclicController needs at least one node")
        if coupling.n_joints != n:
            raise ValueError(f"the coupling has {coupling.n_joints} joints for {n} nodes")
        law_joints = getattr(law, "n_joints", n)
        if law_joints != n:
            raise ValueError(f"the law drives {law_joints} joints, there are {n} nodes")
        law_period = getattr(law, "period_s", None)
        if law_period is not None and not math.isclose(law_period, period_us * 1e-6, rel_tol=1e-12):
            raise ValueError(f"the law's period is {law_period} s, the SYNC period {period_us * 1e-6} s")
        law_space, traj_space = getattr(law, "space", None), getattr(trajectory, "space", None)
        if law_space is not None and traj_space is not None and law_space != traj_space:
            raise ValueError(f"the law expects a {law_space}-space reference, the trajectory is in {traj_space} space")
        self.output = getattr(law, "output", "torque")
        if self.output == "voltage" and not callable(getattr(law, "joint_torque_from_voltage", None)):
            raise ValueError("a voltage-output law must provide joint_torque_from_voltage(voltage, qd)")
        motor_list = list(motors) if isinstance(motors, (list, tuple)) else [motors] * n
        if len(motor_list) != n:
            raise ValueError(f"{len(motor_list)} motors for {n} nodes")
        self.torque_constants_nm_a = np.array([float(m.torque_constant_nm_a) for m in motor_list])
        if not np.all(self.torque_constants_nm_a > 0):
            raise ValueError(f"torque constants must be > 0, got {self.torque_constants_nm_a.tolist()}")
        self.network = network
        self.law = law
        self.trajectory = trajectory
        self.coupling = coupling
        self.period_us = period_us
        self.layout = layout
        self.counts_per_turn = None if counts_per_turn is None else np.broadcast_to(
            np.asarray(counts_per_turn, dtype=np.int64), (n,)
        ).copy()
        if self.counts_per_turn is not None and np.any(self.counts_per_turn <= 0):
            raise ValueError(f"counts_per_turn must be > 0, got {counts_per_turn!r}")
        limits = _per_node(current_limits_ma, n, "current_limits_ma")
        self.current_limits_ma = None if limits is None else limits.astype(np.int64)
        self.tx_timeout_s = 0.5 * period_us * 1e-6 if tx_timeout_s is None else float(tx_timeout_s)
        self.stop_on_fault = stop_on_fault
        if max_missing_cycles is not None and (
            isinstance(max_missing_cycles, bool) or not isinstance(max_missing_cycles, int) or max_missing_cycles < 1
        ):
            raise ValueError(f"max_missing_cycles must be a whole number of cycles >= 1 or None, got {max_missing_cycles!r}")
        self.max_missing_cycles = max_missing_cycles
        self._missing_run = [0] * n  # per drive: consecutive cycles with a synchronous TxPDO missing
        if isinstance(velocity_window, bool) or not isinstance(velocity_window, int) or velocity_window < 1:
            raise ValueError(f"velocity_window must be a whole number of cycles >= 1, got {velocity_window!r}")
        self.velocity_window = velocity_window
        self.rest_speed = _per_node(rest_speed, n, "rest_speed")
        model = getattr(law, "model", None)
        self._gravity = getattr(model, "gravity", None) if self.rest_speed is not None else None
        self._positions: list[tuple[float, list[int]]] = []
        self._speed_rpm = [0.0] * n  # motor_speed_rpm
        self._transmissions = coupling.transmissions
        self._maps = [_transmission_map(t) for t in self._transmissions]
        self.home_qc = np.zeros(n, dtype=np.int64)
        self.home_angle_rad = np.zeros(n)
        # Where the layout puts what the loop reads and writes.
        self._tx_status = _locate(layout, ODIndex.STATUSWORD, rx=False)
        self._tx_position = _locate(layout, ODIndex.POSITION_ACTUAL_VALUE, rx=False)
        try:
            self._tx_velocity: int | None = _locate(layout, ODIndex.VELOCITY_ACTUAL_VALUE, rx=False)
        except ValueError:  # no 0x606C: the speeds come from the positions (velocity_window)
            self._tx_velocity = None
        try:
            self._tx_current: int | None = _locate(layout, ODIndex.CURRENT_ACTUAL_VALUE, rx=False)
        except ValueError:
            self._tx_current = None
        self._rx_current = _locate(layout, ODIndex.CURRENT_MODE_SETTING_VALUE, rx=True)
        try:
            self._rx_control: int | None = _locate(layout, ODIndex.CONTROLWORD, rx=True)
        except ValueError:
            self._rx_control = None
        self._tx_numbers = sorted({self._tx_status, self._tx_position} | ({self._tx_velocity, self._tx_current} - {None}))  # type: ignore[operator]
        self._rx_numbers = sorted({self._rx_current} | ({self._rx_control} - {None}))  # type: ignore[operator]
        # Reception counters of the TxPDOs (filled by canopen's PDO callbacks, on its receive thread on a bus).
        self._condition = threading.Condition()
        # The loop waits, each SYNC, for the synchronous TxPDOs only; an event-driven one (a statusword sent on
        # change, say) keeps its last value between frames.
        self._tx_sync_numbers = [
            number for number in self._tx_numbers
            if (pdo := layout.tx_pdo(number)) is not None and 1 <= pdo.transmission_type <= 240
        ]  # fmt: skip
        if not self._tx_sync_numbers:
            raise ValueError(f"layout {layout.name!r} has no synchronous TxPDO for the loop to wait for")
        # Reception counters, one per drive and TxPDO number (flat: drive j, PDO p at j * stride + p).
        self._stride = stride = max(self._tx_numbers) + 1
        self._received = [0] * (n * stride)
        # The counters of the synchronous TxPDOs, taken before and after a SYNC (a tuple, even of one).
        self._expected = _tuple_getter([j * stride + number for j in range(n) for number in self._tx_sync_numbers])
        self._status_slots = [j * stride + self._tx_status for j in range(n)] if self._tx_status in self._tx_sync_numbers else None
        self._subscribed = False
        # canopen's PDO maps as the loop reads and writes them (PdoValues), bound on the first start or step.
        self._pdos: list[_DrivePdos] = []
        deferred = getattr(network, "deferred", None)
        self._deferred: Callable[[], Any] | None = deferred if callable(deferred) else None
        lockstep = callable(getattr(network, "run_for", None)) and hasattr(network, "now_us")
        self.lockstep = lockstep
        self._pacer: _Lockstep | _WallClock = (
            _Lockstep(network)
            if lockstep
            else _WallClock(clock or time.monotonic, sleep or time.sleep, self._condition)
        )
        self.cycle = 0
        self.record: ControllerRecord | None = None

    # -- set-up -------------------------------------------------------------------------------------------

    @property
    def n_joints(self) -> int:
        return len(self.nodes)

    def configure(self, *, home_q: ArrayLike | None = None, enable_drives: bool = True) -> None:
        """Bring the drives into cyclic current mode: the usual EPOS2 sequence over SDO and NMT.

        Per drive: fault reset, operation mode -3 (current), the PDO layout (in NMT Pre-operational), the
        encoder resolution 0x2210:01 and the output current limit 0x6410:02 when they were not given; then
        0x2030 = 0 over SDO, NMT Operational, the RxPDO buffers set to controlword 0x000F and 0 mA, and
        (``enable_drives``) Operation Enabled.

        Parameters
        ----------
        home_q : array_like, optional
            The joints' positions now (the robot at a known pose, e.g. seed 003's home): the counts read now
            from 0x6064 become that pose (``qc_0``, ``theta_0 = coupling.motor_angles(home_q)``). Without it
            a count of 0 is motor angle 0.
        enable_drives : bool
            Enable the power stages (:func:`hil.host.epos2.enable`).

        Raises
        ------
        Epos2Error
            A drive refuses or does not answer.
        """
        for node in self.nodes:
            fault_reset(node)
            set_operation_mode(node, MaxonMode.CURRENT)
            apply_pdo_layout(node, self.layout)
        n = self.n_joints
        if self.counts_per_turn is None:
            self.counts_per_turn = np.array(
                [lines_to_counts_per_turn(_sdo_read(node, ODIndex.SENSOR_CONFIGURATION, 1, "encoder pulse number"))
                 for node in self.nodes], dtype=np.int64)  # fmt: skip
        if self.current_limits_ma is None:
            self.current_limits_ma = np.array(
                [_sdo_read(node, ODIndex.MOTOR_DATA, MotorDataSub.OUTPUT_CURRENT_LIMIT, "output current limit")
                 for node in self.nodes], dtype=np.int64)  # fmt: skip
        if home_q is not None:
            q0 = np.asarray(home_q, dtype=float)
            if q0.shape != (n,):
                raise ValueError(f"home_q must have shape ({n},), got {q0.shape}")
            self.home_qc = np.array(
                [_sdo_read(node, ODIndex.POSITION_ACTUAL_VALUE, 0, "position actual") for node in self.nodes],
                dtype=np.int64,
            )
            self.home_angle_rad = self.coupling.motor_angles(q0)
        for node in self.nodes:
            # A set value left from an earlier run would act the moment the power stage is enabled.
            node.sdo[ODIndex.CURRENT_MODE_SETTING_VALUE].raw = 0
            node.nmt.state = "OPERATIONAL"
            self._preload(node, 0)
            if enable_drives:
                enable(node, halt=False)

    def _preload(self, node: canopen.RemoteNode, current_ma: int) -> None:
        if self._rx_control is not None:
            node.rpdo[self._rx_control][ODIndex.CONTROLWORD].raw = CONTROLWORD_ENABLE
        node.rpdo[self._rx_current][ODIndex.CURRENT_MODE_SETTING_VALUE].raw = int(current_ma)

    def _subscribe(self) -> None:
        if self._subscribed:
            return
        for j, node in enumerate(self.nodes):
            for number in self._tx_numbers:
                node.tpdo[number].add_callback(self._counter(j * self._stride + number))
        self._pdos = [
            _DrivePdos(node, self._tx_numbers, self._rx_numbers, (self._tx_status, self._tx_position, self._tx_velocity,
                       self._tx_current), self._rx_control, self._rx_current)
            for node in self.nodes
        ]  # fmt: skip
        self._actuals = _Actuals(self._pdos)
        self._subscribed = True

    def _make_plan(self) -> _Plan:
        """The per-drive attributes as a cycle uses them (:class:`_Plan`), kept until one of them is assigned.

        Needs the encoder resolution and current limits (:meth:`start` raises without them) and binds the PDO maps.
        """
        if self.counts_per_turn is None or self.current_limits_ma is None:
            self.start()
        assert self.counts_per_turn is not None and self.current_limits_ma is not None
        self._subscribe()
        cpt = np.asarray(self.counts_per_turn, dtype=float).tolist()
        unused = (1.0, 1.0, 0.0)
        transmissions = [None if fmap is not None else t for fmap, t in zip(self._maps, self._transmissions)]
        plan = _Plan(
            angles=tuple(
                (t, p0, c, a0, *(unused if fmap is None else fmap[1:4]))
                for t, fmap, p0, c, a0 in zip(transmissions, self._maps, np.asarray(self.home_qc, dtype=np.int64).tolist(),
                                              cpt, np.asarray(self.home_angle_rad, dtype=float).tolist())
            ),
            currents=tuple(
                (t, kt, limit, *(unused if fmap is None else (fmap[1], fmap[2], fmap[4])))
                for t, fmap, kt, limit in zip(transmissions, self._maps, self.torque_constants_nm_a.tolist(),
                                              np.asarray(self.current_limits_ma, dtype=np.int64).tolist())
            ),
            counts_per_turn=cpt,
            rest_speed=None if self.rest_speed is None else self.rest_speed.tolist(),
            law=self.law,
            law_floats=host_floats() if callable(host_floats := getattr(self.law, "host_floats", None)) else None,
        )  # fmt: skip
        self._plan = plan
        return plan

    def _counter(self, slot: int) -> Callable[[Any], None]:
        received = self._received
        if self.lockstep:
            # A lockstep network has no receive thread: canopen calls back from within the send.
            def count(_map: Any) -> None:
                received[slot] += 1

            return count
        condition = self._condition

        def count_and_notify(_map: Any) -> None:
            with condition:
                received[slot] += 1
                condition.notify_all()

        return count_and_notify

    def start(self) -> None:
        """Reset the law and the cycle count; the next :meth:`step` is cycle 0 at ``t = 0``."""
        if self.counts_per_turn is None or self.current_limits_ma is None:
            raise ControllerError(
                "the encoder resolution and current limits are unknown: give counts_per_turn and "
                "current_limits_ma, or call configure() first"
            )
        self._subscribe()
        self._plan = None  # taken again from the attributes at the first cycle
        self.law.reset()
        self.cycle = 0
        self._positions = []
        self._missing_run = [0] * len(self.nodes)
        if isinstance(self._pacer, _Lockstep):
            self._pacer.start_us = None
        else:
            self._pacer.start_s = None

    @property
    def motor_speed_rpm(self) -> Array:
        """The motor speeds (rpm) the last cycle measured (0x606C or the position differences), shape ``(n,)``."""
        return np.array(self._speed_rpm, dtype=float)

    # -- one cycle ------------------------------------------------------------------------------------------

    def step(self) -> CycleSample:
        """Run one cycle (module docstring, steps 1-6 up to the wait for the next period) and return it."""
        (k, t_s, bus_time_s, statusword, position_qc, velocity_rpm, current_actual, q, qd, reference, out, tau,
         tau_m, current_a, setpoint, clipped, missing, overrun, q_list, qd_list, tau_list) = self._cycle()  # fmt: skip
        if out is None:  # the law ran on the floats (_cycle, step 3)
            q, qd = np.array(q_list), np.array(qd_list)
            out = tau = np.array(tau_list)
        return CycleSample(
            k=k, t_s=t_s, bus_time_s=bus_time_s, statusword=np.array(statusword, dtype=np.int64),
            position_qc=np.array(position_qc, dtype=np.int64), velocity_rpm=np.array(velocity_rpm, dtype=np.int64),
            current_actual_ma=np.array(current_actual, dtype=np.int64), q=q, qd=qd, reference=reference,
            law_output=out, tau=tau if tau is out else np.asarray(tau, dtype=float), motor_torque_nm=np.array(tau_m),
            current_demand_a=np.array(current_a), current_setpoint_ma=np.array(setpoint, dtype=np.int64),
            clipped=np.array(clipped, dtype=bool), missing_pdos=missing, overrun=overrun,
        )  # fmt: skip

    def _cycle(self, ahead: bool = False) -> tuple[Any, ...]:
        """One cycle: the fields of :class:`CycleSample` in its order, as Python numbers and tuples or lists (the
        joint state, the law's output and its efforts as arrays, or all four None where the law ran on the floats),
        then ``q``, ``qd`` and the efforts as lists of floats; :meth:`step` and :meth:`run` make the arrays.

        The arithmetic is that of :func:`joint_state_from_actuals`, :func:`currents_for_torques` and
        :func:`setpoints_ma`, element by element in the same order, so the results are the same to the bit; on
        three joints numpy's overhead per call would cost several times the arithmetic. The per-drive constants
        come from the plan (:meth:`_make_plan`) as Python numbers.
        """
        plan = self._plan
        if plan is None:
            plan = self._make_plan()
        k = self.cycle
        bus_time_s, overrun = self._pacer.begin_cycle(k, self.period_us)
        t_s = k * self.period_us / 1_000_000  # correctly rounded: k T in seconds
        # 1. SYNC: the drives apply the last set-points and sample their actual values.
        received, expected = self._received, self._expected
        # Lockstep, when the next cycle follows at once (run): the next period's start, for steps 1 and 5 (the pacer's
        # start is set by begin_cycle above and cleared only by start()).
        pacer = self._pacer
        next_us = None
        if ahead and isinstance(pacer, _Lockstep) and pacer.start_us is not None:
            next_us = pacer.start_us + (k + 1) * self.period_us
        if self.lockstep:
            before = received.copy()
            if next_us is not None:
                # Until the next period only the RxPDOs of step 5, which the drives only latch: the simulation may
                # run on to it in the SYNC's run (LockstepNetwork.look_ahead), the host's times as without.
                look_ahead = getattr(self.network, "look_ahead", None)
                if look_ahead is not None:
                    look_ahead(next_us)
            self.network.sync.transmit()  # the TxPDOs have arrived when it returns, or not at all
            missing = sum(map(operator.le, expected(received), expected(before)))
        else:
            with self._condition:
                before = received.copy()
            self.network.sync.transmit()
            self._pacer.wait_for(lambda: all(map(operator.gt, expected(received), expected(before))), self.tx_timeout_s)
            with self._condition:
                missing = sum(map(operator.le, expected(received), expected(before)))
        if missing or any(self._missing_run):
            self._watch_feedback(k, t_s, received, before)
        # 2. Joint state from the TxPDOs (the values canopen holds, each frame decoded once).
        statusword, position_qc, velocity_rpm, current_actual = self._actuals()
        if self.stop_on_fault:
            for sw in statusword:  # _check_states only for a drive not in Operation Enabled (its first check, inline)
                if sw & 0x006F != 0x0027:
                    self._check_states(k, t_s, statusword, received, before)
                    break
        if self.velocity_window > 1 or self._tx_velocity is None:
            speeds_rpm: Sequence[float] = self._windowed_rpm(position_qc, bus_time_s, plan.counts_per_turn)
        else:
            speeds_rpm = velocity_rpm
        # theta_m = 2 pi (qc - qc_0) / cpt + theta_0, omega_m = 2 pi rpm / 60, then the transmissions.
        # The transmissions' own operations through their maps (_transmission_map): the same bits (a screw's b is
        # 1.0, and a division by 1.0 is exact: a theta / 1.0 is a theta).
        q_list, qd_list, speeds = [], [], []
        for (t, p0, c, a0, a, b, offset), p, v in zip(plan.angles, position_qc, speeds_rpm):
            v = float(v)
            speeds.append(v)
            angle = (p - p0) * TAU / c + a0
            omega = v * TAU / _SECONDS_PER_MINUTE
            if t is None:
                q_list.append(a * angle / b + offset)
                qd_list.append(a * omega / b)
            else:
                q_list.append(t.joint_position(angle))
                qd_list.append(t.joint_velocity(omega))
        self._speed_rpm = speeds
        # 3. The law: on the floats where it offers that for its update (host_floats: the same bits and state), its
        # efforts then the cycle's q, qd, output and efforts (None here: step makes the arrays); else on arrays.
        reference = self.trajectory(t_s)
        law_floats = plan.law_floats
        tau_list = None
        if law_floats is not None and plan.law is self.law and self.output == "torque":
            tau_list = law_floats(q_list, qd_list, reference)
        if tau_list is None:
            q, qd = np.array(q_list), np.array(qd_list)
            out = self.law.update(t_s, q, qd, reference)
            if type(out) is not np.ndarray or out.dtype is not _F64:  # (asarray returns another float64 array itself)
                out = np.asarray(out, dtype=float)
            tau = out if self.output == "torque" else self.law.joint_torque_from_voltage(out, qd)  # type: ignore[attr-defined]
            tau_list = out.tolist() if tau is out else np.asarray(tau, dtype=float).tolist()
        else:
            q = qd = out = tau = None
        # 4. Currents.
        qd_branch = qd_list if plan.rest_speed is None else self._branch_speeds(
            np.array(q_list) if q is None else q, tau_list, qd_list, plan.rest_speed
        )  # fmt: skip
        tau_m, current_a, setpoint, clipped = [], [], [], []
        for (t, kt, limit, a, b, efficiency), e, v in zip(plan.currents, tau_list, qd_branch):
            if t is None:
                ideal = a * e / b
                # the gear's efficiency by the power's direction (plant.transmission's _motor_from_effort: the signs
                # of e and v opposite; a NaN has no sign there either)
                m = efficiency * ideal if (e > 0.0 and v < 0.0) or (e < 0.0 and v > 0.0) else ideal / efficiency
            else:
                m = t.motor_torque_for(e, v)
            i = m / kt
            # ma = a_to_ma(i), inline for a finite float: canopen_dict.units.round_half_away(i * 1000), ties away
            # from zero (the others, a NaN or an infinity among them, through a_to_ma and its error)
            x = i * _MA_PER_A
            if type(x) is float and isfinite(x):
                magnitude = abs(x)
                ma = floor(magnitude)
                if magnitude - ma >= 0.5:  # exact: magnitude - floor(magnitude) is
                    ma += 1
                if x < 0:
                    ma = -ma
            else:
                ma = a_to_ma(i)
            tau_m.append(m)
            current_a.append(i)
            if abs(ma) > limit:
                clipped.append(True)
                setpoint.append(limit if ma > 0 else -limit)
            else:
                clipped.append(False)
                setpoint.append(ma)
        # 5. RxPDOs: applied at the next SYNC; queued together, as a CAN controller takes them. Lockstep, when the
        # next cycle follows at once (run), the simulation runs on to its start in the same run (one stretch of
        # quiet ticks): the same ticks as running there at the next cycle's start.
        deferred = self._deferred  # (_batch(next_us) written out)
        with contextlib.nullcontext() if deferred is None else deferred() if next_us is None else deferred(next_us):
            for drive, ma in zip(self._pdos, setpoint):
                drive.send(ma)
        self.cycle = k + 1
        return (k, t_s, bus_time_s, statusword, position_qc, velocity_rpm, current_actual, q, qd, reference, out, tau,
                tau_m, current_a, setpoint, clipped, missing, overrun, q_list, qd_list, tau_list)  # fmt: skip

    def _watch_feedback(self, k: int, t_s: float, received: list[int], before: list[int]) -> None:
        """Count each drive's consecutive cycles without its synchronous TxPDOs; raise at ``max_missing_cycles``."""
        stride = self._stride
        runs = self._missing_run
        for j in range(len(runs)):
            lost = any(received[j * stride + number] <= before[j * stride + number] for number in self._tx_sync_numbers)
            runs[j] = runs[j] + 1 if lost else 0
            limit = self.max_missing_cycles
            if limit is not None and runs[j] >= limit:
                node = self.nodes[j]
                raise ControllerError(
                    f"node {node.id}: no TxPDO in {runs[j]} consecutive cycles (cycle {k}, t = {t_s:.4f} s): the "
                    "law has been running on the last positions; stopping",
                    node_id=node.id,
                )

    def _check_states(
        self, k: int, t_s: float, statusword: Sequence[int], received: list[int], before: list[int]
    ) -> None:
        """Raise :class:`ControllerError` for a drive whose statusword of this cycle is not Operation Enabled."""
        status_slots = self._status_slots
        for j, sw in enumerate(statusword):
            # (sw & 0x006F) == 0x0027 is exactly decode_state's OPERATION_ENABLED (its bit-5 rule never applies
            # to that pattern); the others are decoded, for the message.
            if sw & 0x006F == 0x0027:
                continue
            if status_slots is not None and received[status_slots[j]] <= before[status_slots[j]]:
                continue  # this cycle's statusword did not arrive (counted as missing): judge the drive by the next
            state = decode_state(int(sw))
            if state is not DriveState.OPERATION_ENABLED:
                node = self.nodes[j]
                raise ControllerError(
                    f"node {node.id}: cycle {k} (t = {t_s:.4f} s): the drive is in {state.name} "
                    f"(statusword 0x{int(sw):04X}), not OPERATION_ENABLED",
                    node_id=node.id,
                    statusword=int(sw),
                )

    def _branch_speeds(self, q: Array, tau: list[float], qd: list[float], rest_speed: list[float]) -> list[float]:
        """The speeds that pick the gears' power direction (``rest_speed``): at rest, the sign of ``tau - g(q)``."""
        n = len(qd)
        hold = np.asarray(self._gravity(q), dtype=float).tolist() if callable(self._gravity) else [0.0] * n
        return [sign_float(e - h) * r if abs(v) < r else v for e, h, r, v in zip(tau, hold, rest_speed, qd)]

    def _windowed_rpm(self, position_qc: Sequence[int], sync_s: float, cpt: list[float]) -> list[float]:
        """Motor speeds (rpm, as a float) from the positions of the last ``velocity_window`` SYNCs.

        The drives sample at each SYNC, so the time between samples is the time between the SYNCs as sent
        (``sync_s``, the cycle's bus time): a late cycle does not read as a faster shaft.
        """
        history = self._positions
        history.append((sync_s, list(position_qc)))
        if len(history) > self.velocity_window + 1:
            del history[0]
        span = len(history) - 1
        if span == 0:
            return [0.0] * self.n_joints
        elapsed_s = history[-1][0] - history[0][0]
        if not elapsed_s > 0.0:
            elapsed_s = span * self.period_us * 1e-6
        return [
            (p1 - p0) / c * _SECONDS_PER_MINUTE / elapsed_s for p1, p0, c in zip(history[-1][1], history[0][1], cpt)
        ]

    def run(
        self,
        duration_s: float | None = None,
        *,
        cycles: int | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> ControllerRecord:
        """:meth:`start`, then run ``cycles`` cycles (or ``round(duration_s / T)``) and record them.

        Parameters
        ----------
        duration_s : float, optional
            Run length (s); exactly one of ``duration_s`` and ``cycles``.
        cycles : int, optional
            Number of cycles.
        progress : callable, optional
            Called as ``progress(done, total)`` after each cycle. In lockstep without it, a cycle's wait for the next
            (:meth:`step`'s last step) runs in the same call as its RxPDOs (``LockstepNetwork.deferred(until_us)``),
            and with the ideal medium in its SYNC's (``LockstepNetwork.look_ahead``: only the RxPDOs follow, which
            the drives only latch): the same ticks and records; with it, each cycle stops after its RxPDOs as
            :meth:`step` does, so that the callback sees the simulation there.

        Returns
        -------
        ControllerRecord
            Also kept as :attr:`record` (empty while the run goes on). If a cycle or ``progress`` raises (a drive
            left Operation Enabled, the law met a singularity, the bus failed, Ctrl-C), every drive is sent 0 mA
            with a SYNC, :attr:`record` holds the cycles before it, and the error propagates.
        """
        if (duration_s is None) == (cycles is None):
            raise ValueError("give exactly one of duration_s and cycles")
        total = int(cycles) if cycles is not None else round(float(duration_s) / (self.period_us * 1e-6))  # type: ignore[arg-type]
        if total <= 0:
            raise ValueError(f"the run needs at least one cycle, got {total}")
        self.start()
        n_reference = int(np.asarray(self.trajectory(0.0).position).shape[0])
        rows = _Rows(total, self.n_joints, n_reference)
        self.record = ControllerRecord.empty(0, self.n_joints, n_reference)
        # Lockstep without a progress call (which may look at the simulation between cycles): each cycle but the
        # last runs on to the next one's start when it has sent its set-points (_cycle, step 5). A period that is
        # not a whole number of the simulation's ticks fails at the next cycle's wait, as it always has.
        tick_us = getattr(getattr(self.network, "scheduler", None), "tick_us", None)
        ahead = progress is None and isinstance(tick_us, int) and tick_us > 0 and self.period_us % tick_us == 0
        for row in range(total):
            try:
                rows.append(self._cycle(ahead and row + 1 < total))
            except BaseException:  # Ctrl-C included: the drives must not keep the last set value
                self.record = rows.record()
                end_look_ahead = getattr(self.network, "end_look_ahead", None)
                if end_look_ahead is not None:  # a cycle that failed inside its look-ahead window: the SYNC below
                    end_look_ahead()
                self._safe_stop()
                raise
            if progress is not None:
                try:
                    progress(row + 1, total)
                except BaseException:  # the caller's check (a limit, Ctrl-C) stops the run after this cycle
                    self.record = rows.record()
                    self._safe_stop()
                    raise
        self.record = rows.record()
        return self.record

    def _safe_stop(self) -> None:
        """Best effort after a failed cycle: 0 mA to every drive, applied by one SYNC."""
        try:
            self.hold(0)
        except Exception:  # the bus may be what failed; the original error is the one to report
            pass

    def hold(self, current_ma: int = 0) -> None:
        """Send ``current_ma`` to every drive and one SYNC so that it takes effect (0: torque off)."""
        for node in self.nodes:
            self._preload(node, current_ma)
            for number in self._rx_numbers:
                node.rpdo[number].transmit()
        self.network.sync.transmit()

    def shutdown(self) -> None:
        """Zero current, one SYNC to apply it, then disable every drive (:func:`hil.host.epos2.disable`)."""
        self.hold(0)
        for node in self.nodes:
            disable(node)
