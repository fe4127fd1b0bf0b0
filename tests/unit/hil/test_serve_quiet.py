"""The real-time loop runs a co-simulation's quiet ticks at once, within its pacing rule (hil/serve.py).

On the fake clock of test_serve_pacing: a stand-in for a co-simulation (every drive of the scheduler shares one
``quiet_group``) says how many quiet ticks it ran; the loop must hand it only the ticks that may start now and
not past its next look at the bus, never a tick with a frame to deliver, and count the time all the same.
"""

from __future__ import annotations

import threading

import can
import pytest

from epos.frames import CanFrame
from hil.clock import Pacer
from hil.scheduler import Scheduler
from hil.serve import _RealtimeLoop

from .test_serve_pacing import WALL0_S, ClockedDrive, FakeClock, ScriptedBus, _no_sleep

TICK_US = 100


class QuietGroup:
    """Runs every stretch it is offered (as a co-simulation whose drives have nothing to do would)."""

    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock
        self.ports: list[QuietDrive] = []
        self.calls: list[tuple[int, int, float]] = []  # (now_us, max_ticks, wall s)

    def run_quiet_ticks(self, now_us: int, max_ticks: int) -> int:
        self.calls.append((now_us, max_ticks, self.clock.now_s - WALL0_S))
        return max_ticks


class QuietDrive(ClockedDrive):
    def __init__(self, node_id: int, clock: FakeClock, group: QuietGroup) -> None:
        super().__init__(node_id, clock)
        self.quiet_group = group
        group.ports.append(self)


def _loop(bus: ScriptedBus, clock: FakeClock, lead_ticks: int) -> tuple[_RealtimeLoop, QuietGroup, QuietDrive]:
    group = QuietGroup(clock)
    drive = QuietDrive(1, clock, group)
    loop = _RealtimeLoop(bus, Scheduler([drive], TICK_US), Pacer(clock=clock, sleep=_no_sleep), lead_ticks)
    return loop, group, drive


def test_quiet_stretches_stay_within_the_lead_and_the_clock_keeps_up() -> None:
    clock = FakeClock()
    bus = ScriptedBus(clock)
    loop, group, drive = _loop(bus, clock, lead_ticks=2)
    try:
        loop.run(threading.Event(), 2000)
    finally:
        bus.shutdown()
    stats = loop.stats()
    assert stats["now_us"] == 2000 and stats["ticks"] == 20 and stats["overruns"] == 0
    assert group.calls, "the loop never offered quiet ticks"
    for now_us, max_ticks, wall_s in group.calls:
        assert 1 <= max_ticks <= 2  # never beyond the lead of two ticks
        # The stretch's first tick may start: simulation time after it leads the wall clock by at most the lead.
        assert (now_us + TICK_US - 200) * 1e-6 <= wall_s + 1e-12
    quiet = sum(m for _, m, _ in group.calls)
    assert quiet + len(drive.advanced_us) == 20  # every tick ran once, one way or the other
    assert bus.timeouts == [pytest.approx(200e-6)] * 9  # the same waits as ticking one by one


def test_a_frame_is_delivered_in_an_ordinary_tick() -> None:
    clock = FakeClock()
    bus = ScriptedBus(clock, [(450e-6, 0x601)])
    loop, group, drive = _loop(bus, clock, lead_ticks=1)
    try:
        loop.run(threading.Event(), 1000)
    finally:
        bus.shutdown()
    (request,) = [f for f in drive.received if isinstance(f, CanFrame) and f.can_id == 0x601]
    assert request.timestamp_us == 500  # as without quiet ticks: the first tick due at or after its arrival
    assert 500 in drive.advanced_us  # that tick ran the drive's own way, which answered it
    assert 500 not in [now for now, _, _ in group.calls]
    (answer,) = [m for m in bus.sent if m.arbitration_id == 0x581]
    assert answer.timestamp == pytest.approx(500e-6)
    assert isinstance(answer, can.Message)
