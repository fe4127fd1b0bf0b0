"""The hosted python-can-remote server's socket handling: buffered reads, frames written together.

Unit tests use a recording fake socket (counted ``recv`` / ``sendall`` calls, nothing waits); the end-to-end
test talks to a real server on 127.0.0.1 with bounded receive timeouts.
"""

from __future__ import annotations

import socket
import uuid

import can
import pytest
from can_remote.protocol import RemoteProtocolBase  # type: ignore[import-untyped]
from can_remote.websocket import BINARY, WebSocket  # type: ignore[import-untyped]

from hil.bus import RemoteServerThread, open_bus
from hil.bus.factory import _ServerProtocol, _ServerWebSocket

from .test_serve import _recv_id

BINARY_PROTOCOL = "can.binary+json.v1"


class RecordingSocket:
    """What the websocket needs of a socket: ``recv`` from given bytes, ``sendall`` recorded."""

    def __init__(self, incoming: bytes = b"") -> None:
        self.incoming = bytearray(incoming)
        self.reads = 0
        self.writes: list[bytes] = []

    def recv(self, size: int) -> bytes:
        self.reads += 1
        data = bytes(self.incoming[:size])
        del self.incoming[:size]
        return data

    def sendall(self, data: bytes) -> None:
        self.writes.append(bytes(data))


def _client_frames(payloads: list[bytes]) -> bytes:
    """The bytes a python-can-remote client sends for ``payloads``: masked binary frames."""
    sock = RecordingSocket()
    client = WebSocket(None, BINARY_PROTOCOL, sock=sock)
    client.mask = True  # a client masks its frames
    for payload in payloads:
        client.send(bytearray(payload))
    return b"".join(sock.writes)


def _decode(data: bytes) -> list[can.Message]:
    """Read the CAN messages in ``data`` (server frames) with python-can-remote's own client-side code."""
    a, b = socket.socketpair()
    try:
        a.sendall(data)
        a.shutdown(socket.SHUT_WR)
        reader = RemoteProtocolBase(WebSocket(None, BINARY_PROTOCOL, sock=b))
        messages = []
        while reader._ws.wait(0):
            try:
                messages.append(reader.recv(0))
            except Exception:  # the end of the data: the library reports a closed socket
                break
        return messages
    finally:
        a.close()
        b.close()


def _message(can_id: int, data: bytes = b"\x37\x02") -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=False, data=data, timestamp=0.0123)


def test_frames_that_came_together_are_read_with_one_recv() -> None:
    payloads = [b"\x01" + bytes(range(14)), b"\x01" + bytes(range(20)), b"\x01" + bytes(200)]
    sock = RecordingSocket(_client_frames(payloads))
    server = _ServerWebSocket(sock, BINARY_PROTOCOL)  # type: ignore[arg-type]
    assert bytes(server.read()) == payloads[0]
    # The others are buffered already: ready without looking at the socket (a fake one has no fileno).
    assert server.wait(0) is True
    assert [bytes(server.read()) for _ in payloads[1:]] == payloads[1:]  # unmasked, in order
    assert sock.reads == 1  # the library's own reader makes three per frame


def test_corked_frames_go_out_in_one_write_and_decode() -> None:
    sock = RecordingSocket()
    server = _ServerWebSocket(sock, BINARY_PROTOCOL)  # type: ignore[arg-type]
    sender = RemoteProtocolBase(server)
    with server.corked():
        for can_id in (0x181, 0x182, 0x183):
            sender.send_msg(_message(can_id))
        assert sock.writes == []
    assert len(sock.writes) == 1
    assert [m.arbitration_id for m in _decode(sock.writes[0])] == [0x181, 0x182, 0x183]
    sender.send_msg(_message(0x184))  # not corked: written at once
    assert len(sock.writes) == 2


def test_long_frames_get_the_extended_length_header() -> None:
    sock = RecordingSocket()
    server = _ServerWebSocket(sock, BINARY_PROTOCOL)  # type: ignore[arg-type]
    with server.corked():
        server.send_frame(BINARY, bytes(300))
        server.send_frame(BINARY, bytes(70000))
    reader = _ServerWebSocket(RecordingSocket(sock.writes[0]), BINARY_PROTOCOL)  # type: ignore[arg-type]
    assert [len(reader.read()) for _ in range(2)] == [300, 70000]


class _ScriptedClientBus:
    """The server-side bus of one client: queued messages, then the client leaves."""

    def __init__(self, protocol: _ServerProtocol, messages: list[can.Message]) -> None:
        self.protocol = protocol
        self.messages = list(messages)
        self.timeouts: list[float] = []
        self.shut_down = False

    def recv(self, timeout: float) -> can.Message | None:
        self.timeouts.append(timeout)
        if self.messages:
            return self.messages.pop(0)
        if timeout:
            self.protocol.running = False  # the client has gone
        return None

    def shutdown(self) -> None:
        self.shut_down = True


def test_server_protocol_writes_every_waiting_frame_at_once() -> None:
    sock = RecordingSocket()
    protocol = _ServerProtocol.__new__(_ServerProtocol)  # the handshake is not under test here
    RemoteProtocolBase.__init__(protocol, _ServerWebSocket(sock, BINARY_PROTOCOL))  # type: ignore[arg-type]
    bus = _ScriptedClientBus(protocol, [_message(0x181), _message(0x182), _message(0x183)])
    protocol.bus = bus
    protocol.running = True
    protocol._send_to_client()
    assert bus.timeouts[:4] == [0.5, 0, 0, 0]  # one wait, then the drain of what is waiting
    assert len(sock.writes) == 1
    assert [m.arbitration_id for m in _decode(sock.writes[0])] == [0x181, 0x182, 0x183]
    assert bus.shut_down


@pytest.mark.parametrize("count", [1, 3, 100])
def test_hosted_server_passes_bursts_both_ways_in_order(count: int) -> None:
    channel = f"test-{uuid.uuid4()}"
    with RemoteServerThread(port=0, channel=channel) as server:
        drive_bus = open_bus(f"virtual:{server.channel}")
        try:
            client = can.Bus(interface="remote", channel=server.url, ignore_config=True)
            try:
                ids = [0x181 + k % 0x80 for k in range(count)]
                for k, can_id in enumerate(ids):
                    drive_bus.send(_message(can_id, k.to_bytes(2, "little")))
                got = [_recv_id(client, can_id) for can_id in ids]
                assert [int.from_bytes(m.data, "little") for m in got] == list(range(count))
                for k in range(count):
                    client.send(_message(0x601, k.to_bytes(2, "little")))
                back = [_recv_id(drive_bus, 0x601) for _ in range(count)]
                assert [int.from_bytes(m.data, "little") for m in back] == list(range(count))
            finally:
                client.shutdown()
        finally:
            drive_bus.shutdown()
