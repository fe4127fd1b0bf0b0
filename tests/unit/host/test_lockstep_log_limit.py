"""LockstepNetwork.sent and .received bounded by ``log_limit``: windows on the newest frames.

Each run is compared with an unbounded twin (``log_limit=None``) fed the same commands: the kept frames must be
the twin's last ones, in the same order, and the counters must say how many were deleted. Both media: the ideal
one and a SimBus.
"""

from __future__ import annotations

import pytest

from epos import EposDrive
from epos.frames import CanFrame
from hil.bus.simbus import SimBus
from hil.host.lockstep import LockstepNetwork
from hil.log_limit import DEFAULT_LOG_LIMIT
from hil.scheduler import Scheduler

from ..hil.test_log_limit import kept_after  # the trimming rule, counted append by append

NODES = (1, 2, 3)
CYCLES = 40
CYCLE_US = 1000
SYNC = 0x080
HOST_HEARTBEAT = 0x77F  # node 127 (Operational): nobody consumes it


#: Expedited SDO download of 0x1017:00 = 1 ms (producer heartbeat time), as canopen would send it.
HEARTBEAT_EVERY_MS = bytes([0x2B, 0x17, 0x10, 0x00, 0x01, 0x00, 0x00, 0x00])


def make_network(log_limit: int | None, *, timed: bool) -> LockstepNetwork:
    medium = SimBus(log_limit=None) if timed else None
    return LockstepNetwork(Scheduler([EposDrive(n) for n in NODES], medium=medium), log_limit=log_limit)


def run(network: LockstepNetwork, *, check_bound: int | None = None) -> LockstepNetwork:
    """Boot-up, a 1 ms heartbeat on every drive (SDO), then ``CYCLES`` SYNCs, every fourth one sent together
    with a host heartbeat in a deferred block. ``check_bound``: after every send, assert the logs hold at most
    that many frames."""

    def check() -> None:
        if check_bound is not None:
            assert len(network.sent) <= check_bound
            assert len(network.received) <= check_bound

    network.run_for(100)  # power-on: the boot-up frames
    for n in NODES:
        network.send_message(0x600 + n, HEARTBEAT_EVERY_MS)
        check()
    start_us = network.now_us
    for k in range(CYCLES):
        network.run_until(start_us + k * CYCLE_US)
        if k % 4 == 3:
            with network.deferred():
                network.send_message(SYNC, b"")
                network.send_message(HOST_HEARTBEAT, b"\x05")
        else:
            network.send_message(SYNC, b"")
        check()
    network.run_until(start_us + CYCLES * CYCLE_US)
    check()
    return network


def signature(frames: list[CanFrame]) -> list[tuple[int, bytes, int | None]]:
    return [(f.can_id, bytes(f.data), f.timestamp_us) for f in frames]


@pytest.fixture(scope="module", params=[False, True], ids=["ideal", "simbus"])
def twin(request: pytest.FixtureRequest) -> tuple[bool, LockstepNetwork]:
    timed = request.param
    network = run(make_network(None, timed=timed))
    network.disconnect()
    return timed, network


def test_unbounded_twin_sends_and_receives_enough_to_trim(twin: tuple[bool, LockstepNetwork]) -> None:
    _, network = twin
    assert len(network.sent) == len(NODES) + CYCLES + CYCLES // 4
    heartbeats = [f for f in network.received if 0x701 <= f.can_id <= 0x703 and f.data == b"\x7f"]
    assert len(heartbeats) >= len(NODES) * (CYCLES - 1)
    assert network.sent_dropped == network.received_dropped == 0


@pytest.mark.parametrize("limit", [1, 5, 16])
def test_lockstep_logs_never_hold_more_than_twice_the_limit(twin: tuple[bool, LockstepNetwork], limit: int) -> None:
    timed, _ = twin
    network = run(make_network(limit, timed=timed), check_bound=2 * limit)
    network.disconnect()
    assert limit <= len(network.sent) <= 2 * limit
    assert limit <= len(network.received) <= 2 * limit


@pytest.mark.parametrize("limit", [1, 5, 16])
def test_lockstep_logs_keep_the_last_frames_of_the_unbounded_twin(
    twin: tuple[bool, LockstepNetwork], limit: int
) -> None:
    timed, full = twin
    network = run(make_network(limit, timed=timed))
    network.disconnect()
    for kept, whole, dropped in (
        (network.sent, full.sent, network.sent_dropped),
        (network.received, full.received, network.received_dropped),
    ):
        assert len(kept) == kept_after(len(whole), limit)
        assert signature(kept) == signature(whole[-len(kept):])  # same frames, same order, same stamps
        assert dropped == len(whole) - len(kept) > 0
    assert network.now_us == full.now_us


def test_lockstep_log_limit_none_keeps_every_frame(twin: tuple[bool, LockstepNetwork]) -> None:
    timed, full = twin
    network = run(make_network(None, timed=timed))
    network.disconnect()
    assert network.log_limit is None
    assert signature(network.sent) == signature(full.sent)
    assert signature(network.received) == signature(full.received)
    assert network.sent_dropped == network.received_dropped == 0


def test_lockstep_default_log_limit_keeps_a_short_run_whole(twin: tuple[bool, LockstepNetwork]) -> None:
    timed, full = twin
    medium = SimBus(log_limit=None) if timed else None
    network = LockstepNetwork(Scheduler([EposDrive(n) for n in NODES], medium=medium))
    assert network.log_limit == DEFAULT_LOG_LIMIT == 100_000
    run(network)
    network.disconnect()
    assert signature(network.received) == signature(full.received)
    assert network.sent_dropped == network.received_dropped == 0


@pytest.mark.parametrize("value", [0, -3, True, False, 1.0, "100"])
def test_lockstep_bad_log_limit_raises_naming_it(value: object) -> None:
    with pytest.raises(ValueError, match="LockstepNetwork: log_limit must be a positive integer"):
        LockstepNetwork(Scheduler([EposDrive(1)]), log_limit=value)  # type: ignore[arg-type]
