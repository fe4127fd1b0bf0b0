"""``EposDrive._take_inbound``'s short cut for a single frame on no identifier it looks at gives the general path's result.

A timed medium hands most frames over one at a time (another node's TxPDO, say), which the intake counts as ignored
without its set-up. Checked here, for every frame of the intake test's catalogue alone, due now or stamped a tick
later, in each NMT state: what the general path (every due frame through ``_dispatch``) gives, and that the short cut
is taken for another node's PDO, for an own RxPDO and for a SYNC in Operational (it skips ``_dispatch``). And ``EposDrive.latches_only``, which hands a PDO frame in
Operational to ``PdoService.latches_only_operational``: what ``PdoService.latches_only`` says, for the same frames.
"""

from __future__ import annotations

import pytest

from epos import EposDrive
from epos.cia301.nmt import NmtState
from epos.frames import CanFrame

from .test_frame_path import TICK_US
from .test_s9drive_intake import _CATALOGUE, _build, _observed, _take_alike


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
    _take_alike(fast, general, t)
    assert _observed(fast, []) == _observed(general, [])


def test_a_pdo_alone_is_counted_or_latched_without_dispatch(monkeypatch: pytest.MonkeyPatch) -> None:
    drive, t = _build()

    def refuse(*_args: object) -> None:
        raise AssertionError("dispatched")

    monkeypatch.setattr(EposDrive, "_dispatch", refuse)
    ignored = drive.frames_ignored
    drive.receive(CanFrame(0x182, bytes(6), timestamp_us=t))
    drive._take_inbound(t, [])
    assert drive.frames_ignored == ignored + 1 and not drive._inbound
    drive.receive(CanFrame(0x201, bytes([0x0F, 0x00, 0x2C, 0x01]), timestamp_us=t))  # own RxPDO 1: latched
    drive._take_inbound(t, [])
    assert drive.frames_ignored == ignored + 1 and not drive._inbound and list(drive.pdo._sync_rx) == [1]
    drive.receive(CanFrame(0x080, b"", timestamp_us=t))  # a SYNC alone: the latched RxPDO applied, TxPDOs sampled
    made: list[CanFrame] = []
    drive._take_inbound(t, made)
    assert not drive._inbound and not drive.pdo._sync_rx and made and all(f.timestamp_us == t for f in made)


@pytest.mark.parametrize("state", [NmtState.OPERATIONAL, NmtState.PRE_OPERATIONAL, NmtState.STOPPED])
def test_latches_only_asks_the_pdo_service_as_its_general_query(state: NmtState) -> None:
    # The drive hands an Operational PDO frame to PdoService.latches_only_operational, the general query's checks made:
    # for each catalogue frame (and its remote and short forms), what PdoService.latches_only says where the drive
    # leaves the verdict to the PDO service.
    drive, _ = _build()
    drive.nmt.state = state
    frames = list(_CATALOGUE)
    frames += [CanFrame(f.can_id, f.data[:1], True, f.extended, 1, 0, f.error) for f in _CATALOGUE]
    frames += [CanFrame(f.can_id, f.data[:1], False, f.extended, None, 0, f.error) for f in _CATALOGUE]
    seen = 0
    for frame in frames:
        if frame.extended or frame.error:
            assert drive.latches_only(frame)
        elif state is NmtState.OPERATIONAL and frame.can_id in drive.pdo.can_ids:
            seen += 1
            assert drive.pdo.latches_only_operational(frame) is drive.pdo.latches_only(frame), frame
            assert drive.latches_only(frame) is drive.pdo.latches_only(frame), frame
    assert seen or state is not NmtState.OPERATIONAL
