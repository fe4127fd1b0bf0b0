"""Least-squares estimates of the motor's parameters from what the guided tests recorded.

Current step -> winding resistance R and inductance L
-----------------------------------------------------
The host knows what the drive runs: the discrete PI current loop at T = 100 us with the gains of 0x60F6
(``canopen_dict.units``: u[k] = Kp e[k] + Ki T sum_{j<k} e[j]), driving the winding
L di/dt = u - R i - k_e w, with the shaft J dw/dt = k_t i - b w. :func:`simulate_current_step` runs that
model (zero-order hold, exact discretisation with ``scipy.linalg.expm``) for a step of the set value and
returns the current at each current-loop sample; :func:`fit_winding` adjusts R and L (k_t, k_e, J, b
held) until the simulated samples match the measured ones at the SYNC instants, by
``scipy.optimize.least_squares`` on log R and log L. What carries the information: the first sample after
the step is i[1] = b_d Kp e[0] with b_d = (1 - a)/R and a = exp(-R T / L); the decay of the following
samples gives a. How many loop samples lie between the SYNC at which the set value takes effect and the
TxPDO that shows the loop's sample 0 is not published for the EPOS2; the fit tries 0..3 and keeps the best
(on the emulator it is 1: the first sample that moves reads 0.655 A of a 1 A step, b_d Kp for the
catalogue winding, two SYNCs after the one that applied the RxPDO).

Velocity step -> inertia J and viscous friction b
-------------------------------------------------
J dw/dt = k_t i - b w, integrated from the first sample: k_t I_k = J (w_k - w_0) + b (theta_k - theta_0),
with I_k the running sum of the sampled current times the SYNC period, theta from 0x6064 and w_k from the
positions by a central difference (exact for a speed that changes linearly over two periods, and free of
0x606C's half-period lag). :func:`fit_mechanics` solves it by linear least squares over every sample: the
ramps determine J, the plateaus b.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm
from scipy.optimize import least_squares

from epos.motor.dc_motor import MotorParameters

__all__ = ["MechanicsFit", "WindingFit", "fit_mechanics", "fit_winding", "simulate_current_step"]

Array = NDArray[np.float64]
LOOP_PERIOD_S = 1e-4


def _discrete(m: MotorParameters, period_s: float) -> tuple[Array, Array]:
    a = np.array([[-m.resistance_ohm / m.inductance_h, -m.back_emf_v_s_rad / m.inductance_h],
                  [m.torque_constant_nm_a / m.rotor_inertia_kg_m2, -m.viscous_friction_nm_s_rad / m.rotor_inertia_kg_m2]])  # fmt: skip
    b = np.array([[1.0 / m.inductance_h], [0.0]])
    big = np.zeros((3, 3))
    big[:2, :2] = a * period_s
    big[:2, 2:] = b * period_s
    e = expm(big)
    return e[:2, :2], e[:2, 2]


def simulate_current(
    motor: MotorParameters, kp_v_per_a: float, ki_v_per_a_s: float, demand_a: Array, *,
    supply_v: float = 24.0, omega0_rad_s: float = 0.0, period_s: float = LOOP_PERIOD_S,
) -> Array:
    """The current at each loop sample for a set value ``demand_a[k]`` per sample, from i = 0 at ``omega0_rad_s``.

    The loop starts in its steady state at 0 A: the integrator holds the back-EMF, k_e w0.
    """
    ad, bd = _discrete(motor, period_s)
    a00, a01, a10, a11 = float(ad[0, 0]), float(ad[0, 1]), float(ad[1, 0]), float(ad[1, 1])
    b0, b1 = float(bd[0]), float(bd[1])
    i, w = 0.0, float(omega0_rad_s)
    integ = motor.back_emf_v_s_rad * w
    ki_t = ki_v_per_a_s * period_s
    out = np.empty(len(demand_a))
    for k, d in enumerate(demand_a):
        out[k] = i
        e = d - i
        u = max(-supply_v, min(supply_v, kp_v_per_a * e + integ))
        integ = max(-supply_v, min(supply_v, integ + ki_t * e))
        i, w = a00 * i + a01 * w + b0 * u, a10 * i + a11 * w + b1 * u
    return out


def simulate_current_step(
    motor: MotorParameters, kp_v_per_a: float, ki_v_per_a_s: float, step_a: float, samples: int, *,
    supply_v: float = 24.0, omega0_rad_s: float = 0.0, period_s: float = LOOP_PERIOD_S,
) -> Array:
    """The current at loop samples 0..samples-1 after a step of the set value from 0 to ``step_a`` at sample 0."""
    return simulate_current(motor, kp_v_per_a, ki_v_per_a_s, np.full(samples, float(step_a)), supply_v=supply_v,
                            omega0_rad_s=omega0_rad_s, period_s=period_s)  # fmt: skip


@dataclass(frozen=True)
class WindingFit:
    resistance_ohm: float
    inductance_h: float
    rms_residual_a: float
    samples: int
    delay: int = 0

    def as_dict(self) -> dict[str, float]:
        return {"resistance_ohm": self.resistance_ohm, "inductance_h": self.inductance_h,
                "rms_residual_a": self.rms_residual_a, "samples": float(self.samples), "delay": float(self.delay)}  # fmt: skip


def fit_winding(
    t_s: Array, current_a: Array, changes: Sequence[tuple[float, float]], motor: MotorParameters, kp_v_per_a: float,
    ki_v_per_a_s: float, *, supply_v: float = 24.0, omega0_rad_s: float = 0.0, delay: int | None = None,
) -> WindingFit:
    """R and L from a recorded current step (see the module docstring); ``motor`` gives k_t, k_e, J, b and the start.

    Parameters
    ----------
    t_s, current_a : arrays
        The samples (time of their SYNC, current 0x6078).
    changes : sequence of (t_s, set value in mA)
        Every change of the set value, at the time of the SYNC that applied it (``figures["changes"]`` of
        :func:`hil.commission.guided.current_step`); the fit covers the samples from the first change on.
    delay : int, optional
        Loop samples between an applying SYNC and the loop's sample of the change; None: tried 0..3, the
        best kept. One step sampled every 100-300 us decides it; at 500 us and slower the 0.3 ms transient
        falls between two samples and several (R, L, delay) fit equally well, unless the step is repeated with
        shifted samples (``current_step(repeats=...)``, the default when the SYNCs come late) or the delay is
        given.
    """
    if not changes:
        raise ValueError("no set-value change to fit")
    t0 = float(changes[0][0])
    n_change = [int(round((t - t0) / LOOP_PERIOD_S)) for t, _ in changes]
    keep = (t_s >= t0 - 1e-9) & np.isfinite(current_a)
    if keep.sum() < 3:
        raise ValueError("no current samples after the step to fit")
    base_idx = np.round((t_s[keep] - t0) / LOOP_PERIOD_S).astype(int)
    measured = current_a[keep]
    n = int(base_idx.max()) + 1
    demand = np.zeros(n)
    for k, (_, value_ma) in zip(n_change, changes):
        demand[k:] = value_ma * 1e-3
    best: WindingFit | None = None
    for d in range(4) if delay is None else (delay,):
        idx = base_idx - d
        ok = idx >= 0
        if ok.sum() < 3:
            continue

        def residual(p: Array, idx: Array = idx[ok], y: Array = measured[ok]) -> Array:
            m = MotorParameters(math.exp(p[0]), math.exp(p[1]), motor.torque_constant_nm_a, motor.back_emf_v_s_rad,
                                motor.rotor_inertia_kg_m2, motor.viscous_friction_nm_s_rad)  # fmt: skip
            return simulate_current(m, kp_v_per_a, ki_v_per_a_s, demand, supply_v=supply_v, omega0_rad_s=omega0_rad_s)[idx] - y

        sol = least_squares(residual, np.log([motor.resistance_ohm, motor.inductance_h]), xtol=1e-12, ftol=1e-12, gtol=1e-12)
        r = residual(sol.x)
        fitted = WindingFit(float(math.exp(sol.x[0])), float(math.exp(sol.x[1])), float(np.sqrt(np.mean(r**2))), int(ok.sum()), d)
        if best is None or fitted.rms_residual_a < best.rms_residual_a:
            best = fitted
    if best is None:
        raise ValueError("no current samples after the step to fit")
    return best


@dataclass(frozen=True)
class MechanicsFit:
    rotor_inertia_kg_m2: float
    viscous_friction_nm_s_rad: float
    rms_residual_nm_s: float
    samples: int

    def as_dict(self) -> dict[str, float]:
        return {"rotor_inertia_kg_m2": self.rotor_inertia_kg_m2, "viscous_friction_nm_s_rad": self.viscous_friction_nm_s_rad,
                "rms_residual_nm_s": self.rms_residual_nm_s, "samples": float(self.samples)}  # fmt: skip


def fit_mechanics(t_s: Array, current_a: Array, position_rad: Array, torque_constant_nm_a: float) -> MechanicsFit:
    """J and b from a recorded velocity step (see the module docstring)."""
    ok = np.isfinite(current_a) & np.isfinite(position_rad)
    t, i, th = t_s[ok], current_a[ok], position_rad[ok]
    dt = np.diff(t)
    impulse = np.concatenate([[0.0], np.cumsum(i[1:] * dt)]) * torque_constant_nm_a
    w = np.full_like(th, np.nan)
    w[1:-1] = (th[2:] - th[:-2]) / (t[2:] - t[:-2])
    rows = np.isfinite(w)
    rows[:2] = False
    w0 = w[rows][0]
    a = np.column_stack([w[rows] - w0, th[rows] - th[rows][0]])
    y = impulse[rows] - impulse[rows][0]
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = a @ coef - y
    return MechanicsFit(float(coef[0]), float(coef[1]), float(np.sqrt(np.mean(resid**2))), int(rows.sum()))
