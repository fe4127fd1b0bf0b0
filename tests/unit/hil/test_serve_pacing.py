"""The real-time loop's pacing on a fake clock: when it waits, for how long, and which tick gets a frame.

A scripted bus (:class:`ScriptedBus`) delivers frames at chosen instants of a fake wall clock; waiting in its
``recv`` moves that clock forward, to the frame's arrival or by the whole timeout. Nothing here sleeps or
reads the real clock, so every assertion is exact.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator

import can
import pytest

from epos.frames import CanFrame
from hil.clock import Pacer
from hil.scheduler import Scheduler
from hil.serve import _RealtimeLoop

from .fakes import EchoDrive

TICK_US = 100
WALL0_S = 500.0  # the fake wall clock at the start of a run


class FakeClock:
    def __init__(self) -> None:
        self.now_s = WALL0_S

    def __call__(self) -> float:
        return self.now_s


def _no_sleep(seconds: float) -> None:
    raise AssertionError(f"the loop slept blind for {seconds} s instead of waiting on the bus")


class ScriptedBus(can.BusABC):
    """A bus whose frames arrive at given fake-clock instants; ``recv`` moves the fake clock while it waits."""

    def __init__(self, clock: FakeClock, arrivals: list[tuple[float, int]] | None = None) -> None:
        super().__init__(channel="scripted")
        self.clock = clock
        self.arrivals = sorted(arrivals or [])  # (wall instant relative to WALL0_S, CAN-ID)
        self.timeouts: list[float] = []  # every blocking wait, in seconds
        self.sent: list[can.Message] = []

    def recv(self, timeout: float | None = None) -> can.Message | None:
        assert timeout is not None, "the loop must never wait without a timeout"
        if timeout > 0:
            self.timeouts.append(timeout)
        if self.arrivals:
            at_s, can_id = self.arrivals[0]
            arrival_s = WALL0_S + at_s
            if arrival_s <= self.clock.now_s + timeout:
                self.arrivals.pop(0)
                self.clock.now_s = max(self.clock.now_s, arrival_s)
                return can.Message(arbitration_id=can_id, is_extended_id=False, data=b"\x40\x00\x10\x00")
        self.clock.now_s += timeout
        return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)


class ClockedDrive(EchoDrive):
    """An EchoDrive that notes the fake wall time at which each tick starts, and may take wall time."""

    def __init__(self, node_id: int, clock: FakeClock, busy_s: dict[int, float] | None = None) -> None:
        super().__init__(node_id)
        self.clock = clock
        self.started_s: dict[int, float] = {}
        self.busy_s = busy_s or {}

    def advance(self, now_us: int) -> list[CanFrame]:
        self.started_s[now_us] = self.clock.now_s - WALL0_S
        self.clock.now_s += self.busy_s.get(now_us, 0.0)
        return super().advance(now_us)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


def _run(bus: ScriptedBus, drive: ClockedDrive, lead_ticks: int, end_us: int) -> _RealtimeLoop:
    pacer = Pacer(clock=bus.clock, sleep=_no_sleep)
    loop = _RealtimeLoop(bus, Scheduler([drive], TICK_US), pacer, lead_ticks)
    loop.run(threading.Event(), end_us)
    return loop


@pytest.fixture
def closing() -> Iterator[list[can.BusABC]]:
    buses: list[can.BusABC] = []
    yield buses
    for bus in buses:
        bus.shutdown()


def test_quiet_bus_one_wait_per_lead_with_the_time_left(clock: FakeClock, closing: list[can.BusABC]) -> None:
    bus = ScriptedBus(clock)
    closing.append(bus)
    drive = ClockedDrive(1, clock)
    loop = _run(bus, drive, lead_ticks=2, end_us=2000)
    # Ticks 0 and 100 may start at once (lead 200 us); then one wait of 200 us per pair of ticks.
    assert bus.timeouts == [pytest.approx(200e-6)] * 9
    assert drive.advanced_us == list(range(0, 2000, TICK_US))
    # Each pair starts when its first tick is due, the second one tick early (the lead).
    for t_us, started_s in drive.started_s.items():
        assert started_s == pytest.approx((t_us - t_us % 200) * 1e-6)
    stats = loop.stats()
    assert stats["sleeps"] == 9 and stats["overruns"] == 0 and stats["ticks"] == 20


def test_lead_of_one_tick_waits_for_every_tick(clock: FakeClock, closing: list[can.BusABC]) -> None:
    bus = ScriptedBus(clock)
    closing.append(bus)
    drive = ClockedDrive(1, clock)
    _run(bus, drive, lead_ticks=1, end_us=1000)
    assert bus.timeouts == [pytest.approx(100e-6)] * 9
    for t_us, started_s in drive.started_s.items():
        assert started_s == pytest.approx(t_us * 1e-6)  # never before its due time


def test_frame_goes_into_the_first_tick_due_after_it_and_runs_at_once(
    clock: FakeClock, closing: list[can.BusABC]
) -> None:
    bus = ScriptedBus(clock, [(450e-6, 0x601)])
    closing.append(bus)
    drive = ClockedDrive(1, clock)
    _run(bus, drive, lead_ticks=1, end_us=1000)
    (request,) = [f for f in drive.received if f.can_id == 0x601]
    assert request.timestamp_us == 500  # the first tick due at or after the arrival at 450 us
    assert drive.started_s[500] == pytest.approx(450e-6)  # run on arrival, not at its due time
    assert drive.started_s[600] == pytest.approx(600e-6)  # then back on the wall clock
    # The wait for tick 500 ended early, by the frame: 100 us asked for, 50 us used.
    assert bus.timeouts[:5] == [pytest.approx(100e-6)] * 5
    (answer,) = [m for m in bus.sent if m.arbitration_id == 0x581]
    assert answer.timestamp == pytest.approx(500e-6)


def test_frame_with_a_lead_of_two_ticks_goes_into_the_next_tick_to_run(
    clock: FakeClock, closing: list[can.BusABC]
) -> None:
    bus = ScriptedBus(clock, [(450e-6, 0x601)])
    closing.append(bus)
    drive = ClockedDrive(1, clock)
    _run(bus, drive, lead_ticks=2, end_us=1000)
    # At 400 us ticks 400 and 500 ran (500 one tick early); the frame goes into 600, run at once.
    (request,) = [f for f in drive.received if f.can_id == 0x601]
    assert request.timestamp_us == 600
    assert drive.started_s[600] == pytest.approx(450e-6)
    # Then the quiet-bus rhythm again: a wait until the next tick is due, and a pair of ticks.
    assert drive.started_s[700] == pytest.approx(700e-6)
    assert drive.started_s[800] == pytest.approx(700e-6)


def test_stream_of_frames_leads_at_most_one_tick_beyond_the_rule(
    clock: FakeClock, closing: list[can.BusABC]
) -> None:
    arrivals = [(k * 10e-6, 0x601) for k in range(1, 200)]  # a frame every 10 us for 2 ms
    bus = ScriptedBus(clock, arrivals)
    closing.append(bus)
    drive = ClockedDrive(1, clock)
    lead_us = 200
    loop = _run(bus, drive, lead_ticks=2, end_us=3000)
    for t_us, started_s in drive.started_s.items():
        # Rule: tick t starts once t + tick - lead is due; a waiting frame may pull it one tick earlier.
        assert started_s >= (t_us - lead_us) * 1e-6 - 1e-12
    assert loop.stats()["frames_in"] == 199
    stamps = [f.timestamp_us for f in drive.received if f.can_id == 0x601]
    assert stamps == sorted(stamps) and len(stamps) == 199


def test_frames_arriving_while_ticks_run_back_to_back_get_the_next_tick(
    clock: FakeClock, closing: list[can.BusABC]
) -> None:
    # Tick 300 (started at 200 us, with 200) takes 2.05 ms of wall time: the loop is late and catches up
    # tick by tick. A frame arriving during the slow tick is taken at the poll before the next tick, not
    # at the end of the catch-up.
    bus = ScriptedBus(clock, [(1.0e-3, 0x601)])
    closing.append(bus)
    drive = ClockedDrive(1, clock, busy_s={300: 2.05e-3})
    loop = _run(bus, drive, lead_ticks=2, end_us=3000)
    (request,) = [f for f in drive.received if f.can_id == 0x601]
    assert request.timestamp_us == 400
    # Late ticks are counted as before: 400..1200 start at 2250 us, more than 1 ms (the slack) after
    # their due time; 1300 starts 950 us late.
    assert loop.stats()["overruns"] == 9
    assert loop.stats()["max_lateness_us"] == pytest.approx(1850.0)
    assert drive.started_s[1300] == pytest.approx(2250e-6)


def test_stop_event_ends_the_run_between_ticks(clock: FakeClock, closing: list[can.BusABC]) -> None:
    bus = ScriptedBus(clock)
    closing.append(bus)
    stop = threading.Event()

    class StoppingDrive(ClockedDrive):
        def advance(self, now_us: int) -> list[CanFrame]:
            if now_us == 700:
                stop.set()
            return super().advance(now_us)

    drive = StoppingDrive(1, clock)
    loop = _RealtimeLoop(bus, Scheduler([drive], TICK_US), Pacer(clock=clock, sleep=_no_sleep), 2)
    loop.run(stop)
    assert drive.advanced_us[-1] == 700 and loop.scheduler.now_us == 800


class SwitchIntervalProbe(EchoDrive):
    """Notes the interpreter's thread switch interval (in us) while the loop steps it."""

    def __init__(self, node_id: int) -> None:
        super().__init__(node_id)
        self.seen: set[int] = set()

    def advance(self, now_us: int) -> list[CanFrame]:
        self.seen.add(round(sys.getswitchinterval() * 1e6))
        return super().advance(now_us)


@pytest.fixture
def default_switch_interval() -> Iterator[float]:
    before = sys.getswitchinterval()
    sys.setswitchinterval(0.005)
    yield 0.005
    sys.setswitchinterval(before)


def test_switch_interval_lowered_while_running_and_put_back(
    default_switch_interval: float, clock: FakeClock, closing: list[can.BusABC]
) -> None:
    bus = ScriptedBus(clock)
    closing.append(bus)
    drive = SwitchIntervalProbe(1)
    loop = _RealtimeLoop(bus, Scheduler([drive], TICK_US), Pacer(clock=clock, sleep=_no_sleep), 2, 0.0005)
    loop.run(threading.Event(), 1000)
    assert drive.seen == {500}
    assert sys.getswitchinterval() == pytest.approx(default_switch_interval)


def test_switch_interval_none_leaves_it_and_a_shorter_one_is_kept(
    default_switch_interval: float, clock: FakeClock, closing: list[can.BusABC]
) -> None:
    bus = ScriptedBus(clock)
    closing.append(bus)
    for asked, expected_us in ((None, 5000), (0.05, 5000)):
        drive = SwitchIntervalProbe(1)
        loop = _RealtimeLoop(bus, Scheduler([drive], TICK_US), Pacer(clock=clock, sleep=_no_sleep), 2, asked)
        loop.run(threading.Event(), 500)
        assert drive.seen == {expected_us}
    assert sys.getswitchinterval() == pytest.approx(default_switch_interval)


def test_nested_loops_put_the_interval_back_when_the_last_one_ends(
    default_switch_interval: float, clock: FakeClock, closing: list[can.BusABC]
) -> None:
    outer_bus, inner_bus = ScriptedBus(clock), ScriptedBus(clock)
    closing.extend([outer_bus, inner_bus])
    inner_drive = SwitchIntervalProbe(2)
    inner_pacer = Pacer(clock=clock, sleep=_no_sleep)
    inner = _RealtimeLoop(inner_bus, Scheduler([inner_drive], TICK_US), inner_pacer, 1, 0.001)

    class OuterDrive(SwitchIntervalProbe):
        def advance(self, now_us: int) -> list[CanFrame]:
            if now_us == 300:  # a second loop of the process starts and ends while this one runs
                inner.run(threading.Event(), 300)
            return super().advance(now_us)

    outer_drive = OuterDrive(1)
    outer_pacer = Pacer(clock=clock, sleep=_no_sleep)
    outer = _RealtimeLoop(outer_bus, Scheduler([outer_drive], TICK_US), outer_pacer, 2, 0.0005)
    outer.run(threading.Event(), 1000)
    assert outer_drive.seen == {500}  # not raised to 1 ms, nor put back early
    assert inner_drive.seen == {500}
    assert sys.getswitchinterval() == pytest.approx(default_switch_interval)


@pytest.mark.parametrize("bad", [0.0, -0.001, float("nan"), float("inf")])
def test_bad_switch_interval_is_refused(bad: float, closing: list[can.BusABC]) -> None:
    from hil.serve import serve_drives

    bus = ScriptedBus(FakeClock())
    closing.append(bus)
    with pytest.raises(ValueError, match="switch_interval_s"):
        serve_drives(bus, [EchoDrive(1)], switch_interval_s=bad)


@pytest.mark.parametrize("threads, yielded", [(2, True), (1, False)])
def test_after_sending_the_loop_lets_other_threads_run_before_the_next_tick(
    threads: int, yielded: bool, clock: FakeClock, closing: list[can.BusABC], monkeypatch: pytest.MonkeyPatch
) -> None:
    # Tick 0 sends the boot-up and tick 100 may start at once (lead 200 us). With another thread in the
    # process (the python-can-remote server's sender), the loop first waits briefly in the receive.
    monkeypatch.setattr(threading, "active_count", lambda: threads)
    bus = ScriptedBus(clock)
    closing.append(bus)
    drive = ClockedDrive(1, clock)
    _run(bus, drive, lead_ticks=2, end_us=400)
    assert [m.arbitration_id for m in bus.sent] == [0x701]
    if yielded:
        assert bus.timeouts[0] == pytest.approx(20e-6)
        assert drive.started_s[100] == pytest.approx(20e-6)
    else:
        assert bus.timeouts[0] == pytest.approx(200e-6)  # straight to tick 100, then the quiet-bus wait
        assert drive.started_s[100] == 0.0


def test_no_yield_when_the_next_tick_must_wait_anyway(
    clock: FakeClock, closing: list[can.BusABC], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(threading, "active_count", lambda: 2)
    bus = ScriptedBus(clock, [(450e-6, 0x601)])
    closing.append(bus)
    drive = ClockedDrive(1, clock)
    _run(bus, drive, lead_ticks=1, end_us=1000)
    # The answer at tick 500 (run at 450 us, on arrival): tick 600 is not due before 600 us, so the loop
    # goes to its ordinary wait, 150 us, not to a short one first (the boot-up at tick 0 neither: tick 100
    # may not start before 100 us with a lead of one tick).
    assert drive.started_s[500] == pytest.approx(450e-6)
    assert bus.timeouts == [pytest.approx(t_s) for t_s in [100e-6] * 5 + [150e-6] + [100e-6] * 3]
