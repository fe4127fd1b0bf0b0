"""LockstepNetwork's delivery of the drives' frames to canopen, held to canopen's own ``Network.notify``.

``LockstepNetwork`` hands a frame to canopen's subscribers and node scanner itself (``notify`` written out) while its
``notify`` is canopen's; a subclass with its own ``notify`` gets it called. The two must give canopen the same: the
controller's record, the PDO maps' data, timestamps and periods, a user's ``add_callback`` and ``subscribe``
callbacks with their arguments in order, the scanner's nodes. Its nodes' PDO maps get a ``receive_condition`` that
notifies only when a thread waits (``_LockstepCondition``): a thread that waits in ``wait_for_reception`` is woken
by the frame as with ``threading.Condition``, and the rest of ``Condition``'s API behaves as its own.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive
from hil.host.controller import CyclicController
from hil.host.lockstep import LockstepNetwork, _LockstepCondition
from hil.scheduler import Scheduler

from .test_s10window_controller import _platform


class _CanopenNotify(LockstepNetwork):
    """The general path: every frame through canopen's ``Network.notify`` (a subclass's own ``notify``)."""

    def notify(self, can_id: int, data: bytearray, timestamp: float) -> None:
        super().notify(can_id, data, timestamp)


def _rig(network_class: type[LockstepNetwork]) -> tuple[CyclicController, list]:
    controller, _, _ = _platform(False, network_class=network_class)  # the window tests' platform and host
    network, nodes = controller.network, controller.nodes
    calls: list = []
    for node in nodes:
        for number in (1, 2):
            pdo_map = node.tpdo[number]
            pdo_map.add_callback(lambda m: calls.append(("map", m.cob_id, bytes(m.data), m.timestamp, m.period)))
        network.subscribe(node.tpdo[1].cob_id, lambda i, d, t: calls.append(("sub", i, bytes(d), t)))
    return controller, calls


def _canopen_state(controller: CyclicController, network_class: type[LockstepNetwork]) -> dict:
    network = controller.network
    assert type(network) is network_class
    return {
        "maps": [
            (m.cob_id, bytes(m.data), m.timestamp, m.period, m.is_received)
            for node in controller.nodes
            for m in list(node.tpdo.map.values()) + list(node.rpdo.map.values())
        ],
        "scanner": list(network.scanner.nodes),
        "received": [(f.can_id, bytes(f.data), f.timestamp_us) for f in network.received],
    }


@pytest.mark.parametrize("window", [True, False])
def test_the_written_out_notify_gives_canopen_what_its_notify_gives(window: bool) -> None:
    runs = []
    for network_class in (LockstepNetwork, _CanopenNotify):
        controller, calls = _rig(network_class)
        assert controller.network._notify_inline is (network_class is LockstepNetwork)
        record = controller.run(cycles=12, progress=None if window else (lambda done, total: None))
        runs.append({
            "record": {name: np.asarray(value).tobytes() for name, value in record.as_dict().items()},
            "calls": calls,
            **_canopen_state(controller, network_class),
        })  # fmt: skip
    fast, general = runs
    assert len(fast["calls"]) > 12 * 3 * 2  # the callbacks were called, each TxPDO of each cycle
    assert fast["scanner"] == [1, 2, 3]
    for key in general:
        assert fast[key] == general[key], key


def _scheduler() -> Scheduler:
    return Scheduler([EposDrive(1)])


def _network() -> tuple[LockstepNetwork, BaseNode402]:
    network = LockstepNetwork(_scheduler())
    network.run_for(100)
    node = BaseNode402(1, eds_path())
    network.add_node(node)
    return network, node


def test_the_maps_of_a_node_added_get_the_lockstep_condition_and_keep_conditions_in_use() -> None:
    network = LockstepNetwork(_scheduler())
    node = BaseNode402(1, eds_path())
    held = node.tpdo[2].receive_condition
    assert type(held) is threading.Condition
    entered, leave = threading.Event(), threading.Event()

    def hold() -> None:
        with held:
            entered.set()
            leave.wait(30)

    holder = threading.Thread(target=hold)
    holder.start()
    try:
        assert entered.wait(30)
        network.add_node(node)
    finally:
        leave.set()
        holder.join(30)
    assert node.tpdo[2].receive_condition is held  # a thread held it: left alone
    for pdo_map in list(node.tpdo.map.values()) + list(node.rpdo.map.values()):
        if pdo_map is not node.tpdo[2]:
            assert type(pdo_map.receive_condition) is _LockstepCondition


def test_a_thread_waiting_for_a_txpdo_is_woken_by_its_frame() -> None:
    network, node = _network()
    pdo_map = node.tpdo[1]
    pdo_map.read()
    pdo_map.trans_type = 1
    pdo_map.save()
    node.nmt.state = "OPERATIONAL"
    condition = pdo_map.receive_condition
    assert isinstance(condition, _LockstepCondition)
    result: list = []

    def wait_for_reception() -> None:  # PdoMap.wait_for_reception's, with wait's answer (True: notified)
        with pdo_map.receive_condition:
            pdo_map.is_received = False
            notified = pdo_map.receive_condition.wait(10)
        result.append((notified, pdo_map.timestamp if pdo_map.is_received else None))

    waiter = threading.Thread(target=wait_for_reception)
    waiter.start()
    while True:  # until the waiter waits (registered under the lock)
        with condition:
            if condition._condition._waiters:
                break
    network.sync.transmit()
    waiter.join(30)
    assert not waiter.is_alive()
    assert result == [(True, pdo_map.timestamp)] and pdo_map.timestamp is not None


def test_the_lockstep_condition_behaves_as_threading_condition() -> None:
    for condition in (threading.Condition(), _LockstepCondition()):
        with pytest.raises(RuntimeError, match="un-acquired lock"):
            condition.notify_all()
        with pytest.raises(RuntimeError, match="un-acquired lock"):
            condition.notify()
        with pytest.raises(RuntimeError, match="un-acquired lock"):
            condition.wait(0)
        with condition:
            with condition:  # reentrant
                condition.notify_all()
                condition.notify()
            assert condition.wait(0) is False
            assert condition.wait_for(lambda: 7, 0) == 7
        flag: list = []
        woken: list = []

        def wait(c: threading.Condition = condition) -> None:
            with c:
                woken.append(c.wait_for(lambda: flag, 30))

        waiter = threading.Thread(target=wait)
        waiter.start()
        while True:
            with condition:
                inner = condition._condition if isinstance(condition, _LockstepCondition) else condition
                waiters = inner._waiters
                if waiters:
                    flag.append(1)
                    condition.notify_all()
                    break
        waiter.join(30)
        assert woken == [[1]]
