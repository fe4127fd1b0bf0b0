"""The simulated CAN medium (``hil.bus.simbus.SimBus``) on a fully loaded 1 Mbit/s bus.

Load: eight 8-byte frames (COB-IDs 0x181-0x188, as eight nodes' TxPDOs after a SYNC) produced together in a
burst, handed to the medium lowest priority first, and the next burst produced exactly when the last frame of
the previous one has left the bus (intermission included). The bus is then busy 100 % of the time and every
frame contends with the whole burst.

Expected, from CAN's rules alone (``frame_bits`` counts SOF to intermission, stuff bits included): the burst
goes out in identifier order; frame ``k`` of a burst produced at ``t`` waits for the higher-priority frames
(its arbitration delay, ``sum_{j<k} bits_j`` bit times) and is delivered at the end of its EOF, ``t +
sum_{j<k} bits_j + bits_k - 3`` bit times. The medium is advanced every 100 us, as the scheduler does. Every
delivery is compared with that instant: ``late_us`` is the largest excess (0: none late), and every frame
produced before the last burst must have arrived (``dropped``).

Figures: frames per simulated second carried, the bus load ``SimBus.stats()`` reports, and the wall cost per
simulated second (median of ``--repeats``).

Run: ``.venv/bin/python bench/bus_capacity.py [--seconds 2.0] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import time

import _common  # noqa: F401  (sets the import path)
from _common import machine, median, result_line

from epos.frames import CanFrame
from hil.bus.simbus import INTERMISSION_BITS, SimBus, frame_bits

BITRATE = 1_000_000
BIT_US = 1_000_000 // BITRATE  # one bit time: 1 us at 1 Mbit/s
TICK_US = 100
FRAMES = tuple(CanFrame(0x181 + k, bytes((k * 37 + i * 11) & 0xFF for i in range(8))) for k in range(8))


def expected_schedule(seconds: float) -> tuple[int, list[tuple[int, int, int]]]:
    """The burst period (us) and, per frame in bus order, (production us, delivery us, COB-ID)."""
    by_priority = sorted(FRAMES, key=lambda f: f.can_id)
    bits = [frame_bits(f) for f in by_priority]
    period_us = sum(bits) * BIT_US
    schedule = []
    t = 0
    while t + period_us <= seconds * 1e6:
        start = t
        for frame, n in zip(by_priority, bits):
            schedule.append((t, start + (n - INTERMISSION_BITS) * BIT_US, frame.can_id))
            start += n * BIT_US
        t += period_us
    return period_us, schedule


def run(seconds: float) -> tuple[float, SimBus, list[CanFrame], int]:
    """Load the bus for ``seconds``; return the wall time, the bus, the deliveries and the bursts produced."""
    end_us = int(seconds * 1e6)
    period_us = sum(frame_bits(f) for f in FRAMES) * BIT_US
    lowest_first = sorted(FRAMES, key=lambda f: -f.can_id)  # the medium must reorder them
    bus = SimBus(bitrate=BITRATE)
    delivered: list[CanFrame] = []
    next_burst_us = 0
    bursts = 0
    start = time.perf_counter()
    for t_us in range(0, end_us + TICK_US, TICK_US):
        while next_burst_us <= t_us and next_burst_us + period_us <= end_us:
            for frame in lowest_first:
                bus.enqueue(frame, frame.can_id - 0x180, next_burst_us)
            next_burst_us += period_us
            bursts += 1
        delivered.extend(d.frame for d in bus.advance(t_us))
    wall = time.perf_counter() - start
    return wall, bus, delivered, bursts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per run (default 2.0)")
    parser.add_argument("--repeats", type=int, default=5, help="runs, the median wall time is quoted (default 5)")
    args = parser.parse_args()
    if not args.seconds > 0 or args.repeats < 1:
        parser.error("--seconds must be positive and --repeats at least 1")
    period_us, schedule = expected_schedule(args.seconds)
    bits = sorted((frame_bits(f), f.can_id) for f in FRAMES)
    by_priority = sorted(FRAMES, key=lambda f: f.can_id)
    delays = []
    waited = 0
    for frame in by_priority:
        delays.append(waited)
        waited += frame_bits(frame) * BIT_US
    print(f"SimBus at {BITRATE // 1000} kbit/s, 8 x 8-byte frames per burst, one burst every {period_us} us "
          f"(frames of {bits[0][0]}-{bits[-1][0]} bits, stuffing included); {machine()}")
    print(f"  expected arbitration delays (us, 0x181..0x188): {delays}; longest production-to-delivery "
          f"{max(d - p for p, d, _ in schedule)} us")
    walls = []
    late_us = 0
    dropped = 0
    frames = 0
    load = 0.0
    for _ in range(args.repeats):
        wall, bus, delivered, bursts = run(args.seconds)
        walls.append(wall)
        stats = bus.stats()
        expected = schedule[: bursts * len(FRAMES)]
        got = [(f.timestamp_us, f.can_id) for f in delivered]
        want = [(d, cob) for _, d, cob in expected]
        if [c for _, c in got] != [c for _, c in want]:
            raise SystemExit("the frames did not leave the bus in the expected order")
        late_us = max(late_us, max(g - w for (g, _), (w, _) in zip(got, want)))
        dropped = max(dropped, len(want) - len(got) + stats.dropped)
        frames = stats.frames
        load = stats.load
        print(f"  wall {wall:.3f} s for {args.seconds} s: {stats.frames} frames, load {stats.load:.4f}, "
              f"peak queue {stats.peak_queue}, max latency {max(stats.max_latency_us.values())} us")
    wall_per_s = median(walls) / args.seconds
    print(result_line(
        "bus_capacity",
        bitrate=BITRATE,
        seconds=args.seconds,
        frames_per_s=frames / args.seconds,
        load=load,
        dropped=dropped,
        late_us=late_us,
        worst_arbitration_delay_us=delays[-1],
        wall_s_per_sim_s=wall_per_s,
        wall_us_per_frame=median(walls) / frames * 1e6,
    ))


if __name__ == "__main__":
    main()
