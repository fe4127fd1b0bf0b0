"""The commission CLI through run(args): argument errors, the real-bus refusal, and scan / derive / download /
export against emulated drives served on a python-can virtual bus (wall clock, outcome only)."""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import pytest

from epos import EposDrive
from hil.bus import open_bus
from hil.commission import cli, dcf
from hil.serve import serve_drives


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="epos-hil")
    cli.add_parser(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = cli.run(_parse(argv), out=out, err=err)
    return code, out.getvalue(), err.getvalue()


LIMITS = ["--current-limit-ma", "2000", "--speed-limit-rpm", "3000"]


@pytest.mark.parametrize(
    "argv",
    [
        ["commission", "test", "current-step", "--bus", "socketcan:can0", "--node", "1", *LIMITS],
        ["commission", "test", "heartbeat-loss", "--bus", "socketcan:can0", "--node", "1-3", *LIMITS],
        ["commission", "twin", "--bus", "remote:ws://10.0.0.7:54701/", "--node", "1", "--dcf", "x.dcf", *LIMITS],
    ],
)
def test_motion_on_a_real_bus_is_refused_without_the_flag(argv: list[str]) -> None:
    code, out, err = _run(argv)
    assert code == 2 and out == ""
    assert err.startswith("epos-hil commission: error: refusing to command motion") and "--allow-real-bus" in err
    assert "Traceback" not in err


def test_motion_commands_require_limits(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        _parse(["commission", "test", "velocity-step", "--bus", "virtual:x", "--node", "1"])
    assert info.value.code == 2 and "--current-limit-ma" in capsys.readouterr().err


def test_usage_errors_exit_2_with_a_message(tmp_path: Path) -> None:
    code, _, err = _run(["commission", "derive", "--scenario", "no-such", "--node", "1", "--out", str(tmp_path / "a.dcf")])
    assert code == 2 and "unknown scenario 'no-such'" in err
    code, _, err = _run(["commission", "derive", "--node", "9", "--out", str(tmp_path / "a.dcf")])
    assert code == 2 and "node 9 is not a drive" in err
    (tmp_path / "bad.dcf").write_text("[1017]\nParameterValue=1\n")
    code, _, err = _run(["commission", "download", "--bus", "virtual:unused-channel", "--dcf", str(tmp_path / "bad.dcf")])
    assert code == 2 and "DeviceComissioning" in err
    code, _, err = _run(["commission", "test", "sweep", "--bus", "virtual:unused-channel", "--node", "1", *LIMITS])
    assert code == 2 and "--low-qc and --high-qc" in err


def test_an_interrupt_is_reported_as_stopped(monkeypatch: pytest.MonkeyPatch) -> None:
    from hil.commission import guided

    def interrupted(*_args: object, **_kwargs: object) -> None:
        raise KeyboardInterrupt  # what the guided test re-raises once it has stopped the drive

    monkeypatch.setattr(guided, "current_step", interrupted)
    code, _, err = _run(["commission", "test", "current-step", "--bus", "virtual:unused-channel", "--node", "1", *LIMITS])
    assert code == 1 and "interrupted: the drives were stopped" in err


def test_scan_derive_download_export_on_a_virtual_bus(tmp_path: Path) -> None:
    channel = "commission-cli-test"
    bus = open_bus(f"virtual:{channel}")
    try:
        with serve_drives(bus, [EposDrive(3), EposDrive(4)]):
            common = ["--bus", f"virtual:{channel}", "--sdo-timeout", "2"]
            code, out, _ = _run(["commission", "scan", *common, "--nodes", "1-8", "--listen-ms", "300", "--json", str(tmp_path / "scan.json")])
            assert code == 0 and "2 node(s) found, 2 EPOS2 with the checked firmware" in out
            code, out, _ = _run(["commission", "derive", "--node", "3", "--out", str(tmp_path / "d3.dcf")])
            assert code == 0 and "objects written" in out
            code, out, _ = _run(["commission", "download", *common, "--dcf", str(tmp_path / "d3.dcf"), "--store"])
            assert code == 0 and "0x60F6:01 Current Regulator P-Gain: 300 -> 644" in out and "stored" in out
            code, out, _ = _run(["commission", "export", *common, "--node", "3", "--out", str(tmp_path / "e3.dcf")])
            assert code == 0
    finally:
        bus.shutdown()
    exported = dcf.read_dcf(tmp_path / "e3.dcf").values
    assert all(exported[k] == v for k, v in dcf.read_dcf(tmp_path / "d3.dcf").values.items())
    assert '"node_id": 4' in (tmp_path / "scan.json").read_text()
