"""A simulated classic CAN medium for lockstep runs: bit timing, arbitration, bus load, seeded faults.

python-can's virtual bus and vcan pass a frame on at once, in the order it was sent, with no notion of
time on the wire. :class:`SimBus` models what a real CAN bus does instead:

Bit timing
    A frame occupies the bus for :func:`frame_bits` bit times at the configured bitrate: SOF,
    arbitration and control fields, data, CRC-15 (computed per ISO 11898-1 on the actual bit sequence),
    with the stuff bits that this sequence needs (a complementary bit after every five equal bits, from
    SOF to the last CRC bit), then the unstuffed CRC delimiter, ACK slot and delimiter, 7 bits of EOF
    and the 3 bits of intermission before the next frame may start. An 8-byte frame with an 11-bit
    identifier is 111 bits without stuffing and at most 135 with the worst case; at 1 Mbit/s that is
    111 to 135 us, about 8.5 k such frames per second on a saturated bus.
Arbitration
    When the bus goes idle, the frames waiting (those produced at or before that instant) contend and the
    one with the lowest arbitration field wins: lowest identifier first, a data frame before a remote
    frame of the same identifier, an 11-bit frame before a 29-bit one with the same base identifier.
    Frames with equal arbitration fields go in enqueue order. The losers wait for the next idle instant.
    Every node's controller is modelled as offering its frames in priority order, so a node's own frames
    also go out lowest identifier first (a SocketCAN host with a FIFO queue would keep its own order).
Delivery
    A frame reaches the other nodes at the end of its EOF (the intermission follows, but the frame is
    valid by then); :meth:`SimBus.advance` hands out the frames whose end lies at or before the given
    time, in bus order, stamped with their end-of-frame time (whole microseconds, rounded up).
Bus load
    :meth:`SimBus.stats` reports busy time over elapsed time, frames per identifier, the longest
    production-to-delivery latency per identifier, the peak number of frames waiting, and fault counts.
Faults
    :class:`FaultConfig`, driven by a seeded ``numpy.random.Generator`` only: frames dropped before
    they reach the wire, extra latency before a frame enters arbitration, corrupted transmissions (the
    frame is destroyed, an error frame is signalled to all nodes and the frame is retransmitted, up to a
    retry limit), error frames at given times or at a Poisson rate, and bus-off windows of chosen senders.

Time on the medium is kept in integer nanoseconds (the bit time must be a whole number of nanoseconds:
every standard CAN bitrate is); the interface to the scheduler is integer microseconds. The medium never
reads a clock: it only moves when :meth:`SimBus.advance` is called.

Use it through the scheduler, ``Scheduler(drives, medium=SimBus())``; see ``docs/simbus.md``.
"""

from __future__ import annotations

import functools
import heapq
import math
import operator
import re
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Final, Literal, NamedTuple

import numpy as np

from epos.frames import CanFrame

from ..log_limit import DEFAULT_LOG_LIMIT, check_log_limit, log_capacity
from ..scheduler import HOST, Delivery, Sender, restamped

__all__ = [
    "DEFAULT_BITRATE",
    "ERROR_FRAME_BITS",
    "INTERMISSION_BITS",
    "BusOffWindow",
    "BusStats",
    "FaultConfig",
    "SimBus",
    "Transmission",
    "crc15",
    "frame_bit_sequence",
    "frame_bits",
    "stuff_bit_count",
]

DEFAULT_BITRATE: Final = 1_000_000

#: CRC-15/CAN generator polynomial x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1 (the x^15 term implied).
CRC15_POLYNOMIAL: Final = 0x4599

#: Bits after the CRC sequence, never stuffed: CRC delimiter 1, ACK slot 1, ACK delimiter 1, EOF 7.
TAIL_BITS: Final = 10
EOF_BITS: Final = 7
INTERMISSION_BITS: Final = 3
ERROR_FLAG_BITS: Final = 6
ERROR_DELIMITER_BITS: Final = 8
#: An error frame on the bus: error flag, error delimiter, intermission (superposed flags of other nodes,
#: up to 6 more bits, are not modelled).
ERROR_FRAME_BITS: Final = ERROR_FLAG_BITS + ERROR_DELIMITER_BITS + INTERMISSION_BITS

_NS_PER_S: Final = 1_000_000_000
_NOBODY: Final[frozenset[Sender]] = frozenset()
_MAX_BITRATE: Final = 1_000_000  # classic CAN
_STD_ID_MAX: Final = 0x7FF
_EXT_ID_MAX: Final = 0x1FFFFFFF


# -- bit counting -----------------------------------------------------------------------------------


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        register = byte << 7  # the byte at the top of the 15-bit register
        for _ in range(8):
            register = (register << 1) ^ CRC15_POLYNOMIAL if register & 0x4000 else register << 1
            register &= 0x7FFF
        table.append(register)
    return tuple(table)


_CRC_TABLE: Final = _crc_table()
_LONG_RUNS: Final = re.compile("0{4,}|1{4,}")


def _crc15_of(value: int, length: int) -> int:
    """CRC-15/CAN of the ``length``-bit number ``value`` (first bit: the most significant)."""
    crc = 0
    lead = length % 8
    for shift in range(length - 1, length - 1 - lead, -1):  # the bits before the first whole byte
        feedback = ((value >> shift) & 1) ^ (crc >> 14)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= CRC15_POLYNOMIAL
    for shift in range(length - lead - 8, -1, -8):  # then byte by byte
        crc = ((crc << 8) & 0x7FFF) ^ _CRC_TABLE[((crc >> 7) ^ (value >> shift)) & 0xFF]
    return crc


def _stuff_count_of(bits: str) -> int:
    """Stuff bits for a string of '0'/'1', run by run.

    A run of ``L`` equal bits that starts with ``c`` bits already counted (``c = 1`` when the run before it
    ended with a stuff bit, which has this run's value) gets ``(L + c) // 5`` stuff bits, and hands one on
    when ``(L + c) % 5 == 0``. Runs shorter than 4 bits can do neither, so only the longer ones are visited.
    """
    count = 0
    carry_to = -1  # where the run that receives a carried stuff bit would start
    for match in _LONG_RUNS.finditer(bits):
        start, end = match.span()
        total = end - start + (1 if start == carry_to else 0)
        count += total // 5
        carry_to = end if total % 5 == 0 else -1
    return count


def crc15(bits: Iterable[int]) -> int:
    """CRC-15/CAN of a bit sequence (ISO 11898-1): generator 0x4599, initial value 0, no final XOR.

    Parameters
    ----------
    bits : iterable of int
        The bits, 0 or 1, first transmitted first (for a frame: SOF to the last data bit, unstuffed).

    Returns
    -------
    int
        The CRC sequence, 0 to 0x7FFF, transmitted most significant bit first.
    """
    text = "".join("1" if bit else "0" for bit in bits)
    return _crc15_of(int(text, 2) if text else 0, len(text))


def stuff_bit_count(bits: Sequence[int]) -> int:
    """How many stuff bits a transmitter inserts into ``bits``.

    After five consecutive equal bits the transmitter inserts one of the opposite value; that stuff bit
    counts as the first of the next run. The rule applies up to and including the last bit given (for a
    frame, the last CRC bit: five equal bits at the end of the CRC are followed by a stuff bit).

    Parameters
    ----------
    bits : sequence of int
        The unstuffed bits, 0 or 1.

    Returns
    -------
    int
    """
    return _stuff_count_of("".join("1" if bit else "0" for bit in bits))


def _fields(frame: CanFrame) -> tuple[int, int | None, bool, bool, bytes]:
    """The fields that make a frame's bits, (can_id, dlc, extended, rtr, data as bytes); refuses an error frame."""
    if frame.error:
        raise ValueError("an error frame has no bit sequence of its own; only data and remote frames are sent")
    return frame.can_id, frame.dlc, frame.extended, frame.rtr, bytes(frame.data)


def _check_fields(
    can_id: int, dlc: int | None, extended: bool, rtr: bool, data: bytes
) -> tuple[int, int, bool, bool, bytes]:
    """Validate the :func:`_fields` of a classic CAN data or remote frame; return them with the dlc field filled in."""
    if not 0 <= can_id <= (_EXT_ID_MAX if extended else _STD_ID_MAX):
        kind = "29-bit" if extended else "11-bit"
        raise ValueError(f"identifier {can_id:#x} does not fit an {kind} CAN identifier")
    if dlc is None:
        dlc = len(data)
    if not 0 <= dlc <= 15:
        raise ValueError(f"frame {can_id:#x}: data length code {dlc} is outside 0..15")
    if rtr:
        if data:
            raise ValueError(f"remote frame {can_id:#x} carries data")
    elif len(data) > 8 or min(dlc, 8) != len(data):
        raise ValueError(f"frame {can_id:#x}: {len(data)} data bytes with data length code {dlc} (classic CAN: 0..8)")
    return can_id, dlc, extended, rtr, data


def _check_frame(frame: CanFrame) -> tuple[int, int, bool, bool, bytes]:
    """Validate a classic CAN data or remote frame; return (can_id, dlc field, extended, rtr, data)."""
    return _check_fields(*_fields(frame))


def _head(can_id: int, dlc: int, extended: bool, rtr: bool) -> tuple[int, int]:
    """SOF to the last DLC bit as (value, number of bits), the first bit the most significant."""
    if extended:
        # SOF, base identifier, SRR and IDE (recessive), extension, RTR, r1, r0.
        value = ((can_id >> 18) << 2 | 0b11) << 18 | (can_id & 0x3FFFF)
        value = (value << 1 | int(rtr)) << 2
        length = 1 + 11 + 2 + 18 + 3
    else:
        value = (can_id << 1 | int(rtr)) << 2  # SOF, identifier, RTR, IDE (dominant: 11-bit), r0
        length = 1 + 11 + 3
    return value << 4 | dlc, length + 4


def _sequence(can_id: int, dlc: int, extended: bool, rtr: bool, data: bytes) -> tuple[int, int]:
    """SOF to the last CRC bit as (value, number of bits), the first bit the most significant."""
    value, length = _head(can_id, dlc, extended, rtr)
    if not rtr and data:
        value = value << (8 * len(data)) | int.from_bytes(data, "big")
        length += 8 * len(data)
    value = value << 15 | _crc15_of(value, length)
    return value, length + 15


def frame_bit_sequence(frame: CanFrame) -> tuple[int, ...]:
    """The unstuffed bits of ``frame`` from SOF to the last CRC bit (0 dominant, 1 recessive).

    Parameters
    ----------
    frame : CanFrame
        A classic CAN 2.0A (11-bit) or 2.0B (29-bit) data or remote frame.

    Returns
    -------
    tuple of int
        SOF, identifier (2.0B: base identifier, SRR, IDE, extension), RTR, IDE/r1, r0, DLC (4 bits),
        data (8 bits per byte, none for a remote frame), CRC-15.

    Raises
    ------
    ValueError
        For an error frame, an identifier out of range, more than 8 data bytes, a data length code that
        does not match the data, or a remote frame with data.
    """
    value, length = _sequence(*_check_frame(frame))
    return tuple((value >> shift) & 1 for shift in range(length - 1, -1, -1))


# What the medium needs of every frame it is given, by table from a cached state after the head (SOF to DLC):
# the same figures as _sequence and _stuff_count_of give bit by bit (tests/unit/hil/test_simbus_tables.py).


def _stuff_walk(state: int, value: int, width: int) -> tuple[int, int]:
    """Stuff bits in the ``width``-bit ``value`` (first bit the most significant) sent from stuffing ``state``.

    The state between two bits is ``last << 3 | run``: the last bit on the wire (a stuff bit included) and how
    many equal bits end there, 0 to 4 (the fifth is followed by a stuff bit, which starts a run of one); 0 before
    SOF. Returns (stuff bits, the state after the last bit).
    """
    last, run = state >> 3, state & 7
    stuff = 0
    for shift in range(width - 1, -1, -1):
        bit = (value >> shift) & 1
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            stuff += 1
            last ^= 1
            run = 1
    return stuff, last << 3 | run


def _stuff_table(width: int) -> tuple[int, ...]:
    """:func:`_stuff_walk` of every state and ``width``-bit chunk: ``stuff << 4 | state after`` at index
    ``state << width | chunk`` (the unused states, run 5 to 7, stay 0)."""
    table = [0] * (16 << width)
    for last in (0, 1):
        for run in range(5):
            state = last << 3 | run
            for chunk in range(1 << width):
                stuff, after = _stuff_walk(state, chunk, width)
                table[state << width | chunk] = stuff << 4 | after
    return tuple(table)


_STUFF_BYTE: Final = _stuff_table(8)
_STUFF_7: Final = _stuff_table(7)  # the first 7 bits of the CRC; the other 8 take _STUFF_BYTE


def _arbitration_key(can_id: int, extended: bool, rtr: bool) -> int:
    """An integer that orders frames as bitwise arbitration does (smaller wins).

    The bits compared, most significant first: the 11-bit (base) identifier, then RTR of an 11-bit frame
    or SRR (recessive) of a 29-bit one, then IDE, then the 18-bit extension and the RTR of a 29-bit frame.
    """
    if extended:
        return (can_id >> 18) << 21 | 1 << 20 | 1 << 19 | (can_id & 0x3FFFF) << 1 | int(rtr)
    return can_id << 21 | int(rtr) << 20


@functools.lru_cache(maxsize=1024)
def _head_state(can_id: int, dlc: int, extended: bool, rtr: bool) -> tuple[int, int, int, int, int]:
    """After SOF to DLC: (bits, CRC register, stuff bits, stuffing state), and the frame's arbitration key."""
    value, length = _head(can_id, dlc, extended, rtr)
    stuff, state = _stuff_walk(0, value, length)
    return length, _crc15_of(value, length), stuff, state, _arbitration_key(can_id, extended, rtr)


@functools.lru_cache(maxsize=4096)
def _wire_figures(can_id: int, dlc: int | None, extended: bool, rtr: bool, data: bytes) -> tuple[int, int, int]:
    """Bit times (:func:`frame_bits`), stuff bits and arbitration key of the frame with these :func:`_fields`.

    Validated first (:func:`_check_fields`; a frame found in the cache has passed). From the state after the head,
    each data byte moves the CRC register and the stuffing state on by table, and then the 15 CRC bits (7, then 8)
    the stuffing state.
    """
    can_id, dlc, extended, rtr, data = _check_fields(can_id, dlc, extended, rtr, data)
    length, crc, stuff, state, key = _head_state(can_id, dlc, extended, rtr)
    crc_table, stuff_byte = _CRC_TABLE, _STUFF_BYTE
    for byte in data:  # a remote frame has none
        crc = ((crc << 8) & 0x7FFF) ^ crc_table[(crc >> 7) ^ byte]
        step = stuff_byte[state << 8 | byte]
        stuff += step >> 4
        state = step & 0xF
    step = _STUFF_7[state << 7 | crc >> 8]
    stuff += (step >> 4) + (stuff_byte[(step & 0xF) << 8 | (crc & 0xFF)] >> 4)
    return length + 8 * len(data) + 15 + stuff + TAIL_BITS + INTERMISSION_BITS, stuff, key


def frame_bits(frame: CanFrame) -> int:
    """Bit times ``frame`` occupies on the bus, stuff bits and the 3-bit intermission included.

    Parameters
    ----------
    frame : CanFrame
        A classic CAN data or remote frame (see :func:`frame_bit_sequence`).

    Returns
    -------
    int
        ``len(frame_bit_sequence(frame)) + stuff_bit_count(...) + 10 + 3``: for an 11-bit identifier and
        ``n`` data bytes, ``47 + 8 n`` plus 0 to ``(34 + 8 n - 1) // 4`` stuff bits (111 to 135 for 8 bytes);
        for a 29-bit identifier ``67 + 8 n`` plus 0 to ``(54 + 8 n - 1) // 4``.

    Raises
    ------
    ValueError
        As :func:`frame_bit_sequence`.
    """
    return _wire_figures(*_fields(frame))[0]


# -- faults -----------------------------------------------------------------------------------------


def _check_probability(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise ValueError(f"FaultConfig.{name} must be a probability in [0, 1], got {value!r}")


def _check_us(name: str, value: int) -> int:
    try:
        checked = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer number of microseconds, got {value!r}") from None
    if checked < 0:
        raise ValueError(f"{name} must not be negative, got {checked} us")
    return checked


@dataclass(frozen=True, slots=True)
class BusOffWindow:
    """A time window during which one sender's controller is bus-off.

    While bus-off, the sender neither transmits nor receives: the frames it produces, and those it still
    had waiting for the bus when the window began, are lost (counted in ``BusStats.bus_off_discarded``);
    frames and error frames delivered during the window do not reach it. A frame whose transmission
    started before the window is completed. The drive is not told (no error frame, no recovery EMCY).

    Attributes
    ----------
    sender : int or str
        A drive's node ID, or :data:`hil.scheduler.HOST` for the frames injected from outside.
    start_us, end_us : int
        The window ``[start_us, end_us)`` in simulation time, microseconds.
    """

    sender: Sender
    start_us: int
    end_us: int

    def __post_init__(self) -> None:
        start = _check_us("BusOffWindow.start_us", self.start_us)
        end = _check_us("BusOffWindow.end_us", self.end_us)
        if end <= start:
            raise ValueError(f"BusOffWindow of {self.sender!r}: end_us = {end} must lie after start_us = {start}")
        if isinstance(self.sender, bool) or not isinstance(self.sender, (int, str)):
            raise TypeError(f"BusOffWindow.sender must be a node ID or {HOST!r}, got {self.sender!r}")


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """Seeded fault injection on a :class:`SimBus` (all off by default).

    Attributes
    ----------
    drop_probability : float
        Probability that a frame is lost before it reaches the wire (a full transmit queue, a driver
        drop): it takes no bus time and reaches nobody.
    delay_probability : float
        Probability that a frame gets an extra latency before it enters arbitration (software latency
        in the sender). Delayed frames may be overtaken by later frames, their sender's included.
    delay_distribution : {"uniform", "exponential"}
        ``uniform``: an integer number of microseconds drawn uniformly in ``[delay_min_us, delay_max_us]``.
        ``exponential``: ``delay_min_us`` plus an exponential variate of mean ``delay_mean_us``, rounded to
        whole microseconds and capped at ``delay_max_us``.
    delay_min_us, delay_max_us : int
        Bounds of the extra latency, microseconds.
    delay_mean_us : float
        Mean of the exponential part (``exponential`` only), microseconds.
    corrupt_probability : float
        Probability that a transmission attempt is corrupted: a bit error is detected at a bit drawn
        uniformly from SOF to the ACK delimiter, the transmitter's error flag starts at the next bit, an
        error frame (flag 6, delimiter 8, intermission 3 bits) is signalled to every node, and the frame
        contends again for the bus.
    retransmission_limit : int
        Retransmissions allowed after a corrupted attempt; after that many failed retransmissions the
        frame is abandoned (counted in ``BusStats.abandoned``). 0: one-shot mode. The default, 31, is where a
        real transmitter that fails every attempt reaches bus-off (transmit error counter 8 per error,
        bus-off at 256); the error counters themselves are not modelled.
    error_frame_rate_hz : float
        Rate of random error events (a Poisson process, e.g. electromagnetic interference). An event
        during a frame (SOF to ACK delimiter) corrupts it as above; an event on the idle bus or in a
        frame's EOF or intermission puts an error frame on the bus at the first idle instant.
    error_frames_at_us : tuple of int
        Error events at these times (microseconds), with the same effect.
    bus_off : tuple of BusOffWindow
        Senders that are bus-off during given windows.
    affected_ids : frozenset of int or None
        Drop, delay and corruption apply only to frames with these identifiers (``None``: all frames).
        Error events and bus-off windows hit whatever is on the bus.

    Raises
    ------
    ValueError
        For a probability outside [0, 1], a negative or inverted delay range, a negative retry limit or
        rate, or a negative error time; naming the field.
    """

    drop_probability: float = 0.0
    delay_probability: float = 0.0
    delay_distribution: Literal["uniform", "exponential"] = "uniform"
    delay_min_us: int = 0
    delay_max_us: int = 0
    delay_mean_us: float = 0.0
    corrupt_probability: float = 0.0
    retransmission_limit: int = 31
    error_frame_rate_hz: float = 0.0
    error_frames_at_us: tuple[int, ...] = ()
    bus_off: tuple[BusOffWindow, ...] = ()
    affected_ids: frozenset[int] | None = None

    def __post_init__(self) -> None:
        for name in ("drop_probability", "delay_probability", "corrupt_probability"):
            _check_probability(name, getattr(self, name))
        if self.delay_distribution not in ("uniform", "exponential"):
            raise ValueError(
                f"FaultConfig.delay_distribution must be 'uniform' or 'exponential', got {self.delay_distribution!r}"
            )
        low = _check_us("FaultConfig.delay_min_us", self.delay_min_us)
        high = _check_us("FaultConfig.delay_max_us", self.delay_max_us)
        if high < low:
            raise ValueError(f"FaultConfig.delay_max_us = {high} lies below delay_min_us = {low}")
        mean = self.delay_mean_us
        if isinstance(mean, bool) or not isinstance(mean, (int, float)) or not (math.isfinite(mean) and mean >= 0):
            raise ValueError(f"FaultConfig.delay_mean_us must be a finite, non-negative number, got {mean!r}")
        limit = self.retransmission_limit
        if isinstance(limit, bool) or not isinstance(limit, int) or limit < 0:
            raise ValueError(f"FaultConfig.retransmission_limit must be a non-negative integer, got {limit!r}")
        rate = self.error_frame_rate_hz
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and rate >= 0):
            raise ValueError(f"FaultConfig.error_frame_rate_hz must be a finite, non-negative number, got {rate!r}")
        times = tuple(sorted(_check_us("FaultConfig.error_frames_at_us", t) for t in self.error_frames_at_us))
        object.__setattr__(self, "error_frames_at_us", times)
        windows = tuple(self.bus_off)
        for window in windows:
            if not isinstance(window, BusOffWindow):
                raise TypeError(f"FaultConfig.bus_off must hold BusOffWindow items, got {window!r}")
        object.__setattr__(self, "bus_off", windows)
        if self.affected_ids is not None:
            object.__setattr__(self, "affected_ids", frozenset(self.affected_ids))

    @property
    def needs_rng(self) -> bool:
        """Whether any configured fault draws random numbers."""
        return (
            self.drop_probability > 0
            or self.delay_probability > 0
            or self.corrupt_probability > 0
            or self.error_frame_rate_hz > 0
        )


# -- records ----------------------------------------------------------------------------------------


class Transmission(NamedTuple):
    """One occupation of the bus, in the order it happened (:attr:`SimBus.log`).

    Attributes
    ----------
    start_ns : int
        Start of the SOF, or of the error flag of an error frame on the idle bus.
    end_ns : int
        When the bus is free again (after the intermission).
    frame : CanFrame
        The frame sent (stamped with its production time), or the error frame of an idle-bus error.
    sender : int, str or None
        Who sent it (``None``: an error event).
    outcome : {"delivered", "corrupted", "error"}
        ``corrupted``: destroyed by an error, error frame included in ``[start_ns, end_ns)``;
        ``error``: an error frame on the idle bus.
    """

    start_ns: int
    end_ns: int
    frame: CanFrame
    sender: Sender | None
    outcome: Literal["delivered", "corrupted", "error"]


@dataclass(frozen=True, slots=True)
class BusStats:
    """Bus-load statistics of a :class:`SimBus` up to its last :meth:`~SimBus.advance`.

    Attributes
    ----------
    elapsed_us : int
        Simulation time covered (from 0 to the last advance).
    busy_ns : int
        Time the bus was occupied within ``elapsed_us``: frames, error frames, intermissions.
    frames : int
        Frames delivered.
    bits : int
        Bit times of the delivered frames (stuff bits and intermission included).
    stuff_bits : int
        Stuff bits among them.
    per_id : Mapping[int, int]
        Frames delivered per identifier.
    max_latency_us : Mapping[int, int]
        Per identifier, the longest time from production to end of frame (queueing, delay faults and
        retransmissions included), microseconds.
    peak_queue : int
        Largest number of frames waiting for the bus at once (delayed ones included), measured when a frame
        is enqueued.
    enqueued : int
        Frames given to the medium.
    dropped, delayed, corrupted, retransmissions, abandoned, error_frames, bus_off_discarded : int
        Fault counters: frames dropped, frames delayed, transmission attempts destroyed, retransmissions
        started, frames given up after the retry limit, error frames signalled (corruptions included),
        frames lost to a bus-off window.

    Notes
    -----
    ``frames``, ``bits``, ``stuff_bits``, ``per_id``, ``max_latency_us`` and ``error_frames`` count what has
    been handed out by the last advance; ``corrupted``, ``retransmissions`` and ``abandoned`` count attempts
    already decided, which may include the one in progress.
    """

    elapsed_us: int
    busy_ns: int
    frames: int
    bits: int
    stuff_bits: int
    per_id: Mapping[int, int]
    max_latency_us: Mapping[int, int]
    peak_queue: int
    enqueued: int
    dropped: int
    delayed: int
    corrupted: int
    retransmissions: int
    abandoned: int
    error_frames: int
    bus_off_discarded: int

    @property
    def load(self) -> float:
        """Busy time over elapsed time, 0 to 1 (0 before any time has elapsed)."""
        return self.busy_ns / (self.elapsed_us * 1000) if self.elapsed_us else 0.0

    @property
    def frames_per_s(self) -> float:
        """Frames delivered per second of simulation time."""
        return self.frames * 1e6 / self.elapsed_us if self.elapsed_us else 0.0


@dataclass(slots=True)
class _Entry:
    ticket: int
    frame: CanFrame
    sender: Sender
    produced_ns: int
    bits: int
    stuff: int
    key: int
    attempts: int = 0


@dataclass(slots=True)
class _Counters:
    frames: int = 0
    bits: int = 0
    stuff_bits: int = 0
    enqueued: int = 0
    dropped: int = 0
    delayed: int = 0
    corrupted: int = 0
    retransmissions: int = 0
    abandoned: int = 0
    error_frames: int = 0
    bus_off_discarded: int = 0
    peak_queue: int = 0
    busy_ns: int = 0
    per_id: dict[int, int] = field(default_factory=dict)
    max_latency_ns: dict[int, int] = field(default_factory=dict)


def _ceil_us(t_ns: int) -> int:
    return -(-t_ns // 1000)


# -- the medium -------------------------------------------------------------------------------------


class SimBus:
    """A simulated classic CAN bus (see the module docstring for the model).

    Parameters
    ----------
    bitrate : int, default 1_000_000
        Bits per second, at most 1 Mbit/s; the bit time ``1e9 / bitrate`` must be a whole number of
        nanoseconds (1 M, 800 k, 500 k, 250 k, 125 k, 100 k, 50 k, 20 k, 10 k all are).
    faults : FaultConfig, optional
        Fault injection; none by default.
    rng : numpy.random.Generator, optional
        The only source of randomness; required when ``faults`` has a random component. Draws happen in a
        fixed order (drop and delay when a frame is enqueued, corruption when a transmission starts, error
        events as the bus time reaches them), so one seed gives one trace.
    log_limit : int or None, default 100_000
        How many entries :attr:`log` keeps at least: once it holds more than twice as many, the oldest are
        deleted down to this many (see :mod:`hil.log_limit`). ``None`` keeps every entry. :meth:`stats` does not
        depend on it; :meth:`load_profile` covers only the time the log still holds.

    Attributes
    ----------
    bitrate : int
    bit_time_ns : int
    faults : FaultConfig
    log : list of Transmission
        The occupations of the bus, in time order: every one so far with ``log_limit=None``, else the last
        ``log_limit`` at least and ``2 * log_limit`` at most.
    log_dropped : int
        Entries deleted from the front of :attr:`log` so far: ``log[i]`` is occupation number
        ``log_dropped + i`` since the start.

    Raises
    ------
    ValueError
        For a bitrate that is not a positive integer up to 1 Mbit/s with a whole-nanosecond bit time,
        random faults without a generator, or a ``log_limit`` that is neither a positive integer nor None.
    TypeError
        If ``rng`` is not a ``numpy.random.Generator``.

    Notes
    -----
    The medium is driven by :class:`hil.scheduler.Scheduler` (its ``medium`` parameter) through three
    calls: :meth:`enqueue` a produced frame, :meth:`advance` to a tick and collect the deliveries, and
    :meth:`oldest_ticket` to know what is still on its way. A transmission starting at ``s`` is decided
    only once the medium has been advanced past ``s``, so every frame produced at or before ``s`` has had
    its chance in the arbitration.
    """

    def __init__(
        self,
        bitrate: int = DEFAULT_BITRATE,
        *,
        faults: FaultConfig | None = None,
        rng: np.random.Generator | None = None,
        log_limit: int | None = DEFAULT_LOG_LIMIT,
    ) -> None:
        if isinstance(bitrate, bool) or not isinstance(bitrate, int) or not 0 < bitrate <= _MAX_BITRATE:
            raise ValueError(f"bitrate must be an integer in 1..{_MAX_BITRATE} bit/s, got {bitrate!r}")
        if _NS_PER_S % bitrate:
            raise ValueError(
                f"bitrate {bitrate} bit/s has a bit time of {_NS_PER_S / bitrate:g} ns, not a whole number"
            )
        if faults is None:
            faults = FaultConfig()
        elif not isinstance(faults, FaultConfig):
            raise TypeError(f"faults must be a FaultConfig, got {faults!r}")
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {rng!r}")
        if faults.needs_rng and rng is None:
            raise ValueError("random faults need a seeded generator: pass rng=numpy.random.default_rng(seed)")
        self._log_limit = check_log_limit(log_limit, "SimBus")
        self.bitrate = bitrate
        self.bit_time_ns = _NS_PER_S // bitrate
        self.faults = faults
        self.log: list[Transmission] = []
        self.log_dropped = 0
        self._log_capacity = log_capacity(self._log_limit)
        self._log_from_ns = 0  # the end of the last entry deleted from the log: the log is whole from there on
        self._rng = rng
        self._now_ns = 0
        self._bus_free_ns = 0
        self._next_ticket = 0
        self._future: list[tuple[int, int, _Entry]] = []  # (ready_ns, ticket, entry): not yet contending
        self._ready: list[tuple[int, int, _Entry]] = []  # (arbitration key, ticket, entry): contending
        # (deliver_ns, ticket or -1, delivery, bits, stuff bits, production time): committed, not handed out.
        self._in_flight: deque[tuple[int, int, Delivery, int, int, int]] = deque()
        self._on_way: set[int] = set()  # the tickets of the frames in _future, _ready and _in_flight
        self._counters = _Counters()
        self._bus_off = [(w.sender, w.start_us * 1000, w.end_us * 1000) for w in faults.bus_off]
        self._draws_at_enqueue = faults.drop_probability > 0 or faults.delay_probability > 0
        self._scheduled_errors = deque(t * 1000 for t in faults.error_frames_at_us)
        self._next_random_error_ns: int | None = None
        if faults.error_frame_rate_hz > 0:
            self._next_random_error_ns = self._random_error_gap_ns()
        self._error_ns = self._next_error_ns()  # the next error event, None: none (_consume_error moves it on)

    # -- the scheduler's interface --------------------------------------------------------------------

    @property
    def now_us(self) -> int:
        """Time of the last :meth:`advance`, microseconds."""
        return self._now_ns // 1000

    @property
    def log_limit(self) -> int | None:
        """Entries :attr:`log` keeps at least (``None``: all), as given to the constructor."""
        return self._log_limit

    @property
    def log_from_us(self) -> int:
        """From this time on (microseconds) :attr:`log` holds every occupation of the bus.

        0 until entries have been deleted from it; then the end of the last one deleted, rounded up. The
        earliest ``start_us`` :meth:`load_profile` accepts.
        """
        return _ceil_us(self._log_from_ns)

    @property
    def next_ticket(self) -> int:
        """The ticket the next :meth:`enqueue` returns (tickets count up from 0)."""
        return self._next_ticket

    def enqueue(self, frame: CanFrame, sender: Sender, now_us: int) -> int:
        """Give the medium a frame produced at ``now_us``.

        Parameters
        ----------
        frame : CanFrame
            A classic CAN data or remote frame.
        sender : int or str
            Who sends it: a drive's node ID, or :data:`hil.scheduler.HOST`. It does not receive its own frame.
        now_us : int
            Production time, microseconds; not before the last :meth:`advance`.

        Returns
        -------
        int
            The frame's ticket; :meth:`oldest_ticket` tells when it has left the medium.

        Raises
        ------
        ValueError
            For an invalid frame (see :func:`frame_bit_sequence`) or a production time in the past.
        """
        produced_ns = operator.index(now_us) * 1000
        if produced_ns < self._now_ns:
            raise ValueError(f"frame produced at {now_us} us, before the medium's time {self.now_us} us")
        bits, stuff, key = _wire_figures(*_fields(frame))
        ticket = self._next_ticket
        self._next_ticket = ticket + 1
        counters = self._counters
        counters.enqueued += 1
        if self._bus_off and sender in self._offline(produced_ns):
            counters.bus_off_discarded += 1
            return ticket
        ready_ns = produced_ns
        if self._draws_at_enqueue and self._affected(frame.can_id):
            faults = self.faults
            rng = self._rng
            if faults.drop_probability > 0 and rng is not None and rng.random() < faults.drop_probability:
                counters.dropped += 1
                return ticket
            if faults.delay_probability > 0 and rng is not None and rng.random() < faults.delay_probability:
                counters.delayed += 1
                ready_ns += self._delay_us() * 1000
        entry = _Entry(ticket, frame, sender, produced_ns, bits, stuff, key)
        heapq.heappush(self._future, (ready_ns, ticket, entry))
        self._on_way.add(ticket)
        waiting = len(self._future) + len(self._ready)
        if waiting > counters.peak_queue:
            counters.peak_queue = waiting
        return ticket

    def advance(self, now_us: int) -> list[Delivery]:
        """Run the bus up to ``now_us`` and return the frames whose end of frame lies at or before it.

        Parameters
        ----------
        now_us : int
            Simulation time, microseconds; must not decrease.

        Returns
        -------
        list of Delivery
            In bus order, each frame stamped with its end-of-frame time (microseconds, rounded up):
            data and remote frames (``sender`` set) and error frames (``frame.error``, ``sender`` None).
            ``offline`` names the senders that are bus-off at that instant and must not receive it.

        Raises
        ------
        ValueError
            If ``now_us`` lies before the last advance.
        """
        now_ns = operator.index(now_us) * 1000
        if now_ns < self._now_ns:
            raise ValueError(f"now_us = {now_us} lies before the medium's time {self.now_us} us")
        self._now_ns = now_ns
        self._commit_until(now_ns)
        in_flight = self._in_flight
        if not in_flight or in_flight[0][0] > now_ns:
            return []
        out: list[Delivery] = []
        c = self._counters
        per_id, max_latency_ns = c.per_id, c.max_latency_ns
        on_way = self._on_way
        while in_flight and in_flight[0][0] <= now_ns:
            deliver_ns, ticket, delivery, bits, stuff, produced_ns = in_flight.popleft()
            out.append(delivery)
            frame = delivery.frame
            if frame.error:
                c.error_frames += 1
                continue
            on_way.remove(ticket)
            c.frames += 1
            c.bits += bits
            c.stuff_bits += stuff
            can_id = frame.can_id
            per_id[can_id] = per_id.get(can_id, 0) + 1
            latency = deliver_ns - produced_ns
            if latency > max_latency_ns.get(can_id, -1):
                max_latency_ns[can_id] = latency
        return out

    def oldest_ticket(self) -> int | None:
        """The smallest ticket of a frame still on its way (waiting, delayed or being sent); None: none."""
        return min(self._on_way) if self._on_way else None

    def idle_until_us(self) -> int | None:
        """The last time up to which :meth:`advance` delivers nothing, if no frame is enqueued meanwhile.

        Frames may be on their way: a frame being sent ends at its end-of-frame instant, a waiting or delayed
        one cannot end before it starts, which is not before the bus is free, and an error frame of the fault
        model not before its instant. Deciding arbitration earlier or later does not change what is
        delivered when (events are decided in time order either way).

        Returns
        -------
        int or None
            ``None`` if nothing is on its way and no error frame is ever due; else the last whole microsecond
            ``t`` at which ``advance(t)`` still delivers nothing (it may lie before the medium's time).
        """
        bounds = []
        if self._in_flight:
            bounds.append(self._in_flight[0][0])
        free_ns = self._bus_free_ns
        if self._ready:
            bounds.append(free_ns)
        if self._future:
            bounds.append(max(self._future[0][0], free_ns))  # the heap's first: the earliest ready time
        error_ns = self._error_ns
        if error_ns is not None:
            bounds.append(max(error_ns, free_ns))
        if not bounds:
            return None
        return (min(bounds) - 1) // 1000

    def pending(self) -> int:
        """Frames still on their way (waiting, delayed or being sent)."""
        return len(self._on_way)

    # -- figures --------------------------------------------------------------------------------------

    def frame_time_ns(self, frame: CanFrame) -> int:
        """Bus time of ``frame`` at this bitrate, intermission included, nanoseconds."""
        return frame_bits(frame) * self.bit_time_ns

    def stats(self) -> BusStats:
        """Bus-load statistics up to the last :meth:`advance`."""
        c = self._counters
        busy_ns = c.busy_ns - max(0, self._bus_free_ns - self._now_ns)  # the part of the bus time still ahead
        return BusStats(
            elapsed_us=self.now_us,
            busy_ns=busy_ns,
            frames=c.frames,
            bits=c.bits,
            stuff_bits=c.stuff_bits,
            per_id=dict(sorted(c.per_id.items())),
            max_latency_us={k: _ceil_us(v) for k, v in sorted(c.max_latency_ns.items())},
            peak_queue=c.peak_queue,
            enqueued=c.enqueued,
            dropped=c.dropped,
            delayed=c.delayed,
            corrupted=c.corrupted,
            retransmissions=c.retransmissions,
            abandoned=c.abandoned,
            error_frames=c.error_frames,
            bus_off_discarded=c.bus_off_discarded,
        )

    def load_profile(self, window_us: int, *, start_us: int = 0) -> list[float]:
        """Bus load in consecutive windows of ``window_us`` from ``start_us`` to the last advance (last partial).

        Computed from :attr:`log`, so it needs the log to reach back to ``start_us``: with a ``log_limit``, once
        entries have been deleted, windows may only start at :attr:`log_from_us` or later.

        Parameters
        ----------
        window_us : int
            Window length, microseconds (positive).
        start_us : int, default 0
            Start of the first window, microseconds, from :attr:`log_from_us` to the last advance.

        Returns
        -------
        list of float
            The busy fraction of each window, 0 to 1.

        Raises
        ------
        ValueError
            If ``window_us`` is not positive, ``start_us`` is negative or lies after the last advance, or it
            lies before :attr:`log_from_us` (the log no longer holds that time).
        """
        width_ns = operator.index(window_us) * 1000
        if width_ns <= 0:
            raise ValueError(f"window_us must be positive, got {window_us}")
        first_ns = operator.index(start_us) * 1000
        now_ns = self._now_ns
        if not 0 <= first_ns <= now_ns:
            raise ValueError(f"start_us = {start_us} lies outside 0 to the medium's time {self.now_us} us")
        if first_ns < self._log_from_ns:
            raise ValueError(
                f"the bus log holds the bus time from {self.log_from_us} us on only ({self.log_dropped} entries "
                f"deleted, log_limit={self._log_limit}): pass start_us >= {self.log_from_us}, or build the "
                f"SimBus with log_limit=None to keep the whole run; start_us = {start_us}"
            )
        count = -(-(now_ns - first_ns) // width_ns)
        busy = [0] * count
        for item in self.log:
            start, end = max(item.start_ns, first_ns), min(item.end_ns, now_ns)
            while start < end:
                index = (start - first_ns) // width_ns
                stop = min(end, first_ns + (index + 1) * width_ns)
                busy[index] += stop - start
                start = stop
        return [b / min(width_ns, now_ns - first_ns - k * width_ns) for k, b in enumerate(busy)]

    # -- internals ------------------------------------------------------------------------------------

    def _delay_us(self) -> int:
        faults = self.faults
        rng = self._rng
        assert rng is not None
        if faults.delay_distribution == "uniform":
            return int(rng.integers(faults.delay_min_us, faults.delay_max_us + 1))
        extra = round(float(rng.exponential(faults.delay_mean_us))) if faults.delay_mean_us > 0 else 0
        return min(faults.delay_min_us + extra, faults.delay_max_us)

    def _random_error_gap_ns(self) -> int:
        rng = self._rng
        assert rng is not None
        return max(1, round(float(rng.exponential(_NS_PER_S / self.faults.error_frame_rate_hz))))

    def _next_error_ns(self) -> int | None:
        scheduled = self._scheduled_errors[0] if self._scheduled_errors else None
        random = self._next_random_error_ns
        if scheduled is None:
            return random
        if random is None:
            return scheduled
        return min(scheduled, random)

    def _consume_error(self) -> None:
        scheduled = self._scheduled_errors[0] if self._scheduled_errors else None
        random = self._next_random_error_ns
        if scheduled is not None and (random is None or scheduled <= random):
            self._scheduled_errors.popleft()
        else:
            assert random is not None
            self._next_random_error_ns = random + self._random_error_gap_ns()
        self._error_ns = self._next_error_ns()

    def _offline(self, t_ns: int) -> frozenset[Sender]:
        if not self._bus_off:
            return _NOBODY
        return frozenset(sender for sender, start, end in self._bus_off if start <= t_ns < end)

    def _promote(self, t_ns: int) -> None:
        future, ready = self._future, self._ready
        while future and future[0][0] <= t_ns:
            _, ticket, entry = heapq.heappop(future)
            heapq.heappush(ready, (entry.key, ticket, entry))

    def _affected(self, can_id: int) -> bool:
        ids = self.faults.affected_ids
        return ids is None or can_id in ids

    def _commit_until(self, now_ns: int) -> None:
        """Decide every bus event that starts before ``now_ns``, in time order."""
        bt = self.bit_time_ns
        ready, future = self._ready, self._future
        counters = self._counters
        while True:
            idle_ns = self._bus_free_ns
            if future and future[0][0] <= idle_ns:
                self._promote(idle_ns)
            start: int | None
            if ready:
                start = idle_ns
            elif future:
                start = future[0][0]
            else:
                start = None
            error_ns = self._error_ns
            if error_ns is not None:
                error_ns = max(error_ns, idle_ns)
                if (start is None or error_ns < start) and error_ns < now_ns:
                    self._consume_error()
                    self._idle_error_frame(error_ns)
                    continue
            if start is None or start >= now_ns:
                return
            if future and future[0][0] <= start:
                self._promote(start)
            _, _, entry = heapq.heappop(ready)
            if self._bus_off and entry.sender in self._offline(start):
                counters.bus_off_discarded += 1
                self._on_way.remove(entry.ticket)
                continue
            last_error_bit = entry.bits - INTERMISSION_BITS - EOF_BITS  # SOF to ACK delimiter
            error_bit: int | None = None
            if error_ns is not None and start <= error_ns < start + last_error_bit * bt:
                self._consume_error()
                error_bit = (error_ns - start) // bt + 1
            elif (
                self.faults.corrupt_probability > 0
                and self._affected(entry.frame.can_id)
                and self._rng is not None
                and self._rng.random() < self.faults.corrupt_probability
            ):
                error_bit = int(self._rng.integers(1, last_error_bit + 1))
            if error_bit is None:
                self._deliver(entry, start)
            else:
                self._corrupt(entry, start, error_bit)

    def _deliver(self, entry: _Entry, start_ns: int) -> None:
        bt = self.bit_time_ns
        bits, frame, sender = entry.bits, entry.frame, entry.sender
        eof_ns = start_ns + (bits - INTERMISSION_BITS) * bt
        end_ns = start_ns + bits * bt
        offline = self._offline(eof_ns) if self._bus_off else _NOBODY
        delivery = Delivery(restamped(frame, _ceil_us(eof_ns)), sender, offline)
        self._in_flight.append((eof_ns, entry.ticket, delivery, bits, entry.stuff, entry.produced_ns))
        self._record(Transmission(start_ns, end_ns, frame, sender, "delivered"))
        self._bus_free_ns = end_ns
        self._counters.busy_ns += end_ns - start_ns

    def _corrupt(self, entry: _Entry, start_ns: int, error_bit: int) -> None:
        bt = self.bit_time_ns
        flag_end_ns = start_ns + (error_bit + ERROR_FLAG_BITS) * bt
        end_ns = start_ns + (error_bit + ERROR_FRAME_BITS) * bt
        self._signal_error(flag_end_ns)
        self._record(Transmission(start_ns, end_ns, entry.frame, entry.sender, "corrupted"))
        self._bus_free_ns = end_ns
        c = self._counters
        c.busy_ns += end_ns - start_ns
        c.corrupted += 1
        entry.attempts += 1
        if entry.attempts > self.faults.retransmission_limit:
            c.abandoned += 1
            self._on_way.remove(entry.ticket)
        else:
            c.retransmissions += 1
            heapq.heappush(self._ready, (entry.key, entry.ticket, entry))

    def _idle_error_frame(self, start_ns: int) -> None:
        bt = self.bit_time_ns
        end_ns = start_ns + ERROR_FRAME_BITS * bt
        frame = self._signal_error(start_ns + ERROR_FLAG_BITS * bt)
        self._record(Transmission(start_ns, end_ns, frame, None, "error"))
        self._bus_free_ns = end_ns
        self._counters.busy_ns += end_ns - start_ns

    def _record(self, transmission: Transmission) -> None:
        log = self.log
        log.append(transmission)
        if len(log) > self._log_capacity:
            assert self._log_limit is not None
            excess = len(log) - self._log_limit
            self._log_from_ns = log[excess - 1].end_ns
            del log[:excess]
            self.log_dropped += excess

    def _signal_error(self, at_ns: int) -> CanFrame:
        frame = CanFrame(0, error=True, timestamp_us=_ceil_us(at_ns))
        self._in_flight.append((at_ns, -1, Delivery(frame, None, self._offline(at_ns)), 0, 0, at_ns))
        return frame
