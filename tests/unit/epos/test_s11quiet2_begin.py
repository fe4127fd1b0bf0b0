"""``EposDrive.begin_quiet_ticks`` with the services' looks written out answers as their own properties would.

The NMT commands waiting, the SDO server's requests or open transfer, the EMCY producer's errors waiting
(``NmtSlave.commands_pending``, ``SdoServer.has_work``, ``EmcyProducer.pending``): a tick with any of them is not quiet.
The state machine's look (``DeviceStateMachine.settled_through``) in Operation Enabled as the machine's own.
The I2t decay and the current loop's gains in the row are those of ``I2tLimiter.decay_for`` and
``PiCurrentController.sample_gains``, also after the time constant changed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from epos import DriveConfig, EposDrive
from epos.drive import FREE_QUIET_FIELDS, QUIET_LAYOUT, TICK_US
from epos.frames import CanFrame

from ..hil.test_free_quiet_ticks import _enabled_free_drive


def _quiet_ticks(drive: EposDrive) -> int:
    return drive.begin_quiet_ticks(drive.next_deadline_us(), 5, np.zeros(FREE_QUIET_FIELDS))


def test_a_quiet_drive_grants_ticks_and_its_services_say_they_have_nothing_to_do() -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    assert not drive.nmt.commands_pending and not drive.sdo.has_work and not drive.emcy.pending
    assert _quiet_ticks(drive) > 0


def test_an_nmt_command_waiting_ends_the_quiet_ticks() -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    drive.nmt.receive(bytes([0x01, drive.node_id]))  # Start, latched
    assert drive.nmt.commands_pending
    assert _quiet_ticks(drive) == 0
    drive.nmt.drop_commands()
    assert _quiet_ticks(drive) > 0


def test_an_sdo_request_waiting_ends_the_quiet_ticks() -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    sdo = drive.sdo
    sdo.receive(CanFrame(sdo.rx_cob_id, bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0])))  # upload 0x1000
    assert sdo.has_work and not sdo.transfer_open
    assert _quiet_ticks(drive) == 0


def test_an_open_sdo_transfer_ends_the_quiet_ticks() -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    sdo = drive.sdo
    sdo.receive(CanFrame(sdo.rx_cob_id, bytes([0x40, 0x08, 0x10, 0x00, 0, 0, 0, 0])))  # upload 0x1008, segmented
    sdo.advance(drive.next_deadline_us())
    assert sdo.transfer_open and not sdo.requests_pending
    assert sdo.has_work
    assert _quiet_ticks(drive) == 0


def test_an_emcy_waiting_ends_the_quiet_ticks() -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    drive.emcy.report(0x1000, 1)
    assert drive.emcy.pending
    assert _quiet_ticks(drive) == 0


def test_the_row_holds_the_decay_and_gains_of_the_limiter_and_controller_methods() -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    decay_at, kp_at, ki_t_at = (QUIET_LAYOUT.index(name) for name in ("i2t_decay", "kp", "ki_t"))
    for tau_s in (None, 4.5, 4.5, 0.75):
        if tau_s is not None:
            drive._thermal_time_constant_s = tau_s
        row = np.zeros(FREE_QUIET_FIELDS)
        assert drive.begin_quiet_ticks(drive.next_deadline_us(), 5, row) > 0
        tau = drive._thermal_time_constant_s
        expected = math.exp(-drive.i2t.period_s / tau)
        assert row[decay_at].tobytes() == np.float64(expected).tobytes()
        assert row[decay_at] == drive.i2t.decay_for(tau) == drive.i2t.decay
        assert (row[kp_at], row[ki_t_at]) == drive.current_controller.sample_gains


@pytest.mark.parametrize("controlword", [None, 0x000F, 0x001F, 0x0007, 0x0006, 0x0002, 0x0000, 0x008F])
@pytest.mark.parametrize("deadline_ticks", [None, 0, 1, 2, 3, 4, 5, 9])
@pytest.mark.parametrize("ahead_us", [0, 100])
def test_the_written_out_settled_look_answers_as_the_state_machine(
    controlword: int | None, deadline_ticks: int | None, ahead_us: int
) -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    now = drive.next_deadline_us()
    granted = _quiet_ticks(drive)  # a settled machine: the horizon alone
    assert granted > 1
    sm = drive.state_machine
    if controlword is not None:
        sm.write_controlword(controlword)
    if deadline_ticks is not None:
        sm._deadline_us = now + deadline_ticks * TICK_US  # a deadline left (what no path leaves in Operation Enabled)
    if ahead_us:
        sm._now_us = now + ahead_us  # the machine's time past the tick
    expected = sm.settled_through(now, now + (granted - 1) * TICK_US)
    for _ in range(2):  # before the idle commands are cached and after
        assert (_quiet_ticks(drive) > 0) is expected
        sm.settled_through(now, now + (granted - 1) * TICK_US)


def _looks(drive: EposDrive, latch_first: bool) -> tuple[object, object]:
    """looked_at_ids() and latch_state() (in either order), then what _wanted_ids() itself answers (asked after them:
    it caches what it found)."""
    if latch_first:
        latch = drive.latch_state()
        looked = drive.looked_at_ids()
    else:
        looked = drive.looked_at_ids()
        latch = drive.latch_state()
    general = drive._wanted_ids()
    assert looked is general[1]
    assert latch == (general, drive.nmt.state) and latch[0] is general
    return looked, latch


@pytest.mark.parametrize("latch_first", [False, True])
def test_the_looked_at_identifiers_follow_the_store_the_sync_identifier_and_the_pdos(
    monkeypatch: pytest.MonkeyPatch, latch_first: bool
) -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    store = drive.store
    _looks(drive, latch_first)
    calls = [0]
    wanted_ids = drive._wanted_ids

    def counted() -> tuple[int, frozenset[int]]:
        calls[0] += 1
        return wanted_ids()

    # Another object written, the tick's parameters re-read for the new revision: answered without _wanted_ids.
    store.set(0x2030, 0, 123)
    drive._refresh_tick_parameters(store.revision)
    monkeypatch.setattr(drive, "_wanted_ids", counted)
    assert drive.looked_at_ids() is wanted_ids()[1]
    monkeypatch.undo()
    store.set(0x2030, 0, 124)
    drive._refresh_tick_parameters(store.revision)
    monkeypatch.setattr(drive, "_wanted_ids", counted)
    assert drive.latch_state()[0] is wanted_ids()
    assert calls[0] == 0
    monkeypatch.undo()
    # Written without the parameters re-read; the SYNC identifier changed, re-read or not; the PDOs' identifiers.
    store.set(0x2030, 0, 125)
    _looks(drive, latch_first)
    before = drive.looked_at_ids()
    store.set(0x1005, 0, 0x81)
    _looks(drive, latch_first)
    assert 0x81 in drive.looked_at_ids() and 0x80 not in drive.looked_at_ids()
    store.set(0x1005, 0, 0x82)
    drive._refresh_tick_parameters(store.revision)
    _looks(drive, latch_first)
    assert 0x82 in drive.looked_at_ids() and 0x81 not in drive.looked_at_ids()
    store.set(0x1005, 0, 0x80)
    drive._refresh_tick_parameters(store.revision)
    _looks(drive, latch_first)
    assert drive.looked_at_ids() == before
    # An RxPDO made invalid (the PDO service's identifiers rebuilt), the parameters re-read or not
    for index, refresh in ((0x1401, True), (0x1402, False)):
        cob_id = int(store.get(index, 1))
        store.sdo_write(index, 1, (cob_id | 0x8000_0000).to_bytes(4, "little"))
        if refresh:
            drive._refresh_tick_parameters(store.revision)
        _looks(drive, latch_first)
        assert cob_id & 0x7FF not in drive.looked_at_ids()
