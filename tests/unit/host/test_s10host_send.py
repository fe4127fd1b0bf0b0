"""``_DrivePdos.send`` with the writer's packing inline (one RxPDO holding the controlword and the set value: the
map's data packed by ``PdoValues.packing``'s struct) against the same drive sending through the writer: the same
frames, the same maps' data, the same errors, for set values in and out of range, of other types, and after the
RxPDO is remapped."""

from __future__ import annotations

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from canopen_dict.indices import ODIndex
from hil.host.controller import _DrivePdos

from .test_cycle_paths import LOOP_LAYOUTS

VALUES = [0, 1, -1, 150, -2000, 32767, -32768, 32768, -32769, 10**6, 2.0, 2.5, True, None]


def _drive(which: int) -> tuple[_DrivePdos, BaseNode402, list[tuple[int, bytes]]]:
    rx, tx, tx_of, rx_control, rx_current = LOOP_LAYOUTS[which]
    sent: list[tuple[int, bytes]] = []
    node = BaseNode402(1, eds_path())
    network = canopen.Network()
    network.send_message = lambda can_id, data, remote=False: sent.append((can_id, bytes(data)))  # type: ignore[method-assign]
    network.add_node(node)
    for maps, layout in ((node.rpdo, rx), (node.tpdo, tx)):
        for number, objects in layout.items():
            maps[number].clear()
            for index in objects:
                maps[number].add_variable(index, 0)
    return _DrivePdos(node, sorted(tx), sorted(rx), tx_of, rx_control, rx_current), node, sent


def _outcome(send, value):  # type: ignore[no-untyped-def]
    try:
        send(value)
        return None
    except Exception as exc:  # noqa: BLE001 - compared between the two paths
        return type(exc), str(exc)


@pytest.mark.parametrize("which", [0, 1, 2, 3, 4])
def test_send_inline_sends_what_the_writer_sends(which: int) -> None:
    (fast, fast_node, fast_sent), (slow, slow_node, slow_sent) = _drive(which), _drive(which)
    slow._packed = None
    assert (fast._packed is not None) == (which in (0, 1))  # one RxPDO, the controlword then the set value
    for value in VALUES:
        assert _outcome(fast.send, value) == _outcome(slow.send, value), value
        assert fast_sent == slow_sent, value
        rx = sorted(LOOP_LAYOUTS[which][0])
        assert [bytes(fast_node.rpdo[n].data) for n in rx] == [bytes(slow_node.rpdo[n].data) for n in rx], value


def test_a_remapped_rxpdo_goes_through_the_writer() -> None:
    (fast, fast_node, fast_sent), (slow, slow_node, slow_sent) = _drive(0), _drive(0)
    slow._packed = None
    for pdos, node in ((fast, fast_node), (slow, slow_node)):
        pdos.send(5)
        rpdo = node.rpdo[1]
        rpdo.clear()  # the set value first now
        rpdo.add_variable(ODIndex.CURRENT_MODE_SETTING_VALUE, 0)
        rpdo.add_variable(ODIndex.CONTROLWORD, 0)
    for value in (7, -300):
        fast.send(value)
        slow.send(value)
    assert fast_sent == slow_sent
    assert fast_sent[-1][1][:2] == (-300).to_bytes(2, "little", signed=True)  # packed by the new mapping


def test_a_short_buffer_goes_through_the_writer() -> None:
    (fast, fast_node, fast_sent), (slow, slow_node, slow_sent) = _drive(0), _drive(0)
    slow._packed = None
    for node in (fast_node, slow_node):
        node.rpdo[1].data = bytearray(b"\x00\x00")  # shorter than the mapping
    for value in (3, -3):
        assert _outcome(fast.send, value) == _outcome(slow.send, value)
        assert fast_sent == slow_sent
        assert bytes(fast_node.rpdo[1].data) == bytes(slow_node.rpdo[1].data)


class _Task:
    """Stands for canopen's periodic task of a map (``PdoMap.start``): ``PdoMap.update`` hands it the data."""

    def __init__(self) -> None:
        self.updates: list[bytes] = []

    def update(self, data: bytes) -> None:
        self.updates.append(bytes(data))


def test_a_periodic_map_is_updated_as_by_the_writer() -> None:
    (fast, fast_node, _), (slow, slow_node, _) = _drive(0), _drive(0)
    slow._packed = None
    tasks = []
    for node in (fast_node, slow_node):
        node.rpdo[1]._task = task = _Task()
        tasks.append(task)
    for value in (3, -3, 7):
        fast.send(value)
        slow.send(value)
    assert tasks[0].updates == tasks[1].updates and len(tasks[0].updates) == 3
