"""Traces survive the process being killed: streamed traces keep every frame written, write_trace is atomic.

The kill tests start a child (``sys.executable``) that records a known frame sequence in a loop, kill it with
SIGKILL at seeded random points, and read what is on disk with python-can's readers.
"""

from __future__ import annotations

import io
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from epos.frames import CanFrame
from hil.recorder import TraceRecorder, TraceStream, read_trace, write_trace

ROOT = Path(__file__).resolve().parents[3]

FRAMES = [
    CanFrame(0x705, b"\x00", timestamp_us=100),
    CanFrame(0x605, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]), timestamp_us=250),
    CanFrame(0x585, bytes([0x4B, 0x41, 0x60, 0, 0x40, 0x01, 0, 0]), timestamp_us=400),
    CanFrame(0x705, b"", rtr=True, dlc=1, timestamp_us=500),
    CanFrame(0x1234567, b"\x01\x02", extended=True, timestamp_us=600),
    CanFrame(0x000, b"", error=True, timestamp_us=700),
    CanFrame(0x080, b"", timestamp_us=1000),
]


# The k-th frame of the children's sequence: its identifier, data and time all follow from k. Defined in
# source so that the children run it without importing this module (and pytest).
FRAME_K = """
from epos.frames import CanFrame
def frame_k(k):
    return CanFrame(0x100 + k % 0x600, k.to_bytes(8, "little")[: 1 + k % 8], timestamp_us=100 * (k + 1))
"""
_namespace: dict[str, object] = {}
exec(FRAME_K, _namespace)
frame_k = _namespace["frame_k"]


def _matches(messages: list[can.Message], frames: list[CanFrame]) -> bool:
    """Whether ``messages`` are ``frames`` (identifier, data, time; ASC times count from the first frame)."""
    if len(messages) != len(frames):
        return False
    if not messages:
        return True
    t0_s, t0_us = messages[0].timestamp, frames[0].timestamp_us
    return all(
        m.arbitration_id == f.can_id
        and bytes(m.data) == f.data
        and round((m.timestamp - t0_s) * 1e6) == f.timestamp_us - t0_us
        for m, f in zip(messages, frames)
    )


def _key(messages: list[can.Message]) -> list[tuple[float, int, bytes, bool, bool, bool]]:
    """python-can messages compare by identity: compare their contents."""
    return [
        (m.timestamp, m.arbitration_id, bytes(m.data), m.is_remote_frame, m.is_extended_id, m.is_error_frame)
        for m in messages
    ]


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_streamed_trace_is_byte_identical_to_write_trace(tmp_path: Path, suffix: str) -> None:
    whole = write_trace(FRAMES, tmp_path / f"whole{suffix}")
    with TraceRecorder(stream_to=tmp_path / f"streamed{suffix}") as recorder:
        for frame in FRAMES:
            recorder(frame)
    assert recorder.frames == FRAMES
    assert (tmp_path / f"streamed{suffix}").read_bytes() == whole.read_bytes()
    assert len(read_trace(whole)) == len(FRAMES)


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_every_streamed_line_is_on_disk_before_the_next_frame(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"t{suffix}"
    stream = TraceStream(path)
    for k in range(50):
        stream.write(frame_k(k))
        text = path.read_text()
        assert text.endswith("\n")  # only complete lines reach the file
        assert len(read_trace(path)) == k + 1
    stream.close()
    stream.close()  # idempotent
    assert _matches(read_trace(path), [frame_k(k) for k in range(50)])


def test_stream_refuses_binary_and_unknown_formats(tmp_path: Path) -> None:
    for name in ("t.blf", "t.csv", "t.txt"):
        with pytest.raises(ValueError, match=r"\.log, \.asc"):
            TraceRecorder(stream_to=tmp_path / name)


def test_streamed_asc_without_frames_is_a_valid_empty_trace(tmp_path: Path) -> None:
    TraceRecorder(stream_to=tmp_path / "e.asc").close()
    write_trace([], tmp_path / "w.asc")
    assert (tmp_path / "e.asc").read_bytes() == (tmp_path / "w.asc").read_bytes()
    assert read_trace(tmp_path / "e.asc") == []


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_read_trace_drops_a_cut_final_line_that_python_can_would_misread(tmp_path: Path, suffix: str) -> None:
    path = write_trace(FRAMES[:3], tmp_path / f"t{suffix}")
    text = path.read_text().replace("End TriggerBlock\n", "")
    last = text.rstrip("\n").rfind("\n") + 1
    cut = text[: last + len(text[last:]) - 8]  # the last line loses its final bytes (its data)
    path.write_text(cut)
    reader = can.CanutilsLogReader if suffix == ".log" else can.ASCReader
    raw = list(reader(io.StringIO(cut)))
    assert raw[-1].data != FRAMES[2].data  # python-can alone returns a damaged last frame ...
    kept = read_trace(path)  # ... read_trace keeps the complete lines only
    assert _matches(kept, FRAMES[:2])


def test_write_trace_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_trace(FRAMES, tmp_path / "t.log")
    before = path.read_bytes()

    def crash(*_args: object) -> None:
        raise OSError("simulated crash before the rename")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        write_trace(FRAMES[:2], path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.log"]  # no temporary left


# -- SIGKILL at random moments -----------------------------------------------------------------------------------

_STREAMER = FRAME_K + """
import sys
from hil.recorder import TraceRecorder
recorder = TraceRecorder(stream_to=sys.argv[1], keep_frames=False)
print("ready", flush=True)
k = 0
while True:
    recorder(frame_k(k))
    k += 1
    if k % 200 == 0:
        print(k, flush=True)  # every frame before k is on disk: the line was written before this print
"""

_REWRITER = FRAME_K + """
import sys
from hil.recorder import write_trace
frames = [frame_k(k) for k in range(3000)]
print("ready", flush=True)
n = 0
while True:
    n += 1
    write_trace(frames[: 2000 + n % 1000], sys.argv[1])
    print(n, flush=True)
"""

# Kills per format: a few seconds of child runs in all, enough points to hit writes in the middle.
KILLS = 4


def _kill_at_random_point(script: str, path: Path, rng: random.Random) -> int:
    """Run the child until it reports a seeded random count, let it run a seeded random moment more, kill -9.

    Returns the last count the child reported before the kill.
    """
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", script, str(path)], stdout=subprocess.PIPE, env=env, cwd=ROOT)
    reported = 0
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == b"ready"
        wanted = rng.randint(1, 6)
        for _ in range(wanted):  # bounded: the child reports forever until killed
            line = proc.stdout.readline()
            assert line, "the child died before it was killed"
            reported = int(line)
        time.sleep(rng.uniform(0.0, 0.02))  # a random moment inside the next writes
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    return reported


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_streamed_trace_survives_sigkill_with_every_reported_frame(tmp_path: Path, suffix: str) -> None:
    rng = random.Random(f"stream{suffix}")
    for attempt in range(KILLS):
        path = tmp_path / f"run{attempt}{suffix}"
        reported = _kill_at_random_point(_STREAMER, path, rng)
        text = path.read_text()
        complete = text[: text.rfind("\n") + 1]
        reader = can.CanutilsLogReader if suffix == ".log" else can.ASCReader
        messages = list(reader(io.StringIO(complete)))  # python-can parses every complete line
        assert _key(read_trace(path)) == _key(messages)
        assert len(messages) >= reported > 0  # nothing the child had written is lost
        assert _matches(messages, [frame_k(k) for k in range(len(messages))])  # an exact prefix, in order


def test_write_trace_killed_mid_write_leaves_a_whole_trace(tmp_path: Path) -> None:
    rng = random.Random("rewrite")
    path = tmp_path / "t.log"
    for _ in range(KILLS):
        _kill_at_random_point(_REWRITER, path, rng)
        messages = read_trace(path)
        assert 2000 <= len(messages) < 3000  # one whole trace of the loop, never a torn one
        assert path.read_text().endswith("\n")
        assert _matches(messages, [frame_k(k) for k in range(len(messages))])
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "t.log"]
    assert all(name.startswith(".t.log.") and name.endswith(".tmp.log") for name in leftovers)  # at most killed temporaries
