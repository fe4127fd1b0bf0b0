"""The helpers on a lockstep network whose medium times every frame (hil.bus.simbus.SimBus, 1 Mbit/s).

With the timed medium a send runs until the bus has settled rather than one fixed tick; nothing in the
helpers may depend on the ideal medium's timing.
"""

from __future__ import annotations

import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive
from hil.host.epos2 import (
    CURRENT_MODE_COMPACT,
    CURRENT_MODE_SYNC,
    DriveState,
    MaxonMode,
    apply_pdo_layout,
    decode_state,
    disable,
    enable,
    fault_reset,
    read_identity,
    read_statusword,
    set_operation_mode,
)
from hil.host.lockstep import LockstepNetwork
from hil.scheduler import Scheduler

simbus = pytest.importorskip("hil.bus.simbus")


def test_sequence_on_the_timed_medium() -> None:
    drive = EposDrive(1)
    network = LockstepNetwork(Scheduler([drive], medium=simbus.SimBus()))
    try:
        node = BaseNode402(1, eds_path())
        network.add_node(node)
        network.run_for(100)
        assert read_identity(node).product_code == 0x64200000
        assert set_operation_mode(node, MaxonMode.CURRENT) is MaxonMode.CURRENT
        apply_pdo_layout(node, CURRENT_MODE_SYNC)
        node.nmt.state = "OPERATIONAL"
        assert enable(node) == 0x0337
        node.rpdo[1][0x6040].raw = 0x000F
        node.rpdo[1][0x2030].raw = 300
        node.rpdo[1].transmit()
        for _ in range(5):
            network.sync.transmit()  # the TxPDOs have arrived when the call returns
            assert node.tpdo[1][0x6041].raw == 0x0337
            network.run_for(700)
        assert 100 < node.tpdo[2][0x6078].raw <= 300  # the current follows the set-point
        network.send_message(0x201, b"\x00")  # too short: fault
        network.run_for(1000)
        # The shaft turns: the drive may still ramp down in Fault Reaction Active; fault_reset waits for Fault.
        assert decode_state(read_statusword(node)) in (DriveState.FAULT_REACTION_ACTIVE, DriveState.FAULT)
        assert fault_reset(node) == 0x0340
        assert enable(node) == 0x0337
        assert disable(node) == 0x0340
    finally:
        network.disconnect()


def _cycle_network(deferred: bool) -> tuple[int, list[int]]:
    """Three drives in cyclic current mode on the timed medium; one SYNC cycle's time and its frame end times."""
    drives = [EposDrive(n) for n in (1, 2, 3)]
    network = LockstepNetwork(Scheduler(drives, medium=simbus.SimBus()))
    ends: list[int] = []
    network.taps.append(lambda frame: ends.append(frame.timestamp_us))
    try:
        network.run_for(100)
        nodes = []
        for n in (1, 2, 3):
            node = BaseNode402(n, eds_path())
            network.add_node(node)
            apply_pdo_layout(node, CURRENT_MODE_COMPACT)
            node.nmt.state = "OPERATIONAL"
            nodes.append(node)
        start = network.now_us
        ends.clear()
        network.sync.transmit()
        if deferred:
            with network.deferred():
                for node in nodes:
                    node.rpdo[1].transmit()
        else:
            for node in nodes:
                node.rpdo[1].transmit()
        return network.now_us - start, list(ends)
    finally:
        network.disconnect()


def test_deferred_sends_queue_the_frames_together() -> None:
    # SYNC (0 bytes), three 6-byte TxPDO1 (statusword + position), three 4-byte RxPDO1 (controlword + current):
    # queued together the RxPDOs follow each other on the wire, 90-ish us apart (a 4-byte frame with its
    # stuff bits and intermission); sent one by one each waits for the tick after the previous one's delivery.
    together_us, together_ends = _cycle_network(deferred=True)
    apart_us, _ = _cycle_network(deferred=False)
    assert len(together_ends) == 7
    rx_ends = together_ends[-3:]
    assert all(70 <= b - a <= 110 for a, b in zip(rx_ends, rx_ends[1:])), together_ends
    # The whole cycle fits in 1 ms only when deferred. Its ~0.66 ms of bus time come with the lockstep's tick
    # rounding: the SYNC is taken off the bus at the next tick (+100 us), the TxPDOs cross it up to ~+450 us
    # and reach the host at the tick after (+500 us), the RxPDOs follow from +600 to ~+860 us and the bus
    # counts as settled at +1000 us. Sent one by one, each RxPDO waits for the previous one: +1200 us.
    assert together_us <= 1000 < apart_us, (together_us, apart_us)
