"""The task-space laws' one-pass law on the platform (``RehabPlatform.task_law_floats``) against their float path.

With the rotors' inertia to add (``hil.cosim.CoupledPlant`` on ``RehabPlatform``), a task-space law computes the
plant's terms and its own arithmetic in one compiled call, :func:`plant.platform_kernels.rehab_task_law`. It must
give the bits of the same law computing ``RehabPlatform.task_terms_floats`` and then
:func:`plant.platform_kernels.task_space_effort`'s Python function (the float path of every other model); the
compiled kernels must give those of their Python source; a failed check must raise what the float path raises.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.host import control_laws as cl
from hil.host.trajectories import Reference
from plant import platform_kernels
from plant.base import SingularityError, WorkspaceError

from ..plant.test_platform_terms import PURE_KERNELS, _bits, _pure_namespace
from .test_fast_paths import COUPLED, FRICTION, PLATFORM, _state, states

PURE = _pure_namespace(
    platform_kernels, {n: PURE_KERNELS[n] for n in ("rehab_direct", "rehab_pose", "rehab_reduce")}
)


def _pair(law_type, *args, **kwargs):  # type: ignore[no-untyped-def]
    """The law with its one-pass law, and a twin without it (the float path through the terms)."""
    one, two = law_type(COUPLED, *args, **kwargs), law_type(COUPLED, *args, **kwargs)
    assert one._floats.law_pass is not None
    two._floats.law_pass = None
    return one, two


def _same(one, two) -> None:  # type: ignore[no-untyped-def]
    a, b = one.last, two.last
    for name in ("position", "velocity", "error", "force"):
        assert _bits(getattr(a, name)) == _bits(getattr(b, name)), name


# A full matrix in place of the rotors' diagonal, so that every entry's sum counts.
FULL = ((2e-3, -1e-4, 3e-5), (-1e-4, 1.5e-3, 2e-5), (3e-5, 2e-5, 4.0))


@settings(max_examples=150, deadline=None)
@given(drawn=states, gains=st.sampled_from([cl.SEED003_EQ96, cl.SEED003_EQ98, cl.SEED003_EQ99]), full=st.booleans())
def test_the_computed_torques_one_pass_law_is_its_float_path(drawn, gains: cl.CtGains, full: bool) -> None:  # type: ignore[no-untyped-def]
    q, qd, reference, integral, friction = _state(drawn)
    one, two = _pair(cl.ComputedTorqueIntegral, gains, friction=friction)
    if full:
        one._floats.reflected_rows, two._floats._reflected = FULL, [list(row) for row in FULL]
    one.integral, two.integral = integral.copy(), integral.copy()
    for _ in range(2):  # the integral the first update leaves is the second's
        assert one.update(0.0, q, qd, reference).tobytes() == two.update(0.0, q, qd, reference).tobytes()
        _same(one, two)
        assert one.integral.tobytes() == two.integral.tobytes()


@settings(max_examples=100, deadline=None)
@given(drawn=states)
def test_the_impedance_laws_one_pass_law_is_its_float_path(drawn) -> None:  # type: ignore[no-untyped-def]
    q, qd, reference, _, friction = _state(drawn)
    one, two = _pair(cl.ImpedanceControl, cl.SEED003_IMPEDANCE, friction=friction)
    assert one.update(0.0, q, qd, reference).tobytes() == two.update(0.0, q, qd, reference).tobytes()
    _same(one, two)


@settings(max_examples=150, deadline=None)
@given(drawn=states, with_integral=st.booleans())
def test_the_law_kernels_compiled_equal_their_python(drawn, with_integral: bool) -> None:  # type: ignore[no-untyped-def]
    q, qd, reference, integral, _ = _state(drawn)
    floats = cl.ComputedTorqueIntegral(COUPLED)._floats
    three = lambda a: tuple(float(v) for v in a)  # noqa: E731
    gains = (three(cl.SEED003_EQ98.kp), three(cl.SEED003_EQ98.kv), three(cl.SEED003_EQ98.ki))
    args = (PLATFORM._kernel_params, floats.reflected_rows, *q.tolist(), *qd.tolist(), *map(three, reference),
            *gains, three(integral), with_integral)  # fmt: skip
    assert _bits(platform_kernels.rehab_task_law(*args)) == _bits(PURE["rehab_task_law"](*args))
    terms = PLATFORM.task_terms_floats(q, qd)
    effort_args = (*terms, *qd.tolist(), *map(three, reference), *gains, three(integral), with_integral)
    assert _bits(platform_kernels.task_space_effort(*effort_args)) == _bits(PURE["task_space_effort"](*effort_args))


def test_a_failed_check_raises_what_the_float_path_raises() -> None:
    reference = Reference(np.array([0.1, 0.1, 0.55]), np.zeros(3), np.zeros(3))
    one, two = _pair(cl.ComputedTorqueIntegral)
    far = np.array([7.0, -7.0, 3.0])  # no pose there
    errors = []
    for law in (one, two):
        with pytest.raises((WorkspaceError, SingularityError, ValueError)) as info:
            law.update(0.0, far, np.zeros(3), reference)
        errors.append((type(info.value), str(info.value)))
    assert errors[0] == errors[1]


def test_a_singular_task_jacobian_is_a_status() -> None:
    singular = ((1.0, 2.0, 3.0), (2.0, 4.0, 6.0), (0.0, 0.0, 1.0))
    z = (0.0, 0.0, 0.0)
    status, det, *_ = platform_kernels.task_space_effort(singular, z, singular, z, z, 0.0, 0.0, 0.0, z, z, z, z, z, z, z, True)
    assert status == 1 and det == 0.0
