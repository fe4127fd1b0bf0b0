"""DCF parameter sets: export, edit, download with read-back and diff, export again; store; derive from a scenario."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

import canopen
import pytest

from canopen_dict.indices import ODIndex
from hil.commission import dcf
from hil.host.epos2 import CURRENT_MODE_COMPACT, Epos2Error, MaxonMode, enable, layout_objects, reset_node, set_operation_mode
from hil.scenario.schema import load_scenario

from .conftest import Machine

STAMP = datetime(2026, 12, 13, 6, 0, tzinfo=timezone.utc)
EDITS = {
    (0x60F6, 1): 644, (0x60F6, 2): 2236,          # current gains
    (0x6410, 1): 6000, (0x6410, 2): 12000,        # motor data
    (0x2210, 1): 1024,                            # encoder lines
    (0x1017, 0): 100,                             # producer heartbeat
    (0x607D, 1): -50000,                          # a signed value
    (0x1A00, 0): 2, (0x1A00, 2): 0x60780010,      # TxPDO1 maps the current too
    (0x1800, 2): 1,                               # ... synchronously
}  # fmt: skip


def test_export_edit_download_export_round_trips_exactly(machine: Machine, tmp_path: Path) -> None:
    node = machine.network.nodes[1]
    exported = dcf.export_set(node)
    assert len(exported.values) > 200  # every readable + writable integer parameter of the EDS
    assert not any(k[0] in (0x6040, 0x2030, 0x1010, 0x1003) for k in exported.values)
    first = dcf.write_dcf(exported, tmp_path / "drive1.dcf", created=STAMP)
    edited = dcf.read_dcf(first).with_values(EDITS)
    edited_path = dcf.write_dcf(edited, tmp_path / "edited.dcf", created=STAMP)

    result = dcf.download_set(node, dcf.read_dcf(edited_path))
    assert {(c.index, c.subindex): (c.old, c.new) for c in result.changed} == {
        k: (exported.values[k], v) for k, v in EDITS.items()
    }
    assert result.unchanged == len(exported.values) - len(EDITS)

    again = dcf.export_set(node)
    assert again.values == edited.values
    again_path = dcf.write_dcf(dcf.ParameterSet(1, again.values, edited.description, 1000, edited.node_name), tmp_path / "again.dcf", created=STAMP)
    assert again_path.read_text().replace("again.dcf", "edited.dcf") == edited_path.read_text()
    # A second download of the same set changes nothing.
    assert dcf.download_set(node, edited).changed == ()


def test_the_dcf_is_readable_as_a_dictionary_by_canopen(machine: Machine, tmp_path: Path) -> None:
    path = dcf.write_dcf(dcf.export_set(machine.network.nodes[1]).with_values(EDITS), tmp_path / "d.dcf", created=STAMP)
    od = canopen.import_od(str(path), 1)
    assert od[0x60F6][1].value == 644 and od[0x607D][1].value == -50000
    text = path.read_text()
    assert "[DeviceComissioning]\nNodeID=1\n" in text and "[60F6sub1]" in text
    assert "ParameterValue=644\n" in text  # INT16: decimal
    assert "[6410sub1]" in text and "ParameterValue=0x1770\n" in text  # UINT16: hexadecimal


def test_read_dcf_accepts_nodeid_offsets_and_rejects_bad_values(tmp_path: Path) -> None:
    text = "[DeviceComissioning]\nNodeID=5\n[1017]\nParameterValue=100\n[1400sub1]\nParameterValue=$NODEID+0x200\n"
    pset = dcf.parse_dcf(text)
    assert pset.node_id == 5 and pset.values == {(0x1017, 0): 100, (0x1400, 1): 0x205}
    with pytest.raises(dcf.DcfError, match="not an integer"):
        dcf.parse_dcf("[DeviceComissioning]\nNodeID=5\n[1017]\nParameterValue=fast\n")
    with pytest.raises(dcf.DcfError, match="DeviceComissioning"):
        dcf.parse_dcf("[1017]\nParameterValue=1\n")
    with pytest.raises(dcf.DcfError, match="cannot read"):
        dcf.read_dcf(tmp_path / "missing.dcf")


def test_a_bad_set_is_refused_whole_and_nothing_is_written(machine: Machine) -> None:
    node = machine.network.nodes[1]
    before = dcf.export_set(node)
    bad = dcf.ParameterSet(1, {(0x60F6, 1): 500, (0x6410, 1): 70000, (0x2030, 0): 100, (0x5555, 0): 1, (0x1018, 1): 3})
    with pytest.raises(dcf.DcfError) as info:
        dcf.download_set(node, bad)
    message = str(info.value)
    assert "4 problem(s)" in message and "0x6410:01" in message and "0x2030:00" in message and "0x5555:00" in message
    assert dcf.export_set(node).values == before.values


def test_download_is_refused_while_the_power_stage_is_on(machine: Machine) -> None:
    node = machine.network.nodes[1]
    set_operation_mode(node, MaxonMode.CURRENT)
    enable(node)
    with pytest.raises(Epos2Error, match="Operation Enabled"):
        dcf.download_set(node, dcf.ParameterSet(1, {(0x60F6, 1): 644}))
    assert node.sdo[0x60F6][1].raw == 300


def test_store_keeps_the_set_over_a_reset(machine: Machine) -> None:
    node = machine.network.nodes[1]
    dcf.download_set(node, dcf.ParameterSet(1, {(0x60F6, 1): 644}))
    reset_node(node)
    assert node.sdo[0x60F6][1].raw == 300  # volatile until stored
    dcf.download_set(node, dcf.ParameterSet(1, {(0x60F6, 1): 644}))
    dcf.store_set(node)
    reset_node(node)
    assert node.sdo[0x60F6][1].raw == 644


def test_derive_from_a_scenario_and_download(machine: Machine) -> None:
    scenario = load_scenario("rehab3")
    derived = dcf.derive_set(scenario, 1)
    v = derived.values
    assert (v[(0x60F6, 1)], v[(0x60F6, 2)]) == scenario.drives.current_gains
    assert v[(0x6410, 1)] == 6000 and v[(0x6410, 2)] == min(12000, scenario.host.current_limit_ma or 12000)
    assert (v[(0x2210, 1)], v[(0x2210, 2)], v[(0x6402, 0)]) == (500, 1, 1)
    node = machine.network.nodes[1]
    assert {k: v[k] for k in layout_objects(CURRENT_MODE_COMPACT, node)} == layout_objects(CURRENT_MODE_COMPACT, node)
    result = dcf.download_set(node, derived)
    assert result.changed
    exported = dcf.export_set(node).values
    assert all(exported[k] == value for k, value in v.items())
    with pytest.raises(ValueError, match="not a drive"):
        dcf.derive_set(scenario, 7)


def test_limits_from_the_scenario_lower_the_motor_data(machine: Machine) -> None:
    scenario = load_scenario("rehab3", ["host.limits.current_ma=4000", "host.limits.speed_rpm=5000"])
    v = dcf.derive_set(scenario, 2).values
    assert (v[(0x6410, 2)], v[(0x6410, 4)], v[(0x607F, 0)]) == (4000, 5000, 5000)
    assert v[(ODIndex.RPDO1_COMMUNICATION, 1)] == 0x202  # node 2's RxPDO1


def test_a_refused_pdo_write_puts_the_pdo_back(machine: Machine) -> None:
    node = machine.network.nodes[1]
    before = dcf.export_set(node)
    # Transmission type 254 is refused by the EPOS2 (RxPDO: 1 or 255) after the COB-ID was made invalid.
    with pytest.raises(Epos2Error, match=r"0x1400:02 = 254 refused.*restored 0x60F6:01, PDO 0x1400/0x1600"):
        dcf.download_set(node, dcf.ParameterSet(1, {(0x60F6, 1): 644, (0x1400, 2): 254}))
    assert dcf.export_set(node).values == before.values
