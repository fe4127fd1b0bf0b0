"""Run a scenario in lockstep: the machine, the simulated CAN medium and the canopen host in one process.

Order of a run (all in simulated time, :class:`hil.host.lockstep.LockstepNetwork` on a
:class:`hil.bus.simbus.SimBus`):

1. :func:`~hil.scenario.build.build_machine`: drives, true plant, co-simulation clamped at the start pose;
2. power-on (one tick: the boot-up frames), then the host configures each drive over SDO as it would a real
   EPOS2: current-loop gains 0x60F6:01/02 from ``[drives]``, then :meth:`CyclicController.configure` (fault
   reset, mode -3, the PDO layout, encoder resolution and current limit read back, home counts, NMT start,
   enable);
3. the clamp is released and the cyclic loop runs ``duration_s`` (one SYNC per ``host.period_us``);
4. the host sends 0 mA and disables the drives (also when the run ends on a fault: the result then carries
   the error and every cycle before it).

What is recorded: the host's :class:`~hil.host.controller.ControllerRecord` (what it saw and commanded),
at each SYNC the true plant state and the drives' own current and terminal-voltage estimate (emulator
side, for the report), the CAN trace in bus order, the medium's statistics and its load per 10 ms.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from epos.frames import CanFrame

from ..bus.simbus import BusStats, FaultConfig, SimBus
from ..host.controller import ControllerRecord, CyclicController
from ..host.epos2 import STANDARD_LAYOUTS
from ..host.lockstep import LockstepNetwork
from ..host.safety import LimitExceeded
from ..host.session import add_epos2_nodes, write_current_gains
from ..recorder import TraceRecorder
from .build import HostSide, Machine, build_host, build_machine, impedance_gains, kit_for
from .schema import Scenario

__all__ = ["Check", "RunResult", "joint_error_metrics", "run_lockstep"]

Array = NDArray[np.float64]

#: The patient's hand (a stiff spring-damper) settles on the imposed motion within this time after release.
PATIENT_SETTLE_S = 0.1
#: Window of the bus-load profile in the report.
LOAD_WINDOW_US = 10_000


@dataclass(frozen=True)
class Check:
    """One acceptance figure of a run against its bound."""

    name: str
    value: float
    bound: float
    passed: bool
    text: str


@dataclass
class RunResult:
    """Everything a lockstep run produced (see the module docstring)."""

    scenario: Scenario
    record: ControllerRecord
    #: At each cycle's SYNC: the true joint state, task position (m), the drives' currents (A) and terminal
    #: voltages (V, ``R i + k_e omega``: the winding equation without ``L di/dt``, which averages out over 1 ms).
    t_s: Array
    q_true: Array
    qd_true: Array
    x_true: Array
    x_reference: Array
    drive_current_a: Array
    drive_voltage_v: Array
    patient_force_n: Array | None
    frames: list[CanFrame]
    bus: BusStats
    bus_load: list[float]
    sim_time_us: int
    wall_time_s: float
    metrics: dict[str, float] = field(default_factory=dict)
    checks: list[Check] = field(default_factory=list)
    error: str | None = None

    @property
    def passed(self) -> bool:
        return self.error is None and all(c.passed for c in self.checks)

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_us * 1e-6 / self.wall_time_s if self.wall_time_s > 0 else math.inf


def _medium(scenario: Scenario) -> SimBus:
    # The whole log: the report's load profile covers the whole run (the trace recorder keeps every frame anyway).
    faults = dict(scenario.bus.faults)
    if not faults:
        return SimBus(scenario.bus.bitrate, log_limit=None)
    rng = np.random.default_rng(scenario.bus.seed)
    return SimBus(scenario.bus.bitrate, faults=FaultConfig(**faults), rng=rng, log_limit=None)


class _Sampler:
    """Per cycle, what the drives do that the host does not see (their currents and terminal voltages)."""

    def __init__(self, machine: Machine, total: int) -> None:
        self.machine = machine
        n = len(machine.drives)
        self.current = np.zeros((total, n))
        self.voltage = np.zeros((total, n))
        self.rows = 0

    def sample(self) -> None:
        k = self.rows
        if k >= self.current.shape[0]:
            return
        for j, drive in enumerate(self.machine.drives):
            m = drive.motor_parameters
            i = drive.motor.current_a
            self.current[k, j] = i
            self.voltage[k, j] = m.resistance_ohm * i + m.back_emf_v_s_rad * drive.motor.omega_rad_s
        self.rows = k + 1


def make_controller(scenario: Scenario, host: HostSide, network: Any, nodes: Sequence[Any], **pacing: Any) -> CyclicController:
    """The scenario's cyclic loop on ``network`` (lockstep or a bus); ``pacing``: the wall-clock options."""
    return CyclicController(
        network, nodes, host.law, host.trajectory, host.coupling, period_us=scenario.host.period_us,
        motors=host.motor, layout=STANDARD_LAYOUTS[scenario.host.pdo_layout],
        current_limits_ma=scenario.host.current_limit_ma, velocity_window=scenario.host.velocity_window,
        rest_speed=scenario.host.rest_speed, max_missing_cycles=scenario.host.missing_cycles, **pacing,
    )  # fmt: skip


def configure_host(controller: CyclicController, host: HostSide) -> None:
    """Bring the drives into the loop at the start pose; a law with its own state (seed 002's left inverse)
    starts there too."""
    controller.configure(home_q=host.home_q)
    if callable(getattr(host.law, "start", None)):
        host.law.start(host.home_q)


def check_speed_limit(scenario: Scenario, controller: CyclicController) -> None:
    """Raise :class:`hil.host.safety.LimitExceeded` if a motor is faster than ``host.limits.speed_rpm``."""
    limit = scenario.host.speed_limit_rpm
    if limit is None:
        return
    rpm = np.abs(controller.motor_speed_rpm)
    if np.any(rpm > limit):
        j = int(np.argmax(rpm))
        raise LimitExceeded(
            f"node {scenario.drives.nodes[j]}: {rpm[j]:.0f} rpm exceeds the scenario's speed limit "
            f"host.limits.speed_rpm = {limit:g}"
        )


def _states_at(machine: Machine, t_us: NDArray[np.int64]) -> tuple[Array, Array]:
    """The true plant state at the given instants (the co-simulation's history at its plant steps)."""
    history = machine.cosim.history()
    rows = np.searchsorted(history.t_us, t_us)
    rows = np.clip(rows, 0, max(0, len(history.t_us) - 1))
    if len(history.t_us) == 0:
        n = len(machine.drives)
        return np.tile(machine.q0, (len(t_us), 1)), np.zeros((len(t_us), n))
    return history.q[rows], history.qd[rows]


def run_lockstep(
    scenario: Scenario,
    *,
    duration_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    stream_trace: str | os.PathLike[str] | None = None,
) -> RunResult:
    """Run ``scenario`` (or its first ``duration_s``) in lockstep and evaluate its checks.

    Parameters
    ----------
    scenario : Scenario
    duration_s : float, optional
        Shorten (or lengthen) the run; ``scenario.duration_s`` by default.
    progress : callable, optional
        ``progress(done, total)`` after each cycle.
    stream_trace : path, optional
        Also write the CAN trace there (``.log`` or ``.asc``) frame by frame during the run, so that a run
        killed half-way leaves the trace up to that moment (``hil.recorder.TraceRecorder``).

    Returns
    -------
    RunResult
        With ``error`` set (and the cycles before it) if the run ended on a fault: a drive left Operation
        Enabled, the plant left its workspace, a host limit was exceeded.
    """
    machine = build_machine(scenario)
    host = build_host(scenario)
    medium = _medium(scenario)
    scheduler = machine.cosim.make_scheduler(medium=medium)
    network = LockstepNetwork(scheduler)
    recorder = TraceRecorder(stream_to=stream_trace)
    network.taps.append(recorder)
    duration = scenario.duration_s if duration_s is None else float(duration_s)
    total = max(1, round(duration * 1e6 / scenario.host.period_us))
    sampler = _Sampler(machine, total)
    wall_start = time.perf_counter()
    error: str | None = None
    controller: CyclicController | None = None
    run_start_us = 0
    try:
        network.run_for(scheduler.tick_us)  # power-on: the boot-up frames
        nodes = add_epos2_nodes(network, scenario.drives.nodes)
        for node in nodes:
            write_current_gains(node, scenario.drives.current_gains)
        controller = make_controller(scenario, host, network, nodes)
        configure_host(controller, host)
        machine.cosim.release()
        if machine.patient is not None:
            machine.patient.start(machine.cosim.now_us * 1e-6)

        def each_cycle(done: int, of: int) -> None:
            assert controller is not None
            sampler.sample()
            check_speed_limit(scenario, controller)
            if progress is not None:
                progress(done, of)

        run_start_us = network.now_us  # the first cycle's SYNC goes out now: the record's bus times count from here
        try:
            controller.run(cycles=total, progress=each_cycle)
        except Exception as exc:  # a fault ends the run; the record holds the cycles before it
            error = f"{type(exc).__name__}: {exc}"
        try:
            controller.shutdown()
        except Exception as exc:
            if error is None:
                error = f"shutdown failed: {type(exc).__name__}: {exc}"
    except Exception as exc:  # the set-up failed (a drive refused its configuration): reported, not raised
        error = f"set-up failed: {type(exc).__name__}: {exc}"
    finally:
        network.disconnect()
        recorder.close()
    wall = time.perf_counter() - wall_start
    record = controller.record if controller is not None and controller.record is not None else ControllerRecord.empty(0, 3, 3)
    rows = min(len(record), sampler.rows)
    record = record.truncated(rows)
    kit = kit_for(scenario)
    # The true state where the drives sampled it: they take each SYNC off the bus at the next tick and sample
    # their shafts there (the history row that ends at that tick).
    sync_us = run_start_us + np.round(record.bus_time_s * 1e6).astype(np.int64) + scheduler.tick_us
    q_true, qd_true = _states_at(machine, sync_us)
    x_true = np.array([kit.task_position(machine.plant, q) for q in q_true]).reshape(rows, 3)
    force = None
    if machine.cosim.external_force is not None:
        force = np.array(
            [machine.cosim.external_force(float(t), np.concatenate([q, qd])) for t, q, qd in zip(sync_us * 1e-6, q_true, qd_true)]
        ).reshape(rows, 3)
    x_reference = _task_reference(scenario, machine, host, record, sync_us)
    result = RunResult(
        scenario=scenario, record=record, t_s=record.t_s.copy(), q_true=q_true, qd_true=qd_true,
        x_true=x_true, x_reference=x_reference, drive_current_a=sampler.current[:rows],
        drive_voltage_v=sampler.voltage[:rows], patient_force_n=force,
        frames=list(recorder.frames), bus=medium.stats(), bus_load=medium.load_profile(LOAD_WINDOW_US),
        sim_time_us=scheduler.now_us, wall_time_s=wall, error=error,
    )  # fmt: skip
    _evaluate(result, machine, host)
    return result


def _task_reference(
    scenario: Scenario, machine: Machine, host: HostSide, record: ControllerRecord, sync_us: NDArray[np.int64]
) -> Array:
    """The path the end effector should follow, in task space, at each cycle.

    The computed-torque reference itself (rehab3); the motion the patient imposes (impedance: the law's own
    reference is the fixed X_d); the joint references mapped through the host's model (Delta, RRR).
    """
    if len(record) == 0:
        return np.zeros((0, 3))
    if machine.patient is not None:
        return np.array([machine.patient.reference(float(t) * 1e-6).position for t in sync_us])
    if scenario.system == "rehab3":
        return record.reference_position
    kit = kit_for(scenario)
    return np.array([kit.task_position(host.model, q) for q in record.reference_position])


# -- checks and metrics ------------------------------------------------------------------------------------------


def _evaluate(result: RunResult, machine: Machine, host: HostSide) -> None:
    s = result.scenario
    m = result.metrics
    rows = len(result.t_s)
    m["cycles"] = float(rows)
    m["sim_time_s"] = result.sim_time_us * 1e-6
    m["wall_time_s"] = result.wall_time_s
    m["real_time_factor"] = result.real_time_factor
    m["bus_load_mean"] = result.bus.load
    m["bus_load_peak"] = max(result.bus_load) if result.bus_load else 0.0
    m["frames"] = float(result.bus.frames)
    m["missing_pdos"] = float(result.record.missing_pdos.sum()) if rows else 0.0
    m["late_cycles"] = float(result.record.overrun.sum()) if rows else 0.0
    m["clipped_cycles"] = float(result.record.clipped.any(axis=1).sum()) if rows else 0.0
    if rows == 0:
        return
    error = result.x_reference - result.x_true
    distance = np.linalg.norm(error, axis=1)
    m["tracking_error_max_m"] = float(distance.max())
    m["final_error_m"] = float(distance[-1])
    m["peak_current_a"] = float(np.abs(result.drive_current_a).max())
    m["peak_voltage_v"] = float(np.abs(result.drive_voltage_v).max())
    if s.system == "rrr":
        # Seed 002's metrics (Tables 7-14) on e = q_d - q_measured, rectangle rule over the cycles, and beside
        # them the offline reproduction's (hil.reproduce.seed002, simulation 03 over as many 1 ms steps).
        for name, value in joint_error_metrics(result.record.t_s, result.record.reference_position - result.record.q).items():
            m[name] = value
        for name, value in offline_seed002_metrics(s, rows).items():
            m[name] = value
    c = s.check
    if c.final_error_max_m is not None and s.trajectory.target is not None:
        final = float(np.linalg.norm(np.asarray(s.trajectory.target) - result.x_true[-1]))
        m["final_error_m"] = final
        result.checks.append(
            Check("final error", final, c.final_error_max_m, final <= c.final_error_max_m,
                  f"end effector {final * 1e3:.3f} mm from the target (bound {c.final_error_max_m * 1e3:g} mm)")
        )  # fmt: skip
    if c.tracking_error_max_m is not None:
        after = result.t_s >= c.tracking_after_s - 1e-12
        worst = float(distance[after].max()) if after.any() else math.nan
        m["tracking_error_after_m"] = worst
        result.checks.append(
            Check("tracking error", worst, c.tracking_error_max_m, bool(worst <= c.tracking_error_max_m),
                  f"largest tracking error after {c.tracking_after_s:g} s: {worst * 1e3:.2f} mm "
                  f"(bound {c.tracking_error_max_m * 1e3:g} mm)")
        )  # fmt: skip
    if s.patient is not None and result.patient_force_n is not None:
        gains = impedance_gains(s)
        # Eq. 95's M_yy is the (host's) platform mass at home, the pose the impedance is designed about.
        m_yy = float(host.law.mass_at(host.model.base_plant.home_configuration(), axis=1))
        bound = _eq95(m_yy, s.patient.amplitude_m, s.patient.omega_rad_s, gains.kp[1], gains.kv[1])
        # Eq. 95 is the amplitude of the sinusoidal force the motion needs, with the platform's mass M_yy at
        # home. Fit F_y = a cos(w t) + b sin(w t) + c over the first period of the motion after the hand's start
        # transient (its spring-damper settles in ~50 ms; 0.1 s is kept): the x stroke has then moved the
        # platform by under 0.07 m. Later periods, further along x where M_yy differs, are reported over the
        # whole run; the peak includes the short force spikes at each reversal of the arms, where the gears'
        # efficiency switches with the power flow (docs/scenarios.md).
        w = s.patient.omega_rad_s
        t_all = result.t_s
        force_all = result.patient_force_n[:, 1]
        amplitude = amplitude_run = peak = math.nan

        def fit(mask: NDArray[np.bool_]) -> tuple[float, float]:
            t = t_all[mask]
            basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)])
            coef, *_ = np.linalg.lstsq(basis, force_all[mask], rcond=None)
            return float(math.hypot(coef[0], coef[1])), float(np.std(force_all[mask] - basis @ coef))

        first = (t_all >= PATIENT_SETTLE_S) & (t_all <= PATIENT_SETTLE_S + 2.0 * math.pi / w)
        if t_all.size and t_all[-1] >= PATIENT_SETTLE_S + 2.0 * math.pi / w - 1e-9:
            amplitude, residual = fit(first)
            m["patient_force_y_residual_rms_n"] = residual
            amplitude_run, _ = fit(t_all >= PATIENT_SETTLE_S)
            peak = float(np.abs(force_all[t_all >= PATIENT_SETTLE_S]).max())
        m["patient_force_y_amplitude_n"] = amplitude
        m["patient_force_y_amplitude_run_n"] = amplitude_run
        m["patient_force_y_peak_n"] = peak
        m["eq95_bound_n"] = bound
        if c.force_bound_rtol is not None:
            rel = abs(amplitude - bound) / bound
            result.checks.append(
                Check("eq. 95 force bound", rel, c.force_bound_rtol, bool(rel <= c.force_bound_rtol),
                      f"patient's y force at {w:g} rad/s over the first period: amplitude {amplitude:.4f} N against "
                      f"eq. 95's {bound:.4f} N ({rel * 100:.2f} %, bound {c.force_bound_rtol * 100:g} %)")
            )  # fmt: skip
    late = int(m["late_cycles"])
    result.checks.append(
        Check("cycle period kept", float(late), 0.0, late == 0,
              f"{late} of {rows} cycles started late (the cycle's frames did not fit in {s.host.period_us} us)")
    )  # fmt: skip
    if result.error is not None:
        result.checks.append(Check("run completed", 0.0, 0.0, False, f"the run ended on a fault: {result.error}"))


def offline_seed002_metrics(scenario: Scenario, steps: int) -> dict[str, float]:
    """Seed 002's simulation 03 offline (no CAN, ``hil.reproduce.seed002``) for the scenario's law and reference."""
    from plant.rrr_arm import RrrArm, RrrParameters

    from ..reproduce import seed002

    controller = "pd" if scenario.host.law == "left-inverse-pd" else "vs-mrac"
    if scenario.host.law == "left-inverse-vs-mrac" and scenario.host.gains.get("design") == "64":
        controller = "vs-mrac-64"
    spec = seed002.RunSpec(3, scenario.trajectory.reference, controller)  # type: ignore[arg-type]
    result = seed002.simulate(RrrArm(RrrParameters.table_3()), [spec], n_steps=max(1, steps))
    metrics = result.metrics[result.row(spec)]
    return {
        f"offline_{key}_{j + 1}": float(metrics[j, i])
        for j in range(metrics.shape[0]) for i, key in enumerate(("ise", "iae", "itse", "itae"))
    }  # fmt: skip


def joint_error_metrics(t_s: Array, error: Array) -> dict[str, float]:
    """ISE, IAE, ITSE and ITAE of each joint (seed 002 sec. 4): ``sum e^2 dt``, ``sum |e| dt``, with ``t`` weights."""
    if len(t_s) < 2:
        return {}
    dt = float(t_s[1] - t_s[0])
    out: dict[str, float] = {}
    for j in range(error.shape[1]):
        e = error[:, j]
        out[f"ise_{j + 1}"] = float(np.sum(e * e) * dt)
        out[f"iae_{j + 1}"] = float(np.sum(np.abs(e)) * dt)
        out[f"itse_{j + 1}"] = float(np.sum(t_s * e * e) * dt)
        out[f"itae_{j + 1}"] = float(np.sum(t_s * np.abs(e)) * dt)
    return out


def _eq95(m_yy: float, amplitude_m: float, omega: float, kp: float, kv: float) -> float:
    from ..host.control_laws import force_bound

    return float(force_bound(m_yy, amplitude_m, omega, kp, kv))
