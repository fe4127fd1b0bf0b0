"""Scheduler: step order, time, and period validation (lockstep, no clock)."""

from __future__ import annotations

import pytest

from epos.frames import CanFrame
from hil.scheduler import DriveLike, Scheduler

from .fakes import EchoDrive, ScriptedDrive


def test_fake_drive_satisfies_drive_like() -> None:
    assert isinstance(EchoDrive(1), DriveLike)


def test_scheduler_now_us_starts_at_zero_and_steps_by_tick() -> None:
    scheduler = Scheduler([EchoDrive(1)], tick_us=100)
    assert scheduler.now_us == 0
    scheduler.step()
    assert scheduler.now_us == 100


def test_scheduler_advances_every_tick_in_node_id_order_with_exact_times() -> None:
    calls: list[tuple[str, int, int]] = []
    drives = [EchoDrive(3, calls), EchoDrive(1, calls), EchoDrive(2, calls)]
    scheduler = Scheduler(drives, tick_us=100)
    assert [d.node_id for d in scheduler.drives] == [1, 2, 3]
    scheduler.run_until(300)
    advances = [(node, t) for kind, node, t in calls if kind == "advance"]
    assert advances == [(1, 0), (2, 0), (3, 0), (1, 100), (2, 100), (3, 100), (1, 200), (2, 200), (3, 200)]


def test_scheduler_frame_from_drive_reaches_others_next_tick_never_itself() -> None:
    talk = CanFrame(0x181, b"\x11\x22")
    talker = ScriptedDrive(1, {200: [talk]})
    listener = EchoDrive(2)
    sent: list[CanFrame] = []
    scheduler = Scheduler([listener, talker], tick_us=100, sink=sent.append)
    scheduler.run_until(400)
    # Out at tick 200, stamped 200, after the boot-ups of tick 0.
    assert sent == [CanFrame(0x701, b"\x00", timestamp_us=0), CanFrame(0x702, b"\x00", timestamp_us=0),
                    CanFrame(0x181, b"\x11\x22", timestamp_us=200)]
    # Each drive hears the other's boot-up at tick 100, and drive 2 hears 0x181 at tick 300.
    assert listener.received == [CanFrame(0x701, b"\x00", timestamp_us=100),
                                 CanFrame(0x181, b"\x11\x22", timestamp_us=300)]
    assert talker.received == [CanFrame(0x702, b"\x00", timestamp_us=100)]


def test_scheduler_delivers_before_advance_within_a_tick() -> None:
    calls: list[tuple[str, int, int]] = []
    drives = [EchoDrive(1, calls), EchoDrive(2, calls)]
    scheduler = Scheduler(drives, tick_us=100)
    scheduler.step()
    calls.clear()
    scheduler.inject(CanFrame(0x000, b"\x01\x00"))
    scheduler.step()
    assert calls == [
        # (a) deliver: the boot-ups of tick 0 (each to the other drive), then the injected frame to both.
        ("receive", 2, 100), ("receive", 1, 100), ("receive", 1, 100), ("receive", 2, 100),
        # (b) advance in node-ID order.
        ("advance", 1, 100), ("advance", 2, 100),
    ]
    assert [f.can_id for f in drives[0].received] == [0x702, 0x000]


def test_scheduler_injected_frames_stamped_with_next_tick_in_arrival_order() -> None:
    drive = EchoDrive(5)
    sent: list[CanFrame] = []
    scheduler = Scheduler([drive], sink=sent.append)
    scheduler.run_until(1000)
    scheduler.inject(CanFrame(0x605, b"\x40\x00\x10\x00", timestamp_us=123456))
    scheduler.inject(CanFrame(0x080))
    scheduler.step()
    assert drive.received == [
        CanFrame(0x605, b"\x40\x00\x10\x00", timestamp_us=1000),
        CanFrame(0x080, timestamp_us=1000),
    ]
    assert sent[-1] == CanFrame(0x585, b"\x40\x00\x10\x00", timestamp_us=1000)


def test_scheduler_out_frames_restamped_with_tick_time() -> None:
    sent: list[CanFrame] = []
    drive = ScriptedDrive(1, {100: [CanFrame(0x181, b"\x01", timestamp_us=999)]})
    Scheduler([drive], sink=sent.append).run_until(200)
    assert sent[-1].timestamp_us == 100


def test_scheduler_run_until_is_exact_and_composes() -> None:
    drive = EchoDrive(1)
    scheduler = Scheduler([drive], tick_us=100)
    scheduler.run_until(1000)
    assert scheduler.now_us == 1000
    assert drive.advanced_us == list(range(0, 1000, 100))
    scheduler.run_for(500)
    scheduler.run_until(1500)  # already there: no tick
    assert scheduler.now_us == 1500
    assert drive.advanced_us == list(range(0, 1500, 100))
    assert scheduler.stats() == {"now_us": 1500, "ticks": 15, "frames_in": 0, "frames_out": 1}


def test_scheduler_two_runs_identical() -> None:
    def run() -> list[CanFrame]:
        sent: list[CanFrame] = []
        scheduler = Scheduler([EchoDrive(2), ScriptedDrive(1, {300: [CanFrame(0x602, b"\x01")]})], sink=sent.append)
        scheduler.run_until(1000)
        return sent

    first = run()
    assert first == run()
    assert CanFrame(0x582, b"\x01", timestamp_us=400) in first  # drive 2 answers drive 1's request next tick


@pytest.mark.parametrize("call, name", [
    (lambda s: s.run_until(150), "t_us"),
    (lambda s: s.run_for(250), "duration_us"),
    (lambda s: s.run_for(-100), "duration_us"),
])
def test_scheduler_rejects_partial_ticks_naming_parameter(call, name) -> None:  # type: ignore[no-untyped-def]
    scheduler = Scheduler([EchoDrive(1)], tick_us=100)
    with pytest.raises(ValueError, match=name):
        call(scheduler)
    assert scheduler.now_us == 0


def test_scheduler_rejects_float_time() -> None:
    with pytest.raises(TypeError, match="t_us"):
        Scheduler([EchoDrive(1)]).run_until(100.0)  # type: ignore[arg-type]


def test_scheduler_rejects_going_back() -> None:
    scheduler = Scheduler([EchoDrive(1)])
    scheduler.run_until(500)
    with pytest.raises(ValueError, match="before now_us"):
        scheduler.run_until(200)


@pytest.mark.parametrize("tick_us", [0, -100])
def test_scheduler_rejects_bad_tick(tick_us: int) -> None:
    with pytest.raises(ValueError, match="tick_us"):
        Scheduler([EchoDrive(1)], tick_us=tick_us)


def test_scheduler_rejects_duplicate_and_out_of_range_node_ids() -> None:
    with pytest.raises(ValueError, match="node_id 1"):
        Scheduler([EchoDrive(1), EchoDrive(1)])
    with pytest.raises(ValueError, match="outside"):
        Scheduler([EchoDrive(128)])


def test_scheduler_sink_exception_propagates() -> None:
    def sink(frame: CanFrame) -> None:
        raise RuntimeError("sink broke")

    with pytest.raises(RuntimeError, match="sink broke"):
        Scheduler([EchoDrive(1)], sink=sink).step()


def test_a_drive_subclass_that_overrides_receive_gets_every_frame_through_it() -> None:
    # EposDrive's own receive is its frame list's append (taken once by the scheduler); a subclass's override must
    # still be the one called, and the frames it passes on still reach the drive's tick.
    from epos import EposDrive

    class Counting(EposDrive):
        def __init__(self, node_id: int) -> None:
            super().__init__(node_id)
            self.seen: list[int] = []

        def receive(self, frame: CanFrame) -> None:
            self.seen.append(frame.can_id)
            super().receive(frame)

    counting, plain = Counting(1), EposDrive(2)
    assert plain.receive == plain._inbound.append and counting.receive.__func__ is Counting.receive
    scheduler = Scheduler([counting, plain], quiet_ticks=False)
    scheduler.run_until(1000)
    ignored = counting.frames_ignored
    scheduler.inject(CanFrame(0x123, b"\x01"))  # nobody's identifier: counted as ignored by both drives
    scheduler.run_until(1200)
    assert 0x123 in counting.seen and 0x702 in counting.seen  # the other drive's boot-up, then the frame
    assert counting.frames_ignored == ignored + 1
    assert counting._inbound == [] and plain._inbound == []
