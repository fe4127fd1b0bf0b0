"""Incremental quadrature encoder, the EPOS2 velocity measurement from it, and the averaged-current filter.

Quantities leave these classes in the drive's own resolution (integer quadcounts, integer rpm) because that
quantisation is what a host sees on the bus (reference 7.1); the SI angle and speed stay in the motor model.
"""

from __future__ import annotations

import math
from typing import ClassVar

from epos.errors import ConfigError

__all__ = ["CurrentAverager", "IncrementalEncoder", "VelocityMeter", "wrap_int32"]

_INT32_SPAN = 1 << 32
_INT32_HALF = 1 << 31
_TWO_PI = 2.0 * math.pi
_AVERAGING_COEFFICIENT = 2.0**-5  # lambda of the 0x2027 filter (reference 7.1)


def wrap_int32(value: int) -> int:
    """Wrap an integer to the two's-complement INT32 range, as a 32-bit position counter overflows.

    Parameters
    ----------
    value : int
        Any integer.

    Returns
    -------
    int
        The value modulo 2**32, in [-2**31, 2**31 - 1].

    Notes
    -----
    EPOS2-UNCONFIRMED: the position actual value (0x6064, INT32) is assumed to wrap around modulo 2**32 on
    overflow rather than saturate or fault; the EPOS2 behaviour at overflow was not found.
    """
    return ((value + _INT32_HALF) % _INT32_SPAN) - _INT32_HALF


def _require_positive_int(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")


class IncrementalEncoder:
    """Incremental encoder with quadrature decoding (4 counts per line).

    Parameters
    ----------
    lines : int, default 500
        Lines (pulses) per turn per channel; 500 for the HEDL-5540 on the RE 40 (reference 10.2).
    inverted : bool, default False
        Counting direction reversed (channels A and B swapped).

    Attributes
    ----------
    lines : int
        As given.
    inverted : bool
        As given.
    counts_per_turn : int
        Quadcounts per shaft turn, 4 * lines (2000 for 500 lines).
    counts_per_rad : float
        counts_per_turn / (2 pi), the factor :meth:`count` floors the angle with.

    Raises
    ------
    epos.errors.ConfigError
        If `lines` is not a positive integer.

    Notes
    -----
    The counter is zero at angle 0 and edges sit at angle = 2 pi n / cpt:

    .. math::

        c(\\theta) = \\left\\lfloor \\frac{\\theta \\, \\mathrm{cpt}}{2 \\pi} \\right\\rfloor,
        \\qquad c_{inverted}(\\theta) = -c(\\theta),

    so an inverted encoder passes the same physical edges, counting the other way. Floor, not truncation:
    the count just below angle 0 is -1, so quantisation is the same on both sides of zero.
    """

    __slots__ = ("lines", "inverted", "counts_per_turn", "counts_per_rad")

    def __init__(self, lines: int = 500, inverted: bool = False) -> None:
        _require_positive_int("lines", lines)
        self.lines = lines
        self.inverted = inverted
        self.counts_per_turn = 4 * lines
        self.counts_per_rad = self.counts_per_turn / _TWO_PI

    def count(self, angle_rad: float) -> int:
        """Unwrapped quadcount for a shaft angle.

        Parameters
        ----------
        angle_rad : float
            Shaft angle (unwrapped, finite).

        Returns
        -------
        int
            floor(angle * cpt / 2 pi), negated when inverted.
        """
        counts = math.floor(angle_rad * self.counts_per_rad)
        return -counts if self.inverted else counts

    def position_actual_qc(self, angle_rad: float) -> int:
        """Quadcount as the 32-bit position counter shows it (the 0x6064 position actual value).

        Parameters
        ----------
        angle_rad : float
            Shaft angle (unwrapped, finite).

        Returns
        -------
        int
            :meth:`count` wrapped by :func:`wrap_int32`.
        """
        return wrap_int32(self.count(angle_rad))


class VelocityMeter:
    """Speed from encoder count differences over a fixed period (0x606C in rpm, 0x6069 in qc/s).

    Parameters
    ----------
    counts_per_turn : int
        Quadcounts per shaft turn.
    period_us : int, default 1000
        Sample period (the 1 kHz velocity-loop rate, reference 7.1).

    Attributes
    ----------
    rpm : int
        Velocity actual value (0x606C), rpm, truncated toward zero.
    qc_per_s : int
        Velocity sensor actual value (0x6069), quadcounts per second, truncated toward zero.

    Raises
    ------
    epos.errors.ConfigError
        If `counts_per_turn` or `period_us` is not a positive integer.

    Notes
    -----
    With dc = c[k] - c[k-1] (wrapped to INT32, so a counter overflow between two samples is harmless):

    .. math::

        n_{rpm} = \\operatorname{trunc}\\!\\left(\\frac{60 \\, dc}{\\mathrm{cpt} \\, T}\\right), \\qquad
        n_{qc/s} = \\operatorname{trunc}\\!\\left(\\frac{dc}{T}\\right),

    computed in exact integer arithmetic. For 2000 qc/turn and T = 1 ms one count per period is 30 rpm, the
    resolution reference 7.1 gives for the EPOS without pulse-time measurement (0x2008 bit 3 = 0).
    EPOS2-UNCONFIRMED: truncation toward zero (the reference gives the resolution, not the rounding), and
    the first sample after construction or :meth:`reset` reads 0.
    """

    __slots__ = ("counts_per_turn", "period_us", "rpm", "qc_per_s", "_previous_count")

    def __init__(self, counts_per_turn: int, period_us: int = 1000) -> None:
        _require_positive_int("counts_per_turn", counts_per_turn)
        _require_positive_int("period_us", period_us)
        self.counts_per_turn = counts_per_turn
        self.period_us = period_us
        self.rpm = 0
        self.qc_per_s = 0
        self._previous_count: int | None = None

    def reset(self) -> None:
        """Forget the previous count; the next :meth:`update` reads 0."""
        self._previous_count = None
        self.rpm = 0
        self.qc_per_s = 0

    def update(self, count: int) -> None:
        """Take one sample of the position counter (call once per period).

        Parameters
        ----------
        count : int
            Position counter (quadcounts; wrapped INT32 or unwrapped).
        """
        previous = self._previous_count
        self._previous_count = count
        if previous is None:
            self.rpm = 0
            self.qc_per_s = 0
            return
        delta = wrap_int32(count - previous)
        self.rpm = _divide_toward_zero(delta * 60_000_000, self.counts_per_turn * self.period_us)
        self.qc_per_s = _divide_toward_zero(delta * 1_000_000, self.period_us)


def _divide_toward_zero(numerator: int, denominator: int) -> int:
    """Integer quotient truncated toward zero (denominator > 0)."""
    quotient = abs(numerator) // denominator
    return quotient if numerator >= 0 else -quotient


class CurrentAverager:
    """First-order low pass of the measured current (the 0x2027 current actual value averaged).

    Attributes
    ----------
    current_a : float
        Filter output, A (0 after construction and :meth:`reset`).
    COEFFICIENT : float
        lambda = 2**-5.

    Notes
    -----
    Per 100 us current sample x (reference 7.1: lambda = 2**-5, Ts = 0.1 ms):

    .. math::

        y[k+1] = y[k] + \\lambda (x[k] - y[k]), \\qquad \\lambda = 2^{-5},

    a pole at 1 - 2**-5, i.e. a cut-off of -ln(1 - 2**-5) / (2 pi Ts) ~ 50.5 Hz, the 50 Hz of the reference.
    EPOS2-UNCONFIRMED: computed in floating point on the SI current; the drive's fixed-point arithmetic
    and its rounding are not modelled.
    """

    __slots__ = ("current_a",)

    COEFFICIENT: ClassVar[float] = _AVERAGING_COEFFICIENT

    def __init__(self) -> None:
        self.current_a = 0.0

    def reset(self, current_a: float = 0.0) -> None:
        """Set the filter state.

        Parameters
        ----------
        current_a : float, default 0.0
            New output value.
        """
        self.current_a = current_a

    def update(self, current_a: float) -> None:
        """Feed one 100 us sample of the measured current.

        Parameters
        ----------
        current_a : float
            Measured winding current.
        """
        self.current_a += (current_a - self.current_a) * _AVERAGING_COEFFICIENT
