"""A seed scenario in closed loop over ``vcan0``: ``epos-hil emulate --scenario rehab3`` and ``epos-hil host
--scenario rehab3`` as two processes on SocketCAN, the host running seed 003's computed-torque law at 1 kHz
through PDOs.

Both run SYNC-stepped (``--time-mode sync``): each SYNC the host puts on vcan0 advances the emulated machine by
one 1 ms cycle. Wall-clock pacing is what a native machine does with these commands (``docs/scenarios.md``);
inside the CI's emulated VM Python runs 10 to 30 times slower, so a real-time co-simulation of the platform
could not keep its period there, while the SYNC-stepped pair gives the same result on any machine: the host's
measurements equal those of the same scenario run in one process (lockstep), which this test computes too.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from hil.scenario import load_scenario
from hil.scenario.build import build_host
from hil.scenario.run import run_lockstep

from .conftest import IFACE
from .test_vcan import REPO_ROOT, START_TIMEOUT_S, _stop

pytestmark = pytest.mark.socketcan

DURATION_S = 0.1  # 100 SYNC cycles: the law has moved the platform measurably (a few mm)
HOST_TIMEOUT_S = 600.0  # 100 co-simulated cycles and the host's start-up in the emulated VM (natively ~5 s)


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")])))


def test_rehab3_closed_loop_over_vcan_matches_lockstep(tmp_path: Path) -> None:
    stderr_path = tmp_path / "emulator-stderr.txt"
    with stderr_path.open("w") as stderr:
        emulator = subprocess.Popen(
            [sys.executable, "-m", "hil.cli", "emulate", "--scenario", "rehab3", "--bus", f"socketcan:{IFACE}",
             "--time-mode", "sync"],
            cwd=REPO_ROOT, env=_env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=stderr, text=True,
        )  # fmt: skip
        lines: list[str] = []
        started = threading.Event()

        def read() -> None:
            assert emulator.stdout is not None
            for line in emulator.stdout:
                lines.append(line.rstrip("\n"))
                if "emulating" in line:
                    started.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            assert started.wait(START_TIMEOUT_S), f"the emulator did not start: {lines}, {stderr_path.read_text()}"
            out = tmp_path / "host"
            done = subprocess.run(
                [sys.executable, "-m", "hil.cli", "host", "--scenario", "rehab3", "--bus", f"socketcan:{IFACE}",
                 "--time-mode", "sync", "--duration", str(DURATION_S), "--out", str(out), "--quiet"],
                cwd=REPO_ROOT, env=_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True,
                timeout=HOST_TIMEOUT_S,
            )  # fmt: skip
            assert done.returncode == 0, done.stderr + done.stdout
            code = _stop(emulator, "the emulator")
        finally:
            if emulator.poll() is None:
                emulator.kill()
                emulator.wait(30)
            reader.join(30)
    assert code == 0, stderr_path.read_text()
    assert "Traceback" not in stderr_path.read_text()
    assert any("stopped at sim time" in line for line in lines), lines
    summary = json.loads((out / "host-summary.json").read_text())
    assert summary["cycles"] == round(DURATION_S * 1000)
    assert summary["missing_pdos"] == 0 and summary["late_cycles"] == 0 and summary["error"] is None
    scenario = load_scenario("rehab3")
    result = run_lockstep(scenario, duration_s=DURATION_S)
    measured = build_host(scenario).model.forward_kinematics(result.record.q[-1])
    assert measured[1] > 0.005  # y, the stiffest axis (Kp = 130), is on its way to 0.1 m
    # Same cycles, same law: equal to within an encoder count at the platform (~40 um).
    np.testing.assert_allclose(summary["final_position_m"], measured, rtol=0, atol=1e-4)
