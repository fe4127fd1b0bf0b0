"""The loop's set values, rounded inline (``CyclicController._cycle``, step 4), against ``canopen_dict.units.a_to_ma``
through :func:`hil.host.controller.setpoints_ma`: nearest mA, ties away from zero, clipped to the limit; a current
that cannot be rounded raises ``a_to_ma``'s error.

Ideal gears of ratio 1 and a torque constant of 1 N m/A make the current the law's effort itself, so that the test
chooses the currents: ties among them (``k + 0.5`` mA exactly), both signs, zeros, values at and beyond the limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canopen_dict.units import a_to_ma
from hil.host.controller import CyclicController, setpoints_ma
from hil.host.trajectories import Reference, SetPoint
from plant.transmission import Coupling, GearTransmission

from .test_controller import _rig


@dataclass(frozen=True)
class _UnitMotor:
    torque_constant_nm_a: float = 1.0


class _ChosenLaw:
    """A torque law whose efforts the test sets."""

    period_s = 1e-3
    n_joints = 3
    space = "joint"
    output = "torque"

    def __init__(self) -> None:
        self.efforts = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        pass

    def update(self, t_s: float, q: np.ndarray, qd: np.ndarray, reference: Reference) -> np.ndarray:
        return np.array(self.efforts, dtype=float)


LIMITS = (2000, 150, 7)


@pytest.fixture(scope="module")
def loop():  # type: ignore[no-untyped-def]
    network, nodes, _ = _rig((1, 2, 3))
    law = _ChosenLaw()
    coupling = Coupling([GearTransmission(ratio=1.0, efficiency=1.0, name=f"j{i}") for i in range(3)])
    controller = CyclicController(
        network, nodes, law, SetPoint((0.0, 0.0, 0.0), space="joint"), coupling, period_us=1000, motors=_UnitMotor(),
        current_limits_ma=LIMITS, stop_on_fault=False,
    )  # fmt: skip
    controller.configure(enable_drives=False)  # the set values are all that is tested
    controller.start()
    yield controller, law
    network.disconnect()


def _check(controller: CyclicController, law: _ChosenLaw, efforts: list[float]) -> None:
    law.efforts = efforts
    sample = controller.step()
    assert sample.current_demand_a.tolist() == efforts  # the current is the effort (see the module docstring)
    want, clipped = setpoints_ma(sample.current_demand_a, np.array(LIMITS))
    assert sample.current_setpoint_ma.dtype == want.dtype and sample.current_setpoint_ma.tolist() == want.tolist()
    assert sample.clipped.tolist() == clipped.tolist()
    for ma, e, limit in zip(sample.current_setpoint_ma.tolist(), efforts, LIMITS):
        assert type(ma) is int and ma == max(-limit, min(limit, a_to_ma(e)))


TIES = [(k + 0.5) / 1000 for k in range(-9, 9)]  # k.5 mA: exactly, after the product by 1000


def test_ties_round_away_from_zero(loop) -> None:  # type: ignore[no-untyped-def]
    controller, law = loop
    assert all((t * 1000) % 1 == 0.5 for t in TIES)
    for first, second, third in zip(TIES, TIES[3:] + TIES[:3], TIES[5:] + TIES[:5]):
        _check(controller, law, [first, second, third])
    _check(controller, law, [0.0, -0.0, 0.0065])  # 6.5 mA: the third's limit 7
    _check(controller, law, [-0.0005, 0.0004999, -0.0075])  # -7.5 mA beyond -7: clipped


@settings(max_examples=300, deadline=None)
@given(efforts=st.lists(st.floats(-3.0, 3.0) | st.sampled_from(TIES), min_size=3, max_size=3))
def test_set_values_are_a_to_ma_clipped(loop, efforts: list[float]) -> None:  # type: ignore[no-untyped-def]
    controller, law = loop
    _check(controller, law, efforts)


def test_a_current_that_cannot_be_rounded_raises_a_to_mas_error(loop) -> None:  # type: ignore[no-untyped-def]
    controller, law = loop
    law.efforts = [0.0, float("nan"), 0.0]
    with pytest.raises(ValueError, match="cannot round nan to an integer"):
        controller._cycle()
    law.efforts = [float("inf"), 0.0, 0.0]
    with pytest.raises(ValueError, match="cannot round inf to an integer"):
        controller._cycle()
