"""A quiet stretch past a whole millisecond on the ideal medium runs in one compiled call, the drives' 1 kHz tasks
of that millisecond after it (``CoSimulation.run_quiet_ticks``, ``_pass_whole_ms``), on the shaft angles of that
tick worked out again from its record rows: the same angles, bit for bit, as the ticks run one by one give their
1 kHz tasks, and the same drives, frames and plant motion.

The runs drive seed 003's platform in current mode with a host that sends each cycle's RxPDOs and a SYNC (as
``test_s10defer_whole_ms``), at a phase where each cycle's long stretch holds a whole millisecond.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive
from hil.cosim import CoSimulation, seed003_coupling
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from plant.rehab_platform import make_plant

NODES = (1, 2, 3)


class _Run:
    """Seed 003's platform, three drives and a host in current mode; ``quiet``: the compiled quiet stretches on
    (also with the Python loop where numba is off)."""

    def __init__(self, quiet: bool) -> None:
        self.drives = [EposDrive(n) for n in NODES]
        plant = make_plant()
        self.cosim = CoSimulation(self.drives, seed003_coupling(), plant, q0=plant.home_configuration(), record=True)
        self.cosim.quiet_ticks = quiet
        self.network = LockstepNetwork(self.cosim.make_scheduler())
        self.network.run_for(100)
        self.nodes = []
        for n in NODES:
            node = BaseNode402(n, eds_path())
            self.network.add_node(node)
            node.sdo[0x60F6][1].raw = 644
            node.sdo[0x60F6][2].raw = 2236
            epos2.apply_pdo_layout(node, epos2.CURRENT_MODE_SYNC)
            epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
            node.nmt.state = "OPERATIONAL"
            epos2.enable(node, halt=False)
            self.nodes.append(node)
        self.cosim.release()
        now = self.network.now_us
        # phase 300 us: the SYNC at start + 300 us, the long stretch from start + 400 us over the whole millisecond
        self.network.run_until(now - now % 1000 + 1000 + 300)

    def cycles(self, count: int) -> list[tuple[Any, ...]]:
        """Run ``count`` 1 ms cycles; the drives' 1 kHz outputs after each."""
        out = []
        for cycle in range(count):
            start_us = self.network.now_us
            for j, node in enumerate(self.nodes):
                rpdo = node.rpdo[1]
                rpdo[0x6040].raw = 0x000F
                rpdo[0x2030].raw = round(400 * math.sin(0.3 * cycle + j))  # the platform moves, the encoders count
                rpdo.transmit()
            self.network.sync.transmit()
            self.network.run_until(start_us + 1000)
            out.append(tuple(_snapshot(d) for d in self.drives))
        return out

    def result(self) -> tuple[list[tuple[int, bytes, int]], bytes]:
        frames = [(f.can_id, bytes(f.data), f.timestamp_us) for f in self.network.received]
        history = self.cosim.history()
        self.network.disconnect()
        return frames, history.q.tobytes() + history.qd.tobytes()


def _snapshot(drive: EposDrive) -> tuple[Any, ...]:
    floats = (
        drive.position_actual_rad, drive.position_demand_rad, drive.motor.angle_rad, drive.motor.omega_rad_s,
        drive.motor.current_a, drive.current_controller.integrator_v,
    )  # fmt: skip
    meter = drive.velocity_meter
    return np.array(floats).tobytes(), meter.rpm, meter.qc_per_s, drive._previous_count, drive._slow_sample


def _record_angles(drives: list[EposDrive], method: str) -> list[tuple[int, int, bytes]]:
    """Wrap each drive's ``method`` (``quiet_whole_ms(t_us, angle)`` or ``_one_khz(angle)``) to record the node,
    the millisecond and the angle's bits it ran the 1 kHz tasks with."""
    seen: list[tuple[int, int, bytes]] = []
    for drive in drives:
        inner = getattr(drive, method)
        if method == "quiet_whole_ms":

            def wrapped(t_us: int, angle: float, inner: Any = inner, drive: EposDrive = drive) -> None:
                seen.append((drive.node_id, t_us, np.float64(angle).tobytes()))
                inner(t_us, angle)

        else:

            def wrapped(angle: float, inner: Any = inner, drive: EposDrive = drive) -> None:
                seen.append((drive.node_id, drive._next_tick_us, np.float64(angle).tobytes()))
                inner(angle)

        setattr(drive, method, wrapped)
    return seen


def _count_loop_calls(cosim: CoSimulation) -> list[int]:
    """Wrap the quiet plan's compiled loop to count its calls (the plan's drive side is bound again after)."""
    plan = cosim._quiet_plan
    assert plan, "no quiet plan"
    calls = [0]
    loop = plan[0]

    def counting(*args: Any) -> int:
        calls[0] += 1
        return int(loop(*args))

    cosim._quiet_plan = (counting, *plan[1:])
    return calls


def test_the_1khz_tasks_inside_a_stretch_get_the_angle_of_their_tick_bit_for_bit() -> None:
    quiet, ticked = _Run(True), _Run(False)
    passed = _record_angles(quiet.drives, "quiet_whole_ms")
    general = _record_angles(ticked.drives, "_one_khz")
    quiet.cosim._quiet_drives_plan = None  # bind the wrapped quiet_whole_ms
    got, expected = quiet.cycles(30), ticked.cycles(30)
    assert len(passed) >= 3 * 28, "the stretches did not pass their whole milliseconds"
    # The ticks run one by one: _one_khz at the tick of the millisecond, before the drive's next tick is set
    by_tick = {(node, t_us - 100): angle for node, t_us, angle in general}
    assert all(by_tick[(node, t_us)] == angle for node, t_us, angle in passed)
    assert len({angle for _, _, angle in passed}) > 10, "the shafts hardly moved"
    assert got == expected
    assert quiet.result() == ticked.result()


def test_a_stretch_past_a_whole_millisecond_is_one_compiled_call() -> None:
    run = _Run(True)
    cosim = run.cosim
    calls = _count_loop_calls(cosim)
    stretches: list[tuple[int, int, int]] = []  # (start, ticks run, loop calls)
    inner = cosim.run_quiet_ticks

    def recording(now_us: int, max_ticks: int, *args: Any) -> int:
        before = calls[0]
        ran = inner(now_us, max_ticks, *args)
        stretches.append((now_us, ran, calls[0] - before))
        return ran

    cosim.run_quiet_ticks = recording  # type: ignore[method-assign]
    run.cycles(10)
    run.result()
    past = [s for s in stretches if s[1] > -s[0] % 1000 // 100 + 1]  # ran past the whole millisecond
    assert len(past) >= 9
    assert all(loop_calls == 1 for _, _, loop_calls in past)


def test_an_error_of_the_1khz_tasks_after_the_call_propagates_with_the_stretch_taken_back() -> None:
    run = _Run(True)
    run.cycles(2)
    drive = run.drives[1]
    inner = drive.quiet_whole_ms

    class Boom(Exception):
        pass

    def failing(t_us: int, angle: float) -> None:
        inner(t_us, angle)
        raise Boom

    drive.quiet_whole_ms = failing  # type: ignore[method-assign]
    run.cosim._quiet_drives_plan = None
    with pytest.raises(Boom):
        run.cycles(1)
    # Every drive was handed its state back (end_quiet_ticks) and is at the co-simulation's next tick, past the
    # whole millisecond whose tasks raised.
    next_us = run.cosim._next_tick_us
    assert next_us % 1000 != 100
    assert all(d.next_deadline_us() == next_us for d in run.drives)
    run.network.disconnect()
