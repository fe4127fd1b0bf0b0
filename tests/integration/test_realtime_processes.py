"""Emulator and host as two processes over python-can-remote in real time, with the platform coupled to the drives.

``epos-hil emulate --scenario rehab3`` paces the co-simulation to the wall clock and hosts the websocket server on
127.0.0.1; ``epos-hil host --scenario rehab3`` runs seed 003's computed torque against it at 1 kHz, exactly as
against real EPOS2s. This is issue #4's cross-process case in real time (the SYNC-stepped one is in
tests/conformance/test_scenario_processes.py).

Real time depends on the machine: the test judges what a user judges, the platform's tracking, against the
lockstep run of the same scenario, with a tolerance for the transport's latency; the late cycles and the
emulator's overruns are printed, not asserted. It runs in `.ci/run`'s own real-time stage, alone on the machine
(marker ``realtime``), never beside the other tests' load.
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

from ..conformance.test_cli_remote import REPO_ROOT, SCENARIO_START_TIMEOUT_S, CliProcess, _env, _free_port

pytestmark = pytest.mark.realtime

DURATION_S = 3.0
HOST_TIMEOUT_S = 60.0  # configuration over SDO, then 3 s of cycles
# A 2 ms cycle: over python-can-remote a SYNC's three TxPDOs reach the host some 0.5 ms after it (two websocket
# hops and the server's threads, bench/realtime_remote.py) and the law takes 0.3 ms, which leaves a 1 ms cycle no
# margin on this 2-core machine; on a real 1 Mbit/s bus the answer takes about 0.3 ms.
PERIOD = "host.period_us=2000"


def test_emulator_and_host_processes_in_real_time_track_like_lockstep(tmp_path: Path) -> None:
    port = _free_port()
    url = f"ws://127.0.0.1:{port}/"
    emulator = CliProcess(
        ["emulate", "--scenario", "rehab3", "--set", PERIOD, "--bus", f"remote:{url}", "--serve-remote",
         "--time-mode", "realtime"],
        tmp_path / "emulator-stderr.txt",
    )
    try:
        line = emulator.wait_for_line("emulating", SCENARIO_START_TIMEOUT_S)
        assert "scenario rehab3 (realtime)" in line
        out = tmp_path / "host"
        done = subprocess.run(
            [sys.executable, "-m", "hil.cli", "host", "--scenario", "rehab3", "--set", PERIOD, "--bus", f"remote:{url}",
             "--duration", str(DURATION_S), "--out", str(out), "--quiet"],
            cwd=REPO_ROOT, env=_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=HOST_TIMEOUT_S,
        )  # fmt: skip
        summary = json.loads((out / "host-summary.json").read_text())
        code, last = emulator.interrupt()
    finally:
        emulator.close()
    print(done.stdout)
    print("emulator:", last)
    assert done.returncode == 0 and summary["error"] is None, done.stderr + done.stdout
    assert code == 0, emulator.stderr
    cycles = round(DURATION_S * 500)
    assert summary["cycles"] == cycles
    # The same scenario in lockstep: the pose the platform reaches in the same time.
    scenario = load_scenario("rehab3", [PERIOD])
    reference = run_lockstep(scenario, duration_s=DURATION_S)
    model = build_host(scenario).model
    target = np.array(scenario.trajectory.target)
    lockstep_final = model.forward_kinematics(reference.record.q[-1])
    realtime_final = np.array(summary["final_position_m"])
    # After 3 s the lockstep run lies ~4 mm from the target (the integral term is still closing in). In real time
    # the drives answer each SYNC up to a tick later and a late cycle holds the previous currents: the same law
    # lands within 3 mm of where lockstep lands, and never farther from the target than 10 mm.
    np.testing.assert_allclose(realtime_final, lockstep_final, rtol=0, atol=3e-3)
    assert np.linalg.norm(realtime_final - target) < 1e-2
    # How many TxPDOs came after the host stopped waiting for them (half a period), and how late the emulator ran:
    # machine-dependent figures, printed for the log, not judged here (bench/realtime_remote.py measures them).
    print(f"real time, 3 drives + platform, 2 ms cycle: {summary['late_cycles']} late cycles, "
          f"{summary['missing_pdos']} of {3 * cycles} TxPDOs after the host's wait; {last}")  # fmt: skip
