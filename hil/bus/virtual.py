"""An in-process virtual CAN channel: python-can's ``virtual`` channels, with cheaper hand-overs.

:class:`VirtualBus` joins the same channels as python-can's own ``can.Bus(interface="virtual", ...)``
(the module-level registry of :mod:`can.interfaces.virtual`), so the two kinds see each other's frames: a
python canopen ``Network`` connected with ``interface="virtual"`` talks to drives served on a bus from
:func:`hil.bus.open_bus` as before. Two things differ, both of them costs, not behaviour:

- A frame sent is copied for each receiver field by field (:func:`copy_message`, about 1 us) where python-can
  deep-copies it (about 24 us on this project's machines). The copy is a new :class:`can.Message` with its
  own ``data``; sender and receivers never share a mutable object.
- Its own receive queue is a :class:`queue.SimpleQueue` (C code; a put and a get cost about 0.4 us, against
  4 us for python-can's :class:`queue.Queue`). Senders of either kind put into it the same way.

In the real-time emulator with a python-can-remote server hosted in its process, every frame crosses such a
channel twice (the server's client bus, the drives' bus) with the interpreter lock held, so this is latency
as well as CPU (bench/realtime_remote.py; docs/transports.md).

The receive queue is unbounded, as python-can's with ``rx_queue_size=0`` (its default): a receiver that stops
reading keeps every frame. ``rx_queue_size`` is not supported.
"""

from __future__ import annotations

import queue
import time
from typing import Any

import can
from can.interfaces.virtual import channels, channels_lock

__all__ = ["VirtualBus", "copy_message"]

_Message = can.Message
_new_message = can.Message.__new__


def copy_message(msg: can.Message, timestamp: float, channel: Any, is_rx: bool) -> can.Message:
    """A copy of ``msg`` with its own ``data``, stamped ``timestamp`` on ``channel``: what python-can's virtual
    bus hands each receiver (its ``deepcopy`` then the same three fields), without the deep copy.

    Parameters
    ----------
    msg : can.Message
        The frame sent.
    timestamp : float
        The receiver's timestamp, s.
    channel : object
        The channel the frame is received on.
    is_rx : bool
        False only for the sender's own copy (``receive_own_messages``).

    Returns
    -------
    can.Message
    """
    copy = _new_message(_Message)
    copy.timestamp = timestamp
    copy.arbitration_id = msg.arbitration_id
    copy.is_extended_id = msg.is_extended_id
    copy.is_remote_frame = msg.is_remote_frame
    copy.is_error_frame = msg.is_error_frame
    copy.channel = channel
    copy.dlc = msg.dlc
    copy.data = bytearray(msg.data)
    copy.is_fd = msg.is_fd
    copy.is_rx = is_rx
    copy.bitrate_switch = msg.bitrate_switch
    copy.error_state_indicator = msg.error_state_indicator
    return copy


class VirtualBus(can.BusABC):
    """One node on an in-process virtual channel shared with python-can's ``virtual`` interface.

    Parameters
    ----------
    channel : hashable, default "channel-0"
        The channel's name; buses of both kinds with the same name see each other's frames.
    receive_own_messages : bool, default False
        Also receive the frames this bus sends (with ``is_rx`` false).
    preserve_timestamps : bool, default False
        Keep each frame's own timestamp (the project always does: simulation time); else stamp it with
        :func:`time.time` when sent, as python-can does.
    **kwargs
        Passed to :class:`can.BusABC` (``can_filters``); python-can options that mean nothing here
        (``ignore_config``, ``bitrate``, ...) are accepted and ignored.

    Raises
    ------
    ValueError
        For ``rx_queue_size`` other than 0 (a bounded queue is not supported).
    """

    def __init__(
        self,
        channel: Any = "channel-0",
        receive_own_messages: bool = False,
        preserve_timestamps: bool = False,
        **kwargs: Any,
    ) -> None:
        if kwargs.pop("rx_queue_size", 0):
            raise ValueError("hil.bus.virtual.VirtualBus has an unbounded receive queue: rx_queue_size must be 0")
        for ignored in ("ignore_config", "bitrate", "interface", "bustype", "protocol"):
            kwargs.pop(ignored, None)
        super().__init__(channel=channel, **kwargs)
        self.channel_id = channel
        self.channel_info = f"Virtual bus channel {channel} (hil.bus.virtual)"
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        self.queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        with channels_lock:
            self._receivers: list[Any] = channels.setdefault(channel, [])
            self._receivers.append(self.queue)
        self._open = True

    def _check_open(self) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_open()
        try:
            return self.queue.get(True, timeout), False
        except queue.Empty:
            return None, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put a copy of ``msg`` in every other receiver's queue on the channel (and this bus's own when it
        receives its own messages), in the order the receivers joined.

        Raises
        ------
        can.CanOperationError
            If the bus is shut down, or a python-can receiver with a bounded queue was full for ``timeout``
            (the others still got the frame).
        """
        self._check_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        channel = self.channel_id
        own = self.queue
        all_sent = True
        for receiver in self._receivers:
            if receiver is own:
                if self.receive_own_messages:
                    own.put(copy_message(msg, timestamp, channel, False))
                continue
            try:
                receiver.put(copy_message(msg, timestamp, channel, True), True, timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")

    def shutdown(self) -> None:
        """Leave the channel (frames still queued for this bus are dropped). Idempotent."""
        super().shutdown()
        if self._open:
            self._open = False
            with channels_lock:
                self._receivers.remove(self.queue)
                if not self._receivers and channels.get(self.channel_id) is self._receivers:
                    del channels[self.channel_id]
