"""The scheduler's side of the look-ahead window: a quiet stretch past a SYNC's tick (``past_made``), ``run_ahead``,
``deliver_now`` and ``latched_only``, held to the general path."""

from __future__ import annotations

import pytest

from epos import EposDrive
from epos.frames import CanFrame
from hil.scheduler import Scheduler

from .test_s10window_controller import _frames, _platform


def _sync_runs(split: bool, phase_us: int) -> dict:
    controller, cosim, _ = _platform(False, phase_us)
    network = controller.network
    scheduler = network.scheduler
    stretches: list[tuple[int, int]] = []
    quiet = cosim.run_quiet_ticks

    def counted(now_us: int, max_ticks: int, *args: object) -> int:
        ran = quiet(now_us, max_ticks, *args)
        stretches.append((now_us, ran))
        return ran

    cosim.run_quiet_ticks = counted  # type: ignore[method-assign]
    received_from = len(network.received)
    for _ in range(20):
        start = scheduler.now_us
        scheduler.inject(CanFrame(0x080, b"", timestamp_us=start))
        if split:  # the SYNC's tick on its own (a target one tick on), then the rest
            scheduler.run_until(start + 100)
        scheduler.run_until(start + 1000)
    # One tick more: a stretch past the SYNC's tick hands its TxPDOs to the other drives after it, and the last
    # cycle's are taken in (counted as ignored) at the next tick; split, at the SYNC's next tick already.
    scheduler.run_until(scheduler.now_us + 100)
    history = cosim.history()
    return {
        "received": _frames(network.received[received_from:]),
        "history": (history.q.tobytes(), history.qd.tobytes(), history.motor_torque_nm.tobytes()),
        "ignored": [d.frames_ignored for d in cosim.drives],
        "stats": scheduler.stats(),
        "stretches": stretches,
    }


@pytest.mark.parametrize("phase_us", [200, 0])
def test_a_stretch_past_a_syncs_tick_gives_what_the_tick_on_its_own_gives(phase_us: int) -> None:
    whole = _sync_runs(False, phase_us)
    split = _sync_runs(True, phase_us)
    for key in ("received", "history", "ignored", "stats"):
        assert whole[key] == split[key], key
    assert len(whole["received"]) == 20 * 6  # two TxPDOs of each drive at each SYNC, stamped with its tick
    if phase_us:
        assert whole["stretches"][0][1] > 1 and split["stretches"][0][1] == 1  # the SYNC's tick and more in one
        assert len(whole["stretches"]) < len(split["stretches"])


def test_deliver_now_run_ahead_and_latched_only_check_their_arguments() -> None:
    from hil.bus.simbus import SimBus

    drive = EposDrive(1)
    scheduler = Scheduler([drive])
    scheduler.run_until(500)
    with pytest.raises(ValueError, match="inject it"):
        scheduler.deliver_now(CanFrame(0x201, bytes(8), timestamp_us=500))
    scheduler.deliver_now(CanFrame(0x7FF, bytes(2), timestamp_us=300))
    assert scheduler.stats()["frames_in"] == 1
    assert scheduler.tells_latches
    assert scheduler.latched_only(CanFrame(0x7FF, bytes(2))) is True  # no identifier it looks at
    assert scheduler.latched_only(CanFrame(0x601, bytes(8))) is False  # an SDO request
    with pytest.raises(ValueError, match="before now_us"):
        scheduler.run_ahead(400, 400)
    scheduler.run_ahead(1000, 1000)
    assert scheduler.now_us == 1000
    timed = Scheduler([EposDrive(1)], medium=SimBus())
    with pytest.raises(ValueError, match="ideal medium"):
        timed.run_ahead(1000, 100)
    with pytest.raises(ValueError, match="ideal medium"):
        timed.deliver_now(CanFrame(0x7FF, b"", timestamp_us=0))


@pytest.mark.parametrize("async_rx", [False, True])
def test_latched_only_asks_the_drives_what_latches_only_answers(async_rx: bool) -> None:
    # Its short cut (latches_only only for the identifiers a drive looks at) answers what asking every drive does.
    controller, cosim, _ = _platform(False, async_rx=async_rx)
    scheduler = controller.network.scheduler
    drives = cosim.drives
    for can_id in range(0x800):
        for data in (b"", bytes(2), bytes(8)):
            for rtr in (False, True):
                frame = CanFrame(can_id, data, rtr=rtr)
                assert scheduler.latched_only(frame) == all(d.latches_only(frame) for d in drives), frame
    for drive in drives:
        for can_id in set(range(0x800)) - drive.looked_at_ids():
            assert drive.latches_only(CanFrame(can_id, bytes(8)))


def test_latched_only_looks_again_when_the_drives_state_changed() -> None:
    # Its answers are kept while the drives' latch_state objects stay; NMT and the PDO configuration change them.
    controller, cosim, _ = _platform(False)
    network = controller.network
    scheduler = network.scheduler
    drives = cosim.drives
    frames = [CanFrame(can_id, bytes(n)) for can_id in (0x080, 0x201, 0x202, 0x181, 0x601, 0x000) for n in (0, 2, 8)]

    def agree() -> None:
        for frame in frames:
            assert scheduler.latched_only(frame) == all(d.latches_only(frame) for d in drives), frame

    agree()
    network.nmt.state = "PRE-OPERATIONAL"  # (its frame runs a tick)
    agree()
    rx = controller.nodes[1].sdo  # node 2's first RxPDO made asynchronous: 0x202 is more than a latch there now
    rx[0x1400][2].raw = 255
    agree()
    network.nmt.state = "OPERATIONAL"
    agree()
    assert scheduler.latched_only(CanFrame(0x202, bytes(8))) is False
    assert scheduler.latched_only(CanFrame(0x201, bytes(8))) is True
