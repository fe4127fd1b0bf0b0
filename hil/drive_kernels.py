"""One EPOS2's 10 kHz current loop for quiet ticks, compiled: the pieces shared by every quiet-tick loop, and the
loop of drives on free shafts.

A quiet tick (``epos.EposDrive.begin_quiet_ticks``) carries no frame and no 1 kHz task: each drive only runs its
current loop on a demand that stays constant. The functions here repeat ``EposDrive._drive_step`` on one row of a
drive's data, with the same arithmetic in the same order (numba without ``fastmath``, see :mod:`plant._jit`), so
a stretch run here gives the bits of ticking one by one:

- :func:`loop_start`, :func:`power_off`, :func:`regulate`, :func:`i2t_update`: the current measurement and its
  averager, the power stage switched off, the I2t limit with the demand's clamp, the PI regulator and the power
  stage, the I2t update. :func:`hil.cosim_kernels.drive_current_tick` (a shaft owned by a plant) and
  :func:`free_drive_tick` put them around their motor steps;
- :func:`free_drive_tick` and :func:`free_quiet_ticks`: drives that integrate their own rotor (``DcMotor.step``
  / ``step_open_circuit``, the end stops), used by :class:`hil.free_quiet.FreeQuietGroup`.

A row has the layout of :data:`epos.drive.QUIET_LAYOUT` (external shaft) or :data:`epos.drive.FREE_QUIET_LAYOUT`
(free shaft); the column constants below follow them, and a test checks them against the layouts' names. A tick
is run whole or not at all: a function returns False before a tick in which the winding current would trip the
over-current protection or the I2t limit would switch on or off (a statusword bit); the caller runs that tick the
ordinary way, which reports it.

numba caches a compiled function by its own file only: :mod:`hil.cosim_kernels` compiles these functions into its
own, so a change of this file must be followed by a change of that one (its ``DRIVE_KERNELS_SHA256``; a test fails
when it is stale).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from plant._jit import kernel

__all__ = ["free_drive_tick", "free_quiet_ticks", "i2t_update", "loop_start", "power_off", "regulate"]

# Columns of a drive row (epos.drive.QUIET_LAYOUT, then FREE_QUIET_LAYOUT's own); a test checks them by name.
_DEMAND, _PEAK, _CONT, _I2T_DECAY, _KP, _KI_T, _SUPPLY = 0, 1, 2, 3, 4, 5, 6
_KE, _EL_DECAY, _EL_GAIN, _EL_MEAN_I, _EL_MEAN_U, _KT, _OVERCURRENT, _AVG_COEF = 7, 8, 9, 10, 11, 12, 13, 14
_CURRENT, _AVERAGE, _INTEGRATOR, _PI_SAT, _PS_SAT, _MEAN_SQUARE, _I2T_ACTIVE = 15, 16, 17, 18, 19, 20, 21
_OMEGA, _ANGLE, _SAMPLE, _CLAMPED, _LIMIT, _TORQUE, _CURRENT_MODE, _POWERED = 22, 23, 24, 25, 26, 27, 28, 29
_LOAD = 30
_P_II, _P_IW, _G_IV, _G_IL, _P_WI, _P_WW, _G_WV, _G_WL, _P_TI, _P_TW, _G_TV, _G_TL = range(31, 43)
_OC_WW, _OC_WL, _OC_TW, _OC_TL = 43, 44, 45, 46
_HAS_STOPS, _STOP_LOW, _STOP_HIGH = 47, 48, 49


@kernel
def loop_start(row: NDArray[np.float64], out: NDArray[np.float64]) -> float:
    """Copy ``row`` into ``out``, take the current sample and update the averager; return the sample.

    ``EposDrive._drive_step``: ``current_sample_a = motor.current_a``, ``CurrentAverager.update``.
    """
    for j in range(row.shape[0]):
        out[j] = row[j]
    measured = row[_CURRENT]
    out[_SAMPLE] = measured
    average = row[_AVERAGE]
    out[_AVERAGE] = average + (measured - average) * row[_AVG_COEF]
    return measured


@kernel
def power_off(row: NDArray[np.float64], out: NDArray[np.float64]) -> bool:
    """The power stage off: no demand, the regulator reset, the I2t limit off; False: stop before this tick.

    The winding (open) is the caller's: its current 0, and the free shaft coasting.
    """
    if row[_I2T_ACTIVE] != 0.0:
        return False  # the limit switches off at this tick (a statusword bit)
    out[_CLAMPED] = 0.0
    out[_INTEGRATOR] = 0.0
    out[_PI_SAT] = 0.0
    return True


@kernel
def regulate(row: NDArray[np.float64], out: NDArray[np.float64]) -> tuple[bool, float]:
    """In a power state, everything before the motor step; ``(False, 0.0)``: stop before this tick.

    ``I2tLimiter.limit_a``, the demand's clamp, ``PiCurrentController.update`` with its anti-windup and
    ``PowerStage.terminal_voltage``. Returns ``(True, terminal voltage)``. Python's ``min``/``max`` are spelled as
    they choose (the first argument unless the second is strictly smaller/larger).
    """
    # I2tLimiter.limit_a
    cont = row[_CONT]
    peak = row[_PEAK]
    active = cont < peak and row[_MEAN_SQUARE] >= cont * cont
    if active != (row[_I2T_ACTIVE] != 0.0):
        return False, 0.0
    if active:
        limit = peak if peak < cont else cont
    else:
        limit = peak
    out[_LIMIT] = limit
    demand = row[_DEMAND]
    low = demand if demand < limit else limit
    neg_limit = -limit
    demand = low if low > neg_limit else neg_limit
    out[_CLAMPED] = demand
    # PiCurrentController.update and clamp_and_integrate
    supply = row[_SUPPLY]
    error = demand - row[_CURRENT]
    integrator = row[_INTEGRATOR]
    unclamped = row[_KP] * error + integrator
    if unclamped > supply:
        voltage = supply
        saturated = True
        integrate = error < 0.0
    elif unclamped < -supply:
        voltage = -supply
        saturated = True
        integrate = error > 0.0
    else:
        voltage = unclamped
        saturated = False
        integrate = True
    if integrate:
        integrator += row[_KI_T] * error
    if integrator > supply:
        integrator = supply
    elif integrator < -supply:
        integrator = -supply
    out[_INTEGRATOR] = integrator
    out[_PI_SAT] = 1.0 if saturated else 0.0
    # PowerStage.terminal_voltage (enabled)
    if voltage >= supply:
        terminal = supply
        out[_PS_SAT] = 1.0
    elif voltage <= -supply:
        terminal = -supply
        out[_PS_SAT] = 1.0
    else:
        terminal = voltage
        out[_PS_SAT] = 0.0
    return True, terminal


@kernel
def i2t_update(row: NDArray[np.float64], out: NDArray[np.float64], measured: float) -> None:
    """``I2tLimiter.update(measured)``: the mean square's first-order filter, the last step of a tick."""
    square = measured * measured
    out[_MEAN_SQUARE] = square + (row[_MEAN_SQUARE] - square) * row[_I2T_DECAY]


@kernel
def free_drive_tick(row: NDArray[np.float64], out: NDArray[np.float64]) -> bool:
    """One tick of a free-shaft drive from ``row`` into ``out`` (:data:`epos.drive.FREE_QUIET_LAYOUT`); False: stop
    before it.

    ``EposDrive._drive_step`` with the drive's own shaft: in a power state the regulator, ``DcMotor.step`` (the
    products of ``step_coefficients`` summed left to right), the end stops, the over-current compare and the I2t
    update; with the power stage off ``DcMotor.step_open_circuit`` (no end stops, as the drive does) and the I2t
    update.
    """
    measured = loop_start(row, out)
    load = row[_LOAD]
    i = row[_CURRENT]
    w = row[_OMEGA]
    if row[_POWERED] == 0.0:
        if not power_off(row, out):
            return False
        # DcMotor.step_open_circuit
        out[_CURRENT] = 0.0
        out[_OMEGA] = row[_OC_WW] * w + row[_OC_WL] * load
        out[_ANGLE] = row[_ANGLE] + (row[_OC_TW] * w + row[_OC_TL] * load)
        i2t_update(row, out, measured)
        return True
    ok, v = regulate(row, out)
    if not ok:
        return False
    # DcMotor.step
    new_i = row[_P_II] * i + row[_P_IW] * w + row[_G_IV] * v + row[_G_IL] * load
    new_w = row[_P_WI] * i + row[_P_WW] * w + row[_G_WV] * v + row[_G_WL] * load
    angle = row[_ANGLE] + (row[_P_TI] * i + row[_P_TW] * w + row[_G_TV] * v + row[_G_TL] * load)
    if row[_HAS_STOPS] != 0.0:
        # EposDrive._end_stops: max(0.0, w) and min(0.0, w) as Python picks them
        if angle < row[_STOP_LOW]:
            angle = row[_STOP_LOW]
            new_w = new_w if new_w > 0.0 else 0.0
        elif angle > row[_STOP_HIGH]:
            angle = row[_STOP_HIGH]
            new_w = new_w if new_w < 0.0 else 0.0
    if abs(new_i) > row[_OVERCURRENT]:
        return False
    out[_CURRENT] = new_i
    out[_OMEGA] = new_w
    out[_ANGLE] = angle
    i2t_update(row, out, measured)
    return True


@kernel
def free_quiet_ticks(drv: NDArray[np.float64], scratch: NDArray[np.float64], max_ticks: int) -> int:
    """Up to ``max_ticks`` quiet ticks of the free-shaft drives whose rows are ``drv`` (in and out).

    ``scratch`` is work space of ``drv``'s shape. A tick is committed for all drives or for none: the loop ends
    before the first tick that one drive cannot run here. Returns the number of ticks run.
    """
    n = drv.shape[0]
    width = drv.shape[1]
    ran = 0
    while ran < max_ticks:
        for k in range(n):
            if not free_drive_tick(drv[k], scratch[k]):
                return ran
        for k in range(n):
            for j in range(width):
                drv[k, j] = scratch[k, j]
        ran += 1
    return ran
