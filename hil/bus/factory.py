"""Bus specs (``virtual:CH``, ``socketcan:IFACE``, ``remote:ws://HOST:PORT/``), bus construction, and a
python-can-remote server hosted in a background thread.

Every bus is built with ``ignore_config=True``, so python-can configuration files and ``CAN_*`` environment
variables cannot change a run. Virtual buses keep the timestamps they are given
(``preserve_timestamps=True``), so the frames the drives send carry simulation time.

python-can's ``udp_multicast`` interface is deliberately not offered; for several processes on one machine
without vcan use python-can-remote (``remote:``), preferably with the emulator hosting the server
(:class:`RemoteServerThread`). Never use python-can periodic sends over a remote bus (DESIGN section 5).

The hosted server is python-can-remote's, with its per-client socket handling replaced: each client's
socket is read in large chunks (one system call for all the websocket frames that have arrived, not three
per frame) and the CAN frames that queued up for a client are written to it together. In the emulator's
process every system call lets go of the interpreter lock, which the emulator loop may then hold for a
tick; fewer calls mean the host's SYNC reaches the drives, and their TxPDOs the host, sooner.
"""

from __future__ import annotations

import ipaddress
import logging
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Literal
from urllib.parse import urlsplit

import can
import can_remote  # type: ignore[import-untyped]
import can_remote.protocol  # type: ignore[import-untyped]
import can_remote.server  # type: ignore[import-untyped]
import can_remote.websocket  # type: ignore[import-untyped]

from hil.bus.virtual import VirtualBus

__all__ = [
    "ACCEPTED_FORMS",
    "DEFAULT_REMOTE_CHANNEL",
    "DEFAULT_REMOTE_PORT",
    "BusSpec",
    "RemoteServerThread",
    "is_loopback_host",
    "open_bus",
    "parse_bus_spec",
]

logger = logging.getLogger(__name__)

BusKind = Literal["virtual", "socketcan", "remote"]

#: The bus specs :func:`parse_bus_spec` accepts, for help texts and error messages.
ACCEPTED_FORMS = (
    "virtual:CHANNEL (python-can virtual bus, one process)",
    "socketcan:IFACE (Linux SocketCAN, e.g. socketcan:vcan0 or socketcan:can0)",
    "remote:ws://HOST:PORT/ (python-can-remote websocket server)",
)

#: python-can-remote's default port.
DEFAULT_REMOTE_PORT: int = can_remote.DEFAULT_PORT

#: Virtual channel a :class:`RemoteServerThread` connects its clients to unless told otherwise.
DEFAULT_REMOTE_CHANNEL = "epos-hil"

# Linux interface names are at most IFNAMSIZ - 1 = 15 bytes.
_IFNAMSIZ = 16
# Time given to connected clients to answer a websocket close before their sockets are cut.
_CLIENT_CLOSE_GRACE_S = 0.5
# Upper bound on the wait for client handlers to release their buses (python-can-remote polls at 0.5 s).
_CLIENT_EXIT_TIMEOUT_S = 5.0
# Largest read from a client's socket, and most frames sent to a client in one write.
_READ_CHUNK = 65536
_SEND_BATCH = 64
# How long a client's sending thread waits for a frame before it looks whether the client is still there.
_SEND_POLL_S = 0.5
# The websocket subprotocols python-can-remote speaks, preferred first.
_SUBPROTOCOLS = ("can.binary+json.v1", "can.json.v1")


@dataclass(frozen=True, slots=True)
class BusSpec:
    """A parsed bus spec.

    Attributes
    ----------
    kind : {"virtual", "socketcan", "remote"}
        python-can interface.
    channel : str
        Virtual channel name, SocketCAN interface, or normalised websocket URL ``ws://HOST:PORT/``.
    host : str or None
        Remote server host (``remote`` only).
    port : int or None
        Remote server port (``remote`` only; 0 means "any free port" when hosting the server).
    """

    kind: BusKind
    channel: str
    host: str | None = None
    port: int | None = None

    def __str__(self) -> str:
        return f"{self.kind}:{self.channel}"


def _spec_error(spec: str, reason: str) -> ValueError:
    forms = "\n  ".join(ACCEPTED_FORMS)
    return ValueError(f"bad bus spec {spec!r}: {reason}; accepted forms:\n  {forms}")


def parse_bus_spec(spec: str) -> BusSpec:
    """Parse a bus spec.

    Parameters
    ----------
    spec : str
        ``virtual:CHANNEL``, ``socketcan:IFACE`` or ``remote:ws://HOST:PORT/``.

    Returns
    -------
    BusSpec

    Raises
    ------
    ValueError
        For anything else (including python-can's ``udp_multicast``, which is not supported); the message
        lists the accepted forms.
    """
    kind, sep, rest = spec.partition(":")
    kind = kind.strip().lower()
    if not sep:
        raise _spec_error(spec, "missing 'KIND:'")
    if kind == "udp_multicast":
        raise _spec_error(spec, "python-can's udp_multicast interface is not supported, use remote: instead")
    if kind == "virtual":
        if not rest or rest != rest.strip():
            raise _spec_error(spec, "the virtual channel name must be non-empty, without surrounding spaces")
        return BusSpec("virtual", rest)
    if kind == "socketcan":
        if not rest or len(rest.encode()) >= _IFNAMSIZ or any(c.isspace() or c == "/" for c in rest):
            raise _spec_error(spec, "the SocketCAN interface name must be 1 to 15 characters, no spaces or '/'")
        return BusSpec("socketcan", rest)
    if kind == "remote":
        return _parse_remote(spec, rest)
    raise _spec_error(spec, f"unknown bus kind {kind!r}")


def _parse_remote(spec: str, url: str) -> BusSpec:
    parts = urlsplit(url)
    if parts.scheme != "ws":
        raise _spec_error(spec, "the remote URL must start with ws://")
    if parts.path not in ("", "/") or parts.query or parts.fragment or parts.username or parts.password:
        raise _spec_error(spec, "the remote URL must be ws://HOST:PORT/ with nothing after the port")
    host = parts.hostname
    try:
        port = parts.port
    except ValueError:
        raise _spec_error(spec, "the remote port must be an integer 0..65535") from None
    if not host:
        raise _spec_error(spec, "the remote URL needs a host")
    if port is None:
        raise _spec_error(spec, "the remote URL needs an explicit port")
    netloc = f"[{host}]" if ":" in host else host
    return BusSpec("remote", f"ws://{netloc}:{port}/", host=host, port=port)


def open_bus(spec: str | BusSpec, *, bitrate: int = 1_000_000) -> can.BusABC:
    """Open the python-can bus a spec names.

    Parameters
    ----------
    spec : str or BusSpec
        A bus spec (see :func:`parse_bus_spec`).
    bitrate : int, default 1_000_000
        Bit rate in bit/s, passed to the remote server as the client's wish (a python-can-remote server
        hosting a real interface uses it unless it forces its own). A SocketCAN interface's bit rate is set
        with ``ip link``, and a virtual bus has none.

    Returns
    -------
    can.BusABC
        The open bus; the caller shuts it down.

    Raises
    ------
    ValueError
        For a bad spec, or a remote spec with port 0.
    can.CanError, OSError
        If python-can cannot open the bus (no such interface, server unreachable).
    """
    parsed = parse_bus_spec(spec) if isinstance(spec, str) else spec
    if parsed.kind == "virtual":
        # python-can's virtual channel (its buses and ours see each other), with cheaper copies: hil.bus.virtual.
        return VirtualBus(parsed.channel, receive_own_messages=False, preserve_timestamps=True)
    if parsed.kind == "socketcan":
        return can.Bus(interface="socketcan", channel=parsed.channel, ignore_config=True)
    if parsed.port == 0:
        raise ValueError(f"cannot connect to {parsed}: port 0 only means 'any port' when hosting the server")
    return can.Bus(interface="remote", channel=parsed.channel, ignore_config=True, bitrate=bitrate)


def is_loopback_host(host: str) -> bool:
    """Whether ``host`` is a loopback address (127.0.0.0/8, ::1) or ``localhost``."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _frame_header(opcode: int, length: int) -> bytes:
    """The header of a final, unmasked websocket frame (RFC 6455 section 5.2), as a server sends it."""
    first = 0x80 | opcode
    if length < 126:
        return bytes((first, length))
    if length < 1 << 16:
        return bytes((first, 126)) + length.to_bytes(2, "big")
    return bytes((first, 127)) + length.to_bytes(8, "big")


class _ServerWebSocket(can_remote.websocket.WebSocket):  # type: ignore[misc]
    """The server end of a python-can-remote websocket, with fewer system calls than the library's own.

    * Reads take whatever has arrived, up to 64 KiB, into a buffer that the frames are then cut from: one
      ``recv`` for every frame that came together, where the library makes three per frame (header, mask,
      payload). Each system call lets go of the interpreter lock, and getting it back can mean waiting for
      the emulator loop to finish a tick, so in the emulator's process this is latency, not only CPU.
    * :meth:`corked` collects the frames the calling thread sends and writes them with one ``sendall``.

    Parameters
    ----------
    sock : socket.socket
        The client's connection, after the HTTP upgrade.
    protocol : str
        The websocket subprotocol agreed with the client.
    """

    def __init__(self, sock: socket.socket, protocol: str) -> None:
        super().__init__(None, protocol, sock=sock)
        self._received = bytearray()
        self._cork: bytearray | None = None
        self._cork_thread: int | None = None

    def wait(self, timeout: float | None = None) -> bool:
        """Whether data is ready (buffered already, or on the socket within ``timeout`` seconds)."""
        return bool(self._received) or bool(super().wait(timeout))

    def _read_exactly(self, n: int) -> bytearray:
        buffer = self._received
        while len(buffer) < n:
            chunk = self.socket.recv(_READ_CHUNK)
            if not chunk:
                raise can_remote.websocket.WebsocketClosed(1006, "Socket closed unexpectedly")
            buffer += chunk
        data = buffer[:n]
        del buffer[:n]
        return data

    def send_frame(self, opcode: int, data: bytes | bytearray = b"") -> None:
        """Send one frame, or add it to the batch if the calling thread has corked the socket."""
        if self._cork is not None and self._cork_thread == threading.get_ident():
            self._cork += _frame_header(opcode, len(data))
            self._cork += data
            return
        super().send_frame(opcode, data)

    @contextmanager
    def corked(self) -> Iterator[None]:
        """Within the block, the calling thread's frames are collected; they are written together at its end.

        Frames from other threads (the library answers pings from the receiving thread) go out at once.
        """
        assert not self.mask, "only the server end sends unmasked frames"
        self._cork = bytearray()
        self._cork_thread = threading.get_ident()
        try:
            yield
        finally:
            batch, self._cork, self._cork_thread = self._cork, None, None
            if batch:
                with self._send_lock:
                    if not self.closed:
                        self.socket.sendall(batch)


class _ServerProtocol(can_remote.server.RemoteServerProtocol):  # type: ignore[misc]
    """python-can-remote's per-client protocol, on a :class:`hil.bus.virtual.VirtualBus`, sending the CAN frames
    that have queued up in one write.

    * The client's bus is this project's virtual bus on the server's channel (python-can's own deep-copies
      every frame, some 24 us with the interpreter lock held, twice on the way from the host to the drives and
      back). It honours the client's ``receive_own_messages`` and ``can_filters``; the server's configuration
      (``channel``, ``preserve_timestamps``) wins over the client's, as in the library.
    * The library's sending thread takes one frame off the client's bus and writes it, then the next: three
      TxPDOs answering a SYNC become three writes, each of which lets go of the interpreter lock to the
      emulator loop. Here the thread takes every frame waiting (up to 64) and writes them together.
    """

    def __init__(self, config: dict[str, Any], websocket: _ServerWebSocket) -> None:
        can_remote.protocol.RemoteProtocolBase.__init__(self, websocket)
        event = self.recv()
        if not isinstance(event, dict) or event.get("type") != "bus_request":
            raise can_remote.server.RemoteServerError("the client did not start with a bus request")
        merged = dict(event["payload"].get("config") or {})
        merged.update(config)
        self.config = merged
        try:
            self.bus = VirtualBus(
                merged["channel"],
                receive_own_messages=bool(merged.get("receive_own_messages", False)),
                preserve_timestamps=bool(merged.get("preserve_timestamps", False)),
                can_filters=merged.get("can_filters"),
            )
        except Exception as exc:
            self.terminate(exc)
            raise
        logger.info("python-can-remote client on %s", self.bus.channel_info)
        self.send_bus_response(self.bus.channel_info)
        self.running = True
        self._send_tasks: dict[int, Any] = {}
        self._send_thread = threading.Thread(target=self._send_to_client, name="can-remote-sender", daemon=True)

    def _send_to_client(self) -> None:
        bus = self.bus
        websocket: _ServerWebSocket = self._ws
        while self.running:
            try:
                first = bus.recv(_SEND_POLL_S)
                if first is None:
                    continue
                batch = [first]
                while len(batch) < _SEND_BATCH:
                    more = bus.recv(0)
                    if more is None:
                        break
                    batch.append(more)
            except Exception as exc:  # as the library does: report to the client, carry on
                logger.exception("python-can-remote client bus failed")
                self.send_error(exc)
                continue
            with websocket.corked():
                for msg in batch:
                    self.send_msg(msg)
        logger.info("python-can-remote client gone, releasing its bus")
        bus.shutdown()


class _ClientHandler(can_remote.server.ClientRequestHandler):  # type: ignore[misc]
    """The library's HTTP handler, upgrading to a :class:`_ServerProtocol` over a :class:`_ServerWebSocket`."""

    def start_websocket(self) -> None:
        offered = {p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", _SUBPROTOCOLS[1]).split(",")}
        chosen = next((p for p in _SUBPROTOCOLS if p in offered), _SUBPROTOCOLS[1])
        accept = can_remote.websocket.get_accept_key(self.headers["Sec-WebSocket-Key"])
        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", accept)
        self.send_header("Sec-WebSocket-Protocol", chosen)
        self.end_headers()
        logger.info("python-can-remote client %s connected (%s)", self.address_string(), chosen)
        protocol = _ServerProtocol(self.server.config, _ServerWebSocket(self.request, chosen))
        self.server.clients.append(protocol)
        try:
            protocol.run()
        finally:
            self.server.clients.remove(protocol)
            logger.info("python-can-remote client %s disconnected", self.address_string())


class _Server(can_remote.RemoteServer):  # type: ignore[misc]
    """python-can-remote's server, keeping its client handler threads so that stopping can join them,
    reporting handler errors through logging instead of stderr, and serving each client with
    :class:`_ClientHandler` (fewer system calls per frame, see :class:`_ServerWebSocket`)."""

    #: The HTTP handler of each client connection.
    handler_class: type = _ClientHandler

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.handler_threads: list[threading.Thread] = []
        super().__init__(*args, **kwargs)
        self.RequestHandlerClass = self.handler_class

    def process_request(self, request: Any, client_address: Any) -> None:
        self.handler_threads = [t for t in self.handler_threads if t.is_alive()]
        thread = threading.Thread(
            target=self.process_request_thread,
            args=(request, client_address),
            name=f"can-remote-client:{client_address}",
            daemon=True,
        )
        self.handler_threads.append(thread)
        thread.start()

    def handle_error(self, request: Any, client_address: Any) -> None:
        logger.exception("python-can-remote client %s failed", client_address)


class RemoteServerThread:
    """A python-can-remote websocket server on a virtual channel, served from a daemon thread.

    Each websocket client gets its own bus on the in-process virtual channel ``channel`` (a
    :class:`hil.bus.virtual.VirtualBus`, which python-can's ``virtual`` buses of the same channel also see),
    with ``preserve_timestamps=True``. Remote clients therefore meet the emulated drives there
    (``open_bus(f"virtual:{channel}")``) and see the drives' simulation-time timestamps.

    Parameters
    ----------
    host : str, default "127.0.0.1"
        Address to bind to.
    port : int, default 54701
        TCP port; 0 picks a free port (read :attr:`port` after :meth:`start`).
    channel : str, default "epos-hil"
        The virtual channel clients are connected to.
    allow_external : bool, default False
        Allow a non-loopback ``host``. The server has no authentication: anyone who can reach the port can
        put frames on the bus.

    Raises
    ------
    ValueError
        If ``host`` is not a loopback address and ``allow_external`` is false, or ``port`` is out of range.

    Examples
    --------
    >>> with RemoteServerThread(port=0) as server:            # doctest: +SKIP
    ...     client = can.Bus(interface="remote", channel=server.url, ignore_config=True)
    """

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = DEFAULT_REMOTE_PORT,
        channel: str = DEFAULT_REMOTE_CHANNEL,
        allow_external: bool = False,
    ) -> None:
        if not allow_external and not is_loopback_host(host):
            raise ValueError(
                f"refusing to serve CAN on non-loopback host {host!r} without allow_external "
                "(--allow-external on the command line; the server has no authentication)"
            )
        if not 0 <= port <= 65535:
            raise ValueError(f"port must be 0..65535, got {port}")
        if not channel:
            raise ValueError("channel must be a non-empty virtual channel name")
        self.host: str = host
        self.channel: str = channel
        self._requested_port = port
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    @property
    def port(self) -> int:
        """The bound port (the requested one before :meth:`start`)."""
        if self._server is None:
            return self._requested_port
        return int(self._server.server_port)

    @property
    def url(self) -> str:
        """The websocket URL clients connect to, ``ws://HOST:PORT/``."""
        netloc = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{netloc}:{self.port}/"

    @property
    def client_count(self) -> int:
        """Number of websocket clients connected now."""
        return 0 if self._server is None else len(self._server.clients)

    def start(self) -> RemoteServerThread:
        """Bind the port (in the calling thread) and start serving.

        Returns
        -------
        RemoteServerThread
            ``self``.

        Raises
        ------
        OSError
            If the port cannot be bound (e.g. in use).
        RuntimeError
            If already started.
        """
        if self._server is not None:
            raise RuntimeError("RemoteServerThread already started")
        self._server = _Server(
            self.host,
            self._requested_port,
            channel=self.channel,  # of a hil.bus.virtual.VirtualBus per client (_ServerProtocol)
            preserve_timestamps=True,
        )
        self._thread = threading.Thread(target=self._serve, name=f"can-remote:{self.port}", daemon=True)
        self._thread.start()
        logger.info("python-can-remote server on %s, virtual channel %r", self.url, self.channel)
        return self

    def _serve(self) -> None:
        assert self._server is not None
        try:
            self._server.serve_forever(poll_interval=0.1)
        except BaseException as exc:  # re-raised by stop(): nothing is swallowed
            self._error = exc

    def stop(self) -> None:
        """Stop serving, close client connections, release the port. Idempotent.

        Connected clients are sent a websocket close and, if they do not answer within half a second, cut off;
        their server-side buses are shut down before this returns (bounded wait).

        Raises
        ------
        BaseException
            Whatever ended the serving thread abnormally.
        """
        server, thread = self._server, self._thread
        if server is None or thread is None:
            return
        server.shutdown()
        thread.join()
        self._close_clients(server)
        server.server_close()
        self._thread = None
        error, self._error = self._error, None
        if error is not None:
            raise error

    @staticmethod
    def _close_clients(server: _Server) -> None:
        for protocol in list(server.clients):
            try:
                protocol.close()  # websocket close frame, then half-close; the client answers in kind
            except OSError:
                pass
        for thread in server.handler_threads:
            thread.join(_CLIENT_CLOSE_GRACE_S)
        for protocol in list(server.clients):
            try:
                protocol._ws.socket.shutdown(socket.SHUT_RDWR)  # wakes a handler whose client did not answer
            except OSError:
                pass
        for thread in server.handler_threads:
            thread.join(_CLIENT_EXIT_TIMEOUT_S)
            if thread.is_alive():
                logger.warning("python-can-remote client handler %s did not exit", thread.name)

    def __enter__(self) -> RemoteServerThread:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
