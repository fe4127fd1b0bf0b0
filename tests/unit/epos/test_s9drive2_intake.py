"""``EposDrive._take_inbound``'s short cut for a single frame on no identifier it looks at gives the general path's result.

A timed medium hands most frames over one at a time (another node's TxPDO, say), which the intake counts as ignored
without its set-up. Checked here, for every frame of the intake test's catalogue alone, due now or stamped a tick
later, in each NMT state: what the general path (every due frame through ``_dispatch``) gives, and that the short cut
is taken for another node's PDO (it skips ``_dispatch``).
"""

from __future__ import annotations

import pytest

from epos import EposDrive
from epos.cia301.nmt import NmtState
from epos.frames import CanFrame

from .test_frame_path import TICK_US
from .test_s9drive_intake import _CATALOGUE, _build, _general_take, _observed


@pytest.mark.parametrize("state", [NmtState.OPERATIONAL, NmtState.PRE_OPERATIONAL, NmtState.STOPPED])
@pytest.mark.parametrize("later", [False, True])
@pytest.mark.parametrize("frame", _CATALOGUE)
def test_one_frame_alone_gives_what_dispatching_it_gives(frame: CanFrame, later: bool, state: NmtState) -> None:
    fast, t = _build()
    general, _ = _build()
    for drive in (fast, general):
        drive.nmt.state = state
        stamp = t + (TICK_US if later else 0)
        drive.receive(CanFrame(frame.can_id, frame.data, frame.rtr, frame.extended, frame.dlc, stamp, frame.error))
    fast_out: list[CanFrame] = []
    general_out: list[CanFrame] = []
    fast._take_inbound(t, fast_out)
    _general_take(general, t, general_out)
    assert _observed(fast, fast_out) == _observed(general, general_out)
    assert fast.advance(t) == general.advance(t)
    assert _observed(fast, []) == _observed(general, [])


def test_another_nodes_pdo_alone_is_counted_without_dispatch(monkeypatch: pytest.MonkeyPatch) -> None:
    drive, t = _build()

    def refuse(*_args: object) -> None:
        raise AssertionError("dispatched")

    monkeypatch.setattr(EposDrive, "_dispatch", refuse)
    ignored = drive.frames_ignored
    drive.receive(CanFrame(0x182, bytes(6), timestamp_us=t))
    drive._take_inbound(t, [])
    assert drive.frames_ignored == ignored + 1 and not drive._inbound
