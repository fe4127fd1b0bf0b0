"""``PdComputedTorque`` on ``CoupledPlant.inverse_dynamics_floats`` against the numpy law it replaces, bit for bit."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.cosim import CoupledPlant
from hil.host import control_laws as cl
from hil.host.trajectories import Reference
from plant.delta_robot import DeltaParameters, DeltaRobot
from plant.rrr_arm import RrrArm, RrrParameters, VoltageMotor
from plant.transmission import Coupling, GearTransmission

DELTA = DeltaRobot(dataclasses.replace(DeltaParameters.table_iv(), i_m_kg_m2=0.0))
DELTA_COUPLING = Coupling([GearTransmission(230.0, 0.68, name=f"q{i + 1}") for i in range(3)])
RRR_COUPLING = Coupling([VoltageMotor().transmission(name=f"q{i + 1}") for i in range(3)])
Q0_DELTA = DELTA.inverse_kinematics(np.array([0.0, 0.0, -1.65]))


def _numpy_model(model: CoupledPlant) -> CoupledPlant:
    """The same model with its kernel switched off: the numpy path of ``inverse_dynamics``, as before."""
    twin = copy.copy(model)
    twin._terms_kernel = None
    return twin


MODELS = [
    CoupledPlant(DELTA, DELTA_COUPLING, 1.34e-5),
    CoupledPlant(RrrArm(RrrParameters.table_3()), RRR_COUPLING, 1e-9, 3e-7),
]

offsets = st.tuples(*(st.floats(-0.2, 0.2) for _ in range(3)))
small = st.tuples(*(st.floats(-3.0, 3.0) | st.just(0.0) for _ in range(3)))


@settings(max_examples=150, deadline=None)
@given(
    which=st.sampled_from([0, 1]),
    dq=offsets,
    qd_t=small,
    ref=st.tuples(offsets, small, small),
    gains=st.sampled_from([(100.0, 20.0), ((90.0, 100.0, 110.0), (18.0, 20.0, 22.0))]),
    friction=st.booleans(),
)
def test_the_law_has_the_bits_of_the_numpy_law(
    which: int, dq: tuple[float, ...], qd_t: tuple[float, ...], ref: tuple[tuple[float, ...], ...],
    gains: tuple[object, object], friction: bool,
) -> None:  # fmt: skip
    model = MODELS[which]
    q0 = Q0_DELTA if which == 0 else np.array([0.0, 0.6, -0.9])
    q, qd = q0 + np.array(dq), np.array(qd_t)
    reference = Reference(q0 + np.array(ref[0]), np.array(ref[1]), np.array(ref[2]))
    joint_friction = cl.JointFriction(viscous=(0.05, 0.04, 0.03), coulomb=(0.2, 0.1, 0.3)) if friction else None
    kp, kd = gains
    law = cl.PdComputedTorque(model, kp, kd, friction=joint_friction)  # type: ignore[arg-type]
    assert law._inverse_floats is not None
    old = cl.PdComputedTorque(_numpy_model(model), kp, kd, friction=joint_friction)  # type: ignore[arg-type]
    tau = law.update(0.0, q, qd, reference)
    assert tau.tobytes() == old.update(0.0, q, qd, reference).tobytes()
    numpy_law = cl.pd_computed_torque(_numpy_model(model), q, qd, *reference, law.kp, law.kd)
    if joint_friction is not None:
        numpy_law = numpy_law + joint_friction.torque(qd)
    assert tau.tobytes() == numpy_law.tobytes()


def test_a_replaced_model_is_the_one_evaluated() -> None:
    law = cl.PdComputedTorque(MODELS[0])
    law.model = DELTA  # the rigid robot, without the rotors
    q, qd = Q0_DELTA, np.array([0.1, -0.2, 0.3])
    reference = Reference(Q0_DELTA + 0.01, np.zeros(3), np.zeros(3))
    expected = cl.pd_computed_torque(DELTA, q, qd, *reference, law.kp, law.kd)
    assert law.update(0.0, q, qd, reference).tobytes() == expected.tobytes()


def test_a_model_without_the_float_method_takes_inverse_dynamics() -> None:
    class OwnInverse(CoupledPlant):
        def inverse_dynamics(self, q, qd, qdd, f_ext=None):  # type: ignore[no-untyped-def]
            return super().inverse_dynamics(q, qd, qdd, f_ext) * 2.0

    model = OwnInverse(DELTA, DELTA_COUPLING, 1.34e-5)
    law = cl.PdComputedTorque(model)
    assert law._inverse_floats is None
    q, qd = Q0_DELTA, np.zeros(3)
    reference = Reference(Q0_DELTA, np.zeros(3), np.zeros(3))
    once = cl.PdComputedTorque(MODELS[0]).update(0.0, q, qd, reference)
    assert law.update(0.0, q, qd, reference).tobytes() == (once * 2.0).tobytes()
    assert all(math.isfinite(v) for v in once.tolist())
