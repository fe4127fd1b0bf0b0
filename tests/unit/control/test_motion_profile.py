"""Trapezoidal and sin^2 profiles (0x6086) against their closed-form durations, distances and peaks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from epos.control.motion_profile import ProfileShape, Trajectory, effective_acceleration, ramp_duration_s

TRAP, SIN2 = ProfileShape.TRAPEZOIDAL, ProfileShape.SINUSOIDAL
# Float tolerance of positions summed over a handful of segments (values up to ~1e4).
TOL = 1e-9


def _sampled(trajectory: Trajectory, dt: float = 1e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(0.0, trajectory.duration_s + 10 * dt, dt)
    samples = np.array([trajectory.sample(float(x)) for x in t])
    return samples[:, 0], samples[:, 1], samples[:, 2]


def test_trapezoid_duration_peak_and_distance() -> None:
    d, v, a, dec = 100.0, 20.0, 50.0, 25.0
    trajectory = Trajectory.point_to_point(0.0, 0.0, d, v, a, dec, TRAP)
    # t = D/v + v/(2a) + v/(2d) once D >= v^2/(2a) + v^2/(2d) (here 4 + 8 = 12 <= 100).
    assert trajectory.duration_s == pytest.approx(d / v + v / (2 * a) + v / (2 * dec), rel=1e-12)
    assert trajectory.peak_speed == v
    assert trajectory.sample(trajectory.duration_s) == (d, 0.0, 0.0)
    p, w, acc = _sampled(trajectory)
    assert w.max() == pytest.approx(v) and acc.max() == pytest.approx(a) and acc.min() == pytest.approx(-dec)
    assert trajectory.sample(v / a)[0] == pytest.approx(v * v / (2 * a), rel=1e-12)  # end of the ramp


def test_triangle_when_the_move_is_too_short_for_the_profile_velocity() -> None:
    d, v, a, dec = 10.0, 100.0, 50.0, 25.0
    trajectory = Trajectory.point_to_point(0.0, 0.0, d, v, a, dec, TRAP)
    peak = math.sqrt(2 * d * a * dec / (a + dec))  # D = vp^2/(2a) + vp^2/(2d)
    assert trajectory.peak_speed == pytest.approx(peak, rel=1e-12)
    assert trajectory.duration_s == pytest.approx(peak / a + peak / dec, rel=1e-12)


def test_sin2_profile_duration_and_peak_acceleration() -> None:
    d, v, a, dec = 100.0, 20.0, 50.0, 25.0
    trajectory = Trajectory.point_to_point(0.0, 0.0, d, v, a, dec, SIN2)
    # Ramps last pi v / (2 a) and cover v/2 of their duration: t = D/v + pi v/(4a) + pi v/(4d).
    assert trajectory.duration_s == pytest.approx(d / v + math.pi * v / (4 * a) + math.pi * v / (4 * dec), rel=1e-12)
    p, w, acc = _sampled(trajectory, 4e-5)
    assert acc.max() == pytest.approx(a, rel=1e-5) and acc.min() == pytest.approx(-dec, rel=1e-5)
    assert w.max() == pytest.approx(v)
    # sin^2 velocity: halfway through the ramp the speed is v/2 and the acceleration is at its peak.
    half = math.pi * v / (4 * a)
    _, w_half, a_half = trajectory.sample(half)
    assert w_half == pytest.approx(v / 2, rel=1e-12) and a_half == pytest.approx(a, rel=1e-12)
    # Jerk-limited: the acceleration starts from 0.
    assert trajectory.sample(0.0)[2] == 0.0
    assert effective_acceleration(a, SIN2) == pytest.approx(2 * a / math.pi)


def test_move_started_while_moving_towards_the_target_keeps_the_velocity() -> None:
    trajectory = Trajectory.point_to_point(0.0, 10.0, 100.0, 20.0, 50.0, 50.0, TRAP)
    assert trajectory.sample(0.0)[1] == 10.0
    # accelerate 10 -> 20 (0.2 s, 3 units), decelerate 20 -> 0 (0.4 s, 4 units), cruise the rest.
    assert trajectory.duration_s == pytest.approx(0.2 + (100 - 3 - 4) / 20 + 0.4, rel=1e-12)


def test_move_that_cannot_stop_in_time_overshoots_and_comes_back() -> None:
    # At 20 with deceleration 50 the stop takes 4 units; the target is 1 ahead.
    trajectory = Trajectory.point_to_point(0.0, 20.0, 1.0, 20.0, 50.0, 50.0, TRAP)
    p, w, _ = _sampled(trajectory)
    assert p.max() == pytest.approx(4.0, rel=1e-9)
    assert w.min() < 0.0 and trajectory.sample(trajectory.duration_s)[0] == 1.0


def test_move_starting_away_from_the_target_stops_first() -> None:
    trajectory = Trajectory.point_to_point(0.0, -10.0, 50.0, 20.0, 50.0, 50.0, TRAP)
    p, w, _ = _sampled(trajectory)
    assert p.min() == pytest.approx(-1.0, rel=1e-9)  # 10^2 / (2 * 50)
    assert trajectory.sample(trajectory.duration_s)[0] == 50.0


def test_starting_above_the_profile_velocity_ramps_down_to_it() -> None:
    trajectory = Trajectory.point_to_point(0.0, 30.0, 200.0, 20.0, 50.0, 25.0, TRAP)
    _, w, acc = _sampled(trajectory)
    assert acc.max() <= 0.0 + 1e-12 and acc.min() == pytest.approx(-25.0)
    assert trajectory.sample(10 / 25 + 0.01)[1] == 20.0


def test_stop_ramp_duration_and_distance() -> None:
    for shape in (TRAP, SIN2):
        trajectory = Trajectory.stop(5.0, -12.0, 30.0, shape)
        assert trajectory.duration_s == pytest.approx(ramp_duration_s(12.0, 30.0, shape))
        expected = 5.0 - 144.0 / (2 * effective_acceleration(30.0, shape))
        assert trajectory.sample(trajectory.duration_s)[0] == pytest.approx(expected, rel=1e-12)


def test_velocity_change_through_zero_decelerates_then_accelerates() -> None:
    trajectory = Trajectory.velocity_change(10.0, -20.0, 100.0, 50.0, TRAP)
    assert trajectory.duration_s == pytest.approx(10.0 / 50.0 + 20.0 / 100.0)
    assert trajectory.sample(0.1)[2] == -50.0 and trajectory.sample(0.3)[2] == -100.0
    assert trajectory.sample(5.0)[1:] == (-20.0, 0.0)


def test_hold_stays_put() -> None:
    assert Trajectory.hold(3.0).sample(12.0) == (3.0, 0.0, 0.0)


@settings(max_examples=150, deadline=None)
# Found by hypothesis: a start a hair from the target with a tiny speed once asked 1e41 of deceleration.
@example(start=-2.0987439469289097e-67, velocity=2.1571701965187951e-13, target=0.0, max_velocity=1.0,
         acceleration=1.0, deceleration=1.0, sin2=False)
@given(
    start=st.floats(-100, 100),
    velocity=st.floats(-30, 30),
    target=st.floats(-100, 100),
    max_velocity=st.floats(0.5, 40),
    acceleration=st.floats(1, 200),
    deceleration=st.floats(1, 200),
    sin2=st.booleans(),
)
def test_point_to_point_always_ends_at_rest_on_target_within_limits(
    start: float, velocity: float, target: float, max_velocity: float, acceleration: float, deceleration: float,
    sin2: bool,
) -> None:
    shape = SIN2 if sin2 else TRAP
    trajectory = Trajectory.point_to_point(start, velocity, target, max_velocity, acceleration, deceleration, shape)
    assert trajectory.sample(trajectory.duration_s) == (target, 0.0, 0.0)
    dt = max(trajectory.duration_s, 1e-3) / 2000
    p, w, acc = _sampled(trajectory, dt)
    assert p[0] == pytest.approx(start, abs=TOL) and w[0] == pytest.approx(velocity, abs=TOL)
    # Never faster than the larger of the start speed and the profile velocity, never harder than the
    # larger acceleration (peak values for sin^2).
    assert np.abs(w).max() <= max(abs(velocity), max_velocity) * (1 + 1e-9) + TOL
    assert np.abs(acc).max() <= max(acceleration, deceleration) * (1 + 1e-6)
    # Continuous: position and velocity steps between samples stay within what the limits allow.
    assert np.abs(np.diff(w)).max() <= max(acceleration, deceleration) * dt * (1 + 1e-6) + TOL
    assert trajectory.peak_speed >= np.abs(w).max() - TOL
    assert np.abs(np.diff(p)).max() <= (trajectory.peak_speed + TOL) * dt * (1 + 1e-6) + TOL
    assert abs(p[-1] - target) <= 1e-7 * max(1.0, abs(target))
