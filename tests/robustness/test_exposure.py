"""Nothing exposed: every listening socket the project opens is on the loopback interface unless the user
passes --allow-external, and a non-loopback host without it is refused before anything is bound.

Every ``bind`` and ``listen`` in the process is recorded (``socket.socket`` is patched for the test), so the
check covers whatever python-can-remote's server does underneath, not only the address we pass it. No test
binds anything but 127.0.0.1: the refusals are checked before any socket exists.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from hil.bus import RemoteServerThread
from hil.cli import main


class _Sockets:
    def __init__(self) -> None:
        self.bound: list[object] = []
        self.listening: list[tuple[str, int]] = []


@pytest.fixture
def sockets(monkeypatch: pytest.MonkeyPatch) -> Iterator[_Sockets]:
    seen = _Sockets()
    bind, listen = socket.socket.bind, socket.socket.listen

    def recording_bind(self: socket.socket, address: object) -> None:
        seen.bound.append(address)
        bind(self, address)

    def recording_listen(self: socket.socket, *args: int) -> None:
        seen.listening.append(self.getsockname()[:2])
        listen(self, *args)

    monkeypatch.setattr(socket.socket, "bind", recording_bind)
    monkeypatch.setattr(socket.socket, "listen", recording_listen)
    yield seen


def _all_loopback(seen: _Sockets) -> None:
    assert seen.listening, "no listening socket was seen: the recorder does not work"
    for host, _port in seen.listening:
        assert host == "127.0.0.1", f"a socket listens on {host}"


def test_remote_server_thread_listens_on_127_0_0_1_by_default(sockets: _Sockets) -> None:
    with RemoteServerThread(port=0) as server:
        assert server.host == "127.0.0.1" and server.port != 0
    _all_loopback(sockets)


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.20", "10.0.0.1", "robot-lab", "fe80::1"])
def test_remote_server_thread_refuses_a_non_loopback_host_before_binding(sockets: _Sockets, host: str) -> None:
    with pytest.raises(ValueError, match=r"non-loopback host .*allow_external"):
        RemoteServerThread(host=host, port=0)
    assert sockets.bound == [] and sockets.listening == []
    RemoteServerThread(host=host, port=0, allow_external=True)  # the opt-in is accepted (not started here)
    assert sockets.bound == []


def test_cli_remote_server_listens_on_127_0_0_1(sockets: _Sockets, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["remote-server", "--port", "0", "--duration", "0.2"]) == 0
    assert "ws://127.0.0.1:" in capsys.readouterr().out
    _all_loopback(sockets)


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20"])
def test_cli_remote_server_refuses_a_non_loopback_host(
    sockets: _Sockets, capsys: pytest.CaptureFixture[str], host: str
) -> None:
    assert main(["remote-server", "--port", "0", "--host", host, "--duration", "0.2"]) == 2
    err = capsys.readouterr().err
    assert "non-loopback" in err and host in err and "--allow-external" in err
    assert sockets.bound == [] and sockets.listening == []


def test_cli_emulate_serve_remote_listens_on_127_0_0_1(sockets: _Sockets, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["emulate", "--nodes", "1", "--bus", "remote:ws://127.0.0.1:0/", "--serve-remote", "--duration", "0.05"])
    assert code == 0
    assert "hosted here" in capsys.readouterr().out
    _all_loopback(sockets)


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20"])
def test_cli_emulate_serve_remote_refuses_a_non_loopback_host(
    sockets: _Sockets, capsys: pytest.CaptureFixture[str], host: str
) -> None:
    code = main(["emulate", "--nodes", "1", "--bus", f"remote:ws://{host}:0/", "--serve-remote", "--duration", "0.05"])
    assert code == 2
    err = capsys.readouterr().err
    assert "non-loopback" in err and host in err
    assert sockets.bound == [] and sockets.listening == []


def test_allow_external_is_refused_without_serve_remote(sockets: _Sockets, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--nodes", "1", "--bus", "virtual:x", "--allow-external", "--duration", "0.05"]) == 2
    assert "--allow-external" in capsys.readouterr().err
    assert sockets.listening == []
