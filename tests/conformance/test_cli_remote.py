"""The ``epos-hil emulate`` command line across processes, as a user runs it.

The emulator runs as a subprocess (``python -m hil.cli emulate ... --bus remote:ws://127.0.0.1:PORT/
--serve-remote``) and hosts the python-can-remote server; this process is the host, a python canopen
``Network`` on ``interface='remote'``. Every wait is bounded; every subprocess is stopped with SIGINT (as
Ctrl-C does), then killed by its pid if it is still alive after a deadline.

python-can-remote's client ``shutdown()`` may raise ``OSError`` when the server went away first, so the
canopen network always disconnects before its emulator process is stopped.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path, load_dictionary
from epos.objdict import encode_value
from hil.bus import ACCEPTED_FORMS

from .test_realtime_virtual_bus import FrameLog

pytestmark = pytest.mark.interop

REPO_ROOT = Path(__file__).resolve().parents[2]
NODE_IDS = (1, 2)
START_TIMEOUT_S = 8.0  # the emulator process imports numpy, scipy and python-can: well under a second here
# A scenario's emulator says "emulating" once its machine is built; in a fresh checkout that first compiles the
# plant's and the co-simulation's numba kernels (about 15 s here on an idle machine; 1.5 s once they are cached).
SCENARIO_START_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 5.0
WAIT_S = 3.0
SAVE = 0x65766173  # 'save' on 0x1010
SUMMARY = re.compile(
    r"^epos-hil: stopped at sim time (?P<sim>\d+\.\d{6}) s \(interrupted\): frames in (?P<fin>\d+), "
    r"out (?P<fout>\d+), send errors (?P<errors>\d+), overruns (?P<overruns>\d+) \(max lateness [\d.]+ ms\)$"
)


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO_ROOT))


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class CliProcess:
    """``python -m hil.cli ARGS`` in a subprocess, its stdout read line by line by a thread."""

    def __init__(self, args: list[str], stderr_path: Path) -> None:
        self._stderr_path = stderr_path
        self._stderr = stderr_path.open("w")
        self._cond = threading.Condition()
        self._lines: list[str] = []
        self._eof = False
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hil.cli", *args],
            cwd=REPO_ROOT,
            env=_env(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, name=f"cli-stdout:{self.proc.pid}", daemon=True)
        self._reader.start()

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
    def lines(self) -> list[str]:
        with self._cond:
            return list(self._lines)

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
        raise AssertionError(
            f"no line with {text!r} on stdout within {timeout} s (exit code {self.proc.poll()}); "
            f"stdout {self.lines}, stderr {self.stderr!r}"
        )

    def interrupt(self) -> tuple[int, str]:
        """Ctrl-C: SIGINT, then wait (bounded) for the exit; returns the exit code and the last stdout line."""
        self.proc.send_signal(signal.SIGINT)
        try:
            code = self.proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the emulator did not stop within {STOP_TIMEOUT_S} s of SIGINT") from None
        self._reader.join(STOP_TIMEOUT_S)
        lines = self.lines
        return code, lines[-1] if lines else ""

    def close(self) -> None:
        """Kill the process if it is still alive, release the pipes. Idempotent."""
        try:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(STOP_TIMEOUT_S)
        finally:
            self._reader.join(STOP_TIMEOUT_S)
            if self.proc.stdout is not None:
                self.proc.stdout.close()
            self._stderr.close()


@dataclass
class Emulator:
    process: CliProcess
    url: str
    storage: Path


def _start_emulator(storage: Path, tmp: Path) -> Emulator:
    port = _free_port()
    url = f"ws://127.0.0.1:{port}/"
    args = ["emulate", "--nodes", ",".join(map(str, NODE_IDS)), "--bus", f"remote:{url}", "--serve-remote",
            "--storage", str(storage)]
    process = CliProcess(args, tmp / f"stderr-{port}.txt")
    try:
        line = process.wait_for_line("emulating", START_TIMEOUT_S)
    except BaseException:
        process.close()
        raise
    assert "node(s) 1,2" in line and url in line
    return Emulator(process, url, storage)


def _stop_emulator(emulator: Emulator) -> dict[str, float]:
    """SIGINT; check the exit code, the summary line and a clean stderr; returns the summary's figures."""
    try:
        code, last = emulator.process.interrupt()
        stderr = emulator.process.stderr
        assert code == 0, stderr
        assert "Traceback" not in stderr and stderr == "", stderr
        match = SUMMARY.match(last)
        assert match is not None, last
        figures = {k: float(v) for k, v in match.groupdict().items()}
        assert figures["sim"] > 0 and figures["fin"] > 0 and figures["fout"] > 0
        assert figures["errors"] == 0
        return figures
    finally:
        emulator.process.close()


@pytest.fixture(scope="module")
def emulator(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Emulator]:
    tmp = tmp_path_factory.mktemp("cli-remote")
    emulator = _start_emulator(tmp / "parameters.json", tmp)
    try:
        yield emulator
    finally:
        _stop_emulator(emulator)


@dataclass
class Host:
    network: canopen.Network
    nodes: dict[int, BaseNode402]
    log: FrameLog


def _connect(url: str) -> Host:
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05  # receive poll of canopen's notifier thread: bounds disconnect() (default 1 s)
    log = FrameLog()
    network.listeners.append(log)
    nodes = {n: BaseNode402(n, eds_path()) for n in NODE_IDS}
    for node in nodes.values():
        network.add_node(node)
    network.connect(interface="remote", channel=url, ignore_config=True)
    return Host(network, nodes, log)


def _reset_all(host: Host) -> None:
    """NMT reset node, broadcast: both drives reload their parameters and send a boot-up frame."""
    start = host.log.mark()
    host.network.nmt.send_command(0x81)
    for n in NODE_IDS:
        # Heartbeats sent before the reset was carried out may come first.
        frames = host.log.wait_for(0x700 + n, lambda fs: any(f[1] == b"\x00" for f in fs), start=start)
        assert [f[1] for f in frames].count(b"\x00") == 1


@pytest.fixture
def host(emulator: Emulator) -> Iterator[Host]:
    """A canopen master on the emulator's remote server; the drives reset to their defaults first."""
    host = _connect(emulator.url)
    try:
        _reset_all(host)
        yield host
    finally:
        host.network.disconnect()  # before the server stops (python-can-remote caveat)


def test_reset_node_gives_boot_up_frames(host: Host) -> None:
    # The fixture's broadcast reset already produced one boot-up per drive; now address node 2 alone.
    for n in NODE_IDS:
        assert host.nodes[n].nmt.state == "PRE-OPERATIONAL"
    start = host.log.mark()
    host.nodes[2].nmt.send_command(0x81)
    boot = host.log.wait_for(0x702, lambda frames: len(frames) >= 1, start=start)
    assert [f[1] for f in boot] == [b"\x00"]
    assert host.nodes[1].sdo[0x1000].raw == load_dictionary(1).entry(0x1000).default  # a round trip later
    assert host.log.frames(0x701, start) == []


def test_sdo_reads_equal_eds_defaults(host: Host) -> None:
    objects = [(0x1000, 0), (0x1005, 0), (0x1008, 0), (0x1014, 0), (0x1017, 0), (0x1018, 1), (0x1200, 1),
               (0x1200, 2), (0x1400, 1), (0x1800, 1), (0x1A00, 1), (0x6060, 0), (0x607F, 0), (0x60F6, 1)]
    for n in NODE_IDS:
        spec = load_dictionary(n)
        for index, sub in objects:
            entry = spec.entry(index, sub)
            assert host.nodes[n].sdo.upload(index, sub) == encode_value(entry, entry.default), (
                f"node {n} 0x{index:04X}:{sub:02X} {entry.name}"
            )


@pytest.mark.parametrize(
    ("index", "subindex", "data", "code"),
    [
        (0x6041, 0, b"\x00\x00", 0x06010002),  # write to read-only
        (0x1234, 0, b"\x00", 0x06020000),  # object does not exist
        (0x1017, 0, b"\x01\x00\x00", 0x06070012),  # UINT16 written with 3 bytes
        (0x6060, 0, b"\x02", 0x06090030),  # no operation mode 2 on an EPOS2
        (0x1010, 1, b"\x00\x00\x00\x00", 0x08000020),  # store without the 'save' signature
    ],
)
def test_write_abort_codes(host: Host, index: int, subindex: int, data: bytes, code: int) -> None:
    node = host.nodes[2]
    spec = load_dictionary(2)
    readable = spec.has(index, subindex) and spec.entry(index, subindex).access.readable
    before = node.sdo.upload(index, subindex) if readable else None
    with pytest.raises(canopen.SdoAbortedError) as info:
        node.sdo.download(index, subindex, data)
    assert info.value.code == code
    if before is not None:
        assert node.sdo.upload(index, subindex) == before  # nothing changed


def test_nmt_transitions_seen_in_heartbeat(host: Host) -> None:
    node = host.nodes[2]
    begin = host.log.mark()
    node.sdo[0x1017].raw = 20
    for command, state in (("OPERATIONAL", 0x05), ("STOPPED", 0x04), ("PRE-OPERATIONAL", 0x7F)):
        start = host.log.mark()
        node.nmt.state = command
        frames = host.log.wait_for(0x702, lambda fs, s=state: [f[1][0] for f in fs].count(s) >= 3, start=start)
        states = [f[1][0] for f in frames]
        first = states.index(state)
        assert states[first:] == [state] * len(states[first:]), command
        # python-can-remote carries the drive's simulation-time stamps across the websocket.
        stamps = [f[2] for f in frames]
        assert all(abs(b - a - 0.020) < 1e-9 for a, b in zip(stamps, stamps[1:])), stamps
    assert host.log.frames(0x701, begin) == []  # node 1 produces no heartbeat


def test_base_node_402_reaches_operation_enabled_in_current_mode(host: Host) -> None:
    node = host.nodes[1]
    node.sdo[0x6060].raw = -3
    assert node.state == "SWITCH ON DISABLED"
    node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED"
    assert node.sdo[0x6061].raw == -3
    node.state = "SWITCH ON DISABLED"
    assert node.sdo[0x6041].raw == 0x0140


def test_saved_parameters_survive_an_emulator_restart(tmp_path: Path) -> None:
    storage = tmp_path / "parameters.json"
    first = _start_emulator(storage, tmp_path)
    try:
        host = _connect(first.url)
        try:
            _reset_all(host)
            host.nodes[1].sdo[0x1017].raw = 35
            host.nodes[1].sdo[0x1010][1].raw = SAVE
            assert host.nodes[1].sdo[0x1010][1].raw == 1  # reads 'saves on command' again
            host.nodes[1].sdo[0x1017].raw = 40  # not saved
            host.nodes[2].sdo[0x1017].raw = 45  # not saved: node 2 was never told to save
        finally:
            host.network.disconnect()
    finally:
        _stop_emulator(first)
    assert json.loads(storage.read_text())["nodes"].keys() == {"1"}

    second = _start_emulator(storage, tmp_path)
    try:
        host = _connect(second.url)
        try:
            # Read before any reset: the file was loaded when the drives powered on.
            assert host.nodes[1].sdo[0x1017].raw == 35
            assert host.nodes[2].sdo[0x1017].raw == 0
            start = host.log.mark()
            _reset_all(host)
            assert host.nodes[1].sdo[0x1017].raw == 35
            # The saved heartbeat runs again after the reset: every 35 ms of simulation time.
            frames = host.log.wait_for(0x701, lambda fs: [f[1] for f in fs][-4:] == [b"\x7f"] * 4, start=start)
            data = [f[1] for f in frames]
            stamps = [f[2] for f in frames[data.index(b"\x00"):]]  # from the boot-up on
            assert all(abs(b - a - 0.035) < 1e-9 for a, b in zip(stamps, stamps[1:])), stamps
        finally:
            host.network.disconnect()
    finally:
        _stop_emulator(second)


def _run_cli(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hil.cli", *args],
        cwd=REPO_ROOT, env=_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=30,
    )


def _error_lines(stderr: str) -> list[str]:
    assert "Traceback" not in stderr, stderr
    return [line for line in stderr.splitlines() if ": error: " in line]


def test_bad_nodes_value_exits_2() -> None:
    result = _run_cli(["emulate", "--nodes", "1,x", "--bus", "virtual:cli-remote-bad", "--duration", "0.1"])
    assert result.returncode == 2 and result.stdout == ""
    # argparse's usage, then the one error line.
    assert result.stderr.startswith("usage: epos-hil emulate")
    errors = _error_lines(result.stderr)
    assert errors == [result.stderr.splitlines()[-1]]
    assert errors[0].startswith("epos-hil emulate: error: argument --nodes: bad node list '1,x'")


def test_bad_bus_spec_exits_2() -> None:
    result = _run_cli(["emulate", "--nodes", "1", "--bus", "udp_multicast:224.0.0.1", "--duration", "0.1"])
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.startswith("usage: epos-hil emulate")
    errors = _error_lines(result.stderr)
    assert len(errors) == 1 and "argument --bus: bad bus spec 'udp_multicast:224.0.0.1'" in errors[0]
    assert "udp_multicast interface is not supported" in errors[0]
    # The error line is followed by the accepted forms, one per line.
    lines = result.stderr.splitlines()
    assert [line.strip() for line in lines[lines.index(errors[0]) + 1:]] == list(ACCEPTED_FORMS)


@pytest.mark.parametrize(
    ("content", "names_path"),
    [
        (b"garbage, not JSON\n", True),
        (b'{"format": "something-else", "version": 1}\n', True),  # JSON, but not ours
        (b"\xff\xfe\x00\x01", True),  # not even UTF-8
    ],
)
def test_storage_that_is_not_a_parameter_file_exits_2(tmp_path: Path, content: bytes, names_path: bool) -> None:
    storage = tmp_path / "not-parameters.json"
    storage.write_bytes(content)
    result = _run_cli(["emulate", "--nodes", "1", "--bus", "virtual:cli-remote-bad", "--storage", str(storage),
                       "--duration", "0.1"])
    assert result.returncode == 2 and result.stdout == ""
    assert len(result.stderr.splitlines()) == 1 and _error_lines(result.stderr) == result.stderr.splitlines()
    assert result.stderr.startswith("epos-hil: error: cannot build the drives:")
    assert (str(storage) in result.stderr) == names_path
    assert storage.read_bytes() == content  # left as it was


def test_storage_path_that_is_a_directory_exits_2(tmp_path: Path) -> None:
    result = _run_cli(["emulate", "--nodes", "1", "--bus", "virtual:cli-remote-bad", "--storage", str(tmp_path),
                       "--duration", "0.1"])
    assert "Traceback" not in result.stderr
    assert result.returncode == 2 and len(result.stderr.splitlines()) == 1
