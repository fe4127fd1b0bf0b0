"""A quiet stretch that runs past a whole millisecond, its 1 kHz tasks run between two parts of the compiled loop
(``EposDrive.begin_quiet_ticks(..., through_ms=True)``, ``EposDrive.quiet_whole_ms``, ``CoSimulation.run_quiet_ticks``),
gives the same bits as ticking one by one: the drives' 1 kHz outputs after every cycle (the velocity meter, the
position actual value, the regulators' demands), the frames the host receives and the plant's history.

The runs drive seed 003's platform, free to move, with a host that sends each cycle's RxPDOs and a SYNC at phases
where the cycle's long stretch contains a whole millisecond. Where the 1 kHz tasks would change the current demand
(velocity mode) or report something (the supply leaving its window) the stretch must stop at the millisecond as
before; those runs are compared too.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive
from epos.cia402.words import State402
from epos.drive import QUIET_FIELDS, QUIET_LAYOUT
from hil.cosim import CoSimulation, seed003_coupling
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from hil.scheduler import Scheduler
from plant._jit import JIT_ENABLED
from plant.rehab_platform import make_plant

from .cosim_doubles import count_quiet_ticks, count_whole_ms_passes

NODES = (1, 2, 3)


def _snapshot(drive: EposDrive) -> tuple[Any, ...]:
    """What the 1 kHz tasks and the current loop leave in a drive, floats as their bits."""
    floats = (
        drive.position_actual_rad, drive.position_demand_rad, drive.velocity_demand_rad_s, drive.following_error_rad,
        drive.regulator_demand_a, drive.motor.angle_rad, drive.motor.omega_rad_s, drive.motor.current_a,
        drive.current_controller.integrator_v, drive.i2t.mean_square_a2,
    )  # fmt: skip
    meter = drive.velocity_meter
    return (
        np.array(floats).tobytes(), meter.rpm, meter.qc_per_s, drive._previous_count, drive._slow_sample,
        drive.state_machine.state, drive._supply_error,
    )  # fmt: skip


def _run(
    quiet: bool, *, phase_us: int, period_us: int, mode: str = "current", brown_out_cycle: int | None = None
) -> tuple[list[tuple[Any, ...]], list[tuple[int, bytes, int]], bytes, int, int]:
    """Seed 003's platform moved by three drives for 40 cycles: snapshots after each cycle, the frames the host got
    (id, data, time), the history's bits, the quiet ticks run and the whole milliseconds passed inside stretches."""
    drives = [EposDrive(n) for n in NODES]
    plant = make_plant()
    cosim = CoSimulation(drives, seed003_coupling(), plant, q0=plant.home_configuration(), record=True)
    cosim.quiet_ticks = quiet  # True: also with the Python loop where numba is off (EPOS_HIL_NO_JIT)
    counted = count_quiet_ticks(cosim)
    passed = count_whole_ms_passes(drives)  # before the first stretch builds the plan (CoSimulation._quiet_drives_for)
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)
    nodes = []
    layout = epos2.CURRENT_MODE_SYNC if mode == "current" else epos2.VELOCITY_MODE_SYNC
    for n in NODES:
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x60F6][1].raw = 644
        node.sdo[0x60F6][2].raw = 2236
        epos2.apply_pdo_layout(node, layout)
        epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT if mode == "current" else epos2.MaxonMode.VELOCITY)
        node.nmt.state = "OPERATIONAL"
        epos2.enable(node, halt=False)
        nodes.append(node)
    cosim.release()
    network.run_until(network.now_us - network.now_us % 1000 + 1000 + phase_us)
    snapshots = []
    for cycle in range(40):
        if cycle == brown_out_cycle:
            drives[1].set_supply_voltage(8.0)  # below the 10 V undervoltage threshold: EMCY 0x3220
        start_us = network.now_us
        for j, node in enumerate(nodes):
            rpdo = node.rpdo[1]
            rpdo[0x6040].raw = 0x000F
            if mode == "current":  # small alternating currents: the platform moves, the encoders count
                rpdo[0x2030].raw = round(400 * math.sin(0.3 * cycle + j))
            else:
                rpdo[0x206B].raw = round(60 * math.sin(0.2 * cycle + j))
            rpdo.transmit()
        network.sync.transmit()
        network.run_until(start_us + period_us)
        snapshots.append(tuple(_snapshot(d) for d in drives))
    frames = [(f.can_id, bytes(f.data), f.timestamp_us) for f in network.received]
    history = cosim.history()
    network.disconnect()
    return snapshots, frames, history.q.tobytes() + history.qd.tobytes(), counted[0], passed[0]


needs_quiet = pytest.mark.skipif(not JIT_ENABLED, reason="the compiled quiet loops are off (EPOS_HIL_NO_JIT)")


# Each RxPDO and the SYNC are sent one by one (100 us each): the SYNC goes out at start + 300 us and the cycle's
# long stretch runs from start + 400 us to the cycle's end. Phase 300 and 500: a whole millisecond inside it; 100: at
# its last tick (no stretch passes one); 700: the SYNC's own tick is at the whole millisecond; 2 ms cycles: one whole
# millisecond passed, the next at the stretch's last tick.
@pytest.mark.parametrize(
    ("phase_us", "period_us", "passes"), [(300, 1000, True), (500, 1000, True), (100, 1000, False),
                                          (700, 1000, False), (500, 2000, True)]  # fmt: skip
)
def test_a_stretch_past_a_whole_millisecond_gives_the_bits_of_ticking_one_by_one(
    phase_us: int, period_us: int, passes: bool
) -> None:
    quiet = _run(True, phase_us=phase_us, period_us=period_us)
    ticked = _run(False, phase_us=phase_us, period_us=period_us)
    assert ticked[3] == 0 and ticked[4] == 0
    assert quiet[3] > 0, "no quiet stretch ran: the comparison would prove nothing"
    assert (quiet[4] > 0) is passes, "a stretch went past a whole millisecond, or none did"
    assert quiet[0] == ticked[0]  # every cycle's 1 kHz outputs and loop state
    assert quiet[1] == ticked[1]  # the frames the host got, their times
    assert quiet[2] == ticked[2]  # the plant's motion
    velocities = {s[1] for cycle in quiet[0] for s in cycle}
    assert len(velocities) > 3, "the shafts hardly moved: the velocity meter was not exercised"


@needs_quiet
def test_the_compiled_run_passes_whole_milliseconds_in_most_cycles() -> None:
    # phase 300 us, 1 ms cycles: the SYNC's stretch, then one stretch of nine ticks across the millisecond
    _, _, _, ticks, passed = _run(True, phase_us=300, period_us=1000)
    assert ticks >= 39 * 10 and passed >= 39 * 3  # every drive, nearly every cycle


def test_velocity_mode_stretches_stop_at_the_millisecond_and_give_the_same_bits() -> None:
    # The velocity loop sets a new current demand at each whole millisecond: a stretch may not pass it.
    quiet = _run(True, phase_us=300, period_us=1000, mode="velocity")
    ticked = _run(False, phase_us=300, period_us=1000, mode="velocity")
    assert quiet[4] == 0
    assert quiet[0] == ticked[0] and quiet[1] == ticked[1] and quiet[2] == ticked[2]
    assert all(s[5] is State402.OPERATION_ENABLED for s in quiet[0][-1])


def test_a_supply_leaving_its_window_is_reported_at_its_millisecond() -> None:
    # The supply check at 1 kHz would report the undervoltage at the next whole millisecond: the stretch that holds it
    # stops there as before (the fault then changes the state, the TxPDOs and the current loop).
    quiet = _run(True, phase_us=300, period_us=1000, brown_out_cycle=20)
    ticked = _run(False, phase_us=300, period_us=1000, brown_out_cycle=20)
    assert quiet[0] == ticked[0] and quiet[1] == ticked[1] and quiet[2] == ticked[2]
    assert quiet[0][-1][1][6] is not None and quiet[0][-1][1][5] is State402.FAULT
    assert any(can_id == 0x82 for can_id, _, _ in quiet[1])  # node 2's EMCY


def test_a_stretch_past_a_millisecond_without_its_tasks_is_refused() -> None:
    drives = [EposDrive(n) for n in NODES]
    plant = make_plant()
    cosim = CoSimulation(drives, seed003_coupling(), plant, q0=plant.home_configuration(), record=True)
    cosim.quiet_ticks = True
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)
    drive = drives[0]
    with pytest.raises(RuntimeError, match="no quiet stretch was granted"):
        drive.quiet_whole_ms(1000, 0.0)
    row = np.zeros(len(cosim._quiet_plan[5][0])) if cosim._quiet_plan else None
    if row is None:
        pytest.skip("no quiet plan without the compiled loops")
    now = drive.next_deadline_us()
    assert now is not None and now % 1000 != 0
    granted = drive.begin_quiet_ticks(now, 15, row, through_ms=True)
    to_ms = -now % 1000 // 100 + 1
    assert granted > to_ms  # powered off and booted: the stretch may pass the millisecond
    with pytest.raises(RuntimeError, match="without that millisecond's 1 kHz tasks"):
        drive.end_quiet_ticks(now, granted, row)
    network.disconnect()


def test_a_stretch_that_ends_at_the_millisecond_it_was_granted_to_pass_runs_its_tasks_once() -> None:
    # The loop may stop right after the whole millisecond (the next tick would trip a protection): its 1 kHz tasks ran
    # between the parts (quiet_whole_ms), and end_quiet_ticks, whose last tick it then is, must not run them again.
    drive = EposDrive(1)
    drive.attach_shaft(0.25, 0.0)
    network = LockstepNetwork(Scheduler([drive]))
    network.run_for(300)
    row = np.zeros(QUIET_FIELDS)
    now = drive.next_deadline_us()
    assert now is not None and now % 1000 != 0
    to_ms = -now % 1000 // 100 + 1
    assert drive.begin_quiet_ticks(now, 15, row, through_ms=True) > to_ms
    before = drive._slow_sample
    # No loop run: powered off at rest, the row's state is the drive's own (begin_quiet_ticks wrote it).
    drive.quiet_whole_ms(now + (to_ms - 1) * 100, row[QUIET_LAYOUT.index("angle_rad")])
    assert drive._slow_sample == before + 1
    assert drive.end_quiet_ticks(now, to_ms, row) == []
    assert drive._slow_sample == before + 1
    assert drive.next_deadline_us() == now + to_ms * 100
    network.disconnect()
