"""NMT slave (CiA 301): node states, commands and the boot-up frame."""

from __future__ import annotations

from enum import IntEnum


class NmtState(IntEnum):
    """NMT states, valued as the heartbeat / node-guarding state byte encodes them."""

    INITIALISING = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


class NmtCommand(IntEnum):
    """NMT command specifiers (first byte of a frame on COB-ID 0x000)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtSlave:
    """NMT slave (CiA 301): takes commands from COB-ID 0x000 for this node or for all (node 0).

    ``receive`` only latches the newest command; the drive carries it out in ``advance``
    (state changes, resets and the boot-up frame live in :class:`epos.drive.EposDrive`).
    Frames that are not exactly two bytes, or carry an unknown command specifier, are
    ignored, as CiA 301 leaves them without answer.
    """

    def __init__(self, node_id: int) -> None:
        self.node_id = node_id
        self.state = NmtState.INITIALISING
        self._pending: list[NmtCommand] = []

    def receive(self, data: bytes) -> None:
        if len(data) != 2:
            return
        command, node = data[0], data[1]
        if node not in (0, self.node_id):
            return
        try:
            self._pending.append(NmtCommand(command))
        except ValueError:
            return

    @property
    def commands_pending(self) -> bool:
        """Whether commands wait for :meth:`take_commands`."""
        return bool(self._pending)

    def take_commands(self) -> list[NmtCommand]:
        pending, self._pending = self._pending, []
        return pending

    def drop_commands(self) -> None:
        self._pending.clear()
