"""Guided tests: refused without limits or opt-in, run to their figures, stop at their limits and when interrupted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hil.commission import dcf, guided
from hil.host.epos2 import DriveState, decode_state, read_statusword
from hil.host.safety import MotionLimits, MotionNotAllowed
from hil.scenario.schema import load_scenario

from .conftest import LIMITS, Machine, make_machine

SEED003 = load_scenario("rehab3")


def _configured(node_ids: tuple[int, ...] = (1,)) -> Machine:
    m = make_machine(node_ids)
    for n in node_ids:
        dcf.download_set(m.network.nodes[n], dcf.derive_set(SEED003, n))
    return m


def _stopped(m: Machine, node_id: int = 1) -> None:
    """Disabled, no current demanded, NMT Pre-operational, the test's PDO layout gone again."""
    node = m.network.nodes[node_id]
    assert decode_state(read_statusword(node)) is DriveState.SWITCH_ON_DISABLED
    drive = m.drives[node_id]
    assert drive.current_demand_a == 0.0 and not drive.power_stage.enabled
    assert node.nmt.state == "PRE-OPERATIONAL"


@pytest.mark.parametrize("test", ["current", "velocity", "sweep", "heartbeat"])
def test_refused_without_limits_or_on_a_real_bus_without_opt_in(machine: Machine, test: str) -> None:
    run = {
        "current": lambda **kw: guided.current_step(machine.network, 1, **kw),
        "velocity": lambda **kw: guided.velocity_step(machine.network, 1, **kw),
        "sweep": lambda **kw: guided.position_sweep(machine.network, 1, low_qc=-10_000, high_qc=10_000, **kw),
        "heartbeat": lambda **kw: guided.heartbeat_loss(machine.network, [1], **kw),
    }[test]
    sent = len(machine.network.sent)
    with pytest.raises(ValueError, match="without limits"):
        run(limits=None)
    with pytest.raises(MotionNotAllowed, match="--allow-real-bus"):
        run(limits=LIMITS, bus="socketcan:can0")
    assert len(machine.network.sent) == sent  # refused before a single frame
    assert machine.drives[1].state_machine.power_enabled is False


def test_current_step_reproduces_seed_003s_design(tmp_path: Path) -> None:
    m = _configured()
    result = guided.current_step(m.network, 1, limits=LIMITS, out=tmp_path / "cs")
    f = result.figures
    # Seed 003 (docs/current-loop.md): 0.975 at 10 ms, 0.74 % overshoot, 0.30 ms; 0x6078 counts 1 mA of the 1 A step.
    assert f["value_at_window"] == pytest.approx(0.975, abs=0.002)
    assert f["overshoot"] == pytest.approx(0.0074, abs=0.002)
    assert f["settling_5pct_s"] == pytest.approx(0.3e-3, abs=1e-6)
    assert result.passed and f["resolution_s"] == pytest.approx(1e-4)
    summary = json.loads((tmp_path / "cs" / "summary.json").read_text())
    assert summary["passed"] and summary["figures"]["seed003"]["value_at_10ms"] == 0.975
    assert (tmp_path / "cs" / "current-step.png").stat().st_size > 1000 and (tmp_path / "cs" / "samples.npz").exists()
    _stopped(m)
    # The drive's own PDO records are back as they were (derived layout), and a later download sees no change.
    assert dcf.download_set(m.network.nodes[1], dcf.derive_set(SEED003, 1)).changed == ()
    m.network.disconnect()


def test_current_step_stops_at_the_speed_limit() -> None:
    m = _configured()
    # 1 A on the free rotor: 1900 rad/s^2, 500 rpm after about 27 ms; the step would last 100 ms.
    limits = MotionLimits(current_ma=2000.0, speed_rpm=500.0)
    result = guided.current_step(m.network, 1, limits=limits, duration_us=100_000, period_us=1000)
    assert result.stopped.startswith("stopped at a limit") and "500 rpm" in result.stopped and not result.passed
    speeds = result.samples[1].velocity_rad_s * 60 / (2 * np.pi)
    assert 500 < np.nanmax(speeds) < 560  # one 1 ms sample past the limit: 1.9e3 rad/s^2 x 1 ms = 18 rpm (+ 30 rpm quantum)
    assert len(result.samples[1].t_s) < 40
    _stopped(m)
    with pytest.raises(ValueError, match="exceeds the limit"):
        guided.current_step(m.network, 1, limits=limits, step_ma=2500)
    m.network.disconnect()


def test_an_interrupted_test_stops_the_drive_and_raises_again() -> None:
    m = _configured()

    def interrupt(sync_count: int) -> None:
        if sync_count == 30:
            assert m.drives[1].current_demand_a == pytest.approx(1.0)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        guided.current_step(m.network, 1, limits=LIMITS, monitor=interrupt)
    _stopped(m)
    m.network.disconnect()


def test_velocity_step_holds_the_plateau(tmp_path: Path) -> None:
    m = _configured()
    result = guided.velocity_step(m.network, 1, limits=LIMITS, speed_rpm=2000, out=tmp_path / "vs")
    assert result.passed, result.text()
    assert result.figures["plateau_rpm"] == pytest.approx(2000, abs=5)  # 1 qc/ms = 30 rpm quantum, averaged
    assert (tmp_path / "vs" / "velocity-step.png").exists()
    with pytest.raises(ValueError, match="within the limit"):
        guided.velocity_step(m.network, 1, limits=LIMITS, speed_rpm=5000)
    _stopped(m)
    m.network.disconnect()


def test_sweep_covers_the_range_without_leaving_it() -> None:
    m = _configured()
    result = guided.position_sweep(m.network, 1, limits=LIMITS, low_qc=-20_000, high_qc=30_000, speed_rpm=1500, acceleration_rpm_s=10_000)
    assert result.passed, result.text()
    f = result.figures
    assert [r["target_qc"] for r in f["reached"]] == [-19_800, 29_800, 0]
    assert -20_000 <= f["min_position_qc"] and f["max_position_qc"] <= 30_000
    # The profile's 1500 rpm plus the position loop's overshoot at the end of the ramp (the regulator has no
    # velocity feed-forward here: 1590 rpm measured, 6 %); 10 % bounds it.
    assert f["peak_speed_rpm"] <= 1.1 * 1500
    # The software limits the sweep set are the drive's own again.
    assert m.network.nodes[1].sdo[0x607D][1].raw == -(1 << 31)
    _stopped(m)
    with pytest.raises(ValueError, match="outside the range"):
        guided.position_sweep(m.network, 1, limits=LIMITS, low_qc=1000, high_qc=30_000)
    m.network.disconnect()


def test_heartbeat_loss_stops_every_drive(tmp_path: Path) -> None:
    m = _configured((1, 2))
    result = guided.heartbeat_loss(m.network, [1, 2], limits=LIMITS, out=tmp_path / "hb")
    assert result.passed, result.text()
    for n in (1, 2):
        # EMCY 0x8130 in the tick 50 ms after the last heartbeat; the host stamps that heartbeat after its
        # 100 us send, hence 49.9.
        assert result.figures[f"node{n}_emcy_8130_after_ms"] == pytest.approx(49.9, abs=0.05)
        assert result.figures[f"node{n}_speed_before_loss_rpm"] == pytest.approx(500, abs=5)
        # At rest: below one count per millisecond (30 rpm at 500 lines), averaged over the last 20 samples.
        assert abs(np.mean(result.samples[n].velocity_rad_s[-20:])) * 60 / (2 * np.pi) < 30
        assert m.network.nodes[n].sdo[0x1016][1].raw == 0  # the consumer is off again
        _stopped(m, n)
    m.network.disconnect()
