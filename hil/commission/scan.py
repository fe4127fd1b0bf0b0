"""Find the nodes on a bus and say what they are: identity, versions, NMT state, error register and history.

How the search works (bounded in time, on any bus): one SDO upload request of 0x1000 (device type) to each
node ID of the range, sent one after the other without waiting, then a listening window in which every SDO
answer (0x580 + n), heartbeat or boot-up (0x700 + n) marks node n as present. A node that answers with an
abort is present too. Each present node is then read over SDO: 0x1000, the identity 0x1018:01..04, the
EPOS2 version record 0x2003:01..05 (through :func:`hil.host.epos2.read_identity`), the error register
0x1001 and the error history 0x1003 (count and entries). Its NMT state is the one of the last heartbeat
seen in the window; a node that sent none is asked with a node-guarding remote frame (0x700 + n, RTR),
whose answer carries the state in its low 7 bits.

What is flagged: a vendor that is not maxon (0x000000FB), a hardware version (0x2003:02, masked 0xFFF0 as
libepos does) that is not an EPOS2 size, and firmware (0x2003:01, and 0x1018:03) other than the one the
project's EDS describes (``RevisionNumber`` of ``canopen_dict/epos2.eds``: the version this project has been
checked against).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field

import canopen
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from canopen_dict import eds_path, load_dictionary
from canopen_dict.indices import ODIndex

from ..host.epos2 import Epos2Error, read_identity
from .pacing import Pacer, pacer_for

__all__ = [
    "EPOS2_HARDWARE",
    "MAXON_VENDOR_ID",
    "NodeReport",
    "checked_firmware",
    "format_table",
    "scan",
]

MAXON_VENDOR_ID = 0x000000FB
#: 0x2003:02 & 0xFFF0 of the EPOS2 sizes (reference section 1, from libepos).
EPOS2_HARDWARE = {0x6220: "EPOS2 24/5", 0x6320: "EPOS2 50/5", 0x6420: "EPOS2 70/10", 0x6120: "EPOS2 Module 36/2"}
#: NMT states of the heartbeat / guarding byte; a boot-up frame (0) means the node has just entered Pre-operational.
NMT_STATES = {0x00: "PRE-OPERATIONAL", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}
_SDO_TX, _SDO_RX, _HEARTBEAT = 0x580, 0x600, 0x700
#: SDO initiate upload request of 0x1000:00.
_UPLOAD_1000 = bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0])


def checked_firmware() -> tuple[int, int]:
    """(software version, revision number) the project's EDS describes: the firmware it was checked against."""
    revision = int(load_dictionary(1).device_info["RevisionNumber"], 16)
    return revision >> 16, revision


@dataclass
class NodeReport:
    """What :func:`scan` found out about one node (None where a read failed; the failure is in ``problems``)."""

    node_id: int
    device_type: int | None = None
    vendor_id: int | None = None
    product_code: int | None = None
    revision_number: int | None = None
    serial_number: int | None = None
    software_version: int | None = None
    hardware_version: int | None = None
    application_number: int | None = None
    application_version: int | None = None
    model: str = "?"
    nmt_state: str = "?"
    error_register: int | None = None
    error_history: list[int] = field(default_factory=list)
    flags: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """An EPOS2 with the checked firmware, read completely."""
        return not self.flags and not self.problems

    def to_json(self) -> dict[str, object]:
        return asdict(self) | {"ok": self.ok}


def _listen(network: canopen.Network, node_ids: Sequence[int]) -> tuple[set[int], dict[int, int], list[tuple[int, object]]]:
    present: set[int] = set()
    states: dict[int, int] = {}
    subscriptions: list[tuple[int, object]] = []

    def on_sdo(can_id: int, data: bytearray, _timestamp: float) -> None:
        present.add(can_id - _SDO_TX)

    def on_heartbeat(can_id: int, data: bytearray, _timestamp: float) -> None:
        if len(data) >= 1:
            present.add(can_id - _HEARTBEAT)
            states[can_id - _HEARTBEAT] = data[0] & 0x7F

    for n in node_ids:
        network.subscribe(_SDO_TX + n, on_sdo)
        network.subscribe(_HEARTBEAT + n, on_heartbeat)
        subscriptions += [(_SDO_TX + n, on_sdo), (_HEARTBEAT + n, on_heartbeat)]
    return present, states, subscriptions


def _unsubscribe(network: canopen.Network, subscriptions: Iterable[tuple[int, object]]) -> None:
    for can_id, callback in subscriptions:
        try:
            network.unsubscribe(can_id, callback)  # type: ignore[arg-type]
        except (KeyError, ValueError):
            pass


def _guarding_state(network: canopen.Network, node_id: int, pacer: Pacer, wait_us: int) -> int | None:
    answers: list[int] = []

    def on_answer(_can_id: int, data: bytearray, _timestamp: float) -> None:
        if len(data) >= 1:
            answers.append(data[0] & 0x7F)

    network.subscribe(_HEARTBEAT + node_id, on_answer)
    try:
        network.send_message(_HEARTBEAT + node_id, b"", remote=True)
        waited = 0
        while not answers and waited < wait_us:
            pacer.sleep_us(1000)
            waited += 1000
    finally:
        network.unsubscribe(_HEARTBEAT + node_id, on_answer)
    return answers[0] if answers else None


def _read(node: canopen.RemoteNode, index: int, sub: int, report: NodeReport, what: str) -> int | None:
    try:
        obj = node.sdo[index]
        var = obj if isinstance(obj, canopen.sdo.SdoVariable) else obj[sub]
        return int(var.raw)
    except SdoAbortedError as exc:
        report.problems.append(f"{what} 0x{index:04X}:{sub:02X}: SDO abort 0x{exc.code:08X}")
    except (SdoCommunicationError, KeyError) as exc:
        report.problems.append(f"{what} 0x{index:04X}:{sub:02X}: {exc}")
    return None


def _describe(network: canopen.Network, node_id: int, state: int | None, pacer: Pacer, guard_wait_us: int,
              sdo_timeout_s: float | None) -> NodeReport:  # fmt: skip
    report = NodeReport(node_id)
    node = network.nodes.get(node_id)
    added = False
    if node is None:
        node = canopen.RemoteNode(node_id, eds_path())
        if sdo_timeout_s is not None:
            node.sdo.RESPONSE_TIMEOUT = float(sdo_timeout_s)
        network.add_node(node)
        added = True
    try:
        report.device_type = _read(node, ODIndex.DEVICE_TYPE, 0, report, "device type")
        try:
            ident = read_identity(node)
        except Epos2Error as exc:
            report.problems.append(f"identity / versions: {exc}")
        else:
            report.vendor_id = ident.vendor_id
            report.product_code = ident.product_code
            report.revision_number = ident.revision_number
            report.serial_number = ident.serial_number
            report.software_version = ident.software_version
            report.hardware_version = ident.hardware_version
            report.application_number = ident.application_number
            report.application_version = ident.application_version
        report.error_register = _read(node, ODIndex.ERROR_REGISTER, 0, report, "error register")
        count = _read(node, ODIndex.ERROR_HISTORY, 0, report, "error history count")
        for k in range(1, min(count or 0, 5) + 1):
            entry = _read(node, ODIndex.ERROR_HISTORY, k, report, "error history")
            if entry is not None:
                report.error_history.append(entry)
    finally:
        if added:
            del network[node_id]
    if state is None:
        state = _guarding_state(network, node_id, pacer, guard_wait_us)
    report.nmt_state = NMT_STATES.get(state, f"0x{state:02X}") if state is not None else "no answer"
    _flag(report)
    return report


def _flag(report: NodeReport) -> None:
    software, revision = checked_firmware()
    if report.vendor_id is not None and report.vendor_id != MAXON_VENDOR_ID:
        report.flags.append(f"vendor 0x{report.vendor_id:08X} is not maxon (0x{MAXON_VENDOR_ID:08X}): not an EPOS2")
    if report.hardware_version is not None:
        model = EPOS2_HARDWARE.get(report.hardware_version & 0xFFF0)
        report.model = model or f"not an EPOS2 (hardware 0x{report.hardware_version:04X})"
        if model is None:
            report.flags.append(f"hardware version 0x{report.hardware_version:04X} is not an EPOS2 size")
    if report.software_version is not None and report.software_version != software:
        report.flags.append(
            f"firmware 0x{report.software_version:04X} is not the one this project was checked against (0x{software:04X})"
        )
    elif report.revision_number is not None and report.revision_number != revision:
        report.flags.append(
            f"revision number 0x{report.revision_number:08X} differs from the checked 0x{revision:08X}"
        )
    if report.error_register:
        report.flags.append(f"error register 0x{report.error_register:02X} is not 0")


def scan(
    network: canopen.Network,
    node_ids: Iterable[int] = range(1, 128),
    *,
    pacer: Pacer | None = None,
    listen_us: int = 50_000,
    gap_us: int = 200,
    guard_wait_us: int = 20_000,
    sdo_timeout_s: float | None = None,
) -> list[NodeReport]:
    """Find the nodes that answer on ``network`` and describe each (see the module docstring).

    Parameters
    ----------
    network : canopen.Network
        Connected (a LockstepNetwork or a Network on a real bus).
    node_ids : iterable of int
        The IDs to try, default 1..127.
    pacer : Pacer, optional
        Default :func:`~hil.commission.pacing.pacer_for`.
    listen_us : int
        How long to listen after the last request (SDO answers, heartbeats).
    gap_us : int
        Pause between two requests (a real interface's transmit queue is short).
    guard_wait_us : int
        How long to wait for a node-guarding answer of a node that sent no heartbeat.
    sdo_timeout_s : float, optional
        SDO response time-out of the reads (canopen's default 0.3 s if not given).

    Returns
    -------
    list of NodeReport
        One per node found, by node ID.
    """
    ids = sorted({int(n) for n in node_ids})
    if not ids or ids[0] < 1 or ids[-1] > 127:
        raise ValueError(f"node IDs must be in 1..127, got {ids[:1]}..{ids[-1:]}")
    pacer = pacer or pacer_for(network)
    present, states, subscriptions = _listen(network, ids)
    try:
        for n in ids:
            if n in network.nodes and n in present:
                continue
            network.send_message(_SDO_RX + n, _UPLOAD_1000)
            pacer.sleep_us(gap_us)
        pacer.sleep_us(listen_us)
    finally:
        _unsubscribe(network, subscriptions)
    return [_describe(network, n, states.get(n), pacer, guard_wait_us, sdo_timeout_s) for n in sorted(present)]


def _hex(value: int | None, width: int) -> str:
    return "-" if value is None else f"0x{value:0{width}X}"


def format_table(reports: Sequence[NodeReport]) -> str:
    """The scan as a text table, one node per row, then the flags and problems of each node."""
    if not reports:
        return "no node answered"
    head = ("node", "model", "vendor", "product", "revision", "serial", "firmware", "hardware", "NMT", "err reg", "history")
    rows = [head]
    for r in reports:
        history = ",".join(f"0x{e & 0xFFFF:04X}" for e in r.error_history) or "-"
        rows.append((
            str(r.node_id), r.model, _hex(r.vendor_id, 8), _hex(r.product_code, 8), _hex(r.revision_number, 8),
            "-" if r.serial_number is None else str(r.serial_number), _hex(r.software_version, 4),
            _hex(r.hardware_version, 4), r.nmt_state, _hex(r.error_register, 2), history,
        ))  # fmt: skip
    widths = [max(len(row[k]) for row in rows) for k in range(len(head))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    for r in reports:
        for text in r.flags:
            lines.append(f"node {r.node_id}: FLAG: {text}")
        for text in r.problems:
            lines.append(f"node {r.node_id}: PROBLEM: {text}")
    ok = sum(r.ok for r in reports)
    lines.append(f"{len(reports)} node(s) found, {ok} EPOS2 with the checked firmware, {len(reports) - ok} flagged")
    return "\n".join(lines)


def reports_json(reports: Sequence[NodeReport]) -> str:
    return json.dumps([r.to_json() for r in reports], indent=2)
