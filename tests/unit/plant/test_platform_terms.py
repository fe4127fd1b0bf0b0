"""``RehabPlatform.task_terms_floats`` (one pass for a task-space law) against the separate methods, bit for bit.

- ``task_terms_floats(q, qd)`` is ``dynamics_terms(q, qd)`` (``M``, ``c + g``, ``J``, ``X``) and
  ``jacobian_dot(q, qd)`` times ``qd``, to the bit, and leaves the same memo;
- ``jacobian_dot`` is the computation it has always been (written out below as it was: nested arrays,
  ``np.diag``, the same LAPACK solves and products), to the bit and with the same memory layout;
- :func:`plant.platform_kernels.rehab_task_terms` compiled gives the bits of its pure-Python source (the code
  that runs under ``EPOS_HIL_NO_JIT=1``), and the hash of the kernels it compiles in is current;
- its library calls compiled (scipy's LAPACK ``dgesv`` and numpy's BLAS called directly) give the bits of
  the numpy and scipy calls they stand for, on seeded random matrices of mixed magnitudes and signed zeros;
- a configuration that fails a check raises what ``dynamics_terms`` raises.

Bits are compared as bytes (``-0.0`` differs from ``0.0``).
"""

from __future__ import annotations

import hashlib
import math
import struct
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from plant import _jit, kernels, platform_kernels
from plant.base import SingularityError, WorkspaceError
from plant.rehab_platform import RehabPlatform, _solve, make_plant

ROOT = Path(__file__).resolve().parents[3]
PLANT = make_plant()
BOX = PLANT.params.workspace_box_m


def _bits(value: object) -> bytes:
    if isinstance(value, tuple | list):
        return b"".join(_bits(v) for v in value)
    if isinstance(value, np.ndarray):
        return _bits(value.tolist())
    if isinstance(value, bool | int):
        return struct.pack("<q", value)
    return struct.pack("<d", value)


def _jacobian_dot_as_it_was(plant: RehabPlatform, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``RehabPlatform.jacobian_dot`` as written before the one-pass evaluation, step for step."""
    pose = plant._pose(q)
    jx = np.array([pose.v1, pose.v2, (1.0, 0.0, 0.0)])
    l1 = plant.params.l1_m
    jt = np.diag([l1 * (pose.big_y1 * pose.s1 - pose.big_z * pose.c1), l1 * (pose.big_y2 * pose.s2 - pose.big_z * pose.c2), -1.0])
    jac = -_solve(jx, jt, "J_x")
    xd, yd, zd = jac @ qd
    t1d, t2d = float(qd[0]), float(qd[1])
    jx_dot = np.array(
        [
            (xd, yd + l1 * pose.s1 * t1d, zd - l1 * pose.c1 * t1d),
            (xd, yd + l1 * pose.s2 * t2d, zd - l1 * pose.c2 * t2d),
            (0.0, 0.0, 0.0),
        ]
    )
    jt_dot = np.diag(
        [
            l1 * (yd * pose.s1 + (pose.big_y1 * pose.c1 + pose.big_z * pose.s1) * t1d - zd * pose.c1),
            l1 * (yd * pose.s2 + (pose.big_y2 * pose.c2 + pose.big_z * pose.s2) * t2d - zd * pose.c2),
            0.0,
        ]
    )
    return -_solve(jx, jx_dot @ jac + jt_dot, "J_x")


def _states(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p = np.array([rng.uniform(lo - 0.02, hi + 0.02) for lo, hi in BOX])
        try:
            q = PLANT.inverse_kinematics(p)
        except (WorkspaceError, SingularityError):
            continue
        qd = rng.uniform(-3.0, 3.0, 3) * (rng.random(3) > 0.25)  # some rates exactly zero
        if len(out) % 7 == 0:
            qd[rng.integers(3)] = -0.0
        out.append((q, qd))
    return out


STATES = _states(300, 20261213)


@pytest.mark.parametrize(("q", "qd"), STATES[:40])
def test_jacobian_dot_is_the_computation_it_was(q: np.ndarray, qd: np.ndarray) -> None:
    new, old = PLANT.jacobian_dot(q, qd), _jacobian_dot_as_it_was(PLANT, q, qd)
    assert new.tobytes(order="A") == old.tobytes(order="A")
    assert (new.flags.c_contiguous, new.flags.f_contiguous) == (old.flags.c_contiguous, old.flags.f_contiguous)


def test_the_one_pass_jd_qd_is_the_computation_it_was_over_the_workspace() -> None:
    # The compiled library calls against the numpy path as it was, on states beyond the 300 above (rates up to
    # 10 rad/s, some exactly zero or -0.0), each J_dot row times qd summed left to right.
    for q, qd in _states(2000, 20261214):
        qd = qd * 10.0 / 3.0
        rows = _jacobian_dot_as_it_was(PLANT, q, qd).tolist()
        v = qd.tolist()
        expected = [r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in rows]
        assert _bits(make_plant().task_terms_floats(q, qd)[4]) == _bits(expected), (q, qd)


def test_task_terms_floats_are_the_separate_methods_bit_for_bit() -> None:
    for q, qd in STATES:
        separate = make_plant()
        terms = separate.dynamics_terms(q, qd)
        rows = separate.jacobian_dot(q, qd).tolist()
        v = qd.tolist()
        expected = (
            terms.mass.tolist(),
            [c + g for c, g in zip(terms.coriolis.tolist(), terms.gravity.tolist())],
            terms.jacobian.tolist(),
            terms.platform_m.tolist(),
            [r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in rows],
        )
        one = make_plant()
        got = one.task_terms_floats(q, qd)
        assert all(isinstance(x, float) for part in got for x in (part if isinstance(part[0], float) else sum(part, ())))
        assert _bits(got) == _bits(expected), (q, qd)
        assert one._memo is not None and separate._memo is not None
        assert one._memo[:2] == separate._memo[:2] and _bits(one._memo[2]) == _bits(separate._memo[2])


def test_the_memo_it_leaves_serves_the_next_calls() -> None:
    q, qd = STATES[3]
    plant = make_plant()
    plant.task_terms_floats(q, qd)
    fresh = make_plant()
    assert plant.mass_matrix(q).tobytes() == fresh.mass_matrix(q).tobytes()
    assert plant.gravity(q).tobytes() == fresh.gravity(q).tobytes()
    assert plant.coriolis(q, qd).tobytes() == fresh.coriolis(q, qd).tobytes()


@pytest.mark.parametrize(
    "q",
    [
        (0.0, 0.0, 0.75),  # |x*| beyond the rods
        (-2.81, -0.33, 0.69),  # the arms' tips too far apart
        (1.0, 2.0, 0.0),  # y_p beyond the parallelogram
        (math.pi / 3, 2 * math.pi / 3, 0.6999999),  # the rods tilted to the margin
        (math.nan, 2.8, 0.0),  # not finite
    ],
)
def test_a_failed_check_raises_what_dynamics_terms_raises(q: tuple[float, ...]) -> None:
    qv, qd = np.array(q), np.array([0.1, 0.2, 0.0])
    with pytest.raises((ValueError, WorkspaceError, SingularityError)) as expected:
        make_plant().dynamics_terms(qv, qd)
    with pytest.raises(type(expected.value)) as got:
        make_plant().task_terms_floats(qv, qd)
    assert str(got.value) == str(expected.value)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match="qd must have shape"):
        PLANT.task_terms_floats(STATES[0][0], np.zeros(2))


_Q0 = tuple(STATES[5][0].tolist())


@pytest.mark.parametrize(
    ("q", "qd"),
    [
        (np.array(_Q0), np.array([0.1, math.inf, 0.0])),  # qd not finite
        (np.array(_Q0), np.array([math.nan, 0.0, 0.0])),
        (np.array([math.nan, 0.0, 0.0]), np.zeros(2)),  # q's error is raised first
        (np.zeros(2), np.array([math.nan, 0.0, 0.0])),
        (np.array(_Q0), np.array([1e308, 1e308, 0.0])),  # finite values whose sum overflows: accepted
        (list(_Q0), [0.1, -0.2, 0.05]),  # not arrays
        (np.array(_Q0, dtype=np.float32), np.array([0.1, -0.2, 0.05])),
        (np.array(_Q0 + (0.0,))[:3], np.array([1, 0, 0])),  # a view, and integers
        (np.array(_Q0)[None, :], np.zeros(3)),
    ],
)
def test_the_inputs_are_checked_as_dynamics_terms_checks_them(q: Any, qd: Any) -> None:
    # task_terms_floats takes the arrays a host passes without _vector's second tolist; the others go through it.
    expected: Any
    try:
        expected = make_plant().dynamics_terms(q, qd)
    except (ValueError, WorkspaceError, SingularityError) as exc:
        expected = exc
    if isinstance(expected, Exception):
        with pytest.raises(type(expected)) as got:
            make_plant().task_terms_floats(q, qd)
        assert str(got.value) == str(expected)
    else:
        mass, bias, jac, platform, _ = make_plant().task_terms_floats(q, qd)
        assert _bits((mass, jac, platform)) == _bits((expected.mass, expected.jacobian, expected.platform_m))
        assert _bits(bias) == _bits(expected.coriolis + expected.gravity)


# -- the kernel -------------------------------------------------------------------------------------------


def _pure_namespace(module: types.ModuleType, imported: dict[str, Any] | None = None) -> dict[str, Any]:
    """The module's namespace with every kernel replaced by its Python function, calling the others likewise."""
    namespace = dict(vars(module))
    for name, obj in vars(module).items():
        if imported is not None and name in imported:
            namespace[name] = imported[name]
            continue
        py_func = getattr(obj, "py_func", None)
        if py_func is not None:
            namespace[name] = types.FunctionType(py_func.__code__, namespace, name, py_func.__defaults__)
    return namespace


PURE_KERNELS = _pure_namespace(kernels)
PURE = _pure_namespace(platform_kernels, {n: PURE_KERNELS[n] for n in ("rehab_direct", "rehab_pose", "rehab_reduce")})[
    "rehab_task_terms"
]


@settings(max_examples=200, deadline=None)
@given(
    pose=st.tuples(*(st.floats(lo - 0.05, hi + 0.05) for lo, hi in BOX)),
    rates=st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0), st.floats(-0.6, 0.6)),
)
def test_the_kernel_compiled_equals_its_python(pose: tuple[float, float, float], rates: tuple[float, float, float]) -> None:
    try:
        q = tuple(PLANT.inverse_kinematics(np.array(pose)).tolist())
    except (WorkspaceError, SingularityError):
        assume(False)
        raise
    args = (PLANT._kernel_params, *q, *rates)
    assert _bits(platform_kernels.rehab_task_terms(*args)) == _bits(PURE(*args))


@settings(max_examples=100, deadline=None)
@given(q=st.tuples(st.floats(-7.0, 7.0), st.floats(-7.0, 7.0), st.floats(-1.0, 1.0)))
def test_the_kernel_reports_failures_as_status_codes(q: tuple[float, float, float]) -> None:
    args = (PLANT._kernel_params, *q, 0.1, -0.2, 0.05)
    compiled = platform_kernels.rehab_task_terms(*args)
    assert _bits(compiled) == _bits(PURE(*args))
    assert compiled[0] == kernels.rehab_mass_and_bias(*args)[0]


def test_the_recorded_hash_of_the_plant_kernels_is_current() -> None:
    # numba caches plant/platform_kernels.py's function by that file alone; it has plant/kernels.py compiled in.
    digest = hashlib.sha256((ROOT / "plant" / "kernels.py").read_bytes()).hexdigest()
    assert platform_kernels.PLANT_KERNELS_SHA256 == digest, (
        "plant/kernels.py changed: set plant.platform_kernels.PLANT_KERNELS_SHA256 to its new sha256 "
        f"({digest}), which also makes numba recompile the platform's task-space kernel"
    )


# -- the library calls ----------------------------------------------------------------------------------------


def test_the_kernel_is_compiled_where_the_jit_is_on() -> None:
    # numpy's BLAS is found in the wheels' builds; elsewhere the kernel would silently run as Python.
    assert platform_kernels.COMPILED == _jit.JIT_ENABLED
    assert hasattr(platform_kernels.rehab_task_terms, "py_func") == platform_kernels.COMPILED


def _matrices(n: int, seed: int) -> list[tuple[float, ...]]:
    """Nine floats each: mixed signs and magnitudes (1e-6 to 1e6), some entries 0.0 or -0.0."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        m = rng.standard_normal(9) * np.exp(rng.uniform(-14.0, 14.0, 9))
        m[rng.random(9) < 0.15] = 0.0
        m[rng.random(9) < 0.05] = -0.0
        out.append(tuple(m.tolist()))
    return out


if platform_kernels.COMPILED:
    import numba

    _COMPILED_CALLS = {
        "lapack_solve3": numba.njit(lambda a, b: platform_kernels.lapack_solve3(a, b)),
        "numpy_matvec3": numba.njit(lambda a, v: platform_kernels.numpy_matvec3(a, v)),
        "numpy_matmul3": numba.njit(lambda a, b: platform_kernels.numpy_matmul3(a, b)),
    }


@pytest.mark.skipif(not platform_kernels.COMPILED, reason="the library calls run as Python (EPOS_HIL_NO_JIT)")
def test_the_compiled_library_calls_are_the_numpy_and_scipy_calls_bit_for_bit() -> None:
    a_s, b_s = _matrices(3000, 7), _matrices(3000, 8)
    for a, b in zip(a_s, b_s):
        v = b[:3]
        for name, args in (("lapack_solve3", (a, b)), ("numpy_matvec3", (a, v)), ("numpy_matmul3", (a, b))):
            expected = getattr(platform_kernels, name)(*args)
            assert _bits(_COMPILED_CALLS[name](*args)) == _bits(expected), (name, args)


def test_the_python_library_calls_are_what_jacobian_dot_calls() -> None:
    # Their layouts: LAPACK's solve of Fortran-ordered systems, numpy's products of the arrays jacobian_dot has.
    for a, b in zip(_matrices(200, 9), _matrices(200, 10)):
        fa, fb, cb = np.array(a).reshape((3, 3), order="F"), np.array(b).reshape((3, 3), order="F"), np.array(b).reshape(3, 3)
        info, x = platform_kernels.lapack_solve3(a, b)
        if info != 0:  # a zero column, say
            with pytest.raises(SingularityError):
                _solve(fa, fb, "a")
        else:
            assert _bits(x) == _bits(_solve(fa, fb, "a").ravel(order="F").tolist())
        assert _bits(platform_kernels.numpy_matvec3(a, b[:3])) == _bits((fa @ np.array(b[:3])).tolist())
        assert _bits(platform_kernels.numpy_matmul3(b, a)) == _bits((cb @ fa).ravel().tolist())


def test_a_singular_system_is_reported_by_lapacks_info() -> None:
    singular = (1.0, 2.0, 0.0, 2.0, 4.0, 0.0, 0.0, 0.0, 1.0)  # column 2 = 2 column 1
    rhs = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    info, _ = platform_kernels.lapack_solve3(singular, rhs)
    assert info == 2
    if platform_kernels.COMPILED:
        assert _COMPILED_CALLS["lapack_solve3"](singular, rhs)[0] == info
