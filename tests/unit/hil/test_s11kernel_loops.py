"""The compiled quiet loops run without numba's reference counting of arrays (``hil.cosim_kernels.loop_kernel``,
``_nrt=False``): the same bits as their Python functions, the arrays they are handed left as they were (no
reference taken or dropped), and a failing piece still raises as in Python."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from epos import EposDrive
from epos.drive import QUIET_FIELDS, QUIET_LAYOUT
from hil import cosim_kernels as ck
from hil.cosim import CoSimulation, seed003_coupling
from plant._jit import JIT_ENABLED
from plant.rehab_platform import make_plant

needs_jit = pytest.mark.skipif(not JIT_ENABLED, reason="the kernels are Python functions (EPOS_HIL_NO_JIT)")


def _arrays() -> tuple[object, ...]:
    """Seed 003's platform at its home configuration (a co-simulation's quiet plan: its kernel parameters, the
    joints' maps, the state) and three powered drives in current mode with small demands."""
    plant = make_plant()
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, seed003_coupling(), plant, q0=plant.home_configuration())
    cosim.quiet_ticks = True  # the plan also where the kernels are not compiled
    _, prm, cpl, maps, _, _, _ = cosim._make_quiet_plan()
    state = np.zeros(15)
    state[:6] = cosim._x
    state[6:9] = cosim._theta
    drv = np.zeros((3, QUIET_FIELDS))
    column = QUIET_LAYOUT.index
    for i in range(3):
        row = drv[i]
        row[column("demand_a")] = (0.5, -0.8, 1.2)[i]
        row[column("peak_a")], row[column("continuous_a")], row[column("i2t_decay")] = 25.0, 10.0, 0.9999
        row[column("kp")], row[column("ki_t")], row[column("supply_v")] = 0.644, 0.2236, 24.0
        row[column("k_e")], row[column("el_decay")], row[column("el_gain")] = 0.0301, 0.6954, 1.019
        row[column("el_mean_i")], row[column("el_mean_u")], row[column("k_t")] = 0.8385, 0.5402, 0.0302
        row[column("overcurrent_a")], row[column("average_coefficient")] = 50.0, 2.0**-5
        row[column("angle_rad")] = state[6 + i]
        row[column("current_mode")] = row[column("powered")] = 1.0
    return np.array(prm), np.array(cpl), np.array(maps), state, drv


def _run(loop: object, arrays: tuple[object, ...], ticks: int) -> tuple[int, bytes]:
    prm, cpl, maps, state, drv = (a.copy() for a in arrays)  # type: ignore[attr-defined]
    rec = np.zeros((ticks, ck.RECORD_WIDTH))
    ran = loop(prm, cpl, maps, state, drv, np.zeros_like(drv), rec, ticks, False, 1e-4, 1e-4)  # type: ignore[operator]
    return int(ran), state.tobytes() + drv.tobytes() + rec.tobytes()


@needs_jit
def test_the_loops_are_compiled_without_reference_counting() -> None:
    for loop in (ck.rehab_quiet_ticks, ck.delta_quiet_ticks):
        assert loop.targetoptions.get("_nrt") is False


def test_a_compiled_stretch_gives_the_bits_of_the_python_loop() -> None:
    arrays = _arrays()
    loop = ck.rehab_quiet_ticks
    compiled = _run(loop, arrays, 20)
    python = _run(getattr(loop, "py_func", loop), arrays, 20)
    assert compiled[0] == 20
    assert compiled == python


def test_the_arrays_handed_to_a_loop_keep_their_references() -> None:
    prm, cpl, maps, state, drv = _arrays()
    scratch, rec = np.zeros_like(drv), np.zeros((10, ck.RECORD_WIDTH))
    arrays = (prm, cpl, maps, state, drv, scratch, rec)
    before = [sys.getrefcount(a) for a in arrays]
    for _ in range(200):
        ck.rehab_quiet_ticks(prm, cpl, maps, state, drv, scratch, rec, 10, False, 1e-4, 1e-4)
    assert [sys.getrefcount(a) for a in arrays] == before


@needs_jit
def test_a_division_by_zero_in_a_compiled_loop_raises_as_in_python() -> None:
    # numba's "python" error model (plant._jit), without the runtime's reference counting too
    prm, cpl, maps, state, drv = _arrays()
    maps[2, 1] = 0.0  # a joint's map that divides by zero: the shafts' state after the first tick
    scratch, rec = np.zeros_like(drv), np.zeros((5, ck.RECORD_WIDTH))
    with pytest.raises(ZeroDivisionError):
        ck.rehab_quiet_ticks(prm, cpl, maps, state, drv, scratch, rec, 5, False, 1e-4, 1e-4)


@needs_jit
def test_a_numba_without_the_private_option_compiles_the_loop_as_any_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    from numba.core.options import DefaultOptions

    def loop(x: float) -> float:
        return x + 1.0

    assert ck.loop_kernel(loop).targetoptions.get("_nrt") is False
    monkeypatch.delattr(DefaultOptions, "_nrt")
    plain = ck.loop_kernel(loop)
    assert "_nrt" not in plain.targetoptions
    assert plain.py_func is loop
