"""A streamed ``.log`` trace is python-can's ``CanutilsLogWriter`` output byte for byte, each line in one write.

``TraceStream`` formats candump lines itself (``hil.recorder``'s module docstring says why), and so does
:func:`write_trace` for a ``.log``; the reference is python-can's ``can.Logger`` writing the same frames
(``_python_cans``). The corpus is seeded: every kind of frame
python-can accepts, times from 0 up to far beyond a run's length (those whose float seconds are close to a
rounding edge included), times earlier than the first frame's (python-can writes the first frame's), and
several channel names.
"""

from __future__ import annotations

import os
import random
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from epos.frames import CanFrame
from hil import recorder
from hil.bus.adapter import to_message
from hil.recorder import TraceStream, write_trace

def _python_cans(frames: list[CanFrame], path: Path, channel: str = "sim") -> bytes:
    """The trace python-can's own writer (``can.Logger`` by suffix: ``CanutilsLogWriter``) makes of ``frames``."""
    with can.Logger(str(path)) as writer:
        for frame in frames:
            message = to_message(frame)
            message.channel = channel
            writer.on_message_received(message)
    return path.read_bytes()


#: Times (us) whose float seconds are tricky to print with 6 decimals, and the edges of the formatter's cases.
TRICKY_US = [
    0,
    1,
    9,
    10,
    999_999,
    1_000_000,
    1_000_001,
    123_456_789,
    999_999_999,
    10**12 - 1,
    10**12,
    10**12 + 1,
    recorder._EXACT_DECIMAL_US - 1,
    recorder._EXACT_DECIMAL_US,  # from here on, the time goes through python-can's float formatting
    recorder._EXACT_DECIMAL_US + 1,
    2**53 + 1,
]

CHANNELS = ["sim", "vcan0", "can1", "0", "12", "bus_A"]


def _random_frame(rng: random.Random, us: int) -> CanFrame:
    """A valid frame of a random kind (python-can accepts every one) at ``us``."""
    extended = rng.random() < 0.25
    can_id = rng.randrange(0x20000000 if extended else 0x800)
    if rng.random() < 0.1:  # the edges of the identifier ranges
        can_id = rng.choice([0, 0x1FFFFFFF if extended else 0x7FF])
    kind = rng.random()
    if kind < 0.6:  # data frame, implicit DLC
        return CanFrame(can_id, rng.randbytes(rng.randint(0, 8)), extended=extended, timestamp_us=us)
    if kind < 0.7:  # data frame with its DLC spelled out
        data = rng.randbytes(rng.randint(0, 8))
        return CanFrame(can_id, data, extended=extended, dlc=len(data), timestamp_us=us)
    if kind < 0.85:  # remote frame, with or without a DLC
        dlc = rng.choice([None, *range(9)])
        return CanFrame(can_id, b"", rtr=True, extended=extended, dlc=dlc, timestamp_us=us)
    return CanFrame(can_id, rng.randbytes(rng.randint(0, 8)), extended=extended, error=True, timestamp_us=us)


def _corpus(seed: int, n: int = 3000) -> list[CanFrame]:
    """``n`` random frames: times mostly rising by lockstep-like steps, with jumps, tricky values and going back."""
    rng = random.Random(seed)
    us = rng.choice([0, 1, 999_999, 5_000_000])
    frames = []
    for _ in range(n):
        roll = rng.random()
        if roll < 0.75:
            us += rng.randint(0, 150)
        elif roll < 0.85:
            us = rng.choice(TRICKY_US)
        elif roll < 0.95:
            us = rng.randrange(10 ** rng.randint(1, 16))  # any magnitude, backwards too
        else:
            us = max(0, us - rng.randint(1, 10**6))  # before the previous frame (and at times the first)
        frames.append(_random_frame(rng, us))
    return frames


def _streamed(frames: list[CanFrame], path: Path, channel: str) -> bytes:
    stream = TraceStream(path, channel=channel)
    for frame in frames:
        stream.write(frame)
    stream.close()
    return path.read_bytes()


@pytest.mark.parametrize("channel", CHANNELS)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_streamed_log_is_byte_identical_to_python_cans_writer(tmp_path: Path, seed: int, channel: str) -> None:
    frames = _corpus(seed)
    expected = _python_cans(frames, tmp_path / "reference.log", channel)
    assert _streamed(frames, tmp_path / "streamed.log", channel) == expected
    assert write_trace(frames, tmp_path / "whole.log", channel=channel).read_bytes() == expected
    assert expected.count(b"\n") == len(frames)


@pytest.mark.parametrize("first_us", TRICKY_US)
def test_every_tricky_time_first_or_later_is_python_cans(tmp_path: Path, first_us: int) -> None:
    # Each tricky time as the first frame (python-can's clamp to it) and after a first frame at 0 or 1.
    frames = [CanFrame(0x181, b"\x01\x02", timestamp_us=first_us)]
    frames += [CanFrame(0x80, b"", timestamp_us=us) for us in TRICKY_US]
    frames += [CanFrame(0x181, b"\x03", timestamp_us=0), CanFrame(0x181, b"\x04", timestamp_us=1)]
    frames += [CanFrame(0x181, b"\x05", timestamp_us=us) for us in TRICKY_US]
    expected = _python_cans(frames, tmp_path / "reference.log")
    assert _streamed(frames, tmp_path / "streamed.log", "sim") == expected
    assert write_trace(frames, tmp_path / "whole.log").read_bytes() == expected


def test_integer_seconds_are_python_cans_float_seconds() -> None:
    # The claim of recorder._EXACT_DECIMAL_US, over every magnitude below it and right under it.
    rng = random.Random(4)
    limit = recorder._EXACT_DECIMAL_US
    samples = [rng.randrange(10 ** rng.randint(1, 15)) for _ in range(100_000)]
    samples += [limit - 1 - k for k in range(10_000)] + [rng.randrange(limit // 2, limit) for _ in range(10_000)]
    for us in samples:
        assert f"{us // 10**6}.{us % 10**6:06d}" == f"{us * 1e-6:f}", us


INVALID = [
    CanFrame(0x800, b"", timestamp_us=10),  # 12-bit standard identifier
    CanFrame(0x20000000, b"", extended=True, timestamp_us=10),
    CanFrame(-1, b"", timestamp_us=10),
    CanFrame(0x181, bytes(9), timestamp_us=10),
    CanFrame(0x181, b"\x01", dlc=2, timestamp_us=10),
    CanFrame(0x181, b"", rtr=True, dlc=9, timestamp_us=10),
    CanFrame(0x181, b"", rtr=True, error=True, timestamp_us=10),
    CanFrame(0x181, b"\x01", timestamp_us=-1),
]


@pytest.mark.parametrize("frame", INVALID, ids=range(len(INVALID)))
def test_invalid_frames_are_refused_as_python_can_refuses_them(tmp_path: Path, frame: CanFrame) -> None:
    path = tmp_path / "t.log"
    stream = TraceStream(path)
    stream.write(CanFrame(0x181, b"\x01", timestamp_us=5))  # past the first line, on the formatter's own path
    with pytest.raises(ValueError):
        to_message(frame)
    with pytest.raises(ValueError):
        stream.write(frame)
    stream.write(CanFrame(0x182, b"\x02", timestamp_us=20))
    stream.close()
    assert stream.count == 2
    assert path.read_bytes() == b"(0.000005) sim 181#01 R\n(0.000020) sim 182#02 R\n"


def _counting_writes(monkeypatch: pytest.MonkeyPatch, limit: int | None = None) -> list[bytes]:
    """Record every ``os.write`` the recorder makes; with ``limit``, let each one take at most that many bytes."""
    calls: list[bytes] = []
    real: Callable[[int, bytes], int] = os.write

    def write(fd: int, data: bytes) -> int:
        chunk = bytes(data) if limit is None else bytes(data[:limit])
        calls.append(chunk)
        return real(fd, chunk)

    monkeypatch.setattr(recorder.os, "write", write)
    return calls


def test_each_frame_is_one_write_and_on_disk_when_write_returns(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    frames = _corpus(5, 400)
    lines = _python_cans(frames, tmp_path / "reference.log").splitlines(keepends=True)
    path = tmp_path / "streamed.log"
    stream = TraceStream(path)
    calls = _counting_writes(monkeypatch)
    for k, frame in enumerate(frames):
        stream.write(frame)
        assert len(calls) == k + 1  # one write per frame, whatever its kind
        assert calls[-1] == lines[k]  # the whole line, and only it
        assert path.read_bytes() == b"".join(lines[: k + 1])  # on disk when write returns
    stream.close()


def test_a_short_write_is_finished_before_write_returns(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    frames = _corpus(6, 200)
    expected = _python_cans(frames, tmp_path / "reference.log")
    lines = expected.splitlines(keepends=True)
    path = tmp_path / "streamed.log"
    stream = TraceStream(path)
    calls = _counting_writes(monkeypatch, limit=7)
    for k, frame in enumerate(frames):
        stream.write(frame)
        assert path.read_bytes() == b"".join(lines[: k + 1])
    stream.close()
    assert len(calls) == sum(-(-len(line) // 7) for line in lines)


def test_a_closed_log_stream_refuses_frames(tmp_path: Path) -> None:
    stream = TraceStream(tmp_path / "t.log")
    stream.write(CanFrame(0x80, b"", timestamp_us=1))
    stream.close()
    stream.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        stream.write(CanFrame(0x80, b"", timestamp_us=2))
    assert (tmp_path / "t.log").read_bytes() == b"(0.000001) sim 080# R\n"


@pytest.mark.parametrize("frame", INVALID, ids=range(len(INVALID)))
def test_write_trace_refuses_an_invalid_frame_and_leaves_the_old_file(tmp_path: Path, frame: CanFrame) -> None:
    path = tmp_path / "t.log"
    path.write_bytes(b"old\n")
    with pytest.raises(ValueError):
        write_trace([CanFrame(0x181, b"\x01", timestamp_us=5), frame], path)
    assert path.read_bytes() == b"old\n"  # atomic: the temporary file went, the old one stayed
    assert [p.name for p in tmp_path.iterdir()] == ["t.log"]


def test_write_trace_of_no_frame_is_python_cans(tmp_path: Path) -> None:
    assert write_trace([], tmp_path / "empty.log").read_bytes() == _python_cans([], tmp_path / "reference.log") == b""
