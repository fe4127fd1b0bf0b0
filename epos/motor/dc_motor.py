"""Brushed DC motor (winding R-L-k_t-k_e plus rotor), discretised exactly at the current-loop period.

The model is seed 003, eq. 65-68, with the rotor and gearhead inertia lumped on the motor shaft. The
zero-order-hold discretisation is computed once at construction (:func:`epos.motor.discretise.zoh`), so a
step is a handful of float multiply-adds and stays exact and stable at any period (STYLE 4.4 item 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Self

import numpy as np
from numpy.typing import NDArray

from epos.errors import ConfigError
from epos.motor.discretise import zoh

__all__ = ["DcMotor", "MotorParameters"]


def _require_positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0.0:
        raise ConfigError(f"motor parameter {name} must be a positive finite number, got {value!r}")


def _require_period_us(period_us: int) -> None:
    if isinstance(period_us, bool) or not isinstance(period_us, int) or period_us <= 0:
        raise ConfigError(f"period_us must be a positive integer number of microseconds, got {period_us!r}")


@dataclass(frozen=True, slots=True)
class MotorParameters:
    """Electrical and mechanical data of a brushed DC motor, SI units.

    Parameters
    ----------
    resistance_ohm : float
        Terminal resistance R, > 0.
    inductance_h : float
        Terminal inductance L, > 0.
    torque_constant_nm_a : float
        Torque constant k_t, > 0.
    back_emf_v_s_rad : float
        Back-EMF (speed) constant k_e, > 0.
    rotor_inertia_kg_m2 : float
        Inertia J on the motor shaft (rotor plus whatever is lumped with it, e.g. the gearhead), > 0.
    viscous_friction_nm_s_rad : float, default 0.0
        Viscous friction coefficient b on the motor shaft, >= 0.

    Raises
    ------
    epos.errors.ConfigError
        (a ``ValueError``) naming the first parameter that is not finite and positive (b: non-negative).
    """

    resistance_ohm: float
    inductance_h: float
    torque_constant_nm_a: float
    back_emf_v_s_rad: float
    rotor_inertia_kg_m2: float
    viscous_friction_nm_s_rad: float = 0.0

    def __post_init__(self) -> None:
        _require_positive("resistance_ohm", self.resistance_ohm)
        _require_positive("inductance_h", self.inductance_h)
        _require_positive("torque_constant_nm_a", self.torque_constant_nm_a)
        _require_positive("back_emf_v_s_rad", self.back_emf_v_s_rad)
        _require_positive("rotor_inertia_kg_m2", self.rotor_inertia_kg_m2)
        b = self.viscous_friction_nm_s_rad
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not math.isfinite(b) or b < 0.0:
            raise ConfigError(
                f"motor parameter viscous_friction_nm_s_rad must be a non-negative finite number, got {b!r}"
            )

    @classmethod
    def maxon_148867(cls) -> Self:
        """Maxon RE 40 148867 (24 V, 150 W) with the inertia of the GP 42 C 43:1 gearhead lumped on the rotor.

        Returns
        -------
        MotorParameters
            R = 0.299 ohm, L = 0.0823 mH, k_t = 30.2 mN m/A, k_e = 30.124 mV s/rad,
            J = 142 + 15 g cm^2 = 157e-7 kg m^2, b = 0.

        Notes
        -----
        The values are those of seed 003 section 3.1.2.2 (which takes them from the maxon catalogue; see
        reference section 10 for their provenance). The seed assumes b = 0 because the catalogue gives no
        viscous friction.
        """
        return cls(
            resistance_ohm=0.299,
            inductance_h=0.0823e-3,
            torque_constant_nm_a=30.2e-3,
            back_emf_v_s_rad=30.124e-3,
            rotor_inertia_kg_m2=(142.0 + 15.0) * 1e-7,  # g cm^2 -> kg m^2: 1 g cm^2 = 1e-7 kg m^2
            viscous_friction_nm_s_rad=0.0,
        )

    def state_matrices(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Continuous-time matrices of the full model.

        Returns
        -------
        a : NDArray[np.float64], shape (3, 3)
            State matrix for x = [current_a, omega_rad_s, angle_rad].
        b : NDArray[np.float64], shape (3, 2)
            Input matrix for u = [voltage_v, load_torque_nm].

        Notes
        -----
        See :class:`DcMotor` for the equations.
        """
        r = self.resistance_ohm
        inductance = self.inductance_h
        kt = self.torque_constant_nm_a
        ke = self.back_emf_v_s_rad
        j = self.rotor_inertia_kg_m2
        friction = self.viscous_friction_nm_s_rad
        a = np.array(
            [
                [-r / inductance, -ke / inductance, 0.0],
                [kt / j, -friction / j, 0.0],
                [0.0, 1.0, 0.0],
            ]
        )
        b = np.array(
            [
                [1.0 / inductance, 0.0],
                [0.0, -1.0 / j],
                [0.0, 0.0],
            ]
        )
        return a, b


class DcMotor:
    """Brushed DC motor with a free shaft, stepped exactly with zero-order-held inputs.

    Parameters
    ----------
    params : MotorParameters
        Motor data.
    period_us : int, default 100
        Step period in microseconds (the current-loop period, 10 kHz on the EPOS2).

    Attributes
    ----------
    current_a : float
        Winding current i (positive current gives positive torque).
    omega_rad_s : float
        Shaft speed w.
    angle_rad : float
        Shaft angle theta (unwrapped).

    Raises
    ------
    epos.errors.ConfigError
        If `period_us` is not a positive integer.

    Notes
    -----
    Continuous model (seed 003, eq. 65-68; load torque on the motor shaft):

    .. math::

        L \\frac{di}{dt} = v - R i - k_e \\omega, \\qquad
        J \\frac{d\\omega}{dt} = k_t i - b \\omega - \\tau_{load}, \\qquad
        \\frac{d\\theta}{dt} = \\omega,

    so a positive load torque opposes positive motion. With x = [i, w, theta], u = [v, tau_load] held over
    each period T, :meth:`step` applies the exact discretisation x[k+1] = Phi x[k] + Gamma u[k],
    Phi = e^{AT}, Gamma = int_0^T e^{A s} ds B. The angle does not feed back into i or w, so its column
    of Phi is [0, 0, 1] and is applied structurally.

    A disabled power stage leaves the winding open (i = 0): :meth:`step_open_circuit` then integrates only
    J dw/dt = -b w - tau_load, dtheta/dt = w, again exactly. For a mechanical model outside this class,
    :meth:`step_electrical` integrates the winding alone with the speed held over the step:
    i[k+1] = e^{-RT/L} i[k] + (1 - e^{-RT/L}) (v - k_e w) / R.
    """

    __slots__ = (
        "params",
        "period_us",
        "current_a",
        "omega_rad_s",
        "angle_rad",
        "_torque_constant_nm_a",
        "_back_emf_v_s_rad",
        "_p_ii", "_p_iw", "_p_wi", "_p_ww", "_p_ti", "_p_tw",
        "_g_iv", "_g_il", "_g_wv", "_g_wl", "_g_tv", "_g_tl",
        "_oc_ww", "_oc_wl", "_oc_tw", "_oc_tl",
        "_el_decay", "_el_gain", "_el_mean_i", "_el_mean_u",
    )

    def __init__(self, params: MotorParameters, period_us: int = 100) -> None:
        _require_period_us(period_us)
        self.params = params
        self.period_us = period_us
        self.current_a = 0.0
        self.omega_rad_s = 0.0
        self.angle_rad = 0.0
        self._torque_constant_nm_a = float(params.torque_constant_nm_a)
        self._back_emf_v_s_rad = float(params.back_emf_v_s_rad)
        period_s = period_us * 1e-6

        # Full model. Coefficients are stored as Python floats: one step is then pure float arithmetic.
        a, b = params.state_matrices()
        phi, gamma = zoh(a, b, period_s)
        self._p_ii, self._p_iw = float(phi[0, 0]), float(phi[0, 1])
        self._p_wi, self._p_ww = float(phi[1, 0]), float(phi[1, 1])
        self._p_ti, self._p_tw = float(phi[2, 0]), float(phi[2, 1])
        self._g_iv, self._g_il = float(gamma[0, 0]), float(gamma[0, 1])
        self._g_wv, self._g_wl = float(gamma[1, 0]), float(gamma[1, 1])
        self._g_tv, self._g_tl = float(gamma[2, 0]), float(gamma[2, 1])

        # Open winding: mechanical subsystem x = [w, theta], u = [tau_load].
        j = params.rotor_inertia_kg_m2
        a_mech = np.array([[-params.viscous_friction_nm_s_rad / j, 0.0], [1.0, 0.0]])
        b_mech = np.array([[-1.0 / j], [0.0]])
        phi_m, gamma_m = zoh(a_mech, b_mech, period_s)
        self._oc_ww, self._oc_tw = float(phi_m[0, 0]), float(phi_m[1, 0])
        self._oc_wl, self._oc_tl = float(gamma_m[0, 0]), float(gamma_m[1, 0])

        # Winding alone, speed held: first order, closed form (expm1 keeps the gain accurate for small R T/L).
        x = params.resistance_ohm * period_s / params.inductance_h
        self._el_decay = math.exp(-x)
        self._el_gain = -math.expm1(-x) / params.resistance_ohm
        # Mean current over the step: m i[k] + (1 - m) (v - k_e w) / R with m = (1 - e^{-x}) / x.
        mean_weight = -math.expm1(-x) / x
        self._el_mean_i = mean_weight
        self._el_mean_u = (1.0 - mean_weight) / params.resistance_ohm

    @property
    def torque_nm(self) -> float:
        """Electromagnetic torque k_t i on the shaft, N m."""
        return self._torque_constant_nm_a * self.current_a

    def step(self, voltage_v: float, load_torque_nm: float) -> None:
        """Advance one period with terminal voltage and load torque held (power stage enabled).

        Parameters
        ----------
        voltage_v : float
            Terminal voltage v applied over the period.
        load_torque_nm : float
            Load torque on the motor shaft, opposing positive motion, held over the period.

        Notes
        -----
        x[k+1] = Phi x[k] + Gamma [v, tau_load]^T, exact for zero-order-held inputs (see the class Notes).
        """
        i = self.current_a
        w = self.omega_rad_s
        self.current_a = self._p_ii * i + self._p_iw * w + self._g_iv * voltage_v + self._g_il * load_torque_nm
        self.omega_rad_s = self._p_wi * i + self._p_ww * w + self._g_wv * voltage_v + self._g_wl * load_torque_nm
        self.angle_rad += self._p_ti * i + self._p_tw * w + self._g_tv * voltage_v + self._g_tl * load_torque_nm

    def step_open_circuit(self, load_torque_nm: float) -> None:
        """Advance one period with the winding open (power stage disabled): i = 0, the shaft coasts.

        Parameters
        ----------
        load_torque_nm : float
            Load torque on the motor shaft, opposing positive motion, held over the period.

        Notes
        -----
        J dw/dt = -b w - tau_load, dtheta/dt = w, discretised exactly; with b = 0 this is
        w[k+1] = w[k] - tau T / J and theta[k+1] = theta[k] + w[k] T - tau T^2 / (2 J).
        The current is set to 0 at the start of the step: the model neglects the few microseconds in which
        the winding's stored energy is returned through the bridge diodes.
        """
        w = self.omega_rad_s
        self.current_a = 0.0
        self.omega_rad_s = self._oc_ww * w + self._oc_wl * load_torque_nm
        self.angle_rad += self._oc_tw * w + self._oc_tl * load_torque_nm

    @property
    def step_coefficients(self) -> tuple[float, ...]:
        """The 12 constants :meth:`step` uses, row by row of ``[Phi | Gamma]`` without the angle column:
        ``(Phi_ii, Phi_iw, Gamma_iv, Gamma_il, Phi_wi, Phi_ww, Gamma_wv, Gamma_wl, Phi_ti, Phi_tw, Gamma_tv,
        Gamma_tl)`` (``i``: current, ``w``: speed, ``t``: angle; ``v``: voltage, ``l``: load torque), for a
        compiled loop that must repeat :meth:`step` bit for bit (the same products, summed left to right)."""
        return (
            self._p_ii, self._p_iw, self._g_iv, self._g_il,
            self._p_wi, self._p_ww, self._g_wv, self._g_wl,
            self._p_ti, self._p_tw, self._g_tv, self._g_tl,
        )  # fmt: skip

    @property
    def open_circuit_coefficients(self) -> tuple[float, float, float, float]:
        """The 4 constants :meth:`step_open_circuit` uses: ``(Phi_ww, Gamma_wl, Phi_tw, Gamma_tl)`` of the
        open winding's mechanical subsystem, in that order (same use as :attr:`step_coefficients`)."""
        return self._oc_ww, self._oc_wl, self._oc_tw, self._oc_tl

    @property
    def electrical_coefficients(self) -> tuple[float, float, float, float, float]:
        """``(k_e, e^-x, (1 - e^-x) / R, m, (1 - m) / R)``: the constants :meth:`step_electrical` uses, in that
        order (for a compiled loop that must repeat it bit for bit)."""
        return self._back_emf_v_s_rad, self._el_decay, self._el_gain, self._el_mean_i, self._el_mean_u

    def step_electrical(self, voltage_v: float, omega_rad_s: float) -> float:
        """Advance the winding current one period with voltage and shaft speed held.

        For use with an external mechanical model that owns the shaft: ``omega_rad_s`` and ``angle_rad`` of
        this object are left unchanged.

        Parameters
        ----------
        voltage_v : float
            Terminal voltage v applied over the period.
        omega_rad_s : float
            Shaft speed w, assumed constant over the period.

        Returns
        -------
        float
            The mean current over the period, A: ``k_t`` times it is the mean electromagnetic torque, whose
            impulse over the period is exactly the one the winding delivered to the shaft.

        Notes
        -----
        L di/dt = v - R i - k_e w with v, w constant and x = R T / L gives exactly

        .. math::

            i[k+1] = e^{-x} i[k] + \\frac{1 - e^{-x}}{R} (v - k_e \\omega), \\qquad
            \\bar{i} = \\frac{1}{T} \\int_0^T i \\, dt = m \\, i[k] + (1 - m) \\frac{v - k_e \\omega}{R},
            \\quad m = \\frac{1 - e^{-x}}{x}.
        """
        i = self.current_a
        drive_v = voltage_v - self._back_emf_v_s_rad * omega_rad_s
        self.current_a = self._el_decay * i + self._el_gain * drive_v
        return self._el_mean_i * i + self._el_mean_u * drive_v
