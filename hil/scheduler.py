"""The co-simulation master: owns simulation time and steps the drives in a fixed, documented order.

The scheduler is pure: no clock, no thread, no python-can. Lockstep runs call :meth:`Scheduler.run_until`
directly; real-time runs (:mod:`hil.serve`) call :meth:`Scheduler.step` from a paced loop. Both modes go
through the same step, so a real-time run differs from a lockstep run only in when frames cross the edge.
Stretches of quiet ticks may run at once (:meth:`Scheduler.run_quiet`: a co-simulation's, or free drives' through
:mod:`hil.free_quiet`, whose compiled kernel loads in a background thread), with the same results.

Between the drives sits a medium. By default it is ideal: a frame sent at one tick reaches the others at
the next. With a timed medium (:class:`hil.bus.simbus.SimBus`, any object of the :class:`Medium`
protocol) frames take their bit time on the wire, contend in arbitration and may be hit by faults.
"""

from __future__ import annotations

import operator
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Final, NamedTuple, Protocol, TypeAlias, runtime_checkable

from epos.drive import TICK_US, EposDrive
from epos.frames import CanFrame, new_frame

__all__ = [
    "HOST",
    "Delivery",
    "DriveLike",
    "FrameSink",
    "Medium",
    "Scheduler",
    "Sender",
    "check_whole_ticks",
    "restamped",
]

#: Where the scheduler puts the frames the drives produce (the bus edge, a trace, a test's list).
FrameSink = Callable[[CanFrame], None]

#: Who put a frame on the bus: a drive's node ID, or :data:`HOST`.
Sender: TypeAlias = int | str

#: The sender of every frame injected from outside (:meth:`Scheduler.inject`): the host, or the python-can
#: bus in a real-time run.
HOST: Final = "host"

#: CANopen node IDs (CiA 301): 1 to 127.
_NODE_ID_MIN = 1
_NODE_ID_MAX = 127


@runtime_checkable
class DriveLike(Protocol):
    """What the scheduler needs from a drive: the sans-I/O contract of DESIGN section 4.

    Attributes
    ----------
    node_id : int
        CANopen node ID, 1 to 127.
    """

    node_id: int

    def receive(self, frame: CanFrame) -> None:
        """Latch one frame taken off the bus. Never transmits, never changes visible state."""
        ...

    def advance(self, now_us: int) -> list[CanFrame]:
        """Do the work due up to ``now_us`` and return the frames to send, in order."""
        ...

    def next_deadline_us(self) -> int | None:
        """The earliest time at which :meth:`advance` would act without new input (``None``: never)."""
        ...


class Delivery(NamedTuple):
    """A frame a timed medium hands back at the end of its transmission.

    Attributes
    ----------
    frame : CanFrame
        Stamped with its end-of-frame time. An error frame has ``error=True``.
    sender : int, str or None
        Who sent it (``None`` for an error frame: every node sees it, the sender included).
    offline : frozenset
        Senders that are bus-off at that instant: they receive nothing.
    """

    frame: CanFrame
    sender: Sender | None
    offline: frozenset[Sender]


@runtime_checkable
class Medium(Protocol):
    """A timed CAN medium between the drives and the outside (:class:`hil.bus.simbus.SimBus`)."""

    @property
    def next_ticket(self) -> int:
        """The ticket the next :meth:`enqueue` returns; tickets count up from 0."""
        ...

    def enqueue(self, frame: CanFrame, sender: Sender, now_us: int) -> int:
        """Take a frame produced at ``now_us`` by ``sender``; return its ticket."""
        ...

    def advance(self, now_us: int) -> list[Delivery]:
        """Run the medium to ``now_us``; return the frames whose transmission ended by then, in bus order."""
        ...

    def oldest_ticket(self) -> int | None:
        """The smallest ticket of a frame still on its way (``None``: none)."""
        ...


def check_whole_ticks(name: str, value_us: int, tick_us: int) -> int:
    """Check that a period or time is a whole, non-negative number of base ticks.

    Parameters
    ----------
    name : str
        Name of the parameter, quoted in the error message.
    value_us : int
        The value to check, in microseconds. Any integer type (``operator.index``); floats are refused.
    tick_us : int
        The base tick, in microseconds.

    Returns
    -------
    int
        ``value_us`` as a plain ``int``.

    Raises
    ------
    ValueError
        If ``value_us`` is negative or not a multiple of ``tick_us``.
    TypeError
        If ``value_us`` is not an integer.
    """
    try:
        value = operator.index(value_us)
    except TypeError:
        raise TypeError(f"{name} must be an integer number of microseconds, got {value_us!r}") from None
    if value < 0:
        raise ValueError(f"{name} must not be negative, got {value} us")
    if value % tick_us:
        raise ValueError(f"{name} = {value} us is not a whole number of {tick_us} us ticks")
    return value


class Scheduler:
    """Step drives on an integer-microsecond base tick, in a fixed order.

    Time: ``now_us`` starts at 0 and is the time of the next tick to run. :meth:`step` runs the tick at
    ``t = now_us`` and then sets ``now_us = t + tick_us``; so after ``run_until(T)`` exactly the ticks
    ``0, tick_us, ..., T - tick_us`` have run and ``now_us == T``. Every drive's :meth:`~DriveLike.advance`
    is called at every tick (the drive's 10 kHz current loop needs it), not only at its deadlines.

    Step order at the tick ``t``, ideal medium (``medium=None``, the default):

    (a) **Deliver.** Every frame taken off the bus since the previous tick is re-stamped with ``t`` and given
        to the drives' ``receive()``, in arrival order: first the frames the drives themselves sent at the
        previous tick (in the order they went out), then the frames injected from outside (:meth:`inject`)
        since then. A frame goes to every drive except the one that sent it: CAN is a shared medium, and a
        controller does not receive its own frames. Drives filter COB-IDs themselves. Each injected frame
        also goes to ``monitor``, before the drives.
    (b) **Advance.** ``advance(t)`` on each drive, in ascending node-ID order.
    (c) **Send.** Each frame produced in (b), stamped with ``t``, goes to ``monitor`` and then to ``sink``, in
        the order produced (node-ID order, then each drive's own order). It is delivered to the other drives
        at ``t + tick_us``.

    Step order at the tick ``t``, timed medium (``medium=SimBus(...)``):

    (a) **Deliver.** First the frames injected since the previous tick are enqueued on the medium with
        production time ``t``, in injection order (sender :data:`HOST`). Then the medium is advanced to ``t``
        and every frame whose end of frame lies at or before ``t`` is delivered, in bus order, stamped with
        its end-of-frame time: to ``monitor``; then to every drive except its sender and the bus-off ones;
        then, if a drive sent it, to ``sink`` (the outside; not if :data:`HOST` is bus-off). An error frame
        goes to ``monitor`` and to every drive that is not bus-off, as ``CanFrame(error=True)``, and not to
        ``sink``.
    (b) **Advance.** ``advance(t)`` on each drive, in ascending node-ID order; a drive reacts here to what
        (a) delivered in the same tick.
    (c) **Send.** Each frame produced in (b), stamped with ``t``, is enqueued on the medium with production
        time ``t``, in the order produced. It reaches the others at the first tick at or after its end of
        frame: the earliest is ``t + tick_us`` when the frame is shorter than a tick, later on a busy bus.

    Parameters
    ----------
    drives : Sequence[DriveLike]
        The drives on the bus; node IDs must be distinct and in 1..127. The scheduler keeps them sorted by
        node ID.
    tick_us : int, default 100
        The base tick in microseconds (100 us: the EPOS2 current-loop period).
    sink : callable, optional
        Called with each frame the drives send, in order (ideal medium: when produced; timed medium: when
        delivered). ``None`` discards them (they still reach the other drives). An exception from the sink
        propagates out of :meth:`step`.
    medium : Medium, optional
        A timed medium (:class:`hil.bus.simbus.SimBus`); ``None``: the ideal one-tick medium.
    monitor : callable, optional
        Called with every frame on the bus, whoever sent it, in bus order (a trace recorder); with a timed
        medium stamped with the end-of-frame time, error frames included.
    quiet_ticks : bool or None, default None
        Whether drives on free shafts run their quiet ticks in one compiled call (:meth:`run_quiet`,
        :class:`hil.free_quiet.FreeQuietGroup`): ``None`` when the kernels are compiled (``EPOS_HIL_NO_JIT``
        unset), ``True`` also with the Python kernel, ``False`` never (nor a co-simulation's: :meth:`run_quiet`
        then always returns 0). The results are the same bits either way.

    Attributes
    ----------
    drives : tuple of DriveLike
        The drives, in node-ID order.
    tick_us : int
        The base tick.
    sink : callable or None
        Where the drives' frames go; may be replaced between steps.
    medium : Medium or None
        The timed medium, if any.
    monitor : callable or None
        The bus monitor; may be replaced between steps.

    Raises
    ------
    ValueError
        If ``tick_us`` is not a positive integer, or a node ID is out of range or repeated.
    TypeError
        If ``medium`` does not implement :class:`Medium`.

    Notes
    -----
    :meth:`inject` may be called from another thread (it only appends to a deque); everything else must be
    called from one thread.
    """

    def __init__(
        self,
        drives: Sequence[DriveLike],
        tick_us: int = 100,
        *,
        sink: FrameSink | None = None,
        medium: Medium | None = None,
        monitor: FrameSink | None = None,
        quiet_ticks: bool | None = None,
    ) -> None:
        try:
            tick = operator.index(tick_us)
        except TypeError:
            raise TypeError(f"tick_us must be an integer number of microseconds, got {tick_us!r}") from None
        if tick <= 0:
            raise ValueError(f"tick_us must be positive, got {tick} us")
        seen: set[int] = set()
        for drive in drives:
            node_id = drive.node_id
            if not _NODE_ID_MIN <= node_id <= _NODE_ID_MAX:
                raise ValueError(f"drive node_id {node_id} is outside {_NODE_ID_MIN}..{_NODE_ID_MAX}")
            if node_id in seen:
                raise ValueError(f"two drives have node_id {node_id}")
            seen.add(node_id)
        if medium is not None and not isinstance(medium, Medium):
            raise TypeError(f"medium must implement hil.scheduler.Medium (enqueue, advance, ...), got {medium!r}")
        self.drives: tuple[DriveLike, ...] = tuple(sorted(drives, key=lambda d: d.node_id))
        self.tick_us: int = tick
        self.sink: FrameSink | None = sink
        self.medium: Medium | None = medium
        self.monitor: FrameSink | None = monitor
        self._now_us = 0
        self._ticks = 0
        self._frames_in = 0
        self._frames_out = 0
        self._queued = 0  # ideal medium: frames injected or produced so far
        self._inbox: deque[tuple[CanFrame, Sender]] = deque()
        # Frames the drives sent at the previous tick, with the index of the sender in self.drives.
        self._echo: list[tuple[int, CanFrame]] = []
        # A co-simulation whose ports are all the drives runs stretches of quiet ticks at once (run_quiet); so do
        # drives that are all EposDrives on free shafts (hil.free_quiet, imported only then; it loads numba in a
        # background thread).
        group = getattr(self.drives[0], "quiet_group", None) if self.drives else None
        if group is not None and (
            any(getattr(d, "quiet_group", None) is not group for d in self.drives)
            or len(self.drives) != len(group.ports)
            or tick != TICK_US
        ):
            group = None
        if (
            group is None
            and quiet_ticks is not False
            and tick == TICK_US
            and self.drives
            and all(type(d) is EposDrive and not d.external_shaft for d in self.drives)
        ):
            from .free_quiet import FreeQuietGroup

            group = FreeQuietGroup.for_drives(self.drives, quiet_ticks=quiet_ticks)  # loads its kernel meanwhile
        self._quiet_group: Any = None if quiet_ticks is False else group
        self._index_of = {drive.node_id: index for index, drive in enumerate(self.drives)}
        # Each drive's node ID and receive, taken once (a delivery calls them for every frame and drive).
        self._node_ids = tuple(drive.node_id for drive in self.drives)
        self._receivers = tuple(drive.receive for drive in self.drives)
        # Step (a)'s recipients, per sender: a drive's frame goes to the others (by the sender's index in
        # self.drives, and by its node ID for a frame injected in a drive's name); a frame from outside to all.
        self._others = tuple(
            tuple(receive for j, receive in enumerate(self._receivers) if j != i) for i in range(len(self.drives))
        )
        self._others_of = dict(zip(self._node_ids, self._others))
        # Whether the frames a quiet stretch ends with (the group's last_tick_frames, in its drives' order) are in
        # node-ID order already, so that _send_made need not sort them.
        self._made_in_order = bool(getattr(self._quiet_group, "frames_in_node_order", False))
        # Whether a stretch may go past a first tick whose intake made frames the others only latch (a co-simulation's
        # on the ideal medium: run_quiet's past_made).
        self._past_made = medium is None and hasattr(self._quiet_group, "first_tick_frames")
        # A free group's wait for its kernel (run_until calls it before a stretch); None: nothing to wait for.
        self._wait_ready: Callable[[], object] | None = getattr(self._quiet_group, "wait_ready", None)
        # Each drive's latches_only (a co-simulation port's drive's), for stretches that run through deliveries
        # (run_quiet on a timed medium); None if a drive has none.
        checks = [getattr(getattr(drive, "drive", drive), "latches_only", None) for drive in self.drives]
        self._latch_checks: tuple[Callable[[CanFrame], bool], ...] | None = (
            tuple(checks) if all(callable(check) for check in checks) else None  # type: ignore[arg-type]
        )
        # And each drive's looked_at_ids, if all have one (latched_only asks latches_only only for those identifiers).
        looked = [getattr(getattr(drive, "drive", drive), "looked_at_ids", None) for drive in self.drives]
        known = self._latch_checks is not None and all(callable(f) for f in looked)
        self._looked_at: tuple[Callable[[], Any], ...] | None = tuple(looked) if known else None  # type: ignore[arg-type]
        # And each drive's latch_state, if all have one: latched_only keeps its answers while the drives' states are the
        # same objects, looked at once per tick count (_latch_memo: the tick count, the states, the answers by frame).
        states = [getattr(getattr(drive, "drive", drive), "latch_state", None) for drive in self.drives]
        known = known and all(callable(f) for f in states)
        self._latch_states: tuple[Callable[[], tuple[object, object]], ...] | None = (
            tuple(states) if known else None  # type: ignore[arg-type]
        )
        self._latch_memo: tuple[int, list[object], dict[tuple[Any, ...], bool]] | None = None
        # A timed medium's recipients per sender, taken once: (node ID, receive, latches_only) of every drive but
        # the sender (by node ID), or of every drive (a frame from outside, an error frame: _timed_everyone).
        everyone = tuple(zip(self._node_ids, self._receivers, checks))
        self._timed_everyone = everyone
        self._timed_others_of = {node_id: tuple(r for r in everyone if r[0] != node_id) for node_id in self._node_ids}

    @property
    def now_us(self) -> int:
        """Time of the next tick to run, in microseconds (0 before the first step)."""
        return self._now_us

    def inject(self, frame: CanFrame, *, sender: Sender = HOST) -> None:
        """Queue a frame from outside (the host, the bus); it enters the bus at the next tick.

        Parameters
        ----------
        frame : CanFrame
            The frame; its timestamp is replaced by the time of the tick that delivers it (ideal medium) or
            by its end-of-frame time (timed medium).
        sender : int or str, default HOST
            Who sends it; a drive with this node ID does not receive it. Bus-off windows name senders.
        """
        self._inbox.append((frame, sender))

    def mark(self) -> int:
        """A mark of every frame queued so far (injected or produced), for :meth:`settled`."""
        if self.medium is None:
            return self._queued + len(self._inbox)
        return self.medium.next_ticket + len(self._inbox)

    def settled(self, mark: int) -> bool:
        """Whether every frame queued before ``mark`` (from :meth:`mark`) has left the medium.

        Delivered, dropped or abandoned frames have left it; with the ideal medium the answer is
        conservative (no frame at all in transit).
        """
        medium = self.medium
        if medium is None:
            return not self._inbox and not self._echo
        if mark > medium.next_ticket:
            return False  # some are still in the inbox
        oldest = medium.oldest_ticket()
        return oldest is None or oldest >= mark

    def step(self) -> None:
        """Run one tick at ``t = now_us`` (steps a, b, c of the class docstring), then advance ``now_us``."""
        if self.medium is not None:
            self._step_timed(self.medium)
            return
        t_us = self._now_us
        if self._echo or self._inbox:
            self._deliver(t_us)
        self._advance_and_send(t_us)

    def _deliver(self, t_us: int) -> None:
        """Step (a) with the ideal medium: the drives' own frames of the previous tick, then the outside frames."""
        echo = self._echo
        if echo:
            self._echo = []
            others = self._others
            for sender, frame in echo:
                stamped = frame if frame.timestamp_us == t_us else restamped(frame, t_us)
                for receive in others[sender]:
                    receive(stamped)
        inbox = self._inbox
        if inbox:
            monitor = self.monitor
            others_of = self._others_of
            everyone = self._receivers
            while inbox:
                frame, origin = inbox.popleft()
                stamped = frame if frame.timestamp_us == t_us else restamped(frame, t_us)
                self._queued += 1
                self._frames_in += 1
                if monitor is not None:
                    monitor(stamped)
                for receive in others_of.get(origin, everyone):  # type: ignore[call-overload]
                    receive(stamped)

    def _advance_and_send(self, t_us: int) -> None:
        """Steps (b) and (c) with the ideal medium, then ``now_us`` on by one tick."""
        # (b) advance in node-ID order; (c) send in the order produced.
        produced = self._advance_drives(t_us)
        if produced:
            self._send(produced)
        self._ticks += 1
        self._now_us = t_us + self.tick_us

    def _send(self, produced: list[tuple[int, CanFrame]]) -> None:
        """Step (c) with the ideal medium: the drives' frames of this tick to the monitor and the sink, in order;
        the other drives get them at the next tick."""
        sink = self.sink
        monitor = self.monitor
        for _, frame in produced:
            self._frames_out += 1
            self._queued += 1
            if monitor is not None:
                monitor(frame)
            if sink is not None:
                sink(frame)
        self._echo = produced

    def _enqueue(self, medium: Medium, produced: list[tuple[int, CanFrame]], t_us: int) -> None:
        """Step (c) with a timed medium: the drives' frames of the tick at ``t_us`` onto the medium, in order."""
        drives = self.drives
        for index, frame in produced:
            self._frames_out += 1
            medium.enqueue(frame, drives[index].node_id, t_us)

    def _advance_drives(self, t_us: int) -> list[tuple[int, CanFrame]]:
        produced: list[tuple[int, CanFrame]] = []
        for index, drive in enumerate(self.drives):
            frames = drive.advance(t_us)
            if frames:  # most ticks produce nothing
                for frame in frames:
                    produced.append((index, _stamped(frame, t_us)))
        return produced

    def _step_timed(self, medium: Medium) -> None:
        t_us = self._now_us
        self._deliver_timed(medium, t_us)
        # (b) advance in node-ID order; (c) enqueue in the order produced.
        self._enqueue(medium, self._advance_drives(t_us), t_us)
        self._ticks += 1
        self._now_us = t_us + self.tick_us

    def _deliver_timed(self, medium: Medium, t_us: int) -> None:
        """Step (a) with a timed medium: enqueue what came from outside, then hand out what it finished by ``t_us``."""
        inbox = self._inbox
        while inbox:
            frame, origin = inbox.popleft()
            medium.enqueue(_stamped(frame, t_us), origin, t_us)
        deliveries = medium.advance(t_us)
        if deliveries:
            self._hand_out(deliveries)

    def _hand_out(self, deliveries: list[Delivery]) -> None:
        """Step (a)'s second half with a timed medium: each delivery to the monitor, the drives and the sink."""
        monitor = self.monitor
        others_of = self._timed_others_of
        everyone = self._timed_everyone
        for frame, origin, offline in deliveries:
            if monitor is not None:
                monitor(frame)
            if offline:  # some drives are bus-off
                for node_id, receive, _ in others_of.get(origin, everyone):
                    if node_id not in offline:
                        receive(frame)
            else:
                for _, receive, _ in others_of.get(origin, everyone):
                    receive(frame)
            if frame.error:
                continue
            if isinstance(origin, str):  # from outside: the sender is the host side
                self._frames_in += 1
            elif self.sink is not None and HOST not in offline:
                self.sink(frame)

    def _latches_only(self, deliveries: list[Delivery]) -> bool:
        """Whether every drive that a delivery reaches would only count or latch it (``EposDrive.latches_only``)."""
        if self._latch_checks is None:
            return not deliveries
        others_of = self._timed_others_of
        everyone = self._timed_everyone
        for frame, origin, offline in deliveries:
            for node_id, _, latches_only in others_of.get(origin, everyone):
                if node_id not in offline and not latches_only(frame):
                    return False
        return True

    def run_until(self, t_us: int) -> None:
        """Run ticks until ``now_us == t_us`` (lockstep: as fast as possible).

        Parameters
        ----------
        t_us : int
            Target time in microseconds: a whole number of ticks, not before ``now_us``. The tick at
            ``t_us`` itself is not run (it is the next one).

        Raises
        ------
        ValueError
            If ``t_us`` is not a whole number of ticks or lies before ``now_us``.
        """
        target = t_us
        if type(target) is not int or target < self._now_us or target % self.tick_us:  # the checks, with their errors
            target = check_whole_ticks("t_us", t_us, self.tick_us)
            if target < self._now_us:
                raise ValueError(f"t_us = {target} us lies before now_us = {self._now_us} us")
        quiet = self._quiet_group is not None
        if quiet and target > self._now_us:
            wait_ready = self._wait_ready  # free drives: the kernel may still be loading
            if wait_ready is not None:
                wait_ready()
        while self._now_us < target:
            if quiet and self.run_quiet(
                (target - self._now_us) // self.tick_us, through_deliveries=True, past_made=True
            ):
                continue
            self.step()

    def run_ahead(self, t_us: int, hold_from_us: int) -> None:
        """:meth:`run_until` ``t_us``, but stop after the first tick at or after ``hold_from_us`` that sends frames.

        For a caller that is behind the simulation (:meth:`hil.host.lockstep.LockstepNetwork.look_ahead`: a host at
        ``hold_from_us`` that will send only frames the drives only latch, handed to them with :meth:`deliver_now`):
        the simulation stops where a drive's frame would reach the others after the host's frames; a stretch that
        starts at or after ``hold_from_us`` ends at its first tick if that tick sends frames (``past_made`` only
        before it). The same ticks as :meth:`run_until`, in other calls. Ideal medium only.

        Raises
        ------
        ValueError
            As :meth:`run_until`; or with a timed medium.
        """
        if self.medium is not None:
            raise ValueError("run_ahead is for the ideal medium")
        target = t_us
        if type(target) is not int or target < self._now_us or target % self.tick_us:  # the checks, with their errors
            target = check_whole_ticks("t_us", t_us, self.tick_us)
            if target < self._now_us:
                raise ValueError(f"t_us = {target} us lies before now_us = {self._now_us} us")
        quiet = self._quiet_group is not None
        if quiet and target > self._now_us:
            wait_ready = self._wait_ready
            if wait_ready is not None:
                wait_ready()
        tick_us = self.tick_us
        while self._now_us < target:
            start_us = self._now_us
            if not (
                quiet
                and self.run_quiet(
                    (target - start_us) // tick_us, through_deliveries=True, past_made=start_us < hold_from_us
                )
            ):
                self.step()
            if self._echo and self._now_us - tick_us >= hold_from_us:
                return  # the last tick sent frames (left in the echo): the caller catches up first

    @property
    def tells_latches(self) -> bool:
        """Whether every drive can say which frames it only latches (:meth:`latched_only` never returns ``None``)."""
        return self._latch_checks is not None

    def latched_only(self, frame: CanFrame) -> bool | None:
        """Whether every drive would only count or latch ``frame`` from outside (:meth:`epos.EposDrive.latches_only`,
        in the drives' present state); ``None`` if a drive cannot say (it has no ``latches_only``).

        The drives' state as the ticks left it: an answer is kept for frames of the same identifier, length and flags
        while the drives' :meth:`~epos.EposDrive.latch_state` objects stay the same, looked at again after ticks ran
        (what a drive only latches changes only in a tick: NMT, the PDO configuration, the SYNC COB-ID).
        """
        checks = self._latch_checks
        if checks is None:
            return None
        states = self._latch_states
        if states is None:
            return self._latched_by_all(frame)
        memo = self._latch_memo
        ticks = self._ticks
        if memo is None or memo[0] != ticks:
            # The drives' states as one flat list of their objects, compared object by object (is).
            now: list[object] = []
            for state in states:
                now += state()
            if memo is None or len(now) != len(memo[1]) or not all(map(operator.is_, memo[1], now)):
                memo = (ticks, now, {})
            else:
                memo = (ticks, memo[1], memo[2])
            self._latch_memo = memo
        key = (frame.can_id, len(frame.data), frame.rtr, frame.extended, frame.error)
        answers = memo[2]
        answer = answers.get(key)
        if answer is None:
            answer = answers[key] = self._latched_by_all(frame)
        return answer

    def _latched_by_all(self, frame: CanFrame) -> bool:
        """:meth:`latched_only`'s answer, asked of every drive (latches_only only for the identifiers it looks at)."""
        checks = self._latch_checks
        assert checks is not None
        looked = self._looked_at
        if looked is None:
            return all(check(frame) for check in checks)
        can_id = frame.can_id
        for check, looked_at_ids in zip(checks, looked):
            if can_id in looked_at_ids() and not check(frame):  # a frame on no identifier looked at: only counted
                return False
        return True

    def deliver_if_latched(self, frame: CanFrame) -> bool:
        """``latched_only(frame)``, then, if true, ``deliver_now(frame)`` for a frame stamped before ``now_us`` or
        ``inject(frame)`` for the others, in one call: what a host inside a look-ahead window does with each frame it
        sends (:meth:`hil.host.lockstep.LockstepNetwork.look_ahead`), the same steps and errors as the calls.

        Returns
        -------
        bool
            Whether the frame was delivered or queued; False (some drive would do more with it than latch it, or a
            drive cannot say): neither, nothing changed but :meth:`latched_only`'s memo.
        """
        if not self.latched_only(frame):
            return False
        if frame.timestamp_us >= self._now_us:
            self.inject(frame)
        else:
            self.deliver_now(frame)
        return True

    def deliver_now(self, frame: CanFrame) -> None:
        """Hand a frame from outside to every drive at once, stamped as it is (ideal medium).

        For a frame that the ideal medium would have delivered at an earlier tick, its stamp, than ``now_us`` (a
        caller behind the simulation, :meth:`run_ahead`) and that every drive only latches (:meth:`latched_only`):
        taking it in at their next tick comes to the same. Goes to ``monitor`` and is counted as :meth:`step` (a)
        does; the frames the drives sent at the previous tick, still to be delivered at ``now_us``, come after it.

        Raises
        ------
        ValueError
            With a timed medium, or if ``frame`` is stamped at or after ``now_us`` (:meth:`inject` it).
        """
        if self.medium is not None:
            raise ValueError("deliver_now is for the ideal medium")
        if frame.timestamp_us >= self._now_us:
            raise ValueError(
                f"a frame stamped {frame.timestamp_us} us is not behind now_us = {self._now_us} us: inject it"
            )
        self._queued += 1
        self._frames_in += 1
        if self.monitor is not None:
            self.monitor(frame)
        for receive in self._receivers:
            receive(frame)

    def run_quiet(
        self,
        max_ticks: int,
        *,
        through_deliveries: bool = False,
        settle_mark: int | None = None,
        past_made: bool = False,
    ) -> int:
        """Run up to ``max_ticks`` ticks at once if nothing is on the bus and the drives have nothing to do.

        For a scheduler on the ports of one :class:`~hil.cosim.CoSimulation`, or on :class:`epos.EposDrive` drives
        that all have free shafts (else it returns 0): with no frame in transit (a timed medium), and none waiting
        or to be echoed or, with the ideal medium, once those have been delivered at this tick, it hands
        the stretch to :meth:`~hil.cosim.CoSimulation.run_quiet_ticks`, which runs the drives' current loops and the
        plant compiled, or to :meth:`~hil.free_quiet.FreeQuietGroup.run_quiet_ticks`, which runs the free drives'
        current loops and motors compiled; with the same results as :meth:`step` tick by tick. :meth:`run_until`
        calls it by itself (waiting first, once, for the free drives' kernel to load); so does the real-time loop
        (:mod:`hil.serve`), which does not wait: until the kernel is loaded this returns 0.

        ``through_deliveries`` (a timed medium and a co-simulation's ports; :meth:`run_until` asks for it): the
        stretch may also run while frames are on the bus, through the ticks that deliver them, as long as every
        drive they reach would only count or latch them (:meth:`epos.EposDrive.latches_only`: others' PDOs,
        synchronous RxPDOs). The stretch runs in parts from one delivery to the next; each tick's deliveries are
        handed out before its part, as :meth:`step` hands them out (monitor, drives, sink), and the drives take
        them in at the stretch's end. A delivery that a drive would do more with ends the stretch before its tick,
        which is then run here, as a stretch of one tick or the ordinary way (as is the first tick, if it is not
        quiet). With ``settle_mark``
        (from :meth:`mark`) the stretch ends with the tick after which :meth:`settled` turns true, so that a caller
        waiting for it sees it at the same tick as stepping one by one.

        ``past_made`` (the ideal medium and a co-simulation's ports; :meth:`run_until` asks for it): the stretch may
        go on past a first tick at which the frames delivered made the drives send frames (a SYNC's TxPDOs), when
        every other drive only latches them (:meth:`~hil.cosim.CoSimulation.run_quiet_ticks`). Those frames go to
        ``monitor`` and ``sink`` after the stretch, stamped with that first tick, before the stretch's last tick's,
        and to the other drives then (they take them in at their next tick, as good as at the second).

        Returns
        -------
        int
            The ticks run (``now_us`` advanced by as many); 0: call :meth:`step`. With frames delivered at this tick
            and the tick not quiet, that tick is run here as :meth:`step` runs it, and the result is 1.
        """
        group = self._quiet_group
        if group is None or max_ticks <= 0:
            return 0
        medium = self.medium
        if medium is not None and through_deliveries and getattr(group, "quiet_ticks_in_parts", False):
            return self._run_quiet_through(group, medium, max_ticks, settle_mark)
        if medium is None and (self._inbox or self._echo):
            # Frames to deliver at this tick: delivered first (step a), then the drives say whether the tick is
            # quiet all the same (frames that only latch, such as synchronous RxPDOs, or others' PDOs a drive
            # ignores). If it is not, this tick runs here the ordinary way (steps b and c), after the delivery.
            t_us = self._now_us
            self._deliver(t_us)
            if past_made and self._past_made:
                ran = int(group.run_quiet_ticks(t_us, max_ticks, None, True))
                if ran > 1 and group.first_tick_frames:
                    self._send_first(group, t_us)
            else:
                ran = int(group.run_quiet_ticks(t_us, max_ticks))
            if not ran:
                self._advance_and_send(t_us)
                return 1
        else:
            if self._inbox or self._echo:
                return 0
            if medium is not None:
                idle = getattr(medium, "idle_until_us", None)
                horizon = idle() if callable(idle) else -1
                if horizon is not None:
                    if horizon < self._now_us:
                        return 0
                    max_ticks = min(max_ticks, (horizon - self._now_us) // self.tick_us + 1)
            ran = int(group.run_quiet_ticks(self._now_us, max_ticks))
            if not ran:
                return 0
        last_us = self._now_us + (ran - 1) * self.tick_us
        if medium is not None and medium.advance(last_us):
            raise RuntimeError(f"the medium delivered frames up to {last_us} us in ticks it called idle")
        made = getattr(group, "last_tick_frames", None)  # a group whose stretches never end with frames has none
        if made:  # the stretch ended at a whole millisecond, whose 1 kHz tasks and services made these: step (c)
            group.last_tick_frames = []
            self._send_made(made, last_us)
        self._ticks += ran
        self._now_us = last_us + self.tick_us
        return ran

    def _run_quiet_through(self, group: Any, medium: Medium, max_ticks: int, settle_mark: int | None) -> int:
        """:meth:`run_quiet` through deliveries (``through_deliveries``), on a timed medium."""
        t_us = self._now_us
        tick_us = self.tick_us
        self._deliver_timed(medium, t_us)  # (a) of the first tick, as step
        idle_until = getattr(medium, "idle_until_us", None)
        if not callable(idle_until):
            idle_until = None  # a medium that cannot tell: a part of one tick at a time
        # The part that ends the stretch is given when the waiting caller's frames have all left the medium.
        last_part = settle_mark is not None and self.settled(settle_mark)
        handed_us = t_us  # the last tick whose deliveries are out: if the stretch stops before it, it runs here

        def segment(start_us: int, ticks_left: int) -> int:
            nonlocal last_part, handed_us
            if start_us != t_us:  # a later part: its first tick's deliveries first, as step (a) hands them out
                if last_part:
                    return 0
                deliveries = medium.advance(start_us)
                self._now_us = handed_us = start_us  # the tick, for what the monitor and the sink call
                if deliveries:  # judged before the drives take them (none: the part goes on)
                    passive = self._latches_only(deliveries)
                    self._hand_out(deliveries)
                    if not passive:
                        return 0
                last_part = settle_mark is not None and self.settled(settle_mark)
            if last_part:
                return 1
            # Up to the next tick that delivers anything (deliveries end at their end of frame: the first tick at or
            # after it hands them out).
            horizon = idle_until() if idle_until is not None else start_us
            if horizon is None:
                return ticks_left
            return max(1, min(ticks_left, ((horizon // tick_us + 1) * tick_us - start_us) // tick_us))

        try:
            ran = int(group.run_quiet_ticks(t_us, max_ticks, segment))
        except BaseException:
            ran = (group.now_us - t_us) // tick_us  # the ticks that ran before the exception
            self._ticks += ran
            self._now_us = t_us + ran * tick_us
            raise
        if not ran:  # the first tick is not quiet: its (b) and (c), its deliveries handed out above
            self._now_us = t_us
            self._enqueue(medium, self._advance_drives(t_us), t_us)
            self._ticks += 1
            self._now_us = t_us + tick_us
            return 1
        last_us = t_us + (ran - 1) * tick_us
        made = getattr(group, "last_tick_frames", None)
        if made:  # the frames of the stretch's last tick (its intake's, or its 1 kHz tasks'): step (c)
            group.last_tick_frames = []
            self._send_made(made, last_us)
        next_us = last_us + tick_us
        if handed_us == next_us:
            # The stretch stopped before a tick whose deliveries are out (one a drive does more with, or the loop
            # stopped early there): that tick runs here, so that the caller never sees what it delivered before it
            # ran (settled() may turn true with it). A stretch of its own, one tick long, or the ordinary way. (The
            # stretch's last tick made no frames then: only a one-tick stretch or a whole millisecond's last tick
            # does, and neither is followed by a part.)
            if group.run_quiet_ticks(next_us, 1):
                made = group.last_tick_frames
                if made:
                    group.last_tick_frames = []
                    self._send_made(made, next_us)
            else:
                self._enqueue(medium, self._advance_drives(next_us), next_us)
            ran += 1
        self._ticks += ran
        self._now_us = t_us + ran * tick_us
        return ran

    def _send_first(self, group: Any, t_us: int) -> None:
        """Step (c) of a stretch's first tick at ``t_us``, after the stretch (``past_made``): the frames the drives'
        intake made there (the group's ``first_tick_frames``) to the monitor and the sink, and at once to the other
        drives, which only count or latch them (the stretch's last tick's frames follow as its own step c)."""
        made = group.first_tick_frames
        group.first_tick_frames = []
        self._send_made(made, t_us)
        echo = self._echo
        self._echo = []
        others = self._others
        for sender, frame in echo:  # (stamped with the first tick: they only count or latch them, at any stamp)
            for receive in others[sender]:
                receive(frame)

    def _send_made(self, made: list[tuple[int, CanFrame]], t_us: int) -> None:
        """Step (c) for the frames ``(node_id, frame)`` the drives made at the tick at ``t_us`` (in node-ID order)."""
        index_of = self._index_of
        if not self._made_in_order:
            made = sorted(made, key=_first)
        produced = [
            (index_of[node_id], frame if frame.timestamp_us == t_us else restamped(frame, t_us))
            for node_id, frame in made
        ]
        medium = self.medium
        if medium is not None:
            self._enqueue(medium, produced, t_us)
        else:
            self._send(produced)

    def run_for(self, duration_us: int) -> None:
        """Run ``duration_us / tick_us`` ticks.

        Parameters
        ----------
        duration_us : int
            A whole, non-negative number of ticks, in microseconds.

        Raises
        ------
        ValueError
            If ``duration_us`` is negative or not a whole number of ticks.
        """
        self.run_until(self._now_us + check_whole_ticks("duration_us", duration_us, self.tick_us))

    def stats(self) -> dict[str, int]:
        """Counters: ``now_us``, ``ticks`` run, ``frames_in`` (injected and delivered), ``frames_out``."""
        return {
            "now_us": self._now_us,
            "ticks": self._ticks,
            "frames_in": self._frames_in,
            "frames_out": self._frames_out,
        }


#: The first item of a pair (the node ID of a ``(node_id, frame)``), a sort key.
_first: Final = operator.itemgetter(0)


def restamped(frame: CanFrame, t_us: int) -> CanFrame:
    """A copy of ``frame`` with ``timestamp_us = t_us`` (``dataclasses.replace``, built with
    :func:`epos.frames.new_frame` at a fraction of its cost)."""
    return new_frame(frame.can_id, frame.data, frame.rtr, frame.extended, frame.dlc, t_us, frame.error)


def _stamped(frame: CanFrame, t_us: int) -> CanFrame:
    """``frame`` with ``timestamp_us == t_us`` (the same object if it already has it)."""
    if frame.timestamp_us == t_us:
        return frame
    return restamped(frame, t_us)
