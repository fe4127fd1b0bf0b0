"""The computed torque's update on the joint state as floats (``ComputedTorqueIntegral.update_floats``), which the
host's loop calls in place of ``update`` where the law offers it (``host_floats``), against ``update`` itself.

It must give the bits of ``update`` on the same joint state as arrays and leave the law in the same state (``last``,
the integral); where ``update`` would take another path it must return None having changed nothing; a loop that uses
it must record what a loop that does not records, and its ``step`` must give the same samples.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.host import control_laws as cl
from hil.host.trajectories import Reference
from plant import platform_kernels

from .test_fast_paths import COUPLED, FRICTION, _platform_run, _state, states


def _bits(values: object) -> bytes:
    return np.ascontiguousarray(np.asarray(values, dtype=float)).tobytes()


def _same_state(one: cl.ComputedTorqueIntegral, two: cl.ComputedTorqueIntegral) -> None:
    a, b = one.last, two.last
    assert (a is None) == (b is None)
    if a is not None:
        for name in ("position", "velocity", "error", "force"):
            assert _bits(getattr(a, name)) == _bits(getattr(b, name)), name
    assert _bits(one.integral) == _bits(two.integral)


@settings(max_examples=150, deadline=None)
@given(drawn=states, gains=st.sampled_from([cl.SEED003_EQ96, cl.SEED003_EQ98, cl.SEED003_EQ99]))
def test_update_floats_is_update_bit_for_bit(drawn, gains: cl.CtGains) -> None:  # type: ignore[no-untyped-def]
    q, qd, reference, integral, _ = _state(drawn)
    floats, arrays = cl.ComputedTorqueIntegral(COUPLED, gains), cl.ComputedTorqueIntegral(COUPLED, gains)
    assert floats.host_floats() == floats.update_floats
    floats.integral, arrays.integral = integral.copy(), integral.copy()
    for _ in range(3):  # the integral one update leaves is the next one's
        tau = floats.update_floats(q.tolist(), qd.tolist(), reference)
        assert type(tau) is list
        assert _bits(tau) == arrays.update(0.0, q, qd, reference).tobytes()
        _same_state(floats, arrays)


def test_update_floats_declines_where_update_takes_another_path() -> None:
    q = COUPLED.base_plant.home_configuration()
    qd = np.array([0.1, -0.2, 0.01])
    reference = Reference(np.array([0.1, 0.1, 0.552]), np.zeros(3), np.zeros(3))

    def declines(law: cl.ComputedTorqueIntegral, q_floats: list[float], ref: Reference = reference) -> None:
        law.update(0.0, q, qd, reference)  # a state to keep
        before = (law.integral.copy(), law.last)
        assert law.update_floats(q_floats, qd.tolist(), ref) is None
        assert law.integral.tobytes() == before[0].tobytes() and law.last is before[1]

    declines(cl.ComputedTorqueIntegral(COUPLED, friction=FRICTION), q.tolist())
    declines(cl.ComputedTorqueIntegral(COUPLED, fast=False), q.tolist())
    no_pass = cl.ComputedTorqueIntegral(COUPLED)
    no_pass._floats.law_pass = None  # type: ignore[union-attr]
    declines(no_pass, q.tolist())
    declines(cl.ComputedTorqueIntegral(COUPLED), [float("nan"), *q.tolist()[1:]])
    declines(cl.ComputedTorqueIntegral(COUPLED), q.tolist(), Reference(np.zeros(2), np.zeros(2), np.zeros(2)))
    far = cl.ComputedTorqueIntegral(COUPLED)
    # out of the workspace: the pass's check fails, update raises what the float path raises
    declines(far, [1.4, 1.4, 5.0])
    with pytest.raises(ValueError):
        far.update(0.0, np.array([1.4, 1.4, 5.0]), qd, reference)


def test_host_floats_is_none_where_update_is_overridden() -> None:
    class Mine(cl.ComputedTorqueIntegral):
        def update(self, t_s, q, qd, reference):  # type: ignore[no-untyped-def]
            return super().update(t_s, q, qd, reference)

    assert Mine(COUPLED).host_floats() is None
    law = cl.ComputedTorqueIntegral(COUPLED)
    law.update = lambda *args: np.zeros(3)  # type: ignore[method-assign]
    assert law.host_floats() is None


def _without_floats(controller) -> None:  # type: ignore[no-untyped-def]
    controller.law.host_floats = lambda: None


@pytest.mark.parametrize("options", [{}, {"rest_speed": 0.05, "velocity_window": 2}], ids=["plain", "rest-windowed"])
def test_a_loop_on_the_laws_floats_records_what_the_array_loop_records(options: dict) -> None:
    fast, cosim_fast = _platform_run(**options)
    slow, cosim_slow = _platform_run(**options)
    _without_floats(slow)
    one, two = fast.run(0.15), slow.run(0.15)
    assert fast._plan.law_floats is not None and slow._plan.law_floats is None  # type: ignore[union-attr]
    for name, value in one.as_dict().items():
        assert value.tobytes() == two.as_dict()[name].tobytes(), name
    assert cosim_fast.history().q.tobytes() == cosim_slow.history().q.tobytes()
    _same_state(fast.law, slow.law)  # type: ignore[arg-type]
    for controller in (fast, slow):
        controller.network.disconnect()


def test_step_on_the_laws_floats_gives_the_array_loops_samples() -> None:
    fast, _ = _platform_run()
    slow, _ = _platform_run()
    _without_floats(slow)
    for controller in (fast, slow):
        controller.start()
    for _ in range(5):
        a, b = fast.step(), slow.step()
        for name in a._fields:
            x, y = getattr(a, name), getattr(b, name)
            if name == "reference":
                continue
            if isinstance(x, np.ndarray):
                assert type(y) is np.ndarray and x.dtype == y.dtype and x.tobytes() == y.tobytes(), name
            else:
                assert x == y, name
        assert a.tau is a.law_output and b.tau is b.law_output
    # A law assigned anew is that law's update (the plan's float entry belongs to the old law).
    old = fast.law
    kept = old.integral.copy()  # type: ignore[attr-defined]
    fast.law = cl.ComputedTorqueIntegral(old.model)  # type: ignore[attr-defined]
    fast.step()
    assert old.integral.tobytes() == kept.tobytes()  # type: ignore[attr-defined]
    assert fast.law.last is not None  # type: ignore[attr-defined]
    for controller in (fast, slow):
        controller.network.disconnect()


def test_update_floats_takes_gains_and_rows_assigned_anew() -> None:
    q = COUPLED.base_plant.home_configuration()
    qd = np.array([0.1, -0.2, 0.01])
    reference = Reference(np.array([0.1, 0.1, 0.552]), np.array([0.01, 0.0, -0.02]), np.zeros(3))
    floats, arrays = cl.ComputedTorqueIntegral(COUPLED), cl.ComputedTorqueIntegral(COUPLED)
    assert _bits(floats.update_floats(q.tolist(), qd.tolist(), reference)) == arrays.update(0.0, q, qd, reference).tobytes()
    for law in (floats, arrays):
        law.kp = law.kp * 1.5
        law.ki = law.ki * 0.5
    assert _bits(floats.update_floats(q.tolist(), qd.tolist(), reference)) == arrays.update(0.0, q, qd, reference).tobytes()
    full = ((2e-3, -1e-4, 3e-5), (-1e-4, 1.5e-3, 2e-5), (3e-5, 2e-5, 4.0))
    floats._floats.reflected_rows = arrays._floats.reflected_rows = full  # type: ignore[union-attr]
    assert _bits(floats.update_floats(q.tolist(), qd.tolist(), reference)) == arrays.update(0.0, q, qd, reference).tobytes()
    _same_state(floats, arrays)
    assert floats.update_floats(q.tolist()[:2], qd.tolist(), reference) is None


@settings(max_examples=150, deadline=None)
@given(drawn=states, with_integral=st.booleans())
def test_the_array_kernel_is_the_tuple_kernel(drawn, with_integral: bool) -> None:  # type: ignore[no-untyped-def]
    q, qd, reference, integral, _ = _state(drawn)
    three = lambda a: tuple(float(v) for v in a)  # noqa: E731
    rows = cl.ComputedTorqueIntegral(COUPLED)._floats.reflected_rows  # type: ignore[union-attr]
    gains = (three(cl.SEED003_EQ98.kp), three(cl.SEED003_EQ98.kv), three(cl.SEED003_EQ98.ki))
    prm = COUPLED.base_plant._kernel_params
    status, det, *results = platform_kernels.rehab_task_law(
        prm, rows, *q.tolist(), *qd.tolist(), *map(three, reference), *gains, three(integral), with_integral
    )  # fmt: skip
    const = [*prm, *(v for row in rows for v in row), *(v for g in gains for v in g)]
    assert len(const) == platform_kernels.REHAB_TASK_LAW_CONSTANTS
    floats = (*q.tolist(), *qd.tolist(), *(v for a in reference for v in three(a)), *three(integral), with_integral)
    python = getattr(platform_kernels.rehab_task_law_into, "py_func", platform_kernels.rehab_task_law_into)
    for into, c, out in ((platform_kernels.rehab_task_law_into, np.array(const), np.full(16, -1.0)),
                         (python, const, [-1.0] * 16)):  # fmt: skip
        assert into(c, *floats, out) == status
        want = [det, *(v for r in results[:5] for v in r)] if status == 0 else [-1.0] * 16
        assert _bits(list(out)) == _bits(want)
    # the runner the law uses, compiled or not, returns the same
    run = COUPLED.base_plant.task_law_runner(rows, *gains, with_integral)
    done = run(*q.tolist(), *qd.tolist(), *(three(a) for a in reference), three(integral))
    if status == 0:
        assert done is not None and [_bits(v) for v in done] == [_bits(v) for v in results[:5]]
    else:
        assert done is None
