"""SimBus's running bookkeeping against a scan of its queues, under every kind of fault.

``oldest_ticket`` and ``pending`` read a set of the tickets on their way, ``idle_until_us`` and the bus's decisions
read the next error event kept aside: each is updated where frames and error events come and go. Here, after every
call of a seeded random run (drops, delays, corruptions up to abandonment, error events, bus-off windows), they are
held to what scanning the waiting, delayed and committed frames, and the error schedule, gives.
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from epos.frames import CanFrame
from hil.bus.simbus import BusOffWindow, FaultConfig, SimBus
from hil.scheduler import HOST

FAULTS = {
    "none": FaultConfig(),
    "drop-delay": FaultConfig(drop_probability=0.05, delay_probability=0.3, delay_min_us=3, delay_max_us=700),
    "corrupt-abandon": FaultConfig(
        corrupt_probability=0.2, retransmission_limit=1, affected_ids=frozenset(range(0x400))
    ),
    "error-events": FaultConfig(error_frame_rate_hz=3000.0, error_frames_at_us=(0, 5, 1000, 1001, 60_000)),
    "bus-off": FaultConfig(
        bus_off=(BusOffWindow(1, 1000, 40_000), BusOffWindow(HOST, 30_000, 90_000), BusOffWindow(2, 70_000, 70_001))
    ),
    "all": FaultConfig(
        drop_probability=0.02,
        delay_probability=0.1,
        delay_distribution="exponential",
        delay_max_us=400,
        delay_mean_us=80.0,
        corrupt_probability=0.05,
        retransmission_limit=2,
        error_frame_rate_hz=800.0,
        bus_off=(BusOffWindow(3, 20_000, 60_000),),
    ),
}


def scanned(bus: SimBus) -> tuple[int | None, int, int | None]:
    """(oldest ticket, pending, idle until) by scanning the queues, as the medium once computed them per call."""
    tickets = [item[1] for item in bus._future] + [item[1] for item in bus._ready]
    tickets += [item[1] for item in bus._in_flight if item[1] >= 0]
    free_ns = bus._bus_free_ns
    bounds = [bus._in_flight[0][0]] if bus._in_flight else []
    if bus._ready:
        bounds.append(free_ns)
    if bus._future:
        bounds.append(max(min(item[0] for item in bus._future), free_ns))
    scheduled = bus._scheduled_errors[0] if bus._scheduled_errors else None
    candidates = [t for t in (scheduled, bus._next_random_error_ns) if t is not None]
    if candidates:
        bounds.append(max(min(candidates), free_ns))
    idle = (min(bounds) - 1) // 1000 if bounds else None
    return (min(tickets) if tickets else None), len(tickets), idle


def check(bus: SimBus) -> None:
    assert (bus.oldest_ticket(), bus.pending(), bus.idle_until_us()) == scanned(bus)


@pytest.mark.parametrize("name", FAULTS)
@pytest.mark.parametrize("traffic", [(0, 0, 1, 1, 2, 3), (0,) * 10 + (1, 2)], ids=["busy", "light"])
def test_running_bookkeeping_equals_a_scan_of_the_queues(name: str, traffic: tuple[int, ...]) -> None:
    draw = random.Random(f"{name}-{len(traffic)}")
    bus = SimBus(faults=FAULTS[name], rng=np.random.default_rng(7))
    t_us = 0
    for _ in range(2000):
        for _ in range(draw.choice(traffic)):
            can_id = draw.randrange(0x800)
            bus.enqueue(CanFrame(can_id, bytes(draw.randrange(256) for _ in range(draw.randrange(9)))),
                        draw.choice([1, 2, 3, HOST]), t_us)
            check(bus)
        t_us += draw.choice([1, 20, 100, 100, 300])
        bus.advance(t_us)
        check(bus)
    stats = bus.stats()
    kinds = {
        "drop-delay": stats.dropped and stats.delayed,
        "corrupt-abandon": stats.abandoned,
        "error-events": stats.error_frames,
        "bus-off": stats.bus_off_discarded,
        "all": stats.dropped and stats.delayed and stats.corrupted and stats.bus_off_discarded,
    }
    assert kinds.get(name, stats.frames), f"the run did not exercise {name}: {stats}"
