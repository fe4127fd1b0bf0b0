"""The plant kernels (plant/kernels.py): compiled and pure-Python give the same bits, and the float methods' errors.

Three references for one computation:

- the compiled kernel (numba; in-process unless the suite runs with ``EPOS_HIL_NO_JIT=1``);
- its pure-Python source, rebuilt here with every kernel it calls also pure (:func:`_pure`): what runs when
  ``EPOS_HIL_NO_JIT`` is set;
- the float path the kernels replace in the co-simulation (the plants' ``mass_and_bias_floats``,
  ``Coupling.joint_torques_floats``), here per kernel and in tests/unit/hil/test_cosim_compiled_step.py for
  whole steps. (The plants' float methods now call the kernels, so their comparison with the code from
  before the change was made once, by the bench's digests and 18 000 states per plant: docs/cosim.md.)

Bits are compared as bytes (``-0.0`` differs from ``0.0``; a NaN equals itself).
"""

from __future__ import annotations

import dataclasses
import math
import os
import struct
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from plant import _jit, kernels
from plant.base import SingularityError, WorkspaceError
from plant.delta_robot import DeltaParameters, DeltaRobot, three_sphere_intersection
from plant.rehab_platform import make_plant
from plant.transmission import Coupling, GearTransmission, LinearTransmission

ROOT = Path(__file__).resolve().parents[3]
PLANT = make_plant()
PRM = PLANT._kernel_params
COUPLING = Coupling(
    [
        GearTransmission(43.0, 0.72, name="theta_1"),
        GearTransmission(43.0, 0.72, sign=-1, name="theta_2"),
        LinearTransmission(0.12, 0.72, ratio=43.0, name="x_star"),
    ]
)
CPL = kernels.coupled_parameters(COUPLING._float_maps, (0.57, 0.61, 82.0), (0.0011, 0.0009, 0.21), True)


def _pure(module: types.ModuleType) -> dict[str, Any]:
    """The module's namespace with every kernel replaced by its Python function, calling the others' likewise."""
    namespace = dict(vars(module))
    for name, obj in vars(module).items():
        py_func = getattr(obj, "py_func", None)
        if py_func is not None:
            namespace[name] = types.FunctionType(py_func.__code__, namespace, name, py_func.__defaults__)
    return namespace


PURE = _pure(kernels)


def _bits(value: object) -> bytes:
    """The bytes of every float (and int) in a nested tuple, in order."""
    if isinstance(value, tuple | list):
        return b"".join(_bits(v) for v in value)
    if isinstance(value, bool | int):
        return struct.pack("<q", value)
    return struct.pack("<d", value)


def _same(name: str, *args: object) -> tuple[Any, Any]:
    compiled = getattr(kernels, name)(*args)
    pure = PURE[name](*args)
    assert _bits(compiled) == _bits(pure), (name, args, compiled, pure)
    return compiled, pure


# -- hypothesis strategies -----------------------------------------------------------------------------------

_BOX = PLANT.params.workspace_box_m
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
rates = st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0), st.floats(-0.6, 0.6))
torques = st.tuples(*(st.floats(-0.3, 0.3) | st.just(0.0) for _ in range(3)))
poses = st.tuples(*(st.floats(lo, hi) for lo, hi in _BOX))


def _joints(pose: tuple[float, float, float], plant: object = PLANT) -> tuple[float, float, float]:
    try:
        return tuple(plant.inverse_kinematics(np.array(pose)).tolist())  # type: ignore[attr-defined,no-any-return]
    except (WorkspaceError, SingularityError):
        assume(False)
        raise


# seed 000's Delta as bench/lockstep_cosim.py couples it (Table IV, the motor's rotor reflected separately)
DELTA = DeltaRobot(dataclasses.replace(DeltaParameters.table_iv(), i_m_kg_m2=0.0))
DELTA_PRM = DELTA._kernel_params
delta_points = st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-1.9, -1.3))


# -- the switch -------------------------------------------------------------------------------------------------


def test_kernel_follows_the_environment_variable() -> None:
    # The variable is read at import, so each setting is looked at in a fresh interpreter.
    script = "import plant._jit as j, plant.kernels as k; print(int(j.JIT_ENABLED), int(hasattr(k.joint_effort, 'py_func')))"
    seen = {}
    for value in ("1", "yes", "0", ""):
        env = {**os.environ, _jit.NO_JIT_VARIABLE: value}
        out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
        seen[value] = out.stdout.split()
    assert seen["1"] == seen["yes"] == ["0", "0"]  # off: the function itself
    assert seen["0"] == seen[""] == ["1", "1"]  # on: a numba dispatcher
    assert _jit.JIT_ENABLED == (not _jit.JIT_DISABLED_BY_ENVIRONMENT)


def test_kernels_are_compiled_when_the_jit_is_on() -> None:
    assert hasattr(kernels.rehab_midpoint_step, "py_func") == _jit.JIT_ENABLED
    assert hasattr(kernels.coupled_solve3, "py_func") == _jit.JIT_ENABLED


# -- compiled == pure Python, kernel by kernel -----------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(pose=poses, qd=rates, u=torques, steps=st.sampled_from([1, 2, 5]))
def test_rehab_step_compiled_equals_pure_python_in_the_workspace(
    pose: tuple[float, float, float], qd: tuple[float, float, float], u: tuple[float, float, float], steps: int
) -> None:
    x = _joints(pose) + qd
    status, x_new, tau = _same("rehab_midpoint_step", PRM, CPL, x, u, steps * 1e-4)[0]
    assert status == kernels.OK and x_new != x
    _same("rehab_mass_and_bias", PRM, *x)
    for pose_at in (x, x_new):
        _, yp, zp, _, _ = _same("rehab_direct", PRM, *pose_at[:3])[0]
        _, _, k = _same("rehab_pose", PRM, *pose_at[:3], yp, zp)[0]
        _same("rehab_reduce", PRM, pose_at[2], k, *pose_at[3:])


@settings(max_examples=300, deadline=None)
@given(
    q=st.tuples(st.floats(-7.0, 7.0), st.floats(-7.0, 7.0), st.floats(-0.8, 0.8)),
    qd=st.tuples(finite, finite, finite),
    u=st.tuples(finite, finite, finite),
)
def test_rehab_step_compiled_equals_pure_python_anywhere(
    q: tuple[float, float, float], qd: tuple[float, float, float], u: tuple[float, float, float]
) -> None:
    # Outside the workspace too: the same status (the same failing check) and the same values.
    _same("rehab_midpoint_step", PRM, CPL, q + qd, u, 1e-4)
    _same("rehab_mass_and_bias", PRM, *q, *qd)


@settings(max_examples=300, deadline=None)
@given(
    tau_m=st.floats(-10.0, 10.0) | st.sampled_from([0.0, -0.0, 5e-324, -5e-324]),
    v=st.floats(-10.0, 10.0) | st.sampled_from([0.0, -0.0, 5e-324, -5e-324]),
    joint=st.integers(0, 2),
)
def test_joint_effort_equals_the_couplings_float_map(tau_m: float, v: float, joint: int) -> None:
    args = CPL[4 * joint : 4 * joint + 4] + (tau_m, v)
    compiled, _ = _same("joint_effort", *args)
    torques_in, speeds = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    torques_in[joint], speeds[joint] = tau_m, v
    assert _bits(compiled) == _bits(COUPLING.joint_torques_floats(torques_in, speeds)[joint])


def test_coupled_solve3_solves_and_rejects_a_matrix_that_is_not_positive_definite() -> None:
    rng = np.random.default_rng(7)
    a = rng.normal(size=(3, 3))
    m = a @ a.T + np.eye(3)
    j, r = np.array([0.5, 0.25, 2.0]), rng.normal(size=3)
    status, x = _same("coupled_solve3", m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2], *j, *r)[0]
    assert status == kernels.OK
    np.testing.assert_allclose(x, np.linalg.solve(m + np.diag(j), r), rtol=1e-12)  # rounding of a 3 x 3 solve
    for bad in ((-1.0, 0.0, 0.0, 1.0, 0.0, 1.0), (1.0, 2.0, 0.0, 1.0, 0.0, 1.0), (math.nan, 0.0, 0.0, 1.0, 0.0, 1.0)):
        assert _same("coupled_solve3", *bad, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0)[0][0] == kernels.COUPLED_NOT_POSITIVE_DEFINITE


def test_coupled_parameters_layout() -> None:
    assert len(CPL) == 19
    assert CPL[:4] == (1.0, 43.0, 1.0, 0.72) and CPL[4:8] == (1.0, -43.0, -1.0, 0.72)
    assert CPL[8] == 0.0 and CPL[9] == COUPLING.transmissions[2].lead_m_per_rad
    assert CPL[12:] == (0.57, 0.61, 82.0, 1.0, 0.0011, 0.0009, 0.21)


def test_a_step_leaving_the_workspace_is_a_status_not_an_exception() -> None:
    x = tuple(PLANT.home_configuration().tolist()) + (0.0, 0.0, 2e4)  # x* passes l_2 at the midpoint
    status, x_new, _ = _same("rehab_midpoint_step", PRM, CPL, x, (0.0, 0.0, 0.0), 1e-4)[0]
    assert status == kernels.REHAB_X_BEYOND_RODS and x_new == x


# -- the platform's float methods are the kernels, and raise as before ----------------------------------------


@settings(max_examples=100, deadline=None)
@given(pose=poses, qd=rates)
def test_mass_and_bias_floats_is_the_kernel(pose: tuple[float, float, float], qd: tuple[float, float, float]) -> None:
    q = _joints(pose)
    mass, bias = PLANT.mass_and_bias_floats(q, qd)
    status, m, b = PURE["rehab_mass_and_bias"](PRM, *q, *qd)
    assert status == kernels.OK
    assert _bits(mass) == _bits(((m[0], m[1], m[2]), (m[1], m[3], m[4]), (m[2], m[4], m[5]))) and _bits(bias) == _bits(b)


@pytest.mark.parametrize(
    ("q", "error", "message"),
    [
        ((0.0, 0.0, 0.75), WorkspaceError, r"\|x\*\| = 0.75 m must be < l_2 = 0.7 m \(eq. 10\)"),
        ((-2.81, -0.33, 0.69), WorkspaceError, r"put the arms' tips 0.86\d+ m apart, more than the rods reach"),
        ((1.0, 2.0, 0.0), WorkspaceError, r"y_p = -0.570318 m is beyond the parallelogram's reach"),
        ((math.pi / 3, 2 * math.pi / 3, 0.6999999), SingularityError, r"tilts the rods to cos\(phi\) = 0.000535"),
    ],
)
def test_mass_and_bias_floats_raises_the_checks_exception(q: tuple[float, ...], error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        PLANT.mass_and_bias_floats(q, (0.0, 0.0, 0.0))
    status = kernels.rehab_mass_and_bias(PRM, *q, 0.0, 0.0, 0.0)[0]
    assert status != kernels.OK


def test_the_numpy_methods_keep_their_errors() -> None:
    with pytest.raises(WorkspaceError, match="beyond the parallelogram's reach"):
        PLANT.inverse_kinematics(np.array([0.0, 0.46, 0.6]))
    with pytest.raises(WorkspaceError, match=r"must be < l_2"):
        PLANT.forward_kinematics(np.array([0.0, 0.0, 0.71]))


def test_dynamics_terms_rows_of_b_are_built_from_the_kernel() -> None:
    q = PLANT.home_configuration()
    qd = (0.3, -0.2, 0.1)
    terms = PLANT.dynamics_terms(q, np.array(qd))
    pose = PLANT._pose_floats(*q.tolist())
    assert len(pose.kernel) == 21
    b = np.array(PLANT._reduce_actuated_floats(pose, *qd, rows=True)[3])
    assert b.shape == (14, 3)
    np.testing.assert_array_equal(b[:3], terms.jacobian)  # rows x_p, y_p, z_p of B are J


# -- seed 000's Delta -----------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(point=delta_points, qd=st.tuples(*(st.floats(-4.0, 4.0) for _ in range(3))), u=torques)
def test_delta_step_compiled_equals_pure_python_in_the_workspace(
    point: tuple[float, float, float], qd: tuple[float, float, float], u: tuple[float, float, float]
) -> None:
    x = _joints(point, DELTA) + qd
    status, x_new, _ = _same("delta_midpoint_step", DELTA_PRM, CPL, x, u, 1e-4)[0]
    assert status == kernels.OK and x_new != x
    _same("delta_mass_and_bias", DELTA_PRM, *x)
    jacobian = _same("delta_jacobian", DELTA_PRM, *x[:3])[0]
    jac_dot = _same("delta_jacobian_dot", jacobian[3], jacobian[4], jacobian[6], jacobian[7], jacobian[8], qd)[0]
    _same("delta_terms", DELTA_PRM, *x[:3], qd, jacobian[3], jac_dot)


@settings(max_examples=300, deadline=None)
@given(
    q=st.tuples(*(st.floats(-3.5, 3.5) for _ in range(3))),
    qd=st.tuples(finite, finite, finite),
    u=st.tuples(finite, finite, finite),
)
def test_delta_step_compiled_equals_pure_python_anywhere(
    q: tuple[float, float, float], qd: tuple[float, float, float], u: tuple[float, float, float]
) -> None:
    _same("delta_midpoint_step", DELTA_PRM, CPL, q + qd, u, 1e-4)
    _same("delta_mass_and_bias", DELTA_PRM, *q, *qd)


@settings(max_examples=100, deadline=None)
@given(point=delta_points, qd=st.tuples(*(st.floats(-4.0, 4.0) for _ in range(3))))
def test_delta_mass_and_bias_floats_is_the_kernel(point: tuple[float, float, float], qd: tuple[float, float, float]) -> None:
    q = _joints(point, DELTA)
    mass, bias = DELTA.mass_and_bias_floats(q, qd)
    status, m, b = PURE["delta_mass_and_bias"](DELTA_PRM, *q, *qd)
    assert status == kernels.OK
    assert _bits(mass) == _bits(((m[0], m[1], m[2]), (m[1], m[3], m[4]), (m[2], m[4], m[5]))) and _bits(bias) == _bits(b)
    terms = DELTA.dynamics_terms(np.array(q), np.array(qd))  # the numpy path, through the memo
    assert _bits(mass) == _bits(tuple(map(tuple, terms[0].tolist())))


def test_delta_errors_keep_their_messages() -> None:
    with pytest.raises(SingularityError, match=r"the sphere centres are collinear: \[\(0.0, 0.0, 0.0\), \(1.0, 1.0, 1.0\)"):
        three_sphere_intersection([[0, 0, 0], [1, 1, 1], [2, 2, 2]], 0.5)
    with pytest.raises(WorkspaceError, match=r"do not meet \(discriminant -1.000e\+00 m\^2 < 0\)"):
        three_sphere_intersection([[0, 0, 0], [1, 0, 0], [0, 0, 1]], 0.5)
    apart = kernels.delta_sphere3((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.5, 1e-12)
    assert apart[0] == kernels.DELTA_SPHERES_APART
    far = (3.0, 0.0, 0.0)  # the arms cannot be assembled
    with pytest.raises(WorkspaceError, match="cannot be assembled"):
        DELTA.mass_and_bias_floats(far, (0.0, 0.0, 0.0))
    assert kernels.delta_mass_and_bias(DELTA_PRM, *far, 0.0, 0.0, 0.0)[0] == kernels.DELTA_SPHERES_APART
