"""``CoupledPlant``'s inverse dynamics from the plant's kernel against the numpy path it replaces, bit for bit.

The numpy path is ``(M + J_r) @ qdd + (c + g + D qd)`` from the plant's ``dynamics_terms`` (Delta) or
``mass_matrix_and_bias`` (RRR); the lockstep bench's Delta and RRR hosts run the kernel path every cycle and
their digests must not move.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.cosim import CoupledPlant
from plant.base import PlantError
from plant.delta_robot import DeltaParameters, DeltaRobot
from plant.rrr_arm import RrrArm, RrrParameters, VoltageMotor
from plant.transmission import Coupling, GearTransmission

DELTA = DeltaRobot(dataclasses.replace(DeltaParameters.table_iv(), i_m_kg_m2=0.0))
DELTA_COUPLING = Coupling([GearTransmission(230.0, 0.68, name=f"q{i + 1}") for i in range(3)])
RRR = RrrArm(RrrParameters.table_3())
RRR_COUPLING = Coupling([VoltageMotor().transmission(name=f"q{i + 1}") for i in range(3)])

MODELS = {
    "delta": CoupledPlant(DELTA, DELTA_COUPLING, 1.34e-5),
    "delta-friction": CoupledPlant(DELTA, DELTA_COUPLING, 1.34e-5, (2e-6, 0.0, 5e-6)),
    "rrr": CoupledPlant(RRR, RRR_COUPLING, 1e-9),
    "rrr-friction": CoupledPlant(RRR, RRR_COUPLING, 1e-9, 3e-7),
}

vec = st.tuples(*(st.floats(-50.0, 50.0) | st.just(0.0) for _ in range(3)))
speeds = st.tuples(*(st.floats(-5.0, 5.0) | st.just(0.0) for _ in range(3)))


def _numpy_path(model: CoupledPlant, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    plant = model.base_plant
    if isinstance(plant, DeltaRobot):
        mass, cor, grav = plant.dynamics_terms(q, qd)
        bias = cor + grav
    else:
        mass, bias = plant.mass_matrix_and_bias(q, qd)
    bias = bias + model.reflected_damping * qd if np.any(model.reflected_damping != 0.0) else bias
    return (mass + model.reflected_inertia) @ qdd + bias


def _state(name: str, first: tuple[float, float, float]) -> np.ndarray | None:
    if name.startswith("delta"):
        try:
            point = [0.8 * first[0] / math.pi, 0.8 * first[1] / math.pi, -1.65 + 0.1 * first[2]]
            return DELTA.inverse_kinematics(np.array(point))
        except PlantError:
            return None
    return np.array(first)


def test_every_model_has_the_kernel() -> None:
    assert all(model._terms_kernel is not None for model in MODELS.values())


@pytest.mark.parametrize("name", sorted(MODELS))
@settings(max_examples=120, deadline=None)
@given(first=st.tuples(*(st.floats(-math.pi, math.pi) for _ in range(3))), qd_t=speeds, qdd_t=vec)
def test_inverse_dynamics_has_the_bits_of_the_numpy_path(
    name: str, first: tuple[float, float, float], qd_t: tuple[float, ...], qdd_t: tuple[float, ...]
) -> None:
    model = MODELS[name]
    q = _state(name, first)
    if q is None:
        return
    qd, qdd = np.array(qd_t), np.array(qdd_t)
    expected = _numpy_path(model, q, qd, qdd)
    for tau in (
        model.inverse_dynamics(q, qd, qdd),
        model.inverse_dynamics_floats(q.tolist(), qd.tolist(), qdd),
        model.inverse_dynamics_floats(tuple(q.tolist()), tuple(qd.tolist()), list(qdd_t)),
        model._inverse_dynamics_arrays(q, qd, qdd, None),
    ):
        assert type(tau) is np.ndarray and tau.shape == (3,)
        assert tau.tobytes() == expected.tobytes()


@pytest.mark.parametrize("name", ["delta", "rrr"])
def test_an_external_force_takes_the_numpy_path(name: str) -> None:
    model = MODELS[name]
    q = _state(name, (0.3, -0.2, 0.4))
    assert q is not None
    qd, qdd, f = np.array([0.3, -0.1, 0.2]), np.array([1.0, -2.0, 0.5]), np.array([1.0, 2.0, -3.0])
    expected = _numpy_path(model, q, qd, qdd) - model.base_plant.jacobian(q).T @ f
    assert model.inverse_dynamics(q, qd, qdd, f).tobytes() == expected.tobytes()


@pytest.mark.parametrize("name", ["delta", "rrr"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_state_not_finite_raises_as_the_numpy_path(name: str, bad: float) -> None:
    model = MODELS[name]
    q = _state(name, (0.3, -0.2, 0.4))
    assert q is not None
    q_bad = q.copy()
    q_bad[1] = bad
    qdd = np.zeros(3)
    outcomes = []
    for call in (
        lambda: model._inverse_dynamics_arrays(q_bad, np.zeros(3), qdd, None),
        lambda: model.inverse_dynamics(q_bad, np.zeros(3), qdd),
        lambda: model.inverse_dynamics_floats(q_bad.tolist(), [0.0, 0.0, 0.0], qdd),
    ):
        try:
            outcomes.append(("value", call().tobytes()))
        except Exception as exc:  # noqa: BLE001  (the numpy path's own exception, whatever it is)
            outcomes.append((type(exc).__name__, str(exc)))
    assert outcomes[1] == outcomes[0] and outcomes[2] == outcomes[0]


def test_a_configuration_that_cannot_be_assembled_raises_the_plants_error() -> None:
    model = MODELS["delta"]
    q, qd, qdd = np.array([3.0, 0.0, 0.0]), np.zeros(3), np.zeros(3)
    with pytest.raises(PlantError) as numpy_error:
        model._inverse_dynamics_arrays(q, qd, qdd, None)
    for call in (
        lambda: model.inverse_dynamics(q, qd, qdd),
        lambda: model.inverse_dynamics_floats(q.tolist(), qd.tolist(), qdd),
    ):
        with pytest.raises(PlantError) as error:
            call()
        assert type(error.value) is type(numpy_error.value) and str(error.value) == str(numpy_error.value)


def test_other_inputs_take_the_numpy_path() -> None:
    model = MODELS["rrr"]
    q, qd = np.array([0.1, 0.6, -0.9]), np.array([0.2, 0.0, -0.1])
    with pytest.raises(ValueError) as numpy_error:
        model._inverse_dynamics_arrays(q, qd, np.ones(4), None)
    for call in (
        lambda: model.inverse_dynamics(q, qd, np.ones(4)),
        lambda: model.inverse_dynamics_floats(q.tolist(), qd.tolist(), np.ones(4)),
    ):
        with pytest.raises(ValueError) as error:
            call()
        assert str(error.value) == str(numpy_error.value)
    ints = model.inverse_dynamics([0, 1, 0], [0, 0, 0], [1, 2, 3])  # lists: the numpy path, as before
    expected = model._inverse_dynamics_arrays(np.array([0.0, 1.0, 0.0]), np.zeros(3), np.array([1.0, 2.0, 3.0]), None)
    assert ints.tobytes() == expected.tobytes()
    assert model.inverse_dynamics_floats([0, 1, 0], [0, 0, 0], [1, 2, 3]).tobytes() == expected.tobytes()
