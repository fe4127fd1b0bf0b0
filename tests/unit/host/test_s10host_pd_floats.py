"""``PdComputedTorque.update_floats`` (the host's loop calls it in place of ``update``: ``host_floats``) against
``update`` on the same joint state as arrays, bit for bit; None where ``update`` takes another path; and a delta
robot's loop that uses it against one that does not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.host import control_laws as cl
from hil.host.trajectories import Reference

from .test_pd_computed_torque_floats import MODELS, Q0_DELTA, offsets, small


def _bits(values: object) -> bytes:
    return np.ascontiguousarray(np.asarray(values, dtype=float)).tobytes()


@settings(max_examples=150, deadline=None)
@given(
    which=st.sampled_from([0, 1]),
    dq=offsets,
    qd_t=small,
    ref=st.tuples(offsets, small, small),
    gains=st.sampled_from([(100.0, 20.0), ((90.0, 100.0, 110.0), (18.0, 20.0, 22.0))]),
)
def test_update_floats_is_update_bit_for_bit(which, dq, qd_t, ref, gains) -> None:  # type: ignore[no-untyped-def]
    model = MODELS[which]
    q0 = Q0_DELTA if which == 0 else np.array([0.0, 0.6, -0.9])
    q, qd = q0 + np.array(dq), np.array(qd_t)
    reference = Reference(q0 + np.array(ref[0]), np.array(ref[1]), np.array(ref[2]))
    law = cl.PdComputedTorque(model, *gains)
    assert law.host_floats() == law.update_floats
    tau = law.update_floats(q.tolist(), qd.tolist(), reference)
    assert type(tau) is list and _bits(tau) == law.update(0.0, q, qd, reference).tobytes()


def test_update_floats_declines_where_update_takes_another_path() -> None:
    model = MODELS[0]
    q, qd = Q0_DELTA.tolist(), [0.1, 0.2, -0.1]
    reference = Reference(Q0_DELTA, np.zeros(3), np.zeros(3))
    friction = cl.JointFriction(viscous=(0.05, 0.04, 0.03), coulomb=(0.2, 0.1, 0.3))
    assert cl.PdComputedTorque(model, friction=friction).update_floats(q, qd, reference) is None
    law = cl.PdComputedTorque(model)
    assert law.update_floats(q[:2], qd, reference) is None
    assert law.update_floats(q, qd, Reference(np.zeros(2), np.zeros(2), np.zeros(2))) is None
    law.model = MODELS[1]  # the model replaced: its own inverse dynamics, through update
    assert law.update_floats(q, qd, reference) is None
    assert cl.PdComputedTorque(model.base_plant).update_floats(q, qd, reference) is None  # no float inverse


def test_host_floats_is_none_where_update_is_overridden() -> None:
    class Mine(cl.PdComputedTorque):
        def update(self, t_s, q, qd, reference):  # type: ignore[no-untyped-def]
            return super().update(t_s, q, qd, reference)

    assert Mine(MODELS[0]).host_floats() is None
    law = cl.PdComputedTorque(MODELS[0])
    law.update = lambda *args: np.zeros(3)  # type: ignore[method-assign]
    assert law.host_floats() is None


@pytest.mark.parametrize("system", ["delta", "rrr"])
def test_a_loop_on_the_laws_floats_records_what_the_array_loop_records(system: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # bench/lockstep_cosim.py's systems (their digests are what must not move)
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[3] / "bench"))
    import lockstep_cosim

    build = lockstep_cosim.SYSTEMS[system]
    fast, slow = build(), build()
    slow.controller.law.host_floats = lambda: None
    one, two = fast.controller.run(0.1), slow.controller.run(0.1)
    assert fast.controller._plan.law_floats is not None and slow.controller._plan.law_floats is None
    for name, value in one.as_dict().items():
        assert value.tobytes() == two.as_dict()[name].tobytes(), name
    assert fast.cosim.history().q.tobytes() == slow.cosim.history().q.tobytes()
    for b in (fast, slow):
        b.network.disconnect()
