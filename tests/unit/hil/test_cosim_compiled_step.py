"""The co-simulation's compiled plant step (hil/cosim.py with plant/kernels.py): where it runs, and the same bits.

Whole midpoint steps of the coupled rehabilitation platform and Delta robot run in one kernel call; they must
give the bits of the float path they replace (``midpoint_step_floats`` over ``CoSimulation._derivatives_floats``), compiled
(numba) and in pure Python (``EPOS_HIL_NO_JIT=1``, run in a subprocess), and fail with the float path's error.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from epos import MotorParameters
from hil.cosim import CoSimulation, CoSimulationError, CoupledPlant, seed003_coupling
from plant.base import SingularityError, WorkspaceError
from plant.delta_robot import DeltaParameters, DeltaRobot
from plant.integrators import midpoint_step_floats
from plant.rehab_platform import RehabPlatform, make_plant
from plant.rrr_arm import RrrArm
from plant.transmission import Coupling, GearTransmission

from .cosim_doubles import Flywheel, VoltageSourceDrive, digest_without_jit

PARAMS = MotorParameters.maxon_148867()
VOLTAGES = ((1, 2.0), (2, -1.5), (3, 1.0))


def _delta() -> DeltaRobot:
    return DeltaRobot(dataclasses.replace(DeltaParameters.table_iv(), i_m_kg_m2=0.0))


def _delta_coupling() -> Coupling:
    return Coupling([GearTransmission(230.0, 0.68, name=f"q{i + 1}") for i in range(3)])  # bench/lockstep_cosim.py


def _cosim(system: str = "rehab", **kwargs: object) -> CoSimulation:
    drives = [VoltageSourceDrive(n, v) for n, v in VOLTAGES]
    if system == "delta":
        plant = _delta()
        kwargs.setdefault("q0", plant.inverse_kinematics(np.array([0.0, 0.0, -1.65])))
        return CoSimulation(drives, _delta_coupling(), plant, **kwargs)  # type: ignore[arg-type]
    return CoSimulation(drives, seed003_coupling(), make_plant(), **kwargs)  # type: ignore[arg-type]


def _digest(ticks: int = 500, compiled: bool = True) -> str:
    """Short open-loop runs of the platform and the Delta (constant voltages): the digest of everything recorded."""
    digest = hashlib.sha256()
    for system in ("rehab", "delta"):
        cosim = _cosim(system)
        if not compiled:
            cosim._kernel_step = None  # the float path, for comparison
        cosim.run_until(ticks * 100)
        history = cosim.history()
        for name in ("t_us", "q", "qd", "motor_torque_nm", "joint_torque"):
            digest.update(np.ascontiguousarray(getattr(history, name)).tobytes())
    return digest.hexdigest()


# -- where the compiled step runs ------------------------------------------------------------------------------


def test_the_compiled_step_runs_for_the_platform_and_the_delta_with_the_midpoint_rule_only() -> None:
    assert _cosim()._kernel_step is not None and _cosim("delta")._kernel_step is not None
    assert _cosim(integrator="rk4")._kernel_step is None
    assert _cosim(integrator="semi-implicit-euler")._kernel_step is None
    # the RRR arm's kernel is generated (tests/unit/hil/test_rrr_compiled_step.py); a subclass with its own terms,
    # or a transmission without a float map, has none
    three_gears = Coupling([GearTransmission(10.0, name=f"q{i}") for i in range(3)])
    assert CoupledPlant(RrrArm(), three_gears, 1e-5).has_midpoint_kernel

    class Payload(RrrArm):
        def mass_and_bias_floats(self, q, qd):  # type: ignore[no-untyped-def]
            return super().mass_and_bias_floats(q, qd)

    assert not CoupledPlant(Payload(), three_gears, 1e-5).has_midpoint_kernel

    class Belt(GearTransmission):  # not one of the built-in types: the coupling has no float map for it
        pass

    other = Coupling([GearTransmission(43.0, name="a"), Belt(43.0, name="b"), GearTransmission(43.0, name="c")])
    assert not CoupledPlant(make_plant(), other, 1e-5).has_midpoint_kernel
    assert not CoupledPlant(Flywheel(1.0), Coupling([GearTransmission(10.0, name="wheel")]), 0.0).has_midpoint_kernel

    class Heavier(RehabPlatform):  # its own terms: the kernel would not see them
        def mass_and_bias_floats(self, q, qd):  # type: ignore[no-untyped-def]
            mass, bias = super().mass_and_bias_floats(q, qd)
            return tuple(tuple(2.0 * v for v in row) for row in mass), bias

    assert not CoupledPlant(Heavier(), seed003_coupling(), 1e-5).has_midpoint_kernel
    with pytest.raises(RuntimeError, match="offers no midpoint kernel"):
        wheel = CoupledPlant(Flywheel(1.0), Coupling([GearTransmission(10.0, name="wheel")]), 0.0)
        wheel.kernel_midpoint_step([0.0, 0.0], [0.0], 1e-4)


def test_an_external_force_takes_the_float_path() -> None:
    calls = []
    cosim = _cosim(external_force=lambda t, x: np.zeros(3))
    kernel = cosim._kernel_step
    assert kernel is not None

    def counting(*args: object) -> object:
        calls.append(args)
        return kernel(*args)  # type: ignore[arg-type]

    cosim._kernel_step = counting
    cosim.run_until(500)
    assert calls == []
    cosim.external_force = None
    cosim.run_until(1000)
    assert len(calls) == 5


# -- the same bits ---------------------------------------------------------------------------------------------

_COSIMS = {"rehab": _cosim("rehab"), "delta": _cosim("delta")}
_BOXES = {
    "rehab": _COSIMS["rehab"].plant.base_plant.params.workspace_box_m,  # type: ignore[attr-defined]
    "delta": ((-0.4, 0.4), (-0.4, 0.4), (-1.9, -1.3)),
}


@pytest.mark.parametrize("system", ["rehab", "delta"])
def test_the_kernel_step_gives_the_bits_of_the_float_path(system: str) -> None:
    cosim = _COSIMS[system]

    @settings(max_examples=150, deadline=None)
    @given(
        pose=st.tuples(*(st.floats(lo, hi) for lo, hi in _BOXES[system])),
        qd=st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0), st.floats(-0.6, 0.6)),
        u=st.tuples(*(st.floats(-0.3, 0.3) | st.just(0.0) for _ in range(3))),
        dt_s=st.sampled_from([1e-4, 2e-4, 1e-3]),
    )
    def check(
        pose: tuple[float, float, float], qd: tuple[float, float, float], u: tuple[float, float, float], dt_s: float
    ) -> None:
        try:
            q = cosim.plant.base_plant.inverse_kinematics(np.array(pose)).tolist()
        except (WorkspaceError, SingularityError):
            assume(False)
        x = q + list(qd)
        stepped = cosim.plant.kernel_midpoint_step(x, u, dt_s)
        assert stepped is not None
        x_new, tau = stepped
        reference = midpoint_step_floats(cosim._derivatives_floats, 0.0, x, list(u), dt_s)
        assert np.array(x_new).tobytes() == np.array(reference).tobytes()
        assert np.array(tau).tobytes() == np.array(cosim.coupling.joint_torques_floats(list(u), qd)).tobytes()

    check()


def test_a_cosimulation_gives_the_same_bits_compiled_in_pure_python_and_on_the_float_path() -> None:
    pure = digest_without_jit("tests.unit.hil.test_cosim_compiled_step")
    compiled = _digest()
    assert compiled == pure
    assert compiled == _digest(compiled=False)


# -- errors ----------------------------------------------------------------------------------------------------


def _failure(compiled: bool) -> str:
    q0 = make_plant().home_configuration()
    cosim = _cosim(q0=q0, qd0=[0.0, 0.0, 2e4])  # x* passes l_2 at the first step's midpoint
    if not compiled:
        cosim._kernel_step = None
    with pytest.raises(CoSimulationError) as info:
        cosim.run_until(100)
    assert isinstance(info.value.__cause__, WorkspaceError)
    np.testing.assert_array_equal(cosim.state, np.concatenate([q0, [0.0, 0.0, 2e4]]))  # left at the last good step
    return str(info.value)


def test_leaving_the_workspace_raises_the_float_paths_error() -> None:
    message = _failure(compiled=True)
    assert message == _failure(compiled=False)
    assert "plant step 0 -> 100 us" in message and "|x*| = 1 m must be < l_2 = 0.7 m (eq. 10)" in message
