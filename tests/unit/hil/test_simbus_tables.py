"""SimBus's table-driven, cached bit counting (``_wire_figures``) against the whole-sequence computation.

``SimBus.enqueue`` and :func:`frame_bits` take a frame's bit count, stuff bits and arbitration key from
``_wire_figures``: a cached head state (SOF to DLC), then the data bytes and the CRC through tables. These tests hold
it, on a seeded corpus (every DLC, 11- and 29-bit identifiers, remote frames, stuffing-heavy payloads), to what the
unstuffed bit sequence gives bit by bit (``_sequence``, ``_stuff_count_of``) and to the independent reference of
``test_simbus_bits``; and the caches to the uncached computation, bounded.
"""

from __future__ import annotations

import numpy as np
import pytest

from epos.frames import CanFrame
from hil.bus import simbus
from hil.bus.simbus import frame_bit_sequence, frame_bits

from .test_simbus_bits import reference_frame_bits

#: Payload patterns that stress stuffing: long runs, runs of exactly 4 and 5 across byte borders, alternations.
TRICKY_BYTES = (
    0x00, 0xFF, 0x0F, 0xF0, 0x07, 0xC1, 0x1F, 0x7C, 0xE0, 0x83, 0x3E, 0xF8, 0xAA, 0x55, 0x80, 0x01, 0x7F, 0xFE,
)


def corpus(seed: int = 11, random_frames: int = 600) -> list[CanFrame]:
    """Data frames of every DLC and remote frames of every DLC field, 11- and 29-bit, tricky and random payloads."""
    rng = np.random.default_rng(seed)
    frames = []
    for extended in (False, True):
        id_bits = 29 if extended else 11
        ids = [0, (1 << id_bits) - 1, 0x078, 0x080, 0x555 if not extended else 0x15555555]
        ids += [int(i) for i in rng.integers(0, 1 << id_bits, 6)]
        for can_id in ids:
            for dlc in range(16):
                frames.append(CanFrame(can_id, rtr=True, dlc=dlc, extended=extended))
            for n in range(9):
                payloads = [bytes([b] * n) for b in TRICKY_BYTES]
                payloads.append(bytes(rng.choice(TRICKY_BYTES, n).tolist()))
                payloads.append(bytes(rng.integers(0, 256, n, dtype=np.uint8)))
                frames += [CanFrame(can_id, data, extended=extended) for data in payloads]
                if n == 8:  # a data length code above 8 with 8 data bytes (classic CAN: still 8 bytes sent)
                    frames.append(CanFrame(can_id, payloads[-1], extended=extended, dlc=int(rng.integers(9, 16))))
    for _ in range(random_frames):
        extended = bool(rng.integers(0, 2))
        can_id = int(rng.integers(0, 1 << (29 if extended else 11)))
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        frames.append(CanFrame(can_id, data, extended=extended))
    return frames


def figures_bit_by_bit(frame: CanFrame) -> tuple[int, int, int]:
    """(bits, stuff bits, arbitration key) from the whole unstuffed sequence, the key read off its bits."""
    value, length = simbus._sequence(*simbus._check_frame(frame))
    stuff = simbus._stuff_count_of(format(value, f"0{length}b"))
    bits = "".join(map(str, frame_bit_sequence(frame)))
    # The arbitration field follows SOF: identifier and RTR (11-bit; then IDE), or base identifier, SRR, IDE,
    # extension and RTR (29-bit). Read as a 32-bit number, an 11-bit frame's field padded with zeros.
    key = int(bits[1:33], 2) if frame.extended else int(bits[1:14], 2) << 19
    return length + stuff + 13, stuff, key


def test_wire_figures_match_the_bit_by_bit_computation_on_the_corpus() -> None:
    frames = corpus()
    assert len(frames) > 2000
    for frame in frames:
        expected = figures_bit_by_bit(frame)
        assert simbus._wire_figures.__wrapped__(*simbus._fields(frame)) == expected, frame
        assert simbus._wire_figures(*simbus._fields(frame)) == expected, frame
        assert frame_bits(frame) == expected[0] == reference_frame_bits(frame), frame


def test_wire_figures_cached_equal_uncached_and_the_caches_stay_bounded() -> None:
    simbus._wire_figures.cache_clear()
    simbus._head_state.cache_clear()
    frames = corpus(seed=12, random_frames=6000)  # more frames, and more heads, than the caches hold
    first = [simbus._wire_figures(*simbus._fields(f)) for f in frames]
    again = [simbus._wire_figures(*simbus._fields(f)) for f in reversed(frames)][::-1]  # hits and evictions
    uncached = [simbus._wire_figures.__wrapped__(*simbus._fields(f)) for f in frames]
    assert first == again == uncached
    for cache in (simbus._wire_figures, simbus._head_state):
        info = cache.cache_info()
        assert info.maxsize is not None and info.currsize <= info.maxsize
        assert info.hits > 0 and info.misses > info.maxsize  # both paths ran, and entries were evicted


def test_head_state_is_the_bit_by_bit_state_after_the_dlc() -> None:
    for frame in corpus(seed=13, random_frames=100):
        can_id, dlc, extended, rtr, _ = simbus._check_frame(frame)
        value, length = simbus._head(can_id, dlc, extended, rtr)
        head_length, crc, stuff, state, _ = simbus._head_state.__wrapped__(can_id, dlc, extended, rtr)
        assert head_length == length == (39 if extended else 19)
        assert crc == simbus.crc15([(value >> k) & 1 for k in range(length - 1, -1, -1)])
        assert stuff == simbus._stuff_count_of(format(value, f"0{length}b"))
        assert state == simbus._stuff_walk(0, value, length)[1]


def test_stuff_walk_counts_as_the_run_by_run_rule() -> None:
    rng = np.random.default_rng(14)
    for _ in range(500):
        runs = rng.integers(1, 12, int(rng.integers(1, 20)))
        text = "".join("01"[k % 2] * int(r) for k, r in enumerate(runs))
        assert simbus._stuff_walk(0, int(text, 2), len(text))[0] == simbus._stuff_count_of(text), text


@pytest.mark.parametrize("width, table", [(8, simbus._STUFF_BYTE), (7, simbus._STUFF_7)])
def test_stuff_tables_hold_the_walk_of_every_state_and_chunk(width: int, table: tuple[int, ...]) -> None:
    for last in (0, 1):
        for run in range(5):
            state = last << 3 | run
            for chunk in range(1 << width):
                stuff, after = simbus._stuff_walk(state, chunk, width)
                assert table[state << width | chunk] == stuff << 4 | after


def test_a_walk_in_chunks_equals_the_walk_in_one_go() -> None:
    # The state handed from one chunk to the next carries a run (and a stuff bit) across the border.
    rng = np.random.default_rng(15)
    for _ in range(300):
        value = int(rng.integers(0, 1 << 62))
        stuff, state = 0, 0
        for shift in range(56, -1, -8):
            step = simbus._STUFF_BYTE[state << 8 | (value >> shift) & 0xFF]
            stuff, state = stuff + (step >> 4), step & 0xF
        assert (stuff, state) == simbus._stuff_walk(0, value, 64)


def test_an_invalid_frame_is_refused_every_time_not_cached() -> None:
    bad = CanFrame(0x181, b"\x01", dlc=2)
    for _ in range(2):
        with pytest.raises(ValueError, match="data length code"):
            frame_bits(bad)
    with pytest.raises(ValueError, match="error frame"):
        frame_bits(CanFrame(0x181, error=True))
