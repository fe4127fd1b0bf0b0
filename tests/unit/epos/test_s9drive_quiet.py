"""``EposDrive.begin_quiet_ticks`` writes a row's constant columns again exactly when one of their sources changed.

The drive compares what the constants come from, item by item by identity, with what it wrote last (the row object,
the current limits and the I2t decay derived from 0x6410, the current loop's gains, the supply, the load torque...).
Checked here: after each kind of change, the row the drive keeps from call to call holds, bit for bit, what a fresh
row gets (every column written); a change of one source at a time, so that a comparison left out shows.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from epos import DriveConfig, EposDrive
from epos.drive import FREE_QUIET_FIELDS, QUIET_FIELDS

from ..hil.test_free_quiet_ticks import _enabled_free_drive


def _store(index: int, sub: int, value: int) -> Callable[[EposDrive], None]:
    return lambda drive: drive.store.set(index, sub, value)


def _gains(kp: float | None, ki: float | None) -> Callable[[EposDrive], None]:
    def change(drive: EposDrive) -> None:
        controller = drive.current_controller
        old_kp, old_ki_t = controller.sample_gains
        old_ki = old_ki_t / (controller.period_us * 1e-6)
        controller.set_gains(old_kp if kp is None else kp, old_ki if ki is None else ki)

    return change


def _load(value: float) -> Callable[[EposDrive], None]:
    def change(drive: EposDrive) -> None:
        drive.load_torque_nm = value

    return change


def _attribute(owner: Callable[[EposDrive], object], name: str, value: object) -> Callable[[EposDrive], None]:
    """Set one source alone (what the drive's own paths change together with others, so that each shows)."""
    return lambda drive: setattr(owner(drive), name, value)


def _drive_itself(drive: EposDrive) -> EposDrive:
    return drive


_CHANGES = {
    "peak current alone": _attribute(_drive_itself, "_peak_current_a", 2.75),
    "continuous current alone": _attribute(_drive_itself, "_continuous_current_a", 1.25),
    "I2t time constant alone (the decay)": _attribute(_drive_itself, "_thermal_time_constant_s", 4.5),
    "proportional gain alone": _attribute(lambda drive: drive.current_controller, "_kp_v_per_a", 1.75),
    "torque constant": _attribute(_drive_itself, "_torque_constant_nm_a", 0.05),
    "over-current trip": _attribute(_drive_itself, "_overcurrent_a", 20.0),
    "end stops": _attribute(_drive_itself, "_stops_rad", (-1.0, 1.0)),
    "continuous current 0x6410:01": _store(0x6410, 1, 1500),
    "output current limit 0x6410:02": _store(0x6410, 2, 3500),
    "thermal time constant 0x6410:05": _store(0x6410, 5, 55),
    "proportional gain": _gains(1.25, None),
    "integral gain": _gains(None, 321.0),
    "supply voltage": lambda drive: drive.set_supply_voltage(23.5),
    "load torque": _load(0.004),
    "load torque, the sign of zero": _load(-0.0),
}


@pytest.mark.parametrize("name", list(_CHANGES))
def test_the_kept_row_is_written_again_as_a_fresh_one_after_a_change(name: str) -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    now = drive.next_deadline_us()
    kept = np.zeros(FREE_QUIET_FIELDS)
    assert drive.begin_quiet_ticks(now, 5, kept) > 0
    _CHANGES[name](drive)
    assert drive.begin_quiet_ticks(now, 5, kept) > 0
    fresh = np.zeros(FREE_QUIET_FIELDS)
    assert drive.begin_quiet_ticks(now, 5, fresh) > 0
    assert kept.tobytes() == fresh.tobytes()
    # And without a change, the row of the last call is left as it is (a column scribbled on stays so).
    fresh[1] = 99.0
    assert drive.begin_quiet_ticks(now, 5, fresh) > 0
    assert fresh[1] == 99.0


def test_the_row_object_is_part_of_the_key() -> None:
    drive = EposDrive(2)
    drive.attach_shaft(0.0, 0.0)
    drive.advance(0)
    now = drive.next_deadline_us()
    first, second = memoryview(np.zeros(QUIET_FIELDS)), [0.0] * QUIET_FIELDS
    assert drive.begin_quiet_ticks(now, 5, first) > 0
    assert drive.begin_quiet_ticks(now, 5, second) > 0
    assert list(first) == second
