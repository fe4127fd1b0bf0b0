"""PDO layouts through canopen's PDO API against emulated EPOS2s, in lockstep."""

from __future__ import annotations

import canopen
import pytest

from hil.host.epos2 import (
    CURRENT_MODE_COMPACT,
    CURRENT_MODE_SYNC,
    POSITION_MODE_SYNC,
    STANDARD_LAYOUTS,
    VELOCITY_MODE_SYNC,
    Epos2Error,
    MaxonMode,
    PdoLayout,
    RxPdo,
    TxPdo,
    apply_pdo_layout,
    enable,
    layout_objects,
    read_statusword,
    set_operation_mode,
)

from .conftest import Bench, make_bench

# What CURRENT_MODE_SYNC must leave in node 1's dictionary, written out by hand.
CURRENT_MODE_SYNC_NODE1 = {
    # RxPDO1: controlword + current mode setting value, synchronous
    (0x1400, 1): 0x00000201,
    (0x1400, 2): 1,
    (0x1600, 0): 2,
    (0x1600, 1): 0x60400010,
    (0x1600, 2): 0x20300010,
    # RxPDO2..4: disabled, nothing mapped
    (0x1401, 1): 0x80000301,
    (0x1401, 2): 255,
    (0x1601, 0): 0,
    (0x1402, 1): 0x80000401,
    (0x1402, 2): 255,
    (0x1602, 0): 0,
    (0x1403, 1): 0x80000501,
    (0x1403, 2): 255,
    (0x1603, 0): 0,
    # TxPDO1: statusword + position actual, synchronous, no RTR
    (0x1800, 1): 0x40000181,
    (0x1800, 2): 1,
    (0x1A00, 0): 2,
    (0x1A00, 1): 0x60410010,
    (0x1A00, 2): 0x60640020,
    # TxPDO2: velocity actual + current actual, synchronous, no RTR
    (0x1801, 1): 0x40000281,
    (0x1801, 2): 1,
    (0x1A01, 0): 2,
    (0x1A01, 1): 0x606C0020,
    (0x1A01, 2): 0x60780010,
    # TxPDO3..4: disabled, nothing mapped
    (0x1802, 1): 0xC0000381,
    (0x1802, 2): 255,
    (0x1A02, 0): 0,
    (0x1803, 1): 0xC0000481,
    (0x1803, 2): 255,
    (0x1A03, 0): 0,
}


def sdo_values(node: canopen.RemoteNode, keys: list[tuple[int, int]]) -> dict[tuple[int, int], int]:
    return {(index, sub): node.sdo[index][sub].raw for index, sub in keys}


def test_current_mode_sync_reads_back_exactly(node: canopen.RemoteNode) -> None:
    written = apply_pdo_layout(node, CURRENT_MODE_SYNC)
    assert written == CURRENT_MODE_SYNC_NODE1
    assert sdo_values(node, list(CURRENT_MODE_SYNC_NODE1)) == CURRENT_MODE_SYNC_NODE1


def test_layout_cob_ids_follow_the_node_id() -> None:
    bench = make_bench((5,))
    try:
        node = bench.nodes[5]
        apply_pdo_layout(node, CURRENT_MODE_SYNC)
        keys = [(0x1400, 1), (0x1401, 1), (0x1800, 1), (0x1801, 1), (0x1802, 1)]
        assert sdo_values(node, keys) == {
            (0x1400, 1): 0x205,
            (0x1401, 1): 0x80000305,
            (0x1800, 1): 0x40000185,
            (0x1801, 1): 0x40000285,
            (0x1802, 1): 0xC0000385,
        }
    finally:
        bench.network.disconnect()


@pytest.mark.parametrize("layout", [VELOCITY_MODE_SYNC, POSITION_MODE_SYNC], ids=lambda l: l.name)
def test_other_standard_layouts_read_back(node: canopen.RemoteNode, layout: PdoLayout) -> None:
    apply_pdo_layout(node, layout)
    set_point = {"velocity-mode-sync": 0x206B0020, "position-mode-sync": 0x20620020}[layout.name]
    assert sdo_values(node, [(0x1600, 0), (0x1600, 1), (0x1600, 2), (0x1400, 2)]) == {
        (0x1600, 0): 2,
        (0x1600, 1): 0x60400010,
        (0x1600, 2): set_point,
        (0x1400, 2): 1,
    }
    assert set(STANDARD_LAYOUTS) == {"current-mode-sync", "current-mode-compact", "velocity-mode-sync", "position-mode-sync"}


def test_compact_current_layout_reads_back(node: canopen.RemoteNode) -> None:
    # One synchronous frame each way per drive: RxPDO1 = controlword + 0x2030, TxPDO1 = statusword + 0x6064
    # after every SYNC; TxPDO2 = the statusword on change (type 255, no inhibit time); the others off.
    apply_pdo_layout(node, CURRENT_MODE_COMPACT)
    assert sdo_values(
        node,
        [(0x1600, 0), (0x1600, 1), (0x1600, 2), (0x1400, 2), (0x1A00, 0), (0x1A00, 1), (0x1A00, 2), (0x1800, 2),
         (0x1A01, 0), (0x1A01, 1), (0x1801, 2), (0x1801, 3), (0x1802, 1), (0x1803, 1), (0x1401, 1)],
    ) == {
        (0x1600, 0): 2, (0x1600, 1): 0x60400010, (0x1600, 2): 0x20300010, (0x1400, 2): 1,
        (0x1A00, 0): 2, (0x1A00, 1): 0x60410010, (0x1A00, 2): 0x60640020, (0x1800, 2): 1,
        (0x1A01, 0): 1, (0x1A01, 1): 0x60410010, (0x1801, 2): 255, (0x1801, 3): 0,
        (0x1802, 1): 0xC0000381, (0x1803, 1): 0xC0000481, (0x1401, 1): 0x80000301,
    }  # fmt: skip


def test_custom_layout_with_cob_id_inhibit_time_and_rtr(node: canopen.RemoteNode) -> None:
    layout = PdoLayout(
        "custom",
        rx=(RxPdo(2, (0x6040, 0x6060)),),
        tx=(TxPdo(3, (0x6041, (0x6061, 0)), cob_id=0x3A1, inhibit_time=20, rtr_allowed=True),
            TxPdo(4, (0x6078,), transmission_type=253)),
    )
    apply_pdo_layout(node, layout)
    assert sdo_values(
        node,
        [(0x1401, 1), (0x1401, 2), (0x1601, 1), (0x1601, 2), (0x1400, 1), (0x1600, 0),
         (0x1802, 1), (0x1802, 2), (0x1802, 3), (0x1A02, 1), (0x1A02, 2), (0x1803, 1), (0x1803, 2), (0x1A03, 1)],
    ) == {
        (0x1401, 1): 0x301,
        (0x1401, 2): 255,
        (0x1601, 1): 0x60400010,
        (0x1601, 2): 0x60600008,
        (0x1400, 1): 0x80000201,  # RxPDO1 disabled
        (0x1600, 0): 0,
        (0x1802, 1): 0x3A1,  # bit 30 clear: remote requests allowed
        (0x1802, 2): 255,
        (0x1802, 3): 20,
        (0x1A02, 1): 0x60410010,
        (0x1A02, 2): 0x60610008,
        (0x1803, 1): 0x40000481,
        (0x1803, 2): 253,
        (0x1A03, 1): 0x60780010,
    }


def test_apply_from_operational_goes_to_pre_operational(node: canopen.RemoteNode) -> None:
    node.nmt.state = "OPERATIONAL"
    assert read_statusword(node) == 0x0340
    apply_pdo_layout(node, CURRENT_MODE_SYNC)
    assert read_statusword(node) == 0x0140  # bit 9 clear: Pre-operational


def test_sync_cycles_carry_the_values(bench: Bench, node: canopen.RemoteNode) -> None:
    drive = bench.drives[1]
    network = bench.network
    set_operation_mode(node, MaxonMode.CURRENT)
    apply_pdo_layout(node, CURRENT_MODE_SYNC)
    node.nmt.state = "OPERATIONAL"
    assert enable(node, halt=False) == 0x0337

    rx = node.rpdo[1]
    rx[0x6040].raw = 0x000F
    rx[0x2030].raw = 400
    rx.transmit()
    network.run_for(500)
    assert drive.store.stored(0x2030) == 0  # synchronous: not before the next SYNC

    sync_start_us = network.now_us
    for cycle in range(20):
        # What the drive will sample at the SYNC: its state now (nothing runs between here and the SYNC).
        expected = {index: drive.store.get(index, 0) for index in (0x6041, 0x6064, 0x606C, 0x6078)}
        network.sync.transmit()
        got = {
            0x6041: node.tpdo[1][0x6041].raw,
            0x6064: node.tpdo[1][0x6064].raw,
            0x606C: node.tpdo[2][0x606C].raw,
            0x6078: node.tpdo[2][0x6078].raw,
        }
        assert got == expected, f"cycle {cycle}"
        assert got[0x6041] == 0x0337
        assert drive.store.stored(0x2030) == 400
        network.run_for(900)
    assert node.tpdo[2][0x6078].raw > 200  # the current loop follows the 400 mA set-point
    assert node.tpdo[1][0x6064].raw > 0  # and the shaft turns
    # Only the two TxPDOs of the layout are sent: one of each per SYNC.
    for can_id in (0x181, 0x281):
        assert len(bench.received(can_id, sync_start_us)) == 20
    for can_id in (0x381, 0x481):
        assert bench.received(can_id, sync_start_us) == []

    # The controlword travels in RxPDO1 too: 0x0000 disables at the next SYNC.
    rx[0x6040].raw = 0x0000
    rx.transmit()
    network.sync.transmit()
    network.run_for(900)
    network.sync.transmit()
    assert node.tpdo[1][0x6041].raw == 0x0340


def test_layout_that_does_not_fit_the_dictionary_sends_nothing(bench: Bench, node: canopen.RemoteNode) -> None:
    start = bench.mark()
    bad = [
        (PdoLayout("ro-in-rx", rx=(RxPdo(1, (0x6041,)),)), "not writable, cannot go in an RxPDO"),
        (PdoLayout("absent", tx=(TxPdo(1, (0x1234,)),)), "TxPDO1 0x1234:00: not in the node's dictionary"),
        (PdoLayout("not-mappable", tx=(TxPdo(1, (0x1017,)),)), "not PDO-mappable"),
        (PdoLayout("too-long", tx=(TxPdo(1, (0x6064, 0x606C, 0x6041)),)), "80 bits mapped"),
    ]
    for layout, message in bad:
        with pytest.raises(ValueError, match=message):
            apply_pdo_layout(node, layout)
    assert bench.network.sent[start:] == []


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: RxPdo(1, (0x6040,), transmission_type=253), "transmission type 253"),
        (lambda: TxPdo(1, (0x6041,), transmission_type=2), "transmission type 2"),
        (lambda: TxPdo(5, (0x6041,)), "PDO number must be 1..4"),
        (lambda: TxPdo(1, ()), "1..8 objects"),
        (lambda: TxPdo(1, (0x6041,), cob_id=0x800), "11-bit"),
        (lambda: PdoLayout("twice", tx=(TxPdo(1, (0x6041,)), TxPdo(1, (0x6064,)))), "numbers repeat"),
    ],
)
def test_layout_definitions_are_checked(build: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build()  # type: ignore[operator]


def test_layout_objects_is_what_apply_writes(node: canopen.RemoteNode) -> None:
    assert layout_objects(CURRENT_MODE_SYNC, node) == CURRENT_MODE_SYNC_NODE1


def test_drive_refusal_names_the_pdo(node: canopen.RemoteNode) -> None:
    # Make the host's copy of the dictionary claim the statusword is writable: the local check passes and
    # the drive itself refuses to map it into an RxPDO.
    node.object_dictionary[0x6041].access_type = "rw"
    with pytest.raises(Epos2Error) as info:
        apply_pdo_layout(node, PdoLayout("bad", rx=(RxPdo(1, (0x6041,)),)))
    assert info.value.abort_code == 0x06040041
    assert str(info.value) == (
        "node 1: PDO layout 'bad': the drive refused RxPDO1: SDO abort 0x06040041 "
        "(Object cannot be mapped to the PDO)"
    )
    assert node.sdo[0x1400][1].raw & 0x80000000  # left disabled
    assert node.sdo[0x1600][0].raw == 0


def test_node_that_does_not_leave_operational_is_reported(
    node: canopen.RemoteNode, monkeypatch: pytest.MonkeyPatch
) -> None:
    node.nmt.state = "OPERATIONAL"
    nmt_class = type(node.nmt)
    # A lost NMT command: the state setter sends nothing.
    monkeypatch.setattr(nmt_class, "state", property(nmt_class.state.fget, lambda _self, _state: None))
    with pytest.raises(Epos2Error) as info:
        apply_pdo_layout(node, CURRENT_MODE_SYNC, max_polls=3)
    assert info.value.statusword == 0x0340
    assert str(info.value) == (
        "node 1: PDO layout: the node does not enter NMT Pre-operational (statusword 0x0340 keeps bit 9) "
        "after 3 polls"
    )
