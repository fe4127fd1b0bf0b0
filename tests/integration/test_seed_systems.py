"""The three seed systems end to end through CAN, judged by the seeds' figures (issue #4).

Each run is a shipped scenario in lockstep: emulated EPOS2s in current mode, the co-simulated robot, the
simulated 1 Mbit/s medium and the python canopen host running the seed's control law over PDOs
(``hil.scenario.run.run_lockstep``, what ``epos-hil demo SCENARIO`` does). The runs are long (the two
computed-torque moves need 30 s of simulated time to settle), so the module runs them once, two at a time in
worker processes (lockstep runs are deterministic: the worker does not change a bit), and the tests read
their figures. They are marked ``e2e`` and left out of the default run; ``pytest -m e2e`` runs them, and
``.ci/run`` does so in its own stage:

- rehabilitation platform (seed 003 sec. 3.4): the two computed-torque moves end within 1 mm of their
  targets; the impedance run's patient force meets eq. 95 within 5 % at the three gain levels (eq. 100, y
  gains doubled and quadrupled);
- Delta (seed 000 sec. V): after 0.5 s the tracking error of eq. 74 stays below 0.02 m, with the torques,
  speeds and currents inside the drive train of docs/plant-delta.md;
- RRR (seed 002 simulation 03): PD and VS-MRAC in scenarios 2 and 3, the ISE/IAE/ITSE/ITAE of the run
  through CAN beside the offline reproduction's (``hil.reproduce.seed002``).
"""

from __future__ import annotations

import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
import pytest

#: The runs: name -> (scenario, overrides, duration in s or None for the scenario's own).
IMPEDANCE_S = 2.3  # the force check looks at the first period after the hand settles: 0.1 s + 2 pi / 3 s
RUNS: dict[str, tuple[str, tuple[str, ...], float | None]] = {
    "rehab3": ("rehab3", (), None),
    "rehab3-rise": ("rehab3-rise", (), None),
    "rrr-vs-mrac-2": ("rrr", (), None),
    "rrr-vs-mrac-3": ("rrr", ("trajectory.reference=3",), None),
    "rrr-pd-2": ("rrr", ("host.law=left-inverse-pd",), None),
    "rrr-pd-3": ("rrr", ("host.law=left-inverse-pd", "trajectory.reference=3"), None),
    "delta": ("delta", (), None),
    "impedance-1": ("rehab3-impedance", (), IMPEDANCE_S),
    "impedance-2": ("rehab3-impedance", ("host.gains.scale=2",), IMPEDANCE_S),
    "impedance-4": ("rehab3-impedance", ("host.gains.scale=4",), IMPEDANCE_S),
}
WORKERS = 2
#: Deselected by default (pyproject's addopts); `.ci/run` runs them in their own stage, `pytest -m e2e` here.
#: The module's runs take several minutes of CPU: the fixture's bound is the whole set's.
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(2400)]


def _run(name: str) -> dict[str, Any]:
    """One run in a worker process: its metrics, checks and the few series the tests need."""
    from hil.scenario import load_scenario
    from hil.scenario.run import run_lockstep

    scenario_name, overrides, duration = RUNS[name]
    result = run_lockstep(load_scenario(scenario_name, overrides), duration_s=duration)
    record = result.record
    return {
        "error": result.error,
        "metrics": dict(result.metrics),
        "checks": [(c.name, c.passed, c.text) for c in result.checks],
        "t_s": result.t_s,
        "tau": record.tau,
        "qd": record.qd,
        "current_setpoint_ma": record.current_setpoint_ma,
        "x_error_m": np.linalg.norm(result.x_reference - result.x_true, axis=1),
    }


@pytest.fixture(scope="module")
def runs() -> dict[str, dict[str, Any]]:
    # The longest runs first, so the two workers finish together.
    with ProcessPoolExecutor(max_workers=WORKERS, mp_context=multiprocessing.get_context("spawn")) as pool:
        return dict(zip(RUNS, pool.map(_run, RUNS)))


def _completed(run: dict[str, Any]) -> None:
    assert run["error"] is None, run["error"]
    assert run["metrics"]["late_cycles"] == 0 and run["metrics"]["missing_pdos"] == 0


# -- seed 003 -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["rehab3", "rehab3-rise"])
def test_computed_torque_moves_settle_within_1_mm(runs: dict, name: str) -> None:
    run = runs[name]
    _completed(run)
    checks = {c[0]: c for c in run["checks"]}
    assert checks["final error"][1], checks["final error"][2]
    assert run["metrics"]["final_error_m"] < 1e-3
    # Settled, not passing through: the last second stays within the bound too.
    assert np.all(run["x_error_m"][-1000:] < 1e-3)


@pytest.mark.parametrize("name", ["impedance-1", "impedance-2", "impedance-4"])
def test_impedance_force_meets_eq_95_within_5_percent(runs: dict, name: str) -> None:
    run = runs[name]
    _completed(run)
    m = run["metrics"]
    assert abs(m["patient_force_y_amplitude_n"] - m["eq95_bound_n"]) <= 0.05 * m["eq95_bound_n"]
    checks = {c[0]: c for c in run["checks"]}
    assert checks["eq. 95 force bound"][1]


def test_impedance_bound_scales_with_the_gains(runs: dict) -> None:
    # Eq. 95 with Kp_y, Kv_y doubled and quadrupled at w = 3: sqrt((Kv w)^2 + (Kp - w^2)^2) grows from
    # sqrt(901) to sqrt(3721) and sqrt(15481); the runs' bounds (same M_yy and A) follow exactly.
    bounds = [runs[f"impedance-{k}"]["metrics"]["eq95_bound_n"] for k in (1, 2, 4)]
    factors = [math.sqrt((10 * k * 3) ** 2 + (10 * k - 9) ** 2) for k in (1, 2, 4)]
    np.testing.assert_allclose(np.array(bounds) / bounds[0], np.array(factors) / factors[0], rtol=1e-12)


# -- seed 000 -----------------------------------------------------------------------------------------------


def test_delta_tracks_eq_74_within_2_cm_after_half_a_second(runs: dict) -> None:
    run = runs["delta"]
    _completed(run)
    after = run["t_s"] >= 0.5
    assert run["t_s"][-1] >= 10.0 - 1e-3
    assert float(run["x_error_m"][after].max()) < 0.02


def test_delta_stays_inside_its_drive_train(runs: dict) -> None:
    from hil.reproduce.seed000 import EPOS2_70_10, GP52C_4STAGE
    from hil.scenario.build import DELTA_GEAR_RATIO

    run = runs["delta"]
    tau = run["tau"]  # joint torques the host commanded (N m at the gear output)
    after = run["t_s"] >= 1.0  # the periodic part (the smooth start-up is over)
    rms = np.sqrt(np.mean(tau[after] ** 2, axis=0))
    assert np.all(rms <= GP52C_4STAGE.continuous_torque_nm), rms
    assert np.all(np.abs(tau).max(axis=0) <= GP52C_4STAGE.intermittent_torque_nm)
    motor_speed = np.abs(run["qd"]) * DELTA_GEAR_RATIO
    assert motor_speed.max() <= GP52C_4STAGE.max_input_speed_rad_s
    current_a = np.abs(run["current_setpoint_ma"]) * 1e-3
    assert current_a.max() <= EPOS2_70_10.peak_current_a
    assert np.sqrt(np.mean(current_a[after] ** 2, axis=0)).max() <= EPOS2_70_10.continuous_current_a


# -- seed 002 -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["rrr-vs-mrac-2", "rrr-vs-mrac-3", "rrr-pd-2", "rrr-pd-3"])
def test_rrr_simulation_03_through_can_beside_the_offline_metrics(runs: dict, name: str) -> None:
    run = runs[name]
    _completed(run)
    m = run["metrics"]
    can = np.array([[m[f"{k}_{j}"] for k in ("ise", "iae", "itse", "itae")] for j in (1, 2, 3)])
    # The run's report puts the offline reproduction's table (hil.reproduce.seed002, the plants issue's
    # simulation 03 for the same law and reference, over the same 10 000 steps) beside its own.
    offline = np.array([[m[f"offline_{k}_{j}"] for k in ("ise", "iae", "itse", "itae")] for j in (1, 2, 3)])
    print(f"\n{name}: ISE IAE ITSE ITAE per joint\n  CAN     {np.array2string(can, precision=5)}\n"
          f"  offline {np.array2string(offline, precision=5)}")
    assert np.all(np.isfinite(can))
    # Through CAN the arm sees what the offline run does not: encoder quantisation (192 000 qc per joint turn),
    # the set-point applied one 1 ms cycle after its measurement, the current loop, and the 1 mA resolution of
    # 0x2030: with Table 4's k_t = 0.687 mN m/A through 96:1, half a milliampere is 3.3e-5 N m at a joint.
    # On joint 2 (6.5e-4 kg m^2) the rounding is an acceleration error of up to 0.05 rad/s^2. It shows on the
    # joints that hold still, whose metrics are small and dominated by steady errors: VS-MRAC's relay term
    # rejects most of it (measured: under 1 % on the moving joints, +5.7 % on joint 2's IAE in scenario 2),
    # so its metrics are held within 10 %. The PD (kp = 0.3 1/s^2, no integral) does not: the rounding can
    # hold a steady error of up to 0.05 / 0.3 = 0.17 rad while a set-point is held (measured +24 % on joint
    # 2's IAE in scenario 2), so the PD's metrics are held within 30 %.
    rtol = 0.10 if "vs-mrac" in name else 0.30
    np.testing.assert_allclose(can, offline, rtol=rtol)
