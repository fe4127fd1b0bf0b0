"""The canopen objects a host program starts from: a Network on a bus, and one EPOS2 node per drive.

Kept here so that everything that touches python canopen stays in ``hil.host`` (DESIGN 6): the scenario
runner and the CLI build their host through these.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import canopen
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from canopen_dict.indices import ODIndex

__all__ = ["add_epos2_nodes", "network_on_bus", "write_current_gains"]

#: canopen's notifier polls the bus this often (s): it bounds how long ``disconnect()`` takes (default 1 s).
NOTIFIER_CYCLE_S = 0.05


def network_on_bus(bus: Any) -> canopen.Network:
    """A canopen Network listening on an open python-can ``bus`` (the caller shuts the bus down after
    ``network.disconnect()``)."""
    network = canopen.Network(bus)
    network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
    network.listeners.append(_EndOnBusError(network))
    network.connect()
    return network


class _EndOnBusError:
    """Ends the network's receive thread when the bus fails (a closed remote connection, an interface gone down).

    python-can's notifier thread would otherwise die with a traceback on stderr, or spin on the failing bus. The
    error stays recorded in the notifier, so canopen's next send raises it in the host's own thread
    (``Network.check``), where the host reports it and stops.
    """

    def __init__(self, network: canopen.Network) -> None:
        self._network = network

    def __call__(self, message: Any) -> None:
        """Frames are the network's business; nothing to do."""

    def on_error(self, exc: Exception) -> None:
        notifier = self._network.notifier
        if notifier is not None:
            notifier.stop(timeout=0.0)  # from the receive thread itself: marks it stopped, joins nothing


def add_epos2_nodes(
    network: canopen.Network, node_ids: Sequence[int], *, sdo_timeout_s: float | None = None
) -> list[BaseNode402]:
    """One ``BaseNode402`` with the EPOS2 dictionary (``canopen_dict.eds_path()``) per node ID, added to ``network``.

    ``sdo_timeout_s`` replaces canopen's 0.3 s SDO response time-out (an emulator that is SYNC-stepped answers a
    request only after the cycle it is running, which on a slow machine can take longer).
    """
    nodes = []
    for node_id in node_ids:
        node = BaseNode402(node_id, eds_path())
        if sdo_timeout_s is not None:
            node.sdo.RESPONSE_TIMEOUT = float(sdo_timeout_s)
        network.add_node(node)
        nodes.append(node)
    return nodes


def write_current_gains(node: canopen.RemoteNode, gains: tuple[int, int]) -> None:
    """0x60F6:01 / 0x60F6:02, the current regulator's P and I gains in the EPOS2's units (mV/A, V/(A s))."""
    node.sdo[ODIndex.CURRENT_CONTROL_PARAMETER_SET][1].raw = int(gains[0])
    node.sdo[ODIndex.CURRENT_CONTROL_PARAMETER_SET][2].raw = int(gains[1])
