"""hil.host.control_laws: the task-space laws' gains as the float path takes them (once per assignment).

``kp``, ``kv`` (and ``ki`` of the computed torque) are read-only arrays (``_ReadOnlyArray``): a new value
assigned between updates must be the one the next update uses, and changing one in place is refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil.cosim import CoupledPlant, seed003_coupling
from hil.host import control_laws as cl
from hil.host.trajectories import Reference
from plant.rehab_platform import RehabPlatform

PLATFORM = RehabPlatform()
COUPLED = CoupledPlant(PLATFORM, seed003_coupling(), 1e-6)
Q = PLATFORM.inverse_kinematics(np.array([0.08, 0.12, 0.55]))
QD = np.array([0.3, -0.2, 0.05])
REFERENCE = Reference(np.array([0.1, 0.1, 0.552]), np.array([0.01, -0.02, 0.0]), np.array([0.5, 0.0, -0.1]))


def _laws():  # type: ignore[no-untyped-def]
    return [cl.ComputedTorqueIntegral(COUPLED, cl.SEED003_EQ98), cl.ImpedanceControl(COUPLED, cl.SEED003_IMPEDANCE)]


# Each law's gains: the computed torque's kp, kv, ki (0), the impedance control's kp, kv (1; it has no ki).
@pytest.mark.parametrize(("which", "name"), [(0, "kp"), (0, "kv"), (0, "ki"), (1, "kp"), (1, "kv")])
def test_gains_assigned_between_updates_are_used_by_the_next(which: int, name: str) -> None:
    law = _laws()[which]
    assert law.fast
    for _ in range(2):
        law.update(0.0, Q, QD, REFERENCE)
    scaled = np.array(getattr(law, name)) * np.array([1.5, 0.5, 2.0])
    setattr(law, name, scaled)
    twin, old = _laws()[which], _laws()[which]  # laws built with the new gain and with the old, in law's state
    setattr(twin, name, scaled)
    if which == 0:
        twin.integral, old.integral = law.integral.copy(), law.integral.copy()
    got = law.update(0.0, Q, QD, REFERENCE)
    assert got.tobytes() == twin.update(0.0, Q, QD, REFERENCE).tobytes()
    assert got.tobytes() != old.update(0.0, Q, QD, REFERENCE).tobytes()  # the old gain would not have given it


@pytest.mark.parametrize("name", ["kp", "kv", "ki"])
def test_gains_cannot_be_changed_in_place(name: str) -> None:
    law = cl.ComputedTorqueIntegral(COUPLED, cl.SEED003_EQ98)
    given = np.array([1.0, 2.0, 3.0])
    setattr(law, name, given)
    given[0] = 9.0  # the law keeps a copy
    assert getattr(law, name).tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="read-only"):
        getattr(law, name)[0] = 5.0
