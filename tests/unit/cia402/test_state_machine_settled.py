"""DeviceStateMachine.settled: the drive skips advance() on the ticks where it says nothing can change."""

from __future__ import annotations

import copy
import itertools

import pytest

from epos.cia402.words import State402 as S

from .test_state_machine import FAULT_RESET as FAULT_RESET_CW
from .test_state_machine import HOST_CONTROLWORDS, MEASURE_INIT_US, TICK_US, reach

REPORTS = [
    dict(zip(("quick_stop_done", "fault_reaction_done", "enable_allowed", "fault_present"), flags, strict=True))
    for flags in itertools.product((False, True), repeat=4)
]


def _observable(machine: object) -> tuple[object, ...]:
    m = machine
    return (m.state, m.transition_log, m.state_since_us, m.quick_stop_ramp_done, m.next_deadline_us(), m.statusword(remote=False))  # type: ignore[attr-defined]


STATES = (
    S.START,
    S.SWITCH_ON_DISABLED,
    S.READY_TO_SWITCH_ON,
    S.SWITCHED_ON,
    S.REFRESH,
    S.MEASURE_INIT,
    S.OPERATION_ENABLED,
    S.QUICK_STOP_ACTIVE,
    S.FAULT_REACTION_ACTIVE_DISABLED,
    S.FAULT,
    S.FAULT_REACTION_ACTIVE_ENABLED,
)


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("controlword", (None, *HOST_CONTROLWORDS))
@pytest.mark.parametrize("dt_us", (0, TICK_US, MEASURE_INIT_US))
def test_settled_means_advance_changes_nothing_whatever_the_reports(state: S, controlword: int | None, dt_us: int) -> None:
    rig = reach(state)
    if controlword is not None:
        rig.machine.write_controlword(controlword)
    now = rig.now_us + dt_us
    probe = copy.deepcopy(rig.machine)
    if not probe.settled(now):
        return
    before = _observable(probe)
    for reports in REPORTS:
        machine = copy.deepcopy(probe)
        machine.advance(now, **reports)
        assert _observable(machine) == before, (state, controlword, dt_us, reports)


def test_settled_is_false_where_work_is_due() -> None:
    rig = reach(S.SWITCH_ON_DISABLED)
    assert rig.machine.settled(rig.now_us)
    rig.machine.write_controlword(0x0006)
    assert not rig.machine.settled(rig.now_us)  # a controlword to apply
    refresh = reach(S.REFRESH)
    assert refresh.machine.settled(refresh.now_us + TICK_US)
    assert not refresh.machine.settled(refresh.now_us + 1_000)  # the end of Refresh is due
    for state in (S.QUICK_STOP_ACTIVE, S.FAULT_REACTION_ACTIVE_ENABLED, S.FAULT_REACTION_ACTIVE_DISABLED):
        rig = reach(state)
        assert not rig.machine.settled(rig.now_us)  # depends on the caller's reports


def test_settled_refuses_time_going_backwards() -> None:
    rig = reach(S.SWITCH_ON_DISABLED)
    rig.machine.settled(rig.now_us + TICK_US)
    with pytest.raises(ValueError, match="backwards"):
        rig.machine.settled(rig.now_us)


# -- settled_through / take_time: several ticks taken at once (the drives' quiet stretches) --------------------------


def _consumed(machine: object) -> tuple[object, ...]:
    """What `_observable` sees, and whether a controlword still waits (the next tick would act on it)."""
    return (*_observable(machine), machine._command_pending)  # type: ignore[attr-defined]


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize(
    "writes", ((), *((cw,) for cw in HOST_CONTROLWORDS), (0x0000, FAULT_RESET_CW), (0x000F, 0x000F))
)
@pytest.mark.parametrize("ticks", (1, 3, MEASURE_INIT_US // TICK_US + 1))
def test_settled_through_then_take_time_equals_advancing_at_each_tick(
    state: S, writes: tuple[int, ...], ticks: int
) -> None:
    rig = reach(state)
    for controlword in writes:
        rig.machine.write_controlword(controlword)
    now = rig.now_us + TICK_US
    last = now + (ticks - 1) * TICK_US
    probe = copy.deepcopy(rig.machine)
    if not probe.settled_through(now, last):
        return
    taken = copy.deepcopy(probe)
    taken.take_time(last)
    for reports in REPORTS:
        machine = copy.deepcopy(probe)
        for t in range(now, last + 1, TICK_US):
            machine.advance(t, **reports)
        assert _consumed(machine) == _consumed(taken), (state, writes, ticks, reports)


def test_a_rewrite_of_the_command_in_force_leaves_the_ticks_settled_and_is_consumed() -> None:
    rig = reach(S.OPERATION_ENABLED)
    machine = rig.machine
    machine.write_controlword(0x000F)  # a cyclic host's every write: Enable Operation again
    now = rig.now_us + TICK_US
    assert not machine.settled(now)  # advance has it to consume
    assert machine.settled_through(now, now + 900)  # but applying it changes nothing
    machine.take_time(now + 900)
    assert machine.settled(now + 1000)  # consumed, as the tick at `now` would have
    assert machine.state is S.OPERATION_ENABLED


def test_a_command_that_changes_the_state_or_a_fault_reset_is_not_settled_through() -> None:
    rig = reach(S.OPERATION_ENABLED)
    rig.machine.write_controlword(0x0006)  # Shutdown: transition 8
    assert not rig.machine.settled_through(rig.now_us + TICK_US, rig.now_us + TICK_US)
    fault = reach(S.FAULT)
    fault.machine.write_controlword(0x0000)
    fault.machine.write_controlword(FAULT_RESET_CW)  # a rising edge of bit 7: transition 15
    assert not fault.machine.settled_through(fault.now_us + TICK_US, fault.now_us + TICK_US)
    ready = reach(S.READY_TO_SWITCH_ON)
    ready.machine.write_controlword(0x000F)  # Enable Operation from Ready: 3 then 4
    assert not ready.machine.settled_through(ready.now_us + TICK_US, ready.now_us + TICK_US)
