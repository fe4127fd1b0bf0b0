"""Profile Velocity Mode (PVM, mode 3): ramps to the target velocity 0x60FF, target reached, speed zero, halt.

The target velocity (limited by the drive to 0x607F and 0x6410:04) is approached with a ramp of
0x6083 when the speed rises and 0x6084 when it falls, shaped by 0x6086; halt (controlword bit 8)
ramps to 0 with 0x6084 and releasing it ramps back to the target. Statusword bit 10 (target reached)
is set once the actual velocity has been within 0x606D of the target (0 while halted) for 0x606E ms;
bit 12 (speed) is 1 while the speed is zero.
"""

from __future__ import annotations

from epos.cia402.profile_position import WindowTimer
from epos.cia402.words import ControlWord, StatusWord
from epos.control.motion_profile import ProfileShape, Trajectory

__all__ = ["ProfileVelocityMode"]


# Enum and flag members as module constants (flags as plain ints): on Python 3.11 reading a member
# through its class, and IntFlag arithmetic, cost about a microsecond each, on paths run every tick or frame.
_CW_HALT = int(ControlWord.HALT)
_SW_SPEED_ZERO = int(StatusWord.SPEED_ZERO)
_SW_TARGET_REACHED = int(StatusWord.TARGET_REACHED)


class ProfileVelocityMode:
    """Profile Velocity Mode, mode 3, sampled at the 1 kHz regulator rate.

    Parameters
    ----------
    period_s : float, default 1e-3
        Sample period of `step`.

    Notes
    -----
    Each sample the effective target (0 under halt) and the ramp objects are compared with the plan
    being followed; any change replans from the current demand velocity, so a new 0x60FF takes effect
    at the next sample without a velocity jump.

    EPOS2-UNCONFIRMED: 0x6086 shaping the velocity ramps too; "speed = 0" meaning that the
    velocity actual value 0x606C reads 0 (the EPOS2 has no velocity threshold object 0x606F); the
    target-reached comparison made on 0x606C (integer rpm).
    """

    __slots__ = ("_period_s", "_trajectory", "_plan", "_plan_start", "_sample", "_timer", "_target_reached",
                 "_speed_zero", "demand_velocity", "demand_acceleration")

    def __init__(self, period_s: float = 1e-3) -> None:
        self._period_s = period_s
        self.reset(0.0)

    def reset(self, velocity: float) -> None:
        """Start the mode with the demand at ``velocity`` (normally the measured speed)."""
        self._trajectory = Trajectory.velocity_change(velocity, velocity, 1.0, 1.0, ProfileShape.TRAPEZOIDAL)
        self._plan: tuple[float, float, float, ProfileShape] | None = None
        self._plan_start = 0
        self._sample = 0
        self._timer = WindowTimer()
        self._target_reached = False
        self._speed_zero = False
        self.demand_velocity = velocity
        self.demand_acceleration = 0.0

    def step(
        self,
        controlword: int,
        target: float,
        acceleration: float,
        deceleration: float,
        shape: ProfileShape,
        *,
        in_window: bool,
        in_window_halted: bool,
        window_time_ms: int,
        speed_zero: bool,
    ) -> None:
        """Run one sample.

        Parameters
        ----------
        controlword : int
            Current controlword (bit 8 halt).
        target : float
            Target velocity (0x60FF limited), in the drive's velocity unit.
        acceleration, deceleration : float
            0x6083, 0x6084, > 0.
        shape : ProfileShape
            0x6086.
        in_window : bool
            The actual velocity is within 0x606D of ``target``.
        in_window_halted : bool
            The actual velocity is within 0x606D of 0.
        window_time_ms : int
            0x606E.
        speed_zero : bool
            The actual velocity is zero.
        """
        halted = bool(controlword & _CW_HALT)
        effective = 0.0 if halted else target
        t_s = (self._sample - self._plan_start) * self._period_s
        plan = (effective, acceleration, deceleration, shape)
        if plan != self._plan:
            velocity = self.demand_velocity if self._plan is None else self._trajectory.sample(t_s)[1]
            self._trajectory = Trajectory.velocity_change(velocity, effective, acceleration, deceleration, shape)
            self._plan = plan
            self._plan_start = self._sample
            self._timer.reset()
            t_s = 0.0
        _, self.demand_velocity, self.demand_acceleration = self._trajectory.sample(t_s)
        self._target_reached = self._timer.update(in_window_halted if halted else in_window, window_time_ms)
        self._speed_zero = speed_zero
        self._sample += 1

    @property
    def status_bits(self) -> int:
        """Statusword bits 10 (target reached) and 12 (speed is zero)."""
        bits = _SW_TARGET_REACHED if self._target_reached else 0
        if self._speed_zero:
            bits |= _SW_SPEED_ZERO
        return int(bits)

    @property
    def trajectory(self) -> Trajectory:
        """The ramp being followed (for inspection)."""
        return self._trajectory
