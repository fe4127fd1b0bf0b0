"""The plants' float paths (what a co-simulation evaluates at 10 kHz) against their numpy methods."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant.base import Plant
from plant.delta_robot import DeltaParameters, DeltaRobot
from plant.integrators import (
    FLOAT_INTEGRATORS,
    midpoint_step,
    midpoint_step_floats,
    rk4_step,
    rk4_step_floats,
    semi_implicit_euler_step,
    semi_implicit_euler_step_floats,
)
from plant.rehab_platform import make_plant as make_rehab
from plant.rrr_arm import RrrArm
from plant.transmission import Coupling, GearTransmission, LinearTransmission

RNG_SEED = 20261213


def _rehab_states() -> tuple[Plant, list[tuple[np.ndarray, np.ndarray]]]:
    plant = make_rehab()
    rng = np.random.default_rng(RNG_SEED)
    states = []
    for _ in range(20):
        p = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.5, 0.6)])
        states.append((plant.inverse_kinematics(p), rng.uniform(-2.0, 2.0, 3)))
    return plant, states


def _delta_states() -> tuple[Plant, list[tuple[np.ndarray, np.ndarray]]]:
    plant = DeltaRobot(dataclasses.replace(DeltaParameters.table_iv(), i_m_kg_m2=0.0))
    rng = np.random.default_rng(RNG_SEED)
    states = []
    for _ in range(20):
        p = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-1.9, -1.4)])
        states.append((plant.inverse_kinematics(p), rng.uniform(-2.0, 2.0, 3)))
    return plant, states


def _rrr_states() -> tuple[Plant, list[tuple[np.ndarray, np.ndarray]]]:
    rng = np.random.default_rng(RNG_SEED)
    return RrrArm(), [(rng.uniform(-math.pi, math.pi, 3), rng.uniform(-3.0, 3.0, 3)) for _ in range(20)]


@pytest.mark.parametrize("build", [_rehab_states, _delta_states, _rrr_states], ids=["rehab3", "delta", "rrr"])
def test_mass_and_bias_floats_equal_the_numpy_terms(build: object) -> None:
    plant, states = build()  # type: ignore[operator]
    for q, qd in states:
        mass, bias = plant.mass_and_bias_floats(tuple(q.tolist()), tuple(qd.tolist()))
        assert all(isinstance(v, float) for row in mass for v in row) and all(isinstance(v, float) for v in bias)
        m_ref = plant.mass_matrix(q)
        b_ref = plant.coriolis(q, qd) + plant.gravity(q)
        # 1e-13 of each term's scale: the same model by a different order of operations (rounding only).
        np.testing.assert_allclose(np.array(mass), m_ref, rtol=0.0, atol=1e-13 * np.abs(m_ref).max())
        np.testing.assert_allclose(np.array(bias), b_ref, rtol=0.0, atol=1e-13 * max(1.0, np.abs(b_ref).max()))


def test_the_default_float_terms_convert_the_numpy_terms() -> None:
    plant = RrrArm()
    q, qd = (0.1, 0.7, -0.4), (0.3, -0.2, 0.5)
    mass, bias = Plant.mass_and_bias_floats(plant, q, qd)
    np.testing.assert_array_equal(np.array(mass), plant.mass_matrix(np.array(q)))
    np.testing.assert_array_equal(np.array(bias), plant.coriolis(np.array(q), np.array(qd)) + plant.gravity(np.array(q)))


def test_rehab_dynamics_terms_memo_gives_fresh_arrays_and_the_same_values() -> None:
    plant = make_rehab()
    q = plant.home_configuration()
    qd = np.array([0.2, -0.1, 0.05])
    first = plant.dynamics_terms(q, qd)
    first.mass[0, 0] = -1.0  # the caller's copy
    again = plant.dynamics_terms(q, qd)
    assert again.mass[0, 0] > 0.0
    fresh = make_rehab().dynamics_terms(q, qd)
    for a, b in zip(again, fresh):
        np.testing.assert_array_equal(a, b)
    # mass_matrix and gravity share the memo with qd = 0, and equal a fresh evaluation
    np.testing.assert_array_equal(plant.gravity(q), make_rehab().dynamics_terms(q, np.zeros(3)).gravity)


def _oscillator(t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    return np.array([x[1], -4.0 * x[0] - 0.3 * x[1] + u[0] + math.sin(t)])


def _oscillator_floats(t: float, x: list[float], u: list[float]) -> list[float]:
    return [x[1], -4.0 * x[0] - 0.3 * x[1] + u[0] + math.sin(t)]


@pytest.mark.parametrize(
    ("array_step", "float_step"),
    [(rk4_step, rk4_step_floats), (midpoint_step, midpoint_step_floats), (semi_implicit_euler_step, semi_implicit_euler_step_floats)],
)
def test_float_integrators_give_the_bits_of_the_numpy_ones(array_step: object, float_step: object) -> None:
    x = np.array([0.3, -0.1])
    xf = x.tolist()
    for k in range(200):
        x = array_step(_oscillator, k * 1e-3, x, np.array([0.5]), 1e-3)  # type: ignore[operator]
        xf = float_step(_oscillator_floats, k * 1e-3, xf, [0.5], 1e-3)  # type: ignore[operator]
    assert x.tolist() == xf
    assert set(FLOAT_INTEGRATORS) == {"rk4", "midpoint", "semi-implicit-euler"}


def test_midpoint_rule_is_second_order() -> None:
    def error(dt: float) -> float:
        x = np.array([1.0, 0.0])
        for k in range(int(round(1.0 / dt))):
            x = midpoint_step(lambda _t, y, _u: np.array([y[1], -y[0]]), k * dt, x, np.zeros(1), dt)
        return float(abs(x[0] - math.cos(1.0)))

    ratio = error(1e-2) / error(5e-3)
    assert 3.5 < ratio < 4.5  # halving the step quarters the error


def test_coupling_float_maps_are_bit_identical_to_the_transmissions() -> None:
    coupling = Coupling(
        [
            GearTransmission(43.0, 0.72, sign=-1, offset_rad=0.3, name="a"),
            GearTransmission(7.5, 0.9, name="b"),
            LinearTransmission(0.12, 0.72, ratio=43.0, offset_m=-0.01, name="c"),
        ]
    )
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        q, qd, tau_m = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        qd[rng.integers(3)] = 0.0  # the zero-speed branch too
        assert coupling.joint_torques_floats(tau_m.tolist(), qd.tolist()) == coupling.joint_torques(tau_m, qd).tolist()
        angles, speeds = coupling.motor_state_floats(q.tolist(), qd.tolist())
        theta, omega = coupling.motor_state(np.concatenate([q, qd]))
        assert angles == theta.tolist() and speeds == omega.tolist()
