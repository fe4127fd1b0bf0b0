"""NMT, heartbeat, PDO remapping with SYNC cycles, CiA 402 and EMCY, driven by python canopen."""

from __future__ import annotations

import canopen
import pytest

from .conftest import Bench, make_bench


def heartbeat_states(bench: Bench, node_id: int) -> list[int]:
    return [f.data[0] for f in bench.frames_from(0x700 + node_id)]


def test_boot_up_frame_at_power_on(bench3: Bench) -> None:
    for n in (1, 2, 3):
        boot = bench3.frames_from(0x700 + n)
        assert [(f.timestamp_us, f.data) for f in boot] == [(0, b"\x00")]
        assert bench3.nodes[n].nmt.state == "PRE-OPERATIONAL"


def test_nmt_transitions_seen_in_heartbeat(bench: Bench) -> None:
    node = bench.nodes[1]
    node.sdo[0x1017].raw = 10  # heartbeat every 10 ms
    for command, state in (("OPERATIONAL", 0x05), ("STOPPED", 0x04), ("PRE-OPERATIONAL", 0x7F), ("OPERATIONAL", 0x05)):
        node.nmt.state = command
        bench.network.run_for(10_000)
        assert heartbeat_states(bench, 1)[-1] == state, command


def test_stopped_node_answers_no_sdo(bench: Bench) -> None:
    node = bench.nodes[1]
    node.nmt.state = "STOPPED"
    before = len(bench.frames_from(0x581))
    bench.network.send_message(0x601, bytes([0x40, 0x00, 0x10, 0, 0, 0, 0, 0]))
    bench.network.run_for(1000)
    assert len(bench.frames_from(0x581)) == before


def test_broadcast_nmt_reaches_every_node(bench3: Bench) -> None:
    bench3.network.nmt.send_command(0x01)  # start all nodes (node 0 broadcast)
    for n in (1, 2, 3):
        assert bench3.drives[n].nmt.state.name == "OPERATIONAL"
    bench3.network.nmt.send_command(0x82)  # reset communication, all
    for n in (1, 2, 3):
        boot = bench3.frames_from(0x700 + n)
        assert [f.data for f in boot] == [b"\x00", b"\x00"]
        assert bench3.drives[n].nmt.state.name == "PRE_OPERATIONAL"


def test_reset_node_sends_boot_up_and_restores_defaults(bench: Bench) -> None:
    node = bench.nodes[1]
    node.sdo[0x1017].raw = 33
    node.nmt.send_command(0x81)
    bench.network.run_for(100)
    assert [f.data for f in bench.frames_from(0x701)][-1] == b"\x00"
    assert node.sdo[0x1017].raw == 0


def test_heartbeat_period_in_simulated_time(bench: Bench) -> None:
    node = bench.nodes[1]
    node.sdo[0x1017].raw = 50
    start = len(bench.frames_from(0x701))
    bench.network.run_for(1_000_000)
    stamps = [f.timestamp_us for f in bench.frames_from(0x701)[start:]]
    assert len(stamps) >= 20
    assert {b - a for a, b in zip(stamps, stamps[1:])} == {50_000}
    # canopen's NMT master saw the same instants (timestamps are simulation seconds).
    assert node.nmt.timestamp == pytest.approx(stamps[-1] * 1e-6)


def test_node_guarding_answers_with_toggle(bench: Bench) -> None:
    for _ in range(3):
        bench.network.send_message(0x701, b"", remote=True)
    answers = [f.data[0] for f in bench.frames_from(0x701)][1:]  # after the boot-up
    assert answers == [0x7F, 0xFF, 0x7F]


def test_life_guarding_loss_faults_with_emcy_0x8130(bench: Bench) -> None:
    node = bench.nodes[1]
    node.sdo[0x100C].raw = 100  # guard time 100 ms
    node.sdo[0x100D].raw = 3  # life time 300 ms
    bench.network.send_message(0x701, b"", remote=True)
    bench.network.run_for(299_000)
    assert not bench.frames_from(0x81)
    bench.network.run_for(2_000)
    emcy = bench.frames_from(0x81)
    assert [f.data[:3] for f in emcy] == [bytes([0x30, 0x81, 0x11])]
    assert node.sdo[0x6041].raw & 0x6F == 0x08  # fault


def test_remap_pdos_then_sync_cycles_carry_mapped_values(bench: Bench) -> None:
    node = bench.nodes[1]
    drive = bench.drives[1]
    node.tpdo.read()
    node.rpdo.read()
    # TxPDO1: statusword + position actual, synchronous.
    node.tpdo[1].clear()
    node.tpdo[1].add_variable(0x6041)
    node.tpdo[1].add_variable(0x6064)
    node.tpdo[1].trans_type = 1
    node.tpdo[1].enabled = True
    # TxPDO2: current actual + velocity actual, synchronous.
    node.tpdo[2].clear()
    node.tpdo[2].add_variable(0x6078)
    node.tpdo[2].add_variable(0x606C)
    node.tpdo[2].trans_type = 1
    node.tpdo[2].enabled = True
    # RxPDO1: controlword + current set-point, synchronous.
    node.rpdo[1].clear()
    node.rpdo[1].add_variable(0x6040)
    node.rpdo[1].add_variable(0x2030)
    node.rpdo[1].trans_type = 1
    node.rpdo[1].enabled = True
    node.tpdo.save()
    node.rpdo.save()
    assert node.sdo[0x1A00][0].raw == 2 and node.sdo[0x1A00][1].raw == 0x60410010 and node.sdo[0x1A00][2].raw == 0x60640020
    assert node.sdo[0x1600][2].raw == 0x20300010
    node.sdo[0x6060].raw = -3
    node.sdo[0x60F6][1].raw = 644  # seed 003 current-loop gains (0.644 V/A, 2236 V/(A s))
    node.sdo[0x60F6][2].raw = 2236
    node.nmt.state = "OPERATIONAL"

    net = bench.network
    sw = []
    for controlword in (0x0006, 0x000F, 0x000F):
        node.rpdo[1]["Controlword"].raw = controlword
        node.rpdo[1]["Current Mode Setting Value"].raw = 0
        node.rpdo[1].transmit()
        net.run_for(900)
        net.sync.transmit()
        net.run_for(3000)
        sw.append(node.tpdo[1]["Statusword"].raw)
    # Synchronous RxPDO data is applied at the SYNC, after the TxPDOs of that SYNC were
    # sampled: each command shows in the statusword of the following SYNC.
    assert sw == [0x0340, 0x0321, 0x0337]
    # A current set-point over the RxPDO: 500 mA, applied at the next SYNC, not before.
    node.rpdo[1]["Controlword"].raw = 0x000F
    node.rpdo[1]["Current Mode Setting Value"].raw = 500
    node.rpdo[1].transmit()
    net.run_for(900)
    assert drive.current_demand_a == 0.0
    positions = []
    for _ in range(20):
        net.sync.transmit()
        net.run_for(900)
        positions.append(node.tpdo[1]["Position Actual Value"].raw)
    assert drive.current_demand_a == pytest.approx(0.5)
    current_ma = node.tpdo[2]["Current Actual Value"].raw
    # 0.975 x 500 mA while the free shaft accelerates (seed 003: final value 0.9747 of the step)
    assert abs(current_ma - 487) <= 2
    assert node.tpdo[2]["Velocity Actual Value"].raw > 0
    # The shaft starts from rest: 0.5 A x 30.2 mN m/A on 157 g cm^2 turns it ~0.17 rad (~55 qc) in 19 ms.
    assert positions == sorted(positions) and positions[0] == 0 and 40 <= positions[-1] <= 70
    # Every TxPDO frame carries exactly the bytes canopen decoded (statusword, position).
    last = bench.frames_from(0x181)[-1]
    assert last.data == (0x0337).to_bytes(2, "little") + positions[-1].to_bytes(4, "little", signed=True)


def test_tpdo_sampled_at_sync_not_later(bench: Bench) -> None:
    node = bench.nodes[1]
    node.tpdo.read()
    node.tpdo[3].clear()
    node.tpdo[3].add_variable(0x6041)
    node.tpdo[3].trans_type = 1
    node.tpdo[3].enabled = True
    node.tpdo.save()
    node.nmt.state = "OPERATIONAL"
    bench.network.sync.transmit()
    sync_t = [f.timestamp_us for f in bench.network.sent if f.can_id == 0x80][-1]
    tpdo3 = bench.frames_from(0x381)
    assert len(tpdo3) == 1 and tpdo3[0].timestamp_us == sync_t + 0  # answered in the tick of the SYNC
    assert tpdo3[0].data == (0x0340).to_bytes(2, "little")


def test_base_node_402_reaches_operation_enabled(bench: Bench) -> None:
    node = bench.nodes[1]
    node.sdo[0x6060].raw = -3
    assert node.state == "SWITCH ON DISABLED"
    node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED"
    assert bench.drives[1].state_machine.power_enabled
    node.state = "SWITCH ON DISABLED"
    assert node.sdo[0x6041].raw == 0x0140


def test_modes_not_emulated_are_refused_and_the_default_mode_enables(bench: Bench) -> None:
    node = bench.nodes[1]
    # Diagnostic mode is not emulated (value range); master encoder and step/direction need pulse inputs the
    # emulator does not wire (parameter incompatibility, docs/modes.md).
    for mode, code in ((-4, 0x06090030), (-5, 0x06040043), (-6, 0x06040043)):
        with pytest.raises(canopen.SdoAbortedError) as info:
            node.sdo[0x6060].raw = mode
        assert info.value.code == code
    assert node.sdo[0x6061].raw == 1  # the EDS default, profile position, is kept
    node.sdo[0x6040].raw = 0x0006
    node.sdo[0x6040].raw = 0x0007
    node.sdo[0x6040].raw = 0x000F
    bench.network.run_for(5000)
    assert node.sdo[0x6041].raw == 0x0537  # operation enabled, target reached (standing at its position)


def test_short_rxpdo_faults_with_emcy_and_fault_reset_clears(bench: Bench) -> None:
    node = bench.nodes[1]
    node.sdo[0x6060].raw = -3
    node.nmt.state = "OPERATIONAL"
    node.state = "OPERATION ENABLED"
    bench.network.send_message(0x401, b"\x0f\x00")  # RxPDO3 maps 6 bytes; 2 are too few
    emcy = bench.frames_from(0x81)
    assert [f.data for f in emcy] == [bytes([0x10, 0x82, 0x11, 0, 0, 0, 0, 0])]
    assert node.emcy.active[-1].code == 0x8210
    bench.network.run_for(1000)
    assert node.sdo[0x6041].raw & 0x6F == 0x08  # fault
    assert node.sdo[0x1001].raw == 0x11
    assert node.sdo[0x1003][0].raw == 1 and node.sdo[0x1003][1].raw == 0x8210
    node.sdo[0x6040].raw = 0x0000
    node.sdo[0x6040].raw = 0x0080  # fault reset (rising edge of bit 7)
    bench.network.run_for(1000)
    assert node.sdo[0x6041].raw & 0x6F == 0x40  # switch on disabled
    assert node.sdo[0x1001].raw == 0
    assert bench.frames_from(0x81)[-1].data == bytes(8)  # EMCY 'error reset'
    node.sdo[0x1003][0].raw = 0  # clear the history, as VCS_ClearFault does
    assert node.sdo[0x1003][0].raw == 0 and node.sdo[0x1003][1].raw == 0


def test_data_frame_on_own_tpdo_cob_id_gives_emcy_0x8150() -> None:
    bench = make_bench((1,))
    bench.nodes[1].nmt.state = "OPERATIONAL"
    bench.network.send_message(0x181, b"\x00\x00")
    assert [f.data[:2] for f in bench.frames_from(0x81)] == [bytes([0x50, 0x81])]


def test_heartbeat_consumer_timeout_faults(bench3: Bench) -> None:
    # Node 2 watches node 3's heartbeat (30 ms); node 3 produces every 10 ms, then stops.
    n2, n3 = bench3.nodes[2], bench3.nodes[3]
    n2.sdo[0x1016][1].raw = (3 << 16) | 30
    n3.sdo[0x1017].raw = 10
    bench3.network.run_for(100_000)
    assert not bench3.frames_from(0x82)
    n3.sdo[0x1017].raw = 0
    bench3.network.run_for(40_000)
    assert [f.data[:2] for f in bench3.frames_from(0x82)] == [bytes([0x30, 0x81])]


def test_frames_for_other_nodes_are_ignored(bench: Bench) -> None:
    before = list(bench.network.received)
    bench.network.send_message(0x602, bytes([0x40, 0x00, 0x10, 0, 0, 0, 0, 0]))
    bench.network.send_message(0x000, bytes([0x01, 0x05]))
    bench.network.run_for(1000)
    assert bench.network.received == before
    assert bench.drives[1].nmt.state.name == "PRE_OPERATIONAL"
