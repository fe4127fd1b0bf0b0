"""The properties themselves can fail: each check of harness.Watched catches the fault it is for."""

from __future__ import annotations

import random

import pytest

from epos.cia402.words import State402
from epos.frames import CanFrame

from .harness import NODE_ID, TICK_US, FrameSource, PropertyViolation, Watched


def test_an_exception_in_the_core_is_reported_with_the_frames(monkeypatch: pytest.MonkeyPatch) -> None:
    w = Watched()

    def broken(*_args: object, **_kwargs: object) -> list[CanFrame]:
        raise ZeroDivisionError("planted")

    monkeypatch.setattr(w.drive.sdo, "advance", broken)
    with pytest.raises(PropertyViolation, match=r"ZeroDivisionError left the drive core(.|\n)*pending: .*605"):
        w.step(TICK_US, [CanFrame(0x600 + NODE_ID, bytes(8))])


def test_a_value_outside_its_limits_is_caught() -> None:
    w = Watched()
    w.drive.store.set(0x1600, 0, 9)  # the EDS limits the mapping count to 0..8
    with pytest.raises(PropertyViolation, match=r"0x1600:00 .*outside \[0, 8\]"):
        w.check_dictionary()


def test_a_value_of_the_wrong_type_is_caught() -> None:
    w = Watched()
    w.drive.store.set(0x6040, 0, b"\x00\x00")
    with pytest.raises(PropertyViolation, match="0x6040:00 .*not an integer"):
        w.check_dictionary()


def test_an_illegal_transition_is_caught() -> None:
    w = Watched()
    sm = w.drive.state_machine
    sm._enter(State402.OPERATION_ENABLED, 2, w.now_us)  # 2 leads to Ready to Switch On, not here
    with pytest.raises(PropertyViolation, match="transition 2 taken as SWITCH_ON_DISABLED -> OPERATION_ENABLED"):
        w.check_state()


def test_an_answer_in_stopped_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    w = Watched()
    w.step(TICK_US, [CanFrame(0, bytes([0x02, NODE_ID]))])
    advance = w.drive.advance

    def chatty(now_us: int) -> list[CanFrame]:
        return [*advance(now_us), CanFrame(0x580 + NODE_ID, bytes(8), timestamp_us=now_us)]

    monkeypatch.setattr(w.drive, "advance", chatty)
    with pytest.raises(PropertyViolation, match="in NMT Stopped"):
        w.step(TICK_US, [CanFrame(0x600 + NODE_ID, bytes(8))])


def test_an_answer_on_another_nodes_sdo_identifier_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    w = Watched()
    advance = w.drive.advance
    monkeypatch.setattr(w.drive, "advance", lambda now_us: [*advance(now_us), CanFrame(0x581, bytes(8))])
    with pytest.raises(PropertyViolation, match="another node's SDO identifier"):
        w.step(TICK_US)


def test_the_frame_source_is_a_function_of_its_seed() -> None:
    a = list(FrameSource(random.Random(42)).steps(300))
    b = list(FrameSource(random.Random(42)).steps(300))
    c = list(FrameSource(random.Random(43)).steps(300))
    assert a == b and a != c
    families = {f.can_id & 0x780 for _, frames in a for f in frames}
    assert {0x000, 0x600, 0x080, 0x700} <= families  # NMT, SDO, SYNC/EMCY range, error control all drawn
