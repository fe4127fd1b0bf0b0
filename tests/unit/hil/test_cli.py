"""The epos-hil command line, in-process (monkeypatched drive factory) and one subprocess run."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

import hil.cli
from hil.cli import main, parse_nodes

from .fakes import make_echo_drives

REPO_ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(autouse=True)
def fake_drives(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(hil.cli, "make_drives", make_echo_drives)


@pytest.fixture
def busy_port() -> Iterator[int]:
    """A loopback port with a listener on it."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.mark.parametrize(
    "text, nodes", [("1,2,3", [1, 2, 3]), ("3", [3]), ("1-3,7", [1, 2, 3, 7]), (" 5 , 127", [5, 127])]
)
def test_cli_parse_nodes(text: str, nodes: list[int]) -> None:
    assert parse_nodes(text) == nodes


@pytest.mark.parametrize("nodes, message", [
    ("0,1", "node 0 is outside 1..127"),
    ("128", "node 128 is outside 1..127"),
    ("1,2,1", "node 1 appears twice"),
    ("1-3,2", "node 2 appears twice"),
    ("a", "not a node ID"),
    ("", "empty entry"),
    ("1,,2", "empty entry"),
    ("3-1", "empty range"),
])
def test_cli_bad_node_list_exits_2(nodes: str, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--nodes", nodes, "--bus", "virtual:x"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize("spec, message", [
    ("udp_multicast:224.0.0.1", "udp_multicast"),
    ("kvaser:0", "unknown bus kind"),
    ("remote:ws://127.0.0.1/", "explicit port"),
])
def test_cli_bad_bus_spec_exits_2(spec: str, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--nodes", "1", "--bus", spec]) == 2
    err = capsys.readouterr().err
    assert message in err and "socketcan:IFACE" in err


@pytest.mark.parametrize("argv, message", [
    (["emulate", "--nodes", "1", "--bus", "virtual:x", "--serve-remote"], "--serve-remote needs"),
    (["emulate", "--nodes", "1", "--bus", "virtual:x", "--allow-external"], "only applies with --serve-remote"),
    (["emulate", "--nodes", "1", "--bus", "remote:ws://0.0.0.0:0/", "--serve-remote"], "non-loopback"),
    (["emulate", "--nodes", "1", "--bus", "virtual:x", "--duration", "-1"], "positive"),
    (["remote-server", "--host", "0.0.0.0", "--port", "0"], "non-loopback"),
    (["remote-server", "--port", "70000"], "0..65535"),
    (["emulate", "--bus", "virtual:x"], "--nodes"),
    (["emulate", "--nodes", "1", "--bus", "virtual:x", "--batch-us", "150"], "multiple of the 100 us tick"),
    (["emulate", "--nodes", "1", "--bus", "virtual:x", "--batch-us", "0"], "multiple of the 100 us tick"),
    (["emulate", "--nodes", "1", "--bus", "virtual:x", "--batch-us", "1e3"], "whole number"),
    (["emulate", "--scenario", "rehab3", "--bus", "virtual:x", "--time-mode", "sync", "--batch-us", "1000"],
     "real time only"),
    ([], "COMMAND"),
])
def test_cli_usage_errors_exit_2(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_cli_port_in_use_exits_2(busy_port: int, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["remote-server", "--port", str(busy_port), "--duration", "0.1"]) == 2
    assert "cannot listen" in capsys.readouterr().err
    spec = f"remote:ws://127.0.0.1:{busy_port}/"
    assert main(["emulate", "--nodes", "1", "--bus", spec, "--serve-remote", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "cannot listen" in err and "Traceback" not in err


def test_cli_unreachable_remote_server_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    assert main(["emulate", "--nodes", "1", "--bus", f"remote:ws://127.0.0.1:{port}/", "--duration", "0.1"]) == 2
    assert "cannot open bus" in capsys.readouterr().err


def test_cli_help_documents_specs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for text in ("virtual:CHANNEL", "socketcan:IFACE", "remote:ws://HOST:PORT/", "emulate", "remote-server"):
        assert text in out
    assert main(["emulate", "--help"]) == 0
    assert "--serve-remote" in capsys.readouterr().out


@pytest.mark.parametrize("argv, batch_us", [([], 1000), (["--batch-us", "200"], 200)])
def test_cli_emulate_batch_reaches_the_loop(argv: list[str], batch_us: int, monkeypatch: pytest.MonkeyPatch) -> None:
    import hil.cli as cli

    seen: list[int] = []
    real = cli.run_realtime

    def spy(*args: object, **kwargs: object) -> object:
        seen.append(kwargs["batch_us"])  # type: ignore[arg-type]
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(cli, "run_realtime", spy)
    assert main(["emulate", "--nodes", "1", "--bus", "virtual:cli-batch", "--duration", "0.05", *argv]) == 0
    assert seen == [batch_us]


def test_cli_emulate_runs_for_duration(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--nodes", "1,2", "--bus", "virtual:cli-test", "--duration", "0.05"]) == 0
    start, summary = capsys.readouterr().out.strip().splitlines()
    assert "node(s) 1,2" in start and "virtual:cli-test" in start
    assert "sim time 0.050000 s" in summary
    assert "frames in 0, out 2" in summary and "overruns" in summary


def test_cli_emulate_serve_remote_answers_client() -> None:
    port = _free_port()
    url = f"ws://127.0.0.1:{port}/"
    codes: list[int] = []
    runner = threading.Thread(
        target=lambda: codes.append(main(["emulate", "--nodes", "4", "--bus", f"remote:{url}", "--serve-remote",
                                          "--duration", "1.5"])))
    runner.start()
    try:
        client = _connect(url)
        try:
            client.send(can.Message(arbitration_id=0x604, is_extended_id=False, data=b"\x40\x00\x10\x00"))
            deadline = time.monotonic() + 5.0
            answer = None
            while answer is None and (remaining := deadline - time.monotonic()) > 0:
                msg = client.recv(timeout=remaining)
                if msg is not None and msg.arbitration_id == 0x584:
                    answer = msg
            assert answer is not None and bytes(answer.data) == b"\x40\x00\x10\x00"
        finally:
            client.shutdown()
    finally:
        runner.join(10.0)
    assert codes == [0]


def _connect(url: str) -> can.BusABC:
    """A remote client, retrying while the server starts (bounded)."""
    deadline = time.monotonic() + 5.0
    while True:
        try:
            return can.Bus(interface="remote", channel=url, ignore_config=True)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def test_cli_subprocess_emulate() -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    code = (
        "import sys, hil.cli; from tests.unit.hil.fakes import make_echo_drives; "
        "hil.cli.make_drives = make_echo_drives; sys.exit(hil.cli.main(sys.argv[1:]))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code, "emulate", "--nodes", "1", "--bus", "virtual:x", "--duration", "0.2"],
        cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert "sim time 0.200000 s" in result.stdout and "out 1" in result.stdout
    helped = subprocess.run([sys.executable, "-m", "hil.cli", "--help"], cwd=REPO_ROOT, env=env,
                            capture_output=True, text=True, timeout=60)
    assert helped.returncode == 0 and "virtual:CHANNEL" in helped.stdout


def test_the_main_cli_dispatches_commission(capsys: pytest.CaptureFixture[str]) -> None:
    # Wired into `epos-hil`: the real-bus refusal of a motion test, before any bus is opened.
    code = main(["commission", "test", "current-step", "--bus", "socketcan:can0", "--node", "1",
                 "--current-limit-ma", "2000", "--speed-limit-rpm", "3000"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "refusing to command motion" in err and "--allow-real-bus" in err
    assert main(["commission"]) == 2  # a sub-command is required


def test_emulate_keeps_what_it_built_out_of_the_collector_while_the_loop_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    import gc

    seen: list[int] = []
    real = hil.cli.run_realtime

    def watching(*args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(gc.get_freeze_count())
        return real(*args, **kwargs)

    monkeypatch.setattr(hil.cli, "run_realtime", watching)
    assert gc.get_freeze_count() == 0
    assert main(["emulate", "--nodes", "1", "--bus", "virtual:gc-freeze", "--duration", "0.02"]) == 0
    assert seen and seen[0] > 1000  # the modules, the kernels and the drive, frozen before the loop
    assert gc.get_freeze_count() == 0  # and given back to the collector when it ends


def _sigterm_run(ignore_sigint: bool) -> tuple[int | None, str, str]:
    """``emulate`` in a subprocess (echo drives, an in-process virtual bus), SIGTERM once it says "emulating".

    Bounded: the emulator stops by itself after 60 s of simulated time; it is killed by its pid if it has not
    exited 20 s after the signal.
    """
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    code = (
        "import sys, hil.cli; from tests.unit.hil.fakes import make_echo_drives; "
        "hil.cli.make_drives = make_echo_drives; sys.exit(hil.cli.main(sys.argv[1:]))"
    )
    # A shell without job control starts a background command with SIGINT ignored; Python then keeps it so.
    preexec = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "emulate", "--nodes", "1", "--bus", "virtual:term", "--duration", "60"],
        cwd=REPO_ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, preexec_fn=preexec,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()  # "emulating ...", printed once the loop is about to start
        assert "emulating" in first, first
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=20)
    return proc.returncode, first + out, err


@pytest.mark.parametrize("ignore_sigint", [False, True], ids=["foreground", "sigint-ignored"])
def test_sigterm_stops_emulate_as_ctrl_c_does(ignore_sigint: bool) -> None:
    code, out, err = _sigterm_run(ignore_sigint)
    assert code == 0, err
    summary = out.strip().splitlines()[-1]
    assert "(interrupted)" in summary and "overruns" in summary, out  # the summary of a Ctrl-C, not a kill


def test_main_puts_the_sigterm_handler_back(capsys: pytest.CaptureFixture[str]) -> None:
    before = signal.getsignal(signal.SIGTERM)
    assert main(["emulate", "--nodes", "1", "--bus", "virtual:cli-term", "--duration", "0.01"]) == 0
    assert signal.getsignal(signal.SIGTERM) is before
    capsys.readouterr()
