"""Runtime object store of one drive: typed values per (index, sub-index), checked access.

The store holds the values of the entries that :class:`canopen_dict.spec.DictionarySpec`
describes. Services plug into it the way CANopenNode's OD extensions do:

- a *reader* supplies the live value of an entry (actual position, statusword...) whenever
  the entry is read, by SDO or by a TPDO;
- a *validator* may refuse a write with an :class:`SdoAbortError` (state-dependent refusals,
  bad PDO mappings) before the value is stored;
- a *listener* is told after a value was stored (re-arm a timer, latch a controlword).

Two doors lead in: :meth:`sdo_read` / :meth:`sdo_write` check access, length and range and
raise :class:`SdoAbortError` with the CiA 301 abort code; :meth:`get` / :meth:`set` are the
drive's own unchecked access.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from functools import partial
from operator import itemgetter

from canopen_dict.spec import BYTE_TYPES, DataType, DictionarySpec, EntrySpec, Value

from .cia301.sdo_abort import SdoAbort, SdoAbortError

Reader = Callable[[], Value]
Validator = Callable[[int, Value], None]
Listener = Callable[[int, Value], None]


def encode_value(entry: EntrySpec, value: Value) -> bytes:
    """Little-endian wire bytes of ``value`` for ``entry``'s data type."""
    if entry.data_type in BYTE_TYPES:
        assert isinstance(value, bytes)
        return value
    assert isinstance(value, int)
    size = entry.size
    assert size is not None
    return value.to_bytes(size, "little", signed=entry.signed)


def decode_value(entry: EntrySpec, data: bytes) -> Value:
    """Value of ``entry``'s type from exactly-sized little-endian ``data``."""
    if entry.data_type in BYTE_TYPES:
        return bytes(data)
    return int.from_bytes(data, "little", signed=entry.signed)


class ObjectStore:
    """The values of one drive's object dictionary.

    Parameters
    ----------
    spec : DictionarySpec
        Description of every entry; the store starts with each entry at its default.
    """

    def __init__(self, spec: DictionarySpec) -> None:
        self.spec = spec
        self._values: dict[tuple[int, int], Value] = {}
        self._readers: dict[tuple[int, int], Reader] = {}
        self._validators: dict[int, list[Validator]] = {}
        self._listeners: dict[int, list[Listener]] = {}
        #: Counts every change of a stored value (checked or unchecked write, load, reset to defaults), so that
        #: a user may cache what it derives from stored values and recompute only when this has moved.
        self.revision = 0
        #: Counts :meth:`add_reader` calls: a function from :meth:`value_getter` holds until this moves.
        self.readers_revision = 0
        #: Counts the changes of the entries given to :meth:`watch` (and every load or reset to defaults): a user
        #: that caches what it derives from those entries alone recomputes only when this has moved, while
        #: ``revision`` moves with every write (a cyclic host's RxPDO writes, say, to other entries).
        self.watched_revision = 0
        self._watched: set[tuple[int, int]] = set()
        self._writer_keys: set[tuple[int, int]] = set()  # the entries a checked_writer or pdo_fields_writer writes
        self._limits: dict[tuple[int, int], tuple[int, int]] = {}  # (min, max) of the entries written or given a writer
        self.reset_to_defaults()

    # -- plumbing ---------------------------------------------------------------------------

    def add_reader(self, index: int, subindex: int, reader: Reader) -> None:
        """Make ``reader()`` the source of the entry's value on every read."""
        self.spec.entry(index, subindex)  # KeyError for a typo, at construction time
        self._readers[(index, subindex)] = reader
        self.readers_revision += 1

    def add_validator(self, index: int, validator: Validator) -> None:
        """Call ``validator(subindex, value)`` before a checked write to ``index`` is stored."""
        self._validators.setdefault(index, []).append(validator)

    def add_listener(self, index: int, listener: Listener) -> None:
        """Call ``listener(subindex, value)`` after a write to ``index`` was stored."""
        self._listeners.setdefault(index, []).append(listener)

    def watch(self, keys: Iterable[tuple[int, int]]) -> None:
        """Count the changes of the entries ``keys`` in ``watched_revision`` (as ``revision`` counts all).

        Call it before any :meth:`checked_writer` or :meth:`pdo_fields_writer` for one of them is made (those decide
        once whether they write a watched entry): :class:`RuntimeError` otherwise.
        """
        keys = list(keys)
        for index, subindex in keys:
            self.spec.entry(index, subindex)  # KeyError for a typo, at construction time
        late = self._writer_keys.intersection(keys)
        if late:
            raise RuntimeError(f"watch: writers already made for {sorted(late)}")
        self._watched.update(keys)
        self.watched_revision += 1

    def has_reader(self, index: int, subindex: int) -> bool:
        """Whether the entry's value comes from a reader (a live value) rather than the store."""
        return (index, subindex) in self._readers

    def has_validators(self, index: int) -> bool:
        """Whether a checked write to ``index`` may be refused by a validator."""
        return bool(self._validators.get(index))

    def entry(self, index: int, subindex: int = 0) -> EntrySpec:
        """The entry spec, or :class:`SdoAbortError` 0x06020000 / 0x06090011 if absent."""
        obj = self.spec.objects.get(index)
        if obj is None:
            raise SdoAbortError(SdoAbort.NO_OBJECT, f"0x{index:04X}")
        entry = obj.entries.get(subindex)
        if entry is None:
            raise SdoAbortError(SdoAbort.NO_SUBINDEX, f"0x{index:04X}:{subindex:02X}")
        return entry

    # -- unchecked access (the drive's own) -------------------------------------------------

    def get(self, index: int, subindex: int = 0) -> Value:
        """Current value, from the reader if one is installed."""
        key = (index, subindex)
        reader = self._readers.get(key)
        if reader is not None:
            return reader()
        return self._values[key]

    def value_getter(self, index: int, subindex: int = 0) -> Callable[[], Value]:
        """A function of no arguments that returns what ``get(index, subindex)`` returns at the time of the call.

        It holds until the next :meth:`add_reader` (``readers_revision`` moves): a caller that keeps it checks that.
        """
        key = (index, subindex)
        reader = self._readers.get(key)
        if reader is not None:
            return reader
        if key not in self._values:
            raise KeyError(key)
        return partial(self._values.__getitem__, key)

    def set(self, index: int, subindex: int, value: Value) -> None:
        """Store a value without checks or listeners (the drive updating its own objects)."""
        assert (index, subindex) in self._values, f"0x{index:04X}:{subindex:02X} not in dictionary"
        key = (index, subindex)
        self._values[key] = value
        self.revision += 1
        if key in self._watched:
            self.watched_revision += 1

    def stored(self, index: int, subindex: int = 0) -> Value:
        """The stored value, ignoring any reader."""
        return self._values[(index, subindex)]

    def stored_getter(self, index: int, subindex: int = 0) -> Callable[[], Value]:
        """A function of no arguments that returns what ``stored(index, subindex)`` returns at the time of the call."""
        self.spec.entry(index, subindex)  # KeyError for a typo, at construction time
        return partial(self._values.__getitem__, (index, subindex))

    def stored_reader(self, keys: Sequence[tuple[int, int]]) -> Callable[[], tuple[Value, ...]]:
        """A function that returns the stored values of ``keys`` (at least two), as :meth:`stored` reads them.

        For a caller that re-reads the same entries often: one call instead of one per entry.
        """
        if len(keys) < 2:
            raise ValueError("stored_reader needs at least two keys")
        for index, subindex in keys:
            self.spec.entry(index, subindex)  # KeyError for a typo, at construction time
        return partial(itemgetter(*keys), self._values)

    # -- checked access (SDO and PDO) -------------------------------------------------------

    def sdo_read(self, index: int, subindex: int) -> bytes:
        """Wire bytes of an entry for an SDO upload; raises :class:`SdoAbortError`."""
        entry = self.entry(index, subindex)
        if not entry.access.readable:
            raise SdoAbortError(SdoAbort.WRITE_ONLY)
        return encode_value(entry, self.get(index, subindex))

    def sdo_write(self, index: int, subindex: int, data: bytes) -> None:
        """Apply an SDO download; raises :class:`SdoAbortError` and then changes nothing."""
        entry = self.entry(index, subindex)
        if not entry.access.writable:
            raise SdoAbortError(SdoAbort.READ_ONLY)
        size = entry.size
        if size is not None:
            if len(data) > size:
                raise SdoAbortError(SdoAbort.LENGTH_TOO_HIGH)
            if len(data) < size:
                raise SdoAbortError(SdoAbort.LENGTH_TOO_LOW)
        value = decode_value(entry, data)
        self.write_checked(entry, value)

    def write_checked(self, entry: EntrySpec, value: Value) -> None:
        """Range-check, validate, store and notify; raises :class:`SdoAbortError`."""
        index = entry.index
        subindex = entry.subindex
        key = (index, subindex)
        if isinstance(value, int):
            limits = self._limits.get(key)
            if limits is None:  # EntrySpec computes its limits on every access: keep them
                limits = self._limits[key] = (entry.min_value, entry.max_value)
            low, high = limits
            if value > high:
                raise SdoAbortError(SdoAbort.VALUE_TOO_HIGH)
            if value < low:
                raise SdoAbortError(SdoAbort.VALUE_TOO_LOW)
        validators = self._validators.get(index)
        if validators:
            for validator in validators:
                validator(subindex, value)
        self._values[key] = value
        self.revision += 1
        if key in self._watched:
            self.watched_revision += 1
        listeners = self._listeners.get(index)
        if listeners:
            for listener in listeners:
                listener(subindex, value)

    def checked_writer(self, entry: EntrySpec) -> Callable[[Value], None]:
        """A function of one value that does what ``write_checked(entry, value)`` does, raising what it raises.

        For a caller that writes the same entry often (the fields of an RxPDO): what ``write_checked`` derives from
        the entry (its key, its limits) is derived once; validators and listeners are looked up at each call, as
        there.
        """
        index = entry.index
        subindex = entry.subindex
        key = (index, subindex)
        limits = self._limits.get(key)
        if limits is None:
            limits = self._limits[key] = (entry.min_value, entry.max_value)
        low, high = limits
        values = self._values
        validators_of = self._validators.get
        listeners_of = self._listeners.get
        self._writer_keys.add(key)
        watched = key in self._watched

        def write(value: Value) -> None:
            if isinstance(value, int):
                if value > high:
                    raise SdoAbortError(SdoAbort.VALUE_TOO_HIGH)
                if value < low:
                    raise SdoAbortError(SdoAbort.VALUE_TOO_LOW)
            validators = validators_of(index)
            if validators:
                for validator in validators:
                    validator(subindex, value)
            values[key] = value
            self.revision += 1
            if watched:
                self.watched_revision += 1
            listeners = listeners_of(index)
            if listeners:
                for listener in listeners:
                    listener(subindex, value)

        return write

    def pdo_fields_writer(self, entries: Sequence[EntrySpec]) -> Callable[[Sequence[int]], None]:
        """A function of the integer values of ``entries`` (one each, in order: what a struct unpacks from an RxPDO's
        payload) that does what ``pdo_write`` does with each field in turn: ``write_checked(entry, value)``, a field
        refused with :class:`SdoAbortError` (out of its limits, by a validator, or by a listener after it was stored)
        dropped and the next one written; another exception propagates, as there.

        For the PDO service, which applies the same RxPDO at every SYNC: what ``write_checked`` derives from each
        entry (its key, its limits) is derived once, and the fields are written inline, without a call each (two
        fields, the usual RxPDO, without a loop either); validators and listeners are looked up at each call, as
        there. The values must be ``int`` (a struct's unpacking), whose limits ``write_checked`` checks.
        """
        fields = []
        for entry in entries:
            key = (entry.index, entry.subindex)
            limits = self._limits.get(key)
            if limits is None:
                limits = self._limits[key] = (entry.min_value, entry.max_value)
            self._writer_keys.add(key)
            fields.append((entry.index, entry.subindex, key, *limits, key in self._watched))
        values = self._values
        validators_of = self._validators.get
        listeners_of = self._listeners.get
        store = self

        def write_fields(field_values: Sequence[int]) -> None:
            for (index, subindex, key, low, high, watched), value in zip(fields, field_values):
                if low <= value <= high:
                    try:
                        validators = validators_of(index)
                        if validators:
                            for validator in validators:
                                validator(subindex, value)
                        values[key] = value
                        store.revision += 1
                        if watched:
                            store.watched_revision += 1
                        listeners = listeners_of(index)
                        if listeners:
                            for listener in listeners:
                                listener(subindex, value)
                    except SdoAbortError:
                        pass

        if len(fields) != 2:
            return write_fields
        (index_a, sub_a, key_a, low_a, high_a, watched_a), (index_b, sub_b, key_b, low_b, high_b, watched_b) = fields

        def write_two(field_values: Sequence[int]) -> None:
            a, b = field_values
            if low_a <= a <= high_a:
                try:
                    validators = validators_of(index_a)
                    if validators:
                        for validator in validators:
                            validator(sub_a, a)
                    values[key_a] = a
                    store.revision += 1
                    if watched_a:
                        store.watched_revision += 1
                    listeners = listeners_of(index_a)
                    if listeners:
                        for listener in listeners:
                            listener(sub_a, a)
                except SdoAbortError:
                    pass
            if low_b <= b <= high_b:
                try:
                    validators = validators_of(index_b)
                    if validators:
                        for validator in validators:
                            validator(sub_b, b)
                    values[key_b] = b
                    store.revision += 1
                    if watched_b:
                        store.watched_revision += 1
                    listeners = listeners_of(index_b)
                    if listeners:
                        for listener in listeners:
                            listener(sub_b, b)
                except SdoAbortError:
                    pass

        return write_two

    def pdo_write(self, entry: EntrySpec, data: bytes) -> bool:
        """Apply one field of a received PDO; returns ``False`` if it was refused.

        An RxPDO carries no answer channel, so a refused field is dropped and the caller
        decides whether to signal it.
        """
        try:
            self.write_checked(entry, decode_value(entry, data))
        except SdoAbortError:
            return False
        return True

    # -- whole-dictionary operations --------------------------------------------------------

    def reset_to_defaults(self, indices: Iterable[int] | None = None) -> None:
        """Set entries (all, or those of ``indices``) back to their EDS defaults."""
        wanted = None if indices is None else set(indices)
        for entry in self.spec.entries():
            if wanted is None or entry.index in wanted:
                self._values[(entry.index, entry.subindex)] = entry.default
        self.revision += 1
        self.watched_revision += 1

    def snapshot(self, indices: Iterable[int]) -> dict[tuple[int, int], Value]:
        """Stored values of the given objects (for store parameters)."""
        wanted = set(indices)
        return {key: value for key, value in self._values.items() if key[0] in wanted}

    def load(self, values: Mapping[tuple[int, int], Value]) -> None:
        """Restore stored values; unknown keys and values outside the entry's range are skipped."""
        for (index, subindex), value in values.items():
            if not self.spec.has(index, subindex):
                continue
            entry = self.spec.entry(index, subindex)
            if isinstance(value, int) != entry.is_integer:
                continue
            if isinstance(value, int) and not entry.min_value <= value <= entry.max_value:
                continue
            self._values[(index, subindex)] = value
        self.revision += 1
        self.watched_revision += 1

    def data_type(self, index: int, subindex: int = 0) -> DataType:
        return self.spec.entry(index, subindex).data_type
