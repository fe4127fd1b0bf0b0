"""The emulated Maxon EPOS2 drive core: pure, sans-I/O (no clock, threads, sockets or python-can).

Public API: :class:`EposDrive`, :class:`DriveConfig`, :class:`SwitchLayout` (home and limit switches on
the digital inputs), :class:`CanFrame`, and the storage interface :class:`ParameterStorage` with its
in-memory implementation.
"""

from .drive import DriveConfig, EposDrive
from .frames import CanFrame
from .io import SwitchLayout
from .motor.dc_motor import MotorParameters
from .storage import MemoryStorage, ParameterStorage

__all__ = [
    "CanFrame",
    "DriveConfig",
    "EposDrive",
    "MemoryStorage",
    "MotorParameters",
    "ParameterStorage",
    "SwitchLayout",
]
