"""Homing mode (6) of the EPOS2: methods 0x6098, speeds 0x6099, acceleration 0x609A, offset 0x607C.

Run at the 1 kHz sample by the drive, which feeds the demand it produces (position, velocity and
acceleration) to the position PID, as in profile position mode. Positions are in rad, in the frame of
0x6064 as it is before homing; when homing ends the drive redefines 0x6064 (home position 0x2081) and
tells this class with `HomingMode.shift`.

Methods (reference 2.5; the CiA 402 numbers maxon uses). "Fast" is the switch-search speed 0x6099:01,
"slow" the zero-search speed 0x6099:02; every speed change ramps with 0x609A.

=======  ==============================  =======================================================
method   reference                       sequence
=======  ==============================  =======================================================
35       actual position                 no motion: the position actual becomes the home position
34 / 33  index pulse, + / - speed        slow, + / -, to the next index pulse
23 / 27  home switch, + / - speed        fast + / - until the home switch is active (a limit switch
                                         met first reverses the search), then slow - / + until it
                                         is inactive: the home cam's lower (23) / upper (27) edge
7 / 11   home switch + / -, then index   as 23 / 27, then on slow to the next index pulse
18 / 17  positive / negative limit       fast + / - until the limit switch is active, then slow
                                         back until it is inactive: that edge
2 / 1    limit switch, then index        as 18 / 17, then on slow to the next index pulse
-3 / -4  current threshold, + / - speed  fast + / - until |current demand| >= 0x2080 (a hard
                                         stop): the actual position there
-1 / -2  current threshold, then index   as -3 / -4, then slow back to the next index pulse
0        no homing operation             a start does nothing
=======  ==============================  =======================================================

Every method ends with a move by the home offset 0x607C from the edge found (at the switch-search speed),
after which the position reached is the home position 0x2081: statusword bit 12 (homing attained) and,
at rest, bit 10. Statusword bits 13 / 12 / 10 follow CiA 402's homing table: 0/0/0 in progress,
0/0/1 interrupted or not started, 0/1/1 done, 1/0/x error (bit 10 once at rest).

EPOS2-UNCONFIRMED: the sequences above are the CiA 402 ones as maxon names its methods; the EPOS2's
own figures were not available. The home switch is sampled at 1 kHz (the edge is the sampled position,
at most one zero-search millisecond late), an index pulse is exact (the counter latches it); the
current-threshold methods compare the position regulator's current demand with 0x2080, and stop the
demand at the actual position when it trips; the offset move uses the switch-search speed.
EPOS2-UNCONFIRMED: a homing error is raised when a second limit switch is met in the search of a
home-switch method, or a limit switch in the direction of travel in any other phase; it stops the
motion with 0x609A (no EMCY: the reference names none for homing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Final

from ..control.motion_profile import ProfileShape, Trajectory
from ..io import HOME_SWITCH_BIT, NEGATIVE_LIMIT_BIT, POSITIVE_LIMIT_BIT
from .words import ControlWord, StatusWord

__all__ = ["HOMING_METHODS", "HomingMode", "HomingParameters"]


class _Kind(Enum):
    ACTUAL = "actual position"
    INDEX = "index pulse"
    HOME = "home switch"
    LIMIT = "limit switch"
    CURRENT = "current threshold"
    NONE = "no homing"


# method -> (kind, initial direction, then the index pulse)
_METHODS: Final[dict[int, tuple[_Kind, int, bool]]] = {
    35: (_Kind.ACTUAL, 1, False),
    34: (_Kind.INDEX, 1, False),
    33: (_Kind.INDEX, -1, False),
    23: (_Kind.HOME, 1, False),
    27: (_Kind.HOME, -1, False),
    7: (_Kind.HOME, 1, True),
    11: (_Kind.HOME, -1, True),
    18: (_Kind.LIMIT, 1, False),
    17: (_Kind.LIMIT, -1, False),
    2: (_Kind.LIMIT, 1, True),
    1: (_Kind.LIMIT, -1, True),
    -3: (_Kind.CURRENT, 1, False),
    -4: (_Kind.CURRENT, -1, False),
    -1: (_Kind.CURRENT, 1, True),
    -2: (_Kind.CURRENT, -1, True),
    0: (_Kind.NONE, 1, False),
}

HOMING_METHODS: Final[frozenset[int]] = frozenset(_METHODS)
"""The 0x6098 values of the reference's homing table (2.5)."""


class _Phase(Enum):
    IDLE = "not started or interrupted"
    SEARCH = "fast search"
    APPROACH = "slow approach to the edge"
    INDEX = "slow move to the index pulse"
    OFFSET = "move by the home offset"
    DONE = "homing attained"
    ERROR = "homing error"


@dataclass(frozen=True, slots=True)
class HomingParameters:
    """The homing objects at one sample, in SI (rad, rad/s, rad/s^2, A)."""

    method: int
    fast_rad_s: float
    slow_rad_s: float
    acceleration_rad_s2: float
    offset_rad: float
    current_threshold_a: float


# Enum and flag members as module constants (flags as plain ints): on Python 3.11 reading a member
# through its class, and IntFlag arithmetic, cost about a microsecond each, on paths run every tick or frame.
_CW_HALT = int(ControlWord.HALT)
_CW_HOMING_OPERATION_START = int(ControlWord.HOMING_OPERATION_START)
_SW_HOMING_ATTAINED = int(StatusWord.HOMING_ATTAINED)
_SW_HOMING_ERROR = int(StatusWord.HOMING_ERROR)
_SW_TARGET_REACHED = int(StatusWord.TARGET_REACHED)


class HomingMode:
    """The homing sequence at the 1 kHz sample; its demand goes to the position PID.

    Parameters
    ----------
    period_s : float
        Sample period (1 ms).
    """

    def __init__(self, period_s: float = 1e-3) -> None:
        self._period_s = period_s
        self._phase = _Phase.IDLE
        self._start_latched = False
        #: Bit 4 (homing operation start) of the last controlword written (`controlword_written`); read-only. A
        #: write with bit 4 at this level changes nothing in the mode.
        self.controlword_bit4 = False
        self.reset(0.0)

    def reset(self, position_rad: float) -> None:
        """Mode start (entering Operation Enabled in homing mode): at rest at ``position_rad``, not started."""
        self._phase = _Phase.IDLE
        self._start_latched = False
        self.demand_position = position_rad
        self.demand_velocity = 0.0
        self.demand_acceleration = 0.0
        self._target_velocity = 0.0
        self._kind = _Kind.NONE
        self._direction = 1
        self._approach = -1
        self._with_index = False
        self._reversed = False
        self._seen_active = False
        self._edge_rad = 0.0
        self._trajectory: Trajectory | None = None
        self._t_s = 0.0
        self.home_reached_rad: float | None = None
        self.error = False
        self.reset_regulator = False  # the drive restarts the position PID from 0 A (the hard stop released)

    def controlword_written(self, value: int) -> None:
        """Latch a 0 -> 1 change of bit 4 between writes (a start raised and lowered within 1 ms counts)."""
        bit4 = bool(value & _CW_HOMING_OPERATION_START)
        if bit4 and not self.controlword_bit4:
            self._start_latched = True
        self.controlword_bit4 = bit4

    def shift(self, delta_rad: float) -> None:
        """The drive redefined the position frame by ``delta_rad``: move every stored position with it."""
        self.demand_position += delta_rad
        self._edge_rad += delta_rad
        if self.home_reached_rad is not None:
            self.home_reached_rad += delta_rad

    @property
    def attained(self) -> bool:
        return self._phase is _Phase.DONE

    @property
    def status_bits(self) -> int:
        """Statusword bits 10, 12, 13 (CiA 402 homing table)."""
        at_rest = self.demand_velocity == 0.0 and self._target_velocity == 0.0
        phase = self._phase
        if phase is _Phase.DONE:
            return int(_SW_HOMING_ATTAINED | _SW_TARGET_REACHED)
        if phase is _Phase.ERROR:
            return int(_SW_HOMING_ERROR | (_SW_TARGET_REACHED if at_rest else 0))
        if phase is _Phase.IDLE:
            return int(_SW_TARGET_REACHED) if at_rest else 0
        return 0

    # -- the sample -------------------------------------------------------------------------

    def step(
        self,
        controlword: int,
        position_rad: float,
        inputs: int,
        index_rad: float | None,
        current_demand_a: float,
        params: HomingParameters,
    ) -> None:
        """One 1 kHz sample.

        Parameters
        ----------
        controlword : int
            0x6040 as last written (bit 4 start / held, bit 8 halt).
        position_rad : float
            The actual position sampled now.
        inputs : int
            0x2071:01 functionality bits now (negative limit, positive limit, home switch).
        index_rad : float or None
            Position of an index pulse the shaft passed since the last sample (the latched count), if any.
        current_demand_a : float
            The position regulator's current demand of the last sample.
        params : HomingParameters
            The homing objects now.
        """
        self.home_reached_rad = None
        self.reset_regulator = False
        start, self._start_latched = self._start_latched, False
        bit4 = bool(controlword & _CW_HOMING_OPERATION_START)
        halt = bool(controlword & _CW_HALT)
        acceleration = params.acceleration_rad_s2
        phase = self._phase
        moving = phase in (_Phase.SEARCH, _Phase.APPROACH, _Phase.INDEX, _Phase.OFFSET)
        if start and not halt:
            self._begin(position_rad, inputs, params)
            phase = self._phase
            if phase is _Phase.DONE:
                return
        elif moving and (halt or not bit4):
            # Halt or bit 4 back to 0: interrupted, brake with the homing acceleration.
            self._phase = phase = _Phase.IDLE
            self._trajectory = None
            self._target_velocity = 0.0
            moving = False

        if phase is _Phase.OFFSET:
            self._offset_step()
            return
        if phase in (_Phase.SEARCH, _Phase.APPROACH, _Phase.INDEX):
            self._search_step(position_rad, inputs, index_rad, current_demand_a, params)
        if self._phase is _Phase.OFFSET:
            self._offset_step()
            return
        self._ramp(acceleration)

    def _begin(self, position_rad: float, inputs: int, params: HomingParameters) -> None:
        kind, direction, with_index = _METHODS.get(params.method, (_Kind.NONE, 1, False))
        self._kind, self._direction, self._with_index = kind, direction, with_index
        self._approach = -direction
        self._reversed = False
        self._seen_active = False
        self.error = False
        if kind is _Kind.NONE:
            self._phase = _Phase.IDLE
            return
        if kind is _Kind.ACTUAL:
            # No motion: the actual position is the home position (the demand moves there too).
            self._edge_rad = self.demand_position = position_rad
            self.demand_velocity = self.demand_acceleration = self._target_velocity = 0.0
            self._phase = _Phase.DONE
            self.home_reached_rad = position_rad
            return
        if kind is _Kind.INDEX:
            self._approach = direction
            self._enter_slow(_Phase.INDEX, direction, params)
            return
        if kind is _Kind.HOME and inputs & HOME_SWITCH_BIT:
            self._enter_slow(_Phase.APPROACH, self._approach, params)
            return
        if kind is _Kind.LIMIT and inputs & self._limit_bit(direction):
            self._enter_slow(_Phase.APPROACH, self._approach, params)
            return
        self._phase = _Phase.SEARCH
        self._target_velocity = direction * params.fast_rad_s

    @staticmethod
    def _limit_bit(direction: int) -> int:
        return POSITIVE_LIMIT_BIT if direction > 0 else NEGATIVE_LIMIT_BIT

    def _enter_slow(self, phase: _Phase, direction: int, params: HomingParameters) -> None:
        self._phase = phase
        self._target_velocity = direction * params.slow_rad_s

    def _fail(self) -> None:
        self._phase = _Phase.ERROR
        self._target_velocity = 0.0
        self.error = True

    def _search_step(
        self, position_rad: float, inputs: int, index_rad: float | None, current_a: float, params: HomingParameters
    ) -> None:
        phase = self._phase
        kind = self._kind
        travel = 1 if self.demand_velocity > 0.0 else -1 if self.demand_velocity < 0.0 else 0
        # The commanded direction: a limit switch counts only ahead of it (braking after a reversal may
        # still carry the shaft into the switch just left).
        heading = 1 if self._target_velocity > 0.0 else -1 if self._target_velocity < 0.0 else 0
        if phase is _Phase.SEARCH:
            if kind is _Kind.HOME:
                if inputs & HOME_SWITCH_BIT:
                    self._enter_slow(_Phase.APPROACH, self._approach, params)
                elif heading and inputs & self._limit_bit(heading):
                    if self._reversed:
                        self._fail()
                        return
                    self._reversed = True
                    self._target_velocity = -heading * params.fast_rad_s
            elif kind is _Kind.LIMIT:
                if inputs & self._limit_bit(self._direction):
                    self._enter_slow(_Phase.APPROACH, self._approach, params)
                elif heading and inputs & self._limit_bit(heading):
                    self._fail()
            elif kind is _Kind.CURRENT:
                if abs(current_a) >= params.current_threshold_a:
                    # The hard stop: the demand stops where the shaft stands.
                    self._edge_rad = position_rad
                    self.demand_position = position_rad
                    self.demand_velocity = 0.0
                    self.demand_acceleration = 0.0
                    self.reset_regulator = True
                    if self._with_index:
                        self._enter_slow(_Phase.INDEX, self._approach, params)
                    else:
                        self._start_offset(self._edge_rad, params)
                elif heading and inputs & self._limit_bit(heading):
                    self._fail()
            return
        # Slow phases: only count an edge while really moving in the approach direction.
        toward = travel == self._approach
        if heading and inputs & self._limit_bit(heading) and not (kind is _Kind.LIMIT and phase is _Phase.APPROACH):
            self._fail()
            return
        if phase is _Phase.APPROACH:
            # The edge is the switch going from active to inactive while moving in the approach direction at
            # the zero-search speed. Braking from the search may overrun the switch (it is then met again on
            # the way back), or carry the shaft out of it still too fast: then it turns back into the switch
            # and leaves it again slowly.
            bit = HOME_SWITCH_BIT if kind is _Kind.HOME else self._limit_bit(self._direction)
            if inputs & bit:
                self._seen_active = True
                if heading != self._approach:
                    self._target_velocity = self._approach * params.slow_rad_s
                return
            if not toward:
                self._seen_active = False  # left the switch on the far side: it must be met again
                return
            if not self._seen_active:
                return
            if abs(self.demand_velocity) > params.slow_rad_s * (1.0 + 1e-9):
                self._seen_active = False
                self._target_velocity = -self._approach * params.slow_rad_s
                return
            self._edge_rad = position_rad
            if self._with_index:
                self._phase = _Phase.INDEX
            else:
                self._start_offset(position_rad, params)
            return
        if phase is _Phase.INDEX and toward and index_rad is not None:
            self._edge_rad = index_rad
            self._start_offset(index_rad, params)

    def _start_offset(self, edge_rad: float, params: HomingParameters) -> None:
        self._edge_rad = edge_rad
        self._phase = _Phase.OFFSET
        self._target_velocity = 0.0
        self._trajectory = Trajectory.point_to_point(
            self.demand_position,
            self.demand_velocity,
            edge_rad + params.offset_rad,
            max(params.fast_rad_s, 1e-9),
            params.acceleration_rad_s2,
            params.acceleration_rad_s2,
            ProfileShape.TRAPEZOIDAL,
        )
        self._t_s = 0.0

    def _offset_step(self) -> None:
        trajectory = self._trajectory
        assert trajectory is not None
        self._t_s += self._period_s
        previous = self.demand_velocity
        self.demand_position, self.demand_velocity, self.demand_acceleration = trajectory.sample(self._t_s)
        if trajectory.finished(self._t_s):
            self.demand_velocity = 0.0
            self.demand_acceleration = (0.0 - previous) / self._period_s if previous else 0.0
            self._phase = _Phase.DONE
            self._trajectory = None
            self.home_reached_rad = self.demand_position

    def _ramp(self, acceleration: float) -> None:
        """Velocity demand towards the target velocity at ``acceleration``; position by the trapezoid rule."""
        step = acceleration * self._period_s
        v0 = self.demand_velocity
        dv = self._target_velocity - v0
        v1 = self._target_velocity if abs(dv) <= step else v0 + math.copysign(step, dv)
        self.demand_velocity = v1
        self.demand_acceleration = (v1 - v0) / self._period_s
        self.demand_position += 0.5 * (v0 + v1) * self._period_s
