"""The loop's actual values read from the TxPDO frames together (``_Actuals``' frames path: the frames unpacked and
picked once) against the readers' path it skips (``PdoValues.reader`` per TxPDO, then the picks), for drives of
different layouts; a map remapped after the loop bound it, and a frame the struct refuses, go the readers' way."""

from __future__ import annotations

import numpy as np
import pytest

from canopen_dict.indices import ODIndex
from hil.host.controller import _Actuals, _DrivePdos

from .test_cycle_paths import LOOP_LAYOUTS


def _node(which: int):  # type: ignore[no-untyped-def]
    # a node of its own (test_cycle_paths' _loop_node body, uncached: these tests remap the maps)
    import canopen
    from canopen.profiles.p402 import BaseNode402

    from canopen_dict import eds_path

    rx, tx = LOOP_LAYOUTS[which][:2]
    node = BaseNode402(1, eds_path())
    network = canopen.Network()
    network.send_message = lambda can_id, data, remote=False: None  # type: ignore[method-assign]
    network.add_node(node)
    for maps, layout in ((node.rpdo, rx), (node.tpdo, tx)):
        for number, objects in layout.items():
            maps[number].clear()
            for index in objects:
                maps[number].add_variable(index, 0)
    return node


def _drives(chosen: list[int]) -> tuple[list, list]:  # type: ignore[type-arg]
    nodes, pdos = [], []
    for which in chosen:
        rx, tx, tx_of, rx_control, rx_current = LOOP_LAYOUTS[which]
        node = _node(which)
        nodes.append(node)
        pdos.append(_DrivePdos(node, sorted(tx), sorted(rx), tx_of, rx_control, rx_current))
    return nodes, pdos


def _readers_path(pdos: list) -> tuple:  # type: ignore[type-arg]
    actuals = _Actuals(pdos)
    actuals._frames = None
    return actuals()


def _fill(nodes: list, rng: np.random.Generator, size: int = 8) -> None:  # type: ignore[type-arg]
    for node in nodes:
        for pdo_map in node.tpdo.map.values():
            if pdo_map.map:
                pdo_map.data = bytearray(rng.integers(0, 256, size, dtype=np.uint8).tobytes())


@pytest.mark.parametrize("chosen", [[0, 1, 2], [3, 4], [2], [4, 0, 3, 1], [0, 0, 0]])
def test_the_frames_path_reads_what_the_readers_read(chosen: list[int]) -> None:
    rng = np.random.default_rng(len(chosen))
    nodes, pdos = _drives(chosen)
    actuals = _Actuals(pdos)
    assert actuals._frames is not None
    for _ in range(20):
        _fill(nodes, rng)
        together = actuals()
        assert together == _readers_path(pdos) == tuple(zip(*[drive.read() for drive in pdos]))
        assert all(type(values) is tuple and len(values) == len(chosen) for values in together)


def test_a_map_remapped_after_binding_is_read_by_the_readers() -> None:
    rng = np.random.default_rng(7)
    nodes, pdos = _drives([0, 2])
    actuals = _Actuals(pdos)
    _fill(nodes, rng)
    before = actuals()
    tpdo = nodes[1].tpdo[2]  # layout 2's TxPDO2: (0x6078, 0x6041), now the other way round
    tpdo.clear()
    tpdo.add_variable(ODIndex.STATUSWORD, 0)
    tpdo.add_variable(ODIndex.CURRENT_ACTUAL_VALUE, 0)
    for _ in range(5):
        _fill(nodes, rng)
        assert actuals() == tuple(zip(*[drive.read() for drive in pdos]))
    assert before != actuals()


def test_a_short_frame_raises_what_the_readers_raise() -> None:
    nodes, pdos = _drives([0, 1])
    actuals = _Actuals(pdos)
    _fill(nodes, np.random.default_rng(1))
    nodes[1].tpdo[1].data = bytearray(b"\x01\x02")  # shorter than the statusword and the position
    with pytest.raises(Exception) as by_readers:
        _readers_path(pdos)
    with pytest.raises(type(by_readers.value)) as by_frames:
        actuals()
    assert str(by_frames.value) == str(by_readers.value)
