"""Interpolated position mode (7) of the EPOS2: PVT records 0x20C1 in a 64-record FIFO (reference 4.8).

Each record is a point: position (INT32 qc), velocity (INT24 rpm) and time (UINT8 ms). The time is the
duration of the segment from this point to the next; a point with time 0 ends the trajectory without
error. Between two points the demand is the cubic Hermite polynomial through both positions with both
velocities as slopes, sampled on the 1 ms interpolation time base (0x60C2 = 1 x 10^-3 s, fixed):

    s = tau / T,  p(s) = h00 p0 + h10 T v0 + h01 p1 + h11 T v1,
    h00 = 2s^3 - 3s^2 + 1,  h10 = s^3 - 2s^2 + s,  h01 = -2s^3 + 3s^2,  h11 = s^3 - s^2,

with velocity and acceleration its first and second time derivatives (they feed the position PID's
feed-forward). The first point is taken at the first 1 kHz sample after the start, so the demand passes
point n exactly at the sample sum(T_0..T_{n-1}) ms later.

Buffer objects: 0x60C4:06 buffer clear (0 clears and disables, 1 enables), 0x60C4:01 size 64, 0x60C4:02
free records, 0x60C4:04 records in use, 0x20C4:01 status, 0x20C4:02 / :03 warning levels. Start: buffer
enabled, at least two records, controlword bit 4 = 1 in Operation Enabled; statusword bit 12 then shows IP
mode active. A segment whose end point is not in the buffer when it starts is an underflow error, a record
written into a full buffer an overflow error, a demand faster than 0x607F a velocity error, one
accelerating faster than 0x60C5 an acceleration error: each sets its 0x20C4:01 bit, aborts the trajectory
and raises EMCY 0xFF0C (the drive's fault reaction follows, `epos.faults`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Final

from ..control.motion_profile import ProfileShape, Trajectory
from .words import ControlWord, StatusWord

__all__ = ["BUFFER_SIZE", "BufferStatus", "InterpolatedPositionMode", "IpmLimits", "decode_record"]

BUFFER_SIZE: Final[int] = 64
"""Records in the FIFO (0x60C4:01)."""


class BufferStatus:
    """0x20C4:01 bits (reference 4.8)."""

    UNDERFLOW_WARNING = 0x0001
    OVERFLOW_WARNING = 0x0002
    VELOCITY_WARNING = 0x0004
    ACCELERATION_WARNING = 0x0008
    UNDERFLOW_ERROR = 0x0100
    OVERFLOW_ERROR = 0x0200
    VELOCITY_ERROR = 0x0400
    ACCELERATION_ERROR = 0x0800
    BUFFER_ENABLED = 0x4000
    IP_MODE_ACTIVE = 0x8000
    ERRORS = 0x0F00


def decode_record(value: int) -> tuple[int, int, int]:
    """0x20C1 as UINT64 -> (position qc INT32, velocity rpm INT24, time ms UINT8) (bits 0-31, 32-55, 56-63)."""
    position = value & 0xFFFFFFFF
    if position & 0x80000000:
        position -= 1 << 32
    velocity = (value >> 32) & 0xFFFFFF
    if velocity & 0x800000:
        velocity -= 1 << 24
    return position, velocity, (value >> 56) & 0xFF


@dataclass(frozen=True, slots=True)
class IpmLimits:
    """Limits checked at each sample, SI (rad/s, rad/s^2), and the buffer warning levels (records)."""

    warning_velocity: float  # 0x6081
    max_velocity: float  # 0x607F
    warning_acceleration: float  # 0x6083
    max_acceleration: float  # 0x60C5 (inf when 0xFFFFFFFF)
    deceleration: float  # 0x6084: stop ramp when the trajectory is interrupted
    underflow_warning: int  # 0x20C4:02
    overflow_warning: int  # 0x20C4:03


# Enum and flag members as module constants (flags as plain ints): on Python 3.11 reading a member
# through its class, and IntFlag arithmetic, cost about a microsecond each, on paths run every tick or frame.
_CW_ENABLE_IP_MODE = int(ControlWord.ENABLE_IP_MODE)
_CW_HALT = int(ControlWord.HALT)
_SW_IP_MODE_ACTIVE = int(StatusWord.IP_MODE_ACTIVE)
_SW_TARGET_REACHED = int(StatusWord.TARGET_REACHED)


class InterpolatedPositionMode:
    """The PVT buffer and its interpolation at the 1 kHz sample.

    Parameters
    ----------
    period_ms : int
        Interpolation time base, ms (0x60C2: fixed 1).
    """

    def __init__(self, period_ms: int = 1) -> None:
        self._period_ms = period_ms
        self._period_s = period_ms * 1e-3
        self.buffer: deque[tuple[float, float, int]] = deque()
        self.enabled = False
        self.status_errors = 0
        self.status_warnings = 0
        #: Bit 4 (enable IP mode) of the last controlword written (`controlword_written`); read-only. A write with
        #: bit 4 at this level changes nothing in the mode: with bit 4 at 0 the mode is disarmed since that write
        #: (only a rising edge arms it).
        self.controlword_bit4 = False
        self._armed = False
        self.reset(0.0)

    # -- buffer ----------------------------------------------------------------------------

    def push(self, position_rad: float, velocity_rad_s: float, time_ms: int) -> bool:
        """A record written to 0x20C1; returns True on an overflow error (the record is dropped).

        EPOS2-UNCONFIRMED: a record written while the buffer is disabled (0x60C4:06 = 0) is dropped
        without an error.
        """
        if not self.enabled:
            return False
        if len(self.buffer) >= BUFFER_SIZE:
            self._abort(BufferStatus.OVERFLOW_ERROR)
            return True
        self.buffer.append((position_rad, velocity_rad_s, time_ms))
        return False

    def buffer_clear(self, value: int) -> None:
        """0x60C4:06: 0 clears and disables the buffer (and its error bits), 1 enables it."""
        if value == 0:
            self.buffer.clear()
            self.enabled = False
            self.status_errors = 0
            if self.active:
                self._interrupt()
        else:
            self.enabled = True

    @property
    def used(self) -> int:
        """0x60C4:04: records in the buffer."""
        return len(self.buffer)

    @property
    def free(self) -> int:
        """0x60C4:02: free records."""
        return BUFFER_SIZE - len(self.buffer)

    def buffer_status(self, underflow_level: int, overflow_level: int) -> int:
        """0x20C4:01."""
        value = self.status_errors | self.status_warnings
        if self.enabled:
            # EPOS2-UNCONFIRMED: the level warnings show while the buffer is enabled, for fewer records
            # than 0x20C4:02 / more than 0x20C4:03.
            used = len(self.buffer)
            if used < underflow_level:
                value |= BufferStatus.UNDERFLOW_WARNING
            if used > overflow_level:
                value |= BufferStatus.OVERFLOW_WARNING
            value |= BufferStatus.BUFFER_ENABLED
        if self.active:
            value |= BufferStatus.IP_MODE_ACTIVE
        return value

    # -- mode ------------------------------------------------------------------------------

    def reset(self, position_rad: float) -> None:
        """Mode start (entering Operation Enabled in IPM): idle at ``position_rad``; error bits cleared.

        EPOS2-UNCONFIRMED: re-enabling clears the 0x20C4:01 error bits (the IPM note says the drive needs
        re-enabling before a restart); the buffer contents are kept.
        """
        self.active = False
        self.ended = False
        self.status_errors = 0
        self.status_warnings = 0
        self._armed = False
        self.demand_position = position_rad
        self.demand_velocity = 0.0
        self.demand_acceleration = 0.0
        self._segment: tuple[float, float, float, float, int] | None = None
        self._tau_ms = 0
        self._stop: Trajectory | None = None
        self._stop_t_s = 0.0
        self.error_raised = False

    def deactivate(self) -> None:
        """The drive left Operation Enabled (quick stop, fault, disable): the trajectory ends, IP mode is off."""
        self.active = False
        self._segment = None
        self._stop = None
        self._armed = False

    def controlword_written(self, value: int) -> None:
        """Latch a rising edge of bit 4 (enable IP mode); a falling edge disarms it."""
        bit4 = bool(value & _CW_ENABLE_IP_MODE)
        if bit4 and not self.controlword_bit4:
            self._armed = True
        elif not bit4:
            self._armed = False
        self.controlword_bit4 = bit4

    @property
    def status_bits(self) -> int:
        """Statusword bit 12 (IP mode active) and bit 10 (not active and the demand at rest).

        EPOS2-UNCONFIRMED: bit 10 in IPM (the reference leaves it open) shows the demand at rest outside
        a running trajectory, as after its normal end.
        """
        if self.active:
            return int(_SW_IP_MODE_ACTIVE)
        if self.demand_velocity == 0.0 and self._stop is None:
            return int(_SW_TARGET_REACHED)
        return 0

    def step(self, controlword: int, limits: IpmLimits) -> bool:
        """One 1 kHz sample; returns True when an IPM error occurred in it (the drive raises 0xFF0C).

        EPOS2-UNCONFIRMED: halt (bit 8) or bit 4 back to 0 interrupts a running trajectory: IP mode
        inactive, the demand ramps to rest with 0x6084 (the reference leaves halt in IPM open).
        """
        self.error_raised = False
        halt = bool(controlword & _CW_HALT)
        bit4 = bool(controlword & _CW_ENABLE_IP_MODE)
        if self.active and (halt or not bit4):
            self._interrupt(limits.deceleration)
        elif (
            not self.active
            and self._armed
            and bit4
            and not halt
            and self.enabled
            and len(self.buffer) >= 2
            and not self.status_errors
        ):
            self._armed = False
            self._start()
        if self.active:
            self._interpolate(limits)
        elif self._stop is not None:
            self._stop_t_s += self._period_s
            self.demand_position, self.demand_velocity, self.demand_acceleration = self._stop.sample(self._stop_t_s)
            if self._stop.finished(self._stop_t_s):
                self._stop = None
        else:
            self.demand_velocity = 0.0
            self.demand_acceleration = 0.0
        return self.error_raised

    # -- internals -------------------------------------------------------------------------

    def _start(self) -> None:
        self.active = True
        self.ended = False
        self._stop = None
        self._next_segment(self.buffer.popleft())

    def _next_segment(self, point: tuple[float, float, int]) -> None:
        p0, v0, t_ms = point
        self._tau_ms = 0
        if t_ms == 0:
            # The end point: hold it.
            self._segment = None
            self.active = False
            self.ended = True
            self.demand_position, self.demand_velocity, self.demand_acceleration = p0, 0.0, 0.0
            return
        if not self.buffer:
            self._segment = None
            self.demand_position, self.demand_velocity = p0, v0
            self._abort(BufferStatus.UNDERFLOW_ERROR)
            return
        p1, v1, _ = self.buffer.popleft()
        # Keep the end point at the head: it starts the next segment.
        self.buffer.appendleft((p1, v1, _))
        self._segment = (p0, v0, p1, v1, t_ms)

    def _interpolate(self, limits: IpmLimits) -> None:
        segment = self._segment
        if segment is None:
            return
        if self._tau_ms >= segment[4]:
            self._next_segment(self.buffer.popleft())
            segment = self._segment
            if segment is None:
                return
        p0, v0, p1, v1, t_ms = segment
        big_t = t_ms * 1e-3
        s = self._tau_ms / t_ms
        s2 = s * s
        s3 = s2 * s
        m0 = big_t * v0
        m1 = big_t * v1
        self.demand_position = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (3 * s2 - 2 * s3) * p1 + (s3 - s2) * m1
        self.demand_velocity = ((6 * s2 - 6 * s) * (p0 - p1) + (3 * s2 - 4 * s + 1) * m0 + (3 * s2 - 2 * s) * m1) / big_t
        self.demand_acceleration = ((12 * s - 6) * (p0 - p1) + (6 * s - 4) * m0 + (6 * s - 2) * m1) / (big_t * big_t)
        self._tau_ms += self._period_ms
        speed = abs(self.demand_velocity)
        accel = abs(self.demand_acceleration)
        warnings = 0
        if speed > limits.warning_velocity:
            warnings |= BufferStatus.VELOCITY_WARNING
        if accel > limits.warning_acceleration:
            warnings |= BufferStatus.ACCELERATION_WARNING
        self.status_warnings = warnings
        if speed > limits.max_velocity:
            self._abort(BufferStatus.VELOCITY_ERROR)
        elif accel > limits.max_acceleration:
            self._abort(BufferStatus.ACCELERATION_ERROR)

    def _abort(self, error_bit: int) -> None:
        self.status_errors |= error_bit
        self.error_raised = True
        self.active = False
        self._segment = None
        self._armed = False

    def _interrupt(self, deceleration: float = 0.0) -> None:
        self.active = False
        self._segment = None
        if deceleration > 0.0 and self.demand_velocity != 0.0:
            self._stop = Trajectory.stop(self.demand_position, self.demand_velocity, deceleration, ProfileShape.TRAPEZOIDAL)
            self._stop_t_s = 0.0
