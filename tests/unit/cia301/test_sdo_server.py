"""SDO server (CiA 301), OD 0x1200: byte-exact scripted transcripts.

Each script is a list of ``(request, response)`` pairs in hex; ``response`` is ``None``
where the server must stay silent. Every step latches the request, advances the server by
100 us and compares the whole frame list, so COB-ID, length, bytes and timestamp are all
checked. The dictionary is a small hand-made one, independent of the EPOS2 EDS.
"""

from __future__ import annotations

from collections.abc import Sequence

import pytest

from canopen_dict.spec import Access, DataType, DictionarySpec, EntrySpec, ObjectSpec, Value
from epos.cia301.sdo_abort import SdoAbort, SdoAbortError
from epos.cia301.sdo_server import SdoServer
from epos.errors import ConfigError
from epos.frames import CanFrame
from epos.objdict import ObjectStore

NODE_ID = 1
RX = 0x601
TX = 0x581
STEP_US = 100

DEVICE_NAME = b"EPOS2 70/10 emulated"  # 20 bytes: three upload segments (7, 7, 6)

Script = Sequence[tuple[str, str | None]]


def _entry(
    index: int,
    subindex: int,
    name: str,
    data_type: DataType,
    access: Access,
    default: Value,
    low: int | None = None,
    high: int | None = None,
) -> EntrySpec:
    return EntrySpec(index, subindex, name, data_type, access, False, default, low, high)


def _var(entry: EntrySpec) -> ObjectSpec:
    return ObjectSpec(entry.index, entry.name, "VAR", {0: entry})


def _record(index: int, name: str, *entries: EntrySpec) -> ObjectSpec:
    return ObjectSpec(index, name, "RECORD", {e.subindex: e for e in entries})


def make_spec(node_id: int = NODE_ID) -> DictionarySpec:
    """The test dictionary: one entry per data type and access kind the server must handle."""
    u8, u16, u32, u64 = DataType.UNSIGNED8, DataType.UNSIGNED16, DataType.UNSIGNED32, DataType.UNSIGNED64
    i16, i32, text = DataType.INTEGER16, DataType.INTEGER32, DataType.VISIBLE_STRING
    objects = [
        _var(_entry(0x1001, 0, "Error register", u8, Access.RO, 0x05)),
        _var(_entry(0x1008, 0, "Manufacturer device name", text, Access.CONST, DEVICE_NAME)),
        _record(
            0x1018,
            "Identity object",
            _entry(0x1018, 0, "Number of entries", u8, Access.RO, 2),
            _entry(0x1018, 1, "Vendor ID", u32, Access.RO, 0x000000FB),
            _entry(0x1018, 2, "Product code", u32, Access.RO, 0x63500000),
        ),
        _var(_entry(0x2001, 0, "Limited value", u16, Access.RW, 500, low=100, high=1000)),
        _var(_entry(0x2002, 0, "Plain value", u32, Access.RW, 0x12345678)),
        _var(_entry(0x2003, 0, "Write-only value", i32, Access.WO, 0)),
        _var(_entry(0x2004, 0, "Serial number", u64, Access.RW, 0x0102030405060708)),
        _var(_entry(0x2010, 0, "Text value", text, Access.RW, b"abc")),
        _record(
            0x2030,
            "Test record",
            _entry(0x2030, 0, "Number of entries", u8, Access.RO, 2),
            _entry(0x2030, 1, "Small value", u8, Access.RW, 7),
            _entry(0x2030, 2, "Signed value", i32, Access.RW, -1),
        ),
        _var(_entry(0x6071, 0, "Target torque", i16, Access.RWW, -2)),
    ]
    return DictionarySpec(node_id, {obj.index: obj for obj in objects})


def make_server(*, timeout_us: int = 500_000) -> tuple[SdoServer, ObjectStore]:
    store = ObjectStore(make_spec())
    return SdoServer(store, NODE_ID, timeout_us=timeout_us), store


def all_values(store: ObjectStore) -> dict[tuple[int, int], Value]:
    return store.snapshot(store.spec.objects)


def request(hex_bytes: str, can_id: int = RX) -> CanFrame:
    data = bytes.fromhex(hex_bytes)
    return CanFrame(can_id, data)


def run(server: SdoServer, script: Script, *, start_us: int = 0) -> int:
    """Play ``script`` step by step; return the time of the last step."""
    now_us = start_us
    for step, (sent, expected) in enumerate(script):
        assert len(bytes.fromhex(sent)) == 8, f"step {step}: request must be 8 bytes"
        now_us += STEP_US
        server.receive(request(sent))
        got = server.advance(now_us)
        want = [] if expected is None else [CanFrame(TX, bytes.fromhex(expected), timestamp_us=now_us)]
        assert got == want, f"step {step}: sent {sent}, got {[str(f) for f in got]}"
    return now_us


# -- construction ---------------------------------------------------------------------------


def test_sdo_server_cob_ids_from_node_id() -> None:
    server = SdoServer(ObjectStore(make_spec(5)), 5)
    assert (server.rx_cob_id, server.tx_cob_id) == (0x605, 0x585)
    assert server.timeout_us == 500_000
    assert server.next_deadline_us() is None


@pytest.mark.parametrize("node_id", [0, 128])
def test_sdo_server_rejects_bad_node_id(node_id: int) -> None:
    with pytest.raises(ConfigError, match="0x1200"):
        SdoServer(ObjectStore(make_spec()), node_id)


def test_sdo_server_rejects_non_positive_timeout() -> None:
    with pytest.raises(ConfigError, match="timeout_us"):
        SdoServer(ObjectStore(make_spec()), NODE_ID, timeout_us=0)


# -- expedited upload -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("sent", "expected"),
    [
        pytest.param("40 01 10 00 00 00 00 00", "4F 01 10 00 05 00 00 00", id="uint8-1-byte"),
        pytest.param("40 01 20 00 00 00 00 00", "4B 01 20 00 F4 01 00 00", id="uint16-2-bytes"),
        pytest.param("40 71 60 00 00 00 00 00", "4B 71 60 00 FE FF 00 00", id="int16-2-bytes"),
        pytest.param("40 10 20 00 00 00 00 00", "47 10 20 00 61 62 63 00", id="string-3-bytes"),
        pytest.param("40 02 20 00 00 00 00 00", "43 02 20 00 78 56 34 12", id="uint32-4-bytes"),
        pytest.param("40 30 20 02 00 00 00 00", "43 30 20 02 FF FF FF FF", id="record-int32"),
        pytest.param("40 18 10 01 00 00 00 00", "43 18 10 01 FB 00 00 00", id="record-uint32"),
        pytest.param("40 18 10 00 00 00 00 00", "4F 18 10 00 02 00 00 00", id="record-sub0"),
        # reserved bits of the request's command byte and bytes 4..7 are ignored
        pytest.param("5F 01 10 00 AA BB CC DD", "4F 01 10 00 05 00 00 00", id="reserved-bits"),
    ],
)
def test_sdo_upload_expedited(sent: str, expected: str) -> None:
    server, _ = make_server()
    run(server, [(sent, expected)])
    assert server.next_deadline_us() is None


def test_sdo_upload_reads_live_value_through_reader() -> None:
    server, store = make_server()
    store.add_reader(0x1001, 0, lambda: 0x81)
    run(server, [("40 01 10 00 00 00 00 00", "4F 01 10 00 81 00 00 00")])


# -- segmented upload -----------------------------------------------------------------------


def test_sdo_upload_segmented_string_three_segments_toggle() -> None:
    server, _ = make_server()
    run(
        server,
        [
            ("40 08 10 00 00 00 00 00", "41 08 10 00 14 00 00 00"),  # size 20
            ("60 00 00 00 00 00 00 00", "00 45 50 4F 53 32 20 37"),  # "EPOS2 7"
            ("70 00 00 00 00 00 00 00", "10 30 2F 31 30 20 65 6D"),  # "0/10 em", toggle 1
            ("60 00 00 00 00 00 00 00", "03 75 6C 61 74 65 64 00"),  # "ulated", n=1, c=1
        ],
    )
    assert not server.transfer_open
    assert server.next_deadline_us() is None


def test_sdo_upload_segmented_uint64() -> None:
    server, _ = make_server()
    run(
        server,
        [
            ("40 04 20 00 00 00 00 00", "41 04 20 00 08 00 00 00"),
            ("60 00 00 00 00 00 00 00", "00 08 07 06 05 04 03 02"),
            ("70 00 00 00 00 00 00 00", "1D 01 00 00 00 00 00 00"),  # 1 byte: n=6, c=1
        ],
    )


def test_sdo_upload_empty_string_is_segmented_with_size_zero() -> None:
    server, store = make_server()
    store.set(0x2010, 0, b"")
    run(
        server,
        [
            ("40 10 20 00 00 00 00 00", "41 10 20 00 00 00 00 00"),
            ("60 00 00 00 00 00 00 00", "0F 00 00 00 00 00 00 00"),  # no data: n=7, c=1
        ],
    )


def test_sdo_upload_segmented_sends_snapshot_taken_at_initiate() -> None:
    server, store = make_server()
    names = iter([b"first value!", b"SECOND VALUE"])
    store.add_reader(0x1008, 0, lambda: next(names))
    run(
        server,
        [
            ("40 08 10 00 00 00 00 00", "41 08 10 00 0C 00 00 00"),
            ("60 00 00 00 00 00 00 00", "00 66 69 72 73 74 20 76"),  # "first v"
            ("70 00 00 00 00 00 00 00", "15 61 6C 75 65 21 00 00"),  # "alue!", n=2, c=1
        ],
    )


def test_sdo_upload_segment_toggle_error_aborts_0x05030000() -> None:
    server, _ = make_server()
    run(
        server,
        [
            ("40 08 10 00 00 00 00 00", "41 08 10 00 14 00 00 00"),
            ("70 00 00 00 00 00 00 00", "80 08 10 00 00 00 03 05"),  # first segment needs t=0
            ("60 00 00 00 00 00 00 00", "80 00 00 00 01 00 04 05"),  # transfer is gone
        ],
    )
    assert server.next_deadline_us() is None


def test_sdo_upload_segment_repeated_toggle_aborts_0x05030000() -> None:
    server, _ = make_server()
    run(
        server,
        [
            ("40 08 10 00 00 00 00 00", "41 08 10 00 14 00 00 00"),
            ("60 00 00 00 00 00 00 00", "00 45 50 4F 53 32 20 37"),
            ("60 00 00 00 00 00 00 00", "80 08 10 00 00 00 03 05"),
        ],
    )


# -- expedited download ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("sent", "expected", "key", "value"),
    [
        pytest.param("2F 30 20 01 09 00 00 00", "60 30 20 01 00 00 00 00", (0x2030, 1), 9, id="1-byte"),
        pytest.param("2B 01 20 00 E8 03 00 00", "60 01 20 00 00 00 00 00", (0x2001, 0), 1000, id="2-bytes-high-limit"),
        pytest.param("2B 01 20 00 64 00 00 00", "60 01 20 00 00 00 00 00", (0x2001, 0), 100, id="2-bytes-low-limit"),
        pytest.param("2B 71 60 00 18 FC 00 00", "60 71 60 00 00 00 00 00", (0x6071, 0), -1000, id="2-bytes-int16-rww"),
        pytest.param("27 10 20 00 78 79 7A 00", "60 10 20 00 00 00 00 00", (0x2010, 0), b"xyz", id="3-bytes-string"),
        pytest.param("2F 10 20 00 51 00 00 00", "60 10 20 00 00 00 00 00", (0x2010, 0), b"Q", id="1-byte-string"),
        pytest.param("23 02 20 00 EF BE AD DE", "60 02 20 00 00 00 00 00", (0x2002, 0), 0xDEADBEEF, id="4-bytes"),
        pytest.param("23 03 20 00 FE FF FF FF", "60 03 20 00 00 00 00 00", (0x2003, 0), -2, id="4-bytes-int32-wo"),
        pytest.param("23 30 20 02 00 00 00 80", "60 30 20 02 00 00 00 00", (0x2030, 2), -(2**31), id="4-bytes-record"),
        # size not indicated (0x22): the entry's size says how many bytes are data
        pytest.param("22 01 20 00 C8 00 FF FF", "60 01 20 00 00 00 00 00", (0x2001, 0), 200, id="unsized-uint16"),
        pytest.param("22 30 20 01 0A FF FF FF", "60 30 20 01 00 00 00 00", (0x2030, 1), 10, id="unsized-uint8"),
        pytest.param("22 02 20 00 01 02 03 04", "60 02 20 00 00 00 00 00", (0x2002, 0), 0x04030201, id="unsized-u32"),
        pytest.param("22 10 20 00 61 62 63 64", "60 10 20 00 00 00 00 00", (0x2010, 0), b"abcd", id="unsized-string"),
    ],
)
def test_sdo_download_expedited(sent: str, expected: str, key: tuple[int, int], value: Value) -> None:
    server, store = make_server()
    run(server, [(sent, expected)])
    assert store.get(*key) == value
    assert server.next_deadline_us() is None


def test_sdo_download_calls_listener_once_with_value() -> None:
    server, store = make_server()
    seen: list[tuple[int, Value]] = []
    store.add_listener(0x2030, lambda sub, value: seen.append((sub, value)))
    run(server, [("2F 30 20 01 2A 00 00 00", "60 30 20 01 00 00 00 00")])
    assert seen == [(1, 42)]


# -- segmented download ---------------------------------------------------------------------


def test_sdo_download_segmented_uint64_size_indicated() -> None:
    server, store = make_server()
    run(
        server,
        [
            ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
            ("00 11 22 33 44 55 66 77", "20 00 00 00 00 00 00 00"),
            ("1D 88 00 00 00 00 00 00", "30 00 00 00 00 00 00 00"),  # 1 byte, n=6, c=1
        ],
    )
    assert store.get(0x2004) == 0x8877665544332211
    assert not server.transfer_open


def test_sdo_download_segmented_string_size_not_indicated() -> None:
    server, store = make_server()
    run(
        server,
        [
            ("20 10 20 00 00 00 00 00", "60 10 20 00 00 00 00 00"),
            ("00 48 65 6C 6C 6F 2C 20", "20 00 00 00 00 00 00 00"),  # "Hello, "
            ("10 45 50 4F 53 32 20 77", "30 00 00 00 00 00 00 00"),  # "EPOS2 w"
            ("07 6F 72 6C 64 00 00 00", "20 00 00 00 00 00 00 00"),  # "orld", n=3, c=1
        ],
    )
    assert store.get(0x2010) == b"Hello, EPOS2 world"


def test_sdo_download_segmented_string_size_indicated() -> None:
    server, store = make_server()
    run(
        server,
        [
            ("21 10 20 00 12 00 00 00", "60 10 20 00 00 00 00 00"),  # 18 bytes
            ("00 48 65 6C 6C 6F 2C 20", "20 00 00 00 00 00 00 00"),
            ("10 45 50 4F 53 32 20 77", "30 00 00 00 00 00 00 00"),
            ("07 6F 72 6C 64 00 00 00", "20 00 00 00 00 00 00 00"),
        ],
    )
    assert store.get(0x2010) == b"Hello, EPOS2 world"


def test_sdo_download_segmented_small_value_and_empty_last_segment() -> None:
    server, store = make_server()
    run(
        server,
        [
            ("21 02 20 00 04 00 00 00", "60 02 20 00 00 00 00 00"),
            ("06 01 02 03 04 00 00 00", "20 00 00 00 00 00 00 00"),  # 4 bytes, n=3, more to come
            ("1F 00 00 00 00 00 00 00", "30 00 00 00 00 00 00 00"),  # no data, c=1
        ],
    )
    assert store.get(0x2002) == 0x04030201


def test_sdo_download_segmented_value_written_only_after_last_segment() -> None:
    server, store = make_server()
    run(
        server,
        [
            ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
            ("00 11 22 33 44 55 66 77", "20 00 00 00 00 00 00 00"),
        ],
    )
    assert store.get(0x2004) == 0x0102030405060708
    assert server.transfer_open


# -- aborts, each leaving the dictionary unchanged -------------------------------------------


ABORT_SCRIPTS: dict[str, Script] = {
    "upload-unknown-object-0x06020000": [("40 00 50 00 00 00 00 00", "80 00 50 00 00 00 02 06")],
    "download-unknown-object-0x06020000": [("2B 00 50 00 01 00 00 00", "80 00 50 00 00 00 02 06")],
    "unsized-download-unknown-object-0x06020000": [("22 00 50 00 01 00 00 00", "80 00 50 00 00 00 02 06")],
    "segmented-download-unknown-object-0x06020000": [("21 00 50 00 08 00 00 00", "80 00 50 00 00 00 02 06")],
    "upload-unknown-sub-0x06090011": [("40 30 20 05 00 00 00 00", "80 30 20 05 11 00 09 06")],
    "download-unknown-sub-0x06090011": [("2F 30 20 05 01 00 00 00", "80 30 20 05 11 00 09 06")],
    "write-read-only-0x06010002": [("2F 01 10 00 01 00 00 00", "80 01 10 00 02 00 01 06")],
    "write-record-sub-read-only-0x06010002": [("23 18 10 01 01 00 00 00", "80 18 10 01 02 00 01 06")],
    "segmented-write-const-0x06010002": [("21 08 10 00 05 00 00 00", "80 08 10 00 02 00 01 06")],
    "read-write-only-0x06010001": [("40 03 20 00 00 00 00 00", "80 03 20 00 01 00 01 06")],
    "length-too-high-0x06070012": [("23 01 20 00 01 02 00 00", "80 01 20 00 12 00 07 06")],
    "length-too-low-0x06070013": [("2F 01 20 00 01 00 00 00", "80 01 20 00 13 00 07 06")],
    "unsized-uint64-too-low-0x06070013": [("22 04 20 00 01 02 03 04", "80 04 20 00 13 00 07 06")],
    "segmented-size-too-high-0x06070012": [("21 04 20 00 09 00 00 00", "80 04 20 00 12 00 07 06")],
    "segmented-size-too-low-0x06070013": [("21 04 20 00 04 00 00 00", "80 04 20 00 13 00 07 06")],
    "segmented-unsized-too-long-0x06070012": [
        ("20 04 20 00 00 00 00 00", "60 04 20 00 00 00 00 00"),
        ("00 11 22 33 44 55 66 77", "20 00 00 00 00 00 00 00"),
        ("1B 88 99 00 00 00 00 00", "80 04 20 00 12 00 07 06"),  # 9 bytes in all
    ],
    "segmented-unsized-too-short-0x06070013": [
        ("20 04 20 00 00 00 00 00", "60 04 20 00 00 00 00 00"),
        ("01 11 22 33 44 55 66 77", "80 04 20 00 13 00 07 06"),  # 7 bytes in all
    ],
    "value-too-high-0x06090031": [("2B 01 20 00 E9 03 00 00", "80 01 20 00 31 00 09 06")],
    "value-too-low-0x06090032": [("2B 01 20 00 63 00 00 00", "80 01 20 00 32 00 09 06")],
    "segmented-value-too-high-0x06090031": [
        ("21 01 20 00 02 00 00 00", "60 01 20 00 00 00 00 00"),
        ("0B E9 03 00 00 00 00 00", "80 01 20 00 31 00 09 06"),  # 2 bytes, n=5, c=1
    ],
    "download-toggle-0x05030000": [
        ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
        ("00 11 22 33 44 55 66 77", "20 00 00 00 00 00 00 00"),
        ("0D 88 00 00 00 00 00 00", "80 04 20 00 00 00 03 05"),  # toggle must be 1 here
    ],
    "download-first-segment-toggle-0x05030000": [
        ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
        ("10 11 22 33 44 55 66 77", "80 04 20 00 00 00 03 05"),
    ],
    "size-mismatch-short-0x06070010": [
        ("21 10 20 00 05 00 00 00", "60 10 20 00 00 00 00 00"),
        ("09 61 62 63 00 00 00 00", "80 10 20 00 10 00 07 06"),  # 3 bytes then c=1, 5 indicated
    ],
    "size-mismatch-long-0x06070010": [
        ("21 10 20 00 05 00 00 00", "60 10 20 00 00 00 00 00"),
        ("00 61 62 63 64 65 66 67", "80 10 20 00 10 00 07 06"),  # 7 bytes already > 5
    ],
    "invalid-command-0x05040001": [("E0 00 10 00 00 00 00 00", "80 00 00 00 01 00 04 05")],
    "invalid-command-during-transfer-0x05040001": [
        ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
        ("E0 00 00 00 00 00 00 00", "80 04 20 00 01 00 04 05"),
        ("00 11 22 33 44 55 66 77", "80 00 00 00 01 00 04 05"),  # the transfer was dropped
    ],
    "upload-segment-without-transfer-0x05040001": [("60 00 00 00 00 00 00 00", "80 00 00 00 01 00 04 05")],
    "download-segment-without-transfer-0x05040001": [("01 41 00 00 00 00 00 00", "80 00 00 00 01 00 04 05")],
    "download-segment-during-upload-0x05040001": [
        ("40 08 10 00 00 00 00 00", "41 08 10 00 14 00 00 00"),
        ("00 11 22 33 44 55 66 77", "80 08 10 00 01 00 04 05"),
        ("60 00 00 00 00 00 00 00", "80 00 00 00 01 00 04 05"),
    ],
    "upload-segment-during-download-0x05040001": [
        ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
        ("60 00 00 00 00 00 00 00", "80 04 20 00 01 00 04 05"),
    ],
    "block-upload-refused-0x05040001": [("A4 08 10 00 7F 00 00 00", "80 08 10 00 01 00 04 05")],
    "block-download-refused-0x05040001": [("C6 04 20 00 08 00 00 00", "80 04 20 00 01 00 04 05")],
    "block-download-refused-during-transfer": [
        ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
        ("C2 10 20 00 00 00 00 00", "80 10 20 00 01 00 04 05"),
        ("00 11 22 33 44 55 66 77", "80 00 00 00 01 00 04 05"),
    ],
}


@pytest.mark.parametrize("script", ABORT_SCRIPTS.values(), ids=ABORT_SCRIPTS.keys())
def test_sdo_abort_transcript_leaves_dictionary_unchanged(script: Script) -> None:
    server, store = make_server()
    before = all_values(store)
    run(server, script)
    assert all_values(store) == before
    assert not server.transfer_open
    assert server.next_deadline_us() is None


# -- validators -----------------------------------------------------------------------------


def _refuse_while_enabled(subindex: int, value: Value) -> None:
    raise SdoAbortError(SdoAbort.DEVICE_STATE, "writable only while disabled")


def test_sdo_download_validator_refusal_aborts_0x08000022() -> None:
    server, store = make_server()
    store.add_validator(0x2002, _refuse_while_enabled)
    run(server, [("23 02 20 00 01 00 00 00", "80 02 20 00 22 00 00 08")])
    assert store.get(0x2002) == 0x12345678


def test_sdo_segmented_download_validator_refusal_aborts_0x08000022() -> None:
    server, store = make_server()
    store.add_validator(0x2004, _refuse_while_enabled)
    run(
        server,
        [
            ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
            ("00 11 22 33 44 55 66 77", "20 00 00 00 00 00 00 00"),
            ("1D 88 00 00 00 00 00 00", "80 04 20 00 22 00 00 08"),
        ],
    )
    assert store.get(0x2004) == 0x0102030405060708
    assert not server.transfer_open


def test_sdo_upload_reader_abort_becomes_abort_frame() -> None:
    server, store = make_server()

    def unavailable() -> Value:
        raise SdoAbortError(SdoAbort.HARDWARE_ERROR)

    store.add_reader(0x1001, 0, unavailable)
    run(server, [("40 01 10 00 00 00 00 00", "80 01 10 00 00 00 06 06")])


def test_sdo_programming_error_in_validator_propagates() -> None:
    server, store = make_server()

    def broken(subindex: int, value: Value) -> None:
        raise RuntimeError("bug")

    store.add_validator(0x2002, broken)
    server.receive(request("23 02 20 00 01 00 00 00"))
    with pytest.raises(RuntimeError, match="bug"):
        server.advance(100)


# -- server timeout -------------------------------------------------------------------------


def test_sdo_segmented_download_timeout_aborts_0x05040000_exactly_at_deadline() -> None:
    server, store = make_server(timeout_us=500_000)
    server.receive(request("21 04 20 00 08 00 00 00"))
    assert server.advance(1_000) == [CanFrame(TX, bytes.fromhex("60 04 20 00 00 00 00 00"), timestamp_us=1_000)]
    assert server.next_deadline_us() == 501_000
    assert server.advance(500_999) == []
    assert server.transfer_open
    assert server.advance(501_000) == [CanFrame(TX, bytes.fromhex("80 04 20 00 00 00 04 05"), timestamp_us=501_000)]
    assert server.next_deadline_us() is None
    assert not server.transfer_open
    assert server.advance(2_000_000) == []
    assert store.get(0x2004) == 0x0102030405060708


def test_sdo_segmented_upload_timeout_rearmed_by_each_segment() -> None:
    server, _ = make_server(timeout_us=10_000)
    server.receive(request("40 08 10 00 00 00 00 00"))
    server.advance(0)
    assert server.next_deadline_us() == 10_000
    server.receive(request("60 00 00 00 00 00 00 00"))
    assert server.advance(9_999)[0].data == bytes.fromhex("00 45 50 4F 53 32 20 37")
    assert server.next_deadline_us() == 19_999
    assert server.advance(19_998) == []
    assert server.advance(19_999) == [CanFrame(TX, bytes.fromhex("80 08 10 00 00 00 04 05"), timestamp_us=19_999)]


def test_sdo_segment_arriving_at_deadline_is_in_time() -> None:
    server, store = make_server(timeout_us=1_000)
    server.receive(request("21 30 20 01 01 00 00 00"))
    server.advance(0)
    server.receive(request("0D 2A 00 00 00 00 00 00"))  # 1 byte, n=6, c=1
    assert server.advance(1_000) == [CanFrame(TX, bytes.fromhex("20 00 00 00 00 00 00 00"), timestamp_us=1_000)]
    assert store.get(0x2030, 1) == 42
    assert server.next_deadline_us() is None


def test_sdo_expedited_transfer_arms_no_deadline() -> None:
    server, _ = make_server()
    run(server, [("40 02 20 00 00 00 00 00", "43 02 20 00 78 56 34 12")])
    assert server.next_deadline_us() is None


# -- client abort, new initiate, reset ------------------------------------------------------


def test_sdo_client_abort_ends_transfer_silently() -> None:
    server, store = make_server()
    run(
        server,
        [
            ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
            ("00 11 22 33 44 55 66 77", "20 00 00 00 00 00 00 00"),
            ("80 00 00 00 00 00 00 08", None),  # canopen's client abort names index 0:00
            ("10 88 00 00 00 00 00 00", "80 00 00 00 01 00 04 05"),
        ],
    )
    assert store.get(0x2004) == 0x0102030405060708
    assert server.next_deadline_us() is None


def test_sdo_client_abort_without_transfer_is_silent() -> None:
    server, _ = make_server()
    run(server, [("80 02 20 00 00 00 04 05", None)])


def test_sdo_new_initiate_replaces_open_transfer() -> None:
    server, store = make_server()
    run(
        server,
        [
            ("40 08 10 00 00 00 00 00", "41 08 10 00 14 00 00 00"),
            ("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00"),
            ("60 00 00 00 00 00 00 00", "80 04 20 00 01 00 04 05"),  # the upload is gone
            ("40 01 10 00 00 00 00 00", "4F 01 10 00 05 00 00 00"),
            ("00 11 22 33 44 55 66 77", "80 00 00 00 01 00 04 05"),
        ],
    )
    assert store.get(0x2004) == 0x0102030405060708


def test_sdo_reset_drops_transfer_and_latched_requests() -> None:
    server, _ = make_server()
    run(server, [("40 08 10 00 00 00 00 00", "41 08 10 00 14 00 00 00")])
    server.receive(request("60 00 00 00 00 00 00 00"))
    server.reset()
    assert server.next_deadline_us() is None
    assert server.advance(1_000) == []
    run(server, [("60 00 00 00 00 00 00 00", "80 00 00 00 01 00 04 05")], start_us=1_000)


# -- requests processed in order, latched only ----------------------------------------------


def test_sdo_receive_only_latches() -> None:
    server, store = make_server()
    server.receive(request("2F 30 20 01 09 00 00 00"))
    assert store.get(0x2030, 1) == 7
    assert server.next_deadline_us() is None


def test_sdo_requests_answered_in_arrival_order() -> None:
    server, store = make_server()
    for sent in ("2F 30 20 01 09 00 00 00", "40 30 20 01 00 00 00 00", "40 00 50 00 00 00 00 00"):
        server.receive(request(sent))
    assert [f.data.hex(" ").upper() for f in server.advance(100)] == [
        "60 30 20 01 00 00 00 00",
        "4F 30 20 01 09 00 00 00",
        "80 00 50 00 00 00 02 06",
    ]
    assert store.get(0x2030, 1) == 9


def test_sdo_disabled_discards_requests_without_answer() -> None:
    server, store = make_server()
    server.receive(request("2F 30 20 01 09 00 00 00"))
    server.receive(request("40 01 10 00 00 00 00 00"))
    assert server.advance(100, enabled=False) == []
    assert server.advance(200) == []
    assert store.get(0x2030, 1) == 7


def test_sdo_disabled_drops_open_transfer_silently() -> None:
    server, store = make_server(timeout_us=1_000)
    run(server, [("21 04 20 00 08 00 00 00", "60 04 20 00 00 00 00 00")])
    assert server.advance(5_000, enabled=False) == []
    assert server.next_deadline_us() is None
    run(server, [("00 11 22 33 44 55 66 77", "80 00 00 00 01 00 04 05")], start_us=5_000)
    assert store.get(0x2004) == 0x0102030405060708


@pytest.mark.parametrize(
    "frame",
    [
        pytest.param(CanFrame(RX, bytes.fromhex("40 01 10 00")), id="short"),
        pytest.param(CanFrame(RX, bytes.fromhex("40 01 10 00 00 00 00")), id="7-bytes"),
        pytest.param(CanFrame(RX, b"", rtr=True, dlc=8), id="remote"),
        pytest.param(CanFrame(RX, bytes.fromhex("40 01 10 00 00 00 00 00"), extended=True), id="extended"),
        pytest.param(CanFrame(RX, b"", error=True), id="error-frame"),
    ],
)
def test_sdo_malformed_frames_ignored_and_counted(frame: CanFrame) -> None:
    server, _ = make_server()
    server.receive(frame)
    assert server.advance(100) == []
    assert server.ignored_count == 1


def test_sdo_frames_for_other_nodes_skipped() -> None:
    server, _ = make_server()
    server.receive(request("40 01 10 00 00 00 00 00", can_id=0x602))
    server.receive(request("40 01 10 00 00 00 00 00", can_id=0x581))
    assert server.advance(100) == []
    assert server.ignored_count == 0


def test_sdo_short_frame_does_not_disturb_open_transfer() -> None:
    server, _ = make_server()
    run(server, [("40 04 20 00 00 00 00 00", "41 04 20 00 08 00 00 00")])
    server.receive(CanFrame(RX, b"\x60"))
    assert server.advance(200) == []
    run(
        server,
        [
            ("60 00 00 00 00 00 00 00", "00 08 07 06 05 04 03 02"),
            ("70 00 00 00 00 00 00 00", "1D 01 00 00 00 00 00 00"),
        ],
        start_us=200,
    )


def test_sdo_time_going_backwards_is_asserted() -> None:
    server, _ = make_server()
    server.advance(1_000)
    server.advance(1_000)
    with pytest.raises(AssertionError, match="backwards"):
        server.advance(999)


def test_process_requests_answers_latched_requests_without_the_timeout() -> None:
    """What the drive runs before an NMT command that arrives after SDO requests in the same tick."""
    server = SdoServer(ObjectStore(make_spec()), NODE_ID, timeout_us=1_000)
    server.receive(CanFrame(RX, bytes.fromhex("40 08 10 00 00 00 00 00")))  # opens a segmented upload
    assert server.requests_pending
    first = server.process_requests(STEP_US)
    assert [f.data[0] for f in first] == [0x41] and server.transfer_open and not server.requests_pending
    # Past the time-out: process_requests leaves the transfer open, advance then times it out.
    assert server.process_requests(5_000) == []
    assert server.transfer_open
    assert [f.data[0] for f in server.advance(5_000)] == [0x80]
    assert not server.transfer_open


def test_has_work_is_requests_pending_or_transfer_open() -> None:
    server = SdoServer(ObjectStore(make_spec()), NODE_ID, timeout_us=1_000)

    def check() -> None:
        assert server.has_work is (server.requests_pending or server.transfer_open)

    check()
    assert not server.has_work
    server.receive(CanFrame(RX, bytes.fromhex("40 08 10 00 00 00 00 00")))  # a request: a segmented upload
    check()
    server.advance(STEP_US)  # answered, the transfer open
    check()
    assert server.has_work
    server.receive(CanFrame(RX, bytes.fromhex("60 00 00 00 00 00 00 00")))  # a segment, with the transfer open
    check()
    server.advance(2 * STEP_US)
    check()
    server.advance(5_000)  # timed out
    check()
    assert not server.has_work
