"""The drives' side of a quiet stretch with its calls written out holds to the general path.

``EposDrive._one_khz_current`` counts the encoder and updates the velocity meter without their methods (when the meter
has a previous count): the same count and the same meter slots as ``IncrementalEncoder.count`` and
``VelocityMeter.update``. ``EposDrive.end_quiet_ticks`` takes the time for the state machine and the PDO service
without their ``take_time`` in Operation Enabled / NMT Operational: a host's current-mode cycles run in quiet stretches
leave both (and the frames on the bus) as the same cycles ticked one by one.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive
from epos.cia301.pdo import PdoService
from epos.cia402.state_machine import DeviceStateMachine
from epos.cia402.words import State402
from epos.motor.encoder import IncrementalEncoder, VelocityMeter
from hil.cosim import CoSimulation, seed003_coupling
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from plant.rehab_platform import make_plant

NODES = (1, 2, 3)


def _bits(value: Any) -> Any:
    return struct.pack("=d", value) if type(value) is float else value


def _meter(meter: VelocityMeter) -> dict[str, Any]:
    return {name: getattr(meter, name) for name in type(meter).__slots__}


@pytest.mark.parametrize(("lines", "period_us"), [(500, 1000), (512, 1000), (333, 700)])  # quotients not exact too
@pytest.mark.parametrize("inverted", [False, True])
@pytest.mark.parametrize("previous", [None, 0, 7, -13, 2**31 - 3, -(2**31) + 2, 10**12])
@pytest.mark.parametrize("angle", [0.0, -0.0, 1e-9, -1e-9, 0.4, -0.4, 123.456, -98765.4321, 1.3e7, -1.3e7])
def test_the_written_out_count_and_velocity_update_match_the_encoder_and_meter_methods(
    lines: int, period_us: int, inverted: bool, previous: int | None, angle: float
) -> None:
    drive = EposDrive(1)
    drive.encoder = IncrementalEncoder(lines, inverted=inverted)
    meter = drive.velocity_meter = VelocityMeter(drive.encoder.counts_per_turn, period_us)
    meter._previous_count = previous
    meter.rpm, meter.qc_per_s = 11, -22  # whatever the last sample left
    reference = VelocityMeter(meter.counts_per_turn, meter.period_us)
    reference._previous_count = previous
    reference.rpm, reference.qc_per_s = 11, -22
    count = drive.encoder.count(angle)
    reference.update(count)
    drive._one_khz_current(angle)
    assert _meter(meter) == _meter(reference)
    assert drive._previous_count == count
    assert type(drive._previous_count) is int and type(meter.rpm) is int and type(meter.qc_per_s) is int


def _bench(quiet: bool) -> tuple[LockstepNetwork, list[EposDrive], list[BaseNode402], CoSimulation]:
    drives = [EposDrive(n) for n in NODES]
    plant = make_plant()
    cosim = CoSimulation(drives, seed003_coupling(), plant, q0=plant.home_configuration(), record=False)
    cosim.quiet_ticks = quiet  # on also with the Python loop where numba is off (EPOS_HIL_NO_JIT)
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)
    nodes = []
    for n in NODES:
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        epos2.apply_pdo_layout(node, epos2.CURRENT_MODE_SYNC)
        epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
        node.nmt.state = "OPERATIONAL"
        epos2.enable(node, halt=False)
        nodes.append(node)
    cosim.release()
    return network, drives, nodes, cosim


def _cycles(network: LockstepNetwork, nodes: list[BaseNode402], count: int, words: tuple[int, ...] = (0x000F,)) -> None:
    for cycle in range(count):
        start_us = network.now_us
        for j, node in enumerate(nodes):
            rpdo = node.rpdo[1]
            rpdo[0x6040].raw = words[cycle % len(words)]
            rpdo[0x2030].raw = round(300 * math.sin(0.2 * cycle + j))
            rpdo.transmit()
        network.sync.transmit()
        network.run_until(start_us + 1000)


def _services(drive: EposDrive) -> dict[str, Any]:
    state = {f"sm.{k}": _bits(v) for k, v in vars(drive.state_machine).items() if k != "_idle_commands"}
    state.update({f"pdo.{k}": v for k, v in vars(drive.pdo).items() if k in ("_now_us", "_operational", "_latched")})
    state.update({f"meter.{k}": v for k, v in _meter(drive.velocity_meter).items()})
    return state


# Enable Operation again and again (the written-out paths); then with Disable Operation and Enable Operation between
# (commands that change the state: the written-out settled_through must not take them for idle ones).
_WORDS = {"steady": (0x000F,), "switching": (0x000F, 0x000F, 0x0007, 0x0007, 0x000F, 0x000F, 0x000F, 0x000F)}


@pytest.mark.parametrize("words", list(_WORDS))
def test_quiet_stretches_take_the_time_as_the_ticks_one_by_one(monkeypatch: pytest.MonkeyPatch, words: str) -> None:
    results = []
    for quiet in (True, False):
        calls = {"sm": 0, "pdo": 0, "settled": 0}
        sm_take, pdo_take = DeviceStateMachine.take_time, PdoService.take_time
        sm_settled = DeviceStateMachine.settled_through

        def settled_counted(self: Any, *args: Any, _settled: Any = sm_settled) -> bool:
            calls["settled"] += 1
            return bool(_settled(self, *args))

        def sm_counted(self: Any, *args: Any, _take: Any = sm_take) -> None:
            calls["sm"] += 1
            _take(self, *args)

        def pdo_counted(self: Any, *args: Any, _take: Any = pdo_take) -> None:
            calls["pdo"] += 1
            _take(self, *args)

        network, drives, nodes, cosim = _bench(quiet)
        _cycles(network, nodes, 3)
        with monkeypatch.context() as patch:
            patch.setattr(DeviceStateMachine, "take_time", sm_counted)
            patch.setattr(PdoService, "take_time", pdo_counted)
            patch.setattr(DeviceStateMachine, "settled_through", settled_counted)
            passes = [0]
            for drive in drives:
                end = drive.end_quiet_ticks

                def end_counted(*args: Any, _end: Any = end) -> Any:
                    passes[0] += 1
                    return _end(*args)

                drive.end_quiet_ticks = end_counted  # type: ignore[method-assign]
            cosim._quiet_drives_plan = None  # the plan binds end_quiet_ticks again
            _cycles(network, nodes, 16, _WORDS[words])
        for drive in drives:
            assert drive.state_machine.state is State402.OPERATION_ENABLED
        frames = [(f.timestamp_us, f.can_id, bytes(f.data)) for f in network.received]  # the drives' frames, stamped
        results.append(([_services(d) for d in drives], frames))
        network.disconnect()
        if quiet:
            if passes[0] == 0:
                pytest.skip("no quiet stretch ran (quiet stretches off)")
            if words == "steady":  # the written-out paths asked and took the time in every stretch
                assert calls == {"sm": 0, "pdo": 0, "settled": 0}
            else:  # the general paths for the commands that change the state
                assert calls["settled"] > 0
    assert results[0][0] == results[1][0]
    assert results[0][1] == results[1][1]
