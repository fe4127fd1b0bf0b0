"""PWM power stage (H-bridge) of the drive, averaged over a PWM period: a voltage clamp at the supply rails."""

from __future__ import annotations

import math

from epos.errors import ConfigError

__all__ = ["PowerStage"]


class PowerStage:
    """Averaged H-bridge: realises a demanded terminal voltage within +-supply.

    Parameters
    ----------
    supply_voltage_v : float, default 24.0
        DC bus voltage, > 0.
    enabled : bool, default True
        Initial state of the bridge.

    Attributes
    ----------
    enabled : bool
        Bridge switching. When False the bridge is high-impedance: the caller must step the motor with
        :meth:`epos.motor.dc_motor.DcMotor.step_open_circuit`, and :meth:`terminal_voltage` returns 0.0.
    saturated : bool
        Whether the last demand reached or exceeded a rail (|demand| >= supply, full PWM duty), so the
        realised voltage could not follow any larger demand.

    Raises
    ------
    epos.errors.ConfigError
        If `supply_voltage_v` is not a positive finite number.

    Notes
    -----
    Averaged over one PWM period (20 us at 50 kHz, far below the 100 us current-loop period) the bridge
    output is

    .. math::

        v = \\min(\\max(v_{demand}, -V_{supply}), V_{supply}).

    EPOS2-UNCONFIRMED: the full supply voltage is available (100 % duty, no minimum off-time and no bridge
    voltage drop); the real maximal duty cycle of the EPOS2 was not found.
    """

    __slots__ = ("_supply_voltage_v", "enabled", "saturated")

    def __init__(self, supply_voltage_v: float = 24.0, *, enabled: bool = True) -> None:
        if (
            isinstance(supply_voltage_v, bool)
            or not isinstance(supply_voltage_v, (int, float))
            or not math.isfinite(supply_voltage_v)
            or supply_voltage_v <= 0.0
        ):
            raise ConfigError(f"supply_voltage_v must be a positive finite number, got {supply_voltage_v!r}")
        self._supply_voltage_v = float(supply_voltage_v)
        self.enabled = enabled
        self.saturated = False

    @property
    def supply_voltage_v(self) -> float:
        """DC bus voltage, V."""
        return self._supply_voltage_v

    def set_supply_voltage(self, supply_voltage_v: float) -> None:
        """Change the DC bus voltage at run time (a sagging or switched-off supply: 0 V is allowed).

        Raises
        ------
        ValueError
            If the value is not a finite number >= 0.
        """
        if (
            isinstance(supply_voltage_v, bool)
            or not isinstance(supply_voltage_v, (int, float))
            or not math.isfinite(supply_voltage_v)
            or supply_voltage_v < 0.0
        ):
            raise ValueError(f"supply voltage must be a finite number >= 0 V, got {supply_voltage_v!r}")
        self._supply_voltage_v = float(supply_voltage_v)

    def terminal_voltage(self, demand_v: float) -> float:
        """Terminal voltage realised for a demanded voltage.

        Parameters
        ----------
        demand_v : float
            Voltage the current controller asks for.

        Returns
        -------
        float
            The demand clamped to +-supply; 0.0 when the bridge is disabled (then ``saturated`` is False).
        """
        if not self.enabled:
            self.saturated = False
            return 0.0
        supply = self._supply_voltage_v
        if demand_v >= supply:
            self.saturated = True
            return supply
        if demand_v <= -supply:
            self.saturated = True
            return -supply
        self.saturated = False
        return demand_v
