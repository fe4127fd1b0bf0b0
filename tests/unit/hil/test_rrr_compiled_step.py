"""The RRR arm's compiled plant step (plant/rrr_kernels.py): generated from the traced recursion, the same bits.

Its kernel is written as a module file into a cache directory (numba caches by file) and must give the bits of
the float path (``midpoint_step_floats`` over ``CoSimulation._derivatives_floats``, i.e.
``RrrArm.mass_and_bias_floats``), compiled and in pure Python (``EPOS_HIL_NO_JIT=1``, in a subprocess); where
the directory cannot be written there is no kernel and the float path runs.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.cosim import CoSimulation, CoupledPlant
from plant import rrr_kernels
from plant.integrators import midpoint_step_floats
from plant.rrr_arm import RrrArm, RrrParameters, VoltageMotor
from plant.transmission import Coupling

from .cosim_doubles import VoltageSourceDrive, digest_without_jit

VOLTAGES = ((1, 0.4), (2, -0.3), (3, 0.2))
Q0 = (0.0, 0.6, -0.9)  # bench/lockstep_cosim.py's pose


def _coupling() -> Coupling:
    return Coupling([VoltageMotor().transmission(name=f"q{i + 1}") for i in range(3)])


def _cosim(arm: RrrArm | None = None) -> CoSimulation:
    drives = [VoltageSourceDrive(n, v) for n, v in VOLTAGES]
    return CoSimulation(drives, _coupling(), arm or RrrArm(RrrParameters.table_3()), q0=np.array(Q0))  # type: ignore[arg-type]


def _digest(ticks: int = 400, compiled: bool = True) -> str:
    """A short open-loop run of the arm (constant voltages) and one with a payload: the digest of the records."""
    digest = hashlib.sha256()
    for payload in (0.0, 0.3):
        cosim = _cosim(RrrArm(RrrParameters(payload_kg=payload)))
        if not compiled:
            cosim._kernel_step = None
        cosim.run_until(ticks * 100)
        history = cosim.history()
        for name in ("t_us", "q", "qd", "motor_torque_nm", "joint_torque"):
            digest.update(np.ascontiguousarray(getattr(history, name)).tobytes())
    return digest.hexdigest()


def test_the_cosimulation_of_the_arm_takes_the_compiled_step() -> None:
    assert _cosim()._kernel_step is not None
    assert CoupledPlant(RrrArm(), _coupling(), 1e-9).has_midpoint_kernel


_COSIM = _cosim()


@settings(max_examples=150, deadline=None)
@given(
    q=st.tuples(st.floats(-3.0, 3.0), st.floats(-2.0, 2.0), st.floats(-2.5, 2.5)),
    qd=st.tuples(*(st.floats(-20.0, 20.0) for _ in range(3))),
    u=st.tuples(*(st.floats(-0.02, 0.02) | st.just(0.0) for _ in range(3))),
    dt_s=st.sampled_from([1e-4, 2e-4, 1e-3]),
)
def test_the_kernel_step_gives_the_bits_of_the_float_path(
    q: tuple[float, float, float], qd: tuple[float, float, float], u: tuple[float, float, float], dt_s: float
) -> None:
    x = list(q) + list(qd)
    stepped = _COSIM.plant.kernel_midpoint_step(x, u, dt_s)
    assert stepped is not None
    x_new, tau = stepped
    reference = midpoint_step_floats(_COSIM._derivatives_floats, 0.0, x, list(u), dt_s)
    assert np.array(x_new).tobytes() == np.array(reference).tobytes()
    assert np.array(tau).tobytes() == np.array(_COSIM.coupling.joint_torques_floats(list(u), qd)).tobytes()


def test_a_cosimulation_gives_the_same_bits_compiled_in_pure_python_and_on_the_float_path() -> None:
    pure = digest_without_jit("tests.unit.hil.test_rrr_compiled_step")
    compiled = _digest()
    assert compiled == pure
    assert compiled == _digest(compiled=False)


def test_the_module_is_named_by_its_text_and_written_where_asked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    chain = RrrArm(RrrParameters(payload_kg=0.1)).chain
    other = RrrArm(RrrParameters(lengths_m=(0.080, 0.055, 0.090))).chain  # another arm: other constants folded into the code
    text, name = rrr_kernels.module_text(chain._mass_source, chain._rnea_source)
    assert name != rrr_kernels.module_text(other._mass_source, other._rnea_source)[1]
    assert rrr_kernels.module_text(chain._mass_source, chain._rnea_source) == (text, name)
    monkeypatch.setenv("EPOS_HIL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(rrr_kernels, "_loaded", {})
    step = rrr_kernels.midpoint_kernel(chain._mass_source, chain._rnea_source)
    assert step is not None
    assert (tmp_path / f"{name}.py").read_text() == text
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".tmp"] == []


def test_a_cache_directory_that_cannot_be_written_means_the_float_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("not a directory")
    monkeypatch.setenv("EPOS_HIL_CACHE_DIR", str(blocked / "kernels"))
    monkeypatch.setattr(rrr_kernels, "_loaded", {})
    arm = RrrArm(RrrParameters(payload_kg=0.2))
    assert arm.coupled_midpoint_kernel() is None
    cosim = _cosim(arm)
    assert cosim._kernel_step is None
    cosim.run_until(1000)  # runs on the float path
    assert cosim.history().t_us[-1] == 1000
