"""A python canopen ``Network`` wired to the emulator's scheduler: lockstep, no threads, no wall clock.

canopen routes all outbound traffic through ``Network.send_message`` and all inbound
traffic through ``Network.notify`` (the seam its own SDO tests use). :class:`LockstepNetwork`
overrides ``send_message`` to inject the frame into the :class:`hil.scheduler.Scheduler` and
run the simulation until the drives have answered; frames the drives send meanwhile are handed to
canopen as ``notify`` hands them (its subscribers, then its node scanner), stamped with simulation
time. A blocking canopen call (an SDO upload, say) thus finds its answer already queued when it
starts waiting, and the whole exchange happens in simulated time, deterministically. (The PDO maps
of a node added here get a ``receive_condition`` that notifies only when a thread waits.)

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

A host that knows it will send, until a time ahead, only frames the drives merely latch (a cyclic loop's
synchronous RxPDOs after its SYNC) may say so with :meth:`LockstepNetwork.look_ahead`: with the ideal medium the
simulation then runs on to that time in the next send's run (one stretch of quiet ticks where there were several),
while the host's clock, its frames and the frames it is handed keep the times and the order they have without.

Use it exactly like a canopen Network (``add_node``, ``RemoteNode``, ``BaseNode402``,
``node.sdo[...]``, ``node.tpdo``, ``network.sync.transmit()``), and call :meth:`run_for` to
let simulated time pass between commands. Do not start canopen's periodic services
(``sync.start``, ``pdo.start``, heartbeat producers): they run on wall-clock threads.
"""

from __future__ import annotations

import _thread
import contextlib
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import canopen
from canopen.network import NodeScanner

from epos.frames import CanFrame, new_frame

from ..log_limit import DEFAULT_LOG_LIMIT, check_log_limit, log_capacity
from ..scheduler import Scheduler, check_whole_ticks

__all__ = ["DEFAULT_SETTLE_LIMIT_US", "LockstepLookAheadError", "LockstepNetwork", "LockstepSettleError"]

#: Simulated time a send may take on a timed medium before :class:`LockstepSettleError` (100 ms: some
#: 200 SDO round trips at 1 Mbit/s).
DEFAULT_SETTLE_LIMIT_US = 100_000

#: canopen's node scanner, whose ``on_message_received`` only appends a node ID it has not found yet: the hand-over
#: skips its call for a node ID in its ``nodes`` (a scanner of another type is always called).
_NodeScanner = NodeScanner


class LockstepSettleError(RuntimeError):
    """The timed medium did not empty within the settle limit after a frame was sent."""


class LockstepLookAheadError(RuntimeError):
    """Inside a look-ahead window (:meth:`LockstepNetwork.look_ahead`) the host sent a frame that some drive would
    do more with than latch it: the simulation has run past the time it was sent at."""


class _LockstepCondition(_thread.RLock):
    """A PDO map's ``receive_condition`` on a lockstep network: a reentrant lock (``with`` enters it without a Python
    call) with ``threading.Condition``'s ``wait``, ``wait_for``, ``notify`` and ``notify_all``, those of a
    ``threading.Condition`` on this very lock; :meth:`notify_all` with no thread waiting only checks that the lock is
    held (as ``Condition`` does) and returns.

    canopen's ``PdoMap.on_message`` enters the condition and notifies at every frame it takes in; on a lockstep
    network no thread usually waits (the frames arrive inside the host's own send). A thread that does wait
    (``PdoMap.wait_for_reception`` on another thread) registers under the lock, so :meth:`notify_all` sees it and
    wakes it as ``Condition`` does.
    """

    __slots__ = ("_condition",)

    def __init__(self) -> None:
        self._condition = threading.Condition(self)

    def wait(self, timeout: float | None = None) -> bool:
        """``threading.Condition.wait``."""
        return self._condition.wait(timeout)

    def wait_for(self, predicate: Callable[[], Any], timeout: float | None = None) -> Any:
        """``threading.Condition.wait_for``."""
        return self._condition.wait_for(predicate, timeout)

    def notify(self, n: int = 1) -> None:
        """``threading.Condition.notify``."""
        self._condition.notify(n)

    def notify_all(self) -> None:
        """``threading.Condition.notify_all``; without a waiter only its check that the lock is held."""
        condition = self._condition
        if condition._waiters:  # type: ignore[attr-defined]
            condition.notify_all()
        elif not self._is_owned():  # type: ignore[attr-defined]
            raise RuntimeError("cannot notify on un-acquired lock")


def _lockstep_conditions(node: object) -> None:
    """Give the node's PDO maps a :class:`_LockstepCondition` where they have canopen's ``threading.Condition``,
    unless a thread holds it or waits on it (taken on the node's way onto the network, before its maps can receive
    anything here)."""
    for name in ("tpdo", "rpdo"):
        maps = getattr(getattr(node, name, None), "map", None)
        if maps is None:
            continue
        for pdo_map in maps.values():
            old = getattr(pdo_map, "receive_condition", None)
            if type(old) is not threading.Condition or old._is_owned():  # type: ignore[attr-defined]
                continue  # not canopen's, or held by this very thread (a callback inside its with)
            if not old.acquire(False):
                continue  # another thread holds it
            try:
                if not old._waiters:  # type: ignore[attr-defined]
                    pdo_map.receive_condition = _LockstepCondition()
            finally:
                old.release()


class LockstepNetwork(canopen.Network):
    """canopen Network whose bus is a :class:`~hil.scheduler.Scheduler`.

    The drives' frames reach canopen's subscribers and node scanner as ``Network.notify`` hands them, without its call
    while the class's ``notify`` is canopen's own (a subclass that overrides ``notify`` has it called for each frame).
    A node added (``add_node``, ``network[node_id] = node``) gets PDO maps whose ``receive_condition`` notifies only
    when a thread waits on it (the frames arrive inside the host's own sends), and wakes one that does.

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
        # The look-ahead window (look_ahead): the time promised (armed, for the next send), the window's end while
        # one is open (None: none, and now_us is the scheduler's), the host's own time then, and the drives' frames
        # stamped at or after it, held until the host's time has passed them.
        self._ahead_until_us: int | None = None
        self._window_until_us: int | None = None
        self._host_us = 0
        self._held: deque[CanFrame] = deque()
        # _deliver and _hand_over call notify's subscribers and scanner themselves while notify is canopen's own.
        self._notify_inline = type(self).notify is canopen.Network.notify
        scheduler.sink = self._deliver
        if self._timed:
            scheduler.monitor = self._on_bus

    def __setitem__(self, node_id: int, node: canopen.RemoteNode | canopen.LocalNode) -> None:  # type: ignore[override]
        """canopen's (``add_node`` comes here), then the node's PDO maps get a :class:`_LockstepCondition`."""
        super().__setitem__(node_id, node)
        _lockstep_conditions(node)

    @property
    def now_us(self) -> int:
        """The host's time: the scheduler's ``now_us``; inside a look-ahead window (:meth:`look_ahead`) the time it
        would have without, where the scheduler may be further on."""
        if self._window_until_us is None:
            return self.scheduler.now_us
        return self._host_us

    @property
    def log_limit(self) -> int | None:
        """Frames :attr:`sent` and :attr:`received` each keep at least (``None``: all), as given."""
        return self._log_limit

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:  # type: ignore[override]
        """Put a frame on the bus and run the simulation until the drives have answered.

        Raises
        ------
        LockstepLookAheadError
            Inside a look-ahead window (:meth:`look_ahead`), for a frame some drive would not only latch: the frame
            is not sent, and the window is closed (:meth:`end_look_ahead`).
        """
        scheduler = self.scheduler
        window = self._window_until_us
        now_us = scheduler.now_us if window is None else self._host_us
        frame = new_frame(int(can_id), bytes(data), bool(remote), False, None, now_us, False)
        if window is not None:
            deferred = self._deferred
            if deferred is not None and not self.taps and scheduler.monitor is None:
                # A deferred send inside the window (a cyclic host's RxPDOs): the steps below with one call to the
                # scheduler (deliver_if_latched: latched_only, then deliver_now or inject), the frame put in sent
                # after its delivery, where below it goes in before: nothing the delivery calls sees sent (no taps,
                # no monitor; the drives' receive), so that it comes to the same.
                if not scheduler.deliver_if_latched(frame):
                    self._broken_promise(frame)
                sent = self.sent
                sent.append(frame)
                if len(sent) > self._log_capacity:
                    self.sent_dropped += self._trim(sent)
                self._ahead_until_us = None
                deferred.append(frame)
                return
            if not scheduler.latched_only(frame):
                self._broken_promise(frame)
        sent = self.sent
        sent.append(frame)
        if len(sent) > self._log_capacity:
            self.sent_dropped += self._trim(sent)
        deferred = self._deferred
        if deferred is not None:
            self._ahead_until_us = None  # a promise for a plain send only
            if not self._timed:
                for tap in self.taps:
                    tap(frame)
            if window is not None and now_us < scheduler.now_us:
                scheduler.deliver_now(frame)
            else:
                scheduler.inject(frame)
            deferred.append(frame)
            return
        if not self._timed:
            for tap in self.taps:
                tap(frame)
            if window is None:
                scheduler.inject(frame)
                ahead_us = self._ahead_until_us
                if ahead_us is None:
                    scheduler.run_until(now_us + self.response_time_us)  # a whole number of ticks (checked)
                else:
                    self._ahead_until_us = None
                    self._open_window(now_us + self.response_time_us, ahead_us)
                return
            if now_us < scheduler.now_us:
                scheduler.deliver_now(frame)
            else:
                scheduler.inject(frame)
            self._run_to(now_us + self.response_time_us)
            return
        scheduler.inject(frame)
        self._settle(frame)

    def look_ahead(self, until_us: int) -> None:
        """Promise that from the next frame sent until ``until_us`` the host sends only frames the drives only latch.

        A cyclic host that sends its SYNC and then, until the next period, only synchronous RxPDOs (which the next
        SYNC applies) says so before its SYNC. With the ideal medium the next send (not one in a :meth:`deferred`
        block) then opens a look-ahead window up to ``until_us``: its run goes on past ``response_time_us``, as far
        as ``until_us`` (a co-simulation's quiet ticks in one stretch where there were several), while the host
        stays where it would be. Inside the window:

        - :attr:`now_us` is the host's time, as without the window (``response_time_us`` after the send, and on as
          the host sends or waits); the frames it sends are stamped with it in :attr:`sent` and go to :attr:`taps`
          when sent, as without;
        - each frame the host sends must be one every drive only latches (:meth:`epos.EposDrive.latches_only`, asked
          when it is sent); it reaches them at once (:meth:`hil.scheduler.Scheduler.deliver_now`), and they take it
          in at their next tick, which is as good as at its own (only what a drive object holds, its count of
          ignored frames and its latched RxPDOs, read straight from it, shows the frame later);
        - the frames the drives make at or after the host's time are held, and handed over (:attr:`received`,
          :attr:`taps`, canopen) once the host's time has passed them, in order: where and when they would be
          without the window. The run ahead stops after the first tick that makes such frames, and goes on when
          the host catches up (so that a drive's frame reaches the others after the host's frames, as without).

        The window closes when the host's time reaches ``until_us`` (:meth:`run_until`, :meth:`run_for`, the end of
        a :meth:`deferred` block with ``until_us``, a send's run), and at :meth:`end_look_ahead`. The same ticks,
        frames, stamps and order as without the window.

        With a timed medium, a scheduler ``monitor``, drives that cannot say what they only latch, or ``until_us``
        no later than the send's own run, the promise changes nothing. It lapses unused if the next thing is not a
        plain send (a deferred send, a run).

        Parameters
        ----------
        until_us : int
            The end of the window: a whole number of ticks, not before :attr:`now_us` (a cyclic loop's next period).

        Raises
        ------
        ValueError
            If ``until_us`` is not a whole number of ticks or lies before :attr:`now_us`.
        RuntimeError
            If a window is open already, or inside a :meth:`deferred` block.
        """
        scheduler = self.scheduler
        until = until_us
        if type(until) is not int or until < 0 or until % scheduler.tick_us:  # the check, with its errors
            until = check_whole_ticks("until_us", until_us, scheduler.tick_us)
        if self._window_until_us is not None:
            raise RuntimeError(f"a look-ahead window up to {self._window_until_us} us is open already")
        if self._deferred is not None:
            raise RuntimeError("look_ahead inside a deferred block: the promise is for the next plain send")
        if until < scheduler.now_us:  # now_us: the scheduler's, no window being open
            raise ValueError(f"until_us = {until} us lies before now_us = {self.now_us} us")
        if not self._timed:
            self._ahead_until_us = until

    def end_look_ahead(self) -> None:
        """Close the look-ahead window now, if one is open (after an error, say): the frames held are handed over and
        :attr:`now_us` catches up with the simulation (the scheduler's, which may be further on). A promise not
        used yet lapses."""
        self._ahead_until_us = None
        if self._window_until_us is not None:
            self._close_window()

    def _open_window(self, host_us: int, until_us: int) -> None:
        """The run of the send that opens a look-ahead window: the host is at ``host_us`` after it."""
        scheduler = self.scheduler
        if until_us <= host_us or scheduler.monitor is not None or not scheduler.tells_latches:
            scheduler.run_until(host_us)  # nothing to look ahead for, or no way to
            return
        self._host_us = host_us
        self._window_until_us = until_us
        scheduler.run_ahead(until_us, host_us)

    def _run_to(self, t_us: int) -> None:
        """Bring the host to ``t_us`` (not before :attr:`now_us`): run the simulation there, or, inside a look-ahead
        window, as far as the window allows, and hand over the held frames the host's time has passed."""
        window = self._window_until_us
        scheduler = self.scheduler
        if window is None:
            scheduler.run_until(t_us)
            return
        if t_us >= window:
            self._close_window()
            if t_us > scheduler.now_us:
                scheduler.run_until(t_us)
            return
        self._release(t_us)
        self._host_us = t_us
        if scheduler.now_us < t_us:  # the run ahead stopped at frames: on, with those after t_us held
            scheduler.run_ahead(window, t_us)

    def _release(self, t_us: int) -> None:
        """Hand over the held frames stamped before ``t_us``, in order, each at its own time (as the host is then)."""
        held = self._held
        while held and held[0].timestamp_us < t_us:
            frame = held.popleft()
            self._host_us = frame.timestamp_us
            self._hand_over(frame)

    def _close_window(self) -> None:
        # Every held frame, in order (all stamped before the scheduler's time); a frame sent while they are handed
        # over (from a canopen callback) is judged by the window still.
        held = self._held
        while held:
            frame = held.popleft()
            self._host_us = frame.timestamp_us
            self._hand_over(frame)
        self._window_until_us = None

    def _broken_promise(self, frame: CanFrame) -> None:
        until_us = self._window_until_us
        host_us = self._host_us
        ahead_us = self.scheduler.now_us
        self._close_window()
        raise LockstepLookAheadError(
            f"the host sent {frame.can_id:03X} at t = {host_us} us inside a look-ahead window up to {until_us} us "
            "(LockstepNetwork.look_ahead), but some drive would do more with it than latch it; the simulation had "
            f"run on to {ahead_us} us already. The frame was not sent; the window is closed (now_us = "
            f"{self.scheduler.now_us} us)."
        )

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
            if until_us is not None and (type(until_us) is not int or until_us < 0 or until_us % self.scheduler.tick_us):
                until_us = check_whole_ticks("until_us", until_us, self.scheduler.tick_us)  # with its errors
            self._deferred_until_us = until_us
        return self._deferral

    def _end_deferral(self, run: bool) -> None:
        frames, self._deferred = self._deferred, None
        until_us, self._deferred_until_us = self._deferred_until_us, None
        if not run or not frames:
            if run and until_us is not None and until_us > self.now_us:
                self._run_to(until_us)
            return
        scheduler = self.scheduler
        if self._timed:
            self._settle(frames[-1])
            if until_us is not None and until_us > scheduler.now_us:
                scheduler.run_until(until_us)
        else:
            target = (scheduler.now_us if self._window_until_us is None else self._host_us) + self.response_time_us
            self._run_to(target if until_us is None or until_us < target else until_us)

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
        """The scheduler's sink: a drive's frame to the host (:meth:`_hand_over`), or, inside a look-ahead window,
        held if it was made at or after the host's time."""
        if self._window_until_us is not None and frame.timestamp_us >= self._host_us:
            self._held.append(frame)  # made after the host's time: handed over when the host has passed it
            return
        self._hand_over(frame)

    def _hand_over(self, frame: CanFrame) -> None:
        """A drive's frame to the host: :attr:`received`, :attr:`taps` (ideal medium), canopen."""
        received = self.received
        received.append(frame)
        if len(received) > self._log_capacity:
            self.received_dropped += self._trim(received)
        if not self._timed:
            for tap in self.taps:
                tap(frame)
        if self._notify_inline:  # Network.notify written out: its subscribers, then its scanner
            can_id = frame.can_id
            subscribers = self.subscribers
            if can_id in subscribers:
                data = bytearray(frame.data)
                timestamp = frame.timestamp_us * 1e-6
                for callback in subscribers[can_id]:
                    callback(can_id, data, timestamp)
            scanner = self.scanner
            if type(scanner) is not _NodeScanner or (can_id & 0x7F) not in scanner.nodes:
                scanner.on_message_received(can_id)  # (canopen's scanner: nothing to do for a node it has found)
        else:
            self.notify(frame.can_id, bytearray(frame.data), frame.timestamp_us * 1e-6)

    def run_for(self, duration_us: int) -> None:
        """Let simulated time pass (the drives run, their frames reach the host)."""
        self._ahead_until_us = None
        if self._window_until_us is None:
            self.scheduler.run_for(duration_us)
        else:
            self._run_to(self._host_us + check_whole_ticks("duration_us", duration_us, self.scheduler.tick_us))

    def run_until(self, t_us: int) -> None:
        """Run the simulation until ``now_us == t_us``."""
        self._ahead_until_us = None
        if self._window_until_us is None:
            self.scheduler.run_until(t_us)
            return
        target = check_whole_ticks("t_us", t_us, self.scheduler.tick_us)
        if target < self._host_us:
            raise ValueError(f"t_us = {target} us lies before now_us = {self._host_us} us")
        self._run_to(target)


class _Deferral:
    """The context manager :meth:`LockstepNetwork.deferred` returns (one per network; re-entrant by nesting)."""

    __slots__ = ("_network", "_outer")

    def __init__(self, network: LockstepNetwork) -> None:
        self._network = network
        self._outer: list[bool] = []

    def __enter__(self) -> None:
        network = self._network
        if network._deferred is None:  # an outer block: the frames queue until its end
            network._deferred = []
            self._outer.append(True)
        else:
            self._outer.append(False)  # already deferring: the outer block runs the simulation

    def __exit__(self, exc_type: object, exc: object, traceback: object) -> None:
        if self._outer.pop():
            self._network._end_deferral(run=exc_type is None)
