"""The robustness rig: drives fed frames under watch, seeded frame generators, and the properties checked.

Shared by the hypothesis tests in this folder and by the soak run (:mod:`tests.robustness.soak`), so that a
soak of 10^7 frames checks exactly what CI checks on 10^5.

Properties (each a function or a :class:`Watched` method that raises :class:`PropertyViolation`):

- no exception leaves the drive core (``receive``/``advance``); a violation carries the frames that led to it;
- the CiA 402 state is a state of :class:`~epos.cia402.words.State402`, the statusword carries its pattern,
  and every transition taken is one of the numbered transitions of the state machine, from a state it
  starts from (:data:`TRANSITIONS`);
- every entry of the object dictionary holds a value of its type, within its EDS limits, and every live
  (reader) value fits its type (:func:`check_dictionary`);
- in NMT Stopped a frame other than NMT gets no answer but node guarding's (heartbeats may go on);
- nothing ever answers on another node's SDO response identifier.

Frame generation never uses global randomness: a :class:`FrameSource` draws from the ``random.Random`` it is
given, so a seed fixes the whole stream.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

from canopen_dict import load_dictionary
from canopen_dict.spec import BYTE_TYPES, DictionarySpec, EntrySpec
from epos import DriveConfig, EposDrive
from epos.cia301.nmt import NmtState
from epos.cia402.words import STATE_MASK, State402
from epos.frames import CanFrame
from epos.objdict import encode_value

TICK_US = 100
NODE_ID = 5
OTHER_NODES = (1, 2, 3, 4, 6, 7, 42, 127)

_S = State402
_NO_POWER = frozenset(
    {_S.NOT_READY_TO_SWITCH_ON, _S.SWITCH_ON_DISABLED, _S.READY_TO_SWITCH_ON, _S.SWITCHED_ON, _S.REFRESH, _S.MEASURE_INIT}
)
#: CiA 402 transition number -> (states it may start from, state it leads to); None: any state.
TRANSITIONS: dict[int, tuple[frozenset[State402] | None, State402]] = {
    0: (frozenset({_S.START}), _S.NOT_READY_TO_SWITCH_ON),
    1: (frozenset({_S.NOT_READY_TO_SWITCH_ON}), _S.SWITCH_ON_DISABLED),
    2: (frozenset({_S.SWITCH_ON_DISABLED}), _S.READY_TO_SWITCH_ON),
    3: (frozenset({_S.READY_TO_SWITCH_ON}), _S.SWITCHED_ON),
    4: (frozenset({_S.SWITCHED_ON}), _S.REFRESH),
    20: (frozenset({_S.REFRESH}), _S.MEASURE_INIT),
    21: (frozenset({_S.MEASURE_INIT}), _S.OPERATION_ENABLED),
    5: (frozenset({_S.OPERATION_ENABLED}), _S.SWITCHED_ON),
    6: (frozenset({_S.SWITCHED_ON}), _S.READY_TO_SWITCH_ON),
    7: (frozenset({_S.READY_TO_SWITCH_ON}), _S.SWITCH_ON_DISABLED),
    8: (frozenset({_S.OPERATION_ENABLED}), _S.READY_TO_SWITCH_ON),
    9: (frozenset({_S.OPERATION_ENABLED}), _S.SWITCH_ON_DISABLED),
    10: (frozenset({_S.SWITCHED_ON}), _S.SWITCH_ON_DISABLED),
    11: (frozenset({_S.OPERATION_ENABLED}), _S.QUICK_STOP_ACTIVE),
    12: (frozenset({_S.QUICK_STOP_ACTIVE}), _S.SWITCH_ON_DISABLED),
    13: (_NO_POWER, _S.FAULT_REACTION_ACTIVE_DISABLED),
    14: (frozenset({_S.FAULT_REACTION_ACTIVE_DISABLED}), _S.FAULT),
    15: (frozenset({_S.FAULT}), _S.SWITCH_ON_DISABLED),
    16: (frozenset({_S.QUICK_STOP_ACTIVE}), _S.OPERATION_ENABLED),
    17: (frozenset({_S.OPERATION_ENABLED, _S.QUICK_STOP_ACTIVE}), _S.FAULT_REACTION_ACTIVE_ENABLED),
    18: (frozenset({_S.FAULT_REACTION_ACTIVE_ENABLED}), _S.FAULT),
    19: (None, _S.START),
}

#: Frames fed to drives by this process, over all tests (reported at the end of a pytest run).
FRAMES_FED = [0]

_SPEC: DictionarySpec = load_dictionary(NODE_ID)


class PropertyViolation(AssertionError):
    """A robustness property failed; the message says which and shows the last frames fed."""


def spec() -> DictionarySpec:
    """The dictionary of node :data:`NODE_ID` (loaded once)."""
    return _SPEC


# -- properties on a drive --------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Bounds:
    index: int
    subindex: int
    where: str
    is_bytes: bool
    low: int
    high: int
    type_min: int
    type_max: int
    entry: EntrySpec


_BOUNDS: tuple[_Bounds, ...] = tuple(
    _Bounds(
        e.index,
        e.subindex,
        f"0x{e.index:04X}:{e.subindex:02X} ({e.name})",
        e.data_type in BYTE_TYPES,
        e.min_value if e.is_integer else 0,
        e.max_value if e.is_integer else 0,
        e.type_min if e.is_integer else 0,
        e.type_max if e.is_integer else 0,
        e,
    )
    for e in _SPEC.entries()
)


def check_dictionary(drive: EposDrive) -> None:
    """Every entry holds a value of its type within its EDS limits; every live value fits its type."""
    store = drive.store
    for b in _BOUNDS:
        value = store.stored(b.index, b.subindex)
        if b.is_bytes:
            if not isinstance(value, bytes):
                raise PropertyViolation(f"{b.where}: stored {value!r} is not bytes")
            continue
        if not isinstance(value, int) or isinstance(value, bool):
            raise PropertyViolation(f"{b.where}: stored {value!r} is not an integer")
        if not b.low <= value <= b.high:
            raise PropertyViolation(f"{b.where}: stored {value} outside [{b.low}, {b.high}] (type and EDS limits)")
        if store.has_reader(b.index, b.subindex):
            live = store.get(b.index, b.subindex)
            if not isinstance(live, int) or isinstance(live, bool) or not b.type_min <= live <= b.type_max:
                raise PropertyViolation(f"{b.where}: live value {live!r} does not fit {b.entry.data_type.name}")
            encode_value(b.entry, live)


def check_state(drive: EposDrive) -> None:
    """The CiA 402 state is legal and the statusword carries its pattern (and the NMT state is one of four)."""
    sm = drive.state_machine
    state = sm.state
    if not isinstance(state, State402):
        raise PropertyViolation(f"CiA 402 state {state!r} is not a State402")
    statusword = int(drive.store.get(0x6041, 0))
    if statusword & STATE_MASK != state.statusword_pattern:
        raise PropertyViolation(f"statusword 0x{statusword:04X} does not carry the pattern of {state.name}")
    if State402.from_statusword(statusword) is not state:
        raise PropertyViolation(f"statusword 0x{statusword:04X} decodes to another state than {state.name}")
    if drive.nmt.state not in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL, NmtState.STOPPED):
        raise PropertyViolation(f"NMT state {drive.nmt.state!r} after boot")
    remote = bool(statusword & 0x0200)
    if remote != (drive.nmt.state is NmtState.OPERATIONAL):
        raise PropertyViolation(f"statusword bit 9 = {remote} in NMT {drive.nmt.state.name}")


class _TransitionWatch:
    """Wraps the state machine's state entry to check every transition against :data:`TRANSITIONS`.

    It replaces the instance's ``_enter`` (a private method of DeviceStateMachine, the one place every
    transition goes through); violations are collected, not raised inside the core.
    """

    def __init__(self, drive: EposDrive) -> None:
        sm = drive.state_machine
        self.violations: list[str] = []
        self.count = 0
        original = sm._enter

        def enter(state: State402, transition: int, at_us: int | None) -> None:
            before = sm.state
            rule = TRANSITIONS.get(transition)
            self.count += 1
            if rule is None:
                self.violations.append(f"unknown transition {transition}: {before.name} -> {state.name}")
            else:
                sources, target = rule
                if state is not target or (sources is not None and before not in sources):
                    self.violations.append(f"transition {transition} taken as {before.name} -> {state.name}")
            original(state, transition, at_us)

        sm._enter = enter  # type: ignore[method-assign]


@dataclass
class Step:
    """What one step fed and what came out."""

    now_us: int
    frames_in: tuple[CanFrame, ...]
    frames_out: tuple[CanFrame, ...]
    nmt_before: NmtState


class Watched:
    """An :class:`~epos.EposDrive` fed through the properties.

    Parameters
    ----------
    node_id : int
        The drive's node ID.
    config : DriveConfig, optional
        Its configuration (a short SDO time-out makes time-outs cheap to reach).
    history : int
        How many of the last steps a violation report shows.
    guard_known_bugs : bool
        Install :data:`KNOWN_BUG_GUARDS` on the drive.
    """

    def __init__(
        self,
        node_id: int = NODE_ID,
        config: DriveConfig | None = None,
        *,
        history: int = 12,
        guard_known_bugs: bool = True,
    ) -> None:
        self.node_id = node_id
        self.drive = EposDrive(node_id, config)
        if guard_known_bugs:
            for guard in KNOWN_BUG_GUARDS.values():
                guard(self.drive)
        self._transitions = _TransitionWatch(self.drive)
        self.now_us = 0
        self.frames_fed = 0
        self.frames_out = 0
        self._history: list[Step] = []
        self._history_len = history
        self.steps = 0
        out = self._advance(0, ())
        self._check_outputs(Step(0, (), tuple(out), NmtState.INITIALISING))

    # -- feeding ----------------------------------------------------------------------------------------------

    def _advance(self, now_us: int, frames: Sequence[CanFrame]) -> list[CanFrame]:
        try:
            for frame in frames:
                self.drive.receive(frame)
            return self.drive.advance(now_us)
        except Exception as exc:
            raise PropertyViolation(
                f"{type(exc).__name__} left the drive core at t = {now_us} us: {exc}\n{self.report(frames)}"
            ) from exc

    def step(self, dt_us: int, frames: Sequence[CanFrame] = ()) -> list[CanFrame]:
        """Move time on by ``dt_us`` (a multiple of 100 us, may be 0 after the first step), feeding
        ``frames`` stamped with the new time; return what the drive sent in that time."""
        assert dt_us >= 0 and dt_us % TICK_US == 0, dt_us
        now = self.now_us + dt_us
        if now == self.now_us and self.steps:
            now += TICK_US  # the tick at now_us has run already: frames go to the next one
        nmt_before = self.drive.nmt.state
        stamped = tuple(CanFrame(f.can_id, f.data, f.rtr, f.extended, f.dlc, now, f.error) for f in frames)
        out = self._advance(now, stamped)
        self.now_us = now
        self.steps += 1
        self.frames_fed += len(stamped)
        FRAMES_FED[0] += len(stamped)
        self.frames_out += len(out)
        record = Step(now, stamped, tuple(out), nmt_before)
        self._history.append(record)
        del self._history[: -self._history_len]
        self._check_outputs(record)
        self.check_state()
        return out

    def run(self, source: Iterable[tuple[int, Sequence[CanFrame]]], *, dictionary_every: int = 64) -> None:
        """Feed a stream of (dt_us, frames); check the dictionary every ``dictionary_every`` steps and at the end."""
        for k, (dt_us, frames) in enumerate(source, 1):
            self.step(dt_us, frames)
            if k % dictionary_every == 0:
                self.check_dictionary()
        self.check_dictionary()

    # -- properties -----------------------------------------------------------------------------------------

    def check_state(self) -> None:
        try:
            check_state(self.drive)
        except PropertyViolation as exc:
            raise PropertyViolation(f"{exc}\n{self.report()}") from None
        if self._transitions.violations:
            raise PropertyViolation(f"illegal CiA 402 transition: {self._transitions.violations}\n{self.report()}")

    def check_dictionary(self) -> None:
        try:
            check_dictionary(self.drive)
        except PropertyViolation as exc:
            raise PropertyViolation(f"{exc}\n{self.report()}") from None

    def _check_outputs(self, step: Step) -> None:
        own_error_control = 0x700 + self.node_id
        for frame in step.frames_out:
            if frame.extended or frame.rtr or frame.error or not 0 <= frame.can_id <= 0x7FF or len(frame.data) > 8:
                raise PropertyViolation(f"malformed frame sent: {frame!r}\n{self.report()}")
            if 0x581 <= frame.can_id <= 0x5FF and frame.can_id != 0x580 + self.node_id:
                # Another node's SDO response identifier: only a drive whose COB-IDs were moved there may use it.
                if not self._own_configured_id(frame.can_id):
                    raise PropertyViolation(f"answer on another node's SDO identifier: {frame}\n{self.report()}")
        # NMT Stopped: no answer to anything but NMT and guarding (reference 6.2); heartbeats go on.
        if step.nmt_before is NmtState.STOPPED and step.frames_in and all(f.can_id != 0 for f in step.frames_in):
            for frame in step.frames_out:
                if frame.can_id != own_error_control or frame.data not in (b"\x04", b"\x84"):
                    raise PropertyViolation(f"sent {frame} in NMT Stopped\n{self.report()}")

    def _own_configured_id(self, can_id: int) -> bool:
        store = self.drive.store
        ids = [int(store.stored(0x1014, 0)) & 0x7FF]
        ids += [int(store.stored(0x1800 + n, 1)) & 0x7FF for n in range(4)]
        return can_id in ids

    def report(self, pending: Sequence[CanFrame] = ()) -> str:
        lines = [f"node {self.node_id}, last {len(self._history)} steps (time, frames in -> frames out):"]
        for step in self._history:
            ins = ", ".join(str(f).strip() for f in step.frames_in) or "-"
            outs = ", ".join(str(f).strip() for f in step.frames_out) or "-"
            lines.append(f"  [{step.nmt_before.name}] {ins}  ->  {outs}")
        if pending:
            lines.append("  pending: " + ", ".join(str(f).strip() for f in pending))
        return "\n".join(lines)


# -- frame generation -----------------------------------------------------------------------------------------


def sdo_request(node_id: int, data: bytes) -> CanFrame:
    return CanFrame(0x600 + node_id, data)


def initiate(command: int, index: int, subindex: int, payload: bytes = b"") -> bytes:
    return bytes([command]) + index.to_bytes(2, "little") + bytes([subindex]) + payload.ljust(4, b"\x00")[:4]


def boundary_values(entry: EntrySpec, rng: random.Random) -> int:
    """An integer near the interesting values of ``entry``: its limits, one beyond, 0, or random in type."""
    lo, hi = entry.min_value, entry.max_value
    choices = [lo, hi, lo - 1, hi + 1, 0, 1, -1, entry.default if isinstance(entry.default, int) else 0]
    if rng.random() < 0.3:
        return rng.randint(entry.type_min, entry.type_max)
    return rng.choice(choices)


def encode_any(value: int, size: int) -> bytes:
    """``value`` as ``size`` little-endian bytes, wrapped into the byte width (so out-of-type values wrap)."""
    return (value % (1 << (8 * size))).to_bytes(size, "little")


@dataclass
class Mix:
    """Relative weights of the frame families a :class:`FrameSource` draws from."""

    nmt: float = 3
    sdo: float = 30
    pdo: float = 14
    sync: float = 6
    guarding: float = 3
    heartbeat: float = 1
    other_nodes: float = 6
    junk: float = 6
    soup: float = 8
    enable: float = 4


#: Known bugs, each pinned by a strict xfail in test_known_bugs.py, that would stop the fuzzing: a guard stands
#: in for the missing fix on a watched drive (``Watched(guard_known_bugs=True)``), so that the fuzzing goes on
#: to find other faults; the soak's ``--no-guards`` shows the bugs themselves. None is open now.
KNOWN_BUG_GUARDS: dict[str, Callable[[EposDrive], None]] = {}


class FrameSource:
    """A seeded stream of frames aimed at one drive: structured CANopen traffic, malformed variants, soup.

    Parameters
    ----------
    rng : random.Random
        The only source of randomness.
    node_id : int
        The drive under test.
    mix : Mix, optional
        Family weights.
    """

    def __init__(self, rng: random.Random, node_id: int = NODE_ID, mix: Mix | None = None) -> None:
        self.rng = rng
        self.node_id = node_id
        self.mix = mix or Mix()
        self._queue: list[CanFrame] = []
        entries = list(spec().entries())
        self._entries = entries
        self._writable = [e for e in entries if e.access.writable]
        self._readable = [e for e in entries if e.access.readable]
        self._long_readable = [e for e in self._readable if e.size is None or e.size > 4] or self._readable
        self._rx_mappable = [e for e in entries if e.pdo_mappable and e.access.writable and e.size]
        self._tx_mappable = [e for e in entries if e.pdo_mappable and e.access.readable and e.size]
        self._families: list[tuple[float, Callable[[], list[CanFrame]]]] = [
            (self.mix.nmt, self.nmt),
            (self.mix.sdo, self.sdo),
            (self.mix.pdo, self.pdo),
            (self.mix.sync, self.sync),
            (self.mix.guarding, self.guarding),
            (self.mix.heartbeat, self.heartbeat),
            (self.mix.other_nodes, self.other_nodes),
            (self.mix.junk, self.junk),
            (self.mix.soup, self.soup),
            (self.mix.enable, self.enable),
        ]
        self._weights = [w for w, _ in self._families]

    # -- stream -------------------------------------------------------------------------------------------------

    def steps(self, count: int) -> Iterator[tuple[int, list[CanFrame]]]:
        """``count`` steps of (dt_us, frames): mostly one frame a tick, sometimes a burst, sometimes idle time."""
        rng = self.rng
        for _ in range(count):
            r = rng.random()
            if r < 0.7:
                dt = TICK_US
            elif r < 0.93:
                dt = TICK_US * rng.randint(2, 6)
            elif r < 0.99:
                dt = 0  # late frames: stamped at a tick that has run, taken at the next one
            elif r < 0.998:
                dt = TICK_US * rng.randint(7, 100)
            else:
                dt = TICK_US * rng.randint(100, 600)  # past the SDO time-out of a short-timeout drive
            burst = 1 if rng.random() < 0.85 else rng.randint(2, 5)
            yield dt, [self.next_frame() for _ in range(burst)]

    def next_frame(self) -> CanFrame:
        if not self._queue:
            _, family = self.rng.choices(self._families, weights=self._weights)[0]
            self._queue.extend(reversed(family()))
        return self._queue.pop()

    # -- families -------------------------------------------------------------------------------------------------

    def _node(self) -> int:
        r = self.rng.random()
        if r < 0.6:
            return self.node_id
        if r < 0.85:
            return 0
        return self.rng.choice(OTHER_NODES + (self.rng.randint(0, 255),))

    def nmt(self) -> list[CanFrame]:
        rng = self.rng
        if rng.random() < 0.8:
            cs = rng.choice([0x01, 0x02, 0x80, 0x81, 0x82, 0x01, 0x80])
        else:
            cs = rng.randint(0, 255)
        data = bytes([cs, self._node()])
        r = rng.random()
        if r < 0.1:
            data = data[: rng.randint(0, 1)]
        elif r < 0.2:
            data = data + bytes(rng.randint(0, 255) for _ in range(rng.randint(1, 6)))
        rtr = rng.random() < 0.03
        return [CanFrame(0x000, b"" if rtr else data, rtr=rtr, dlc=len(data) if rtr else None)]

    def _entry_address(self, pool: Sequence[EntrySpec]) -> tuple[int, int, EntrySpec | None]:
        rng = self.rng
        r = rng.random()
        if r < 0.85:
            entry = rng.choice(pool)
            return entry.index, entry.subindex, entry
        if r < 0.92:
            entry = rng.choice(pool)
            return entry.index, rng.randint(0, 255), None
        return rng.randint(0, 0xFFFF), rng.randint(0, 255), None

    def _write_value(self, entry: EntrySpec) -> int:
        return boundary_values(entry, self.rng)

    def sdo(self) -> list[CanFrame]:
        rng = self.rng
        node = self.node_id
        r = rng.random()
        if r < 0.3:  # expedited upload
            index, sub, _ = self._entry_address(self._readable)
            return [sdo_request(node, initiate(0x40, index, sub))]
        if r < 0.6:  # expedited download, the size in all its codings
            index, sub, entry = self._entry_address(self._writable)
            size = entry.size if entry is not None and entry.size else rng.randint(1, 4)
            value = self._write_value(entry) if entry is not None and entry.is_integer else rng.randint(0, 1 << 32)
            payload = encode_any(value, min(max(size, 1), 4))
            n = 4 - len(payload)
            coding = rng.random()
            if coding < 0.7:
                command = 0x23 | n << 2
            elif coding < 0.85:
                command = 0x22
            else:
                command = 0x23 | rng.randint(0, 3) << 2
            return [sdo_request(node, initiate(command, index, sub, payload))]
        if r < 0.72:
            return self._segmented_download()
        if r < 0.82:
            return self._segmented_upload()
        if r < 0.87:  # block transfer requests, abort, undefined command specifier
            command = rng.choice([0xA0, 0xA4, 0xC0, 0xC4, 0xC6, 0x80, 0xE0, 0xFF, 0xA3])
            index, sub, _ = self._entry_address(self._entries)
            tail = bytes(rng.randint(0, 255) for _ in range(4))
            return [sdo_request(node, initiate(command, index, sub, tail))]
        if r < 0.92:  # a lone segment (no transfer, or wrong toggle)
            command = rng.choice([0x00, 0x10, 0x60, 0x70, 0x01, 0x11, 0x0F]) | rng.randint(0, 1)
            return [sdo_request(node, bytes([command]) + bytes(rng.randint(0, 255) for _ in range(7)))]
        # wrong length, remote, extended
        data = bytes(rng.randint(0, 255) for _ in range(rng.choice([0, 1, 2, 3, 4, 5, 6, 7])))
        if rng.random() < 0.2:
            return [CanFrame(0x600 + node, b"", rtr=True, dlc=rng.randint(0, 8))]
        if rng.random() < 0.2:
            return [CanFrame(0x600 + node, bytes(8), extended=True)]
        return [sdo_request(node, data)]

    def _segmented_download(self) -> list[CanFrame]:
        rng = self.rng
        node = self.node_id
        index, sub, entry = self._entry_address(self._writable)
        size = entry.size if entry is not None and entry.size else rng.randint(0, 20)
        if rng.random() < 0.3:
            size = rng.randint(0, 20)
        data = bytes(rng.randint(0, 255) for _ in range(size))
        indicated = rng.random() < 0.7
        command = 0x21 if indicated else 0x20
        size_field = (len(data) + rng.choice([0, 0, 0, 1, -1])).to_bytes(4, "little", signed=True) if indicated else b""
        frames = [sdo_request(node, initiate(command, index, sub, size_field))]
        toggle = 0
        chunks = [data[k : k + 7] for k in range(0, len(data), 7)] or [b""]
        for k, chunk in enumerate(chunks):
            last = k == len(chunks) - 1
            t = toggle if rng.random() > 0.05 else toggle ^ 0x10
            n = 7 - len(chunk)
            c = 1 if last and rng.random() > 0.05 else 0
            frames.append(sdo_request(node, bytes([t | n << 1 | c]) + chunk.ljust(7, b"\x00")))
            toggle ^= 0x10
            if rng.random() < 0.03:
                break  # the client gives up: the server times out
        return frames

    def _segmented_upload(self) -> list[CanFrame]:
        rng = self.rng
        node = self.node_id
        entry = rng.choice(self._long_readable if rng.random() < 0.7 else self._readable)
        frames = [sdo_request(node, initiate(0x40, entry.index, entry.subindex))]
        toggle = 0
        for _ in range(rng.randint(0, 4)):
            t = toggle if rng.random() > 0.05 else toggle ^ 0x10
            frames.append(sdo_request(node, bytes([0x60 | t]) + bytes(7)))
            toggle ^= 0x10
        return frames

    def pdo(self) -> list[CanFrame]:
        rng = self.rng
        n = rng.randint(0, 3)
        r = rng.random()
        length = rng.randint(0, 8)
        data = bytes(rng.randint(0, 255) for _ in range(length))
        if r < 0.5:  # an RxPDO of any length on its default COB-ID
            if rng.random() < 0.5 and length >= 2:  # a meaningful controlword
                word = rng.choice([0x0006, 0x0007, 0x000F, 0x0080, 0x0002, 0x0000, 0x010F, 0x001F])
                data = word.to_bytes(2, "little") + data[2:]
            return [CanFrame(0x200 + 0x100 * n + self.node_id, data)]
        if r < 0.6:
            return [CanFrame(0x200 + 0x100 * n + self.node_id, b"", rtr=True, dlc=length)]
        if r < 0.7:  # on our TxPDO COB-IDs: a remote request, or someone else transmitting there
            return [CanFrame(0x180 + 0x100 * n + self.node_id, b"" if rng.random() < 0.5 else data, rtr=rng.random() < 0.5)]
        if r < 0.85:  # reconfigure a PDO by SDO: mapping, COB-ID, transmission type
            return self._pdo_config(n)
        return [CanFrame(0x200 + 0x100 * n + rng.choice(OTHER_NODES), data)]

    def _pdo_config(self, n: int) -> list[CanFrame]:
        rng = self.rng
        node = self.node_id
        rx = rng.random() < 0.5
        comm = (0x1400 if rx else 0x1800) + n
        mapping = (0x1600 if rx else 0x1A00) + n
        pool = self._rx_mappable if rx else self._tx_mappable
        frames = [sdo_request(node, initiate(0x2F, mapping, 0, b"\x00"))]
        count = rng.randint(0, 4)
        for k in range(1, count + 1):
            entry = rng.choice(pool) if rng.random() < 0.9 else rng.choice(self._entries)
            word = entry.mapping_word if rng.random() < 0.9 else rng.randint(0, 0xFFFFFFFF)
            frames.append(sdo_request(node, initiate(0x23, mapping, k, word.to_bytes(4, "little"))))
        final_count = count if rng.random() < 0.9 else rng.randint(0, 255)
        frames.append(sdo_request(node, initiate(0x2F, mapping, 0, bytes([final_count]))))
        kind = rng.choice([1, 1, 255, 255, 253, rng.randint(0, 255)])
        frames.append(sdo_request(node, initiate(0x2F, comm, 2, bytes([kind]))))
        if rng.random() < 0.3:
            cob = (0x200 if rx else 0x180) + 0x100 * n + node
            cob |= rng.choice([0, 0, 1 << 31, 1 << 30, 1 << 29, rng.randint(0, 0xFFFFFFFF)])
            frames.append(sdo_request(node, initiate(0x23, comm, 1, cob.to_bytes(4, "little"))))
        return frames

    def sync(self) -> list[CanFrame]:
        rng = self.rng
        r = rng.random()
        if r < 0.45:
            return [CanFrame(0x080)]
        if r < 0.85:
            return [CanFrame(0x080, bytes([rng.randint(0, 255)]))]
        if r < 0.93:
            return [CanFrame(0x080, bytes(rng.randint(0, 255) for _ in range(rng.randint(2, 8))))]
        return [CanFrame(0x080, b"", rtr=True, dlc=rng.randint(0, 8))]

    def guarding(self) -> list[CanFrame]:
        rng = self.rng
        node = self.node_id if rng.random() < 0.8 else rng.choice(OTHER_NODES)
        if rng.random() < 0.15:  # a data frame on our error-control identifier
            return [CanFrame(0x700 + node, bytes([rng.choice([0x00, 0x05, 0x7F, 0x04])]))]
        frames = [CanFrame(0x700 + node, b"", rtr=True, dlc=rng.choice([0, 1, 1, 8]))]
        if rng.random() < 0.2:  # configure life guarding or the heartbeat
            guard_ms = rng.choice([0, 5, 50, 100])
            frames.append(sdo_request(self.node_id, initiate(0x2B, 0x100C, 0, guard_ms.to_bytes(2, "little"))))
            frames.append(sdo_request(self.node_id, initiate(0x2F, 0x100D, 0, bytes([rng.choice([0, 1, 3])]))))
        if rng.random() < 0.1:
            period_ms = rng.choice([0, 0, 1, 20, 100])
            frames.append(sdo_request(self.node_id, initiate(0x2B, 0x1017, 0, period_ms.to_bytes(2, "little"))))
        return frames

    def heartbeat(self) -> list[CanFrame]:
        rng = self.rng
        producer = rng.choice(OTHER_NODES)
        frames = [CanFrame(0x700 + producer, bytes([rng.choice([0x05, 0x7F, 0x04, 0x00])]))]
        if rng.random() < 0.2:
            entry = producer << 16 | rng.choice([0, 10, 50, 200])
            frames.insert(0, sdo_request(self.node_id, initiate(0x23, 0x1016, rng.choice([1, 2]), entry.to_bytes(4, "little"))))
        return frames

    def other_nodes(self) -> list[CanFrame]:
        rng = self.rng
        other = rng.choice(OTHER_NODES)
        kind = rng.random()
        payload = bytes(rng.randint(0, 255) for _ in range(8))
        if kind < 0.5:
            return [CanFrame(0x600 + other, payload)]
        if kind < 0.7:
            return [CanFrame(0x580 + other, payload)]
        if kind < 0.85:
            return [CanFrame(0x000, bytes([rng.choice([0x01, 0x02, 0x80, 0x81, 0x82]), other]))]
        return [CanFrame(0x080 + other, payload[: rng.randint(0, 8)])]  # another node's EMCY

    def junk(self) -> list[CanFrame]:
        rng = self.rng
        r = rng.random()
        node = self.node_id
        can_id = rng.choice([0x000, 0x080, 0x600 + node, 0x200 + node, 0x700 + node, rng.randint(0, 0x7FF)])
        data = bytes(rng.randint(0, 255) for _ in range(rng.randint(0, 8)))
        if r < 0.4:
            return [CanFrame(can_id | (rng.randint(0, 0x3FFFF) << 11 if rng.random() < 0.5 else 0), data, extended=True)]
        if r < 0.7:
            return [CanFrame(0, b"", error=True)]
        return [CanFrame(can_id, b"", rtr=True, dlc=rng.randint(0, 15))]

    def soup(self) -> list[CanFrame]:
        rng = self.rng
        length = rng.randint(0, 8)
        return [
            CanFrame(
                rng.randint(0, 0x7FF),
                bytes(rng.randint(0, 255) for _ in range(length)),
                rtr=rng.random() < 0.05,
                extended=rng.random() < 0.05,
                error=rng.random() < 0.02,
            )
        ]

    def enable(self) -> list[CanFrame]:
        """A host's enable sequence in a random mode, so that the powered states are reached too."""
        rng = self.rng
        node = self.node_id
        mode = rng.choice([-3, -3, -2, -1, 1, 3, 6, 7, 0, 100])
        frames = [
            CanFrame(0x000, bytes([0x01, node])) if rng.random() < 0.5 else CanFrame(0x000, bytes([0x80, node])),
            sdo_request(node, initiate(0x2F, 0x6060, 0, (mode & 0xFF).to_bytes(1, "little"))),
        ]
        setpoint = {-3: (0x2030, 2), -2: (0x206B, 4), -1: (0x2062, 4), 1: (0x607A, 4), 3: (0x60FF, 4)}.get(mode)
        if setpoint is not None:
            index, size = setpoint
            value = rng.choice([0, 100, -100, 2000, -30000, 1 << 30, rng.randint(-(1 << 31), (1 << 31) - 1)])
            frames.append(sdo_request(node, initiate(0x23 | (4 - size) << 2, index, 0, encode_any(value, size))))
        for word in rng.choice([[0x06, 0x0F], [0x06, 0x07, 0x0F], [0x80, 0x06, 0x0F, 0x1F], [0x06, 0x0F, 0x02]]):
            frames.append(sdo_request(node, initiate(0x2B, 0x6040, 0, word.to_bytes(2, "little"))))
        return frames
