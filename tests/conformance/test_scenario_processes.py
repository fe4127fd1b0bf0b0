"""Emulator and host as two processes over python-can-remote: ``epos-hil emulate --scenario ... --time-mode sync``
serves the machine, ``epos-hil host --scenario ... --time-mode sync`` runs the seed's control law against it.

SYNC-stepped time makes the pair deterministic whatever the machine's load: each SYNC the host sends advances
the emulation by one 1 ms cycle, so the host's measurements equal, to the encoders' resolution, those of the
same scenario run in one process (lockstep, where the medium also times the frames).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.scenario import load_scenario
from hil.scenario.build import build_host
from hil.scenario.run import run_lockstep

from .test_cli_remote import REPO_ROOT, SCENARIO_START_TIMEOUT_S, CliProcess, _env, _free_port

pytestmark = pytest.mark.interop

DURATION_S = 0.2
HOST_TIMEOUT_S = 120.0  # 200 SYNC round trips through the websocket server and the co-simulation


def test_emulator_and_host_processes_track_like_lockstep(tmp_path: Path) -> None:
    port = _free_port()
    url = f"ws://127.0.0.1:{port}/"
    emulator = CliProcess(
        ["emulate", "--scenario", "rehab3", "--bus", f"remote:{url}", "--serve-remote", "--time-mode", "sync"],
        tmp_path / "emulator-stderr.txt",
    )
    try:
        line = emulator.wait_for_line("emulating", SCENARIO_START_TIMEOUT_S)
        assert "scenario rehab3 (sync)" in line
        out = tmp_path / "host"
        done = subprocess.run(
            [sys.executable, "-m", "hil.cli", "host", "--scenario", "rehab3", "--bus", f"remote:{url}",
             "--time-mode", "sync", "--duration", str(DURATION_S), "--out", str(out), "--quiet"],
            cwd=REPO_ROOT, env=_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=HOST_TIMEOUT_S,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr + done.stdout
        summary = json.loads((out / "host-summary.json").read_text())
        code, last = emulator.interrupt()
    finally:
        emulator.close()
    assert code == 0, emulator.stderr
    assert "stopped at sim time" in last and "(interrupted)" in last
    assert summary["cycles"] == round(DURATION_S * 1000)
    assert summary["late_cycles"] == 0 and summary["missing_pdos"] == 0 and summary["error"] is None
    # The same scenario in one process: the host's last measured pose.
    scenario = load_scenario("rehab3")
    result = run_lockstep(scenario, duration_s=DURATION_S)
    measured = build_host(scenario).model.forward_kinematics(result.record.q[-1])
    # The platform has moved (x and y towards 0.1 m) and both runs saw the same: a count is 2 pi / 2000 / 43
    # rad at an arm (~40 um at the platform), and the two media order the frames of a cycle alike.
    assert measured[0] > 0.01 and measured[1] > 0.05
    np.testing.assert_allclose(summary["final_position_m"], measured, rtol=0, atol=1e-4)
    with np.load(out / "host-timeseries.npz") as series:
        assert series["q"].shape == (round(DURATION_S * 1000), 3)
        np.testing.assert_allclose(series["q"], result.record.q, rtol=0, atol=3e-4)
