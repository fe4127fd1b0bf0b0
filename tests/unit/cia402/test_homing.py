"""HomingMode (epos/cia402/homing.py) and the switch layout (epos/io.py), without the drive around them.

The mode is stepped by hand at 1 kHz with a shaft that follows the demand exactly, so every edge it finds
is a closed-form position; the drive-level runs are in tests/conformance/test_homing.py.
"""

from __future__ import annotations

import math

import pytest

from epos.cia402.homing import HOMING_METHODS, HomingMode, HomingParameters
from epos.errors import ConfigError
from epos.io import HOME_SWITCH_BIT, NEGATIVE_LIMIT_BIT, POSITIVE_LIMIT_BIT, DigitalInputs, SwitchLayout

RAD_PER_QC = 2 * math.pi / 2000
START = 0x001F
RUN = 0x001F


def _params(method: int, offset_qc: int = 0) -> HomingParameters:
    # 60 rpm fast, 6 rpm slow (0.2 qc per ms), 600 rpm/s: small numbers keep every ramp a few samples long.
    return HomingParameters(method, 2 * math.pi, 0.2 * math.pi, 20 * math.pi, offset_qc * RAD_PER_QC, 0.5)


def _run(mode: HomingMode, params: HomingParameters, inputs_at, samples: int = 20_000,
         current_at=lambda p: 0.0) -> list[int]:
    """Step with an ideal shaft (actual = demand); returns the status bits at each sample."""
    status = []
    mode.controlword_written(0x000F)
    mode.controlword_written(START)
    for _ in range(samples):
        position = mode.demand_position
        mode.step(RUN, position, inputs_at(position), None, current_at(position), params)
        status.append(mode.status_bits)
        if mode.attained or mode.error:
            break
    return status


def test_methods_are_the_reference_table() -> None:
    assert HOMING_METHODS == frozenset({35, 34, 33, 27, 23, 18, 17, 11, 7, 2, 1, 0, -1, -2, -3, -4})


def test_not_started_is_target_reached_and_method_35_is_immediate() -> None:
    mode = HomingMode()
    mode.reset(1.0)
    assert mode.status_bits == 0x0400
    mode.controlword_written(START)
    mode.step(RUN, 1.25, 0, None, 0.0, _params(35))
    assert mode.attained and mode.status_bits == 0x1400
    assert mode.home_reached_rad == 1.25 and mode.demand_position == 1.25


def test_home_switch_method_23_finds_the_lower_edge_of_the_cam() -> None:
    inputs = DigitalInputs(SwitchLayout(home_qc=300, home_width_qc=400))
    mode = HomingMode()
    mode.reset(0.0)
    status = _run(mode, _params(23, offset_qc=-50), inputs.bits)
    assert status[0] == 0 and mode.attained
    # The ideal shaft leaves the cam at 300 qc moving down at 0.2 qc per sample: the edge is the first
    # sample below 300 qc, so the end point is within 0.2 qc of 300 - 50.
    assert -0.2 <= mode.demand_position / RAD_PER_QC - 250 <= 0.0


def test_method_27_finds_the_upper_edge_and_23_fails_between_two_limits() -> None:
    inputs = DigitalInputs(SwitchLayout(home_qc=-300, home_width_qc=100, negative_limit_qc=-500, positive_limit_qc=500))
    mode = HomingMode()
    mode.reset(0.0)
    _run(mode, _params(27), inputs.bits)  # 27 heads down: finds the cam [-300, -200), upper edge -200
    assert mode.attained and abs(mode.demand_position / RAD_PER_QC + 200) <= 0.2
    mode.reset(0.0)
    _run(mode, _params(23), DigitalInputs(SwitchLayout(negative_limit_qc=-500, positive_limit_qc=500)).bits)
    assert mode.error and mode.status_bits & 0x2000


def test_current_threshold_trips_at_the_stop() -> None:
    mode = HomingMode()
    mode.reset(0.0)
    # The "regulator" needs 1 A once the demand is beyond 100 qc (a stop there).
    _run(mode, _params(-3, offset_qc=-20), lambda p: 0, current_at=lambda p: 1.0 if p > 100 * RAD_PER_QC else 0.0)
    assert mode.attained
    assert abs(mode.demand_position / RAD_PER_QC - 80) <= 1.1  # one fast sample (1 qc) past 100, minus 20


def test_halt_interrupts_and_a_new_start_restarts() -> None:
    mode = HomingMode()
    mode.reset(0.0)
    params = _params(34)
    mode.controlword_written(START)
    mode.step(RUN, 0.0, 0, None, 0.0, params)
    assert mode.status_bits == 0  # in progress
    for _ in range(200):
        mode.step(0x011F, mode.demand_position, 0, None, 0.0, params)
    assert mode.status_bits == 0x0400 and not mode.attained  # interrupted, at rest
    mode.controlword_written(0x000F)
    mode.controlword_written(START)
    mode.step(RUN, mode.demand_position, 0, None, 0.0, params)
    mode.step(RUN, mode.demand_position, 0, None, 0.0, params)  # moving up at the zero-search speed now
    index_rad = mode.demand_position  # an index pulse just passed
    mode.step(RUN, mode.demand_position, 0, index_rad, 0.0, params)
    for _ in range(100):  # the offset move (0): brake and come back to the pulse
        if mode.attained:
            break
        assert mode.status_bits == 0
        mode.step(RUN, mode.demand_position, 0, None, 0.0, params)
    assert mode.attained and mode.home_reached_rad == pytest.approx(index_rad, abs=1e-12)


def test_digital_inputs_and_layout_checks() -> None:
    inputs = DigitalInputs(SwitchLayout(home_qc=100, negative_limit_qc=-50, positive_limit_qc=150))
    assert inputs.bits(0.0) == 0
    assert inputs.bits(-50 * RAD_PER_QC) == NEGATIVE_LIMIT_BIT
    assert inputs.bits(120 * RAD_PER_QC) == HOME_SWITCH_BIT  # no width: active from 100 qc up
    assert inputs.bits(200 * RAD_PER_QC) == HOME_SWITCH_BIT | POSITIVE_LIMIT_BIT
    assert DigitalInputs(SwitchLayout()).bits(1e6) == 0
    for bad in (dict(home_width_qc=10), dict(home_qc=0, home_width_qc=0), dict(negative_limit_qc=5, positive_limit_qc=5),
                dict(negative_stop_qc=1, positive_stop_qc=0), dict(counts_per_turn=0), dict(home_qc=1.5)):
        with pytest.raises(ConfigError, match="SwitchLayout"):
            SwitchLayout(**bad)  # type: ignore[arg-type]
