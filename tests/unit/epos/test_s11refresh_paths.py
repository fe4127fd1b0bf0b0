"""The tick parameters' refresh (``ObjectStore.watched_revision``) and the controlword listener's repeated-write
path, each held to the general path: the values read afresh from the store, a bare state machine's latch."""

from __future__ import annotations

import random

import pytest
from canopen_dict.units import hundred_ms_to_s, ma_to_a

from epos import EposDrive
from epos.cia301.sdo_abort import SdoAbortError
from epos.cia402.state_machine import DeviceStateMachine

MOTOR = 0x6410
# The six objects the tick reads (0x2030, 0x6060, 0x1005, 0x6410:01, :02, :05) and some it does not.
TICK_KEYS = [(0x2030, 0), (0x6060, 0), (0x1005, 0), (MOTOR, 1), (MOTOR, 2), (MOTOR, 5)]
OTHER_KEYS = [(0x6040, 0), (0x607A, 0), (0x6081, 0), (MOTOR, 4), (0x1017, 0)]
MODES = [-6, -3, -2, -1, 1, 3, 6, 7, 5, 99]
SYNC_IDS = [0x80, 0x81, 0x90, 0x7E, 0x100, 0x40000080]


def _tick_values(drive: EposDrive) -> tuple[object, ...]:
    return (
        drive._current_set_value_a,
        drive._mode_value,
        drive._sync_can_id,
        drive._peak_current_a,
        drive._continuous_current_a,
        drive._thermal_time_constant_s,
    )


def _expected(drive: EposDrive) -> tuple[object, ...]:
    """What the tick parameters are, read afresh from the store (the general path)."""
    stored = drive.store.stored
    return (
        int(stored(0x2030)) / 1000,
        int(stored(0x6060)),
        int(stored(0x1005)) & 0x7FF,
        ma_to_a(int(stored(MOTOR, 2))),  # the output (peak) current limit
        ma_to_a(int(stored(MOTOR, 1))),  # the continuous current limit
        hundred_ms_to_s(int(stored(MOTOR, 5))),
    )


def _value(rng: random.Random, key: tuple[int, int]) -> int:
    if key == (0x6060, 0):
        return rng.choice(MODES)
    if key == (0x1005, 0):
        return rng.choice(SYNC_IDS)
    if key == (0x2030, 0):
        return rng.randint(-2000, 2000)
    return rng.randint(0, 20000)


def _size(drive: EposDrive, key: tuple[int, int]) -> int:
    size = drive.store.entry(*key).size
    assert size is not None
    return size


@pytest.mark.parametrize("seed", range(6))
def test_tick_parameters_follow_any_sequence_of_writes(seed: int) -> None:
    rng = random.Random(seed)
    drive = EposDrive(1)
    drive.advance(0)
    store = drive.store
    entry = store.entry
    # Writers made after the store watched the tick's keys: two fields (written out) and three (the loop), and one.
    two = [store.pdo_fields_writer([entry(0x6040), entry(0x2030)]), store.pdo_fields_writer([entry(0x6060), entry(MOTOR, 1)])]
    three = store.pdo_fields_writer([entry(MOTOR, 2), entry(0x607A), entry(0x1005)])
    single = {key: store.checked_writer(entry(*key)) for key in [(MOTOR, 5), (0x6081, 0)]}
    keys = TICK_KEYS + OTHER_KEYS
    saved = store.snapshot([0x6060, MOTOR, 0x2030])
    for _ in range(400):
        kind = rng.randrange(9)
        key = rng.choice(keys)
        try:
            if kind == 0:
                store.sdo_write(*key, _value(rng, key).to_bytes(_size(drive, key), "little", signed=entry(*key).signed))
            elif kind == 1:
                store.pdo_write(entry(*key), _value(rng, key).to_bytes(_size(drive, key), "little", signed=entry(*key).signed))
            elif kind == 2:
                store.set(*key, _value(rng, key))
            elif kind == 3:
                writer = rng.choice(two)
                if writer is two[0]:
                    writer((rng.choice([6, 7, 0xF, 0xF, 0x8F]), _value(rng, (0x2030, 0))))
                else:
                    writer((rng.choice(MODES), _value(rng, (MOTOR, 1))))
            elif kind == 4:
                three((_value(rng, (MOTOR, 2)), rng.randint(-1000, 1000), rng.choice(SYNC_IDS)))
            elif kind == 5:
                k = rng.choice(list(single))
                single[k](_value(rng, k))
            elif kind == 6 and rng.random() < 0.1:
                store.reset_to_defaults(rng.choice([None, [MOTOR], [0x6060, 0x1005], [0x6081]]))
            elif kind == 7 and rng.random() < 0.1:
                store.load(saved)
            elif kind == 8 and rng.random() < 0.2:
                saved = store.snapshot([0x6060, MOTOR, 0x2030])
        except SdoAbortError:
            pass
        if rng.random() < 0.6:
            drive._refresh_tick_parameters(store.revision)
            assert _tick_values(drive) == _expected(drive)


def test_a_write_of_a_watched_entry_moves_watched_revision_and_others_do_not() -> None:
    drive = EposDrive(1)
    store = drive.store
    entry = store.entry
    moved = []
    last = store.watched_revision

    def check(expect: bool) -> None:
        nonlocal last
        moved.append((store.watched_revision != last) is expect)
        last = store.watched_revision

    store.set(0x2030, 0, 5)
    check(False)
    store.set(MOTOR, 1, 3000)
    check(True)
    store.sdo_write(0x6081, 0, (100).to_bytes(4, "little"))
    check(False)
    store.sdo_write(0x6060, 0, (3).to_bytes(1, "little", signed=True))
    check(True)
    store.pdo_fields_writer([entry(0x6040), entry(0x2030)])((6, 7))
    check(False)
    store.pdo_fields_writer([entry(0x2030), entry(0x1005)])((8, 0x81))
    check(True)
    store.pdo_fields_writer([entry(0x2030), entry(0x6081), entry(MOTOR, 2)])((9, 1, 2000))
    check(True)
    store.checked_writer(entry(MOTOR, 5))(50)
    check(True)
    store.checked_writer(entry(0x6081))(50)
    check(False)
    store.reset_to_defaults([0x6081])
    check(True)
    store.load({})
    check(True)
    assert all(moved), moved


def test_watch_after_a_writer_is_refused() -> None:
    drive = EposDrive(1)
    store = drive.store
    store.checked_writer(store.entry(0x6081))
    with pytest.raises(RuntimeError, match="writers already made"):
        store.watch([(0x6081, 0)])
    with pytest.raises(KeyError):
        store.watch([(0x6081, 9)])
    store.watch([(0x6083, 0)])


def _latch(sm: DeviceStateMachine) -> tuple[object, ...]:
    return (sm._controlword, sm._command_pending, sm._fault_reset_edge)


@pytest.mark.parametrize("seed", range(4))
def test_controlword_listener_latches_as_write_controlword(seed: int) -> None:
    """Repeated and changing controlwords through the store (SDO, PDO) latch what a bare state machine latches."""
    rng = random.Random(seed)
    drive = EposDrive(1)
    drive.advance(0)
    store = drive.store
    general = DeviceStateMachine()
    sm = drive.state_machine
    general._controlword = sm._controlword
    writer = store.pdo_fields_writer([store.entry(0x6040), store.entry(0x2030)])
    words = [0x06, 0x07, 0x0F, 0x1F, 0x8F, 0x80, 0x00, 0x0B]
    word = 0x06
    for _ in range(300):
        if rng.random() < 0.3:
            word = rng.choice(words)
        how = rng.randrange(3)
        if how == 0:
            writer((word, rng.randint(-100, 100)))
        elif how == 1:
            store.sdo_write(0x6040, 0, word.to_bytes(2, "little"))
        else:
            store.pdo_write(store.entry(0x6040), word.to_bytes(2, "little"))
        general.write_controlword(word)
        assert _latch(sm) == _latch(general)
        bit4 = bool(word & 0x10)
        assert drive.profile_position.controlword_bit4 is bit4
        assert drive.homing.controlword_bit4 is bit4
        assert drive.interpolated_position.controlword_bit4 is bit4
        if rng.random() < 0.5:  # the latch consumed (as an advance would): a repeat must set it again
            sm._command_pending = general._command_pending = False
            sm._fault_reset_edge = general._fault_reset_edge = False


def test_a_repeated_controlword_through_the_store_is_a_command_again() -> None:
    drive = EposDrive(1)
    drive.advance(0)
    store = drive.store
    sm = drive.state_machine
    writer = store.pdo_fields_writer([store.entry(0x6040), store.entry(0x2030)])
    writer((0x06, 0))
    sm._command_pending = False
    writer((0x06, 1))
    assert sm._command_pending
    with pytest.raises(SdoAbortError):
        store.sdo_write(0x6040, 0, b"\x06")  # length too low: nothing latched
