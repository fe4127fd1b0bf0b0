"""Node guarding and life guarding (CiA 301), OD 0x100C guard time and 0x100D life-time factor."""

from __future__ import annotations

from collections.abc import Callable

from canopen_dict.indices import ODIndex

from ..frames import NMT_ERROR_CONTROL_BASE, CanFrame
from ..objdict import ObjectStore
from .nmt import NmtState

US_PER_MS = 1000


class NodeGuarding:
    """Answers guarding RTRs on 0x700 + node ID and watches the master's life time.

    The answer is one byte: toggle bit 7, NMT state in bits 6..0 (reference 6.4). Life
    guarding runs when guard time and life-time factor are both non-zero: it starts with
    the first RTR, and if no RTR comes within guard time x factor, ``on_life_guard_error``
    is called once (the drive then signals EMCY 0x8130 and stops).

    Guarding and heartbeat are exclusive: with a producer heartbeat time set, guarding is
    off and RTRs are not answered.

    Attributes
    ----------
    rtr_pending : bool
        A guarding RTR waits for its answer.
    life_deadline_us : int or None
        End of the life time now running (None: life guarding not running). Both read-only: the
        drive reads them to skip ``advance`` on the ticks where it would do nothing.
    """

    def __init__(self, store: ObjectStore, node_id: int, on_life_guard_error: Callable[[], None]) -> None:
        self._store = store
        self._can_id = NMT_ERROR_CONTROL_BASE + node_id
        self._on_error = on_life_guard_error
        self._toggle = 0
        self.rtr_pending = False
        self.life_deadline_us: int | None = None

    def reset(self) -> None:
        """Reset communication: CiA 301 starts the toggle bit at 0 again."""
        # EPOS2-UNCONFIRMED: the first toggle value is not stated; CiA 301 starts at 0.
        self._toggle = 0
        self.rtr_pending = False
        self.life_deadline_us = None

    @property
    def _enabled(self) -> bool:
        return int(self._store.get(ODIndex.PRODUCER_HEARTBEAT_TIME, 0)) == 0

    @property
    def life_time_us(self) -> int:
        guard_ms = int(self._store.get(ODIndex.GUARD_TIME, 0))
        factor = int(self._store.get(ODIndex.LIFETIME_FACTOR, 0))
        return guard_ms * factor * US_PER_MS

    def receive_rtr(self) -> None:
        self.rtr_pending = True

    def advance(self, now_us: int, state: NmtState) -> list[CanFrame]:
        frames: list[CanFrame] = []
        if self.rtr_pending:
            self.rtr_pending = False
            if self._enabled:
                frames.append(CanFrame(self._can_id, bytes([self._toggle | int(state)]), timestamp_us=now_us))
                self._toggle ^= 0x80
                life_us = self.life_time_us
                self.life_deadline_us = now_us + life_us if life_us else None
        if self.life_deadline_us is not None and now_us >= self.life_deadline_us:
            self.life_deadline_us = None
            if self._enabled and self.life_time_us:
                self._on_error()
        return frames

    def next_deadline_us(self) -> int | None:
        return self.life_deadline_us
