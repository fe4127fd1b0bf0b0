"""Serve emulated drives on a python-can bus in real time: the documented Python entry point.

Example::

    from epos import EposDrive
    from hil.bus import open_bus
    from hil.serve import serve_drives

    bus = open_bus("virtual:demo")            # or "socketcan:vcan0", "remote:ws://127.0.0.1:54701/"
    try:
        with serve_drives(bus, [EposDrive(1), EposDrive(2)]) as emulator:
            ...                               # talk to the drives from another bus or process
            print(emulator.stats())
    finally:
        bus.shutdown()

The loop runs the same :class:`~hil.scheduler.Scheduler` step as a lockstep run, one tick at a time, paced
by a :class:`~hil.clock.Pacer`:

- A tick may start once simulation time after it leads the wall clock by at most ``batch_us`` (200 us,
  two ticks, by default). Until then the loop waits *in the bus's receive* (``bus.recv(timeout=...)``), not
  in a blind sleep. On a quiet bus it waits until the next tick is due; then the ``batch_us`` worth of
  ticks that may start run back to back: one wake-up per ``batch_us``.
- A frame that arrives ends the wait at once. It is injected into the next tick, which runs immediately,
  up to one tick ahead of the rule (no further: under a stream of frames the loop waits for that bound).
  A SYNC is thus answered within the tick's own computing time, and the frame is stamped with the first
  tick due at or after its arrival, or up to ``batch_us - tick_us`` later when ticks ran that far ahead.
- The drives' frames are sent with ``bus.send`` as each tick produces them. If the next tick could start
  at once and the process has other threads, the loop then waits a few tens of microseconds in the
  receive first, so that the thread that carries the frames on (python-can-remote's sender, when the
  server is hosted in this process) gets the interpreter lock now rather than after more ticks.
- A loop that falls behind catches up by running ticks back to back, looking at the bus (without blocking)
  once per ``batch_us`` of simulation time meanwhile; a tick that starts more than ``slack_us`` behind its
  wall time counts as an overrun. While the loop runs, the interpreter's thread switch interval is
  lowered to 0.5 ms (``switch_interval_s``), so that the other threads of the process get the interpreter
  lock within that even while the loop catches up (CPython's default is 5 ms).

Nothing spins: the loop blocks between ticks, and its own cost is about one wake-up per ``batch_us``
(some 20-40 us of CPU each on a virtual machine) plus a few microseconds per tick; 500 or 1000 halve or
quarter the wake-ups on a loaded machine, at the price of a larger lead.

The bus must not echo the emulator's own frames back to it (python-can's default for virtual and
SocketCAN buses): the scheduler already lets each drive hear the others.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import TracebackType

from epos.frames import CanFrame
from hil.bus.adapter import BusABC, BusPort
from hil.clock import Pacer
from hil.scheduler import DriveLike, Scheduler, check_whole_ticks

__all__ = ["Emulator", "run_realtime", "serve_drives"]

logger = logging.getLogger(__name__)

#: Default thread switch interval while a real-time loop runs (CPython's own default is 5 ms).
DEFAULT_SWITCH_INTERVAL_S = 0.0005

#: Wait in the bus's receive after a tick that sent frames, when the next tick could start at once (the
#: operating system makes it some tens of us: Linux adds its 50 us timer slack).
_YIELD_S = 20e-6

_switch_lock = threading.Lock()
_switch_users = 0
_switch_saved: float | None = None


@contextmanager
def _switch_interval(seconds: float | None) -> Iterator[None]:
    """Lower the interpreter's thread switch interval to ``seconds`` while the block runs (never raise it).

    Shared by every loop of the process: the interval in force before the first loop started is put back
    when the last one ends. ``None`` leaves the interval alone.
    """
    global _switch_users, _switch_saved
    if seconds is None:
        yield
        return
    with _switch_lock:
        if _switch_users == 0:
            _switch_saved = sys.getswitchinterval()
        _switch_users += 1
        if seconds < sys.getswitchinterval():
            sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        with _switch_lock:
            _switch_users -= 1
            if _switch_users == 0 and _switch_saved is not None:
                sys.setswitchinterval(_switch_saved)
                _switch_saved = None


class _RealtimeLoop:
    """Wait for a frame or the next tick, step, send: the body of :func:`serve_drives` and :func:`run_realtime`.

    Pacing rule: the tick at ``t`` may start once the wall clock has reached the due instant of
    ``t + tick_us - lead_us``, so that afterwards simulation time (``now_us = t + tick_us``) leads the wall
    clock by at most ``lead_us``. While it may not start, the loop blocks in the bus's receive, until the
    next tick is due (then ``lead_us`` worth of ticks run back to back: one wake-up per ``lead_us`` on a
    quiet bus) or until a frame arrives. A frame that arrives is injected into the next tick, which then
    runs at once, even up to one tick ahead of the rule (but never further: under a stream of frames the
    loop waits for that bound). While ticks run back to back (a late loop catching up), the bus is polled
    without blocking once per ``lead_us`` of simulation time, so that it is looked at at least that often
    (a poll costs about as much as a third of a drive's tick, so not before every tick).

    After a tick that sent frames, when the next tick could start at once and the process has other
    threads, the loop waits briefly in the receive (``_YIELD_S``) before going on: that hands the
    interpreter lock to whichever thread carries the frames on (python-can-remote's sender thread when the
    server is hosted here), which otherwise waits until the loop blocks or the switch interval ends.
    """

    def __init__(
        self,
        bus: BusABC,
        scheduler: Scheduler,
        pacer: Pacer,
        lead_ticks: int,
        switch_interval_s: float | None = None,
    ) -> None:
        self.port = BusPort(bus)
        self.scheduler = scheduler
        self.pacer = pacer
        self.lead_us = lead_ticks * scheduler.tick_us
        self.switch_interval_s = switch_interval_s
        self._pending = False
        self._looked_us = 0
        scheduler.sink = self._send

    def _send(self, frame: CanFrame) -> None:
        self.port.send(frame)

    def _receive(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for frames and inject them into the next tick; whether any came."""
        scheduler = self.scheduler
        now_us = scheduler.now_us
        received = self.port.receive(timeout_s, now_us)
        for item in received:
            scheduler.inject(item.frame)
        self._looked_us = now_us
        if received:
            self._pending = True
            return True
        return False

    def run(self, stop_event: threading.Event, end_us: int | None = None) -> None:
        """Run until ``stop_event`` is set or simulation time reaches ``end_us``."""
        with _switch_interval(self.switch_interval_s):
            self._run(stop_event, end_us)

    def _run(self, stop_event: threading.Event, end_us: int | None) -> None:
        scheduler = self.scheduler
        pacer = self.pacer
        tick_us = scheduler.tick_us
        lead_us = self.lead_us
        receive = self._receive
        port = self.port
        pacer.start(scheduler.now_us)
        self._pending = False  # frames injected for the next tick
        self._looked_us = scheduler.now_us - lead_us  # the next tick when the bus was last looked at
        while not stop_event.is_set():
            t_us = scheduler.now_us
            if end_us is not None and t_us >= end_us:
                break
            start_us = t_us + tick_us - lead_us  # the tick at t may start once this instant is due
            if pacer.remaining_s(start_us) > 0.0:
                if not self._pending:
                    # Quiet bus: wait until the whole lead may run (its ticks then run back to back), or
                    # until a frame arrives.
                    pacer.wait_for(t_us, receive)
                    continue
                if pacer.remaining_s(start_us - tick_us) > 0.0:
                    # A frame waits, but running now would lead by more than one tick beyond lead_us
                    # (frames keep coming): wait for that much, taking further frames meanwhile.
                    pacer.wait_for(start_us - tick_us, receive)
                    continue
            if t_us - self._looked_us >= lead_us:
                receive(0.0)  # ticks back to back (catching up): look at the bus once per lead
            pacer.check(t_us)
            if not self._pending:
                # Ticks that may start now and in which nothing reaches the drives run at once (a co-simulation's
                # compiled quiet ticks, Scheduler.run_quiet): no further than the rule above allows, nor past
                # the next look at the bus.
                due = 1 + int(-pacer.remaining_s(start_us) * pacer.rate / (tick_us * 1e-6))
                ticks = min(due, (self._looked_us + lead_us - t_us) // tick_us)
                if end_us is not None:
                    ticks = min(ticks, (end_us - t_us) // tick_us)
                ran = scheduler.run_quiet(ticks) if ticks > 0 else 0
                if ran:
                    for j in range(1, ran):
                        pacer.check(t_us + j * tick_us)
                    continue
            sent = port.frames_out
            scheduler.step()
            self._pending = False
            if (
                port.frames_out != sent
                and threading.active_count() > 1
                and pacer.remaining_s(t_us + 2 * tick_us - lead_us) <= 0.0
            ):
                # Frames went out and the next tick may start at once: first let the other threads of
                # the process (the python-can-remote server's sender, a notifier) take the interpreter
                # lock and pass them on, instead of holding it for more ticks.
                receive(_YIELD_S)

    def stats(self) -> dict[str, float | int]:
        sched = self.scheduler.stats()
        pacing = self.pacer.stats()
        return {
            "now_us": sched["now_us"],
            "ticks": sched["ticks"],
            "frames_in": self.port.frames_in,
            "frames_out": self.port.frames_out,
            "frames_produced": sched["frames_out"],
            "frames_rejected": self.port.frames_rejected,
            "send_errors": self.port.send_errors,
            "receive_errors": self.port.receive_errors,
            "error_frames": self.port.error_frames,
            "overruns": pacing["overruns"],
            "max_lateness_us": pacing["max_lateness_us"],
            "sleeps": pacing["sleeps"],
            "wall_elapsed_s": pacing["wall_elapsed_s"],
        }


def _make_loop(
    bus: BusABC,
    drives: Sequence[DriveLike],
    tick_us: int,
    batch_us: int,
    slack_us: int,
    rate: float,
    switch_interval_s: float | None,
) -> _RealtimeLoop:
    scheduler = Scheduler(drives, tick_us)
    batch = check_whole_ticks("batch_us", batch_us, scheduler.tick_us)
    if batch == 0:
        raise ValueError("batch_us must be at least one tick")
    if switch_interval_s is not None and not (math.isfinite(switch_interval_s) and switch_interval_s > 0.0):
        raise ValueError(f"switch_interval_s must be positive and finite (or None), got {switch_interval_s}")
    pacer = Pacer(slack_us=slack_us, rate=rate)
    return _RealtimeLoop(bus, scheduler, pacer, batch // scheduler.tick_us, switch_interval_s)


class Emulator:
    """Drives served on a bus by a background thread; returned by :func:`serve_drives`.

    Use it as a context manager (leaving the block stops the thread), or call :meth:`stop`. An exception
    raised in the thread (a drive's bug, a receive error of the bus) ends the thread and is re-raised in
    the caller by :meth:`stop`, hence at the end of the ``with`` block, or earlier by :meth:`check`.
    A send that fails with python-can's ``CanError`` is counted (``stats()["send_errors"]``) and logged, not fatal;
    so are the receive error of an interface that goes down (``receive_errors``) and error frames
    (``error_frames``), see :class:`~hil.bus.adapter.BusPort`.

    Attributes
    ----------
    drives : tuple of DriveLike
        The drives, in node-ID order. They are stepped by the thread: read them for inspection only, and
        expect values from between two ticks only after :meth:`stop`.
    """

    def __init__(self, loop: _RealtimeLoop) -> None:
        self._loop = loop
        self._stop_event = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="epos-hil-emulator", daemon=True)
        self.drives: tuple[DriveLike, ...] = loop.scheduler.drives

    def _start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        try:
            self._loop.run(self._stop_event)
        except BaseException as exc:  # handed to the caller by check() / stop(): nothing is swallowed
            self._error = exc
            logger.error("emulator thread stopped by %s: %s", type(exc).__name__, exc)

    @property
    def now_us(self) -> int:
        """Simulation time of the next tick, in microseconds."""
        return self._loop.scheduler.now_us

    @property
    def running(self) -> bool:
        """Whether the thread is still stepping the drives."""
        return self._thread.is_alive()

    def stats(self) -> dict[str, float | int]:
        """Counters of the run.

        Returns
        -------
        dict
            ``now_us`` (simulation time), ``ticks``, ``frames_in`` (taken off the bus), ``frames_out``
            (sent), ``frames_produced`` (by the drives), ``frames_rejected`` (CAN FD frames off the bus),
            ``send_errors``, ``receive_errors``, ``error_frames``, ``overruns``, ``max_lateness_us``,
            ``sleeps`` (waits in the bus's receive for the next tick, ended early by any frame that
            arrived), ``wall_elapsed_s``, ``running``.
        """
        stats = self._loop.stats()
        stats["running"] = int(self.running)
        return stats

    def check(self) -> None:
        """Re-raise the exception that ended the thread, if any (once)."""
        error, self._error = self._error, None
        if error is not None:
            raise error

    def stop(self) -> None:
        """Stop the thread (before its next tick) and wait for it; then re-raise its exception, if any.

        Idempotent. The bus is not shut down: it belongs to the caller.
        """
        self._stop_event.set()
        if self._thread.is_alive():
            self._thread.join()
        self.check()

    def __enter__(self) -> Emulator:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def serve_drives(
    bus: BusABC,
    drives: Sequence[DriveLike],
    *,
    tick_us: int = 100,
    batch_us: int = 200,
    slack_us: int = 1000,
    rate: float = 1.0,
    switch_interval_s: float | None = DEFAULT_SWITCH_INTERVAL_S,
) -> Emulator:
    """Start serving ``drives`` on ``bus`` in real time from a background thread.

    Parameters
    ----------
    bus : BusABC
        An open bus (see :func:`hil.bus.open_bus`); it stays the caller's to shut down, after the emulator.
    drives : Sequence[DriveLike]
        The drives; distinct node IDs in 1..127.
    tick_us : int, default 100
        Base tick in microseconds.
    batch_us : int, default 200
        The largest lead of simulation time over the wall clock, a whole number of ticks (at least one); on a
        quiet bus also the simulation time run per wake-up. A frame from outside does not wait for it: the
        loop wakes when the frame arrives and runs the next tick at once (so just after a frame the lead can
        be one tick more). The frame is stamped with that tick: the first tick due at or after its arrival,
        or, as ticks run up to ``batch_us - tick_us`` ahead, up to that much later. Larger values mean fewer
        wake-ups (each costs some 20-40 us of CPU on a virtual machine) and a larger lead; 1000 was the
        default before the loop waited on the bus.
    slack_us : int, default 1000
        Lateness beyond which a tick counts as an overrun.
    rate : float, default 1.0
        Simulated seconds per wall second.
    switch_interval_s : float or None, default 0.0005
        While the loop runs, the interpreter's thread switch interval (:func:`sys.setswitchinterval`) is
        lowered to this (if it is longer; it is put back when the last loop of the process ends). A loop
        that is catching up runs ticks back to back and would otherwise hold the interpreter lock for
        CPython's default 5 ms at a time, starving the other threads of the process, such as the
        python-can-remote server's, which carry the host's frames. ``None`` leaves it alone.

    Returns
    -------
    Emulator
        Running already; a context manager that stops it on exit.

    Raises
    ------
    ValueError
        For bad node IDs, a ``tick_us`` / ``batch_us`` that is not a whole positive number of ticks, or a
        ``switch_interval_s`` that is not positive.
    """
    emulator = Emulator(_make_loop(bus, drives, tick_us, batch_us, slack_us, rate, switch_interval_s))
    emulator._start()
    return emulator


def run_realtime(
    bus: BusABC,
    drives: Sequence[DriveLike],
    *,
    tick_us: int = 100,
    duration_s: float | None = None,
    stop_event: threading.Event | None = None,
    batch_us: int = 200,
    slack_us: int = 1000,
    rate: float = 1.0,
    switch_interval_s: float | None = DEFAULT_SWITCH_INTERVAL_S,
    on_ready: Callable[[], None] | None = None,
) -> dict[str, float | int]:
    """Serve ``drives`` on ``bus`` in the calling thread until Ctrl-C, ``duration_s`` or ``stop_event``.

    Parameters
    ----------
    bus : BusABC
        An open bus; the caller shuts it down.
    drives : Sequence[DriveLike]
        The drives; distinct node IDs in 1..127.
    tick_us : int, default 100
        Base tick in microseconds.
    duration_s : float, optional
        Simulation time to run, in seconds, a whole number of ticks. ``None``: until stopped.
    stop_event : threading.Event, optional
        Set it (from another thread) to stop before the next tick (within ``batch_us`` of wall time when
        the loop is waiting).
    batch_us, slack_us, rate, switch_interval_s
        As for :func:`serve_drives`.
    on_ready : callable, optional
        Called once the loop is built, just before it runs, where Ctrl-C already ends the run with its counters
        (a command line says there that it is serving: a Ctrl-C after that message gives the summary).

    Returns
    -------
    dict
        The counters of :meth:`Emulator.stats` (``running`` replaced by ``interrupted``: 1 if Ctrl-C
        ended the run).

    Raises
    ------
    ValueError
        For bad node IDs, periods that are not whole ticks, a negative ``duration_s`` or a
        ``switch_interval_s`` that is not positive.
    """
    loop = _make_loop(bus, drives, tick_us, batch_us, slack_us, rate, switch_interval_s)
    end_us: int | None = None
    if duration_s is not None:
        end_us = round(duration_s * 1e6)
        if abs(end_us - duration_s * 1e6) > 1e-3 or end_us < 0 or end_us % loop.scheduler.tick_us:
            raise ValueError(
                f"duration_s = {duration_s} s is not a whole, non-negative number of "
                f"{loop.scheduler.tick_us} us ticks"
            )
    interrupted = 0
    try:
        if on_ready is not None:
            on_ready()
        loop.run(stop_event if stop_event is not None else threading.Event(), end_us)
    except KeyboardInterrupt:
        interrupted = 1
    stats = loop.stats()
    stats["interrupted"] = interrupted
    return stats
