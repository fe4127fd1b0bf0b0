"""Scenario files: what a run of one seed system is made of, read from TOML and checked before anything runs.

A scenario names the system (``rehab3``, ``delta``, ``rrr``), the emulated side (the drives with their motor
and supply, the plant with its true parameters, the CAN medium with its faults) and the host side (the SYNC
period, the control law and its gains, the host's own copy of the robot model, perturbed as a scenario
wishes, the trajectory, the safety limits), and the checks that judge the run. The format is in
``docs/scenarios.md``; the shipped files are in ``hil/scenario/data/``.

Everything is validated here, with the file and the key in every message; unknown keys are errors (a typo
must not silently leave a default in place). Overrides from the command line (``--set host.gains.kp=[1,2,3]``)
are applied to the parsed tables before validation, so they get the same checks.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = [
    "SYSTEMS",
    "BusSection",
    "CheckSection",
    "DrivesSection",
    "HostSection",
    "PatientSection",
    "PlantSection",
    "Scenario",
    "ScenarioError",
    "TrajectorySection",
    "apply_override",
    "list_scenarios",
    "load_scenario",
    "parse_scenario",
    "scenario_path",
]

#: The seed systems a scenario can run (``plant.get_model`` names).
SYSTEMS = ("rehab3", "delta", "rrr")
#: The laws a host can run, by system.
LAWS: dict[str, tuple[str, ...]] = {
    "rehab3": ("computed-torque-integral", "impedance"),
    "delta": ("pd-computed-torque",),
    "rrr": ("left-inverse-pd", "left-inverse-vs-mrac"),
}
#: The trajectory kinds, by system.
TRAJECTORIES: dict[str, tuple[str, ...]] = {
    "rehab3": ("setpoint", "quintic"),
    "delta": ("eq74",),
    "rrr": ("seed002",),
}
_DATA_PACKAGE = "hil.scenario.data"


class ScenarioError(ValueError):
    """A scenario file or an override is wrong; the message names the file and the key."""


# -- a strict reader for one TOML table --------------------------------------------------------------------------


class _Table:
    """Read typed keys from one table; :meth:`done` rejects the keys nobody asked for."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, Mapping):
            raise ScenarioError(f"{where} must be a table, got {type(data).__name__}")
        self.data = dict(data)
        self.where = where
        self.used: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def string(self, key: str, default: str | None = None, *, choices: Sequence[str] | None = None) -> str:
        value = self.raw(key, default)
        if value is None:
            raise ScenarioError(f"{self._key(key)} is required")
        if not isinstance(value, str):
            raise ScenarioError(f"{self._key(key)} must be a string, got {value!r}")
        if choices is not None and value not in choices:
            raise ScenarioError(f"{self._key(key)} = {value!r} is not one of {', '.join(choices)}")
        return value

    def number(self, key: str, default: float | None = None, *, positive: bool = False, minimum: float | None = None) -> float:
        value = self.raw(key, default)
        if value is None:
            raise ScenarioError(f"{self._key(key)} is required")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ScenarioError(f"{self._key(key)} must be a finite number, got {value!r}")
        if positive and not value > 0:
            raise ScenarioError(f"{self._key(key)} must be > 0, got {value!r}")
        if minimum is not None and value < minimum:
            raise ScenarioError(f"{self._key(key)} must be >= {minimum:g}, got {value!r}")
        return float(value)

    def optional_number(self, key: str, *, positive: bool = False) -> float | None:
        if key not in self.data:
            self.used.add(key)
            return None
        return self.number(key, positive=positive)

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None, maximum: int | None = None) -> int:
        value = self.raw(key, default)
        if value is None:
            raise ScenarioError(f"{self._key(key)} is required")
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{self._key(key)} must be an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise ScenarioError(f"{self._key(key)} must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise ScenarioError(f"{self._key(key)} must be <= {maximum}, got {value}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise ScenarioError(f"{self._key(key)} must be true or false, got {value!r}")
        return value

    def vector(self, key: str, length: int | None = None, default: Sequence[float] | None = None) -> tuple[float, ...] | None:
        value = self.raw(key, default)
        if value is None:
            return None
        if isinstance(value, (int, float)) and not isinstance(value, bool) and length is not None:
            value = [value] * length  # one number for every axis
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value
        ):
            raise ScenarioError(f"{self._key(key)} must be a list of finite numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise ScenarioError(f"{self._key(key)} must have {length} entries, got {len(value)}")
        return tuple(float(v) for v in value)

    def table(self, key: str) -> _Table:
        value = self.raw(key, {})
        return _Table(value, self._key(key))

    def factors(self, key: str) -> dict[str, float | tuple[float, ...]]:
        """A table of scale factors ``name = factor`` (or a list of factors), each finite and > 0."""
        sub = self.table(key)
        out: dict[str, float | tuple[float, ...]] = {}
        for name, value in sub.data.items():
            sub.used.add(name)
            if isinstance(value, (list, tuple)):
                vec = sub.vector(name)
                assert vec is not None
                if not all(v > 0 for v in vec):
                    raise ScenarioError(f"{sub._key(name)} factors must be > 0, got {value!r}")
                out[name] = vec
            else:
                out[name] = sub.number(name, positive=True)
        return out

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ScenarioError(f"{self.where or 'top level'}: unknown key(s) {', '.join(unknown)}")


# -- the sections ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BusSection:
    """``[bus]``: the simulated CAN medium of lockstep runs (ignored on a real bus)."""

    bitrate: int = 1_000_000
    #: ``hil.bus.simbus.FaultConfig`` fields (drop_probability, delay_probability, delay_min_us, ...).
    faults: Mapping[str, Any] = field(default_factory=dict)
    #: Seed of the fault generator.
    seed: int = 0
    #: Trace formats written to the report folder (python-can writers by suffix).
    trace: tuple[str, ...] = (".log", ".asc")


@dataclass(frozen=True)
class DrivesSection:
    """``[drives]``: the emulated EPOS2s, one per joint in the joints' order."""

    nodes: tuple[int, ...]
    supply_voltage_v: float = 24.0
    #: 0x60F6:01 / 0x60F6:02 (OD units: mV/A and V/(A s)), written by the host before enabling.
    current_gains: tuple[int, int] = (644, 2236)
    #: The true machine's motor: ``epos.MotorParameters`` field overrides of the system's motor.
    motor: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class PlantSection:
    """``[plant]``: the true robot, as the emulator integrates it."""

    step_us: int = 100
    integrator: str = "midpoint"  # hil.cosim.DEFAULT_INTEGRATOR
    #: Scale factors of the true plant's parameters against the nominal (``masses``, or a parameter name).
    scale: Mapping[str, float | tuple[float, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class HostSection:
    """``[host]``: the controller, with its own copy of the model."""

    law: str
    period_us: int = 1000
    #: Law gains (law-specific keys, see ``docs/scenarios.md``).
    gains: Mapping[str, Any] = field(default_factory=dict)
    #: Scale factors of the host's model against the nominal (``masses``, or a parameter name).
    model_scale: Mapping[str, float | tuple[float, ...]] = field(default_factory=dict)
    #: Viscous joint friction the host compensates (N m s/rad or N s/m per joint).
    friction_viscous: tuple[float, ...] | None = None
    #: Host-side safety limits: set values clipped to ``current_limit_ma``; a speed above ``speed_limit_rpm``
    #: stops the run.
    current_limit_ma: int | None = None
    speed_limit_rpm: float | None = None
    #: ``CyclicController.max_missing_cycles``: consecutive cycles without a drive's TxPDOs that stop the run.
    missing_cycles: int = 50
    #: ``hil.host.epos2.STANDARD_LAYOUTS`` name of the cyclic PDO layout.
    pdo_layout: str = "current-mode-compact"
    #: Speeds from 0x606C (1) or from the positions of the last N SYNCs (``CyclicController.velocity_window``).
    velocity_window: int = 1
    #: ``CyclicController.rest_speed``: below these joint speeds the gears' power flow follows the law's intent.
    rest_speed: tuple[float, ...] | None = None


@dataclass(frozen=True)
class TrajectorySection:
    """``[trajectory]``: the host's reference."""

    kind: str
    target: tuple[float, ...] | None = None
    duration_s: float | None = None
    start: str = "smooth"
    reference: int = 2  # seed 002's Table 6 scenario


@dataclass(frozen=True)
class PatientSection:
    """``[patient]``: a person's hand on the end effector imposing a motion (seed 003's impedance study)."""

    amplitude_m: float = 0.020
    omega_rad_s: float = 3.0
    stroke_m: float = 0.3
    stroke_duration_s: float = 6.0
    stiffness_n_m: float = 20_000.0
    damping_n_s_m: float = 400.0


@dataclass(frozen=True)
class CheckSection:
    """``[check]``: the figures that judge the run (each optional)."""

    #: Task-space distance to ``trajectory.target`` at the end of the run (m).
    final_error_max_m: float | None = None
    #: Largest task-space tracking error after ``tracking_after_s`` (m).
    tracking_error_max_m: float | None = None
    tracking_after_s: float = 0.0
    #: Relative agreement of the patient's peak y force with eq. 95.
    force_bound_rtol: float | None = None


@dataclass(frozen=True)
class Scenario:
    """One validated scenario (see the module docstring)."""

    name: str
    title: str
    system: str
    duration_s: float
    drives: DrivesSection
    plant: PlantSection
    host: HostSection
    trajectory: TrajectorySection
    bus: BusSection = field(default_factory=BusSection)
    patient: PatientSection | None = None
    check: CheckSection = field(default_factory=CheckSection)
    source: str = "<string>"
    #: The parsed tables after overrides (what the report stores).
    tables: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @property
    def n_joints(self) -> int:
        return len(self.drives.nodes)

    @property
    def cycles(self) -> int:
        return round(self.duration_s * 1e6 / self.host.period_us)


# -- parsing ------------------------------------------------------------------------------------------------------


def _gain_keys(law: str) -> tuple[str, ...]:
    return {
        "computed-torque-integral": ("kp", "kv", "ki"),
        "impedance": ("kp", "kv", "scale", "scale_axes"),
        "pd-computed-torque": ("kp", "kd"),
        "left-inverse-pd": ("kp", "kd", "n"),
        "left-inverse-vs-mrac": ("design",),
    }[law]


def parse_scenario(tables: Mapping[str, Any], *, source: str = "<string>", default_name: str = "scenario") -> Scenario:
    """Validate parsed TOML tables into a :class:`Scenario`.

    Raises
    ------
    ScenarioError
        Naming ``source`` and the key, for a missing or unknown key, a wrong type or an out-of-range value.
    """
    try:
        return _parse(tables, source, default_name)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None


def _parse(tables: Mapping[str, Any], source: str, default_name: str) -> Scenario:
    top = _Table(tables, "")
    head = top.table("scenario")
    system = head.string("system", choices=SYSTEMS)
    name = head.string("name", default_name)
    title = head.string("title", name)
    duration_s = head.number("duration_s", positive=True)
    head.done()

    d = top.table("drives")
    nodes_raw = d.raw("nodes")
    if not isinstance(nodes_raw, list) or not nodes_raw or not all(isinstance(n, int) and not isinstance(n, bool) for n in nodes_raw):
        raise ScenarioError(f"drives.nodes must be a list of node IDs, got {nodes_raw!r}")
    if any(not 1 <= n <= 127 for n in nodes_raw) or len(set(nodes_raw)) != len(nodes_raw):
        raise ScenarioError(f"drives.nodes must be distinct node IDs in 1..127, got {nodes_raw!r}")
    if len(nodes_raw) != 3:
        raise ScenarioError(f"drives.nodes: the {system} system has 3 joints, got {len(nodes_raw)} nodes")
    gains_raw = d.raw("current_gains", [644, 2236])
    if (
        not isinstance(gains_raw, list) or len(gains_raw) != 2
        or not all(isinstance(g, int) and not isinstance(g, bool) and 0 <= g <= 32767 for g in gains_raw)
    ):
        raise ScenarioError(f"drives.current_gains must be [P, I], integers 0..32767 (0x60F6:01/02), got {gains_raw!r}")
    motor_table = d.table("motor")
    motor: dict[str, float] = {}
    for key in list(motor_table.data):
        motor[key] = motor_table.number(key, positive=key != "viscous_friction_nm_s_rad", minimum=0.0)
    motor_table.done()
    drives = DrivesSection(
        nodes=tuple(nodes_raw),
        supply_voltage_v=d.number("supply_voltage_v", 24.0, positive=True),
        current_gains=(gains_raw[0], gains_raw[1]),
        motor=motor,
    )
    d.done()

    p = top.table("plant")
    step_us = p.integer("step_us", 100, minimum=100)
    if step_us % 100:
        raise ScenarioError(f"plant.step_us must be a whole number of 100 us ticks, got {step_us}")
    from hil.cosim import COSIM_INTEGRATORS, DEFAULT_INTEGRATOR

    integrator = p.string("integrator", DEFAULT_INTEGRATOR, choices=tuple(sorted(COSIM_INTEGRATORS)))
    plant = PlantSection(step_us=step_us, integrator=integrator, scale=p.factors("scale"))
    p.done()

    h = top.table("host")
    law = h.string("law", choices=LAWS[system])
    period_us = h.integer("period_us", 1000, minimum=100)
    pdo_layout = h.string("pdo_layout", "current-mode-compact", choices=("current-mode-compact", "current-mode-sync"))
    velocity_window = h.integer("velocity_window", 1, minimum=1, maximum=1000)
    rest_speed = h.vector("rest_speed", 3)
    if rest_speed is not None and any(v <= 0 for v in rest_speed):
        raise ScenarioError(f"host.rest_speed must be > 0, got {list(rest_speed)}")
    if period_us % 100:
        raise ScenarioError(f"host.period_us must be a whole number of 100 us ticks, got {period_us}")
    gains = h.table("gains")
    allowed = _gain_keys(law)
    unknown = sorted(set(gains.data) - set(allowed))
    if unknown:
        raise ScenarioError(f"host.gains: unknown key(s) {', '.join(unknown)} for law {law!r} (expected {', '.join(allowed)})")
    gain_values: dict[str, Any] = {}
    for key in gains.data:
        if key == "design":
            gain_values[key] = gains.string(key, choices=("printed", "64"))
        elif key == "scale_axes":
            axes = gains.raw(key)
            if not isinstance(axes, list) or not all(isinstance(a, int) and 0 <= a < 3 for a in axes):
                raise ScenarioError(f"host.gains.scale_axes must be a list of axis numbers 0..2, got {axes!r}")
            gain_values[key] = tuple(axes)
        elif key in ("scale", "n"):
            gain_values[key] = gains.number(key, positive=True)
        else:
            gain_values[key] = gains.vector(key, 3)
            if any(v < 0 for v in gain_values[key]):
                raise ScenarioError(f"host.gains.{key} must be >= 0, got {list(gain_values[key])}")
    gains.done()
    model = h.table("model")
    model_scale = model.factors("scale")
    friction = model.vector("friction_viscous", 3)
    model.done()
    limits = h.table("limits")
    current_limit = limits.raw("current_ma")
    if current_limit is not None and (isinstance(current_limit, bool) or not isinstance(current_limit, int) or current_limit <= 0):
        raise ScenarioError(f"host.limits.current_ma must be a positive integer, got {current_limit!r}")
    speed_limit = limits.optional_number("speed_rpm", positive=True)
    missing_cycles = limits.integer("missing_cycles", 50, minimum=1)
    limits.done()
    host = HostSection(
        law=law, period_us=period_us, gains=gain_values, model_scale=model_scale, friction_viscous=friction,
        current_limit_ma=current_limit, speed_limit_rpm=speed_limit, missing_cycles=missing_cycles, pdo_layout=pdo_layout,
        velocity_window=velocity_window, rest_speed=rest_speed,
    )  # fmt: skip
    h.done()

    t = top.table("trajectory")
    kind = t.string("kind", choices=TRAJECTORIES[system])
    trajectory = TrajectorySection(
        kind=kind,
        target=t.vector("target", 3),
        duration_s=t.optional_number("duration_s", positive=True),
        start=t.string("start", "smooth", choices=("smooth", "seed")),
        reference=t.integer("reference", 2, minimum=1, maximum=3),
    )
    if kind in ("setpoint", "quintic") and trajectory.target is None and law != "impedance":
        raise ScenarioError(f"trajectory.target is required for kind {kind!r}")
    if kind == "quintic" and trajectory.duration_s is None:
        raise ScenarioError("trajectory.duration_s is required for kind 'quintic'")
    t.done()

    patient: PatientSection | None = None
    if top.has("patient"):
        pt = top.table("patient")
        patient = PatientSection(
            amplitude_m=pt.number("amplitude_m", 0.020),
            omega_rad_s=pt.number("omega_rad_s", 3.0, positive=True),
            stroke_m=pt.number("stroke_m", 0.3),
            stroke_duration_s=pt.number("stroke_duration_s", 6.0, positive=True),
            stiffness_n_m=pt.number("stiffness_n_m", 20_000.0, positive=True),
            damping_n_s_m=pt.number("damping_n_s_m", 400.0, minimum=0.0),
        )
        pt.done()
    if law == "impedance" and patient is None:
        raise ScenarioError("the impedance law needs a [patient] table (the motion the patient imposes)")

    b = top.table("bus")
    bitrate = b.integer("bitrate", 1_000_000, minimum=10_000, maximum=1_000_000)
    faults = b.table("faults")
    fault_values = dict(faults.data)
    faults.used.update(fault_values)
    trace_raw = b.raw("trace", [".log", ".asc"])
    if not isinstance(trace_raw, list) or not all(isinstance(s, str) and s in (".log", ".asc", ".csv", ".blf", ".trc") for s in trace_raw):
        raise ScenarioError(f"bus.trace must be a list of trace suffixes (.log .asc .csv .blf .trc), got {trace_raw!r}")
    bus = BusSection(bitrate=bitrate, faults=fault_values, seed=b.integer("seed", 0, minimum=0), trace=tuple(trace_raw))
    b.done()
    if fault_values:
        from hil.bus.simbus import FaultConfig

        try:
            FaultConfig(**fault_values)
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"bus.faults: {exc}") from None

    c = top.table("check")
    check = CheckSection(
        final_error_max_m=c.optional_number("final_error_max_m", positive=True),
        tracking_error_max_m=c.optional_number("tracking_error_max_m", positive=True),
        tracking_after_s=c.number("tracking_after_s", 0.0, minimum=0.0),
        force_bound_rtol=c.optional_number("force_bound_rtol", positive=True),
    )
    c.done()
    top.done()
    return Scenario(
        name=name, title=title, system=system, duration_s=duration_s, drives=drives, plant=plant, host=host,
        trajectory=trajectory, bus=bus, patient=patient, check=check, source=source, tables=dict(tables),
    )  # fmt: skip


# -- overrides -----------------------------------------------------------------------------------------------------


def apply_override(tables: dict[str, Any], assignment: str) -> None:
    """Apply ``dotted.key=VALUE`` (VALUE in TOML syntax; a bare word is taken as a string) in place.

    Raises
    ------
    ScenarioError
        For a malformed assignment or a path through a non-table.
    """
    key, sep, text = assignment.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ScenarioError(f"--set {assignment!r}: expected KEY=VALUE with a dotted KEY, e.g. host.gains.kp=[30,130,30]")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    parts = key.split(".")
    node: Any = tables
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ScenarioError(f"--set {assignment!r}: {part} is not a table")
        node = child
    node[parts[-1]] = value


# -- finding scenarios ----------------------------------------------------------------------------------------------


def list_scenarios() -> list[str]:
    """The names of the shipped scenarios (``hil/scenario/data/*.toml``), sorted."""
    folder = resources.files(_DATA_PACKAGE)
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def scenario_path(name_or_path: str | Path) -> Path:
    """A shipped scenario by name, or a TOML file by path.

    Raises
    ------
    ScenarioError
        If it is neither.
    """
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        if not candidate.is_file():
            raise ScenarioError(f"scenario file {candidate} does not exist")
        return candidate
    shipped = resources.files(_DATA_PACKAGE) / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise ScenarioError(f"unknown scenario {str(name_or_path)!r}: give a .toml file or one of {', '.join(list_scenarios())}")
    return Path(str(shipped))


def load_scenario(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Read, override and validate a scenario (see :func:`scenario_path` and :func:`apply_override`)."""
    path = scenario_path(name_or_path)
    try:
        tables = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read {path}: {exc.strerror or exc}") from None
    for assignment in overrides:
        apply_override(tables, assignment)
    return parse_scenario(tables, source=str(path), default_name=path.stem)
