"""``RehabPlatform.gravity`` in one compiled call (:func:`plant.platform_kernels.rehab_gravity`) against its float path.

The gear-direction rule of ``hil.host.controller`` asks the host's model for ``g(q)`` every cycle. The one-call path
must give the bits of ``RehabPlatform._memoised_terms`` (the pose and the reduction at rest, one method after the
other), the compiled kernel those of its Python source, the memo must still serve when it holds this ``q``, and a
failed check must raise what the float path raises.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import platform_kernels
from plant.base import SingularityError, WorkspaceError
from plant.rehab_platform import RehabPlatform

from ..plant.test_platform_terms import PURE_KERNELS, _bits, _pure_namespace
from .test_fast_paths import PLATFORM, _state, states

PURE = _pure_namespace(
    platform_kernels, {n: PURE_KERNELS[n] for n in ("rehab_direct", "rehab_pose", "rehab_reduce")}
)


class _FloatPath(RehabPlatform):
    """The platform with an overridden float method: ``gravity`` takes :meth:`_memoised_terms` (the float path)."""

    def _pose_floats(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        return super()._pose_floats(*args, **kwargs)


FLOAT_PATH = _FloatPath(PLATFORM.params)


@settings(max_examples=200, deadline=None)
@given(drawn=states)
def test_gravity_in_one_call_is_its_float_path(drawn) -> None:  # type: ignore[no-untyped-def]
    q = _state(drawn)[0]
    assert PLATFORM._gravity_kernel and not FLOAT_PATH._gravity_kernel
    PLATFORM._memo = FLOAT_PATH._memo = None
    fast, slow = PLATFORM.gravity(q), FLOAT_PATH.gravity(q)
    assert fast.tobytes() == slow.tobytes()
    assert PLATFORM._memo is None  # the one call leaves the memo as it was
    assert fast.tobytes() == np.array(RehabPlatform(PLATFORM.params)._memoised_terms(q, None)[2]).tobytes()


@settings(max_examples=150, deadline=None)
@given(drawn=states)
def test_the_gravity_kernel_compiled_equals_its_python(drawn) -> None:  # type: ignore[no-untyped-def]
    q = _state(drawn)[0]
    args = (PLATFORM._kernel_params, *q.tolist())
    assert _bits(platform_kernels.rehab_gravity(*args)) == _bits(PURE["rehab_gravity"](*args))


def test_gravity_takes_the_memo_when_it_holds_this_q() -> None:
    platform = RehabPlatform(PLATFORM.params)
    q = np.array([0.3, 0.25, 0.01])
    platform.dynamics_terms(q, np.array([0.5, -0.2, 0.1]))
    planted = (1.0, 2.0, 3.0)
    key, qd_key, (mass, cor, _, jac, x) = platform._memo
    platform._memo = (key, qd_key, (mass, cor, planted, jac, x))
    assert platform.gravity(q).tolist() == list(planted)  # the memo's value, not a new evaluation
    assert platform.gravity(q + 1e-3).tolist() != list(planted)  # another q: evaluated


@pytest.mark.parametrize("q", [(0.3, 0.25, 10.0), (0.3, 0.25, 0.0), (3.0, -2.9, 0.0), (1.5, 1.5, 0.0)])
def test_a_failed_check_raises_what_the_float_path_raises(q) -> None:  # type: ignore[no-untyped-def]
    qv = np.array(q)
    try:
        expected = FLOAT_PATH.gravity(qv)
    except (WorkspaceError, SingularityError) as exc:
        with pytest.raises(type(exc)) as raised:
            PLATFORM.gravity(qv)
        assert str(raised.value) == str(exc)
    else:
        assert PLATFORM.gravity(qv).tobytes() == expected.tobytes()


def test_some_of_those_configurations_fail() -> None:
    with pytest.raises(WorkspaceError):
        PLATFORM.gravity(np.array([0.3, 0.25, 10.0]))



def test_the_gravity_kernel_is_called_when_the_platform_is_built(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[float, ...]] = []
    kernel = platform_kernels.rehab_gravity

    def recording(prm, *q):  # type: ignore[no-untyped-def]
        calls.append(q)
        return kernel(prm, *q)

    monkeypatch.setattr(platform_kernels, "rehab_gravity", recording)
    platform = RehabPlatform(PLATFORM.params)
    assert calls == [(0.0, 0.0, 0.0)]  # at construction
    assert _FloatPath(PLATFORM.params) is not None and len(calls) == 1  # not for the float path
    platform.gravity(np.array([0.3, 0.25, 0.01]))
    assert len(calls) == 2
