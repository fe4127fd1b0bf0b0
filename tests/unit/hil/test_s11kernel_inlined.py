"""The pieces of the compiled quiet loops (``hil.cosim_kernels``) are compiled into the loops (numba's
``inline="always"``), the current loop's ones from :mod:`hil.drive_kernels`' own Python functions: one definition
of the arithmetic, the same bits as the Python loop (``test_cosim_quiet_ticks`` runs both)."""

from __future__ import annotations

import numpy as np
import pytest

from hil import cosim_kernels, drive_kernels
from plant._jit import JIT_ENABLED

PIECES = ("drive_current_tick", "shaft_state", "drives_tick3", "held_torques3", "state6", "held_state", "commit3")
DRIVE_PIECES = ("loop_start", "power_off", "regulate", "i2t_update")


@pytest.mark.skipif(not JIT_ENABLED, reason="the kernels are Python functions (EPOS_HIL_NO_JIT)")
def test_the_loops_pieces_are_inlined_and_the_drive_kernels_own_functions() -> None:
    for name in PIECES + DRIVE_PIECES:
        piece = getattr(cosim_kernels, name)
        assert piece.targetoptions.get("inline") == "always", name
    for name in DRIVE_PIECES:
        assert getattr(cosim_kernels, name).py_func is getattr(drive_kernels, name).py_func, name
    # hil.drive_kernels' own (the free-shaft loop's) stay compiled on their own
    assert drive_kernels.regulate.targetoptions.get("inline", "never") == "never"


@pytest.mark.skipif(JIT_ENABLED, reason="the kernels are compiled")
def test_without_numba_the_pieces_are_the_python_functions() -> None:
    for name in DRIVE_PIECES:
        assert getattr(cosim_kernels, name) is getattr(drive_kernels, name)


def test_one_drive_tick_gives_the_bits_of_its_python_function() -> None:
    rng = np.random.default_rng(11)
    tick = cosim_kernels.drive_current_tick
    python = getattr(tick, "py_func", tick)
    for _ in range(50):
        row = rng.uniform(-2.0, 2.0, 30)
        row[1], row[2], row[3], row[6], row[13] = 25.0, 10.0, 0.999, 24.0, 50.0  # peak, continuous, decay, supply, trip
        row[21] = 1.0 if row[20] * row[20] >= 100.0 else 0.0  # the I2t limit's state as the mean square says
        row[29] = float(rng.integers(0, 2))
        a, b = np.zeros(30), np.zeros(30)
        assert tick(row, a) == python(row, b)
        assert a.tobytes() == b.tobytes()
