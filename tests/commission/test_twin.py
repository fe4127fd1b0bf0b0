"""The twin check against a machine whose true motor differs from the scenario's: the fit recovers the
perturbed parameters within hil.commission.twin.TOLERANCES (the reasons are there), the refitted emulator
reproduces the machine, and the fitted scenario file loads."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from hil.commission import dcf, twin
from hil.host.safety import MotionNotAllowed
from hil.scenario.schema import load_scenario

from .conftest import CATALOGUE, LIMITS, make_machine

FIELDS = ("resistance_ohm", "inductance_h", "rotor_inertia_kg_m2", "viscous_friction_nm_s_rad")
PERTURBATIONS = {
    "heavier-hotter": dict(resistance_ohm=0.33, inductance_h=0.09e-3, rotor_inertia_kg_m2=1.8e-5, viscous_friction_nm_s_rad=1.5e-5),
    "lighter-cooler": dict(resistance_ohm=0.27, rotor_inertia_kg_m2=1.4e-5),  # b stays 0
}


def _within(value: float, true: float, name: str) -> bool:
    if name == "viscous_friction_nm_s_rad" and abs(true) < 1e-6:
        return abs(value - true) <= twin.VISCOUS_ABS_TOL
    return abs(value - true) <= twin.TOLERANCES[name] * abs(true)


@pytest.mark.parametrize("case", sorted(PERTURBATIONS))
def test_twin_check_recovers_a_perturbed_motor(case: str, tmp_path: Path) -> None:
    true = dataclasses.replace(CATALOGUE, **PERTURBATIONS[case])
    m = make_machine((2,), true)
    scenario = load_scenario("rehab3")
    result = twin.twin_check(m.network, 2, scenario=scenario, parameter_set=dcf.derive_set(scenario, 2), limits=LIMITS, out=tmp_path)
    for name in FIELDS:
        assert _within(getattr(result.fitted, name), getattr(true, name), name), (name, getattr(result.fitted, name), getattr(true, name))
        # The same method on the twin, whose motor it knows, finds the catalogue values back.
        assert _within(getattr(result.twin_fit, name), getattr(CATALOGUE, name), name), name
    assert result.refit_reproduces and result.passed, result.text()
    changed = {name for name in FIELDS if getattr(true, name) != getattr(CATALOGUE, name)}
    assert {name for name, d in result.differs().items() if d} == changed
    # The catalogue twin does not reproduce the machine: the check can tell them apart.
    assert result.rms["current_step_twin_a"] > twin.REFIT_BOUNDS["current_step_refit_a"]
    # The fitted scenario loads and carries the fitted motor.
    fitted = load_scenario(result.scenario_file)
    for name in FIELDS:
        assert fitted.drives.motor.get(name, getattr(CATALOGUE, name)) == pytest.approx(getattr(result.fitted, name), rel=1e-12)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["passed"] and set(summary["fitted"]) == set(FIELDS)
    for name in ("twin-current-step.png", "twin-velocity-step.png", "machine/current-step/summary.json", "refit/velocity-step/samples.npz"):
        assert (tmp_path / name).exists(), name
    m.network.disconnect()


def test_twin_check_refuses_before_anything_moves() -> None:
    m = make_machine((1,))
    scenario = load_scenario("rehab3")
    with pytest.raises(ValueError, match="without limits"):
        twin.twin_check(m.network, 1, scenario=scenario, parameter_set=dcf.derive_set(scenario, 1), limits=None)
    with pytest.raises(MotionNotAllowed, match="--allow-real-bus"):
        twin.twin_check(m.network, 1, scenario=scenario, parameter_set=dcf.derive_set(scenario, 1), limits=LIMITS, bus="socketcan:can0")
    assert m.network.nodes[1].sdo[0x60F6][1].raw == 300  # not even the DCF was downloaded
    m.network.disconnect()


@pytest.mark.parametrize(("period_us", "repeats", "delay"), [(300, 1, None), (500, 1, 1), (500, None, None), (1000, None, None)])
def test_the_winding_fit_from_coarser_samples(period_us: int, repeats: int | None, delay: int | None) -> None:
    """What a real bus's SYNC period allows: one step sampled every 300 us still decides the sample delay and
    gives R and L; at 500 us one step needs the delay given (the emulator's is 1 loop sample); repeated steps
    with shifted samples (the default when the SYNCs are slower than the loop) need nothing given, even at
    1 ms. Tolerances as TOLERANCES."""
    from hil.commission import fit, guided

    true = dataclasses.replace(CATALOGUE, resistance_ohm=0.33, inductance_h=0.09e-3)
    m = make_machine((1,), true)
    dcf.download_set(m.network.nodes[1], dcf.derive_set(load_scenario("rehab3"), 1))
    step = guided.current_step(m.network, 1, limits=LIMITS, period_us=period_us, repeats=repeats)
    assert step.figures["runs"] == (repeats or period_us // 100)
    s = step.samples[1]
    w = fit.fit_winding(s.t_s, s.current_a, step.figures["changes"], CATALOGUE, 0.644, 2236, delay=delay)
    assert _within(w.resistance_ohm, 0.33, "resistance_ohm") and _within(w.inductance_h, 0.09e-3, "inductance_h"), w
    m.network.disconnect()


def test_twin_check_on_a_timed_bus() -> None:
    """The machine on the simulated medium with bit timing at 1 Mbit/s: a SYNC and its two TxPDOs take about
    0.26 ms of bus, so the current step cannot be sampled every 100 us; it is repeated with shifted samples
    and the fit still finds R and L within TOLERANCES."""
    from epos import EposDrive
    from epos.drive import DriveConfig
    from hil.bus.simbus import SimBus
    from hil.host.lockstep import LockstepNetwork
    from hil.scheduler import Scheduler

    true = dataclasses.replace(CATALOGUE, **PERTURBATIONS["heavier-hotter"])
    network = LockstepNetwork(Scheduler([EposDrive(1, DriveConfig(motor=true))], medium=SimBus(1_000_000)))
    network.run_for(100)
    scenario = load_scenario("rehab3")
    result = twin.twin_check(network, 1, scenario=scenario, parameter_set=dcf.derive_set(scenario, 1), limits=LIMITS)
    step = result.tests["machine"]["current-step"]
    assert step.figures["resolution_s"] > 2e-4 and step.figures["runs"] > 1
    for name in FIELDS:
        assert _within(getattr(result.fitted, name), getattr(true, name), name), (name, getattr(result.fitted, name))
    assert result.refit_reproduces, result.text()
    network.disconnect()
