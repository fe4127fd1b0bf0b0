"""Real-time serving over python-can virtual buses (wall clock: bounded waits, no fixed sleeps)."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Iterator

import can
import pytest

from hil.bus import open_bus
from hil.serve import run_realtime, serve_drives

from .fakes import EchoDrive, FailingDrive
from .test_adapter import RefusingBus

WAIT_S = 5.0


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """The drives' bus and a host bus on one fresh virtual channel."""
    channel = f"test-{uuid.uuid4()}"
    drive_bus, host_bus = open_bus(f"virtual:{channel}"), open_bus(f"virtual:{channel}")
    yield drive_bus, host_bus
    drive_bus.shutdown()
    host_bus.shutdown()


def _recv_id(bus: can.BusABC, can_id: int) -> can.Message:
    deadline = time.monotonic() + WAIT_S
    while (remaining := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=remaining)
        if msg is not None and msg.arbitration_id == can_id:
            return msg
    raise AssertionError(f"no frame {can_id:#x} within {WAIT_S} s")


def _wait_for(condition) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.005)


def test_serve_drives_boot_up_and_answer_request(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, host_bus = buses
    drive_1, drive_2 = EchoDrive(1), EchoDrive(2)
    with serve_drives(drive_bus, [drive_2, drive_1]) as emulator:
        assert list(emulator.drives) == [drive_1, drive_2]
        boot = _recv_id(host_bus, 0x701)
        assert bytes(boot.data) == b"\x00" and boot.timestamp == 0.0  # simulation time, not wall time
        host_bus.send(can.Message(arbitration_id=0x602, is_extended_id=False, data=b"\x40\x18\x10\x01"))
        answer = _recv_id(host_bus, 0x582)
        assert bytes(answer.data) == b"\x40\x18\x10\x01"
        answer_us = round(answer.timestamp * 1e6)
        assert answer_us % 100 == 0 and 0 < answer_us <= emulator.now_us
        stats = emulator.stats()
    assert not emulator.running
    assert stats["frames_in"] == 1
    assert stats["frames_out"] >= 3 and stats["send_errors"] == 0
    assert stats["now_us"] % 100 == 0 and stats["running"] == 1
    # The drives heard each other's boot-up (internal delivery, not echoed by the bus).
    assert [f.can_id for f in drive_1.received][:1] == [0x702]


def test_serve_drives_paces_to_wall_clock(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, _ = buses
    with serve_drives(drive_bus, [EchoDrive(1)]) as emulator:
        _wait_for(lambda: emulator.now_us >= 50_000)
        stats = emulator.stats()
    # Simulation time leads wall time by at most one batch (1 ms) plus a tick in progress.
    assert stats["now_us"] * 1e-6 <= stats["wall_elapsed_s"] + 0.002
    assert stats["sleeps"] > 0


def test_serve_drives_reraises_thread_exception_at_exit(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, _ = buses
    with pytest.raises(RuntimeError, match="broke at 500 us"):
        with serve_drives(drive_bus, [FailingDrive(1, fail_at_us=500)]) as emulator:
            _wait_for(lambda: not emulator.running)


def test_serve_drives_check_raises_once(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, _ = buses
    emulator = serve_drives(drive_bus, [FailingDrive(1, fail_at_us=0)])
    _wait_for(lambda: not emulator.running)
    with pytest.raises(RuntimeError):
        emulator.check()
    emulator.stop()  # already reported: nothing more to raise


def test_serve_drives_send_errors_are_counted_not_fatal() -> None:
    bus = RefusingBus()
    try:
        with serve_drives(bus, [EchoDrive(1), EchoDrive(2)]) as emulator:
            _wait_for(lambda: emulator.stats()["send_errors"] >= 2)
            assert emulator.running
    finally:
        bus.shutdown()


def test_serve_drives_rejects_bad_batch(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, _ = buses
    with pytest.raises(ValueError, match="batch_us"):
        serve_drives(drive_bus, [EchoDrive(1)], batch_us=150)


def test_run_realtime_runs_exact_duration(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, host_bus = buses
    stats = run_realtime(drive_bus, [EchoDrive(1)], duration_s=0.03)
    assert stats["now_us"] == 30_000 and stats["ticks"] == 300
    assert stats["frames_out"] == 1 and stats["interrupted"] == 0
    assert stats["wall_elapsed_s"] >= 0.029
    assert _recv_id(host_bus, 0x701).timestamp == 0.0


def test_run_realtime_stops_on_event(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, _ = buses
    stop = threading.Event()
    timer = threading.Timer(0.05, stop.set)
    timer.start()
    try:
        stats = run_realtime(drive_bus, [EchoDrive(1)], stop_event=stop)
    finally:
        timer.cancel()
        timer.join()
    # The loop stops before its next tick (it used to finish a 1 ms batch first): a whole number of ticks.
    assert stats["now_us"] > 0 and stats["now_us"] % 100 == 0


def test_run_realtime_says_it_is_ready_where_ctrl_c_gives_the_counters(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, _ = buses
    calls: list[int] = []
    stats = run_realtime(drive_bus, [EchoDrive(1)], duration_s=0.01, on_ready=lambda: calls.append(1))
    assert calls == [1] and stats["now_us"] == 10_000 and stats["interrupted"] == 0

    def interrupted_right_away() -> None:  # Ctrl-C (or SIGTERM) just after the command said "emulating"
        raise KeyboardInterrupt

    try:
        stats = run_realtime(drive_bus, [EchoDrive(2)], duration_s=1.0, on_ready=interrupted_right_away)
    except KeyboardInterrupt:  # would end pytest's whole session, not this test: turned into a failure
        pytest.fail("a Ctrl-C right after on_ready escaped run_realtime")
    assert stats["interrupted"] == 1 and stats["now_us"] == 0  # the counters, not an exception


def test_run_realtime_rejects_partial_tick_duration(buses: tuple[can.BusABC, can.BusABC]) -> None:
    drive_bus, _ = buses
    with pytest.raises(ValueError, match="duration_s"):
        run_realtime(drive_bus, [EchoDrive(1)], duration_s=0.00015)
