"""A controlword written again with the value of the last write (a cyclic host's every write) takes short cuts.

- ``DeviceStateMachine.write_controlword`` of the value written last only latches it again; these tests hold it
  to the checked path (taken by an ``int`` subclass, for which the short cut does not apply) over random
  sequences of writes, advances, faults and resets, and check the CiA 402 edges it must keep: a repeated write is
  still a command (one refused before may succeed now), a held bit 7 is no new fault reset;
- each mode's ``controlword_bit4`` is bit 4 of the last write it saw, and a write with bit 4 at that level
  changes nothing in the mode (``EposDrive`` then does not hand the write to the modes): checked on random
  histories of writes, samples, resets and aborts.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from enum import Enum
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from epos.cia402.homing import HomingMode, HomingParameters
from epos.cia402.interpolated_position import InterpolatedPositionMode, IpmLimits
from epos.cia402.profile_position import PositionProfileParameters, ProfilePositionMode
from epos.cia402.state_machine import DeviceStateMachine
from epos.cia402.words import State402
from epos.control.motion_profile import ProfileShape

TICK_US = 100
# The commands, fault reset, halt and bit 4 of the host sequences, each likely to be written twice in a row.
CONTROLWORDS = (0x0000, 0x0002, 0x0006, 0x0007, 0x000F, 0x001F, 0x003F, 0x010F, 0x0080, 0x008F, 0x011F, 0xFFFF)


class Checked(int):
    """An ``int`` that ``write_controlword``'s short cut (``type(value) is int``) does not take."""


# -- the state machine ----------------------------------------------------------------------------------------

operations = st.lists(
    st.one_of(
        st.tuples(st.just("write"), st.sampled_from(CONTROLWORDS)),
        st.tuples(st.just("repeat"), st.just(0)),
        st.tuples(st.just("advance"), st.tuples(st.integers(0, 25), st.booleans(), st.booleans(), st.booleans(),
                                                 st.booleans())),  # fmt: skip
        st.tuples(st.just("fault"), st.booleans()),
        st.tuples(st.just("reset"), st.just(0)),
    ),
    max_size=60,
)


def _observed(sm: DeviceStateMachine) -> tuple[Any, ...]:
    return (
        sm.state, sm.transition_log, sm.controlword, sm.state_since_us, sm.next_deadline_us(),
        sm.statusword(remote=False), sm.statusword(remote=True, extra=0x1400), sm.quick_stop_ramp_done,
    )  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(ops=operations)
def test_a_repeated_controlword_does_what_the_checked_write_does(ops: list[tuple[str, Any]]) -> None:
    short, checked = DeviceStateMachine(), DeviceStateMachine()
    now = 0
    for sm in (short, checked):
        sm.boot(now)
    for kind, arg in ops:
        if kind in ("write", "repeat"):
            value = short.controlword if kind == "repeat" else arg
            short.write_controlword(value)
            checked.write_controlword(Checked(value))
        elif kind == "advance":
            steps, quick_stop_done, reaction_done, enable_allowed, fault_present = arg
            now += steps * TICK_US
            for sm in (short, checked):
                sm.advance(now, quick_stop_done=quick_stop_done, fault_reaction_done=reaction_done,
                           enable_allowed=enable_allowed, fault_present=fault_present)  # fmt: skip
        elif kind == "fault":
            for sm in (short, checked):
                if sm.state is not State402.START:
                    sm.raise_fault(arg)
        else:
            for sm in (short, checked):
                sm.reset()
                sm.boot(now)
        assert _observed(short) == _observed(checked)


def test_a_repeated_enable_is_a_command_again() -> None:
    sm = DeviceStateMachine()
    sm.boot(0)
    for value, t in ((0x0006, 100), (0x0007, 200)):
        sm.write_controlword(value)
        sm.advance(t)
    assert sm.state is State402.SWITCHED_ON
    sm.write_controlword(0x000F)
    sm.advance(300, enable_allowed=False)  # refused and consumed
    assert sm.state is State402.SWITCHED_ON and sm.next_deadline_us() is None
    sm.write_controlword(0x000F)  # the same value: latched again
    assert sm.next_deadline_us() == 300
    sm.advance(400)
    assert sm.state is State402.REFRESH


def test_a_held_fault_reset_bit_is_no_new_edge() -> None:
    sm = DeviceStateMachine()
    sm.boot(0)
    sm.raise_fault(False)
    sm.advance(100)
    assert sm.state is State402.FAULT
    sm.write_controlword(0x0080)
    sm.advance(200, fault_present=True)  # the edge is used up: the fault is still there
    sm.write_controlword(0x0080)
    sm.advance(300)
    assert sm.state is State402.FAULT  # bit 7 held at 1: no edge
    sm.write_controlword(0x0000)
    sm.write_controlword(0x0080)
    sm.advance(400)
    assert sm.state is State402.SWITCH_ON_DISABLED and sm.last_transition == 15


def test_the_statusword_is_the_states_pattern_in_every_state() -> None:
    sm = DeviceStateMachine()
    assert sm.statusword(remote=False) == int(State402.START)
    sm.boot(0)
    seen = {sm.state}
    t = 0
    for value in (0x0006, 0x0007, 0x000F, None, None, 0x0002, 0x000F, 0x0000):
        if value is not None:
            sm.write_controlword(value)
        t += 1_000  # the enable sequence takes one step each
        sm.advance(t)
        seen.add(sm.state)
        assert sm.statusword(remote=True, extra=0x0400) == int(sm.state) | 0x0200 | 0x0400
    sm.raise_fault(True)
    seen.add(sm.state)
    assert sm.statusword(remote=False) == int(State402.FAULT_REACTION_ACTIVE_DISABLED)
    sm.advance(t)
    seen.add(sm.state)
    assert sm.statusword(remote=False) == int(State402.FAULT)
    unseen = {State402.START, State402.NOT_READY_TO_SWITCH_ON, State402.FAULT_REACTION_ACTIVE_ENABLED}
    assert seen == set(State402) - unseen


# -- the modes ------------------------------------------------------------------------------------------------


def state_of(value: Any) -> Any:
    """Everything ``value`` holds, as nested tuples (objects by their slots or attributes)."""
    if value is None or isinstance(value, (bool, int, float, str, bytes, Enum)):
        return value
    if isinstance(value, (tuple, list, deque)):
        return tuple(state_of(item) for item in value)
    slots = [name for cls in type(value).__mro__ for name in getattr(cls, "__slots__", ())]
    names = slots or sorted(vars(value))
    held = tuple((name, state_of(getattr(value, name))) for name in names if hasattr(value, name))
    return (type(value).__name__, held)


def _holds_for_repeats(mode: Any, rng: st.DataObject) -> None:
    """A write with bit 4 at ``controlword_bit4`` (whatever its other bits) changes nothing in the mode."""
    other = rng.draw(st.sampled_from(CONTROLWORDS)) & ~0x0010
    twin = copy.deepcopy(mode)
    before = state_of(twin)
    written = other | (0x0010 if twin.controlword_bit4 else 0)
    if isinstance(twin, ProfilePositionMode):
        twin.controlword_written(written, accept=rng.draw(st.booleans()))
    else:
        twin.controlword_written(written)
    assert state_of(twin) == before


PPM_PARAMS = PositionProfileParameters(
    velocity=100.0, acceleration=1000.0, deceleration=1000.0, shape=ProfileShape.TRAPEZOIDAL, window=0.5,
    window_time_ms=2,
)
HOMING_PARAMS = HomingParameters(34, 2 * math.pi, 0.2 * math.pi, 20 * math.pi, 0.0, 0.5)
IPM_LIMITS = IpmLimits(
    warning_velocity=math.inf, max_velocity=50.0, warning_acceleration=math.inf, max_acceleration=math.inf,
    deceleration=100.0, underflow_warning=4, overflow_warning=60,
)
mode_steps = st.lists(st.tuples(st.sampled_from(("write", "step", "reset", "other")), st.sampled_from(CONTROLWORDS)),
                      max_size=40)  # fmt: skip


@settings(max_examples=150, deadline=None)
@given(steps=mode_steps, data=st.data())
def test_profile_position_changes_nothing_on_a_write_at_its_bit4(
    steps: list[tuple[str, int]], data: st.DataObject
) -> None:
    mode = ProfilePositionMode()
    controlword, target = 0x000F, 0
    for kind, value in steps:
        if kind == "write":
            controlword = value
            mode.controlword_written(value, accept=data.draw(st.booleans()))
            assert mode.controlword_bit4 is bool(value & 0x0010)
        elif kind == "step":
            target = data.draw(st.integers(-200, 200))
            mode.step(controlword, target, mode.demand_position, PPM_PARAMS, 1.0)
        elif kind == "reset":
            mode.reset(data.draw(st.floats(-10.0, 10.0)))
        _holds_for_repeats(mode, data)


@settings(max_examples=150, deadline=None)
@given(steps=mode_steps, data=st.data())
def test_homing_changes_nothing_on_a_write_at_its_bit4(
    steps: list[tuple[str, int]], data: st.DataObject
) -> None:
    mode = HomingMode()
    controlword = 0x000F
    for kind, value in steps:
        if kind == "write":
            controlword = value
            mode.controlword_written(value)
            assert mode.controlword_bit4 is bool(value & 0x0010)
        elif kind == "step":
            index = data.draw(st.none() | st.just(mode.demand_position))
            mode.step(controlword, mode.demand_position, 0, index, 0.0, HOMING_PARAMS)
        elif kind == "reset":
            mode.reset(data.draw(st.floats(-10.0, 10.0)))
        else:
            mode.shift(data.draw(st.floats(-1.0, 1.0)))
        _holds_for_repeats(mode, data)


@settings(max_examples=150, deadline=None)
@given(steps=mode_steps, data=st.data())
def test_interpolated_position_changes_nothing_on_a_write_at_its_bit4(
    steps: list[tuple[str, int]], data: st.DataObject
) -> None:
    mode = InterpolatedPositionMode()
    mode.buffer_clear(1)
    controlword = 0x000F
    for kind, value in steps:
        if kind == "write":
            controlword = value
            mode.controlword_written(value)
            assert mode.controlword_bit4 is bool(value & 0x0010)
        elif kind == "step":
            for _ in range(data.draw(st.integers(0, 3))):
                record = data.draw(st.tuples(st.floats(-1.0, 1.0), st.floats(-100.0, 100.0), st.integers(0, 3)))
                mode.push(*record)
            mode.step(controlword, IPM_LIMITS)
        elif kind == "reset":
            mode.reset(data.draw(st.floats(-10.0, 10.0)))
        else:
            data.draw(st.sampled_from((mode.deactivate, lambda: mode.buffer_clear(0), lambda: mode.buffer_clear(1))))()
        _holds_for_repeats(mode, data)
