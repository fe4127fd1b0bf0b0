"""The co-simulation's wiring: step order, ports, the coupled plant, clamping, errors (hil/cosim.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import DriveConfig, EposDrive, MotorParameters
from epos.errors import ConfigError
from epos.frames import CanFrame
from hil.cosim import (
    DEFAULT_PLANT_STEP_US,
    CoSimulation,
    CoSimulationError,
    CoupledDrivePort,
    CoupledPlant,
    ShaftDrive,
    seed003_coupling,
)
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from hil.scheduler import Scheduler
from plant.rehab_platform import make_plant
from plant.transmission import Coupling, GearTransmission

from .cosim_doubles import Flywheel, VoltageSourceDrive

PARAMS = MotorParameters.maxon_148867()
TICK_US = 100
COUNT_RAD = 2.0 * math.pi / 2000.0


def _wheel(ratio: float = 10.0, **gear: object) -> Coupling:
    return Coupling([GearTransmission(ratio, name="wheel", **gear)])  # type: ignore[arg-type]


# -- the coupled plant -------------------------------------------------------------------------------------------


def test_coupled_plant_adds_the_reflected_rotor_inertias_to_the_mass_matrix() -> None:
    plant = make_plant()
    coupling = seed003_coupling()
    coupled = CoupledPlant(plant, coupling, PARAMS.rotor_inertia_kg_m2)
    q = plant.home_configuration()
    reflected = coupling.reflected_inertia_matrix(PARAMS.rotor_inertia_kg_m2)
    np.testing.assert_array_equal(coupled.mass_matrix(q), plant.mass_matrix(q) + reflected)
    # 157 g cm^2 x 43^2 on the arms (0.029 kg m^2, against their own 0.039); on the belt axis 80 kg.
    np.testing.assert_allclose(np.diag(coupled.reflected_inertia), [0.0290293, 0.0290293, 79.585474], rtol=1e-6)
    mass, bias = coupled.mass_and_bias(q, np.array([0.1, -0.2, 0.05]))
    np.testing.assert_allclose(mass, coupled.mass_matrix(q), rtol=1e-12)
    np.testing.assert_allclose(bias, plant.coriolis(q, np.array([0.1, -0.2, 0.05])) + plant.gravity(q), rtol=1e-12)
    assert coupled.joint_names == plant.joint_names and coupled.base_plant is plant
    # The plant's own dynamics methods are not forwarded: they would answer without the rotors.
    assert not hasattr(coupled, "dynamics_terms") and not hasattr(coupled, "task_space_dynamics")


def test_coupled_plant_dynamics_round_trip_with_friction_and_external_force() -> None:
    plant = make_plant()
    coupled = CoupledPlant(plant, seed003_coupling(), PARAMS.rotor_inertia_kg_m2, 1e-5)
    q, qd = plant.home_configuration() + 0.01, np.array([0.3, -0.1, 0.02])
    tau, f_ext = np.array([1.0, -2.0, 5.0]), np.array([0.5, -1.0, 2.0])
    qdd = coupled.forward_dynamics(q, qd, tau, f_ext)
    np.testing.assert_allclose(coupled.inverse_dynamics(q, qd, qdd, f_ext), tau, rtol=1e-10, atol=1e-12)
    # The rotors' friction b / L^2 acts at the joints: 1e-5 x 43^2 on an arm.
    np.testing.assert_allclose(coupled.reflected_damping[:2], 1e-5 * 43.0**2)
    without = CoupledPlant(plant, seed003_coupling(), PARAMS.rotor_inertia_kg_m2)
    tau_without = without.inverse_dynamics(q, qd, qdd, f_ext)
    np.testing.assert_allclose(tau - tau_without, coupled.reflected_damping * qd, rtol=1e-9)


def test_coupled_plant_kinetic_energy_includes_the_rotors() -> None:
    wheel = Flywheel(0.5)
    coupled = CoupledPlant(wheel, _wheel(10.0), 1e-3)
    # Rotor at 10x the wheel's speed: 1e-3 x 100 reflected.
    assert coupled.kinetic_energy(np.zeros(1), np.array([2.0])) == pytest.approx(0.5 * (0.5 + 0.1) * 4.0)


def test_coupled_plant_refuses_a_mismatched_coupling() -> None:
    with pytest.raises(ValueError, match="3 transmissions, the plant 1 joints"):
        CoupledPlant(Flywheel(1.0), seed003_coupling(), 1e-5)
    with pytest.raises(ValueError, match="rotor_inertias_kg_m2"):
        CoupledPlant(Flywheel(1.0), _wheel(), -1.0)


# -- construction ------------------------------------------------------------------------------------------------


def test_cosimulation_attaches_the_shafts_at_the_initial_state() -> None:
    drive = VoltageSourceDrive(1, 0.0)
    cosim = CoSimulation([drive], _wheel(10.0), Flywheel(1.0), q0=[0.5], qd0=[2.0])
    assert (drive.motor.angle_rad, drive.motor.omega_rad_s) == (5.0, 20.0)
    assert isinstance(drive, ShaftDrive) and isinstance(EposDrive(1), ShaftDrive)
    assert [p.node_id for p in cosim.ports] == [1] and isinstance(cosim.ports[0], CoupledDrivePort)
    assert cosim.plant_step_us == DEFAULT_PLANT_STEP_US == 100
    real = EposDrive(2)
    CoSimulation([real], _wheel(), Flywheel(1.0), q0=[0.0])
    assert real.external_shaft


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"plant_step_us": 150}, "not a whole number of 100 us ticks"),
        ({"plant_step_us": 0}, "at least one 100 us tick"),
        ({"integrator": "euler"}, "unknown integrator 'euler'"),
        ({"q0": [0.0, 1.0]}, r"shape \(1,\)"),
        ({"q0": [math.nan]}, "finite"),
        ({"q0": [2.0]}, "joint 'wheel': position 2.0 rad outside its limits"),
    ],
)
def test_cosimulation_rejects_bad_configuration(kwargs: dict[str, object], message: str) -> None:
    coupling = _wheel(joint_max=1.0)
    with pytest.raises(ValueError, match=message):
        CoSimulation([VoltageSourceDrive(1, 0.0)], coupling, Flywheel(1.0), **({"q0": [0.0]} | kwargs))  # type: ignore[arg-type]


def test_cosimulation_rejects_mismatched_drives() -> None:
    with pytest.raises(ValueError, match="2 drives and 1 transmissions"):
        CoSimulation([VoltageSourceDrive(1, 0.0), VoltageSourceDrive(2, 0.0)], _wheel(), Flywheel(1.0), q0=[0.0])
    plant = make_plant()
    with pytest.raises(ValueError, match="node IDs repeat"):
        CoSimulation([VoltageSourceDrive(1, 0.0) for _ in range(3)], seed003_coupling(), plant)
    with pytest.raises(ValueError, match="give q0"):
        CoSimulation([VoltageSourceDrive(1, 0.0)], _wheel(), Flywheel(1.0))
    started = EposDrive(1)
    started.advance(0)
    with pytest.raises(ConfigError, match="attach_shaft"):
        CoSimulation([started], _wheel(), Flywheel(1.0), q0=[0.0])


# -- the step order ----------------------------------------------------------------------------------------------


def test_each_tick_runs_all_ports_then_the_plant_then_all_shafts() -> None:
    calls: list[tuple[str, int, int]] = []
    drives = [VoltageSourceDrive(2, 0.0), VoltageSourceDrive(1, 0.0)]
    for d in drives:
        d.calls = _Tagged(calls, d.node_id)  # type: ignore[assignment]
    cosim = CoSimulation(drives, Coupling([GearTransmission(5.0, name="a"), GearTransmission(5.0, name="b")]), _TwoWheels(), q0=[0.0, 0.0])
    cosim.run_until(200)
    assert calls == [
        ("advance_to_port", 2, 0), ("advance_to_port", 1, 0),
        ("set_shaft_state", 2, 0), ("finish_tick", 2, 0), ("set_shaft_state", 1, 0), ("finish_tick", 1, 0),
        ("advance_to_port", 2, 100), ("advance_to_port", 1, 100),
        ("set_shaft_state", 2, 100), ("finish_tick", 2, 100), ("set_shaft_state", 1, 100), ("finish_tick", 1, 100),
    ]  # fmt: skip
    assert list(cosim.history().t_us) == [100, 200]


def test_a_longer_plant_step_averages_the_torque_and_predicts_the_shafts_between_steps() -> None:
    drive = VoltageSourceDrive(1, 2.0)
    cosim = CoSimulation([drive], _wheel(10.0), Flywheel(0.01), q0=[0.0], plant_step_us=300)
    cosim.run_until(1500)
    history = cosim.history()
    assert list(history.t_us) == [300, 600, 900, 1200, 1500]
    # Between plant steps the shaft moves on: the angle handed over rises every tick.
    angles = [a for a, _ in drive.shaft_states]
    assert len(angles) == 15 and np.all(np.diff(angles[3:]) > 0.0)
    # At each step boundary the angle is the plant's.
    for k, t_us in enumerate(history.t_us):
        assert angles[t_us // TICK_US - 1] == pytest.approx(10.0 * history.q[k, 0], rel=1e-12)


def test_ports_in_a_scheduler_pass_frames_both_ways() -> None:
    drives = [VoltageSourceDrive(3, 0.0, chatty=True), VoltageSourceDrive(1, 0.0, chatty=True)]
    coupling = Coupling([GearTransmission(5.0, name="a"), GearTransmission(5.0, name="b")])
    cosim = CoSimulation(drives, coupling, _TwoWheels(), q0=[0.0, 0.0])
    sent: list[CanFrame] = []
    scheduler = cosim.make_scheduler(sink=sent.append)
    scheduler.inject(CanFrame(0x123, b"\x01"))
    scheduler.run_for(300)
    assert scheduler.now_us == cosim.now_us == 300
    # Node order within each tick, as the scheduler promises; each frame produced in the tick that made it.
    assert [(f.can_id, f.timestamp_us) for f in sent] == [
        (0x181, 0), (0x183, 0), (0x181, 100), (0x183, 100), (0x181, 200), (0x183, 200)
    ]
    # Each drive hears the host and the other drive, not itself.
    assert [f.can_id for f in drives[0].received][:2] == [0x123, 0x181]
    assert all(f.can_id != 0x183 for f in drives[0].received)


def test_run_until_returns_the_frames_and_validates_time() -> None:
    cosim = CoSimulation([VoltageSourceDrive(1, 0.0, chatty=True)], _wheel(), Flywheel(1.0), q0=[0.0])
    frames = cosim.run_until(300)
    assert [f.timestamp_us for f in frames] == [0, 100, 200]
    with pytest.raises(ValueError, match="lies before"):
        cosim.run_until(200)
    with pytest.raises(ValueError, match="whole number"):
        cosim.run_until(350)


# -- the physics through the port --------------------------------------------------------------------------------


def test_the_wheel_and_rotor_gain_the_momentum_the_gear_delivers() -> None:
    """Impulse balance through the port: (J_wheel + N^2 J_rotor) qd(T) = int N tau_m dt - load T.

    A voltage source starts at its stall current; the back-EMF then lowers it as the wheel speeds up, so the
    torque varies, but each plant step receives the mean torque of its tick, whose impulse is exact.
    """
    drive = VoltageSourceDrive(1, 1.0, initial_current_a=1.0 / PARAMS.resistance_ohm)
    wheel = Flywheel(0.02, torque_nm=0.05)
    cosim = CoSimulation([drive], _wheel(10.0, efficiency=1.0), wheel, q0=[0.0])
    cosim.run_until(50_000)
    history = cosim.history()
    impulse = np.sum(history.motor_torque_nm[:, 0] * 10.0) * 1e-4  # the efficiency is 1
    j_total = 0.02 + PARAMS.rotor_inertia_kg_m2 * 100.0
    assert j_total * history.qd[-1, 0] == pytest.approx(impulse - 0.05 * 0.05, rel=1e-9)
    assert history.qd[-1, 0] > 1.0


def test_efficiency_follows_the_power_flow() -> None:
    """A motor braking a wheel that a load drives backwards: the gear delivers tau_m N / eta (back-driven)."""
    drive = VoltageSourceDrive(1, 0.0, initial_current_a=0.0)
    coupling = _wheel(10.0, efficiency=0.5)
    cosim = CoSimulation([drive], coupling, Flywheel(0.05, torque_nm=1.0), q0=[0.0])
    cosim.run_until(20_000)
    history = cosim.history()
    # The wheel turns backwards under its load; the shorted winding brakes it (torque > 0 against qd < 0).
    assert history.qd[-1, 0] < 0.0 and history.motor_torque_nm[-1, 0] > 0.0
    np.testing.assert_allclose(history.joint_torque[-1, 0], history.motor_torque_nm[-1, 0] * 10.0 / 0.5)


def test_external_force_enters_through_the_jacobian_held_over_each_step() -> None:
    forces: list[float] = []

    def push(t_s: float, x: np.ndarray) -> np.ndarray:
        forces.append(t_s)
        return np.array([0.3])

    drive = VoltageSourceDrive(1, 0.0)
    cosim = CoSimulation([drive], _wheel(10.0), Flywheel(0.1), q0=[0.0], external_force=push, plant_step_us=500)
    cosim.run_until(10_000)
    assert forces[:3] == pytest.approx([0.0, 5e-4, 1e-3])
    assert cosim.qd[0] > 0.0  # the push turns the wheel (the shorted winding only brakes it)


def test_an_external_shaft_drive_in_a_cosimulation_reproduces_the_free_shaft_drive() -> None:
    """The same EposDrive physics two ways: free shaft with the wheel lumped on the rotor, or coupled to a wheel.

    Current mode with 1 A, a wheel of 0.01 kg m^2 behind 20:1 and a constant 0.2 N m load at the wheel: the free
    shaft carries J_rotor + 0.01 / 400 and a load of 0.01 N m. After 50 ms the two agree to within what the
    drives report (a count, a rpm; the current to 0.1 mA, measured 1.5 uA): the split coupling (torque and
    predicted speed held per tick) against the free shaft's exact ZOH.
    """
    ratio, wheel_j, wheel_load = 20.0, 0.01, 0.2
    lumped = MotorParameters(
        PARAMS.resistance_ohm, PARAMS.inductance_h, PARAMS.torque_constant_nm_a, PARAMS.back_emf_v_s_rad,
        PARAMS.rotor_inertia_kg_m2 + wheel_j / ratio**2,
    )  # fmt: skip
    free = EposDrive(1, DriveConfig(motor=lumped, load_torque_nm=wheel_load / ratio))
    coupled_drive = EposDrive(1)
    cosim = CoSimulation([coupled_drive], _wheel(ratio), Flywheel(wheel_j, torque_nm=wheel_load), q0=[0.0])
    results = []
    for drive, scheduler_drives in ((free, [free]), (coupled_drive, list(cosim.ports))):
        network = LockstepNetwork(Scheduler(scheduler_drives))
        node = BaseNode402(1, eds_path())
        network.add_node(node)
        network.run_for(TICK_US)
        node.sdo[0x60F6][1].raw = 644
        node.sdo[0x60F6][2].raw = 2236
        epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
        epos2.enable(node)
        node.sdo[0x2030].raw = 1000
        network.run_for(50_000)
        results.append((node.sdo[0x6064].raw, node.sdo[0x606C].raw, drive.motor.current_a))
        network.disconnect()
    (p_free, v_free, i_free), (p_cos, v_cos, i_cos) = results
    assert v_free > 100  # rpm: it did accelerate
    assert abs(p_cos - p_free) <= 1
    assert abs(v_cos - v_free) <= 1
    assert i_cos == pytest.approx(i_free, abs=1e-4)  # measured 1.5 uA


# -- clamping and errors -----------------------------------------------------------------------------------------


def test_a_clamped_mechanism_holds_until_released_at_a_plant_step_boundary() -> None:
    drive = VoltageSourceDrive(1, 1.0, initial_current_a=3.0)
    cosim = CoSimulation([drive], _wheel(10.0), Flywheel(0.01), q0=[0.2], clamped=True, plant_step_us=300)
    cosim.run_until(600)
    assert cosim.clamped and cosim.q[0] == 0.2 and cosim.qd[0] == 0.0
    assert all(w == 0.0 for _, w in drive.shaft_states)
    cosim.run_until(700)
    cosim.release()  # in the middle of the step 600-900: it ends held
    cosim.run_until(900)
    assert cosim.q[0] == 0.2
    cosim.run_until(1200)
    assert cosim.q[0] > 0.2 and cosim.qd[0] > 0.0
    cosim.clamp()
    assert cosim.qd[0] == 0.0
    q_held = cosim.q[0]
    cosim.run_until(2400)
    assert cosim.q[0] == q_held


def test_leaving_a_joint_limit_is_a_cosimulation_error_naming_the_time() -> None:
    drive = VoltageSourceDrive(1, 5.0, initial_current_a=10.0)
    cosim = CoSimulation([drive], _wheel(10.0, joint_max=0.01), Flywheel(0.001), q0=[0.0])
    with pytest.raises(CoSimulationError, match=r"plant step \d+ -> \d+ us .* joint 'wheel'"):
        cosim.run_until(100_000)
    q_last = cosim.q[0]
    assert q_last <= 0.01  # left at the last good step


def test_history_is_off_when_not_recording() -> None:
    cosim = CoSimulation([VoltageSourceDrive(1, 0.0)], _wheel(), Flywheel(1.0), q0=[0.0], record=False)
    cosim.run_until(500)
    with pytest.raises(RuntimeError, match="record=False"):
        cosim.history()


def test_seed003_coupling_matches_the_platform() -> None:
    coupling = seed003_coupling()
    assert coupling.joint_names == make_plant().joint_names
    # 43:1 on the arms; the belt axis 0.120 m per pulley turn behind the same gear.
    np.testing.assert_allclose(coupling.joint_velocities([43.0, 43.0, 43.0 * 2 * math.pi]), [1.0, 1.0, 0.12])


# -- helpers -----------------------------------------------------------------------------------------------------


class _Tagged(list):  # type: ignore[type-arg]
    """A call log shared by several drives, each appending its node ID."""

    def __init__(self, shared: list[tuple[str, int, int]], node_id: int) -> None:
        super().__init__()
        self._shared = shared
        self._node_id = node_id

    def append(self, item: tuple[str, int]) -> None:  # type: ignore[override]
        self._shared.append((item[0], self._node_id, item[1]))


class _TwoWheels(Flywheel):
    n_joints = 2
    joint_names = ("a", "b")

    def __init__(self) -> None:
        super().__init__(1.0)

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, dtype=float).copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.eye(2)

    def jacobian_dot(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros((2, 2))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return np.eye(2)

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros(2)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.zeros(2)

    def potential_energy(self, q: np.ndarray) -> float:
        return 0.0


# -- the float path ----------------------------------------------------------------------------------------------


def test_coupled_forward_dynamics_floats_equal_the_array_path() -> None:
    plant = make_plant()
    coupled = CoupledPlant(plant, seed003_coupling(), PARAMS.rotor_inertia_kg_m2, PARAMS.viscous_friction_nm_s_rad)
    q = plant.home_configuration() + np.array([0.02, -0.03, 0.01])
    qd = np.array([0.4, -0.3, 0.05])
    tau = np.array([1.5, -0.8, 20.0])
    reference = coupled.forward_dynamics(q, qd, tau)
    fast = coupled.forward_dynamics_floats(q.tolist(), qd.tolist(), tau.tolist())
    # Rounding only: the same terms, an L D L^T solve instead of LAPACK's LU (condition of M + J_r about 3e3).
    np.testing.assert_allclose(fast, reference, rtol=1e-12, atol=1e-12)
    force = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(
        coupled.forward_dynamics_floats(q.tolist(), qd.tolist(), tau.tolist(), force),
        coupled.forward_dynamics(q, qd, tau, force),
        rtol=1e-12,
        atol=1e-12,
    )


def test_coupled_forward_dynamics_floats_for_a_plant_without_float_terms() -> None:
    # Flywheel has only the numpy methods: its terms are converted, and one joint goes through the general solve.
    coupled = CoupledPlant(Flywheel(0.5, torque_nm=0.2), _wheel(10.0), PARAMS.rotor_inertia_kg_m2)
    fast = coupled.forward_dynamics_floats([0.1], [2.0], [1.0])
    np.testing.assert_allclose(fast, coupled.forward_dynamics(np.array([0.1]), np.array([2.0]), np.array([1.0])), rtol=1e-14)


def test_a_singular_coupled_mass_matrix_is_a_singularity_error() -> None:
    from plant.base import SingularityError

    coupled = CoupledPlant(Flywheel(0.0), _wheel(10.0), 0.0)
    with pytest.raises(SingularityError):
        coupled.forward_dynamics_floats([0.0], [0.0], [1.0])


def test_two_runs_give_the_same_bits_and_the_schemes_are_listed() -> None:
    from hil.cosim import COSIM_INTEGRATORS, DEFAULT_INTEGRATOR

    assert DEFAULT_INTEGRATOR == "midpoint" and set(COSIM_INTEGRATORS) == {"midpoint", "rk4", "semi-implicit-euler"}
    histories = []
    for _ in range(2):
        drives = [VoltageSourceDrive(n, v) for n, v in ((1, 2.0), (2, -1.5), (3, 1.0))]
        cosim = CoSimulation(drives, seed003_coupling(), make_plant())
        cosim.run_until(20_000)
        histories.append(cosim.history())
    for name in ("t_us", "q", "qd", "motor_torque_nm", "joint_torque"):
        assert getattr(histories[0], name).tobytes() == getattr(histories[1], name).tobytes()
    assert histories[0].q.shape == (200, 3)
