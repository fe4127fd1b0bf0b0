"""hil.bus.virtual.VirtualBus: python-can's virtual channels with cheaper copies, seen by python-can's own buses."""

from __future__ import annotations

import itertools

import can
import pytest

from hil.bus import open_bus
from hil.bus.virtual import VirtualBus, copy_message

_names = itertools.count()

FIELDS = (
    "timestamp",
    "arbitration_id",
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "channel",
    "dlc",
    "data",
    "is_fd",
    "is_rx",
    "bitrate_switch",
    "error_state_indicator",
)


def _channel() -> str:
    return f"test-virtual-{next(_names)}"


def _fields(msg: can.Message) -> tuple[object, ...]:
    return tuple(getattr(msg, name) for name in FIELDS)


MESSAGES = [
    can.Message(arbitration_id=0x181, data=b"\x01\x02\x03\x04\x05\x06", is_extended_id=False, timestamp=1.25),
    can.Message(arbitration_id=0x80, data=b"", is_extended_id=False, timestamp=2.5),
    can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=1, is_extended_id=False, timestamp=3.0),
    can.Message(arbitration_id=0x1ABCDE, data=b"\xff" * 8, is_extended_id=True, timestamp=4.0),
    can.Message(arbitration_id=0x0, is_error_frame=True, data=b"\x00" * 8, timestamp=5.0),
    can.Message(arbitration_id=0x123, data=bytes(range(64)), is_fd=True, bitrate_switch=True,
                error_state_indicator=True, is_extended_id=False, timestamp=6.0),  # fmt: skip
]


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: f"{m.arbitration_id:x}")
def test_copy_equals_what_python_can_delivers(msg: can.Message) -> None:
    """Sent through python-can's own virtual bus and through ours, a frame arrives with every field equal."""
    channel = _channel()
    theirs_tx = can.Bus(interface="virtual", channel=channel, ignore_config=True, preserve_timestamps=True)
    theirs_rx = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        theirs_tx.send(msg)
        reference = theirs_rx.recv(1.0)
    finally:
        theirs_tx.shutdown()
        theirs_rx.shutdown()
    ours_tx = VirtualBus(channel, preserve_timestamps=True)
    ours_rx = VirtualBus(channel)
    try:
        ours_tx.send(msg)
        got = ours_rx.recv(1.0)
    finally:
        ours_tx.shutdown()
        ours_rx.shutdown()
    assert reference is not None and got is not None
    assert _fields(got) == _fields(reference)


def test_copies_do_not_share_data() -> None:
    msg = can.Message(arbitration_id=0x201, data=bytearray(b"\x01\x02"), is_extended_id=False)
    copy = copy_message(msg, 0.5, "ch", True)
    msg.data[0] = 0x7F
    assert copy.data == bytearray(b"\x01\x02")
    assert copy is not msg and copy.data is not msg.data
    assert (copy.timestamp, copy.channel, copy.is_rx) == (0.5, "ch", True)


def test_python_can_buses_and_ours_see_each_other_on_one_channel() -> None:
    channel = _channel()
    ours = open_bus(f"virtual:{channel}")
    theirs = can.Bus(interface="virtual", channel=channel, ignore_config=True, preserve_timestamps=True)
    try:
        assert isinstance(ours, VirtualBus)
        ours.send(can.Message(arbitration_id=0x181, data=b"\x0a", is_extended_id=False, timestamp=7.0))
        got = theirs.recv(1.0)
        assert got is not None and (got.arbitration_id, bytes(got.data), got.timestamp) == (0x181, b"\x0a", 7.0)
        theirs.send(can.Message(arbitration_id=0x201, data=b"\x0b", is_extended_id=False, timestamp=8.0))
        got = ours.recv(1.0)
        assert got is not None and (got.arbitration_id, bytes(got.data), got.timestamp) == (0x201, b"\x0b", 8.0)
        assert got.is_rx and got.channel == channel
    finally:
        ours.shutdown()
        theirs.shutdown()


def test_order_own_messages_and_nothing_echoed_by_default() -> None:
    channel = _channel()
    sender = VirtualBus(channel, preserve_timestamps=True)
    echo = VirtualBus(channel, receive_own_messages=True, preserve_timestamps=True)
    listener = VirtualBus(channel)
    try:
        for k in range(5):
            sender.send(can.Message(arbitration_id=0x100 + k, is_extended_id=False, timestamp=float(k)))
        assert [listener.recv(1.0).arbitration_id for _ in range(5)] == [0x100 + k for k in range(5)]  # type: ignore[union-attr]
        assert sender.recv(0) is None  # not its own frames
        echo.send(can.Message(arbitration_id=0x77, is_extended_id=False))
        frames = [echo.recv(0) for _ in range(6)]
        own = [m for m in frames if m is not None and m.arbitration_id == 0x77]
        assert len(own) == 1 and own[0].is_rx is False
        assert listener.recv(0) is not None  # the listener got 0x77 too
    finally:
        for bus in (sender, echo, listener):
            bus.shutdown()


def test_timestamps_replaced_unless_preserved() -> None:
    channel = _channel()
    sender = VirtualBus(channel)
    listener = VirtualBus(channel)
    try:
        sender.send(can.Message(arbitration_id=0x1, is_extended_id=False, timestamp=1.0))
        got = listener.recv(1.0)
        assert got is not None and got.timestamp > 1e9  # the wall clock, as python-can does
    finally:
        sender.shutdown()
        listener.shutdown()


def test_filters_apply() -> None:
    channel = _channel()
    sender = VirtualBus(channel)
    listener = VirtualBus(channel, can_filters=[{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    try:
        sender.send(can.Message(arbitration_id=0x182, is_extended_id=False))
        sender.send(can.Message(arbitration_id=0x181, is_extended_id=False))
        got = listener.recv(1.0)
        assert got is not None and got.arbitration_id == 0x181
        assert listener.recv(0) is None
    finally:
        sender.shutdown()
        listener.shutdown()


def test_shutdown_leaves_the_channel_and_refuses_use() -> None:
    from can.interfaces.virtual import channels

    channel = _channel()
    a = VirtualBus(channel)
    b = VirtualBus(channel)
    a.shutdown()
    a.shutdown()  # idempotent
    assert len(channels[channel]) == 1
    with pytest.raises(can.CanOperationError, match="closed"):
        a.send(can.Message(arbitration_id=0x1, is_extended_id=False))
    b.shutdown()
    assert channel not in channels


def test_bounded_queue_refused() -> None:
    with pytest.raises(ValueError, match="rx_queue_size"):
        VirtualBus(_channel(), rx_queue_size=10)
