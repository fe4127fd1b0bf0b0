"""Time for the commissioning functions: simulated time on a lockstep network, the wall clock on a real bus.

Every wait of :mod:`hil.commission` goes through a :class:`Pacer`, so that a test in lockstep replaces the
sleep by ``network.run_for`` (DESIGN 3, STYLE 4.4 item 9) and nothing blocks on the wall clock there.
"""

from __future__ import annotations

import time
from typing import Protocol

__all__ = ["LockstepPacer", "Pacer", "WallPacer", "pacer_for"]


class Pacer(Protocol):
    """What the commissioning functions need of time."""

    def now_us(self) -> int:
        """The current time, integer microseconds (simulated or wall clock; only differences matter)."""
        ...

    def sleep_us(self, duration_us: int) -> None:
        """Let ``duration_us`` pass (frames that arrive meanwhile reach canopen's callbacks)."""
        ...


class LockstepPacer:
    """Simulated time of a network that owns it (``run_for`` / ``now_us``, as LockstepNetwork has)."""

    def __init__(self, network: object) -> None:
        self.network = network

    def now_us(self) -> int:
        return int(self.network.now_us)  # type: ignore[attr-defined]

    def sleep_us(self, duration_us: int) -> None:
        if duration_us > 0:
            tick = 100
            self.network.run_for(-(-int(duration_us) // tick) * tick)  # type: ignore[attr-defined]


class WallPacer:
    """The wall clock (``time.monotonic_ns`` and ``time.sleep``), for a real or virtual bus."""

    def now_us(self) -> int:
        return time.monotonic_ns() // 1000

    def sleep_us(self, duration_us: int) -> None:
        if duration_us > 0:
            time.sleep(duration_us * 1e-6)


def pacer_for(network: object) -> Pacer:
    """:class:`LockstepPacer` for a network with ``run_for`` and ``now_us``, else :class:`WallPacer`."""
    if callable(getattr(network, "run_for", None)) and hasattr(network, "now_us"):
        return LockstepPacer(network)
    return WallPacer()
