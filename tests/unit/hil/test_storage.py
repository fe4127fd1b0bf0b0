"""File-backed parameter storage: round trips, refusal of foreign files, atomic replacement."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from epos import EposDrive
from epos.frames import CanFrame
from hil.storage import FileStorage, StorageFileError, read_file

ROOT = Path(__file__).resolve().parents[3]


def test_round_trip_of_two_nodes_in_one_file(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    a, b = FileStorage(path, 1), FileStorage(path, 2)
    assert a.load() is None
    a.save({(0x1017, 0): 100, (0x1008, 0): b"EPOS2"})
    b.save({(0x1017, 0): 7})
    assert a.load() == {(0x1017, 0): 100, (0x1008, 0): b"EPOS2"}
    assert b.load() == {(0x1017, 0): 7}
    a.erase()
    assert a.load() is None and b.load() == {(0x1017, 0): 7}


@pytest.mark.parametrize("text", ["not json", json.dumps({"format": "something else", "version": 1, "nodes": {}}), json.dumps({"format": "epos-hil-parameters", "version": 1, "nodes": {"1": {"0x1017:00": "x"}}})])
def test_foreign_or_damaged_file_is_refused_at_construction(tmp_path: Path, text: str) -> None:
    path = tmp_path / "params.json"
    path.write_text(text)
    with pytest.raises(StorageFileError):
        FileStorage(path, 1)
    assert path.read_text() == text  # nothing overwritten


def test_failed_replace_leaves_previous_file_and_no_temporary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "params.json"
    storage = FileStorage(path, 1)
    storage.save({(0x1017, 0): 1})
    before = path.read_bytes()

    def crash(*_args: object) -> None:
        raise OSError("simulated crash before the rename")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        storage.save({(0x1017, 0): 2})
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.json"]


_WRITER = """
import sys
from hil.storage import FileStorage
storage = FileStorage(sys.argv[1], 1)
big = {(0x2000 + i, 0): i for i in range(2000)}
n = 0
print("ready", flush=True)
while True:
    n += 1
    storage.save({**big, (0x1017, 0): n})
"""


def test_kill_minus_nine_mid_write_leaves_a_whole_set(tmp_path: Path) -> None:
    """A writer saving in a loop is killed at seeded random moments; the file is always whole."""
    path = tmp_path / "params.json"
    rng = np.random.default_rng(1234)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    last_seen = 0
    for _ in range(4):
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, env=env)
        try:
            assert proc.stdout is not None
            assert proc.stdout.readline().strip() == b"ready"
            time.sleep(float(rng.uniform(0.05, 0.3)))  # a random moment inside the save loop
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
        values = read_file(path)["1"]  # parses: never a torn file
        assert len(values) == 2001
        assert values[(0x1017, 0)] >= 1
        last_seen = values[(0x1017, 0)]
    assert last_seen >= 1


def _sdo(drive: EposDrive, t_us: int, request: bytes) -> bytes:
    drive.receive(CanFrame(0x600 + drive.node_id, request, timestamp_us=t_us))
    answers = [f for f in drive.advance(t_us) if f.can_id == 0x580 + drive.node_id]
    assert len(answers) == 1
    return answers[0].data


def test_drive_saves_to_file_and_reloads_at_power_on(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    drive = EposDrive(3, storage=FileStorage(path, 3))
    drive.advance(0)
    assert _sdo(drive, 100, bytes([0x2B, 0x17, 0x10, 0x00, 0x2C, 0x01, 0, 0])) == bytes([0x60, 0x17, 0x10, 0, 0, 0, 0, 0])
    assert _sdo(drive, 200, bytes([0x23, 0x10, 0x10, 0x01]) + b"save") == bytes([0x60, 0x10, 0x10, 0x01, 0, 0, 0, 0])
    assert read_file(path)["3"][(0x1017, 0)] == 300
    # A new process (a new drive object) on the same file boots with the saved value.
    again = EposDrive(3, storage=FileStorage(path, 3))
    again.advance(0)
    assert _sdo(again, 100, bytes([0x40, 0x17, 0x10, 0x00, 0, 0, 0, 0])) == bytes([0x4B, 0x17, 0x10, 0x00, 0x2C, 0x01, 0, 0])
    # 'load' on 0x1011:01 erases the saved set; the defaults return at the next reset node.
    assert _sdo(again, 200, bytes([0x23, 0x11, 0x10, 0x01]) + b"load") == bytes([0x60, 0x11, 0x10, 0x01, 0, 0, 0, 0])
    assert "3" not in read_file(path)
    again.receive(CanFrame(0x000, bytes([0x81, 3]), timestamp_us=300))
    again.advance(300)
    assert _sdo(again, 400, bytes([0x40, 0x17, 0x10, 0x00, 0, 0, 0, 0])) == bytes([0x4B, 0x17, 0x10, 0x00, 0, 0, 0, 0])


def test_save_that_cannot_be_written_aborts_0x08000020(tmp_path: Path) -> None:
    folder = tmp_path / "params"
    folder.mkdir()
    drive = EposDrive(1, storage=FileStorage(folder / "params.json", 1))
    drive.advance(0)
    folder.rmdir()
    folder.write_text("")  # the folder became a file: the save cannot be written
    answer = _sdo(drive, 100, bytes([0x23, 0x10, 0x10, 0x01]) + b"save")
    assert answer == bytes([0x80, 0x10, 0x10, 0x01]) + (0x08000020).to_bytes(4, "little")


# The child: a drive with a parameter file; each round writes generation n into five parameters over SDO and
# stores them with 'save' on 0x1010:01, then reports n. It starts from the generation the file holds.
_SAVER = """
import sys
from epos import EposDrive
from epos.frames import CanFrame
from hil.storage import FileStorage

NODE = 4
drive = EposDrive(NODE, storage=FileStorage(sys.argv[1], NODE))
drive.advance(0)
t = 0

def sdo(data):
    global t
    t += 100
    drive.receive(CanFrame(0x600 + NODE, data, timestamp_us=t))
    answers = [f.data for f in drive.advance(t) if f.can_id == 0x580 + NODE]
    assert len(answers) == 1 and answers[0][0] == 0x60, answers

def read(index, sub):
    global t
    t += 100
    drive.receive(CanFrame(0x600 + NODE, bytes([0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0]), timestamp_us=t))
    (answer,) = [f.data for f in drive.advance(t) if f.can_id == 0x580 + NODE]
    return int.from_bytes(answer[4:8], "little")

n = read(0x200C, 1) // 10
print("ready", n, flush=True)
while True:
    n += 1
    for sub in (1, 2, 3, 4):
        sdo(bytes([0x23, 0x0C, 0x20, sub]) + (n * 10 + sub).to_bytes(4, "little"))
    sdo(bytes([0x2B, 0x17, 0x10, 0x00]) + (n % 60000).to_bytes(2, "little") + bytes(2))
    sdo(bytes([0x23, 0x10, 0x10, 0x01]) + b"save")
    print(n, flush=True)
"""


def _generation(values: dict[tuple[int, int], object]) -> int:
    """The generation a saved set holds; it must be the same in all five parameters (a whole set)."""
    first = values[(0x200C, 1)]
    assert isinstance(first, int) and first % 10 == 1
    n = first // 10
    assert [values[(0x200C, sub)] for sub in (1, 2, 3, 4)] == [n * 10 + sub for sub in (1, 2, 3, 4)]
    assert values[(0x1017, 0)] == n % 60000
    return n


def test_drive_save_killed_at_random_moments_leaves_the_old_or_the_new_whole_set(tmp_path: Path) -> None:
    """0x1010 'save' through FileStorage in a child killed with SIGKILL at seeded random points: the file
    always holds a complete set, the last one acknowledged or the one being saved, and a drive boots from it."""
    from epos.cia301.store_restore import stored_indices

    path = tmp_path / "params.json"
    rng = np.random.default_rng(20261213)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    generation = 0
    for _ in range(4):
        proc = subprocess.Popen([sys.executable, "-c", _SAVER, str(path)], stdout=subprocess.PIPE, env=env)
        reported = generation
        try:
            assert proc.stdout is not None
            ready = proc.stdout.readline().split()
            assert ready[0] == b"ready" and int(ready[1]) == generation  # it resumed from the stored set
            for _ in range(int(rng.integers(1, 20))):  # bounded: the child saves until killed
                reported = int(proc.stdout.readline())
            time.sleep(float(rng.uniform(0.0, 0.01)))  # a random moment inside the next rounds
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
        assert proc.stdout is not None
        reported = max([reported, *(int(line) for line in proc.stdout.read().split())])
        values = read_file(path)["4"]  # parses: never a torn file
        generation = _generation(values)
        assert generation in (reported, reported + 1)  # the last acknowledged save, or the one in flight
        assert {index for index, _ in values} == set(stored_indices(EposDrive(4).store.spec))  # complete
    # A new drive on the file boots with the last set.
    drive = EposDrive(4, storage=FileStorage(path, 4))
    drive.advance(0)
    assert _sdo(drive, 100, bytes([0x40, 0x0C, 0x20, 0x03, 0, 0, 0, 0]))[4:8] == (generation * 10 + 3).to_bytes(4, "little")
