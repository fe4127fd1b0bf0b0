"""Process data objects: RPDO 1-4 and TPDO 1-4 (CiA 301), OD 0x1400-0x1403, 0x1600-0x1603,
0x1800-0x1803, 0x1A00-0x1A03.

A PDO is one CAN frame whose bytes are the concatenated values of the objects its mapping
record lists (entry format 0xIIIISSLL: index, sub-index, length in bits; byte granularity,
at most 8 objects and 64 bits). The communication record gives its COB-ID (bit 31 set: the
PDO does not exist; bit 30 set on a TPDO: no remote request allowed; bits 0..10: the CAN
identifier), its transmission type and, for a TPDO, its inhibit time in units of 100 us.

Timing semantics, as CiA 301 fixes them and as the EPOS2 supports them (reference 3.2):

- RxPDO type 1 (synchronous) is double-buffered: data received between SYNC k-1 and SYNC k
  takes effect at SYNC k; data received after SYNC k waits for SYNC k+1. Of several frames
  received in one SYNC window, the last one counts.
- RxPDO type 255 (asynchronous) takes effect at the next :meth:`PdoService.advance`, in the
  order received.
- TxPDO type 1 is sampled and sent at every SYNC (the EPOS2 supports only SYNC rate 1 [AN2]).
- TxPDO type 253 is sent only on a remote request, with freshly sampled data.
- TxPDO type 255 is sent when its mapped bytes differ from the last transmitted ones; after a
  transmission it stays silent for the inhibit time, and a change seen meanwhile is sent when
  the window ends, with the newest data.

PDOs exist only in NMT Operational: outside it nothing is sent and received RxPDOs are
dropped (reference 6.2). A PDO with COB-ID bit 31 set or with no mapped object is not valid:
it is neither sent nor received.

The service follows the drive-core contract (DESIGN 4): :meth:`PdoService.receive` only
latches; the work happens in :meth:`PdoService.on_sync` and :meth:`PdoService.advance`,
which return the frames to send. Protocol faults become EMCY codes handed to the
``report_error`` callback, never exceptions.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from operator import call
from typing import NamedTuple

from canopen_dict.indices import ODIndex, PdoCommunicationSub
from canopen_dict.spec import EntrySpec, Value

from ..errors import ConfigError, DictionaryError
from ..frames import CanFrame, FrameBlank, is_restricted_can_id, new_frame
from ..objdict import ObjectStore
from .nmt import NmtState
from .sdo_abort import SdoAbort, SdoAbortError

RPDO1_COMMUNICATION = ODIndex.RPDO1_COMMUNICATION
RPDO1_MAPPING = ODIndex.RPDO1_MAPPING
TPDO1_COMMUNICATION = ODIndex.TPDO1_COMMUNICATION
TPDO1_MAPPING = ODIndex.TPDO1_MAPPING
_CommSub = PdoCommunicationSub


#: PDOs per direction on the EPOS2
PDO_COUNT = 4
#: Largest value of a mapping record's sub 0 (EDS limit)
MAX_MAPPED_OBJECTS = 8
#: Largest PDO payload
MAX_PDO_BITS = 64
#: Unit of the inhibit time (0x1800..0x1803:03)
INHIBIT_TIME_UNIT_US = 100

#: COB-ID bit 31: the PDO does not exist
COB_ID_INVALID = 1 << 31
#: COB-ID bit 30 (TPDO): remote requests not allowed
COB_ID_NO_RTR = 1 << 30
#: COB-ID bit 29: 29-bit identifier (the EPOS2 has 11-bit identifiers only)
COB_ID_EXTENDED = 1 << 29
#: COB-ID bits 11..28: must be zero with an 11-bit identifier
COB_ID_RESERVED_BITS = 0x1FFFF800
#: COB-ID bits 0..10: the CAN identifier
CAN_ID_MASK = 0x7FF

#: EMCY "CAN transmit COB-ID collision": a data frame arrived on one of our TxPDO COB-IDs
EMCY_CAN_TRANSMIT_COB_ID_COLLISION = 0x8150
#: EMCY "CAN PDO length error": a received RxPDO was shorter than its mapping
EMCY_CAN_PDO_LENGTH = 0x8210

#: Highest transmission type that CiA 301 counts as synchronous
_LAST_SYNC_TYPE = 240

# NMT states as module constants: reading a member through its class costs a few tenths of a microsecond, and
# the frame path asks for the state with every RxPDO.
_OPERATIONAL = NmtState.OPERATIONAL
_PRE_OPERATIONAL = NmtState.PRE_OPERATIONAL

# struct codes of the little-endian integers a mapping can hold, by (size in bytes, signed): a mapping of such
# entries packs and unpacks in one call, with the bytes of ``int.to_bytes`` / ``int.from_bytes``.
_STRUCT_CODES = {
    (1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h",
    (4, False): "I", (4, True): "i", (8, False): "Q", (8, True): "q",
}  # fmt: skip


class TransmissionType(IntEnum):
    """The PDO transmission types the EPOS2 supports (reference 3.2)."""

    SYNCHRONOUS = 1
    RTR_ONLY = 253
    EVENT_DRIVEN = 255


# EPOS2-UNCONFIRMED: [G1] lists only these types and [AN2] says the EPOS2 supports only SYNC
# rate 1; whether the EPOS2 also accepts types 0, 2..240 or 254 is not known.
RPDO_TRANSMISSION_TYPES = frozenset({TransmissionType.SYNCHRONOUS, TransmissionType.EVENT_DRIVEN})
TPDO_TRANSMISSION_TYPES = frozenset(
    {TransmissionType.SYNCHRONOUS, TransmissionType.RTR_ONLY, TransmissionType.EVENT_DRIVEN}
)


def _entry_size(entry: EntrySpec) -> int:
    size = entry.size
    assert size is not None, f"0x{entry.index:04X}:{entry.subindex:02X} has no fixed size"
    return size


def _as_int(value: Value) -> int:
    assert isinstance(value, int), f"integer expected, got {value!r}"
    return value


def _struct_for(formats: Sequence[tuple[int, bool]]) -> struct.Struct | None:
    """The little-endian struct of a mapping's (size, signed) fields, or ``None`` if a size has no struct code."""
    codes: list[str] = []
    for layout in formats:
        code = _STRUCT_CODES.get(layout)
        if code is None:
            return None
        codes.append(code)
    return struct.Struct("<" + "".join(codes))


class _TxCodec(NamedTuple):
    """How a TPDO's payload is sampled: the mapped keys, each field's (size, signed), their packer."""

    keys: tuple[tuple[int, int], ...]
    formats: tuple[tuple[int, bool], ...]
    pack: Callable[..., bytes] | None


def _sampler(codec: _TxCodec, getters: Sequence[Callable[[], Value]]) -> Callable[[], bytes]:
    """A function of no arguments that returns the payload of the mapped values at the time of the call
    (``getters``: one ``ObjectStore.value_getter`` per key, called in mapping order), each little-endian, as
    ``epos.objdict.encode_value`` encodes the integer entries a mapping can hold.

    The struct packs them in one call; a value it refuses (out of range, not an integer) goes through
    ``int.to_bytes``, which raises what it always raised. A TPDO is sampled at every SYNC (an event-driven one at
    every look for a change): with a struct, one or two getters (the usual mappings) are called by name and packed
    in the function itself; up to four are called by name into a tuple, which costs less than ``map`` into a list.
    """
    pack, formats = codec.pack, codec.formats

    def encoded(values: Sequence[Value]) -> bytes:
        return b"".join(
            value.to_bytes(size, "little", signed=signed)  # type: ignore[union-attr]
            for value, (size, signed) in zip(values, formats)
        )

    def packed(values: Sequence[Value]) -> bytes:
        if pack is not None:
            try:
                return pack(*values)
            except struct.error:
                pass
        return encoded(values)

    count = len(getters)
    if count == 1 and pack is not None:
        (a,) = getters

        def sample_one() -> bytes:
            value = a()
            try:
                return pack(value)  # type: ignore[misc]
            except struct.error:
                return encoded((value,))

        return sample_one
    if count == 2 and pack is not None:
        a, b = getters

        def sample_two() -> bytes:
            first, second = a(), b()
            try:
                return pack(first, second)  # type: ignore[misc]
            except struct.error:
                return encoded((first, second))

        return sample_two
    if count == 1:
        (a,) = getters
        return lambda: packed((a(),))
    if count == 2:
        a, b = getters
        return lambda: packed((a(), b()))
    if count == 3:
        a, b, c = getters
        return lambda: packed((a(), b(), c()))
    if count == 4:
        a, b, c, d = getters
        return lambda: packed((a(), b(), c(), d()))
    return lambda: packed([*map(call, getters)])


def _sync_sender(
    tpdo: Tpdo, codec: _TxCodec, getters: Sequence[Callable[[], Value]], sample: Callable[[], bytes]
) -> Callable[[int], CanFrame]:
    """A function of the SYNC's time that samples ``tpdo`` (``sample``: its `_sampler`), keeps the payload as its
    ``last_data`` and returns the frame ``new_frame(can_id, data, False, False, None, now_us, False)``.

    For the usual mapping (two getters, one struct) the getters are called and packed, and the frame's slots filled,
    in the function itself (two calls fewer a TPDO and SYNC); every other mapping calls ``sample`` and ``new_frame``.
    The CAN-ID is the TPDO's now: the functions are made again when the PDO parameters are read (`_bind_getters`).
    """
    can_id = tpdo.can_id
    pack, formats = codec.pack, codec.formats
    if len(getters) == 2 and pack is not None:
        a, b = getters
        blank, frame_class = FrameBlank, CanFrame

        def send_two(now_us: int) -> CanFrame:
            first, second = a(), b()
            try:
                data = pack(first, second)  # type: ignore[misc]
            except struct.error:  # as the sampler does: int.to_bytes, which raises what it always raised
                data = b"".join(
                    value.to_bytes(size, "little", signed=signed)  # type: ignore[union-attr]
                    for value, (size, signed) in zip((first, second), formats)
                )
            tpdo.last_data = data
            frame = blank()  # new_frame, inline
            frame.can_id = can_id
            frame.data = data
            frame.rtr = False
            frame.extended = False
            frame.dlc = None
            frame.timestamp_us = now_us
            frame.error = False
            frame.__class__ = frame_class  # type: ignore[assignment]
            return frame  # type: ignore[return-value]

        return send_two

    def send(now_us: int) -> CanFrame:
        tpdo.last_data = data = sample()
        return new_frame(can_id, data, False, False, None, now_us, False)

    return send


@dataclass(slots=True)
class Rpdo:
    """One receive PDO: its parameters as last read from the dictionary.

    Attributes
    ----------
    number : int
        1..4.
    communication_index, mapping_index : int
        OD 0x1400 + n - 1 and 0x1600 + n - 1.
    cob_id : int
        OD 0x14xx:01.
    transmission_type : int
        OD 0x14xx:02.
    entries : tuple of EntrySpec
        The mapped objects, in frame order (empty when sub 0 is 0).
    """

    number: int
    communication_index: int
    mapping_index: int
    cob_id: int = COB_ID_INVALID
    transmission_type: int = TransmissionType.EVENT_DRIVEN
    entries: tuple[EntrySpec, ...] = ()

    @property
    def can_id(self) -> int:
        return self.cob_id & CAN_ID_MASK

    @property
    def valid(self) -> bool:
        """The PDO exists: COB-ID bit 31 clear and at least one object mapped."""
        return not self.cob_id & COB_ID_INVALID and bool(self.entries)

    @property
    def size_bytes(self) -> int:
        """Payload length given by the mapping."""
        return sum(entry.size or 0 for entry in self.entries)

    @property
    def synchronous(self) -> bool:
        return self.transmission_type <= _LAST_SYNC_TYPE

    def configuration(self) -> tuple[int, int, tuple[EntrySpec, ...]]:
        """What identifies the PDO's frames; a change drops its latched data."""
        return (self.cob_id, self.transmission_type, self.entries)


@dataclass(slots=True)
class Tpdo:
    """One transmit PDO: its parameters and its transmission state.

    Attributes
    ----------
    number : int
        1..4.
    communication_index, mapping_index : int
        OD 0x1800 + n - 1 and 0x1A00 + n - 1.
    cob_id : int
        OD 0x18xx:01.
    transmission_type : int
        OD 0x18xx:02.
    inhibit_time_us : int
        OD 0x18xx:03, converted from units of 100 us.
    entries : tuple of EntrySpec
        The mapped objects, in frame order (empty when sub 0 is 0).
    last_data : bytes or None
        Payload of the last transmission (``None``: none since the last reconfiguration).
    inhibit_until_us : int or None
        End of the inhibit window opened by the last event-driven transmission.
    change_pending : bool
        A change of the mapped data was seen inside the inhibit window and waits for its end.
    """

    number: int
    communication_index: int
    mapping_index: int
    cob_id: int = COB_ID_INVALID
    transmission_type: int = TransmissionType.EVENT_DRIVEN
    inhibit_time_us: int = 0
    entries: tuple[EntrySpec, ...] = ()
    last_data: bytes | None = None
    inhibit_until_us: int | None = None
    change_pending: bool = False

    @property
    def can_id(self) -> int:
        return self.cob_id & CAN_ID_MASK

    @property
    def valid(self) -> bool:
        """The PDO exists: COB-ID bit 31 clear and at least one object mapped."""
        return not self.cob_id & COB_ID_INVALID and bool(self.entries)

    @property
    def rtr_allowed(self) -> bool:
        return not self.cob_id & COB_ID_NO_RTR

    @property
    def synchronous(self) -> bool:
        return 1 <= self.transmission_type <= _LAST_SYNC_TYPE

    @property
    def event_driven(self) -> bool:
        return self.transmission_type >= 254

    def configuration(self) -> tuple[int, int, tuple[EntrySpec, ...]]:
        """What identifies the PDO's frames; a change restarts its transmission state."""
        return (self.cob_id, self.transmission_type, self.entries)

    def restart(self) -> None:
        """Forget the last transmission: the next event-driven check sends at once."""
        self.last_data = None
        self.inhibit_until_us = None
        self.change_pending = False


# The latched items are named tuples: the receive path makes one per frame, and a frozen dataclass costs
# several times more to build.
class _RxData(NamedTuple):
    """A received RxPDO payload, already cut to the mapping's length."""

    rpdo_number: int
    data: bytes


class _RxError(NamedTuple):
    """A receive fault to report at the next advance."""

    emcy_code: int


class _RtrRequest(NamedTuple):
    """A remote request for a TPDO that allows it."""

    tpdo_number: int


_Latched = _RxData | _RxError | _RtrRequest


class PdoService:
    """RPDO 1-4 and TPDO 1-4 (CiA 301), OD 0x1400-0x1403, 0x1600-0x1603, 0x1800-0x1803,
    0x1A00-0x1A03.

    Parameters
    ----------
    store : ObjectStore
        The drive's dictionary. The service installs validators and listeners on the eight
        communication and eight mapping records, samples TPDO data as ``store.get`` reads it (through
        ``store.value_getter``, bound again when ``store.readers_revision`` moves) and applies RPDO fields
        as ``store.pdo_write`` does (``store.write_checked`` field by field, through ``store.pdo_fields_writer``; a
        refused field is dropped).
    report_error : callable
        ``report_error(emcy_code)`` signals a communication error (0x8150, 0x8210); the drive
        turns it into an EMCY and its fault reaction.
    nmt_state : callable, optional
        Returns the node's current NMT state; mapping writes are refused outside
        Pre-operational and RxPDOs are ignored outside Operational. Without it the service
        assumes Operational from :meth:`on_enter_operational` until an ``advance(...,
        operational=False)`` or :meth:`configure`, and Pre-operational otherwise.

    Raises
    ------
    DictionaryError
        A PDO record or one of its entries is missing from the dictionary.
    ConfigError
        The dictionary's PDO parameters are unusable (bad mapping, extended COB-ID,
        unsupported transmission type); the message names the object.

    Notes
    -----
    Per base tick the drive calls, in this order: :meth:`receive` for each frame that
    :meth:`handles` accepts (:meth:`receive_operational`, having checked the frame and the NMT
    state itself), :meth:`on_sync` when a SYNC is consumed in Operational (at its
    place among the received frames), :meth:`on_enter_operational` if NMT Start was carried
    out, then :meth:`advance`. Parameter writes take effect at
    once: each write to a PDO record re-reads that PDO from the store.
    """

    def __init__(
        self,
        store: ObjectStore,
        report_error: Callable[[int], None],
        *,
        nmt_state: Callable[[], NmtState] | None = None,
    ) -> None:
        self._store = store
        self._report_error = report_error
        self._nmt_state_source = nmt_state
        self._operational = False
        self._now_us = 0
        self._latched: list[_Latched] = []
        self._sync_rx: dict[int, bytes] = {}  # synchronous RPDO number -> payload, in receive order
        # Derived from the PDO parameters by `_loaded` each time they are read from the store.
        self._rpdo_by_id: dict[int, Rpdo] = {}
        self._tpdo_by_id: dict[int, Tpdo] = {}
        self._sync_tpdos: tuple[Tpdo, ...] = ()
        self._event_tpdos: tuple[Tpdo, ...] = ()
        self._rx_layouts: tuple[tuple[tuple[EntrySpec, int], ...], ...] = ()
        self._rx_sizes: tuple[int, ...] = ()
        self._tx_layouts: tuple[tuple[tuple[int, int, int, bool], ...], ...] = ()
        # The frame path's view of the same: per valid RPDO's CAN-ID (number, payload size, synchronous); per RPDO
        # the struct unpacking its payload (None: field by field); per TPDO its codec.
        self._rx_by_id: dict[int, tuple[int, int, bool]] = {}
        self._rx_unpack: tuple[Callable[[bytes], tuple[int, ...]] | None, ...] = ()
        self._tx_codecs: tuple[_TxCodec, ...] = ()
        # The event-driven TPDOs with the set of the (index, subindex) they map (`idle_through`).
        self._event_keys: tuple[tuple[Tpdo, frozenset[tuple[int, int]]], ...] = ()
        # Per TPDO the function that samples its payload (`_sampler`), and the synchronous TPDOs with their CAN-IDs
        # and those functions; bound again when the store's readers change (`_bind_getters`).
        self._tx_samplers: tuple[Callable[[], bytes], ...] = ()
        self._sync_tx: tuple[Callable[[int], CanFrame], ...] = ()  # per synchronous TPDO its `_sync_sender`
        self._getters_revision = -1
        # Per RPDO the function that applies its payload (`_applier`): every field written, in mapping order.
        self._rx_apply: tuple[Callable[[bytes], None], ...] = ()
        #: The CAN-IDs of the valid PDOs (what :meth:`handles` accepts, extended and error frames aside).
        self.can_ids: frozenset[int] = frozenset()
        self.rpdos: tuple[Rpdo, ...] = tuple(
            Rpdo(n, RPDO1_COMMUNICATION + n - 1, RPDO1_MAPPING + n - 1)
            for n in range(1, PDO_COUNT + 1)
        )
        self.tpdos: tuple[Tpdo, ...] = tuple(
            Tpdo(n, TPDO1_COMMUNICATION + n - 1, TPDO1_MAPPING + n - 1)
            for n in range(1, PDO_COUNT + 1)
        )
        self._check_dictionary()
        for rpdo in self.rpdos:
            self._install_hooks(rpdo)
        for tpdo in self.tpdos:
            self._install_hooks(tpdo)
        self._configure(strict=True)

    # -- lifecycle --------------------------------------------------------------------------

    def configure(self) -> None:
        """Re-read every PDO's communication and mapping parameters from the store.

        Called at construction and after NMT reset communication. Drops all latched frames
        and restarts every TPDO's transmission state.
        """
        self._configure(strict=False)

    def on_enter_operational(self, now_us: int) -> None:
        """Note that the node enters NMT Operational: every valid event-driven TPDO is sent
        once, by the next :meth:`advance`.

        Parameters
        ----------
        now_us : int
            Simulation time of the NMT transition.
        """
        self._tick(now_us)
        self._operational = True
        # EPOS2-UNCONFIRMED: gen-1 firmware 0x2032 sends event-driven TPDOs once on entering
        # Operational ([G1] revision history); assumed to hold for the EPOS2. Forgetting the
        # last transmission makes the next advance send them at once, whatever their data.
        for tpdo in self.tpdos:
            if tpdo.event_driven:
                tpdo.restart()

    # -- frames in --------------------------------------------------------------------------

    def handles(self, frame: CanFrame) -> bool:
        """Whether ``frame`` belongs to the PDO service.

        True for a frame on a valid RxPDO's COB-ID, or on a valid TxPDO's COB-ID (data frame
        or remote request). Extended and error frames are never ours.
        """
        if frame.extended or frame.error:
            return False
        return frame.can_id in self.can_ids

    def receive(self, frame: CanFrame) -> None:
        """Latch a PDO frame; the work happens in :meth:`on_sync` and :meth:`advance`.

        Outside NMT Operational the frame is dropped. A remote request for an RxPDO, and one
        for a TxPDO whose COB-ID bit 30 forbids it, are ignored.
        """
        if frame.extended or frame.error:
            return
        source = self._nmt_state_source
        if source is not None:
            if source() is not _OPERATIONAL:
                return
        elif not self._operational:
            return
        self.receive_operational(frame)

    def receive_operational(self, frame: CanFrame) -> None:
        """:meth:`receive` for a caller that has checked that ``frame`` is neither extended nor an error frame and
        that the node is in NMT Operational (the drive's frame path)."""
        can_id = frame.can_id
        rx = self._rx_by_id.get(can_id)
        if rx is not None:
            if frame.rtr:
                return
            number, size, synchronous = rx
            data = frame.data
            if len(data) < size:
                # [G1] 12.2.18: a short RxPDO is not processed and raises "CAN PDO length error".
                self._latched.append(_RxError(EMCY_CAN_PDO_LENGTH))
                return
            # EPOS2-UNCONFIRMED: no source says what the EPOS2 does with a longer RxPDO; CiA 301
            # allows using the first bytes (chosen here) or signalling 0x8220.
            # A payload of the mapping's length is the frame's bytes themselves (bytes are immutable).
            payload = data if len(data) == size and type(data) is bytes else bytes(data[:size])
            if synchronous:
                # Double buffer: the newest frame of this SYNC window wins, in receive order.
                sync_rx = self._sync_rx
                if sync_rx:
                    sync_rx.pop(number, None)
                sync_rx[number] = payload
            else:
                self._latched.append(_RxData(number, payload))
            return
        tpdo = self._tpdo_by_id.get(can_id)
        if tpdo is None:
            return
        if not frame.rtr:
            # [G1] 12.2.14: someone else transmits on our TxPDO COB-ID.
            self._latched.append(_RxError(EMCY_CAN_TRANSMIT_COB_ID_COLLISION))
        elif tpdo.rtr_allowed:
            self._latched.append(_RtrRequest(tpdo.number))

    def latches_only(self, frame: CanFrame) -> bool:
        """Whether :meth:`receive` would do no more with ``frame`` than drop it or latch it for the next SYNC.

        True for a synchronous RxPDO of full length, a frame dropped outside NMT Operational, a remote request
        for an RxPDO or for a TxPDO that forbids it, and a frame on no PDO's COB-ID; False for what leaves work
        for :meth:`advance` (an asynchronous RxPDO, a short one, another node on our TxPDO's COB-ID, an allowed
        remote request). A pure query, in the service's present state.
        """
        if frame.extended or frame.error:
            return True
        source = self._nmt_state_source
        if (source() is not _OPERATIONAL) if source is not None else not self._operational:
            return True
        return self.latches_only_operational(frame)

    def latches_only_operational(self, frame: CanFrame) -> bool:
        """:meth:`latches_only` for a caller that has checked that ``frame`` is neither extended nor an error frame
        and that the node is in NMT Operational (the drive's, asked for every delivery inside a quiet stretch)."""
        can_id = frame.can_id
        rx = self._rx_by_id.get(can_id)
        if rx is not None:
            return frame.rtr or (rx[2] and len(frame.data) >= rx[1])
        tpdo = self._tpdo_by_id.get(can_id)
        return tpdo is None or (frame.rtr and not tpdo.rtr_allowed)

    # -- work -------------------------------------------------------------------------------

    def on_sync(self, now_us: int) -> list[CanFrame]:
        """Handle a SYNC consumed in NMT Operational.

        First the synchronous RxPDOs received since the previous SYNC take effect, then the
        synchronous TxPDOs are sampled.

        Parameters
        ----------
        now_us : int
            Simulation time of the SYNC.

        Returns
        -------
        list of CanFrame
            The synchronous TxPDOs, in PDO number order.
        """
        assert now_us >= self._now_us, f"time went backwards: {now_us} < {self._now_us}"
        self._now_us = now_us
        sync_rx = self._sync_rx
        if sync_rx:
            apply = self._rx_apply
            if len(sync_rx) == 1:  # a host's one RxPDO for this node, the usual case: taken out as below
                number, payload = sync_rx.popitem()
                apply[number - 1](payload)  # _apply(number, payload)
            else:
                pending = list(sync_rx.items())
                sync_rx.clear()
                for number, payload in pending:
                    apply[number - 1](payload)  # as above (a field's listener may reconfigure the PDOs)
                    apply = self._rx_apply
        frames: list[CanFrame] = []
        if self._sync_tpdos:
            if self._getters_revision != self._store.readers_revision:
                self._bind_getters()
            # Sampled and sent one after the other (what `_transmit` does without an event), in number order.
            senders = self._sync_tx
            if len(senders) == 2:  # a host's usual two
                first, second = senders
                frames.append(first(now_us))
                frames.append(second(now_us))
            else:
                for send in senders:
                    frames.append(send(now_us))
        return frames

    def advance(self, now_us: int, operational: bool) -> list[CanFrame]:
        """Do the asynchronous PDO work due up to ``now_us``.

        In order: latched items in receive order (asynchronous RxPDOs applied, receive
        errors reported, remote requests answered), then the event-driven TPDOs whose mapped
        bytes changed and whose inhibit window is over.

        Parameters
        ----------
        now_us : int
            Simulation time; must not decrease between calls.
        operational : bool
            The node is in NMT Operational. When it is not, nothing is sent, latched frames
            are dropped and pending changes are forgotten.

        Returns
        -------
        list of CanFrame
            Remote-request answers, then event-driven TPDOs (in PDO number order).
        """
        assert now_us >= self._now_us, f"time went backwards: {now_us} < {self._now_us}"
        self._now_us = now_us
        # Fast paths (every tick): nothing latched and no event-driven TPDO to watch, or, outside Operational,
        # nothing latched and the pending changes forgotten at the previous call already.
        if not self._latched:
            if operational:
                if not self._event_tpdos:
                    self._operational = True
                    return []
            elif not self._operational and not self._sync_rx:
                return []
        self._operational = operational
        if not operational:
            self._drop_latched()
            for tpdo in self.tpdos:
                tpdo.change_pending = False
                tpdo.inhibit_until_us = None
            return []
        frames: list[CanFrame] = []
        latched, self._latched = self._latched, []
        for item in latched:
            if isinstance(item, _RxData):
                self._apply(item.rpdo_number, item.data)
            elif isinstance(item, _RxError):
                self._report_error(item.emcy_code)
            else:
                frame = self._answer_rtr(self.tpdos[item.tpdo_number - 1], now_us)
                if frame is not None:
                    frames.append(frame)
        for tpdo in self._event_tpdos:
            frame = self._check_event(tpdo, now_us)
            if frame is not None:
                frames.append(frame)
        return frames

    def idle_through(self, operational: bool, stable: frozenset[tuple[int, int]]) -> bool:
        """Whether :meth:`advance` would send, apply and change nothing but its clock at the coming ticks.

        True when nothing is latched and, if ``operational``, every event-driven TPDO maps only objects of
        ``stable`` (the caller guarantees that their values do not change meanwhile), has no change pending
        and samples now what it last sent. A caller running several ticks at once asks this first and
        then gives the time of the last tick it ran to :meth:`take_time`.
        """
        if self._latched:
            return False
        if not operational:
            return not self._operational and not self._sync_rx
        watched = self._event_keys
        if not watched:
            return True
        if self._getters_revision != self._store.readers_revision:
            self._bind_getters()
        samplers = self._tx_samplers
        for tpdo, keys in watched:
            if tpdo.change_pending or tpdo.last_data is None or not keys <= stable:
                return False
            if samplers[tpdo.number - 1]() != tpdo.last_data:  # _sample(tpdo), the readers bound above
                return False
        return True

    def take_time(self, now_us: int, operational: bool) -> None:
        """What :meth:`advance` does at a tick where :meth:`idle_through` said it has nothing to do."""
        assert now_us >= self._now_us, f"time went backwards: {now_us} < {self._now_us}"
        self._now_us = now_us
        if operational:
            self._operational = True

    def next_deadline_us(self) -> int | None:
        """When :meth:`advance` next has work without new input.

        The earliest end of an inhibit window behind which a changed TPDO waits; the time of
        the last call if latched frames wait to be processed; ``None`` otherwise.
        """
        deadlines = [
            tpdo.inhibit_until_us
            for tpdo in self.tpdos
            if tpdo.change_pending and tpdo.inhibit_until_us is not None
        ]
        if self._latched:
            deadlines.append(self._now_us)
        return min(deadlines) if deadlines else None

    # -- internals: frames ------------------------------------------------------------------

    def _tick(self, now_us: int) -> None:
        assert now_us >= self._now_us, f"time went backwards: {now_us} < {self._now_us}"
        self._now_us = now_us

    def _nmt_state(self) -> NmtState:
        if self._nmt_state_source is not None:
            return self._nmt_state_source()
        return _OPERATIONAL if self._operational else _PRE_OPERATIONAL

    def _apply(self, rpdo_number: int, data: bytes) -> None:
        """Write an RxPDO's fields in mapping order, each checked as ``ObjectStore.pdo_write`` checks it (a refused
        field is dropped, the others are written)."""
        self._rx_apply[rpdo_number - 1](data)

    def _applier(self, index: int) -> Callable[[bytes], None]:
        """The function :meth:`_apply` calls for RPDO ``index + 1``'s payload, made for its mapping as loaded."""
        unpack = self._rx_unpack[index]
        size = self._rx_sizes[index]
        layout = self._rx_layouts[index]
        store = self._store

        def field_by_field(data: bytes) -> None:
            pdo_write = store.pdo_write
            offset = 0
            for entry, entry_size in layout:
                pdo_write(entry, data[offset : offset + entry_size])
                offset += entry_size

        if unpack is None:
            return field_by_field
        # The values int.from_bytes gives, decoded in one call (decoding has no side effects), written in turn as
        # write_checked writes them, a refused one dropped (pdo_write).
        write = store.pdo_fields_writer([entry for entry, _ in layout])

        def apply(data: bytes) -> None:
            if len(data) == size:
                write(unpack(data))
            else:
                field_by_field(data)

        return apply

    def _sample(self, tpdo: Tpdo) -> bytes:
        """The TPDO's payload now: each mapped value little-endian, as ``epos.objdict.encode_value`` encodes
        the integer entries a mapping can hold."""
        if self._getters_revision != self._store.readers_revision:
            self._bind_getters()
        return self._tx_samplers[tpdo.number - 1]()

    def _bind_getters(self) -> None:
        """The functions sampling each TPDO's mapped values, for the store's readers as they are now."""
        value_getter = self._store.value_getter
        getters = [[value_getter(*key) for key in codec.keys] for codec in self._tx_codecs]
        self._tx_samplers = tuple(_sampler(codec, found) for codec, found in zip(self._tx_codecs, getters))
        self._sync_tx = tuple(
            _sync_sender(
                tpdo, self._tx_codecs[tpdo.number - 1], getters[tpdo.number - 1], self._tx_samplers[tpdo.number - 1]
            )
            for tpdo in self._sync_tpdos
        )
        self._getters_revision = self._store.readers_revision

    def _transmit(self, tpdo: Tpdo, data: bytes, now_us: int, *, event: bool) -> CanFrame:
        tpdo.last_data = data
        if event:
            tpdo.inhibit_until_us = now_us + tpdo.inhibit_time_us
            tpdo.change_pending = False
        return CanFrame(tpdo.can_id, data, timestamp_us=now_us)

    def _check_event(self, tpdo: Tpdo, now_us: int) -> CanFrame | None:
        data = self._sample(tpdo)
        if data == tpdo.last_data:
            # EPOS2-UNCONFIRMED: a change undone within the inhibit window is not sent (the
            # comparison is with the last transmitted bytes, as in CANopenNode).
            tpdo.change_pending = False
            return None
        if tpdo.inhibit_until_us is not None and now_us < tpdo.inhibit_until_us:
            tpdo.change_pending = True
            return None
        return self._transmit(tpdo, data, now_us, event=True)

    def _answer_rtr(self, tpdo: Tpdo, now_us: int) -> CanFrame | None:
        if not (tpdo.valid and tpdo.rtr_allowed):
            return None
        # EPOS2-UNCONFIRMED: a remote request for a type 1 or 255 TPDO is answered with the
        # last transmitted data (sampled afresh only if there is none); it does not open an
        # inhibit window.
        if tpdo.transmission_type == TransmissionType.RTR_ONLY or tpdo.last_data is None:
            data = self._sample(tpdo)
        else:
            data = tpdo.last_data
        return self._transmit(tpdo, data, now_us, event=False)

    def _drop_latched(self) -> None:
        self._latched.clear()
        self._sync_rx.clear()

    # -- internals: configuration -----------------------------------------------------------

    def _check_dictionary(self) -> None:
        pdos: list[Rpdo | Tpdo] = [*self.rpdos, *self.tpdos]
        for pdo in pdos:
            subs = [_CommSub.COB_ID, _CommSub.TRANSMISSION_TYPE]
            if isinstance(pdo, Tpdo):
                subs.append(_CommSub.INHIBIT_TIME)
            needed = [(pdo.communication_index, int(sub)) for sub in subs]
            needed += [(pdo.mapping_index, sub) for sub in range(MAX_MAPPED_OBJECTS + 1)]
            for index, subindex in needed:
                if not self._store.spec.has(index, subindex):
                    raise DictionaryError(
                        f"PDO service needs 0x{index:04X}:{subindex:02X}, "
                        "absent from the dictionary"
                    )

    def _install_hooks(self, pdo: Rpdo | Tpdo) -> None:
        def validate_communication(subindex: int, value: Value) -> None:
            self._validate_communication(pdo, subindex, _as_int(value))

        def validate_mapping(subindex: int, value: Value) -> None:
            self._validate_mapping(pdo, subindex, _as_int(value))

        def reload(subindex: int, value: Value) -> None:
            self._reload(pdo)

        self._store.add_validator(pdo.communication_index, validate_communication)
        self._store.add_validator(pdo.mapping_index, validate_mapping)
        self._store.add_listener(pdo.communication_index, reload)
        self._store.add_listener(pdo.mapping_index, reload)

    def _configure(self, *, strict: bool) -> None:
        self._drop_latched()
        self._operational = False
        for rpdo in self.rpdos:
            self._load(rpdo, strict=strict)
        for tpdo in self.tpdos:
            self._load(tpdo, strict=strict)
            tpdo.restart()
        self._loaded()

    def _reload(self, pdo: Rpdo | Tpdo) -> None:
        """Re-read one PDO after a write to its records; a real change restarts it."""
        before = pdo.configuration()
        self._load(pdo, strict=False)
        self._loaded()
        if pdo.configuration() == before:
            return
        if isinstance(pdo, Rpdo):
            self._sync_rx.pop(pdo.number, None)
            self._latched = [
                item
                for item in self._latched
                if not (isinstance(item, _RxData) and item.rpdo_number == pdo.number)
            ]
        else:
            # EPOS2-UNCONFIRMED: a TPDO that becomes valid or is remapped while Operational is
            # sent by the next advance if it is event-driven (CANopenNode behaviour).
            pdo.restart()
            self._latched = [
                item
                for item in self._latched
                if not (isinstance(item, _RtrRequest) and item.tpdo_number == pdo.number)
            ]

    def _loaded(self) -> None:
        """After PDO parameters were read from the store: the lookups the frame and tick paths use.

        Which valid PDO each CAN-ID names (the lowest-numbered one, as a search in number order finds), the
        valid synchronous and event-driven TPDOs, and each PDO's mapped entries with their sizes.
        """
        self._rpdo_by_id = {}
        for rpdo in reversed(self.rpdos):
            if rpdo.valid:
                self._rpdo_by_id[rpdo.can_id] = rpdo
        self._tpdo_by_id = {}
        for tpdo in reversed(self.tpdos):
            if tpdo.valid:
                self._tpdo_by_id[tpdo.can_id] = tpdo
        self._sync_tpdos = tuple(tpdo for tpdo in self.tpdos if tpdo.valid and tpdo.synchronous)
        self._event_tpdos = tuple(tpdo for tpdo in self.tpdos if tpdo.valid and tpdo.event_driven)
        self._rx_layouts = tuple(tuple((entry, _entry_size(entry)) for entry in rpdo.entries) for rpdo in self.rpdos)
        self._rx_sizes = tuple(sum(size for _, size in layout) for layout in self._rx_layouts)
        self._tx_layouts = tuple(
            tuple((entry.index, entry.subindex, _entry_size(entry), entry.signed) for entry in tpdo.entries)
            for tpdo in self.tpdos
        )
        self._rx_by_id = {
            can_id: (rpdo.number, self._rx_sizes[rpdo.number - 1], rpdo.synchronous)
            for can_id, rpdo in self._rpdo_by_id.items()
        }
        unpackers: list[Callable[[bytes], tuple[int, ...]] | None] = []
        for rpdo in self.rpdos:
            # Mappable entries are integers (decode_value: int.from_bytes with the entry's signedness).
            rx_struct = _struct_for([(_entry_size(entry), entry.signed) for entry in rpdo.entries])
            unpackers.append(None if rx_struct is None else rx_struct.unpack)
        self._rx_unpack = tuple(unpackers)
        self._rx_apply = tuple(self._applier(index) for index in range(len(self.rpdos)))
        codecs: list[_TxCodec] = []
        for layout in self._tx_layouts:
            formats = tuple((size, signed) for _, _, size, signed in layout)
            tx_struct = _struct_for(formats)
            keys = tuple((index, subindex) for index, subindex, _, _ in layout)
            codecs.append(_TxCodec(keys, formats, None if tx_struct is None else tx_struct.pack))
        self._tx_codecs = tuple(codecs)
        self._event_keys = tuple((tpdo, frozenset(self._tx_codecs[tpdo.number - 1].keys)) for tpdo in self._event_tpdos)
        self._bind_getters()
        self.can_ids = frozenset(self._rpdo_by_id) | frozenset(self._tpdo_by_id)

    def _load(self, pdo: Rpdo | Tpdo, *, strict: bool) -> None:
        """Copy one PDO's parameters from the store.

        With ``strict`` an unusable configuration raises :class:`ConfigError`; otherwise (it
        can only come from unchecked writes) the PDO is treated as not valid.
        """
        store = self._store
        comm, mapping = pdo.communication_index, pdo.mapping_index
        pdo.cob_id = _as_int(store.get(comm, _CommSub.COB_ID))
        pdo.transmission_type = _as_int(store.get(comm, _CommSub.TRANSMISSION_TYPE))
        if isinstance(pdo, Tpdo):
            inhibit = _as_int(store.get(comm, _CommSub.INHIBIT_TIME))
            pdo.inhibit_time_us = inhibit * INHIBIT_TIME_UNIT_US
        try:
            self._check_cob_id_format(pdo.cob_id)
        except SdoAbortError as exc:
            if strict:
                raise ConfigError(f"0x{comm:04X}:01 = 0x{pdo.cob_id:08X}: {exc}") from exc
            pdo.cob_id |= COB_ID_INVALID
        if strict and pdo.transmission_type not in self._transmission_types(pdo):
            raise ConfigError(
                f"0x{comm:04X}:02 = {pdo.transmission_type}: transmission type not supported"
            )
        try:
            count = _as_int(store.get(mapping, 0))
            if count > MAX_MAPPED_OBJECTS:
                raise SdoAbortError(SdoAbort.VALUE_TOO_HIGH, f"{count} mapped objects")
            words = [_as_int(store.get(mapping, sub)) for sub in range(1, count + 1)]
            pdo.entries = self._resolve_mapping(pdo, words)
        except SdoAbortError as exc:
            if strict:
                raise ConfigError(f"0x{mapping:04X}: unusable PDO mapping: {exc}") from exc
            pdo.entries = ()

    # -- internals: validators (SDO writes) -------------------------------------------------

    @staticmethod
    def _transmission_types(pdo: Rpdo | Tpdo) -> frozenset[TransmissionType]:
        return RPDO_TRANSMISSION_TYPES if isinstance(pdo, Rpdo) else TPDO_TRANSMISSION_TYPES

    @staticmethod
    def _check_cob_id_format(cob_id: int) -> None:
        if cob_id & COB_ID_EXTENDED:
            raise SdoAbortError(SdoAbort.VALUE_RANGE, "29-bit COB-IDs are not supported")
        # EPOS2-UNCONFIRMED: CiA 301 requires bits 11..28 to be 0 with an 11-bit identifier;
        # that the EPOS2 refuses them is assumed.
        if cob_id & COB_ID_RESERVED_BITS:
            raise SdoAbortError(SdoAbort.VALUE_RANGE, "COB-ID bits 11..28 must be 0")

    def _validate_communication(self, pdo: Rpdo | Tpdo, subindex: int, value: int) -> None:
        if subindex == _CommSub.COB_ID:
            self._check_cob_id_format(value)
            if not value & COB_ID_INVALID and is_restricted_can_id(value & CAN_ID_MASK):
                # EPOS2-UNCONFIRMED: CiA 301 reserves these CAN-IDs (NMT, SYNC/EMCY range, the SDO and NMT
                # error-control identifiers of every node); a valid PDO on them is refused with 0x06090030.
                raise SdoAbortError(SdoAbort.VALUE_RANGE, f"CAN-ID 0x{value & CAN_ID_MASK:03X} is restricted")
            old = _as_int(self._store.get(pdo.communication_index, _CommSub.COB_ID))
            both_valid = not old & COB_ID_INVALID and not value & COB_ID_INVALID
            if both_valid and (old & CAN_ID_MASK) != (value & CAN_ID_MASK):
                # CiA 301: the identifier may change only while the PDO does not exist.
                raise SdoAbortError(SdoAbort.VALUE_RANGE, "CAN-ID of a valid PDO changed")
        elif subindex == _CommSub.TRANSMISSION_TYPE:
            if value not in self._transmission_types(pdo):
                raise SdoAbortError(SdoAbort.VALUE_RANGE, f"transmission type {value}")
        # The inhibit time may be changed at any time (CiA 301 asks for a non-existent PDO;
        # the EPOS2's behaviour is not known, so no refusal is invented here).

    def _validate_mapping(self, pdo: Rpdo | Tpdo, subindex: int, value: int) -> None:
        # [G1]: the mapping (sub 0 included) may change only in NMT Pre-operational.
        if self._nmt_state() is not _PRE_OPERATIONAL:
            raise SdoAbortError(SdoAbort.DEVICE_STATE, "PDO mapping outside Pre-operational")
        if subindex == 0:
            if value > MAX_MAPPED_OBJECTS:
                raise SdoAbortError(SdoAbort.VALUE_TOO_HIGH, f"{value} mapped objects")
            words = [
                _as_int(self._store.get(pdo.mapping_index, sub)) for sub in range(1, value + 1)
            ]
            self._resolve_mapping(pdo, words)
            return
        # CiA 301 procedure: disable the mapping (sub 0 = 0) before changing entries.
        if _as_int(self._store.get(pdo.mapping_index, 0)) != 0:
            raise SdoAbortError(SdoAbort.UNSUPPORTED_ACCESS, "mapping enabled (sub 0 != 0)")
        if value != 0:
            self._mapped_entry(pdo, value)

    def _resolve_mapping(self, pdo: Rpdo | Tpdo, words: Sequence[int]) -> tuple[EntrySpec, ...]:
        """The entries that ``words`` map, or :class:`SdoAbortError` naming the fault."""
        entries = tuple(self._mapped_entry(pdo, word) for word in words)
        total_bits = sum(entry.bit_length or 0 for entry in entries)
        if total_bits > MAX_PDO_BITS:
            raise SdoAbortError(SdoAbort.PDO_LENGTH_EXCEEDED, f"{total_bits} bits mapped")
        return entries

    def _mapped_entry(self, pdo: Rpdo | Tpdo, word: int) -> EntrySpec:
        """The entry a mapping word 0xIIIISSLL names, checked for ``pdo``'s direction."""
        index, subindex, length_bits = word >> 16, (word >> 8) & 0xFF, word & 0xFF
        # EPOS2-UNCONFIRMED: an absent object or sub-index gets the CiA 301 meaning
        # (0x06020000 / 0x06090011, as CANopenNode answers); the EPOS2 might say 0x06040041.
        entry = self._store.entry(index, subindex)
        where = f"0x{word:08X}"
        if not entry.pdo_mappable or entry.bit_length is None:
            raise SdoAbortError(SdoAbort.NOT_MAPPABLE, where)
        if isinstance(pdo, Rpdo):
            if not entry.access.writable:
                raise SdoAbortError(SdoAbort.NOT_MAPPABLE, f"{where} is not writable")
        # EPOS2-UNCONFIRMED: any readable mappable object goes into a TxPDO, writable (rww)
        # ones included, as [G1] Table 77 allows on the gen-1 EPOS.
        elif not entry.access.readable:
            raise SdoAbortError(SdoAbort.NOT_MAPPABLE, f"{where} is not readable")
        if length_bits != entry.bit_length:
            raise SdoAbortError(SdoAbort.PARAMETER_INCOMPATIBLE, f"{where}: length mismatch")
        return entry
