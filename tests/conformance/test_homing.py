"""Homing mode (6) driven by python canopen over SDO: every method ends where the switch, index pulse or
hard stop puts it, moved by the home offset 0x607C, and 0x6064 then reads the home position 0x2081.

The switches are digital inputs placed on the shaft by a `SwitchLayout` (quadcounts of the free shaft's
angle, 0 at power-on); the index pulse is at every whole motor turn (raw count a multiple of 2000).
Expected end point, in shaft quadcounts: edge + 0x607C. Tolerances:

- a switch edge is the actual position at the first 1 kHz sample after the shaft crossed it: up to one
  millisecond of the zero-search speed late (100 rpm = 3.33 qc) plus the encoder's one-count truncation;
- an index pulse is latched exactly (0 qc);
- a hard stop is found where the shaft stands against it (the stop's count, truncation 1 qc);
- at rest the position PID holds the demand within one count (quantisation; the integral removes the rest),
  so 0x6064 reads 0x2081 within that count.
"""

from __future__ import annotations

import math

import canopen
import pytest

from epos.drive import DriveConfig
from epos.io import SwitchLayout

from .motion import MotionBench

QC_PER_TURN = 2000
SLOW_RPM = 100
SLOW_QC_PER_MS = SLOW_RPM / 60 * QC_PER_TURN / 1000  # 3.33 qc in one sample at the zero-search speed
HOLD_QC = 1  # position PID at rest: one count
HOME_POSITION = 1234


def _shaft_qc(bench: MotionBench) -> float:
    return bench.drive.motor.angle_rad * QC_PER_TURN / (2 * math.pi)


def _move_to(bench: MotionBench, target_qc: int) -> None:
    """Profile position to ``target_qc``, then back into homing mode (a mode change while enabled)."""
    bench.write(0x6060, 0, 1)
    bench.enable()
    bench.write(0x607A, 0, target_qc)
    bench.write(0x6040, 0, 0x001F)
    bench.run_for(1_000_000)
    bench.write(0x6040, 0, 0x000F)
    bench.write(0x6060, 0, 6)


def _home(bench: MotionBench, method: int, offset_qc: int, *, acceleration_rpm_s: int = 5000,
          timeout_ms: int = 5000) -> int:
    """Set up and run one homing; returns the statusword once homing is attained or has failed."""
    bench.write(0x6098, 0, method)
    bench.write(0x6099, 1, 1000)  # switch search
    bench.write(0x6099, 2, SLOW_RPM)  # zero search
    bench.write(0x609A, 0, acceleration_rpm_s)
    bench.write(0x607C, 0, offset_qc)
    bench.write(0x2081, 0, HOME_POSITION)
    bench.enable()
    store = bench.drive.store
    assert int(store.get(0x6041)) & 0x3400 == 0x0400  # not started: bit 10 only
    bench.write(0x6040, 0, 0x001F)
    for _ in range(timeout_ms // 10):
        bench.run_for(10_000)
        sw = int(store.get(0x6041))
        if sw & 0x3000:
            break
    bench.run_for(500_000)  # settle at home
    return int(bench.node.sdo[0x6041].raw)


def _check_home(bench: MotionBench, statusword: int, expected_qc: float, tolerance_qc: float) -> None:
    # Homing attained + target reached + position referenced (bit 15), Operation Enabled.
    assert statusword & 0xB46F == 0x9427, hex(statusword)
    assert abs(_shaft_qc(bench) - expected_qc) <= tolerance_qc + HOLD_QC, (_shaft_qc(bench), expected_qc)
    actual = bench.node.sdo[0x6064].raw
    assert abs(actual - HOME_POSITION) <= HOLD_QC + 1  # the counter's truncation of the held shaft


def _bench(layout: SwitchLayout | None = None) -> MotionBench:
    return MotionBench(6, config=DriveConfig(switches=layout) if layout else None)


def test_method_35_actual_position_becomes_the_home_position_without_motion() -> None:
    bench = _bench()
    try:
        before = _shaft_qc(bench)
        sw = _home(bench, 35, offset_qc=777)  # the offset plays no part: no motion
        assert sw & 0xB46F == 0x9427
        assert abs(bench.node.sdo[0x6064].raw - HOME_POSITION) <= HOLD_QC
        assert abs(_shaft_qc(bench) - before) <= HOLD_QC
    finally:
        bench.close()


@pytest.mark.parametrize(("method", "index_qc"), [(34, 2000), (33, 0)])
def test_index_methods_end_at_the_next_index_pulse_plus_the_offset(method: int, index_qc: int) -> None:
    bench = _bench()
    try:
        _move_to(bench, 700)  # off the index pulse at raw count 0, where the shaft powers up
        assert abs(_shaft_qc(bench) - 700) <= 2
        sw = _home(bench, method, offset_qc=300)
        _check_home(bench, sw, index_qc + 300, 0.0)
    finally:
        bench.close()


@pytest.mark.parametrize(
    ("method", "layout", "edge_qc"),
    [
        (23, SwitchLayout(home_qc=5000, home_width_qc=3000), 5000),  # lower edge, approached moving down
        (27, SwitchLayout(home_qc=-8000, home_width_qc=3000), -5000),  # upper edge, approached moving up
        (18, SwitchLayout(positive_limit_qc=6000), 6000),
        (17, SwitchLayout(negative_limit_qc=-6000), -6000),
    ],
    ids=["23-home-switch-positive", "27-home-switch-negative", "18-positive-limit", "17-negative-limit"],
)
def test_switch_methods_end_at_the_switch_edge_plus_the_offset(method: int, layout: SwitchLayout, edge_qc: int) -> None:
    bench = _bench(layout)
    try:
        sw = _home(bench, method, offset_qc=-500 if edge_qc > 0 else 500)
        expected = edge_qc + (-500 if edge_qc > 0 else 500)
        # The edge is seen moving away from the switch: at most one zero-search sample late, plus a count.
        _check_home(bench, sw, expected, SLOW_QC_PER_MS + 1)
    finally:
        bench.close()


def test_home_switch_search_reverses_at_a_limit_switch() -> None:
    # Method 23 searches upward, but the cam is below the start: the positive limit switch turns it round.
    layout = SwitchLayout(home_qc=-6000, home_width_qc=2000, negative_limit_qc=-20_000, positive_limit_qc=4000)
    bench = _bench(layout)
    try:
        sw = _home(bench, 23, offset_qc=0)
        _check_home(bench, sw, -6000, SLOW_QC_PER_MS + 1)
        assert bench.bench.frames_from(0x81) == []  # the limit switch is a reference here, not an error
    finally:
        bench.close()


@pytest.mark.parametrize(
    ("method", "layout", "index_qc"),
    [
        # 7: up to the cam's lower edge (5000), then on down to the index pulse at 4000.
        (7, SwitchLayout(home_qc=5000, home_width_qc=3000), 4000),
        # 11: down into the cam [-3000, -1000), up out of it at -1000, on up to the index pulse at 0.
        (11, SwitchLayout(home_qc=-3000, home_width_qc=2000), 0),
        # 2 / 1: to the limit switch, back off it, on to the next index pulse.
        (2, SwitchLayout(positive_limit_qc=5500), 4000),
        (1, SwitchLayout(negative_limit_qc=-5500), -4000),
    ],
    ids=["7", "11", "2", "1"],
)
def test_switch_and_index_methods_end_at_the_index_pulse(method: int, layout: SwitchLayout, index_qc: int) -> None:
    bench = _bench(layout)
    try:
        sw = _home(bench, method, offset_qc=100)
        _check_home(bench, sw, index_qc + 100, 0.0)
    finally:
        bench.close()


@pytest.mark.parametrize(("method", "stop_qc", "offset_qc"), [(-3, 6000, -1000), (-4, -6000, 1000)])
def test_current_threshold_methods_find_the_hard_stop(method: int, stop_qc: int, offset_qc: int) -> None:
    layout = SwitchLayout(positive_stop_qc=6000) if stop_qc > 0 else SwitchLayout(negative_stop_qc=-6000)
    bench = _bench(layout)
    try:
        # Accelerating at 2000 rpm/s takes J a / kt = 0.11 A (more while the PID lags): well below the
        # 1000 mA threshold, which only the stop reaches.
        bench.write(0x2080, 0, 1000)  # current threshold, mA
        sw = _home(bench, method, offset_qc=offset_qc, acceleration_rpm_s=2000)
        # Against the stop the shaft stands at its count (truncated by the encoder: within one count).
        _check_home(bench, sw, stop_qc + offset_qc, 1.0)
    finally:
        bench.close()


def test_current_threshold_with_index_backs_off_to_the_next_index() -> None:
    bench = _bench(SwitchLayout(positive_stop_qc=7000))
    try:
        bench.write(0x2080, 0, 1000)
        sw = _home(bench, -1, offset_qc=0, acceleration_rpm_s=2000)  # up to the stop, then down to the index at 6000
        _check_home(bench, sw, 6000, 0.0)
    finally:
        bench.close()


def test_homing_error_when_both_limit_switches_are_met() -> None:
    # No home switch between the limits: the search turns at the first limit and fails at the second.
    bench = _bench(SwitchLayout(negative_limit_qc=-3000, positive_limit_qc=3000))
    try:
        sw = _home(bench, 23, offset_qc=0)
        assert sw & 0x3400 == 0x2400  # homing error, at rest
        assert sw & 0x006F == 0x0027 and not sw & 0x8000  # still enabled, position not referenced
        assert bench.bench.frames_from(0x81) == []
    finally:
        bench.close()


def test_halt_interrupts_homing() -> None:
    bench = _bench(SwitchLayout(home_qc=50_000))
    try:
        bench.write(0x6098, 0, 23)
        bench.write(0x6099, 1, 1000)
        bench.enable()
        bench.write(0x6040, 0, 0x001F)
        bench.run_for(300_000)
        assert bench.node.sdo[0x6041].raw & 0x3400 == 0  # in progress
        bench.write(0x6040, 0, 0x011F)  # halt
        bench.run_for(500_000)
        assert bench.node.sdo[0x6041].raw & 0xB400 == 0x0400  # interrupted, at rest, not referenced
        assert abs(bench.drive.velocity_meter.rpm) <= 30
    finally:
        bench.close()


def test_homing_method_outside_the_epos2_table_is_refused() -> None:
    bench = _bench()
    try:
        for method in (37, 3, 19, 36):
            with pytest.raises(canopen.SdoAbortedError) as info:
                bench.write(0x6098, 0, method)
            assert info.value.code == 0x06090030
        assert bench.node.sdo[0x6098].raw == 7  # the EDS default is kept
    finally:
        bench.close()
