"""Wall-clock alignment for real-time runs: the only wall clock of :mod:`hil`.

Simulation time is owned by :class:`hil.scheduler.Scheduler` and never depends on the wall clock. The
:class:`Pacer` only decides *when* (in wall time) a tick may run, and counts the ticks that ran late. Pacing
never changes the tick, the step order or the frames' timestamps.
"""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["Pacer"]


class Pacer:
    """Map simulation time onto ``time.perf_counter`` and sleep until a simulation instant is due.

    After :meth:`start` anchors the simulation instant ``sim0_us`` at the wall instant ``wall0_s``, the
    simulation instant ``sim_us`` is due at::

        wall_s(sim_us) = wall0_s + (sim_us - sim0_us) * 1e-6 / rate

    A tick that starts (:meth:`check` or :meth:`wait_until`) more than ``slack_us`` after its due wall time
    is an *overrun*. :meth:`wait_until` sleeps blind; :meth:`wait_for` waits with a function of the
    caller's, which may end early (the real-time loop of :mod:`hil.serve` waits in the bus's receive, so
    that a frame arriving ends the wait). A late loop is never re-anchored: it catches up by running ticks back to back, so
    simulation time never skips.

    Parameters
    ----------
    slack_us : int, default 1000
        Lateness tolerated before a tick counts as an overrun, in microseconds (wall time).
    rate : float, default 1.0
        Simulated seconds per wall second (2.0 runs twice as fast as real time).
    clock : callable, default time.perf_counter
        Monotonic wall clock in seconds. Tests inject a fake.
    sleep : callable, default time.sleep
        Sleeps the given number of seconds. Tests inject a fake.

    Raises
    ------
    ValueError
        If ``slack_us`` is negative or ``rate`` is not positive and finite.
    """

    def __init__(
        self,
        *,
        slack_us: int = 1000,
        rate: float = 1.0,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if slack_us < 0:
            raise ValueError(f"slack_us must not be negative, got {slack_us}")
        if not 0.0 < rate < float("inf"):
            raise ValueError(f"rate must be positive and finite, got {rate}")
        self.slack_us: int = slack_us
        self.rate: float = float(rate)
        self._clock = clock
        self._sleep = sleep
        self._wall0_s: float | None = None
        self._sim0_us = 0
        self._ticks = 0
        self._overruns = 0
        self._max_lateness_s = 0.0
        self._sleeps = 0
        self._slept_s = 0.0

    @property
    def started(self) -> bool:
        """Whether :meth:`start` has anchored the clocks."""
        return self._wall0_s is not None

    def start(self, sim_us: int = 0) -> None:
        """Anchor: the simulation instant ``sim_us`` is due now. Resets the counters.

        Parameters
        ----------
        sim_us : int, default 0
            Simulation time, in microseconds, that corresponds to the present wall instant.
        """
        self._wall0_s = self._clock()
        self._sim0_us = sim_us
        self._ticks = 0
        self._overruns = 0
        self._max_lateness_s = 0.0
        self._sleeps = 0
        self._slept_s = 0.0

    def wall_time_s(self, sim_us: int) -> float:
        """The wall instant (``clock`` seconds) at which ``sim_us`` is due; anchors at ``sim_us`` if unstarted."""
        if self._wall0_s is None:
            self.start(sim_us)
        assert self._wall0_s is not None
        return self._wall0_s + (sim_us - self._sim0_us) * 1e-6 / self.rate

    def check(self, sim_us: int) -> float:
        """Record that the tick at ``sim_us`` starts now, without sleeping.

        Parameters
        ----------
        sim_us : int
            Simulation time of the tick, in microseconds.

        Returns
        -------
        float
            Lateness in seconds of wall time (negative: the tick starts early). Above ``slack_us`` the tick
            counts as an overrun.
        """
        lateness_s = self._clock() - self.wall_time_s(sim_us)
        self._record(lateness_s)
        return lateness_s

    def wait_until(self, sim_us: int) -> float:
        """Sleep until ``sim_us`` is due, then record the tick at ``sim_us`` as starting.

        Parameters
        ----------
        sim_us : int
            Simulation time of the tick, in microseconds.

        Returns
        -------
        float
            Lateness in seconds when the wait ends: small and positive after a sleep (the sleep's
            overshoot), larger if the loop was already behind.
        """
        due_s = self.wall_time_s(sim_us)
        ahead_s = due_s - self._clock()
        if ahead_s > 0.0:
            self._sleeps += 1
            self._slept_s += ahead_s
            self._sleep(ahead_s)
        lateness_s = self._clock() - due_s
        self._record(lateness_s)
        return lateness_s

    def remaining_s(self, sim_us: int) -> float:
        """Wall seconds left until ``sim_us`` is due (zero or negative: due already); anchors if unstarted."""
        return self.wall_time_s(sim_us) - self._clock()

    def wait_for(self, sim_us: int, wait: Callable[[float], bool]) -> bool:
        """Wait until ``sim_us`` is due, or less if ``wait`` returns early because input came.

        ``wait(timeout_s)`` must block for at most ``timeout_s`` seconds and say whether it returned because of
        input; the real-time loop passes a blocking receive from the bus, so that it sleeps until the next
        tick is due *or* a frame arrives. It is called once, with the wall time left until ``sim_us`` is due,
        and only if that is positive; the call counts as a sleep (``sleeps``; ``slept_s`` adds the wall time
        the call took). No tick is recorded: the caller records the tick it runs with :meth:`check`.

        Parameters
        ----------
        sim_us : int
            Simulation time to wait for, in microseconds.
        wait : callable
            ``wait(timeout_s) -> bool``, as above.

        Returns
        -------
        bool
            What ``wait`` returned; ``False`` without calling it if ``sim_us`` is due already.
        """
        ahead_s = self.remaining_s(sim_us)
        if ahead_s <= 0.0:
            return False
        self._sleeps += 1
        started_s = self._clock()
        woken = wait(ahead_s)
        self._slept_s += self._clock() - started_s
        return bool(woken)

    def stats(self) -> dict[str, float | int]:
        """Pacing counters since :meth:`start`.

        Returns
        -------
        dict
            ``ticks`` (ticks recorded), ``overruns``, ``max_lateness_us``, ``sleeps``, ``slept_s``,
            ``wall_elapsed_s``, ``slack_us``, ``rate``.
        """
        elapsed_s = 0.0 if self._wall0_s is None else self._clock() - self._wall0_s
        return {
            "ticks": self._ticks,
            "overruns": self._overruns,
            "max_lateness_us": self._max_lateness_s * 1e6,
            "sleeps": self._sleeps,
            "slept_s": self._slept_s,
            "wall_elapsed_s": elapsed_s,
            "slack_us": self.slack_us,
            "rate": self.rate,
        }

    def _record(self, lateness_s: float) -> None:
        self._ticks += 1
        if lateness_s > self._max_lateness_s:
            self._max_lateness_s = lateness_s
        if lateness_s * 1e6 > self.slack_us:
            self._overruns += 1
