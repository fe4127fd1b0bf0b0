"""The drive's frame intake and its steady-state short cuts give what the general path gives.

``EposDrive._take_inbound`` hands the host cycle's frames (a SYNC, PDOs, other nodes' frames) to the PDO service or
counts them without going through ``EposDrive._dispatch``. Checked here against the general path: every due frame
through ``_dispatch`` in arrival order, with the SYNC identifier looked up afresh before each one, over random batches
of every kind of frame (NMT commands that change the state or reload the identifiers, SYNCs of every length, PDOs in
and out of Operational, SDO requests, error control, extended and error frames) and unchecked changes of the SYNC
identifier between batches; and a SYNC whose RxPDO moves the SYNC identifier for the next frame of its tick.
"""

from __future__ import annotations

import random
from typing import Any

import pytest

from epos import EposDrive
from epos.frames import CanFrame

from .test_frame_path import SYNC_ID, TICK_US, _drive

_CATALOGUE = (
    CanFrame(SYNC_ID, b""),
    CanFrame(SYNC_ID, b"\x01"),
    CanFrame(SYNC_ID, b"\x01\x02"),
    CanFrame(SYNC_ID, b"", rtr=True),
    CanFrame(0x0A1, b""),  # the SYNC identifier after an unchecked write (below)
    CanFrame(0x201, bytes([0x0F, 0x00, 0x2C, 0x01])),  # own RxPDO 1: controlword, 0x2030
    CanFrame(0x201, bytes([0x06, 0x00, 0xD4, 0xFE])),
    CanFrame(0x201, bytes([0x0F, 0x00])),  # short
    CanFrame(0x201, b"", rtr=True, dlc=4),
    CanFrame(0x201, bytes(4), extended=True),
    CanFrame(0x181, bytes(6)),  # on own TxPDO 1: a collision
    CanFrame(0x181, b"", rtr=True),  # remote request for TxPDO 1
    CanFrame(0x182, bytes(6)),
    CanFrame(0x202, bytes(4)),
    CanFrame(0x000, bytes([0x01, 1])),  # NMT start
    CanFrame(0x000, bytes([0x80, 1])),  # NMT enter pre-operational
    CanFrame(0x000, bytes([0x02, 1])),  # NMT stop
    CanFrame(0x000, bytes([0x82, 1])),  # NMT reset communication (reloads 0x1005 and the PDO records)
    CanFrame(0x000, bytes([0x01, 0])),  # NMT start, every node
    CanFrame(0x601, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])),  # SDO upload of the statusword
    CanFrame(0x701, b"", rtr=True),  # guarding request
    CanFrame(0x705, b"\x05"),  # another node's heartbeat
    CanFrame(0x000, b"", error=True),
    CanFrame(0x083, bytes(8)),
)


def _general_take(drive: EposDrive, now_us: int, out: list[CanFrame]) -> None:
    """The general path: every due frame through ``_dispatch`` in arrival order, the identifiers looked up afresh."""
    inbound = drive._inbound
    due = [f for f in inbound if f.timestamp_us <= now_us]
    inbound[:] = [f for f in inbound if f.timestamp_us > now_us]
    for frame in due:
        drive._dispatch(frame, drive._wanted_ids()[0], now_us, out)


def _take_alike(fast: EposDrive, general: EposDrive, t: int) -> None:
    """The intake at ``t`` by ``_take_inbound`` on ``fast`` and by ``_general_take`` on ``general``: the same frames
    made and the same drive state; then the rest of the tick (the SDO answers, NMT commands, the state machine, PDO
    work), alike on both."""
    fast_out: list[CanFrame] = []
    general_out: list[CanFrame] = []
    fast._take_inbound(t, fast_out)
    _general_take(general, t, general_out)
    assert _observed(fast, fast_out) == _observed(general, general_out)
    assert fast.advance(t) == general.advance(t)


def _observed(drive: EposDrive, out: list[CanFrame]) -> tuple[Any, ...]:
    pdo = drive.pdo
    return (
        out,
        drive.frames_ignored,
        dict(drive.store._values),
        drive.store.revision,
        list(pdo._sync_rx.items()),
        list(pdo._latched),
        pdo.can_ids,
        [(t.last_data, t.inhibit_until_us, t.change_pending) for t in pdo.tpdos],
        drive.sdo.requests_pending,
        drive.nmt.state,
        drive.nmt.commands_pending,
        drive.state_machine.state,
        drive.state_machine.controlword,
        drive.guarding.rtr_pending,
        dict(drive.heartbeat_consumer.deadlines_us),
        [f for f in drive._inbound],
    )


def _build() -> tuple[EposDrive, int]:
    # RxPDO 1 synchronous (controlword, 0x2030), TxPDO 1 synchronous (statusword, position actual), Operational.
    return _drive(rx_words=(0x60400010, 0x20300010), tx_words=(0x60410010, 0x60640020))


@pytest.mark.parametrize("seed", range(12))
def test_intake_gives_what_dispatching_every_frame_gives(seed: int) -> None:
    rng = random.Random(seed)
    fast, t = _build()
    general, t_general = _build()
    assert t == t_general
    for _ in range(40):
        if rng.random() < 0.1:
            sync_cob_id = rng.choice((0x080, 0x0A1))
            for drive in (fast, general):  # unchecked: the SYNC moves until a reset communication reloads 0x1005
                drive.store.set(0x1005, 0, sync_cob_id)
        # Mostly the host cycle's frames, now and then anything; some stamped a tick later (they wait).
        pool = _CATALOGUE[:14] if rng.random() < 0.7 else _CATALOGUE
        batch = [rng.choice(pool) for _ in range(rng.randint(1, 8))]
        for frame in batch:
            stamp = t + (TICK_US if rng.random() < 0.1 else 0)
            copy = CanFrame(frame.can_id, frame.data, frame.rtr, frame.extended, frame.dlc, stamp, frame.error)
            fast.receive(copy)
            general.receive(copy)
        _take_alike(fast, general, t)
        t += TICK_US
        for drive in (fast, general):
            for frame in drive._inbound:
                assert frame.timestamp_us <= t
    assert _observed(fast, []) == _observed(general, [])


def test_a_host_cycle_in_operational_takes_the_short_cut_and_counts_the_others() -> None:
    drive, t = _build()
    ignored = drive.frames_ignored
    for frame in (
        CanFrame(0x201, bytes([0x0F, 0x00, 0x2C, 0x01]), timestamp_us=t),
        CanFrame(0x202, bytes(4), timestamp_us=t),
        CanFrame(0x182, bytes(6), timestamp_us=t),
    ):
        drive.receive(frame)
    out: list[CanFrame] = []
    drive._take_inbound(t, out)
    assert out == [] and drive.frames_ignored - ignored == 2 and list(drive.pdo._sync_rx) == [1]
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t + TICK_US))
    drive._take_inbound(t + TICK_US, out)
    assert [f.can_id for f in out] == [0x181] and drive.store.get(0x2030) == 300 and not drive.pdo._sync_rx


def test_identifiers_changed_by_a_sync_are_seen_by_the_next_frame_of_the_same_tick() -> None:
    # A listener on 0x2030 moves the SYNC when the SYNC applies the latched RxPDO: a second SYNC on the old identifier
    # in the same tick is counted as ignored, one on the new identifier in the next tick is a SYNC, on both paths.
    drives = []
    for _ in range(2):
        drive, t = _build()
        drive.store.add_listener(0x2030, lambda _sub, _value, store=drive.store: store.set(0x1005, 0, 0x0A1))
        drives.append(drive)
    fast, general = drives
    outs: list[list[CanFrame]] = [[], []]
    for now, frames in (
        (t, (CanFrame(0x201, bytes([0x0F, 0x00, 0x2C, 0x01])), CanFrame(SYNC_ID, b""), CanFrame(SYNC_ID, b""))),
        (t + TICK_US, (CanFrame(0x0A1, b""),)),
    ):
        for drive in drives:
            for frame in frames:
                drive.receive(CanFrame(frame.can_id, frame.data, timestamp_us=now))
        fast._take_inbound(now, outs[0])
        _general_take(general, now, outs[1])
        assert _observed(fast, outs[0]) == _observed(general, outs[1])
    assert len([f for f in outs[0] if f.can_id == 0x181]) == 2
