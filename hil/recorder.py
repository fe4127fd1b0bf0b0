"""CAN traces of a run, written with python-can's own log writers and stamped in simulated time.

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
  it is complete. A process killed at any moment (SIGKILL included) leaves every frame recorded
  before the last completed write on disk, in a file python-can reads. The file lacks only the
  ASC footer (``End TriggerBlock``, which python-can's reader does not need), and at worst its
  final line is cut short if the kill lands inside a write that the kernel splits (a line that
  straddles a page): :func:`read_trace` drops a final line without its newline, which
  python-can's readers would otherwise misread (a candump line cut in its data parses as a
  shorter frame). Streaming protects against the process dying, not against power loss: lines
  are not fsynced one by one (:meth:`TraceStream.close` fsyncs the whole file).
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
            view = memoryview(data)
            while view:  # os.write may write less than asked (signals, full disk): finish the lines
                n = os.write(self._fd, view)
                view = view[n:]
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
    """A ``.log`` or ``.asc`` trace written frame by frame with python-can's writer (see the module docstring).

    The file is created (truncated) at construction; python-can's writer is made at the first frame, so that
    an ASC header carries that frame's simulation time, as :func:`write_trace` writes it. A stream of the
    frames ``write_trace`` is given produces the same bytes, once closed.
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
        self.count = 0

    def write(self, frame: CanFrame) -> None:
        """Write one frame (its line is on disk when this returns)."""
        if self._writer is None:
            if self._fd is None:
                raise ValueError(f"trace stream {self.path} is closed")
            self._writer = self._make_writer(frame.timestamp_us)
        message = to_message(frame)
        message.channel = self.channel
        self._writer.on_message_received(message)
        self.count += 1

    def _make_writer(self, first_us: int) -> can.io.generic.MessageWriter:
        assert self._fd is not None
        fd, self._fd = self._fd, None
        if self._suffix == ".log":
            return can.CanutilsLogWriter(_LineWriter(fd))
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
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.stop()
        elif self._fd is not None:
            fd, self._fd = self._fd, None
            if self._suffix == ".asc":  # no frame came: the header python-can writes, with no trigger block
                stamp = _header_stamp(0)
                can.ASCWriter(_LineWriter(fd, lambda line: f"date {stamp}\n" if line.startswith("date ") else line)).stop()
            else:
                os.close(fd)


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
