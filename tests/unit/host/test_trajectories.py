"""hil.host.trajectories: exact derivatives (checked by finite differences) and the seeds' numbers."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from hil.host import trajectories as tr
from hil.reproduce import seed000, seed002, seed003
from plant.delta_robot import DeltaParameters, DeltaRobot
from plant.rehab_platform import RehabPlatform

H = 1e-5  # central-difference step (s): truncation ~ H^2 |d3 p| ~ 1e-9, rounding ~ eps / H ~ 1e-11


def _central(f: Callable[[float], np.ndarray], t: float) -> np.ndarray:
    return (f(t + H) - f(t - H)) / (2.0 * H)


def _check_derivatives(trajectory: tr.Trajectory, times: np.ndarray, *, tol: float = 1e-7) -> None:
    for t in times:
        ref = trajectory(float(t))
        velocity = _central(lambda s: trajectory(s).position, float(t))
        acceleration = _central(lambda s: trajectory(s).velocity, float(t))
        scale_v = max(1.0, float(np.max(np.abs(ref.velocity))))
        scale_a = max(1.0, float(np.max(np.abs(ref.acceleration))))
        np.testing.assert_allclose(ref.velocity, velocity, rtol=0, atol=tol * scale_v, err_msg=f"velocity at t = {t}")
        np.testing.assert_allclose(ref.acceleration, acceleration, rtol=0, atol=tol * scale_a, err_msg=f"acceleration at t = {t}")


def test_quintic_move_derivatives_and_end_points() -> None:
    move = tr.QuinticMove((0.0, 0.0, 0.552), (0.1, 0.1, 0.8), duration_s=2.0, t0_s=0.5)
    _check_derivatives(move, np.linspace(0.01, 3.0, 37))
    for t, where in ((0.0, move.start), (0.5, move.start), (2.5, move.end), (4.0, move.end)):
        ref = move(t)
        np.testing.assert_allclose(ref.position, where, atol=1e-15)
        np.testing.assert_allclose(ref.velocity, 0.0, atol=1e-15)
        np.testing.assert_allclose(ref.acceleration, 0.0, atol=1e-12)
    # peak speed 1.875 stroke / T at the middle
    np.testing.assert_allclose(move(1.5).velocity, 1.875 * np.array([0.1, 0.1, 0.248]) / 2.0, rtol=1e-12)
    assert move.space == "task"
    with pytest.raises(ValueError, match="differ in size"):
        tr.QuinticMove((0.0,), (1.0, 2.0), 1.0)


def test_set_point_is_constant() -> None:
    sp = tr.SetPoint(tr.SEED003_CT_TARGETS_M[1])
    for t in (0.0, 1.0, 100.0):
        ref = sp(t)
        np.testing.assert_array_equal(ref.position, [0.1, 0.1, 0.8])
        assert not np.any(ref.velocity) and not np.any(ref.acceleration)
    assert tr.SetPoint((1.0, 2.0), space="joint").space == "joint"
    with pytest.raises(ValueError, match="space"):
        tr.SetPoint((1.0,), space="cartesian")  # type: ignore[arg-type]


def test_seed003_impedance_motion_derivatives_and_the_reproductions_imposed_motion() -> None:
    motion = tr.Seed003ImpedanceMotion(amplitude_m=0.02)
    _check_derivatives(motion, np.linspace(0.013, 7.0, 41))
    run = seed003.simulate_impedance(RehabPlatform(), 0.02, duration_s=0.05)
    for k in range(run.t_s.size):
        np.testing.assert_allclose(motion(float(run.t_s[k])).position, run.x_imposed_m[k], rtol=0, atol=1e-15)
    # y = A cos(omega t) around home: at t = 0 the top of the sine, x at the start of the stroke
    np.testing.assert_allclose(motion(0.0).position, [0.0, 0.02, 0.552])
    np.testing.assert_allclose(motion(6.0).position[0], 0.3)
    assert (tr.SEED003_IMPEDANCE_OMEGA_RAD_S, tr.SEED003_IMPEDANCE_STROKE_M) == (3.0, 0.3)


def test_quintic_matches_the_reproduction() -> None:
    t = np.linspace(-0.5, 7.0, 101)
    for a, b in zip(tr.quintic(t, 6.0, 0.3), seed003.quintic(t, 6.0, 0.3)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("start", ["seed", "smooth"])
def test_eq74_exact_derivatives(start: str) -> None:
    trajectory = tr.Eq74Trajectory(start=start)  # type: ignore[arg-type]
    _check_derivatives(trajectory, np.concatenate([np.linspace(1e-4, 0.5, 11), np.linspace(0.6, 10.0, 20)]))
    assert trajectory.space == "task"


def test_eq74_initial_values_and_the_printed_derivatives() -> None:
    trajectory = tr.Eq74Trajectory()
    ref = trajectory(0.0)
    np.testing.assert_allclose(ref.position, [0.0, 0.0, -1.65], atol=1e-15)
    # pd(0) = (A_x a, 0, 0) and pdd(0) = (-A_x a^2, 2 A_y w_y a, 2 A_z w_z a) (exact derivatives of eq. 74)
    np.testing.assert_allclose(ref.velocity, [1.5, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(ref.acceleration, [-4.5, 3.0, 6.0], atol=1e-14)
    # the printed eq. 75 is zero at t = 0 and not the derivative of eq. 74 during the start-up
    np.testing.assert_allclose(trajectory.velocity_printed(0.0), 0.0, atol=1e-15)
    t = 0.3
    assert np.max(np.abs(trajectory.velocity_printed(t) - _central(trajectory.position, t))) > 0.1
    # and the reproduction uses the same trajectory class
    assert seed000.Eq74Trajectory is tr.Eq74Trajectory


def test_eq74_in_joint_space_equals_the_reproductions_references() -> None:
    robot = DeltaRobot()
    joint = tr.JointSpace(tr.Eq74Trajectory(), robot)
    t = np.linspace(0.0, 3.0, 31)
    expected = seed000.joint_reference(robot, tr.Eq74Trajectory(), t)
    for k, tk in enumerate(t):
        ref = joint(float(tk))
        np.testing.assert_array_equal(ref.position, expected.q[k])
        np.testing.assert_array_equal(ref.velocity, expected.qd[k])
        np.testing.assert_array_equal(ref.acceleration, expected.qdd[k])
    _check_derivatives(joint, np.linspace(0.05, 3.0, 12), tol=1e-6)
    assert joint.space == "joint"
    with pytest.raises(ValueError, match="task-space"):
        tr.JointSpace(tr.SetPoint((0.0, 0.0, 0.0), space="joint"), robot)


def test_joint_space_generic_path_equals_the_models_joint_motion() -> None:
    robot = DeltaRobot()

    class Hidden:
        """The Delta without joint_motion: IK, J and Jd through the Plant interface."""

        def __getattr__(self, name: str) -> object:
            if name == "joint_motion":
                raise AttributeError(name)
            return getattr(robot, name)

    own = tr.JointSpace(tr.Eq74Trajectory(), robot)
    generic = tr.JointSpace(tr.Eq74Trajectory(), Hidden())
    for t in (0.0, 0.4, 2.2, 7.1):
        for a, b in zip(own(t), generic(t)):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


def test_a_perturbed_model_gives_other_joint_references_for_the_same_path() -> None:
    from hil.host.control_laws import perturbed

    exact = tr.JointSpace(tr.Eq74Trajectory(), DeltaRobot())
    longer = tr.JointSpace(tr.Eq74Trajectory(), DeltaRobot(perturbed(DeltaParameters.table_iv(), l1_m=1.01)))
    assert np.max(np.abs(exact(1.0).position - longer(1.0).position)) > 1e-3


def test_seed002_scenarios_follow_table_6_as_the_reproduction_indexes_it() -> None:
    for scenario in (2, 3):
        reference = tr.seed002_reference(scenario)
        assert reference.space == "joint"
        for k in range(0, 10_000, 7):
            t = k * seed002.DT_S
            segment = min(int(t / seed002.SEGMENT_S + 1e-9), 3)  # the reproduction's indexing
            np.testing.assert_array_equal(reference(t).position, seed002.SCENARIOS[scenario][segment])
        # 2500 steps of 1 ms start the second set-point
        np.testing.assert_array_equal(reference(2500 * 1e-3).position, seed002.SCENARIOS[scenario][1])
        _check_derivatives(reference, np.array([0.3, 1.0, 3.0, 8.0]))
    np.testing.assert_allclose(tr.SEED002_SCENARIO_2_QD[3], [-0.5 * math.pi, -0.25 * math.pi, 0.5 * math.pi])
    with pytest.raises(ValueError, match="scenarios 1, 2 and 3"):
        tr.seed002_reference(4)


def test_seed002_scenario_1_is_the_exact_double_integral_of_q_u() -> None:
    reference = tr.seed002_reference(1, q0_rad=(0.1, -0.2, 0.3))
    assert isinstance(reference, tr.PiecewiseConstantAcceleration)
    # inside the segments: exact derivatives
    _check_derivatives(reference, np.array([0.4, 1.7, 3.1, 4.9, 6.2, 9.0, 12.0]))
    # across a segment boundary: position and velocity continuous
    for boundary in (2.5, 5.0, 7.5):
        before, after = reference(boundary - 1e-9), reference(boundary + 1e-9)
        np.testing.assert_allclose(before.position, after.position, atol=1e-8)
        np.testing.assert_allclose(before.velocity, after.velocity, atol=1e-8)
    # the continuous double integral at 10 s (the reproduction's test: [-3.125, 3.28125, -4.9087] rad from 0)
    np.testing.assert_allclose(
        reference(10.0).position - np.array([0.1, -0.2, 0.3]), [-3.125, 3.28125, -0.5 * math.pi * 2.5**2 / 2], rtol=1e-12
    )
    np.testing.assert_array_equal(reference(3.0).acceleration, seed002.SCENARIO_1_QU[1])


@pytest.mark.parametrize("start", ["seed", "smooth"])
@pytest.mark.parametrize(
    "params",
    [{}, {"ax_m": 0.3, "ay_m": -0.2, "az_m": 0.07, "wx_rad_s": 2.5, "wy_rad_s": 0.7, "wz_rad_s": 3.1, "a_1_s": 0.9, "cz_m": -1.2}],
    ids=["sec-v", "other"],
)
def test_eq74_at_one_instant_gives_the_bits_of_its_array_methods(start: str, params: dict[str, float]) -> None:
    # The host's cycle calls the trajectory with a float: the scalar path (Python floats, math). It must give
    # the very bits of position / velocity / acceleration on arrays: the same operations in the same order.
    trajectory = tr.Eq74Trajectory(start=start, **params)  # type: ignore[arg-type]
    rng = np.random.default_rng(74)
    times = [0.0, 1e-3, 0.5, 1.0, 10.0, 123.456, *rng.uniform(0.0, 30.0, 2000).tolist(), *range(0, 40, 7)]
    for t in times:
        ref = trajectory(t)
        assert type(ref.position) is np.ndarray and ref.position.dtype == np.float64 and ref.position.shape == (3,)
        for got, expected in zip(ref, (trajectory.position(t), trajectory.velocity(t), trajectory.acceleration(t))):
            assert got.tobytes() == np.asarray(expected).tobytes(), (t, got, expected)
    batch = trajectory(np.array([0.25, 0.5]))  # an array of instants still takes the array methods
    assert batch.position.shape == (2, 3)


def test_a_coupled_model_of_the_delta_gives_its_own_joint_motion() -> None:
    # The host's model is a CoupledPlant (the rotors added to the dynamics); JointSpace asks it for the Delta's
    # joint motion (eq. 28 and 38), as it asks the bare robot offline: the same references, bit for bit.
    from hil.cosim import CoupledPlant
    from plant.transmission import Coupling, GearTransmission

    robot = DeltaRobot()
    coupled = CoupledPlant(robot, Coupling([GearTransmission(230.0, 0.68, name=f"q{i}") for i in range(3)]), 1.34e-5)
    assert coupled.joint_motion == robot.joint_motion
    bare, host = tr.JointSpace(tr.Eq74Trajectory(), robot), tr.JointSpace(tr.Eq74Trajectory(), coupled)
    for t in np.linspace(0.0, 5.0, 41).tolist():
        for got, expected in zip(host(t), bare(t)):
            assert got.tobytes() == expected.tobytes()
    platform = CoupledPlant(RehabPlatform(), Coupling([GearTransmission(43.0, 1.0, name=f"q{i}") for i in range(3)]), 1.34e-5)
    assert not hasattr(platform, "joint_motion")  # no joint motion of its own: JointSpace's generic path
