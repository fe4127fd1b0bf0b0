"""scan: every node found with the identity it reports; non-EPOS2 devices and unchecked firmware flagged."""

from __future__ import annotations

from canopen_dict.indices import ODIndex
from hil.commission.scan import NodeReport, _flag, checked_firmware, format_table, scan

from .conftest import make_machine


def test_scan_finds_every_node_with_its_identity() -> None:
    m = make_machine((2, 5, 9))
    m.network.nodes[5].nmt.state = "OPERATIONAL"
    reports = scan(m.network)
    assert [r.node_id for r in reports] == [2, 5, 9]
    for r in reports:
        assert (r.vendor_id, r.product_code, r.revision_number) == (0xFB, 0x64200000, 0x21220000)
        assert (r.software_version, r.hardware_version, r.model) == (0x2122, 0x6420, "EPOS2 70/10")
        assert r.device_type is not None and r.error_register == 0 and r.error_history == []
        assert r.ok, r.flags + r.problems
    assert [r.nmt_state for r in reports] == ["PRE-OPERATIONAL", "OPERATIONAL", "PRE-OPERATIONAL"]
    table = format_table(reports)
    assert "3 node(s) found, 3 EPOS2 with the checked firmware, 0 flagged" in table
    m.network.disconnect()


def test_scan_flags_a_foreign_device_other_firmware_and_errors() -> None:
    m = make_machine((1, 2, 3))
    # The "hardware": node 1 is another vendor's device, node 2 runs other firmware, node 3 has an error.
    m.drives[1].store.set(ODIndex.IDENTITY_OBJECT, 1, 0x00000123)
    m.drives[1].store.set(ODIndex.VERSION, 2, 0x1234)
    m.drives[2].store.set(ODIndex.VERSION, 1, 0x2110)
    m.drives[3].report_error(0x8130)
    m.network.run_for(1000)
    reports = {r.node_id: r for r in scan(m.network)}
    assert any("not maxon" in f for f in reports[1].flags) and any("not an EPOS2 size" in f for f in reports[1].flags)
    assert reports[1].model.startswith("not an EPOS2")
    assert any("firmware 0x2110" in f for f in reports[2].flags)
    assert reports[3].error_history and reports[3].error_history[0] & 0xFFFF == 0x8130
    assert reports[3].error_register and not reports[3].ok
    assert "0 EPOS2 with the checked firmware, 3 flagged" in format_table(list(reports.values()))
    m.network.disconnect()


def test_scan_of_an_empty_range_finds_nothing() -> None:
    m = make_machine((4,))
    assert scan(m.network, range(10, 20)) == []
    m.network.disconnect()


def test_checked_firmware_is_the_eds_revision() -> None:
    assert checked_firmware() == (0x2122, 0x21220000)
    report = NodeReport(7, vendor_id=0xFB, software_version=0x2122, hardware_version=0x6322, revision_number=0x21220000)
    _flag(report)
    assert report.ok and report.model == "EPOS2 50/5"  # 0x6322 & 0xFFF0 = 0x6320, as libepos masks
