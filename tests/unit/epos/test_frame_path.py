"""The drive's frame path keeps CiA 301's rules while it takes its short cuts.

TPDOs are packed and RxPDOs unpacked with one ``struct`` call per PDO, the PDO service keeps the functions that
read its mapped values and write its RPDO fields (``ObjectStore.checked_writer``), ``EposDrive._dispatch`` skips
frames no service of the drive takes with one look-up, the controlword reaches the modes only when it changes
their bit 4, and the tick re-derives its cached stored values only from the entries that changed. These tests
check the results against the field-by-field rules (``epos.objdict.encode_value`` / ``decode_value``,
``ObjectStore.write_checked``, the order of checks in ``_dispatch``, every write handed to the modes) for every
kind of value and change.
"""

from __future__ import annotations

import random
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canopen_dict import load_dictionary
from canopen_dict.units import a_to_ma
from epos import EposDrive
from epos.cia301.nmt import NmtState
from epos.cia301.sdo_abort import SdoAbortError
from epos.frames import CanFrame
from epos.objdict import ObjectStore, decode_value, encode_value

from ..cia402.test_controlword_repeats import CONTROLWORDS, Checked, state_of

TICK_US = 100
SYNC_ID = 0x080


def _map(drive: EposDrive, mapping_index: int, words: tuple[int, ...]) -> None:
    store = drive.store
    store.sdo_write(mapping_index, 0, b"\x00")
    for sub, word in enumerate(words, start=1):
        store.sdo_write(mapping_index, sub, word.to_bytes(4, "little"))
    store.sdo_write(mapping_index, 0, bytes([len(words)]))


def _drive(rx_words: tuple[int, ...] = (), tx_words: tuple[int, ...] = (), *, rx_sync: bool = True) -> tuple[EposDrive, int]:
    """Node 1 booted, RxPDO 1 and TxPDO 1 mapped as given (TxPDO 1 synchronous), NMT Operational."""
    drive = EposDrive(1)
    drive.advance(0)
    store = drive.store
    if rx_words:
        store.sdo_write(0x1400, 2, bytes([1 if rx_sync else 255]))
        _map(drive, 0x1600, rx_words)
    if tx_words:
        store.sdo_write(0x1800, 2, b"\x01")
        _map(drive, 0x1A00, tx_words)
    t = TICK_US
    drive.receive(CanFrame(0x000, bytes([0x01, 1]), timestamp_us=t))
    drive.advance(t)
    assert drive.nmt.state is NmtState.OPERATIONAL
    return drive, t + TICK_US


def _sync(drive: EposDrive, t: int) -> list[CanFrame]:
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    return [f for f in drive.advance(t) if f.can_id == 0x181]


def _entries(drive: EposDrive, words: tuple[int, ...]):
    return [drive.store.spec.entry(word >> 16, (word >> 8) & 0xFF) for word in words]


def _random_value(entry, rng: random.Random) -> int:
    low, high = entry.min_value, entry.max_value
    return rng.choice([low, high, 0, -1 if low < 0 else 1, rng.randint(low, high)])


# Stored (reader-less) entries of every size and signedness that a PDO may carry: U32, I8, I16 / I32, U16, I16.
MAPPINGS = ((0x60650020, 0x60600008, 0x20300010), (0x607A0020, 0x60F90410, 0x20300010))


@pytest.mark.parametrize("words", MAPPINGS)
def test_txpdo_bytes_are_each_value_encoded_in_turn(words: tuple[int, ...]) -> None:
    drive, t = _drive(tx_words=words)
    entries = _entries(drive, words)
    rng = random.Random(7)
    for _ in range(50):
        values = [_random_value(entry, rng) for entry in entries]
        for entry, value in zip(entries, values):
            drive.store.set(entry.index, entry.subindex, value)
        (frame,) = _sync(drive, t)
        assert frame.data == b"".join(encode_value(e, v) for e, v in zip(entries, values))
        t += TICK_US


def test_txpdo_of_live_values_matches_their_readers() -> None:
    words = (0x60410010, 0x60640020, 0x60780010)  # statusword, position actual, current actual: all readers
    drive, t = _drive(tx_words=words)
    (frame,) = _sync(drive, t)
    store = drive.store
    expected = b"".join(encode_value(e, store.get(e.index, e.subindex)) for e in _entries(drive, words))
    assert frame.data == expected


def test_txpdo_follows_a_reader_installed_after_the_mapping() -> None:
    drive, t = _drive(tx_words=(0x60650020,))
    before = drive.store.readers_revision
    drive.store.add_reader(0x6065, 0, lambda: 0x12345678)
    assert drive.store.readers_revision == before + 1
    (frame,) = _sync(drive, t)
    assert frame.data == (0x12345678).to_bytes(4, "little")


def test_txpdo_value_out_of_range_raises_as_int_to_bytes_does() -> None:
    drive, t = _drive(tx_words=(0x60650020,))
    drive.store.add_reader(0x6065, 0, lambda: 1 << 32)
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    with pytest.raises(OverflowError):
        drive.advance(t)


@pytest.mark.parametrize("synchronous", [True, False])
@pytest.mark.parametrize("words", [(0x607A0020, 0x60F90410, 0x20300010), (0x60650020, 0x607C0020)])
def test_rxpdo_fields_are_each_decoded_in_turn(words: tuple[int, ...], synchronous: bool) -> None:
    drive, t = _drive(rx_words=words, rx_sync=synchronous)
    entries = _entries(drive, words)
    rng = random.Random(11)
    for _ in range(50):
        payload = bytes(rng.randrange(256) for _ in range(8))
        drive.receive(CanFrame(0x201, payload, timestamp_us=t))
        if synchronous:
            drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
        drive.advance(t)
        offset = 0
        for entry in entries:
            size = entry.size
            assert drive.store.stored(entry.index, entry.subindex) == decode_value(entry, payload[offset : offset + size])
            offset += size
        t += TICK_US


@pytest.mark.parametrize("synchronous", [True, False])
def test_rxpdo_field_refused_is_dropped_and_the_others_written(synchronous: bool) -> None:
    # 0x6086 takes 0 or 1 only (a validator), 0x2030 anything: the refused middle field leaves the others alone.
    words = (0x20300010, 0x60860010, 0x607A0020)
    drive, t = _drive(rx_words=words, rx_sync=synchronous)
    store = drive.store
    store.set(0x6086, 0, 1)
    payload = (-1234).to_bytes(2, "little", signed=True) + (7).to_bytes(2, "little") + (-5).to_bytes(4, "little", signed=True)
    drive.receive(CanFrame(0x201, payload, timestamp_us=t))
    if synchronous:
        drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    drive.advance(t)
    assert (store.stored(0x2030), store.stored(0x6086), store.stored(0x607A)) == (-1234, 1, -5)


def test_rxpdo_field_out_of_its_range_is_dropped() -> None:
    # 0x6410:02 takes 0..25000 (EDS limits): 30000 is refused with "value too high", the next field written.
    drive, t = _drive(rx_words=(0x64100210, 0x20300010))
    store = drive.store
    before = store.stored(0x6410, 2)
    drive.receive(CanFrame(0x201, (30000).to_bytes(2, "little") + (77).to_bytes(2, "little"), timestamp_us=t))
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    drive.advance(t)
    assert (store.stored(0x6410, 2), store.stored(0x2030)) == (before, 77)


def test_rxpdo_remapped_writes_its_new_entries() -> None:
    drive, t = _drive(rx_words=(0x20300010,))
    store = drive.store
    drive.receive(CanFrame(0x201, (5).to_bytes(2, "little"), timestamp_us=t))
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    drive.advance(t)
    assert store.stored(0x2030) == 5
    t += TICK_US
    drive.receive(CanFrame(0x000, bytes([0x80, 1]), timestamp_us=t))  # NMT Enter Pre-operational: remap
    drive.advance(t)
    _map(drive, 0x1600, (0x607A0020, 0x60C40608))  # I32, then U8 limited to 0..1
    t += TICK_US
    drive.receive(CanFrame(0x000, bytes([0x01, 1]), timestamp_us=t))
    drive.advance(t)
    for value, clear in ((-99, 1), (123, 2)):  # 2 is out of 0x60C4:06's range: dropped, 0x607A written
        t += TICK_US
        drive.receive(CanFrame(0x201, value.to_bytes(4, "little", signed=True) + bytes([clear]), timestamp_us=t))
        drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
        drive.advance(t)
        assert store.stored(0x607A) == value and store.stored(0x60C4, 6) == 1
    assert store.stored(0x2030) == 5  # no longer mapped


def test_rxpdo_sees_hooks_installed_after_the_mapping() -> None:
    drive, t = _drive(rx_words=(0x20300010,))
    store = drive.store
    seen: list[int | bytes] = []

    def no_negatives(_sub: int, value: int | bytes) -> None:
        if isinstance(value, int) and value < 0:
            raise SdoAbortError(0x06090030, "negative")

    store.add_validator(0x2030, no_negatives)
    store.add_listener(0x2030, lambda _sub, value: seen.append(value))
    for value in (-5, 9):
        drive.receive(CanFrame(0x201, value.to_bytes(2, "little", signed=True), timestamp_us=t))
        drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
        drive.advance(t)
        t += TICK_US
    assert store.stored(0x2030) == 9 and seen == [9]


@pytest.mark.parametrize("count", range(1, 9))
def test_txpdo_of_every_length_is_each_value_encoded_in_turn(count: int) -> None:
    # One-byte objects (two stored, one live), so that eight fit: the samplers of one to four getters and the rest.
    words = tuple((0x60600008, 0x60980008, 0x60610008)[n % 3] for n in range(count))
    drive, t = _drive(tx_words=words)
    entries = _entries(drive, words)
    store = drive.store
    rng = random.Random(count)
    for _ in range(5):
        for entry in entries:
            if not store.has_reader(entry.index, entry.subindex):
                store.set(entry.index, entry.subindex, _random_value(entry, rng))
        (frame,) = _sync(drive, t)
        assert frame.data == b"".join(encode_value(e, store.get(e.index, e.subindex)) for e in entries)
        t += TICK_US


def test_rxpdo_longer_than_its_mapping_uses_the_first_bytes_and_a_shorter_one_is_an_error() -> None:
    drive, t = _drive(rx_words=(0x20300010,), rx_sync=False)
    drive.receive(CanFrame(0x201, (321).to_bytes(2, "little") + b"\xff\xff", timestamp_us=t))
    drive.advance(t)
    assert drive.store.stored(0x2030) == 321
    drive.receive(CanFrame(0x201, b"\x01", timestamp_us=t + TICK_US))
    frames = drive.advance(t + TICK_US)
    assert any(f.can_id == 0x081 and f.data[:2] == (0x8210).to_bytes(2, "little") for f in frames)
    assert drive.store.stored(0x2030) == 321


def test_frames_of_no_service_are_counted_except_in_stopped() -> None:
    drive, t = _drive()
    foreign = [CanFrame(0x182, b"\x00" * 8, timestamp_us=t), CanFrame(0x202, b"\x00" * 4, timestamp_us=t)]
    for frame in foreign:
        drive.receive(frame)
    drive.advance(t)
    assert drive.frames_ignored == 2
    # An extended frame is counted, a SYNC with more than one byte too; a SYNC with its counter is not ignored.
    drive.receive(CanFrame(0x182, b"", extended=True, timestamp_us=t + TICK_US))
    drive.receive(CanFrame(SYNC_ID, b"\x01\x02", timestamp_us=t + TICK_US))
    drive.receive(CanFrame(SYNC_ID, b"\x01", timestamp_us=t + TICK_US))
    drive.advance(t + TICK_US)
    assert drive.frames_ignored == 4
    t += 2 * TICK_US
    drive.receive(CanFrame(0x000, bytes([0x02, 1]), timestamp_us=t))  # NMT Stop
    drive.advance(t)
    assert drive.nmt.state is NmtState.STOPPED
    for frame in foreign:
        drive.receive(CanFrame(frame.can_id, frame.data, timestamp_us=t + TICK_US))
    drive.advance(t + TICK_US)
    assert drive.frames_ignored == 4


def test_sync_cob_id_changed_by_an_unchecked_write_is_seen_by_the_next_frame() -> None:
    drive, t = _drive(tx_words=(0x60650020,))
    drive.store.set(0x1005, 0, 0x0A1)  # the SYNC moves to 0x0A1, nothing else in the store changes
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    drive.receive(CanFrame(0x0A1, b"", timestamp_us=t))
    frames = [f for f in drive.advance(t) if f.can_id == 0x181]
    assert len(frames) == 1 and drive.frames_ignored == 1


def test_frames_stamped_later_wait_for_their_tick_and_the_others_keep_arrival_order() -> None:
    drive, t = _drive(rx_words=(0x20300010,), rx_sync=False)  # an asynchronous RxPDO of 0x2030

    def rxpdo(value: int, at_us: int) -> CanFrame:
        return CanFrame(0x201, value.to_bytes(2, "little", signed=True), timestamp_us=at_us)

    for frame in (rxpdo(300, t + 2 * TICK_US), rxpdo(100, t), rxpdo(250, t + TICK_US), rxpdo(200, t)):
        drive.receive(frame)
    drive.advance(t)
    assert drive.store.get(0x2030) == 200  # the last of those due, applied in arrival order
    drive.advance(t + TICK_US)
    assert drive.store.get(0x2030) == 250
    drive.advance(t + 2 * TICK_US)
    assert drive.store.get(0x2030) == 300


def test_identifiers_changed_by_a_frame_are_seen_by_the_next_frame_of_the_same_tick() -> None:
    drive, t = _drive(rx_words=(0x20300010,))
    drive.store.set(0x1005, 0, 0x0A1)  # unchecked: the SYNC on 0x0A1 until a reset communication reloads 0x1005
    drive.store.sdo_write(0x1400, 1, (0x80000201).to_bytes(4, "little"))  # and RxPDO 1 not valid until then
    ignored = drive.frames_ignored
    for frame in (
        CanFrame(SYNC_ID, b""),  # no SYNC now: counted
        CanFrame(0x201, b"\x10\x00"),  # no PDO now: counted
        CanFrame(0x000, bytes([0x82, 1])),  # reset communication: SYNC on 0x080, RxPDO 1 on 0x201 again
        CanFrame(0x000, bytes([0x01, 1])),  # start
        CanFrame(SYNC_ID, b""),  # a SYNC
        CanFrame(0x201, b"\x10\x00"),  # an RxPDO (asynchronous after the reset: applied in this tick)
        CanFrame(0x0A1, b""),  # nothing: counted
    ):
        drive.receive(CanFrame(frame.can_id, frame.data, timestamp_us=t))
    drive.advance(t)
    assert drive.frames_ignored - ignored == 3
    assert drive.store.get(0x6040) == 0x0010


def test_the_sync_cob_id_wins_over_a_pdo_on_the_same_identifier() -> None:
    drive, t = _drive(rx_words=(0x20300010,), tx_words=(0x60650020,), rx_sync=False)
    drive.store.set(0x1005, 0, 0x201)  # unchecked: SYNC on RxPDO 1's identifier
    drive.receive(CanFrame(0x201, b"", timestamp_us=t))  # a SYNC (no data), not a short RxPDO
    frames = drive.advance(t)
    assert [f.can_id for f in frames] == [0x181]


def test_tick_values_follow_each_entry_they_derive_from() -> None:
    drive, t = _drive()
    store = drive.store
    changes = [
        ((0x2030, 0), 1500, lambda: drive._current_set_value_a, 1.5),
        ((0x6410, 2), 2000, lambda: drive._peak_current_a, 2.0),
        ((0x6410, 1), 1000, lambda: drive._continuous_current_a, 1.0),
        ((0x6410, 5), 300, lambda: drive._thermal_time_constant_s, 30.0),
        ((0x6060, 0), 3, lambda: drive._mode_value, 3),
        ((0x1005, 0), 0x0A2, lambda: drive._sync_can_id, 0x0A2),
        ((0x2030, 0), -250, lambda: drive._current_set_value_a, -0.25),
    ]
    for (index, sub), value, seen, expected in changes:
        store.set(index, sub, value)
        drive.advance(t)
        assert seen() == expected
        t += TICK_US


def test_stored_reader_reads_stored_values_live() -> None:
    store = EposDrive(1).store
    read = store.stored_reader([(0x2030, 0), (0x6041, 0)])
    store.set(0x2030, 0, 42)
    assert read() == (42, store.stored(0x6041))  # the stored statusword, not its reader's value
    with pytest.raises(ValueError):
        store.stored_reader([(0x2030, 0)])
    with pytest.raises(KeyError):
        store.stored_reader([(0x2030, 0), (0x2030, 9)])


def test_value_getter_is_what_get_returns() -> None:
    drive = EposDrive(1)
    drive.advance(0)
    store = drive.store
    stored = store.value_getter(0x2030)
    live = store.value_getter(0x6041)
    store.set(0x2030, 0, -7)
    assert stored() == store.get(0x2030) == -7
    assert live() == store.get(0x6041)
    with pytest.raises(KeyError):
        store.value_getter(0x2030, 9)


@pytest.mark.parametrize("current_a", [40.0, 32.7675, 32.7674, -0.0005, -32.7685, -32.7684, -40.0])
def test_current_actual_is_saturated_to_int16_as_max_and_min_saturate(current_a: float) -> None:
    drive = EposDrive(1)
    drive.current_sample_a = current_a
    assert drive.store.get(0x6078) == max(-32768, min(32767, a_to_ma(current_a)))


@pytest.mark.parametrize("offset_qc", [0, 5, -(2**31), 2**31, 2**31 - 1, -(2**32) - 3, 2**40])
def test_position_actual_wraps_to_int32(offset_qc: int) -> None:
    drive = EposDrive(1)
    drive.motor.angle_rad = 12.3
    drive._position_offset_qc = offset_qc
    count = drive.encoder.count(drive.motor.angle_rad) - offset_qc
    assert drive.store.get(0x6064) == (count + 2**31) % 2**32 - 2**31


# -- ObjectStore.checked_writer against write_checked ----------------------------------------------------------

# Entries without hooks, with EDS limits, with a validator and with a listener (added by the test).
WRITTEN = ((0x2030, 0), (0x60C4, 6), (0x6410, 2), (0x6086, 0), (0x6040, 0))


def _hooked(store: ObjectStore, calls: list[tuple[Any, ...]]) -> None:
    def odd_refused(sub: int, value: int | bytes) -> None:
        calls.append(("validate", sub, value))
        if isinstance(value, int) and value % 2:
            raise SdoAbortError(0x06090030, "odd")

    store.add_validator(0x6086, odd_refused)
    store.add_listener(0x6040, lambda sub, value: calls.append(("listen", sub, value)))


def _outcome(write: Any, value: Any) -> Any:
    try:
        write(value)
    except SdoAbortError as exc:
        return ("abort", exc.code)
    return None


@settings(max_examples=100, deadline=None)
@given(
    writes=st.lists(
        st.tuples(st.sampled_from(WRITTEN), st.integers(-70_000, 70_000) | st.sampled_from([1, 25000, 25001, b"\x01"])),
        max_size=30,
    ),
    hooks_first=st.booleans(),
)
def test_checked_writer_does_what_write_checked_does(
    writes: list[tuple[tuple[int, int], Any]], hooks_first: bool
) -> None:
    checked, fast = ObjectStore(load_dictionary(1)), ObjectStore(load_dictionary(1))
    calls_checked: list[tuple[Any, ...]] = []
    calls_fast: list[tuple[Any, ...]] = []
    if hooks_first:
        _hooked(checked, calls_checked)
        _hooked(fast, calls_fast)
    writers = {key: fast.checked_writer(fast.entry(*key)) for key in WRITTEN}
    if not hooks_first:  # installed after the writers were made: called all the same
        _hooked(checked, calls_checked)
        _hooked(fast, calls_fast)
    for key, value in writes:
        entry = checked.entry(*key)
        assert _outcome(lambda v: checked.write_checked(entry, v), value) == _outcome(writers[key], value)
        assert checked.stored(*key) == fast.stored(*key)
        assert checked.revision == fast.revision
    assert calls_checked == calls_fast


# -- the controlword reaches the modes as before ---------------------------------------------------------------


def _every_write_to_the_modes(self: EposDrive, _sub: int, value: int | bytes) -> None:
    """``EposDrive._on_controlword`` without its short cuts: the state machine's checked write, then the modes."""
    sm = self.state_machine
    sm.write_controlword(Checked(int(value)))
    self._controlword_written(int(value), sm)


def _observed(drive: EposDrive) -> tuple[Any, ...]:
    sm = drive.state_machine
    store = drive.store
    return (
        sm.state, sm.transition_log, sm.controlword, sm.next_deadline_us(), store.get(0x6041), store.get(0x6064),
        store.snapshot(range(0x10000)), state_of(drive.profile_position), state_of(drive.homing),
        state_of(drive.interpolated_position),
    )  # fmt: skip


# A host's writes in the modes (bit 4 up and down, halt, bits 5 and 6), now and then another command.
HOST_CONTROLWORDS = (0x000F, 0x001F, 0x000F, 0x001F, 0x003F, 0x005F, 0x010F, 0x011F, *CONTROLWORDS)
drive_operations = st.lists(
    st.one_of(
        st.tuples(st.sampled_from(("sdo", "rpdo")), st.sampled_from(HOST_CONTROLWORDS) | st.none()),  # None: again
        st.tuples(st.just("mode"), st.sampled_from((1, 3, 6, 7, -3))),
        st.tuples(st.just("target"), st.integers(-5000, 5000)),
        st.tuples(st.just("ticks"), st.integers(1, 25)),
        st.tuples(st.just("nmt"), st.sampled_from((0x01, 0x80, 0x81))),  # start, pre-operational, reset node
    ),
    max_size=40,
)


def _run_both(mode: int, ops: list[tuple[str, Any]]) -> list[EposDrive]:
    """A drive and its reference (every write to the modes), enabled in ``mode``, then given ``ops`` in turn: the
    same frames and the same state after each."""
    with pytest.MonkeyPatch.context() as patched:  # the listener the reference drive installs
        patched.setattr(EposDrive, "_on_controlword", _every_write_to_the_modes)
        reference, _ = _drive(rx_words=(0x60400010,))
    drive, t = _drive(rx_words=(0x60400010,))
    last = 0x000F
    # Enabled in the mode first (the enable sequence takes 2 ms), then the host's writes.
    enable = [("mode", mode), ("sdo", 0x0006), ("ticks", 1), ("sdo", 0x000F), ("ticks", 25)]
    for kind, arg in enable + ops:
        frames = []
        for one in (reference, drive):
            if kind in ("sdo", "rpdo"):
                value = last if arg is None else arg
                if kind == "sdo":
                    one.store.sdo_write(0x6040, 0, value.to_bytes(2, "little"))
                else:
                    one.receive(CanFrame(0x201, value.to_bytes(2, "little"), timestamp_us=t))
                    one.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
                    frames.append(one.advance(t))
            elif kind == "mode":
                try:
                    one.store.sdo_write(0x6060, 0, arg.to_bytes(1, "little", signed=True))
                except SdoAbortError as exc:
                    frames.append(exc.code)
            elif kind == "target":
                one.store.sdo_write(0x607A, 0, arg.to_bytes(4, "little", signed=True))
            elif kind == "ticks":
                frames.append([one.advance(t + n * TICK_US) for n in range(arg)])
            else:
                one.receive(CanFrame(0x000, bytes([arg, 1]), timestamp_us=t))
                frames.append(one.advance(t))
        if kind in ("sdo", "rpdo"):
            last = value
        t += (arg if kind == "ticks" else 1) * TICK_US
        assert frames[: len(frames) // 2] == frames[len(frames) // 2 :]
        assert _observed(reference) == _observed(drive)
    return [reference, drive]


@settings(max_examples=60, deadline=None)
@given(mode=st.sampled_from((1, 6, 7, -3)), ops=drive_operations)
def test_a_controlword_reaches_the_modes_as_every_write_did(mode: int, ops: list[tuple[str, Any]]) -> None:
    _run_both(mode, ops)


def test_set_points_and_homing_starts_are_edges_of_bit4_across_repeats_and_a_reset() -> None:
    # Profile position: a set-point per rising edge of bit 4, none for the repeats that hold it; after NMT Reset
    # Node (the modes keep the level of bit 4 they saw, the state machine's controlword is 0 again) the first write,
    # 0x0000, is still a falling edge for the modes.
    moves = [("target", 1000), ("rpdo", 0x001F), ("rpdo", None), ("ticks", 5), ("sdo", None), ("target", -1000),
             ("rpdo", None), ("ticks", 5), ("rpdo", 0x000F), ("rpdo", None), ("rpdo", 0x001F), ("ticks", 30),
             ("nmt", 0x81), ("ticks", 1), ("nmt", 0x01), ("sdo", 0x0000), ("sdo", 0x0006), ("ticks", 1),
             ("sdo", 0x000F), ("ticks", 25), ("target", 250), ("rpdo", 0x001F), ("ticks", 30)]  # fmt: skip
    for drive in _run_both(1, moves):
        assert drive.profile_position.target == pytest.approx(250 * drive._rad_per_qc)
    starts = [("rpdo", 0x001F), ("rpdo", None), ("ticks", 3), ("rpdo", 0x011F), ("rpdo", None), ("ticks", 3),
              ("rpdo", 0x000F), ("rpdo", 0x001F), ("ticks", 3)]  # fmt: skip
    _run_both(6, starts)
