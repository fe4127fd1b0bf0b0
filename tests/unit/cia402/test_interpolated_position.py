"""InterpolatedPositionMode (epos/cia402/interpolated_position.py) without the drive: record decoding, the
Hermite segment at and between its knots, buffer limits and error bits."""

from __future__ import annotations

import dataclasses
import math

import pytest

from epos.cia402.interpolated_position import BUFFER_SIZE, BufferStatus, InterpolatedPositionMode, IpmLimits, decode_record

LIMITS = IpmLimits(
    warning_velocity=math.inf, max_velocity=math.inf, warning_acceleration=math.inf, max_acceleration=math.inf,
    deceleration=100.0, underflow_warning=4, overflow_warning=60,
)


def test_decode_record_signs_of_each_field() -> None:
    value = (-5 & 0xFFFFFFFF) | ((-600 & 0xFFFFFF) << 32) | (200 << 56)
    assert decode_record(value) == (-5, -600, 200)
    assert decode_record((0x7FFFFFFF) | (0x7FFFFF << 32) | (255 << 56)) == (2**31 - 1, 2**23 - 1, 255)


def test_segment_matches_the_hermite_polynomial() -> None:
    ipm = InterpolatedPositionMode()
    ipm.reset(0.0)
    ipm.buffer_clear(1)
    ipm.push(0.0, 0.0, 10)
    ipm.push(1.0, 2.0, 10)
    ipm.push(3.0, 0.0, 0)
    ipm.controlword_written(0x001F)
    samples = []
    for _ in range(25):
        ipm.step(0x001F, LIMITS)
        samples.append((ipm.demand_position, ipm.demand_velocity, ipm.demand_acceleration))
    assert samples[0][0] == 0.0 and samples[10][0] == pytest.approx(1.0) and samples[20][0] == 3.0
    # Segment 0 at s = 0.5: p = h01 p1 + h11 T v1 = 0.5 - 0.125 * 0.01 * 2; v = (1.5 p1 - 0.25 T v1) / T.
    p, v, a = samples[5]
    assert p == pytest.approx(0.5 - 0.125 * 0.02)
    assert v == pytest.approx((1.5 * 1.0 - 0.25 * 0.02) / 0.01)
    # a = ((12 s - 6)(p0 - p1) + (6 s - 4) T v0 + (6 s - 2) T v1) / T^2 = (0 + 0 + 1 * 0.02) / 1e-4.
    assert a == pytest.approx(200.0)
    assert not ipm.active and ipm.ended and ipm.status_bits == 0x0400


def test_buffer_needs_enabling_overflows_at_64_and_clears() -> None:
    ipm = InterpolatedPositionMode()
    assert ipm.push(0.0, 0.0, 1) is False and ipm.used == 0  # disabled: dropped
    ipm.buffer_clear(1)
    for n in range(BUFFER_SIZE):
        assert ipm.push(float(n), 0.0, 1) is False
    assert ipm.free == 0 and ipm.buffer_status(4, 60) & BufferStatus.OVERFLOW_WARNING
    assert ipm.push(99.0, 0.0, 1) is True
    assert ipm.buffer_status(4, 60) & BufferStatus.OVERFLOW_ERROR and ipm.used == BUFFER_SIZE
    ipm.buffer_clear(0)
    assert ipm.used == 0 and ipm.buffer_status(4, 60) == 0


def test_underflow_and_velocity_errors() -> None:
    ipm = InterpolatedPositionMode()
    ipm.reset(0.0)
    ipm.buffer_clear(1)
    ipm.push(0.0, 0.0, 2)
    ipm.push(1.0, 0.0, 2)  # its segment's end point never comes
    ipm.controlword_written(0x001F)
    errors = [ipm.step(0x001F, LIMITS) for _ in range(4)]
    assert errors == [False, False, True, False]
    assert ipm.buffer_status(0, 64) & BufferStatus.ERRORS == BufferStatus.UNDERFLOW_ERROR and not ipm.active
    ipm.buffer_clear(0)
    ipm.reset(0.0)
    ipm.buffer_clear(1)
    ipm.push(0.0, 10.0, 5)
    ipm.push(1.0, 10.0, 0)
    ipm.controlword_written(0x000F)
    ipm.controlword_written(0x001F)
    slow = dataclasses.replace(LIMITS, max_velocity=5.0)  # the record asks 10 rad/s
    assert ipm.step(0x001F, slow) is True
    assert ipm.buffer_status(0, 64) & BufferStatus.ERRORS == BufferStatus.VELOCITY_ERROR
