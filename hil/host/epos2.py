"""What the python canopen library lacks for a maxon EPOS2: modes, state sequences, PDO layouts, parameters.

canopen's :class:`~canopen.profiles.p402.BaseNode402` knows only the CiA 402 mode names, decodes the
statusword without maxon's rule and waits on the wall clock. The helpers here talk to any canopen
:class:`~canopen.RemoteNode` (a ``BaseNode402`` included) over SDO, the way maxon's own library (the EPOS
Command Library, "VCS") drives an EPOS2:

- :class:`MaxonMode` and :func:`set_operation_mode`: maxon's mode numbers on 0x6060, confirmed on 0x6061;
- :func:`enable`, :func:`disable`, :func:`quick_stop`, :func:`fault_reset`: the controlword sequences of
  ``VCS_SetEnableState``, ``VCS_SetDisableState``, ``VCS_SetQuickStopState`` and ``VCS_ClearFault``, each
  confirmed from the statusword with maxon's decode rule (:func:`decode_state`);
- :func:`read_identity`: 0x1018 and the EPOS2 version record 0x2003;
- :class:`PdoLayout` and :func:`apply_pdo_layout`: a PDO set written through canopen's PDO API in NMT
  Pre-operational, the unused PDOs disabled, and read back;
- :class:`PdoValues`: the values of one canopen PDO map, read from its data in one go and written into it, as
  ``.raw`` reads and writes them at a fraction of the cost (a cyclic host's every millisecond);
- :func:`download_parameters`: a TOML parameter file, checked whole, written over SDO and read back,
  returning what changed; :func:`store_parameters`, :func:`restore_defaults`, :func:`reset_node`.

Waiting without a wall clock
----------------------------
Every wait is a bounded loop of SDO reads: at most ``max_polls`` reads after the first, with a call of the
``poll`` hook between two reads. The default hook (:func:`default_poll`) advances simulated time by
:data:`POLL_INTERVAL_US` on a network that owns simulated time (one with a ``run_for(duration_us)``
method, as :class:`hil.host.lockstep.LockstepNetwork` has) and sleeps that long on a real bus. No helper
waits for an unsolicited frame (a TxPDO, a heartbeat, a boot-up): in lockstep such a frame only comes
when the host makes time pass, so such a wait would hang. Every failure raises :class:`Epos2Error`
naming the node and, for state changes, the state and statusword it got stuck in.
"""

from __future__ import annotations

import logging
import math
import operator
import os
import re
import struct
import sys
import time
import tomllib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Any, Final

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable, datatypes
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from canopen_dict.indices import (
    RESTORE_SIGNATURE,
    RPDO_COMMUNICATION,
    RPDO_MAPPING,
    STORE_SIGNATURE,
    TPDO_COMMUNICATION,
    TPDO_MAPPING,
    IdentitySub,
    ODIndex,
    PdoCommunicationSub,
    RestoreParametersSub,
    StoreParametersSub,
    VersionSub,
)

__all__ = [
    "CURRENT_MODE_COMPACT",
    "CURRENT_MODE_SYNC",
    "DEFAULT_MAX_POLLS",
    "POLL_INTERVAL_US",
    "POSITION_MODE_SYNC",
    "STANDARD_LAYOUTS",
    "VELOCITY_MODE_SYNC",
    "DriveState",
    "Epos2Error",
    "Identity",
    "MaxonMode",
    "ParameterChange",
    "ParameterDiff",
    "ParameterFileError",
    "ParameterSetting",
    "PdoLayout",
    "PdoValues",
    "RxPdo",
    "TxPdo",
    "apply_pdo_layout",
    "decode_state",
    "default_poll",
    "disable",
    "download_parameters",
    "enable",
    "fault_reset",
    "layout_objects",
    "load_parameter_file",
    "quick_stop",
    "read_identity",
    "read_operation_mode",
    "read_statusword",
    "reset_node",
    "restore_defaults",
    "set_operation_mode",
    "store_parameters",
]

logger = logging.getLogger(__name__)

#: The poll hook: called between two SDO reads of a bounded wait.
Poll = Callable[[], object]

#: Time one default poll lets pass: simulated time on a simulated network, a sleep on a real bus.
POLL_INTERVAL_US: Final[int] = 1000
#: Default bound of a wait: SDO reads after the first (with the default hook, about 0.5 s plus SDO time).
DEFAULT_MAX_POLLS: Final[int] = 500
#: Default bound of :func:`reset_node`'s wait for the drive to answer again (maxon's library gives up
#: after 8 s; a silent drive costs canopen's SDO time-out per attempt on a real bus).
RESET_MAX_POLLS: Final[int] = 40
#: How long :func:`store_parameters` waits for the drive's answer to 'save' (maxon's library: 5000 ms).
STORE_TIMEOUT_S: Final[float] = 5.0


# -- errors -------------------------------------------------------------------------------------------


class Epos2Error(RuntimeError):
    """An EPOS2 did not do what a helper asked: refused (SDO abort), did not answer, or did not get there.

    Attributes
    ----------
    node_id : int
        The drive's node ID.
    state : DriveState or None
        For a state change: the state the drive was last read in.
    statusword : int or None
        For a state change: the statusword last read.
    abort_code : int or None
        The drive's SDO abort code, when it refused a request.
    """

    def __init__(
        self,
        message: str,
        *,
        node_id: int,
        state: DriveState | None = None,
        statusword: int | None = None,
        abort_code: int | None = None,
    ) -> None:
        super().__init__(message)
        self.node_id = node_id
        self.state = state
        self.statusword = statusword
        self.abort_code = abort_code


class ParameterFileError(ValueError):
    """A parameter file that cannot be used: nothing was written to the drive.

    Attributes
    ----------
    path : str
        The file.
    problems : tuple of str
        One line per problem found (the whole file is checked before anything is written).
    """

    def __init__(self, path: str, problems: Sequence[str]) -> None:
        self.path = path
        self.problems = tuple(problems)
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"parameter file {path}: {len(self.problems)} problem(s), nothing written:\n{lines}")


# -- modes ------------------------------------------------------------------------------------------


class MaxonMode(IntEnum):
    """EPOS2 modes of operation, the values of 0x6060 / 0x6061 (INT8), with maxon's negative numbers."""

    PROFILE_POSITION = 1
    PROFILE_VELOCITY = 3
    HOMING = 6
    INTERPOLATED_POSITION = 7
    POSITION = -1
    """Position Mode: direct position set value 0x2062."""
    VELOCITY = -2
    """Velocity Mode: direct velocity set value 0x206B."""
    CURRENT = -3
    """Current Mode: current set value 0x2030, mA."""
    DIAGNOSTIC = -4
    """Used by maxon's GUI only; maxon's EPOS2 library does not list it."""
    MASTER_ENCODER = -5
    STEP_DIRECTION = -6


def _mode_label(value: int) -> str:
    try:
        return f"{value} ({MaxonMode(value).name})"
    except ValueError:
        return f"{value} (not an EPOS2 mode)"


# -- device states ------------------------------------------------------------------------------------


class DriveState(IntEnum):
    """EPOS2 device states as maxon's library decodes them; the value is the decoded pattern (bits 0..6)."""

    NOT_READY_TO_SWITCH_ON = 0x0000
    SWITCH_ON_DISABLED = 0x0040
    READY_TO_SWITCH_ON = 0x0021
    SWITCHED_ON = 0x0023
    """Also maxon's Refresh and Measure Init steps of the enable sequence (bit 14 set)."""
    OPERATION_ENABLED = 0x0027
    QUICK_STOP_ACTIVE = 0x0007
    FAULT_REACTION_ACTIVE = 0x000F
    FAULT = 0x0008
    UNKNOWN = -1
    """A statusword that matches no state pattern."""


_BIT5_CLEARED_PATTERNS: Final = frozenset({0x0000, 0x0040, 0x000F, 0x0008})
_FAULTED: Final = frozenset({DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE})

#: Statusword bit 9: NMT Operational.
SW_REMOTE: Final[int] = 0x0200

# Controlwords maxon's library writes (reference 4.2 / 4.6).
CW_DISABLE_VOLTAGE: Final[int] = 0x0000
CW_QUICK_STOP: Final[int] = 0x0002
CW_SHUTDOWN: Final[int] = 0x0006
CW_SWITCH_ON_ENABLE: Final[int] = 0x000F
CW_ENABLE_HALT: Final[int] = 0x010F
CW_FAULT_RESET: Final[int] = 0x0080


def decode_state(statusword: int) -> DriveState:
    """Decode a statusword, 0x6041, with maxon's rule (``CGatewayVCStoEpos2::ReadDeviceState``).

    Take ``statusword & 0x004F``; if that is 0x0000, 0x0040, 0x000F or 0x0008, clear bit 5; then compare
    ``statusword & 0x006F`` with the state patterns.

    Parameters
    ----------
    statusword : int
        0..0xFFFF.

    Returns
    -------
    DriveState
        ``UNKNOWN`` for a pattern of no state.
    """
    if statusword & 0x004F in _BIT5_CLEARED_PATTERNS:
        statusword &= ~0x0020
    try:
        return DriveState(statusword & 0x006F)
    except ValueError:
        return DriveState.UNKNOWN


# -- polling ----------------------------------------------------------------------------------------


def default_poll(network: object) -> Poll:
    """The poll hook the helpers use when given none.

    Parameters
    ----------
    network : canopen.Network
        The node's network.

    Returns
    -------
    callable
        On a network that owns simulated time (it has a ``run_for(duration_us)`` method, as
        :class:`hil.host.lockstep.LockstepNetwork` has): run the simulation for `POLL_INTERVAL_US`.
        Otherwise (a real or virtual bus): sleep that long.
    """
    run_for = getattr(network, "run_for", None)
    if callable(run_for):
        return lambda: run_for(POLL_INTERVAL_US)
    return lambda: time.sleep(POLL_INTERVAL_US * 1e-6)


def _check_max_polls(max_polls: int) -> None:
    if isinstance(max_polls, bool) or not isinstance(max_polls, int) or max_polls < 0:
        raise ValueError(f"max_polls must be an integer >= 0, got {max_polls!r}")


# -- SDO access -------------------------------------------------------------------------------------


def _where(index: int, subindex: int) -> str:
    return f"0x{index:04X}:{subindex:02X}"


def _variable(node: canopen.RemoteNode, index: int, subindex: int) -> canopen.sdo.SdoVariable:
    try:
        obj = node.sdo[index]
        if isinstance(obj, canopen.sdo.SdoVariable):
            return obj
        return obj[subindex]
    except KeyError:
        raise Epos2Error(
            f"node {node.id}: {_where(index, subindex)} is not in the node's object dictionary (its EDS)",
            node_id=node.id,
        ) from None


def _read(node: canopen.RemoteNode, index: int, subindex: int = 0, *, what: str = "") -> int:
    try:
        return int(_variable(node, index, subindex).raw)
    except SdoAbortedError as exc:
        raise Epos2Error(
            f"node {node.id}: reading {_where(index, subindex)}{what} refused: SDO abort 0x{exc.code:08X} "
            f"({_abort_text(exc)})",
            node_id=node.id,
            abort_code=exc.code,
        ) from exc
    except SdoCommunicationError as exc:
        raise Epos2Error(
            f"node {node.id}: no SDO answer reading {_where(index, subindex)}{what}: {exc}", node_id=node.id
        ) from exc


def _write(node: canopen.RemoteNode, index: int, subindex: int, value: int, *, what: str = "") -> None:
    try:
        _variable(node, index, subindex).raw = value
    except SdoAbortedError as exc:
        raise Epos2Error(
            f"node {node.id}: writing {_where(index, subindex)}{what} = {value} refused by the drive: "
            f"SDO abort 0x{exc.code:08X} ({_abort_text(exc)})",
            node_id=node.id,
            abort_code=exc.code,
        ) from exc
    except SdoCommunicationError as exc:
        raise Epos2Error(
            f"node {node.id}: no SDO answer writing {_where(index, subindex)}{what} = {value}: {exc}",
            node_id=node.id,
        ) from exc


def _abort_text(exc: SdoAbortedError) -> str:
    return SdoAbortedError.CODES.get(exc.code, "unknown abort code")


def read_statusword(node: canopen.RemoteNode) -> int:
    """Read the statusword 0x6041 over SDO (never from a TxPDO cache).

    Raises
    ------
    Epos2Error
        If the drive refuses or does not answer.
    """
    return _read(node, ODIndex.STATUSWORD, what=" (statusword)")


def _error_details(node: canopen.RemoteNode) -> str:
    """'error register 0x11, newest error 0x8210' for a fault message; empty if it cannot be read."""
    try:
        register = _read(node, ODIndex.ERROR_REGISTER)
        count = _read(node, ODIndex.ERROR_HISTORY, 0)
        text = f"error register 0x1001 = 0x{register:02X}"
        if count:
            newest = _read(node, ODIndex.ERROR_HISTORY, 1)
            text += f", {count} error(s) in 0x1003, newest 0x{newest & 0xFFFF:04X}"
        return text
    except Epos2Error:
        return ""


def _mode_details(node: canopen.RemoteNode) -> str:
    try:
        return f"mode of operation display 0x6061 = {_mode_label(_read(node, ODIndex.MODES_OF_OPERATION_DISPLAY))}"
    except Epos2Error:
        return ""


def _wait_for_state(
    node: canopen.RemoteNode,
    wanted: frozenset[DriveState],
    action: str,
    poll: Poll | None,
    max_polls: int,
    *,
    details: Callable[[canopen.RemoteNode], str] = _error_details,
    stop_on_fault: bool = True,
) -> int:
    """Read 0x6041 until it decodes to one of ``wanted``; return that statusword.

    With ``stop_on_fault``, a fault on the way (when no fault state is wanted) ends the wait at once.
    """
    hook = poll if poll is not None else default_poll(node.network)
    statusword = 0
    state = DriveState.UNKNOWN
    for attempt in range(max_polls + 1):
        statusword = read_statusword(node)
        state = decode_state(statusword)
        if state in wanted:
            return statusword
        if stop_on_fault and state in _FAULTED and not wanted & _FAULTED:
            extra = _error_details(node)
            raise Epos2Error(
                f"node {node.id}: {action}: the drive went to {state.name} (statusword 0x{statusword:04X})"
                + (f"; {extra}" if extra else ""),
                node_id=node.id,
                state=state,
                statusword=statusword,
            )
        if attempt < max_polls:
            hook()
    names = " or ".join(sorted(s.name for s in wanted))
    extra = details(node)
    raise Epos2Error(
        f"node {node.id}: {action}: expected {names}, but it still reads {state.name} "
        f"(statusword 0x{statusword:04X}) after {max_polls} polls" + (f"; {extra}" if extra else ""),
        node_id=node.id,
        state=state,
        statusword=statusword,
    )


# -- modes of operation -----------------------------------------------------------------------------


def read_operation_mode(node: canopen.RemoteNode) -> MaxonMode | int:
    """Read the mode of operation display, 0x6061 (a `MaxonMode` when the value is one)."""
    value = _read(node, ODIndex.MODES_OF_OPERATION_DISPLAY, what=" (mode of operation display)")
    try:
        return MaxonMode(value)
    except ValueError:
        return value


def set_operation_mode(
    node: canopen.RemoteNode,
    mode: MaxonMode | int,
    *,
    poll: Poll | None = None,
    max_polls: int = DEFAULT_MAX_POLLS,
) -> MaxonMode | int:
    """Write the mode of operation 0x6060 and wait until 0x6061 shows it (``VCS_SetOperationMode``).

    Parameters
    ----------
    node : canopen.RemoteNode
    mode : MaxonMode or int
        An EPOS2 mode number (INT8). A number the drive does not run is sent all the same: the drive's
        refusal is the answer.
    poll : callable, optional
        Called between two reads of 0x6061 (default: :func:`default_poll`).
    max_polls : int, default DEFAULT_MAX_POLLS

    Returns
    -------
    MaxonMode or int
        The mode 0x6061 shows.

    Raises
    ------
    ValueError
        If ``mode`` is not an integer in -128..127 (nothing is sent).
    Epos2Error
        If the drive refuses the mode (its SDO abort code in the message and in ``abort_code``), or 0x6061
        does not show it within ``max_polls`` polls.
    """
    if isinstance(mode, bool) or not isinstance(mode, int) or not -128 <= mode <= 127:
        raise ValueError(f"an operation mode is an INT8 (-128..127), got {mode!r}")
    _check_max_polls(max_polls)
    value = int(mode)
    try:
        _variable(node, ODIndex.MODES_OF_OPERATION, 0).raw = value
    except SdoAbortedError as exc:
        raise Epos2Error(
            f"node {node.id}: the drive refused operation mode {_mode_label(value)} on 0x6060: "
            f"SDO abort 0x{exc.code:08X} ({_abort_text(exc)})",
            node_id=node.id,
            abort_code=exc.code,
        ) from exc
    except SdoCommunicationError as exc:
        raise Epos2Error(f"node {node.id}: no SDO answer writing 0x6060 = {value}: {exc}", node_id=node.id) from exc
    hook = poll if poll is not None else default_poll(node.network)
    shown: MaxonMode | int = 0
    for attempt in range(max_polls + 1):
        shown = read_operation_mode(node)
        if shown == value:
            return shown
        if attempt < max_polls:
            hook()
    raise Epos2Error(
        f"node {node.id}: 0x6061 shows mode {_mode_label(int(shown))}, not {_mode_label(value)}, "
        f"{max_polls} polls after writing 0x6060",
        node_id=node.id,
    )


# -- device control -----------------------------------------------------------------------------------


def enable(
    node: canopen.RemoteNode,
    *,
    halt: bool = True,
    poll: Poll | None = None,
    max_polls: int = DEFAULT_MAX_POLLS,
) -> int:
    """Bring the drive to Operation Enabled as ``VCS_SetEnableState`` does.

    From Switch On Disabled: 0x6040 = 0x0006, wait for Ready to Switch On; 0x000F, wait for Operation
    Enabled (the drive passes Switched On, Refresh and Measure Init on its own); then 0x010F, wait for
    Operation Enabled. From Ready to Switch On the first step is left out; from Switched On or Quick Stop
    Active only 0x010F is written. Already enabled: nothing is written. Not Ready to Switch On (booting):
    first wait until it ends.

    Parameters
    ----------
    node : canopen.RemoteNode
    halt : bool, default True
        End with 0x010F, the Halt bit set, as maxon's library does (in the profile modes no motion starts
        on enabling). False ends with 0x000F. A host that then sends the controlword in an RxPDO sends its
        own value every cycle anyway.
    poll : callable, optional
        Called between two reads of 0x6041 (default: :func:`default_poll`).
    max_polls : int, default DEFAULT_MAX_POLLS
        Bound of each wait.

    Returns
    -------
    int
        The statusword read in Operation Enabled (0x0137 in Pre-operational, 0x0337 in Operational, plus
        mode bits).

    Raises
    ------
    Epos2Error
        If the drive is in Fault (reset it with :func:`fault_reset` first), goes to Fault on the way, or
        does not reach a step within ``max_polls`` polls; the message names the state and statusword it
        got stuck in, with the mode of operation.
    """
    _check_max_polls(max_polls)
    final = CW_ENABLE_HALT if halt else CW_SWITCH_ON_ENABLE
    action = "enable"
    statusword = read_statusword(node)
    state = decode_state(statusword)
    if state is DriveState.NOT_READY_TO_SWITCH_ON:
        statusword = _wait_for_state(node, frozenset({DriveState.SWITCH_ON_DISABLED}), action, poll, max_polls)
        state = decode_state(statusword)
    if state is DriveState.OPERATION_ENABLED:
        return statusword
    if state in _FAULTED or state is DriveState.UNKNOWN:
        extra = _error_details(node) if state in _FAULTED else ""
        raise Epos2Error(
            f"node {node.id}: enable: the drive is in {state.name} (statusword 0x{statusword:04X})"
            + (", reset the fault first (fault_reset)" if state in _FAULTED else "")
            + (f"; {extra}" if extra else ""),
            node_id=node.id,
            state=state,
            statusword=statusword,
        )
    enabled = frozenset({DriveState.OPERATION_ENABLED})
    if state is DriveState.SWITCH_ON_DISABLED:
        _write(node, ODIndex.CONTROLWORD, 0, CW_SHUTDOWN, what=" (controlword, shutdown)")
        _wait_for_state(node, frozenset({DriveState.READY_TO_SWITCH_ON}), action, poll, max_polls)
        state = DriveState.READY_TO_SWITCH_ON
    if state is DriveState.READY_TO_SWITCH_ON:
        _write(node, ODIndex.CONTROLWORD, 0, CW_SWITCH_ON_ENABLE, what=" (controlword, switch on and enable)")
        statusword = _wait_for_state(node, enabled, action, poll, max_polls, details=_mode_details)
        if final == CW_SWITCH_ON_ENABLE:
            return statusword
    _write(node, ODIndex.CONTROLWORD, 0, final, what=" (controlword, enable operation)")
    return _wait_for_state(node, enabled, action, poll, max_polls, details=_mode_details)


def disable(
    node: canopen.RemoteNode,
    *,
    poll: Poll | None = None,
    max_polls: int = DEFAULT_MAX_POLLS,
) -> int:
    """Switch the power stage off as ``VCS_SetDisableState`` does: 0x6040 = 0x0000, wait for Switch On Disabled.

    A drive already in Switch On Disabled or in Fault is left as it is (nothing is written); in Fault
    Reaction Active the helper waits for Fault.

    Returns
    -------
    int
        The statusword read at the end (0x0140 / 0x0340 when disabled; a Fault statusword if it was in Fault).

    Raises
    ------
    Epos2Error
        If the drive does not reach Switch On Disabled within ``max_polls`` polls, or goes to Fault.
    """
    _check_max_polls(max_polls)
    statusword = read_statusword(node)
    state = decode_state(statusword)
    if state in (DriveState.SWITCH_ON_DISABLED, DriveState.FAULT):
        return statusword
    if state is DriveState.FAULT_REACTION_ACTIVE:
        return _wait_for_state(node, frozenset({DriveState.FAULT}), "disable", poll, max_polls)
    _write(node, ODIndex.CONTROLWORD, 0, CW_DISABLE_VOLTAGE, what=" (controlword, disable voltage)")
    return _wait_for_state(node, frozenset({DriveState.SWITCH_ON_DISABLED}), "disable", poll, max_polls)


def quick_stop(
    node: canopen.RemoteNode,
    *,
    poll: Poll | None = None,
    max_polls: int = DEFAULT_MAX_POLLS,
) -> int:
    """Quick stop as ``VCS_SetQuickStopState`` does (0x6040 = 0x0002), confirmed from the statusword.

    From Operation Enabled (or Quick Stop Active) the drive goes to Quick Stop Active: it ramps down with
    the quick-stop deceleration 0x6085 and stays there until :func:`enable` (transition 16) or
    :func:`disable` (12). From Ready to Switch On or Switched On it goes to Switch On Disabled (7, 10).
    In Fault nothing is written.

    Returns
    -------
    int
        The statusword read at the end (0x0117 / 0x0317 in Quick Stop Active).

    Raises
    ------
    Epos2Error
        If the drive does not get there within ``max_polls`` polls, or goes to Fault.
    """
    _check_max_polls(max_polls)
    statusword = read_statusword(node)
    state = decode_state(statusword)
    if state in _FAULTED:
        return statusword
    _write(node, ODIndex.CONTROLWORD, 0, CW_QUICK_STOP, what=" (controlword, quick stop)")
    if state in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE):
        wanted = frozenset({DriveState.QUICK_STOP_ACTIVE})
    else:
        # Switched On also covers the drive's Refresh / Measure Init steps: a command written there acts
        # once Operation Enabled is reached, hence Quick Stop Active.
        wanted = frozenset({DriveState.SWITCH_ON_DISABLED, DriveState.QUICK_STOP_ACTIVE})
    return _wait_for_state(node, wanted, "quick stop", poll, max_polls)


def fault_reset(
    node: canopen.RemoteNode,
    *,
    poll: Poll | None = None,
    max_polls: int = DEFAULT_MAX_POLLS,
) -> int:
    """Clear a fault as ``VCS_ClearFault`` does: 0x6040 = 0x0080, then 0x1003:00 = 0 (error history emptied).

    In Fault Reaction Active the helper first waits for Fault (a command written during the reaction may
    be lost). In Fault it writes 0x0080 and waits for Switch On Disabled; if the controlword last written
    already has bit 7 set (a fault reset that did not clear the fault), it writes 0x0000 first, so that
    bit 7 rises again. Outside Fault 0x0080 is no command (CiA 402) and is not written; the error history
    is cleared in every case, and read back.

    Returns
    -------
    int
        The statusword read at the end (0x0140 / 0x0340 after a reset from Fault).

    Raises
    ------
    Epos2Error
        If the drive stays in Fault (the cause is still present; the message gives 0x1001 and the newest
        0x1003 entry, and the history is left as it is), or 0x1003 is not emptied.
    """
    _check_max_polls(max_polls)
    statusword = read_statusword(node)
    state = decode_state(statusword)
    if state is DriveState.FAULT_REACTION_ACTIVE:
        statusword = _wait_for_state(node, frozenset({DriveState.FAULT}), "fault reset", poll, max_polls)
        state = DriveState.FAULT
    if state is DriveState.FAULT:
        if _read(node, ODIndex.CONTROLWORD, what=" (controlword)") & CW_FAULT_RESET:
            _write(node, ODIndex.CONTROLWORD, 0, CW_DISABLE_VOLTAGE, what=" (controlword, bit 7 low)")
        _write(node, ODIndex.CONTROLWORD, 0, CW_FAULT_RESET, what=" (controlword, fault reset)")
        # The drive shows Fault until it has carried out the reset (or for good, if the cause persists).
        statusword = _wait_for_state(
            node, frozenset({DriveState.SWITCH_ON_DISABLED}), "fault reset", poll, max_polls, stop_on_fault=False
        )
    _write(node, ODIndex.ERROR_HISTORY, 0, 0, what=" (clear the error history)")
    remaining = _read(node, ODIndex.ERROR_HISTORY, 0)
    if remaining:
        raise Epos2Error(
            f"node {node.id}: fault reset: 0x1003:00 reads {remaining} after writing 0 (error history not emptied)",
            node_id=node.id,
        )
    return read_statusword(node)


# -- identity -----------------------------------------------------------------------------------------

_HARDWARE_NAMES: Final[dict[int, str]] = {
    0x6120: "EPOS2 Module 36/2",
    0x6220: "EPOS2 24/5",
    0x6320: "EPOS2 50/5",
    0x6420: "EPOS2 70/10",
}


@dataclass(frozen=True)
class Identity:
    """What a drive says it is: the identity object 0x1018 and the EPOS2 version record 0x2003.

    Attributes
    ----------
    node_id : int
    vendor_id : int
        0x1018:01 (maxon: 0x000000FB).
    product_code : int
        0x1018:02 (high word hardware version, low word application number).
    revision_number : int
        0x1018:03 (high word firmware version, low word application version).
    serial_number : int
        0x1018:04.
    software_version, hardware_version, application_number, application_version : int
        0x2003:01..04.
    basesector_version : int or None
        0x2003:05, None if the dictionary has no such entry.
    """

    node_id: int
    vendor_id: int
    product_code: int
    revision_number: int
    serial_number: int
    software_version: int
    hardware_version: int
    application_number: int
    application_version: int
    basesector_version: int | None = None

    @property
    def model(self) -> str:
        """The EPOS2 size the hardware version names (compared after masking with 0xFFF0, as libepos does)."""
        return _HARDWARE_NAMES.get(self.hardware_version & 0xFFF0, f"unknown hardware 0x{self.hardware_version:04X}")

    def __str__(self) -> str:
        return (
            f"node {self.node_id}: {self.model}, vendor 0x{self.vendor_id:08X}, product 0x{self.product_code:08X}, "
            f"revision 0x{self.revision_number:08X}, serial {self.serial_number}, "
            f"firmware 0x{self.software_version:04X}, "
            f"hardware 0x{self.hardware_version:04X}, application {self.application_number}/{self.application_version}"
        )


def read_identity(node: canopen.RemoteNode) -> Identity:
    """Read 0x1018:01..04 and 0x2003:01..05 over SDO.

    Raises
    ------
    Epos2Error
        If a read is refused or not answered.
    """
    ident = ODIndex.IDENTITY_OBJECT
    version = ODIndex.VERSION
    basesector: int | None = None
    record = node.object_dictionary[version]
    if isinstance(record, (ODRecord, ODArray)) and VersionSub.BASESECTOR_VERSION in record:
        basesector = _read(node, version, VersionSub.BASESECTOR_VERSION)
    return Identity(
        node_id=node.id,
        vendor_id=_read(node, ident, IdentitySub.VENDOR_ID),
        product_code=_read(node, ident, IdentitySub.PRODUCT_CODE),
        revision_number=_read(node, ident, IdentitySub.REVISION_NUMBER),
        serial_number=_read(node, ident, IdentitySub.SERIAL_NUMBER),
        software_version=_read(node, version, VersionSub.SOFTWARE_VERSION),
        hardware_version=_read(node, version, VersionSub.HARDWARE_VERSION),
        application_number=_read(node, version, VersionSub.APPLICATION_NUMBER),
        application_version=_read(node, version, VersionSub.APPLICATION_VERSION),
        basesector_version=basesector,
    )


# -- PDO layouts ----------------------------------------------------------------------------------------

#: PDOs per direction on the EPOS2.
PDO_COUNT: Final[int] = 4
#: Transmission types: synchronous (every SYNC), on remote request only, event-driven (on change).
TRANSMISSION_SYNC: Final[int] = 1
TRANSMISSION_RTR: Final[int] = 253
TRANSMISSION_EVENT: Final[int] = 255
#: What the EPOS2 accepts (reference 3.2).
RX_TRANSMISSION_TYPES: Final = frozenset({TRANSMISSION_SYNC, TRANSMISSION_EVENT})
TX_TRANSMISSION_TYPES: Final = frozenset({TRANSMISSION_SYNC, TRANSMISSION_RTR, TRANSMISSION_EVENT})
_MAX_OBJECTS: Final[int] = 8
_MAX_BITS: Final[int] = 64
_COB_ID_INVALID: Final[int] = 1 << 31
_COB_ID_NO_RTR: Final[int] = 1 << 30
_RX_COB_BASE: Final[int] = 0x200
_TX_COB_BASE: Final[int] = 0x180

MappedObject = tuple[int, int]  # (index, subindex)


def _normalise_objects(objects: Iterable[MappedObject | int], what: str) -> tuple[MappedObject, ...]:
    out: list[MappedObject] = []
    for item in objects:
        if isinstance(item, int) and not isinstance(item, bool):
            pair = (int(item), 0)
        elif isinstance(item, tuple) and len(item) == 2 and all(_is_int(v) for v in item):
            pair = (int(item[0]), int(item[1]))
        else:
            raise ValueError(f"{what}: a mapped object is an index or (index, subindex), got {item!r}")
        if not (0 <= pair[0] <= 0xFFFF and 0 <= pair[1] <= 0xFF):
            raise ValueError(f"{what}: object {pair!r} is not a valid index / subindex")
        out.append(pair)
    if not 1 <= len(out) <= _MAX_OBJECTS:
        raise ValueError(f"{what}: a PDO maps 1..{_MAX_OBJECTS} objects, got {len(out)}")
    return tuple(out)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_pdo_common(
    number: int, transmission_type: int, cob_id: int | None, allowed: frozenset[int], what: str
) -> None:
    if isinstance(number, bool) or not isinstance(number, int) or not 1 <= number <= PDO_COUNT:
        raise ValueError(f"{what}: the PDO number must be 1..{PDO_COUNT}, got {number!r}")
    if transmission_type not in allowed:
        raise ValueError(
            f"{what}: transmission type {transmission_type!r} is not one the EPOS2 accepts ({sorted(allowed)})"
        )
    if cob_id is not None and (isinstance(cob_id, bool) or not isinstance(cob_id, int) or not 1 <= cob_id <= 0x7FF):
        raise ValueError(f"{what}: the COB-ID is an 11-bit CAN identifier 0x001..0x7FF, got {cob_id!r}")


@dataclass(frozen=True)
class RxPdo:
    """One receive PDO (host -> drive) of a layout.

    Attributes
    ----------
    number : int
        1..4 (0x1400 / 0x1600 + number - 1).
    objects : tuple of (index, subindex)
        The mapped objects in frame order; a bare index means sub-index 0. Their lengths come from the
        node's dictionary.
    transmission_type : int, default 255
        1 (applied at the next SYNC) or 255 (applied on reception).
    cob_id : int or None
        CAN identifier; None: the predefined connection set, 0x200 + 0x100 (number - 1) + node ID.
    """

    number: int
    objects: tuple[MappedObject, ...]
    transmission_type: int = TRANSMISSION_EVENT
    cob_id: int | None = None

    def __post_init__(self) -> None:
        what = f"RxPDO{self.number}"
        object.__setattr__(self, "objects", _normalise_objects(self.objects, what))
        _check_pdo_common(self.number, self.transmission_type, self.cob_id, RX_TRANSMISSION_TYPES, what)


@dataclass(frozen=True)
class TxPdo:
    """One transmit PDO (drive -> host) of a layout.

    Attributes
    ----------
    number : int
        1..4 (0x1800 / 0x1A00 + number - 1).
    objects : tuple of (index, subindex)
        As for `RxPdo`.
    transmission_type : int, default 255
        1 (sent after every SYNC), 253 (on remote request only) or 255 (on change, after the inhibit time).
    cob_id : int or None
        CAN identifier; None: 0x180 + 0x100 (number - 1) + node ID.
    inhibit_time : int or None
        0x18xx:03 in units of 100 us (for type 255); None leaves the drive's value.
    rtr_allowed : bool, default False
        COB-ID bit 30 clear; the EPOS2's defaults forbid remote requests.
    """

    number: int
    objects: tuple[MappedObject, ...]
    transmission_type: int = TRANSMISSION_EVENT
    cob_id: int | None = None
    inhibit_time: int | None = None
    rtr_allowed: bool = False

    def __post_init__(self) -> None:
        what = f"TxPDO{self.number}"
        object.__setattr__(self, "objects", _normalise_objects(self.objects, what))
        _check_pdo_common(self.number, self.transmission_type, self.cob_id, TX_TRANSMISSION_TYPES, what)
        if self.inhibit_time is not None and not (_is_int(self.inhibit_time) and 0 <= self.inhibit_time <= 0xFFFF):
            raise ValueError(f"{what}: the inhibit time is 0..65535 (x 100 us), got {self.inhibit_time!r}")


@dataclass(frozen=True)
class PdoLayout:
    """A drive's whole PDO set: the PDOs listed are configured, the others disabled.

    Attributes
    ----------
    name : str
    rx : tuple of RxPdo
    tx : tuple of TxPdo
    description : str
    """

    name: str
    rx: tuple[RxPdo, ...] = ()
    tx: tuple[TxPdo, ...] = ()
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rx", tuple(self.rx))
        object.__setattr__(self, "tx", tuple(self.tx))
        for kind, pdos, cls in (("RxPDO", self.rx, RxPdo), ("TxPDO", self.tx, TxPdo)):
            numbers = [p.number for p in pdos if isinstance(p, cls)]
            if len(numbers) != len(pdos):
                raise ValueError(f"layout {self.name!r}: {kind}s must be {cls.__name__} instances")
            if len(set(numbers)) != len(numbers):
                raise ValueError(f"layout {self.name!r}: {kind} numbers repeat: {numbers}")

    def rx_pdo(self, number: int) -> RxPdo | None:
        """RxPDO ``number`` of the layout, None if the layout leaves it disabled."""
        return next((p for p in self.rx if p.number == number), None)

    def tx_pdo(self, number: int) -> TxPdo | None:
        """TxPDO ``number`` of the layout, None if the layout leaves it disabled."""
        return next((p for p in self.tx if p.number == number), None)


_CW = ODIndex.CONTROLWORD
_SW = ODIndex.STATUSWORD

#: Cyclic current control (mode -3), everything synchronous (transmission type 1).
CURRENT_MODE_SYNC: Final = PdoLayout(
    "current-mode-sync",
    rx=(RxPdo(1, ((_CW, 0), (ODIndex.CURRENT_MODE_SETTING_VALUE, 0)), TRANSMISSION_SYNC),),
    tx=(
        TxPdo(1, ((_SW, 0), (ODIndex.POSITION_ACTUAL_VALUE, 0)), TRANSMISSION_SYNC),
        TxPdo(2, ((ODIndex.VELOCITY_ACTUAL_VALUE, 0), (ODIndex.CURRENT_ACTUAL_VALUE, 0)), TRANSMISSION_SYNC),
    ),
    description="RxPDO1 = controlword + current set value 0x2030; TxPDO1 = statusword + position actual "
    "0x6064; TxPDO2 = velocity actual 0x606C + current actual 0x6078; all synchronous",
)
#: Cyclic current control (mode -3) in one synchronous frame per drive and direction: RxPDO1 = controlword +
#: current set value (4 bytes), TxPDO1 = statusword + position actual (6 bytes) after every SYNC; no
#: velocity object: the host differences the positions (``CyclicController.velocity_window``), which at one
#: cycle is exactly what 0x606C reports. Three axes take about 0.66 ms of a 1 Mbit/s bus per cycle (SYNC,
#: three 6-byte and three 4-byte frames, stuff bits included), where `CURRENT_MODE_SYNC` needs about 1.0 ms
#: and cannot keep a 1 ms period. TxPDO2 also sends the statusword on change, so that a fault (a lost
#: master, say) shows on the bus when no SYNC comes.
CURRENT_MODE_COMPACT: Final = PdoLayout(
    "current-mode-compact",
    rx=(RxPdo(1, ((_CW, 0), (ODIndex.CURRENT_MODE_SETTING_VALUE, 0)), TRANSMISSION_SYNC),),
    tx=(
        TxPdo(1, ((_SW, 0), (ODIndex.POSITION_ACTUAL_VALUE, 0)), TRANSMISSION_SYNC),
        TxPdo(2, ((_SW, 0),), TRANSMISSION_EVENT, inhibit_time=0),
    ),
    description="RxPDO1 = controlword + current set value 0x2030; TxPDO1 = statusword + position actual 0x6064, "
    "both synchronous; TxPDO2 = statusword on change (a state change reaches the bus without SYNCs)",
)
#: Cyclic velocity control (mode -2): as `CURRENT_MODE_SYNC` with the velocity set value 0x206B.
VELOCITY_MODE_SYNC: Final = PdoLayout(
    "velocity-mode-sync",
    rx=(RxPdo(1, ((_CW, 0), (ODIndex.VELOCITY_MODE_SETTING_VALUE, 0)), TRANSMISSION_SYNC),),
    tx=CURRENT_MODE_SYNC.tx,
    description="RxPDO1 = controlword + velocity set value 0x206B; TxPDOs as current-mode-sync",
)
#: Cyclic position control (mode -1): as `CURRENT_MODE_SYNC` with the position set value 0x2062.
POSITION_MODE_SYNC: Final = PdoLayout(
    "position-mode-sync",
    rx=(RxPdo(1, ((_CW, 0), (ODIndex.POSITION_MODE_SETTING_VALUE, 0)), TRANSMISSION_SYNC),),
    tx=CURRENT_MODE_SYNC.tx,
    description="RxPDO1 = controlword + position set value 0x2062; TxPDOs as current-mode-sync",
)
#: The layouts above by name.
STANDARD_LAYOUTS: Final[dict[str, PdoLayout]] = {
    layout.name: layout for layout in (CURRENT_MODE_SYNC, CURRENT_MODE_COMPACT, VELOCITY_MODE_SYNC, POSITION_MODE_SYNC)
}


def _od_variable(od: canopen.ObjectDictionary, index: int, subindex: int) -> ODVariable | None:
    try:
        obj = od[index]
    except KeyError:
        return None
    if isinstance(obj, ODVariable):
        return obj if subindex == 0 else None
    try:
        return obj[subindex]
    except KeyError:
        return None


def _check_layout_objects(node: canopen.RemoteNode, layout: PdoLayout) -> None:
    od = node.object_dictionary
    problems: list[str] = []
    for kind, pdos in (("RxPDO", layout.rx), ("TxPDO", layout.tx)):
        for pdo in pdos:
            bits = 0
            for index, sub in pdo.objects:
                var = _od_variable(od, index, sub)
                where = f"{kind}{pdo.number} {_where(index, sub)}"
                if var is None:
                    problems.append(f"{where}: not in the node's dictionary")
                    continue
                if not var.pdo_mappable:
                    problems.append(f"{where} ({var.name}): not PDO-mappable")
                if kind == "RxPDO" and not var.writable:
                    problems.append(f"{where} ({var.name}): not writable, cannot go in an RxPDO")
                if kind == "TxPDO" and not var.readable:
                    problems.append(f"{where} ({var.name}): not readable, cannot go in a TxPDO")
                bits += len(var)
            if bits > _MAX_BITS:
                problems.append(f"{kind}{pdo.number}: {bits} bits mapped, a PDO carries at most {_MAX_BITS}")
    if problems:
        raise ValueError(f"PDO layout {layout.name!r} for node {node.id}: " + "; ".join(problems))


def _mapping_word(od: canopen.ObjectDictionary, index: int, subindex: int) -> int:
    var = _od_variable(od, index, subindex)
    assert var is not None
    return index << 16 | subindex << 8 | len(var)


def layout_objects(layout: PdoLayout, node: canopen.RemoteNode) -> dict[tuple[int, int], int]:
    """The PDO parameter values ``layout`` gives ``node``: what :func:`apply_pdo_layout` writes and reads back.

    Returns
    -------
    dict
        ``{(index, subindex): value}`` for the COB-IDs (bit 31 set on a disabled PDO, bit 30 on a TxPDO
        that forbids remote requests), transmission types, inhibit times (when the layout sets them),
        mapping counts and mapping words (0xIIIISSLL) of all eight PDOs.
    """
    _check_layout_objects(node, layout)
    od = node.object_dictionary
    out: dict[tuple[int, int], int] = {}
    cob = int(PdoCommunicationSub.COB_ID)
    ttype = int(PdoCommunicationSub.TRANSMISSION_TYPE)
    inhibit = int(PdoCommunicationSub.INHIBIT_TIME)
    for n in range(1, PDO_COUNT + 1):
        for is_rx in (True, False):
            comm = int((RPDO_COMMUNICATION if is_rx else TPDO_COMMUNICATION)[n - 1])
            mapping = int((RPDO_MAPPING if is_rx else TPDO_MAPPING)[n - 1])
            base = (_RX_COB_BASE if is_rx else _TX_COB_BASE) + 0x100 * (n - 1) + node.id
            pdo = layout.rx_pdo(n) if is_rx else layout.tx_pdo(n)
            no_rtr = 0 if is_rx else _COB_ID_NO_RTR
            if pdo is None:
                out[(comm, cob)] = base | _COB_ID_INVALID | no_rtr
                out[(comm, ttype)] = TRANSMISSION_EVENT
                out[(mapping, 0)] = 0
                continue
            if isinstance(pdo, TxPdo) and pdo.rtr_allowed:
                no_rtr = 0
            out[(comm, cob)] = (pdo.cob_id if pdo.cob_id is not None else base) | no_rtr
            out[(comm, ttype)] = pdo.transmission_type
            if isinstance(pdo, TxPdo) and pdo.inhibit_time is not None:
                out[(comm, inhibit)] = pdo.inhibit_time
            out[(mapping, 0)] = len(pdo.objects)
            for k, (index, sub) in enumerate(pdo.objects, 1):
                out[(mapping, k)] = _mapping_word(od, index, sub)
    return out


def _configure_map(pdo_map: canopen.pdo.PdoMap, pdo: RxPdo | TxPdo | None, is_rx: bool) -> None:
    """Set canopen's PdoMap to ``pdo`` (None: disabled, nothing mapped); ``save()`` writes it."""
    pdo_map.clear()
    pdo_map.inhibit_time = None
    pdo_map.event_timer = None  # the EPOS2 has no event timer (sub 5)
    pdo_map.sync_start_value = None
    if pdo is None:
        pdo_map.enabled = False
        pdo_map.cob_id = pdo_map.predefined_cob_id
        pdo_map.trans_type = TRANSMISSION_EVENT
        pdo_map.rtr_allowed = is_rx
        return
    for index, sub in pdo.objects:
        pdo_map.add_variable(index, sub)
    pdo_map.enabled = True
    pdo_map.cob_id = pdo.cob_id if pdo.cob_id is not None else pdo_map.predefined_cob_id
    pdo_map.trans_type = pdo.transmission_type
    if isinstance(pdo, TxPdo):
        pdo_map.rtr_allowed = pdo.rtr_allowed
        pdo_map.inhibit_time = pdo.inhibit_time
    else:
        pdo_map.rtr_allowed = True


def apply_pdo_layout(
    node: canopen.RemoteNode,
    layout: PdoLayout,
    *,
    verify: bool = True,
    poll: Poll | None = None,
    max_polls: int = DEFAULT_MAX_POLLS,
) -> dict[tuple[int, int], int]:
    """Configure all eight PDOs of ``node`` to ``layout`` through canopen's PDO API.

    The node is put in NMT Pre-operational (confirmed by statusword bit 9 reading 0), where the EPOS2
    accepts mapping changes. Then each PDO is written with canopen's ``PdoMap.save()``, which follows the
    CiA 301 procedure: COB-ID with bit 31 set (PDO not valid), transmission type (and inhibit time),
    mapping count 0, the mapping words, the count, and for a PDO in the layout the COB-ID again without
    bit 31. PDOs not in the layout stay disabled with nothing mapped and type 255. With ``verify`` every
    value is read back over SDO. The node is left in Pre-operational: start it with
    ``node.nmt.state = "OPERATIONAL"``.

    canopen's maps of the node (``node.rpdo[n]``, ``node.tpdo[n]``) then hold the layout, and the enabled
    TxPDOs are subscribed: ``node.tpdo[1][0x6041].raw`` is the statusword of the last TxPDO1 received,
    ``node.rpdo[1][0x6040].raw = ...`` and ``node.rpdo[1].transmit()`` send set-points.

    Parameters
    ----------
    node : canopen.RemoteNode
    layout : PdoLayout
    verify : bool, default True
        Read every written value back and compare.
    poll : callable, optional
        Called between reads of 0x6041 while waiting for Pre-operational (default: :func:`default_poll`).
    max_polls : int, default DEFAULT_MAX_POLLS

    Returns
    -------
    dict
        The values written, as :func:`layout_objects` gives them.

    Raises
    ------
    ValueError
        If the layout does not fit the node's dictionary (an object missing, not mappable, or more than
        64 bits); nothing is sent.
    Epos2Error
        If the node does not enter Pre-operational, the drive refuses a write (naming the PDO and the
        abort code), or a value reads back different.
    """
    _check_max_polls(max_polls)
    expected = layout_objects(layout, node)  # raises ValueError before anything is sent
    node.nmt.state = "PRE-OPERATIONAL"
    hook = poll if poll is not None else default_poll(node.network)
    for attempt in range(max_polls + 1):
        statusword = read_statusword(node)
        if not statusword & SW_REMOTE:
            break
        if attempt < max_polls:
            hook()
    else:
        raise Epos2Error(
            f"node {node.id}: PDO layout: the node does not enter NMT Pre-operational (statusword "
            f"0x{statusword:04X} keeps bit 9) after {max_polls} polls",
            node_id=node.id,
            statusword=statusword,
        )
    for n in range(1, PDO_COUNT + 1):
        for is_rx, maps in ((True, node.rpdo), (False, node.tpdo)):
            pdo_map = maps[n]
            pdo = layout.rx_pdo(n) if is_rx else layout.tx_pdo(n)
            _configure_map(pdo_map, pdo, is_rx)
            name = f"{'Rx' if is_rx else 'Tx'}PDO{n}"
            try:
                pdo_map.save()
            except SdoAbortedError as exc:
                raise Epos2Error(
                    f"node {node.id}: PDO layout {layout.name!r}: the drive refused {name}: SDO abort "
                    f"0x{exc.code:08X} ({_abort_text(exc)})",
                    node_id=node.id,
                    abort_code=exc.code,
                ) from exc
            except SdoCommunicationError as exc:
                raise Epos2Error(
                    f"node {node.id}: PDO layout {layout.name!r}: no SDO answer writing {name}: {exc}",
                    node_id=node.id,
                ) from exc
    if verify:
        wrong = []
        for (index, sub), value in expected.items():
            got = _read(node, index, sub)
            if got != value:
                wrong.append(f"{_where(index, sub)} reads 0x{got:08X}, expected 0x{value:08X}")
        if wrong:
            raise Epos2Error(
                f"node {node.id}: PDO layout {layout.name!r} did not read back: " + "; ".join(wrong),
                node_id=node.id,
            )
    logger.info("node %d: PDO layout %s applied", node.id, layout.name)
    return expected


# -- PDO values ----------------------------------------------------------------------------------------


# PdoValues.writer's packing step: put(data, values) -> whether it packed them (PdoValues._putter).
_Put = Callable[[bytearray, Sequence[int | float]], bool]
#: The largest finite REAL32 (the struct refuses larger floats with OverflowError).
_FLOAT32_MAX: Final = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]


def _tuple_getter(positions: Sequence[int]) -> Callable[[Sequence[Any]], tuple[Any, ...]]:
    """``operator.itemgetter(*positions)``, which returns a tuple for one position too."""
    if len(positions) == 1:
        (only,) = positions
        return lambda values: (values[only],)
    return operator.itemgetter(*positions)


class PdoValues:
    """The values one canopen ``PdoMap`` maps, read from its data in one go or written into it in place.

    ``values.read(0x6041, 0x6064)`` is ``(pdo_map[0x6041].raw, pdo_map[0x6064].raw)`` and
    ``values.write(0x2030, -120)`` is ``pdo_map[0x2030].raw = -120``, through the same public pieces of
    canopen at a fraction of the cost: a cyclic host reads a dozen values and writes half a dozen every
    millisecond, and each ``.raw`` costs a search of the map, a slice and a debug message formatted whether or
    not it is logged (about 5 us in CPython). Here the map's variables (``pdo_map.map``: their ``offset``,
    ``length`` and ``od.data_type``) give one precompiled ``struct`` for the whole frame, which decodes the
    map's data (``pdo_map.data``: the last TxPDO canopen received) in one call; a write packs the value into
    the map's data in place, as ``PdoVariable.set_data`` does, and calls ``pdo_map.update()``, as it does.
    ``pdo_map.transmit()`` then sends the data as before. An object is found as ``pdo_map[index]`` finds it:
    the first variable that maps ``index``.

    The fast path takes byte-aligned variables of the fixed-size numeric types (the 8/16/32/64-bit integers,
    REAL32/64) mapped with their full length, in a map that runs contiguously from bit 0; a value outside the
    object's ``min``/``max``, or not an ``int`` (``float`` for REAL), goes through ``.raw``. So does anything
    else: another kind of map (bit fields, 24-bit types, a boolean), a frame shorter than the map (``.raw``
    raises canopen's own error then), a value that does not fit the type. Results, warnings and exceptions
    are therefore canopen's. Nothing is logged at DEBUG level, where ``.raw`` logs every access.

    The mapping is taken from the map again whenever the map has changed (canopen's ``clear``,
    ``add_variable``, ``read``; :func:`apply_pdo_layout`).

    Parameters
    ----------
    pdo_map : canopen.pdo.PdoMap
        A TxPDO or RxPDO map of a node (``node.tpdo[1]``, ``node.rpdo[1]``).

    Notes
    -----
    On a real bus, where canopen's receive thread replaces a TxPDO's data when a frame arrives, the values one
    :meth:`read` returns come from one frame; reading ``.raw`` variable by variable can mix two.
    """

    def __init__(self, pdo_map: canopen.pdo.PdoMap) -> None:
        self.pdo_map = pdo_map
        self._bind()

    def _bind(self) -> None:
        source = self.pdo_map.map
        self._source = source
        self._count = len(source)
        variables = tuple(var for var in source if var.length)
        self._variables = variables
        codes: list[str] = []
        slots: dict[int, int] = {}
        writers: dict[int, tuple[struct.Struct, int, float, float, bool] | None] = {}
        end_bit = 0
        contiguous = True
        for position, var in enumerate(variables):
            od = var.od
            packer = od.STRUCT_TYPES.get(od.data_type)
            simple = (
                type(packer) is struct.Struct
                and od.data_type in datatypes.NUMBER_TYPES
                and isinstance(var.offset, int)
                and var.offset % 8 == 0
                and var.length == len(od)
            )
            first = var.index not in slots
            if first:
                slots[var.index] = position
            if not simple:
                contiguous = False
                if first:
                    writers[var.index] = None
                continue
            assert isinstance(packer, struct.Struct)
            if first:
                # The object's min/max within what its type holds: a value outside the type goes through .raw too,
                # which raises canopen's error (a struct refusing it would have cleared the field first).
                type_range: tuple[float, float] | None = _integer_range(od)
                if type_range is None:  # REAL32 / REAL64: the finite values of their width
                    largest = _FLOAT32_MAX if packer.size == 4 else sys.float_info.max
                    type_range = (-largest, largest)
                type_low, type_high = type_range
                low = type_low if od.min is None else max(od.min, type_low)
                high = type_high if od.max is None else min(od.max, type_high)
                writers[var.index] = (packer, var.offset // 8, low, high, od.data_type in datatypes.FLOAT_TYPES)
            contiguous = contiguous and var.offset == end_bit
            end_bit = var.offset + var.length
            codes.append(packer.format.lstrip("<"))
        self._frame = struct.Struct("<" + "".join(codes)) if contiguous and variables else None
        self._slots = slots
        self._writers = writers
        self._pickers: dict[tuple[int, ...], Callable[[Sequence[int | float]], tuple[int | float, ...]]] = {}

    def _current(self) -> None:
        if self.pdo_map.map is not self._source or len(self._source) != self._count:
            self._bind()

    @property
    def variables(self) -> tuple[canopen.pdo.PdoVariable, ...]:
        """canopen's variables of the map, in map order (those of length 0, padding, left out)."""
        self._current()
        return self._variables

    def read(self, *indices: int) -> tuple[int | float, ...]:
        """The values of objects ``indices`` in the map's data (the last frame received, for a TxPDO).

        Without ``indices``: every mapped value, in map order.

        Raises
        ------
        KeyError
            An object the map does not hold (as ``pdo_map[index]``).
        """
        pdo_map = self.pdo_map
        if pdo_map.map is not self._source or len(self._source) != self._count:  # _current(), inline: per frame
            self._bind()
        frame = self._frame
        values = None
        if frame is not None:
            try:
                values = frame.unpack_from(pdo_map.data)
            except (struct.error, TypeError):
                pass  # a short frame: .raw raises canopen's error for it
        if not indices:
            return values if values is not None else tuple(var.raw for var in self._variables)
        pick = self._pickers.get(indices)
        if pick is None:
            pick = self._picker(indices)
        if values is not None:
            return pick(values)
        return tuple(var.raw for var in pick(self._variables))  # type: ignore[attr-defined]

    def reader(self, *indices: int) -> Callable[[], tuple[int | float, ...]]:
        """A function of no arguments that returns ``read(*indices)`` at the time of the call.

        For a caller that reads the same objects every cycle: where :meth:`read` looks ``indices`` up at each call,
        this function does it once per mapping of the map (the map is checked for a change at each call, as there).
        It raises, when called, what :meth:`read` raises.
        """
        if not indices:
            return self.read
        bound: tuple[canopen.pdo.PdoVariable, ...] | None = None  # the variables `pick` was made for
        pick: Callable[[Sequence[Any]], tuple[Any, ...]] = self._picker  # replaced before the first use

        def read() -> tuple[int | float, ...]:
            nonlocal bound, pick
            pdo_map = self.pdo_map
            if pdo_map.map is not self._source or len(self._source) != self._count:  # _current(), inline
                self._bind()
            if self._variables is not bound:
                pick = self._pickers.get(indices) or self._picker(indices)
                bound = self._variables
            frame = self._frame
            if frame is not None:
                try:
                    values = frame.unpack_from(pdo_map.data)
                except (struct.error, TypeError):
                    pass  # a short frame: .raw raises canopen's error for it
                else:
                    return pick(values)
            return tuple(var.raw for var in pick(self._variables))

        return read

    def _picker(self, indices: tuple[int, ...]) -> Callable[[Sequence[Any]], tuple[Any, ...]]:
        try:
            positions = [self._slots[index] for index in indices]
        except KeyError as exc:
            raise KeyError(f"0x{exc.args[0]:04X} is not mapped in {self.pdo_map.name}") from None
        pick = _tuple_getter(positions)
        self._pickers[indices] = pick
        return pick

    def write(self, index: int, value: int | float) -> None:
        """``pdo_map[index].raw = value``: the value into the map's data, then ``pdo_map.update()``.

        Raises
        ------
        KeyError
            An object the map does not hold.
        """
        pdo_map = self.pdo_map
        if pdo_map.map is not self._source or len(self._source) != self._count:  # _current(), inline: per frame
            self._bind()
        if self._pack(index, value):
            pdo_map.update()
        else:
            self._variables[self._slots[index]].raw = value

    def write_values(self, items: Sequence[tuple[int, int | float]]) -> None:
        """:meth:`write` of each ``(index, value)`` in turn, with one ``pdo_map.update()`` after them.

        (``.raw`` updates the map itself, for each value that goes through it.) A cyclic host writes the
        controlword and the set value of one RxPDO together.

        Raises
        ------
        KeyError
            An object the map does not hold (the values before it are written).
        """
        pdo_map = self.pdo_map
        if pdo_map.map is not self._source or len(self._source) != self._count:
            self._bind()
        packed = False
        try:
            for index, value in items:
                if self._pack(index, value):
                    packed = True
                else:
                    self._variables[self._slots[index]].raw = value
        finally:
            if packed:
                pdo_map.update()

    def writer(self, *indices: int) -> Callable[[Sequence[int | float]], None]:
        """A function ``write(values)`` that does ``write_values(zip(indices, values))``.

        For a caller that writes the same objects every cycle (a cyclic host's controlword and set value): when
        their fields follow one another in the frame, in this order, on the struct path, values that pass
        :meth:`write`'s checks and fit their types are packed into the map's data with one call, then
        ``pdo_map.update()``. Otherwise (another layout, another count of values, a value that fails a check, a
        frame with no room for them) nothing is written here and :meth:`write_values` writes them all: canopen's
        encoding and errors. The layout is looked up once per mapping of the map (checked for a change at each
        call, as there).
        """
        bound: tuple[canopen.pdo.PdoVariable, ...] | None = None  # the variables `put` was made for
        put: _Put | None = None

        def write(values: Sequence[int | float]) -> None:
            nonlocal bound, put
            pdo_map = self.pdo_map
            if pdo_map.map is not self._source or len(self._source) != self._count:  # _current(), inline
                self._bind()
            if self._variables is not bound:
                put = self._putter(indices)
                bound = self._variables
            if put is not None and len(values) == len(indices):
                # The values fit their fields, so the struct refuses only before it writes: a buffer that is not
                # writable, or too short.
                try:
                    done = put(pdo_map.data, values)
                except (struct.error, TypeError):
                    done = False
                if done:
                    pdo_map.update()
                    return
            self.write_values(tuple(zip(indices, values)))

        return write

    def packing(
        self, *indices: int
    ) -> tuple[Callable[..., None], int, tuple[tuple[float, float, bool], ...]] | None:
        """How :meth:`writer` packs ``indices`` with the map as mapped now: ``(pack_into, offset, checks)``, one
        struct's ``pack_into`` for their fields from byte ``offset`` of the data, and per value ``(low, high,
        real)``: it is packed if it is an int (or a float, for ``real``) within ``[low, high]``; or None where
        :meth:`writer` writes through :meth:`write_values` (an object off the struct path, fields that do not follow
        one another). For a caller that inlines the writer for a map it checks for a change (``pdo_map.map`` is
        :attr:`bound_map` and of the same length)."""
        self._current()
        return self._packing(indices)

    @property
    def bound_map(self) -> tuple[Any, int]:
        """The map's variables' list as last bound and its length then (``pdo_map.map`` is it, and as long, while the
        map is mapped as it was)."""
        self._current()
        return self._source, self._count

    def _packing(self, indices: tuple[int, ...]) -> tuple[Callable[..., None], int, tuple[tuple[float, float, bool], ...]] | None:
        codes: list[str] = []
        checks: list[tuple[float, float, bool]] = []
        start: int | None = None
        end: int | None = None
        for index in indices:
            writer = self._writers.get(index)
            if writer is None:
                return None  # not mapped (write_values raises) or not on the struct path
            packer, offset, low, high, real = writer
            if end is None:
                start = offset
            elif offset != end:
                return None
            end = offset + packer.size
            codes.append(packer.format.lstrip("<"))
            checks.append((low, high, real))  # within the type's range already (_bind)
        if start is None:
            return None
        return struct.Struct("<" + "".join(codes)).pack_into, start, tuple(checks)

    def _putter(self, indices: tuple[int, ...]) -> _Put | None:
        """``put(data, values)``: the values of ``indices`` packed into ``data`` with one struct call, True, if each
        passes :meth:`_pack`'s check (the object's min/max within what its field's type holds); False, and
        nothing written, otherwise. ``None`` unless every object takes the struct path and their fields follow one
        another (:meth:`_packing`). One and two values (a set value; a controlword and a set value) are checked
        without a loop."""
        packing = self._packing(indices)
        if packing is None:
            return None
        pack_into, at, checks = packing
        if len(checks) == 1:
            ((low0, high0, real0),) = checks

            def put_one(data: bytearray, values: Sequence[int | float]) -> bool:
                (x,) = values
                if (type(x) is int or (real0 and type(x) is float)) and low0 <= x <= high0:
                    pack_into(data, at, x)
                    return True
                return False

            return put_one
        if len(checks) == 2:
            (low0, high0, real0), (low1, high1, real1) = checks

            def put_two(data: bytearray, values: Sequence[int | float]) -> bool:
                x, y = values
                if (
                    (type(x) is int or (real0 and type(x) is float)) and low0 <= x <= high0
                    and (type(y) is int or (real1 and type(y) is float)) and low1 <= y <= high1
                ):  # fmt: skip
                    pack_into(data, at, x, y)
                    return True
                return False

            return put_two

        def put_many(data: bytearray, values: Sequence[int | float]) -> bool:
            for value, (low, high, real) in zip(values, checks):
                if not ((type(value) is int or (real and type(value) is float)) and low <= value <= high):
                    return False
            pack_into(data, at, *values)
            return True

        return put_many

    def _pack(self, index: int, value: int | float) -> bool:
        """Pack ``value`` into the map's data where the struct path applies; False: it must go through ``.raw``
        (canopen's own encoding and errors).

        Raises
        ------
        KeyError
            An object the map does not hold.
        """
        try:
            writer = self._writers[index]
        except KeyError:
            raise KeyError(f"0x{index:04X} is not mapped in {self.pdo_map.name}") from None
        if writer is None:
            return False
        packer, offset, low, high, real = writer
        if not ((type(value) is int or (real and type(value) is float)) and low <= value <= high):
            return False
        try:
            packer.pack_into(self.pdo_map.data, offset, value)
        except (struct.error, TypeError):
            return False  # out of the type's range, or no room: .raw raises canopen's error
        return True

# -- parameter files --------------------------------------------------------------------------------

_KEY = re.compile(r"^0x([0-9A-Fa-f]{4})(?::([0-9A-Fa-f]{1,2}))?$")

_SET_POINTS: Final = frozenset(
    {
        ODIndex.CONTROLWORD,
        ODIndex.CURRENT_MODE_SETTING_VALUE,
        ODIndex.POSITION_MODE_SETTING_VALUE,
        ODIndex.VELOCITY_MODE_SETTING_VALUE,
        ODIndex.TARGET_POSITION,
        ODIndex.TARGET_VELOCITY,
        ODIndex.INTERPOLATION_DATA_RECORD,
        ODIndex.HIGH_RESOLUTION_TIME_STAMP,
    }
)
_PDO_RECORDS: Final = frozenset((*RPDO_COMMUNICATION, *RPDO_MAPPING, *TPDO_COMMUNICATION, *TPDO_MAPPING))


def _refusal(index: int) -> str | None:
    """Why an object does not belong in a parameter file (None: it may)."""
    if index in (ODIndex.STORE_PARAMETERS, ODIndex.RESTORE_DEFAULT_PARAMETERS):
        return "a command, not a parameter (use store_parameters / restore_defaults)"
    if index == ODIndex.ERROR_HISTORY:
        return "the error history (fault_reset clears it)"
    if index in _PDO_RECORDS:
        return "a PDO record (its writes must follow the CiA 301 order: use a PdoLayout and apply_pdo_layout)"
    if index in _SET_POINTS:
        return "a command or set-point, not a parameter"
    return None


def _integer_range(var: ODVariable) -> tuple[int, int] | None:
    bits = len(var)
    if var.data_type in datatypes.SIGNED_TYPES:
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    if var.data_type in datatypes.UNSIGNED_TYPES:
        return 0, (1 << bits) - 1
    return None


@dataclass(frozen=True)
class ParameterSetting:
    """One line of a parameter file: ``"0xIIII:SS" = value``."""

    index: int
    subindex: int
    value: int

    @property
    def key(self) -> str:
        return _where(self.index, self.subindex)


@dataclass(frozen=True)
class ParameterChange:
    """One object a download changed."""

    index: int
    subindex: int
    name: str
    old: int
    new: int

    def __str__(self) -> str:
        return f"{_where(self.index, self.subindex)} {self.name}: {self.old} -> {self.new}"


@dataclass(frozen=True)
class ParameterDiff:
    """What :func:`download_parameters` did.

    Attributes
    ----------
    node_id : int
    path : str
    changed : tuple of ParameterChange
        The objects whose value changed, in file order, each written and read back.
    unchanged : tuple of ParameterSetting
        The settings the drive already had (not written).
    """

    node_id: int
    path: str
    changed: tuple[ParameterChange, ...]
    unchanged: tuple[ParameterSetting, ...]

    def __str__(self) -> str:
        head = f"node {self.node_id}: {self.path}: {len(self.changed)} changed, {len(self.unchanged)} unchanged"
        return "\n".join([head, *(f"  {c}" for c in self.changed)])


def load_parameter_file(path: str | os.PathLike[str]) -> tuple[ParameterSetting, ...]:
    """Read a parameter file and check its syntax (not yet against a drive).

    The format (TOML)::

        description = "optional text"

        [parameters]
        "0x60F6:01" = 644      # index and sub-index in hexadecimal, as CiA and maxon write them
        "0x60F6:02" = 2236
        "0x1017" = 100         # no sub-index: sub-index 0
        "0x6410:01" = 0x1770   # TOML integers may be written in hex

    Parameters
    ----------
    path : str or PathLike

    Returns
    -------
    tuple of ParameterSetting
        In file order.

    Raises
    ------
    ParameterFileError
        Unreadable file, TOML syntax error, unknown top-level keys, a key that is not ``"0xIIII"`` or
        ``"0xIIII:SS"``, the same object twice, or a value that is not an integer. Every problem is listed.
    """
    name = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterFileError(name, [f"cannot read the file: {exc}"]) from exc
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterFileError(name, [f"not valid TOML: {exc}"]) from exc
    problems: list[str] = []
    unknown = sorted(set(document) - {"description", "parameters"})
    if unknown:
        problems.append(f"unknown top-level key(s) {unknown} (allowed: 'description' and the [parameters] table)")
    if "description" in document and not isinstance(document["description"], str):
        problems.append("'description' must be a string")
    table = document.get("parameters")
    if not isinstance(table, dict):
        problems.append("no [parameters] table")
        raise ParameterFileError(name, problems)
    settings: list[ParameterSetting] = []
    seen: dict[tuple[int, int], str] = {}
    for key, value in table.items():
        match = _KEY.match(key)
        if match is None:
            problems.append(f"{key!r}: a key is \"0xIIII\" or \"0xIIII:SS\" (hexadecimal index and sub-index)")
            continue
        index = int(match.group(1), 16)
        sub = int(match.group(2), 16) if match.group(2) is not None else 0
        if (index, sub) in seen:
            problems.append(f"{key!r}: the same object as {seen[(index, sub)]!r}")
            continue
        seen[(index, sub)] = key
        if isinstance(value, bool) or not isinstance(value, int):
            problems.append(f"{key!r}: the value must be an integer, got {value!r}")
            continue
        settings.append(ParameterSetting(index, sub, value))
    if not settings and not problems:
        problems.append("the [parameters] table is empty")
    if problems:
        raise ParameterFileError(name, problems)
    return tuple(settings)


def _check_settings(
    node: canopen.RemoteNode, settings: Sequence[ParameterSetting]
) -> tuple[list[str], dict[tuple[int, int], ODVariable]]:
    od = node.object_dictionary
    problems: list[str] = []
    variables: dict[tuple[int, int], ODVariable] = {}
    for s in settings:
        where = s.key
        refusal = _refusal(s.index)
        if refusal:
            problems.append(f"{where}: {refusal}")
            continue
        try:
            obj = od[s.index]
        except KeyError:
            problems.append(f"{where}: object 0x{s.index:04X} is not in the drive's dictionary")
            continue
        if isinstance(obj, ODVariable):
            if s.subindex != 0:
                problems.append(f"{where}: 0x{s.index:04X} ({obj.name}) has no sub-indices")
                continue
            var = obj
        else:
            if s.subindex not in obj:
                problems.append(f"{where}: 0x{s.index:04X} ({obj.name}) has no sub-index 0x{s.subindex:02X}")
                continue
            var = obj[s.subindex]
        if not var.writable:
            in_record = s.subindex == 0 and not isinstance(obj, ODVariable)
            hint = f"; name a sub-index, e.g. 0x{s.index:04X}:01" if in_record else ""
            problems.append(f"{where} ({var.name}): not writable (access {var.access_type}){hint}")
            continue
        if not var.readable:
            problems.append(f"{where} ({var.name}): write-only, cannot be verified")
            continue
        limits = _integer_range(var)
        if limits is None:
            problems.append(f"{where} ({var.name}): only integer objects can be set from a parameter file")
            continue
        low, high = limits
        if var.min is not None:
            low = max(low, int(var.min))
        if var.max is not None:
            high = min(high, int(var.max))
        if not low <= s.value <= high:
            problems.append(f"{where} ({var.name}): {s.value} is outside {low}..{high}")
            continue
        variables[(s.index, s.subindex)] = var
    return problems, variables


def download_parameters(node: canopen.RemoteNode, path: str | os.PathLike[str]) -> ParameterDiff:
    """Write a parameter file to the drive over SDO, each value read back, and report what changed.

    Order of work: the whole file is parsed (:func:`load_parameter_file`) and checked against the node's
    dictionary (object exists, is writable and readable, is an integer, the value fits its type and its EDS
    limits, the object is a parameter: no PDO records, store/restore commands, error history, controlword
    or set-points); then every object is read; only then are the values that differ written, in file order,
    each read back. Settings equal to the drive's value are not written.

    If the drive refuses a write or a value reads back different, the values already written are put back
    (in reverse order) and :class:`Epos2Error` says which object failed and what was restored.

    The new values are volatile until :func:`store_parameters`.

    Parameters
    ----------
    node : canopen.RemoteNode
    path : str or PathLike
        A parameter file (format in :func:`load_parameter_file` and ``docs/host.md``).

    Returns
    -------
    ParameterDiff

    Raises
    ------
    ParameterFileError
        For a bad file or a setting the dictionary does not allow; nothing is written.
    Epos2Error
        If a read fails before writing (nothing written), or a write fails or does not read back (the
        earlier writes are undone).
    """
    settings = load_parameter_file(path)
    problems, variables = _check_settings(node, settings)
    if problems:
        raise ParameterFileError(str(path), problems)
    try:
        before = {(s.index, s.subindex): _read(node, s.index, s.subindex) for s in settings}
    except Epos2Error as exc:
        raise Epos2Error(
            f"{exc}; parameter file {path}: nothing written", node_id=node.id, abort_code=exc.abort_code
        ) from exc
    written: list[tuple[ParameterSetting, int]] = []
    changed: list[ParameterChange] = []
    unchanged: list[ParameterSetting] = []
    for s in settings:
        old = before[(s.index, s.subindex)]
        if old == s.value:
            unchanged.append(s)
            continue
        try:
            _write(node, s.index, s.subindex, s.value)
            written.append((s, old))
            got = _read(node, s.index, s.subindex)
            if got != s.value:
                raise Epos2Error(
                    f"node {node.id}: {s.key} reads {got} after writing {s.value}", node_id=node.id
                )
        except Epos2Error as exc:
            undone = _undo(node, written)
            raise Epos2Error(
                f"{exc}; parameter file {path}: {undone}",
                node_id=node.id,
                abort_code=exc.abort_code,
            ) from exc
        changed.append(ParameterChange(s.index, s.subindex, variables[(s.index, s.subindex)].name, old, s.value))
    return ParameterDiff(node.id, str(path), tuple(changed), tuple(unchanged))


def _undo(node: canopen.RemoteNode, written: list[tuple[ParameterSetting, int]]) -> str:
    if not written:
        return "nothing had been written"
    failed = []
    for s, old in reversed(written):
        try:
            _write(node, s.index, s.subindex, old)
        except Epos2Error:
            failed.append(s.key)
    restored = [s.key for s, _ in written if s.key not in failed]
    text = f"restored the earlier values of {', '.join(restored)}" if restored else ""
    if failed:
        text += ("; " if text else "") + f"COULD NOT restore {', '.join(failed)}"
    return text


# -- store / restore / reset ------------------------------------------------------------------------


def store_parameters(node: canopen.RemoteNode, *, timeout_s: float = STORE_TIMEOUT_S) -> None:
    """Store all parameters in the drive's non-volatile memory: 'save' (0x65766173) on 0x1010:01.

    The SDO answer may take long while the drive writes its flash: canopen's SDO time-out is raised to
    ``timeout_s`` for this one request (maxon's library waits 5 s).

    Raises
    ------
    Epos2Error
        If the drive refuses (for example 0x08000020, cannot store) or does not answer in time.
    """
    if not (isinstance(timeout_s, (int, float)) and math.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"timeout_s must be a positive number of seconds, got {timeout_s!r}")
    sdo = node.sdo
    previous = sdo.RESPONSE_TIMEOUT
    sdo.RESPONSE_TIMEOUT = max(previous, float(timeout_s))
    try:
        _write(
            node,
            ODIndex.STORE_PARAMETERS,
            StoreParametersSub.SAVE_ALL_PARAMETERS,
            STORE_SIGNATURE,
            what=" (store parameters, 'save')",
        )
    finally:
        sdo.RESPONSE_TIMEOUT = previous


def restore_defaults(node: canopen.RemoteNode, *, factory: bool = False) -> None:
    """Restore default parameters: 'load' (0x64616F6C) on 0x1011:01 (0x1011:04 with ``factory``).

    The EPOS2 accepts it only while disabled (otherwise abort 0x08000022). As CiA 301 describes, the
    defaults take effect at the next reset node or power-on (:func:`reset_node`), and replace what
    :func:`store_parameters` saved.

    Raises
    ------
    Epos2Error
        If the drive refuses.
    """
    sub = (
        RestoreParametersSub.RESTORE_FACTORY_DEFAULT_PARAMETERS
        if factory
        else RestoreParametersSub.RESTORE_ALL_DEFAULT_PARAMETERS
    )
    _write(node, ODIndex.RESTORE_DEFAULT_PARAMETERS, sub, RESTORE_SIGNATURE, what=" (restore defaults, 'load')")


def reset_node(
    node: canopen.RemoteNode,
    *,
    poll: Poll | None = None,
    max_polls: int = RESET_MAX_POLLS,
) -> None:
    """NMT Reset Node, then wait until the drive answers SDO again, as ``VCS_ResetDevice`` does.

    The wait reads the error register 0x1001 until it is answered, with ``poll`` between two attempts (on
    a real bus each unanswered attempt also costs canopen's SDO time-out); it does not wait for the
    boot-up frame. The drive comes back in NMT Pre-operational with its stored parameters.

    Raises
    ------
    Epos2Error
        If the drive does not answer within ``max_polls`` attempts.
    """
    _check_max_polls(max_polls)
    hook = poll if poll is not None else default_poll(node.network)
    node.nmt.state = "RESET"
    last: Exception | None = None
    for attempt in range(max_polls + 1):
        try:
            _variable(node, ODIndex.ERROR_REGISTER, 0).raw
            return
        except (SdoCommunicationError, SdoAbortedError) as exc:
            last = exc
        if attempt < max_polls:
            hook()
    raise Epos2Error(
        f"node {node.id}: no SDO answer within {max_polls} polls after NMT reset node (last: {last})",
        node_id=node.id,
    )
