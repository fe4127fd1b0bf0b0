"""Controlword and statusword of CiA 402 device control, OD 0x6040 / 0x6041, with maxon's EPOS2 bits.

The bit names follow CiA 402 where the EPOS2 uses the standard meaning and maxon's firmware
specification where it adds its own (statusword bits 8, 14 and 15). `State402` carries the statusword
pattern of every EPOS2 state as its value, so ``int(state)`` is the statusword the drive shows in that
state with every bit outside the state pattern at 0.
"""

from __future__ import annotations

from enum import Enum, IntEnum, IntFlag
from typing import Final

__all__ = [
    "STATE_MASK",
    "Command",
    "ControlWord",
    "State402",
    "StatusWord",
    "decode_command",
]


class ControlWord(IntFlag):
    """Bits of the controlword, OD 0x6040 (UINT16).

    Bits 0..3 and 7 select the device-control command (see `decode_command`); bits 4..6 and 8 are
    interpreted by the operation mode. Bits 4 to 6 carry the Profile Position names, and aliases give
    the Homing and Interpolated Position names of bit 4. Bits 9..15 are reserved or unused on the EPOS2.
    """

    SWITCH_ON = 0x0001
    ENABLE_VOLTAGE = 0x0002
    QUICK_STOP = 0x0004
    """0 requests a quick stop (the bit is active low)."""
    ENABLE_OPERATION = 0x0008
    NEW_SET_POINT = 0x0010
    """Profile Position: a rising edge takes over the target position."""
    HOMING_OPERATION_START = 0x0010
    """Homing: 0 -> 1 starts homing, holding 1 keeps it running, 0 interrupts it (alias of bit 4)."""
    ENABLE_IP_MODE = 0x0010
    """Interpolated Position: 1 starts or executes the buffered trajectory (alias of bit 4)."""
    CHANGE_SET_IMMEDIATELY = 0x0020
    """Profile Position: 1 interrupts the running move and starts the new one at once."""
    ABS_REL = 0x0040
    """Profile Position: 0 = absolute target, 1 = relative target."""
    FAULT_RESET = 0x0080
    """A rising edge resets a fault (transition 15)."""
    HALT = 0x0100
    """Stop with the profile (or homing) deceleration; the library's enable value 0x010F sets it."""


class StatusWord(IntFlag):
    """Bits of the statusword, OD 0x6041 (UINT16), with maxon's EPOS2 additions.

    Bits 12 and 13 change meaning with the operation mode. The first name of each is the Profile
    Position one; aliases give the Profile Velocity, Homing and Interpolated Position names.
    """

    READY_TO_SWITCH_ON = 0x0001
    SWITCHED_ON = 0x0002
    OPERATION_ENABLED = 0x0004
    FAULT = 0x0008
    VOLTAGE_ENABLED = 0x0010
    """The power stage is on."""
    QUICK_STOP = 0x0020
    """1 = *not* in quick stop (active low, like controlword bit 2)."""
    SWITCH_ON_DISABLED = 0x0040
    WARNING = 0x0080
    OFFSET_CURRENT_MEASURED = 0x0100
    """maxon: the current-offset calibration after power-up is done; set in every state except Start."""
    REMOTE = 0x0200
    """The NMT state is Operational."""
    TARGET_REACHED = 0x0400
    INTERNAL_LIMIT_ACTIVE = 0x0800
    """I2t current limitation active."""
    SET_POINT_ACKNOWLEDGE = 0x1000
    """Profile Position meaning of bit 12."""
    SPEED_ZERO = 0x1000
    """Profile Velocity meaning of bit 12 (1 = the speed is zero)."""
    HOMING_ATTAINED = 0x1000
    """Homing meaning of bit 12."""
    IP_MODE_ACTIVE = 0x1000
    """Interpolated Position meaning of bit 12."""
    FOLLOWING_ERROR = 0x2000
    """Profile Position meaning of bit 13."""
    HOMING_ERROR = 0x2000
    """Homing meaning of bit 13."""
    REFRESH_POWER_STAGE = 0x4000
    """maxon: refresh cycle of the power stage; set only in the Refresh and Measure Init states."""
    POSITION_REFERENCED = 0x8000
    """maxon: the position is referenced to the home position."""


STATE_MASK: Final[int] = int(
    StatusWord.READY_TO_SWITCH_ON
    | StatusWord.SWITCHED_ON
    | StatusWord.OPERATION_ENABLED
    | StatusWord.FAULT
    | StatusWord.VOLTAGE_ENABLED
    | StatusWord.QUICK_STOP
    | StatusWord.SWITCH_ON_DISABLED
    | StatusWord.OFFSET_CURRENT_MEASURED
    | StatusWord.REFRESH_POWER_STAGE
)
"""Statusword bits that make up the EPOS2 state pattern: bits 0..6, 8 and 14 (0x417F)."""


class State402(IntEnum):
    """EPOS2 device-control states; each value is the state's statusword pattern.

    The patterns are those of maxon's state table: bits 0..6 as in CiA 402, bit 8 (offset current
    measured) set in every state except Start, bit 14 (power-stage refresh) set only in Refresh and
    Measure Init. All other bits are 0 in the value; the remote bit (9) and the mode-specific bits are
    added by `DeviceStateMachine.statusword`. The patterns are all different, so
    `from_statusword` recovers the state from any statusword.
    """

    START = 0x0000
    """Boot: the current offset is being measured."""
    NOT_READY_TO_SWITCH_ON = 0x0100
    """Drive initialised, drive function disabled."""
    SWITCH_ON_DISABLED = 0x0140
    """Drive disabled; parameters may be changed."""
    READY_TO_SWITCH_ON = 0x0121
    """Disabled and ready to switch on."""
    SWITCHED_ON = 0x0123
    """Switched on, power stage off."""
    REFRESH = 0x4123
    """maxon: the power stage (bootstrap) is being refreshed; host libraries read it as Switched On."""
    MEASURE_INIT = 0x4133
    """maxon: power applied, motor resistance or commutation delay being measured."""
    OPERATION_ENABLED = 0x0137
    """Drive enabled, power on the motor."""
    QUICK_STOP_ACTIVE = 0x0117
    """Quick-stop ramp running or done, power on."""
    FAULT_REACTION_ACTIVE_DISABLED = 0x010F
    """Fault; the drive function is off (fault in a state without power, or a "disable" class error)."""
    FAULT_REACTION_ACTIVE_ENABLED = 0x011F
    """Fault; the quick-stop ramp of the fault reaction is running, power on."""
    FAULT = 0x0108
    """Fault; drive disabled, parameters may be changed."""

    @property
    def statusword_pattern(self) -> int:
        """The state's statusword bits (bits 0..6, 8, 14), everything else 0."""
        return int(self)

    @classmethod
    def from_statusword(cls, statusword: int) -> State402 | None:
        """Decode a statusword into the EPOS2 state whose pattern it carries.

        Parameters
        ----------
        statusword : int
            Value of OD 0x6041.

        Returns
        -------
        State402 or None
            The state whose pattern equals ``statusword & STATE_MASK``, or None if no state has
            that pattern.
        """
        try:
            return cls(statusword & STATE_MASK)
        except ValueError:
            return None


class Command(Enum):
    """Device-control commands of the controlword, valued as ``(mask, pattern)`` over bits 0..3 and 7.

    A controlword ``cw`` carries a command when ``cw & mask == pattern``. Two pairs of commands
    share a bit pattern and only the state tells them apart, so they are aliases of one member:
    `DISABLE_OPERATION` is `SWITCH_ON` (0xxx 0111: transition 3 in Ready to Switch On, 5 in
    Operation Enabled) and `SWITCH_ON_AND_ENABLE_OPERATION` is `ENABLE_OPERATION` (0xxx 1111:
    transitions 3 + 4 from Ready to Switch On, 4 from Switched On, 16 from Quick Stop Active).

    Fault reset is not a member: it is the rising edge of bit 7, which only the state machine can
    see (`DeviceStateMachine.write_controlword`). Every pattern here has bit 7 at 0.
    """

    SHUTDOWN = (0x0087, 0x0006)
    """0xxx x110: transitions 2, 6, 8."""
    SWITCH_ON = (0x008F, 0x0007)
    """0xxx 0111: transition 3 (and 5, as `DISABLE_OPERATION`)."""
    DISABLE_OPERATION = (0x008F, 0x0007)
    ENABLE_OPERATION = (0x008F, 0x000F)
    """0xxx 1111: transitions 4, 16 (and 3 + 4, as `SWITCH_ON_AND_ENABLE_OPERATION`)."""
    SWITCH_ON_AND_ENABLE_OPERATION = (0x008F, 0x000F)
    DISABLE_VOLTAGE = (0x0082, 0x0000)
    """0xxx xx0x: transitions 7, 9, 10, 12."""
    QUICK_STOP = (0x0086, 0x0002)
    """0xxx x01x: transitions 7, 10, 11."""

    @property
    def mask(self) -> int:
        """Controlword bits the command is decoded from."""
        mask: int = self.value[0]
        return mask

    @property
    def pattern(self) -> int:
        """Values of the `mask` bits that select the command."""
        pattern: int = self.value[1]
        return pattern

    def matches(self, controlword: int) -> bool:
        """Tell whether ``controlword`` carries this command.

        Parameters
        ----------
        controlword : int
            Value of OD 0x6040.

        Returns
        -------
        bool
            True if ``controlword & mask == pattern``.
        """
        return controlword & self.mask == self.pattern


# Enum and flag members as module constants (flags as plain ints): on Python 3.11 reading a member
# through its class, and IntFlag arithmetic, cost about a microsecond each, on paths run every tick or frame.
_CMD_DISABLE_VOLTAGE = Command.DISABLE_VOLTAGE
_CMD_ENABLE_OPERATION = Command.ENABLE_OPERATION
_CMD_QUICK_STOP = Command.QUICK_STOP
_CMD_SHUTDOWN = Command.SHUTDOWN
_CMD_SWITCH_ON = Command.SWITCH_ON
_CW_ENABLE_OPERATION = int(ControlWord.ENABLE_OPERATION)
_CW_ENABLE_VOLTAGE = int(ControlWord.ENABLE_VOLTAGE)
_CW_FAULT_RESET = int(ControlWord.FAULT_RESET)
_CW_QUICK_STOP = int(ControlWord.QUICK_STOP)
_CW_SWITCH_ON = int(ControlWord.SWITCH_ON)


def decode_command(controlword: int) -> Command | None:
    """Decode the device-control command of a controlword, OD 0x6040.

    Parameters
    ----------
    controlword : int
        Value of OD 0x6040, 0..0xFFFF. Bits 4..6 and 8..15 do not take part.

    Returns
    -------
    Command or None
        The command of bits 0..3 (the five patterns cover all sixteen values), or None when bit 7
        (fault reset) is set: then no level command is given, and a rising edge of that bit is the
        fault reset, which `DeviceStateMachine` detects.

    Raises
    ------
    ValueError
        If ``controlword`` does not fit in 16 bits.
    """
    if not 0 <= controlword <= 0xFFFF:
        raise ValueError(f"controlword 0x6040 must be 0..0xFFFF, got {controlword!r}")
    if controlword & _CW_FAULT_RESET:
        return None
    if not controlword & _CW_ENABLE_VOLTAGE:
        return _CMD_DISABLE_VOLTAGE
    if not controlword & _CW_QUICK_STOP:
        return _CMD_QUICK_STOP
    if not controlword & _CW_SWITCH_ON:
        return _CMD_SHUTDOWN
    if not controlword & _CW_ENABLE_OPERATION:
        return _CMD_SWITCH_ON
    return _CMD_ENABLE_OPERATION
