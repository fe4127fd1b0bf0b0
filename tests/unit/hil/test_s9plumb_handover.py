"""The state a quiet stretch leaves in the compiled loop's arrays, handed back to the co-simulation when needed.

``CoSimulation.run_quiet_ticks`` leaves the plant's and the shafts' state in its arrays after a stretch (the next
stretch starts from them without a conversion) and ``_take_state`` moves it back into the lists when something
else reads or writes them: a tick run the ordinary way, ``clamp``, the state properties. Checked here against the
same run ticked one by one: three enabled drives in current mode moving seed 003's platform, stopped at times in
and out of whole milliseconds, every state property read in between (or not), the mechanism clamped and released.
"""

from __future__ import annotations

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive
from hil.cosim import CoSimulation, seed003_coupling
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from plant._jit import JIT_ENABLED
from plant.rehab_platform import make_plant

from .cosim_doubles import count_quiet_ticks

_STOPS_US = (200, 1000, 1300, 2000, 2100, 2900, 4000, 4400, 5700, 6000)


def _machine(quiet: bool) -> tuple[CoSimulation, LockstepNetwork, list[int], BaseNode402]:
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, seed003_coupling(), make_plant(), clamped=True)
    cosim.quiet_ticks = quiet
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)
    for n, demand_ma in zip((1, 2, 3), (300, -200, 150)):
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x60F6][1].raw = 644
        node.sdo[0x60F6][2].raw = 2236
        epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
        epos2.enable(node)
        node.sdo[0x2030].raw = demand_ma  # the current mode setting value, mA
    network.run_until(network.now_us - network.now_us % 1000 + 1000)
    cosim.release()
    return cosim, network, count_quiet_ticks(cosim), node


def _observe(cosim: CoSimulation) -> list[list[float]]:
    return [cosim.state.tolist(), cosim.q.tolist(), cosim.qd.tolist(), cosim.motor_torques_nm.tolist()]


def _run(quiet: bool, read_between: bool) -> tuple[list[object], CoSimulation, int]:
    cosim, network, counted, node = _machine(quiet)
    start = network.now_us
    seen: list[object] = []
    for k, stop in enumerate(_STOPS_US):
        network.run_until(start + stop)
        if read_between or k == len(_STOPS_US) - 1:
            seen.append((network.now_us, _observe(cosim)))
        if k in (2, 3):
            seen.append(node.sdo[0x6064].raw)  # an SDO exchange: ticks run the ordinary way after a stretch
        if k == 5:
            cosim.clamp()  # held where it is, from the next tick on
            seen.append(("clamped", _observe(cosim)))
        if k == 7:
            cosim.release()
    return seen, cosim, counted[0]


@pytest.mark.parametrize("read_between", [True, False], ids=["read", "unread"])
def test_the_state_left_in_the_arrays_reads_and_runs_as_ticked_one_by_one(read_between: bool) -> None:
    plain, plain_cosim, none = _run(False, read_between)
    quiet, quiet_cosim, ran = _run(True, read_between)
    assert none == 0
    if JIT_ENABLED:
        assert ran > 40  # most of the 60 ticks ran in stretches
    assert quiet == plain
    history, reference = quiet_cosim.history(), plain_cosim.history()
    for name in ("t_us", "q", "qd", "motor_torque_nm", "joint_torque"):
        np.testing.assert_array_equal(getattr(history, name), getattr(reference, name), err_msg=name)
    assert quiet_cosim.state.tolist() != _machine(False)[0].state.tolist()  # the platform moved


def test_a_stretch_leaves_the_state_in_the_arrays_and_a_tick_takes_it_back() -> None:
    if not JIT_ENABLED:
        pytest.skip("quiet stretches run only with the compiled kernels by default")
    cosim, network, _, _ = _machine(True)
    network.run_until(network.now_us + 500)
    assert cosim._held is not None  # a stretch ran last: the lists are stale
    cosim.run_until(cosim.now_us + 100)  # one tick the ordinary way, without a bus
    assert cosim._held is None


def test_a_new_quiet_plan_mid_run_gets_its_own_drive_rows() -> None:
    # The drives' rows are taken per plan: after the plan is replaced (here by the loop's Python source on fresh
    # arrays, as tests/unit/hil/test_cosim_quiet_ticks.py does before a run), the drives fill the new plan's rows.
    plain, plain_network = _machine(False)[:2]
    cosim, network, counted, _ = _machine(True)
    for machine in (plain_network, network):
        machine.run_until(machine.now_us + 1500)
    before = counted[0]
    plan = cosim._make_quiet_plan()
    if not plan:
        pytest.skip("no quiet plan without the compiled kernels")
    _, prm, cpl = cosim.plant._midpoint_kernel
    cosim._quiet_plan = (getattr(plan[0], "py_func", plan[0]), prm, cpl, *plan[3:])
    for machine in (plain_network, network):
        machine.run_until(machine.now_us + 2500)
    assert counted[0] > before
    assert _observe(cosim) == _observe(plain)
    np.testing.assert_array_equal(cosim.history().q, plain.history().q)
