"""The intake's short cuts of session 11 give what their general paths give.

- ``ObjectStore.pdo_fields_writer`` (the PDO service's writer of an RxPDO's fields, one, two or more) against
  ``pdo_write`` field by field: the same values stored, the same revisions, the same validator and listener calls, a
  field refused by its limits, a validator or a listener dropped and the next written;
- ``PdoService.on_sync`` with one or several synchronous RxPDOs latched against the field-by-field application (the
  decoded fields written in turn by ``pdo_write``), a field's listener reconfiguring the PDOs included;
- the multi-frame intake's count of frames on no identifier it looks at (extended and error frames in NMT Stopped
  among them) against every frame through ``_dispatch``;
- the tick's refresh of its stored values (0x2030 read on its own) against a derivation from scratch;
- the position actual value with the encoder's count inline, inverted or not, against ``IncrementalEncoder.count``.
"""

from __future__ import annotations

import random
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canopen_dict import load_dictionary
from canopen_dict.units import hundred_ms_to_s, ma_to_a
from epos import EposDrive
from epos.cia301.nmt import NmtState
from epos.cia301.sdo_abort import SdoAbortError
from epos.frames import CanFrame
from epos.motor.encoder import IncrementalEncoder
from epos.objdict import ObjectStore

from .test_frame_path import SYNC_ID, TICK_US, _drive
from .test_s9drive_intake import _CATALOGUE, _build, _take_alike

# -- ObjectStore.pdo_fields_writer against pdo_write --------------------------------------------------------------

# Entries without hooks, with EDS limits narrower than their type, with a validator (added below) and with listeners.
FIELDS = ((0x2030, 0), (0x60C4, 6), (0x6410, 2), (0x6086, 0), (0x6040, 0), (0x607A, 0))


def _hook(store: ObjectStore, calls: list[tuple[Any, ...]]) -> None:
    def odd_refused(sub: int, value: int | bytes) -> None:
        calls.append(("validate", sub, value))
        if isinstance(value, int) and value % 2:
            raise SdoAbortError(0x06090030, "odd")

    def refuses_large(sub: int, value: int | bytes) -> None:
        calls.append(("listen-1", sub, value))
        if isinstance(value, int) and value > 1000:
            raise SdoAbortError(0x06090030, "a listener's refusal, after the value was stored")

    store.add_validator(0x6086, odd_refused)
    store.add_listener(0x6040, refuses_large)
    store.add_listener(0x6040, lambda sub, value: calls.append(("listen-2", sub, value, store.revision)))
    store.add_listener(0x2030, lambda sub, value: calls.append(("listen-3", sub, value, store.revision)))


def _value_for(key: tuple[int, int], draw: st.DrawFn) -> int:
    """A value a payload's field for ``key`` holds: the EDS limits and around them, within the entry's type."""
    entry = load_dictionary(1).entry(*key)
    low, high = entry.min_value, entry.max_value
    span = 1 << (8 * (entry.size or 4))
    type_low, type_high = (-(span // 2), span // 2 - 1) if entry.signed else (0, span - 1)
    candidates = [v for v in (low, high, low - 1, high + 1, 0, 1, 1001, type_low, type_high) if type_low <= v <= type_high]
    return draw(st.sampled_from(candidates) | st.integers(low, high))


@st.composite
def _field_writes(draw: st.DrawFn) -> tuple[tuple[tuple[int, int], ...], list[tuple[int, ...]]]:
    keys = tuple(draw(st.lists(st.sampled_from(FIELDS), min_size=1, max_size=4)))
    count = draw(st.integers(0, 12))
    return keys, [tuple(_value_for(key, draw) for key in keys) for _ in range(count)]


@settings(max_examples=150, deadline=None)
@given(case=_field_writes(), hooks_first=st.booleans())
def test_fields_writer_does_what_pdo_write_does_field_by_field(
    case: tuple[tuple[tuple[int, int], ...], list[tuple[int, ...]]], hooks_first: bool
) -> None:
    keys, payloads = case
    general, fast = ObjectStore(load_dictionary(1)), ObjectStore(load_dictionary(1))
    calls_general: list[tuple[Any, ...]] = []
    calls_fast: list[tuple[Any, ...]] = []
    if hooks_first:
        _hook(general, calls_general)
        _hook(fast, calls_fast)
    write = fast.pdo_fields_writer([fast.entry(*key) for key in keys])
    if not hooks_first:  # installed after the writer was made: called all the same
        _hook(general, calls_general)
        _hook(fast, calls_fast)
    for values in payloads:
        for key, value in zip(keys, values):
            entry = general.entry(*key)
            general.pdo_write(entry, value.to_bytes(entry.size, "little", signed=entry.signed))
        write(values)
        assert general.snapshot(range(0x10000)) == fast.snapshot(range(0x10000))
        assert general.revision == fast.revision
    assert calls_general == calls_fast


def test_fields_writer_refused_fields_are_dropped_and_the_next_written() -> None:
    store = ObjectStore(load_dictionary(1))
    calls: list[tuple[Any, ...]] = []
    _hook(store, calls)
    write = store.pdo_fields_writer([store.entry(0x6086, 0), store.entry(0x6040, 0), store.entry(0x2030, 0)])
    before = store.stored(0x6086)
    revision = store.revision
    write((1, 2000, 7))  # 0x6086 refused by its validator, 0x6040 stored then refused by a listener, 0x2030 written
    assert store.stored(0x6086) == before and store.stored(0x6040) == 2000 and store.stored(0x2030) == 7
    assert store.revision == revision + 2
    assert [call[0] for call in calls] == ["validate", "listen-1", "listen-3"]
    two = store.pdo_fields_writer([store.entry(0x6040, 0), store.entry(0x2030, 0)])
    calls.clear()
    two((5, 9))
    assert calls == [("listen-1", 0, 5), ("listen-2", 0, 5, revision + 3), ("listen-3", 0, 9, revision + 4)]


# -- on_sync against the field-by-field application ---------------------------------------------------------------


def _field_by_field(drive: EposDrive) -> None:
    """Make ``drive``'s PDO service take a SYNC the general way: every latched RxPDO in receive order, each field
    decoded and written by ``pdo_write`` (the mapping as loaded at that moment), then the TxPDOs sampled."""
    pdo = drive.pdo
    store = drive.store
    sample_at_sync = pdo.on_sync

    def on_sync(now_us: int) -> list[CanFrame]:
        pending = list(pdo._sync_rx.items())
        pdo._sync_rx.clear()
        for number, data in pending:
            offset = 0
            for entry in pdo.rpdos[number - 1].entries:
                size = entry.size
                store.pdo_write(entry, data[offset : offset + size])
                offset += size
        return sample_at_sync(now_us)  # nothing latched now: the TxPDOs alone

    pdo.on_sync = on_sync  # type: ignore[method-assign]


def _two_rpdos() -> tuple[EposDrive, int]:
    """RxPDO 1 (controlword, 0x2030) and RxPDO 2 (0x6086 with its validator, 0x6410:02 of narrower limits), both
    synchronous, TxPDO 1 (statusword, position actual) synchronous."""
    drive, t = _drive(rx_words=(0x60400010, 0x20300010), tx_words=(0x60410010, 0x60640020))
    store = drive.store
    drive.receive(CanFrame(0x000, bytes([0x80, 1]), timestamp_us=t))  # pre-operational: map RxPDO 2
    drive.advance(t)
    store.sdo_write(0x1401, 1, (0x301).to_bytes(4, "little"))
    store.sdo_write(0x1401, 2, b"\x01")
    store.sdo_write(0x1601, 0, b"\x00")
    store.sdo_write(0x1601, 1, (0x60860010).to_bytes(4, "little"))
    store.sdo_write(0x1601, 2, (0x64100210).to_bytes(4, "little"))
    store.sdo_write(0x1601, 0, b"\x02")
    t += TICK_US
    drive.receive(CanFrame(0x000, bytes([0x01, 1]), timestamp_us=t))
    drive.advance(t)
    assert drive.nmt.state is NmtState.OPERATIONAL
    return drive, t + TICK_US


@pytest.mark.parametrize("seed", range(8))
def test_on_sync_applies_what_the_field_by_field_writes_give(seed: int) -> None:
    rng = random.Random(seed)
    fast, t = _two_rpdos()
    general, _ = _two_rpdos()
    _field_by_field(general)
    for drive in (fast, general):  # 0x2030 above 1000 moves the SYNC (a listener's change of the identifiers)
        drive.store.add_listener(
            0x2030, lambda _sub, value, store=drive.store: store.set(0x1005, 0, 0x0A1 if int(value) > 1000 else 0x080)
        )
    for _ in range(30):
        frames = []
        for _ in range(rng.randint(0, 3)):
            if rng.random() < 0.6:
                data = rng.choice((0x0006, 0x0007, 0x000F, 0x001F, 0x0080, 0xFFFF)).to_bytes(2, "little")
                data += rng.randint(-32768, 32767).to_bytes(2, "little", signed=True)
                frames.append(CanFrame(0x201, data))
            else:
                data = rng.choice((0, 1, rng.randint(0, 0xFFFF))).to_bytes(2, "little")  # 0x6086: 0 and 1 valid
                data += rng.choice((5, 25000, 25001, rng.randint(0, 0xFFFF))).to_bytes(2, "little")  # 0x6410:02
                frames.append(CanFrame(0x301, data))
        frames.append(CanFrame(rng.choice((SYNC_ID, 0x0A1)), b""))
        made = []
        for drive in (fast, general):
            for frame in frames:
                drive.receive(CanFrame(frame.can_id, frame.data, timestamp_us=t))
            made.append(drive.advance(t))
        assert made[0] == made[1]
        assert fast.store.snapshot(range(0x10000)) == general.store.snapshot(range(0x10000))
        assert fast.store.revision == general.store.revision
        assert fast.state_machine.state is general.state_machine.state
        assert fast.frames_ignored == general.frames_ignored
        t += TICK_US


def test_on_sync_with_two_rxpdos_latched_applies_both_in_receive_order() -> None:
    drive, t = _two_rpdos()
    written: list[tuple[int, int]] = []
    drive.store.add_listener(0x2030, lambda _sub, value: written.append((0x2030, int(value))))
    drive.store.add_listener(0x6410, lambda _sub, value: written.append((0x6410, int(value))))
    drive.receive(CanFrame(0x301, bytes([0x00, 0x00, 0x05, 0x00]), timestamp_us=t))
    drive.receive(CanFrame(0x201, bytes([0x0F, 0x00, 0x2C, 0x01]), timestamp_us=t))
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    drive.advance(t)
    assert written == [(0x6410, 5), (0x2030, 300)] and not drive.pdo._sync_rx


# -- the multi-frame intake's count of frames on no identifier looked at -------------------------------------------

# Frames on identifiers the drive does not look at: standard, extended, error and remote ones.
UNWANTED = (
    CanFrame(0x182, bytes(6)),
    CanFrame(0x182, bytes(6), extended=True),
    CanFrame(0x183, b"", error=True),
    CanFrame(0x202, b"", rtr=True, dlc=4),
    CanFrame(0x1FFFF, bytes(2), extended=True),
)


@pytest.mark.parametrize("state", [NmtState.OPERATIONAL, NmtState.PRE_OPERATIONAL, NmtState.STOPPED])
@pytest.mark.parametrize("seed", range(6))
def test_frames_on_no_identifier_looked_at_are_counted_as_dispatching_counts_them(seed: int, state: NmtState) -> None:
    rng = random.Random(seed)
    fast, t = _build()
    general, _ = _build()
    for _ in range(25):
        for drive in (fast, general):
            drive.nmt.state = state
        pool = UNWANTED + _CATALOGUE[:14] if rng.random() < 0.8 else UNWANTED + _CATALOGUE
        batch = [rng.choice(pool) for _ in range(rng.randint(2, 9))]
        for frame in batch:
            copy = CanFrame(frame.can_id, frame.data, frame.rtr, frame.extended, frame.dlc, t, frame.error)
            fast.receive(copy)
            general.receive(copy)
        _take_alike(fast, general, t)
        t += TICK_US


def test_in_stopped_only_extended_and_error_frames_on_no_identifier_looked_at_are_counted() -> None:
    drive, t = _build()
    drive.nmt.state = NmtState.STOPPED
    ignored = drive.frames_ignored
    for frame in UNWANTED:
        drive.receive(CanFrame(frame.can_id, frame.data, frame.rtr, frame.extended, frame.dlc, t, frame.error))
    drive._take_inbound(t, [])
    assert drive.frames_ignored - ignored == 3 and not drive._inbound


# -- the tick's stored values ----------------------------------------------------------------------------------------

TICK_ENTRIES = (
    ((0x2030, 0), (-2000, -1, 0, 1, 250, 1500, 32767)),
    ((0x6060, 0), (-3, 1, 3, 6, 7)),
    ((0x1005, 0), (0x080, 0x0A1, 0x40000080)),
    ((0x6410, 1), (500, 1000, 2000)),
    ((0x6410, 2), (1000, 2000, 4000)),
    ((0x6410, 5), (1, 40, 300)),
)


def _derived(drive: EposDrive) -> tuple[Any, ...]:
    return (
        drive._current_set_value_a, drive._mode_value, drive._sync_can_id, drive._peak_current_a,
        drive._continuous_current_a, drive._thermal_time_constant_s,
    )  # fmt: skip


def _from_scratch(store: ObjectStore) -> tuple[Any, ...]:
    return (
        ma_to_a(int(store.stored(0x2030))), int(store.stored(0x6060)), int(store.stored(0x1005)) & 0x7FF,
        ma_to_a(int(store.stored(0x6410, 2))), ma_to_a(int(store.stored(0x6410, 1))),
        hundred_ms_to_s(int(store.stored(0x6410, 5))),
    )  # fmt: skip


@pytest.mark.parametrize("seed", range(6))
def test_tick_refresh_derives_what_a_derivation_from_scratch_gives(seed: int) -> None:
    rng = random.Random(seed)
    drive = EposDrive(1)
    store = drive.store
    for _ in range(60):
        for _ in range(rng.choice((0, 1, 1, 2, 3))):
            key, values = rng.choice(TICK_ENTRIES if rng.random() < 0.4 else TICK_ENTRIES[:1])
            store.set(*key, rng.choice(values))
        drive._refresh_tick_parameters(store.revision)
        assert _derived(drive) == _from_scratch(store) and drive._tick_revision == store.revision


# -- position actual ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("inverted", [False, True])
@pytest.mark.parametrize("angle", [0.0, -0.0, 1e-9, -1e-9, 12.3, -12.3, 4.0e6, -4.0e6])
@pytest.mark.parametrize("offset_qc", [0, 7, -(2**31), 2**33 + 5])
def test_position_actual_is_the_encoders_count_wrapped(inverted: bool, angle: float, offset_qc: int) -> None:
    drive = EposDrive(1)
    drive.encoder = IncrementalEncoder(512, inverted=inverted)
    drive.motor.angle_rad = angle
    drive._position_offset_qc = offset_qc
    count = drive.encoder.count(angle) - offset_qc
    assert drive.position_actual_qc() == (count + 2**31) % 2**32 - 2**31



def test_a_repeated_rxpdo_moves_to_the_end_of_the_receive_order_and_a_long_one_is_cut() -> None:
    drive, t = _two_rpdos()
    written: list[tuple[int, int]] = []
    drive.store.add_listener(0x2030, lambda _sub, value: written.append((0x2030, int(value))))
    drive.store.add_listener(0x6410, lambda _sub, value: written.append((0x6410, int(value))))
    for frame in (
        CanFrame(0x201, bytes([0x0F, 0x00, 0x01, 0x00])),
        CanFrame(0x301, bytes([0x00, 0x00, 0x05, 0x00, 0xAA, 0xBB])),  # longer than its mapping: the first 4 bytes
        CanFrame(0x201, bytes([0x0F, 0x00, 0x02, 0x00, 0xCC])),  # the newest of RxPDO 1, now after RxPDO 2
    ):
        drive.pdo.receive_operational(CanFrame(frame.can_id, frame.data, timestamp_us=t))
    assert list(drive.pdo._sync_rx.items()) == [(2, bytes([0x00, 0x00, 0x05, 0x00])), (1, bytes([0x0F, 0x00, 0x02, 0x00]))]
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    drive.advance(t)
    assert written == [(0x6410, 5), (0x2030, 2)]


def test_stored_getter_reads_the_stored_value_live() -> None:
    store = EposDrive(1).store
    read = store.stored_getter(0x2030)
    store.set(0x2030, 0, 42)
    assert read() == 42
    assert store.stored_getter(0x6041)() == store.stored(0x6041)  # the stored statusword, not its reader's value
    with pytest.raises(KeyError):
        store.stored_getter(0x2030, 9)
