"""The fault matrix (issue #8): each fault a host and its drives meet, with the drive's documented reaction
and the host's way back, asserted precisely. docs/robustness.md, section "Fault matrix", lists the cases.

Every case but one runs in lockstep (`fault_rig`): free-shaft EPOS2s on a SimBus (seeded where the fault is
on the bus), a python canopen host that configures them over SDO, arms their heartbeat consumer 0x1016 on
its own heartbeat (node 100, every 20 ms) and spins them at 1000 rpm with the cyclic current-mode loop
(`CyclicController`: SYNC every 1 ms, TxPDO position + speed, a proportional speed law, RxPDO current set
values). The killed host process runs over python-can-remote against the real-time emulator CLI.

What the drive must do when its master goes (reference 6.4 / 6.6, docs/modes.md "Protections"): EMCY
0x8130 with error register 0x11 at the end of the consumer (or life) time, the quick-stop ramp with 0x6085
(default 10000 rpm/s: 100 ms from 1000 rpm), then Fault with the power stage off; a fault reset is accepted
at once. None of the cases may end with a drive stuck (a state the host cannot leave) or a motor driven
without a master.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoCommunicationError

from canopen_dict import eds_path, load_dictionary
from epos.cia402.words import State402
from hil.bus.simbus import BusOffWindow, FaultConfig
from hil.host.controller import ControllerError, CycleSample
from hil.host.epos2 import (
    CURRENT_MODE_COMPACT,
    CURRENT_MODE_SYNC,
    Epos2Error,
    PdoLayout,
    disable,
    enable,
    fault_reset,
    read_statusword,
)
from hil.scheduler import HOST

from .fault_rig import (
    MASTER_NODE,
    PERIOD_US,
    SYNC_ID,
    Rig,
    make_rig,
    retry,
    sdo_read,
    sdo_write,
)

SPEED_RPM = 1000.0
CONSUMER_MS = 100  # five host heartbeats (20 ms): a lossy bus must lose four in a row to trip it
QUICK_STOP_RPM_S = 10_000  # 0x6085's EDS default, read back in the tests that rely on it
RAMP_US = int(SPEED_RPM / QUICK_STOP_RPM_S * 1e6)  # 100 ms from 1000 rpm
#: After the ramp's demand reaches 0 the drive waits for 0x606C to read 0 (the shaft within one count per
#: millisecond of rest); the velocity loop needs a few tens of ms to settle that far (test_master_loss.py).
SETTLE_US = 30_000
#: The EMCY waits on the bus at most for a frame in progress and a SYNC (2 x 135 bit times + intermission
#: at 1 Mbit/s) plus the other drive's EMCY of the same tick (135 us): its transmission starts within
#: 0.5 ms of the tick that raised it.
EMCY_QUEUE_US = 500
#: The speed law is proportional (no integral) and sees 0x606C in steps of one count (30 rpm): the free
#: shaft settles within about a count of the reference (1033 rpm seen), so 40 rpm.
SPEED_TOL_RPM = 40.0
COUNT_RPM = 30  # one 0x606C count: 1 qc per ms at 2000 qc per turn
FAULT_SW = 0x0308  # Fault, NMT Operational (bit 9)
ENABLED_SW = 0x0337  # Operation Enabled, NMT Operational
DISABLED_SW = 0x0340  # Switch On Disabled, NMT Operational


# -- helpers -------------------------------------------------------------------------------------------------


def spinning_rig(*, faults: FaultConfig | None = None, seed: int = 0, nodes: tuple[int, ...] = (1, 2),
                 consumer_ms: int = CONSUMER_MS, cycles: int = 200, sdo_attempts: int = 1,
                 layout: PdoLayout = CURRENT_MODE_COMPACT) -> Rig:
    """Configured, heartbeat armed, ``cycles`` of the cyclic loop run: both shafts at 1000 rpm."""
    rig = make_rig(nodes, faults=faults, seed=seed, sdo_attempts=sdo_attempts)
    controller = rig.controller_for(SPEED_RPM, layout)
    rig.heartbeat()  # the host's heartbeat producer runs from the start
    rig.watch_master(consumer_ms)
    rig.configure(controller)
    rig.start(controller)
    rig.run_cycles(controller, cycles)
    return rig


def assert_at_speed(rig: Rig) -> None:
    for node_id, speed in zip(rig.nodes, rig.speeds_rpm()):
        assert abs(speed - SPEED_RPM) < SPEED_TOL_RPM, (node_id, speed)


def statusword_frames(rig: Rig, node_id: int, since_us: int = 0) -> list[tuple[int, int]]:
    """(statusword, end of frame) of each TxPDO2 (the compact layout's statusword on change)."""
    return [(int.from_bytes(f.data[:2], "little"), f.timestamp_us) for f in rig.frames(0x280 + node_id, since_us)]


def fault_time_us(rig: Rig, node_id: int, since_us: int) -> int:
    """When the drive's statusword TxPDO showed Fault (0x0308) first after ``since_us``."""
    for sw, t in statusword_frames(rig, node_id, since_us):
        if sw == FAULT_SW:
            return t
    raise AssertionError(f"node {node_id}: no Fault statusword on the bus since {since_us} us")


def run_through_loss(rig: Rig, deadlines: dict[int, int], advance: Callable[[], object], until_us: int) -> dict[int, int]:
    """Call ``advance`` until ``until_us``; return each drive's 0x606C (rpm) read in the last millisecond
    before its ``deadlines`` entry: the measured speed the quick-stop ramp starts from."""
    speeds: dict[int, int] = {}
    while rig.now_us < until_us:
        for node_id, deadline_us in deadlines.items():
            if node_id not in speeds and rig.now_us >= deadline_us - PERIOD_US:
                speeds[node_id] = int(rig.drives[node_id].store.get(0x606C))
        advance()
    assert speeds.keys() == deadlines.keys()
    return speeds


def assert_master_loss_reaction(rig: Rig, node_id: int, deadline_us: int, speed_rpm: float, *, since_us: int = 0) -> int:
    """One EMCY 0x8130 / 0x11 started within EMCY_QUEUE_US of ``deadline_us``, the quick-stop ramp from
    ``speed_rpm`` (0x606C when the master went), Fault; returns the time Fault showed on the bus."""
    emcy = rig.emcy(node_id, since_us)
    assert [(code, reg) for code, reg, _ in emcy] == [(0x8130, 0x11)], emcy
    frame = rig.frames(0x80 + node_id, since_us)[0]
    start_us = rig.transmission_start_us(frame)
    assert deadline_us <= start_us <= deadline_us + EMCY_QUEUE_US, (node_id, start_us, deadline_us)
    t_fault = fault_time_us(rig, node_id, since_us)
    # The statusword went 0x0337 -> 0x031F (fault reaction, ramping) -> 0x0308: the ramp was taken.
    sws = [sw for sw, t in statusword_frames(rig, node_id, since_us) if t <= t_fault]
    assert sws[-2:] == [0x031F, FAULT_SW], [hex(s) for s in sws]
    # The ramp starts from the speed measured at the trip, within one 0x606C count (30 rpm, 3 ms of ramp)
    # of the one read in the millisecond before; Fault follows once the shaft is at rest.
    ramp_low_us = (abs(speed_rpm) - COUNT_RPM) / QUICK_STOP_RPM_S * 1e6
    ramp_high_us = (abs(speed_rpm) + COUNT_RPM) / QUICK_STOP_RPM_S * 1e6
    assert ramp_low_us <= t_fault - deadline_us <= ramp_high_us + SETTLE_US, (t_fault - deadline_us, speed_rpm)
    drive = rig.drives[node_id]
    assert drive.state_machine.transition_log[-2:] == (17, 18)  # fault reaction with the ramp, then Fault
    return t_fault


def assert_unpowered_at_rest(rig: Rig, node_id: int) -> None:
    drive = rig.drives[node_id]
    assert not drive.state_machine.power_enabled and not drive.power_stage.enabled
    assert drive.current_sample_a == 0.0  # the power stage is off: no winding current
    # Within one count per millisecond of rest (30 rpm at 2000 qc/turn) when the power went off; a free
    # shaft then coasts on its friction only.
    assert abs(rig.speeds_rpm()[list(rig.nodes).index(node_id)]) < COUNT_RPM


def history(node: BaseNode402) -> list[int]:
    count = int(node.sdo[0x1003][0].raw)
    return [int(node.sdo[0x1003][k].raw) for k in range(1, count + 1)]


def recover(rig: Rig, nodes: tuple[int, ...] | None = None, *, cycles: int = 200) -> None:
    """The host's way back for the faulted drives ``nodes`` (default all): heartbeat, fault reset (history
    emptied), zero set value, enable, then the cyclic loop again, at speed."""
    controller = rig.controller
    assert controller is not None
    rig.heartbeat()
    for node in (rig.nodes[n] for n in (nodes or tuple(rig.nodes))):
        assert retry(lambda node=node: fault_reset(node), failures=rig.sdo_failures) == DISABLED_SW
        # A set value left from before the fault (a streaming host's last one) would act at enabling.
        retry(lambda node=node: sdo_write(node, 0x2030, 0, 0), failures=rig.sdo_failures)
        controller._preload(node, 0)
        retry(lambda node=node: enable(node, halt=False), failures=rig.sdo_failures)
    rig.start(controller)
    rig.run_cycles(controller, cycles)
    assert_at_speed(rig)


# -- heartbeat or guarding lost --------------------------------------------------------------------------------


@pytest.mark.parametrize("host", ["silent", "streaming"])
def test_heartbeat_lost_quick_stops_to_fault_and_a_fault_reset_recovers(host: str) -> None:
    # "silent": the host process hangs (no SYNC, no PDO, no heartbeat). "streaming": only its heartbeat
    # thread died, the cyclic loop goes on sending SYNCs and set values; the drive must stop all the same.
    rig = spinning_rig()
    try:
        assert_at_speed(rig)
        assert int(rig.nodes[1].sdo[0x6085].raw) == QUICK_STOP_RPM_S
        controller = rig.controller
        assert controller is not None
        controller.stop_on_fault = False  # a streaming host that does not look at the statusword
        since = rig.now_us
        deadline = {n: rig.last_heartbeat_received_us(n) + CONSUMER_MS * 1000 for n in rig.nodes}
        until = since + CONSUMER_MS * 1000 + RAMP_US + 2 * SETTLE_US
        if host == "silent":
            speed = run_through_loss(rig, deadline, lambda: rig.idle(100), until)
        else:
            speed = run_through_loss(rig, deadline, lambda: rig.cycle(controller, heartbeat=False), until)
        for node_id, node in rig.nodes.items():
            assert_master_loss_reaction(rig, node_id, deadline[node_id], speed[node_id], since_us=since)
            assert_unpowered_at_rest(rig, node_id)
            assert int(node.sdo[0x6041].raw) == FAULT_SW
            assert int(node.sdo[0x1001].raw) == 0x11 and history(node) == [0x8130]
            assert int(node.sdo[0x6078].raw) == 0  # current actual
            assert rig.emcy_received(node_id) == [0x8130]  # the host heard it
        recover(rig)
        for node_id in rig.nodes:
            # The fault reset sends the 'error reset' EMCY 0x0000; nothing else since.
            assert [(c, r) for c, r, _ in rig.emcy(node_id, since)] == [(0x8130, 0x11), (0x0000, 0x00)]
        # The consumer watches again from the first heartbeat after the reset: a second loss trips it again.
        again = rig.now_us
        deadline = {n: rig.last_heartbeat_received_us(n) + CONSUMER_MS * 1000 for n in rig.nodes}
        speed = run_through_loss(rig, deadline, lambda: rig.idle(100), again + CONSUMER_MS * 1000 + RAMP_US + 2 * SETTLE_US)
        for node_id in rig.nodes:
            assert_master_loss_reaction(rig, node_id, deadline[node_id], speed[node_id], since_us=again)
    finally:
        rig.close()


def test_life_guarding_lost_quick_stops_to_fault() -> None:
    # Node guarding instead of the heartbeat: guard time 20 ms x life time factor 3 on each drive; the host
    # guards every 20 ms in its cycle, then stops. EMCY 0x8130 60 ms after the last guarding request.
    rig = make_rig((1,))
    try:
        controller = rig.controller_for(SPEED_RPM)
        node = rig.nodes[1]
        node.sdo[0x100C].raw = 20
        node.sdo[0x100D].raw = 3
        rig.configure(controller)
        rig.start(controller)
        for k in range(200):
            rig.cycle(controller, heartbeat=False)
            if k % 20 == 0:
                rig.network.send_message(0x701, b"", remote=True)
        assert_at_speed(rig)
        rtr = [f for f in rig.trace if f.can_id == 0x701 and f.rtr]
        answers = [f for f in rig.frames(0x701) if not f.rtr][1:]  # after the boot-up frame
        assert len(answers) == len(rtr) == 10 and {f.data[0] & 0x7F for f in answers} == {0x05}  # Operational
        assert [f.data[0] & 0x80 for f in answers[:4]] == [0x00, 0x80, 0x00, 0x80]  # the toggle bit
        since = rig.now_us
        deadline = -(-rtr[-1].timestamp_us // 100) * 100 + 60_000
        speed = run_through_loss(rig, {1: deadline}, lambda: rig.idle(100), since + 60_000 + RAMP_US + 2 * SETTLE_US)
        assert_master_loss_reaction(rig, 1, deadline, speed[1], since_us=since)
        assert_unpowered_at_rest(rig, 1)
        assert fault_reset(node) == DISABLED_SW
    finally:
        rig.close()


def test_without_a_consumer_or_guarding_the_drive_keeps_its_last_set_value() -> None:
    # Reference 6.6: with neither mechanism configured the EPOS2 has no way to notice its master's loss and
    # goes on with its last command. This is why every other case arms 0x1016: the host must.
    rig = make_rig((1,))
    try:
        controller = rig.controller_for(SPEED_RPM)
        rig.configure(controller)
        rig.start(controller)
        rig.run_cycles(controller, 200, heartbeat=False)
        assert_at_speed(rig)
        drive = rig.drives[1]
        held_ma = int(drive.store.get(0x2030))
        rig.idle(1_000_000)  # a second of silence
        assert drive.state_machine.state is State402.OPERATION_ENABLED and rig.emcy(1) == []
        assert int(drive.store.get(0x2030)) == held_ma and drive.power_stage.enabled
        assert drive.current_demand_a == pytest.approx(held_ma / 1000, abs=1e-12)  # still driven with it
    finally:
        rig.close()


# -- host process killed mid-motion ----------------------------------------------------------------------------

KILL_CONSUMER_MS = 200  # generous against a real-time emulator that stalls on a loaded machine
#: Wall-clock bound of every wait across processes (generous, as in tests/conformance/test_cli_remote.py).
WAIT_S = 10.0
#: The drive's heartbeat (0x1017 = 10 ms, simulation-time stamps) is the monitor's clock of the emulator.
#: The EMCY must come within the consumer time after the last drive heartbeat seen before the kill, plus
#: one heartbeat period, plus the transport's latency between the processes: 0.5 s is far above the
#: python-can-remote round trip (about 70 us) even on a loaded machine.
TRANSPORT_SLACK_US = 500_000


def _read_line(process: subprocess.Popen[str], timeout_s: float) -> str:
    """The child's next stdout line, or '' if none comes within ``timeout_s`` (a reader thread waits)."""
    lines: list[str] = []
    assert process.stdout is not None
    reader = threading.Thread(target=lambda: lines.append(process.stdout.readline()), daemon=True)  # type: ignore[union-attr]
    reader.start()
    reader.join(timeout_s)
    return lines[0].strip() if lines else ""


def _poll_speeds(nodes: dict[int, BaseNode402], done: Callable[[list[int]], bool]) -> list[int]:
    """Read 0x606C of every drive until ``done`` holds (bounded by WAIT_S of wall time)."""
    deadline = time.monotonic() + WAIT_S
    while True:
        speeds = [int(node.sdo[0x606C].raw) for node in nodes.values()]
        if done(speeds):
            return speeds
        assert time.monotonic() < deadline, f"speeds {speeds} after {WAIT_S} s"
        time.sleep(0.02)


@pytest.mark.interop
def test_host_process_killed_mid_motion_the_drives_stop(tmp_path: Path) -> None:
    from tests.conformance.test_cli_remote import REPO_ROOT, START_TIMEOUT_S, CliProcess, _env, _free_port
    from tests.conformance.test_realtime_virtual_bus import FrameLog

    port = _free_port()
    url = f"ws://127.0.0.1:{port}/"
    emulator = CliProcess(["emulate", "--nodes", "1,2", "--bus", f"remote:{url}", "--serve-remote"],
                          tmp_path / "emulator-stderr.txt")
    host: subprocess.Popen[str] | None = None
    host_stderr = (tmp_path / "host-stderr.txt").open("w")
    monitor = canopen.Network()
    monitor.NOTIFIER_CYCLE = 0.05
    try:
        emulator.wait_for_line("emulating", START_TIMEOUT_S)
        log = FrameLog()
        monitor.listeners.append(log)
        nodes = {n: BaseNode402(n, eds_path()) for n in (1, 2)}
        for node in nodes.values():
            node.sdo.RESPONSE_TIMEOUT = 2.0  # the real-time emulator may answer late on a loaded machine
            monitor.add_node(node)
        monitor.connect(interface="remote", channel=url, ignore_config=True)
        for node in nodes.values():
            node.sdo[0x1017].raw = 10  # the drives' heartbeats: the emulator's clock, seen from here
        host = subprocess.Popen(
            [sys.executable, "-m", "tests.robustness.fault_host_process", url, "--nodes", "1,2",
             "--consumer-ms", str(KILL_CONSUMER_MS), "--speed-rpm", str(int(SPEED_RPM))],
            cwd=REPO_ROOT, env=_env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=host_stderr, text=True,
        )  # fmt: skip
        assert _read_line(host, WAIT_S + 10.0) == "spinning", (tmp_path / "host-stderr.txt").read_text()
        for node in nodes.values():
            assert int(node.sdo[0x1016][1].raw) == (MASTER_NODE << 16) | KILL_CONSUMER_MS  # armed by the host
            assert int(node.sdo[0x6041].raw) & 0x006F == 0x0027  # Operation Enabled
        # Velocity mode overshoots the set value at first: wait (bounded) until both have settled near it, so
        # that the ramp the drives take after the kill starts from a known speed.
        speeds = _poll_speeds(nodes, lambda v: all(abs(x - SPEED_RPM) <= 2 * COUNT_RPM for x in v))
        before = log.mark()
        last_beat_us = max(round(f[2] * 1e6) for f in log.frames(0x701))
        os.kill(host.pid, signal.SIGKILL)
        assert host.wait(WAIT_S) == -signal.SIGKILL
        assert all(log.frames(0x80 + n) == [] for n in nodes)  # no EMCY while the host lived
        for n, node in nodes.items():
            emcy = log.wait_for(0x80 + n, lambda fs: len(fs) >= 1, start=before, timeout=WAIT_S)
            assert [f[1] for f in emcy] == [bytes([0x30, 0x81, 0x11, 0, 0, 0, 0, 0])]
            t_emcy = round(emcy[0][2] * 1e6)
            assert t_emcy - last_beat_us <= KILL_CONSUMER_MS * 1000 + 10_000 + TRANSPORT_SLACK_US
            # TxPDO1 (statusword on change, the EPOS2 default) stamped in simulation time: the ramp, then Fault.
            sws = log.wait_for(0x180 + n, lambda fs: any(f[1][:2] == b"\x08\x03" for f in fs), start=before,
                               timeout=WAIT_S)  # fmt: skip
            t_fault = next(round(f[2] * 1e6) for f in sws if f[1][:2] == b"\x08\x03")
            assert [f[1][:2] for f in sws] == [b"\x1f\x03", b"\x08\x03"]
            # The ramp starts from the speed measured at the trip: within two counts of the settled speed,
            # which the velocity loop holds while the drive waits for the consumer time.
            ramp_low_us = (min(speeds) - 2 * COUNT_RPM) / QUICK_STOP_RPM_S * 1e6
            ramp_high_us = (max(speeds) + 2 * COUNT_RPM) / QUICK_STOP_RPM_S * 1e6
            assert ramp_low_us <= t_fault - t_emcy <= ramp_high_us + SETTLE_US, (t_fault - t_emcy, speeds)
            print(f"node {n}: EMCY 0x8130 {(t_emcy - last_beat_us) / 1000:.1f} ms after the last drive heartbeat "
                  f"seen before the kill, Fault {(t_fault - t_emcy) / 1000:.1f} ms later (from {speeds} rpm)")
            assert int(node.sdo[0x6041].raw) == FAULT_SW
            assert abs(int(node.sdo[0x606C].raw)) <= 30 and int(node.sdo[0x6078].raw) == 0
            assert int(node.sdo[0x1003][1].raw) == 0x8130
            # A new master takes over: fault reset, and the drive is usable again.
            node.sdo[0x6040].raw = 0x0000
            node.sdo[0x6040].raw = 0x0080
            assert int(node.sdo[0x6041].raw) == DISABLED_SW
    finally:
        if host is not None and host.poll() is None:
            host.kill()
            host.wait(WAIT_S)
        if host is not None and host.stdout is not None:
            host.stdout.close()
        host_stderr.close()
        monitor.disconnect()  # before the server stops (python-can-remote caveat)
        try:
            code, last = emulator.interrupt()
        finally:
            emulator.close()
    assert code == 0 and "stopped at sim time" in last, emulator.stderr


# -- frame loss and delayed frames ------------------------------------------------------------------------------


def _tx_frames_received(rig: Rig, since_us: int) -> int:
    ids = (0x181, 0x182, 0x281, 0x282)  # CURRENT_MODE_SYNC: TxPDO1 and TxPDO2 of each drive, synchronous
    return sum(1 for f in rig.network.received if f.can_id in ids and f.timestamp_us >= since_us)


#: canopen sends one SDO request this often before it gives up, on the lossy buses below (a host setting:
#: ``SdoClient.MAX_RETRIES``). With 10 % frame loss an exchange fails with p = 0.19; four attempts all fail
#: with p = 1.3e-3, so the 200-odd exchanges of a configuration get through (the helpers retry the rest).
LOSSY_SDO_ATTEMPTS = 4


@pytest.mark.parametrize(("loss", "seed"), [(0.01, 11), (0.10, 12)], ids=["1%", "10%"])
def test_frame_loss_the_cyclic_run_completes_and_counts_what_it_missed(loss: float, seed: int) -> None:
    cycles = 500
    # The statusword must come with every SYNC on a lossy bus: sent only on change (CURRENT_MODE_COMPACT),
    # one lost frame leaves the host with a stale state (seen here: the loop stopped at once, its last
    # statusword of node 2 being Switched On, the Operation Enabled frame lost).
    rig = spinning_rig(faults=FaultConfig(drop_probability=loss), seed=seed, cycles=0,
                       sdo_attempts=LOSSY_SDO_ATTEMPTS, layout=CURRENT_MODE_SYNC)
    try:
        controller = rig.controller
        assert controller is not None
        # The configuration got through although SDO frames were lost: canopen sent those requests again.
        requests = sum(1 for f in rig.network.sent if 0x601 <= f.can_id <= 0x602)
        answers = sum(1 for f in rig.network.received if 0x581 <= f.can_id <= 0x582)
        assert requests > answers
        since = rig.now_us
        samples = rig.run_cycles(controller, cycles)
        assert len(samples) == cycles  # the run completes
        missing = sum(s.missing_pdos for s in samples)
        # What the loop counts is what the bus lost: each SYNC asks two TxPDOs of each drive.
        assert missing == 4 * cycles - _tx_frames_received(rig, since)
        assert missing > 0 and rig.bus.stats().dropped > 0
        # Losses cost the loop a cycle's measurement here and there, never the drives: no EMCY (four
        # heartbeats in a row would have to go), Operation Enabled, at speed.
        assert all(rig.emcy(n) == [] for n in rig.nodes)
        assert all(d.state_machine.state is State402.OPERATION_ENABLED for d in rig.drives.values())
        assert_at_speed(rig)
        # Not stuck: the host stops them (zero current, then disable, retried), and they are off.
        controller.hold(0)  # unconfirmed (RxPDO and SYNC may be lost): the disable below is what counts
        for node in rig.nodes.values():
            retry(lambda node=node: disable(node), failures=rig.sdo_failures)
            assert retry(lambda node=node: read_statusword(node)) == DISABLED_SW
        for drive in rig.drives.values():
            assert not drive.power_stage.enabled and drive.current_sample_a == 0.0
    finally:
        rig.close()


def test_sdo_under_10_percent_loss_times_out_aborts_and_a_retry_recovers() -> None:
    # canopen's default: one attempt per request. A lost request or answer is canopen's time-out, which
    # sends the server an abort 0x05040000 and raises; the EPOS2 helpers report "no SDO answer".
    rig = make_rig((1,), faults=FaultConfig(drop_probability=0.10), seed=21)
    try:
        node = rig.nodes[1]
        failures: list[Exception] = []
        values = []
        for k in range(200):
            value = 1000 + k  # 0x6081 profile velocity, rpm (no side effect): a write and its read-back
            retry(lambda value=value: sdo_write(node, 0x6081, 0, value), failures=failures)
            values.append(retry(lambda: sdo_read(node, 0x6081), failures=failures) == value)
        assert all(values)  # every retry recovered, with the right value
        assert len(failures) > 20  # p = 0.19 per exchange: about 95 expected in 500 exchanges
        assert all(isinstance(e, SdoCommunicationError) and "No SDO response" in str(e) for e in failures)
        aborts = [f for f in rig.network.sent if f.can_id == 0x601 and f.data[0] == 0x80]
        assert len(aborts) == len(failures)  # one client abort per time-out ...
        assert {bytes(f.data[4:]) for f in aborts} == {(0x05040000).to_bytes(4, "little")}  # ... "timed out"
        # The helper layer turns the same into Epos2Error naming the node and the object.
        with pytest.raises(Epos2Error, match=r"node 1: no SDO answer reading 0x6041:00"):
            for _ in range(100):  # bounded: a lost frame comes with p = 0.19 per read
                read_statusword(node)
        assert retry(lambda: read_statusword(node)) == 0x0140  # and a retry reads it
        # The drive was never confused: no EMCY, no transfer left open (aborts of expedited exchanges are
        # ignored by the server), its SDO server answers as before.
        assert rig.emcy(1) == [] and not rig.drives[1].sdo.transfer_open
    finally:
        rig.close()


def test_delayed_frames_the_cyclic_run_completes_late_cycles_counted() -> None:
    # 20 % of all frames wait up to 1.5 ms (software latency in a sender) before they contend for the bus.
    faults = FaultConfig(delay_probability=0.2, delay_min_us=0, delay_max_us=1500)
    rig = spinning_rig(faults=faults, seed=5, cycles=0)
    try:
        controller = rig.controller
        assert controller is not None
        samples = rig.run_cycles(controller, 500)
        assert len(samples) == 500
        stats = rig.bus.stats()
        assert stats.delayed > 0 and max(stats.max_latency_us.values()) > PERIOD_US
        # The lockstep host waits until the bus has settled, so a delayed TxPDO still arrives in its cycle
        # (none missing), but a cycle that starts after its slot is counted as late.
        assert sum(s.missing_pdos for s in samples) == 0
        late = sum(s.overrun for s in samples)
        assert 0 < late < 500
        assert all(d.state_machine.state is State402.OPERATION_ENABLED for d in rig.drives.values())
        assert all(rig.emcy(n) == [] for n in rig.nodes)
        assert_at_speed(rig)
    finally:
        rig.close()


# -- bus-off ------------------------------------------------------------------------------------------------


def test_host_bus_off_longer_than_the_consumer_time_stops_the_drives_and_the_host_recovers_them() -> None:
    # 300 ms bus-off of the host's controller: the consumer trips 100 ms after the last heartbeat, the ramp
    # takes another 100 ms; the window outlasts both, so the host comes back to drives in Fault.
    start_us, end_us = 600_000, 900_000
    rig = spinning_rig(faults=FaultConfig(bus_off=(BusOffWindow(HOST, start_us, end_us),)), cycles=0)
    try:
        controller = rig.controller
        assert controller is not None and rig.now_us < start_us - 100_000  # configured well before
        while rig.now_us < start_us:
            rig.cycle(controller)
        assert_at_speed(rig)
        deadline = {n: rig.last_heartbeat_received_us(n) + CONSUMER_MS * 1000 for n in rig.nodes}
        samples: list[CycleSample] = []

        def host_cycle() -> None:  # the host goes on: its frames are lost, it hears nothing
            sample = rig.cycle(controller)
            assert sample is not None
            samples.append(sample)

        speed = run_through_loss(rig, deadline, host_cycle, end_us - PERIOD_US)
        # Every TxPDO of the window missed; the host's statusword is the last one it heard.
        assert all(s.missing_pdos == 2 for s in samples[1:])
        assert all(int(sw) == ENABLED_SW for s in samples for sw in s.statusword)
        for node_id in rig.nodes:
            # On the bus: the master-loss reaction, as in the heartbeat case; the host heard none of it.
            assert_master_loss_reaction(rig, node_id, deadline[node_id], speed[node_id], since_us=start_us)
            assert_unpowered_at_rest(rig, node_id)
            assert rig.emcy_received(node_id) == []
        # After the window the next SYNC's TxPDO1 carries the statusword (compact layout): the host's first
        # cycle sees the Fault and its loop stops; it confirms the state over SDO and recovers the drives.
        with pytest.raises(ControllerError, match=r"FAULT \(statusword 0x0308\)"):
            rig.cycle(controller)
        for node in rig.nodes.values():
            assert read_statusword(node) == FAULT_SW and history(node) == [0x8130]
        recover(rig)
    finally:
        rig.close()


# -- SDO transfer aborted or timed out mid-way -------------------------------------------------------------------

SDO_SERVER_TIMEOUT_US = 500_000  # DriveConfig.sdo_timeout_us default
IPM_RECORD = 0x20C1  # 8 bytes, write-only: a segmented download
SERIAL_NUMBER = 0x2004  # 8 bytes, read-only: a segmented upload


def _sdo_answers(rig: Rig, since_us: int) -> list[tuple[bytes, int]]:
    return [(bytes(f.data), f.timestamp_us) for f in rig.frames(0x581, since_us)]


def test_sdo_download_abandoned_half_way_times_out_and_a_new_transfer_works() -> None:
    rig = make_rig((1,))
    try:
        node = rig.nodes[1]
        node.sdo[0x6060].raw = 7
        node.sdo[0x60C4][6].raw = 1  # the interpolation buffer takes records
        net = rig.network
        since = rig.now_us
        record = (1000).to_bytes(4, "little") + (60).to_bytes(3, "little") + bytes([100])
        net.send_message(0x601, bytes([0x21, 0xC1, 0x20, 0x00, 8, 0, 0, 0]))  # initiate, 8 bytes
        net.send_message(0x601, bytes([0x00]) + record[:7])  # segment 1 of 2, toggle 0
        t_last = -(-rig.frames(0x601)[-1].timestamp_us // 100) * 100  # the tick the server took it in
        assert [d for d, _ in _sdo_answers(rig, since)] == [
            bytes([0x60, 0xC1, 0x20, 0, 0, 0, 0, 0]), bytes([0x20, 0, 0, 0, 0, 0, 0, 0])
        ]
        net.run_for(SDO_SERVER_TIMEOUT_US + 10_000)  # the client has gone
        answers = _sdo_answers(rig, since)
        assert answers[2][0] == bytes([0x80, 0xC1, 0x20, 0x00]) + (0x05040000).to_bytes(4, "little")
        abort = rig.frames(0x581, since)[2]
        assert t_last + SDO_SERVER_TIMEOUT_US <= rig.transmission_start_us(abort) <= t_last + SDO_SERVER_TIMEOUT_US + 100
        assert len(answers) == 3  # once
        assert int(node.sdo[0x60C4][4].raw) == 0  # nothing was appended
        node.sdo.download(IPM_RECORD, 0, record)  # canopen: segmented, whole
        assert int(node.sdo[0x60C4][4].raw) == 1
        # Abandoned again, then a new transfer at once: the new initiate replaces the open one, which then
        # never times out.
        net.send_message(0x601, bytes([0x21, 0xC1, 0x20, 0x00, 8, 0, 0, 0]))
        net.send_message(0x601, bytes([0x00]) + record[:7])
        node.sdo.download(IPM_RECORD, 0, record)
        assert int(node.sdo[0x60C4][4].raw) == 2
        again = rig.now_us
        net.run_for(SDO_SERVER_TIMEOUT_US + 10_000)
        assert _sdo_answers(rig, again) == []
    finally:
        rig.close()


def test_sdo_upload_aborted_by_the_client_mid_way_ends_the_transfer() -> None:
    rig = make_rig((1,))
    try:
        node = rig.nodes[1]
        serial = bytes(node.sdo.upload(SERIAL_NUMBER, 0))
        assert len(serial) == 8  # UINT64: two segments (7 + 1 bytes)
        net = rig.network
        since = rig.now_us
        net.send_message(0x601, bytes([0x40, 0x04, 0x20, 0x00, 0, 0, 0, 0]))  # initiate upload
        net.send_message(0x601, bytes([0x60, 0, 0, 0, 0, 0, 0, 0]))  # first segment
        net.send_message(0x601, bytes([0x80, 0x04, 0x20, 0x00]) + (0x08000000).to_bytes(4, "little"))  # abort
        answers = _sdo_answers(rig, since)
        assert [d[0] for d, _ in answers] == [0x41, 0x00]  # the abort is not answered
        assert answers[0][0] == bytes([0x41, 0x04, 0x20, 0x00, 8, 0, 0, 0]) and answers[1][0][1:] == serial[:7]
        net.send_message(0x601, bytes([0x70, 0, 0, 0, 0, 0, 0, 0]))  # the next segment: no transfer any more
        assert _sdo_answers(rig, since)[2][0][0] == 0x80
        assert _sdo_answers(rig, since)[2][0][4:] == (0x05040001).to_bytes(4, "little")
        assert bytes(node.sdo.upload(SERIAL_NUMBER, 0)) == serial  # a new transfer works
        later = rig.now_us
        net.run_for(SDO_SERVER_TIMEOUT_US + 10_000)
        assert _sdo_answers(rig, later) == []  # no time-out of the ended transfer
    finally:
        rig.close()


# -- node reset during motion -----------------------------------------------------------------------------------


def test_nmt_reset_node_during_motion_reboots_unpowered_and_the_host_reconfigures() -> None:
    rig = spinning_rig()
    try:
        assert_at_speed(rig)
        controller = rig.controller
        assert controller is not None
        node, drive = rig.nodes[1], rig.drives[1]
        since = rig.now_us
        node.nmt.send_command(0x81)  # reset node 1 only
        boot = rig.frames(0x701, since)
        assert [(f.data, f.rtr) for f in boot] == [(b"\x00", False)]  # the boot-up frame
        assert drive.state_machine.state is State402.SWITCH_ON_DISABLED
        assert not drive.power_stage.enabled
        rig.network.run_for(PERIOD_US)
        assert drive.current_sample_a == 0.0  # within 1 ms: no current (the power stage is off)
        speed_after = rig.speeds_rpm()[0]
        assert 0 < speed_after <= SPEED_RPM + SPEED_TOL_RPM  # coasting, not driven
        assert node.nmt.state == "PRE-OPERATIONAL"  # canopen saw the boot-up
        assert int(node.sdo[0x6041].raw) == 0x0140  # Switch On Disabled, Pre-operational
        # Unsaved configuration is gone: the consumer, the mode, the PDO layout.
        defaults = load_dictionary(1)
        for index, sub in ((0x1016, 1), (0x6060, 0), (0x1A00, 1), (0x1A00, 0), (0x1800, 1)):
            assert sdo_read(node, index, sub) == defaults.entry(index, sub).default, hex(index)
        assert int(node.sdo[0x1A00][1].raw) == 0x60410010  # TxPDO1: the statusword alone, as shipped
        # The loop sees node 1's TxPDO missing from then on; node 2 goes on undisturbed.
        controller.stop_on_fault = False
        samples = rig.run_cycles(controller, 50)
        assert all(s.missing_pdos == 1 for s in samples)
        assert rig.drives[2].state_machine.state is State402.OPERATION_ENABLED and rig.emcy(2) == []
        assert rig.emcy(1) == [] and rig.speeds_rpm()[0] < speed_after  # no drive torque: it only slows
        # The host reconfigures the reset drive and re-enables it.
        rig.watch_master(CONSUMER_MS)
        controller.stop_on_fault = True
        rig.configure(controller, [node])
        rig.start(controller)
        rig.run_cycles(controller, 300)
        assert_at_speed(rig)
        assert rig.emcy(1) == [] and rig.emcy(2) == []
    finally:
        rig.close()


# -- SYNC jitter and a missed SYNC -------------------------------------------------------------------------------


def _applied_sequence(rig: Rig, *, skip: int | None = None, slots: int = 40) -> tuple[dict[int, int], list[int]]:
    """Slot k (k ms from now): the SYNC (none in slot ``skip``), then RxPDO1 (synchronous) with s_k = 20 (k + 1) mA.

    Returns what 0x2030 held right after each slot's SYNC, and each SYNC's end of frame relative to its
    slot's start (us). Checks on the way that the set value sent is not applied before a SYNC.
    """
    node, drive = rig.nodes[1], rig.drives[1]
    net = rig.network
    applied: dict[int, int] = {}
    start = rig.now_us
    for k in range(slots):
        net.run_until(start + k * PERIOD_US)
        if k != skip:
            net.sync.transmit()
            applied[k] = int(drive.store.get(0x2030))
        held = int(drive.store.get(0x2030))
        node.rpdo[1][0x2030].raw = 20 * (k + 1)
        node.rpdo[1].transmit()
        assert int(drive.store.get(0x2030)) == held  # received, buffered, not applied
        if k % 20 == 0:
            rig.heartbeat()
    offsets = [(f.timestamp_us - start) % PERIOD_US for f in rig.frames(SYNC_ID, start)]
    return applied, offsets


@pytest.mark.parametrize("jitter", [False, True], ids=["steady", "jitter"])
def test_sync_jitter_changes_the_timing_not_what_is_applied(jitter: bool) -> None:
    faults = FaultConfig(delay_probability=1.0, delay_min_us=0, delay_max_us=400, affected_ids=frozenset({SYNC_ID}))
    rig = make_rig((1,), faults=faults if jitter else None, seed=3)
    try:
        controller = rig.controller_for(SPEED_RPM)
        rig.heartbeat()
        rig.watch_master(CONSUMER_MS)
        rig.configure(controller)
        since = rig.now_us
        applied, offsets = _applied_sequence(rig)
        assert applied == {k: 20 * k for k in range(40)}  # slot k's SYNC applies s_(k-1), sent in slot k - 1
        if jitter:
            # Each SYNC waits 0..400 us before it contends, then reaches its end of frame 48 bit times later.
            assert len(set(offsets)) > 10 and 48 <= min(offsets) and max(offsets) <= 400 + 48
        else:
            assert set(offsets) == {48}  # end of frame 48 us after the slot starts, in every slot
        assert len(rig.frames(0x181, since)) == 40  # one TxPDO1 per SYNC
        assert rig.emcy(1) == [] and rig.drives[1].state_machine.state is State402.OPERATION_ENABLED
    finally:
        rig.close()


def test_a_missed_sync_holds_the_previous_set_value_and_sync_loss_alone_is_no_fault() -> None:
    rig = make_rig((1,))
    try:
        controller = rig.controller_for(SPEED_RPM)
        rig.heartbeat()
        rig.watch_master(CONSUMER_MS)
        rig.configure(controller)
        drive = rig.drives[1]
        since = rig.now_us
        applied, _ = _applied_sequence(rig, skip=20)
        # Slot 20 has no SYNC: s_18 = 380 mA, applied in slot 19, is held for two periods; s_19 = 400 mA,
        # replaced in the RxPDO buffer by s_20 before any SYNC came, is never applied; slot 21 applies s_20.
        assert sorted(applied) == [k for k in range(40) if k != 20]
        assert [applied[k] for k in (18, 19, 21, 22)] == [360, 380, 420, 440]
        assert 400 not in applied.values()
        # No TxPDO for the missing slot, and no reaction to it: the EPOS2 does not watch the SYNC.
        assert len(rig.frames(0x181, since)) == 39
        assert rig.emcy(1) == [] and drive.state_machine.state is State402.OPERATION_ENABLED
        # SYNCs stop for good while the heartbeat goes on: the drive holds the last set value (the master is
        # alive and may mean it).
        held = int(drive.store.get(0x2030))
        for _ in range(10):
            rig.heartbeat()
            rig.network.run_for(20 * PERIOD_US - 100)
        assert int(drive.store.get(0x2030)) == held and drive.current_demand_a == pytest.approx(held / 1000)
        assert rig.emcy(1) == [] and drive.state_machine.state is State402.OPERATION_ENABLED
        # Then the heartbeat stops as well: the consumer trips (the master is gone), and the motor stops.
        deadline = rig.last_heartbeat_received_us(1) + CONSUMER_MS * 1000
        since = rig.now_us
        rig.idle(CONSUMER_MS * 1000 + 400_000)  # the shaft is faster than 1000 rpm by now: a longer ramp
        emcy = rig.emcy(1, since)
        assert [(c, r) for c, r, _ in emcy] == [(0x8130, 0x11)]
        assert deadline <= rig.transmission_start_us(rig.frames(0x81, since)[0]) <= deadline + EMCY_QUEUE_US
        assert drive.state_machine.state is State402.FAULT
        assert_unpowered_at_rest(rig, 1)
    finally:
        rig.close()


# -- supply voltage drop ---------------------------------------------------------------------------------------

UNDERVOLTAGE_V = 8.0  # below DriveConfig.undervoltage_v (10 V)


def test_supply_drop_during_motion_faults_0x3220_and_reset_is_refused_until_the_supply_is_back() -> None:
    rig = spinning_rig()
    try:
        assert_at_speed(rig)
        controller = rig.controller
        assert controller is not None
        node, drive = rig.nodes[1], rig.drives[1]
        rig.network.run_for(300)  # off the millisecond grid: the check runs at the next 1 kHz sample
        t_drop = rig.now_us
        drive.set_supply_voltage(UNDERVOLTAGE_V)
        with pytest.raises(ControllerError) as info:
            for _ in range(5):
                rig.cycle(controller)
        assert info.value.node_id == 1 and info.value.statusword == FAULT_SW  # the loop sees it next cycle
        controller.hold(0)  # what CyclicController.run does on the error: 0 mA to every drive
        emcy = rig.emcy(1, t_drop)
        assert [(c, r) for c, r, _ in emcy] == [(0x3220, 0x05)]  # voltage + generic
        sample_us = math.ceil(t_drop / 1000) * 1000
        assert sample_us <= rig.transmission_start_us(rig.frames(0x81, t_drop)[0]) <= sample_us + EMCY_QUEUE_US
        # "disable" class: straight to Fault, no ramp (0x0337 -> 0x0308), power stage off at once.
        assert [sw for sw, _ in statusword_frames(rig, 1, t_drop)] == [FAULT_SW]
        assert drive.state_machine.transition_log[-2:] == (17, 18)
        assert not drive.power_stage.enabled and drive.current_sample_a == 0.0
        assert rig.emcy(2) == [] and rig.drives[2].state_machine.state is State402.OPERATION_ENABLED
        # The cause persists: the fault reset is refused, as often as it is tried; no second EMCY.
        for _ in range(3):
            rig.heartbeat()  # the host is alive meanwhile
            with pytest.raises(Epos2Error, match="FAULT"):
                fault_reset(node, max_polls=5)
        assert read_statusword(node) == FAULT_SW and drive.fault_persists
        assert history(node) == [0x3220] and int(node.sdo[0x1001].raw) == 0x05
        assert len(rig.emcy(1, t_drop)) == 1
        # Supply back: the reset is accepted (the 'error reset' EMCY follows), the host re-enables.
        drive.set_supply_voltage(24.0)
        rig.network.run_for(PERIOD_US)
        assert not drive.fault_persists
        recover(rig, (1,))
        assert [c for c, _, _ in rig.emcy(1, t_drop)] == [0x3220, 0x0000]
    finally:
        rig.close()
