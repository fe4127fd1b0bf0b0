"""The RxPDO path of a cyclic host's step 5, written out, held to the general path to the bit.

- ``_DrivePdos.send`` (its inline packing) does canopen's ``PdoMap.transmit`` and ``PdoMap.update`` itself while the
  map's type has canopen's own (transmit: the network's ``send_message`` with the map's COB-ID and data; update:
  nothing without a periodic task), and calls them otherwise;
- ``LockstepNetwork.send_message`` in a deferred block inside the look-ahead window (no taps, no monitor) asks
  ``Scheduler.deliver_if_latched`` (``latched_only``, then ``deliver_now`` or ``inject``, in one call).

The general path: a map of a subclass, a network with a tap (which takes ``send_message``'s general steps), the
scheduler's three calls.
"""

from __future__ import annotations

from typing import Any

import canopen
import numpy as np
import pytest

from epos import EposDrive
from epos.frames import CanFrame
from hil.host import controller as hc
from hil.host.lockstep import LockstepLookAheadError
from hil.scheduler import HOST, Scheduler

from .test_s10host_send import VALUES, _drive, _outcome
from .test_s10window_controller import _frames, _platform


class _OwnMap(canopen.pdo.base.PdoMap):
    """A map of another type: its own transmit and update are called."""

    def transmit(self) -> None:
        self.calls.append(("transmit", self.cob_id, bytes(self.data)))  # type: ignore[attr-defined]
        super().transmit()

    def update(self) -> None:
        self.calls.append(("update", bytes(self.data)))  # type: ignore[attr-defined]
        super().update()


class _Task:
    """A periodic task as canopen's update sees it."""

    def __init__(self) -> None:
        self.updates: list[bytes] = []

    def update(self, data: bytearray) -> None:
        self.updates.append(bytes(data))


@pytest.mark.parametrize("which", [0, 1])
def test_the_inline_transmit_sends_what_canopens_transmit_sends(which: int) -> None:
    (fast, _, fast_sent), (slow, _, slow_sent) = _drive(which), _drive(which)
    assert fast._packed is not None
    for drive in (fast, slow):
        for rx_map in drive._rx_maps:
            rx_map.calls = []  # type: ignore[attr-defined]
    for rx_map in slow._rx_maps:
        rx_map.__class__ = _OwnMap  # the general path: canopen's transmit and update, called
    for value in VALUES:
        assert _outcome(fast.send, value) == _outcome(slow.send, value), value
        assert fast_sent == slow_sent, value
        assert [bytes(m.data) for m in fast._rx_maps] == [bytes(m.data) for m in slow._rx_maps], value
    assert len(fast_sent) >= 8
    calls = [c for m in slow._rx_maps for c in m.calls]  # type: ignore[attr-defined]
    assert [c for c in calls if c[0] == "transmit"] == [("transmit", i, d) for i, d in slow_sent]


@pytest.mark.parametrize("which", [0, 1])
def test_a_map_with_a_periodic_task_is_updated_as_canopen_updates_it(which: int) -> None:
    drive, _, sent = _drive(which)
    task = _Task()
    pdo_map = drive._packed[0]  # type: ignore[index]
    pdo_map._task = task
    drive.send(150)
    drive.send(-2000)
    assert task.updates == [sent[0][1], sent[1][1]]  # the data packed, before each frame
    pdo_map._task = None
    drive.send(7)
    assert len(task.updates) == 2 and len(sent) == 3


def test_a_map_of_another_type_has_its_own_transmit_and_update_called() -> None:
    drive, _, sent = _drive(0)
    for rx_map in drive._rx_maps:
        rx_map.calls = []  # type: ignore[attr-defined]
        rx_map.__class__ = _OwnMap
    drive.send(150)
    calls = [c for m in drive._rx_maps for c in m.calls]  # type: ignore[attr-defined]
    assert calls == [("update", sent[0][1]), ("transmit", sent[0][0], sent[0][1])]
    assert hc._PDO_TRANSMIT is canopen.pdo.base.PdoMap.transmit and hc._PDO_UPDATE is canopen.pdo.base.PdoMap.update


def _cycle_run(tap: bool, window: bool, cycles: int = 25, heartbeat: bool = False) -> dict[str, Any]:
    controller, cosim, _ = _platform(heartbeat)
    network = controller.network
    scheduler = network.scheduler
    network.taps.clear()
    if tap:
        network.taps.append(lambda frame: None)  # any tap: send_message's general steps
    asked: list[int] = []
    deliver = scheduler.deliver_if_latched

    def counted(frame: CanFrame) -> bool:
        asked.append(frame.can_id)
        return deliver(frame)

    scheduler.deliver_if_latched = counted  # type: ignore[method-assign]
    sent_from, received_from = len(network.sent), len(network.received)
    record = controller.run(cycles=cycles, progress=None if window else (lambda done, total: None))
    history = cosim.history()
    return {
        "record": {name: np.asarray(value).tobytes() for name, value in record.as_dict().items()},
        "history": (history.q.tobytes(), history.qd.tobytes(), history.motor_torque_nm.tobytes()),
        "sent": _frames(network.sent[sent_from:]),
        "received": _frames(network.received[received_from:]),
        "ignored": [d.frames_ignored for d in cosim.drives],
        "stats": scheduler.stats(),
        "now_us": (network.now_us, scheduler.now_us),
        "dropped": (network.sent_dropped, network.received_dropped),
        "asked": asked,
    }


@pytest.mark.parametrize("heartbeat", [False, True], ids=["rehab", "heartbeats"])
def test_the_windows_deferred_sends_through_deliver_if_latched_give_the_general_paths_bits(heartbeat: bool) -> None:
    fast = _cycle_run(False, True, heartbeat=heartbeat)
    tapped = _cycle_run(True, True, heartbeat=heartbeat)
    plain = _cycle_run(False, False, heartbeat=heartbeat)
    assert len(fast["asked"]) >= 3 * 20  # the RxPDOs of most cycles went the written-out way
    assert tapped["asked"] == [] and plain["asked"] == []
    for key in fast:
        if key != "asked":
            assert fast[key] == tapped[key], key
            assert fast[key] == plain[key], key


def test_a_broken_promise_in_a_deferred_block_sends_nothing_as_the_general_path() -> None:
    outcomes = []
    for tap in (False, True):
        controller, cosim, _ = _platform(False)
        network = controller.network
        scheduler = network.scheduler
        network.taps.clear()
        if tap:
            network.taps.append(lambda frame: None)
        now = network.now_us
        network.look_ahead(now + 1000)
        network.sync.transmit()  # opens the window
        assert network._window_until_us == now + 1000
        sent = len(network.sent)
        with pytest.raises(LockstepLookAheadError, match="601 at t = "):
            with network.deferred(now + 1000):
                network.send_message(0x201, bytes(8))  # node 1's RxPDO: latched
                network.send_message(0x601, bytes(8))  # an SDO request: more than latched
        outcomes.append(
            (
                _frames(network.sent[sent:]),
                _frames(network.received),
                scheduler.stats(),
                network.now_us,
                network._window_until_us,
                [d.frames_ignored for d in cosim.drives],
                [len(d._inbound) for d in cosim.drives],
            )
        )
    assert outcomes[0] == outcomes[1]
    assert [f[0] for f in outcomes[0][0]] == [0x201]


def _general(scheduler: Scheduler, frame: CanFrame) -> bool:
    """``deliver_if_latched`` as the three calls."""
    if not scheduler.latched_only(frame):
        return False
    if frame.timestamp_us < scheduler.now_us:
        scheduler.deliver_now(frame)
    else:
        scheduler.inject(frame)
    return True


def _state(scheduler: Scheduler, drives: list[EposDrive]) -> tuple[Any, ...]:
    return (
        scheduler.stats(),
        scheduler._queued,
        [(f.can_id, bytes(f.data), f.timestamp_us, s) for f, s in scheduler._inbox],
        [[(f.can_id, bytes(f.data), f.timestamp_us) for f in d._inbound] for d in drives],
    )


def test_deliver_if_latched_does_what_latched_only_deliver_now_and_inject_do() -> None:
    frames = [
        CanFrame(can_id, bytes(n), timestamp_us=t)
        for can_id in (0x080, 0x201, 0x202, 0x181, 0x601, 0x000, 0x7FF)
        for n in (0, 2, 8)
        for t in (300, 500)
    ]
    runs = []
    for fast in (True, False):
        drives = [EposDrive(1), EposDrive(2)]
        scheduler = Scheduler(drives)
        monitored: list[int] = []
        scheduler.monitor = lambda frame: monitored.append(frame.can_id)
        scheduler.run_until(500)
        answers = []
        for frame in frames * 2:  # asked twice: the second time from latched_only's memo
            answers.append(scheduler.deliver_if_latched(frame) if fast else _general(scheduler, frame))
        runs.append((answers, _state(scheduler, drives), monitored))
        assert HOST in {s for _, s in scheduler._inbox}
    assert runs[0] == runs[1]
    assert True in runs[0][0] and False in runs[0][0]


def test_deliver_if_latched_with_a_timed_medium_raises_as_deliver_now() -> None:
    from hil.bus.simbus import SimBus

    timed = Scheduler([EposDrive(1)], medium=SimBus())
    timed.run_until(500)
    with pytest.raises(ValueError, match="ideal medium"):
        timed.deliver_if_latched(CanFrame(0x7FF, b"", timestamp_us=300))
    assert timed.deliver_if_latched(CanFrame(0x7FF, b"", timestamp_us=500)) is True  # injected, as inject does
    assert [f.can_id for f, _ in timed._inbox] == [0x7FF]


def test_a_deferred_block_without_a_time_inside_the_window_runs_as_the_general_path() -> None:
    outcomes = []
    for tap in (False, True):
        controller, cosim, _ = _platform(False)
        network = controller.network
        scheduler = network.scheduler
        network.taps.clear()
        if tap:
            network.taps.append(lambda frame: None)
        now = network.now_us
        network.look_ahead(now + 1000)
        network.sync.transmit()
        host_us = network.now_us
        with network.deferred():  # queued, then the host runs response_time_us on (inside the window)
            network.send_message(0x201, bytes(8))
            network.send_message(0x202, bytes(8))
        assert network.now_us == host_us + network.response_time_us
        network.run_until(now + 1000)
        outcomes.append(
            (
                _frames(network.sent),
                _frames(network.received),
                scheduler.stats(),
                network.now_us,
                [d.frames_ignored for d in cosim.drives],
            )
        )
    assert outcomes[0] == outcomes[1]


def test_the_cycles_deferred_block_runs_on_to_the_next_period_the_look_ahead_promised() -> None:
    controller, _, _ = _platform(False)
    network = controller.network
    promised: list[int] = []
    deferred_until: list[int | None] = []
    look_ahead, deferred = network.look_ahead, network.deferred

    def counted_look_ahead(until_us: int) -> None:
        promised.append(until_us)
        look_ahead(until_us)

    def counted_deferred(until_us: int | None = None) -> Any:
        deferred_until.append(until_us)
        return deferred(until_us)

    network.look_ahead = counted_look_ahead  # type: ignore[method-assign]
    controller._deferred = counted_deferred
    start = network.now_us
    controller.run(cycles=6)
    assert promised == [start + 1000 * k for k in range(1, 6)]  # every cycle but the last (nothing follows it)
    assert deferred_until == [*promised, None]
