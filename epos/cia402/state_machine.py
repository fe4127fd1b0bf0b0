"""CiA 402 device control, OD 0x6040 / 0x6041, as the EPOS2 implements it.

Transitions (CiA 402 numbers, which maxon's firmware specification uses; maxon adds 19 to 21):

====  ==========================================  =========================================
 #    from -> to                                  trigger
====  ==========================================  =========================================
 0    Start -> Not Ready to Switch On             `DeviceStateMachine.boot`
 1    Not Ready -> Switch On Disabled             `DeviceStateMachine.boot` (right after 0)
 2    Switch On Disabled -> Ready to Switch On    Shutdown (0x0006)
 3    Ready -> Switched On                        Switch On (0x0007), or 0x000F (then 4)
 4    Switched On -> Refresh                      Enable Operation (0x000F)
 20   Refresh -> Measure Init                     ``refresh_us`` elapsed
 21   Measure Init -> Operation Enabled           ``measure_init_us`` elapsed
 5    Operation Enabled -> Switched On            Disable Operation (0x0007)
 6    Switched On -> Ready                        Shutdown (0x0006)
 7    Ready -> Switch On Disabled                 Disable Voltage (0x0000) or Quick Stop (0x0002)
 8    Operation Enabled -> Ready                  Shutdown (0x0006)
 9    Operation Enabled -> Switch On Disabled     Disable Voltage (0x0000)
 10   Switched On -> Switch On Disabled           Disable Voltage (0x0000) or Quick Stop (0x0002)
 11   Operation Enabled -> Quick Stop Active      Quick Stop (0x0002)
 12   Quick Stop Active -> Switch On Disabled     Disable Voltage (0x0000)
 13   state without power -> Fault Reaction       `DeviceStateMachine.raise_fault`
      Active (disabled)
 14   Fault Reaction Active (disabled) -> Fault   the next `DeviceStateMachine.advance`
 15   Fault -> Switch On Disabled                 rising edge of bit 7 (0x0080), no fault left
 16   Quick Stop Active -> Operation Enabled      Enable Operation (0x000F / 0x010F)
 17   Operation Enabled or Quick Stop Active ->   `DeviceStateMachine.raise_fault`
      Fault Reaction Active (enabled)
 18   Fault Reaction Active (enabled) -> Fault    ramp done (``fault_reaction_done``), or a
                                                  "disable" class fault
 19   any -> Start                                NMT Reset Node (`DeviceStateMachine.reset`)
====  ==========================================  =========================================
"""

from __future__ import annotations

from collections import deque
from typing import Final

from epos.cia402.words import Command, ControlWord, State402, StatusWord, decode_command
from epos.errors import ConfigError

__all__ = ["EXTRA_STATUS_BITS", "TRANSITION_LOG_LENGTH", "DeviceStateMachine"]

EXTRA_STATUS_BITS: Final[int] = int(
    StatusWord.WARNING
    | StatusWord.TARGET_REACHED
    | StatusWord.INTERNAL_LIMIT_ACTIVE
    | StatusWord.SET_POINT_ACKNOWLEDGE
    | StatusWord.FOLLOWING_ERROR
    | StatusWord.POSITION_REFERENCED
)
"""Statusword bits the caller may supply to `DeviceStateMachine.statusword`: 7, 10..13, 15 (0xBC80)."""

TRANSITION_LOG_LENGTH: Final[int] = 32
"""How many of the latest transition numbers `DeviceStateMachine.transition_log` keeps."""

_S = State402

# Command-driven transitions: (state, command) -> (new state, transition number). Ready to Switch On
# with ENABLE_OPERATION (3 then 4) is handled in code. A pair that is not here changes nothing.
_COMMAND_TRANSITIONS: Final[dict[tuple[State402, Command], tuple[State402, int]]] = {
    (_S.SWITCH_ON_DISABLED, Command.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 2),
    (_S.READY_TO_SWITCH_ON, Command.SWITCH_ON): (_S.SWITCHED_ON, 3),
    (_S.SWITCHED_ON, Command.ENABLE_OPERATION): (_S.REFRESH, 4),
    (_S.OPERATION_ENABLED, Command.DISABLE_OPERATION): (_S.SWITCHED_ON, 5),
    (_S.SWITCHED_ON, Command.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 6),
    (_S.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 7),
    (_S.READY_TO_SWITCH_ON, Command.QUICK_STOP): (_S.SWITCH_ON_DISABLED, 7),
    (_S.OPERATION_ENABLED, Command.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 8),
    (_S.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 9),
    (_S.SWITCHED_ON, Command.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 10),
    (_S.SWITCHED_ON, Command.QUICK_STOP): (_S.SWITCH_ON_DISABLED, 10),
    (_S.OPERATION_ENABLED, Command.QUICK_STOP): (_S.QUICK_STOP_ACTIVE, 11),
    (_S.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 12),
    (_S.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): (_S.OPERATION_ENABLED, 16),
}

# Transitions that switch the drive function on; `enable_allowed=False` refuses them.
_ENABLING_TRANSITIONS: Final[frozenset[int]] = frozenset({4, 16})

# States of the enable sequence started by transition 4. A controlword written in them waits until
# the sequence has ended ([G1]: a state change the drive has started is finished before the next
# command is processed).
# EPOS2-UNCONFIRMED: whether the EPOS2 defers, discards or obeys a command (for instance Disable
# Voltage) written during Refresh / Measure Init is not documented; deferring follows [G1]'s rule.
_DEFERRING_STATES: Final[frozenset[State402]] = frozenset({_S.REFRESH, _S.MEASURE_INIT})

# States that accept no command at all: a controlword written in them is consumed without effect.
# EPOS2-UNCONFIRMED: CiA 402 defines no command in the fault-reaction states; that a fault reset
# written during the reaction is lost (the host must raise bit 7 again in Fault) is assumed.
_DEAF_STATES: Final[frozenset[State402]] = frozenset(
    {_S.NOT_READY_TO_SWITCH_ON, _S.FAULT_REACTION_ACTIVE_DISABLED, _S.FAULT_REACTION_ACTIVE_ENABLED}
)

# States in which `advance` may act on the caller's reports alone (or, Start, does nothing at all): see `settled`.
_UNSETTLED_STATES: Final[frozenset[State402]] = frozenset(
    {_S.START, _S.FAULT_REACTION_ACTIVE_DISABLED, _S.FAULT_REACTION_ACTIVE_ENABLED, _S.QUICK_STOP_ACTIVE}
)

_POWER_STATES: Final[frozenset[State402]] = frozenset(
    {_S.OPERATION_ENABLED, _S.QUICK_STOP_ACTIVE, _S.FAULT_REACTION_ACTIVE_ENABLED, _S.MEASURE_INIT}
)

_REMOTE_BIT: Final[int] = int(StatusWord.REMOTE)  # a plain int: IntFlag arithmetic is slow on Python 3.11
_NOT_EXTRA_STATUS_BITS: Final[int] = ~EXTRA_STATUS_BITS

#: The states with the power stage on (:attr:`DeviceStateMachine.power_enabled`).
POWER_STATES: Final = _POWER_STATES

_FAULT_STATES: Final[frozenset[State402]] = frozenset(
    {_S.FAULT, _S.FAULT_REACTION_ACTIVE_DISABLED, _S.FAULT_REACTION_ACTIVE_ENABLED}
)


# Enum and flag members as module constants (flags as plain ints): on Python 3.11 reading a member
# through its class, and IntFlag arithmetic, cost about a microsecond each, on paths run every tick or frame.
_CMD_ENABLE_OPERATION = Command.ENABLE_OPERATION
_CW_FAULT_RESET = int(ControlWord.FAULT_RESET)
_ST_FAULT = State402.FAULT
_ST_FAULT_REACTION_ACTIVE_DISABLED = State402.FAULT_REACTION_ACTIVE_DISABLED
_ST_FAULT_REACTION_ACTIVE_ENABLED = State402.FAULT_REACTION_ACTIVE_ENABLED
_ST_MEASURE_INIT = State402.MEASURE_INIT
_ST_NOT_READY_TO_SWITCH_ON = State402.NOT_READY_TO_SWITCH_ON
_ST_OPERATION_ENABLED = State402.OPERATION_ENABLED
_ST_QUICK_STOP_ACTIVE = State402.QUICK_STOP_ACTIVE
_ST_READY_TO_SWITCH_ON = State402.READY_TO_SWITCH_ON
_ST_REFRESH = State402.REFRESH
_ST_START = State402.START
_ST_SWITCHED_ON = State402.SWITCHED_ON
_ST_SWITCH_ON_DISABLED = State402.SWITCH_ON_DISABLED


class DeviceStateMachine:
    """CiA 402 device control, OD 0x6040 / 0x6041, as the EPOS2 implements it.

    Pure and time-driven: the owner latches controlword writes with `write_controlword`, reports
    faults with `raise_fault`, and calls `advance` with the simulation time; the machine never reads a
    clock. Each `advance` does, in this order:

    1. the latched controlword, if one was written since the last `advance`, acts on the current
       state: at most one command-driven state change per write ([G1]: the drive finishes a state
       change before it processes the next command). The one exception is 0x000F in Ready to Switch
       On, which passes through Switched On into the enable sequence (transitions 3 then 4), as the
       EPOS2 does. A write during Refresh / Measure Init waits, and acts at the first `advance` after
       Operation Enabled has been reached; a write during a fault reaction is consumed without
       effect. A command that is not valid in the
       state changes nothing and is not retried later: the host has to write it again.
    2. the fault reaction completes: Fault Reaction Active (disabled) -> Fault (14) at the first
       `advance` after the fault; Fault Reaction Active (enabled) -> Fault (18) when the caller
       reports ``fault_reaction_done``.
    3. the enable sequence advances on time: Refresh -> Measure Init (20) ``refresh_us`` after
       transition 4, Measure Init -> Operation Enabled (21) ``measure_init_us`` later, both at their
       exact microsecond even when `advance` is called late.

    Parameters
    ----------
    refresh_us : int, optional
        Duration of the Refresh state (power-stage bootstrap refresh), in microseconds, >= 0.
        EPOS2-UNCONFIRMED: the real duration is not documented; 1000 us is a guess.
    measure_init_us : int, optional
        Duration of the Measure Init state, in microseconds, >= 0.
        EPOS2-UNCONFIRMED: the real duration is not documented; 1000 us is a guess.

    Attributes
    ----------
    status_pattern : int
        The current state's statusword bits (``state.statusword_pattern``, a plain int; one value per state), what
        `statusword` composes the rest onto. Read-only: the machine keeps it with its state.

    Raises
    ------
    ConfigError
        If a duration is negative or not an integer.

    Notes
    -----
    Fault reset is the rising edge of controlword bit 7 between two successive writes (also when
    both writes fall between two `advance` calls). In Fault it leads to Switch On Disabled (15) only
    if the caller passes ``fault_present=False`` to that `advance`; otherwise the edge is used up and
    the drive stays in Fault until the host writes bit 7 as 0 and then as 1 again ([G1]: clear the
    fault only if no fault is still present). While bit 7 is held at 1 no other command is decoded,
    because every CiA 402 command pattern has bit 7 at 0.
    EPOS2-UNCONFIRMED: that a held bit 7 masks the other commands on the EPOS2.

    Quick stop (11) leads to Quick Stop Active, which the EPOS2 keeps after the ramp has ended, until
    Disable Voltage (12) or Enable Operation (16): it has no quick-stop option code 0x605A, and this
    behaviour is fixed ([G1]).

    EPOS2-DEVIATION: the shutdown and disable-operation option codes 0x605B / 0x605C are not applied;
    transitions 5 and 8 switch the power stage off at once, without a ramp.
    """

    def __init__(self, *, refresh_us: int = 1000, measure_init_us: int = 1000) -> None:
        for name, value in (("refresh_us", refresh_us), ("measure_init_us", measure_init_us)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(
                    f"device state machine (OD 0x6040/0x6041): {name} must be an integer >= 0 "
                    f"microseconds, got {value!r}"
                )
        self._refresh_us = refresh_us
        self._measure_init_us = measure_init_us
        self._state = _ST_START
        # The state's statusword bits (``state.statusword_pattern``, a plain int, one per state), kept by `_enter`:
        # read-only outside, for a caller composing the statusword itself (the drive's TxPDO sampler).
        self.status_pattern: int = _ST_START.statusword_pattern
        self._controlword = 0
        self._command_pending = False
        self._fault_reset_edge = False
        self._now_us: int | None = None
        self._state_since_us: int | None = None
        self._deadline_us: int | None = None
        self._quick_stop_ramp_done = False
        self._log: deque[int] = deque(maxlen=TRANSITION_LOG_LENGTH)
        # (state, controlword) -> whether applying that controlword there changes nothing (`_command_is_idle`).
        self._idle_commands: dict[tuple[State402, int], bool] = {}

    # ----------------------------------------------------------------------------------- inputs

    def boot(self, now_us: int) -> None:
        """Run transitions 0 and 1: Start -> Not Ready to Switch On -> Switch On Disabled.

        Parameters
        ----------
        now_us : int
            Simulation time of the boot, in microseconds; must not be earlier than any time given
            before.

        Raises
        ------
        RuntimeError
            If the machine is not in Start (boot after construction or after `reset` only).
        ValueError
            If ``now_us`` is earlier than a time given before.
        """
        if self._state is not _ST_START:
            raise RuntimeError(f"boot() needs the Start state, the machine is in {self._state.name}")
        self._set_time(now_us)
        self._enter(_ST_NOT_READY_TO_SWITCH_ON, 0, now_us)
        self._enter(_ST_SWITCH_ON_DISABLED, 1, now_us)

    def write_controlword(self, value: int) -> None:
        """Latch a write of the controlword, OD 0x6040; the next `advance` acts on it.

        A later write before that `advance` replaces the value, but a rising edge of bit 7 seen
        between any two writes is kept until the `advance`.

        Parameters
        ----------
        value : int
            Controlword, 0..0xFFFF.

        Raises
        ------
        ValueError
            If ``value`` does not fit in 16 bits.
        """
        if type(value) is int and value == self._controlword:
            # The value written last, again (a cyclic host's every write): no edge of bit 7, still a command to act on.
            # (EposDrive's 0x6040 listener writes this branch out: keep the two alike.)
            self._controlword = value
            self._command_pending = True
            return
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFFFF:
            raise ValueError(f"controlword 0x6040 must be 0..0xFFFF, got {value!r}")
        if value & _CW_FAULT_RESET and not self._controlword & _CW_FAULT_RESET:
            self._fault_reset_edge = True
        self._controlword = value
        self._command_pending = True

    def raise_fault(self, quick_stop: bool) -> None:
        """Report a device error: the fault reaction starts at once.

        From a state without power (Not Ready, Switch On Disabled, Ready, Switched On, Refresh,
        Measure Init): transition 13 to Fault Reaction Active (disabled), then Fault (14) at the next
        `advance`. From Operation Enabled or Quick Stop Active: transition 17 to Fault Reaction Active
        (enabled); with ``quick_stop`` the drive ramps down there until the caller reports
        ``fault_reaction_done`` (then 18 to Fault); without it ("disable" class error) the power stage
        is switched off at once and 18 follows immediately. In Fault Reaction Active (enabled) a
        "disable" class error cuts the ramp short (18 at once). In Fault or Fault Reaction Active
        (disabled) nothing changes. A controlword latched but not yet applied is dropped.

        Parameters
        ----------
        quick_stop : bool
            True for a "quick stop" class error (ramp with the quick-stop deceleration 0x6085 while
            power is on), False for a "disable" class error.

        Raises
        ------
        RuntimeError
            In Start: the machine must be booted before it can fault.

        Notes
        -----
        EPOS2-UNCONFIRMED: whether a "disable" class error in a powered state shows Fault Reaction
        Active (enabled) for a while before Fault; here it does not.
        EPOS2-UNCONFIRMED: a fault in Measure Init (power applied, no motion yet) takes transition
        13 without a ramp, as a state without power does.
        EPOS2-UNCONFIRMED: a "disable" class error during the quick-stop ramp of a fault reaction
        ends the ramp at once.
        """
        state = self._state
        if state is _ST_START:
            raise RuntimeError("raise_fault() before boot(): the machine is in Start")
        self._command_pending = False
        self._fault_reset_edge = False
        at_us = self._current_time()
        if state in (_ST_FAULT, _ST_FAULT_REACTION_ACTIVE_DISABLED):
            return
        if state is _ST_FAULT_REACTION_ACTIVE_ENABLED:
            if not quick_stop:
                self._enter(_ST_FAULT, 18, at_us)
            return
        if state in (_ST_OPERATION_ENABLED, _ST_QUICK_STOP_ACTIVE):
            self._enter(_ST_FAULT_REACTION_ACTIVE_ENABLED, 17, at_us)
            if not quick_stop:
                self._enter(_ST_FAULT, 18, at_us)
            return
        self._enter(_ST_FAULT_REACTION_ACTIVE_DISABLED, 13, at_us)

    def reset(self) -> None:
        """NMT Reset Node: transition 19 to Start; the controlword returns to 0.

        Call `boot` afterwards to run transitions 0 and 1 again.
        """
        self._controlword = 0
        self._command_pending = False
        self._fault_reset_edge = False
        self._enter(_ST_START, 19, self._now_us)

    def advance(
        self,
        now_us: int,
        *,
        quick_stop_done: bool = False,
        fault_reaction_done: bool = False,
        enable_allowed: bool = True,
        fault_present: bool = False,
    ) -> None:
        """Do the device-control work due up to ``now_us`` (order in the class docstring).

        Parameters
        ----------
        now_us : int
            Simulation time, in microseconds; must not decrease from call to call.
        quick_stop_done : bool, optional
            The quick-stop ramp has brought the motor to rest. In Quick Stop Active it only sets
            `quick_stop_ramp_done`: the EPOS2 stays in that state.
        fault_reaction_done : bool, optional
            The quick-stop ramp of the fault reaction has ended: Fault Reaction Active (enabled) ->
            Fault (18).
        enable_allowed : bool, optional
            False refuses the transitions that enable operation (4 and 16); the state stays
            Switched On (Quick Stop Active) and the write is consumed. The drive passes False when the
            selected operation mode is not implemented.
            EPOS2-DEVIATION: the real EPOS2 implements every mode and never refuses; a refused enable
            is the emulator's way of not running a mode it lacks.
        fault_present : bool, optional
            A device error is still present; a fault reset in this call is refused (the drive stays
            in Fault).

        Raises
        ------
        ValueError
            If ``now_us`` is earlier than a time given before.
        """
        self._set_time(now_us)
        if self._state is _ST_START:
            # Before boot there is nothing to run; a controlword latched now acts after boot().
            return
        if self._command_pending and self._state not in _DEFERRING_STATES:
            self._apply_controlword(now_us, enable_allowed=enable_allowed, fault_present=fault_present)
        if self._state is _ST_FAULT_REACTION_ACTIVE_DISABLED:
            self._enter(_ST_FAULT, 14, now_us)
        elif self._state is _ST_FAULT_REACTION_ACTIVE_ENABLED and fault_reaction_done:
            self._enter(_ST_FAULT, 18, now_us)
        elif self._state is _ST_QUICK_STOP_ACTIVE and quick_stop_done:
            self._quick_stop_ramp_done = True
        self._advance_enable_sequence(now_us)

    def settled(self, now_us: int) -> bool:
        """Take the time ``now_us`` and say whether :meth:`advance` would change nothing at it, whatever its flags.

        True when no controlword waits to be applied, no timed step (Refresh, Measure Init) is due, and the
        state is none whose work depends on the caller's reports (Fault Reaction Active, Quick Stop Active).
        The drive calls it every tick and skips :meth:`advance` when it is True; the time is taken either way,
        so a fault raised later in the tick is stamped as it would be after :meth:`advance`.

        Raises
        ------
        ValueError
            If ``now_us`` is earlier than a time given before.
        """
        last = self._now_us
        if last is not None and now_us < last:
            raise ValueError(f"time went backwards: {now_us} us after {last} us")
        self._now_us = now_us
        return self._settled_until(now_us)

    def _settled_until(self, last_us: int) -> bool:
        """:meth:`advance` would change nothing at any time up to ``last_us`` (the time already taken)."""
        state = self._state
        if state in _UNSETTLED_STATES:
            return state is _ST_START
        if self._command_pending and state not in _DEFERRING_STATES:
            return False
        deadline = self._deadline_us
        return deadline is None or deadline > last_us

    def settled_through(self, now_us: int, last_us: int) -> bool:
        """Whether :meth:`advance` would change nothing from ``now_us`` to ``last_us`` but the time, taking no time.

        For a caller that runs several ticks at once (``epos.EposDrive.end_quiet_ticks``): it asks first, runs
        the ticks, then gives the time of the last one it ran to :meth:`take_time`. True where :meth:`settled`
        would say True at every one of those times, and also with a latched controlword whose application
        changes nothing (a cyclic host's rewrite of the command it gave last, say: Enable Operation in Operation
        Enabled), which the first tick's :meth:`advance` would only consume; :meth:`take_time` consumes it.
        """
        last = self._now_us
        if last is not None and now_us < last:
            return False
        state = self._state
        if self._command_pending and state not in _DEFERRING_STATES and state not in _UNSETTLED_STATES:
            if not self._command_is_idle():
                return False
            deadline = self._deadline_us
            return deadline is None or deadline > last_us
        return self._settled_until(last_us)

    def take_time(self, now_us: int) -> None:
        """Take the time ``now_us`` as :meth:`advance` would have at the ticks :meth:`settled_through` said True for.

        A latched controlword that changes nothing is consumed, as the first of those ticks would consume it.

        Raises
        ------
        ValueError
            If ``now_us`` is earlier than a time given before.
        """
        last = self._now_us
        if last is not None and now_us < last:
            raise ValueError(f"time went backwards: {now_us} us after {last} us")
        self._now_us = now_us
        state = self._state
        if self._command_pending and state not in _DEFERRING_STATES and state not in _UNSETTLED_STATES:
            self._command_pending = False
            self._fault_reset_edge = False

    def _command_is_idle(self) -> bool:
        """Whether applying the latched controlword now (``_apply_controlword``) would only consume it."""
        state = self._state
        if self._fault_reset_edge and state is _ST_FAULT:
            return False
        key = (state, self._controlword)
        idle = self._idle_commands.get(key)
        if idle is None:
            if state in _DEAF_STATES:
                idle = True
            else:
                command = decode_command(self._controlword)
                if command is None:
                    idle = True
                elif state is _ST_READY_TO_SWITCH_ON and command is _CMD_ENABLE_OPERATION:
                    idle = False  # 3 then 4 (`_apply_controlword`)
                else:
                    idle = (state, command) not in _COMMAND_TRANSITIONS
            self._idle_commands[key] = idle
        return idle

    # ---------------------------------------------------------------------------------- outputs

    def statusword(self, *, remote: bool, extra: int = 0) -> int:
        """Compose the statusword, OD 0x6041.

        Parameters
        ----------
        remote : bool
            The NMT state is Operational (bit 9).
        extra : int, optional
            Bits the caller owns, a subset of `EXTRA_STATUS_BITS`: warning (7), target reached (10),
            internal limit active (11), the mode-specific bits 12 and 13, position referenced (15).

        Returns
        -------
        int
            The state's pattern (bits 0..6, 8, 14) | bit 9 if ``remote`` | ``extra``.

        Raises
        ------
        ValueError
            If ``extra`` has a bit outside `EXTRA_STATUS_BITS`.
        """
        if extra & _NOT_EXTRA_STATUS_BITS:
            raise ValueError(
                f"statusword extra bits 0x{extra:04X} touch bits the state machine owns "
                f"(allowed: 0x{EXTRA_STATUS_BITS:04X})"
            )
        value = self.status_pattern | extra
        if remote:
            value |= _REMOTE_BIT
        return int(value)

    def next_deadline_us(self) -> int | None:
        """Earliest time at which `advance` would change something without new input.

        Returns
        -------
        int or None
            The time of the last `advance` if work is already due (a latched controlword, or the
            step from Fault Reaction Active (disabled) to Fault), the end of Refresh or Measure Init,
            or None when only new input (a write, a fault, a caller report) can change the state.
        """
        state = self._state
        if state is _ST_START:
            return None
        due_now = state is _ST_FAULT_REACTION_ACTIVE_DISABLED or (
            self._command_pending and state not in _DEFERRING_STATES
        )
        if due_now:
            return self._now_us
        return self._deadline_us

    @property
    def state(self) -> State402:
        """Current state."""
        return self._state

    @property
    def controlword(self) -> int:
        """The controlword last written (0 after construction and after `reset`)."""
        return self._controlword

    @property
    def power_enabled(self) -> bool:
        """The power stage is on: Operation Enabled, Quick Stop Active, Fault Reaction Active
        (enabled) or Measure Init (:data:`POWER_STATES`)."""
        return self._state in _POWER_STATES

    @property
    def operation_enabled(self) -> bool:
        """The state is Operation Enabled: the operation mode drives the motor."""
        return self._state is _ST_OPERATION_ENABLED

    @property
    def in_fault(self) -> bool:
        """Statusword bit 3 is set: Fault or either Fault Reaction Active state."""
        return self._state in _FAULT_STATES

    @property
    def quick_stop_active(self) -> bool:
        """The state is Quick Stop Active."""
        return self._state is _ST_QUICK_STOP_ACTIVE

    @property
    def quick_stop_ramp_active(self) -> bool:
        """The drive must ramp down with the quick-stop deceleration 0x6085 now.

        True in Fault Reaction Active (enabled), and in Quick Stop Active until the caller reports
        ``quick_stop_done``.
        """
        if self._state is _ST_FAULT_REACTION_ACTIVE_ENABLED:
            return True
        return self._state is _ST_QUICK_STOP_ACTIVE and not self._quick_stop_ramp_done

    @property
    def quick_stop_ramp_done(self) -> bool:
        """In Quick Stop Active, the caller has reported the motor at rest."""
        return self._state is _ST_QUICK_STOP_ACTIVE and self._quick_stop_ramp_done

    @property
    def last_transition(self) -> int | None:
        """Number of the transition taken last (0..21), None before the first one."""
        return self._log[-1] if self._log else None

    @property
    def transition_log(self) -> tuple[int, ...]:
        """Numbers of the latest transitions, oldest first (at most `TRANSITION_LOG_LENGTH`)."""
        return tuple(self._log)

    @property
    def state_since_us(self) -> int | None:
        """Simulation time at which the current state was entered, in microseconds."""
        return self._state_since_us

    @property
    def refresh_us(self) -> int:
        """Duration of the Refresh state, in microseconds."""
        return self._refresh_us

    @property
    def measure_init_us(self) -> int:
        """Duration of the Measure Init state, in microseconds."""
        return self._measure_init_us

    # --------------------------------------------------------------------------------- internals

    def _set_time(self, now_us: int) -> None:
        if self._now_us is not None and now_us < self._now_us:
            raise ValueError(f"time went backwards: {now_us} us after {self._now_us} us")
        self._now_us = now_us

    def _current_time(self) -> int:
        assert self._now_us is not None, "the machine has been booted, so it has a time"
        return self._now_us

    def _enter(self, state: State402, transition: int, at_us: int | None) -> None:
        self._state = state
        self.status_pattern = state.statusword_pattern
        self._state_since_us = at_us
        self._log.append(transition)
        self._quick_stop_ramp_done = False
        if state is _ST_REFRESH:
            assert at_us is not None
            self._deadline_us = at_us + self._refresh_us
        elif state is _ST_MEASURE_INIT:
            assert at_us is not None
            self._deadline_us = at_us + self._measure_init_us
        else:
            self._deadline_us = None

    def _apply_controlword(self, now_us: int, *, enable_allowed: bool, fault_present: bool) -> None:
        self._command_pending = False
        fault_reset_edge = self._fault_reset_edge
        self._fault_reset_edge = False
        state = self._state
        if state in _DEAF_STATES:
            return
        if fault_reset_edge and state is _ST_FAULT:
            if not fault_present:
                self._enter(_ST_SWITCH_ON_DISABLED, 15, now_us)
            return
        command = decode_command(self._controlword)
        if command is None:
            return
        if state is _ST_READY_TO_SWITCH_ON and command is _CMD_ENABLE_OPERATION:
            # [G1]: Switch On + Enable Operation passes through Switched On on its own (3 then 4).
            self._enter(_ST_SWITCHED_ON, 3, now_us)
            state = _ST_SWITCHED_ON
        target = _COMMAND_TRANSITIONS.get((state, command))
        if target is None:
            return
        new_state, transition = target
        if transition in _ENABLING_TRANSITIONS and not enable_allowed:
            return
        self._enter(new_state, transition, now_us)

    def _advance_enable_sequence(self, now_us: int) -> None:
        # Catch up on both timed steps at their exact times, even if advance() is called late.
        while self._deadline_us is not None and self._deadline_us <= now_us:
            at_us = self._deadline_us
            if self._state is _ST_REFRESH:
                self._enter(_ST_MEASURE_INIT, 20, at_us)
            else:
                self._enter(_ST_OPERATION_ENABLED, 21, at_us)
