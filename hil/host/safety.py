"""The host's motion guard: no motion on a real bus without an explicit opt-in, and hard limits on set-points.

The same host program runs against emulated drives and against the real mechanism; only the bus spec changes
(DESIGN section 6). That makes it easy to move real hardware by mistake, with gains tuned on a model. This
module is the guard the host CLI puts in front of every command that makes a drive move:

- :func:`is_simulated_bus` tells whether a bus can only reach emulated drives: the in-process simulated
  medium (:class:`hil.bus.simbus.SimBus`), python-can's ``virtual`` bus, ``remote`` to a python-can-remote
  server on the loopback interface (the one ``epos-hil remote-server`` or ``epos-hil emulate --serve-remote``
  hosts, which serves virtual channels only), and SocketCAN interfaces named ``vcan*``. Anything else
  (``socketcan:can0``, a PEAK or Kvaser adapter, a remote server on another machine, a spec that does not
  parse) counts as real.
- :func:`require_motion_opt_in` raises :class:`MotionNotAllowed` on a real bus unless the user passed
  ``--allow-real-bus``.
- :class:`MotionLimits` clips current set-points (mA) and checks measured speeds (rpm), per drive, before
  anything reaches the bus.

What "simulated" cannot promise: a SocketCAN interface can be given any name (``ip link set can0 name
vcan7``), and a python-can-remote server on 127.0.0.1 started by some other program could forward to a real
interface. The guard trusts names and the loopback address; it protects against a wrong ``--bus`` argument,
not against a machine set up to deceive it.

Examples
--------
>>> from hil.bus import parse_bus_spec
>>> is_simulated_bus(parse_bus_spec("socketcan:vcan0")), is_simulated_bus("socketcan:can0")
(True, False)
>>> limits = MotionLimits(current_ma=2000.0, speed_rpm=3000.0, names=("node 1", "node 2"))
>>> limits.clip_current_ma([2500.0, -100.0])
((2000.0, -100.0), True)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from hil.bus.factory import BusSpec, is_loopback_host, parse_bus_spec
from hil.bus.simbus import SimBus

__all__ = [
    "ALLOW_REAL_BUS_FLAG",
    "LimitExceeded",
    "MotionLimits",
    "MotionNotAllowed",
    "is_simulated_bus",
    "require_motion_opt_in",
]

#: The command-line flag that allows motion on a bus that is not simulated.
ALLOW_REAL_BUS_FLAG = "--allow-real-bus"

# SocketCAN virtual interfaces are named vcan0, vcan1, ... by convention (ip link add dev vcanN type vcan).
_VCAN_PREFIX = "vcan"

BusLike = BusSpec | SimBus | str


class MotionNotAllowed(RuntimeError):
    """Motion was asked for on a bus that may reach real drives, without the opt-in flag."""


class LimitExceeded(RuntimeError):
    """A drive's value is outside its :class:`MotionLimits`; the message names the drive."""


def _as_spec(spec: object) -> BusSpec | SimBus | None:
    """The spec as a BusSpec or SimBus, or None when it is neither (and cannot be parsed as one)."""
    if isinstance(spec, (BusSpec, SimBus)):
        return spec
    if isinstance(spec, str):
        try:
            return parse_bus_spec(spec)
        except ValueError:
            return None
    return None


def is_simulated_bus(spec: object) -> bool:
    """Whether ``spec`` names a bus that reaches only emulated drives.

    Parameters
    ----------
    spec : BusSpec, SimBus or str
        A parsed bus spec (:func:`hil.bus.parse_bus_spec`), a spec string, or the in-process simulated
        medium itself.

    Returns
    -------
    bool
        True for a :class:`~hil.bus.simbus.SimBus`, ``virtual:*``, ``socketcan:vcan*`` and
        ``remote:ws://HOST:PORT/`` with a loopback HOST (127.0.0.0/8, ::1, localhost). False for
        everything else, including specs that do not parse (``pcan:...``, ``kvaser:...``) and objects of
        other types: when in doubt the bus is taken as real.
    """
    parsed = _as_spec(spec)
    if isinstance(parsed, SimBus):
        return True
    if parsed is None:
        return False
    if parsed.kind == "virtual":
        return True
    if parsed.kind == "socketcan":
        return parsed.channel.startswith(_VCAN_PREFIX)
    if parsed.kind == "remote":
        return parsed.host is not None and is_loopback_host(parsed.host)
    return False


def _describe(spec: object) -> str:
    if isinstance(spec, SimBus):
        return "the in-process simulated bus"
    if isinstance(spec, (BusSpec, str)):
        return f"bus {str(spec)!r}"
    return f"bus {spec!r}"


def require_motion_opt_in(spec: object, allow_real: bool) -> None:
    """Refuse motion on a bus that is not simulated unless the user opted in.

    Parameters
    ----------
    spec : BusSpec, SimBus or str
        The bus the host is about to command motion on.
    allow_real : bool
        The user passed ``--allow-real-bus``.

    Raises
    ------
    MotionNotAllowed
        If ``spec`` is not a simulated bus (:func:`is_simulated_bus`) and ``allow_real`` is false. The message
        names the bus and the flag to pass.
    """
    if allow_real or is_simulated_bus(spec):
        return
    raise MotionNotAllowed(
        f"refusing to command motion on {_describe(spec)}: it is not a simulated bus (virtual:, "
        f"socketcan:vcan*, remote: on 127.0.0.1) and may reach real drives; pass {ALLOW_REAL_BUS_FLAG} "
        "to move real hardware"
    )


def _limits(what: str, value: float | Sequence[float]) -> tuple[float, ...] | float:
    """A positive finite limit, or a non-empty tuple of them; ValueError naming ``what`` otherwise."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        items: tuple[object, ...] = (value,)
        scalar = True
    else:
        try:
            items = tuple(value)
        except TypeError:
            raise ValueError(f"{what} must be a number or a sequence of numbers, got {value!r}") from None
        scalar = False
        if not items:
            raise ValueError(f"{what}: give at least one limit")
    out = []
    for k, item in enumerate(items):
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item) or item <= 0:
            where = what if scalar else f"{what}[{k}]"
            raise ValueError(f"{where} must be a positive finite number, got {item!r}")
        out.append(float(item))
    return out[0] if scalar else tuple(out)


@dataclass(frozen=True)
class MotionLimits:
    """Hard limits the host applies to every drive before a set-point reaches the bus.

    Parameters
    ----------
    current_ma : float or sequence of float
        Largest current set-point magnitude in mA: one value for every drive, or one per drive (joint).
    speed_rpm : float or sequence of float
        Largest motor speed magnitude in rpm, the same way.
    names : sequence of str, optional
        How messages name the drives, in order (e.g. ``("node 1", "node 2")``); default ``drive 0``,
        ``drive 1``, ...

    Raises
    ------
    ValueError
        A limit that is not a positive finite number, or per-drive sequences whose lengths differ from each
        other or from ``names``.
    """

    current_ma: float | tuple[float, ...]
    speed_rpm: float | tuple[float, ...]
    names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "current_ma", _limits("current_ma", self.current_ma))
        object.__setattr__(self, "speed_rpm", _limits("speed_rpm", self.speed_rpm))
        if self.names is not None:
            object.__setattr__(self, "names", tuple(str(name) for name in self.names))
        counts = {
            what: len(value)
            for what, value in (("current_ma", self.current_ma), ("speed_rpm", self.speed_rpm), ("names", self.names))
            if isinstance(value, tuple)
        }
        if len(set(counts.values())) > 1:
            detail = ", ".join(f"{what} has {n}" for what, n in counts.items())
            raise ValueError(f"MotionLimits: per-drive lengths differ ({detail})")

    @property
    def drive_count(self) -> int | None:
        """Number of drives the limits are given for, None when every limit is one value for all."""
        for value in (self.current_ma, self.speed_rpm, self.names):
            if isinstance(value, tuple):
                return len(value)
        return None

    def _name(self, k: int) -> str:
        return self.names[k] if self.names is not None else f"drive {k}"

    def _per_drive(self, what: str, limit: float | tuple[float, ...], n: int) -> tuple[float, ...]:
        count = self.drive_count
        if count is not None and n != count:
            raise ValueError(f"{what}: {n} values given for {count} drives")
        return limit if isinstance(limit, tuple) else (limit,) * n

    def clip_current_ma(self, values: Sequence[float]) -> tuple[tuple[float, ...], bool]:
        """Clip current set-points to +-the drive's limit.

        Parameters
        ----------
        values : sequence of float
            One current set-point per drive, mA.

        Returns
        -------
        (tuple of float, bool)
            The clipped set-points, and whether any was clipped.

        Raises
        ------
        ValueError
            If a set-point is not finite (naming the drive): a NaN has no safe clipped value. Also if the
            number of values does not match per-drive limits.
        """
        items = [float(v) for v in values]
        limits = self._per_drive("clip_current_ma", self.current_ma, len(items))
        clipped: list[float] = []
        any_clipped = False
        for k, (value, limit) in enumerate(zip(items, limits)):
            if not math.isfinite(value):
                raise ValueError(f"{self._name(k)}: current set-point {value!r} mA is not finite")
            bounded = max(-limit, min(limit, value))
            any_clipped |= bounded != value
            clipped.append(bounded)
        return tuple(clipped), any_clipped

    def check_speed_rpm(self, values: Sequence[float]) -> None:
        """Check measured (or commanded) speeds against the drives' limits.

        Parameters
        ----------
        values : sequence of float
            One speed per drive, rpm.

        Raises
        ------
        LimitExceeded
            For the first drive whose speed magnitude exceeds its limit, or is not finite; the message names
            the drive, the speed and the limit.
        ValueError
            If the number of values does not match per-drive limits.
        """
        items = [float(v) for v in values]
        limits = self._per_drive("check_speed_rpm", self.speed_rpm, len(items))
        for k, (value, limit) in enumerate(zip(items, limits)):
            if not math.isfinite(value) or abs(value) > limit:
                raise LimitExceeded(f"{self._name(k)}: speed {value:g} rpm exceeds the limit of {limit:g} rpm")
