"""Quiet ticks of a co-simulation in one compiled call: the drives' current loops, the plant step, the shafts.

Most 100 us ticks of a co-simulation carry no frame and no 1 kHz task: each drive only runs its current loop on
a demand that stays constant, and the plant takes one step. :meth:`hil.cosim.CoSimulation.run_quiet_ticks`
runs a stretch of such ticks through :func:`rehab_quiet_ticks` or :func:`delta_quiet_ticks` (numba, see
:mod:`plant._jit`), with the same
arithmetic, in the same order, as ``epos.EposDrive._drive_step``, ``hil.cosim.CoSimulation._tick`` and the
compiled plant step: the same bits as ticking one by one (tests/unit/hil/test_cosim_quiet_ticks.py runs both).

Each drive's data is one row of ``drv`` in the layout of :data:`epos.drive.QUIET_LAYOUT`
(``EposDrive.begin_quiet_ticks`` fills it, ``end_quiet_ticks`` takes it back). A tick is run whole or not at
all: the loop stops before a tick in which a drive's winding current would trip the over-current protection,
its I2t limit would switch on or off (a statusword bit), or the plant step fails; the caller runs that tick the
ordinary way, which reports it.

numba caches a compiled function by its own file only: the plant kernels and the current loop's pieces
(:mod:`hil.drive_kernels`) called from here are compiled into these, so a change of ``plant/kernels.py`` or
``hil/drive_kernels.py`` must be followed by a change of this file. :data:`PLANT_KERNELS_SHA256` and
:data:`DRIVE_KERNELS_SHA256` are those files' hashes, and a test fails when one is stale.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Final, TypeVar

import numpy as np
from numpy.typing import NDArray

from hil import drive_kernels
from plant._jit import JIT_ENABLED
from plant.kernels import OK, delta_midpoint_step, joint_effort, rehab_midpoint_step

__all__ = [
    "DRIVE_KERNELS_SHA256",
    "PLANT_KERNELS_SHA256",
    "RECORD_WIDTH",
    "delta_quiet_ticks",
    "loop_kernel",
    "rehab_quiet_ticks",
]

_F = TypeVar("_F", bound=Callable[..., Any])


def loop_kernel(fn: _F) -> _F:
    """:func:`plant._jit.kernel` for a quiet loop itself: compiled without the runtime's reference counting of arrays
    (numba's ``_nrt=False``), which the views of the drive rows and the arrays handed to the plant step would cost at
    every tick (about a third of a tick's time; the arithmetic is the same). A loop allocates no array and returns a
    count: the arrays it is given are the caller's, alive through the call. ``fn`` itself where kernels are not
    compiled."""
    if not JIT_ENABLED:
        return fn
    import numba
    from numba.core.options import DefaultOptions

    if not hasattr(DefaultOptions, "_nrt"):  # a private option: a numba without it compiles the loop as any kernel
        return numba.njit(cache=True)(fn)  # type: ignore[no-any-return]
    return numba.njit(cache=True, _nrt=False)(fn)  # type: ignore[no-any-return]


def _inlined(fn: _F) -> _F:
    """:func:`plant._jit.kernel` for a piece of the loops: compiled into each caller (numba's ``inline="always"``),
    the same arithmetic without a call (about a sixth of a tick's time); ``fn`` itself where kernels are not
    compiled. Given a compiled kernel (:mod:`hil.drive_kernels`'), it compiles that kernel's Python function so."""
    if not JIT_ENABLED:
        return fn
    import numba

    return numba.njit(cache=True, inline="always")(getattr(fn, "py_func", fn))  # type: ignore[no-any-return]


# The current loop's pieces (hil.drive_kernels, whose own free-shaft loop calls them as they are), inlined here.
loop_start = _inlined(drive_kernels.loop_start)
power_off = _inlined(drive_kernels.power_off)
regulate = _inlined(drive_kernels.regulate)
i2t_update = _inlined(drive_kernels.i2t_update)

#: sha256 of plant/kernels.py as these kernels were last compiled against (see the module docstring).
PLANT_KERNELS_SHA256: Final = "f4b2472ae785b795de0f1559a99c0806f88d9a7cbb04f4bbde6febe07415ac02"

#: sha256 of hil/drive_kernels.py (the current loop compiled into these kernels), for the same reason.
DRIVE_KERNELS_SHA256: Final = "f10ff34b056e5ea3c6bc48297fa928678982a13b429178790e7e3e190aa53843"

#: One record row per tick: ``q`` (3), ``qd`` (3), the motor torques (3), the joint efforts (3).
RECORD_WIDTH: Final = 12

# Columns of a drive row (epos.drive.QUIET_LAYOUT); a test checks them against the layout's names.
_DEMAND, _PEAK, _CONT, _I2T_DECAY, _KP, _KI_T, _SUPPLY = 0, 1, 2, 3, 4, 5, 6
_KE, _EL_DECAY, _EL_GAIN, _EL_MEAN_I, _EL_MEAN_U, _KT, _OVERCURRENT, _AVG_COEF = 7, 8, 9, 10, 11, 12, 13, 14
_CURRENT, _AVERAGE, _INTEGRATOR, _PI_SAT, _PS_SAT, _MEAN_SQUARE, _I2T_ACTIVE = 15, 16, 17, 18, 19, 20, 21
_OMEGA, _ANGLE, _SAMPLE, _CLAMPED, _LIMIT, _TORQUE, _POWERED = 22, 23, 24, 25, 26, 27, 29


@_inlined
def drive_current_tick(row: NDArray[np.float64], out: NDArray[np.float64]) -> bool:
    """One tick of one drive's current loop from ``row`` into ``out`` (same layout); False: stop before it.

    ``EposDrive._drive_step`` with the shaft external, written out: in a power state the averager, the I2t
    limit, the demand's clamp, the PI regulator with its anti-windup, the power stage
    (:func:`hil.drive_kernels.regulate`), the winding's exact step, the torque, the over-current compare, the
    I2t update; with the power stage off the averager, the regulator's reset, the open winding and the I2t update.
    """
    measured = loop_start(row, out)
    if row[_POWERED] == 0.0:
        # The power stage off: no demand, the regulator reset, the I2t limit off, the winding open.
        if not power_off(row, out):
            return False
        out[_CURRENT] = 0.0
        out[_TORQUE] = 0.0
        i2t_update(row, out, measured)
        return True
    ok, terminal = regulate(row, out)
    if not ok:
        return False
    # DcMotor.step_electrical
    current = row[_CURRENT]
    drive_v = terminal - row[_KE] * row[_OMEGA]
    new_current = row[_EL_DECAY] * current + row[_EL_GAIN] * drive_v
    mean_current = row[_EL_MEAN_I] * current + row[_EL_MEAN_U] * drive_v
    if abs(new_current) > row[_OVERCURRENT]:
        return False
    out[_CURRENT] = new_current
    out[_TORQUE] = row[_KT] * mean_current
    i2t_update(row, out, measured)
    return True


@_inlined
def shaft_state(
    maps: NDArray[np.float64], i: int, q: float, qd: float
) -> tuple[float, float]:
    """``Coupling.motor_state_floats`` for joint ``i``: ``maps[i] = (multiply, factor, offset)``."""
    if maps[i, 0] != 0.0:
        return maps[i, 1] * (q - maps[i, 2]), maps[i, 1] * qd
    return (q - maps[i, 2]) / maps[i, 1], qd / maps[i, 1]


@_inlined
def drives_tick3(drv: NDArray[np.float64], scratch: NDArray[np.float64]) -> bool:
    """The three drives' current loops for one tick, into ``scratch``; False: stop before this tick."""
    for i in range(3):
        if not drive_current_tick(drv[i], scratch[i]):
            return False
    return True


@_inlined
def held_torques3(scratch: NDArray[np.float64]) -> tuple[float, float, float]:
    """The motor torques the plant step holds: summed over the step's one tick (from 0.0), divided by its 1 tick."""
    return (
        (0.0 + scratch[0, _TORQUE]) / 1,
        (0.0 + scratch[1, _TORQUE]) / 1,
        (0.0 + scratch[2, _TORQUE]) / 1,
    )


@_inlined
def state6(state: NDArray[np.float64]) -> tuple[float, float, float, float, float, float]:
    """The plant state ``x`` at the head of ``state``."""
    return (state[0], state[1], state[2], state[3], state[4], state[5])


@_inlined
def held_state(
    cpl: tuple[float, ...], state: NDArray[np.float64], u: tuple[float, float, float]
) -> tuple[tuple[float, float, float, float, float, float], tuple[float, float, float]]:
    """A held (clamped) mechanism's step: the state stays, the efforts of ``u`` go into the fixture.

    ``CoSimulation._plant_step`` while clamped: no integration; the record's joint efforts are
    ``Coupling.joint_torques_floats`` of the held torques at the (zero) joint speeds.
    """
    x = state6(state)
    tau = (
        joint_effort(cpl[0], cpl[1], cpl[2], cpl[3], u[0], x[3]),
        joint_effort(cpl[4], cpl[5], cpl[6], cpl[7], u[1], x[4]),
        joint_effort(cpl[8], cpl[9], cpl[10], cpl[11], u[2], x[5]),
    )
    return x, tau


@_inlined
def commit3(
    maps: NDArray[np.float64],
    state: NDArray[np.float64],
    drv: NDArray[np.float64],
    scratch: NDArray[np.float64],
    rec: NDArray[np.float64],
    ran: int,
    x_new: tuple[float, float, float, float, float, float],
    u: tuple[float, float, float],
    tau: tuple[float, float, float],
    step_s: float,
    tick_s: float,
) -> None:
    """The rest of a tick after a plant step that succeeded (``CoSimulation._tick`` step 3, one tick per step).

    The shafts' angles at ``t + T`` and, as the speed each winding holds over the next tick, the predicted mean
    speed over it (``k = 0`` ticks into the next plant step); then the tick is committed: the plant state, the
    drives' rows, the record row.
    """
    elapsed = 0 * tick_s
    ahead = elapsed + 0.5 * tick_s
    for i in range(3):
        theta, omega = shaft_state(maps, i, x_new[i], x_new[3 + i])
        alpha = (omega - state[9 + i]) / step_s
        state[6 + i] = theta
        state[9 + i] = omega
        state[12 + i] = alpha
        scratch[i, _ANGLE] = theta + (omega + 0.5 * alpha * elapsed) * elapsed
        scratch[i, _OMEGA] = omega + alpha * ahead
    for j in range(6):
        state[j] = x_new[j]
    for i in range(3):
        for j in range(drv.shape[1]):
            drv[i, j] = scratch[i, j]
        rec[ran, i] = x_new[i]
        rec[ran, 3 + i] = x_new[3 + i]
        rec[ran, 6 + i] = u[i]
        rec[ran, 9 + i] = tau[i]


# -- the loops, per plant (numba compiles a plant step into its caller: one loop per plant) ----------------------
#
# Parameters, the same for each: prm, cpl (tuples of float, or 1-d float64 arrays of the same values: what
# CoSimulation passes the compiled loops, which numba types faster): the plant's and the coupling's kernel parameters
# (plant.kernels.*_midpoint_step); maps (3, 3): each joint's (multiply, factor, offset) of Coupling's float maps;
# state (15,), in and out: the plant state x (6), then the motor angles, speeds and accelerations of the last plant
# step (CoSimulation._theta, _omega, _alpha); drv (3, QUIET_FIELDS), in and out: the drives' rows; scratch: work
# space of drv's shape; rec (max_ticks, RECORD_WIDTH), out: a record row per tick run; max_ticks: the most ticks to
# run; clamped: the mechanism is held (no plant step, CoSimulation.clamp); step_s, tick_s: the plant step and the tick in seconds (equal: one plant step per tick). Each returns the
# number of ticks it ran.


@loop_kernel
def rehab_quiet_ticks(
    prm: tuple[float, ...],
    cpl: tuple[float, ...],
    maps: NDArray[np.float64],
    state: NDArray[np.float64],
    drv: NDArray[np.float64],
    scratch: NDArray[np.float64],
    rec: NDArray[np.float64],
    max_ticks: int,
    clamped: bool,
    step_s: float,
    tick_s: float,
) -> int:
    """Up to ``max_ticks`` quiet ticks of three drives on seed 003's platform (parameters above)."""
    ran = 0
    while ran < max_ticks and drives_tick3(drv, scratch):
        u = held_torques3(scratch)
        if clamped:
            x_new, tau = held_state(cpl, state, u)
        else:
            status, x_new, tau = rehab_midpoint_step(prm, cpl, state6(state), u, step_s)
            if status != OK:
                break
        commit3(maps, state, drv, scratch, rec, ran, x_new, u, tau, step_s, tick_s)
        ran += 1
    return ran


@loop_kernel
def delta_quiet_ticks(
    prm: tuple[float, ...],
    cpl: tuple[float, ...],
    maps: NDArray[np.float64],
    state: NDArray[np.float64],
    drv: NDArray[np.float64],
    scratch: NDArray[np.float64],
    rec: NDArray[np.float64],
    max_ticks: int,
    clamped: bool,
    step_s: float,
    tick_s: float,
) -> int:
    """Up to ``max_ticks`` quiet ticks of three drives on seed 000's Delta (parameters above)."""
    ran = 0
    while ran < max_ticks and drives_tick3(drv, scratch):
        u = held_torques3(scratch)
        if clamped:
            x_new, tau = held_state(cpl, state, u)
        else:
            status, x_new, tau = delta_midpoint_step(prm, cpl, state6(state), u, step_s)
            if status != OK:
                break
        commit3(maps, state, drv, scratch, rec, ran, x_new, u, tau, step_s, tick_s)
        ran += 1
    return ran
