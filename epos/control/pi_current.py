"""Discrete PI current controller of the drive, with voltage saturation and anti-windup."""

from __future__ import annotations

import math

from epos.errors import ConfigError

from .anti_windup import clamp_and_integrate

__all__ = ["PiCurrentController"]


def _require_gain(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0.0:
        raise ConfigError(f"{name} must be a non-negative finite number, got {value!r}")


class PiCurrentController:
    """Parallel-form discrete PI controller from current error to terminal-voltage demand.

    Parameters
    ----------
    kp_v_per_a : float
        Proportional gain K_p, V/A, >= 0.
    ki_v_per_a_s : float
        Integral gain K_i (parallel form), V/(A s), >= 0.
    period_us : int, default 100
        Sample period T (10 kHz on the EPOS2, reference 7.1).

    Attributes
    ----------
    integrator_v : float
        Integrator state x, V.
    saturated : bool
        Whether the last output was clamped to the voltage limit.
    period_us : int
        As given.

    Raises
    ------
    epos.errors.ConfigError
        If a gain is negative or not finite, or `period_us` is not a positive integer.

    Notes
    -----
    With e[k] = i_demand[k] - i_measured[k]:

    .. math::

        u[k] = \\operatorname{sat}_{V}\\!\\left(K_p e[k] + x[k]\\right), \\qquad
        x[k+1] = \\operatorname{sat}_{V}\\!\\left(x[k] + K_i T e[k]\\right),

    where sat_V clamps to +-limit_v. Unsaturated, this is exactly

    .. math::

        G_{cd}(z) = \\frac{U(z)}{E(z)} = K_p + \\frac{K_i T}{z - 1}
                  = \\frac{K_p z + (K_i T - K_p)}{z - 1},

    the form of seed 003 eq. 74-75 (x = K_p, y = K_i T - K_p), with no computation delay: u[k] uses the
    current sampled at k, as the seed's design assumes. With the seed's controller 0.6444 z - 0.4208,
    K_p = 0.6444 V/A and K_i = 0.2236 / T = 2236 V/(A s).

    Anti-windup, two layers: conditional integration (when the unclamped output lies beyond a limit, an
    error of the same sign is not integrated, an error pulling the output back is), and the integrator state
    itself clamped to +-limit_v so that it can never hold more than the stage can deliver.

    EPOS2-UNCONFIRMED: the EPOS2's internal regulator structure (computation delay, fixed-point scaling,
    its anti-windup law) is not published; this is the seed's idealised design.
    """

    __slots__ = ("_kp_v_per_a", "_ki_v_per_a_s", "_ki_t_v_per_a", "period_us", "integrator_v", "saturated")

    def __init__(self, kp_v_per_a: float, ki_v_per_a_s: float, period_us: int = 100) -> None:
        if isinstance(period_us, bool) or not isinstance(period_us, int) or period_us <= 0:
            raise ConfigError(f"period_us must be a positive integer number of microseconds, got {period_us!r}")
        self.period_us = period_us
        self._kp_v_per_a = 0.0
        self._ki_v_per_a_s = 0.0
        self._ki_t_v_per_a = 0.0
        self.set_gains(kp_v_per_a, ki_v_per_a_s)
        self.integrator_v = 0.0
        self.saturated = False

    @property
    def kp_v_per_a(self) -> float:
        """Proportional gain K_p, V/A."""
        return self._kp_v_per_a

    @property
    def ki_v_per_a_s(self) -> float:
        """Integral gain K_i, V/(A s)."""
        return self._ki_v_per_a_s

    def set_gains(self, kp_v_per_a: float, ki_v_per_a_s: float) -> None:
        """Change the gains; the integrator state is kept.

        Parameters
        ----------
        kp_v_per_a : float
            Proportional gain K_p, V/A, >= 0.
        ki_v_per_a_s : float
            Integral gain K_i, V/(A s), >= 0.

        Raises
        ------
        epos.errors.ConfigError
            If a gain is negative or not finite (the gains are then unchanged).
        """
        _require_gain("kp_v_per_a", kp_v_per_a)
        _require_gain("ki_v_per_a_s", ki_v_per_a_s)
        self._kp_v_per_a = float(kp_v_per_a)
        self._ki_v_per_a_s = float(ki_v_per_a_s)
        self._ki_t_v_per_a = float(ki_v_per_a_s) * self.period_us * 1e-6

    @property
    def sample_gains(self) -> tuple[float, float]:
        """``(kp, ki T)``: the proportional gain and the integrator's increment per volt of error and sample
        (what :meth:`update` uses; for a compiled loop that must repeat it bit for bit)."""
        return self._kp_v_per_a, self._ki_t_v_per_a

    def reset(self, integrator_v: float = 0.0) -> None:
        """Set the integrator state (0 by default) and clear ``saturated``.

        Parameters
        ----------
        integrator_v : float, default 0.0
            New integrator state, V.
        """
        self.integrator_v = float(integrator_v)
        self.saturated = False

    def update(self, demand_a: float, measured_a: float, limit_v: float) -> float:
        """Run one controller sample.

        Parameters
        ----------
        demand_a : float
            Current demand.
        measured_a : float
            Current measured at this sample.
        limit_v : float
            Voltage limit (normally the supply voltage), > 0.

        Returns
        -------
        float
            Voltage demand, within +-limit_v.

        Raises
        ------
        ValueError
            If `limit_v` is not > 0.
        """
        if not limit_v > 0.0:
            raise ValueError(f"limit_v must be > 0, got {limit_v!r}")
        error_a = demand_a - measured_a
        integrator_v = self.integrator_v
        unclamped_v = self._kp_v_per_a * error_a + integrator_v
        output_v, integrator_v, self.saturated = clamp_and_integrate(unclamped_v, error_a, integrator_v, self._ki_t_v_per_a, limit_v)
        self.integrator_v = integrator_v
        return output_v
