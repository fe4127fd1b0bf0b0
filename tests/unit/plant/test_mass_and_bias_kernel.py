"""The plants' ``mass_and_bias_kernel`` (a host model's ``M`` and ``c + g`` in one call) against their numpy terms.

Bit for bit: ``hil.cosim.CoupledPlant`` uses the kernel in place of ``DeltaRobot.dynamics_terms`` and
``RrrArm.mass_matrix_and_bias``, and the lockstep bench's digests must not move. Run compiled and with
``EPOS_HIL_NO_JIT=1``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import kernels
from plant.base import PlantError
from plant.delta_robot import DeltaParameters, DeltaRobot
from plant.rrr_arm import RrrArm, RrrParameters

DELTA = DeltaRobot(dataclasses.replace(DeltaParameters.table_iv(), i_m_kg_m2=0.0))
RRR = RrrArm(RrrParameters.table_3())
RRR_PAYLOAD = RrrArm(RrrParameters.table_3(payload_kg=0.1))

speeds = st.tuples(*(st.floats(-5.0, 5.0) | st.just(0.0) for _ in range(3)))


def _upper(m: np.ndarray) -> tuple[float, ...]:
    return (m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2])


def _call(plant: object, q: np.ndarray, qd: np.ndarray) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    offered = plant.mass_and_bias_kernel()  # type: ignore[attr-defined]
    assert offered is not None
    fn, params = offered
    status, upper, bias = fn(params, *q.tolist(), *qd.tolist())
    return status, tuple(upper), tuple(bias)


@settings(max_examples=150, deadline=None)
@given(st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-2.0, -1.3)), speeds)
def test_delta_kernel_has_the_bits_of_dynamics_terms(point: tuple[float, ...], qd_t: tuple[float, ...]) -> None:
    try:
        q = DELTA.inverse_kinematics(np.array(point))
    except PlantError:
        return
    qd = np.array(qd_t)
    try:
        mass, cor, grav = DELTA.dynamics_terms(q, qd)
    except PlantError:
        assert _call(DELTA, q, qd)[0] != kernels.OK  # the caller then takes dynamics_terms, which raises
        return
    status, upper, bias = _call(DELTA, q, qd)
    assert status == kernels.OK
    assert upper == _upper(mass)
    assert bias == tuple((cor + grav).tolist())
    # and the float path's, which the co-simulation uses
    m_floats, b_floats = DELTA.mass_and_bias_floats(q.tolist(), qd.tolist())
    assert upper == (m_floats[0][0], m_floats[0][1], m_floats[0][2], m_floats[1][1], m_floats[1][2], m_floats[2][2])
    assert bias == tuple(b_floats)


def test_delta_kernel_reports_a_configuration_that_cannot_be_assembled() -> None:
    q, qd = np.array([3.0, 0.0, 0.0]), np.zeros(3)  # the spheres do not meet
    with pytest.raises(PlantError):
        DELTA.dynamics_terms(q, qd)
    assert _call(DELTA, q, qd)[0] != kernels.OK


@pytest.mark.parametrize("plant", [RRR, RRR_PAYLOAD], ids=["no-payload", "payload"])
@settings(max_examples=100, deadline=None)
@given(q_t=st.tuples(*(st.floats(-math.pi, math.pi) for _ in range(3))), qd_t=speeds)
def test_rrr_kernel_has_the_bits_of_mass_matrix_and_bias(
    plant: RrrArm, q_t: tuple[float, ...], qd_t: tuple[float, ...]
) -> None:
    q, qd = np.array(q_t), np.array(qd_t)
    mass, bias_ref = plant.mass_matrix_and_bias(q, qd)
    status, upper, bias = _call(plant, q, qd)
    assert status == kernels.OK
    assert upper == _upper(mass)
    assert mass[1, 0] == mass[0, 1] and mass[2, 0] == mass[0, 2] and mass[2, 1] == mass[1, 2]  # symmetrised
    assert bias == tuple(bias_ref.tolist())
    m_floats, b_floats = plant.mass_and_bias_floats(q.tolist(), qd.tolist())
    assert upper == (m_floats[0][0], m_floats[0][1], m_floats[0][2], m_floats[1][1], m_floats[1][2], m_floats[2][2])
    assert bias == tuple(b_floats)


def test_a_subclass_that_overrides_the_terms_gets_no_kernel() -> None:
    class OwnDelta(DeltaRobot):
        def dynamics_terms(self, q, qd):  # type: ignore[no-untyped-def]
            return super().dynamics_terms(q, qd)

    class OwnFloats(DeltaRobot):
        def mass_and_bias_floats(self, q, qd):  # type: ignore[no-untyped-def]
            return super().mass_and_bias_floats(q, qd)

    class OwnArm(RrrArm):
        def mass_matrix_and_bias(self, q, qd, *, payload_kg=None):  # type: ignore[no-untyped-def]
            return super().mass_matrix_and_bias(q, qd, payload_kg=payload_kg)

    class OwnArmFloats(RrrArm):
        def mass_and_bias_floats(self, q, qd):  # type: ignore[no-untyped-def]
            return super().mass_and_bias_floats(q, qd)

    params = DELTA.params
    assert OwnDelta(params).mass_and_bias_kernel() is None
    assert OwnFloats(params).mass_and_bias_kernel() is None
    assert OwnArm().mass_and_bias_kernel() is None
    assert OwnArmFloats().mass_and_bias_kernel() is None


def test_rrr_has_no_kernel_without_its_generated_module(monkeypatch: pytest.MonkeyPatch) -> None:
    import plant.rrr_kernels as rrr_kernels

    monkeypatch.setattr(rrr_kernels, "midpoint_kernel", lambda mass_source, rnea_source: None)
    assert RrrArm().mass_and_bias_kernel() is None
