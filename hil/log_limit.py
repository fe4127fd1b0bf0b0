"""Bounded traffic logs: the ``log_limit`` of ``SimBus.log`` and of ``LockstepNetwork.sent`` / ``.received``.

Each of these logs (:attr:`hil.bus.simbus.SimBus.log`, :attr:`hil.host.lockstep.LockstepNetwork.sent` and
``received``) is a plain ``list`` (users slice it: ``network.sent[-3:]``) that keeps only its newest entries, so
that a long run does not grow without bound. It is trimmed in amortised constant time: once it holds more than
``2 * limit`` entries, the oldest are deleted down to ``limit``. So it always holds the last ``limit`` entries
(all of them while fewer have been appended) and never more than ``2 * limit``. Its owner counts the entries
deleted, so that ``dropped + len(log)`` is the number ever appended and ``log[i]`` is entry number
``dropped + i`` since the start.

``None`` keeps every entry (the behaviour before the limit existed).
"""

from __future__ import annotations

import operator
import sys
from typing import Final

__all__ = ["DEFAULT_LOG_LIMIT", "check_log_limit", "log_capacity"]

#: Entries a traffic log keeps by default: some 12 s of a 1 kHz 3-drive cycle (8 frames a millisecond). At most
#: twice as many are held at once, some 35 MB of frames (65 MB for a SimBus log, whose entries are larger).
DEFAULT_LOG_LIMIT: Final = 100_000


def check_log_limit(value: object, owner: str) -> int | None:
    """Validate a ``log_limit`` argument.

    Parameters
    ----------
    value : object
        A positive integer (entries kept), or ``None`` (keep all).
    owner : str
        Who takes it, for the message (``"SimBus"``).

    Returns
    -------
    int or None

    Raises
    ------
    ValueError
        For anything else (``True``, 0, a negative number, a float), naming ``log_limit``.
    """
    if value is None:
        return None
    message = f"{owner}: log_limit must be a positive integer (entries kept) or None (keep all), got {value!r}"
    if isinstance(value, bool):
        raise ValueError(message)
    try:
        limit = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(message) from None
    if limit <= 0:
        raise ValueError(message)
    return limit


def log_capacity(limit: int | None) -> int:
    """The length beyond which a log of this limit is trimmed (``2 * limit``; no length for ``None``)."""
    return sys.maxsize if limit is None else 2 * limit
