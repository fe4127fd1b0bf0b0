"""EPOS2 modes of operation, OD 0x6060 (modes of operation) / 0x6061 (modes of operation display).

The EPOS2 uses the CiA 402 numbers for its profile, homing and interpolated modes and maxon's own
negative numbers for the direct set-value modes. It has no cyclic synchronous modes.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Final

__all__ = [
    "DEFAULT_MODE",
    "IMPLEMENTED_MODES",
    "OperationMode",
    "is_implemented_mode",
    "is_valid_mode",
]


class OperationMode(IntEnum):
    """EPOS2 mode numbers, as written to OD 0x6060 (INT8)."""

    PROFILE_POSITION = 1
    """Profile Position Mode (PPM): target 0x607A with a trapezoidal profile."""
    PROFILE_VELOCITY = 3
    """Profile Velocity Mode (PVM): target velocity 0x60FF."""
    HOMING = 6
    """Homing Mode (HMM): method 0x6098."""
    INTERPOLATED_POSITION = 7
    """Interpolated Position Mode (IPM): PVT records 0x20C1 in a FIFO."""
    POSITION = -1
    """Position Mode: direct position set value 0x2062."""
    VELOCITY = -2
    """Velocity Mode: direct velocity set value 0x206B."""
    CURRENT = -3
    """Current Mode: current set value 0x2030 (mA)."""
    DIAGNOSTIC = -4
    """Diagnostic Mode, used by maxon's GUI only.

    EPOS2-UNCONFIRMED: only the gen-1 firmware specification lists it; maxon's EPOS2 library does not.
    """
    MASTER_ENCODER = -5
    """Master Encoder Mode: scaling 0x2300."""
    STEP_DIRECTION = -6
    """Step/Direction Mode: scaling 0x2300."""


DEFAULT_MODE: Final[OperationMode] = OperationMode.PROFILE_POSITION
"""Default value of OD 0x6060 in the EPOS2 EDS."""

IMPLEMENTED_MODES: Final[frozenset[OperationMode]] = frozenset(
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
"""Modes this emulator can run; 0x6060 refuses the others and the drive does not enable operation in them.

Diagnostic (-4), master encoder (-5) and step/direction (-6) are not emulated: the last two need pulses on
the digital inputs, which the emulator does not wire (``epos.drive`` refuses them with 0x06040043)."""

_MODE_NUMBERS: Final[frozenset[int]] = frozenset(int(mode) for mode in OperationMode)


def is_valid_mode(value: int) -> bool:
    """Tell whether ``value`` is an EPOS2 mode number.

    Parameters
    ----------
    value : int
        Value written to OD 0x6060.

    Returns
    -------
    bool
        True if ``value`` is one of the `OperationMode` numbers (whether or not the emulator
        implements it). A bool is not a mode number.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        return False
    return value in _MODE_NUMBERS


def is_implemented_mode(value: int) -> bool:
    """Tell whether ``value`` is a mode number this emulator can run.

    Parameters
    ----------
    value : int
        Value written to OD 0x6060.

    Returns
    -------
    bool
        True if ``value`` is valid and in `IMPLEMENTED_MODES`.
    """
    return is_valid_mode(value) and OperationMode(value) in IMPLEMENTED_MODES
