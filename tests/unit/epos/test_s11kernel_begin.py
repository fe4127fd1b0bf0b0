"""``EposDrive.begin_quiet_ticks`` writes out ``_current_demand`` and ``_passes_whole_ms`` (with the supply window
of ``_supply_code`` on the supply it read): its grant past a whole millisecond (``through_ms``) and the demand it
puts in the row are what those methods say, in each state that decides them."""

from __future__ import annotations

import numpy as np
import pytest

from epos import EposDrive
from epos.drive import QUIET_FIELDS, QUIET_LAYOUT
from hil.host.lockstep import LockstepNetwork
from hil.scheduler import Scheduler

_DEMAND = QUIET_LAYOUT.index("demand_a")
_CURRENT_MODE = QUIET_LAYOUT.index("current_mode")


def _drive() -> tuple[EposDrive, LockstepNetwork]:
    drive = EposDrive(1)
    drive.attach_shaft(0.25, 0.0)
    network = LockstepNetwork(Scheduler([drive]))
    network.run_for(300)
    return drive, network


@pytest.mark.parametrize("case", ["as booted", "supply below its window", "supply above it", "limit switch",
                                  "inputs", "regulator demand"])  # fmt: skip
def test_the_grant_past_a_whole_millisecond_and_the_demand_are_the_methods(case: str) -> None:
    drive, network = _drive()
    if case == "supply below its window":
        drive.power_stage.set_supply_voltage(8.0)  # reported at the next whole millisecond: not passed
    elif case == "supply above it":
        drive.power_stage.set_supply_voltage(drive.config.overvoltage_v + 1.0)
    elif case == "limit switch":
        drive._limit_switch_latched = True
    elif case == "inputs":
        drive._inputs = object()  # type: ignore[assignment]
    elif case == "regulator demand":
        drive.regulator_demand_a = 0.375
    now = drive.next_deadline_us()
    assert now is not None and now % 1000 != 0
    to_ms = -now % 1000 // 100 + 1
    state = drive.state_machine.state
    demand_a, current_mode = drive._current_demand(state)
    powered = drive.power_stage.enabled
    passes = drive._passes_whole_ms(powered, current_mode)
    row = np.zeros(QUIET_FIELDS)
    granted = drive.begin_quiet_ticks(now, 15, row, through_ms=True)
    assert granted >= to_ms
    assert (granted > to_ms) is passes
    assert passes is (case in ("as booted", "regulator demand"))
    assert row[_DEMAND] == demand_a and np.float64(row[_DEMAND]).tobytes() == np.float64(demand_a).tobytes()
    assert row[_CURRENT_MODE] == (1.0 if current_mode else 0.0)
    # without through_ms the stretch ends at the millisecond whatever the state
    drive._quiet_pass_us = None
    assert drive.begin_quiet_ticks(now, 15, row) == to_ms
    network.disconnect()
