"""Parameter sets as DCF files (CiA 306 device configuration files): export, download with verification, store, derive.

The file
--------
A DCF is an INI file with the structure of the EDS it configures, written here from the standard's layout:

- ``[FileInfo]`` (file name, version, description, creator, date and time), ``[DeviceInfo]`` (vendor and
  product as the EDS gives them), ``[DeviceComissioning]`` (CiA 306 spells it so: ``NodeID``, ``NodeName``,
  ``Baudrate`` in kbit/s, ``NetNumber``, ``NetworkName``, ``LSS_SerialNumber``);
- the object lists ``[MandatoryObjects]``, ``[OptionalObjects]``, ``[ManufacturerObjects]``
  (``SupportedObjects=n`` and ``1=0x1000`` ...) of the objects the file holds;
- one section per object: ``[6410]`` (``ParameterName``, ``ObjectType=0x9``, ``SubNumber``) for a record or
  array and ``[6410sub1]`` per entry, ``[1017]`` for a variable, each entry with ``ParameterName``,
  ``ObjectType=0x7``, ``DataType``, ``AccessType``, ``PDOMapping``, ``DefaultValue`` (from the EDS) and
  ``ParameterValue``: the value the device is configured with. ``ParameterValue`` is what this module
  reads; the other keys are there so that standard tools (canopen's own ``import_od`` among them) can read
  the file as a dictionary.

Values are written in hexadecimal (``0x...``) for unsigned types and in decimal for signed ones; the
reader takes ``0x`` hexadecimal, decimal (a leading ``-`` allowed) and ``$NODEID+...`` (the
``[DeviceComissioning]`` NodeID added). A set may hold only some objects (a derived set, an edited one):
:func:`download_set` writes what it holds and nothing else.

What a set holds
----------------
:func:`export_set` reads, by SDO, every entry of the project's EDS that is readable and writable and of an
integer type, except those that are commands or volatile set-points rather than configuration
(:data:`NOT_PARAMETERS`: store/restore 0x1010/0x1011, the error history 0x1003, the controlword and the
set-point objects, the digital output state, counters). The PDO records 0x1400-0x1BFF are included:
:func:`download_set` writes them in the order CiA 301 prescribes (COB-ID invalid, mapping count 0, mapping
entries, count, transmission parameters, COB-ID valid), in NMT Pre-operational.
"""

from __future__ import annotations

import configparser
import io
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable, datatypes
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from canopen_dict import eds_path
from canopen_dict.indices import (
    RPDO_COMMUNICATION,
    RPDO_MAPPING,
    TPDO_COMMUNICATION,
    TPDO_MAPPING,
    ODIndex,
)

from ..host.epos2 import (
    STANDARD_LAYOUTS,
    DriveState,
    Epos2Error,
    decode_state,
    layout_objects,
    read_statusword,
    store_parameters,
)

__all__ = [
    "DcfError",
    "DownloadResult",
    "NOT_PARAMETERS",
    "ParameterSet",
    "SetChange",
    "derive_set",
    "diff_sets",
    "download_set",
    "export_set",
    "read_dcf",
    "store_set",
    "write_dcf",
]

Key = tuple[int, int]

#: Writable objects that are commands, set-points or counters, not configuration: never exported, refused
#: in a set. Whole indices, or (index, sub) pairs.
NOT_PARAMETERS: frozenset[int | Key] = frozenset({
    ODIndex.ERROR_HISTORY, ODIndex.STORE_PARAMETERS, ODIndex.RESTORE_DEFAULT_PARAMETERS,
    ODIndex.HIGH_RESOLUTION_TIME_STAMP, ODIndex.CONTROLWORD, ODIndex.CURRENT_MODE_SETTING_VALUE,
    ODIndex.POSITION_MODE_SETTING_VALUE, ODIndex.VELOCITY_MODE_SETTING_VALUE, ODIndex.TARGET_POSITION,
    ODIndex.TARGET_VELOCITY, ODIndex.INTERPOLATION_DATA_RECORD, ODIndex.IP_DATA_RECORD,
    (ODIndex.DIGITAL_OUTPUT_FUNCTIONALITIES, 1),  # the output state: a command
    (ODIndex.POSITION_MARKER, 4),  # a counter
    (0x60C4, 4),  # interpolation buffer position: runtime state
})  # fmt: skip
_PDO_COMM = (*RPDO_COMMUNICATION, *TPDO_COMMUNICATION)
_PDO_MAP = (*RPDO_MAPPING, *TPDO_MAPPING)
_PDO_RECORDS = frozenset(int(i) for i in (*_PDO_COMM, *_PDO_MAP))
_COB_INVALID = 0x80000000
_SECTION = re.compile(r"^([0-9A-Fa-f]{4})(?:sub([0-9A-Fa-f]{1,2}))?$")


class DcfError(ValueError):
    """A DCF that cannot be used (file or content); nothing was written to a drive."""


def _where(key: Key) -> str:
    return f"0x{key[0]:04X}:{key[1]:02X}"


def _excluded(index: int, sub: int) -> bool:
    return index in NOT_PARAMETERS or (index, sub) in NOT_PARAMETERS


@dataclass
class ParameterSet:
    """A drive's configuration: ``values[(index, subindex)] = int``, with what the file says about it.

    Attributes
    ----------
    node_id : int
        ``[DeviceComissioning] NodeID``.
    values : dict
        The configured values, OD units, in index order when written.
    description : str
    bitrate_kbit : int
    node_name : str
    """

    node_id: int
    values: dict[Key, int] = field(default_factory=dict)
    description: str = ""
    bitrate_kbit: int = 1000
    node_name: str = ""

    def with_values(self, changes: Mapping[Key, int]) -> ParameterSet:
        """A copy with ``changes`` applied (an edit)."""
        values = dict(self.values)
        values.update(changes)
        return ParameterSet(self.node_id, values, self.description, self.bitrate_kbit, self.node_name)


@dataclass(frozen=True)
class SetChange:
    """One object a download changed (or that two sets hold differently)."""

    index: int
    subindex: int
    name: str
    old: int | None
    new: int | None

    def __str__(self) -> str:
        old = "-" if self.old is None else str(self.old)
        new = "-" if self.new is None else str(self.new)
        return f"{_where((self.index, self.subindex))} {self.name}: {old} -> {new}"


@dataclass(frozen=True)
class DownloadResult:
    """What :func:`download_set` did: ``changed`` (written and read back) and the count left as it was."""

    node_id: int
    source: str
    changed: tuple[SetChange, ...]
    unchanged: int

    def __str__(self) -> str:
        head = f"node {self.node_id}: {self.source}: {len(self.changed)} changed, {self.unchanged} unchanged, all read back"
        return "\n".join([head, *(f"  {c}" for c in self.changed)])


# -- the dictionary ---------------------------------------------------------------------------------


def _dictionary(node_id: int) -> canopen.ObjectDictionary:
    return canopen.import_od(eds_path(), node_id)


def _entries(od: canopen.ObjectDictionary) -> Iterable[ODVariable]:
    for obj in od.values():
        if isinstance(obj, ODVariable):
            yield obj
        else:
            yield from (obj[s] for s in sorted(obj.subindices))


def _integer_range(var: ODVariable) -> tuple[int, int] | None:
    bits = len(var)
    if var.data_type in datatypes.SIGNED_TYPES:
        low, high = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    elif var.data_type in datatypes.UNSIGNED_TYPES:
        low, high = 0, (1 << bits) - 1
    else:
        return None
    if var.min is not None:
        low = max(low, int(var.min))
    if var.max is not None:
        high = min(high, int(var.max))
    return low, high


def parameter_entries(od: canopen.ObjectDictionary) -> list[ODVariable]:
    """The entries a full export holds: readable, writable, integer, not in :data:`NOT_PARAMETERS`."""
    return [
        v for v in _entries(od)
        if v.readable and v.writable and _integer_range(v) is not None and not _excluded(v.index, v.subindex)
    ]  # fmt: skip


def _lookup(od: canopen.ObjectDictionary, key: Key) -> ODVariable | None:
    try:
        obj = od[key[0]]
    except KeyError:
        return None
    if isinstance(obj, ODVariable):
        return obj if key[1] == 0 else None
    return obj[key[1]] if key[1] in obj else None


def check_set(pset: ParameterSet, od: canopen.ObjectDictionary) -> list[str]:
    """Every problem of ``pset`` against ``od`` (empty: it can be downloaded)."""
    problems = []
    for key, value in pset.values.items():
        var = _lookup(od, key)
        where = _where(key)
        if var is None:
            problems.append(f"{where}: not in the drive's dictionary")
        elif _excluded(*key):
            problems.append(f"{where} ({var.name}): a command or set-point, not a parameter")
        elif not (var.readable and var.writable):
            problems.append(f"{where} ({var.name}): not readable and writable (access {var.access_type})")
        else:
            limits = _integer_range(var)
            if limits is None:
                problems.append(f"{where} ({var.name}): not an integer object")
            elif not limits[0] <= value <= limits[1]:
                problems.append(f"{where} ({var.name}): {value} is outside {limits[0]}..{limits[1]}")
    return problems


# -- SDO ---------------------------------------------------------------------------------------------


def _sdo_var(node: canopen.RemoteNode, key: Key) -> Any:
    obj = node.sdo[key[0]]
    return obj if isinstance(obj, canopen.sdo.SdoVariable) else obj[key[1]]


def _read(node: canopen.RemoteNode, key: Key) -> int:
    try:
        return int(_sdo_var(node, key).raw)
    except SdoAbortedError as exc:
        raise Epos2Error(f"node {node.id}: reading {_where(key)} refused: SDO abort 0x{exc.code:08X}", node_id=node.id, abort_code=exc.code) from exc
    except SdoCommunicationError as exc:
        raise Epos2Error(f"node {node.id}: no SDO answer reading {_where(key)}: {exc}", node_id=node.id) from exc


def _write(node: canopen.RemoteNode, key: Key, value: int) -> None:
    try:
        _sdo_var(node, key).raw = value
    except SdoAbortedError as exc:
        raise Epos2Error(
            f"node {node.id}: writing {_where(key)} = {value} refused: SDO abort 0x{exc.code:08X} "
            f"({SdoAbortedError.CODES.get(exc.code, 'unknown abort code')})",
            node_id=node.id, abort_code=exc.code,
        ) from exc  # fmt: skip
    except SdoCommunicationError as exc:
        raise Epos2Error(f"node {node.id}: no SDO answer writing {_where(key)} = {value}: {exc}", node_id=node.id) from exc


def export_set(node: canopen.RemoteNode, *, description: str = "", bitrate_kbit: int = 1000) -> ParameterSet:
    """Read the drive's whole configuration by SDO: every entry of :func:`parameter_entries`.

    Raises
    ------
    Epos2Error
        If the drive refuses a read or does not answer (the message names the object).
    """
    values = {(v.index, v.subindex): _read(node, (v.index, v.subindex)) for v in parameter_entries(node.object_dictionary)}
    return ParameterSet(node.id, values, description or f"exported from node {node.id}", bitrate_kbit, f"node {node.id}")


def diff_sets(old: ParameterSet, new: ParameterSet, od: canopen.ObjectDictionary | None = None) -> list[SetChange]:
    """The objects ``old`` and ``new`` hold differently (or one holds and the other not), in index order."""
    od = od if od is not None else _dictionary(new.node_id)
    out = []
    for key in sorted(set(old.values) | set(new.values)):
        a, b = old.values.get(key), new.values.get(key)
        if a != b:
            var = _lookup(od, key)
            out.append(SetChange(key[0], key[1], var.name if var is not None else "?", a, b))
    return out


def _pdo_groups(keys: Iterable[Key]) -> dict[tuple[int, int], list[Key]]:
    """PDO keys grouped by (communication index, mapping index) of one PDO."""
    groups: dict[tuple[int, int], list[Key]] = {}
    for key in keys:
        index = key[0]
        if index in _PDO_RECORDS:
            if 0x1400 <= index < 0x1600 or 0x1800 <= index < 0x1A00:
                pair = (index, index + 0x200)
            else:
                pair = (index - 0x200, index)
            groups.setdefault(pair, []).append(key)
    return groups


def _write_pdo(node: canopen.RemoteNode, comm: int, mapping: int, wanted: Mapping[Key, int], current: Mapping[Key, int]) -> None:
    """One PDO in the CiA 301 order: COB-ID invalid, count 0, entries, count, parameters, COB-ID."""
    cob_key = (comm, 1)
    count_key = (mapping, 0)
    cob_now = current[cob_key] if cob_key in current else _read(node, cob_key)
    cob_final = wanted.get(cob_key, cob_now)
    _write(node, cob_key, int(cob_now) | _COB_INVALID)
    map_keys = [k for k in wanted if k[0] == mapping and k[1] != 0]
    if map_keys or count_key in wanted:
        count_final = wanted[count_key] if count_key in wanted else (current[count_key] if count_key in current else _read(node, count_key))
        _write(node, count_key, 0)
        for key in sorted(map_keys):
            _write(node, key, wanted[key])
        _write(node, count_key, count_final)
    for key in sorted(k for k in wanted if k[0] == comm and k[1] != 1):
        _write(node, key, wanted[key])
    _write(node, cob_key, cob_final)


def download_set(node: canopen.RemoteNode, pset: ParameterSet, *, source: str = "parameter set") -> DownloadResult:
    """Write a parameter set to a drive by SDO, each value read back, and report what changed.

    Order: the whole set is checked against the node's dictionary (:func:`check_set`) before anything is
    sent; the drive must not be in Operation Enabled (a download changes gains, limits and the sensor
    under a running motor otherwise); every object of the set is read; the values that differ are written
    in index order (PDO records grouped per PDO, in the CiA 301 order, after NMT Enter Pre-operational);
    then every object of the set is read again and compared with the set.

    If a write is refused or a read-back differs, the non-PDO values already written are put back in
    reverse order and :class:`~hil.host.epos2.Epos2Error` says what failed and what was restored.

    Raises
    ------
    DcfError
        For a set the dictionary does not allow (nothing written).
    Epos2Error
        Refused or unanswered SDO, a value that does not read back, a drive in Operation Enabled.
    """
    od = node.object_dictionary
    problems = check_set(pset, od)
    if problems:
        raise DcfError(f"{source}: {len(problems)} problem(s), nothing written:\n" + "\n".join(f"  {p}" for p in problems))
    state = decode_state(read_statusword(node))
    if state is DriveState.OPERATION_ENABLED:
        raise Epos2Error(f"node {node.id}: the drive is in Operation Enabled: disable it before a download (nothing written)", node_id=node.id)
    before = {key: _read(node, key) for key in pset.values}
    differ = {key: value for key, value in pset.values.items() if before[key] != value}
    plain = [key for key in sorted(differ) if key[0] not in _PDO_RECORDS]
    written: list[Key] = []
    pdos_started: list[tuple[int, int]] = []
    try:
        for key in plain:
            _write(node, key, differ[key])
            written.append(key)
        groups = _pdo_groups(differ)
        if groups:
            node.nmt.state = "PRE-OPERATIONAL"
            for (comm, mapping), keys in sorted(groups.items()):
                # The whole PDO as the set gives it: unchanged entries of the set are rewritten in the sequence too.
                wanted = {k: v for k, v in pset.values.items() if k[0] in (comm, mapping)}
                for key in ((comm, 1), (mapping, 0)):  # what a failed sequence must put back
                    if key not in before:
                        before[key] = _read(node, key)
                pdos_started.append((comm, mapping))
                _write_pdo(node, comm, mapping, wanted, before)
        after = {key: _read(node, key) for key in pset.values}
        wrong = [f"{_where(k)} reads {after[k]}, expected {v}" for k, v in pset.values.items() if after[k] != v]
        if wrong:
            raise Epos2Error(f"node {node.id}: read-back differs: " + "; ".join(wrong), node_id=node.id)
    except Epos2Error as exc:
        restored, failed = [], []
        for key in reversed(written):
            try:
                _write(node, key, before[key])
                restored.append(_where(key))
            except Epos2Error:
                failed.append(_where(key))
        for comm, mapping in reversed(pdos_started):
            old_values = {k: v for k, v in before.items() if k[0] in (comm, mapping)}
            try:
                _write_pdo(node, comm, mapping, old_values, {})
                restored.append(f"PDO 0x{comm:04X}/0x{mapping:04X}")
            except Epos2Error:
                failed.append(f"PDO 0x{comm:04X}/0x{mapping:04X}")
        text = f"restored {', '.join(restored)}" if restored else "nothing restored"
        if failed:
            text += f"; COULD NOT restore {', '.join(failed)}"
        raise Epos2Error(f"{exc}; {source}: {text}", node_id=node.id, abort_code=exc.abort_code) from exc
    changes = tuple(
        SetChange(k[0], k[1], _lookup(od, k).name, before[k], v)  # type: ignore[union-attr]
        for k, v in sorted(differ.items())
    )
    return DownloadResult(node.id, source, changes, len(pset.values) - len(differ))


def store_set(node: canopen.RemoteNode) -> None:
    """Make the downloaded values survive a reset: 'save' on 0x1010:01 (:func:`hil.host.epos2.store_parameters`)."""
    store_parameters(node)


# -- the file ----------------------------------------------------------------------------------------


def _format_value(var: ODVariable | None, value: int) -> str:
    if var is not None and var.data_type in datatypes.SIGNED_TYPES:
        return str(value)
    return f"0x{value:X}"


def _parse_value(text: str, node_id: int, where: str) -> int:
    raw = text.strip()
    offset = 0
    upper = raw.upper()
    if upper.startswith("$NODEID"):
        offset = node_id
        raw = raw[len("$NODEID"):].strip().lstrip("+").strip() or "0"
    try:
        if raw.lower().startswith(("0x", "-0x")):
            return int(raw, 16) + offset
        return int(raw, 10) + offset
    except ValueError:
        raise DcfError(f"{where}: ParameterValue {text!r} is not an integer (0x hex, decimal or $NODEID+n)") from None


def write_dcf(pset: ParameterSet, path: str | os.PathLike[str], *, created: datetime | None = None) -> Path:
    """Write ``pset`` as a DCF (format in the module docstring); written under a temporary name, then renamed.

    Returns
    -------
    Path
    """
    out = Path(path)
    text = dcf_text(pset, file_name=out.name, created=created)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text, encoding="ascii")
    os.replace(tmp, out)
    return out


def dcf_text(pset: ParameterSet, *, file_name: str = "drive.dcf", created: datetime | None = None) -> str:
    """The DCF of ``pset`` as text."""
    od = _dictionary(pset.node_id)
    info = od.device_information
    stamp = created or datetime.now(timezone.utc)
    lines = [
        "[FileInfo]", f"FileName={file_name}", "FileVersion=1", "FileRevision=0", "EDSVersion=4.0",
        f"Description={pset.description}", "CreatedBy=epos-hil commission",
        f"CreationTime={stamp.strftime('%I:%M%p')}", f"CreationDate={stamp.strftime('%m-%d-%Y')}",
        "ModifiedBy=epos-hil commission",
        f"ModificationTime={stamp.strftime('%I:%M%p')}", f"ModificationDate={stamp.strftime('%m-%d-%Y')}", "",
        "[DeviceInfo]", f"VendorName={info.vendor_name}", f"VendorNumber=0x{info.vendor_number:08X}",
        f"ProductName={info.product_name}", f"ProductNumber=0x{info.product_number:08X}",
        f"RevisionNumber=0x{info.revision_number:08X}", f"OrderCode={info.order_code}",
        f"NrOfRXPDO={info.nr_of_RXPDO}", f"NrOfTXPDO={info.nr_of_TXPDO}", "",
        "[DeviceComissioning]", f"NodeID={pset.node_id}", f"NodeName={pset.node_name or f'node {pset.node_id}'}",
        f"Baudrate={pset.bitrate_kbit}", "NetNumber=0", "NetworkName=epos-hil", "CANopenManager=0",
        "LSS_SerialNumber=0", "",
    ]  # fmt: skip
    by_index: dict[int, list[int]] = {}
    for index, sub in sorted(pset.values):
        by_index.setdefault(index, []).append(sub)
    lists: dict[str, list[int]] = {"MandatoryObjects": [], "OptionalObjects": [], "ManufacturerObjects": []}
    for index in by_index:
        if index in (0x1000, 0x1001, 0x1018):
            lists["MandatoryObjects"].append(index)
        elif 0x2000 <= index < 0x6000:
            lists["ManufacturerObjects"].append(index)
        else:
            lists["OptionalObjects"].append(index)
    for name, indices in lists.items():
        lines += [f"[{name}]", f"SupportedObjects={len(indices)}"]
        lines += [f"{k}=0x{index:04X}" for k, index in enumerate(indices, start=1)]
        lines.append("")
    for index, subs in by_index.items():
        obj = od[index] if index in od else None
        if isinstance(obj, (ODRecord, ODArray)):
            lines += [f"[{index:04X}]", f"ParameterName={obj.name}", f"ObjectType=0x{8 if isinstance(obj, ODArray) else 9:X}",
                      f"SubNumber={len(subs)}", ""]  # fmt: skip
        for sub in subs:
            var = _lookup(od, (index, sub))
            value = pset.values[(index, sub)]
            section = f"{index:04X}" if not isinstance(obj, (ODRecord, ODArray)) else f"{index:04X}sub{sub:X}"
            lines.append(f"[{section}]")
            if var is not None:
                default = var.default if isinstance(var.default, int) else 0
                lines += [
                    f"ParameterName={var.name}", "ObjectType=0x7", f"DataType=0x{var.data_type:04X}",
                    f"AccessType={var.access_type}", f"DefaultValue={_format_value(var, default)}",
                    f"PDOMapping={int(bool(var.pdo_mappable))}",
                ]  # fmt: skip
            lines += [f"ParameterValue={_format_value(var, value)}", ""]
    return "\n".join(lines)


def read_dcf(path: str | os.PathLike[str]) -> ParameterSet:
    """Read a DCF: ``[DeviceComissioning]`` and every ``[IIII]`` / ``[IIIIsubS]`` section with a ParameterValue.

    Raises
    ------
    DcfError
        Unreadable file, INI syntax error, no or bad NodeID, a ParameterValue that is not an integer.
    """
    try:
        text = Path(path).read_text(encoding="latin-1")
    except OSError as exc:
        raise DcfError(f"cannot read {path}: {exc.strerror or exc}") from None
    return parse_dcf(text, source=str(path))


def parse_dcf(text: str, *, source: str = "<dcf>") -> ParameterSet:
    """:func:`read_dcf` on text."""
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    try:
        parser.read_file(io.StringIO(text), source=source)
    except configparser.Error as exc:
        raise DcfError(f"{source}: not an INI file: {exc}") from None
    if not parser.has_section("DeviceComissioning"):
        raise DcfError(f"{source}: no [DeviceComissioning] section (a DCF names the node it configures)")
    com = parser["DeviceComissioning"]
    try:
        node_id = int(com.get("NodeID", ""), 0)
    except ValueError:
        raise DcfError(f"{source}: [DeviceComissioning] NodeID {com.get('NodeID')!r} is not a node ID") from None
    if not 1 <= node_id <= 127:
        raise DcfError(f"{source}: NodeID {node_id} is outside 1..127")
    try:
        bitrate = int(com.get("Baudrate", "1000"), 0)
    except ValueError:
        raise DcfError(f"{source}: [DeviceComissioning] Baudrate {com.get('Baudrate')!r} is not a number") from None
    values: dict[Key, int] = {}
    for section in parser.sections():
        match = _SECTION.match(section)
        if match is None or "ParameterValue" not in parser[section]:
            continue
        index = int(match.group(1), 16)
        sub = int(match.group(2), 16) if match.group(2) else 0
        values[(index, sub)] = _parse_value(parser[section]["ParameterValue"], node_id, f"{source} [{section}]")
    description = parser.get("FileInfo", "Description", fallback="") if parser.has_section("FileInfo") else ""
    return ParameterSet(node_id, dict(sorted(values.items())), description, bitrate, com.get("NodeName", ""))


# -- derived from a scenario -------------------------------------------------------------------------

#: maxon RE 40 148867 catalogue data (reference section 10.1): 6 A continuous, 12000 rpm, 42.8 s winding.
RE40_CONTINUOUS_MA = 6000
RE40_MAX_SPEED_RPM = 12000
RE40_THERMAL_100MS = 428
#: HEDL-5540 (reference 10.2): 500 lines, 3-channel incremental encoder.
HEDL5540_LINES = 500
HEDL5540_TYPE = 1


def derive_set(scenario: Any, node_id: int) -> ParameterSet:
    """The parameter set a scenario implies for one of its drives (a partial set: only what it determines).

    - motor data 0x6410: motor type 0x6402 = 1 (brushed DC); continuous current 0x6410:01 = 6000 mA and
      output current 0x6410:02 = 2 x continuous (maxon's recommendation), the output limit lowered to the
      host's ``host.limits.current_ma`` when the scenario gives one; maximal speed 0x6410:04 = 12000 rpm,
      or ``host.limits.speed_rpm`` if lower; thermal time constant 0x6410:05 = 42.8 s (RE 40 148867
      catalogue, reference 10.1; the RRR's small motor takes the same limits scaled by the host limit);
    - encoder 0x2210:01 = 500 lines, 0x2210:02 = 1 (HEDL-5540, reference 10.2);
    - current regulator gains 0x60F6:01/02 from ``drives.current_gains``;
    - max profile velocity 0x607F = the maximal speed;
    - the PDO layout of the scenario's host (``host.pdo_layout``, ``hil.host.epos2.STANDARD_LAYOUTS``): every
      entry of the eight PDO records, as :func:`hil.host.epos2.apply_pdo_layout` would write it.

    Raises
    ------
    ValueError
        If ``node_id`` is not one of the scenario's drives.
    """
    if node_id not in scenario.drives.nodes:
        raise ValueError(f"node {node_id} is not a drive of scenario {scenario.name!r} (nodes {list(scenario.drives.nodes)})")
    host = scenario.host
    output_ma = 2 * RE40_CONTINUOUS_MA
    if host.current_limit_ma is not None:
        output_ma = min(output_ma, int(host.current_limit_ma))
    continuous_ma = min(RE40_CONTINUOUS_MA, output_ma)
    speed_rpm = RE40_MAX_SPEED_RPM
    if host.speed_limit_rpm is not None:
        speed_rpm = min(speed_rpm, int(host.speed_limit_rpm))
    values: dict[Key, int] = {
        (ODIndex.MOTOR_TYPE, 0): 1,
        (ODIndex.MOTOR_DATA, 1): continuous_ma,
        (ODIndex.MOTOR_DATA, 2): output_ma,
        (ODIndex.MOTOR_DATA, 4): speed_rpm,
        (ODIndex.MOTOR_DATA, 5): RE40_THERMAL_100MS,
        (ODIndex.SENSOR_CONFIGURATION, 1): HEDL5540_LINES,
        (ODIndex.SENSOR_CONFIGURATION, 2): HEDL5540_TYPE,
        (ODIndex.CURRENT_CONTROL_PARAMETER_SET, 1): int(scenario.drives.current_gains[0]),
        (ODIndex.CURRENT_CONTROL_PARAMETER_SET, 2): int(scenario.drives.current_gains[1]),
        (ODIndex.MAX_PROFILE_VELOCITY, 0): speed_rpm,
    }
    node = canopen.RemoteNode(node_id, eds_path())
    for (index, sub), value in layout_objects(STANDARD_LAYOUTS[host.pdo_layout], node).items():
        values[(int(index), int(sub))] = int(value)
    return ParameterSet(
        node_id, dict(sorted(values.items())),
        f"derived from scenario {scenario.name} ({scenario.system}), node {node_id}", 1000, f"{scenario.system} node {node_id}",
    )  # fmt: skip
