"""DeviceStateMachine.settled: the drive skips advance() on the ticks where it says nothing can change."""

from __future__ import annotations

import copy
import itertools

import pytest

from epos.cia402.words import State402 as S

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
