"""The SDO server against an independent model (sdo_oracle.py): every request gets exactly the answer the
model predicts, in every state of a transfer, through NMT changes and time-outs.

Hypothesis builds sequences of client *actions* (initiate, segment with the right or a wrong toggle, block
request, abort, undefined specifier, short frame, remote frame, another node's request, NMT command, idle
time); the rig turns each into a frame from the model's state, so shrinking keeps failures readable.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from canopen_dict.spec import EntrySpec
from epos import DriveConfig
from epos.cia301.nmt import NmtState
from epos.cia301.sdo_abort import SdoAbort
from epos.frames import CanFrame

from .harness import NODE_ID, TICK_US, Watched, encode_any, initiate, spec
from .sdo_oracle import SdoModel, abort_data, ack_data

# A short server time-out so that hypothesis reaches it with a few idle actions: 20 ticks.
TIMEOUT_US = 2_000
TX = 0x580 + NODE_ID
RX = 0x600 + NODE_ID
# Identifiers a write may move a producer to; never onto the SDO response identifier, which the oracle
# watches (a drive told to send its EMCY there would be right to do so).
COB_ID_ENTRIES = {(0x1005, 0), (0x1012, 0), (0x1014, 0)} | {(0x1400 + n, 1) for n in range(4)} | {
    (0x1800 + n, 1) for n in range(4)
}
SIGNATURES = (0x65766173, 0x64616F6C)  # 'save', 'load'

ENTRIES: list[EntrySpec] = list(spec().entries())
# Derandomized: the same examples on every run. Generation is cheap; the health checks about slow or large
# data would only trip on a slow machine and change nothing about what is tested.
SETTINGS = settings(
    max_examples=140,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

LONG = [e for e in ENTRIES if e.access.readable and (e.size is None or e.size > 4)]
WRITABLE = [e for e in ENTRIES if e.access.writable]
known = st.sampled_from(ENTRIES).map(lambda e: (e.index, e.subindex))
address = st.one_of(
    known,
    known,
    known,
    st.tuples(st.sampled_from(sorted({e.index for e in ENTRIES})), st.integers(0, 255)),
    st.tuples(st.integers(0, 0xFFFF), st.integers(0, 255)),
)
long_address = st.sampled_from(LONG).map(lambda e: (e.index, e.subindex))
writable = st.sampled_from(WRITABLE).map(lambda e: (e.index, e.subindex))
segment = st.tuples(
    st.just("dl-segment"),
    st.integers(0, 7),
    st.integers(0, 5).map(lambda k: k == 0),
    st.booleans(),
    st.binary(min_size=7, max_size=7),
)
ul_segment = st.tuples(st.just("ul-segment"), st.integers(0, 5).map(lambda k: k == 0))
# Weighted by repetition (one_of picks its branches about evenly): transfers and their segments dominate.
action = st.one_of(
    st.tuples(st.just("upload"), address),
    st.tuples(st.just("upload"), long_address),
    st.tuples(st.just("upload"), long_address),
    st.tuples(st.just("download"), address, st.integers(0, 7), st.sampled_from(["exact", "exact", "0x22", "any-n"])),
    st.tuples(st.just("download"), writable, st.integers(0, 7), st.sampled_from(["exact", "exact", "0x22", "any-n"])),
    st.tuples(st.just("seg-download"), writable, st.booleans(), st.sampled_from([0, 0, 0, 1, -1, 9])),
    st.tuples(st.just("seg-download"), address, st.booleans(), st.integers(-2, 2)),
    segment,
    segment,
    segment,
    ul_segment,
    ul_segment,
    ul_segment,
    st.tuples(st.just("abort"), address),
    st.tuples(st.just("block"), st.sampled_from([0xA0, 0xA1, 0xA4, 0xC0, 0xC2, 0xC4, 0xC6, 0xDF]), address),
    st.tuples(st.just("ccs7"), st.integers(0, 31)),
    st.tuples(st.just("short"), st.binary(max_size=7)),
    st.tuples(st.just("remote"), st.integers(0, 8)),
    st.tuples(st.just("extended"), st.binary(min_size=8, max_size=8)),
    st.tuples(st.just("other-node"), st.sampled_from([1, 2, 4, 6, 127]), st.binary(min_size=8, max_size=8)),
    st.tuples(st.just("nmt"), st.sampled_from([0x01, 0x02, 0x80, 0x81, 0x82])),
    st.tuples(st.just("wait"), st.integers(1, 40)),
)


def _value_for(entry_address: tuple[int, int], choice: int) -> int:
    index, sub = entry_address
    entry = spec().objects.get(index)
    e = entry.entries.get(sub) if entry is not None else None
    if e is None or not e.is_integer:
        return [0, 1, 0xFFFFFFFF, 0x12345678, *SIGNATURES, 7, 0x80000000][choice]
    candidates = [e.min_value, e.max_value, e.min_value - 1, e.max_value + 1, 0, e.default, *SIGNATURES]
    value = int(candidates[choice])  # type: ignore[call-overload]
    if (index, sub) in COB_ID_ENTRIES and value & 0x7FF == TX:
        value ^= 1
    return value


class Client:
    """Turns actions into frames (from the model's transfer state) and checks each answer."""

    def __init__(self) -> None:
        self.watched = Watched(config=DriveConfig(sdo_timeout_us=TIMEOUT_US))
        self.model = SdoModel(self.watched.drive, TIMEOUT_US)
        self.failures: list[str] = []

    def _frame_for(self, act: tuple) -> CanFrame | None:  # type: ignore[type-arg]
        kind = act[0]
        model = self.model
        toggle = model.transfer.toggle if model.transfer is not None else 0
        if kind == "upload":
            return CanFrame(RX, initiate(0x40, *act[1]))
        if kind == "download":
            _, where, choice, coding = act
            e = spec().objects.get(where[0])
            size = e.entries[where[1]].size if e is not None and where[1] in e.entries else None
            payload = encode_any(_value_for(where, choice), min(size or 4, 4))
            n = 4 - len(payload)
            command = {"exact": 0x23 | n << 2, "0x22": 0x22, "any-n": 0x23 | (choice & 3) << 2}[coding]
            return CanFrame(RX, initiate(command, *where, payload))
        if kind == "seg-download":
            _, where, indicated, delta = act
            e = spec().objects.get(where[0])
            size = (e.entries[where[1]].size or 6) if e is not None and where[1] in e.entries else 6
            command = 0x21 if indicated else 0x20
            return CanFrame(RX, initiate(command, *where, max(0, size + delta).to_bytes(4, "little") if indicated else b""))
        if kind == "dl-segment":
            _, n, flip, last, data = act
            t = toggle ^ (0x10 if flip else 0)
            return CanFrame(RX, bytes([t | n << 1 | int(last)]) + data)
        if kind == "ul-segment":
            t = toggle ^ (0x10 if act[1] else 0)
            return CanFrame(RX, bytes([0x60 | t]) + bytes(7))
        if kind == "abort":
            return CanFrame(RX, initiate(0x80, *act[1], (0x08000000).to_bytes(4, "little")))
        if kind == "block":
            return CanFrame(RX, initiate(act[1], *act[2]))
        if kind == "ccs7":
            return CanFrame(RX, bytes([0xE0 | act[1]]) + bytes(7))
        if kind == "short":
            return CanFrame(RX, act[1])
        if kind == "remote":
            return CanFrame(RX, b"", rtr=True, dlc=act[1])
        if kind == "extended":
            return CanFrame(RX, act[1], extended=True)
        if kind == "other-node":
            return CanFrame(0x600 + act[1], act[2])
        if kind == "nmt":
            return CanFrame(0x000, bytes([act[1], NODE_ID]))
        return None  # wait

    def act(self, act: tuple) -> None:  # type: ignore[type-arg]
        w, model = self.watched, self.model
        idle = act[1] if act[0] == "wait" else 0
        if idle:
            # Ticks with no request: exactly the time-out abort, when it falls due, and nothing else on TX.
            before = w.now_us
            answers = [f.data for f in w.step(idle * TICK_US) if f.can_id == TX]
            expected = model.expire(before + idle * TICK_US)
            if answers != expected:
                self.failures.append(f"idle to {w.now_us}: expected {expected}, got {answers}")
            return
        frame = self._frame_for(act)
        assert frame is not None
        now = w.now_us + TICK_US
        enabled = w.drive.nmt.state is not NmtState.STOPPED
        for_us = frame.can_id == RX and not frame.rtr and not frame.extended and len(frame.data) == 8
        expect = model.predict(frame.data, now) if enabled and for_us else None
        out = w.step(TICK_US, [frame])
        answers = [f.data for f in out if f.can_id == TX]
        if expect is None:
            # Silence; but a segment time-out may fall due in this very tick, unless NMT stops or resets the
            # node in it (the transfer then ends without a word).
            ends_transfer = act[0] == "nmt" and act[1] in (0x02, 0x81, 0x82)
            expected = [] if ends_transfer or not enabled else model.expire(now)
            if answers != expected:
                self.failures.append(f"{act}: expected {[e.hex(' ') for e in expected]}, got {[a.hex(' ') for a in answers]}")
        else:
            problem = model.check(expect, answers[:1], frame.data)
            if problem is None and answers[1:]:
                problem = f"unexpected extra answers {[a.hex(' ') for a in answers[1:]]}"
            if problem is not None:
                self.failures.append(f"{act}: {problem}")
        booted = any(f.can_id == 0x700 + NODE_ID and f.data == b"\x00" for f in out)
        if frame.can_id == 0 and (w.drive.nmt.state is NmtState.STOPPED or booted):
            model.drop()
        if model.transfer is None and w.drive.sdo.transfer_open:
            self.failures.append(f"{act}: the server keeps a transfer open that the model closed")
        if model.transfer is not None and not w.drive.sdo.transfer_open:
            self.failures.append(f"{act}: the server closed a transfer the model keeps open")


@SETTINGS
@given(st.lists(action, min_size=20, max_size=80))
def test_every_request_gets_the_answer_the_model_predicts(actions: list[tuple]) -> None:  # type: ignore[type-arg]
    client = Client()
    for act in actions:
        client.act(act)
        assert not client.failures, "\n".join(client.failures) + "\n" + client.watched.report()
    client.watched.check_dictionary()


# -- explicit oracle cases (the table in sdo_oracle.py, one line each) -----------------------------------------


def _one(w: Watched, data: bytes) -> list[bytes]:
    return [f.data for f in w.step(TICK_US, [CanFrame(RX, data)]) if f.can_id == TX]


def test_undefined_command_specifier_aborts_0x05040001() -> None:
    w = Watched()
    assert _one(w, bytes([0xE0, 0x41, 0x60, 0x00, 0, 0, 0, 0])) == [abort_data(0x05040001, 0, 0)]
    # with a transfer open, the abort names the transfer and ends it
    assert _one(w, initiate(0x40, 0x1008, 0))[0][0] == 0x41
    assert _one(w, bytes([0xE5]) + bytes(7)) == [abort_data(0x05040001, 0x1008, 0)]
    assert not w.drive.sdo.transfer_open


def test_block_transfer_is_refused_with_0x05040001_naming_the_object() -> None:
    w = Watched()
    for command in (0xA0, 0xA4, 0xC0, 0xC4, 0xC6):
        assert _one(w, initiate(command, 0x6041, 0)) == [abort_data(0x05040001, 0x6041, 0)]


def test_toggle_error_aborts_0x05030000_and_ends_the_transfer() -> None:
    w = Watched()
    assert _one(w, initiate(0x40, 0x1008, 0))[0] == bytes([0x41, 0x08, 0x10, 0x00, 5, 0, 0, 0])
    assert _one(w, bytes([0x70]) + bytes(7)) == [abort_data(0x05030000, 0x1008, 0)]  # toggle 1, expected 0
    assert _one(w, bytes([0x60]) + bytes(7)) == [abort_data(0x05040001, 0, 0)]  # no transfer any more
    # download side
    assert _one(w, initiate(0x21, 0x200C, 1, (4).to_bytes(4, "little"))) == [ack_data(0x200C, 1)]
    assert _one(w, bytes([0x10 | 3 << 1 | 1]) + b"abcd\x00\x00\x00") == [abort_data(0x05030000, 0x200C, 1)]


def test_segment_without_transfer_aborts_0x05040001() -> None:
    w = Watched()
    assert _one(w, bytes([0x00]) + bytes(7)) == [abort_data(0x05040001, 0, 0)]
    assert _one(w, bytes([0x60]) + bytes(7)) == [abort_data(0x05040001, 0, 0)]


def test_wrong_length_requests_get_no_answer_and_leave_the_transfer_as_it_was() -> None:
    """EPOS2-UNCONFIRMED (reference 6.7 gives 8 bytes for every SDO frame, nothing on shorter ones): ignored."""
    w = Watched()
    assert _one(w, initiate(0x40, 0x1008, 0))[0][0] == 0x41
    for length in range(8):
        assert _one(w, (bytes([0x60]) + b"EPOS2-X")[:length]) == []
    assert w.drive.sdo.transfer_open
    assert _one(w, bytes([0x60]) + bytes(7)) == [bytes([0x00 | 2 << 1 | 1]) + b"EPOS2\x00\x00"]


def test_requests_for_other_nodes_get_no_answer() -> None:
    w = Watched()
    for node in (1, 4, 6, 127):
        out = w.step(TICK_US, [CanFrame(0x600 + node, initiate(0x40, 0x1000, 0))])
        assert out == []


def test_abort_from_the_client_ends_the_transfer_silently() -> None:
    w = Watched()
    assert _one(w, initiate(0x40, 0x1008, 0))[0][0] == 0x41
    assert _one(w, initiate(0x80, 0, 0, (0x05040000).to_bytes(4, "little"))) == []
    assert not w.drive.sdo.transfer_open


def test_time_out_aborts_0x05040000_once() -> None:
    w = Watched(config=DriveConfig(sdo_timeout_us=TIMEOUT_US))
    assert _one(w, initiate(0x40, 0x1008, 0))[0][0] == 0x41
    answers = [f.data for f in w.step(TIMEOUT_US + 10 * TICK_US) if f.can_id == TX]
    assert answers == [abort_data(int(SdoAbort.TIMEOUT), 0x1008, 0)]


def test_nothing_at_all_answers_in_stopped_but_nmt_and_guarding() -> None:
    w = Watched()
    w.step(TICK_US, [CanFrame(0, bytes([0x02, NODE_ID]))])
    assert w.drive.nmt.state is NmtState.STOPPED
    silent = [
        CanFrame(RX, initiate(0x40, 0x1000, 0)),
        CanFrame(RX, bytes([0xE0]) + bytes(7)),
        CanFrame(0x080),
        CanFrame(0x080, b"\x01"),
        CanFrame(0x200 + NODE_ID, b"\x01"),  # an RxPDO too short: no EMCY in Stopped
        CanFrame(0x180 + NODE_ID, b"\x00\x00"),  # a TxPDO collision: no EMCY in Stopped
        CanFrame(0x180 + NODE_ID, b"", rtr=True),
        CanFrame(0x700 + NODE_ID, b"\x05"),
    ]
    for frame in silent:
        assert w.step(TICK_US, [frame]) == [], frame
    assert w.step(TICK_US, [CanFrame(0x700 + NODE_ID, b"", rtr=True, dlc=1)]) == [
        CanFrame(0x700 + NODE_ID, b"\x04", timestamp_us=w.now_us)
    ]
    assert [f.data for f in w.step(TICK_US, [CanFrame(0, bytes([0x80, 0]))])] == []  # broadcast pre-operational
    assert w.drive.nmt.state is NmtState.PRE_OPERATIONAL
    assert _one(w, initiate(0x40, 0x1000, 0))[0][0] == 0x43


def test_segmented_download_that_never_ends_is_refused_once_longer_than_the_entry() -> None:
    """A client that keeps sending segments without the last-segment bit: the server collects no more than
    the entry can take and aborts 0x06070012 at the segment that brings a byte too many."""
    w = Watched()
    assert _one(w, initiate(0x20, 0x200C, 1)) == [ack_data(0x200C, 1)]  # UINT32, size not indicated
    assert _one(w, bytes([0x00 | 4 << 1]) + b"abc" + bytes(4)) == [bytes([0x20]) + bytes(7)]  # 3 bytes
    assert _one(w, bytes([0x10 | 5 << 1]) + b"de" + bytes(5)) == [abort_data(0x06070012, 0x200C, 1)]  # 5 > 4
    assert not w.drive.sdo.transfer_open
    assert w.drive.store.stored(0x200C, 1) == 0
    # Within the size the same client is served.
    assert _one(w, initiate(0x20, 0x200C, 1)) == [ack_data(0x200C, 1)]
    assert _one(w, bytes([0x00 | 3 << 1 | 1]) + b"\x01\x02\x03\x04" + bytes(3)) == [bytes([0x20]) + bytes(7)]
    assert w.drive.store.stored(0x200C, 1) == 0x04030201
