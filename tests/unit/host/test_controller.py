"""hil.host.controller: the conversion chain on worked examples, and the cyclic loop against emulated EPOS2s.

The lockstep runs use the drives' own free motor shafts as the mechanical response (the drive core moves its
rotor with the current it regulates): the host's model is then the rotor inertia seen through an ideal gear,
``M = J N^2``, and its PD computed torque must track a quintic move. A run coupled to a robot plant needs the
co-simulation (``hil.cosim``); the last test runs one if it is there.
"""

from __future__ import annotations

import importlib.util
import math
import struct

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive, MotorParameters
from hil.host.control_laws import PdComputedTorque
from hil.host.controller import (
    ControllerError,
    CyclicController,
    currents_for_torques,
    joint_state_from_actuals,
    motor_angles_from_counts,
    motor_speeds_from_rpm,
    setpoints_ma,
)
from hil.host.epos2 import MaxonMode
from hil.host.lockstep import LockstepNetwork
from hil.host.trajectories import QuinticMove, Reference, SetPoint
from hil.scheduler import Scheduler
from plant.base import Plant
from plant.transmission import Coupling, GearTransmission, LinearTransmission

MOTOR = MotorParameters.maxon_148867()
KT = MOTOR.torque_constant_nm_a  # 30.2 mN m/A
RATIO = 43.0
PERIOD_US = 1000


# -- the conversion chain, worked by hand ----------------------------------------------------------------------


def test_counts_to_motor_angle() -> None:
    # 2000 qc per turn (500 lines): 500 qc is a quarter turn
    assert motor_angles_from_counts(500, 2000)[()] == math.pi / 2
    np.testing.assert_allclose(motor_angles_from_counts([-1000, 4000], [2000, 4000]), [-math.pi, 2 * math.pi])
    # homed: count 100 is the shaft angle 1 rad, so count 500 is 1 + 2 pi 400 / 2000
    assert motor_angles_from_counts(500, 2000, home_qc=100, home_angle_rad=1.0)[()] == pytest.approx(1.0 + 0.4 * math.pi, rel=1e-15)


def test_rpm_to_motor_speed() -> None:
    np.testing.assert_allclose(motor_speeds_from_rpm([60, -30, 0]), [2 * math.pi, -math.pi, 0.0], rtol=1e-15)


def test_actual_values_to_joint_state_through_the_transmissions() -> None:
    arm = GearTransmission(ratio=RATIO, efficiency=0.72, sign=-1, offset_rad=0.3, name="arm")
    belt = LinearTransmission(pitch_m_per_rev=0.12, ratio=RATIO, efficiency=0.72, name="belt")
    coupling = Coupling([arm, belt])
    # 43 motor turns: one gear-output turn. Arm: -2 pi + 0.3 rad; belt: one pulley turn, 0.12 m.
    # 2580 rpm = 43 turns per second: arm -2 pi rad/s, belt 0.12 m/s.
    q, qd = joint_state_from_actuals(coupling, [43 * 2000, 43 * 2000], [2580, 2580], 2000)
    np.testing.assert_allclose(q, [-2 * math.pi + 0.3, 0.12], rtol=1e-14)
    np.testing.assert_allclose(qd, [-2 * math.pi, 0.12], rtol=1e-14)


def test_torque_to_current_applies_the_efficiency_by_power_direction() -> None:
    coupling = Coupling([GearTransmission(ratio=RATIO, efficiency=0.72, name=n) for n in ("a", "b", "c")])
    tau = np.array([1.0, 1.0, 1.0])  # N m at the gear output
    qd = np.array([0.5, -0.5, 0.0])  # driving, back-driven, at rest (counted as driving)
    tau_m, current = currents_for_torques(coupling, tau, qd, KT)
    driving = 1.0 / (0.72 * 43.0)  # 32.30 mN m
    back_driven = 0.72 / 43.0  # 16.74 mN m
    np.testing.assert_allclose(tau_m, [driving, back_driven, driving], rtol=1e-15)
    np.testing.assert_allclose(current, [driving / KT, back_driven / KT, driving / KT], rtol=1e-15)
    setpoint, clipped = setpoints_ma(current, 25_000)
    assert setpoint.tolist() == [1070, 554, 1070]  # 1.06955 A, 0.55444 A
    assert not clipped.any()
    # a reversed gear reverses the current; the power's direction is the joint's (tau qd > 0: driving)
    reversed_gear = Coupling([GearTransmission(ratio=RATIO, efficiency=0.72, sign=-1)])
    assert currents_for_torques(reversed_gear, [1.0], [0.5], KT)[1][0] == pytest.approx(-driving / KT, rel=1e-15)
    assert currents_for_torques(reversed_gear, [1.0], [-0.5], KT)[1][0] == pytest.approx(-back_driven / KT, rel=1e-15)
    # a belt axis: F = 10 N at 0.1 m/s, lead L = 0.12 / (2 pi 43) m/rad, tau_m = L F / eta
    belt = Coupling([LinearTransmission(pitch_m_per_rev=0.12, ratio=RATIO, efficiency=0.72)])
    lead = 0.12 / (2 * math.pi * 43.0)
    assert currents_for_torques(belt, [10.0], [0.1], KT)[0][0] == pytest.approx(lead * 10.0 / 0.72, rel=1e-14)


def test_setpoints_round_half_away_and_clip_to_the_limit() -> None:
    setpoint, clipped = setpoints_ma([0.0005, -0.0005, 0.00049, 1.2, -3.0], [25_000, 25_000, 25_000, 1000, 2500])
    assert setpoint.tolist() == [1, -1, 0, 1000, -2500]
    assert clipped.tolist() == [False, False, False, True, True]


# -- the loop in lockstep, on the drives' free shafts -------------------------------------------------------------


class Rotors(Plant):
    """The host's model of free motor shafts through ideal gears: ``M = J N^2``, no gravity, no Coriolis."""

    def __init__(self, n: int, inertia_kg_m2: float) -> None:
        self.n_joints = n
        self.joint_names = tuple(f"j{i}" for i in range(n))
        self._inertia = np.full(n, inertia_kg_m2)

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, dtype=float)

    def inverse_kinematics(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, dtype=float)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.eye(self.n_joints)

    def jacobian_dot(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros((self.n_joints, self.n_joints))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return np.diag(self._inertia)

    def coriolis(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros(self.n_joints)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.zeros(self.n_joints)

    def potential_energy(self, q: np.ndarray) -> float:
        return 0.0


def _rig(node_ids: tuple[int, ...] = (1, 2)) -> tuple[LockstepNetwork, list[BaseNode402], dict[int, EposDrive]]:
    drives = {n: EposDrive(n) for n in node_ids}
    network = LockstepNetwork(Scheduler(list(drives.values())))
    network.run_for(100)
    nodes = []
    for n in node_ids:
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x60F6][1].raw = 644  # seed 003's current loop (P mV/A, I V/(A s)): the drive's defaults are slow
        node.sdo[0x60F6][2].raw = 2236
        nodes.append(node)
    return network, nodes, drives


def _gears(n: int, efficiency: float = 1.0) -> Coupling:
    return Coupling([GearTransmission(ratio=RATIO, efficiency=efficiency, name=f"j{i}") for i in range(n)])


MOVE = QuinticMove((0.0, 0.0), (1.0, -0.5), duration_s=0.5, space="joint")


def _controller(network: LockstepNetwork, nodes: list[BaseNode402], **kwargs: object) -> CyclicController:
    model = Rotors(len(nodes), MOTOR.rotor_inertia_kg_m2 * RATIO**2)
    law = PdComputedTorque(model, period_s=PERIOD_US * 1e-6)
    options: dict[str, object] = {"motors": MOTOR, "period_us": PERIOD_US}
    options.update(kwargs)
    coupling = options.pop("coupling", _gears(len(nodes)))
    trajectory = options.pop("trajectory", MOVE)
    return CyclicController(network, nodes, law, trajectory, coupling, **options)  # type: ignore[arg-type]


def _rx_currents(network: LockstepNetwork, node_id: int, start: int = 0) -> list[int]:
    out = []
    for frame in network.sent[start:]:
        if frame.can_id == 0x200 + node_id:
            controlword, current = struct.unpack("<Hh", frame.data)
            assert controlword == 0x000F
            out.append(current)
    return out


@pytest.fixture(scope="module")
def tracking_run() -> tuple[LockstepNetwork, CyclicController, dict[int, EposDrive], int]:
    network, nodes, drives = _rig()
    controller = _controller(network, nodes)
    controller.configure()
    mark = len(network.sent)
    controller.run(0.8)
    return network, controller, drives, mark


def test_configure_reads_the_resolution_and_the_current_limit(tracking_run: tuple) -> None:
    _, controller, _, _ = tracking_run
    assert controller.lockstep
    assert controller.counts_per_turn.tolist() == [2000, 2000]  # 500-line encoder (0x2210:01)
    assert controller.current_limits_ma.tolist() == [25_000, 25_000]  # 0x6410:02 of the EPOS2 70/10


def test_lockstep_run_tracks_the_move_on_the_free_shafts(tracking_run: tuple) -> None:
    _, controller, _, _ = tracking_run
    record = controller.record
    assert len(record) == 800
    np.testing.assert_allclose(record.t_s, np.arange(800) * 1e-3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(record.bus_time_s, record.t_s, rtol=0, atol=1e-12)  # one SYNC per ms exactly
    assert not record.overrun.any() and not record.missing_pdos.any()
    assert np.all(record.statusword & 0x006F == 0x0027)  # Operation Enabled throughout
    error = record.reference_position - record.q
    # The set-point acts one period after its measurement: the feed-forward M qdd_d lags by T = 1 ms, an
    # acceleration error of about T x jerk (peak jerk 60 x 1 rad / (0.5 s)^3 = 480 rad/s^3), which the PD
    # (Kp = 100) turns into a few milliradians; add the current loop and the 1-count (30 rpm) velocity
    # resolution. Measured 2.2 mrad on a 1 rad move at up to 3.75 rad/s.
    assert np.max(np.abs(error)) < 3e-3
    # At rest the PD asks Kp M e / (N k_t) = 2.2 A per rad of error, so the 1 mA resolution of 0x2030 leaves a
    # dead band of +-0.22 mrad, three encoder counts at the joint (0.073 mrad each).
    np.testing.assert_allclose(record.q[-1], [1.0, -0.5], atol=3e-4)


def test_the_record_is_the_conversion_chain_of_each_cycle(tracking_run: tuple) -> None:
    _, controller, _, _ = tracking_run
    r = controller.record
    for k in (0, 1, 57, 250, 799):
        q, qd = joint_state_from_actuals(controller.coupling, r.position_qc[k], r.velocity_rpm[k], 2000)
        np.testing.assert_array_equal(r.q[k], q)
        np.testing.assert_array_equal(r.qd[k], qd)
        ref = MOVE(float(r.t_s[k]))
        np.testing.assert_array_equal(r.reference_position[k], ref.position)
        tau = controller.law.update(float(r.t_s[k]), q, qd, ref)
        np.testing.assert_array_equal(r.tau[k], tau)
        tau_m, current = currents_for_torques(controller.coupling, tau, qd, KT)
        np.testing.assert_array_equal(r.current_demand_a[k], current)
        np.testing.assert_array_equal(r.current_setpoint_ma[k], setpoints_ma(current, 25_000)[0])


def test_rxpdos_carry_the_setpoints_and_act_at_the_next_sync(tracking_run: tuple) -> None:
    network, controller, drives, mark = tracking_run
    r = controller.record
    syncs = [f for f in network.sent[mark:] if f.can_id == 0x080]
    assert len(syncs) == 800
    for j, node_id in enumerate((1, 2)):
        assert _rx_currents(network, node_id, mark) == r.current_setpoint_ma[:, j].tolist()
        # The last RxPDO waits for a SYNC that has not come: the drive still runs the one before it.
        assert int(drives[node_id].store.stored(0x2030)) == r.current_setpoint_ma[-2, j]
    # the current a drive reports at SYNC k is regulated towards the set-point of cycle k - 1
    moving = slice(100, 400)
    lagged = r.current_setpoint_ma[moving.start - 1 : moving.stop - 1]
    assert np.max(np.abs(r.current_actual_ma[moving] - lagged)) < 60  # mA, the PI's tracking within 1 ms


def test_two_lockstep_runs_give_identical_frames_and_records() -> None:
    records, frames = [], []
    for _ in range(2):
        network, nodes, _ = _rig((1,))
        controller = _controller(network, nodes, trajectory=QuinticMove((0.0,), (0.5,), 0.2, space="joint"))
        controller.configure()
        start = len(network.sent)
        records.append(controller.run(cycles=150))
        frames.append([(f.can_id, f.data, f.timestamp_us) for f in network.sent[start:]])
        network.disconnect()
    assert frames[0] == frames[1]
    for name, value in records[0].as_dict().items():
        np.testing.assert_array_equal(value, records[1].as_dict()[name], err_msg=name)


def test_home_pose_and_host_side_current_clipping() -> None:
    network, nodes, _ = _rig((1,))
    hold = SetPoint((0.25,), space="joint")  # 0.25 rad away from home: a big first step
    controller = _controller(network, nodes, trajectory=hold, current_limits_ma=800, coupling=_gears(1, 0.72))
    controller.configure(home_q=[-0.25])
    record = controller.run(cycles=5)
    assert record.q[0, 0] == -0.25  # the count read at configure() is the home pose
    assert record.clipped[0, 0] and record.current_setpoint_ma[0, 0] == 800
    assert np.all(np.abs(record.current_setpoint_ma) <= 800)
    # the demand before clipping goes through the gear's efficiency (driving: / 0.72)
    assert record.motor_torque_nm[0, 0] == pytest.approx(record.tau[0, 0] / (0.72 * RATIO), rel=1e-14)
    network.disconnect()


def test_a_drive_leaving_operation_enabled_stops_the_loop() -> None:
    network, nodes, _ = _rig((1, 2))
    controller = _controller(network, nodes)
    controller.configure()
    controller.start()
    for _ in range(20):
        controller.step()
    nodes[1].sdo[0x6040].raw = 0x0000  # disable voltage on node 2: Switch On Disabled
    with pytest.raises(ControllerError, match="node 2: cycle 20 .*SWITCH_ON_DISABLED") as info:
        controller.step()
    assert info.value.node_id == 2
    # run() keeps the cycles before the failure
    nodes[1].sdo[0x6040].raw = 0x0006
    with pytest.raises(ControllerError):
        controller.run(cycles=10)
    assert controller.record is not None and len(controller.record) == 0
    network.disconnect()


def test_missing_txpdos_are_counted_and_the_last_values_used() -> None:
    network, nodes, _ = _rig((1, 2))
    controller = _controller(network, nodes, stop_on_fault=False)
    controller.configure()
    controller.start()
    samples = [controller.step() for _ in range(3)]
    assert [s.missing_pdos for s in samples] == [0, 0, 0]
    nodes[0].nmt.state = "PRE-OPERATIONAL"  # no PDOs outside NMT Operational
    stale = controller.step()
    assert stale.missing_pdos == 2  # node 1's TxPDO1 and TxPDO2
    assert stale.position_qc[0] == samples[-1].position_qc[0]
    network.disconnect()


def test_shutdown_zeroes_the_current_and_disables() -> None:
    network, nodes, drives = _rig((1,))
    controller = _controller(network, nodes, trajectory=QuinticMove((0.0,), (0.5,), 0.2, space="joint"))
    controller.configure()
    controller.run(cycles=100)
    controller.shutdown()
    assert int(drives[1].store.stored(0x2030)) == 0
    assert int(nodes[0].sdo[0x6041].raw) & 0x006F == 0x0040  # Switch On Disabled
    network.disconnect()


class _VoltageLaw:
    """A voltage-output law of one joint: v = 1 V always, through a motor model tau = a v - b qd."""

    period_s = 1e-3
    n_joints = 1
    space = "joint"
    output = "voltage"

    def reset(self) -> None:
        pass

    def update(self, t_s: float, q: np.ndarray, qd: np.ndarray, reference: Reference) -> np.ndarray:
        return np.array([1.0])

    def joint_torque_from_voltage(self, voltage_v: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return 0.02 * voltage_v - 0.001 * qd


def test_a_voltage_output_law_is_commanded_through_its_motor_model() -> None:
    network, nodes, _ = _rig((1,))
    controller = CyclicController(
        network, nodes, _VoltageLaw(), SetPoint((0.0,), space="joint"), _gears(1), period_us=PERIOD_US, motors=MOTOR
    )
    controller.configure()
    record = controller.run(cycles=50)
    np.testing.assert_array_equal(record.law_output, 1.0)
    np.testing.assert_allclose(record.tau, 0.02 - 0.001 * record.qd, rtol=1e-15)
    assert record.qd[-1, 0] > 0.0  # the constant voltage turns the shaft
    network.disconnect()


def test_the_constructor_refuses_what_the_loop_cannot_run() -> None:
    network, nodes, _ = _rig((1, 2))
    with pytest.raises(ValueError, match="current mode"):
        _controller(network, nodes, mode=MaxonMode.VELOCITY)
    with pytest.raises(ValueError, match="period"):
        _controller(network, nodes, period_us=2000)
    with pytest.raises(ValueError, match="joint-space reference, the trajectory is in task space"):
        CyclicController(
            network, nodes, PdComputedTorque(Rotors(2, 1.0)), SetPoint((0.0, 0.0)), _gears(2), period_us=1000, motors=MOTOR
        )
    with pytest.raises(ValueError, match="3 joints for 2 nodes"):
        _controller(network, nodes, coupling=_gears(3))
    with pytest.raises(ValueError, match="1 motors for 2 nodes"):
        _controller(network, nodes, motors=[MOTOR])
    unconfigured = _controller(network, nodes)
    with pytest.raises(ControllerError, match="configure"):
        unconfigured.start()
    with pytest.raises(ValueError, match="exactly one"):
        unconfigured.run()
    network.disconnect()


# -- the real-bus path: wall-clock pacing --------------------------------------------------------------------------


class _FakeClock:
    """A wall clock that advances only when slept on, plus a fixed cost per reading (the loop's own work)."""

    def __init__(self, cost_s: float = 1e-4) -> None:
        self.now = 100.0
        self.cost_s = cost_s
        self.sleeps: list[float] = []

    def clock(self) -> float:
        self.now += self.cost_s
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0.0
        self.sleeps.append(seconds)
        self.now += seconds


def test_on_a_real_bus_the_wall_clock_paces_the_cycles_and_counts_overruns() -> None:
    network, nodes, _ = _rig((1,))
    controller = _controller(network, nodes, trajectory=SetPoint((0.0,), space="joint"))
    controller.configure()
    # The same network seen as a real bus: no simulated time to run (its frames still reach the drives).
    network.run_for = None  # type: ignore[assignment,method-assign]
    fake = _FakeClock()
    paced = _controller(network, nodes, trajectory=SetPoint((0.0,), space="joint"), clock=fake.clock, sleep=fake.sleep,
                        counts_per_turn=2000, current_limits_ma=25_000)  # fmt: skip
    assert not paced.lockstep
    paced.start()
    for k in range(10):
        sample = paced.step()
        assert sample.missing_pdos == 0 and not sample.overrun
        assert sample.bus_time_s == pytest.approx(k * 1e-3, abs=2e-4)  # each cycle starts on the 1 ms grid
    fake.now += 0.0055  # the process stalls for 5.5 periods
    late = [paced.step().overrun for _ in range(10)]
    assert late[0] and not late[-1]  # counted, then caught up (the late cycles run back to back)
    assert sum(late) == 5
    network.disconnect()


# -- end to end with a robot plant --------------------------------------------------------------------------------


@pytest.mark.skipif(
    importlib.util.find_spec("hil.cosim") is None,
    reason="hil.cosim (drives coupled to a plant) is not there: the end-to-end host run needs it",
)
def test_seed003_computed_torque_through_can_follows_the_offline_reproduction() -> None:
    from hil.cosim import CoSimulation, CoupledPlant, seed003_coupling
    from hil.host.control_laws import SEED003_EQ98, ComputedTorqueIntegral
    from hil.reproduce import seed003
    from plant.rehab_platform import RehabPlatform

    plant = RehabPlatform()
    coupling = seed003_coupling()
    cosim = CoSimulation([EposDrive(n) for n in (1, 2, 3)], coupling, plant, clamped=True)  # held while configuring
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)
    nodes = []
    for n in (1, 2, 3):
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x60F6][1].raw = 644
        node.sdo[0x60F6][2].raw = 2236
        nodes.append(node)
    # The host's model carries the rotors: on the x axis they weigh 80 kg equivalent (43:1 and the 0.12 m pulley).
    host_model = CoupledPlant(RehabPlatform(), coupling, MOTOR.rotor_inertia_kg_m2)
    target = (0.1, 0.1, 0.552)
    law = ComputedTorqueIntegral(host_model, SEED003_EQ98)
    controller = CyclicController(network, nodes, law, SetPoint(target), coupling, period_us=PERIOD_US, motors=MOTOR)
    controller.configure(home_q=plant.home_configuration())
    cosim.release()
    record = controller.run(0.3)
    platform = np.array([plant.forward_kinematics(q) for q in record.q])
    np.testing.assert_allclose(platform[0], plant.home_pose, atol=1e-12)
    # The offline run (ideal actuators, the same law) and the run through CAN (one period of delay, the drives'
    # current loops, 2000-count encoders, gear efficiency by power direction) agree to under a millimetre
    # (measured: 0.17, 0.48, 0.49 mm on x, y, z) while y overshoots as eq. 98 makes it.
    offline = seed003.simulate_computed_torque(plant, np.array(target), SEED003_EQ98, duration_s=0.3)
    assert np.max(np.abs(platform - offline.x_m)) < 1e-3
    assert np.max(platform[:, 1]) > 0.1  # the overshoot of eq. 98 in y
    assert not record.missing_pdos.any() and not record.clipped.any()
    network.disconnect()


class _HoldingLaw:
    """A one-joint torque law with a model that believes in a gravity torque of 1 N m; its output is set by the test."""

    period_s = 1e-3
    n_joints = 1
    space = "joint"
    output = "torque"

    class model:  # noqa: N801 - stands in for a plant model
        @staticmethod
        def gravity(q: np.ndarray) -> np.ndarray:
            return np.array([1.0])

    def __init__(self) -> None:
        self.torque = 0.0

    def reset(self) -> None:
        pass

    def update(self, t_s: float, q: np.ndarray, qd: np.ndarray, reference: Reference) -> np.ndarray:
        return np.array([self.torque])


def test_at_rest_the_gears_power_flow_follows_the_laws_intent() -> None:
    # A 43:1 gear at 50 %: at rest it holds 1 N m for motor torques between 0.5 and 2 x 1 / 43 N m. With
    # rest_speed, a law asking 1.5 N m (more than its model's gravity: it wants to lift) gets the motor-driving
    # branch, 1.5 / (0.5 x 43) N m; asking 0.5 N m (less: lowering) gets the load-driving one, 0.5 x 0.5 / 43.
    # Without rest_speed both take the measured speed, 0: the motor-driving branch.
    eta = 0.5
    for rest_speed, want_lift, want_lower in ((0.05, 1.5 / (eta * RATIO), 0.5 * eta / RATIO), (None, 1.5 / (eta * RATIO), 0.5 / (eta * RATIO))):
        network, nodes, _ = _rig((1,))
        law = _HoldingLaw()
        controller = CyclicController(
            network, nodes, law, SetPoint((0.0,), space="joint"), _gears(1, efficiency=eta), period_us=PERIOD_US,
            motors=MOTOR, rest_speed=rest_speed, stop_on_fault=False,
        )  # fmt: skip
        controller.configure(enable_drives=False)  # the shaft stays at rest: the branch is all that is tested
        controller.start()
        for torque, want in ((1.5, want_lift), (0.5, want_lower)):
            law.torque = torque
            sample = controller.step()
            assert sample.qd[0] == 0.0
            assert sample.motor_torque_nm[0] == pytest.approx(want, rel=1e-12), (rest_speed, torque)
        network.disconnect()
