"""Kernels of the host's model evaluations: what a task-space control law asks of a plant per sample.

A host running seed 003's task-space laws (``hil.host.control_laws``) evaluates its model of the platform
once per 1 ms cycle: ``M``, ``c + g``, ``J`` and ``X`` (``RehabPlatform.dynamics_terms``) and ``J_dot q_dot``
(``RehabPlatform.jacobian_dot``), all from one configuration. :func:`rehab_task_terms` gives all of it in one
call: the direct kinematics, the pose and the reduction of :mod:`plant.kernels` in a row (as
``plant.kernels.rehab_mass_and_bias`` chains them), then ``jacobian_dot``'s two LAPACK solves and two matrix
products on the same values. Like the kernels of :mod:`plant.kernels` it is a :func:`plant._jit.kernel`:
compiled by numba unless ``EPOS_HIL_NO_JIT`` is set, the pure-Python source otherwise, with the same bits (no
``fastmath``: no fused multiply-add, no reordered sums).

The solves and products are not written out as float arithmetic: their bits are those of the libraries that
``jacobian_dot`` has always called (LAPACK's ``dgesv`` through scipy, and numpy's ``@``, whose BLAS fuses
multiply-adds), so the kernel calls those same routines with the same arguments. :func:`lapack_solve3`,
:func:`numpy_matvec3` and :func:`numpy_matmul3` are those calls on flat tuples: in Python the numpy and scipy
calls themselves; compiled, the routines those calls reach (scipy's LAPACK ``dgesv``, through
``scipy.linalg.cython_lapack``, and the ``cblas_dgemv`` and ``cblas_dgemm`` of the BLAS numpy is linked
against, with the orders, transpositions and leading dimensions that numpy's matmul passes for these layouts).
``tests/unit/plant/test_platform_terms.py`` holds the compiled calls to numpy's and scipy's own on random
matrices, so a numpy that multiplies these arrays some other way fails there. Where that BLAS cannot be found
(a numpy built against another library), :func:`rehab_task_terms` stays Python (calling the compiled kernels of
:mod:`plant.kernels`), with the same bits.

numba caches a compiled function by its own file only, and the kernels of :mod:`plant.kernels` called from
here are compiled into these: a change of ``plant/kernels.py`` must be followed by a change of this file.
:data:`PLANT_KERNELS_SHA256` is that file's hash as last compiled against; a test fails when it is stale.

:func:`rehab_task_law` goes one step further for a host's task-space computed-torque law (``hil.host.control_laws``)
on the platform with its rotors: the terms, the rotors' inertia added to ``M``, then the law's own arithmetic
:func:`task_space_effort` (whose Python function is the law's float path on any other model), in one call.

:func:`rehab_task_law_into` is the same call with its constants in one array, the reference as floats and its results
written into an array: a compiled call costs a fraction for arrays and floats of what it costs for tuples.

:func:`rehab_gravity` is ``RehabPlatform.gravity`` in one call: the direct kinematics, the pose and the reduction
at rest (what a host's gear-direction rule asks of the model each cycle, ``hil.host.controller``).

Failures are the status codes of :mod:`plant.kernels`, :data:`REHAB_J_X_SINGULAR` and :data:`REHAB_TASK_SINGULAR_J`
(the caller re-runs its float methods, which raise).
"""

from __future__ import annotations

import ctypes
import math
import importlib
from typing import Any, Final

import numpy as np
from scipy.linalg import lapack

from plant._jit import JIT_ENABLED, kernel
from plant.kernels import OK, rehab_direct, rehab_pose, rehab_reduce

__all__ = [
    "COMPILED",
    "PLANT_KERNELS_SHA256",
    "REHAB_J_X_SINGULAR",
    "REHAB_TASK_LAW_CONSTANTS",
    "REHAB_TASK_LAW_RESULTS",
    "REHAB_TASK_SINGULAR_J",
    "add_rows3",
    "lapack_solve3",
    "numpy_matmul3",
    "numpy_matvec3",
    "rehab_gravity",
    "rehab_task_law",
    "rehab_task_law_into",
    "rehab_task_terms",
    "task_space_effort",
]

#: sha256 of plant/kernels.py as these kernels were last compiled against (see the module docstring).
PLANT_KERNELS_SHA256: Final = "f4b2472ae785b795de0f1559a99c0806f88d9a7cbb04f4bbde6febe07415ac02"

#: Rehabilitation platform, eq. 17: LAPACK found ``J_x`` singular (``SingularityError``); a code of this module,
#: beyond those of :mod:`plant.kernels`.
REHAB_J_X_SINGULAR: Final = 30
#: :func:`rehab_task_law`: the task Jacobian ``J`` is singular (a task-space law's ``SingularityError``).
REHAB_TASK_SINGULAR_J: Final = 31

_Z3 = (0.0, 0.0, 0.0)
_Z33 = (_Z3, _Z3, _Z3)

Three = tuple[float, float, float]
Rows = tuple[Three, Three, Three]
Nine = tuple[float, float, float, float, float, float, float, float, float]


# -- the library calls ---------------------------------------------------------------------------------------


def lapack_solve3(a: Nine, b: Nine) -> tuple[int, Nine]:
    """``a^-1 b`` of 3 x 3 matrices by LAPACK's ``dgesv``, as ``RehabPlatform``'s ``_solve`` calls it: ``(info, x)``.

    ``a``, ``b`` and ``x`` are column by column (Fortran order, what LAPACK reads and writes); ``info`` is
    LAPACK's (non-zero: ``a`` singular, ``x`` then meaningless).
    """
    _, _, x, info = lapack.dgesv(np.array(a).reshape((3, 3), order="F"), np.array(b).reshape((3, 3), order="F"))
    return int(info), tuple(x.ravel(order="F").tolist())  # type: ignore[return-value]


def numpy_matvec3(a: Nine, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """numpy's ``a @ v`` for a Fortran-ordered 3 x 3 ``a`` (given column by column), as a tuple."""
    return tuple((np.array(a).reshape((3, 3), order="F") @ np.array(v)).tolist())  # type: ignore[return-value]


def numpy_matmul3(a: Nine, b: Nine) -> Nine:
    """numpy's ``a @ b`` for a C-ordered ``a`` (given row by row) and a Fortran-ordered ``b`` (column by column).

    The product is C-ordered, as numpy returns it: row by row.
    """
    return tuple((np.array(a).reshape((3, 3)) @ np.array(b).reshape((3, 3), order="F")).ravel().tolist())  # type: ignore[return-value]


def _numpy_cblas() -> tuple[int, int] | None:
    """The addresses of ``cblas_dgemm`` and ``cblas_dgemv`` in the BLAS numpy's matmul calls, or None.

    Found through numpy's own extension module (the dynamic loader searches its dependencies). The names are
    those of the wheels' OpenBLAS builds with 64-bit integers (``scipy-openblas64``, and ``openblas64_`` before
    it); the suffix ``64_`` is what marks that integer size.
    """
    for module in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):
        try:
            library = ctypes.CDLL(importlib.import_module(module).__file__)
        except (ImportError, OSError, TypeError):
            continue
        for prefix in ("scipy_cblas_", "cblas_"):
            try:
                gemm, gemv = getattr(library, f"{prefix}dgemm64_"), getattr(library, f"{prefix}dgemv64_")
            except AttributeError:
                continue
            return ctypes.cast(gemm, ctypes.c_void_p).value, ctypes.cast(gemv, ctypes.c_void_p).value  # type: ignore[return-value]
    return None


def _register_compiled_calls(gemm: int, gemv: int) -> None:
    """Give the three library calls their compiled forms (numba overloads calling the routines directly).

    The routines are declared to LLVM by name (``llvmlite``'s ``add_symbol``, again in every process, before a
    cached kernel is loaded), so the kernels that call them can be cached. Integer arguments are C ``int``
    for scipy's LAPACK (through pointers, as Fortran takes them) and 64-bit for numpy's BLAS; the CBLAS
    enumerations are ``int``.
    """
    import llvmlite.binding as llvm
    from numba.core import types
    from numba.extending import get_cython_function_address, overload

    llvm.add_symbol("epos_hil_lapack_dgesv", get_cython_function_address("scipy.linalg.cython_lapack", "dgesv"))
    llvm.add_symbol("epos_hil_numpy_cblas_dgemm", gemm)
    llvm.add_symbol("epos_hil_numpy_cblas_dgemv", gemv)
    ptr, i32, i64, f64 = types.voidptr, types.int32, types.int64, types.float64
    dgesv = types.ExternalFunction("epos_hil_lapack_dgesv", types.void(ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr))
    dgemm = types.ExternalFunction(
        "epos_hil_numpy_cblas_dgemm",
        types.void(i32, i32, i32, i64, i64, i64, f64, ptr, i64, ptr, i64, f64, ptr, i64),
    )
    dgemv = types.ExternalFunction(
        "epos_hil_numpy_cblas_dgemv", types.void(i32, i32, i64, i64, f64, ptr, i64, ptr, i64, f64, ptr, i64)
    )
    row_major, no_trans, trans = 101, 111, 112  # CblasRowMajor, CblasNoTrans, CblasTrans
    # (numba requires an overload's implementation to take the parameters of its typing function, annotations
    # included: both are annotated Any.)

    @overload(lapack_solve3)
    def _solve3(a: Any, b: Any) -> Any:
        def solve3(a: Any, b: Any) -> tuple[int, Nine]:
            work = np.empty(18)
            for i in range(9):
                work[i] = a[i]
                work[9 + i] = b[i]
            ints = np.empty(5, np.int32)  # n (also nrhs, lda, ldb), the pivots, info
            ints[0] = 3
            n = ints[0:1].ctypes
            dgesv(n, n, work[0:9].ctypes, n, ints[1:4].ctypes, work[9:18].ctypes, n, ints[4:5].ctypes)
            x = work[9:18]
            return ints[4], (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8])

        return solve3

    @overload(numpy_matvec3)
    def _matvec3(a: Any, v: Any) -> Any:
        def matvec3(a: Any, v: Any) -> tuple[float, float, float]:
            work = np.empty(15)
            for i in range(9):
                work[i] = a[i]
            for i in range(3):
                work[9 + i] = v[i]
            # numpy's gemv for a Fortran-ordered matrix: row-major, transposed, lda 3; beta 0 (y is not read)
            dgemv(row_major, trans, 3, 3, 1.0, work[0:9].ctypes, 3, work[9:12].ctypes, 1, 0.0, work[12:15].ctypes, 1)
            return work[12], work[13], work[14]

        return matvec3

    @overload(numpy_matmul3)
    def _matmul3(a: Any, b: Any) -> Any:
        def matmul3(a: Any, b: Any) -> Nine:
            work = np.empty(27)
            for i in range(9):
                work[i] = a[i]
                work[9 + i] = b[i]
            # numpy's gemm for C @ F into C: row-major, a as is and b transposed, every leading dimension 3
            dgemm(
                row_major, no_trans, trans, 3, 3, 3, 1.0, work[0:9].ctypes, 3, work[9:18].ctypes, 3, 0.0,
                work[18:27].ctypes, 3,
            )  # fmt: skip
            c = work[18:27]
            return (c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8])

        return matmul3


_CBLAS = _numpy_cblas() if JIT_ENABLED else None
if _CBLAS is not None:
    _register_compiled_calls(*_CBLAS)

#: Whether :func:`rehab_task_terms` is compiled (the JIT on, and numpy's BLAS found).
COMPILED: Final = _CBLAS is not None


def _uncompiled(fn: Any) -> Any:
    """What :func:`rehab_task_terms` is decorated with where its library calls have no compiled form."""
    return fn


@(kernel if COMPILED else _uncompiled)
def rehab_task_terms(
    prm: tuple[float, ...], t1: float, t2: float, x: float, t1d: float, t2d: float, xd: float
) -> tuple[int, Rows, Three, Three, Three, Rows, Three, Three]:
    """The platform's terms at ``q = (t1, t2, x)``, ``qd = (t1d, t2d, xd)``: ``(status, M, c, g, c + g, J, X, a)``.

    ``M`` and ``J`` are 3 rows each, ``c`` and ``g`` the velocity and gravity terms and ``c + g`` their sum per
    element, ``X = (x, y_p, z_p)`` the platform pose and ``a = J_dot q_dot``, ``RehabPlatform.jacobian_dot``'s
    rows times ``q_dot`` summed left to right: the values (and bits) of ``RehabPlatform.dynamics_terms`` and
    ``jacobian_dot``. ``J`` is the rows ``x_p, y_p, z_p`` of ``B`` (the first is ``(0, 0, 1)``). ``prm`` is
    ``RehabPlatform``'s parameter tuple (see :mod:`plant.kernels`).

    Notes
    -----
    ``J_dot = -J_x^-1 (J_x_dot J + J_theta_dot)`` (eq. 19-21) is computed as ``RehabPlatform.jacobian_dot``
    does it, on the same matrices in the same layouts: ``J = -J_x^-1 J_theta`` (Fortran order, LAPACK's),
    ``X_dot = J q_dot`` and ``J_x_dot J`` by numpy's products, ``+ J_theta_dot`` on every entry, then the
    second solve.
    """
    status, yp, zp, _, _ = rehab_direct(prm, t1, t2, x)
    if status != OK:
        return status, _Z33, _Z3, _Z3, _Z3, _Z33, _Z3, _Z3
    status, _, pose = rehab_pose(prm, t1, t2, x, yp, zp)
    if status != OK:
        return status, _Z33, _Z3, _Z3, _Z3, _Z33, _Z3, _Z3
    status, m, cor, grav, rows = rehab_reduce(prm, x, pose, t1d, t2d, xd)
    if status != OK:
        return status, _Z33, _Z3, _Z3, _Z3, _Z33, _Z3, _Z3
    l1 = prm[0]
    c1, s1, c2, s2 = pose[0], pose[1], pose[2], pose[3]
    v1y, v1z, v2y, v2z, big_y1, big_y2, big_z = pose[14], pose[15], pose[16], pose[17], pose[18], pose[19], pose[20]
    # J_x = [v_1; v_2; e_x] and the diagonal J_theta (eq. 17-18), column by column.
    jx = (x, x, 1.0, v1y, v2y, 0.0, v1z, v2z, 0.0)
    j1 = l1 * (big_y1 * s1 - big_z * c1)
    j2 = l1 * (big_y2 * s2 - big_z * c2)
    info, s = lapack_solve3(jx, (j1, 0.0, 0.0, 0.0, j2, 0.0, 0.0, 0.0, -1.0))
    if info != 0:
        return REHAB_J_X_SINGULAR, _Z33, _Z3, _Z3, _Z3, _Z33, _Z3, _Z3
    jac = (-s[0], -s[1], -s[2], -s[3], -s[4], -s[5], -s[6], -s[7], -s[8])  # J, column by column
    pxd, pyd, pzd = numpy_matvec3(jac, (t1d, t2d, xd))  # X_dot
    # J_x_dot (eq. 20) row by row, times J; then J_theta_dot (eq. 21) added to every entry, zeros included.
    p = numpy_matmul3(
        (pxd, pyd + l1 * s1 * t1d, pzd - l1 * c1 * t1d, pxd, pyd + l1 * s2 * t2d, pzd - l1 * c2 * t2d, 0.0, 0.0, 0.0),
        jac,
    )
    r00 = p[0] + l1 * (pyd * s1 + (big_y1 * c1 + big_z * s1) * t1d - pzd * c1)
    r11 = p[4] + l1 * (pyd * s2 + (big_y2 * c2 + big_z * s2) * t2d - pzd * c2)
    r01, r02, r10, r12, r20, r21, r22 = p[1] + 0.0, p[2] + 0.0, p[3] + 0.0, p[5] + 0.0, p[6] + 0.0, p[7] + 0.0, p[8] + 0.0
    info, s = lapack_solve3(jx, (r00, r10, r20, r01, r11, r21, r02, r12, r22))
    if info != 0:
        return REHAB_J_X_SINGULAR, _Z33, _Z3, _Z3, _Z3, _Z33, _Z3, _Z3
    # J_dot = -s, whose row i is (-s[i], -s[i + 3], -s[i + 6]), times q_dot.
    a = (
        -s[0] * t1d + -s[3] * t2d + -s[6] * xd,
        -s[1] * t1d + -s[4] * t2d + -s[7] * xd,
        -s[2] * t1d + -s[5] * t2d + -s[8] * xd,
    )
    mass = ((m[0], m[1], m[2]), (m[1], m[3], m[4]), (m[2], m[4], m[5]))
    bias = (cor[0] + grav[0], cor[1] + grav[1], cor[2] + grav[2])
    jacobian = ((0.0, 0.0, 1.0), (rows[0], rows[1], rows[2]), (rows[3], rows[4], rows[5]))  # rows x_p, y_p, z_p of B
    return OK, mass, cor, grav, bias, jacobian, (x, yp, zp), a


@kernel
def rehab_gravity(prm: tuple[float, ...], t1: float, t2: float, x: float) -> tuple[int, Three]:
    """``(status, g)``: the platform's gravity efforts at ``q = (t1, t2, x)``, ``g`` zeros where a check failed.

    ``plant.kernels``' direct kinematics, pose and reduction in a row with ``q_dot = 0``, as
    ``RehabPlatform._memoised_terms`` evaluates them for ``gravity`` (the same kernels on the same floats: the same
    bits). ``status`` is the failed kernel's code (the caller re-runs the float methods, which raise), else ``OK``.
    """
    status, yp, zp, _, _ = rehab_direct(prm, t1, t2, x)
    if status != OK:
        return status, _Z3
    status, _, pose = rehab_pose(prm, t1, t2, x, yp, zp)
    if status != OK:
        return status, _Z3
    status, _, _, grav, _ = rehab_reduce(prm, x, pose, 0.0, 0.0, 0.0)
    if status != OK:
        return status, _Z3
    return OK, grav


# -- a task-space law's arithmetic on those terms --------------------------------------------------------------


@kernel
def add_rows3(m: Rows, r: Rows) -> Rows:
    """``m + r`` of two 3 x 3 matrices given as rows, entry by entry (as numpy's sum): a model's ``M`` with the
    rotors' inertia added (:func:`rehab_task_law`; the task-space laws' float path, ``hil.host.control_laws``)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    return (
        (m00 + r00, m01 + r01, m02 + r02),
        (m10 + r10, m11 + r11, m12 + r12),
        (m20 + r20, m21 + r21, m22 + r22),
    )


@kernel
def task_space_effort(
    mass: Rows, bias: Three, jac: Rows, x: Three, a: Three, t1d: float, t2d: float, xd: float, rp: Three, rv: Three,
    ra: Three, kp: Three, kv: Three, ki: Three, s: Three, with_integral: bool,
) -> tuple[int, float, Three, Three, Three, Three]:
    """A task-space computed-torque law on the model's terms: ``(status, det J, tau, X_dot, E, F)``.

    ``X_dot = J q_dot``, ``E = X_d - X`` (``rp``: ``X_d``), ``u = X_d_ddot + Kv (X_d_dot - X_dot) + Kp E`` (+ ``Ki
    S`` when ``with_integral``), ``F = M J^-1 (u - a) + (c + g)`` with ``a = J_dot q_dot`` and ``J^-1`` by its
    cofactors, ``tau = J^T F`` (what ``hil.host.control_laws``' task-space laws compute on floats, operation for
    operation: ``tau`` is ``M J^-1 (u - a) + c + g`` itself, ``F = J^-T tau``). ``status`` 1: ``det J`` is zero or
    not finite (the rest zeros; the caller raises ``SingularityError``), else 0.
    """
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = jac
    xd0 = j00 * t1d + j01 * t2d + j02 * xd
    xd1 = j10 * t1d + j11 * t2d + j12 * xd
    xd2 = j20 * t1d + j21 * t2d + j22 * xd
    e0, e1, e2 = rp[0] - x[0], rp[1] - x[1], rp[2] - x[2]
    u0 = ra[0] + kv[0] * (rv[0] - xd0) + kp[0] * e0
    u1 = ra[1] + kv[1] * (rv[1] - xd1) + kp[1] * e1
    u2 = ra[2] + kv[2] * (rv[2] - xd2) + kp[2] * e2
    if with_integral:
        u0, u1, u2 = u0 + ki[0] * s[0], u1 + ki[1] * s[1], u2 + ki[2] * s[2]
    # J^-1 by its cofactors
    c0, c1, c2 = j11 * j22 - j12 * j21, j12 * j20 - j10 * j22, j10 * j21 - j11 * j20
    det = j00 * c0 + j01 * c1 + j02 * c2
    if not (det != 0.0 and math.isfinite(det)):
        return 1, det, _Z3, _Z3, _Z3, _Z3
    r = 1.0 / det
    i00, i01, i02 = c0 * r, (j02 * j21 - j01 * j22) * r, (j01 * j12 - j02 * j11) * r
    i10, i11, i12 = c1 * r, (j00 * j22 - j02 * j20) * r, (j02 * j10 - j00 * j12) * r
    i20, i21, i22 = c2 * r, (j01 * j20 - j00 * j21) * r, (j00 * j11 - j01 * j10) * r
    r0, r1, r2 = u0 - a[0], u1 - a[1], u2 - a[2]
    w0 = i00 * r0 + i01 * r1 + i02 * r2  # J^-1 (u - Jd qd)
    w1 = i10 * r0 + i11 * r1 + i12 * r2
    w2 = i20 * r0 + i21 * r1 + i22 * r2
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = mass
    t0 = m00 * w0 + m01 * w1 + m02 * w2 + bias[0]  # = J^T F
    t1 = m10 * w0 + m11 * w1 + m12 * w2 + bias[1]
    t2 = m20 * w0 + m21 * w1 + m22 * w2 + bias[2]
    force = (i00 * t0 + i10 * t1 + i20 * t2, i01 * t0 + i11 * t1 + i21 * t2, i02 * t0 + i12 * t1 + i22 * t2)
    return 0, det, (t0, t1, t2), (xd0, xd1, xd2), (e0, e1, e2), force


@(kernel if COMPILED else _uncompiled)
def rehab_task_law(
    prm: tuple[float, ...], reflected: Rows, t1: float, t2: float, x: float, t1d: float, t2d: float, xd: float,
    rp: Three, rv: Three, ra: Three, kp: Three, kv: Three, ki: Three, s: Three, with_integral: bool,
) -> tuple[int, float, Three, Three, Three, Three, Three]:
    """:func:`rehab_task_terms` with ``reflected`` added to ``M`` entry by entry, then :func:`task_space_effort`.

    ``(status, det J, tau, X_dot, E, F, X)``: ``status`` that of :func:`rehab_task_terms` when it failed,
    :data:`REHAB_TASK_SINGULAR_J` for a singular ``J`` (the rest zeros or meaningless then), else ``OK``. One call for
    what a host's task-space law on the platform with its rotors (``hil.cosim.CoupledPlant``) computes per sample.
    """
    status, m, _, _, bias, jac, pose, a = rehab_task_terms(prm, t1, t2, x, t1d, t2d, xd)
    if status != OK:
        return status, 0.0, _Z3, _Z3, _Z3, _Z3, _Z3
    mass = add_rows3(m, reflected)
    singular, det, tau, xdot, error, force = task_space_effort(
        mass, bias, jac, pose, a, t1d, t2d, xd, rp, rv, ra, kp, kv, ki, s, with_integral
    )
    return (REHAB_TASK_SINGULAR_J if singular else OK), det, tau, xdot, error, force, pose


#: :func:`rehab_task_law_into`: the length of its ``const`` (the platform's 29 parameters, ``reflected``'s nine
#: entries, the three gains' nine) and of its ``out``.
REHAB_TASK_LAW_CONSTANTS: Final = 47
REHAB_TASK_LAW_RESULTS: Final = 16


@(kernel if COMPILED else _uncompiled)
def rehab_task_law_into(
    c: Any, t1: float, t2: float, x: float, t1d: float, t2d: float, xd: float, rp0: float, rp1: float, rp2: float,
    rv0: float, rv1: float, rv2: float, ra0: float, ra1: float, ra2: float, s0: float, s1: float, s2: float,
    with_integral: bool, out: Any,
) -> int:
    """:func:`rehab_task_law` for a caller with the same constants every call: the same call, another interface.

    ``c`` holds the constants, :data:`REHAB_TASK_LAW_CONSTANTS` floats: the platform's parameters ``prm`` (29),
    the rows of ``reflected``, then ``kp``, ``kv``, ``ki``; the reference ``rp``, ``rv``, ``ra`` and the integral
    ``s`` come as floats; ``det J``, ``tau``, ``X_dot``, ``E``, ``F`` and ``X`` are written into ``out``
    (:data:`REHAB_TASK_LAW_RESULTS` floats, in that order, where the status is ``OK``; left as they were
    otherwise); returns the status. Compiled, numba takes a float array and floats in a fraction of the time it
    takes to unbox the tuples and box the results of :func:`rehab_task_law`.
    """
    prm = (c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12], c[13], c[14], c[15], c[16], c[17], c[18], c[19], c[20], c[21], c[22], c[23], c[24], c[25], c[26], c[27], c[28])
    reflected = ((c[29], c[30], c[31]), (c[32], c[33], c[34]), (c[35], c[36], c[37]))
    kp, kv, ki = (c[38], c[39], c[40]), (c[41], c[42], c[43]), (c[44], c[45], c[46])
    status, det, tau, xdot, error, force, pose = rehab_task_law(
        prm, reflected, t1, t2, x, t1d, t2d, xd, (rp0, rp1, rp2), (rv0, rv1, rv2), (ra0, ra1, ra2), kp, kv, ki,
        (s0, s1, s2), with_integral,
    )  # fmt: skip
    if status != OK:
        return status
    out[0] = det
    for i in range(3):
        out[1 + i] = tau[i]
        out[4 + i] = xdot[i]
        out[7 + i] = error[i]
        out[10 + i] = force[i]
        out[13 + i] = pose[i]
    return status
