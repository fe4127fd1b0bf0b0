"""BusPort.receive: one blocking wait for the first frame, then a non-blocking drain (no real waiting)."""

from __future__ import annotations

import can

from hil.bus.adapter import BusPort


class QueueBus(can.BusABC):
    """Hands out queued messages; records the timeout of every ``recv``."""

    def __init__(self, messages: list[can.Message]) -> None:
        super().__init__(channel="queue")
        self.messages = list(messages)
        self.timeouts: list[float | None] = []

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self.timeouts.append(timeout)
        return self.messages.pop(0) if self.messages else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise AssertionError("not sending here")


def _msg(can_id: int, is_fd: bool = False) -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=False, data=b"\x01", is_fd=is_fd)


def test_receive_waits_once_then_drains_without_blocking() -> None:
    bus = QueueBus([_msg(0x080), _msg(0x601), _msg(0x602)])
    try:
        port = BusPort(bus)
        received = port.receive(0.00025, 700)
        assert [r.frame.can_id for r in received] == [0x080, 0x601, 0x602]
        assert all(r.frame.timestamp_us == 700 for r in received)
        assert bus.timeouts == [0.00025, 0.0, 0.0, 0.0]
        assert port.frames_in == 3
    finally:
        bus.shutdown()


def test_receive_nothing_in_time_waits_once() -> None:
    bus = QueueBus([])
    try:
        port = BusPort(bus)
        assert port.receive(0.001, 0) == []
        assert bus.timeouts == [0.001]
    finally:
        bus.shutdown()


def test_receive_after_a_rejected_fd_frame_does_not_wait_again() -> None:
    bus = QueueBus([_msg(0x123, is_fd=True), _msg(0x601)])
    try:
        port = BusPort(bus)
        received = port.receive(0.001, 100)
        assert [r.frame.can_id for r in received] == [0x601]
        assert bus.timeouts == [0.001, 0.0, 0.0]
        assert port.frames_rejected == 1
    finally:
        bus.shutdown()


def test_drain_never_blocks() -> None:
    bus = QueueBus([_msg(0x601)])
    try:
        assert [r.frame.can_id for r in BusPort(bus).drain(0)] == [0x601]
        assert bus.timeouts == [0, 0]
    finally:
        bus.shutdown()
