"""What the scenario commands of ``epos-hil`` do: ``demo SCENARIO``, ``emulate --scenario``, ``host``.

- :func:`demo`: the whole system in one process, lockstep (:func:`hil.scenario.run.run_lockstep`), with a
  progress bar and the report folder (:func:`hil.scenario.report.write_report`);
- :func:`emulate`: the machine alone (drives, true plant) on a bus, paced to the wall clock or stepped by the
  host's SYNCs; the mechanism is held until every drive is enabled, as holding brakes release with the
  power stage;
- :func:`host`: the host controller alone on a bus: the program a user points at real EPOS2s. It refuses
  to move motors on a bus that is not simulated (anything but the in-process medium, ``virtual``, a
  ``remote`` server on this machine, or ``vcan*``) without ``--allow-real-bus``, and always clips its set
  values to the scenario's current limit and stops at its speed limit.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .build import Machine, build_host, build_machine, kit_for
from .schema import Scenario

__all__ = ["BrakeRelease", "ProgressBar", "demo", "emulate", "host"]


class ProgressBar:
    """A one-line progress bar on a stream (a line per 10 % when the stream is not a terminal)."""

    def __init__(self, label: str, stream: TextIO | None = None, *, period_s: float = 1e-3) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period_s = period_s
        self.start = time.perf_counter()
        self.shown = -1

    def __call__(self, done: int, total: int) -> None:
        percent = 100 * done // max(total, 1)
        step = 1 if self.tty else 10
        if percent // step == self.shown // step and done != total:
            return
        self.shown = percent
        wall = time.perf_counter() - self.start
        sim = done * self.period_s
        rtf = sim / wall if wall > 0 else 0.0
        width = 30
        filled = width * done // max(total, 1)
        text = (
            f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {percent:3d} % "
            f"{sim:.1f}/{total * self.period_s:.1f} s simulated, {rtf:.2f}x real time"
        )
        if self.tty:
            self.stream.write("\r" + text + ("\n" if done == total else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


# -- demo ---------------------------------------------------------------------------------------------------


def demo(
    scenario: Scenario,
    out_dir: str | Path,
    *,
    duration_s: float | None = None,
    plots: bool = True,
    quiet: bool = False,
    out: TextIO | None = None,
) -> tuple[Any, list[Path]]:
    """Run ``scenario`` in lockstep, write its report folder and print the summary; return (result, files)."""
    from .report import summary_text, write_report
    from .run import run_lockstep

    stream = out if out is not None else sys.stdout
    bar = None if quiet else ProgressBar(scenario.name, period_s=scenario.host.period_us * 1e-6)
    if not quiet:
        print(f"epos-hil demo: {scenario.title}", file=stream, flush=True)
        print(f"  from {scenario.source}; lockstep, {scenario.n_joints} emulated EPOS2 (nodes "
              f"{', '.join(map(str, scenario.drives.nodes))}) and a python canopen host in one process", file=stream, flush=True)
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    # The trace is streamed into the folder during the run (a killed run keeps it); the report rewrites it whole.
    streamed = folder / "trace.log" if ".log" in scenario.bus.trace else None
    result = run_lockstep(scenario, duration_s=duration_s, progress=bar, stream_trace=streamed)
    files = write_report(result, folder, plots=plots)
    print(summary_text(result), file=stream)
    print(f"report: {Path(out_dir)} ({', '.join(p.name for p in files)})", file=stream, flush=True)
    return result, files


# -- emulate ------------------------------------------------------------------------------------------------


class BrakeRelease:
    """Wrap the last co-simulation port: release the clamped mechanism once every drive is Operation Enabled.

    The scheduler advances the ports in node-ID order; the check runs after the last one each tick.
    """

    def __init__(self, machine: Machine, port: Any) -> None:
        self.machine = machine
        self.port = port
        self.node_id = port.node_id
        self.released_at_us: int | None = None

    def receive(self, frame: Any) -> None:
        self.port.receive(frame)

    def advance(self, now_us: int) -> list[Any]:
        frames = self.port.advance(now_us)
        if self.released_at_us is None and all(d.state_machine.operation_enabled for d in self.machine.drives):
            self.machine.cosim.release()
            self.released_at_us = now_us
        return frames

    def next_deadline_us(self) -> int | None:
        return self.port.next_deadline_us()

    @property
    def quiet_group(self) -> Any:
        """The port's co-simulation, so that the scheduler still runs its quiet ticks at once
        (:meth:`hil.scheduler.Scheduler.run_quiet`): they need the mechanism released, and after the release
        this wrapper has nothing left to do."""
        return getattr(self.port, "quiet_group", None)


def emulation_ports(machine: Machine) -> tuple[list[Any], BrakeRelease]:
    """The ports to serve, the last wrapped in a :class:`BrakeRelease`."""
    ports = list(machine.cosim.ports)
    brake = BrakeRelease(machine, ports[-1])
    ports[-1] = brake
    return ports, brake


def emulate(
    scenario: Scenario,
    bus: Any,
    *,
    time_mode: str,
    duration_s: float | None,
    stop_event: threading.Event | None = None,
    storage: Any = None,
    out: TextIO | None = None,
    batch_us: int | None = None,
    on_ready: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Serve the scenario's machine on ``bus`` until ``duration_s`` (simulated), Ctrl-C or ``stop_event``.

    ``batch_us`` is the real-time loop's lead (:func:`hil.serve.run_realtime`; ``None``: 1000 us, ten ticks).
    ``on_ready`` is called once the machine is built and the loop is about to serve it, where a Ctrl-C already
    ends the run with its summary (``stats["interrupted"]``): the place to tell a user that it is emulating.
    """
    from ..cosim import CoSimulationError, run_sync_stepped
    from ..serve import run_realtime

    stream = out if out is not None else sys.stdout
    machine = build_machine(scenario, storage=storage, record=False)
    ports, brake = emulation_ports(machine)
    stats: dict[str, Any]
    error = None
    try:
        if time_mode == "sync":
            period = scenario.host.period_us
            max_syncs = None if duration_s is None else max(1, round(duration_s * 1e6 / period))
            try:
                if on_ready is not None:
                    on_ready()
                stats = dict(run_sync_stepped(bus, ports, period_us=period, max_syncs=max_syncs, stop_event=stop_event))
                stats["interrupted"] = False
            except KeyboardInterrupt:  # Ctrl-C: the machine stops where the last SYNC left it
                stats = {"interrupted": True, "now_us": machine.cosim.now_us}
        else:
            # A lead of 1 ms: the co-simulation's quiet ticks (Scheduler.run_quiet) run in stretches of up to the
            # lead, so a cycle's quiet ticks run as one compiled call; frames still end the wait at once.
            stats = dict(
                run_realtime(
                    bus, ports, duration_s=duration_s, stop_event=stop_event, batch_us=batch_us or 1000, on_ready=on_ready
                )
            )
    except CoSimulationError as exc:
        # The mechanism left its workspace (or met a singularity): the machine cannot go on, and the drives
        # stop answering with it, as a real machine stops at a crash.
        error = str(exc)
        stats = {"interrupted": False, "now_us": machine.cosim.now_us}
    stats["error"] = error
    kit = kit_for(scenario)
    pose = kit.task_position(machine.plant, machine.cosim.q) if error is None else None
    stats["released_at_us"] = brake.released_at_us
    stats["final_position_m"] = None if pose is None else [float(v) for v in pose]
    released = ("held throughout (the drives were never all enabled)" if brake.released_at_us is None
                else f"released at {brake.released_at_us / 1e6:.4f} s")  # fmt: skip
    if error is not None:
        print(f"epos-hil: machine {scenario.name}: {released}; FAILED at {machine.cosim.now_us / 1e6:.4f} s: {error}",
              file=stream, flush=True)  # fmt: skip
    else:
        print(f"epos-hil: machine {scenario.name}: {released}; end effector at ({', '.join(f'{v:.4f}' for v in pose)}) m",
              file=stream, flush=True)  # fmt: skip
    return stats


# -- host ---------------------------------------------------------------------------------------------------


class _SteppedClock:
    """The host's clock in SYNC-stepped runs: waiting advances it at once (the emulator keeps the time)."""

    def __init__(self) -> None:
        self.now = 0.0

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += max(0.0, seconds)


def host(
    scenario: Scenario,
    spec: Any,
    *,
    allow_real_bus: bool,
    time_mode: str,
    duration_s: float | None,
    out_dir: str | Path | None,
    progress: Callable[[int, int], None] | None = None,
    out: TextIO | None = None,
) -> dict[str, Any]:
    """Run the scenario's host on the bus ``spec`` (a :class:`hil.bus.BusSpec`); return its summary.

    Raises
    ------
    hil.host.safety.MotionNotAllowed
        For a real bus without ``allow_real_bus``, before anything is sent.
    """
    from ..bus import open_bus
    from ..host.safety import require_motion_opt_in
    from ..host.session import add_epos2_nodes, network_on_bus, write_current_gains
    from .run import check_speed_limit, configure_host, make_controller

    stream = out if out is not None else sys.stdout
    require_motion_opt_in(spec, allow_real_bus)
    side = build_host(scenario)
    bus = open_bus(spec)
    summary: dict[str, Any] = {"scenario": scenario.name, "bus": str(spec), "time_mode": time_mode}
    controller = None
    network = None
    record = None
    try:
        network = network_on_bus(bus)
        # SYNC-stepped, the emulator answers an SDO request after the cycle it is running (slow machines, the
        # CI's emulated VM): wait longer than canopen's 0.3 s.
        nodes = add_epos2_nodes(network, scenario.drives.nodes, sdo_timeout_s=10.0 if time_mode == "sync" else None)
        for node in nodes:
            write_current_gains(node, scenario.drives.current_gains)
        stepped = _SteppedClock() if time_mode == "sync" else None
        controller = make_controller(
            scenario, side, network, nodes, tx_timeout_s=2.0 if stepped is not None else None,
            clock=None if stepped is None else stepped.clock, sleep=None if stepped is None else stepped.sleep,
        )  # fmt: skip
        print(f"epos-hil host: {scenario.title} on {spec} ({time_mode})", file=stream, flush=True)
        configure_host(controller, side)
        duration = scenario.duration_s if duration_s is None else duration_s

        def each(done: int, total: int) -> None:
            assert controller is not None
            check_speed_limit(scenario, controller)
            if progress is not None:
                progress(done, total)

        try:
            record = controller.run(duration, progress=each)
            summary["error"] = None
        except Exception as exc:  # stop the drives, keep what was recorded, report the fault
            record = controller.record
            summary["error"] = _bus_error_text(exc, network)
        try:
            controller.shutdown()
        except Exception as exc:  # the bus is gone: nothing more can be sent
            if summary["error"] is None:
                summary["error"] = _bus_error_text(exc, network)
    except KeyboardInterrupt:
        summary["error"] = "interrupted"
        if controller is not None:
            try:
                controller.shutdown()
            except Exception:
                pass
        record = controller.record if controller is not None else None
    finally:
        try:
            if network is not None:
                network.disconnect()
            bus.shutdown()
        except Exception:  # a bus that failed may fail again on the way out; its error is reported already
            if summary.get("error") is None:
                raise
    summary.update(_host_metrics(scenario, side, record))
    text = _host_summary_text(scenario, summary)
    print(text, file=stream, flush=True)
    if out_dir is not None and record is not None:
        _write_host_report(Path(out_dir), scenario, record, summary, text)
    return summary


def _bus_error_text(exc: Exception, network: Any) -> str:
    """``exc`` as the summary reports it; a failure of the bus itself is named as such."""
    from ..bus import is_bus_failure

    notifier = getattr(network, "notifier", None)
    lost = getattr(notifier, "exception", None)
    if lost is None and is_bus_failure(exc):
        lost = exc
    if lost is not None:
        return f"the bus failed ({type(lost).__name__}: {lost}); is the emulator still running?"
    return f"{type(exc).__name__}: {exc}"


def _host_metrics(scenario: Scenario, side: Any, record: Any) -> dict[str, Any]:
    if record is None or len(record) == 0:
        return {"cycles": 0}
    kit = kit_for(scenario)
    x = np.array([kit.task_position(side.model, q) for q in record.q])
    if scenario.system == "rehab3":
        x_ref = record.reference_position
    else:
        x_ref = np.array([kit.task_position(side.model, q) for q in record.reference_position])
    error = np.linalg.norm(x_ref - x, axis=1)
    out: dict[str, Any] = {
        "cycles": int(len(record)),
        "late_cycles": int(record.overrun.sum()),
        "missing_pdos": int(record.missing_pdos.sum()),
        "final_position_m": [float(v) for v in x[-1]],
        "final_error_m": float(error[-1]),
        "tracking_error_max_m": float(error.max()),
    }
    if scenario.trajectory.target is not None:
        out["final_error_m"] = float(np.linalg.norm(np.asarray(scenario.trajectory.target) - x[-1]))
    if scenario.check.tracking_error_max_m is not None:
        after = record.t_s >= scenario.check.tracking_after_s - 1e-12
        out["tracking_error_after_m"] = float(error[after].max()) if after.any() else math.nan
    return out


def _host_summary_text(scenario: Scenario, s: dict[str, Any]) -> str:
    lines = [f"host {scenario.name}: {s.get('cycles', 0)} cycles, {s.get('late_cycles', 0)} late, "
             f"{s.get('missing_pdos', 0)} TxPDOs missing"]  # fmt: skip
    if "final_error_m" in s:
        lines.append(
            f"  measured end effector ({', '.join(f'{v:.4f}' for v in s['final_position_m'])}) m; final error "
            f"{s['final_error_m'] * 1e3:.3f} mm, largest tracking error {s['tracking_error_max_m'] * 1e3:.2f} mm"
        )
    if s.get("error"):
        lines.append(f"  stopped on: {s['error']} (drives sent 0 mA and disabled)")
    return "\n".join(lines)


def _write_host_report(folder: Path, scenario: Scenario, record: Any, summary: dict[str, Any], text: str) -> None:
    from .report import _atomic_write, _write_text

    folder.mkdir(parents=True, exist_ok=True)
    _write_text(folder / "host-summary.txt", text + "\n")
    _write_text(folder / "host-summary.json", json.dumps(summary, indent=2, sort_keys=True, default=float) + "\n")

    def save(path: Path) -> None:
        with open(path, "wb") as f:
            np.savez(f, **record.as_dict())

    _atomic_write(folder / "host-timeseries.npz", save)
