"""Heartbeat producer (OD 0x1017) and consumer (OD 0x1016), CiA 301 error control."""

from __future__ import annotations

from collections.abc import Callable

from canopen_dict.indices import ODIndex

from ..frames import NMT_ERROR_CONTROL_BASE, CanFrame
from ..objdict import ObjectStore
from .nmt import NmtState

US_PER_MS = 1000


class HeartbeatProducer:
    """Sends the NMT state on 0x700 + node ID every 0x1017 milliseconds.

    Writing a non-zero period starts the heartbeat at once: the first frame goes out at the
    next ``advance``, then one every period (reference 6.5). The timer runs on simulation
    time from the last scheduled send, so it does not drift.

    Attributes
    ----------
    next_us : int or None
        When the next heartbeat is due (None: no period set). Read-only, like ``restart_pending``
        (a period was written; the next ``advance`` restarts the timer): the drive reads both to skip
        ``advance`` on the ticks where it would do nothing.
    """

    def __init__(self, store: ObjectStore, node_id: int) -> None:
        self._store = store
        self._can_id = NMT_ERROR_CONTROL_BASE + node_id
        self.next_us: int | None = None
        self.restart_pending = False
        store.add_listener(ODIndex.PRODUCER_HEARTBEAT_TIME, self._period_written)

    @property
    def period_us(self) -> int:
        return int(self._store.get(ODIndex.PRODUCER_HEARTBEAT_TIME, 0)) * US_PER_MS

    def start(self, now_us: int) -> None:
        """After boot-up: the first heartbeat follows one period after the boot-up frame."""
        period = self.period_us
        self.next_us = now_us + period if period else None
        self.restart_pending = False

    def _period_written(self, subindex: int, value: int | bytes) -> None:
        self.restart_pending = True

    def advance(self, now_us: int, state: NmtState) -> list[CanFrame]:
        if self.restart_pending:
            self.restart_pending = False
            self.next_us = now_us if self.period_us else None
        if self.next_us is None or now_us < self.next_us:
            return []
        self.next_us += self.period_us
        if self.next_us <= now_us:  # the caller skipped time: never send a burst
            self.next_us = now_us + self.period_us
        return [CanFrame(self._can_id, bytes([int(state)]), timestamp_us=now_us)]

    def next_deadline_us(self) -> int | None:
        return self.next_us


class HeartbeatConsumer:
    """Watches the heartbeats of up to two producers (0x1016:01..02).

    Each entry: bits 23..16 producer node ID, bits 15..0 time in ms (0 = unused). Monitoring
    of a producer starts with its first heartbeat (reference 6.5); if no heartbeat follows
    within the consumer time, ``on_timeout(node_id)`` is called once, and monitoring waits
    for the next heartbeat to re-arm.

    Attributes
    ----------
    deadlines_us : dict of int to int
        Time-out instant per producer node now watched. Read-only: the drive reads it to skip
        ``advance`` while nothing is watched.
    """

    def __init__(self, store: ObjectStore, on_timeout: Callable[[int], None]) -> None:
        self._store = store
        self._on_timeout = on_timeout
        self.deadlines_us: dict[int, int] = {}  # producer node -> time-out instant
        store.add_listener(ODIndex.CONSUMER_HEARTBEAT_TIME, self._entry_written)

    def _entries(self) -> dict[int, int]:
        entries: dict[int, int] = {}
        for sub in (1, 2):
            value = int(self._store.get(ODIndex.CONSUMER_HEARTBEAT_TIME, sub))
            node, time_ms = (value >> 16) & 0xFF, value & 0xFFFF
            if node and time_ms:
                entries[node] = time_ms * US_PER_MS
        return entries

    def _entry_written(self, subindex: int, value: int | bytes) -> None:
        watched = self._entries()
        self.deadlines_us = {n: t for n, t in self.deadlines_us.items() if n in watched}

    def reset(self) -> None:
        self.deadlines_us.clear()

    def heartbeat_received(self, node_id: int, now_us: int) -> None:
        timeout_us = self._entries().get(node_id)
        if timeout_us is not None:
            self.deadlines_us[node_id] = now_us + timeout_us

    def advance(self, now_us: int) -> None:
        for node, deadline in list(self.deadlines_us.items()):
            if now_us >= deadline:
                del self.deadlines_us[node]
                self._on_timeout(node)

    def next_deadline_us(self) -> int | None:
        return min(self.deadlines_us.values(), default=None)
