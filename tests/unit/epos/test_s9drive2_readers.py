"""The drive's fast readers give what their general form gives, bit for bit.

``EposDrive._to_int16_ma`` (0x6078, 0x6027, 0x2028: what a TxPDO samples at every SYNC) repeats ``a_to_ma``'s rounding
inline for currents that saturate nowhere near: held here to ``a_to_ma`` saturated to INT16 on ties both ways, values
next to them, both sides of the inline range's edges, large, infinite and NaN currents.
"""

from __future__ import annotations

import math
import random

import pytest

from canopen_dict.units import a_to_ma
from epos import EposDrive


def _reference(current_a: float) -> int:
    return max(-32768, min(32767, a_to_ma(current_a)))


def _currents() -> list[float]:
    values = [0.0, -0.0, 1e-300, -1e-300, 0.0005, -0.0005, 0.0015, -0.0015, 0.0025, -0.0025, 1.2345, -1.2345]
    values += [32.7675, -32.7685, 32.7665, -32.7675, 39.9999, -39.9999, 40.0, -40.0, 40.001, -40.001, 1e9, -1e9]
    for ma in range(-40_010, 40_010, 7):  # the ties k + 0.5 mA and the floats next to them
        tie = (ma + 0.5) / 1000.0
        values += [tie, math.nextafter(tie, math.inf), math.nextafter(tie, -math.inf)]
    rng = random.Random(7)
    values += [rng.uniform(-45.0, 45.0) for _ in range(20_000)]
    return values


def test_int16_ma_is_a_to_ma_saturated() -> None:
    for current_a in _currents():
        got = EposDrive._to_int16_ma(current_a)
        assert type(got) is int
        assert got == _reference(current_a), current_a


@pytest.mark.parametrize("current_a", [math.nan, math.inf, -math.inf])
def test_int16_ma_refuses_what_a_to_ma_refuses(current_a: float) -> None:
    with pytest.raises(ValueError):
        a_to_ma(current_a)
    with pytest.raises(ValueError):
        EposDrive._to_int16_ma(current_a)
