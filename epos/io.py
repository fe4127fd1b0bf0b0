"""The EPOS2's digital inputs as a scenario wires them: home switch, limit switches, mechanical stops.

A real drive reads its switches on its digital inputs; the emulator computes them from the motor shaft
angle, so a scenario places each switch at a shaft position. Positions are given in quadcounts of a
``counts_per_turn`` encoder counted from shaft angle 0 (the free shaft's angle at power-on, or the angle
given to :meth:`epos.EposDrive.attach_shaft`): they are physical places, unaffected by homing (which only
redefines 0x6064) or by a later change of 0x2210:01.

The functionalities appear in 0x2071:01 (reference 2.8): bit 0 negative limit switch, bit 1 positive limit
switch, bit 2 home switch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ConfigError

__all__ = ["HOME_SWITCH_BIT", "NEGATIVE_LIMIT_BIT", "POSITIVE_LIMIT_BIT", "DigitalInputs", "SwitchLayout"]

NEGATIVE_LIMIT_BIT = 0x0001
"""0x2071:01 bit 0: negative limit switch (reference 2.8)."""
POSITIVE_LIMIT_BIT = 0x0002
"""0x2071:01 bit 1: positive limit switch."""
HOME_SWITCH_BIT = 0x0004
"""0x2071:01 bit 2: home switch."""


@dataclass(frozen=True, slots=True)
class SwitchLayout:
    """Where the switches (and, for the free shaft, the mechanical end stops) sit on the motor shaft.

    Attributes
    ----------
    home_qc : int or None
        Lower edge of the home switch's cam: the switch is active from here up to
        ``home_qc + home_width_qc`` (None: no home switch).
    home_width_qc : int or None
        Width of the cam; None: the switch stays active for every position above ``home_qc``.
    negative_limit_qc : int or None
        The negative limit switch is active at and below this position.
    positive_limit_qc : int or None
        The positive limit switch is active at and above this position.
    negative_stop_qc, positive_stop_qc : int or None
        Mechanical end stops of the drive's own free shaft (the current-threshold homing methods -1..-4
        find them): the shaft cannot pass them and stops dead there. An external mechanical model
        (:meth:`epos.EposDrive.attach_shaft`) brings its own stops; these are then not used.
    counts_per_turn : int
        The quadcounts per motor turn in which the positions above are given (default 2000, the RE 40's
        500-line HEDL-5540).

    Raises
    ------
    ConfigError
        If a position is not an integer, the home cam's width is not positive, the negative limit
        switch (or stop) is not below the positive one, or ``counts_per_turn`` is not positive.
    """

    home_qc: int | None = None
    home_width_qc: int | None = None
    negative_limit_qc: int | None = None
    positive_limit_qc: int | None = None
    negative_stop_qc: int | None = None
    positive_stop_qc: int | None = None
    counts_per_turn: int = 2000

    def __post_init__(self) -> None:
        if isinstance(self.counts_per_turn, bool) or not isinstance(self.counts_per_turn, int) or self.counts_per_turn <= 0:
            raise ConfigError(f"SwitchLayout.counts_per_turn must be a positive integer, got {self.counts_per_turn!r}")
        for name in ("home_qc", "home_width_qc", "negative_limit_qc", "positive_limit_qc", "negative_stop_qc",
                     "positive_stop_qc"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
                raise ConfigError(f"SwitchLayout.{name} must be an integer number of quadcounts or None, got {value!r}")
        if self.home_width_qc is not None and (self.home_qc is None or self.home_width_qc <= 0):
            raise ConfigError("SwitchLayout.home_width_qc needs home_qc and must be positive")
        if (
            self.negative_limit_qc is not None
            and self.positive_limit_qc is not None
            and self.negative_limit_qc >= self.positive_limit_qc
        ):
            raise ConfigError("SwitchLayout: the negative limit switch must lie below the positive one")
        if (
            self.negative_stop_qc is not None
            and self.positive_stop_qc is not None
            and self.negative_stop_qc >= self.positive_stop_qc
        ):
            raise ConfigError("SwitchLayout: the negative end stop must lie below the positive one")

    def _rad(self, qc: int | None, default: float) -> float:
        return default if qc is None else qc * (2.0 * math.pi / self.counts_per_turn)

    def thresholds_rad(self) -> tuple[float, float, float, float]:
        """Shaft angles (rad): home cam low and high edge, negative and positive limit (+-inf if absent)."""
        inf = math.inf
        home_low = self._rad(self.home_qc, inf)
        if self.home_qc is None:
            home_high = inf
        elif self.home_width_qc is None:
            home_high = inf
        else:
            home_high = self._rad(self.home_qc + self.home_width_qc, inf)
        return home_low, home_high, self._rad(self.negative_limit_qc, -inf), self._rad(self.positive_limit_qc, inf)

    def stops_rad(self) -> tuple[float, float]:
        """Mechanical end stops (rad), -inf / +inf where there is none."""
        return self._rad(self.negative_stop_qc, -math.inf), self._rad(self.positive_stop_qc, math.inf)

    @property
    def has_stops(self) -> bool:
        """Whether the free shaft has a mechanical end stop."""
        return self.negative_stop_qc is not None or self.positive_stop_qc is not None


class DigitalInputs:
    """The switch states of a :class:`SwitchLayout` at a shaft angle, as 0x2071:01 functionality bits.

    Cheap enough for every 1 kHz sample: four float comparisons, thresholds precomputed.
    """

    __slots__ = ("_home_low", "_home_high", "_negative", "_positive")

    def __init__(self, layout: SwitchLayout) -> None:
        self._home_low, self._home_high, self._negative, self._positive = layout.thresholds_rad()

    def bits(self, angle_rad: float) -> int:
        """Physical switch states at ``angle_rad`` (bit 0 negative limit, bit 1 positive limit, bit 2 home)."""
        value = 0
        if angle_rad <= self._negative:
            value |= NEGATIVE_LIMIT_BIT
        if angle_rad >= self._positive:
            value |= POSITIVE_LIMIT_BIT
        if self._home_low <= angle_rad < self._home_high:
            value |= HOME_SWITCH_BIT
        return value
