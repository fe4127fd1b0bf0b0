"""CiA 402 device control as the EPOS2 implements it: transitions, statusword patterns, host sequences.

The statusword constants are those of the EPOS2 reference (section 4.4): bit 8 set in every state but
Start, bit 14 only in Refresh and Measure Init, 0x0200 added in NMT Operational.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402
from canopen.profiles.p402 import State402 as P402State

from epos.cia402.modes import (
    DEFAULT_MODE,
    IMPLEMENTED_MODES,
    OperationMode,
    is_implemented_mode,
    is_valid_mode,
)
from epos.cia402.state_machine import EXTRA_STATUS_BITS, DeviceStateMachine
from epos.cia402.words import (
    STATE_MASK,
    Command,
    ControlWord,
    State402,
    StatusWord,
    decode_command,
)
from epos.errors import ConfigError

S = State402

REFRESH_US = 1_000
MEASURE_INIT_US = 1_000
TICK_US = 100

# Host controlword values of reference 4.2 / 4.6.
SHUTDOWN = 0x0006
SWITCH_ON = 0x0007
ENABLE_OPERATION = 0x000F
DISABLE_VOLTAGE = 0x0000
QUICK_STOP = 0x0002
FAULT_RESET = 0x0080
ENABLE_OPERATION_HALT = 0x010F
HOST_CONTROLWORDS = (
    SHUTDOWN,
    SWITCH_ON,
    ENABLE_OPERATION,
    DISABLE_VOLTAGE,
    QUICK_STOP,
    FAULT_RESET,
    ENABLE_OPERATION_HALT,
)

REMOTE = 0x0200


@dataclass
class Rig:
    """A machine plus the simulation time that the test owns."""

    machine: DeviceStateMachine = field(
        default_factory=lambda: DeviceStateMachine(
            refresh_us=REFRESH_US, measure_init_us=MEASURE_INIT_US
        )
    )
    now_us: int = 0

    def step(self, dt_us: int = TICK_US, **reports: bool) -> None:
        self.now_us += dt_us
        self.machine.advance(self.now_us, **reports)

    def command(self, controlword: int, **reports: bool) -> None:
        self.machine.write_controlword(controlword)
        self.step(**reports)


def reach(state: State402) -> Rig:
    """Drive a fresh machine into ``state`` through the public API only."""
    rig = Rig()
    if state is S.START:
        return rig
    rig.machine.boot(rig.now_us)
    paths: dict[State402, Callable[[Rig], None]] = {
        S.SWITCH_ON_DISABLED: lambda r: None,
        S.READY_TO_SWITCH_ON: lambda r: r.command(SHUTDOWN),
        S.SWITCHED_ON: lambda r: (r.command(SHUTDOWN), r.command(SWITCH_ON)),
        S.REFRESH: lambda r: (r.command(SHUTDOWN), r.command(SWITCH_ON), r.command(ENABLE_OPERATION)),
        S.MEASURE_INIT: lambda r: (_enter_refresh(r), r.step(REFRESH_US)),
        S.OPERATION_ENABLED: lambda r: (_enter_refresh(r), r.step(REFRESH_US + MEASURE_INIT_US)),
        S.QUICK_STOP_ACTIVE: lambda r: (_enable(r), r.command(QUICK_STOP)),
        S.FAULT_REACTION_ACTIVE_DISABLED: lambda r: r.machine.raise_fault(False),
        S.FAULT: lambda r: (r.machine.raise_fault(False), r.step()),
        S.FAULT_REACTION_ACTIVE_ENABLED: lambda r: (_enable(r), r.machine.raise_fault(True)),
    }
    paths[state](rig)
    assert rig.machine.state is state
    return rig


def _enter_refresh(rig: Rig) -> None:
    rig.command(SHUTDOWN)
    rig.command(SWITCH_ON)
    rig.command(ENABLE_OPERATION)


def _enable(rig: Rig) -> None:
    _enter_refresh(rig)
    rig.step(REFRESH_US + MEASURE_INIT_US)


def ml_decode(statusword: int) -> int:
    """maxon library rule (CGatewayVCStoEpos2::ReadDeviceState, reference 4.4)."""
    state_bits = statusword & 0x006F
    if statusword & 0x004F in (0x0000, 0x0040, 0x000F, 0x0008):
        state_bits &= ~0x0020
    return state_bits


def p402_decode(statusword: int) -> str | None:
    """python canopen's decode: the first SW_MASK entry that matches, as BaseNode402.state does."""
    for name, (mask, bits) in P402State.SW_MASK.items():
        if statusword & mask == bits:
            return name
    return None


# ------------------------------------------------------------------------------ transitions 0..21


def _cw(value: int, **reports: bool) -> Callable[[Rig], None]:
    return lambda rig: rig.command(value, **reports)


def _fault(quick_stop: bool) -> Callable[[Rig], None]:
    return lambda rig: rig.machine.raise_fault(quick_stop)


def _elapse(dt_us: int, **reports: bool) -> Callable[[Rig], None]:
    return lambda rig: rig.step(dt_us, **reports)


def _boot(rig: Rig) -> None:
    rig.machine.boot(rig.now_us)


def _reset(rig: Rig) -> None:
    rig.machine.reset()


FRA_OFF = S.FAULT_REACTION_ACTIVE_DISABLED
FRA_ON = S.FAULT_REACTION_ACTIVE_ENABLED

# (id, start state, action, transitions taken, resulting state, resulting statusword in pre-operational)
TRANSITIONS = [
    ("0+1-boot", S.START, _boot, (0, 1), S.SWITCH_ON_DISABLED, 0x0140),
    ("2-shutdown", S.SWITCH_ON_DISABLED, _cw(SHUTDOWN), (2,), S.READY_TO_SWITCH_ON, 0x0121),
    ("3-switch-on", S.READY_TO_SWITCH_ON, _cw(SWITCH_ON), (3,), S.SWITCHED_ON, 0x0123),
    ("3+4-switch-on-enable", S.READY_TO_SWITCH_ON, _cw(ENABLE_OPERATION), (3, 4), S.REFRESH, 0x4123),
    ("4-enable", S.SWITCHED_ON, _cw(ENABLE_OPERATION), (4,), S.REFRESH, 0x4123),
    ("4-enable-halt", S.SWITCHED_ON, _cw(ENABLE_OPERATION_HALT), (4,), S.REFRESH, 0x4123),
    ("20-refresh-done", S.REFRESH, _elapse(REFRESH_US), (20,), S.MEASURE_INIT, 0x4133),
    ("21-measure-init-done", S.MEASURE_INIT, _elapse(MEASURE_INIT_US), (21,), S.OPERATION_ENABLED, 0x0137),
    ("5-disable-operation", S.OPERATION_ENABLED, _cw(SWITCH_ON), (5,), S.SWITCHED_ON, 0x0123),
    ("6-shutdown", S.SWITCHED_ON, _cw(SHUTDOWN), (6,), S.READY_TO_SWITCH_ON, 0x0121),
    ("7-disable-voltage", S.READY_TO_SWITCH_ON, _cw(DISABLE_VOLTAGE), (7,), S.SWITCH_ON_DISABLED, 0x0140),
    ("7-quick-stop", S.READY_TO_SWITCH_ON, _cw(QUICK_STOP), (7,), S.SWITCH_ON_DISABLED, 0x0140),
    ("8-shutdown", S.OPERATION_ENABLED, _cw(SHUTDOWN), (8,), S.READY_TO_SWITCH_ON, 0x0121),
    ("9-disable-voltage", S.OPERATION_ENABLED, _cw(DISABLE_VOLTAGE), (9,), S.SWITCH_ON_DISABLED, 0x0140),
    ("10-disable-voltage", S.SWITCHED_ON, _cw(DISABLE_VOLTAGE), (10,), S.SWITCH_ON_DISABLED, 0x0140),
    ("10-quick-stop", S.SWITCHED_ON, _cw(QUICK_STOP), (10,), S.SWITCH_ON_DISABLED, 0x0140),
    ("11-quick-stop", S.OPERATION_ENABLED, _cw(QUICK_STOP), (11,), S.QUICK_STOP_ACTIVE, 0x0117),
    ("12-disable-voltage", S.QUICK_STOP_ACTIVE, _cw(DISABLE_VOLTAGE), (12,), S.SWITCH_ON_DISABLED, 0x0140),
    ("13-from-switch-on-disabled", S.SWITCH_ON_DISABLED, _fault(True), (13,), FRA_OFF, 0x010F),
    ("13-from-ready", S.READY_TO_SWITCH_ON, _fault(False), (13,), FRA_OFF, 0x010F),
    ("13-from-switched-on", S.SWITCHED_ON, _fault(True), (13,), FRA_OFF, 0x010F),
    ("13-from-refresh", S.REFRESH, _fault(True), (13,), FRA_OFF, 0x010F),
    ("13-from-measure-init", S.MEASURE_INIT, _fault(True), (13,), FRA_OFF, 0x010F),
    ("14-reaction-done", FRA_OFF, _elapse(TICK_US), (14,), S.FAULT, 0x0108),
    ("15-fault-reset", S.FAULT, _cw(FAULT_RESET), (15,), S.SWITCH_ON_DISABLED, 0x0140),
    ("16-enable-operation", S.QUICK_STOP_ACTIVE, _cw(ENABLE_OPERATION), (16,), S.OPERATION_ENABLED, 0x0137),
    ("16-enable-operation-halt", S.QUICK_STOP_ACTIVE, _cw(ENABLE_OPERATION_HALT), (16,), S.OPERATION_ENABLED, 0x0137),
    ("17-from-operation-enabled", S.OPERATION_ENABLED, _fault(True), (17,), FRA_ON, 0x011F),
    ("17-from-quick-stop", S.QUICK_STOP_ACTIVE, _fault(True), (17,), FRA_ON, 0x011F),
    ("17+18-disable-class", S.OPERATION_ENABLED, _fault(False), (17, 18), S.FAULT, 0x0108),
    ("18-reaction-done", FRA_ON, _elapse(TICK_US, fault_reaction_done=True), (18,), S.FAULT, 0x0108),
    ("18-disable-class-during-ramp", FRA_ON, _fault(False), (18,), S.FAULT, 0x0108),
    ("19-reset-from-operation-enabled", S.OPERATION_ENABLED, _reset, (19,), S.START, 0x0000),
    ("19-reset-from-fault", S.FAULT, _reset, (19,), S.START, 0x0000),
    ("19-reset-from-quick-stop", S.QUICK_STOP_ACTIVE, _reset, (19,), S.START, 0x0000),
]


@pytest.mark.parametrize(
    ("start", "action", "taken", "result", "statusword"),
    [pytest.param(*row[1:], id=row[0]) for row in TRANSITIONS],
)
def test_state_machine_transition_reaches_state_and_statusword(
    start: State402,
    action: Callable[[Rig], None],
    taken: tuple[int, ...],
    result: State402,
    statusword: int,
) -> None:
    rig = reach(start)
    logged_before = len(rig.machine.transition_log)
    action(rig)
    assert rig.machine.transition_log[logged_before:] == taken
    assert rig.machine.last_transition == taken[-1]
    assert rig.machine.state is result
    assert rig.machine.statusword(remote=False) == statusword
    assert rig.machine.statusword(remote=True) == statusword | REMOTE


def test_state_machine_transition_table_covers_0_to_21() -> None:
    covered = {number for row in TRANSITIONS for number in row[3]}
    assert covered == set(range(22))


def test_state_machine_starts_in_start_with_statusword_0() -> None:
    machine = DeviceStateMachine()
    assert machine.state is S.START
    assert machine.statusword(remote=False) == 0x0000
    assert machine.last_transition is None
    assert machine.next_deadline_us() is None


def test_state_machine_boot_passes_through_not_ready_to_switch_on() -> None:
    machine = DeviceStateMachine()
    machine.boot(0)
    assert machine.transition_log == (0, 1)
    # Not Ready to Switch On is left within boot(); its pattern is 0x0100.
    assert S.NOT_READY_TO_SWITCH_ON.statusword_pattern == 0x0100
    assert machine.statusword(remote=True) == 0x0340


# --------------------------------------------------------------------------- statusword patterns

# (state, statusword, maxon library decode constant, python canopen p402 state name)
STATE_TABLE = [
    (S.START, 0x0000, 0x0000, "NOT READY TO SWITCH ON"),
    (S.NOT_READY_TO_SWITCH_ON, 0x0100, 0x0000, "NOT READY TO SWITCH ON"),
    (S.SWITCH_ON_DISABLED, 0x0140, 0x0040, "SWITCH ON DISABLED"),
    (S.READY_TO_SWITCH_ON, 0x0121, 0x0021, "READY TO SWITCH ON"),
    (S.SWITCHED_ON, 0x0123, 0x0023, "SWITCHED ON"),
    (S.REFRESH, 0x4123, 0x0023, "SWITCHED ON"),
    (S.MEASURE_INIT, 0x4133, 0x0023, "SWITCHED ON"),
    (S.OPERATION_ENABLED, 0x0137, 0x0027, "OPERATION ENABLED"),
    (S.QUICK_STOP_ACTIVE, 0x0117, 0x0007, "QUICK STOP ACTIVE"),
    (S.FAULT_REACTION_ACTIVE_DISABLED, 0x010F, 0x000F, "FAULT REACTION ACTIVE"),
    (S.FAULT_REACTION_ACTIVE_ENABLED, 0x011F, 0x000F, "FAULT REACTION ACTIVE"),
    (S.FAULT, 0x0108, 0x0008, "FAULT"),
]
STATE_IDS = [row[0].name for row in STATE_TABLE]
REACHABLE = [state for state, *_ in STATE_TABLE if state is not S.NOT_READY_TO_SWITCH_ON]

# Everything a caller may add: remote plus every extra bit, and a few mixes.
SURROUNDINGS = [(False, 0), (True, 0), (True, EXTRA_STATUS_BITS), (False, 0x9400), (True, 0x1080)]


def test_words_state_table_lists_every_state() -> None:
    assert {row[0] for row in STATE_TABLE} == set(State402)


@pytest.mark.parametrize(("state", "statusword", "ml", "p402"), STATE_TABLE, ids=STATE_IDS)
def test_words_state_pattern_is_reference_table_4_4(
    state: State402, statusword: int, ml: int, p402: str
) -> None:
    assert state.statusword_pattern == statusword
    assert statusword & ~STATE_MASK == 0
    assert bool(statusword & StatusWord.OFFSET_CURRENT_MEASURED) == (state is not S.START)
    assert bool(statusword & StatusWord.REFRESH_POWER_STAGE) == (
        state in (S.REFRESH, S.MEASURE_INIT)
    )


@pytest.mark.parametrize(("state", "statusword", "ml", "p402"), STATE_TABLE, ids=STATE_IDS)
@pytest.mark.parametrize(("remote", "extra"), SURROUNDINGS)
def test_words_maxon_library_decode_gives_reference_constant(
    state: State402, statusword: int, ml: int, p402: str, remote: bool, extra: int
) -> None:
    word = statusword | (REMOTE if remote else 0) | extra
    assert ml_decode(word) == ml


@pytest.mark.parametrize(("state", "statusword", "ml", "p402"), STATE_TABLE, ids=STATE_IDS)
@pytest.mark.parametrize(("remote", "extra"), SURROUNDINGS)
def test_words_python_canopen_p402_recognises_state(
    state: State402, statusword: int, ml: int, p402: str, remote: bool, extra: int
) -> None:
    word = statusword | (REMOTE if remote else 0) | extra
    assert p402_decode(word) == p402


@pytest.mark.parametrize(("state", "statusword", "ml", "p402"), STATE_TABLE, ids=STATE_IDS)
@pytest.mark.parametrize(("remote", "extra"), SURROUNDINGS)
def test_words_from_statusword_recovers_state(
    state: State402, statusword: int, ml: int, p402: str, remote: bool, extra: int
) -> None:
    assert State402.from_statusword(statusword | (REMOTE if remote else 0) | extra) is state


def test_words_from_statusword_unknown_pattern_is_none() -> None:
    assert State402.from_statusword(0x0001) is None


@pytest.mark.parametrize("state", REACHABLE, ids=[s.name for s in REACHABLE])
@pytest.mark.parametrize(("remote", "extra"), SURROUNDINGS)
def test_state_machine_statusword_is_pattern_remote_and_extra(
    state: State402, remote: bool, extra: int
) -> None:
    machine = reach(state).machine
    expected = int(state) | (REMOTE if remote else 0) | extra
    assert machine.statusword(remote=remote, extra=extra) == expected


@pytest.mark.parametrize("bit", [0, 1, 2, 3, 4, 5, 6, 8, 9, 14])
def test_state_machine_statusword_extra_bits_owned_by_machine_raise(bit: int) -> None:
    machine = reach(S.OPERATION_ENABLED).machine
    with pytest.raises(ValueError, match="extra bits"):
        machine.statusword(remote=False, extra=1 << bit)


def test_words_bit_values() -> None:
    assert [int(b) for b in (
        ControlWord.SWITCH_ON, ControlWord.ENABLE_VOLTAGE, ControlWord.QUICK_STOP,
        ControlWord.ENABLE_OPERATION, ControlWord.NEW_SET_POINT, ControlWord.CHANGE_SET_IMMEDIATELY,
        ControlWord.ABS_REL, ControlWord.FAULT_RESET, ControlWord.HALT,
    )] == [1 << n for n in range(9)]
    assert ControlWord.HOMING_OPERATION_START is ControlWord.NEW_SET_POINT
    assert [int(b) for b in (
        StatusWord.READY_TO_SWITCH_ON, StatusWord.SWITCHED_ON, StatusWord.OPERATION_ENABLED,
        StatusWord.FAULT, StatusWord.VOLTAGE_ENABLED, StatusWord.QUICK_STOP,
        StatusWord.SWITCH_ON_DISABLED, StatusWord.WARNING, StatusWord.OFFSET_CURRENT_MEASURED,
        StatusWord.REMOTE, StatusWord.TARGET_REACHED, StatusWord.INTERNAL_LIMIT_ACTIVE,
        StatusWord.SET_POINT_ACKNOWLEDGE, StatusWord.FOLLOWING_ERROR,
        StatusWord.REFRESH_POWER_STAGE, StatusWord.POSITION_REFERENCED,
    )] == [1 << n for n in range(16)]
    assert StatusWord.HOMING_ATTAINED is StatusWord.SET_POINT_ACKNOWLEDGE
    assert StatusWord.IP_MODE_ACTIVE is StatusWord.SPEED_ZERO is StatusWord.SET_POINT_ACKNOWLEDGE
    assert StatusWord.HOMING_ERROR is StatusWord.FOLLOWING_ERROR
    assert STATE_MASK == 0x417F
    assert EXTRA_STATUS_BITS == 0xBC80


# ------------------------------------------------------------------------------ command decoding


@pytest.mark.parametrize(
    ("controlword", "command"),
    [
        (SHUTDOWN, Command.SHUTDOWN),
        (SWITCH_ON, Command.SWITCH_ON),
        (SWITCH_ON, Command.DISABLE_OPERATION),
        (ENABLE_OPERATION, Command.ENABLE_OPERATION),
        (ENABLE_OPERATION, Command.SWITCH_ON_AND_ENABLE_OPERATION),
        (ENABLE_OPERATION_HALT, Command.ENABLE_OPERATION),
        (DISABLE_VOLTAGE, Command.DISABLE_VOLTAGE),
        (QUICK_STOP, Command.QUICK_STOP),
        (0x001F, Command.ENABLE_OPERATION),
        (0x007F, Command.ENABLE_OPERATION),
        (0x0004, Command.DISABLE_VOLTAGE),
        (0x000B, Command.QUICK_STOP),
        (FAULT_RESET, None),
        (0x0086, None),
    ],
)
def test_words_decode_command_host_values(controlword: int, command: Command | None) -> None:
    assert decode_command(controlword) is command


@pytest.mark.parametrize("controlword", range(0x100))
def test_words_decode_command_matches_exactly_one_pattern(controlword: int) -> None:
    matching = [c for c in Command if c.matches(controlword)]
    decoded = decode_command(controlword)
    if controlword & ControlWord.FAULT_RESET:
        assert decoded is None
        assert matching == []
    else:
        assert matching == [decoded]
    # Bits 8..15 take no part in the decode.
    assert decode_command(controlword | 0xFF00) is decoded


@pytest.mark.parametrize("controlword", [-1, 0x10000])
def test_words_decode_command_out_of_range_raises(controlword: int) -> None:
    with pytest.raises(ValueError, match="0x6040"):
        decode_command(controlword)


# ----------------------------------------------------------------- commands not valid in a state

STABLE_STATES = [
    S.SWITCH_ON_DISABLED,
    S.READY_TO_SWITCH_ON,
    S.SWITCHED_ON,
    S.OPERATION_ENABLED,
    S.QUICK_STOP_ACTIVE,
    S.FAULT,
    S.FAULT_REACTION_ACTIVE_ENABLED,
]

# The only (state, host controlword) pairs that change the state; everything else changes nothing.
VALID = {
    (S.SWITCH_ON_DISABLED, SHUTDOWN): S.READY_TO_SWITCH_ON,
    (S.READY_TO_SWITCH_ON, SWITCH_ON): S.SWITCHED_ON,
    (S.READY_TO_SWITCH_ON, ENABLE_OPERATION): S.REFRESH,
    (S.READY_TO_SWITCH_ON, ENABLE_OPERATION_HALT): S.REFRESH,
    (S.READY_TO_SWITCH_ON, DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,
    (S.READY_TO_SWITCH_ON, QUICK_STOP): S.SWITCH_ON_DISABLED,
    (S.SWITCHED_ON, ENABLE_OPERATION): S.REFRESH,
    (S.SWITCHED_ON, ENABLE_OPERATION_HALT): S.REFRESH,
    (S.SWITCHED_ON, SHUTDOWN): S.READY_TO_SWITCH_ON,
    (S.SWITCHED_ON, DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,
    (S.SWITCHED_ON, QUICK_STOP): S.SWITCH_ON_DISABLED,
    (S.OPERATION_ENABLED, SWITCH_ON): S.SWITCHED_ON,
    (S.OPERATION_ENABLED, SHUTDOWN): S.READY_TO_SWITCH_ON,
    (S.OPERATION_ENABLED, DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,
    (S.OPERATION_ENABLED, QUICK_STOP): S.QUICK_STOP_ACTIVE,
    (S.QUICK_STOP_ACTIVE, DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,
    (S.QUICK_STOP_ACTIVE, ENABLE_OPERATION): S.OPERATION_ENABLED,
    (S.QUICK_STOP_ACTIVE, ENABLE_OPERATION_HALT): S.OPERATION_ENABLED,
    (S.FAULT, FAULT_RESET): S.SWITCH_ON_DISABLED,
}


@pytest.mark.parametrize("controlword", HOST_CONTROLWORDS, ids=[f"0x{c:04X}" for c in HOST_CONTROLWORDS])
@pytest.mark.parametrize("state", STABLE_STATES, ids=[s.name for s in STABLE_STATES])
def test_state_machine_command_changes_state_only_where_valid(state: State402, controlword: int) -> None:
    rig = reach(state)
    log_before = rig.machine.transition_log
    statusword_before = rig.machine.statusword(remote=True)
    rig.command(controlword)
    expected = VALID.get((state, controlword))
    if expected is None:
        assert rig.machine.state is state
        assert rig.machine.transition_log == log_before
        assert rig.machine.statusword(remote=True) == statusword_before
    else:
        assert rig.machine.state is expected
        assert len(rig.machine.transition_log) > len(log_before)


def test_state_machine_invalid_command_is_not_retried_later() -> None:
    rig = reach(S.SWITCH_ON_DISABLED)
    rig.command(SWITCH_ON)
    for _ in range(10):
        rig.step()
    assert rig.machine.state is S.SWITCH_ON_DISABLED
    assert rig.machine.next_deadline_us() is None


def test_state_machine_one_state_change_per_controlword() -> None:
    rig = reach(S.SWITCH_ON_DISABLED)
    rig.command(SHUTDOWN)
    # Shutdown held: Ready to Switch On is not left, nothing chains further.
    for _ in range(5):
        rig.step()
    assert rig.machine.state is S.READY_TO_SWITCH_ON
    assert rig.machine.transition_log == (0, 1, 2)


def test_state_machine_last_write_before_advance_wins() -> None:
    rig = reach(S.SWITCH_ON_DISABLED)
    rig.machine.write_controlword(SWITCH_ON)
    rig.machine.write_controlword(SHUTDOWN)
    rig.step()
    assert rig.machine.state is S.READY_TO_SWITCH_ON


@pytest.mark.parametrize("controlword", [-1, 0x10000])
def test_state_machine_write_controlword_out_of_range_raises(controlword: int) -> None:
    machine = reach(S.SWITCH_ON_DISABLED).machine
    with pytest.raises(ValueError, match="0x6040"):
        machine.write_controlword(controlword)
    assert machine.controlword == 0


# ------------------------------------------------------------------------------------ fault reset


def test_state_machine_fault_reset_refused_while_fault_present() -> None:
    rig = reach(S.FAULT)
    rig.command(FAULT_RESET, fault_present=True)
    assert rig.machine.state is S.FAULT
    # The edge is used up: once the fault has gone, bit 7 held at 1 does nothing.
    rig.step()
    rig.command(FAULT_RESET)
    assert rig.machine.state is S.FAULT
    # A new rising edge resets.
    rig.command(DISABLE_VOLTAGE)
    assert rig.machine.state is S.FAULT
    rig.command(FAULT_RESET)
    assert rig.machine.state is S.SWITCH_ON_DISABLED
    assert rig.machine.last_transition == 15
    assert rig.machine.statusword(remote=True) == 0x0340


def test_state_machine_fault_reset_needs_rising_edge() -> None:
    rig = reach(S.OPERATION_ENABLED)
    rig.command(0x008F)  # bit 7 already 1 when the fault comes
    rig.machine.raise_fault(True)
    rig.step(fault_reaction_done=True)
    assert rig.machine.state is S.FAULT
    rig.command(0x008F)
    rig.command(FAULT_RESET)
    assert rig.machine.state is S.FAULT
    rig.command(DISABLE_VOLTAGE)
    rig.command(FAULT_RESET)
    assert rig.machine.state is S.SWITCH_ON_DISABLED


def test_state_machine_fault_reset_edge_between_two_writes_of_one_tick() -> None:
    # The CERN CRF driver writes 0x0000 then 0x0080.
    rig = reach(S.FAULT)
    rig.machine.write_controlword(0x000F)
    rig.step()
    rig.machine.write_controlword(DISABLE_VOLTAGE)
    rig.machine.write_controlword(FAULT_RESET)
    rig.step()
    assert rig.machine.state is S.SWITCH_ON_DISABLED
    # An edge that fell back to 0 before the advance still counts.
    rig = reach(S.FAULT)
    rig.machine.write_controlword(FAULT_RESET)
    rig.machine.write_controlword(DISABLE_VOLTAGE)
    rig.step()
    assert rig.machine.state is S.SWITCH_ON_DISABLED


def test_state_machine_fault_reset_outside_fault_changes_nothing_and_bit_7_masks_commands() -> None:
    rig = reach(S.SWITCH_ON_DISABLED)
    rig.command(FAULT_RESET)
    assert rig.machine.state is S.SWITCH_ON_DISABLED
    rig.command(0x0086)  # shutdown bits with bit 7 held
    assert rig.machine.state is S.SWITCH_ON_DISABLED
    rig.command(SHUTDOWN)
    assert rig.machine.state is S.READY_TO_SWITCH_ON


def test_state_machine_fault_reset_written_during_fault_reaction_is_lost() -> None:
    rig = reach(S.FAULT_REACTION_ACTIVE_ENABLED)
    rig.command(FAULT_RESET)
    rig.step(fault_reaction_done=True)
    assert rig.machine.state is S.FAULT
    rig.step()
    assert rig.machine.state is S.FAULT


def test_state_machine_fault_drops_latched_controlword() -> None:
    rig = reach(S.SWITCH_ON_DISABLED)
    rig.machine.write_controlword(FAULT_RESET)
    rig.machine.raise_fault(False)
    rig.step()
    assert rig.machine.state is S.FAULT
    rig.step()
    assert rig.machine.state is S.FAULT


def test_state_machine_fault_in_fault_changes_nothing() -> None:
    rig = reach(S.FAULT)
    log_before = rig.machine.transition_log
    rig.machine.raise_fault(True)
    rig.machine.raise_fault(False)
    assert rig.machine.state is S.FAULT
    assert rig.machine.transition_log == log_before
    rig = reach(S.FAULT_REACTION_ACTIVE_DISABLED)
    rig.machine.raise_fault(False)
    assert rig.machine.transition_log[-1] == 13


def test_state_machine_fault_reaction_enabled_waits_for_report() -> None:
    rig = reach(S.FAULT_REACTION_ACTIVE_ENABLED)
    assert rig.machine.power_enabled
    assert rig.machine.quick_stop_ramp_active
    for _ in range(100):
        rig.step()
    assert rig.machine.state is S.FAULT_REACTION_ACTIVE_ENABLED
    assert rig.machine.next_deadline_us() is None
    rig.machine.raise_fault(True)  # a second quick-stop class error keeps the ramp going
    assert rig.machine.state is S.FAULT_REACTION_ACTIVE_ENABLED
    rig.step(fault_reaction_done=True)
    assert rig.machine.state is S.FAULT
    assert not rig.machine.power_enabled


def test_state_machine_fault_reaction_disabled_ends_at_next_advance() -> None:
    rig = reach(S.SWITCHED_ON)
    rig.machine.raise_fault(True)
    assert rig.machine.next_deadline_us() == rig.now_us
    rig.machine.advance(rig.now_us)
    assert rig.machine.state is S.FAULT
    assert rig.machine.transition_log[-2:] == (13, 14)


def test_state_machine_raise_fault_before_boot_raises() -> None:
    with pytest.raises(RuntimeError, match="boot"):
        DeviceStateMachine().raise_fault(True)


# ------------------------------------------------------------------------------------- quick stop


def test_state_machine_quick_stop_held_until_disable_voltage() -> None:
    rig = reach(S.QUICK_STOP_ACTIVE)
    assert rig.machine.quick_stop_active
    assert rig.machine.quick_stop_ramp_active
    assert rig.machine.power_enabled
    rig.step(quick_stop_done=True)
    assert rig.machine.quick_stop_ramp_done
    assert not rig.machine.quick_stop_ramp_active
    for controlword in (QUICK_STOP, SHUTDOWN, SWITCH_ON, FAULT_RESET):
        rig.command(controlword, quick_stop_done=True)
    rig.step(10_000_000, quick_stop_done=True)
    assert rig.machine.state is S.QUICK_STOP_ACTIVE
    assert rig.machine.statusword(remote=True) == 0x0317
    assert rig.machine.transition_log[-1] == 11
    rig.command(DISABLE_VOLTAGE)
    assert rig.machine.state is S.SWITCH_ON_DISABLED
    assert rig.machine.last_transition == 12
    assert not rig.machine.power_enabled


def test_state_machine_quick_stop_left_by_enable_operation() -> None:
    rig = reach(S.QUICK_STOP_ACTIVE)
    rig.step(1_000_000, quick_stop_done=True)
    assert rig.machine.state is S.QUICK_STOP_ACTIVE
    rig.command(ENABLE_OPERATION_HALT)
    assert rig.machine.state is S.OPERATION_ENABLED
    assert rig.machine.last_transition == 16
    assert not rig.machine.quick_stop_ramp_done


# ------------------------------------------------------------------------------ enable refusal


def test_state_machine_enable_refused_when_not_allowed() -> None:
    rig = reach(S.SWITCHED_ON)
    rig.command(ENABLE_OPERATION, enable_allowed=False)
    assert rig.machine.state is S.SWITCHED_ON
    assert rig.machine.last_transition == 3
    # The write was consumed: allowing enable later does not enable by itself.
    rig.step(enable_allowed=True)
    assert rig.machine.state is S.SWITCHED_ON
    rig.command(ENABLE_OPERATION, enable_allowed=True)
    assert rig.machine.state is S.REFRESH


def test_state_machine_enable_refused_from_ready_stops_in_switched_on() -> None:
    rig = reach(S.READY_TO_SWITCH_ON)
    rig.command(ENABLE_OPERATION, enable_allowed=False)
    assert rig.machine.state is S.SWITCHED_ON
    assert rig.machine.transition_log[-1] == 3
    assert rig.machine.statusword(remote=False) == 0x0123


def test_state_machine_enable_refused_in_quick_stop() -> None:
    rig = reach(S.QUICK_STOP_ACTIVE)
    rig.command(ENABLE_OPERATION, enable_allowed=False)
    assert rig.machine.state is S.QUICK_STOP_ACTIVE


def test_state_machine_enable_allowed_false_does_not_block_other_commands() -> None:
    rig = reach(S.SWITCHED_ON)
    rig.command(SHUTDOWN, enable_allowed=False)
    assert rig.machine.state is S.READY_TO_SWITCH_ON


# --------------------------------------------------------------------- Refresh / Measure Init timing


@pytest.mark.parametrize(("refresh_us", "measure_init_us"), [(1_000, 1_000), (250, 730), (1, 1)])
def test_state_machine_enable_sequence_timing_exact(refresh_us: int, measure_init_us: int) -> None:
    machine = DeviceStateMachine(refresh_us=refresh_us, measure_init_us=measure_init_us)
    machine.boot(0)
    machine.write_controlword(SHUTDOWN)
    machine.advance(10)
    machine.write_controlword(ENABLE_OPERATION)
    t0_us = 5_003
    machine.advance(t0_us)
    assert machine.state is S.REFRESH
    assert machine.state_since_us == t0_us
    assert machine.next_deadline_us() == t0_us + refresh_us
    machine.advance(t0_us + refresh_us - 1)
    assert machine.state is S.REFRESH
    assert not machine.power_enabled
    machine.advance(t0_us + refresh_us)
    assert machine.state is S.MEASURE_INIT
    assert machine.power_enabled
    assert machine.next_deadline_us() == t0_us + refresh_us + measure_init_us
    machine.advance(t0_us + refresh_us + measure_init_us - 1)
    assert machine.state is S.MEASURE_INIT
    machine.advance(t0_us + refresh_us + measure_init_us)
    assert machine.state is S.OPERATION_ENABLED
    assert machine.operation_enabled
    assert machine.state_since_us == t0_us + refresh_us + measure_init_us
    assert machine.next_deadline_us() is None
    assert machine.transition_log == (0, 1, 2, 3, 4, 20, 21)


def test_state_machine_enable_sequence_caught_up_at_exact_times() -> None:
    rig = reach(S.SWITCHED_ON)
    rig.command(ENABLE_OPERATION)
    t0_us = rig.now_us
    rig.machine.advance(t0_us + 1_000_000)
    assert rig.machine.state is S.OPERATION_ENABLED
    assert rig.machine.transition_log[-3:] == (4, 20, 21)
    assert rig.machine.state_since_us == t0_us + REFRESH_US + MEASURE_INIT_US


def test_state_machine_enable_sequence_zero_durations_in_one_advance() -> None:
    machine = DeviceStateMachine(refresh_us=0, measure_init_us=0)
    machine.boot(0)
    machine.write_controlword(SHUTDOWN)
    machine.advance(0)
    machine.write_controlword(ENABLE_OPERATION)
    machine.advance(0)
    assert machine.state is S.OPERATION_ENABLED
    assert machine.transition_log == (0, 1, 2, 3, 4, 20, 21)


def test_state_machine_command_during_enable_sequence_waits_for_operation_enabled() -> None:
    rig = reach(S.REFRESH)
    t0_us = rig.now_us
    rig.machine.write_controlword(SHUTDOWN)
    rig.machine.advance(t0_us + 1)
    assert rig.machine.state is S.REFRESH
    assert rig.machine.next_deadline_us() == t0_us + REFRESH_US
    rig.machine.advance(t0_us + REFRESH_US + MEASURE_INIT_US)
    assert rig.machine.state is S.OPERATION_ENABLED
    assert rig.machine.next_deadline_us() == t0_us + REFRESH_US + MEASURE_INIT_US
    rig.machine.advance(t0_us + REFRESH_US + MEASURE_INIT_US)
    assert rig.machine.state is S.READY_TO_SWITCH_ON
    assert rig.machine.transition_log[-3:] == (20, 21, 8)


# ------------------------------------------------------------------------------ power and flags

FLAGS = {
    # state: (power_enabled, operation_enabled, in_fault, quick_stop_active)
    S.START: (False, False, False, False),
    S.SWITCH_ON_DISABLED: (False, False, False, False),
    S.READY_TO_SWITCH_ON: (False, False, False, False),
    S.SWITCHED_ON: (False, False, False, False),
    S.REFRESH: (False, False, False, False),
    S.MEASURE_INIT: (True, False, False, False),
    S.OPERATION_ENABLED: (True, True, False, False),
    S.QUICK_STOP_ACTIVE: (True, False, False, True),
    S.FAULT_REACTION_ACTIVE_DISABLED: (False, False, True, False),
    S.FAULT_REACTION_ACTIVE_ENABLED: (True, False, True, False),
    S.FAULT: (False, False, True, False),
}


@pytest.mark.parametrize("state", list(FLAGS), ids=[s.name for s in FLAGS])
def test_state_machine_flags_per_state(state: State402) -> None:
    machine = reach(state).machine
    flags = (machine.power_enabled, machine.operation_enabled, machine.in_fault, machine.quick_stop_active)
    assert flags == FLAGS[state]
    # The power stage is on exactly where the statusword shows voltage enabled (bit 4).
    assert machine.power_enabled == bool(machine.statusword(remote=False) & StatusWord.VOLTAGE_ENABLED)


# ------------------------------------------------------------------------------------------ reset


def test_state_machine_reset_clears_controlword_and_boots_again() -> None:
    rig = reach(S.OPERATION_ENABLED)
    rig.machine.write_controlword(SHUTDOWN)
    rig.machine.reset()
    assert rig.machine.state is S.START
    assert rig.machine.controlword == 0
    rig.step()
    assert rig.machine.state is S.START
    rig.machine.boot(rig.now_us)
    rig.step()
    assert rig.machine.state is S.SWITCH_ON_DISABLED
    assert rig.machine.transition_log[-3:] == (19, 0, 1)
    # The bit-7 history restarts from 0 too.
    rig.machine.raise_fault(False)
    rig.step()
    rig.command(FAULT_RESET)
    assert rig.machine.state is S.SWITCH_ON_DISABLED


def test_state_machine_boot_outside_start_raises() -> None:
    machine = reach(S.SWITCH_ON_DISABLED).machine
    with pytest.raises(RuntimeError, match="Start"):
        machine.boot(1_000)


def test_state_machine_time_going_backwards_raises() -> None:
    rig = reach(S.READY_TO_SWITCH_ON)
    with pytest.raises(ValueError, match="backwards"):
        rig.machine.advance(rig.now_us - 1)


@pytest.mark.parametrize("bad", [-1, 1.5, True])
def test_state_machine_bad_durations_raise_config_error(bad: object) -> None:
    with pytest.raises(ConfigError, match="refresh_us"):
        DeviceStateMachine(refresh_us=bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="measure_init_us"):
        DeviceStateMachine(measure_init_us=bad)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- host sequences


def test_host_maxon_library_set_enable_state() -> None:
    # VCS_SetEnableState: 0x0006, poll Ready (0x21); 0x000F, poll Operation Enabled (0x27); 0x010F.
    rig = reach(S.SWITCH_ON_DISABLED)
    rig.command(SHUTDOWN)
    assert ml_decode(rig.machine.statusword(remote=True)) == 0x0021
    rig.command(ENABLE_OPERATION)
    polls = 0
    while ml_decode(rig.machine.statusword(remote=True)) != 0x0027:
        assert ml_decode(rig.machine.statusword(remote=True)) == 0x0023
        rig.step()
        polls += 1
    assert polls == (REFRESH_US + MEASURE_INIT_US) // TICK_US
    rig.command(ENABLE_OPERATION_HALT)
    assert ml_decode(rig.machine.statusword(remote=True)) == 0x0027
    # VCS_SetDisableState: 0x0000, poll until 0x40.
    rig.command(DISABLE_VOLTAGE)
    assert ml_decode(rig.machine.statusword(remote=True)) == 0x0040


def test_host_cern_crf_enable_and_fault_reset() -> None:
    rig = reach(S.READY_TO_SWITCH_ON)
    assert rig.machine.statusword(remote=True) & 0x0121 == 0x0121
    rig.command(ENABLE_OPERATION)
    while rig.machine.statusword(remote=True) & 0x0137 != 0x0137:
        rig.step()
    assert rig.machine.state is S.OPERATION_ENABLED
    rig.machine.raise_fault(False)
    assert rig.machine.statusword(remote=True) & 0x0108 == 0x0108
    rig.command(DISABLE_VOLTAGE)
    rig.command(FAULT_RESET)
    assert rig.machine.state is S.SWITCH_ON_DISABLED


P402_NAMES = {
    "SWITCH ON DISABLED": S.SWITCH_ON_DISABLED,
    "READY TO SWITCH ON": S.READY_TO_SWITCH_ON,
    "SWITCHED ON": S.SWITCHED_ON,
    "OPERATION ENABLED": S.OPERATION_ENABLED,
    "QUICK STOP ACTIVE": S.QUICK_STOP_ACTIVE,
    "FAULT": S.FAULT,
}
P402_COMMANDED = [
    (source, target, controlword)
    for (source, target), controlword in P402State.TRANSITIONTABLE.items()
    if source in P402_NAMES
]


@pytest.mark.parametrize(
    ("source", "target", "controlword"),
    P402_COMMANDED,
    ids=[f"{s}->{t}" for s, t, _ in P402_COMMANDED],
)
def test_host_p402_transition_table_reaches_target(source: str, target: str, controlword: int) -> None:
    rig = reach(P402_NAMES[source])
    rig.command(controlword)
    rig.step(REFRESH_US + MEASURE_INIT_US)
    assert p402_decode(rig.machine.statusword(remote=True)) == target


class SimulatedNode402(BaseNode402):
    """python canopen's BaseNode402 with its statusword and controlword wired to a machine.

    Each statusword poll of the p402 state setter advances the simulation by one tick, so the real
    p402 code drives the machine without any bus or wall-clock waiting.
    """

    def __init__(self, rig: Rig) -> None:
        super().__init__(1, canopen.ObjectDictionary())
        self.rig = rig
        self.written: list[int] = []

    @property
    def statusword(self) -> int:
        return self.rig.machine.statusword(remote=True)

    def check_statusword(self, timeout: float | None = None) -> int:
        self.rig.step()
        return self.statusword

    @property
    def controlword(self) -> int:
        raise RuntimeError("The Controlword is write-only.")

    @controlword.setter
    def controlword(self, value: int) -> None:
        self.written.append(value)
        self.rig.machine.write_controlword(value)


def test_host_p402_state_setter_enables_from_switch_on_disabled() -> None:
    node = SimulatedNode402(reach(S.SWITCH_ON_DISABLED))
    node.state = "OPERATION ENABLED"
    assert node.rig.machine.state is S.OPERATION_ENABLED
    assert node.written == [SHUTDOWN, SWITCH_ON, ENABLE_OPERATION]


def test_host_p402_state_setter_quick_stop_and_back() -> None:
    node = SimulatedNode402(reach(S.OPERATION_ENABLED))
    node.state = "QUICK STOP ACTIVE"
    assert node.rig.machine.state is S.QUICK_STOP_ACTIVE
    node.state = "OPERATION ENABLED"
    assert node.rig.machine.last_transition == 16
    node.state = "SWITCHED ON"
    assert node.rig.machine.last_transition == 5
    assert node.written == [QUICK_STOP, ENABLE_OPERATION, SWITCH_ON]


def test_host_p402_state_setter_recovers_from_fault() -> None:
    rig = reach(S.OPERATION_ENABLED)
    rig.machine.raise_fault(True)
    rig.step(fault_reaction_done=True)
    node = SimulatedNode402(rig)
    assert node.state == "FAULT"
    node.state = "SWITCH ON DISABLED"
    assert rig.machine.state is S.SWITCH_ON_DISABLED
    assert rig.machine.last_transition == 15
    node.state = "OPERATION ENABLED"
    assert rig.machine.state is S.OPERATION_ENABLED


# ------------------------------------------------------------------------------------------ modes


def test_modes_maxon_numbers() -> None:
    assert {mode.name: int(mode) for mode in OperationMode} == {
        "PROFILE_POSITION": 1,
        "PROFILE_VELOCITY": 3,
        "HOMING": 6,
        "INTERPOLATED_POSITION": 7,
        "POSITION": -1,
        "VELOCITY": -2,
        "CURRENT": -3,
        "DIAGNOSTIC": -4,
        "MASTER_ENCODER": -5,
        "STEP_DIRECTION": -6,
    }
    assert IMPLEMENTED_MODES == frozenset(
        {
            OperationMode.PROFILE_POSITION,
            OperationMode.PROFILE_VELOCITY,
            OperationMode.POSITION,
            OperationMode.VELOCITY,
            OperationMode.CURRENT,
            OperationMode.HOMING,
            OperationMode.INTERPOLATED_POSITION,
        }
    )
    assert DEFAULT_MODE is OperationMode.PROFILE_POSITION


@pytest.mark.parametrize(
    ("value", "valid", "implemented"),
    [(1, True, True), (3, True, True), (-1, True, True), (-2, True, True), (-3, True, True), (6, True, True),
     (7, True, True), (-5, True, False), (-4, True, False), (-6, True, False), (0, False, False), (2, False, False),
     (8, False, False), (-7, False, False), (True, False, False)],
)
def test_modes_valid_and_implemented(value: int, valid: bool, implemented: bool) -> None:
    assert is_valid_mode(value) is valid
    assert is_implemented_mode(value) is implemented
