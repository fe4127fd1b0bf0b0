"""Motion profiles of the profile modes and of the quick stop: trapezoidal and sin^2 ramps (OD 0x6086).

A `Trajectory` is a short sequence of segments, each a velocity ramp or a cruise, planned once
from the state the drive is in (position, velocity) and then sampled at the 1 kHz regulator
rate. The planner is the same for both ramp shapes: a sin^2 ramp from v0 to v1 whose peak
acceleration is ``a`` lasts ``pi |v1 - v0| / (2 a)`` and covers ``(v0 + v1) / 2`` times its
duration, exactly as a linear ramp with the *effective* acceleration ``2 a / pi`` does. So a
plan made with effective accelerations has the same phase durations and distances for either
shape; only the evaluation inside a ramp differs.

Units are the caller's (the drive uses rad, rad/s and rad/s^2); times are seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

__all__ = ["ProfileShape", "Trajectory", "effective_acceleration", "ramp_duration_s"]

_HALF_PI = 0.5 * math.pi
# Relative slack when deciding that a move needs a stop and a reversal: a replan on the
# deceleration ramp meets "stopping distance == remaining distance" up to float rounding.
_STOP_DISTANCE_SLACK = 1e-9


class ProfileShape(IntEnum):
    """Motion profile type, OD 0x6086."""

    TRAPEZOIDAL = 0
    """Linear ramps (constant acceleration)."""
    SINUSOIDAL = 1
    """sin^2 ramps: v = v0 + (v1 - v0) sin^2(pi t / (2 T)), jerk-limited; peak acceleration = the profile value."""


def effective_acceleration(acceleration: float, shape: ProfileShape) -> float:
    """The mean acceleration of a ramp whose peak acceleration is ``acceleration``.

    Parameters
    ----------
    acceleration : float
        Profile acceleration (0x6083 / 0x6084 / 0x6085 in SI), > 0.
    shape : ProfileShape
        Ramp shape.

    Returns
    -------
    float
        ``acceleration`` for linear ramps, ``2 acceleration / pi`` for sin^2 ramps.

    Notes
    -----
    EPOS2-UNCONFIRMED: that in a sin^2 profile 0x6083 / 0x6084 are the *peak* accelerations (so a
    sin^2 ramp takes pi/2 times as long as a linear one) is assumed; maxon names the profile but the
    sources found do not say which acceleration the objects then mean.
    """
    return acceleration if shape is ProfileShape.TRAPEZOIDAL else acceleration / _HALF_PI


def ramp_duration_s(delta_velocity: float, acceleration: float, shape: ProfileShape) -> float:
    """Duration of a ramp changing the velocity by ``delta_velocity`` with peak ``acceleration``."""
    return abs(delta_velocity) / effective_acceleration(acceleration, shape)


@dataclass(frozen=True, slots=True)
class _Segment:
    """A ramp from v0 to v1 (or a cruise, v0 == v1) starting at ``start_s`` in position ``p0``."""

    start_s: float
    duration_s: float
    p0: float
    v0: float
    v1: float
    sin2: bool

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    @property
    def p1(self) -> float:
        return self.p0 + 0.5 * (self.v0 + self.v1) * self.duration_s

    def sample(self, tau_s: float) -> tuple[float, float, float]:
        v0, dv, duration = self.v0, self.v1 - self.v0, self.duration_s
        if dv == 0.0:
            return self.p0 + v0 * tau_s, v0, 0.0
        if self.sin2:
            phase = math.pi * tau_s / duration
            position = self.p0 + v0 * tau_s + 0.5 * dv * (tau_s - duration / math.pi * math.sin(phase))
            velocity = v0 + 0.5 * dv * (1.0 - math.cos(phase))
            acceleration = dv * _HALF_PI / duration * math.sin(phase)
            return position, velocity, acceleration
        position = self.p0 + v0 * tau_s + 0.5 * dv * tau_s * tau_s / duration
        return position, v0 + dv * tau_s / duration, dv / duration


class Trajectory:
    """A planned motion: segments, then a constant final velocity forever (0 for a positioning move).

    Build it with one of the class methods. `sample` gives position, velocity and acceleration
    at a time since the start of the plan.

    Parameters
    ----------
    segments : list of _Segment
        Contiguous segments starting at t = 0 (internal; use the class methods).
    start_position : float
        Position at t = 0 (used when there are no segments).
    final_position : float or None
        Exact end position of a positioning move (returned from `duration_s` on, to avoid
        the float residue of summing segments), or None for a velocity ramp.
    final_velocity : float
        Velocity after the last segment.
    """

    __slots__ = ("_segments", "_start_position", "final_position", "final_velocity", "duration_s", "_cursor")

    def __init__(
        self,
        segments: list[_Segment],
        start_position: float,
        final_position: float | None,
        final_velocity: float,
    ) -> None:
        self._segments = tuple(s for s in segments if s.duration_s > 0.0)
        self._start_position = start_position
        self.final_position = final_position
        self.final_velocity = final_velocity
        self.duration_s = self._segments[-1].end_s if self._segments else 0.0
        self._cursor = 0

    # -- construction ----------------------------------------------------------------------

    @classmethod
    def hold(cls, position: float) -> Trajectory:
        """Stand still at ``position``."""
        return cls([], position, position, 0.0)

    @classmethod
    def stop(cls, position: float, velocity: float, deceleration: float, shape: ProfileShape) -> Trajectory:
        """Decelerate from ``velocity`` to rest with ``deceleration`` (halt, quick stop)."""
        duration = ramp_duration_s(velocity, deceleration, shape)
        segment = _Segment(0.0, duration, position, velocity, 0.0, shape is ProfileShape.SINUSOIDAL)
        return cls([segment], position, segment.p1, 0.0)

    @classmethod
    def velocity_change(
        cls,
        velocity: float,
        target_velocity: float,
        acceleration: float,
        deceleration: float,
        shape: ProfileShape,
        position: float = 0.0,
    ) -> Trajectory:
        """Ramp from ``velocity`` to ``target_velocity``, then keep it (profile velocity mode).

        Speeding up (|v| rising, same sign) uses ``acceleration``, slowing down ``deceleration``;
        a change of sign slows down to 0 first, then speeds up.
        """
        sin2 = shape is ProfileShape.SINUSOIDAL
        segments: list[_Segment] = []
        t, p, v = 0.0, position, velocity
        if v * target_velocity < 0.0:
            first = _Segment(t, ramp_duration_s(v, deceleration, shape), p, v, 0.0, sin2)
            segments.append(first)
            t, p, v = first.end_s, first.p1, 0.0
        rate = acceleration if abs(target_velocity) >= abs(v) else deceleration
        segments.append(_Segment(t, ramp_duration_s(target_velocity - v, rate, shape), p, v, target_velocity, sin2))
        return cls(segments, position, None, target_velocity)

    @classmethod
    def point_to_point(
        cls,
        position: float,
        velocity: float,
        target: float,
        max_velocity: float,
        acceleration: float,
        deceleration: float,
        shape: ProfileShape,
    ) -> Trajectory:
        """Move from (``position``, ``velocity``) to rest at ``target`` (profile position mode).

        Parameters
        ----------
        position, velocity : float
            Current demand state (the move may start while moving: change set immediately).
        target : float
            End position.
        max_velocity : float
            Profile velocity (already limited by 0x607F), > 0.
        acceleration, deceleration : float
            Profile acceleration and deceleration (peak values for sin^2), > 0.
        shape : ProfileShape
            Ramp shape.

        Notes
        -----
        Along the direction of the move (u0: initial speed towards the target, D: distance):
        if the drive moves away, or cannot stop within D (u0^2 / (2 d) > D), it first ramps to rest
        and plans again from there. Otherwise it ramps to the peak speed
        ``vp = min(v_max, sqrt((D + u0^2 / (2 a)) / (1 / (2 a) + 1 / (2 d))))`` (triangle when the
        square root is the smaller), cruises, and ramps down to rest at the target; if u0 exceeds
        v_max it first ramps down to v_max with d. a and d are effective accelerations
        (`effective_acceleration`).
        """
        sin2 = shape is ProfileShape.SINUSOIDAL
        a = effective_acceleration(acceleration, shape)
        d = effective_acceleration(deceleration, shape)
        segments: list[_Segment] = []
        t, p, v = 0.0, position, velocity

        distance = target - p
        direction = 1.0 if distance > 0.0 else -1.0 if distance < 0.0 else (1.0 if v >= 0.0 else -1.0)
        u0 = direction * v
        remaining = abs(distance)
        if u0 < 0.0 or u0 * u0 / (2.0 * d) > remaining * (1.0 + _STOP_DISTANCE_SLACK) + 1e-12:
            first = _Segment(t, abs(v) / d, p, v, 0.0, sin2)
            segments.append(first)
            t, p, v = first.end_s, first.p1, 0.0
            distance = target - p
            direction = 1.0 if distance >= 0.0 else -1.0
            u0 = 0.0
            remaining = abs(distance)
        if remaining == 0.0 and u0 == 0.0:
            return cls(segments, position, target, 0.0)

        stop_distance = u0 * u0 / (2.0 * d)
        if stop_distance >= remaining:
            # Exactly on (or, by rounding, a hair past) the deceleration ramp: brake to the target. A hair past
            # means at most the 1e-12 absolute slack above: brake with d then (never harder than the profile
            # allows) and end that hair beyond, where the final sample snaps to the target.
            d_used = u0 * u0 / (2.0 * remaining) if remaining > 0.0 else d
            if d_used > d * (1.0 + _STOP_DISTANCE_SLACK):
                d_used = d
            segments.append(_Segment(t, u0 / d_used, p, v, 0.0, sin2))
            return cls(segments, position, target, 0.0)

        if u0 > max_velocity:
            peak = max_velocity
            first_rate = d
            first_distance = (u0 * u0 - peak * peak) / (2.0 * d)
        else:
            peak = math.sqrt((remaining + u0 * u0 / (2.0 * a)) / (1.0 / (2.0 * a) + 1.0 / (2.0 * d)))
            peak = min(peak, max_velocity)
            first_rate = a
            first_distance = (peak * peak - u0 * u0) / (2.0 * a)
        last_distance = peak * peak / (2.0 * d)
        cruise_distance = max(0.0, remaining - first_distance - last_distance)

        ramp = _Segment(t, abs(peak - u0) / first_rate, p, v, direction * peak, sin2)
        segments.append(ramp)
        t, p = ramp.end_s, ramp.p1
        if cruise_distance > 0.0:
            cruise = _Segment(t, cruise_distance / peak, p, direction * peak, direction * peak, False)
            segments.append(cruise)
            t, p = cruise.end_s, cruise.p1
        segments.append(_Segment(t, peak / d, p, direction * peak, 0.0, sin2))
        return cls(segments, position, target, 0.0)

    # -- evaluation ------------------------------------------------------------------------

    @property
    def peak_speed(self) -> float:
        """Largest |velocity| of the plan."""
        speeds = [abs(self.final_velocity)]
        for segment in self._segments:
            speeds += [abs(segment.v0), abs(segment.v1)]
        return max(speeds)

    def finished(self, t_s: float) -> bool:
        """Whether the last segment has ended at ``t_s``."""
        return t_s >= self.duration_s

    def sample(self, t_s: float) -> tuple[float, float, float]:
        """Position, velocity and acceleration at ``t_s`` seconds after the start (t_s >= 0)."""
        segments = self._segments
        if t_s >= self.duration_s:
            if self.final_position is not None:
                return self.final_position, 0.0, 0.0
            if not segments:
                return self._start_position + self.final_velocity * t_s, self.final_velocity, 0.0
            last = segments[-1]
            return last.p1 + self.final_velocity * (t_s - last.end_s), self.final_velocity, 0.0
        index = self._cursor
        if index >= len(segments) or segments[index].start_s > t_s:
            index = 0
        while segments[index].end_s <= t_s:
            index += 1
        self._cursor = index
        segment = segments[index]
        return segment.sample(t_s - segment.start_s)
