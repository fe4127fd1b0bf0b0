"""SimBus.log bounded by ``log_limit``: a window on the newest entries, with figures that do not depend on it.

Every check runs the same traffic twice, on a bounded bus and on an unbounded twin (``log_limit=None``), and
compares them: the kept entries must be the twin's last ones, and statistics and load profiles the twin's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import hil.scenario.run as scenario_run
from epos.frames import CanFrame
from hil.bus.simbus import FaultConfig, SimBus
from hil.log_limit import DEFAULT_LOG_LIMIT
from hil.scenario import load_scenario
from hil.scheduler import Scheduler

from .fakes import ScriptedDrive

RUN_US = 60_000
STEP_US = 500
# Corruptions (retransmitted), error frames on the idle bus and delays: all three kinds of log entry.
FAULTS = FaultConfig(corrupt_probability=0.05, error_frame_rate_hz=400.0, delay_probability=0.1, delay_max_us=300)


def make_bus(log_limit: int | None, *, faults: bool = True) -> SimBus:
    if faults:
        return SimBus(faults=FAULTS, rng=np.random.default_rng(7), log_limit=log_limit)
    return SimBus(log_limit=log_limit)


def run(bus: SimBus, *, check_bound: int | None = None) -> SimBus:
    """Three drives send a TxPDO every millisecond, the host a SYNC every 2 ms, for ``RUN_US``.

    ``check_bound``: after every step, assert the log holds at most that many entries.
    """
    drives = [
        ScriptedDrive(n, {t: [CanFrame(0x180 + n, bytes([n, t // 100 % 256]) * 4)] for t in range(0, RUN_US, 1000)})
        for n in (1, 2, 3)
    ]
    scheduler = Scheduler(drives, medium=bus)
    for t in range(0, RUN_US + STEP_US, STEP_US):
        scheduler.run_until(t)
        if t % 2000 == 0:
            scheduler.inject(CanFrame(0x080))
        if check_bound is not None:
            assert len(bus.log) <= check_bound
    return bus


def kept_after(appended: int, limit: int) -> int:
    """How many entries the trimming rule leaves after ``appended`` single appends."""
    held = 0
    for _ in range(appended):
        held += 1
        if held > 2 * limit:
            held = limit
    return held


@pytest.fixture(scope="module")
def twin() -> SimBus:
    return run(make_bus(None))


def test_unbounded_twin_is_long_enough_to_trim(twin: SimBus) -> None:
    outcomes = {t.outcome for t in twin.log}
    assert outcomes == {"delivered", "corrupted", "error"}
    assert len(twin.log) > 4 * 50  # trimmed at least twice at each limit below
    assert twin.log_dropped == 0 and twin.log_from_us == 0


@pytest.mark.parametrize("limit", [1, 7, 50])
def test_simbus_log_never_holds_more_than_twice_the_limit(limit: int) -> None:
    bus = run(make_bus(limit), check_bound=2 * limit)
    assert limit <= len(bus.log) <= 2 * limit


@pytest.mark.parametrize("limit", [1, 7, 50])
def test_simbus_log_keeps_the_last_entries_of_the_unbounded_twin(twin: SimBus, limit: int) -> None:
    bus = run(make_bus(limit))
    assert len(bus.log) == kept_after(len(twin.log), limit)
    assert bus.log == twin.log[-len(bus.log):]  # same entries, same order
    assert bus.log_dropped == len(twin.log) - len(bus.log)
    assert bus.log_dropped > 0


@pytest.mark.parametrize("limit", [1, 7, 50])
def test_simbus_stats_equal_the_unbounded_twins(twin: SimBus, limit: int) -> None:
    bus = run(make_bus(limit))
    assert bus.log_dropped > 0
    assert bus.stats() == twin.stats()
    assert bus.stats().load == twin.stats().load


@pytest.mark.parametrize("limit", [1, 7, 50])
def test_simbus_load_profile_over_the_kept_log_equals_the_unbounded_twins(twin: SimBus, limit: int) -> None:
    bus = run(make_bus(limit))
    # The log is whole from the end of the last deleted entry on; before the first kept one starts.
    assert 0 < bus.log_from_us * 1000 <= bus.log[0].start_ns
    window_us = 100
    whole = twin.load_profile(window_us)
    first = math.ceil(bus.log_from_us / window_us)
    assert first < len(whole)
    assert bus.load_profile(window_us, start_us=first * window_us) == whole[first:]
    # Windows that do not start on a multiple of the window length too, from the earliest start allowed.
    start_us = bus.log_from_us
    assert bus.load_profile(700, start_us=start_us) == twin.load_profile(700, start_us=start_us)


def test_simbus_load_profile_refuses_windows_before_the_kept_log() -> None:
    bus = run(make_bus(7))
    with pytest.raises(ValueError, match=r"log_limit=7.*start_us >= \d+.*log_limit=None"):
        bus.load_profile(1000)  # from 0: the log no longer holds the start of the run
    with pytest.raises(ValueError, match="log_limit"):
        bus.load_profile(1000, start_us=bus.log_from_us - 1)


def test_simbus_load_profile_start_us_out_of_range() -> None:
    bus = run(make_bus(None, faults=False))
    with pytest.raises(ValueError, match="start_us"):
        bus.load_profile(1000, start_us=-1)
    with pytest.raises(ValueError, match="start_us"):
        bus.load_profile(1000, start_us=bus.now_us + 1)
    assert bus.load_profile(1000, start_us=bus.now_us) == []


def test_simbus_load_profile_from_a_start_equals_the_tail_of_the_whole_profile() -> None:
    bus = run(make_bus(None, faults=False))
    whole = bus.load_profile(1000)
    assert len(whole) == math.ceil(bus.now_us / 1000)
    assert bus.load_profile(1000, start_us=5000) == whole[5:]
    assert bus.load_profile(1000, start_us=0) == whole


def test_simbus_log_limit_none_keeps_every_entry(twin: SimBus) -> None:
    bus = run(make_bus(None))
    assert bus.log_limit is None
    assert bus.log == twin.log
    assert bus.log_dropped == 0
    assert bus.load_profile(1000) == twin.load_profile(1000)


def test_simbus_default_log_limit_keeps_a_short_run_whole(twin: SimBus) -> None:
    bus = SimBus(faults=FAULTS, rng=np.random.default_rng(7))
    assert bus.log_limit == DEFAULT_LOG_LIMIT == 100_000
    run(bus)
    assert bus.log == twin.log and bus.log_dropped == 0


@pytest.mark.parametrize("value", [0, -1, True, False, 2.0, "10"])
def test_simbus_bad_log_limit_raises_naming_it(value: object) -> None:
    with pytest.raises(ValueError, match="SimBus: log_limit must be a positive integer"):
        SimBus(log_limit=value)  # type: ignore[arg-type]


def test_simbus_log_limit_accepts_numpy_integers() -> None:
    assert SimBus(log_limit=np.int64(5)).log_limit == 5  # type: ignore[arg-type]


@pytest.mark.parametrize("overrides", [(), ("bus.faults.drop_probability=0.01",)], ids=["fault-free", "faulty"])
def test_scenario_runs_keep_the_whole_bus_log_for_their_load_profile(overrides: tuple[str, ...]) -> None:
    # The report's load profile covers the whole run, from 0: a bounded log would refuse it after a long run.
    medium = scenario_run._medium(load_scenario("rehab3", overrides))
    assert medium.log_limit is None
