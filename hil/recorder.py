"""CAN traces of a run in python-can's log formats, stamped in simulated time.

A :class:`TraceRecorder` collects every frame that crosses the bus (from the drives and
from the host) in the order they were put on it. :meth:`TraceRecorder.write` saves them
in python-can's formats, chosen by suffix: ``.log`` (candump -l format), ``.asc``
(Vector ASC), ``.csv``, ``.blf``, ``.trc``; the files replay with ``python -m can.player``
and parse back with ``can.LogReader``. The recorder is a passive listener on the bus, so
every frame is written as received (Rx), whoever sent it.

Nothing lost (docs/robustness.md):

- :func:`write_trace` (and so :meth:`TraceRecorder.write`) writes a temporary file beside the
  target and renames it over the target at the end: a process killed while writing leaves the
  previous file (or none), never half of the new one.
- A recorder built with ``stream_to=PATH`` (``.log`` or ``.asc``) also writes every frame to
  ``PATH`` as it is recorded, each line handed to the operating system in one write as soon as
  it is complete (and the rest at once after a short write), nothing held back from one frame to
  the next. A process killed at any moment (SIGKILL included) leaves every frame recorded before
  the last completed write on disk, in a file python-can reads. The file lacks only the ASC
  footer (``End TriggerBlock``, which python-can's reader does not need), and at worst its
  final line is cut short if the kill lands inside a write that the kernel splits (a line that
  straddles a page): :func:`read_trace` drops a final line without its newline, which
  python-can's readers would otherwise misread (a candump line cut in its data parses as a
  shorter frame). Streaming protects against the process dying, not against power loss: lines
  are not fsynced one by one (:meth:`TraceStream.close` fsyncs the whole file).

A streamed ``.log`` line is formatted here (:meth:`TraceStream._log_line`) rather than by python-can's
``CanutilsLogWriter``: the way through a ``can.Message``, that writer and a text sink cost about three times as
much per frame, which came to a tenth of a long lockstep run. The bytes are that writer's
(``tests/unit/hil/test_recorder_fast_lines.py`` compares them on a random corpus), so a streamed and a written
trace of the same frames stay identical.

An ``.asc`` trace, streamed or written by :func:`write_trace`, is formatted here too (:class:`_AscLines`), for
the same reason: python-can's ``ASCWriter`` and the message per frame took about 4 s of the 48 s main job. The
bytes are that writer's with the deterministic header dates (``tests/unit/hil/test_recorder_fast_asc.py``
compares them on random corpora). The other suffixes of :func:`write_trace` still go through python-can's
writers.
"""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Iterable, Iterator
from datetime import datetime, timedelta
from itertools import islice
from pathlib import Path
from types import TracebackType

import can
from can.util import channel2int

from epos.frames import CanFrame

from .bus.adapter import to_message

#: Suffixes a recorder can stream to (text formats whose lines stand alone).
STREAM_SUFFIXES = (".log", ".asc")

#: The identifier python-can's ``CanutilsLogWriter`` writes for every error frame (SocketCAN's ``CAN_ERR_FLAG``
#: with the bus-error class ``CAN_ERR_BUSERROR``), whatever the frame's own identifier.
_CANDUMP_ERROR_ID = f"{0x20000000 | 0x00000080:08X}"

#: The channel python-can's ``CanutilsLogWriter`` writes for a message without one (its default).
_CANDUMP_DEFAULT_CHANNEL = "vcan0"

#: Below this many microseconds (10**9 s), python-can's time, ``f"{us * 1e-6:f}"``, is the exact decimal
#: ``us / 10**6``: the float product is within ``2**-52`` relative (under 2.3e-7 s here) of the true value,
#: which lies on the 6-decimal grid, so rounding to 6 decimals comes back to it. The digits of ``us`` are
#: several times cheaper to format than the float.
_EXACT_DECIMAL_US = 10**15

#: Added to an extended identifier to key the candump line heads apart from the standard ones.
_EXTENDED_KEY = 0x40000000

#: Line heads a stream keeps (every standard identifier fits; extended ones past that are formatted each time).
_MAX_LOG_HEADS = 4096

#: The ASC header lines python-can's ``ASCWriter`` writes after the ``date`` line.
_ASC_BASE = "base hex  timestamps absolute\ninternal events logged\n"

#: The event python-can's ``ASCWriter`` writes first in the trigger block, at the first message's time.
_ASC_START = " 0.000000 Start of measurement\n"

#: The ASC footer, written at the end (:meth:`TraceStream.close`).
_ASC_FOOTER = "End TriggerBlock\n"

#: Frames :func:`write_trace` formats into one string before handing it to the file (bounded memory, few calls).
_ASC_BATCH = 4096


class TraceRecorder:
    """Frames in bus order; call the instance with a frame to record it (a tap).

    Parameters
    ----------
    channel : str
        Channel name written with every frame.
    stream_to : path-like, optional
        Also write each frame to this ``.log`` or ``.asc`` file as it is recorded (see the module
        docstring); call :meth:`close` (or use the recorder as a context manager) at the end.
    keep_frames : bool
        Keep the frames in :attr:`frames` (default). A long streamed run may switch this off.

    Raises
    ------
    ValueError
        If ``stream_to`` has a suffix other than ``.log`` or ``.asc``.
    OSError
        If ``stream_to`` cannot be created.
    """

    def __init__(
        self,
        channel: str = "sim",
        *,
        stream_to: str | os.PathLike[str] | None = None,
        keep_frames: bool = True,
    ) -> None:
        self.channel = channel
        self.frames: list[CanFrame] = []
        self.keep_frames = keep_frames
        self.stream: TraceStream | None = None if stream_to is None else TraceStream(stream_to, channel=channel)

    def __call__(self, frame: CanFrame) -> None:
        if self.keep_frames:
            self.frames.append(frame)
        if self.stream is not None:
            self.stream.write(frame)

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write the trace; the format follows the file suffix (see :func:`write_trace`)."""
        return write_trace(self.frames, path, channel=self.channel)

    def close(self) -> None:
        """Finish the streamed file, if any (idempotent)."""
        if self.stream is not None:
            self.stream.close()

    def __enter__(self) -> TraceRecorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _write_all(fd: int, data: bytes) -> None:
    """Hand ``data`` to the operating system in one ``os.write``, looping only if the kernel takes less.

    ``os.write`` may write less than asked (a signal, a full disk); the rest follows at once, so that a line
    is never left half written while the process goes on.
    """
    n = os.write(fd, data)
    if n < len(data):
        _write_rest(fd, data, n)


def _write_rest(fd: int, data: bytes, written: int) -> None:
    """Write ``data`` after its first ``written`` bytes, which one ``os.write`` already took."""
    view = memoryview(data)[written:]
    while view:
        view = view[os.write(fd, view) :]


def _plain_data_frame(frame: CanFrame) -> bool:
    """Whether the line formatters may take ``frame`` from its fields: a data frame with plain field types, its
    own length as DLC, and a time in integer microseconds below :data:`_EXACT_DECIMAL_US` (the rest goes through
    python-can's message, which checks it)."""
    us = frame.timestamp_us
    data = frame.data
    return (
        type(us) is int
        and 0 <= us < _EXACT_DECIMAL_US
        and type(data) is bytes
        and len(data) <= 8
        and frame.dlc is None
        and not frame.rtr
        and not frame.error
        and type(frame.can_id) is int
    )


def _seconds(us: int) -> str:
    """``us`` microseconds (0 or more) as seconds with 6 decimals, from its digits (:data:`_EXACT_DECIMAL_US`)."""
    digits = str(us) if us >= 1_000_000 else str(us).zfill(7)  # at least one digit before the point
    return f"{digits[:-6]}.{digits[-6:]}"


def _candump_channel(channel: object) -> str:
    """The channel name python-can's ``CanutilsLogWriter`` writes for messages whose channel is ``channel``.

    A number (an ``int`` or a string of digits) becomes ``can<number>``, as candump names interfaces; no channel
    is the writer's default.
    """
    if channel is None:
        channel = _CANDUMP_DEFAULT_CHANNEL
    if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
        return f"can{channel}"
    return f"{channel}"


def _header_stamp(first_us: int) -> str:
    """The ASC header date of simulation instant ``first_us`` (simulation time 0 is the Unix epoch, local time).

    Both header dates (``date`` and ``Begin Triggerblock``) are this stamp of the first frame's time (of 0 with no
    frame), not the wall-clock time of writing that python-can's writer puts in ``date``: two runs give
    identical files, and the file reads back to simulation time, python-can's reader taking the local time zone.
    The format is python-can's (``ASCWriter._format_header_datetime``).
    """
    stamp = datetime.fromtimestamp(0) + timedelta(microseconds=first_us)
    return can.ASCWriter._format_header_datetime(can.ASCWriter, stamp)  # type: ignore[arg-type]  # uses only the class format


class _AscLines:
    """The text python-can's ``ASCWriter`` writes for a sequence of frames, with the deterministic header dates.

    That is, for the messages :func:`~hil.bus.adapter.to_message` makes of the frames, on this channel, the
    header dates being :func:`_header_stamp` of the first frame's time (of 0 with no frame): call :meth:`first`
    with the first frame, :meth:`line` with each next one, and end with :data:`_ASC_FOOTER` (or :meth:`empty`
    when there was no frame). The header is ``date <stamp>``, ``base hex  timestamps absolute`` and ``internal
    events logged``; the first frame opens the trigger block, ``Begin Triggerblock <stamp>`` and the event
    `` 0.000000 Start of measurement``, which ``End TriggerBlock`` closes (a trace of no frame has none). Each
    frame becomes the line ``<seconds> <channel>  <body>\\n``:

    - ``<seconds>`` with 6 decimals and a space before them (the format ``' 9.6f'``): the time since the first frame,
      or the frame's own time if it is earlier than the first (python-can counts only later ones from it);
    - ``<channel>`` python-can's ASC channel number: the number that ends the channel name, plus one (interfaces
      count from 0, ASC channels from 1), or 1 for a name that ends in none (``"sim"``);
    - ``<body>`` ``ErrorFrame`` for an error frame; else the identifier in upper-case hex (``x`` after it when
      extended) left-aligned in 15 columns, ``Rx`` in 4 (python-can's messages are received ones), then
      ``d <dlc> <data>`` for a data frame (the bytes in upper-case hex, a space apart) or ``r <dlc> `` for a
      remote frame, the DLC in hex; a frame without data still has the space after its DLC.
    """

    def __init__(self, channel: object) -> None:
        number = channel2int(channel)  # type: ignore[arg-type]  # python-can's own reading of a channel name
        self._channel = 1 if number is None else number + 1
        # python-can's time base, the first message's time in float seconds; the same in microseconds when the
        # data frames after it may be timed here (see line); "<channel>  <identifier> Rx   d " by identifier.
        self._started_s = 0.0
        self._started_us: int | None = None
        self._heads: dict[int, str] = {}

    def empty(self) -> str:
        """The whole trace of no frame: the header (dated at simulation time 0) and the footer, no trigger block."""
        return f"date {_header_stamp(0)}\n{_ASC_BASE}{_ASC_FOOTER}"

    def first(self, frame: CanFrame) -> str:
        """The header dated at ``frame``'s time, the start of the trigger block and ``frame``'s line.

        The time base is set only once the frame passed python-can's check, so that a refused first frame
        leaves the next one first.

        Raises
        ------
        ValueError
            If the frame is not a valid classic CAN frame (python-can's check).
        """
        message = to_message(frame)
        stamp = _header_stamp(frame.timestamp_us)
        body = self._body_of_message(message)  # python-can's first message is at 0 in its own time base
        self._started_s = message.timestamp
        us = frame.timestamp_us
        self._started_us = us if type(us) is int and 0 <= us < _EXACT_DECIMAL_US else None
        return f"date {stamp}\n{_ASC_BASE}Begin Triggerblock {stamp}\n{_ASC_START} 0.000000 {body}\n"

    def line(self, frame: CanFrame) -> str:
        """The line of ``frame``, after the first (:meth:`first`).

        A plain data frame (the whole of a lockstep run's traffic) is checked and formatted from its fields
        here, its time from the integer microseconds: python-can's float time, ``us * 1e-6 - first * 1e-6``
        (four roundings, each within ``2**-53`` relative of at most 10**9 s, so within 4.5e-7 s of the exact
        decimal on the 6-decimal grid), printed with 6 decimals, is that exact decimal; its test
        ``us * 1e-6 >= first * 1e-6`` is ``us >= first`` (distinct integers times the same float stay apart).
        Any other frame goes through the python-can message (:meth:`_body_of_message`).

        Raises
        ------
        ValueError
            If the frame is not a valid classic CAN frame (python-can's check).
        """
        started = self._started_us
        if started is not None and _plain_data_frame(frame):
            us = frame.timestamp_us
            data = frame.data
            can_id = frame.can_id
            # Only valid identifiers have a head, so that finding one is python-can's identifier check.
            head = self._heads.get(can_id | _EXTENDED_KEY if frame.extended else can_id)
            if head is None:
                head = self._head(can_id, bool(frame.extended))
            if head is not None:
                seconds = _seconds(us - started if us >= started else us)
                return f" {seconds} {head}{len(data)} {data.hex(' ').upper()}\n"
        message = to_message(frame)
        seconds = message.timestamp
        if seconds >= self._started_s:
            seconds -= self._started_s
        return f"{seconds: 9.6f} {self._body_of_message(message)}\n"

    def _head(self, can_id: int, extended: bool) -> str | None:
        """``"<channel>  <identifier> Rx   d "`` of a data frame's line, kept for the next ones.

        ``None`` for an identifier python-can refuses (negative, or of more than 11 or 29 bits).
        """
        if not 0 <= can_id < (0x20000000 if extended else 0x800):
            return None
        ident = f"{can_id:X}x" if extended else f"{can_id:X}"
        head = f"{self._channel}  {ident:<15} Rx   d "
        if len(self._heads) < _MAX_LOG_HEADS:
            self._heads[can_id | _EXTENDED_KEY if extended else can_id] = head
        return head

    def _body_of_message(self, message: can.Message) -> str:
        """The line of ``message`` after its time and the space that follows it, without the newline.

        From the checked message, whose fields python-can normalised (a remote frame's data dropped, its DLC the
        frame's, the data as a ``bytearray``).
        """
        if message.is_error_frame:
            return f"{self._channel}  ErrorFrame"
        ident = f"{message.arbitration_id:X}x" if message.is_extended_id else f"{message.arbitration_id:X}"
        if message.is_remote_frame:
            return f"{self._channel}  {ident:<15} Rx   r {message.dlc:x} "
        return f"{self._channel}  {ident:<15} Rx   d {message.dlc:x} {message.data.hex(' ').upper()}"


class TraceStream:
    """A ``.log`` or ``.asc`` trace written frame by frame (see the module docstring).

    The file is created (truncated) at construction. Each frame's line is formatted here, a ``.log`` one by
    :meth:`_log_line`, an ``.asc`` one by :class:`_AscLines`, and written with one ``os.write``. The ASC header is
    written with the first frame, in the same write, so that it carries that frame's simulation time as
    :func:`write_trace` writes it; the footer at :meth:`close`. A stream of the frames ``write_trace`` is given
    produces the same bytes, once closed.
    """

    def __init__(self, path: str | os.PathLike[str], *, channel: str = "sim") -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in STREAM_SUFFIXES:
            raise ValueError(f"cannot stream a trace to {self.path}: the suffix must be one of {', '.join(STREAM_SUFFIXES)}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.channel = channel
        self._suffix = suffix
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        # .log: the channel as candump lines name it; the first line's time in seconds (python-can's, see
        # _log_line); "<channel> <identifier>#" by identifier (see _log_head).
        self._log = suffix == ".log"
        self._log_channel = _candump_channel(channel) if self._log else ""
        self._log_first_s: float | None = None
        self._log_heads: dict[int, str] = {}
        # .asc: the lines, and whether the header is written (with the first frame accepted).
        self._asc = _AscLines(channel)
        self._asc_begun = False
        self.count = 0

    def write(self, frame: CanFrame) -> None:
        """Write one frame (its line is on disk when this returns).

        Raises
        ------
        ValueError
            If the stream is closed, or the frame is not a valid classic CAN frame (python-can's check, as
            :func:`~hil.bus.adapter.to_message` makes it); nothing is written then.
        """
        fd = self._fd
        if fd is None:
            raise ValueError(f"trace stream {self.path} is closed")
        if self._log:
            line = self._log_line(frame)
        elif self._asc_begun:
            line = self._asc.line(frame).encode()
        else:
            line = self._asc.first(frame).encode()
        written = os.write(fd, line)
        if written < len(line):
            _write_rest(fd, line, written)
        self._asc_begun = True
        self.count += 1

    def _log_line(self, frame: CanFrame) -> bytes:
        """The candump -l line of ``frame``: the bytes python-can's ``CanutilsLogWriter`` writes for it.

        That is, for the message :func:`~hil.bus.adapter.to_message` makes of ``frame``, with this stream's
        channel: ``(<seconds, 6 decimals>) <channel> <id>#<data or R><direction>\\n``, the identifier in 3 hex
        digits (8 when extended, and ``200000A0`` for any error frame), the data in upper-case hex, and the
        direction `` R`` (python-can's messages are received ones) except on an error frame, which has none.
        A time earlier than the first line's is written as the first line's, as python-can does.

        A plain data frame (the whole of a lockstep run's traffic), after the first line and at no earlier
        time than it, is checked and formatted from its fields here. Any other frame goes through
        :meth:`_log_line_of_message`.

        Raises
        ------
        ValueError
            If the frame is not a valid classic CAN frame (python-can's check).
        """
        if _plain_data_frame(frame):
            us = frame.timestamp_us
            can_id = frame.can_id
            # Only valid identifiers have a head, so that finding one is python-can's identifier check.
            head = self._log_heads.get(can_id | _EXTENDED_KEY if frame.extended else can_id)
            if head is None:
                head = self._log_head(can_id, bool(frame.extended))
            first = self._log_first_s
            if head is not None and first is not None and us * 1e-6 >= first:
                return f"({_seconds(us)}) {head}{frame.data.hex().upper()} R\n".encode()
        return self._log_line_of_message(frame)

    def _log_head(self, can_id: int, extended: bool) -> str | None:
        """``"<channel> <identifier>#"`` of a data frame's line, kept for the next ones.

        ``None`` for an identifier python-can refuses (negative, or of more than 11 or 29 bits).
        """
        if not 0 <= can_id < (0x20000000 if extended else 0x800):
            return None
        head = f"{self._log_channel} {can_id:08X}#" if extended else f"{self._log_channel} {can_id:03X}#"
        if len(self._log_heads) < _MAX_LOG_HEADS:
            self._log_heads[can_id | _EXTENDED_KEY if extended else can_id] = head
        return head

    def _log_line_of_message(self, frame: CanFrame) -> bytes:
        """:meth:`_log_line` for any frame, from the python-can message of ``frame``.

        ``to_message`` makes python-can's check (``ValueError`` for an invalid frame) and its normalisation of
        the fields (a remote frame's data dropped, the data as a ``bytearray``); the time is python-can's float,
        rounded to 6 decimals as its writer does.
        """
        message = to_message(frame)
        seconds = message.timestamp
        if message.is_error_frame:
            ident, body = _CANDUMP_ERROR_ID, f"{message.data.hex().upper()}\n"
        else:
            ident = f"{message.arbitration_id:08X}" if message.is_extended_id else f"{message.arbitration_id:03X}"
            body = "R R\n" if message.is_remote_frame else f"{message.data.hex().upper()} R\n"
        # python-can keeps the first message's time (0 if it has none) and writes it for any earlier one.
        first = self._log_first_s
        if first is None:
            self._log_first_s = seconds or 0.0
        elif seconds < first:
            seconds = first
        return f"({seconds:f}) {self._log_channel} {ident}#{body}".encode()

    def close(self) -> None:
        """Write the format's footer (ASC), fsync and close (idempotent)."""
        fd = self._fd
        if fd is None:
            return
        self._fd = None
        try:
            if not self._log:
                # with no frame, python-can's whole trace of none: the header (no trigger block) and the footer
                _write_all(fd, (_ASC_FOOTER if self._asc_begun else self._asc.empty()).encode())
        finally:
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def _temporary_beside(target: Path) -> Path:
    """A fresh temporary file in ``target``'s folder whose name ends with the suffix python-can picks by."""
    suffix = "".join(target.suffixes[-2:]) if target.suffix.lower() == ".gz" else target.suffix
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{suffix}", dir=target.parent)
    os.close(fd)
    return Path(name)


def write_trace(frames: Iterable[CanFrame], path: str | os.PathLike[str], *, channel: str = "sim") -> Path:
    """Write frames to ``path`` in the format its suffix selects, atomically.

    An ``.asc`` trace is formatted here (:func:`_write_asc`: python-can's ``ASCWriter`` bytes, with the header
    dated in simulation time), and so is a ``.log`` (:func:`_write_log`: python-can's ``CanutilsLogWriter``
    bytes, the lines a :class:`TraceStream` writes); any other suffix goes through the python-can writer
    ``can.Logger`` selects.
    The trace goes to a temporary file beside ``path``, which is fsynced and renamed over ``path`` when
    complete: a crash at any moment leaves the old file (or none) or the new one whole.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_beside(target)
    try:
        suffix = target.suffix.lower()
        if suffix == ".asc":
            _write_asc(frames, tmp, channel)
        elif suffix == ".log":
            _write_log(frames, tmp, channel)
        else:
            with can.Logger(str(tmp)) as writer:
                for frame in frames:
                    message = to_message(frame)
                    message.channel = channel
                    writer.on_message_received(message)
        with open(tmp, "rb") as written:
            os.fsync(written.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a trace is an ordinary file
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def _write_log(frames: Iterable[CanFrame], path: Path, channel: str) -> None:
    """Write the candump -l trace of ``frames`` on ``channel`` to ``path``: :meth:`TraceStream._log_line`'s lines,
    joined a batch at a time (few large writes, bounded memory), so that a streamed and a written trace of the same
    frames are the same bytes by construction."""
    stream = TraceStream(path, channel=channel)
    try:
        fd = stream._fd
        assert fd is not None
        line = stream._log_line
        remaining: Iterator[CanFrame] = iter(frames)
        # A line is never empty, so an empty batch is the end of the frames.
        while batch := b"".join(map(line, islice(remaining, _ASC_BATCH))):
            _write_all(fd, batch)
    finally:
        stream.close()


def _write_asc(frames: Iterable[CanFrame], path: Path, channel: str) -> None:
    """Write the ASC trace of ``frames`` on ``channel`` to ``path`` (see :class:`_AscLines`).

    The lines are joined a batch at a time, so that the file takes few large writes and memory stays bounded.
    The file is text in UTF-8 with the platform's newlines, as python-can's file was once its dates were
    rewritten (the way this function replaces).
    """
    lines = _AscLines(channel)
    remaining: Iterator[CanFrame] = iter(frames)
    with open(path, "w", encoding="utf-8") as out:
        for first in remaining:
            out.write(lines.first(first))
            break
        else:
            out.write(lines.empty())
            return
        line = lines.line
        # A line is never empty, so an empty batch is the end of the frames.
        while batch := "".join(map(line, islice(remaining, _ASC_BATCH))):
            out.write(batch)
        out.write(_ASC_FOOTER)


def read_trace(path: str | os.PathLike[str]) -> list[can.Message]:
    """Read a trace back with python-can's ``LogReader``.

    For the streamed text formats (``.log``, ``.asc``) a final line without its newline, which only a
    process killed in the middle of a write leaves, is dropped before python-can parses the file.
    """
    target = Path(path)
    if target.suffix.lower() in STREAM_SUFFIXES:
        text = target.read_text(encoding="utf-8", errors="replace")
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
        reader_class = can.CanutilsLogReader if target.suffix.lower() == ".log" else can.ASCReader
        return list(reader_class(io.StringIO(text)))
    return list(can.LogReader(str(target)))
