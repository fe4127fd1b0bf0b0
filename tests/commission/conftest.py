"""The "real" machine of the commissioning tests: emulated EPOS2s (free shafts) in lockstep, reached only through
python canopen, as real drives would be. A test may give the drives a motor that differs from the catalogue one
(the hidden truth the twin check must find)."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import pytest

from epos import EposDrive
from epos.drive import DriveConfig
from epos.motor.dc_motor import MotorParameters
from hil.host.lockstep import LockstepNetwork
from hil.host.safety import MotionLimits
from hil.host.session import add_epos2_nodes
from hil.scheduler import Scheduler

#: Limits of the guided tests: above the 1 A step and the 3000 rpm velocity step they use.
LIMITS = MotionLimits(current_ma=3000.0, speed_rpm=4000.0)
CATALOGUE = MotorParameters.maxon_148867()


@dataclasses.dataclass
class Machine:
    drives: dict[int, EposDrive]
    network: LockstepNetwork


def make_machine(node_ids: tuple[int, ...] = (1,), motor: MotorParameters | None = None) -> Machine:
    config = DriveConfig(motor=motor or CATALOGUE)
    drives = {n: EposDrive(n, config) for n in node_ids}
    network = LockstepNetwork(Scheduler(list(drives.values())))
    network.run_for(100)  # power-on: the boot-up frames
    add_epos2_nodes(network, node_ids)
    return Machine(drives, network)


@pytest.fixture
def machine() -> Iterator[Machine]:
    m = make_machine((1,))
    yield m
    m.network.disconnect()
