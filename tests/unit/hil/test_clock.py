"""Pacer with an injected fake clock: sleeps and overrun counting, deterministic."""

from __future__ import annotations

import pytest

from hil.clock import Pacer


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 1000.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now_s += seconds + 50e-6  # every sleep overshoots by 50 us


def test_pacer_sleeps_until_sim_time_due() -> None:
    clock = FakeClock()
    pacer = Pacer(clock=clock, sleep=clock.sleep)
    pacer.start(0)
    clock.now_s += 0.0002
    lateness_s = pacer.wait_until(1000)  # due at +1 ms
    assert clock.sleeps == [pytest.approx(0.0008)]
    assert lateness_s == pytest.approx(50e-6)
    assert pacer.stats()["overruns"] == 0


def test_pacer_counts_late_ticks_beyond_slack() -> None:
    clock = FakeClock()
    pacer = Pacer(slack_us=500, clock=clock, sleep=clock.sleep)
    pacer.start(10_000)
    clock.now_s += 0.0004
    assert pacer.check(10_000) == pytest.approx(0.0004)  # 400 us late: within slack
    clock.now_s += 0.0003
    assert pacer.wait_until(10_000) == pytest.approx(0.0007)  # 700 us late: an overrun, no sleep
    assert pacer.check(10_100) == pytest.approx(0.0006)  # 600 us late: an overrun
    stats = pacer.stats()
    assert clock.sleeps == []
    assert stats["ticks"] == 3
    assert stats["overruns"] == 2
    assert stats["max_lateness_us"] == pytest.approx(700.0)


def test_pacer_rate_scales_wall_time() -> None:
    clock = FakeClock()
    pacer = Pacer(rate=2.0, clock=clock, sleep=clock.sleep)
    pacer.start(0)
    assert pacer.wall_time_s(1_000_000) == pytest.approx(1000.5)


def test_pacer_starts_lazily_at_first_wait() -> None:
    clock = FakeClock()
    pacer = Pacer(clock=clock, sleep=clock.sleep)
    assert not pacer.started
    pacer.wait_until(5000)
    assert pacer.started and clock.sleeps == []


@pytest.mark.parametrize("kwargs", [{"slack_us": -1}, {"rate": 0.0}, {"rate": float("inf")}])
def test_pacer_rejects_bad_arguments(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        Pacer(**kwargs)  # type: ignore[arg-type]


def test_pacer_wait_for_hands_the_time_left_to_the_wait_function() -> None:
    clock = FakeClock()
    pacer = Pacer(clock=clock, sleep=clock.sleep)
    pacer.start(0)
    clock.now_s += 0.0003
    asked: list[float] = []

    def woken_by_input_after_half(timeout_s: float) -> bool:
        asked.append(timeout_s)
        clock.now_s += timeout_s / 2
        return True

    assert pacer.remaining_s(1000) == pytest.approx(0.0007)
    assert pacer.wait_for(1000, woken_by_input_after_half) is True
    assert asked == [pytest.approx(0.0007)]
    stats = pacer.stats()
    assert stats["sleeps"] == 1 and stats["slept_s"] == pytest.approx(0.00035)  # the time the wait took
    assert stats["ticks"] == 0 and clock.sleeps == []  # no tick recorded, no blind sleep


def test_pacer_wait_for_does_not_wait_when_due() -> None:
    clock = FakeClock()
    pacer = Pacer(clock=clock, sleep=clock.sleep)
    pacer.start(0)
    clock.now_s += 0.002

    def never(timeout_s: float) -> bool:
        raise AssertionError("must not wait for an instant already due")

    assert pacer.remaining_s(1000) == pytest.approx(-0.001)
    assert pacer.wait_for(1000, never) is False
    assert pacer.stats()["sleeps"] == 0
