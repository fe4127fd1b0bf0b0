"""Build the two sides of a scenario: the emulated machine and the host controller.

:func:`build_machine` makes what stands in for the real machine: one :class:`epos.EposDrive` per joint with
the scenario's motor and supply, the true plant (the nominal model scaled by ``[plant.scale]``), the
transmissions and the :class:`hil.cosim.CoSimulation` that couples them, clamped at the start pose. It is
what ``epos-hil emulate --scenario`` serves and what a lockstep run steps.

:func:`build_host` makes what the user would run against real drives: the host's own model (the nominal
model scaled by ``[host.model.scale]``, with the rotors it believes in), the control law and its gains, the
trajectory, and the transmissions as the host believes them. It knows nothing of the true plant.

The three systems (``SYSTEMS``) differ only in a :class:`SystemKit`: the plant class, the transmissions,
the motor, the start pose, the task coordinates, and the laws and trajectories they accept.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from epos import EposDrive
from epos.drive import DriveConfig
from epos.motor.dc_motor import MotorParameters
from plant.base import Plant
from plant.transmission import Coupling, GearTransmission

from ..cosim import CoSimulation, CoupledPlant, seed003_coupling
from ..host import control_laws as laws
from ..host import trajectories as traj
from .schema import Scenario, ScenarioError

__all__ = ["HostSide", "Machine", "scenario_motor", "SystemKit", "build_host", "build_machine", "Patient", "kit_for", "start_configuration"]

Array = NDArray[np.float64]

#: The Delta's drive train (docs/plant-delta.md, "Motor and gearhead"): RE 40 148867 on a GP 52 C 230:1,
#: four stages at 68 % (catalogue values from memory, unconfirmed).
DELTA_GEAR_RATIO = 230.0
DELTA_GEAR_EFFICIENCY = 0.68
#: The RRR's motors (seed 002 Table 4) have no rotor inertia in the seed; a 6-8 mm coreless rotor is of the
#: order of 0.01 g cm^2 (1e-9 kg m^2), 9e-6 kg m^2 at the joint through 96:1: negligible beside the links,
#: but the drive model needs a positive inertia. Unconfirmed, a plausible value.
RRR_ROTOR_INERTIA_KG_M2 = 1e-9


@dataclass(frozen=True)
class SystemKit:
    """What differs between the seed systems."""

    name: str
    make_plant: Callable[[], Plant]
    coupling: Callable[[], Coupling]
    motor: Callable[[], MotorParameters]
    #: Task coordinates (m) of a joint configuration, for reports and checks.
    task_position: Callable[[Plant, Array], Array]


def _rehab_plant() -> Plant:
    from plant.rehab_platform import RehabPlatform

    return RehabPlatform()


def _delta_plant() -> Plant:
    from plant.delta_robot import DeltaParameters, DeltaRobot

    # Table IV's I_m (motor inertia at the joint) is replaced by the chosen drive train's rotor, which the
    # co-simulation reflects through the gear (CoupledPlant): counting both would double it.
    return DeltaRobot(dataclasses.replace(DeltaParameters.table_iv(), i_m_kg_m2=0.0))


def _rrr_plant() -> Plant:
    from plant.rrr_arm import RrrArm, RrrParameters

    return RrrArm(RrrParameters.table_3())


def _delta_coupling() -> Coupling:
    return Coupling([GearTransmission(DELTA_GEAR_RATIO, DELTA_GEAR_EFFICIENCY, name=f"q{i + 1}") for i in range(3)])


def _rrr_coupling() -> Coupling:
    from plant.rrr_arm import VoltageMotor

    motor = VoltageMotor()
    return Coupling([motor.transmission(name=f"q{i + 1}") for i in range(3)])


def _rrr_motor() -> MotorParameters:
    from plant.rrr_arm import MotorParameters as RrrMotor

    m = RrrMotor.for_current_loop()
    return MotorParameters(
        resistance_ohm=m.resistance_ohm,
        inductance_h=m.inductance_h,
        torque_constant_nm_a=m.torque_constant_nm_a,
        back_emf_v_s_rad=m.back_emf_v_s_rad,
        rotor_inertia_kg_m2=RRR_ROTOR_INERTIA_KG_M2,
    )


def _forward_kinematics(plant: Plant, q: Array) -> Array:
    return np.asarray(plant.forward_kinematics(q), dtype=float)  # type: ignore[attr-defined]


KITS: dict[str, SystemKit] = {
    "rehab3": SystemKit("rehab3", _rehab_plant, seed003_coupling, MotorParameters.maxon_148867, _forward_kinematics),
    "delta": SystemKit("delta", _delta_plant, _delta_coupling, MotorParameters.maxon_148867, _forward_kinematics),
    "rrr": SystemKit("rrr", _rrr_plant, _rrr_coupling, _rrr_motor, _forward_kinematics),
}


def kit_for(scenario: Scenario) -> SystemKit:
    return KITS[scenario.system]


def _scaled(plant: Plant, factors: dict[str, Any], where: str) -> Plant:
    if not factors:
        return plant
    scales = dict(factors)
    masses = scales.pop("masses", 1.0)
    if isinstance(masses, tuple):
        raise ScenarioError(f"{where}.masses must be one factor for every body, got {list(masses)}")
    try:
        return laws.perturbed_plant(plant, masses=float(masses), **scales)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def scenario_motor(scenario: Scenario) -> MotorParameters:
    """The true machine's motor: the system's catalogue motor with ``[drives.motor]`` applied."""
    nominal = kit_for(scenario).motor()
    if not scenario.drives.motor:
        return nominal
    try:
        return dataclasses.replace(nominal, **scenario.drives.motor)
    except TypeError:
        names = [f.name for f in dataclasses.fields(nominal)]
        raise ScenarioError(f"drives.motor: unknown field(s); MotorParameters has {', '.join(names)}") from None
    except ValueError as exc:
        raise ScenarioError(f"drives.motor: {exc}") from None


# -- the start pose ---------------------------------------------------------------------------------------------


def start_configuration(scenario: Scenario, plant: Plant) -> Array:
    """The joints at the start: the platform's home, the Delta on eq. 74 at t = 0, the arm at q = 0 (seed 002)."""
    if scenario.system == "rehab3":
        home = np.asarray(plant.home_configuration(), dtype=float)  # type: ignore[attr-defined]
        if scenario.patient is None:
            return home
        # The patient's hand holds the platform where its motion starts (y = y_i + A at t = 0, eq. 93).
        start = _forward_kinematics(plant, home) + np.array([0.0, scenario.patient.amplitude_m, 0.0])
        return np.asarray(plant.inverse_kinematics(start), dtype=float)  # type: ignore[attr-defined]
    if scenario.system == "delta":
        p0 = traj.Eq74Trajectory(start=scenario.trajectory.start)(0.0).position  # type: ignore[arg-type]
        return np.asarray(plant.inverse_kinematics(p0), dtype=float)  # type: ignore[attr-defined]
    return np.zeros(3)


# -- the machine ------------------------------------------------------------------------------------------------


class Patient:
    """Seed 003's patient: a stiff hand that imposes ``Seed003ImpedanceMotion`` on the platform.

    ``f = K (x_imp(t - t_0) - x) + D (v_imp(t - t_0) - v)`` in task space, with ``x = FK(q)``, ``v = J(q) qd``
    and ``t_0`` the instant the clamp is released (:meth:`start`); before it the hand is at the motion's start.
    The force the patient needs is what the impedance study measures (eq. 94-95).
    """

    def __init__(self, scenario: Scenario, plant: Plant) -> None:
        p = scenario.patient
        assert p is not None
        home = _forward_kinematics(plant, np.asarray(plant.home_configuration(), dtype=float))  # type: ignore[attr-defined]
        self.motion = traj.Seed003ImpedanceMotion(
            amplitude_m=p.amplitude_m, omega_rad_s=p.omega_rad_s, stroke_m=p.stroke_m,
            duration_s=p.stroke_duration_s, home_m=(float(home[0]), float(home[1]), float(home[2])),
        )  # fmt: skip
        self.plant = plant
        self.n = plant.n_joints
        self.stiffness = p.stiffness_n_m
        self.damping = p.damping_n_s_m
        self.t0_s = 0.0

    def start(self, t0_s: float) -> None:
        self.t0_s = float(t0_s)

    def reference(self, t_s: float) -> traj.Reference:
        """The imposed motion at simulation time ``t_s``."""
        return self.motion(max(0.0, t_s - self.t0_s))

    def __call__(self, t_s: float, x: Array) -> Array:
        q, qd = x[: self.n], x[self.n :]
        ref = self.reference(t_s)
        position = _forward_kinematics(self.plant, q)
        velocity = np.asarray(self.plant.jacobian(q), dtype=float) @ qd  # type: ignore[attr-defined]
        return self.stiffness * (ref.position - position) + self.damping * (ref.velocity - velocity)


@dataclass
class Machine:
    """The emulated machine of a scenario (drives, true plant, transmissions, co-simulation)."""

    scenario: Scenario
    drives: list[EposDrive]
    plant: Plant  # the true rigid-body model (without the rotors)
    coupling: Coupling
    motor: MotorParameters
    cosim: CoSimulation
    q0: Array
    patient: Patient | None = None


def build_machine(scenario: Scenario, *, storage: Any = None, record: bool = True) -> Machine:
    """The drives, the true plant and their co-simulation, clamped at the start pose (see the module docstring).

    Raises
    ------
    ScenarioError
        For parameter overrides the models refuse.
    """
    kit = kit_for(scenario)
    plant = _scaled(kit.make_plant(), dict(scenario.plant.scale), "plant.scale")
    motor = scenario_motor(scenario)
    try:
        config = DriveConfig(motor=motor, supply_voltage_v=scenario.drives.supply_voltage_v)
    except ValueError as exc:
        raise ScenarioError(f"drives: {exc}") from None
    drives = [EposDrive(n, config, storage=storage) if storage is not None else EposDrive(n, config) for n in scenario.drives.nodes]
    coupling = kit.coupling()
    q0 = start_configuration(scenario, plant)
    patient = Patient(scenario, plant) if scenario.patient is not None else None
    cosim = CoSimulation(
        drives, coupling, plant, q0=q0, plant_step_us=scenario.plant.step_us, integrator=scenario.plant.integrator,
        clamped=True, record=record, external_force=patient,
    )  # fmt: skip
    return Machine(scenario, drives, plant, coupling, motor, cosim, q0, patient)


# -- the host ---------------------------------------------------------------------------------------------------


@dataclass
class HostSide:
    """What the host runs: its model, law, trajectory, transmissions and motors (it never sees the true plant)."""

    scenario: Scenario
    model: Plant  # the host's copy, rotors included
    law: Any
    trajectory: Any
    coupling: Coupling
    motor: MotorParameters
    home_q: Array


def _ct_gains(scenario: Scenario) -> laws.CtGains:
    g = scenario.host.gains
    base = laws.SEED003_EQ98
    return laws.CtGains(
        kp=tuple(g.get("kp", base.kp)),  # type: ignore[arg-type]
        kv=tuple(g.get("kv", base.kv)),  # type: ignore[arg-type]
        ki=tuple(g.get("ki", base.ki)),  # type: ignore[arg-type]
    )


def impedance_gains(scenario: Scenario) -> laws.ImpedanceGains:
    """Eq. 100's gains (or the scenario's), scaled by ``gains.scale`` on ``gains.scale_axes`` (y by default)."""
    g = scenario.host.gains
    base = laws.SEED003_IMPEDANCE
    gains = laws.ImpedanceGains(kp=tuple(g.get("kp", base.kp)), kv=tuple(g.get("kv", base.kv)))  # type: ignore[arg-type]
    scale = float(g.get("scale", 1.0))
    return gains.scaled(scale, tuple(g.get("scale_axes", (1,)))) if scale != 1.0 else gains


def build_host(scenario: Scenario) -> HostSide:
    """The host's model, law, trajectory and transmissions for ``scenario`` (see the module docstring).

    Raises
    ------
    ScenarioError
        For model scale factors the model refuses, or a target the model cannot reach.
    """
    kit = kit_for(scenario)
    nominal = kit.make_plant()
    believed = _scaled(nominal, dict(scenario.host.model_scale), "host.model.scale")
    coupling = kit.coupling()
    motor = kit.motor()  # the host believes the catalogue motor, not the true one
    friction = None
    if scenario.host.friction_viscous is not None:
        friction = laws.JointFriction(viscous=scenario.host.friction_viscous, coulomb=(0.0, 0.0, 0.0))
    rotors = np.full(3, motor.rotor_inertia_kg_m2)
    model = CoupledPlant(believed, coupling, rotors, motor.viscous_friction_nm_s_rad)
    period_s = scenario.host.period_us * 1e-6
    law_name = scenario.host.law
    t = scenario.trajectory
    home_q = start_configuration(scenario, believed)
    trajectory: Any
    law: Any
    if scenario.system == "rehab3":
        if law_name == "computed-torque-integral":
            law = laws.ComputedTorqueIntegral(model, _ct_gains(scenario), period_s=period_s, friction=friction)
        else:
            law = laws.ImpedanceControl(model, impedance_gains(scenario), period_s=period_s, friction=friction)
        home_x = tuple(float(v) for v in _forward_kinematics(believed, home_q))
        if law_name == "impedance":
            trajectory = traj.SetPoint(home_x)  # eq. 100: X_d = X_i, the patient moves the platform
        elif t.kind == "setpoint":
            trajectory = traj.SetPoint(t.target)  # type: ignore[arg-type]
        else:
            trajectory = traj.QuinticMove(home_x, t.target, t.duration_s)  # type: ignore[arg-type]
        if t.target is not None:
            try:
                believed.inverse_kinematics(np.asarray(t.target))  # type: ignore[attr-defined]
            except Exception as exc:
                raise ScenarioError(f"trajectory.target {list(t.target)} is outside the platform's workspace: {exc}") from None
    elif scenario.system == "delta":
        g = scenario.host.gains
        kp = g.get("kp", laws.SEED000_KP_1_S2)
        kd = g.get("kd", laws.SEED000_KD_1_S)
        law = laws.PdComputedTorque(model, kp, kd, period_s=period_s, friction=friction)
        trajectory = traj.JointSpace(traj.Eq74Trajectory(start=t.start), model)
    else:
        from plant.rrr_arm import VoltageMotor

        voltage_motor = VoltageMotor()
        # The host's model of the arm alone: seed 002's left inverse carries its own motor model (Table 4).
        if law_name == "left-inverse-pd":
            values: dict[str, float] = {}
            for key, value in scenario.host.gains.items():
                vec = value if isinstance(value, tuple) else (float(value),)
                if len(set(vec)) != 1:
                    raise ScenarioError(f"host.gains.{key}: seed 002's PD has one gain for every joint, got {list(vec)}")
                values[key] = float(vec[0])
            gains = dataclasses.replace(laws.SEED002_PD, **values)
            law = laws.LeftInversePd(believed, voltage_motor, gains=gains, period_s=period_s)
        else:
            design = laws.VS_MRAC_64 if scenario.host.gains.get("design") == "64" else laws.VS_MRAC_PRINTED
            law = laws.LeftInverseVsMrac(believed, voltage_motor, design=design, period_s=period_s)
        trajectory = traj.seed002_reference(t.reference)
    if not math.isclose(getattr(law, "period_s", period_s), period_s):
        raise ScenarioError("host.period_us does not match the law's period")
    return HostSide(scenario, model, law, trajectory, coupling, motor, home_q)
