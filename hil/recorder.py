"""CAN traces of a run in python-can's log formats, stamped in simulated time.

A :class:`TraceRecorder` collects every frame that crosses the bus (from the drives and
from the host) in the order they were put on it. :meth:`TraceRecorder.write` saves them
through python-can's writers, chosen by suffix: ``.log`` (candump -l format), ``.asc``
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
"""

from __future__ import annotations

import io
import os
import re
import tempfile
from collections.abc import Callable, Iterable
from datetime import datetime, timedelta
from pathlib import Path
from types import TracebackType

import can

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
        """Write the trace; the format follows the file suffix (python-can's ``can.Logger``)."""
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
    """The ASC header date of simulation instant ``first_us`` (simulation time 0 is the Unix epoch, local time)."""
    stamp = datetime.fromtimestamp(0) + timedelta(microseconds=first_us)
    return can.ASCWriter._format_header_datetime(can.ASCWriter, stamp)  # type: ignore[arg-type]  # uses only the class format


class _LineWriter(io.TextIOBase):
    """A text sink for python-can's writers that hands each complete line to the OS in one ``os.write``.

    ``rewrite`` may replace a complete line before it is written (the ASC header dates).
    """

    def __init__(self, fd: int, rewrite: Callable[[str], str] | None = None) -> None:
        super().__init__()
        self._fd = fd
        self._pending = ""
        self._rewrite = rewrite
        self._written = 0

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        self._pending += text
        cut = self._pending.rfind("\n")
        if cut >= 0:
            complete, self._pending = self._pending[: cut + 1], self._pending[cut + 1 :]
            if self._rewrite is not None:
                complete = "".join(self._rewrite(line) for line in complete.splitlines(keepends=True))
            data = complete.encode("utf-8")
            _write_all(self._fd, data)
            self._written += len(data)
        return len(text)

    def tell(self) -> int:
        return self._written + len(self._pending.encode("utf-8"))

    def flush(self) -> None:
        pass  # nothing is buffered but an incomplete line, which must not reach the file

    def close(self) -> None:
        if not self.closed:
            if self._pending:
                self.write("\n")  # python-can always ends its lines; this is only a safety net
            try:
                os.fsync(self._fd)
            finally:
                os.close(self._fd)
        super().close()


class TraceStream:
    """A ``.log`` or ``.asc`` trace written frame by frame (see the module docstring).

    The file is created (truncated) at construction. A ``.log`` line is formatted by :meth:`_log_line` and
    written with one ``os.write``. An ``.asc`` trace goes through python-can's ``ASCWriter``, made at the first
    frame so that its header carries that frame's simulation time, as :func:`write_trace` writes it. A stream
    of the frames ``write_trace`` is given produces the same bytes, once closed.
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
        self._writer: can.io.generic.MessageWriter | None = None
        # .log: the file stays in _fd until close; the channel as candump lines name it; the first line's time
        # in seconds (python-can's, see _log_line); "<channel> <identifier>#" by identifier (see _log_head).
        self._log = suffix == ".log"
        self._log_channel = _candump_channel(channel) if self._log else ""
        self._log_first_s: float | None = None
        self._log_heads: dict[int, str] = {}
        self.count = 0

    def write(self, frame: CanFrame) -> None:
        """Write one frame (its line is on disk when this returns).

        Raises
        ------
        ValueError
            If the stream is closed, or the frame is not a valid classic CAN frame (python-can's check, as
            :func:`~hil.bus.adapter.to_message` makes it); nothing is written then.
        """
        if self._log:
            fd = self._fd
            if fd is None:
                raise ValueError(f"trace stream {self.path} is closed")
            line = self._log_line(frame)
            written = os.write(fd, line)
            if written < len(line):
                _write_rest(fd, line, written)
            self.count += 1
            return
        if self._writer is None:
            if self._fd is None:
                raise ValueError(f"trace stream {self.path} is closed")
            self._writer = self._make_writer(frame.timestamp_us)
        message = to_message(frame)
        message.channel = self.channel
        self._writer.on_message_received(message)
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
        us = frame.timestamp_us
        data = frame.data
        can_id = frame.can_id
        if (
            type(us) is int
            and 0 <= us < _EXACT_DECIMAL_US
            and type(data) is bytes
            and len(data) <= 8
            and frame.dlc is None
            and not frame.rtr
            and not frame.error
            and type(can_id) is int
        ):
            # Only valid identifiers have a head, so that finding one is python-can's identifier check.
            head = self._log_heads.get(can_id | _EXTENDED_KEY if frame.extended else can_id)
            if head is None:
                head = self._log_head(can_id, bool(frame.extended))
            first = self._log_first_s
            if head is not None and first is not None and us * 1e-6 >= first:
                digits = str(us) if us >= 1_000_000 else str(us).zfill(7)  # at least one digit before the point
                return f"({digits[:-6]}.{digits[-6:]}) {head}{data.hex().upper()} R\n".encode()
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

    def _make_writer(self, first_us: int) -> can.io.generic.MessageWriter:
        assert self._fd is not None and not self._log
        fd, self._fd = self._fd, None
        stamp = _header_stamp(first_us)

        def deterministic_dates(line: str) -> str:
            if line.startswith("date "):
                return f"date {stamp}\n"
            if line.startswith("Begin Triggerblock "):
                return f"Begin Triggerblock {stamp}\n"
            return line

        return can.ASCWriter(_LineWriter(fd, deterministic_dates))

    def close(self) -> None:
        """Write the format's footer (ASC), fsync and close (idempotent)."""
        if self._log:
            if self._fd is not None:
                fd, self._fd = self._fd, None
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            return
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.stop()
        elif self._fd is not None:
            fd, self._fd = self._fd, None
            # no frame came: the header python-can writes, with no trigger block
            stamp = _header_stamp(0)
            can.ASCWriter(_LineWriter(fd, lambda line: f"date {stamp}\n" if line.startswith("date ") else line)).stop()


def _temporary_beside(target: Path) -> Path:
    """A fresh temporary file in ``target``'s folder whose name ends with the suffix python-can picks by."""
    suffix = "".join(target.suffixes[-2:]) if target.suffix.lower() == ".gz" else target.suffix
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{suffix}", dir=target.parent)
    os.close(fd)
    return Path(name)


def write_trace(frames: Iterable[CanFrame], path: str | os.PathLike[str], *, channel: str = "sim") -> Path:
    """Write frames to ``path`` with the python-can writer its suffix selects, atomically.

    The trace goes to a temporary file beside ``path``, which is fsynced and renamed over ``path`` when
    complete: a crash at any moment leaves the old file (or none) or the new one whole.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_beside(target)
    try:
        first_us: int | None = None
        with can.Logger(str(tmp)) as writer:
            for frame in frames:
                if first_us is None:
                    first_us = frame.timestamp_us
                message = to_message(frame)
                message.channel = channel
                writer.on_message_received(message)
        if target.suffix.lower() == ".asc":
            _make_asc_header_deterministic(tmp, first_us or 0)
        with open(tmp, "rb") as written:
            os.fsync(written.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a trace is an ordinary file
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def _make_asc_header_deterministic(path: Path, first_us: int) -> None:
    """Replace the wall-clock dates python-can's ASC writer puts in the header.

    The writer stamps ``date`` with the wall-clock time of writing. Both header dates become
    the simulation instant of the first frame (simulation time 0 is the Unix epoch), in the
    local time zone as python-can's reader expects, so that two runs give identical files
    and the file reads back to simulation time.
    """
    formatted = _header_stamp(first_us)
    text = path.read_text(encoding="utf-8")
    text = re.sub(r"^date .*$", f"date {formatted}", text, count=1, flags=re.M)
    text = re.sub(r"^Begin Triggerblock .*$", f"Begin Triggerblock {formatted}", text, count=1, flags=re.M)
    path.write_text(text, encoding="utf-8")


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
