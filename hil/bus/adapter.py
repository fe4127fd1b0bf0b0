"""The one conversion between python-can's ``can.Message`` and the core's :class:`~epos.frames.CanFrame`.

Time never crosses this edge unchanged in the inbound direction: a received message carries a wall-clock or
hardware timestamp, which is kept apart in :attr:`Received.bus_timestamp_s`; the frame itself is stamped with
simulation time. Outbound, the frame's simulation time becomes the message timestamp, which python-can's
virtual bus keeps when built with ``preserve_timestamps=True``.

Bus trouble that a real installation survives is counted, not raised (:class:`BusPort`): a refused send
(full transmit queue, ``ENOBUFS``; interface down, ``ENETDOWN``), the one receive error SocketCAN reports to
each socket when its interface goes down, and error frames from the controller.
"""

from __future__ import annotations

import errno
import logging
from typing import NamedTuple

import can
from can import BusABC

from epos.frames import CanFrame

__all__ = ["BusABC", "BusPort", "Received", "from_message", "to_message"]

logger = logging.getLogger(__name__)

#: Individual failures logged before only every _LOG_EVERY-th one is.
_LOG_FIRST = 10
_LOG_EVERY = 1000

#: Receive errors the bus recovers from. SocketCAN reports ``ENETDOWN`` once to every socket bound to an
#: interface that goes down (``ip link set dev vcan0 down``); the socket stays bound and receives again when
#: the interface is up. Anything else (``ENODEV``: the interface was deleted, the socket is unbound for good)
#: still ends the run.
_TRANSIENT_RECEIVE_ERRNOS = frozenset({errno.ENETDOWN})


def _should_log(count: int) -> bool:
    return count <= _LOG_FIRST or count % _LOG_EVERY == 0


class Received(NamedTuple):
    """A frame taken off a python-can bus.

    Attributes
    ----------
    frame : CanFrame
        The frame, stamped with simulation time.
    bus_timestamp_s : float
        The message's own timestamp in seconds (wall clock or the interface's hardware clock, as
        python-can reports it). Never simulation time; for diagnostics and latency figures only.
    """

    frame: CanFrame
    bus_timestamp_s: float


def to_message(frame: CanFrame) -> can.Message:
    """Build the python-can message for ``frame``.

    Parameters
    ----------
    frame : CanFrame
        A classic CAN frame (data, remote or error frame).

    Returns
    -------
    can.Message
        With ``timestamp = frame.timestamp_us * 1e-6`` (simulation time in seconds).

    Raises
    ------
    ValueError
        If the frame is not a valid classic CAN frame (identifier out of range, more than 8 data bytes,
        remote frame with data, remote error frame); python-can's own check.
    """
    return can.Message(
        timestamp=frame.timestamp_us * 1e-6,
        arbitration_id=frame.can_id,
        is_extended_id=frame.extended,
        is_remote_frame=frame.rtr,
        is_error_frame=frame.error,
        dlc=frame.length,
        data=None if frame.rtr else frame.data,
        check=True,
    )


def from_message(msg: can.Message, now_us: int) -> Received:
    """Convert a received python-can message, stamping it with simulation time.

    Parameters
    ----------
    msg : can.Message
        A classic CAN message: data, remote or error frame.
    now_us : int
        Simulation time to stamp the frame with, in microseconds.

    Returns
    -------
    Received
        The frame (``timestamp_us = now_us``) and, apart, the message's own timestamp.

    Raises
    ------
    ValueError
        If ``msg`` is a CAN FD frame: the EPOS2 and :class:`CanFrame` are classic CAN only.
    """
    if msg.is_fd:
        raise ValueError(f"CAN FD frame {msg.arbitration_id:#x} cannot be represented as a classic CanFrame")
    if msg.is_remote_frame:
        frame = CanFrame(
            can_id=msg.arbitration_id,
            rtr=True,
            extended=msg.is_extended_id,
            dlc=msg.dlc,
            timestamp_us=now_us,
        )
    else:
        frame = CanFrame(
            can_id=msg.arbitration_id,
            data=bytes(msg.data),
            extended=msg.is_extended_id,
            timestamp_us=now_us,
            error=msg.is_error_frame,
        )
    return Received(frame, float(msg.timestamp))


class BusPort:
    """A python-can bus seen as :class:`CanFrame` traffic, for the real-time loop.

    Parameters
    ----------
    bus : can.BusABC
        An open bus. The port neither opens nor shuts it down.

    Attributes
    ----------
    bus : can.BusABC
        The bus.
    frames_in : int
        Frames taken off the bus and converted.
    frames_rejected : int
        Messages taken off the bus that are not classic CAN (CAN FD); logged and dropped, as a classic CAN
        controller cannot receive them either.
    frames_out : int
        Frames sent.
    send_errors : int
        Sends that failed with ``can.CanError`` (a full transmit queue, ``ENOBUFS``; the interface down,
        ``ENETDOWN``); logged, not raised. The frame is lost, as on a controller that cannot queue it.
    receive_errors : int
        Receives that failed with a transient error (SocketCAN's ``ENETDOWN`` when the interface goes
        down); logged, not raised.
    error_frames : int
        Error frames taken off the bus (counted in :attr:`frames_in` too, and passed on: the drives
        ignore them); the first ones are logged.
    """

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.frames_in = 0
        self.frames_rejected = 0
        self.frames_out = 0
        self.send_errors = 0
        self.receive_errors = 0
        self.error_frames = 0

    def send(self, frame: CanFrame) -> bool:
        """Send ``frame`` (timestamp: its simulation time).

        Returns
        -------
        bool
            ``False`` if the bus refused it with ``can.CanError`` (counted and logged).

        Raises
        ------
        ValueError
            If the frame is not a valid classic CAN frame (a bug of its producer).
        """
        msg = to_message(frame)
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            self.send_errors += 1
            if _should_log(self.send_errors):
                logger.warning("send failed (%d so far) for frame %s: %s", self.send_errors, frame, exc)
            return False
        self.frames_out += 1
        return True

    def drain(self, now_us: int) -> list[Received]:
        """Take every message already waiting on the bus, without blocking.

        The same as :meth:`receive` with ``timeout_s = 0``.

        Parameters
        ----------
        now_us : int
            Simulation time to stamp the frames with, in microseconds.

        Returns
        -------
        list of Received
            In arrival order.

        Raises
        ------
        can.CanError
            If the bus fails while receiving for any reason but a transient one (see :meth:`receive`).
        """
        return self.receive(0.0, now_us)

    def receive(self, timeout_s: float, now_us: int) -> list[Received]:
        """Wait up to ``timeout_s`` for a message, then take every message waiting behind it, without blocking.

        One blocking ``bus.recv(timeout=timeout_s)``, then ``bus.recv(timeout=0)`` until the bus is empty: the
        real-time loop waits here for its next tick, so that a frame is taken off the bus as it arrives
        instead of at the next wake-up. A transient receive error (the interface went down) ends the call:
        it is counted in :attr:`receive_errors` and logged, and the frames taken before it are returned.

        Parameters
        ----------
        timeout_s : float
            Longest wait for the first message, in seconds of wall time; 0 does not block.
        now_us : int
            Simulation time to stamp the frames with, in microseconds.

        Returns
        -------
        list of Received
            In arrival order; empty if nothing came in time, or only CAN FD frames (counted in
            :attr:`frames_rejected`).

        Raises
        ------
        can.CanError
            If the bus fails while receiving for any other reason (not counted: the interface is gone).
        """
        received: list[Received] = []
        timeout = timeout_s
        while True:
            try:
                msg = self.bus.recv(timeout=timeout)
            except can.CanOperationError as exc:
                if exc.error_code not in _TRANSIENT_RECEIVE_ERRNOS:
                    raise
                self.receive_errors += 1
                if _should_log(self.receive_errors):
                    logger.warning("receive failed (%d so far), carrying on: %s", self.receive_errors, exc)
                break
            if msg is None:
                break
            timeout = 0.0
            try:
                item = from_message(msg, now_us)
            except ValueError as exc:
                self.frames_rejected += 1
                if _should_log(self.frames_rejected):
                    logger.warning("frame rejected (%d so far): %s", self.frames_rejected, exc)
                continue
            if item.frame.error:
                self.error_frames += 1
                if _should_log(self.error_frames):
                    logger.warning(
                        "error frame received (%d so far): class 0x%08X, data %s",
                        self.error_frames, item.frame.can_id, item.frame.data.hex(" ").upper() or "-",
                    )
            received.append(item)
        self.frames_in += len(received)
        return received
