"""The drive's 10 kHz tick caches what it reads from the store: every kind of change must still reach it.

`EposDrive` re-reads 0x6060, 0x2030, 0x6410:01/02/05 and 0x1005 only when ``ObjectStore.revision`` moved;
these tests change them by each door (checked write, unchecked ``set``, RxPDO, load at reset) and check that
the very next tick uses the new value.
"""

from __future__ import annotations

import pytest

from epos import EposDrive
from epos.cia301.sdo_abort import SdoAbortError
from epos.cia402.words import State402
from epos.frames import CanFrame

TICK_US = 100


def _enabled_current_mode() -> tuple[EposDrive, int]:
    drive = EposDrive(1)
    drive.advance(0)
    store = drive.store
    store.sdo_write(0x6060, 0, (-3 & 0xFF).to_bytes(1, "little"))
    t = TICK_US
    for word in (0x0006, 0x000F):
        store.sdo_write(0x6040, 0, word.to_bytes(2, "little"))
        drive.advance(t)
        t += TICK_US
    t += 3_000
    drive.advance(t)
    assert drive.state_machine.state is State402.OPERATION_ENABLED
    return drive, t + TICK_US


def test_store_revision_moves_with_every_kind_of_change() -> None:
    store = EposDrive(1).store
    seen = [store.revision]

    def moved() -> None:
        assert store.revision != seen[-1]
        seen.append(store.revision)

    store.sdo_write(0x2030, 0, (100).to_bytes(2, "little"))
    moved()
    store.set(0x2030, 0, 200)
    moved()
    store.load({(0x2030, 0): 300})
    moved()
    store.reset_to_defaults([0x2030])
    moved()
    before = store.revision
    with pytest.raises(SdoAbortError):
        store.sdo_write(0x2030, 0, b"\x01")  # refused (too short): nothing changes
    assert store.revision == before


@pytest.mark.parametrize("door", ["sdo", "set"])
def test_current_set_value_change_acts_at_the_next_tick(door: str) -> None:
    drive, t = _enabled_current_mode()
    drive.advance(t)
    assert drive.current_demand_a == 0.0
    if door == "sdo":
        drive.store.sdo_write(0x2030, 0, (250).to_bytes(2, "little", signed=True))
    else:
        drive.store.set(0x2030, 0, 250)
    drive.advance(t + TICK_US)
    assert drive.current_demand_a == pytest.approx(0.25, abs=1e-12)


def test_current_set_value_by_rxpdo_acts_at_the_next_tick() -> None:
    drive, t = _enabled_current_mode()
    store = drive.store
    for index, sub, data in ((0x1600, 0, b"\x00"), (0x1600, 1, (0x20300010).to_bytes(4, "little")), (0x1600, 0, b"\x01")):
        store.sdo_write(index, sub, data)
    drive.receive(CanFrame(0x000, bytes([0x01, 1]), timestamp_us=t))
    drive.advance(t)
    drive.receive(CanFrame(0x201, (-400).to_bytes(2, "little", signed=True), timestamp_us=t + TICK_US))
    drive.advance(t + TICK_US)  # an asynchronous RxPDO is applied at the end of its tick
    drive.advance(t + 2 * TICK_US)
    assert drive.current_demand_a == pytest.approx(-0.4, abs=1e-12)


def test_current_limit_change_acts_at_the_next_tick() -> None:
    drive, t = _enabled_current_mode()
    drive.store.sdo_write(0x2030, 0, (3000).to_bytes(2, "little", signed=True))
    drive.advance(t)
    assert drive.current_demand_a == pytest.approx(3.0)
    drive.store.sdo_write(0x6410, 2, (1500).to_bytes(2, "little"))  # output current limit 1.5 A
    drive.store.sdo_write(0x6410, 1, (1000).to_bytes(2, "little"))  # continuous 1 A (I2t not reached yet)
    drive.advance(t + TICK_US)
    assert drive.current_demand_a == pytest.approx(1.5)


def test_mode_change_outside_operation_enabled_is_seen_by_the_enable() -> None:
    drive, t = _enabled_current_mode()
    drive.store.sdo_write(0x6040, 0, (0x0006).to_bytes(2, "little"))
    drive.advance(t)
    drive.store.set(0x6060, 0, -4)  # diagnostic: not emulated, so enabling is refused
    drive.store.sdo_write(0x6040, 0, (0x000F).to_bytes(2, "little"))
    drive.advance(t + TICK_US)
    assert drive.state_machine.state is State402.SWITCHED_ON
