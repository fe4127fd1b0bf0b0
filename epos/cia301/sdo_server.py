"""SDO server (CiA 301), OD 0x1200: expedited and segmented transfers over one server channel.

The server follows the sans-I/O contract of the drive core (DESIGN section 4):
:meth:`SdoServer.receive` only latches a request, :meth:`SdoServer.advance` processes the
latched requests in arrival order at the given simulation time and returns the responses,
and :meth:`SdoServer.next_deadline_us` tells when the segmented-transfer timeout falls due.

Wire format (CiA 301, every SDO frame carries exactly 8 data bytes). Byte 0 is the command
byte; its top three bits are the command specifier (``ccs`` from the client, ``scs`` from the
server). Initiate frames carry the index (little-endian) in bytes 1-2 and the sub-index in
byte 3; segment frames carry up to 7 data bytes in bytes 1-7.

=====  ===========================  ==========================================================
ccs    client request               server answer
=====  ===========================  ==========================================================
0      download segment             ``0x20 | t`` (scs 1), after the last segment once stored
1      initiate download            ``0x60`` (scs 3)
2      initiate upload              ``0x43 | n << 2`` expedited, ``0x41`` + size segmented
3      upload segment               ``0x00 | t | n << 1 | c`` (scs 0) with up to 7 bytes
4      abort transfer               none (the transfer ends silently)
5, 6   block upload / download      abort 0x05040001 (not supported by the EPOS2)
7      (undefined)                  abort 0x05040001
=====  ===========================  ==========================================================

Abort frames are ``0x80``, index, sub-index and the abort code as little-endian UINT32, for
the index and sub-index of the transfer concerned (0x0000:00 when no transfer is open and
the request names none). Abort codes are raised deep as
:class:`~epos.cia301.sdo_abort.SdoAbortError` (by this module or by the object store and its
validators) and turned into frames at one boundary, :meth:`SdoServer._process`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from enum import Enum, IntEnum

from epos.errors import ConfigError
from epos.frames import SDO_RX_BASE, SDO_TX_BASE, CanFrame
from epos.objdict import ObjectStore

from .sdo_abort import SdoAbort, SdoAbortError

#: Every SDO frame carries exactly this many data bytes (CiA 301).
SDO_FRAME_LENGTH = 8
#: Data bytes carried by one segment.
SEGMENT_DATA_LENGTH = 7
#: Data bytes carried by an expedited transfer.
EXPEDITED_DATA_LENGTH = 4
#: Most bytes a segmented download to a string or domain entry may bring (fixed-size entries: their size).
MAX_SEGMENTED_DOWNLOAD_BYTES = 65536

# Command-byte bit fields (CiA 301).
_SPECIFIER_SHIFT = 5
_TOGGLE_BIT = 0x10
_LAST_SEGMENT_BIT = 0x01  # "c": no more segments follow
_SEGMENT_UNUSED_SHIFT = 1  # "n" of a segment: bits 3..1, bytes of 1..7 that carry no data
_EXPEDITED_BIT = 0x02  # "e" of an initiate
_SIZE_INDICATED_BIT = 0x01  # "s" of an initiate
_EXPEDITED_UNUSED_SHIFT = 2  # "n" of an expedited initiate: bits 3..2, bytes of 4..7 unused


class ClientCommand(IntEnum):
    """Client command specifiers (``ccs``, bits 7..5 of byte 0 of a request)."""

    DOWNLOAD_SEGMENT = 0
    INITIATE_DOWNLOAD = 1
    INITIATE_UPLOAD = 2
    UPLOAD_SEGMENT = 3
    ABORT = 4
    BLOCK_UPLOAD = 5
    BLOCK_DOWNLOAD = 6


class ServerCommand(IntEnum):
    """Server command bytes (``scs`` in bits 7..5; the other bits are filled per transfer)."""

    UPLOAD_SEGMENT = 0x00
    DOWNLOAD_SEGMENT = 0x20
    INITIATE_UPLOAD = 0x40
    INITIATE_DOWNLOAD = 0x60
    ABORT = 0x80


class _Direction(Enum):
    UPLOAD = "upload"
    DOWNLOAD = "download"


@dataclass(slots=True)
class _Transfer:
    """The state of the one open segmented transfer.

    Attributes
    ----------
    direction : _Direction
        Upload (server to client) or download (client to server).
    index, subindex : int
        The entry the transfer concerns.
    deadline_us : int
        Simulation time at which the transfer times out if no further request has come.
    toggle : int
        Toggle bit (0 or 0x10) the next segment request must carry.
    data : bytearray
        Upload: the bytes still to send. Download: the bytes received so far.
    size_bytes : int or None
        Download: the size the client indicated, ``None`` if it indicated none.
    entry_size : int or None
        Download: the size of the entry written, ``None`` for a string or domain (then at most
        :data:`MAX_SEGMENTED_DOWNLOAD_BYTES` are taken).
    """

    direction: _Direction
    index: int
    subindex: int
    deadline_us: int
    toggle: int = 0
    data: bytearray = field(default_factory=bytearray)
    size_bytes: int | None = None
    entry_size: int | None = None


def _address(request: bytes) -> tuple[int, int]:
    """Index and sub-index named by an initiate request (bytes 1-2 little-endian, byte 3)."""
    return int.from_bytes(request[1:3], "little"), request[3]


def _frame_data(command: int, index: int, subindex: int, payload: bytes) -> bytes:
    """8 bytes: command, index LE16, sub-index, payload (at most 4 bytes) zero-padded."""
    header = bytes((command,)) + index.to_bytes(2, "little") + bytes((subindex,))
    return header + payload.ljust(EXPEDITED_DATA_LENGTH, b"\x00")


class SdoServer:
    """SDO server (CiA 301), OD 0x1200.

    The default server SDO of a node: requests arrive on COB-ID 0x600 + node ID, responses
    leave on 0x580 + node ID. Expedited and segmented upload and download are served; at
    most one segmented transfer is open at a time, and it times out when its next request
    does not come within ``timeout_us``.

    Parameters
    ----------
    store : ObjectStore
        The drive's object dictionary. Uploads go through :meth:`ObjectStore.sdo_read`,
        downloads (the whole value, also when it came in segments) through
        :meth:`ObjectStore.sdo_write`; the abort codes they raise are answered as such.
    node_id : int
        CANopen node ID, 1 to 127.
    timeout_us : int, optional
        Server-side timeout of a segmented transfer, in microseconds (default 0.5 s).

    Raises
    ------
    ConfigError
        If ``node_id`` is outside 1..127 or ``timeout_us`` is not positive.

    Notes
    -----
    The timeout is only evaluated when :meth:`advance` is called: a caller that skips idle
    time must call ``advance(next_deadline_us())``. Requests latched before an
    ``advance(now_us)`` call are processed before the timeout is checked, so a segment that
    arrives at exactly ``deadline`` still counts as in time.
    """

    def __init__(self, store: ObjectStore, node_id: int, *, timeout_us: int = 500_000) -> None:
        if not 1 <= node_id <= 127:
            raise ConfigError(f"SDO server (0x1200): node ID {node_id} is outside 1..127")
        if timeout_us <= 0:
            raise ConfigError(f"SDO server (0x1200): timeout_us must be positive, got {timeout_us}")
        self._store = store
        self._node_id = node_id
        self._timeout_us = timeout_us
        self._requests: deque[bytes] = deque()
        self._transfer: _Transfer | None = None
        self._now_us = 0
        self._ignored_count = 0

    # -- public API ----------------------------------------------------------------------------

    @property
    def node_id(self) -> int:
        """The node ID the COB-IDs derive from."""
        return self._node_id

    @property
    def rx_cob_id(self) -> int:
        """COB-ID of client requests (client to server), 0x600 + node ID (0x1200:01)."""
        return SDO_RX_BASE + self._node_id

    @property
    def tx_cob_id(self) -> int:
        """COB-ID of server responses (server to client), 0x580 + node ID (0x1200:02)."""
        return SDO_TX_BASE + self._node_id

    @property
    def timeout_us(self) -> int:
        """Server-side timeout of a segmented transfer, in microseconds."""
        return self._timeout_us

    @property
    def ignored_count(self) -> int:
        """Frames on :attr:`rx_cob_id` that :meth:`receive` dropped (remote, extended, short)."""
        return self._ignored_count

    @property
    def transfer_open(self) -> bool:
        """Whether a segmented transfer is in progress."""
        return self._transfer is not None

    def receive(self, frame: CanFrame) -> None:
        """Latch a request frame; nothing is processed or sent until :meth:`advance`.

        Frames with another identifier are not for this server and are skipped. Remote
        frames, extended-identifier frames, error frames and frames whose length is not
        8 bytes are dropped and counted in :attr:`ignored_count`.

        Parameters
        ----------
        frame : CanFrame
            A frame taken off the bus.
        """
        if frame.can_id != self.rx_cob_id:
            return
        if frame.rtr or frame.extended or frame.error:
            self._ignored_count += 1
            return
        if len(frame.data) != SDO_FRAME_LENGTH:
            # EPOS2-UNCONFIRMED: requests shorter than 8 bytes are ignored rather than aborted.
            self._ignored_count += 1
            return
        self._requests.append(bytes(frame.data))

    def advance(self, now_us: int, *, enabled: bool = True) -> list[CanFrame]:
        """Process the latched requests, then the transfer timeout; return the responses.

        Parameters
        ----------
        now_us : int
            Simulation time in microseconds; never less than at the previous call.
        enabled : bool, optional
            Whether SDO is available in the present NMT state (pre-operational or
            operational). When ``False`` (stopped, initialising) the latched requests are
            discarded without answer and an open transfer is dropped silently.

        Returns
        -------
        list of CanFrame
            The responses, in the order of the requests, on :attr:`tx_cob_id` with
            8 data bytes and ``timestamp_us=now_us``; a timeout abort comes last.
        """
        responses = self.process_requests(now_us, enabled=enabled)
        if not enabled:
            return responses
        transfer = self._transfer
        if transfer is not None and now_us >= transfer.deadline_us:
            self._transfer = None
            abort = SdoAbortError(SdoAbort.TIMEOUT)
            responses.append(self._frame(self._abort_data(transfer.index, transfer.subindex, abort), now_us))
        return responses

    @property
    def requests_pending(self) -> bool:
        """Whether requests are latched and wait for :meth:`advance` (or :meth:`process_requests`)."""
        return bool(self._requests)

    @property
    def has_work(self) -> bool:
        """Whether :meth:`advance` has anything to do: ``requests_pending or transfer_open`` (a transfer's time-out),
        in one look for a caller that asks at every tick."""
        return bool(self._requests) or self._transfer is not None

    def process_requests(self, now_us: int, *, enabled: bool = True) -> list[CanFrame]:
        """Answer the requests latched so far, without checking the transfer timeout.

        :meth:`advance` is this plus the timeout. The drive calls it alone when an NMT command arrives
        in the same tick after SDO requests, so that they are answered in the NMT state they came in.

        Parameters
        ----------
        now_us : int
            Simulation time in microseconds; never less than at the previous call.
        enabled : bool, optional
            As for :meth:`advance`.

        Returns
        -------
        list of CanFrame
            The responses, in the order of the requests.
        """
        assert now_us >= self._now_us, f"time went backwards: {now_us} < {self._now_us}"
        self._now_us = now_us
        if not enabled:
            # EPOS2-UNCONFIRMED: leaving pre-operational/operational ends an open transfer
            # without an abort frame (no SDO may be sent in stopped), as CANopenNode does.
            self._requests.clear()
            self._transfer = None
            return []
        responses: list[CanFrame] = []
        while self._requests:
            answer = self._process(self._requests.popleft(), now_us)
            if answer is not None:
                responses.append(self._frame(answer, now_us))
        return responses

    def next_deadline_us(self) -> int | None:
        """Time at which the open segmented transfer times out, ``None`` if none is open."""
        return None if self._transfer is None else self._transfer.deadline_us

    def reset(self) -> None:
        """Drop the open transfer and every latched request (reset communication)."""
        self._requests.clear()
        self._transfer = None

    # -- the abort boundary --------------------------------------------------------------------

    def _process(self, request: bytes, now_us: int) -> bytes | None:
        """Answer one request; every :class:`SdoAbortError` becomes an abort frame here.

        Only ``SdoAbortError`` is caught: any other exception is a programming error and
        propagates to the caller.
        """
        specifier = request[0] >> _SPECIFIER_SHIFT
        index, subindex = self._concerned_address(specifier, request)
        try:
            if specifier == ClientCommand.INITIATE_UPLOAD:
                return self._initiate_upload(request, now_us)
            if specifier == ClientCommand.UPLOAD_SEGMENT:
                return self._upload_segment(request, now_us)
            if specifier == ClientCommand.INITIATE_DOWNLOAD:
                return self._initiate_download(request, now_us)
            if specifier == ClientCommand.DOWNLOAD_SEGMENT:
                return self._download_segment(request, now_us)
            if specifier == ClientCommand.ABORT:
                # The client ends the transfer; canopen's client sends index 0:00 here, so
                # the abort ends whatever transfer is open, whatever index it names.
                self._transfer = None
                return None
            if specifier in (ClientCommand.BLOCK_UPLOAD, ClientCommand.BLOCK_DOWNLOAD):
                # EPOS2-UNCONFIRMED: block transfer is not documented for the EPOS2 (reference
                # 6.7); it is refused as an unknown command specifier.
                raise SdoAbortError(SdoAbort.INVALID_COMMAND, "block transfer not supported")
            raise SdoAbortError(SdoAbort.INVALID_COMMAND, f"command byte 0x{request[0]:02X}")
        except SdoAbortError as abort:
            self._transfer = None
            return self._abort_data(index, subindex, abort)

    def _concerned_address(self, specifier: int, request: bytes) -> tuple[int, int]:
        """Index and sub-index an abort of this request would name."""
        if specifier in (
            ClientCommand.INITIATE_UPLOAD,
            ClientCommand.INITIATE_DOWNLOAD,
            ClientCommand.BLOCK_UPLOAD,
            ClientCommand.BLOCK_DOWNLOAD,
        ):
            return _address(request)
        if self._transfer is not None:
            return self._transfer.index, self._transfer.subindex
        return 0, 0

    # -- upload (server to client) -------------------------------------------------------------

    def _initiate_upload(self, request: bytes, now_us: int) -> bytes:
        """Expedited answer for up to 4 bytes, else open a segmented upload."""
        index, subindex = _address(request)
        self._transfer = None  # a new initiate replaces any open transfer
        value = self._store.sdo_read(index, subindex)
        if 0 < len(value) <= EXPEDITED_DATA_LENGTH:
            unused = EXPEDITED_DATA_LENGTH - len(value)
            command = (
                ServerCommand.INITIATE_UPLOAD
                | unused << _EXPEDITED_UNUSED_SHIFT
                | _EXPEDITED_BIT
                | _SIZE_INDICATED_BIT
            )
            return _frame_data(command, index, subindex, value)
        # Longer values, and empty strings (an expedited frame cannot say "0 bytes"), go in
        # segments; the value is read once here, so the client gets one consistent snapshot.
        self._transfer = _Transfer(
            _Direction.UPLOAD, index, subindex, now_us + self._timeout_us, data=bytearray(value)
        )
        command = ServerCommand.INITIATE_UPLOAD | _SIZE_INDICATED_BIT
        return _frame_data(command, index, subindex, len(value).to_bytes(4, "little"))

    def _upload_segment(self, request: bytes, now_us: int) -> bytes:
        """Send the next up-to-7 bytes of the open upload."""
        transfer = self._open_transfer(_Direction.UPLOAD)
        toggle = request[0] & _TOGGLE_BIT
        if toggle != transfer.toggle:
            raise SdoAbortError(SdoAbort.TOGGLE_BIT)
        chunk = bytes(transfer.data[:SEGMENT_DATA_LENGTH])
        del transfer.data[:SEGMENT_DATA_LENGTH]
        command = ServerCommand.UPLOAD_SEGMENT | toggle
        command |= (SEGMENT_DATA_LENGTH - len(chunk)) << _SEGMENT_UNUSED_SHIFT
        if transfer.data:
            transfer.toggle ^= _TOGGLE_BIT
            transfer.deadline_us = now_us + self._timeout_us
        else:
            command |= _LAST_SEGMENT_BIT
            self._transfer = None
        return bytes((command,)) + chunk.ljust(SEGMENT_DATA_LENGTH, b"\x00")

    # -- download (client to server) -----------------------------------------------------------

    def _initiate_download(self, request: bytes, now_us: int) -> bytes:
        """Store an expedited value at once, or open a segmented download."""
        index, subindex = _address(request)
        self._transfer = None  # a new initiate replaces any open transfer
        command = request[0]
        size_indicated = bool(command & _SIZE_INDICATED_BIT)
        if command & _EXPEDITED_BIT:
            if size_indicated:
                length = EXPEDITED_DATA_LENGTH - ((command >> _EXPEDITED_UNUSED_SHIFT) & 0x3)
            else:
                # Size not indicated (0x22): the entry's own size says how many of the 4
                # bytes are data. An entry longer than 4 bytes gets all 4 and the store
                # answers "length too low".
                size = self._store.entry(index, subindex).size
                # EPOS2-UNCONFIRMED: for a string entry, 0x22 takes all 4 data bytes.
                length = EXPEDITED_DATA_LENGTH if size is None else min(size, EXPEDITED_DATA_LENGTH)
            self._store.sdo_write(index, subindex, request[4 : 4 + length])
            return _frame_data(ServerCommand.INITIATE_DOWNLOAD, index, subindex, b"")
        size_bytes = int.from_bytes(request[4:8], "little") if size_indicated else None
        self._check_download_target(index, subindex, size_bytes)
        self._transfer = _Transfer(
            _Direction.DOWNLOAD,
            index,
            subindex,
            now_us + self._timeout_us,
            size_bytes=size_bytes,
            entry_size=self._store.entry(index, subindex).size,
        )
        return _frame_data(ServerCommand.INITIATE_DOWNLOAD, index, subindex, b"")

    def _check_download_target(self, index: int, subindex: int, size_bytes: int | None) -> None:
        """Refuse a segmented download at its initiate when the entry can never take it.

        EPOS2-UNCONFIRMED: existence, write access and an indicated size that cannot match a
        fixed-size entry are checked at the initiate (as CiA 301 servers commonly do); the
        value itself is checked by the store when the last segment has come.
        """
        entry = self._store.entry(index, subindex)
        if not entry.access.writable:
            raise SdoAbortError(SdoAbort.READ_ONLY)
        if size_bytes is not None and entry.size is not None:
            if size_bytes > entry.size:
                raise SdoAbortError(SdoAbort.LENGTH_TOO_HIGH)
            if size_bytes < entry.size:
                raise SdoAbortError(SdoAbort.LENGTH_TOO_LOW)

    def _download_segment(self, request: bytes, now_us: int) -> bytes:
        """Collect one segment; after the last one, write the whole value to the store."""
        transfer = self._open_transfer(_Direction.DOWNLOAD)
        command = request[0]
        toggle = command & _TOGGLE_BIT
        if toggle != transfer.toggle:
            raise SdoAbortError(SdoAbort.TOGGLE_BIT)
        length = SEGMENT_DATA_LENGTH - ((command >> _SEGMENT_UNUSED_SHIFT) & 0x7)
        transfer.data += request[1 : 1 + length]
        if transfer.size_bytes is not None and len(transfer.data) > transfer.size_bytes:
            # More bytes than indicated: refused as soon as it is known.
            raise SdoAbortError(SdoAbort.LENGTH_MISMATCH)
        entry_size = transfer.entry_size
        if len(transfer.data) > (MAX_SEGMENTED_DOWNLOAD_BYTES if entry_size is None else entry_size):
            # EPOS2-UNCONFIRMED: more bytes than the entry can take are refused at the segment that brings
            # them (0x06070012; 0x05040005 past the cap of a string), not after the last one, so that a
            # client that never ends its transfer cannot make the server collect without bound.
            raise SdoAbortError(SdoAbort.OUT_OF_MEMORY if entry_size is None else SdoAbort.LENGTH_TOO_HIGH)
        if command & _LAST_SEGMENT_BIT:
            if transfer.size_bytes is not None and len(transfer.data) != transfer.size_bytes:
                raise SdoAbortError(SdoAbort.LENGTH_MISMATCH)
            self._store.sdo_write(transfer.index, transfer.subindex, bytes(transfer.data))
            self._transfer = None
        else:
            transfer.toggle ^= _TOGGLE_BIT
            transfer.deadline_us = now_us + self._timeout_us
        answer = ServerCommand.DOWNLOAD_SEGMENT | toggle
        return bytes((answer,)) + bytes(SEGMENT_DATA_LENGTH)

    # -- helpers -------------------------------------------------------------------------------

    def _open_transfer(self, direction: _Direction) -> _Transfer:
        """The open transfer if it goes in ``direction``; else abort 0x05040001."""
        transfer = self._transfer
        if transfer is None or transfer.direction is not direction:
            raise SdoAbortError(SdoAbort.INVALID_COMMAND, f"no {direction.value} in progress")
        return transfer

    @staticmethod
    def _abort_data(index: int, subindex: int, abort: SdoAbortError) -> bytes:
        return _frame_data(ServerCommand.ABORT, index, subindex, abort.code.to_bytes(4, "little"))

    def _frame(self, data: bytes, now_us: int) -> CanFrame:
        assert len(data) == SDO_FRAME_LENGTH
        return CanFrame(self.tx_cob_id, data, timestamp_us=now_us)
