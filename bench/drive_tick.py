"""Wall time of one 100 us tick of an emulated EPOS2 (``EposDrive``), per drive, in microseconds.

Three drives (nodes 1, 2, 3) on free shafts, configured as the rehabilitation platform's host configures
them (``hil.host.epos2.CURRENT_MODE_SYNC``, the default of ``CyclicController``): seed 003's current-loop
gains (0x60F6 = 644 / 2236), current mode (-3), RxPDO 1 = controlword + current set value 0x2030, TxPDO 1 =
statusword + position actual value, TxPDO 2 = velocity actual + current actual value, all synchronous; NMT
Operational, Operation Enabled. Then, every 1 ms, a SYNC and one RxPDO per drive (controlword 0x000F and a new
set value, a 5 Hz sine of +-1 A), as the 1 kHz host cycle sends them; every tick each drive's ``advance`` runs
its 10 kHz current loop and motor step. Only that loop is timed (configuration is not).

``--idle`` times the same drives with no frames at all (the cost of a tick where nothing arrives).

Each run prints its figure, the process CPU time per drive per tick (less sensitive than wall time to other
jobs on a shared machine; the wall time is printed beside it); the median of ``--repeats`` runs is quoted. The digest of everything the drives
sent and of their final motor states is printed too: it must not change when the drive code is made faster
(the same digest before and after means the same frames, bit for bit, and the same motor trajectory).

Run: ``.venv/bin/python bench/drive_tick.py [--seconds 1.0] [--repeats 5] [--idle]``
"""

from __future__ import annotations

import argparse
import hashlib
import math
import platform
import statistics
import struct
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as `python bench/drive_tick.py` from a checkout
    sys.path.insert(0, str(ROOT))

from epos import EposDrive  # noqa: E402
from epos.frames import CanFrame  # noqa: E402

NODES = (1, 2, 3)
TICK_US = 100
PERIOD_US = 1000
AMPLITUDE_MA = 1000
FREQUENCY_HZ = 5.0


def _sdo(drive: EposDrive, now_us: int, index: int, sub: int, value: int, size: int) -> int:
    """One expedited SDO download, answered in the tick at ``now_us``; returns the next tick's time."""
    command = 0x23 | (4 - size) << 2
    payload = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little").ljust(4, b"\x00")
    data = bytes([command]) + index.to_bytes(2, "little") + bytes([sub]) + payload
    drive.receive(CanFrame(0x600 + drive.node_id, data, timestamp_us=now_us))
    answers = [f for f in drive.advance(now_us) if f.can_id == 0x580 + drive.node_id]
    if not answers or answers[0].data[0] != 0x60:
        raise RuntimeError(f"node {drive.node_id}: SDO write 0x{index:04X}:{sub:02X} refused: {answers}")
    return now_us + TICK_US


def build() -> tuple[list[EposDrive], int]:
    """Three drives in current mode, Operation Enabled, with their PDOs; returns them and the time reached."""
    drives = [EposDrive(n) for n in NODES]
    for drive in drives:
        drive.advance(0)
    now = TICK_US
    writes = [
        (0x60F6, 1, 644, 2),
        (0x60F6, 2, 2236, 2),
        (0x6060, 0, -3 & 0xFF, 1),
        (0x1400, 2, 1, 1),
        (0x1600, 0, 0, 1),
        (0x1600, 1, 0x60400010, 4),
        (0x1600, 2, 0x20300010, 4),
        (0x1600, 0, 2, 1),
        (0x1800, 2, 1, 1),
        (0x1A00, 0, 0, 1),
        (0x1A00, 1, 0x60410010, 4),
        (0x1A00, 2, 0x60640020, 4),
        (0x1A00, 0, 2, 1),
        (0x1801, 1, 0x80000280, 4),  # TxPDO 2: invalid while it is configured, then on 0x280 + node ID
        (0x1801, 2, 1, 1),
        (0x1A01, 0, 0, 1),
        (0x1A01, 1, 0x606C0020, 4),
        (0x1A01, 2, 0x60780010, 4),
        (0x1A01, 0, 2, 1),
        (0x1801, 1, 0x00000280, 4),
    ]
    for index, sub, value, size in writes:
        for drive in drives:
            node_value = value + drive.node_id if index == 0x1801 and sub == 1 else value
            _sdo(drive, now, index, sub, node_value, size)
        now += TICK_US
    for drive in drives:
        drive.receive(CanFrame(0x000, bytes([0x01, drive.node_id]), timestamp_us=now))
        drive.advance(now)
    now += TICK_US
    for word in (0x0006, 0x000F):
        for drive in drives:
            _sdo(drive, now, 0x6040, 0, word, 2)
        now += TICK_US
    # Refresh and Measure Init take 2 ms: run to the next whole period past them.
    now = (now // PERIOD_US + 3) * PERIOD_US
    for drive in drives:
        drive.advance(now - TICK_US)
        if drive.state_machine.state.name != "OPERATION_ENABLED":
            raise RuntimeError(f"node {drive.node_id} did not reach Operation Enabled: {drive.state_machine.state}")
    return drives, now


def run_once(seconds: float, idle: bool) -> tuple[float, float, str]:
    """CPU and wall time per drive per tick (us) of ``seconds`` of simulation, and a digest of the outputs."""
    drives, start_us = build()
    ticks = int(round(seconds * 1e6 / TICK_US))
    digest = hashlib.sha256()
    # The frames the host would send, made before the clock starts.
    cycles: dict[int, list[list[CanFrame]]] = {}
    if not idle:
        for k in range(ticks // (PERIOD_US // TICK_US) + 1):
            t = start_us + k * PERIOD_US
            ma = int(round(AMPLITUDE_MA * math.sin(2 * math.pi * FREQUENCY_HZ * k * PERIOD_US * 1e-6)))
            payload = struct.pack("<Hh", 0x000F, ma)
            cycles[t] = [
                [CanFrame(0x080, b"", timestamp_us=t), CanFrame(0x200 + d.node_id, payload, timestamp_us=t)] for d in drives
            ]
    outputs: list[CanFrame] = []
    now = start_us
    begin = time.perf_counter()
    begin_cpu = time.process_time()
    for _ in range(ticks):
        frames = cycles.get(now)
        if frames is None:
            for drive in drives:
                outputs += drive.advance(now)
        else:
            for drive, mine in zip(drives, frames):
                for frame in mine:
                    drive.receive(frame)
                outputs += drive.advance(now)
        now += TICK_US
    cpu = time.process_time() - begin_cpu
    wall = time.perf_counter() - begin
    for frame in outputs:
        digest.update(str(frame).encode())
    for drive in drives:
        digest.update(struct.pack("<ddd", drive.motor.angle_rad, drive.motor.omega_rad_s, drive.motor.current_a))
    per = 1e6 / (ticks * len(drives))
    return cpu * per, wall * per, digest.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated seconds per run (default 1.0)")
    parser.add_argument("--repeats", type=int, default=5, help="runs, the median is quoted (default 5)")
    parser.add_argument("--idle", action="store_true", help="no frames: the cost of a tick where nothing arrives")
    args = parser.parse_args()
    if args.seconds <= 0 or args.repeats <= 0:
        parser.error("--seconds and --repeats must be positive")
    print(f"python {platform.python_version()} on {platform.machine()}, {platform.system()} {platform.release()}")
    print(f"3 drives, current mode, free shafts, {'no frames' if args.idle else 'SYNC + RxPDO every 1 ms'}, {args.seconds} s simulated")
    figures, walls = [], []
    digests = set()
    for k in range(args.repeats):
        cpu_us, wall_us, digest = run_once(args.seconds, args.idle)
        figures.append(cpu_us)
        walls.append(wall_us)
        digests.add(digest)
        print(f"run {k + 1}: {cpu_us:.2f} us CPU ({wall_us:.2f} us wall) per drive per tick (digest {digest})", flush=True)
    median = statistics.median(figures)
    wall = statistics.median(walls)
    deterministic = int(len(digests) == 1)
    print(f"median: {median:.2f} us CPU ({wall:.2f} us wall) per drive per tick; the 3 drives alone run "
          f"{TICK_US / (3 * median):.2f} x real time")
    print(
        f"RESULT drive_tick us_per_drive_tick={median:.4g} wall_us_per_drive_tick={wall:.4g} idle={int(args.idle)} "
        f"digest={min(digests)} deterministic={deterministic}"
    )

if __name__ == "__main__":
    main()
