"""An independent model of the drive's SDO server: the exact answer (or silence) every request must get.

The model knows the transfer state (idle, segmented upload, segmented download, with toggle, size and
deadline), reads the dictionary's *description* (entry exists? access? size?) and the stored values, and
from them predicts the response frame byte for byte: the abort code and the index/sub-index it names, the
expedited answer with its size bits, the segment with its toggle and ``n``/``c`` bits, or nothing. Where the
outcome depends on a drive-specific validator (PDO mapping rules, 'save' signature, mode values, device
state), it accepts either the acknowledgement or an abort with one of the codes validators use, and follows
whichever happened.

It is written from CiA 301 and the EPOS2 reference (sections 5.5 and 6.7), not from the server's code:

==============================================  ===============================================
request                                         answer
==============================================  ===============================================
ccs 7 (undefined)                               abort 0x05040001, transfer's address or 0:00
ccs 5 / 6 (block upload / download)             abort 0x05040001, the request's address
ccs 4 (abort)                                   nothing; any open transfer ends
segment without a transfer in that direction    abort 0x05040001
segment with the wrong toggle bit               abort 0x05030000, the transfer ends
more segment bytes than the size indicated      abort 0x06070010
more segment bytes than the entry can take      abort 0x06070012 at that segment (0x05040005 past 64 KiB)
absent index / absent sub-index                 abort 0x06020000 / 0x06090011
read of a write-only / write of a read-only     abort 0x06010001 / 0x06010002
value longer / shorter than the entry           abort 0x06070012 / 0x06070013
value above / below the entry's limits          abort 0x06090031 / 0x06090032
request not 8 bytes, remote, extended           nothing (EPOS2-UNCONFIRMED: ignored, not aborted)
request to another node, or in NMT Stopped      nothing
no request within the time-out                  abort 0x05040000
==============================================  ===============================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

from canopen_dict.spec import EntrySpec
from epos import EposDrive
from epos.cia301.sdo_abort import SdoAbort

#: Most bytes a segmented download to a string or domain may bring before the server refuses (0x05040005).
MAX_STRING_DOWNLOAD = 65536

#: Codes a validator may answer with (PDO rules, signatures, modes, device state); only these may replace an
#: acknowledgement the dictionary's description alone would predict.
VALIDATOR_CODES = frozenset(
    int(c)
    for c in (
        SdoAbort.VALUE_RANGE,
        SdoAbort.VALUE_TOO_HIGH,
        SdoAbort.DEVICE_STATE,
        SdoAbort.UNSUPPORTED_ACCESS,
        SdoAbort.NOT_MAPPABLE,
        SdoAbort.PDO_LENGTH_EXCEEDED,
        SdoAbort.PARAMETER_INCOMPATIBLE,
        SdoAbort.CANNOT_STORE,
        SdoAbort.NO_OBJECT,
        SdoAbort.NO_SUBINDEX,
    )
)


def abort_data(code: int, index: int, subindex: int) -> bytes:
    return bytes([0x80]) + index.to_bytes(2, "little") + bytes([subindex]) + code.to_bytes(4, "little")


def ack_data(index: int, subindex: int) -> bytes:
    return bytes([0x60]) + index.to_bytes(2, "little") + bytes([subindex, 0, 0, 0, 0])


class Refused(Exception):
    """The model's own stand-in for an abort while predicting."""

    def __init__(self, code: int) -> None:
        self.code = int(code)


@dataclass
class _Transfer:
    upload: bool
    index: int
    subindex: int
    deadline_us: int
    toggle: int = 0
    data: bytearray = field(default_factory=bytearray)
    size: int | None = None


@dataclass
class Expect:
    """What the answer to one request must be.

    ``exact`` is the required data of the one answer (``None``: no answer). With ``validator`` set, an
    abort with a code of :data:`VALIDATOR_CODES` at ``address`` is accepted instead, and ``on_ack`` /
    ``on_refuse`` say what the transfer becomes in each case. ``length_only`` accepts any data bytes 4..8
    in an expedited upload (a live value read by the server at that tick).
    """

    exact: bytes | None
    validator: bool = False
    address: tuple[int, int] = (0, 0)
    on_ack: _Transfer | None = None
    length_only: bool = False


class SdoModel:
    """The expected behaviour of node ``drive.node_id``'s SDO server.

    Parameters
    ----------
    drive : EposDrive
        The drive whose dictionary description and stored values the predictions read.
    timeout_us : int
        The server's segmented-transfer time-out.
    """

    def __init__(self, drive: EposDrive, timeout_us: int) -> None:
        self.drive = drive
        self.timeout_us = timeout_us
        self.transfer: _Transfer | None = None
        self.answered = 0
        self.aborts: dict[int, int] = {}

    # -- time -----------------------------------------------------------------------------------------------

    def expire(self, up_to_us: int) -> list[bytes]:
        """The time-out aborts due at ticks up to ``up_to_us`` with no request (at most one)."""
        t = self.transfer
        if t is not None and t.deadline_us <= up_to_us:
            self.transfer = None
            return [abort_data(int(SdoAbort.TIMEOUT), t.index, t.subindex)]
        return []

    def drop(self) -> None:
        """NMT Stopped or a reset: the open transfer ends without an answer."""
        self.transfer = None

    # -- one request ----------------------------------------------------------------------------------------

    def _entry(self, index: int, subindex: int) -> EntrySpec:
        spec = self.drive.store.spec
        obj = spec.objects.get(index)
        if obj is None:
            raise Refused(SdoAbort.NO_OBJECT)
        entry = obj.entries.get(subindex)
        if entry is None:
            raise Refused(SdoAbort.NO_SUBINDEX)
        return entry

    def _check_value(self, entry: EntrySpec, data: bytes) -> None:
        """The description's checks of a download, in CiA order: access, length, range."""
        if not entry.access.writable:
            raise Refused(SdoAbort.READ_ONLY)
        if entry.size is not None:
            if len(data) > entry.size:
                raise Refused(SdoAbort.LENGTH_TOO_HIGH)
            if len(data) < entry.size:
                raise Refused(SdoAbort.LENGTH_TOO_LOW)
            value = int.from_bytes(data, "little", signed=entry.signed)
            if value > entry.max_value:
                raise Refused(SdoAbort.VALUE_TOO_HIGH)
            if value < entry.min_value:
                raise Refused(SdoAbort.VALUE_TOO_LOW)

    def _write_outcome(self, entry: EntrySpec, data: bytes, answer: bytes) -> Expect:
        """A download the description accepts: ack, or (if validated) a validator's refusal."""
        self._check_value(entry, data)
        validated = self.drive.store.has_validators(entry.index)
        return Expect(answer, validator=validated, address=(entry.index, entry.subindex))

    def predict(self, request: bytes, now_us: int) -> Expect:
        """The answer the server must give to ``request`` processed at ``now_us`` (8 bytes, server enabled)."""
        assert len(request) == 8
        ccs = request[0] >> 5
        index, subindex = int.from_bytes(request[1:3], "little"), request[3]
        open_transfer = self.transfer
        concerned = (open_transfer.index, open_transfer.subindex) if open_transfer is not None else (0, 0)
        if ccs == 4:
            self.transfer = None
            return Expect(None)
        if ccs in (5, 6):
            self.transfer = None
            return self._abort(SdoAbort.INVALID_COMMAND, index, subindex)
        if ccs == 7:
            self.transfer = None
            return self._abort(SdoAbort.INVALID_COMMAND, *concerned)
        try:
            if ccs == 2:
                return self._initiate_upload(index, subindex, now_us)
            if ccs == 1:
                return self._initiate_download(request, index, subindex, now_us)
            if ccs == 3:
                return self._upload_segment(request, now_us, concerned)
            return self._download_segment(request, now_us, concerned)
        except Refused as refusal:
            address = (index, subindex) if ccs in (1, 2) else concerned
            self.transfer = None
            return self._abort(refusal.code, *address)

    def _abort(self, code: int, index: int, subindex: int) -> Expect:
        return Expect(abort_data(int(code), index, subindex))

    def _initiate_upload(self, index: int, subindex: int, now_us: int) -> Expect:
        self.transfer = None
        entry = self._entry(index, subindex)
        if not entry.access.readable:
            raise Refused(SdoAbort.WRITE_ONLY)
        store = self.drive.store
        live = store.has_reader(index, subindex)
        value = store.stored(index, subindex)
        size = entry.size if entry.size is not None else len(value)  # type: ignore[arg-type]
        if isinstance(value, int):
            raw = (value % (1 << (8 * size))).to_bytes(size, "little")
        else:
            raw = bytes(value)
        if 0 < size <= 4:
            command = 0x43 | (4 - size) << 2
            return Expect(bytes([command]) + request_address(index, subindex) + raw.ljust(4, b"\x00"), length_only=live)
        assert not live, f"0x{index:04X}:{subindex:02X}: live value longer than 4 bytes"
        self.transfer = _Transfer(True, index, subindex, now_us + self.timeout_us, data=bytearray(raw))
        return Expect(bytes([0x41]) + request_address(index, subindex) + size.to_bytes(4, "little"))

    def _initiate_download(self, request: bytes, index: int, subindex: int, now_us: int) -> Expect:
        self.transfer = None
        command = request[0]
        expedited, indicated = bool(command & 0x02), bool(command & 0x01)
        entry = self._entry(index, subindex)
        if expedited:
            if indicated:
                length = 4 - ((command >> 2) & 0x3)
            else:
                length = 4 if entry.size is None else min(entry.size, 4)
            return self._write_outcome(entry, request[4 : 4 + length], ack_data(index, subindex))
        if not entry.access.writable:
            raise Refused(SdoAbort.READ_ONLY)
        size = int.from_bytes(request[4:8], "little") if indicated else None
        if size is not None and entry.size is not None:
            if size > entry.size:
                raise Refused(SdoAbort.LENGTH_TOO_HIGH)
            if size < entry.size:
                raise Refused(SdoAbort.LENGTH_TOO_LOW)
        self.transfer = _Transfer(False, index, subindex, now_us + self.timeout_us, size=size)
        return Expect(ack_data(index, subindex))

    def _upload_segment(self, request: bytes, now_us: int, concerned: tuple[int, int]) -> Expect:
        t = self.transfer
        if t is None or not t.upload:
            raise Refused(SdoAbort.INVALID_COMMAND)
        toggle = request[0] & 0x10
        if toggle != t.toggle:
            raise Refused(SdoAbort.TOGGLE_BIT)
        chunk = bytes(t.data[:7])
        del t.data[:7]
        command = toggle | (7 - len(chunk)) << 1
        if t.data:
            t.toggle ^= 0x10
            t.deadline_us = now_us + self.timeout_us
        else:
            command |= 0x01
            self.transfer = None
        return Expect(bytes([command]) + chunk.ljust(7, b"\x00"))

    def _download_segment(self, request: bytes, now_us: int, concerned: tuple[int, int]) -> Expect:
        t = self.transfer
        if t is None or t.upload:
            raise Refused(SdoAbort.INVALID_COMMAND)
        command = request[0]
        toggle = command & 0x10
        if toggle != t.toggle:
            raise Refused(SdoAbort.TOGGLE_BIT)
        t.data += request[1 : 1 + 7 - ((command >> 1) & 0x7)]
        if t.size is not None and len(t.data) > t.size:
            raise Refused(SdoAbort.LENGTH_MISMATCH)
        entry_size = self._entry(t.index, t.subindex).size
        if entry_size is not None and len(t.data) > entry_size:
            raise Refused(SdoAbort.LENGTH_TOO_HIGH)  # at the segment that brings one byte too many
        if entry_size is None and len(t.data) > MAX_STRING_DOWNLOAD:
            raise Refused(SdoAbort.OUT_OF_MEMORY)
        answer = bytes([0x20 | toggle]) + bytes(7)
        if command & 0x01:
            if t.size is not None and len(t.data) != t.size:
                raise Refused(SdoAbort.LENGTH_MISMATCH)
            entry = self._entry(t.index, t.subindex)
            expect = self._write_outcome(entry, bytes(t.data), answer)
            self.transfer = None
            return expect
        t.toggle ^= 0x10
        t.deadline_us = now_us + self.timeout_us
        return Expect(answer)

    # -- checking an answer --------------------------------------------------------------------------------

    def check(self, expect: Expect, answers: list[bytes], request: bytes) -> str | None:
        """Compare the server's answers (data of the frames on 0x580 + node) with ``expect``; None if right."""
        self.answered += len(answers)
        for data in answers:
            if data[0] == 0x80:
                code = int.from_bytes(data[4:8], "little")
                self.aborts[code] = self.aborts.get(code, 0) + 1
        if expect.exact is None:
            return None if not answers else f"expected no answer to {request.hex(' ')}, got {[a.hex(' ') for a in answers]}"
        if len(answers) != 1:
            return f"expected one answer {expect.exact.hex(' ')} to {request.hex(' ')}, got {[a.hex(' ') for a in answers]}"
        got = answers[0]
        if got == expect.exact:
            return None
        if expect.length_only and got[:4] == expect.exact[:4]:
            return None
        if expect.validator and got[0] == 0x80 and got[1:4] == request_address(*expect.address):
            code = int.from_bytes(got[4:8], "little")
            if code in VALIDATOR_CODES:
                self.transfer = None
                return None
        return f"expected {expect.exact.hex(' ')} to {request.hex(' ')}, got {got.hex(' ')}"


def request_address(index: int, subindex: int) -> bytes:
    return index.to_bytes(2, "little") + bytes([subindex])
