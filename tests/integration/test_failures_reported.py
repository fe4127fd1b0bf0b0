"""A machine that crashes and a bus that fails end the emulator and the host with a clear report, not a traceback.

Seen in a real-time run over python-can-remote: the platform swung out of its workspace, the emulator died with a
CoSimulationError traceback, and the host, its bus closed under it, printed chained tracebacks from canopen's
receive thread and from its own shutdown.
"""

from __future__ import annotations

import threading
from typing import Any

import can
import pytest

import hil.scenario.commands as commands
import hil.serve
from hil.bus import BusSpec, open_bus
from hil.cli import main
from hil.cosim import CoSimulationError
from hil.scenario import load_scenario
from hil.scenario.commands import emulate, emulation_ports, host

CRASH = "plant step 4694000 -> 4694100 us failed: RehabPlatform: y_p = 0.45 m stretches the parallelogram flat"


def _crash(*args: Any, **kwargs: Any) -> dict[str, Any]:
    raise CoSimulationError(CRASH)


def test_a_machine_that_leaves_its_workspace_ends_the_emulation_with_the_reason(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(hil.serve, "run_realtime", _crash)
    bus = open_bus(BusSpec("virtual", "crash-test"))
    try:
        stats = emulate(load_scenario("rehab3"), bus, time_mode="realtime", duration_s=0.01)
    finally:
        bus.shutdown()
    assert stats["error"] == CRASH and stats["final_position_m"] is None
    out = capsys.readouterr().out
    assert "FAILED at" in out and "stretches the parallelogram flat" in out


def test_the_emulate_command_exits_non_zero_naming_the_crash(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(hil.serve, "run_realtime", _crash)
    assert main(["emulate", "--scenario", "rehab3", "--bus", "virtual:crash-cli", "--duration", "0.01"]) == 1
    captured = capsys.readouterr()
    assert "stretches the parallelogram flat" in captured.out
    assert "the machine failed" in captured.err and "Traceback" not in captured.err


class _FailingBus(can.BusABC):
    """A virtual bus whose receive side fails once ``broken`` is set, as a closed websocket does."""

    def __init__(self, channel: str) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel, ignore_config=True, preserve_timestamps=True)
        self.broken = threading.Event()
        super().__init__(channel=channel)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.broken.is_set():
            raise can.CanOperationError("the connection to the server was closed")
        return self._inner.recv(timeout), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        # Sends still go out: the receive thread is the first to see the failure, as with a closed websocket.
        self._inner.send(msg, timeout)

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


def test_a_host_whose_bus_fails_mid_run_stops_and_reports_it(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = load_scenario("rehab3")
    channel = "bus-loss-test"
    failing = _FailingBus(channel)
    monkeypatch.setattr("hil.bus.open_bus", lambda spec: failing)
    from hil.scenario.build import build_machine

    ports, _ = emulation_ports(build_machine(scenario, record=False))
    drives_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True, preserve_timestamps=True)
    thread_errors: list[BaseException] = []
    monkeypatch.setattr(threading, "excepthook", lambda args: thread_errors.append(args.exc_value))

    def after(done: int, total: int) -> None:
        if done == 20:
            failing.broken.set()

    try:
        with hil.serve.serve_drives(drives_bus, ports):
            summary = host(
                scenario, BusSpec("virtual", channel), allow_real_bus=False, time_mode="realtime",
                duration_s=0.2, out_dir=None, progress=after,
            )  # fmt: skip
    finally:
        drives_bus.shutdown()
    assert summary["error"] is not None and "the bus failed" in summary["error"]
    assert "the connection to the server was closed" in summary["error"]
    assert thread_errors == []  # canopen's receive thread ended quietly instead of dying with a traceback
    assert "the bus failed" in capsys.readouterr().out


def test_a_drive_whose_txpdos_stop_arriving_stops_the_host() -> None:
    # Every TxPDO1 of node 2 lost on the simulated bus: the law would run on that drive's last position for ever.
    from hil.scenario.run import run_lockstep

    lost = ["bus.faults.drop_probability=1.0", "bus.faults.affected_ids=[0x182]", "host.limits.missing_cycles=5"]
    result = run_lockstep(load_scenario("rehab3", lost), duration_s=0.1)
    assert result.error is not None and "node 2: no TxPDO in 5 consecutive cycles" in result.error
    assert len(result.record) == 4  # the fifth cycle without it stopped the run before its law
    assert list(result.record.missing_pdos) == [1, 1, 1, 1]


def test_txpdos_lost_now_and_then_do_not_stop_the_host() -> None:
    # A third of node 2's TxPDO1s lost (seeded): counted as missing, never 50 cycles in a row.
    from hil.scenario.run import run_lockstep

    some = ["bus.faults.drop_probability=0.33", "bus.faults.affected_ids=[0x182]"]
    result = run_lockstep(load_scenario("rehab3", some), duration_s=0.1)
    assert result.error is None
    assert 10 < int(result.record.missing_pdos.sum()) < 60
