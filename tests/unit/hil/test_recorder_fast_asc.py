"""An ``.asc`` trace, written or streamed, is python-can's ``ASCWriter`` output byte for byte.

``hil.recorder`` formats ASC lines itself (its module docstring says why). The oracle is the way the recorder
wrote them before: python-can's ``can.Logger`` on the file, then both header dates rewritten to the first frame's
simulation time. The corpora are seeded: every kind of frame python-can accepts, first frames from 0 up to far
beyond a run's length (python-can counts the times from the first one in floats), times earlier than the first
frame's (python-can writes those absolute), and several channel names (python-can numbers the channel from the
digits that end its name).
"""

from __future__ import annotations

import random
import re
from collections.abc import Iterator
from datetime import datetime, timedelta
from pathlib import Path

import can
import pytest

from epos.frames import CanFrame
from hil import recorder
from hil.bus.adapter import to_message
from hil.recorder import TraceStream, write_trace

from .test_recorder_fast_lines import INVALID, TRICKY_US, _counting_writes, _random_frame

#: "sim" and "bus_A" end in no digits (ASC channel 1), "0" and "1" are digits only (channels 1 and 2).
CHANNELS = ["sim", "0", "1", "can1", "vcan12", "bus_A"]

#: First-frame times: the fast path counts from them in integers, python-can in floats.
STARTS = [0, 1, 999_999, 123_456_789, 10**12, recorder._EXACT_DECIMAL_US - 10**7]


def _python_cans_asc(frames: list[CanFrame], path: Path, channel: str = "sim") -> bytes:
    """The bytes of the recorder's former ``.asc`` path: python-can's writer, then the dates of simulation time."""
    first_us = None
    with can.Logger(str(path)) as writer:
        for frame in frames:
            if first_us is None:
                first_us = frame.timestamp_us
            message = to_message(frame)
            message.channel = channel
            writer.on_message_received(message)
    when = datetime.fromtimestamp(0) + timedelta(microseconds=first_us or 0)
    stamp = can.ASCWriter._format_header_datetime(can.ASCWriter, when)  # type: ignore[arg-type]
    text = path.read_text(encoding="utf-8")
    text = re.sub(r"^date .*$", f"date {stamp}", text, count=1, flags=re.M)
    text = re.sub(r"^Begin Triggerblock .*$", f"Begin Triggerblock {stamp}", text, count=1, flags=re.M)
    path.write_text(text, encoding="utf-8")
    return path.read_bytes()


def _corpus(seed: int, start: int, n: int = 3000) -> list[CanFrame]:
    """``n`` random frames from ``start``: lockstep-like steps, jumps, tricky times and times going back."""
    rng = random.Random(seed)
    us = start
    frames = [_random_frame(rng, us)]
    for _ in range(n - 1):
        roll = rng.random()
        if roll < 0.75:
            us += rng.randint(0, 150)
        elif roll < 0.85:
            us = rng.choice(TRICKY_US)
        elif roll < 0.95:
            us = rng.randrange(10 ** rng.randint(1, 16))  # any magnitude, before the first frame's too
        else:
            us = max(0, us - rng.randint(1, 10**6))  # before the previous frame
        frames.append(_random_frame(rng, us))
    return frames


def _streamed(frames: list[CanFrame], path: Path, channel: str = "sim") -> bytes:
    stream = TraceStream(path, channel=channel)
    for frame in frames:
        stream.write(frame)
    stream.close()
    return path.read_bytes()


@pytest.mark.parametrize("channel", CHANNELS)
@pytest.mark.parametrize("seed", [1, 2])
def test_asc_is_byte_identical_to_python_cans_writer(tmp_path: Path, seed: int, channel: str) -> None:
    frames = _corpus(seed, random.Random(seed).choice([0, 1, 999_999, 5_000_000]))
    expected = _python_cans_asc(frames, tmp_path / "reference.asc", channel)
    assert write_trace(frames, tmp_path / "a.asc", channel=channel).read_bytes() == expected
    assert _streamed(frames, tmp_path / "streamed.asc", channel) == expected
    assert expected.count(b"\n") == len(frames) + 6  # 3 header lines, the trigger block's 2 and its end


@pytest.mark.parametrize("start", STARTS)
def test_asc_from_any_first_time_is_python_cans(tmp_path: Path, start: int) -> None:
    frames = _corpus(10 + STARTS.index(start), start)
    expected = _python_cans_asc(frames, tmp_path / "reference.asc")
    assert write_trace(frames, tmp_path / "a.asc").read_bytes() == expected
    assert _streamed(frames, tmp_path / "streamed.asc") == expected


@pytest.mark.parametrize("first_us", TRICKY_US)
def test_every_tricky_time_first_or_later_is_python_cans(tmp_path: Path, first_us: int) -> None:
    # Each tricky time as the first frame's, then every tricky time after it (and before it), of every kind.
    frames = [CanFrame(0x181, b"\x01\x02", timestamp_us=first_us)]
    frames += [CanFrame(0x80, b"", timestamp_us=us) for us in TRICKY_US]
    frames += [CanFrame(0x181, b"\x03", timestamp_us=0), CanFrame(0x181, b"\x04", timestamp_us=1)]
    frames += [CanFrame(0x1ABCDEF, bytes(8), extended=True, timestamp_us=us) for us in TRICKY_US]
    frames += [CanFrame(0x605, b"", rtr=True, dlc=8, timestamp_us=us) for us in TRICKY_US]
    frames += [CanFrame(0x0, b"\x01", error=True, timestamp_us=us) for us in TRICKY_US]
    frames += [CanFrame(0x181, b"\x05", timestamp_us=first_us + step) for step in (0, 1, 999_999, 1_000_000)]
    expected = _python_cans_asc(frames, tmp_path / "reference.asc")
    assert write_trace(frames, tmp_path / "a.asc").read_bytes() == expected
    assert _streamed(frames, tmp_path / "streamed.asc") == expected


def test_every_kind_of_frame_is_python_cans(tmp_path: Path) -> None:
    # Each identifier edge, DLC 0 to 8 and each kind, standard and extended, one after the other.
    frames = []
    us = 7
    for extended in (False, True):
        for can_id in (0, 1, 0x80, 0x7FF) if not extended else (0, 0x7FF, 0x800, 0x1FFFFFFF):
            for length in range(9):
                data = bytes(range(0xF8, 0xF8 + length))
                frames.append(CanFrame(can_id, data, extended=extended, timestamp_us=us))
                frames.append(CanFrame(can_id, data, extended=extended, dlc=length, timestamp_us=us + 1))
                frames.append(CanFrame(can_id, b"", rtr=True, extended=extended, dlc=length, timestamp_us=us + 2))
                frames.append(CanFrame(can_id, data, extended=extended, error=True, timestamp_us=us + 3))
                us += 1_000_003
            frames.append(CanFrame(can_id, b"", rtr=True, extended=extended, timestamp_us=us))
    for channel in ("sim", "0", "1"):
        expected = _python_cans_asc(frames, tmp_path / f"reference{channel}.asc", channel)
        assert write_trace(frames, tmp_path / f"a{channel}.asc", channel=channel).read_bytes() == expected
        assert _streamed(frames, tmp_path / f"streamed{channel}.asc", channel) == expected


def test_relative_integer_seconds_are_python_cans_float_seconds() -> None:
    # The claim of _AscLines.line: below recorder._EXACT_DECIMAL_US, python-can's float time since the first frame
    # is the exact decimal, and its comparison with the first frame's is the integers'.
    rng = random.Random(20)
    limit = recorder._EXACT_DECIMAL_US
    pairs = [(rng.randrange(10 ** rng.randint(1, 15)), rng.randrange(10 ** rng.randint(1, 15))) for _ in range(50_000)]
    pairs += [(rng.randrange(limit // 2, limit), rng.randrange(limit // 2, limit)) for _ in range(30_000)]
    pairs += [(limit - 1 - rng.randrange(10**7), rng.randrange(limit)) for _ in range(20_000)]
    pairs += [(first + rng.randint(-3, 3), first) for first in (rng.randrange(limit - 3) for _ in range(10_000))]
    for us, first in pairs:
        us, first = min(max(us, 0), limit - 1), min(max(first, 0), limit - 1)
        later = us * 1e-6 >= first * 1e-6
        assert later == (us >= first), (us, first)
        if later:
            rel = us - first
            assert f" {rel // 10**6}.{rel % 10**6:06d}" == f"{us * 1e-6 - first * 1e-6: 9.6f}", (us, first)


@pytest.mark.parametrize("channel", ["sim", "0", "1"])
def test_an_empty_trace_is_python_cans(tmp_path: Path, channel: str) -> None:
    expected = _python_cans_asc([], tmp_path / "reference.asc", channel)
    assert write_trace([], tmp_path / "a.asc", channel=channel).read_bytes() == expected
    assert _streamed([], tmp_path / "streamed.asc", channel) == expected
    assert expected.count(b"\n") == 4  # the 3 header lines and the end, no trigger block


def test_write_trace_takes_any_iterable_and_any_batch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    frames = _corpus(30, 0, 500)
    expected = _python_cans_asc(frames, tmp_path / "reference.asc")

    def generated() -> Iterator[CanFrame]:
        yield from frames

    assert write_trace(generated(), tmp_path / "g.asc").read_bytes() == expected
    assert write_trace(generated(), tmp_path / "UPPER.ASC").read_bytes() == expected  # python-can's suffix test
    for batch in (1, 2, 7, 499, 500, 501):
        monkeypatch.setattr(recorder, "_ASC_BATCH", batch)
        assert write_trace(frames, tmp_path / f"b{batch}.asc").read_bytes() == expected


def test_each_frame_is_one_write_and_on_disk_when_write_returns(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    frames = _corpus(40, 123_456_789, 400)
    lines = _python_cans_asc(frames, tmp_path / "reference.asc").splitlines(keepends=True)
    # The header (3 lines) and the trigger block's start (2) come with the first frame; the footer at close.
    expected_writes = [b"".join(lines[:6]), *lines[6:-1]]
    path = tmp_path / "streamed.asc"
    stream = TraceStream(path)
    calls = _counting_writes(monkeypatch)
    for k, frame in enumerate(frames):
        stream.write(frame)
        assert len(calls) == k + 1  # one write per frame, whatever its kind
        assert calls[-1] == expected_writes[k]  # the whole line, and only it
        assert path.read_bytes() == b"".join(expected_writes[: k + 1])  # on disk when write returns
    stream.close()
    assert calls[len(frames) :] == [b"End TriggerBlock\n"]
    stream.close()  # idempotent
    assert path.read_bytes() == b"".join(lines)


def test_a_short_write_is_finished_before_write_returns(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    frames = _corpus(50, 5, 200)
    expected = _python_cans_asc(frames, tmp_path / "reference.asc")
    lines = expected.splitlines(keepends=True)
    writes = [b"".join(lines[:6]), *lines[6:]]
    path = tmp_path / "streamed.asc"
    stream = TraceStream(path)
    calls = _counting_writes(monkeypatch, limit=7)
    for k, frame in enumerate(frames):
        stream.write(frame)
        assert path.read_bytes() == b"".join(writes[: k + 1])
    stream.close()
    assert path.read_bytes() == expected
    assert len(calls) == sum(-(-len(write) // 7) for write in writes)


@pytest.mark.parametrize("frame", INVALID, ids=range(len(INVALID)))
def test_invalid_frames_are_refused_and_leave_nothing(tmp_path: Path, frame: CanFrame) -> None:
    valid = [CanFrame(0x181, b"\x01", timestamp_us=5), CanFrame(0x182, b"\x02", timestamp_us=20)]
    expected = _python_cans_asc(valid, tmp_path / "reference.asc")
    # Refused as the first frame (the next one is first, and dates the header) and after it (the fast path).
    path = tmp_path / "t.asc"
    stream = TraceStream(path)
    with pytest.raises(ValueError):
        stream.write(frame)
    assert path.read_bytes() == b""
    stream.write(valid[0])
    with pytest.raises(ValueError):
        stream.write(frame)
    stream.write(valid[1])
    stream.close()
    assert stream.count == 2
    assert path.read_bytes() == expected
    # write_trace refuses the whole trace and keeps the file it would have replaced.
    for frames in ([frame, *valid], [*valid, frame]):
        with pytest.raises(ValueError):
            write_trace(frames, path)
        assert path.read_bytes() == expected
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reference.asc", "t.asc"]  # no temporary left


def test_a_closed_asc_stream_refuses_frames(tmp_path: Path) -> None:
    stream = TraceStream(tmp_path / "t.asc")
    stream.write(CanFrame(0x80, b"", timestamp_us=1))
    stream.close()
    with pytest.raises(ValueError, match="closed"):
        stream.write(CanFrame(0x80, b"", timestamp_us=2))
    assert (tmp_path / "t.asc").read_bytes() == _python_cans_asc(
        [CanFrame(0x80, b"", timestamp_us=1)], tmp_path / "reference.asc"
    )
