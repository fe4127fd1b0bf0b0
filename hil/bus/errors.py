"""What counts as a failure of the bus itself (as opposed to a fault of the host's logic)."""

from __future__ import annotations

import can

try:  # python-can-remote's client raises its own error when the server closes the connection
    from can_remote.websocket import WebsocketClosed as _WebsocketClosed
except ImportError:  # pragma: no cover - python-can-remote is a dependency
    _BUS_ERRORS: tuple[type[BaseException], ...] = (can.CanError, OSError)
else:
    _BUS_ERRORS = (can.CanError, OSError, _WebsocketClosed)

__all__ = ["is_bus_failure"]


def is_bus_failure(exc: BaseException) -> bool:
    """Whether ``exc`` says the bus failed: a python-can error, an OS error, a closed remote connection."""
    return isinstance(exc, _BUS_ERRORS)
