"""The 1 kHz tasks of a whole millisecond passed inside a quiet stretch in steady current mode
(``EposDrive.quiet_whole_ms`` on its current-mode path, ``EposDrive._one_khz_current``) do what the general 1 kHz
tasks (``EposDrive._one_khz``) do in that state: every attribute of the drive and of its velocity meter comes out the
same, floats as their bits. The stretches of a host's current-mode cycle take that path, and one with the power stage
off takes the general one.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive
from epos.cia402.words import State402
from hil.cosim import CoSimulation, seed003_coupling
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from plant.rehab_platform import make_plant

from .cosim_doubles import count_whole_ms_passes

NODES = (1, 2, 3)


def _bits(value: Any) -> Any:
    """Floats as their bits (-0.0 and 0.0 differ, NaN equals itself); anything else as it is."""
    return struct.pack("=d", value) if type(value) is float else value


def _state(drive: EposDrive) -> dict[str, Any]:
    """The drive's attributes and its velocity meter's slots, floats as their bits."""
    meter = drive.velocity_meter
    state = {name: _bits(value) for name, value in vars(drive).items()}
    state.update({f"meter.{name}": _bits(getattr(meter, name)) for name in type(meter).__slots__})
    return state


def _restore(drive: EposDrive, saved: dict[str, Any], meter_saved: dict[str, Any]) -> None:
    vars(drive).clear()
    vars(drive).update(saved)
    for name, value in meter_saved.items():
        setattr(drive.velocity_meter, name, value)


def _bench(*, enable: bool) -> tuple[LockstepNetwork, list[EposDrive], list[BaseNode402], CoSimulation]:
    """Seed 003's platform on three drives in current mode, Operational (enabled or not), host cycles to come."""
    drives = [EposDrive(n) for n in NODES]
    plant = make_plant()
    cosim = CoSimulation(drives, seed003_coupling(), plant, q0=plant.home_configuration(), record=False)
    cosim.quiet_ticks = True  # also with the Python loop where numba is off (EPOS_HIL_NO_JIT)
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)
    nodes = []
    for n in NODES:
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x60F6][1].raw = 644
        node.sdo[0x60F6][2].raw = 2236
        epos2.apply_pdo_layout(node, epos2.CURRENT_MODE_SYNC)
        epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
        node.nmt.state = "OPERATIONAL"
        if enable:
            epos2.enable(node, halt=False)
        nodes.append(node)
    cosim.release()
    return network, drives, nodes, cosim


def _cycles(network: LockstepNetwork, nodes: list[BaseNode402], count: int, controlword: int) -> None:
    for cycle in range(count):
        start_us = network.now_us
        for j, node in enumerate(nodes):
            rpdo = node.rpdo[1]
            rpdo[0x6040].raw = controlword
            rpdo[0x2030].raw = round(400 * math.sin(0.3 * cycle + j))
            rpdo.transmit()
        network.sync.transmit()
        network.run_until(start_us + 1000)


@pytest.mark.parametrize("turn", [0.0, 1e-3, -2.5e-2, 0.7])
def test_the_current_mode_path_leaves_every_attribute_as_the_general_1khz_tasks(turn: float) -> None:
    network, drives, nodes, _ = _bench(enable=True)
    _cycles(network, nodes, 20, 0x000F)
    for drive in drives:
        assert drive.state_machine.state is State402.OPERATION_ENABLED
        assert drive._passes_whole_ms(True, True)  # the state the current-mode path is granted in
        angle = drive.motor.angle_rad + turn  # the shaft moved on by the tick (the encoder counts differ)
        saved = dict(vars(drive))
        meter_saved = {name: getattr(drive.velocity_meter, name) for name in type(drive.velocity_meter).__slots__}
        drive._one_khz(angle)
        general = _state(drive)
        _restore(drive, saved, meter_saved)
        drive._one_khz_current(angle)
        assert _state(drive) == general
    network.disconnect()


def test_a_host_cycle_in_current_mode_passes_its_whole_milliseconds_on_the_current_mode_path() -> None:
    network, drives, nodes, cosim = _bench(enable=True)
    _cycles(network, nodes, 5, 0x000F)
    paths: list[str] = []
    for drive in drives:
        fast, general = drive._one_khz_current, drive._one_khz

        def fast_counted(angle: float, fast: Any = fast) -> None:
            paths.append("current")
            fast(angle)

        def general_counted(angle: float, general: Any = general) -> None:
            paths.append("general")
            general(angle)

        drive._one_khz_current = fast_counted  # type: ignore[method-assign]
        drive._one_khz = general_counted  # type: ignore[method-assign]
    passed = count_whole_ms_passes(drives)
    cosim._quiet_drives_plan = None  # the plan binds quiet_whole_ms again
    _cycles(network, nodes, 10, 0x000F)
    network.disconnect()
    if passed[0] == 0:
        pytest.skip("no stretch passed a whole millisecond (quiet stretches off)")
    # Every whole millisecond passed inside a stretch took the current-mode path; those at a stretch's end or in
    # ordinary ticks the general one.
    assert paths.count("current") == passed[0] > 0, paths


def test_a_stretch_passed_with_the_power_stage_off_takes_the_general_1khz_tasks() -> None:
    network, drives, nodes, cosim = _bench(enable=False)
    _cycles(network, nodes, 5, 0x0000)
    for drive in drives:
        assert drive.state_machine.state not in (State402.OPERATION_ENABLED,)
    fast_calls = [0]
    for drive in drives:
        fast = drive._one_khz_current

        def fast_counted(angle: float, fast: Any = fast) -> None:
            fast_calls[0] += 1
            fast(angle)

        drive._one_khz_current = fast_counted  # type: ignore[method-assign]
    passed = count_whole_ms_passes(drives)
    cosim._quiet_drives_plan = None  # the plan binds quiet_whole_ms again
    _cycles(network, nodes, 10, 0x0000)
    network.disconnect()
    if passed[0] == 0:
        pytest.skip("no stretch passed a whole millisecond (quiet stretches off)")
    assert fast_calls[0] == 0
