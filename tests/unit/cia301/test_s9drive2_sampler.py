"""A TPDO's sampler (``epos.cia301.pdo._sampler``) gives what ``int.to_bytes`` gives, for every number of getters.

The samplers of one and two getters with a struct pack in the function itself; the others go through the shared
packer. Checked for one to five getters, with a struct and without one (a layout of no struct code), on values in
range, at the ends of their ranges, and out of range (where ``int.to_bytes`` raises, the samplers raise the same),
and that each call reads the getters afresh.
"""

from __future__ import annotations

import itertools
import random
import struct

import pytest

from epos.cia301.pdo import _sampler, _struct_for, _TxCodec

_LAYOUTS = [(1, False), (1, True), (2, False), (2, True), (4, False), (4, True)]


def _reference(values: list[int], formats: tuple[tuple[int, bool], ...]) -> bytes:
    return b"".join(value.to_bytes(size, "little", signed=signed) for value, (size, signed) in zip(values, formats))


def _codec(formats: tuple[tuple[int, bool], ...], with_struct: bool) -> _TxCodec:
    keys = tuple((0x6000 + i, 0) for i in range(len(formats)))
    packer = _struct_for(formats)
    assert packer is not None
    return _TxCodec(keys, formats, packer.pack if with_struct else None)


def _values(rng: random.Random, size: int, signed: bool) -> list[int]:
    low, high = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)
    return [low, high, 0, rng.randint(low, high), low - 1, high + 1]


@pytest.mark.parametrize("with_struct", [True, False])
@pytest.mark.parametrize("count", [1, 2, 3, 4, 5])
def test_samplers_give_the_bytes_of_int_to_bytes(count: int, with_struct: bool) -> None:
    rng = random.Random(count)
    for formats in itertools.islice(itertools.product(_LAYOUTS, repeat=count), 0, None, 7 if count > 2 else 1):
        codec = _codec(tuple(formats), with_struct)
        current: list[int] = [0] * count
        getters = [lambda i=i: current[i] for i in range(count)]
        sample = _sampler(codec, getters)
        choices = [_values(rng, size, signed) for size, signed in formats]
        for _ in range(12):
            current[:] = [rng.choice(options) for options in choices]
            try:
                expected: bytes | type[BaseException] = _reference(current, codec.formats)
            except OverflowError:
                expected = OverflowError
            if expected is OverflowError:
                with pytest.raises(OverflowError):
                    sample()
            else:
                assert sample() == expected


def test_a_value_of_no_integer_type_goes_through_to_bytes() -> None:
    formats = ((2, False),)
    codec = _codec(formats, True)
    sample = _sampler(codec, [lambda: 1.5])
    with pytest.raises(AttributeError):
        sample()
    with pytest.raises(struct.error):
        struct.pack("<H", 1.5)
