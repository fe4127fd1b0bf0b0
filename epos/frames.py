"""The CAN frame value type that crosses the drive-core boundary, and COB-ID helpers."""

from __future__ import annotations

from dataclasses import dataclass

# Function codes of the CiA 301 predefined connection set (COB-ID = function code + node ID).
NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_BASE = 0x080
TPDO_BASES = (0x180, 0x280, 0x380, 0x480)
RPDO_BASES = (0x200, 0x300, 0x400, 0x500)
SDO_TX_BASE = 0x580  # server -> client
SDO_RX_BASE = 0x600  # client -> server
NMT_ERROR_CONTROL_BASE = 0x700  # boot-up, heartbeat, node guarding

#: CAN-IDs CiA 301 forbids for configurable communication objects (inclusive ranges): NMT and the reserved
#: 0x001-0x07F, the reserved 0x101-0x180, the default SDO identifiers of nodes 1..127, the
#: reserved 0x6E0-0x6FF, NMT error control and the reserved range above it (LSS included).
RESTRICTED_CAN_IDS = ((0x000, 0x07F), (0x101, 0x180), (0x581, 0x5FF), (0x601, 0x67F), (0x6E0, 0x6FF), (0x701, 0x7FF))


def is_restricted_can_id(can_id: int) -> bool:
    """Whether CiA 301 reserves ``can_id`` for a predefined service (NMT, SYNC/TIME, SDO, LSS, error control).

    The one rule for every configurable COB-ID: the PDOs (0x1400.., 0x1800..), EMCY 0x1014 and SYNC 0x1005
    refuse a valid COB-ID on such an identifier with abort 0x06090030.
    """
    return any(low <= can_id <= high for low, high in RESTRICTED_CAN_IDS)


@dataclass(frozen=True, slots=True)
class CanFrame:
    """A classic CAN 2.0 frame as the drive core sees it.

    Attributes
    ----------
    can_id : int
        11-bit identifier (29-bit when ``extended``).
    data : bytes
        Payload, 0 to 8 bytes. For a remote frame, empty.
    rtr : bool
        Remote transmission request.
    extended : bool
        29-bit identifier. The EPOS2 uses 11-bit identifiers only and ignores these.
    dlc : int or None
        Data length code of a remote frame (``None``: ``len(data)``).
    timestamp_us : int
        Simulation time at which the frame was put on (or taken off) the bus.
    error : bool
        An error frame reported by the controller; carries no data for the protocol.
    """

    can_id: int
    data: bytes = b""
    rtr: bool = False
    extended: bool = False
    dlc: int | None = None
    timestamp_us: int = 0
    error: bool = False

    @property
    def length(self) -> int:
        return self.dlc if self.dlc is not None else len(self.data)

    def __str__(self) -> str:
        body = "R" if self.rtr else self.data.hex(" ").upper()
        return f"{self.timestamp_us:>12d}  {self.can_id:03X}  [{self.length}]  {body}"


class _Blank:
    """CanFrame's slots without its frozen ``__setattr__``: :func:`new_frame` fills one, then makes it a CanFrame.

    Python allows assigning ``__class__`` between two classes of the same slots (same names, same order, no
    ``__dict__``), and the instance is then a CanFrame in every respect; a slot set by a plain attribute store costs a
    fraction of a descriptor's ``__set__`` call.
    """

    __slots__ = CanFrame.__slots__


#: The blank :func:`new_frame` fills: for a maker of many frames (a synchronous TPDO's) that fills one inline the same
#: way, every slot set, then its ``__class__`` set to CanFrame.
FrameBlank = _Blank


def new_frame(
    can_id: int, data: bytes, rtr: bool, extended: bool, dlc: int | None, timestamp_us: int, error: bool
) -> CanFrame:
    """``CanFrame(can_id, data, rtr, extended, dlc, timestamp_us, error)``, every field given, at a fraction of the
    cost of the dataclass's ``__init__`` (0.5 against 2.1 us on Python 3.11): the slots are filled directly.

    For the paths that build a frame per delivery or per cyclic message (a host's frames, restamping, sampled
    TPDOs). The instance is the same as the constructor's (equal, hashable, frozen); a test holds the fields
    filled here to the dataclass's.
    """
    frame = _Blank()
    frame.can_id = can_id
    frame.data = data
    frame.rtr = rtr
    frame.extended = extended
    frame.dlc = dlc
    frame.timestamp_us = timestamp_us
    frame.error = error
    frame.__class__ = CanFrame  # type: ignore[assignment]
    return frame  # type: ignore[return-value]
