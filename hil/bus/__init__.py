"""The python-can edge: bus specs and construction, the Message <-> CanFrame adapter, a remote server.

This package is the only part of :mod:`hil` that imports python-can (``can``).
"""

from hil.bus.adapter import BusABC, BusPort, Received, from_message, to_message
from hil.bus.errors import is_bus_failure
from hil.bus.factory import (
    ACCEPTED_FORMS,
    DEFAULT_REMOTE_CHANNEL,
    DEFAULT_REMOTE_PORT,
    BusSpec,
    RemoteServerThread,
    is_loopback_host,
    open_bus,
    parse_bus_spec,
)

__all__ = [
    "ACCEPTED_FORMS",
    "DEFAULT_REMOTE_CHANNEL",
    "DEFAULT_REMOTE_PORT",
    "BusABC",
    "BusPort",
    "BusSpec",
    "Received",
    "RemoteServerThread",
    "from_message",
    "is_bus_failure",
    "is_loopback_host",
    "open_bus",
    "parse_bus_spec",
    "to_message",
]
