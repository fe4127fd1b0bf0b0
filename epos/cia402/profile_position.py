"""Profile Position Mode (PPM, mode 1): set-point handshake, trapezoidal / sin^2 moves, target reached.

CiA 402 profile position as the EPOS2 runs it (reference 2.4, 4.1, 4.3): the host writes the target
0x607A and raises controlword bit 4 (new set-point); the drive takes the set-point over, answers with
statusword bit 12 (set-point acknowledge) and moves along a profile made of 0x6081 (limited by 0x607F),
0x6083, 0x6084 and 0x6086. Bit 5 (change set immediately) replaces the running move at once; without
it a new set-point waits until the running move has ended. Bit 6 makes the target relative. Bit 8
(halt) stops with 0x6084. Statusword bit 10 (target reached) is set once the profile has ended and
the actual position has stayed within 0x6067 of the target for 0x6068 ms.

The mode produces the demand (position, velocity, acceleration) for the position regulator; the
drive (`epos.drive`) reads the objects, runs the regulator and checks the following error.
"""

from __future__ import annotations

from dataclasses import dataclass

from epos.cia402.words import ControlWord, StatusWord
from epos.control.motion_profile import ProfileShape, Trajectory

__all__ = ["PositionProfileParameters", "ProfilePositionMode", "WindowTimer"]


class WindowTimer:
    """"Inside a window for at least a time" at a fixed sample rate (target reached, 0x6067/0x6068, 0x606D/0x606E).

    Parameters
    ----------
    period_ms : int, default 1
        Sample period of `update`, ms.

    Notes
    -----
    `update` returns True at the first sample at which the condition has held in every sample of the
    last ``time_ms`` milliseconds: at the very sample it first holds when ``time_ms`` is 0, ``time_ms``
    ms later otherwise. Any sample outside restarts the count.
    """

    __slots__ = ("_period_ms", "_inside_ms")

    def __init__(self, period_ms: int = 1) -> None:
        self._period_ms = period_ms
        self._inside_ms: int | None = None

    def reset(self) -> None:
        """Forget the history (the condition must hold again for the whole time)."""
        self._inside_ms = None

    def update(self, inside: bool, time_ms: int) -> bool:
        """Feed one sample; return whether the condition has held for ``time_ms``."""
        if not inside:
            self._inside_ms = None
            return False
        self._inside_ms = 0 if self._inside_ms is None else self._inside_ms + self._period_ms
        return self._inside_ms >= time_ms


@dataclass(frozen=True, slots=True)
class PositionProfileParameters:
    """The profile objects in SI (position unit of the drive, per second), read at each sample.

    Attributes
    ----------
    velocity : float
        0x6081 profile velocity, already limited by 0x607F max profile velocity, > 0.
    acceleration, deceleration : float
        0x6083, 0x6084, > 0.
    shape : ProfileShape
        0x6086.
    window : float or None
        0x6067 position window; None when the window is off (0xFFFFFFFF).
    window_time_ms : int
        0x6068 position window time.
    """

    velocity: float
    acceleration: float
    deceleration: float
    shape: ProfileShape
    window: float | None
    window_time_ms: int


@dataclass(frozen=True, slots=True)
class _SetPoint:
    immediately: bool
    relative: bool


# Enum and flag members as module constants (flags as plain ints): on Python 3.11 reading a member
# through its class, and IntFlag arithmetic, cost about a microsecond each, on paths run every tick or frame.
_CW_ABS_REL = int(ControlWord.ABS_REL)
_CW_CHANGE_SET_IMMEDIATELY = int(ControlWord.CHANGE_SET_IMMEDIATELY)
_CW_HALT = int(ControlWord.HALT)
_CW_NEW_SET_POINT = int(ControlWord.NEW_SET_POINT)
_SW_SET_POINT_ACKNOWLEDGE = int(StatusWord.SET_POINT_ACKNOWLEDGE)
_SW_TARGET_REACHED = int(StatusWord.TARGET_REACHED)


class ProfilePositionMode:
    """Profile Position Mode, mode 1, sampled at the 1 kHz regulator rate.

    Parameters
    ----------
    period_s : float, default 1e-3
        Sample period of `step`.

    Notes
    -----
    Set-point handshake (CiA 402 "single set-point" with a one-deep buffer):

    - a rising edge of controlword bit 4 is latched when the controlword is written
      (`controlword_written`), together with bits 5 and 6 of that write, so an edge is not lost when
      the host raises and lowers the bit within one sample;
    - at the next `step` the set-point (0x607A as it is then: a PDO carrying the controlword and the
      target together is applied field by field) is taken over if bit 5 is set or no move is running (the new
      move starts from the current demand position and velocity), or else buffered if the buffer is
      free; statusword bit 12 goes to 1. A set-point arriving while the buffer is full is ignored;
    - bit 12 returns to 0 at the first sample at which bit 4 is 0 and the buffer is free again (a
      buffered set-point starts when the running move ends, from rest at its target).

    A relative target is added to the target of the running move, or to the last target when the
    drive stands still. Halt (bit 8) ramps down with 0x6084 from the current demand; when the halt bit
    returns to 0 the interrupted move continues to its target. Target reached (bit 10): the profile
    has ended, no set-point is buffered, and the actual position has been within the window for the
    window time; during halt, when the halt ramp has ended.

    EPOS2-UNCONFIRMED: the one-deep buffer, dropping a set-point that finds the buffer full, the base
    of a relative target, and resuming the move when the halt bit is cleared follow CiA 402; the EPOS2
    firmware specification that would confirm them was not available.

    EPOS2-UNCONFIRMED: only a 0 -> 1 change of bit 4 between two controlword writes is a new set-point.
    maxon's library writes 0x001F / 0x003F / 0x005F / 0x007F for each move and leaves bit 4 set, so a
    host using it lowers bit 4 (0x000F or the halt 0x010F) before the next move; whether the EPOS2 takes
    a repeated 0x001F as a new set-point is not documented.
    """

    __slots__ = (
        "_period_s", "_trajectory", "_plan_start", "_sample", "_target", "_pending", "_edge",
        "_halted", "_move_active", "_acknowledge", "_target_reached", "_window_timer",
        "controlword_bit4", "demand_position", "demand_velocity", "demand_acceleration",
    )

    def __init__(self, period_s: float = 1e-3) -> None:
        self._period_s = period_s
        #: Bit 4 (new set-point) of the last controlword written (`controlword_written`); read-only. A write with
        #: bit 4 at this level changes nothing in the mode.
        self.controlword_bit4 = False
        self._edge: _SetPoint | None = None
        self.reset(0.0)

    # -- inputs ----------------------------------------------------------------------------

    def reset(self, position: float) -> None:
        """Start the mode at rest at ``position`` (entering Operation Enabled or mode 1).

        A set-point latched earlier is dropped.
        """
        self._trajectory = Trajectory.hold(position)
        self._plan_start = 0
        self._sample = 0
        self._target = position
        self._pending: float | None = None
        self._edge = None
        self._halted = False
        self._move_active = False
        self._acknowledge = False
        self._target_reached = False
        self._window_timer = WindowTimer()
        self.demand_position = position
        self.demand_velocity = 0.0
        self.demand_acceleration = 0.0

    def controlword_written(self, controlword: int, *, accept: bool = True) -> None:
        """Latch a controlword write: a rising edge of bit 4 becomes a set-point (bits 5 and 6 of this write).

        With ``accept`` False (the drive is not running the mode) only the level of bit 4 is noted,
        so that an edge needs a 0 -> 1 change seen while the mode runs.
        """
        bit4 = bool(controlword & _CW_NEW_SET_POINT)
        if bit4 and not self.controlword_bit4 and accept:
            self._edge = _SetPoint(
                bool(controlword & _CW_CHANGE_SET_IMMEDIATELY),
                bool(controlword & _CW_ABS_REL),
            )
        self.controlword_bit4 = bit4

    def step(
        self, controlword: int, target_qc: int, actual: float, params: PositionProfileParameters,
        position_per_qc: float,
    ) -> None:
        """Run one sample: handshake, halt, profile; sets the demand and the status bits.

        Parameters
        ----------
        controlword : int
            The current controlword (bits 4 and 8 are read here).
        target_qc : int
            Target position 0x607A, taken over if a set-point edge is latched.
        actual : float
            Actual position, in the drive's position unit.
        params : PositionProfileParameters
            Profile objects, read this sample.
        position_per_qc : float
            Size of one quadcount in the position unit (targets arrive in qc).
        """
        t_s = (self._sample - self._plan_start) * self._period_s
        position, velocity, _ = self._trajectory.sample(t_s)

        halt = bool(controlword & _CW_HALT)
        if halt and not self._halted:
            self._halted = True
            self._plan(Trajectory.stop(position, velocity, params.deceleration, params.shape))
        elif not halt and self._halted:
            self._halted = False
            if self._move_active:
                self._plan_move(position, velocity, params)

        edge = self._edge
        if edge is not None:
            self._edge = None
            self._take_set_point(edge, target_qc * position_per_qc, position, velocity, params)

        t_s = (self._sample - self._plan_start) * self._period_s
        if not self._halted and self._move_active and self._trajectory.finished(t_s):
            if self._pending is not None:
                start = self._target
                self._target, self._pending = self._pending, None
                self._plan_move(start, 0.0, params)
                t_s = 0.0
            else:
                self._move_active = False

        if not controlword & _CW_NEW_SET_POINT and self._pending is None:
            self._acknowledge = False

        self.demand_position, self.demand_velocity, self.demand_acceleration = self._trajectory.sample(t_s)
        ended = self._trajectory.finished(t_s)
        if self._halted:
            self._window_timer.reset()
            self._target_reached = ended
        else:
            window = params.window
            # The window is whole quadcounts; a billionth of a count absorbs the rounding of qc -> unit.
            inside = ended and not self._move_active and (
                window is None or abs(self._target - actual) <= window + 1e-9 * position_per_qc
            )
            self._target_reached = self._window_timer.update(inside, params.window_time_ms)
        self._sample += 1

    # -- outputs ---------------------------------------------------------------------------

    @property
    def status_bits(self) -> int:
        """Statusword bits 10 (target reached) and 12 (set-point acknowledge)."""
        bits = _SW_TARGET_REACHED if self._target_reached else 0
        if self._acknowledge:
            bits |= _SW_SET_POINT_ACKNOWLEDGE
        return int(bits)

    @property
    def target(self) -> float:
        """Target of the running (or last) move, in the position unit."""
        return self._target

    @property
    def move_active(self) -> bool:
        """A move has been taken over and its profile has not ended (halted or not)."""
        return self._move_active

    @property
    def trajectory(self) -> Trajectory:
        """The profile being followed (for inspection)."""
        return self._trajectory

    # -- internals -------------------------------------------------------------------------

    def _plan(self, trajectory: Trajectory) -> None:
        self._trajectory = trajectory
        self._plan_start = self._sample

    def _plan_move(self, position: float, velocity: float, params: PositionProfileParameters) -> None:
        self._plan(
            Trajectory.point_to_point(
                position, velocity, self._target, params.velocity, params.acceleration, params.deceleration, params.shape
            )
        )

    def _take_set_point(
        self, edge: _SetPoint, value: float, position: float, velocity: float, params: PositionProfileParameters
    ) -> None:
        running = self._move_active
        if not edge.immediately and running and self._pending is not None:
            return  # buffer full: the set-point is lost
        if edge.relative:
            base = self._pending if self._pending is not None else self._target
            target = base + value
        else:
            target = value
        self._acknowledge = True
        if edge.immediately or not running:
            self._target = target
            self._pending = None
            self._move_active = True
            if not self._halted:
                self._plan_move(position, velocity, params)
        else:
            self._pending = target
