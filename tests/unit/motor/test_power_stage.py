"""PowerStage: clamp at the supply rails, saturation flag, disabled bridge."""

from __future__ import annotations

import math

import pytest

from epos.errors import ConfigError
from epos.motor.power_stage import PowerStage


def test_power_stage_passes_demands_within_the_rails() -> None:
    stage = PowerStage()
    assert stage.supply_voltage_v == 24.0
    assert stage.enabled
    for demand_v in (0.0, 1.5, -23.999, 23.999):
        assert stage.terminal_voltage(demand_v) == demand_v
        assert not stage.saturated


def test_power_stage_clamps_and_reports_saturation() -> None:
    stage = PowerStage(supply_voltage_v=12.0)
    assert stage.terminal_voltage(30.0) == 12.0
    assert stage.saturated
    assert stage.terminal_voltage(-1e6) == -12.0
    assert stage.saturated
    assert stage.terminal_voltage(12.0) == 12.0  # at the rail: full duty, nothing more available
    assert stage.saturated
    assert stage.terminal_voltage(5.0) == 5.0
    assert not stage.saturated


def test_power_stage_disabled_gives_no_voltage() -> None:
    stage = PowerStage(enabled=False)
    assert stage.terminal_voltage(30.0) == 0.0
    assert not stage.saturated
    stage.enabled = True
    assert stage.terminal_voltage(30.0) == 24.0


@pytest.mark.parametrize("bad", [0.0, -24.0, math.nan, math.inf])
def test_power_stage_rejects_bad_supply(bad: float) -> None:
    with pytest.raises(ConfigError, match="supply_voltage_v"):
        PowerStage(bad)


def test_power_stage_supply_can_change_at_run_time() -> None:
    stage = PowerStage(supply_voltage_v=24.0)
    stage.set_supply_voltage(8.0)  # a sagging supply: the rails follow at once
    assert stage.supply_voltage_v == 8.0
    assert stage.terminal_voltage(20.0) == 8.0 and stage.saturated
    stage.set_supply_voltage(0)  # switched off: allowed, no voltage available
    assert stage.terminal_voltage(-3.0) == 0.0
    for bad in (-0.1, math.nan, math.inf, True, "24"):
        with pytest.raises(ValueError, match="supply voltage"):
            stage.set_supply_voltage(bad)  # type: ignore[arg-type]
    assert stage.supply_voltage_v == 0.0  # a refused value changes nothing
