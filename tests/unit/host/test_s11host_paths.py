"""The host side's delivery paths held to the general ones, to the bit.

- ``LockstepNetwork._hand_over`` (``Network.notify`` written out while it is canopen's) skips canopen's node scanner
  for a node it has found already; ``_deliver`` holds a frame inside a look-ahead window, else hands it over;
- ``Scheduler._send_first`` sends the first tick's frames of a stretch past a SYNC's tick through ``_send_made``
  and hands them to the other drives at once;
- ``LockstepNetwork.look_ahead``, ``deferred`` and ``_Deferral.__enter__`` check and queue without their helpers'
  calls on the usual arguments.

The general path, written here: a network whose ``_deliver`` calls ``_hand_over`` and a scheduler whose
``_send_first`` calls ``_send_made`` (the library's own now; a delivery written out again for speed must keep to
them). The runs must record the same: the controller's record, the co-simulation's history, the frames sent,
received and tapped, canopen's maps, callbacks and scanner, the drives' counts of ignored frames.
"""

from __future__ import annotations

import types
from typing import Any

import numpy as np
import pytest
from canopen.network import NodeScanner

from epos.frames import CanFrame
from hil.host.lockstep import LockstepNetwork
from hil.scheduler import Scheduler

from .test_s10window_controller import _frames, _platform


class _GeneralDelivery(LockstepNetwork):
    """The scheduler's sink as it was: held inside a window, else ``_hand_over``."""

    def _deliver(self, frame: CanFrame) -> None:
        if self._window_until_us is not None and frame.timestamp_us >= self._host_us:
            self._held.append(frame)
            return
        self._hand_over(frame)


def _general_send_first(self: Scheduler, group: Any, t_us: int) -> None:
    """``Scheduler._send_first`` as it was: through ``_send_made`` (and its ``_send``)."""
    made = group.first_tick_frames
    group.first_tick_frames = []
    self._send_made(made, t_us)
    echo = self._echo
    self._echo = []
    others = self._others
    for sender, frame in echo:
        for receive in others[sender]:
            receive(frame)


def _run(general: bool, heartbeat: bool, window: bool, cycles: int = 30) -> dict:
    controller, cosim, tapped = _platform(heartbeat, network_class=_GeneralDelivery if general else LockstepNetwork)
    network = controller.network
    scheduler = network.scheduler
    first_calls: list[int] = []
    send_first = _general_send_first if general else Scheduler._send_first

    def counted_send_first(self: Scheduler, group: Any, t_us: int) -> None:
        first_calls.append(t_us)
        send_first(self, group, t_us)

    scheduler._send_first = types.MethodType(counted_send_first, scheduler)  # type: ignore[method-assign]
    calls: list = []
    for node in controller.nodes:
        for number in (1, 2):
            node.tpdo[number].add_callback(lambda m: calls.append((m.cob_id, bytes(m.data), m.timestamp, m.period)))
        network.subscribe(node.tpdo[2].cob_id, lambda i, d, t: calls.append(("sub", i, bytes(d), t)))
    sent_from, received_from = len(network.sent), len(network.received)
    record = controller.run(cycles=cycles, progress=None if window else (lambda done, total: None))
    history = cosim.history()
    return {
        "record": {name: np.asarray(value).tobytes() for name, value in record.as_dict().items()},
        "history": (history.q.tobytes(), history.qd.tobytes(), history.motor_torque_nm.tobytes()),
        "sent": _frames(network.sent[sent_from:]),
        "received": _frames(network.received[received_from:]),
        "tapped": _frames(tapped),
        "calls": calls,
        "maps": [
            (m.cob_id, bytes(m.data), m.timestamp, m.period, m.is_received)
            for node in controller.nodes
            for m in list(node.tpdo.map.values()) + list(node.rpdo.map.values())
        ],
        "scanner": list(network.scanner.nodes),
        "ignored": [d.frames_ignored for d in cosim.drives],
        "stats": scheduler.stats(),
        "now_us": (network.now_us, scheduler.now_us),
        "first_calls": first_calls,
    }


@pytest.mark.parametrize("heartbeat", [False, True], ids=["rehab", "heartbeats"])
@pytest.mark.parametrize("window", [True, False], ids=["window", "no-window"])
def test_the_written_out_delivery_and_first_tick_send_give_the_general_paths_bits(heartbeat: bool, window: bool) -> None:
    fast = _run(False, heartbeat, window)
    general = _run(True, heartbeat, window)
    assert len(fast["received"]) >= 30 * 6 and len(fast["calls"]) >= 30 * 6
    assert fast["scanner"] == [1, 2, 3]
    if window:
        assert len(fast["first_calls"]) >= 12  # stretches past the SYNC's tick (_send_first): most cycles, or every other
    for key in general:
        assert fast[key] == general[key], key


class _CountingScanner(NodeScanner):
    """A scanner of another type: the hand-over must call it for every frame."""

    def __init__(self, network: Any) -> None:
        super().__init__(network)
        self.seen: list[int] = []

    def on_message_received(self, can_id: int) -> None:
        self.seen.append(can_id)
        super().on_message_received(can_id)


@pytest.mark.parametrize("window", [True, False], ids=["window", "no-window"])
def test_a_scanner_of_another_type_sees_every_frame_and_canopens_finds_the_nodes(window: bool) -> None:
    controller, _, _ = _platform(False)
    network = controller.network
    assert type(network.scanner) is NodeScanner and network.scanner.nodes == [1, 2, 3]
    network.scanner.reset()
    controller.run(cycles=3, progress=None if window else (lambda done, total: None))
    assert network.scanner.nodes == [1, 2, 3]  # found again from the TxPDOs, once each
    scanner = _CountingScanner(network)
    network.scanner = scanner
    received_from = len(network.received)
    controller.run(cycles=5, progress=None if window else (lambda done, total: None))
    assert scanner.seen == [f.can_id for f in network.received[received_from:]]
    assert len(scanner.seen) >= 5 * 6 and scanner.nodes == [1, 2, 3]


def test_look_ahead_and_deferred_check_their_times_as_before() -> None:
    controller, _, _ = _platform(False)
    network = controller.network
    now = network.now_us
    for bad, error in ((now + 150, ValueError), (-100, ValueError), (float(now + 1000), TypeError), ("1", TypeError)):
        with pytest.raises(error):
            network.look_ahead(bad)  # type: ignore[arg-type]
        with pytest.raises(error):
            network.deferred(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="lies before now_us"):
        network.look_ahead(now - 100)
    network.look_ahead(np.int64(now + 1000))  # any integer type, as check_whole_ticks takes it
    assert network._ahead_until_us == now + 1000 and type(network._ahead_until_us) is int
    network.end_look_ahead()
    with network.deferred(np.int64(now + 1000)):
        assert network._deferred_until_us == now + 1000 and type(network._deferred_until_us) is int
        with network.deferred(now + 5000):  # an inner block: the outer's value counts, it runs once, at the end
            network.sync.transmit()
        assert network.now_us == now and network._deferred is not None
    assert network.now_us == now + 1000 and network._deferred is None


def test_run_ahead_checks_its_time_as_before() -> None:
    from epos import EposDrive

    scheduler = Scheduler([EposDrive(1)])
    scheduler.run_until(500)
    with pytest.raises(ValueError, match="whole number"):
        scheduler.run_ahead(1050, 600)
    with pytest.raises(ValueError, match="before now_us"):
        scheduler.run_ahead(400, 400)
    with pytest.raises(ValueError, match="not be negative"):
        scheduler.run_ahead(-100, 0)
    with pytest.raises(TypeError):
        scheduler.run_ahead(1000.0, 600)  # type: ignore[arg-type]
    assert scheduler.now_us == 500
    scheduler.run_ahead(np.int64(1000), 1000)  # any integer type
    assert scheduler.now_us == 1000 and type(scheduler.now_us) is int


def test_a_drive_out_of_operation_enabled_stops_the_run_with_its_state() -> None:
    from hil.host.controller import ControllerError

    controller, _, _ = _platform(False)
    controller.run(cycles=3)
    controller.nodes[1].sdo[0x6040].raw = 0x0007  # node 2: Switched On (disable operation) over SDO
    with pytest.raises(ControllerError, match="node 2: cycle 0 .* SWITCHED_ON"):
        controller.run(cycles=3)


@pytest.mark.parametrize("node", [1, 2, 3])
def test_latched_only_looks_again_when_one_drives_state_changed(node: int) -> None:
    # Its memo compares every drive's latch_state objects, the first's and the last's included.
    controller, cosim, _ = _platform(False)
    scheduler = controller.network.scheduler
    frame = CanFrame(0x200 + node, bytes(8))
    assert scheduler.latched_only(frame) is True  # a synchronous RxPDO: latched
    controller.nodes[node - 1].sdo[0x1400][2].raw = 255  # that drive's first RxPDO made asynchronous
    assert scheduler.latched_only(frame) is False
    assert scheduler.latched_only(frame) == all(d.latches_only(frame) for d in cosim.drives)
    controller.nodes[node - 1].sdo[0x1400][2].raw = 1
    assert scheduler.latched_only(frame) is True
