"""EMCY producer (CiA 301), OD 0x1014, with the error register 0x1001 and error history 0x1003."""

from __future__ import annotations

from canopen_dict.indices import ODIndex

from ..faults import ErrorRegister
from ..frames import CanFrame, is_restricted_can_id
from ..objdict import ObjectStore
from .sdo_abort import SdoAbort, SdoAbortError

HISTORY_DEPTH = 5  # 0x1003 sub 1..5 (reference 5.3)
COB_ID_INVALID = 1 << 31


class EmcyProducer:
    """Emergency producer: one EMCY frame per error event, error register and history.

    Parameters
    ----------
    store : ObjectStore
        The drive's dictionary; the producer owns 0x1001 and 0x1003 and reads 0x1014.

    Notes
    -----
    Frame layout (reference 5.1): bytes 0-1 error code (little-endian), byte 2 error
    register, bytes 3-7 zero. EMCY is not sent in NMT Stopped; an event that happens there is
    dropped, not queued (reference 6.2: "explicitly suppressed").
    """

    def __init__(self, store: ObjectStore) -> None:
        self._store = store
        self._pending: list[tuple[int, int]] = []
        store.add_validator(ODIndex.ERROR_HISTORY, self._validate_history)
        store.add_validator(ODIndex.COB_ID_EMCY, self._validate_cob_id)
        store.add_listener(ODIndex.ERROR_HISTORY, self._history_written)

    @property
    def pending(self) -> bool:
        """Whether reported errors wait for :meth:`advance` to send them."""
        return bool(self._pending)

    @property
    def error_register(self) -> int:
        return int(self._store.get(ODIndex.ERROR_REGISTER, 0))

    def report(self, code: int, register_bits: int) -> None:
        """Record an error: set the register bits, push the history, queue one EMCY frame."""
        # EPOS2-UNCONFIRMED: the generic bit 0 is set together with the specific bit, as
        # CiA 301 asks of any device with an error present ([G1] lists only one bit per code).
        register = self.error_register | int(register_bits) | ErrorRegister.GENERIC
        self._store.set(ODIndex.ERROR_REGISTER, 0, register)
        self._push_history(code)
        self._pending.append((code, register))

    def clear(self) -> None:
        """All errors cleared (fault reset): register 0 and an EMCY with code 0x0000."""
        # EPOS2-UNCONFIRMED: the 'error reset' EMCY 0x0000 is documented for gen-1 firmware
        # 0x2032 and later; the EPOS2 is assumed to keep that behaviour.
        self._store.set(ODIndex.ERROR_REGISTER, 0, 0)
        self._pending.append((0x0000, 0))

    def reset(self) -> None:
        """NMT reset: drop frames not yet sent."""
        self._pending.clear()

    def advance(self, now_us: int, *, enabled: bool) -> list[CanFrame]:
        """Frames of the errors reported since the last call (none when ``enabled`` is False)."""
        if not self._pending:
            return []
        pending, self._pending = self._pending, []
        cob_id = int(self._store.get(ODIndex.COB_ID_EMCY, 0))
        if not enabled or cob_id & COB_ID_INVALID:
            return []
        can_id = cob_id & 0x7FF
        return [
            CanFrame(can_id, code.to_bytes(2, "little") + bytes([register, 0, 0, 0, 0, 0]), timestamp_us=now_us)
            for code, register in pending
        ]

    # -- error history 0x1003 -------------------------------------------------------------

    def _push_history(self, code: int) -> None:
        store = self._store
        count = int(store.stored(ODIndex.ERROR_HISTORY, 0))
        for sub in range(min(count, HISTORY_DEPTH - 1), 0, -1):
            store.set(ODIndex.ERROR_HISTORY, sub + 1, store.stored(ODIndex.ERROR_HISTORY, sub))
        store.set(ODIndex.ERROR_HISTORY, 1, code & 0xFFFF)
        store.set(ODIndex.ERROR_HISTORY, 0, min(count + 1, HISTORY_DEPTH))

    @staticmethod
    def _validate_cob_id(_subindex: int, value: int | bytes) -> None:
        cob_id = int(value)
        if not cob_id & COB_ID_INVALID and is_restricted_can_id(cob_id & 0x7FF):
            # EPOS2-UNCONFIRMED: CiA 301 reserves these CAN-IDs (epos.frames.RESTRICTED_CAN_IDS); a valid EMCY
            # COB-ID on one is refused with 0x06090030, as the PDO COB-IDs are.
            raise SdoAbortError(SdoAbort.VALUE_RANGE, f"CAN-ID 0x{cob_id & 0x7FF:03X} is restricted")

    def _validate_history(self, subindex: int, value: int | bytes) -> None:
        if subindex == 0 and value != 0:
            raise SdoAbortError(SdoAbort.VALUE_RANGE, "0x1003:00 accepts only 0 (clear history)")

    def _history_written(self, subindex: int, value: int | bytes) -> None:
        if subindex == 0:
            for sub in range(1, HISTORY_DEPTH + 1):
                self._store.set(ODIndex.ERROR_HISTORY, sub, 0)
