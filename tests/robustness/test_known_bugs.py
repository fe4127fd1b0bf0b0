"""Faults the fuzzing found, once pinned here with strict xfails, now fixed: each test states the behaviour.

The workflow for a new one: a test of the right behaviour marked ``xfail(strict=True)``, and if the fault
stops the fuzzing, a stand-in in ``harness.KNOWN_BUG_GUARDS``; when the fault is fixed, both go (the strict
xfail fails the run until then).
"""

from __future__ import annotations

import pytest

from epos import EposDrive
from epos.frames import CanFrame

from .harness import NODE_ID, TICK_US, Watched, initiate
from .sdo_oracle import abort_data

RX, TX = 0x600 + NODE_ID, 0x580 + NODE_ID
GAINS = [(0x60F6, 1), (0x60F6, 2), (0x60F9, 1), (0x60F9, 2), (0x60FB, 1), (0x60FB, 2), (0x60FB, 3)]


def _raw_drive() -> EposDrive:
    drive = EposDrive(NODE_ID)
    drive.advance(0)
    return drive


@pytest.mark.parametrize("index, sub", GAINS)
def test_negative_gain_by_sdo_is_refused_with_an_abort(index: int, sub: int) -> None:
    drive = _raw_drive()
    drive.receive(CanFrame(RX, initiate(0x2B, index, sub, (-1 & 0xFFFF).to_bytes(2, "little")), timestamp_us=TICK_US))
    answers = [f.data for f in drive.advance(TICK_US) if f.can_id == TX]
    assert answers == [abort_data(0x06090030, index, sub)]


def test_negative_gain_by_rxpdo_is_dropped() -> None:
    drive = _raw_drive()
    t = TICK_US
    remap = (
        initiate(0x2F, 0x1600, 0, b"\x00"),
        initiate(0x23, 0x1600, 1, (0x60F60110).to_bytes(4, "little")),  # RxPDO1 = 0x60F6:01 (current P gain)
        initiate(0x2F, 0x1600, 0, b"\x01"),
    )
    for data in remap:
        drive.receive(CanFrame(RX, data, timestamp_us=t))
        drive.advance(t)
        t += TICK_US
    drive.receive(CanFrame(0, bytes([0x01, NODE_ID]), timestamp_us=t))
    drive.advance(t)
    t += TICK_US
    drive.receive(CanFrame(0x200 + NODE_ID, b"\x00\x80", timestamp_us=t))
    assert drive.advance(t) == []  # the refused field is dropped: no EMCY, no fault
    assert drive.store.stored(0x60F6, 1) == 300
    t += TICK_US
    drive.receive(CanFrame(0x200 + NODE_ID, (400).to_bytes(2, "little"), timestamp_us=t))
    drive.advance(t)
    assert drive.store.stored(0x60F6, 1) == 400  # the mapping works: a gain in range is taken


def test_negative_gain_on_an_unguarded_watched_drive_is_refused() -> None:
    w = Watched(guard_known_bugs=False)
    out = w.step(TICK_US, [CanFrame(RX, initiate(0x2B, 0x60F6, 1, b"\xff\xff"))])
    assert [f.data for f in out] == [abort_data(0x06090030, 0x60F6, 1)]
    assert w.drive.store.stored(0x60F6, 1) == 300


@pytest.mark.parametrize("index, sub", GAINS)
def test_gain_range_ends_are_accepted(index: int, sub: int) -> None:
    drive = _raw_drive()
    for k, value in enumerate((0, 32767), start=1):
        t = k * TICK_US
        drive.receive(CanFrame(RX, initiate(0x2B, index, sub, value.to_bytes(2, "little")), timestamp_us=t))
        assert [f.data[:4] for f in drive.advance(t) if f.can_id == TX] == [bytes([0x60]) + initiate(0x2B, index, sub)[1:4]]
        assert drive.store.stored(index, sub) == value


@pytest.mark.parametrize("can_id", [0x000, 0x581, 0x605, 0x701])
def test_restricted_emcy_cob_id_is_refused(can_id: int) -> None:
    w = Watched()
    out = w.step(TICK_US, [CanFrame(RX, initiate(0x23, 0x1014, 0, can_id.to_bytes(4, "little")))])
    assert [f.data for f in out] == [abort_data(0x06090030, 0x1014, 0)]
    assert w.drive.store.stored(0x1014, 0) == 0x80 + NODE_ID


@pytest.mark.parametrize("cob_id", [0x100, 0x0FF, 0x80 + 0x7F, 0x181, 0x80000000 | 0x701])
def test_unrestricted_or_invalid_emcy_cob_id_is_accepted(cob_id: int) -> None:
    w = Watched()
    out = w.step(TICK_US, [CanFrame(RX, initiate(0x23, 0x1014, 0, cob_id.to_bytes(4, "little")))])
    assert [f.data[:4] for f in out] == [bytes([0x60, 0x14, 0x10, 0x00])]
    assert w.drive.store.stored(0x1014, 0) == cob_id


@pytest.mark.parametrize("can_id", [0x000, 0x07F, 0x101, 0x180, 0x585, 0x605, 0x6E0, 0x705, 0x7FF])
@pytest.mark.parametrize("invalid_bit", [0, 1 << 31], ids=["", "bit31"])
def test_restricted_sync_cob_id_is_refused(can_id: int, invalid_bit: int) -> None:
    w = Watched()
    value = can_id | invalid_bit
    out = w.step(TICK_US, [CanFrame(RX, initiate(0x23, 0x1005, 0, value.to_bytes(4, "little")))])
    assert [f.data for f in out] == [abort_data(0x06090030, 0x1005, 0)]
    assert w.drive.store.stored(0x1005, 0) == 0x80


def _operational_with_sync_tpdo() -> Watched:
    w = Watched()
    w.step(TICK_US, [CanFrame(RX, initiate(0x2F, 0x1800, 2, b"\x01"))])  # TxPDO1 synchronous
    w.step(TICK_US, [CanFrame(0, bytes([0x01, NODE_ID]))])
    w.step(TICK_US)
    return w


def test_sync_cob_id_moved_to_a_free_id_takes_sync_there() -> None:
    w = _operational_with_sync_tpdo()
    out = w.step(TICK_US, [CanFrame(RX, initiate(0x23, 0x1005, 0, (0x081).to_bytes(4, "little")))])
    assert [f.data[:4] for f in out] == [bytes([0x60, 0x05, 0x10, 0x00])]
    assert w.step(TICK_US, [CanFrame(0x080)]) == []
    assert [f.can_id for f in w.step(TICK_US, [CanFrame(0x081)])] == [0x180 + NODE_ID]


@pytest.mark.parametrize("length", range(2, 9))
def test_sync_frame_of_2_to_8_bytes_is_not_a_sync(length: int) -> None:
    w = _operational_with_sync_tpdo()
    ignored = w.drive.frames_ignored
    assert w.step(TICK_US, [CanFrame(0x080, bytes(range(length)))]) == []
    assert w.drive.frames_ignored == ignored + 1
    # 0 or 1 byte (the counter) is a SYNC.
    for data in (b"", b"\x07"):
        assert [f.can_id for f in w.step(TICK_US, [CanFrame(0x080, data)])] == [0x180 + NODE_ID]


@pytest.mark.parametrize("command", [0x02, 0x82], ids=["stop", "reset-communication"])
def test_sdo_request_before_an_nmt_command_in_the_same_tick_is_answered(command: int) -> None:
    w = Watched()
    out = w.step(TICK_US, [CanFrame(RX, initiate(0x40, 0x1000, 0)), CanFrame(0, bytes([command, NODE_ID]))])
    assert [f.data[:4] for f in out if f.can_id == TX] == [bytes([0x43, 0x00, 0x10, 0x00])]
    if command == 0x82:  # the answer goes out before the boot-up frame of the reset, in arrival order
        assert [f.can_id for f in out] == [TX, 0x700 + NODE_ID]


@pytest.mark.parametrize("command", [0x02, 0x82], ids=["stop", "reset-communication"])
def test_sdo_request_after_an_nmt_command_in_the_same_tick_sees_the_new_state(command: int) -> None:
    w = Watched()
    out = w.step(TICK_US, [CanFrame(0, bytes([command, NODE_ID])), CanFrame(RX, initiate(0x40, 0x1000, 0))])
    answers = [f.data[:4] for f in out if f.can_id == TX]
    # Stopped: no SDO; after reset communication the node is Pre-operational again and answers.
    assert answers == ([] if command == 0x02 else [bytes([0x43, 0x00, 0x10, 0x00])])


def test_mapping_write_before_nmt_start_in_the_same_tick_is_taken_in_pre_operational() -> None:
    """The request came while the node was Pre-operational, where a mapping may change ([G1])."""
    w = Watched()
    out = w.step(TICK_US, [CanFrame(RX, initiate(0x2F, 0x1A00, 0, b"\x00")), CanFrame(0, bytes([0x01, NODE_ID]))])
    assert [f.data[:4] for f in out if f.can_id == TX] == [bytes([0x60, 0x00, 0x1A, 0x00])]
    assert w.drive.store.stored(0x1A00, 0) == 0
