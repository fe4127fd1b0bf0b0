"""The twin check: the same guided tests on the machine and on the emulator configured from the same DCF.

Order of :func:`twin_check`:

1. the DCF is downloaded to the machine's drive (verified, read back) unless told not to;
2. on the machine: the velocity step, then the current step (:mod:`hil.commission.guided`);
3. the twin: one emulated EPOS2 with the scenario's motor (what the project believes the machine is) in
   lockstep, the same DCF downloaded, the same two tests with the same settings;
4. the fit (:mod:`hil.commission.fit`): J and b from the machine's velocity step, then R and L from its
   current step (with that J and b in the back-EMF); the same fit on the twin's records says how well the
   method recovers parameters it knows (its bias);
5. the refitted twin: the emulator again with the fitted motor, the same tests; the responses of machine,
   twin and refit are overlaid and their RMS differences reported;
6. the fitted motor is written back as a scenario file (the scenario's tables, ``[drives.motor]`` holding
   the fitted ``epos.MotorParameters`` fields), which ``hil.scenario`` loads and validates.

k_t and k_e are not fitted: with the current measured and the torque unknown, only J / k_t and b / k_t are
observable from the mechanical response, and the electrical response sees k_e only through the small
back-EMF of a 10 ms step. They stay the scenario's; J and b are therefore "as seen through the catalogue k_t".
On the real mechanism J is the inertia the motor turns: rotor, gearhead and whatever the joint carries in
the pose of the test.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import canopen
import numpy as np

from canopen_dict.indices import ODIndex
from canopen_dict.units import current_i_gain_to_v_per_a_s, current_p_gain_to_v_per_a
from epos import EposDrive
from epos.drive import DriveConfig
from epos.motor.dc_motor import MotorParameters

from ..host.lockstep import LockstepNetwork
from ..host.safety import MotionLimits
from ..host.session import add_epos2_nodes
from ..scheduler import Scheduler
from . import dcf, fit, guided
from .pacing import Pacer
from .report import plot_overlay, write_json

__all__ = ["TOLERANCES", "TwinResult", "emulated_network", "scenario_toml", "twin_check"]

#: Relative tolerances of the recovered parameters, and why (checked in tests/commission/test_twin.py):
TOLERANCES: dict[str, float] = {
    # 100 samples of a 1 A step quantised to 1 mA by 0x6078: b_d Kp and a are each resolved to well under
    # 0.5 %; the fit on the emulator lands within 0.1 %. 2 % leaves room for a real drive's measurement noise.
    "resistance_ohm": 0.02,
    "inductance_h": 0.02,
    # Over 900 samples the impulse k_t sum(i) dt is known to 1 mA x 1 s and the speed step (3000 rpm) to one
    # count per ms: J to 0.2 %; 2 % as above.
    "rotor_inertia_kg_m2": 0.02,
    # b shows only on the plateau current (b w / k_t: 208 mA at 3000 rpm for 2e-5 N m s/rad), known to about
    # 1 mA: 0.5 % of that; 5 % relative, or 2e-7 N m s/rad absolute when b is near 0 (1 mA at 3000 rpm).
    "viscous_friction_nm_s_rad": 0.05,
}
VISCOUS_ABS_TOL = 2e-7
#: How closely the refitted twin must reproduce the machine (RMS over the whole test, after the time alignment
#: of :func:`_rms`): 3 mA on the current step, 3 counts of 0x6078 (10 % more R moves the first sample after a
#: 1 A step by about 20 mA; the catalogue twin of a machine with R + 10 % differs by 5 mA RMS over 10 ms);
#: 5 qc of position on the velocity step (the catalogue twin of a machine with J + 15 %, b = 15 uN m s/rad
#: differs by 21 qc; the refit by 0.3 qc).
REFIT_BOUNDS: dict[str, float] = {"current_step_refit_a": 3e-3, "velocity_step_refit_qc": 5.0}


@dataclass
class TwinResult:
    """What :func:`twin_check` found: the fitted motor, the twin's own fit (the method's bias), the responses."""

    node_id: int
    believed: MotorParameters
    fitted: MotorParameters
    twin_fit: MotorParameters
    rms: dict[str, float] = field(default_factory=dict)
    tests: dict[str, dict[str, guided.TestResult]] = field(default_factory=dict)
    scenario_file: Path | None = None
    report_dir: Path | None = None

    @property
    def passed(self) -> bool:
        return all(t.stopped == "completed" for run in self.tests.values() for t in run.values()) and self.refit_reproduces

    @property
    def refit_reproduces(self) -> bool:
        """The refitted twin reproduces the machine: RMS differences <= 3 mA on the current step (3 counts of 0x6078)
        and <= 5 qc of position on the velocity step (:data:`REFIT_BOUNDS`)."""
        return all(self.rms.get(key, math.inf) <= bound for key, bound in REFIT_BOUNDS.items())

    def differs(self) -> dict[str, bool]:
        """Per fitted parameter: the machine's value lies outside the believed one's tolerance (TOLERANCES)."""
        out = {}
        for f, tol in TOLERANCES.items():
            believed, fitted = getattr(self.believed, f), getattr(self.fitted, f)
            bound = VISCOUS_ABS_TOL if f == "viscous_friction_nm_s_rad" and abs(believed) < 1e-6 else tol * abs(believed)
            out[f] = abs(fitted - believed) > bound
        return out

    def summary(self) -> dict[str, Any]:
        fields = ("resistance_ohm", "inductance_h", "rotor_inertia_kg_m2", "viscous_friction_nm_s_rad")
        return {
            "differs": self.differs(),
            "node": self.node_id,
            "passed": self.passed,
            "believed": {f: getattr(self.believed, f) for f in fields},
            "fitted": {f: getattr(self.fitted, f) for f in fields},
            "fitted_over_believed": {f: getattr(self.fitted, f) / getattr(self.believed, f) if getattr(self.believed, f) else None for f in fields},
            "twin_fit_error": {f: _rel(getattr(self.twin_fit, f), getattr(self.believed, f), f) for f in fields},
            "tolerances": TOLERANCES,
            "rms": self.rms,
            "refit_reproduces": self.refit_reproduces,
            "scenario_file": str(self.scenario_file) if self.scenario_file else None,
        }

    def text(self) -> str:
        lines = [f"twin check, node {self.node_id}"]
        for f, unit, scale in (("resistance_ohm", "ohm", 1.0), ("inductance_h", "mH", 1e3), ("rotor_inertia_kg_m2", "g cm^2", 1e7),
                               ("viscous_friction_nm_s_rad", "uN m s/rad", 1e6)):  # fmt: skip
            b, m, t = getattr(self.believed, f) * scale, getattr(self.fitted, f) * scale, getattr(self.twin_fit, f) * scale
            mark = "differs" if self.differs()[f] else "same   "
            lines.append(f"  {f:27s} believed {b:10.5g} {unit:11s} machine {m:10.5g} {mark}  (the method on the twin: {t:10.5g})")
        for key, value in self.rms.items():
            lines.append(f"  rms {key} = {value:.4g}")
        lines.append(f"  refitted twin reproduces the machine: {'yes' if self.refit_reproduces else 'NO'}")
        if self.scenario_file:
            lines.append(f"  fitted scenario: {self.scenario_file}")
        lines.append(f"RESULT {'PASS' if self.passed else 'FAIL'}")
        return "\n".join(lines)


def _rel(value: float, reference: float, name: str) -> float:
    if reference == 0:
        return abs(value)
    return abs(value - reference) / abs(reference)


def emulated_network(node_ids: tuple[int, ...], motor: MotorParameters, supply_voltage_v: float = 24.0) -> LockstepNetwork:
    """A LockstepNetwork with one emulated EPOS2 (free shaft) per node ID, booted."""
    drives = [EposDrive(n, DriveConfig(motor=motor, supply_voltage_v=supply_voltage_v)) for n in node_ids]
    network = LockstepNetwork(Scheduler(drives))
    network.run_for(100)
    add_epos2_nodes(network, node_ids)
    return network


def _run_tests(network: canopen.Network, node_id: int, limits: MotionLimits, settings: Mapping[str, Mapping[str, Any]],
               bus: object, allow_real_bus: bool, pacer: Pacer | None, out: Path | None) -> dict[str, guided.TestResult]:  # fmt: skip
    v = guided.velocity_step(network, node_id, limits=limits, bus=bus, allow_real_bus=allow_real_bus, pacer=pacer,
                             out=out / "velocity-step" if out else None, **settings["velocity-step"])  # fmt: skip
    c = guided.current_step(network, node_id, limits=limits, bus=bus, allow_real_bus=allow_real_bus, pacer=pacer,
                            out=out / "current-step" if out else None, **settings["current-step"])  # fmt: skip
    return {"velocity-step": v, "current-step": c}


def _fit(tests: Mapping[str, guided.TestResult], node_id: int, believed: MotorParameters, gains: tuple[int, int], supply_v: float) -> MotorParameters:
    v = tests["velocity-step"].samples[node_id]
    mech = fit.fit_mechanics(v.t_s, v.current_a, v.position_rad, believed.torque_constant_nm_a)
    b = max(0.0, mech.viscous_friction_nm_s_rad)
    base = dataclasses.replace(believed, rotor_inertia_kg_m2=mech.rotor_inertia_kg_m2, viscous_friction_nm_s_rad=b)
    c = tests["current-step"]
    s = c.samples[node_id]
    before = s.t_s < c.figures["t_step_s"]
    omega0 = float(np.nanmean(s.velocity_rad_s[before][-5:])) if before.any() else 0.0
    wind = fit.fit_winding(s.t_s, s.current_a, [tuple(ch) for ch in c.figures["changes"]], base,
                           current_p_gain_to_v_per_a(gains[0]), current_i_gain_to_v_per_a_s(gains[1]),
                           supply_v=supply_v, omega0_rad_s=omega0)  # fmt: skip
    return dataclasses.replace(base, resistance_ohm=wind.resistance_ohm, inductance_h=wind.inductance_h)


def _rms(
    a: guided.Samples, b: guided.Samples, key: str, *, relative: bool = False, shift_s: float = 2e-3,
    start_a_s: float | None = None, start_b_s: float | None = None, window_s: float = math.inf,
) -> float:
    """RMS difference of one channel, ``b`` shifted in time (within +-``shift_s``, 0.1 ms steps) to fit ``a`` best.

    Times count from ``start_*_s`` (default each record's first sample), over ``window_s``. The shift takes out
    where each run's SYNCs fall within the drive's 1 ms regulator period and how late a SYNC reaches the drive
    on a timed bus: the host cannot choose either (on a real bus it does not know them), and at 3000 rpm a
    0.5 ms offset alone is 50 qc.
    """
    x, y = getattr(a, key), getattr(b, key)
    if relative:  # positions: from where each run started
        x, y = x - x[np.isfinite(x)][0], y - y[np.isfinite(y)][0]
    ta = a.t_s - (a.t_s[0] if start_a_s is None else start_a_s)
    tb = b.t_s - (b.t_s[0] if start_b_s is None else start_b_s)
    in_a = (ta >= -1e-9) & (ta < window_s - 1e-9)
    ta, x = ta[in_a], x[in_a]
    good_b = np.isfinite(y)
    best = math.inf
    for shift in np.arange(-shift_s, shift_s + 1e-12, 1e-4):
        yb = np.interp(ta + shift, tb[good_b], y[good_b], left=np.nan, right=np.nan)
        d = x - yb
        d = d[np.isfinite(d)]
        if len(d) > len(x) // 2:
            best = min(best, float(np.sqrt(np.mean(d**2))))
    return best


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if isinstance(value, int) or math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def scenario_toml(tables: Mapping[str, Any], comment: str = "") -> str:
    """TOML text of scenario tables (scalars first, then sub-tables with dotted headers)."""
    lines = [f"# {line}" for line in comment.splitlines()]

    def emit(prefix: str, table: Mapping[str, Any]) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
        subs = {k: v for k, v in table.items() if isinstance(v, Mapping)}
        if prefix and (scalars or not subs):
            lines.append(f"\n[{prefix}]")
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in subs.items():
            emit(f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k), v)

    emit("", tables)
    return "\n".join(lines).lstrip("\n") + "\n"


def _fitted_scenario(scenario: Any, fitted: MotorParameters, believed: MotorParameters) -> dict[str, Any]:
    tables = json.loads(json.dumps(scenario.tables))  # a deep copy of plain data
    drives = tables.setdefault("drives", {})
    motor = dict(drives.get("motor", {}))
    for f in dataclasses.fields(MotorParameters):
        value = getattr(fitted, f.name)
        if value != getattr(believed, f.name) or f.name in motor:
            motor[f.name] = float(value)
    drives["motor"] = motor
    head = tables.setdefault("scenario", {})
    head["title"] = f"{head.get('title', scenario.name)} (motor fitted by the twin check)"
    return tables


def twin_check(
    network: canopen.Network,
    node_id: int,
    *,
    scenario: Any,
    parameter_set: dcf.ParameterSet,
    limits: MotionLimits | None,
    bus: object = None,
    allow_real_bus: bool = False,
    pacer: Pacer | None = None,
    out: str | Path | None = None,
    download_to_machine: bool = True,
    current_step_ma: int = 1000,
    speed_rpm: int = 3000,
    acceleration_rpm_s: int = 20_000,
    current_period_us: int = 100,
) -> TwinResult:
    """Run the twin check (module docstring) on ``node_id`` of ``network``; write the report and the fitted scenario to ``out``.

    Raises
    ------
    ValueError, hil.host.safety.MotionNotAllowed
        As the guided tests (no limits; a bus that may be real without the opt-in), before anything moves.
    """
    limits = guided.check_motion_allowed(network, bus, allow_real_bus, limits)
    folder = Path(out) if out is not None else None
    from ..scenario.build import scenario_motor  # the scenario's motor, [drives.motor] applied

    believed = scenario_motor(scenario)
    supply_v = float(scenario.drives.supply_voltage_v)
    pset = dataclasses.replace(parameter_set, node_id=node_id)
    node = network.nodes.get(node_id) or add_epos2_nodes(network, [node_id])[0]
    if download_to_machine:
        dcf.download_set(node, pset, source="twin check DCF")
    gains = (dcf._read(node, (ODIndex.CURRENT_CONTROL_PARAMETER_SET, 1)), dcf._read(node, (ODIndex.CURRENT_CONTROL_PARAMETER_SET, 2)))
    settings = {
        "velocity-step": {"speed_rpm": speed_rpm, "acceleration_rpm_s": acceleration_rpm_s},
        "current-step": {"step_ma": current_step_ma, "period_us": current_period_us},
    }
    result_tests: dict[str, dict[str, guided.TestResult]] = {}
    result_tests["machine"] = _run_tests(network, node_id, limits, settings, bus, allow_real_bus, pacer, folder / "machine" if folder else None)
    runs: dict[str, MotorParameters] = {"twin": believed}
    twin_net = emulated_network((node_id,), believed, supply_v)
    try:
        dcf.download_set(twin_net.nodes[node_id], pset, source="twin check DCF")
        result_tests["twin"] = _run_tests(twin_net, node_id, limits, settings, None, False, None, folder / "twin" if folder else None)
    finally:
        twin_net.disconnect()
    fitted = _fit(result_tests["machine"], node_id, believed, gains, supply_v)
    twin_fit = _fit(result_tests["twin"], node_id, believed, gains, supply_v)
    runs["refit"] = fitted
    refit_net = emulated_network((node_id,), fitted, supply_v)
    try:
        dcf.download_set(refit_net.nodes[node_id], pset, source="twin check DCF")
        result_tests["refit"] = _run_tests(refit_net, node_id, limits, settings, None, False, None, folder / "refit" if folder else None)
    finally:
        refit_net.disconnect()
    result = TwinResult(node_id, believed, fitted, twin_fit, tests=result_tests)
    m = {k: result_tests["machine"][k].samples[node_id] for k in settings}
    rad_per_qc = 2 * math.pi / (4 * dcf._read(node, (ODIndex.SENSOR_CONFIGURATION, 1)))
    for name in ("twin", "refit"):
        other = {k: result_tests[name][k].samples[node_id] for k in settings}
        # The first step only (the machine may have repeated it with shifted samples, the emulator does not
        # need to), from the SYNC that applied it; shifts of up to 0.3 ms (3 loop samples) allowed.
        cm, co = result_tests["machine"]["current-step"], result_tests[name]["current-step"]
        result.rms[f"current_step_{name}_a"] = _rms(
            m["current-step"], other["current-step"], "current_a", shift_s=3e-4, start_a_s=cm.figures["t_step_s"],
            start_b_s=co.figures["t_step_s"], window_s=cm.settings["duration_us"] * 1e-6,
        )  # fmt: skip
        result.rms[f"velocity_step_{name}_rpm"] = _rms(m["velocity-step"], other["velocity-step"], "velocity_rad_s") * 60 / (2 * math.pi)
        result.rms[f"velocity_step_{name}_qc"] = _rms(m["velocity-step"], other["velocity-step"], "position_rad", relative=True) / rad_per_qc
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        tables = _fitted_scenario(scenario, fitted, believed)
        text = scenario_toml(tables, f"Written by the twin check (epos-hil commission twin), node {node_id}: [drives.motor] is the fitted motor.")
        path = folder / "scenario-fitted.toml"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
        result.scenario_file = path
        for test, channels in (("current-step", (("current_a", "current 0x6078 (A)", 1.0),)),
                               ("velocity-step", (("velocity_rad_s", "speed (rpm)", 60 / (2 * math.pi)), ("current_a", "current (A)", 1.0)))):  # fmt: skip
            series = {name: result_tests[name][test].samples[node_id].as_dict() for name in ("machine", "twin", "refit")}
            plot_overlay(folder / f"twin-{test}.png", f"twin check, node {node_id}: {test}", series, channels)
        write_json(folder / "summary.json", result.summary())
        (folder / "summary.txt").write_text(result.text() + "\n", encoding="utf-8")
        result.report_dir = folder
    return result
