"""The emulator and a python canopen master as separate processes on a real SocketCAN ``vcan0``.

Three kinds of test, in this order:

1. The bus edge in this process (:class:`hil.bus.BusPort` on ``socketcan:vcan0``): kernel timestamps kept
   apart from simulation time, a refused send (``ENOBUFS``) counted, an interface that goes down counted on
   send and receive, error frames counted.
2. :class:`TestSession`: one ``python -m hil.cli emulate --nodes 1,2,3 --bus socketcan:vcan0`` process, a
   python canopen master in this process, and can-utils' ``candump`` recording everything from before
   either starts: boot-up, SDO, PDO remap with SYNC cycles, heartbeat, EMCY on a short RxPDO, ``cansend``
   injecting NMT, malformed SDO requests and an error frame; last, the candump log is parsed back with
   python-can's ``LogReader`` and compared with the master's own view, frame for frame.
3. A second emulator process that is flooded with ``cangen`` and whose interface goes down and up again.

The closed-loop run of a seed scenario over vcan (emulator and host processes, SYNC-stepped) is in
test_vcan_scenario.py.

Every wait is a bounded poll; the bounds are generous because inside the CI's emulated VM Python runs 10 to 30
times slower (the emulator then cannot keep up with the wall clock: simulation time runs slower, overruns are
counted, nothing else changes). Natively every wait ends within milliseconds. Subprocesses are stopped with
SIGINT (as Ctrl-C does) and killed by their pid if still alive after a deadline.

The master's bus is built with ``receive_own_messages=True``: the kernel then hands it its own frames among the
others, so its view is the whole bus, as candump's is. (On vcan python-can marks every frame ``is_rx=False``:
all of them were made on this host.) Over SocketCAN every received frame carries the kernel's receive time
(wall clock); the emulator's simulation time never reaches the wire.
"""

from __future__ import annotations

import errno
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import canopen
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos.frames import CanFrame
from hil.bus import BusPort, from_message, open_bus
from hil.recorder import read_trace, write_trace

from .conftest import IFACE

pytestmark = pytest.mark.socketcan

REPO_ROOT = Path(__file__).resolve().parents[2]
NODE_IDS = (1, 2, 3)
START_TIMEOUT_S = 240.0  # the emulator imports numpy and scipy: under a second natively, up to a minute in the VM
STOP_TIMEOUT_S = 30.0
WAIT_S = 30.0  # upper bound on every poll
SDO_TIMEOUT_S = 10.0  # canopen's default 0.3 s is too short for the emulated VM
SUMMARY = re.compile(
    r"^epos-hil: stopped at sim time (?P<sim>\d+\.\d{6}) s \(interrupted\): frames in (?P<fin>\d+), "
    r"out (?P<fout>\d+), send errors (?P<errors>\d+), overruns (?P<overruns>\d+) \(max lateness [\d.]+ ms\)$"
)
#: Lines the emulator may log on stderr while it carries on (hil.bus.adapter's warnings).
CARRY_ON_WARNINGS = ("send failed (", "receive failed (", "error frame received (", "frame rejected (")


def poll(condition: Callable[[], bool], what: str, timeout: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)


# -- the master's view of the bus ---------------------------------------------------------------------------


def frame_key(msg: can.Message) -> tuple[Any, ...]:
    """What a candump log keeps of a frame. python-can's candump reader turns a logged error frame into a bare
    ``Message(is_error_frame=True)``, so error frames compare by their kind only."""
    if msg.is_error_frame:
        return ("error frame",)
    data = b"" if msg.is_remote_frame else bytes(msg.data)
    return (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.dlc, data)


class FrameLog(can.Listener):
    """Every frame the master's bus receives (its own ones too), in arrival order; waits are bounded polls."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.messages: list[can.Message] = []
        self.errors: list[Exception] = []

    def on_message_received(self, msg: can.Message) -> None:
        # A copy: canopen keeps the data of a received PDO as its map's buffer and writes the next values into
        # it (this bus receives the master's own RxPDOs too).
        copy = can.Message(
            timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, dlc=msg.dlc,
            data=None if msg.is_remote_frame else bytes(msg.data), channel=msg.channel, is_rx=msg.is_rx,
            check=False,
        )
        with self._cond:
            self.messages.append(copy)
            self._cond.notify_all()

    def on_error(self, exc: Exception) -> None:
        # Recorded, and handled, so that python-can's Notifier thread does not die with an unhandled exception
        # when SocketCAN reports ENETDOWN (canopen's Network still refuses to send afterwards, see the test of
        # the interface going down).
        with self._cond:
            self.errors.append(exc)

    def mark(self) -> int:
        with self._cond:
            return len(self.messages)

    def snapshot(self) -> list[can.Message]:
        with self._cond:
            return list(self.messages)

    def data(self, can_id: int, start: int = 0) -> list[can.Message]:
        """Data frames on ``can_id`` from position ``start`` on."""
        with self._cond:
            return [m for m in self.messages[start:] if _is_data(m, can_id)]

    def wait_for(
        self,
        can_id: int,
        predicate: Callable[[list[can.Message]], bool],
        *,
        start: int = 0,
        timeout: float = WAIT_S,
    ) -> list[can.Message]:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                frames = [m for m in self.messages[start:] if _is_data(m, can_id)]
                if predicate(frames):
                    return frames
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    shown = [bytes(m.data).hex() for m in frames[-10:]]
                    raise AssertionError(f"no frames on 0x{can_id:03X} as expected within {timeout} s: {shown}")
                self._cond.wait(remaining)


def _is_data(msg: can.Message, can_id: int) -> bool:
    return msg.arbitration_id == can_id and not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id)


@dataclass
class Master:
    network: canopen.Network
    nodes: dict[int, BaseNode402]
    log: FrameLog

    def reset_node(self, node_id: int) -> None:
        """NMT reset node: the drive reloads its defaults and sends a boot-up frame."""
        start = self.log.mark()
        self.nodes[node_id].nmt.send_command(0x81)
        self.log.wait_for(0x700 + node_id, lambda fs: any(bytes(f.data) == b"\x00" for f in fs), start=start)


def connect_master(node_ids: Sequence[int]) -> Master:
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05  # bounds disconnect() (default 1 s)
    log = FrameLog()
    network.listeners.append(log)  # after canopen's own listener: a frame is logged once canopen has handled it
    nodes = {}
    for n in node_ids:
        node = BaseNode402(n, eds_path())
        node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
        network.add_node(node)
        nodes[n] = node
    network.connect(interface="socketcan", channel=IFACE, receive_own_messages=True, ignore_config=True)
    return Master(network, nodes, log)


# -- processes ----------------------------------------------------------------------------------------------


def _stop(proc: subprocess.Popen[Any], what: str) -> int:
    """SIGINT, then wait; kill by pid if it does not stop in time. Returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(STOP_TIMEOUT_S)
        raise AssertionError(f"{what} (pid {proc.pid}) did not stop within {STOP_TIMEOUT_S} s of SIGINT") from None


class EmulatorProcess:
    """``python -m hil.cli emulate --nodes .. --bus socketcan:vcan0``; stdout read by a thread, stderr to a file."""

    def __init__(self, node_ids: Sequence[int], stderr_path: Path) -> None:
        self._stderr_path = stderr_path
        self._stderr = stderr_path.open("w")
        self._cond = threading.Condition()
        self._lines: list[str] = []
        self._eof = False
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")])))
        nodes = ",".join(map(str, node_ids))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hil.cli", "emulate", "--nodes", nodes, "--bus", f"socketcan:{IFACE}"],
            cwd=REPO_ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, name=f"emulator-stdout:{self.proc.pid}", daemon=True)
        self._reader.start()
        try:
            line = self.wait_for_line("emulating", START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise
        assert f"node(s) {nodes} on socketcan:{IFACE}" in line, line

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self._lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    @property
    def stderr(self) -> str:
        self._stderr.flush()
        return self._stderr_path.read_text()

    def wait_for_line(self, text: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for line in self._lines:
                    if text in line:
                        return line
                remaining = deadline - time.monotonic()
                if self._eof or remaining <= 0:
                    break
                self._cond.wait(remaining)
        raise AssertionError(f"no line with {text!r} on the emulator's stdout within {timeout} s "
                             f"(exit code {self.proc.poll()}); stdout {self._lines}, stderr {self.stderr!r}")

    def check_running(self) -> None:
        code = self.proc.poll()
        assert code is None, f"the emulator exited with {code}; stderr {self.stderr!r}"

    def stop(self) -> dict[str, float]:
        """Ctrl-C; checks a clean exit and returns the figures of its summary line."""
        try:
            code = _stop(self.proc, "the emulator")
            self._reader.join(STOP_TIMEOUT_S)
            stderr = self.stderr
            assert code == 0, stderr
            assert "Traceback" not in stderr, stderr
            unexpected = [line for line in stderr.splitlines() if not line.startswith(CARRY_ON_WARNINGS)]
            assert unexpected == [], stderr
            last = self._lines[-1] if self._lines else ""
            match = SUMMARY.match(last)
            assert match is not None, last
            return {key: float(value) for key, value in match.groupdict().items()}
        finally:
            self.close()

    def close(self) -> None:
        """Kill the process (by its pid) if it is still alive and release the pipes. Idempotent."""
        try:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(STOP_TIMEOUT_S)
        finally:
            self._reader.join(STOP_TIMEOUT_S)
            if self.proc.stdout is not None:
                self.proc.stdout.close()
            self._stderr.close()


class Candump:
    """can-utils' ``candump -L vcan0,0:0,#1FFFFFFF``: every frame (the error mask takes error frames too) in
    candump's log format, one line each, on its stdout, which a thread copies to ``directory/candump.log``.

    ``-L`` rather than ``-l``: both write the same log format, but ``-l`` writes its own file, block-buffered,
    so a test cannot tell when candump has caught up, and candump drops whatever is still queued in its socket
    when it is stopped (a frame was seen missing that way); ``-L`` flushes every line, so the test waits until
    candump has logged as many frames as the master saw before it stops it. candump prints nothing when it
    starts: probe frames (0x7E0 'READY'), sent before the master connects, tell when it listens; they are the
    first :attr:`probes` lines of the log.
    """

    def __init__(self, tools: dict[str, str], directory: Path) -> None:
        self.path = directory / "candump.log"
        self._out = self.path.open("w")
        self._stderr_path = directory / "candump.stderr"
        self._stderr = self._stderr_path.open("w")
        self._cond = threading.Condition()
        self._lines = 0
        self.proc = subprocess.Popen(
            [tools["candump"], "-L", f"{IFACE},0:0,#1FFFFFFF"], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=self._stderr, text=True,
        )
        self._reader = threading.Thread(target=self._read, name=f"candump-stdout:{self.proc.pid}", daemon=True)
        self._reader.start()
        self.probes = 0
        try:
            deadline = time.monotonic() + WAIT_S
            while self.lines == 0:
                assert time.monotonic() < deadline, f"candump logged none of {self.probes} probe frames"
                assert self.proc.poll() is None, (
                    f"candump exited with {self.proc.returncode}: {self._stderr_path.read_text()!r}")
                cansend(tools["cansend"], "7E0#5245414459")
                self.probes += 1
                self.wait_for_lines(1, timeout=0.5, check=False)
            self.wait_for_lines(self.probes)  # every probe sent is logged before the master connects
        except BaseException:
            self.stop()
            raise

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._out.write(line)
            self._out.flush()
            with self._cond:
                self._lines += 1
                self._cond.notify_all()

    @property
    def lines(self) -> int:
        with self._cond:
            return self._lines

    def wait_for_lines(self, count: int, timeout: float = WAIT_S, check: bool = True) -> None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._lines < count:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    if check:
                        raise AssertionError(f"candump logged {self._lines} frames, not {count}, within {timeout} s")
                    return
                self._cond.wait(remaining)

    def stop(self) -> Path:
        """Stop candump (SIGINT, by its pid) and return the log's path. Idempotent."""
        try:
            if self.proc.returncode is None:
                code = _stop(self.proc, "candump")
                assert code == 0, self._stderr_path.read_text()
        finally:
            self._reader.join(STOP_TIMEOUT_S)
            if self.proc.stdout is not None:
                self.proc.stdout.close()
            self._out.close()
            self._stderr.close()
        return self.path


def cansend(tool: str, frame: str) -> None:
    subprocess.run([tool, IFACE, frame], check=True, timeout=STOP_TIMEOUT_S, stdin=subprocess.DEVNULL)


def ip_link_set(ip: str, state: str) -> None:
    subprocess.run([ip, "link", "set", IFACE, state], check=True, timeout=STOP_TIMEOUT_S, stdin=subprocess.DEVNULL)


# -- 1. the bus edge in this process ------------------------------------------------------------------------


@pytest.fixture
def bus_pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """Two SocketCAN buses on vcan0 (ours for the BusPort, theirs as the peer), filtered to 0x7E0..0x7EF and
    error frames, so that nothing else on the bus gets in the way."""
    ours, theirs = open_bus(f"socketcan:{IFACE}"), open_bus(f"socketcan:{IFACE}")
    try:
        for bus in (ours, theirs):
            bus.set_filters([{"can_id": 0x7E0, "can_mask": 0x7F0, "extended": False}])
            while bus.recv(0) is not None:
                pass
        yield ours, theirs
    finally:
        ours.shutdown()
        theirs.shutdown()


def _recv_all(bus: can.BusABC, count: int, timeout: float = WAIT_S) -> list[can.Message]:
    received: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(received) < count and time.monotonic() < deadline:
        msg = bus.recv(timeout=0.1)
        if msg is not None:
            received.append(msg)
    return received


def _drain_until(port: BusPort, count: int, now_us: int = 0, timeout: float = WAIT_S) -> list[Any]:
    """Drain ``port`` (stamping with ``now_us``) until ``count`` frames came, or the time-out."""
    drained: list[Any] = []
    deadline = time.monotonic() + timeout
    while len(drained) < count and time.monotonic() < deadline:
        drained.extend(port.drain(now_us))
        time.sleep(0.005)
    return drained


def test_bus_port_stamps_simulation_time_and_keeps_kernel_time_apart(bus_pair: tuple[can.BusABC, can.BusABC]) -> None:
    ours, theirs = bus_pair
    port = BusPort(ours)
    before = time.time()
    theirs.send(can.Message(arbitration_id=0x7E1, is_extended_id=False, data=b"\x01\x02", timestamp=5.0))
    received = _drain_until(port, 1, now_us=4_200)
    after = time.time()
    assert [r.frame for r in received] == [CanFrame(0x7E1, b"\x01\x02", timestamp_us=4_200)]
    # The kernel's receive time (CLOCK_REALTIME), kept apart; the sender's 5.0 does not cross the wire.
    assert before - 1.0 <= received[0].bus_timestamp_s <= after + 1.0
    assert port.send(CanFrame(0x7E2, b"\x03", timestamp_us=300))
    (msg,) = _recv_all(theirs, 1)
    assert (msg.arbitration_id, bytes(msg.data)) == (0x7E2, b"\x03")
    assert msg.timestamp > before - 1.0  # stamped by the kernel, not with the frame's 300 us of simulation time
    assert (port.frames_in, port.frames_out, port.send_errors, port.receive_errors) == (1, 1, 0, 0)


class _SocketRefusingSends:
    """A python-can SocketCAN bus's own socket, whose next ``refusals`` sends fail with ``ENOBUFS``.

    vcan never refuses a frame (it has no transmit queue: every frame is looped back at once), so the errno a
    real controller gives for a full queue is injected here, at the socket call; everything above it is
    python-can's real SocketCAN send path and our BusPort.
    """

    def __init__(self, sock: Any, refusals: int) -> None:
        self._sock = sock
        self.refusals = refusals

    def fileno(self) -> int:
        return int(self._sock.fileno())

    def send(self, data: bytes, *args: Any) -> int:
        if self.refusals > 0:
            self.refusals -= 1
            raise OSError(errno.ENOBUFS, os.strerror(errno.ENOBUFS))
        return int(self._sock.send(data, *args))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)


def test_bus_port_counts_a_full_transmit_queue_and_carries_on(bus_pair: tuple[can.BusABC, can.BusABC]) -> None:
    ours, theirs = bus_pair
    real_socket = ours.socket  # type: ignore[attr-defined]
    ours.socket = _SocketRefusingSends(real_socket, refusals=3)  # type: ignore[attr-defined]
    try:
        port = BusPort(ours)
        sent = [port.send(CanFrame(0x7E3, bytes([k]), timestamp_us=100 * k)) for k in range(5)]
    finally:
        ours.socket = real_socket  # type: ignore[attr-defined]
    assert sent == [False, False, False, True, True]  # counted, not raised; the refused frames are lost
    assert (port.send_errors, port.frames_out) == (3, 2)
    assert [bytes(m.data) for m in _recv_all(theirs, 2)] == [b"\x03", b"\x04"]


def test_bus_port_counts_errors_while_the_interface_is_down(
    bus_pair: tuple[can.BusABC, can.BusABC], ip_link: str
) -> None:
    ours, theirs = bus_pair
    port = BusPort(ours)
    ip_link_set(ip_link, "down")
    try:
        # SocketCAN reports ENETDOWN once to each bound socket (its pending socket error), to whichever
        # call comes first: here a receive. Sends fail with ENETDOWN as long as the interface is down.
        assert port.drain(0) == []
        assert port.drain(0) == []
        assert port.send(CanFrame(0x7E4, b"\x01")) is False
        assert (port.send_errors, port.receive_errors) == (1, 1)
    finally:
        ip_link_set(ip_link, "up")
    try:
        theirs.recv(0)  # the peer's socket has its ENETDOWN pending too
    except can.CanOperationError as exc:
        assert exc.error_code == errno.ENETDOWN
    assert port.send(CanFrame(0x7E5, b"\x02"))
    assert [bytes(m.data) for m in _recv_all(theirs, 1)] == [b"\x02"]
    theirs.send(can.Message(arbitration_id=0x7E6, is_extended_id=False, data=b"\x03"))
    assert [r.frame.data for r in _drain_until(port, 1)] == [b"\x03"]
    assert (port.frames_out, port.frames_in, port.send_errors, port.receive_errors) == (1, 1, 1, 1)


def test_bus_port_counts_error_frames_and_passes_them_on(bus_pair: tuple[can.BusABC, can.BusABC]) -> None:
    ours, theirs = bus_pair
    port = BusPort(ours)
    # An error frame of class CAN_ERR_PROT (0x008), protocol violation 'form' (0x02); python-can sets CAN_ERR_FLAG.
    error = bytes([0, 0, 2, 0, 0, 0, 0, 0])
    theirs.send(can.Message(arbitration_id=0x008, is_extended_id=False, is_error_frame=True, data=error))
    theirs.send(can.Message(arbitration_id=0x7E7, is_extended_id=False, data=b"\x04"))
    assert [r.frame for r in _drain_until(port, 2, now_us=700)] == [
        CanFrame(0x008, error, timestamp_us=700, error=True),
        CanFrame(0x7E7, b"\x04", timestamp_us=700),
    ]
    assert (port.error_frames, port.frames_in, port.frames_rejected) == (1, 2, 0)


# -- 2. one emulator process, the master and candump --------------------------------------------------------


@dataclass
class Session:
    master: Master
    emulator: EmulatorProcess
    candump: Candump
    tools: dict[str, str]
    started_wall_s: float


@pytest.fixture(scope="class")
def session(can_utils: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> Iterator[Session]:
    tmp = tmp_path_factory.mktemp("vcan-session")
    candump = Candump(can_utils, tmp)  # first: it records everything that follows
    try:
        master = connect_master(NODE_IDS)  # before the drives power on, to hear their boot-up frames
        try:
            started = time.time()
            emulator = EmulatorProcess(NODE_IDS, tmp / "emulator.stderr")
            try:
                yield Session(master, emulator, candump, can_utils, started)
            except BaseException:
                emulator.close()
                raise
            figures = emulator.stop()
            assert figures["fin"] > 0 and figures["fout"] > 0 and figures["errors"] == 0
        finally:
            master.network.disconnect()
    finally:
        candump.stop()


class TestSession:
    """The session's tests; each leaves the drives it used as it found them (NMT reset node)."""

    def test_boot_up_at_power_on_and_after_reset_node(self, session: Session) -> None:
        log = session.master.log
        for n in NODE_IDS:
            frames = log.wait_for(0x700 + n, lambda fs: len(fs) >= 1)
            assert bytes(frames[0].data) == b"\x00"
            # Stamped by the kernel on reception (wall clock), not with the drive's simulation time 0.
            assert session.started_wall_s - 1.0 <= frames[0].timestamp <= time.time() + 1.0
            poll(lambda n=n: session.master.nodes[n].nmt.state == "PRE-OPERATIONAL", f"node {n} pre-operational")
        start = log.mark()
        session.master.reset_node(2)
        assert [bytes(f.data) for f in log.data(0x702, start)] == [b"\x00"]
        assert session.master.nodes[1].sdo[0x1000].raw == 0x00020192  # a round trip later...
        assert log.data(0x701, start) == [] and log.data(0x703, start) == []  # ...the others stayed silent
        session.emulator.check_running()

    def test_sdo_reads_writes_and_aborts(self, session: Session) -> None:
        for n in NODE_IDS:
            node = session.master.nodes[n]
            for index, sub in ((0x1000, 0), (0x1008, 0), (0x1014, 0), (0x1017, 0), (0x1018, 1), (0x1018, 2),
                               (0x1200, 1), (0x1200, 2), (0x1400, 1), (0x1800, 1), (0x1A00, 1), (0x6060, 0)):
                entry = node.object_dictionary[index]
                var = entry if sub == 0 and isinstance(entry, canopen.objectdictionary.ODVariable) else entry[sub]
                assert node.sdo.upload(index, sub) == var.encode_raw(var.default), f"node {n} 0x{index:04X}:{sub}"
        node = session.master.nodes[1]
        assert node.sdo[0x1008].raw == "EPOS2"  # a segmented upload
        assert node.sdo[0x1014].raw == 0x81 and session.master.nodes[3].sdo[0x1014].raw == 0x83
        node.sdo[0x1017].raw = 250
        assert node.sdo[0x1017].raw == 250
        node.sdo[0x60F6][1].raw = 644
        assert node.sdo[0x60F6][1].raw == 644
        for index, sub, data, code in (
            (0x6041, 0, b"\x00\x00", 0x06010002),  # write to a read-only object
            (0x1234, 0, b"\x00", 0x06020000),  # no such object
            (0x1017, 0, b"\x01\x00\x00", 0x06070012),  # UINT16 written with 3 bytes
        ):
            with pytest.raises(canopen.SdoAbortedError) as info:
                node.sdo.download(index, sub, data)
            assert info.value.code == code
        assert node.sdo[0x6041].raw == 0x0140  # unchanged: switch on disabled
        session.master.reset_node(1)
        assert node.sdo[0x1017].raw == 0 and node.sdo[0x60F6][1].raw == 300  # defaults again

    def test_heartbeat_and_nmt_from_the_master(self, session: Session) -> None:
        log = session.master.log
        node = session.master.nodes[3]
        start = log.mark()
        node.sdo[0x1017].raw = 20
        frames = log.wait_for(0x703, lambda fs: len(fs) >= 7, start=start)
        assert {bytes(f.data) for f in frames} == {b"\x7f"}
        # Simulation time never runs ahead of the wall clock by more than one batch (1 ms): five heartbeat
        # periods (100 ms of simulation time) take at least about as long on the kernel's clock (much longer
        # when the emulator cannot keep up). 10 ms allow for a first heartbeat sent late.
        stamps = [f.timestamp for f in frames[1:7]]
        assert stamps[-1] - stamps[0] >= 0.100 - 0.001 - 0.010, stamps
        for command, state in (("OPERATIONAL", 0x05), ("PRE-OPERATIONAL", 0x7F)):
            start = log.mark()
            node.nmt.state = command
            frames = log.wait_for(0x703, lambda fs, s=state: [f.data[0] for f in fs].count(s) >= 3, start=start)
            states = [f.data[0] for f in frames]
            assert states[states.index(state):] == [state] * len(states[states.index(state):]), command
            poll(lambda c=command: node.nmt.state == c, f"canopen's NMT state {command}")
        start = log.mark()
        node.sdo[0x1017].raw = 0
        answered = log.mark()
        time.sleep(0.5)
        assert len(log.data(0x703, answered)) <= 1  # at most one heartbeat was already on its way
        assert log.data(0x701, start) == [] and log.data(0x702, start) == []
        session.master.reset_node(3)

    def test_pdo_remap_then_sync_cycles_carry_the_mapped_values(self, session: Session) -> None:
        master, log = session.master, session.master.log
        node = master.nodes[1]
        for pdo_map in (node.tpdo[1], node.tpdo[2], node.rpdo[1]):
            pdo_map.read()
        node.tpdo[1].clear()
        node.tpdo[1].add_variable(0x6041)  # statusword
        node.tpdo[1].add_variable(0x6064)  # position actual value
        node.tpdo[2].clear()
        node.tpdo[2].add_variable(0x6078)  # current actual value
        node.tpdo[2].add_variable(0x606C)  # velocity actual value
        node.rpdo[1].clear()
        node.rpdo[1].add_variable(0x6040)  # controlword
        node.rpdo[1].add_variable(0x2030)  # current mode setting value
        for pdo_map in (node.tpdo[1], node.tpdo[2], node.rpdo[1]):
            pdo_map.trans_type = 1
            pdo_map.enabled = True
            pdo_map.save()
        assert [node.sdo[0x1A00][k].raw for k in range(3)] == [2, 0x60410010, 0x60640020]
        assert [node.sdo[0x1600][k].raw for k in range(3)] == [2, 0x60400010, 0x20300010]
        node.sdo[0x6060].raw = -3
        node.sdo[0x60F6][1].raw = 644  # seed 003 current-loop gains
        node.sdo[0x60F6][2].raw = 2236
        node.nmt.state = "OPERATIONAL"
        # The drive carries out NMT commands after the other frames of the tick they arrive in (an SDO request
        # in the same tick is still answered from pre-operational): wait for the statusword's 'remote' bit, so
        # that the first RxPDO and SYNC find it operational.
        poll(lambda: node.sdo[0x6041].raw == 0x0340, "statusword 0x0340 (remote: NMT operational)")

        def cycle(controlword: int, current_ma: int) -> tuple[bytes, bytes]:
            node.rpdo[1]["Controlword"].raw = controlword
            node.rpdo[1]["Current Mode Setting Value"].raw = current_ma
            start = log.mark()
            node.rpdo[1].transmit()
            master.network.sync.transmit()
            tpdo1 = log.wait_for(0x181, lambda fs: len(fs) >= 1, start=start)
            tpdo2 = log.wait_for(0x281, lambda fs: len(fs) >= 1, start=start)
            assert len(tpdo1) == 1 and len(tpdo2) == 1  # one of each per SYNC
            return bytes(tpdo1[0].data), bytes(tpdo2[0].data)

        def statusword(controlword: int) -> int:
            return int.from_bytes(cycle(controlword, 0)[0][:2], "little")

        # Synchronous RxPDO data is applied at the SYNC, after that SYNC's TxPDOs were sampled: each
        # command shows in the statusword of the following SYNC.
        assert [statusword(0x0006), statusword(0x000F)] == [0x0340, 0x0321]  # switch on disabled, ready
        # Then switched on (statusword & 0x6F = 0x23; bits 14 and 4 show the power stage's refresh and its
        # voltage coming up) for less than 4 ms of simulation time, and operation enabled: how many SYNCs that
        # spans depends on how fast they follow each other.
        states = [statusword(0x000F)]
        while states[-1] != 0x0337 and len(states) < 100:
            time.sleep(0.002)
            states.append(statusword(0x000F))
        assert states[-1] == 0x0337 and all(s & 0x6F == 0x23 for s in states[:-1]), [hex(s) for s in states]
        cycle(0x000F, 500)  # 500 mA, applied at this SYNC
        positions, currents = [], []
        for _ in range(15):
            time.sleep(0.01)
            tpdo1, tpdo2 = cycle(0x000F, 500)
            assert int.from_bytes(tpdo1[:2], "little") == 0x0337
            positions.append(int.from_bytes(tpdo1[2:6], "little", signed=True))
            currents.append(int.from_bytes(tpdo2[:2], "little", signed=True))
            velocity = int.from_bytes(tpdo2[2:6], "little", signed=True)
        # canopen decoded the same bytes into its maps.
        assert node.tpdo[1]["Position Actual Value"].raw == positions[-1]
        assert node.tpdo[2]["Current Actual Value"].raw == currents[-1]
        # 0.975 x 500 mA while the free shaft accelerates (seed 003): the loop settles within 2 ms of the step,
        # and the plateau lasts about 0.8 s; these SYNCs fall inside it.
        assert all(abs(ma - 487) <= 3 for ma in currents[2:]), currents
        assert positions == sorted(positions) and positions[-1] > positions[0], positions
        assert velocity > 0
        cycle(0x0000, 0)  # disable voltage
        master.reset_node(1)
        for k in range(2):  # the default mapping again
            assert node.sdo[0x1A00][k].raw == node.object_dictionary[0x1A00][k].default

    def test_short_rxpdo_faults_with_emcy_and_fault_reset_clears(self, session: Session) -> None:
        master, log = session.master, session.master.log
        node = master.nodes[2]
        node.sdo[0x6060].raw = -3
        node.nmt.state = "OPERATIONAL"
        node.sdo[0x6040].raw = 0x0006
        node.sdo[0x6040].raw = 0x000F
        poll(lambda: node.sdo[0x6041].raw & 0x6F == 0x27, "operation enabled")
        start = log.mark()
        master.network.send_message(0x402, b"\x0f\x00")  # RxPDO3 maps 6 bytes; 2 are too few
        emcy = log.wait_for(0x82, lambda fs: len(fs) >= 1, start=start)
        assert bytes(emcy[0].data) == bytes([0x10, 0x82, 0x11, 0, 0, 0, 0, 0])  # 0x8210 PDO length, register 0x11
        poll(lambda: any(e.code == 0x8210 for e in node.emcy.active), "EMCY 0x8210 in canopen's node.emcy")
        poll(lambda: node.sdo[0x6041].raw & 0x6F == 0x08, "the fault state")
        assert node.sdo[0x1001].raw == 0x11 and node.sdo[0x1003][1].raw == 0x8210
        node.sdo[0x6040].raw = 0x0000
        node.sdo[0x6040].raw = 0x0080  # fault reset
        poll(lambda: node.sdo[0x6041].raw & 0x6F == 0x40, "switch on disabled after the fault reset")
        assert bytes(log.data(0x82, start)[-1].data) == bytes(8)  # EMCY 'error reset'
        assert node.sdo[0x1001].raw == 0
        master.reset_node(2)

    def test_cansend_nmt_start_node(self, session: Session) -> None:
        log = session.master.log
        node = session.master.nodes[3]
        node.sdo[0x1017].raw = 20
        for frame, state, name in (("000#0103", 0x05, "OPERATIONAL"), ("000#8003", 0x7F, "PRE-OPERATIONAL")):
            start = log.mark()
            cansend(session.tools["cansend"], frame)  # NMT start node 3 / enter pre-operational
            frames = log.wait_for(0x703, lambda fs, s=state: [f.data[0] for f in fs].count(s) >= 3, start=start)
            states = [f.data[0] for f in frames]
            assert states[states.index(state):] == [state] * len(states[states.index(state):]), frame
            poll(lambda n=name: node.nmt.state == n, f"canopen's NMT state {name}")
            assert [bytes(m.data) for m in log.data(0x000, start)] == [bytes.fromhex(frame[4:])]  # cansend's
        session.master.reset_node(3)

    def test_cansend_short_sdo_request_is_ignored(self, session: Session) -> None:
        log = session.master.log
        start = log.mark()
        cansend(session.tools["cansend"], "603#400010")  # an upload of 0x1000:00 cut to 3 bytes
        assert session.master.nodes[3].sdo[0x1000].raw == 0x00020192
        # EPOS2 (as emulated): SDO frames of other than 8 bytes are dropped without an answer; the only
        # answer on 0x583 is the one to the master's proper request that followed.
        answers = [bytes(m.data) for m in log.data(0x583, start)]
        assert answers == [bytes([0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00])]

    def test_cansend_unknown_command_specifier_aborts(self, session: Session) -> None:
        log = session.master.log
        for request, expected in (
            # ccs 7 is undefined: abort 0x05040001, naming 0x0000:00 as no transfer is open.
            ("603#E000000000000000", bytes([0x80, 0x00, 0x00, 0x00, 0x01, 0x00, 0x04, 0x05])),
            # ccs 5, block upload of 0x1000:00: not supported by the EPOS2, same abort, naming the object.
            ("603#A400100000000000", bytes([0x80, 0x00, 0x10, 0x00, 0x01, 0x00, 0x04, 0x05])),
        ):
            start = log.mark()
            cansend(session.tools["cansend"], request)
            answers = log.wait_for(0x583, lambda fs: len(fs) >= 1, start=start)
            assert [bytes(m.data) for m in answers] == [expected], request
        assert session.master.nodes[3].sdo[0x1018][1].raw == 0xFB  # the server is fine

    def test_cansend_error_frame_is_reported_not_fatal(self, session: Session) -> None:
        log = session.master.log
        start = log.mark()
        # A bus error (CAN_ERR_FLAG | CAN_ERR_BUSERROR), protocol violation 'form'.
        cansend(session.tools["cansend"], "20000080#0000020000000000")
        poll(lambda: "error frame received (1 so far)" in session.emulator.stderr, "the emulator's report")
        assert "class 0x00000080, data 00 00 02 00 00 00 00 00" in session.emulator.stderr
        assert [m.is_error_frame for m in log.snapshot()[start:]][:1] == [True]
        assert session.master.nodes[1].sdo[0x1000].raw == 0x00020192
        session.emulator.check_running()

    def test_candump_log_parses_back_and_matches_the_master_frame_for_frame(
        self, session: Session, tmp_path: Path
    ) -> None:
        """Runs last in the class: the log then holds the whole session (it is complete whenever it runs)."""
        master, candump = session.master, session.candump
        assert master.nodes[1].sdo[0x1000].raw == 0x00020192  # a last exchange; then the bus is quiet
        seen = _settled(master.log)
        candump.wait_for_lines(candump.probes + len(seen))
        path = candump.stop()
        logged = list(can.LogReader(str(path)))
        assert [frame_key(m) for m in logged[: candump.probes]] == [(0x7E0, False, False, 5, b"READY")] * candump.probes
        logged = logged[candump.probes:]
        seen = _settled(master.log)
        assert len(seen) >= 5  # at least the boot-ups and the last exchange; about 400 after the whole class
        # Frame for frame: the same frames, each with the same kernel timestamp (stamped once per frame as it
        # went through vcan0; candump keeps microseconds, python-can nanoseconds). Arrival order is compared
        # through these timestamps, not line by line: on an SMP kernel two frames sent from two CPUs at the same
        # moment can reach two sockets in different orders.
        assert _unpaired(logged, seen) == ([], []), _first_difference(logged, seen)
        assert {m.channel for m in logged if not m.is_error_frame} == {IFACE}  # the reader drops an error frame's
        # After the whole class: the master's own frames (NMT, SYNC, SDO requests, RxPDOs), the drives' (boot-up
        # and heartbeat, SDO answers, TxPDOs, EMCY) and cansend's (NMT, SDO, an error frame).
        assert {frame_key(m)[0] for m in logged} >= {0x601, 0x581, 0x701, 0x702, 0x703}
        # Written again through hil.recorder (python-can's candump writer), the master's view parses back to the
        # same frames.
        frames = [from_message(m, round(m.timestamp * 1e6)).frame for m in seen]
        rewritten = read_trace(write_trace(frames, tmp_path / "master.log", channel=IFACE))
        assert [frame_key(m) for m in rewritten] == [frame_key(m) for m in seen]


def _unpaired(
    logged: list[can.Message], seen: list[can.Message], tolerance_s: float = 2e-6
) -> tuple[list[tuple[Any, ...]], list[tuple[Any, ...]]]:
    """Frames of ``logged`` and of ``seen`` that have no partner with the same content and kernel timestamp."""
    stamps: dict[tuple[Any, ...], list[float]] = {}
    for msg in seen:
        stamps.setdefault(frame_key(msg), []).append(float(msg.timestamp))
    alone = []
    for msg in logged:
        candidates = stamps.get(frame_key(msg), [])
        match = next((k for k, t in enumerate(candidates) if abs(t - msg.timestamp) < tolerance_s), None)
        if match is None:
            alone.append((msg.timestamp, frame_key(msg)))
        else:
            candidates.pop(match)
    return alone, [(t, key) for key, left in stamps.items() for t in left]


def _settled(log: FrameLog, quiet_s: float = 0.5) -> list[can.Message]:
    """The master's view once no frame has arrived for ``quiet_s`` (bounded)."""
    deadline = time.monotonic() + WAIT_S
    count = log.mark()
    while True:
        time.sleep(quiet_s)
        now = log.mark()
        if now == count or time.monotonic() > deadline:
            return log.snapshot()
        count = now


def _first_difference(logged: list[can.Message], seen: list[can.Message]) -> str:
    alone_logged, alone_seen = _unpaired(logged, seen)
    return (f"{len(logged)} frames in the candump log, {len(seen)} seen by the master; only in the log: "
            f"{alone_logged[:5]}; only seen by the master: {alone_seen[:5]}")


# -- 3. a flood, and the interface going down and up ----------------------------------------------------------


def test_emulator_survives_a_flood_and_the_interface_going_down_and_up(
    can_utils: dict[str, str], ip_link: str, tmp_path: Path
) -> None:
    """The master is disconnected while the interface is down and a new one connects after: python-can's Notifier
    keeps an ENETDOWN of the master's socket as its ``exception`` (even when a listener handled it), and canopen's
    ``Network.send_message`` re-raises that forever after. The emulator has no such limitation."""
    master = connect_master((1,))
    emulator: EmulatorProcess | None = None
    try:
        emulator = EmulatorProcess((1,), tmp_path / "emulator.stderr")
        log = master.log
        node = master.nodes[1]
        log.wait_for(0x701, lambda fs: len(fs) >= 1)
        node.sdo[0x1017].raw = 10
        log.wait_for(0x701, lambda fs: len(fs) >= 4)

        # 20000 frames as fast as cangen can send them, on an identifier no drive uses. Receive buffers
        # overflow (the kernel drops frames); the emulator must just carry on.
        flood = subprocess.run(
            [can_utils["cangen"], IFACE, "-g", "0", "-n", "20000", "-I", "123", "-L", "8", "-D", "i", "-i"],
            timeout=120, stdin=subprocess.DEVNULL, capture_output=True, text=True,
        )
        assert flood.returncode == 0, flood.stderr
        assert node.sdo[0x1000].raw == 0x00020192
        emulator.check_running()
        master.network.disconnect()

        ip_link_set(ip_link, "down")
        try:
            # Its heartbeats now fail with ENETDOWN, counted. Its socket's one ENETDOWN report goes to whichever
            # call comes first, usually the receive of the next drain (counted too; without that, this is where
            # the emulator used to stop).
            running = emulator
            poll(lambda: "send failed (" in running.stderr, "the emulator's report of send errors")
            emulator.check_running()
        finally:
            ip_link_set(ip_link, "up")
        master = connect_master((1,))
        node = master.nodes[1]
        assert node.sdo[0x1000].raw == 0x00020192  # answers SDO again
        heartbeats = master.log.wait_for(0x701, lambda fs: len(fs) >= 3)
        assert {bytes(f.data) for f in heartbeats} == {b"\x7f"}
        emulator.check_running()
        figures = emulator.stop()
        assert figures["errors"] >= 1  # the heartbeats sent while the interface was down
        assert "Network is down" in (tmp_path / "emulator.stderr").read_text()
    finally:
        if emulator is not None:
            emulator.close()
        master.network.disconnect()
