"""A scenario run killed half-way keeps its CAN trace: ``epos-hil demo`` streams it into the report folder.

The demo is started in a child process and killed with SIGKILL at seeded points after its first cycles; the
``trace.log`` left behind must parse with python-can and be, frame for frame, the beginning of the trace of a
complete run of the same scenario (lockstep runs are deterministic). No temporary file is left as the report.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from hil.recorder import read_trace
from hil.scenario import load_scenario
from hil.scenario.run import run_lockstep

REPO_ROOT = Path(__file__).resolve().parents[2]
KILLS = 2  # bounded: each kill costs a child process start (numpy, scipy, canopen imports)
START_WAIT_S = 60.0  # until the child's first streamed frames exist (imports and the drives' boot)


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO_ROOT))


def test_a_killed_demo_leaves_a_trace_that_is_a_prefix_of_the_full_one(tmp_path: Path) -> None:
    full = run_lockstep(load_scenario("rehab3"), duration_s=0.3)
    expected = [(f.can_id, f.data, f.timestamp_us) for f in full.frames]
    rng = random.Random(20261213)
    for k in range(KILLS):
        out = tmp_path / f"run{k}"
        child = subprocess.Popen(
            [sys.executable, "-m", "hil.cli", "demo", "rehab3", "--duration", "0.3", "--out", str(out), "--quiet",
             "--no-plots"],
            cwd=REPO_ROOT, env=_env(), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            trace = out / "trace.log"
            deadline = time.monotonic() + START_WAIT_S
            while not (trace.exists() and trace.stat().st_size > 0):
                assert child.poll() is None, "the demo ended before streaming its trace"
                assert time.monotonic() < deadline, "no streamed trace within the start-up bound"
                time.sleep(0.01)
            time.sleep(rng.uniform(0.05, 0.5))  # somewhere in the run
            child.send_signal(signal.SIGKILL)
            child.wait(30)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait(30)
        messages = read_trace(trace)
        got = [(m.arbitration_id, bytes(m.data), round(m.timestamp * 1e6)) for m in messages]
        assert 0 < len(got) <= len(expected)
        assert got == expected[: len(got)]
        assert not (out / "summary.json").exists() or len(got) == len(expected)


def test_the_complete_demo_rewrites_the_streamed_trace_whole(tmp_path: Path) -> None:
    from hil.cli import main

    out = tmp_path / "report"
    assert main(["demo", "rehab3", "--duration", "0.02", "--out", str(out), "--quiet", "--no-plots"]) == 1
    messages = read_trace(out / "trace.log")
    full = run_lockstep(load_scenario("rehab3"), duration_s=0.02)
    assert [(m.arbitration_id, bytes(m.data)) for m in messages] == [(f.can_id, f.data) for f in full.frames]
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []
