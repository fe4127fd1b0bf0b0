"""The timed medium's recipients per sender (``Scheduler._timed_others_of``): a delivery reaches, and is judged by
``latches_only`` of, every drive but its sender and the bus-off ones; a frame from outside or an error frame every
drive."""

from __future__ import annotations

from epos.frames import CanFrame
from hil.bus.simbus import SimBus
from hil.scheduler import HOST, Delivery, Scheduler

from .fakes import EchoDrive

_NOBODY: frozenset[object] = frozenset()


class _JudgingDrive(EchoDrive):
    """An EchoDrive with a ``latches_only`` that says False for the identifiers in ``refuses`` and logs each ask."""

    def __init__(self, node_id: int, refuses: set[int]) -> None:
        super().__init__(node_id)
        self.refuses = refuses
        self.asked: list[int] = []

    def latches_only(self, frame: CanFrame) -> bool:
        self.asked.append(frame.can_id)
        return frame.can_id not in self.refuses


def _three(refuses: dict[int, set[int]] | None = None) -> tuple[Scheduler, list[_JudgingDrive], list[CanFrame]]:
    refuses = refuses or {}
    drives = [_JudgingDrive(n, refuses.get(n, set())) for n in (1, 2, 3)]
    sent: list[CanFrame] = []
    return Scheduler(drives, medium=SimBus(), sink=sent.append), drives, sent


def test_a_delivery_reaches_every_drive_but_its_sender_and_the_bus_off_ones() -> None:
    scheduler, drives, sent = _three()
    frames = [CanFrame(0x181 + k, bytes([k]), timestamp_us=100) for k in range(5)]
    scheduler._hand_out(
        [
            Delivery(frames[0], 1, _NOBODY),  # drive 1's: to 2 and 3, and the host
            Delivery(frames[1], 2, frozenset({3})),  # drive 2's, drive 3 bus-off
            Delivery(frames[2], HOST, _NOBODY),  # the host's: every drive
            Delivery(CanFrame(0, error=True, timestamp_us=100), None, frozenset({1})),  # an error frame, 1 bus-off
            Delivery(frames[4], 7, _NOBODY),  # a sender that is no drive here: every drive
        ]
    )
    got = {drive.node_id: [f.can_id for f in drive.received] for drive in drives}
    assert got == {1: [0x182, 0x183, 0x185], 2: [0x181, 0x183, 0, 0x185], 3: [0x181, 0x183, 0, 0x185]}
    assert [f.can_id for f in sent] == [0x181, 0x182, 0x185]  # not the host's own frame, not the error frame


def test_latches_only_asks_every_drive_but_the_sender_and_the_bus_off_ones() -> None:
    # Each drive refuses its own TxPDO: the sender is never asked, so its own frame does not end the stretch.
    scheduler, drives, _ = _three({1: {0x181}, 2: {0x182}, 3: {0x183, 0x201}})
    own = [Delivery(CanFrame(0x180 + n, b"\x00", timestamp_us=100), n, _NOBODY) for n in (1, 2, 3)]
    assert scheduler._latches_only(own)
    assert [drive.asked for drive in drives] == [[0x182, 0x183], [0x181, 0x183], [0x181, 0x182]]
    # Drive 3 refuses 0x201 from the host; bus-off, it is not asked; on the bus, it is.
    rx = CanFrame(0x201, bytes(4), timestamp_us=100)
    assert scheduler._latches_only([Delivery(rx, HOST, frozenset({3}))])
    assert not scheduler._latches_only([Delivery(rx, HOST, _NOBODY)])
    # Another drive's frame that drive 3 refuses, sent by drive 3 itself: nobody refuses it.
    assert scheduler._latches_only([Delivery(rx, 3, _NOBODY)])
    assert not scheduler._latches_only([Delivery(rx, 1, _NOBODY)])
