"""Every path a frame can take into a drive, fuzzed: the properties of harness.py hold whatever comes in.

Two generators feed the same properties:

- ``test_seeded_streams``: hypothesis picks a seed and a traffic profile; :class:`harness.FrameSource` turns
  them into a long stream (structured CANopen traffic with malformed variants, reconfiguration, enable
  sequences, idle time, byte soup). Most of the frame volume of a CI run comes from here.
- ``test_hypothesis_frames``: hypothesis draws the frames themselves, family by family, so a failure
  shrinks to the few frames that matter.

Both are derandomized (fixed examples in CI) with no deadline.
"""

from __future__ import annotations

import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from epos import DriveConfig
from epos.frames import CanFrame

from .harness import NODE_ID, OTHER_NODES, FrameSource, Mix, Watched, initiate

# Generation is cheap; these health checks would only trip on a slow machine.
SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]

PROFILES = {
    "balanced": Mix(),
    "sdo": Mix(sdo=80, pdo=5, soup=2),
    "pdo and sync": Mix(pdo=50, sync=25, enable=10, sdo=10),
    "nmt and guarding": Mix(nmt=30, guarding=20, heartbeat=10, enable=10),
    "noise": Mix(soup=40, junk=30, other_nodes=30, sdo=5),
}

# 90 examples of 500 steps (about 1.4 frames a step) give about 6e4 frames, the bulk of the 1e5 a CI run
# feeds; the drives' SDO time-out is cut to 20 ms so that the idle spells of the stream reach it.
STREAM_EXAMPLES = 90
STREAM_STEPS = 500


@settings(max_examples=STREAM_EXAMPLES, derandomize=True, deadline=None, database=None, suppress_health_check=SLOW_OK)
@given(seed=st.integers(0, 2**32 - 1), profile=st.sampled_from(sorted(PROFILES)))
def test_seeded_streams(seed: int, profile: str) -> None:
    watched = Watched(config=DriveConfig(sdo_timeout_us=20_000))
    watched.run(FrameSource(random.Random(seed), mix=PROFILES[profile]).steps(STREAM_STEPS))
    assert watched.frames_fed >= STREAM_STEPS  # the stream was fed (a step carries at least one frame)


# -- frames drawn by hypothesis --------------------------------------------------------------------------------

data8 = st.binary(max_size=8)
node_any = st.sampled_from([0, NODE_ID, *OTHER_NODES]) | st.integers(0, 255)


def _frame(can_id: int, data: bytes = b"", rtr: bool = False, extended: bool = False, error: bool = False) -> CanFrame:
    return CanFrame(can_id, b"" if rtr else data, rtr=rtr, extended=extended, error=error, dlc=len(data) if rtr else None)


nmt = st.builds(
    lambda cs, node, extra, cut: _frame(0, (bytes([cs, node]) + extra)[: 2 if cut is None else cut]),
    st.sampled_from([0x01, 0x02, 0x80, 0x81, 0x82]) | st.integers(0, 255),
    node_any,
    st.binary(max_size=6),
    st.none() | st.integers(0, 8),
)
sdo = st.builds(
    lambda command, index, sub, tail, node: _frame(
        0x600 + node, bytes([command]) + index.to_bytes(2, "little") + bytes([sub]) + tail
    ),
    st.sampled_from([0x40, 0x2F, 0x2B, 0x27, 0x23, 0x22, 0x21, 0x20, 0x00, 0x10, 0x60, 0x70, 0x80, 0xA0, 0xC0, 0xE0])
    | st.integers(0, 255),
    st.sampled_from([0x1000, 0x1008, 0x1010, 0x1017, 0x1400, 0x1600, 0x1800, 0x1A00, 0x2004, 0x6040, 0x6041, 0x6060, 0x2030])
    | st.integers(0, 0xFFFF),
    st.integers(0, 8),
    st.binary(min_size=4, max_size=4) | st.binary(max_size=5),
    st.just(NODE_ID) | st.sampled_from(OTHER_NODES),
)
pdo = st.builds(
    lambda base, node, data, rtr: _frame(base + node, data, rtr=rtr),
    st.sampled_from([0x180, 0x200, 0x280, 0x300, 0x380, 0x400, 0x480, 0x500]),
    st.just(NODE_ID) | st.sampled_from(OTHER_NODES),
    data8,
    st.booleans(),
)
sync = st.builds(lambda data, rtr: _frame(0x080, data, rtr=rtr), st.binary(max_size=1) | data8, st.booleans())
guarding = st.builds(
    lambda node, data, rtr: _frame(0x700 + node, data, rtr=rtr),
    st.just(NODE_ID) | st.sampled_from(OTHER_NODES),
    st.binary(max_size=1),
    st.booleans(),
)
junk = st.builds(
    lambda can_id, data, rtr, ext, err: _frame(can_id, data, rtr=rtr, extended=ext, error=err),
    st.integers(0, 0x1FFFFFFF),
    data8,
    st.booleans(),
    st.booleans(),
    st.booleans(),
).filter(lambda f: f.extended or f.error or f.can_id <= 0x7FF)
soup = st.builds(lambda can_id, data: _frame(can_id, data), st.integers(0, 0x7FF), data8)
enable = st.sampled_from(
    [
        _frame(0, bytes([0x01, NODE_ID])),
        _frame(0x600 + NODE_ID, initiate(0x2F, 0x6060, 0, b"\xfd")),  # current mode
        _frame(0x600 + NODE_ID, initiate(0x2B, 0x6040, 0, b"\x06\x00")),
        _frame(0x600 + NODE_ID, initiate(0x2B, 0x6040, 0, b"\x0f\x00")),
        _frame(0x600 + NODE_ID, initiate(0x2B, 0x2030, 0, b"\xe8\x03")),
        _frame(0x200 + NODE_ID, b"\x0f\x00"),
        _frame(0x200 + NODE_ID, b"\x80\x00"),
    ]
)
frame = st.one_of(nmt, sdo, sdo, pdo, sync, guarding, junk, soup, enable, enable)
step = st.tuples(st.sampled_from([100, 100, 100, 200, 1000, 0, 25_000]), st.lists(frame, min_size=1, max_size=3))


@settings(max_examples=200, derandomize=True, deadline=None, database=None, suppress_health_check=SLOW_OK)
@given(st.lists(step, min_size=1, max_size=40))
def test_hypothesis_frames(steps: list[tuple[int, list[CanFrame]]]) -> None:
    watched = Watched(config=DriveConfig(sdo_timeout_us=20_000))
    watched.run(steps, dictionary_every=8)
