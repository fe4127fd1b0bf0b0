"""Guided tests on one drive (or several, for the heartbeat loss): current step, velocity step, position sweep,
heartbeat loss. Each one refuses to start without limits and, on a bus that is not simulated, without the
user's opt-in; each stops the drive when it ends, fails, hits a limit or is interrupted; each writes a report.

How the host samples
--------------------
The host sees the drive's actual values only through frames: an SDO read gives one value per round trip,
a TxPDO one set of values per SYNC. The tests map synchronous TxPDOs (type 1, sampled by the drive at each
SYNC): TxPDO1 = current actual 0x6078 (mA) + velocity actual 0x606C (rpm) and, except in the current step,
TxPDO2 = statusword 0x6041 + position actual 0x6064 (qc); and they send a SYNC every ``period_us``. Sample k
is what the drive sampled at the k-th SYNC. The resolution is the SYNC spacing the bus allows:

- in lockstep (LockstepNetwork, ideal medium) a SYNC costs one 100 us tick, so the current step is sampled
  at 100 us, every current-loop sample: the 0.3 ms settling of seed 003's design is 3 samples;
- on a bus with bit timing at 1 Mbit/s (a real one, or :class:`hil.bus.simbus.SimBus`) a SYNC (about 50 bit
  times) and TxPDO1 (about 110) need some 0.16 ms, with TxPDO2 about 0.26 ms, for one drive; a real host's
  loop adds jitter, so 0.3-0.5 ms is a realistic spacing. The current step then repeats itself with shifted
  samples (equivalent-time sampling, :func:`current_step`), and the fit (``hil.commission.fit``) simulates the
  loop at 100 us and compares at the sample instants. 0x606C and 0x6064 are the drive's 1 kHz measurements:
  sampling them faster than 1 ms repeats values.

The set-points travel in a synchronous RxPDO1 (type 1: they take effect at the next SYNC), so the step
instant is a known SYNC. The tests change the drive's PDO records, mode of operation and (sweep, heartbeat
loss) other objects; everything they change is read before and written back after (by
:func:`hil.commission.dcf.download_set`), the drive ends disabled in NMT Pre-operational.

Stopping: on any exit (normal end, a limit, an error, ``KeyboardInterrupt``) the host sends 0 in the
set-point (RxPDO and SDO), the controlword Disable Voltage, and waits for Switch On Disabled; a
``KeyboardInterrupt`` is then raised again for the caller (the CLI prints that the drives were stopped).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import canopen
import numpy as np
from numpy.typing import NDArray

from canopen_dict.indices import ODIndex
from canopen_dict.units import TAU, rpm_to_rad_s

from ..host.epos2 import (
    DriveState,
    Epos2Error,
    MaxonMode,
    PdoLayout,
    RxPdo,
    TxPdo,
    apply_pdo_layout,
    decode_state,
    disable,
    enable,
    fault_reset,
    layout_objects,
    read_statusword,
    set_operation_mode,
)
from ..host.lockstep import LockstepNetwork
from ..host.safety import LimitExceeded, MotionLimits, require_motion_opt_in
from . import dcf
from .pacing import Pacer, pacer_for

__all__ = [
    "Check",
    "Samples",
    "TestResult",
    "check_motion_allowed",
    "current_step",
    "heartbeat_loss",
    "position_sweep",
    "velocity_step",
]

Array = NDArray[np.float64]
Monitor = Callable[[int], None]

#: Seed 003's current-loop design (sec. 3.1.2.2, docs/current-loop.md): 1 A step on the free shaft.
SEED003_VALUE_AT_10MS = 0.975
SEED003_OVERSHOOT = 0.01
SEED003_SETTLING_S = 0.3e-3
EMCY_HEARTBEAT = 0x8130
_QUICK_STOP_DECELERATION_RPM_S = 10_000


class _Interrupted(Exception):
    pass


@dataclass(frozen=True)
class Check:
    """One acceptance figure of a guided test."""

    name: str
    value: float
    bound: str
    passed: bool

    def __str__(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'} {self.name}: {self.value:.6g} ({self.bound})"


@dataclass
class Samples:
    """What the host sampled at each SYNC of one drive (arrays of equal length; NaN where a TxPDO was missed)."""

    t_s: Array
    current_a: Array
    velocity_rad_s: Array
    position_rad: Array
    statusword: Array
    demand: Array

    def as_dict(self, prefix: str = "") -> dict[str, Array]:
        return {prefix + k: getattr(self, k) for k in ("t_s", "current_a", "velocity_rad_s", "position_rad", "statusword", "demand")}


@dataclass
class TestResult:
    """A guided test's outcome: checks, the recorded samples per node, figures, and why it stopped."""

    name: str
    node_ids: tuple[int, ...]
    samples: dict[int, Samples]
    checks: list[Check] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    stopped: str = "completed"
    report_dir: Path | None = None

    @property
    def passed(self) -> bool:
        return self.stopped == "completed" and all(c.passed for c in self.checks)

    def summary(self) -> dict[str, Any]:
        return {
            "test": self.name, "nodes": list(self.node_ids), "passed": self.passed, "stopped": self.stopped,
            "settings": self.settings, "figures": self.figures,
            "checks": [{"name": c.name, "value": c.value, "bound": c.bound, "passed": c.passed} for c in self.checks],
            "samples": {str(n): int(len(s.t_s)) for n, s in self.samples.items()},
        }  # fmt: skip

    def text(self) -> str:
        lines = [f"{self.name} on node(s) {', '.join(map(str, self.node_ids))}: {self.stopped}"]
        lines += [f"  {key} = {value}" for key, value in self.figures.items() if not isinstance(value, (dict, list))]
        lines += [f"  {c}" for c in self.checks]
        lines.append(f"RESULT {'PASS' if self.passed else 'FAIL'}")
        return "\n".join(lines)


# -- the guard ---------------------------------------------------------------------------------------


def check_motion_allowed(network: canopen.Network, bus: object, allow_real_bus: bool, limits: MotionLimits | None) -> MotionLimits:
    """Refuse to start a test that moves a motor: no limits, or a bus that may be real without the opt-in.

    ``bus`` is the bus spec the network was opened on (a string or :class:`hil.bus.BusSpec`, or the
    :class:`hil.bus.simbus.SimBus`). None is allowed only for a :class:`~hil.host.lockstep.LockstepNetwork`,
    which reaches emulated drives only; any other network without a spec counts as real.

    Raises
    ------
    ValueError
        If ``limits`` is not a :class:`~hil.host.safety.MotionLimits`.
    hil.host.safety.MotionNotAllowed
        On a bus that is not simulated, unless ``allow_real_bus``.
    """
    if not isinstance(limits, MotionLimits):
        raise ValueError("refusing to start a test that moves a motor without limits: give MotionLimits(current_ma=..., speed_rpm=...)")
    if bus is None:
        if isinstance(network, LockstepNetwork):
            return limits
        require_motion_opt_in(f"an unnamed bus ({type(network).__name__})", allow_real_bus)
        return limits
    require_motion_opt_in(bus, allow_real_bus)
    return limits


def _limit(value: float | tuple[float, ...], k: int = 0) -> float:
    return float(value[k] if isinstance(value, tuple) else value)


# -- sampling ----------------------------------------------------------------------------------------

_TX = (
    TxPdo(1, (ODIndex.CURRENT_ACTUAL_VALUE, ODIndex.VELOCITY_ACTUAL_VALUE), transmission_type=1),
    TxPdo(2, (ODIndex.STATUSWORD, ODIndex.POSITION_ACTUAL_VALUE), transmission_type=1),
)


def _layout(set_point: int, *, lean: bool = False) -> PdoLayout:
    """RxPDO1 controlword + set value; TxPDO1 current + speed and (unless ``lean``) TxPDO2 statusword + position."""
    tx = _TX[:1] if lean else _TX
    return PdoLayout(f"commission-{set_point:04x}", rx=(RxPdo(1, (ODIndex.CONTROLWORD, set_point), transmission_type=1),), tx=tx)


class _Drive:
    """One drive under test: its node, set-point object, samples, and what the test must put back."""

    def __init__(self, node: canopen.RemoteNode, set_point: int, counts_per_turn: int) -> None:
        self.node = node
        self.set_point = set_point
        self.rad_per_qc = TAU / counts_per_turn
        self.rows: list[tuple[float, ...]] = []
        self.latest: dict[int, tuple[int, tuple[int, int]]] = {}
        self.demand = 0
        self.saved: dcf.ParameterSet | None = None
        self._callbacks: list[tuple[Any, Any]] = []

    def listen(self, counter: Callable[[], int]) -> None:
        for n, (a, b) in ((1, (ODIndex.CURRENT_ACTUAL_VALUE, ODIndex.VELOCITY_ACTUAL_VALUE)), (2, (ODIndex.STATUSWORD, ODIndex.POSITION_ACTUAL_VALUE))):
            pdo = self.node.tpdo[n]

            def on(map_: Any, n: int = n, a: int = a, b: int = b) -> None:
                self.latest[n] = (counter(), (int(map_[a].raw), int(map_[b].raw)))

            pdo.add_callback(on)
            self._callbacks.append((pdo, on))

    def forget(self) -> None:
        for pdo, cb in self._callbacks:
            if cb in pdo.callbacks:
                pdo.callbacks.remove(cb)
        self._callbacks.clear()

    def record(self, sync_count: int, t_s: float) -> tuple[float, float, float, int]:
        nan = math.nan
        one = self.latest.get(1)
        two = self.latest.get(2)
        i_ma, v_rpm = one[1] if one is not None and one[0] == sync_count else (nan, nan)
        sw, p_qc = two[1] if two is not None and two[0] == sync_count else (nan, nan)
        row = (t_s, i_ma * 1e-3, rpm_to_rad_s(v_rpm), p_qc * self.rad_per_qc, sw, float(self.demand))
        self.rows.append(row)
        return row[1], v_rpm, p_qc, sw  # type: ignore[return-value]

    def samples(self) -> Samples:
        a = np.array(self.rows, dtype=float).reshape(-1, 6)
        return Samples(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5])


class _Session:
    """The cyclic part of a test: SYNC every period, samples, limits, the monitor hook, and the stop."""

    def __init__(self, network: canopen.Network, drives: Sequence[_Drive], pacer: Pacer, period_us: int,
                 limits: MotionLimits, monitor: Monitor | None) -> None:  # fmt: skip
        self.network = network
        self.drives = list(drives)
        self.pacer = pacer
        self.period_us = int(period_us)
        self.limits = limits
        self.monitor = monitor
        self.sync_count = 0
        self.t0_us: int | None = None
        self.next_us = 0
        self.last_sync_us = 0
        for d in self.drives:
            d.listen(lambda: self.sync_count)

    def send_set_points(self) -> None:
        for d in self.drives:
            d.node.rpdo[1][ODIndex.CONTROLWORD].raw = 0x000F if d.set_point != ODIndex.TARGET_POSITION else d.node.rpdo[1][ODIndex.CONTROLWORD].raw
            d.node.rpdo[1][d.set_point].raw = int(d.demand)
            d.node.rpdo[1].transmit()

    def cycle(self) -> list[tuple[float, float, float, int]]:
        """Wait for the next period, send a SYNC, record what it sampled; check the limits."""
        now = self.pacer.now_us()
        if self.t0_us is None:
            self.t0_us = now
            self.next_us = now
        elif now < self.next_us:
            self.pacer.sleep_us(self.next_us - now)
        self.next_us += self.period_us
        self.sync_count += 1
        self.last_sync_us = self.pacer.now_us()
        t_s = (self.last_sync_us - self.t0_us) * 1e-6
        self.network.sync.transmit()
        if not isinstance(self.network, LockstepNetwork):
            self.pacer.sleep_us(min(self.period_us // 2, 500))  # the TxPDOs of this SYNC arrive meanwhile
        rows = [d.record(self.sync_count, t_s) for d in self.drives]
        currents = [r[0] * 1e3 for r in rows if not math.isnan(r[0])]
        speeds = [r[1] for r in rows if not math.isnan(r[1])]
        if len(speeds) == len(rows) and self.limits.drive_count in (None, len(rows)):
            self.limits.check_speed_rpm(speeds)
        for k, value in enumerate(currents):
            limit = _limit(self.limits.current_ma, k if isinstance(self.limits.current_ma, tuple) else 0)
            if abs(value) > limit * 1.05 + 50:  # 5 % + 50 mA: the loop's overshoot on a step at the limit itself
                raise LimitExceeded(f"node {self.drives[k].node.id}: current {value:.0f} mA exceeds the limit of {limit:g} mA")
        if self.monitor is not None:
            self.monitor(self.sync_count)
        return rows

    def run(self, cycles: int, each: Callable[[int, list[tuple[float, float, float, int]]], bool] | None = None) -> None:
        for k in range(cycles):
            rows = self.cycle()
            if each is not None and each(k, rows):
                return

    def close(self) -> None:
        for d in self.drives:
            d.forget()


def _prepare(network: canopen.Network, node: canopen.RemoteNode, set_point: int, mode: MaxonMode, poll: Callable[[], None],
             extra_keys: Sequence[tuple[int, int]] = (), *, lean: bool = False) -> _Drive:  # fmt: skip
    """Save what the test changes, reset a fault, set the mode and the sampling PDOs, start, enable."""
    layout = _layout(set_point, lean=lean)
    keys = sorted(set(layout_objects(layout, node)) | {(ODIndex.MODES_OF_OPERATION, 0)} | set(extra_keys))
    saved = dcf.ParameterSet(node.id, {k: dcf._read(node, k) for k in keys}, "saved by a guided test")
    lines = dcf._read(node, (ODIndex.SENSOR_CONFIGURATION, 1))
    drive = _Drive(node, set_point, 4 * lines)
    drive.saved = saved
    fault_reset(node, poll=poll)
    set_operation_mode(node, mode, poll=poll)
    apply_pdo_layout(node, layout, poll=poll)
    return drive


def _start(network: canopen.Network, drives: Sequence[_Drive], poll: Callable[[], None]) -> None:
    for d in drives:
        d.node.nmt.state = "OPERATIONAL"
    for d in drives:
        d.node.rpdo[1][ODIndex.CONTROLWORD].raw = 0x000F
        d.node.rpdo[1][d.set_point].raw = 0
        enable(d.node, halt=False, poll=poll)


def _stop(drives: Sequence[_Drive], poll: Callable[[], None]) -> list[str]:
    """0 set-point, Disable Voltage, Pre-operational, the saved objects back. Returns what failed (best effort)."""
    problems = []
    for d in drives:
        node = d.node
        try:
            d.demand = 0
            if d.set_point != ODIndex.TARGET_POSITION:
                node.rpdo[1][d.set_point].raw = 0
            node.rpdo[1][ODIndex.CONTROLWORD].raw = 0x0000
            node.rpdo[1].transmit()
        except Exception as exc:  # noqa: BLE001 - stopping must go on to the SDO path
            problems.append(f"node {node.id}: RxPDO stop: {exc}")
        try:
            if d.set_point in (ODIndex.CURRENT_MODE_SETTING_VALUE, ODIndex.VELOCITY_MODE_SETTING_VALUE, ODIndex.TARGET_VELOCITY):
                node.sdo[d.set_point].raw = 0
            node.sdo[ODIndex.CONTROLWORD].raw = 0x0000
        except Exception as exc:  # noqa: BLE001
            problems.append(f"node {node.id}: SDO stop: {exc}")
    for d in drives:
        try:
            disable(d.node, poll=poll)
        except Epos2Error as exc:
            problems.append(str(exc))
    for d in drives:
        try:
            d.node.nmt.state = "PRE-OPERATIONAL"
            state = decode_state(read_statusword(d.node))
            if state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
                fault_reset(d.node, poll=poll)
            if d.saved is not None:
                dcf.download_set(d.node, d.saved, source="restore after the test")
        except Exception as exc:  # noqa: BLE001
            problems.append(f"node {d.node.id}: restoring the saved objects: {exc}")
    return problems


def _run_guarded(name: str, network: canopen.Network, drives_setup: Callable[[list[_Drive]], list[_Drive]], body: Callable[[_Session], None],
                 pacer: Pacer, period_us: int, limits: MotionLimits, monitor: Monitor | None, poll: Callable[[], None]) -> tuple[list[_Drive], str, list[str]]:  # fmt: skip
    drives: list[_Drive] = []
    stopped = "completed"
    session: _Session | None = None
    interrupted: BaseException | None = None
    try:
        drives.extend(drives_setup(drives))
        _start(network, drives, poll)
        session = _Session(network, drives, pacer, period_us, limits, monitor)
        body(session)
    except LimitExceeded as exc:
        stopped = f"stopped at a limit: {exc}"
    except Epos2Error as exc:
        stopped = f"stopped: drive error: {exc}"
    except KeyboardInterrupt as exc:
        stopped = "interrupted by the user"
        interrupted = exc
    finally:
        if session is not None:
            session.close()
        problems = _stop(drives, poll)
    if interrupted is not None:
        raise interrupted
    return drives, stopped, problems


def _poll_for(pacer: Pacer) -> Callable[[], None]:
    return lambda: pacer.sleep_us(1000)


def _node(network: canopen.Network, node_id: int) -> canopen.RemoteNode:
    node = network.nodes.get(node_id)
    if node is None:
        from ..host.session import add_epos2_nodes

        node = add_epos2_nodes(network, [node_id])[0]
    return node


def _finish(result: TestResult, out: str | Path | None) -> TestResult:
    if out is not None:
        from .report import write_report

        result.report_dir = write_report(result, out)
    return result


# -- current step ------------------------------------------------------------------------------------


def step_figures(t_s: Array, current_a: Array, step_a: float, t_step_s: float, window_s: float = 10e-3) -> dict[str, float]:
    """Value at ``window_s`` (fraction of the step), overshoot above the step, 5 % settling time after the step."""
    after = (t_s >= t_step_s - 1e-9) & np.isfinite(current_a)
    t = t_s[after] - t_step_s
    y = current_a[after] / step_a
    if len(t) == 0:
        return {}
    at = y[np.argmin(np.abs(t - window_s))] if t[-1] >= window_s - 1e-9 else y[-1]
    outside = np.nonzero(np.abs(y - 1.0) > 0.05)[0]
    settle = float(t[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t) else (0.0 if not len(outside) else math.inf)
    return {"value_at_window": float(at), "overshoot": float(max(0.0, np.max(y) - 1.0)), "settling_5pct_s": settle}


def current_step(
    network: canopen.Network,
    node_id: int,
    *,
    limits: MotionLimits | None,
    step_ma: int = 1000,
    duration_us: int = 10_000,
    pre_us: int = 1000,
    period_us: int = 100,
    repeats: int | None = None,
    hold_us: int = 3000,
    bus: object = None,
    allow_real_bus: bool = False,
    pacer: Pacer | None = None,
    out: str | Path | None = None,
    monitor: Monitor | None = None,
) -> TestResult:
    """Current mode (-3): 0 mA for ``pre_us``, then ``step_ma`` for ``duration_us``, sampled at each SYNC.

    Compared with seed 003's design (1 A step, free shaft): value at 10 ms ~0.975 of the step, ~1 %
    overshoot, 0.3 ms 5 % settling. The checks: overshoot <= 5 % and settling <= 1 ms (a loop as designed,
    whatever the winding; the seed's own figures are printed beside the measured ones); the value at 10 ms
    depends on the shaft's load and inertia and is reported, not judged. Both are resolved to the sample
    spacing actually achieved (``figures["resolution_s"]``), which the bus may make longer than ``period_us``.

    Equivalent-time sampling: when the SYNCs come further apart than the 100 us current loop, one step shows
    the 0.3 ms transient in one or two samples. With ``repeats`` runs (default: the achieved spacing in
    100 us units, at most 10), the step is repeated, alternating in sign, each run ``hold_us`` after the
    previous one returned to 0 mA, and run j takes its first sample (j + 1) x 100 us after the SYNC that
    applied the change (as early as the bus allows), then every period: together the runs sample the
    response on the 100 us grid. Every set-value change is listed in ``figures["changes"]`` (time of the
    SYNC that applied it, mA) for :func:`hil.commission.fit.fit_winding`.

    Raises
    ------
    ValueError
        No limits, or ``step_ma`` above ``limits.current_ma``.
    hil.host.safety.MotionNotAllowed
        A bus that may be real without ``allow_real_bus``.
    """
    limits = check_motion_allowed(network, bus, allow_real_bus, limits)
    if abs(step_ma) > _limit(limits.current_ma):
        raise ValueError(f"current step {step_ma} mA exceeds the limit of {_limit(limits.current_ma):g} mA")
    if period_us <= 0 or period_us % 100:
        raise ValueError(f"period_us must be a positive multiple of 100 us, got {period_us}")
    if repeats is not None and not 1 <= repeats <= 20:
        raise ValueError(f"repeats must be 1..20, got {repeats}")
    pacer = pacer or pacer_for(network)
    poll = _poll_for(pacer)
    node = _node(network, node_id)
    pre = max(2, pre_us // period_us)
    changes: list[tuple[float, int]] = []
    marks: dict[str, float] = {}

    def change(s: _Session, value: int, offset_us: int) -> None:
        d = s.drives[0]
        d.demand = int(value)
        s.send_set_points()  # takes effect at the next SYNC
        s.cycle()
        changes.append((float(d.rows[-1][0]), int(value)))
        if offset_us:
            s.next_us = s.last_sync_us + offset_us  # the first sample after the change, then every period again

    def run_until(s: _Session, since_s: float, duration: int) -> None:
        while s.drives[0].rows[-1][0] - since_s < (duration - s.period_us) * 1e-6 - 1e-9:
            s.cycle()

    def body(s: _Session) -> None:
        s.run(pre)
        times = np.array([row[0] for row in s.drives[0].rows])
        spacing_us = float(np.median(np.diff(times))) * 1e6
        marks["spacing_us"] = spacing_us
        runs = repeats if repeats is not None else min(10, max(1, math.ceil(spacing_us / 100 - 0.25)))
        for j in range(runs):
            value = int(step_ma) if j % 2 == 0 else -int(step_ma)
            change(s, value, (j + 1) * 100 if runs > 1 else 0)
            run_until(s, changes[-1][0], duration_us)
            if j < runs - 1:
                change(s, 0, 0)
                run_until(s, changes[-1][0], hold_us)

    drives, stopped, problems = _run_guarded(
        "current step", network, lambda into: [_prepare(network, node, ODIndex.CURRENT_MODE_SETTING_VALUE, MaxonMode.CURRENT, poll, lean=True)],
        body, pacer, period_us, limits, monitor, poll,
    )  # fmt: skip
    samples = drives[0].samples() if drives else Samples(*(np.zeros(0),) * 6)
    result = TestResult("current-step", (node_id,), {node_id: samples}, stopped=stopped)
    result.settings = {"step_ma": step_ma, "duration_us": duration_us, "pre_us": pre_us, "period_us": period_us,
                       "repeats": repeats, "hold_us": hold_us}  # fmt: skip
    if problems:
        result.figures["stop_problems"] = problems
    if changes:
        t_step = changes[0][0]
        result.figures["t_step_s"] = t_step
        result.figures["changes"] = [[t, v] for t, v in changes]
        result.figures["runs"] = sum(1 for _, v in changes if v != 0)
        result.figures["resolution_s"] = marks.get("spacing_us", period_us) * 1e-6
        first = samples.t_s < (changes[1][0] if len(changes) > 1 else math.inf)
        # The response is timed from the loop sample before the first one that moves (> 10 % of the step): the
        # SYNC that applies the set value and the TxPDO that shows the loop's first sample are not the same.
        moved = np.nonzero(first & (samples.t_s >= t_step) & (np.abs(samples.current_a) > 0.1 * abs(step_ma) * 1e-3))[0]
        t_onset = float(samples.t_s[moved[0]]) - 1e-4 if len(moved) else t_step
        result.figures["t_onset_s"] = t_onset
        figures = step_figures(samples.t_s[first], samples.current_a[first], step_ma * 1e-3, t_onset)
        result.figures.update(figures)
        result.figures["seed003"] = {"value_at_10ms": SEED003_VALUE_AT_10MS, "overshoot": SEED003_OVERSHOOT, "settling_5pct_s": SEED003_SETTLING_S}
        if figures:
            result.checks.append(Check("overshoot", figures["overshoot"], "<= 0.05 (seed 003: ~0.01)", figures["overshoot"] <= 0.05))
            result.checks.append(Check("settling_5pct_s", figures["settling_5pct_s"], "<= 1e-3 s (seed 003: 0.3 ms)", figures["settling_5pct_s"] <= 1e-3))
    return _finish(result, out)


# -- velocity step -----------------------------------------------------------------------------------


def velocity_step(
    network: canopen.Network,
    node_id: int,
    *,
    limits: MotionLimits | None,
    speed_rpm: int = 3000,
    acceleration_rpm_s: int = 20_000,
    hold_us: int = 300_000,
    period_us: int = 1000,
    bus: object = None,
    allow_real_bus: bool = False,
    pacer: Pacer | None = None,
    out: str | Path | None = None,
    monitor: Monitor | None = None,
) -> TestResult:
    """Profile velocity mode (3): ramp to ``speed_rpm`` at ``acceleration_rpm_s``, hold ``hold_us``, ramp to 0, hold.

    The acceleration ramps excite the inertia (J dw/dt = k_t i - b w), the plateaus the viscous friction;
    :func:`hil.commission.fit.fit_mechanics` estimates both. Checks: the plateau speed within 2 % of the
    target (the velocity PI removes a constant error; 2 % is the encoder's 1 qc/ms at 3000 rpm, 3 %, averaged
    over the plateau), the speed never above the limit (else the test stops).
    """
    limits = check_motion_allowed(network, bus, allow_real_bus, limits)
    if not 0 < abs(speed_rpm) <= _limit(limits.speed_rpm):
        raise ValueError(f"velocity step {speed_rpm} rpm must be non-zero and within the limit of {_limit(limits.speed_rpm):g} rpm")
    if acceleration_rpm_s <= 0:
        raise ValueError(f"acceleration_rpm_s must be > 0, got {acceleration_rpm_s}")
    pacer = pacer or pacer_for(network)
    poll = _poll_for(pacer)
    node = _node(network, node_id)
    ramp_us = int(abs(speed_rpm) / acceleration_rpm_s * 1e6)
    phase = max(1, (ramp_us + hold_us) // period_us)
    extra = [(ODIndex.PROFILE_ACCELERATION, 0), (ODIndex.PROFILE_DECELERATION, 0)]

    def setup(into: list[_Drive]) -> list[_Drive]:
        d = _prepare(network, node, ODIndex.TARGET_VELOCITY, MaxonMode.PROFILE_VELOCITY, poll, extra)
        into.append(d)  # restored even if the writes below fail
        dcf._write(node, (ODIndex.PROFILE_ACCELERATION, 0), int(acceleration_rpm_s))
        dcf._write(node, (ODIndex.PROFILE_DECELERATION, 0), int(acceleration_rpm_s))
        return []

    def body(s: _Session) -> None:
        s.run(10)
        s.drives[0].demand = int(speed_rpm)
        s.send_set_points()
        s.run(phase)
        s.drives[0].demand = 0
        s.send_set_points()
        s.run(phase)

    drives, stopped, problems = _run_guarded("velocity step", network, setup, body, pacer, period_us, limits, monitor, poll)
    samples = drives[0].samples() if drives else Samples(*(np.zeros(0),) * 6)
    result = TestResult("velocity-step", (node_id,), {node_id: samples}, stopped=stopped)
    result.settings = {"speed_rpm": speed_rpm, "acceleration_rpm_s": acceleration_rpm_s, "hold_us": hold_us, "period_us": period_us}
    if problems:
        result.figures["stop_problems"] = problems
    n = len(samples.t_s)
    if n > 10 + phase:
        plateau = slice(10 + phase - max(1, hold_us // period_us // 2), 10 + phase)
        w = samples.velocity_rad_s[plateau]
        mean_rpm = float(np.nanmean(w)) * 60 / TAU
        result.figures["plateau_rpm"] = mean_rpm
        result.figures["plateau_current_a"] = float(np.nanmean(samples.current_a[plateau]))
        result.figures["peak_current_a"] = float(np.nanmax(np.abs(samples.current_a)))
        result.checks.append(Check("plateau speed error", abs(mean_rpm - speed_rpm) / abs(speed_rpm), "<= 0.02", abs(mean_rpm - speed_rpm) <= 0.02 * abs(speed_rpm)))
    return _finish(result, out)


# -- position sweep ----------------------------------------------------------------------------------


def position_sweep(
    network: canopen.Network,
    node_id: int,
    *,
    limits: MotionLimits | None,
    low_qc: int,
    high_qc: int,
    speed_rpm: int = 300,
    acceleration_rpm_s: int = 2000,
    window_qc: int = 20,
    margin_qc: int = 200,
    period_us: int = 1000,
    timeout_s: float | None = None,
    bus: object = None,
    allow_real_bus: bool = False,
    pacer: Pacer | None = None,
    out: str | Path | None = None,
    monitor: Monitor | None = None,
) -> TestResult:
    """Profile position mode (1): from where the joint is, slowly to ``low_qc``, to ``high_qc``, and back.

    The joint's range comes from the user (``low_qc`` .. ``high_qc``, position actual 0x6064, quadcounts:
    where the end stops are): the drive's software position limits 0x607D:01/02 are set to it for the sweep
    (restored after), so the drive refuses to go past them on its own; the sweep's targets stay
    ``margin_qc`` inside (the profile overshoots its target by a few counts), and the host stops the sweep
    if a sample lies outside the range. Checks: each target reached (statusword bit 10, within
    ``window_qc``, for 10 samples), never outside the range, speed within the limit (else it stops).

    Raises
    ------
    ValueError
        ``low_qc >= high_qc``, ``speed_rpm`` above the limit, or the joint outside the range at the start.
    """
    limits = check_motion_allowed(network, bus, allow_real_bus, limits)
    if not low_qc + 2 * margin_qc < high_qc:
        raise ValueError(f"the joint's range must have low_qc + 2 margin_qc < high_qc, got {low_qc} .. {high_qc} (margin {margin_qc} qc)")
    if not 0 < speed_rpm <= _limit(limits.speed_rpm):
        raise ValueError(f"sweep speed {speed_rpm} rpm must be > 0 and within the limit of {_limit(limits.speed_rpm):g} rpm")
    pacer = pacer or pacer_for(network)
    poll = _poll_for(pacer)
    node = _node(network, node_id)
    start_qc = dcf._read(node, (ODIndex.POSITION_ACTUAL_VALUE, 0))
    if start_qc >= 1 << 31:
        start_qc -= 1 << 32
    if not low_qc <= start_qc <= high_qc:
        raise ValueError(f"node {node_id}: the joint is at {start_qc} qc, outside the range {low_qc} .. {high_qc}: move it inside first")
    lines = dcf._read(node, (ODIndex.SENSOR_CONFIGURATION, 1))
    qc_per_s = speed_rpm / 60 * 4 * lines
    span_s = (2 * (high_qc - low_qc)) / qc_per_s + 3 * speed_rpm / acceleration_rpm_s + 1.0
    budget = int((timeout_s or 2 * span_s) * 1e6 // period_us)
    extra = [(ODIndex.SOFTWARE_POSITION_LIMIT, 1), (ODIndex.SOFTWARE_POSITION_LIMIT, 2), (ODIndex.PROFILE_VELOCITY, 0),
             (ODIndex.PROFILE_ACCELERATION, 0), (ODIndex.PROFILE_DECELERATION, 0), (ODIndex.POSITION_WINDOW, 0)]  # fmt: skip
    reached: list[dict[str, float]] = []
    outside: list[float] = []

    def setup(into: list[_Drive]) -> list[_Drive]:
        d = _prepare(network, node, ODIndex.TARGET_POSITION, MaxonMode.PROFILE_POSITION, poll, extra)
        into.append(d)
        for key, value in ((extra[0], low_qc), (extra[1], high_qc), (extra[2], speed_rpm), (extra[3], acceleration_rpm_s),
                           (extra[4], acceleration_rpm_s), (extra[5], window_qc)):  # fmt: skip
            dcf._write(node, key, int(value))
        return []

    def body(s: _Session) -> None:
        d = s.drives[0]
        used = 0
        for target in (low_qc + margin_qc, high_qc - margin_qc, start_qc):
            d.demand = int(target)
            d.node.rpdo[1][ODIndex.TARGET_POSITION].raw = int(target)
            d.node.rpdo[1][ODIndex.CONTROLWORD].raw = 0x000F
            d.node.rpdo[1].transmit()
            s.cycle()
            d.node.rpdo[1][ODIndex.CONTROLWORD].raw = 0x003F  # new set-point (rising bit 4), change immediately
            d.node.rpdo[1].transmit()
            s.cycle()
            used += 2
            settled = 0
            while used < budget:
                rows = s.cycle()
                used += 1
                _, _, p_qc, sw = rows[0]
                if math.isnan(p_qc):
                    continue
                if p_qc < low_qc or p_qc > high_qc:
                    outside.append(p_qc)
                    raise LimitExceeded(f"node {node_id}: position {p_qc:.0f} qc outside the range {low_qc} .. {high_qc}")
                if int(sw) & 0x0400 and abs(p_qc - target) <= window_qc:
                    settled += 1
                    if settled >= 10:
                        reached.append({"target_qc": float(target), "position_qc": float(p_qc), "t_s": float(s.drives[0].rows[-1][0])})
                        break
                else:
                    settled = 0
            else:
                raise LimitExceeded(f"node {node_id}: target {target} qc not reached within the time budget")

    drives, stopped, problems = _run_guarded("position sweep", network, setup, body, pacer, period_us, limits, monitor, poll)
    samples = drives[0].samples() if drives else Samples(*(np.zeros(0),) * 6)
    result = TestResult("sweep", (node_id,), {node_id: samples}, stopped=stopped)
    result.settings = {"low_qc": low_qc, "high_qc": high_qc, "start_qc": start_qc, "speed_rpm": speed_rpm,
                       "acceleration_rpm_s": acceleration_rpm_s, "window_qc": window_qc, "period_us": period_us}  # fmt: skip
    result.figures["reached"] = reached
    if problems:
        result.figures["stop_problems"] = problems
    if len(samples.t_s):
        qc = samples.position_rad / drives[0].rad_per_qc
        result.figures["min_position_qc"] = float(np.nanmin(qc))
        result.figures["max_position_qc"] = float(np.nanmax(qc))
        result.figures["peak_speed_rpm"] = float(np.nanmax(np.abs(samples.velocity_rad_s))) * 60 / TAU
        result.checks.append(Check("targets reached", float(len(reached)), "== 3", len(reached) == 3))
        inside = float(np.nanmin(qc)) >= low_qc and float(np.nanmax(qc)) <= high_qc
        result.checks.append(Check("range respected (excursion beyond it, qc)", max(low_qc - float(np.nanmin(qc)), float(np.nanmax(qc)) - high_qc, 0.0), "== 0", inside))
    return _finish(result, out)


# -- heartbeat loss ----------------------------------------------------------------------------------


def heartbeat_loss(
    network: canopen.Network,
    node_ids: Sequence[int],
    *,
    limits: MotionLimits | None,
    speed_rpm: int = 500,
    host_node_id: int = 100,
    heartbeat_ms: int = 20,
    consumer_ms: int = 50,
    run_ms: int = 200,
    after_ms: int = 500,
    period_us: int = 1000,
    bus: object = None,
    allow_real_bus: bool = False,
    pacer: Pacer | None = None,
    out: str | Path | None = None,
    monitor: Monitor | None = None,
) -> TestResult:
    """The drives watch the host's heartbeat (0x1016:01) and stop when it stops.

    Each drive gets 0x1016:01 = host node ID << 16 | ``consumer_ms``, runs in profile velocity mode at
    ``speed_rpm`` while the host sends its heartbeat (0x700 + host node ID, state Operational) every
    ``heartbeat_ms``; then the host stops sending heartbeats and keeps sampling (SYNC only). Checks per drive:
    EMCY 0x8130 received, between ``consumer_ms`` and ``consumer_ms`` + 2 SYNC periods after the last
    heartbeat (CiA 301: the consumer time runs from the last heartbeat received); the drive in Fault; the
    shaft at rest by the end (the mean of the last 20 samples of 0x606C below 1 qc/ms, the velocity
    measurement's resolution: 30 rpm at 500 lines). The drive's fault is reset and 0x1016 restored afterwards.
    """
    limits = check_motion_allowed(network, bus, allow_real_bus, limits)
    if not 0 < abs(speed_rpm) <= _limit(limits.speed_rpm):
        raise ValueError(f"speed {speed_rpm} rpm must be non-zero and within the limit of {_limit(limits.speed_rpm):g} rpm")
    if not 0 < heartbeat_ms < consumer_ms:
        raise ValueError(f"the heartbeat period ({heartbeat_ms} ms) must be shorter than the consumer time ({consumer_ms} ms)")
    if not 1 <= host_node_id <= 127 or host_node_id in node_ids:
        raise ValueError(f"host_node_id {host_node_id} must be 1..127 and not a drive's node ID")
    pacer = pacer or pacer_for(network)
    poll = _poll_for(pacer)
    nodes = [_node(network, n) for n in node_ids]
    emcy: dict[int, list[tuple[int, int]]] = {n: [] for n in node_ids}
    subs = []
    for n in node_ids:
        def on_emcy(can_id: int, data: bytearray, _ts: float, n: int = n) -> None:
            if len(data) >= 2:
                emcy[n].append((pacer.now_us(), int.from_bytes(data[0:2], "little")))

        network.subscribe(0x80 + n, on_emcy)
        subs.append((0x80 + n, on_emcy))
    marks: dict[str, int] = {}
    hb_key = (ODIndex.CONSUMER_HEARTBEAT_TIME, 1)
    qs_key = (ODIndex.QUICKSTOP_DECELERATION, 0)

    def setup(into: list[_Drive]) -> list[_Drive]:
        for node in nodes:
            d = _prepare(network, node, ODIndex.TARGET_VELOCITY, MaxonMode.PROFILE_VELOCITY, poll, [hb_key, qs_key])
            into.append(d)
            dcf._write(node, hb_key, (host_node_id << 16) | int(consumer_ms))
        return []

    def heartbeat() -> None:
        network.send_message(0x700 + host_node_id, b"\x05")
        marks["last_heartbeat_us"] = pacer.now_us()

    def body(s: _Session) -> None:
        heartbeat()
        for d in s.drives:
            d.demand = int(speed_rpm)
        s.send_set_points()
        per = max(1, heartbeat_ms * 1000 // period_us)
        cycles = run_ms * 1000 // period_us
        for k in range(cycles):
            if k % per == per - 1:
                heartbeat()
            s.cycle()
        marks["silent_sync"] = s.sync_count
        s.run(after_ms * 1000 // period_us)

    try:
        drives, stopped, problems = _run_guarded("heartbeat loss", network, setup, body, pacer, period_us, limits, monitor, poll)
    finally:
        for can_id, cb in subs:
            network.unsubscribe(can_id, cb)
    samples = {d.node.id: d.samples() for d in drives}
    result = TestResult("heartbeat-loss", tuple(node_ids), samples, stopped=stopped)
    result.settings = {"speed_rpm": speed_rpm, "host_node_id": host_node_id, "heartbeat_ms": heartbeat_ms,
                       "consumer_ms": consumer_ms, "run_ms": run_ms, "after_ms": after_ms, "period_us": period_us}  # fmt: skip
    if problems:
        result.figures["stop_problems"] = problems
    last = marks.get("last_heartbeat_us")
    for n in node_ids:
        codes = [(t, c) for t, c in emcy[n] if c == EMCY_HEARTBEAT]
        result.figures[f"node{n}_emcy"] = [f"0x{c:04X}" for _, c in emcy[n]]
        if last is None:
            continue
        delay_ms = (codes[0][0] - last) / 1000 if codes else math.inf
        result.figures[f"node{n}_emcy_8130_after_ms"] = delay_ms
        slack = 2 * period_us / 1000
        result.checks.append(Check(f"node {n} EMCY 0x8130 after the last heartbeat (ms)", delay_ms,
                                   f"{consumer_ms} .. {consumer_ms + slack:g} ms", consumer_ms - 1 <= delay_ms <= consumer_ms + slack))  # fmt: skip
        s = samples.get(n)
        if s is not None and len(s.t_s) > 20:
            sw = s.statusword[np.isfinite(s.statusword)]
            faulted = bool(len(sw)) and decode_state(int(sw[-1])) in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)
            result.checks.append(Check(f"node {n} in Fault at the end", float(faulted), "== 1", faulted))
            final_rpm = abs(float(np.nanmean(s.velocity_rad_s[-20:]))) * 60 / TAU
            # At rest means within the velocity measurement's resolution, 1 qc per ms (30 rpm at 500 lines): the
            # drive ends its quick-stop ramp once 0x606C reads 0 and switches off; a shaft without friction then
            # coasts at what is left below that resolution.
            rest_rpm = 1000 * drives[0].rad_per_qc * 60 / TAU if drives else 30.0  # 1 qc per ms, in rpm
            result.checks.append(Check(f"node {n} speed at the end (rpm)", final_rpm, f"< {rest_rpm:g} rpm (1 qc/ms)", final_rpm < rest_rpm))
            result.figures[f"node{n}_speed_before_loss_rpm"] = float(np.nanmean(s.velocity_rad_s[max(0, marks.get('silent_sync', 1) - 20): marks.get('silent_sync', 1)])) * 60 / TAU
    return _finish(result, out)
