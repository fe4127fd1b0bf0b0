"""Current limitation of the EPOS2: the peak limit 0x6410:02 and the I2t limit to 0x6410:01.

The drive may drive the motor up to the output (peak) current limit, but only for as long as
the winding's thermal budget allows; then it limits the current to the continuous current
limit and sets statusword bit 11 "internal limit active" (reference 4.3, 10.1).
"""

from __future__ import annotations

import math


class I2tLimiter:
    """First-order thermal image of the winding, driving the current limit.

    Parameters
    ----------
    period_us : int
        Sample period (the current-loop period, 100 us).

    Notes
    -----
    The thermal state ``m`` is the low-passed square of the current, with the winding's
    thermal time constant ``tau`` (0x6410:05, units of 100 ms), updated exactly for a
    current held over one period::

        m[k+1] = i[k]^2 + (m[k] - i[k]^2) * exp(-T / tau)

    While ``m`` is below ``I_cont^2`` the limit is the peak current ``I_peak``; once it
    reaches ``I_cont^2`` the limit drops to ``I_cont`` (``m`` then cannot rise further) and
    is released when ``m`` falls back below ``I_cont^2``. From a cold winding a constant
    current ``I > I_cont`` is thus allowed for ``t = -tau ln(1 - I_cont^2 / I^2)``.

    EPOS2-UNCONFIRMED: maxon describes the I2t limitation but not its exact law; this is
    the usual first-order thermal model with the winding time constant.
    """

    def __init__(self, period_us: int = 100) -> None:
        self.period_s = period_us * 1e-6
        self.mean_square_a2 = 0.0
        self.active = False
        self._tau_s = math.nan
        self._decay = 0.0

    def reset(self) -> None:
        """Power-on: a cold winding."""
        self.mean_square_a2 = 0.0
        self.active = False

    @property
    def decay(self) -> float:
        """The per-sample decay :meth:`update` applies now (the one :meth:`limit_a` last cached; 0 before)."""
        return self._decay

    def decay_for(self, tau_s: float) -> float:
        """The per-sample decay of the mean square for the time constant ``tau_s`` (cached as :meth:`limit_a`
        caches it: calling this first changes nothing that :meth:`limit_a` would not)."""
        if tau_s != self._tau_s:
            self._tau_s = tau_s
            self._decay = math.exp(-self.period_s / tau_s)
        return self._decay

    def limit_a(self, peak_a: float, continuous_a: float, tau_s: float) -> float:
        """The current limit for the next sample."""
        if tau_s != self._tau_s:
            self._tau_s = tau_s
            self._decay = math.exp(-self.period_s / tau_s)
        self.active = continuous_a < peak_a and self.mean_square_a2 >= continuous_a * continuous_a
        return min(continuous_a, peak_a) if self.active else peak_a

    def update(self, current_a: float) -> None:
        """Account for the current that flowed during the last sample."""
        square = current_a * current_a
        self.mean_square_a2 = square + (self.mean_square_a2 - square) * self._decay
