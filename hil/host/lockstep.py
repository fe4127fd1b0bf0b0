"""A python canopen ``Network`` wired to the emulator's scheduler: lockstep, no threads, no wall clock.

canopen routes all outbound traffic through ``Network.send_message`` and all inbound
traffic through ``Network.notify`` (the seam its own SDO tests use). :class:`LockstepNetwork`
overrides ``send_message`` to inject the frame into the :class:`hil.scheduler.Scheduler` and
run the simulation until the drives have answered; frames the drives send meanwhile are handed to
``notify`` stamped with simulation time. A blocking canopen call (an SDO upload, say) thus
finds its answer already queued when it starts waiting, and the whole exchange happens in
simulated time, deterministically.

How long "until the drives have answered" is depends on the scheduler's medium:

- ideal medium (the default): ``response_time_us`` (one 100 us tick): the request reaches the drives
  at the next tick and their answer, produced in that tick, reaches the host at once;
- timed medium (:class:`hil.bus.simbus.SimBus`): the frame takes its bit time on the bus, and so does
  the answer. ``send_message`` runs ticks until every frame queued so far has left the medium (the tick
  that delivers a frame also lets the drives react to it, as the scheduler's step order delivers
  before it advances); if the drives queued new frames meanwhile (an SDO answer, the TPDOs after a
  SYNC, boot-ups after an NMT reset) it goes on until those have left too, and stops when the medium
  holds nothing that was queued before. It then runs on to ``response_time_us`` after the send if that
  has not passed yet. If the bus does not settle within ``settle_limit_us`` (a drive transmitting at
  every tick, say) it raises :class:`LockstepSettleError`.

Use it exactly like a canopen Network (``add_node``, ``RemoteNode``, ``BaseNode402``,
``node.sdo[...]``, ``node.tpdo``, ``network.sync.transmit()``), and call :meth:`run_for` to
let simulated time pass between commands. Do not start canopen's periodic services
(``sync.start``, ``pdo.start``, heartbeat producers): they run on wall-clock threads.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import canopen

from epos.frames import CanFrame, new_frame

from ..log_limit import DEFAULT_LOG_LIMIT, check_log_limit, log_capacity
from ..scheduler import Scheduler, check_whole_ticks

__all__ = ["DEFAULT_SETTLE_LIMIT_US", "LockstepNetwork", "LockstepSettleError"]

#: Simulated time a send may take on a timed medium before :class:`LockstepSettleError` (100 ms: some
#: 200 SDO round trips at 1 Mbit/s).
DEFAULT_SETTLE_LIMIT_US = 100_000


class LockstepSettleError(RuntimeError):
    """The timed medium did not empty within the settle limit after a frame was sent."""


class LockstepNetwork(canopen.Network):
    """canopen Network whose bus is a :class:`~hil.scheduler.Scheduler`.

    Parameters
    ----------
    scheduler : Scheduler
        The emulator; its ``sink`` is taken over to deliver the drives' frames here, and with a timed
        medium its ``monitor`` too (to feed :attr:`taps`).
    response_time_us : int
        Simulated time run after each frame the host sends: exactly this with the ideal medium (default
        one 100 us tick, so a drive answers an SDO request within the call that sent it); at least this
        with a timed medium, which runs until the bus has settled (see the module docstring).
    settle_limit_us : int
        Timed medium only: the most simulated time one send may run while waiting for the bus to settle.
    log_limit : int or None, default 100_000
        How many frames :attr:`sent` and :attr:`received` each keep at least: once one holds more than twice
        as many, its oldest are deleted down to this many (see :mod:`hil.log_limit`). ``None`` keeps every frame. A
        trace of the whole run comes from :attr:`taps` (a :class:`hil.recorder.TraceRecorder`), not from these.

    Attributes
    ----------
    sent : list of CanFrame
        The frames the host sent, stamped with the time they were queued: all of them with
        ``log_limit=None``, else the last ``log_limit`` at least and ``2 * log_limit`` at most.
    received : list of CanFrame
        The drives' frames handed to canopen, stamped with simulation time (timed medium: end of frame);
        bounded as :attr:`sent`.
    sent_dropped, received_dropped : int
        Frames deleted from the front of :attr:`sent` / :attr:`received` so far: ``sent[i]`` is the host's
        frame number ``sent_dropped + i`` since the start (a position to come back to is
        ``sent_dropped + len(sent)``, not ``len(sent)``, once frames may be deleted).
    taps : list of callable
        Called with every frame on the bus in bus order: the host's and the drives' (a trace recorder).
        Ideal medium: a host frame when sent, a drive frame when produced; timed medium: every frame,
        error frames included, at its end of frame.

    Raises
    ------
    ValueError
        If ``response_time_us`` is not a positive whole number of ticks, ``settle_limit_us`` is not a
        positive integer, or ``log_limit`` is neither a positive integer nor None.
    """

    def __init__(
        self,
        scheduler: Scheduler,
        *,
        response_time_us: int = 100,
        settle_limit_us: int = DEFAULT_SETTLE_LIMIT_US,
        log_limit: int | None = DEFAULT_LOG_LIMIT,
    ) -> None:
        super().__init__(bus=None)
        if response_time_us <= 0 or response_time_us % scheduler.tick_us:
            raise ValueError(f"response_time_us must be a positive multiple of {scheduler.tick_us} us")
        if isinstance(settle_limit_us, bool) or not isinstance(settle_limit_us, int) or settle_limit_us <= 0:
            raise ValueError(f"settle_limit_us must be a positive integer of microseconds, got {settle_limit_us!r}")
        self._log_limit = check_log_limit(log_limit, "LockstepNetwork")
        self.scheduler = scheduler
        self.response_time_us = response_time_us
        self.settle_limit_us = settle_limit_us
        self.sent: list[CanFrame] = []
        self.received: list[CanFrame] = []
        self.sent_dropped = 0
        self.received_dropped = 0
        self._log_capacity = log_capacity(self._log_limit)
        self.taps: list[Callable[[CanFrame], None]] = []
        self._timed = scheduler.medium is not None
        self._deferred: list[CanFrame] | None = None
        self._deferred_until_us: int | None = None
        self._deferral = _Deferral(self)
        scheduler.sink = self._deliver
        if self._timed:
            scheduler.monitor = self._on_bus

    @property
    def now_us(self) -> int:
        """Simulation time: the scheduler's ``now_us``."""
        return self.scheduler.now_us

    @property
    def log_limit(self) -> int | None:
        """Frames :attr:`sent` and :attr:`received` each keep at least (``None``: all), as given."""
        return self._log_limit

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:  # type: ignore[override]
        """Put a frame on the bus and run the simulation until the drives have answered."""
        scheduler = self.scheduler
        now_us = scheduler.now_us
        frame = new_frame(int(can_id), bytes(data), bool(remote), False, None, now_us, False)
        sent = self.sent
        sent.append(frame)
        if len(sent) > self._log_capacity:
            self.sent_dropped += self._trim(sent)
        deferred = self._deferred
        if deferred is not None:
            if not self._timed:
                for tap in self.taps:
                    tap(frame)
            scheduler.inject(frame)
            deferred.append(frame)
            return
        if not self._timed:
            for tap in self.taps:
                tap(frame)
            scheduler.inject(frame)
            scheduler.run_until(now_us + self.response_time_us)  # a whole number of ticks (checked)
            return
        scheduler.inject(frame)
        self._settle(frame)

    def deferred(self, until_us: int | None = None) -> contextlib.AbstractContextManager[None]:
        """Queue the frames sent in the block at the current instant, then run once for all of them.

        A host that writes several RxPDOs in a row hands them to its CAN controller together; sent one by one
        here, each would wait for the previous to cross the bus. Inside the block a send only queues the frame
        (at ``now_us``, in order); on leaving it the simulation runs as after one send of the last frame: until
        the bus has settled (timed medium) and at least ``response_time_us``. Nested blocks run once, at the
        end of the outer one; a block left by an exception leaves its frames queued without running.

        Parameters
        ----------
        until_us : int, optional
            A host that has nothing to do before then (a cyclic loop's next period): on leaving, the simulation
            runs on to this time too, in the same run (with the ideal medium one call, so that the quiet ticks
            after the frames and those before ``until_us`` run as one stretch). The same ticks and frames as
            leaving the block and then calling :meth:`run_until`. The outer block's value counts; a whole number
            of ticks.
        """
        if self._deferred is None:  # an outer block: its value counts
            self._deferred_until_us = (
                None if until_us is None else check_whole_ticks("until_us", until_us, self.scheduler.tick_us)
            )
        return self._deferral

    def _begin_deferral(self) -> bool:
        if self._deferred is not None:
            return False  # already deferring: the outer block runs the simulation
        self._deferred = []
        return True

    def _end_deferral(self, run: bool) -> None:
        frames, self._deferred = self._deferred, None
        until_us, self._deferred_until_us = self._deferred_until_us, None
        if not run or not frames:
            if run and until_us is not None and until_us > self.scheduler.now_us:
                self.scheduler.run_until(until_us)
            return
        scheduler = self.scheduler
        if self._timed:
            self._settle(frames[-1])
            if until_us is not None and until_us > scheduler.now_us:
                scheduler.run_until(until_us)
        else:
            target = scheduler.now_us + self.response_time_us
            scheduler.run_until(target if until_us is None or until_us < target else until_us)

    def _settle(self, frame: CanFrame) -> None:
        scheduler = self.scheduler
        start_us = scheduler.now_us
        limit_us = start_us + self.settle_limit_us
        mark = scheduler.mark()
        while True:
            while not scheduler.settled(mark):
                if scheduler.now_us >= limit_us:
                    raise LockstepSettleError(
                        f"the bus did not settle within {self.settle_limit_us} us after the host sent "
                        f"{frame.can_id:03X} at t = {start_us} us: frames queued before t = {scheduler.now_us} us "
                        "are still on their way (a drive sending at every tick? a saturated bus?)"
                    )
                # Quiet ticks run at once (a co-simulation's compiled ones), also through deliveries the drives only
                # count or latch; a stretch ends with the tick after which settled(mark) turns true, so the loop sees
                # it at the same tick as stepping one by one.
                if not scheduler.run_quiet(
                    (limit_us - scheduler.now_us) // scheduler.tick_us, through_deliveries=True, settle_mark=mark
                ):
                    scheduler.step()
            # Settled: again if the drives queued frames meanwhile (no new frame, no new mark: the same answer).
            newer = scheduler.mark()
            if newer == mark:
                break
            mark = newer
        if scheduler.now_us < start_us + self.response_time_us:
            scheduler.run_until(start_us + self.response_time_us)

    def _on_bus(self, frame: CanFrame) -> None:
        for tap in self.taps:
            tap(frame)

    def _trim(self, frames: list[CanFrame]) -> int:
        """Delete the oldest frames down to the log limit; return how many."""
        assert self._log_limit is not None
        excess = len(frames) - self._log_limit
        del frames[:excess]
        return excess

    def _deliver(self, frame: CanFrame) -> None:
        received = self.received
        received.append(frame)
        if len(received) > self._log_capacity:
            self.received_dropped += self._trim(received)
        if not self._timed:
            for tap in self.taps:
                tap(frame)
        self.notify(frame.can_id, bytearray(frame.data), frame.timestamp_us * 1e-6)

    def run_for(self, duration_us: int) -> None:
        """Let simulated time pass (the drives run, their frames reach the host)."""
        self.scheduler.run_for(duration_us)

    def run_until(self, t_us: int) -> None:
        """Run the simulation until ``now_us == t_us``."""
        self.scheduler.run_until(t_us)


class _Deferral:
    """The context manager :meth:`LockstepNetwork.deferred` returns (one per network; re-entrant by nesting)."""

    __slots__ = ("_network", "_outer")

    def __init__(self, network: LockstepNetwork) -> None:
        self._network = network
        self._outer: list[bool] = []

    def __enter__(self) -> None:
        self._outer.append(self._network._begin_deferral())

    def __exit__(self, exc_type: object, exc: object, traceback: object) -> None:
        if self._outer.pop():
            self._network._end_deferral(run=exc_type is None)
