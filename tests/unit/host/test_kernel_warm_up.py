"""The host model's compiled terms are loaded when the law and its model are built, not in the first cycle.

numba loads a cached kernel at its first call (5-10 ms on the development machine): in a real-time host's first
cycle that would be several missed SYNC slots. ``hil.cosim.CoupledPlant`` calls its plant's terms kernel once when
it is built, and a task-space law's float path calls the plant's one-pass terms once at the plant's home.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hil.cosim import CoupledPlant, seed003_coupling
from hil.host.control_laws import SEED003_EQ98, ComputedTorqueIntegral
from plant.delta_robot import DeltaRobot
from plant.rehab_platform import RehabPlatform
from plant.transmission import Coupling, GearTransmission


def test_a_coupled_plant_calls_its_terms_kernel_once_when_built(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[float, ...]] = []
    offer = DeltaRobot.mass_and_bias_kernel

    def recording_offer(self: DeltaRobot) -> Any:
        offered = offer(self)
        assert offered is not None
        fn, params = offered

        def recording(p: Any, *state: float) -> Any:
            calls.append(state)
            return fn(p, *state)

        return recording, params

    monkeypatch.setattr(DeltaRobot, "mass_and_bias_kernel", recording_offer)
    coupling = Coupling([GearTransmission(230.0, 0.68, name=f"q{i + 1}") for i in range(3)])
    model = CoupledPlant(DeltaRobot(), coupling, 1e-5)
    assert calls == [(0.0,) * 6]  # at construction, a finite state
    tau = model.inverse_dynamics_floats([0.1, 0.2, 0.3], [0.0, 0.0, 0.0], np.zeros(3))
    assert len(calls) == 2 and np.all(np.isfinite(tau))  # the law's calls go through the same kernel


def test_a_task_space_law_evaluates_the_one_pass_terms_at_home_when_built(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[list[float], list[float]]] = []
    inner = RehabPlatform.task_terms_floats

    def recording(self: RehabPlatform, q: Any, qd: Any) -> Any:
        seen.append((np.asarray(q).tolist(), np.asarray(qd).tolist()))
        return inner(self, q, qd)

    monkeypatch.setattr(RehabPlatform, "task_terms_floats", recording)
    plant = RehabPlatform()
    model = CoupledPlant(plant, seed003_coupling(), 1.2e-5)
    law = ComputedTorqueIntegral(model, SEED003_EQ98, period_s=1e-3)
    assert law.fast
    assert seen == [(plant.home_configuration().tolist(), [0.0, 0.0, 0.0])]
    assert law.last is None  # nothing of the law's own state came from it


def test_a_computed_torque_law_calls_its_array_kernel_at_home_when_built(monkeypatch: pytest.MonkeyPatch) -> None:
    # (test_s10host: the law's update_floats runs RehabPlatform.task_law_runner, compiled rehab_task_law_into)
    seen: list[tuple[float, ...]] = []
    inner = RehabPlatform.task_law_runner

    def recording(self: RehabPlatform, *bound: Any) -> Any:
        run = inner(self, *bound)

        def recorded(*state: Any) -> Any:
            seen.append(state[:6])
            return run(*state)

        return recorded

    monkeypatch.setattr(RehabPlatform, "task_law_runner", recording)
    plant = RehabPlatform()
    law = ComputedTorqueIntegral(CoupledPlant(plant, seed003_coupling(), 1.2e-5), SEED003_EQ98, period_s=1e-3)
    assert seen == [(*plant.home_configuration().tolist(), 0.0, 0.0, 0.0)]
    assert law.last is None
