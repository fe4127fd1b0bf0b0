"""The TxPDO sampling short cuts of session 11 (round 2) give what their general paths give.

- ``EposDrive._statusword`` (0x6041, composed from the state machine's ``status_pattern``) against the state machine's
  ``statusword(remote=..., extra=...)`` with the extra bits found as before, in every state, running mode, NMT state
  and flag combination; bits outside ``EXTRA_STATUS_BITS`` raise the state machine's ValueError either way;
- ``EposDrive._current_actual_ma`` (0x6078's reader) against ``_to_int16_ma(current_sample_a)``: ties, the INT16
  edges, saturation, infinities and NaN;
- ``PdoService``'s synchronous TPDO senders (the two-getter one filling the frame inline, the others through
  ``new_frame``) against the general sampling and ``_transmit``: the same frames (every field, the class), the same
  ``last_data``; a value the struct refuses raises what the general sampler raises.
"""

from __future__ import annotations

import itertools
import math
import random

import pytest

from canopen_dict.units import ma_to_a
from epos import EposDrive
from epos.cia301.nmt import NmtState
from epos.cia402.modes import OperationMode
from epos.cia402.profile_position import ProfilePositionMode
from epos.cia402.state_machine import DeviceStateMachine
from epos.cia402.words import State402
from epos.frames import CanFrame

from .test_frame_path import SYNC_ID, _drive, _map

# -- the statusword -----------------------------------------------------------------------------------------------


def _reference_statusword(drive: EposDrive) -> int:
    """The statusword as the drive composed it before: the state machine's properties and its keyword call."""
    sm = drive.state_machine
    extra = 0x0800 if drive.i2t.active else 0
    if drive._following_error_latched:
        extra |= 0x2000
    if sm.operation_enabled:
        running = drive._running_mode
        if running is OperationMode.PROFILE_POSITION:
            extra |= drive.profile_position.status_bits
        elif running is OperationMode.PROFILE_VELOCITY:
            extra |= drive.profile_velocity.status_bits
        elif running is OperationMode.HOMING:
            extra |= drive.homing.status_bits
        elif running is OperationMode.INTERPOLATED_POSITION:
            extra |= drive.interpolated_position.status_bits
    elif sm.quick_stop_active and drive._quick_stop_ramp_done:
        extra |= 0x0400
    if drive.position_referenced:
        extra |= 0x8000
    return sm.statusword(remote=drive.nmt.state is NmtState.OPERATIONAL, extra=extra)


def _set_state(sm: DeviceStateMachine, state: State402) -> None:
    sm._enter(state, 0, sm._now_us)


def test_statusword_is_the_state_machines_in_every_case() -> None:
    drive = EposDrive(1)
    drive.advance(0)
    sm = drive.state_machine
    modes = (None, *OperationMode)
    cases = 0
    for state, mode, nmt, flags in itertools.product(
        State402, modes, (NmtState.OPERATIONAL, NmtState.PRE_OPERATIONAL, NmtState.STOPPED), range(16)
    ):
        _set_state(sm, state)
        assert sm.state is state and sm.status_pattern == state.statusword_pattern
        drive._running_mode = mode
        drive.nmt.state = nmt
        drive.i2t.active = bool(flags & 1)
        drive._following_error_latched = bool(flags & 2)
        drive.position_referenced = bool(flags & 4)
        drive._quick_stop_ramp_done = bool(flags & 8)
        got = drive._statusword()
        assert type(got) is int
        assert got == _reference_statusword(drive), (state, mode, nmt, flags)
        cases += 1
    assert cases == len(State402) * len(modes) * 3 * 16


def test_statusword_with_the_modes_bits_set() -> None:
    """The modes' own bits (set-point acknowledge, target reached, speed zero, ...) as the TxPDO samples them."""
    drive = EposDrive(1)
    drive.advance(0)
    _set_state(drive.state_machine, State402.OPERATION_ENABLED)
    drive.nmt.state = NmtState.OPERATIONAL
    for mode, bits in (
        (OperationMode.PROFILE_POSITION, (("_target_reached", True), ("_acknowledge", True))),
        (OperationMode.PROFILE_VELOCITY, (("_target_reached", True), ("_speed_zero", True))),
    ):
        drive._running_mode = mode
        owner = drive.profile_position if mode is OperationMode.PROFILE_POSITION else drive.profile_velocity
        for chosen in itertools.product((False, True), repeat=len(bits)):
            for (name, _), value in zip(bits, chosen):
                setattr(owner, name, value)
            assert owner.status_bits == sum(0x0400 if n == "_target_reached" else 0x1000 for (n, _), v in zip(bits, chosen) if v)
            assert drive._statusword() == _reference_statusword(drive)


def test_statusword_refuses_bits_outside_the_extra_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    drive = EposDrive(1)
    drive.advance(0)
    _set_state(drive.state_machine, State402.OPERATION_ENABLED)
    drive._running_mode = OperationMode.PROFILE_POSITION
    monkeypatch.setattr(ProfilePositionMode, "status_bits", property(lambda self: 0x0001))
    with pytest.raises(ValueError, match="statusword extra bits 0x0001"):
        _reference_statusword(drive)
    with pytest.raises(ValueError, match="statusword extra bits 0x0001"):
        drive._statusword()


# -- the current actual value -------------------------------------------------------------------------------------


def _currents() -> list[float]:
    values = [0.0, -0.0, 1e-300, -1e-300, 0.0005, -0.0005, 0.0015, -0.0015, 1.2345, -1.2345, 1e9, -1e9]
    for edge in (32.767, 32.768, 32.7675, 32.7685, 32.7665, 32.769, 40.0):
        for sign in (1.0, -1.0):
            value = sign * edge
            values += [value, math.nextafter(value, math.inf), math.nextafter(value, -math.inf)]
    for ma in range(-33_010, 33_010, 3):  # the ties k + 0.5 mA and the floats next to them
        tie = (ma + 0.5) / 1000.0
        values += [tie, math.nextafter(tie, math.inf), math.nextafter(tie, -math.inf)]
    rng = random.Random(11)
    values += [rng.uniform(-45.0, 45.0) for _ in range(20_000)]
    return values


def test_current_actual_is_int16_ma_of_the_sample() -> None:
    drive = EposDrive(1)
    for current_a in _currents():
        drive.current_sample_a = current_a
        got = drive._current_actual_ma()
        assert type(got) is int
        assert got == EposDrive._to_int16_ma(current_a), current_a
        assert drive.store.get(0x6078, 0) == got


@pytest.mark.parametrize("current_a", [math.nan, math.inf, -math.inf])
def test_current_actual_refuses_what_int16_ma_refuses(current_a: float) -> None:
    drive = EposDrive(1)
    drive.current_sample_a = current_a
    with pytest.raises(ValueError):
        EposDrive._to_int16_ma(current_a)
    with pytest.raises(ValueError):
        drive._current_actual_ma()


# -- the current set value the tick uses -------------------------------------------------------------------------


def test_tick_current_set_value_is_ma_to_a_of_0x2030() -> None:
    drive = EposDrive(1)
    store = drive.store
    rng = random.Random(5)
    for value in [*range(-32768, 32768, 13), -32768, 32767, 0, 1, -1, *(rng.randint(-32768, 32767) for _ in range(2000))]:
        store.set(0x2030, 0, value)
        drive._refresh_tick_parameters(store.revision)
        expected = ma_to_a(int(value))
        assert drive._current_set_value_a.hex() == expected.hex(), value


# -- the synchronous TPDO senders ---------------------------------------------------------------------------------

# The rehab host's two mappings (statusword + position, velocity + current), one, three and four objects, and two
# stored objects (no reader).
TX_MAPPINGS = (
    (0x60410010, 0x60640020),
    (0x606C0020, 0x60780010),
    (0x60410010,),
    (0x60410010, 0x60640020, 0x60780010),
    (0x60410010, 0x60780010, 0x20300010, 0x60600008),
    (0x60650020, 0x20300010),
)


def _sync_tpdos(words: tuple[int, ...], count: int = 2) -> tuple[EposDrive, int]:
    """Node 1 booted, TxPDO 1 on ``words``, TxPDO 2 on the rehab host's second mapping and, with ``count`` 3, TxPDO 3
    on ``words`` too (all synchronous), NMT Operational."""
    drive = EposDrive(1)
    drive.advance(0)
    store = drive.store
    store.sdo_write(0x1800, 2, b"\x01")
    _map(drive, 0x1A00, words)
    if count >= 2:
        store.sdo_write(0x1801, 1, (0x281).to_bytes(4, "little"))
        store.sdo_write(0x1801, 2, b"\x01")
        _map(drive, 0x1A01, (0x606C0020, 0x60780010))
    if count >= 3:
        store.sdo_write(0x1802, 1, (0x381).to_bytes(4, "little"))
        store.sdo_write(0x1802, 2, b"\x01")
        _map(drive, 0x1A02, words)
    drive.receive(CanFrame(0x000, bytes([0x01, 1]), timestamp_us=100))
    drive.advance(100)
    assert drive.nmt.state is NmtState.OPERATIONAL
    return drive, 200


def _fields(frame: CanFrame) -> tuple[object, ...]:
    return (type(frame), frame.can_id, frame.data, frame.rtr, frame.extended, frame.dlc, frame.timestamp_us, frame.error)


def _general(drive: EposDrive, now_us: int) -> list[CanFrame]:
    pdo = drive.pdo
    return [pdo._transmit(tpdo, pdo._sample(tpdo), now_us, event=False) for tpdo in pdo._sync_tpdos]


@pytest.mark.parametrize("count", [1, 2, 3])
@pytest.mark.parametrize("words", TX_MAPPINGS)
def test_sync_senders_send_what_the_general_sampling_sends(words: tuple[int, ...], count: int) -> None:
    drive, t = _sync_tpdos(words, count)
    store = drive.store
    pdo = drive.pdo
    assert len(pdo._sync_tpdos) == count
    rng = random.Random(len(words))
    for k in range(200):
        now = t + 1000 * k
        drive.motor.angle_rad = rng.uniform(-1e3, 1e3)
        drive.current_sample_a = rng.uniform(-40.0, 40.0)
        drive.velocity_meter.rpm = rng.randint(-(1 << 31), (1 << 31) - 1)
        store.set(0x2030, 0, rng.randint(-32768, 32767))
        store.set(0x6065, 0, rng.randint(0, (1 << 32) - 1))
        sent = pdo.on_sync(now)
        kept = [tpdo.last_data for tpdo in pdo._sync_tpdos]
        for tpdo in pdo._sync_tpdos:
            tpdo.last_data = None
        expected = _general(drive, now)
        assert [_fields(f) for f in sent] == [_fields(f) for f in expected]
        assert sent == expected and [hash(f) for f in sent] == [hash(f) for f in expected]
        assert kept == [tpdo.last_data for tpdo in pdo._sync_tpdos]
        assert [f.can_id for f in sent] == [0x181, 0x281, 0x381][:count]


@pytest.mark.parametrize("value", [1 << 40, -(1 << 40), 1.5])
def test_sync_sender_refuses_what_the_sampler_refuses(value: object) -> None:
    drive, t = _drive(tx_words=(0x60410010, 0x60640020))
    drive.store.add_reader(0x6064, 0, lambda: value)  # a reader returning what no INT32 holds
    pdo = drive.pdo
    tpdo = pdo._sync_tpdos[0]
    with pytest.raises(Exception) as general:
        pdo._sample(tpdo)
    with pytest.raises(type(general.value), match=str(general.value)):
        pdo.on_sync(t)
    assert tpdo.last_data is None


def test_sync_senders_follow_the_cob_id() -> None:
    """A new CAN-ID for the TPDO makes its sender again (the CAN-ID is the sender's own)."""
    drive, t = _drive(tx_words=(0x60410010, 0x60640020))
    store = drive.store
    store.sdo_write(0x1800, 1, (0x80000000 | 0x1C1).to_bytes(4, "little"))
    store.sdo_write(0x1800, 1, (0x1C1).to_bytes(4, "little"))
    drive.receive(CanFrame(SYNC_ID, b"", timestamp_us=t))
    frames = [f for f in drive.advance(t) if f.can_id in (0x181, 0x1C1)]
    assert [f.can_id for f in frames] == [0x1C1]
    assert _fields(frames[0])[1:] == _fields(_general(drive, t)[0])[1:]
