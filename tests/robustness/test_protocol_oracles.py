"""Explicit oracles for NMT, RxPDO/TxPDO, SYNC and node guarding: what the EPOS2 answers (reference 3.3,
5.4, 6.1-6.4), case by case and exhaustively where the space is small; and noise invariance: frames that
are not for the drive change nothing at all.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from epos.cia301.nmt import NmtState
from epos.cia402.words import State402
from epos.frames import CanFrame

from .harness import NODE_ID, OTHER_NODES, TICK_US, FrameSource, Mix, Watched, initiate

# Generation is cheap; these health checks would only trip on a slow machine.
SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]

EMCY = 0x080 + NODE_ID
HB = 0x700 + NODE_ID
RX = 0x600 + NODE_ID
TX = 0x580 + NODE_ID

_NMT_TARGET = {
    0x01: NmtState.OPERATIONAL,
    0x02: NmtState.STOPPED,
    0x80: NmtState.PRE_OPERATIONAL,
    0x81: NmtState.PRE_OPERATIONAL,
    0x82: NmtState.PRE_OPERATIONAL,
}
_ENTER = {NmtState.PRE_OPERATIONAL: 0x80, NmtState.OPERATIONAL: 0x01, NmtState.STOPPED: 0x02}


def _sdo(w: Watched, data: bytes) -> bytes:
    answers = [f.data for f in w.step(TICK_US, [CanFrame(RX, data)]) if f.can_id == TX]
    assert len(answers) == 1
    return answers[0]


def _write(w: Watched, index: int, sub: int, value: int, size: int) -> None:
    answer = _sdo(w, initiate(0x23 | (4 - size) << 2, index, sub, value.to_bytes(size, "little")))
    assert answer[0] == 0x60, f"0x{index:04X}:{sub:02X} = {value}: {answer.hex(' ')}"


def _nmt(w: Watched, cs: int, node: int = NODE_ID) -> list[CanFrame]:
    return w.step(TICK_US, [CanFrame(0, bytes([cs, node]))])


# -- NMT ------------------------------------------------------------------------------------------------------


def test_nmt_every_command_byte_length_and_address_from_every_state() -> None:
    """Exactly the five commands, as 2-byte frames for this node or all (node 0), act; anything else is
    ignored without an answer. A reset is answered by the boot-up frame (0x700 + node, 0x00)."""
    w = Watched()
    others = (1, 4, 6, 127, 128, 255)
    checked = 0
    for cs in range(256):
        for start in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL, NmtState.STOPPED):
            other = random.Random(cs).choice(others)
            for node, length in [(NODE_ID, 2), (0, 2), (other, 2), (NODE_ID, 0), (NODE_ID, 1), (NODE_ID, 3), (0, 8)]:
                _nmt(w, _ENTER[start])
                assert w.drive.nmt.state is start
                data = (bytes([cs, node]) + bytes(range(0xA0, 0xA6)))[:length]
                out = w.step(TICK_US, [CanFrame(0, data)])
                acts = length == 2 and node in (0, NODE_ID) and cs in _NMT_TARGET
                expected_state = _NMT_TARGET[cs] if acts else start
                assert w.drive.nmt.state is expected_state, (hex(cs), node, length, start)
                if acts and cs in (0x81, 0x82):
                    expected = [(HB, b"\x00")]  # the boot-up frame
                elif acts and cs == 0x01 and start is not NmtState.OPERATIONAL:
                    # Entering Operational sends the event-driven TxPDO1 (statusword) once.
                    expected = [(0x180 + NODE_ID, int(w.drive.store.get(0x6041, 0)).to_bytes(2, "little"))]
                else:
                    expected = []
                assert [(f.can_id, f.data) for f in out] == expected, (hex(cs), node, length, start, out)
                checked += 1
    assert checked == 256 * 3 * 7
    # A remote frame on 0x000 is not a command.
    _nmt(w, 0x80)
    assert w.step(TICK_US, [CanFrame(0, b"", rtr=True, dlc=2)]) == [] and w.drive.nmt.state is NmtState.PRE_OPERATIONAL


# -- RxPDO ----------------------------------------------------------------------------------------------------

# The default RxPDO mappings (reference 3.1): RxPDO1 controlword; 2 controlword + mode; 3 controlword +
# target position; 4 controlword + target velocity. Sizes in bytes.
_RPDO_SIZE = {1: 2, 2: 3, 3: 6, 4: 6}
_RPDO_SECOND = {2: (0x6060, 0, 1), 3: (0x607A, 0, 4), 4: (0x60FF, 0, 4)}


@pytest.mark.parametrize("state", [NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL, NmtState.STOPPED], ids=lambda s: s.name)
@pytest.mark.parametrize("number", [1, 2, 3, 4])
def test_rxpdo_every_length_in_every_nmt_state(state: NmtState, number: int) -> None:
    """Operational: a frame shorter than the mapping is not processed and raises EMCY 0x8210 (register
    0x11) and the fault reaction; one of the mapping's length or longer is applied from its first bytes.
    Pre-operational and Stopped: no effect, no answer."""
    size = _RPDO_SIZE[number]
    cob = 0x100 + 0x100 * number + NODE_ID
    for length in range(9):
        w = Watched()
        if state is not NmtState.PRE_OPERATIONAL:
            _nmt(w, _ENTER[state])
        payload = bytes([0x06, 0x00, 0x01, 0x10, 0x20, 0x30, 0x40, 0x50])[:length]  # controlword 0x0006, mode 1
        before = {k: w.drive.store.stored(*k) for k in [(0x6040, 0), (0x6060, 0), (0x607A, 0), (0x60FF, 0)]}
        out = w.step(TICK_US, [CanFrame(cob, payload)])
        emcy = [f for f in out if f.can_id == EMCY]
        after = {k: w.drive.store.stored(*k) for k in before}
        if state is not NmtState.OPERATIONAL:
            assert out == [] and after == before, (length, out)
        elif length < size:
            assert [f.data for f in emcy] == [bytes([0x10, 0x82, 0x11, 0, 0, 0, 0, 0])], (length, out)
            assert after == before
            assert w.drive.state_machine.state in (State402.FAULT_REACTION_ACTIVE_DISABLED, State402.FAULT)
            assert w.drive.store.stored(0x1003, 1) == 0x8210
        else:
            assert emcy == [], (length, out)
            assert after[(0x6040, 0)] == 0x0006
            if number in _RPDO_SECOND:
                index, sub, n = _RPDO_SECOND[number]
                assert after[(index, sub)] == int.from_bytes(payload[2 : 2 + n], "little", signed=True)
            w.step(TICK_US)
            assert w.drive.state_machine.state is State402.READY_TO_SWITCH_ON  # the controlword acted


@pytest.mark.parametrize("disable", ["count 0", "COB-ID bit 31"])
def test_unmapped_or_invalid_rxpdo_is_ignored_at_any_length(disable: str) -> None:
    w = Watched()
    if disable == "count 0":
        _write(w, 0x1600, 0, 0, 1)
    else:
        _write(w, 0x1400, 1, (1 << 31) | (0x200 + NODE_ID), 4)
    _nmt(w, 0x01)
    for length in range(9):
        assert w.step(TICK_US, [CanFrame(0x200 + NODE_ID, bytes(length))]) == []
    assert w.drive.state_machine.state is State402.SWITCH_ON_DISABLED


def test_rxpdo_remote_frames_and_other_nodes_rxpdos_are_ignored() -> None:
    w = Watched()
    _nmt(w, 0x01)
    for number in range(4):
        for length in range(9):
            assert w.step(TICK_US, [CanFrame(0x200 + 0x100 * number + NODE_ID, b"", rtr=True, dlc=length)]) == []
            for other in OTHER_NODES:
                assert w.step(TICK_US, [CanFrame(0x200 + 0x100 * number + other, bytes(length))]) == []
    assert w.drive.state_machine.state is State402.SWITCH_ON_DISABLED


def test_synchronous_rxpdo_takes_effect_at_the_next_sync_only() -> None:
    w = Watched()
    _write(w, 0x1400, 2, 1, 1)
    _nmt(w, 0x01)
    w.step(TICK_US, [CanFrame(0x200 + NODE_ID, b"\x06\x00")])
    w.step(TICK_US)
    assert w.drive.store.stored(0x6040, 0) == 0
    w.step(TICK_US, [CanFrame(0x080)])
    assert w.drive.store.stored(0x6040, 0) == 0x0006


@pytest.mark.parametrize("index", [0x1400, 0x1403, 0x1800, 0x1802])
@pytest.mark.parametrize("can_id", [0x000, 0x07F, 0x101, 0x180, 0x581, 0x5FF, 0x601, 0x67F, 0x6E0, 0x701, 0x77F, 0x7FF])
def test_pdo_cob_id_on_a_restricted_can_id_is_refused(index: int, can_id: int) -> None:
    """CiA 301 restricted CAN-IDs: a valid PDO may not use them (0x06090030); as an invalid PDO (bit 31) it may."""
    w = Watched()
    # First make the PDO invalid, so that the identifier may change at all.
    base = int(w.drive.store.stored(index, 1))
    _write(w, index, 1, base | 1 << 31, 4)
    answer = _sdo(w, initiate(0x23, index, 1, can_id.to_bytes(4, "little")))
    assert answer == bytes([0x80]) + index.to_bytes(2, "little") + bytes([1]) + (0x06090030).to_bytes(4, "little")
    _write(w, index, 1, can_id | 1 << 31, 4)
    _write(w, index, 1, (0x2A0 if index < 0x1800 else 0x1A0) | (base & 1 << 30), 4)  # a free identifier is taken


# -- TxPDO, SYNC ----------------------------------------------------------------------------------------------


def test_data_frame_on_own_txpdo_cob_id_raises_emcy_0x8150_and_remote_request_is_refused() -> None:
    w = Watched()
    _nmt(w, 0x01)
    out = w.step(TICK_US)  # the event-driven TxPDO1 (statusword) goes out once on entering Operational
    assert [f.can_id for f in out] == [0x180 + NODE_ID] or out == []
    # TxPDO1 has COB-ID bit 30 set: no remote requests.
    assert w.step(TICK_US, [CanFrame(0x180 + NODE_ID, b"", rtr=True, dlc=2)]) == []
    out = w.step(TICK_US, [CanFrame(0x180 + NODE_ID, b"\x00\x00")])
    assert [f.data[:3] for f in out if f.can_id == EMCY] == [bytes([0x50, 0x81, 0x11])]


@pytest.mark.parametrize("sync", [b"", b"\x01", b"\xff"], ids=["no counter", "counter 1", "counter 255"])
def test_sync_with_and_without_counter_samples_synchronous_txpdos(sync: bytes) -> None:
    w = Watched()
    _write(w, 0x1800, 2, 1, 1)  # TxPDO1 synchronous
    w.step(TICK_US, [CanFrame(0x080, sync)])
    assert w.step(TICK_US, [CanFrame(0x080, sync)]) == []  # Pre-operational: SYNC consumed without PDOs
    _nmt(w, 0x01)
    for _ in range(3):
        out = w.step(TICK_US, [CanFrame(0x080, sync)])
        assert [f.can_id for f in out] == [0x180 + NODE_ID]
        assert out[0].data == int(w.drive.store.get(0x6041, 0)).to_bytes(2, "little")
    assert w.step(TICK_US, [CanFrame(0x080, b"", rtr=True, dlc=0)]) == []  # a remote frame is no SYNC
    _nmt(w, 0x02)
    assert w.step(TICK_US, [CanFrame(0x080, sync)]) == []


# -- node guarding ---------------------------------------------------------------------------------------------


def test_guarding_answers_with_toggling_state_in_every_nmt_state_and_only_to_own_rtr() -> None:
    w = Watched()
    toggle = 0
    for cs, state_byte in [(0x80, 0x7F), (0x01, 0x05), (0x02, 0x04), (0x80, 0x7F)]:
        _nmt(w, cs)
        for _ in range(3):
            out = w.step(TICK_US, [CanFrame(HB, b"", rtr=True, dlc=1)])
            assert [f.data for f in out] == [bytes([toggle | state_byte])]
            toggle ^= 0x80
            assert w.step(TICK_US, [CanFrame(0x700 + 4, b"", rtr=True, dlc=1)]) == []  # another node's
            assert w.step(TICK_US, [CanFrame(HB, b"\x05")]) == []  # a data frame on our identifier
    # With a heartbeat producer time set, guarding is off (reference 6.4).
    _write(w, 0x1017, 0, 1000, 2)
    w.step(TICK_US)
    assert w.step(TICK_US, [CanFrame(HB, b"", rtr=True, dlc=1)]) == []


# -- noise invariance ------------------------------------------------------------------------------------------


def _noise(rng: random.Random) -> CanFrame:
    """A frame the drive must not notice: extended, error, a remote frame on an unused identifier, an NMT
    command for another node or of the wrong length, another node's SDO, a short or remote SDO request."""
    kind = rng.randrange(8)
    data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 8)))
    if kind == 0:
        return CanFrame(rng.randint(0, 0x1FFFFFFF), data, extended=True)
    if kind == 1:
        return CanFrame(0, b"", error=True)
    if kind == 2:
        return CanFrame(rng.choice([0x000, 0x080, 0x7E5, 0x123]), b"", rtr=True, dlc=rng.randint(0, 8))
    if kind == 3:
        return CanFrame(0, bytes([rng.choice([0x01, 0x02, 0x80, 0x81, 0x82]), rng.choice(OTHER_NODES)]))
    if kind == 4:
        return CanFrame(0, (bytes([0x81, NODE_ID]) + data.ljust(6, b"\x00"))[: rng.choice([0, 1, 3, 8])])
    if kind == 5:
        return CanFrame(0x600 + rng.choice(OTHER_NODES), data.ljust(8, b"\x00"))
    if kind == 6:
        return CanFrame(RX, data[:7])
    return CanFrame(RX, b"", rtr=True, dlc=rng.randint(0, 8))


# The base traffic may not move the drive's PDO or SYNC identifiers onto the noise's, so it leaves out the
# PDO reconfiguration and the byte soup (pdo=0 also drops other nodes' RxPDOs, which a remapped drive
# could legitimately take).
_BASE = Mix(pdo=0, soup=0, junk=0, other_nodes=0, heartbeat=0)


@settings(max_examples=40, derandomize=True, deadline=None, database=None, suppress_health_check=SLOW_OK)
@given(seed=st.integers(0, 2**32 - 1), density=st.sampled_from([0.2, 0.5, 0.8]))
def test_noise_changes_nothing(seed: int, density: float) -> None:
    """Two drives get the same traffic; one also gets noise in the same ticks. They send the same frames."""
    base = list(FrameSource(random.Random(seed), mix=_BASE).steps(200))
    rng = random.Random(seed ^ 0x5EED)
    a, b = Watched(), Watched()
    for dt, frames in base:
        noise = [n for n in (_noise(rng) for _ in range(3) if rng.random() < density) if not _listened(b, n)]
        out_a = a.step(dt, frames)
        out_b = b.step(dt, [*frames, *noise])
        assert out_a == out_b, f"noise changed the output at t = {a.now_us}:\n{a.report()}\n{b.report()}"
    assert a.drive.state_machine.state is b.drive.state_machine.state
    assert b.frames_fed > a.frames_fed


def _listened(w: Watched, frame: CanFrame) -> bool:
    """Whether the drive's present configuration makes ``frame`` one of its own (a moved SYNC or PDO id)."""
    if frame.extended or frame.error:
        return False
    sync_id = int(w.drive.store.stored(0x1005, 0)) & 0x7FF
    return (frame.can_id == sync_id and frame.can_id != 0x080) or w.drive.pdo.handles(frame)
