"""Quiet ticks run in one compiled call (hil.cosim_kernels) give the same bits as ticking one by one.

Three levels: one drive tick of the kernel against ``EposDrive``'s own tick (states drawn by hypothesis, the
over-current trip and the I2t switch among them); a whole co-simulated scenario run both ways (every frame and
every sample equal); and the bookkeeping (the layout, the hash that keeps numba's cache honest).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402
from hypothesis import given, settings
from hypothesis import strategies as st

import hil.cosim_kernels as ck
import hil.scenario.run as scenario_run
from canopen_dict import eds_path
from epos import DriveConfig, EposDrive
from epos.cia402.words import State402
from epos.drive import QUIET_FIELDS, QUIET_LAYOUT
from epos.frames import CanFrame
from hil.cosim import CoSimulation, seed003_coupling
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from hil.scenario import load_scenario
from hil.scheduler import Scheduler
from plant._jit import JIT_ENABLED
from plant.rehab_platform import make_plant

from .cosim_doubles import count_quiet_ticks

ROOT = Path(__file__).resolve().parents[3]
KERNELS = (ck.drive_current_tick, getattr(ck.drive_current_tick, "py_func", ck.drive_current_tick))


def test_the_kernel_columns_follow_the_drive_layout() -> None:
    names = {
        "_DEMAND": "demand_a", "_PEAK": "peak_a", "_CONT": "continuous_a", "_I2T_DECAY": "i2t_decay", "_KP": "kp",
        "_KI_T": "ki_t", "_SUPPLY": "supply_v", "_KE": "k_e", "_EL_DECAY": "el_decay", "_EL_GAIN": "el_gain",
        "_EL_MEAN_I": "el_mean_i", "_EL_MEAN_U": "el_mean_u", "_KT": "k_t", "_OVERCURRENT": "overcurrent_a",
        "_AVG_COEF": "average_coefficient", "_CURRENT": "current_a", "_AVERAGE": "average_a",
        "_INTEGRATOR": "integrator_v", "_PI_SAT": "pi_saturated", "_PS_SAT": "ps_saturated",
        "_MEAN_SQUARE": "mean_square_a2", "_I2T_ACTIVE": "i2t_active", "_OMEGA": "omega_rad_s",
        "_ANGLE": "angle_rad", "_SAMPLE": "sample_a", "_CLAMPED": "clamped_demand_a", "_LIMIT": "limit_a",
        "_TORQUE": "torque_nm",
    }  # fmt: skip
    for constant, name in names.items():
        assert QUIET_LAYOUT[getattr(ck, constant)] == name, constant
    assert QUIET_FIELDS == len(QUIET_LAYOUT) == 30
    assert QUIET_LAYOUT[ck._POWERED] == "powered"


def test_the_recorded_hash_of_the_plant_kernels_is_current() -> None:
    # numba caches hil/cosim_kernels.py's functions by that file alone; they have plant/kernels.py compiled in.
    digest = hashlib.sha256((ROOT / "plant" / "kernels.py").read_bytes()).hexdigest()
    assert ck.PLANT_KERNELS_SHA256 == digest, (
        "plant/kernels.py changed: set hil.cosim_kernels.PLANT_KERNELS_SHA256 to its new sha256 "
        f"({digest}), which also makes numba recompile the quiet-tick kernels"
    )


# -- one drive tick -----------------------------------------------------------------------------------------------


def _enabled_drive(config: DriveConfig) -> EposDrive:
    drive = EposDrive(1, config)
    drive.attach_shaft(0.25, 0.0)
    network = LockstepNetwork(Scheduler([drive]))
    node = BaseNode402(1, eds_path())
    network.add_node(node)
    network.run_for(100)
    node.sdo[0x60F6][1].raw = 644
    node.sdo[0x60F6][2].raw = 2236
    node.sdo[0x6410][1].raw = 2000  # continuous current limit, mA
    node.sdo[0x6410][2].raw = 4000  # output (peak) current limit, mA
    node.sdo[0x6410][5].raw = 1  # thermal time constant of the winding, 0.1 s
    epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
    epos2.enable(node)
    network.run_until(network.now_us - network.now_us % 1000 + 1000 + 100)  # just past a whole millisecond
    network.disconnect()
    return drive


class _Drive:
    """One enabled drive, reused from example to example (a fresh one only after a tick that faulted it)."""

    def __init__(self) -> None:
        self.drive = _enabled_drive(DriveConfig(overcurrent_a=9.0))

    def next_quiet_tick(self) -> tuple[EposDrive, int]:
        drive = self.drive
        if drive.state_machine.state is not State402.OPERATION_ENABLED:
            drive = self.drive = _enabled_drive(DriveConfig(overcurrent_a=9.0))
        now = drive.next_deadline_us()
        assert now is not None
        if now % 1000 == 0:  # the 1 kHz tick is never quiet: run it the drive's own way
            drive.advance_to_port(now)
            drive.finish_tick()
            now += 100
        return drive, now


@pytest.fixture(scope="module")
def reused() -> _Drive:
    return _Drive()


@pytest.mark.parametrize("fn", KERNELS, ids=["compiled", "python"])
@settings(max_examples=150, deadline=None)
@given(
    demand_ma=st.integers(-12_000, 12_000),
    current_a=st.floats(-9.5, 9.5),
    average_a=st.floats(-9.5, 9.5),
    omega=st.floats(-400.0, 400.0),
    mean_square=st.floats(0.0, 8.0),
    active=st.booleans(),
    integrator=st.floats(-30.0, 30.0),
)
def test_one_quiet_tick_equals_the_drives_own(
    fn, reused: _Drive, demand_ma: int, current_a: float, average_a: float, omega: float, mean_square: float,
    active: bool, integrator: float,
) -> None:  # type: ignore[no-untyped-def]  # fmt: skip
    drive, now = reused.next_quiet_tick()
    drive.store.write_checked(drive.store.entry(0x2030, 0), demand_ma)  # current mode setting value, mA
    drive._refresh_tick_parameters(drive.store.revision)
    drive.motor.current_a = current_a
    drive.current_averager.current_a = average_a
    drive.current_controller.integrator_v = integrator
    # A mean square at or above (2 A)^2 with the limit off switches it on at this tick (and below it, on, off):
    # both the stop and the run are drawn.
    drive.i2t.mean_square_a2 = mean_square
    drive.i2t.active = active
    drive.set_shaft_state(1.0, omega)
    row = np.zeros(QUIET_FIELDS)
    assert drive.begin_quiet_ticks(now, 1, row) == 1
    out = np.zeros_like(row)
    ran = fn(row, out)
    frames = drive.advance_to_port(now) + drive.finish_tick()  # the drive's own tick
    tripped = abs(drive.motor.current_a) > 9.0
    switched = drive.i2t.active != active
    if not ran:
        assert tripped or switched  # it stopped before a tick that trips the protection or switches the limit
        return
    assert not (tripped or switched) and frames == []
    expected = (
        drive.motor.current_a, drive.current_averager.current_a, drive.current_controller.integrator_v,
        float(drive.current_controller.saturated), float(drive.power_stage.saturated), drive.i2t.mean_square_a2,
        float(drive.i2t.active), drive.current_sample_a, drive.current_demand_a, drive.motor_torque_nm,
    )  # fmt: skip
    got = tuple(out[[ck._CURRENT, ck._AVERAGE, ck._INTEGRATOR, ck._PI_SAT, ck._PS_SAT, ck._MEAN_SQUARE,
                     ck._I2T_ACTIVE, ck._SAMPLE, ck._CLAMPED, ck._TORQUE]].tolist())  # fmt: skip
    assert got == expected  # bit for bit


@pytest.mark.parametrize("fn", KERNELS, ids=["compiled", "python"])
@pytest.mark.parametrize("limit_on", [False, True])
def test_a_quiet_tick_with_the_power_stage_off_equals_the_drives_own(fn, limit_on: bool) -> None:  # type: ignore[no-untyped-def]
    # Booted, never enabled: Switch On Disabled, the winding open. The I2t decay is the one cached (none yet).
    drive = EposDrive(1)
    drive.attach_shaft(0.25, 0.0)
    network = LockstepNetwork(Scheduler([drive]))
    network.run_for(300)
    network.disconnect()
    drive.motor.current_a = 0.5  # left from before: it is measured once more, then the winding is open
    drive.i2t.mean_square_a2 = 3.0
    drive.i2t.active = limit_on
    now = drive.next_deadline_us()
    row = np.zeros(QUIET_FIELDS)
    assert drive.begin_quiet_ticks(now, 1, row) == 1 and row[ck._POWERED] == 0.0
    out = np.zeros_like(row)
    ran = fn(row, out)
    frames = drive.advance_to_port(now) + drive.finish_tick()
    assert frames == []
    if limit_on:
        assert not ran and not drive.i2t.active  # the limit switched off at this tick: left to the drive
        return
    assert ran
    got = tuple(out[[ck._CURRENT, ck._AVERAGE, ck._INTEGRATOR, ck._PI_SAT, ck._MEAN_SQUARE, ck._SAMPLE, ck._CLAMPED,
                     ck._TORQUE]].tolist())  # fmt: skip
    expected = (
        drive.motor.current_a, drive.current_averager.current_a, drive.current_controller.integrator_v,
        float(drive.current_controller.saturated), drive.i2t.mean_square_a2, drive.current_sample_a,
        drive.current_demand_a, drive.motor_torque_nm,
    )  # fmt: skip
    assert got == expected


def test_a_tick_that_trips_the_over_current_protection_is_left_to_the_drive() -> None:
    drive = _enabled_drive(DriveConfig(overcurrent_a=9.0))
    drive.store.write_checked(drive.store.entry(0x2030, 0), 8_000)
    drive._refresh_tick_parameters(drive.store.revision)
    drive.motor.current_a = 8.99
    drive.current_controller.integrator_v = 24.0  # the full supply: the winding current rises past 9 A
    row = np.zeros(QUIET_FIELDS)
    assert drive.begin_quiet_ticks(drive.next_deadline_us(), 1, row) == 1
    for fn in KERNELS:
        assert not fn(row, np.zeros_like(row))
    frames = drive.advance_to_port(drive.next_deadline_us()) + drive.finish_tick()
    assert any(f.can_id == 0x81 for f in frames)  # the drive's own tick reports it (EMCY)


def test_a_drive_with_something_to_do_is_not_quiet() -> None:
    row = np.zeros(QUIET_FIELDS)
    drive = _enabled_drive(DriveConfig(overcurrent_a=9.0))
    now = drive.next_deadline_us()
    assert drive.begin_quiet_ticks(now, 50, row) == (1000 - now % 1000) // 100 + 1  # through the whole millisecond
    assert drive.begin_quiet_ticks(now + 100, 5, row) == 0  # not the drive's next tick
    drive.receive(CanFrame(0x601, bytes([0x40, 0x00, 0x10, 0, 0, 0, 0, 0]), timestamp_us=now))  # an SDO upload
    assert drive.begin_quiet_ticks(now, 5, row) == 0  # the request waits for its answer
    frames = drive.advance_to_port(now) + drive.finish_tick()
    assert [f.can_id for f in frames] == [0x581]  # the tick that ran the ordinary way answered it
    free = EposDrive(2)  # a free shaft: the co-simulation's path does not apply
    assert free.begin_quiet_ticks(0, 5, row) == 0


def test_a_frame_that_is_only_latched_leaves_the_tick_quiet() -> None:
    row = np.zeros(QUIET_FIELDS)
    drive = _enabled_drive(DriveConfig(overcurrent_a=9.0))
    now = drive.next_deadline_us()
    ignored = drive.frames_ignored
    drive.receive(CanFrame(0x080, b"", timestamp_us=now))  # SYNC in Pre-operational: no PDO work
    drive.receive(CanFrame(0x202, b"\x00\x00\x00\x00", timestamp_us=now))  # another node's RxPDO
    assert drive.begin_quiet_ticks(now, 50, row) == (1000 - now % 1000) // 100 + 1
    assert drive._inbound == [] and drive.frames_ignored == ignored + 1  # taken in at this tick, as its step 1 does


def test_frames_made_by_a_frame_taken_in_go_out_first_in_the_ordinary_tick() -> None:
    row = np.zeros(QUIET_FIELDS)
    drive = _enabled_drive(DriveConfig(overcurrent_a=9.0))
    now = drive.next_deadline_us()
    drive.receive(CanFrame(0x000, bytes([0x82, 1]), timestamp_us=now))  # NMT reset communication: a boot-up
    drive.receive(CanFrame(0x601, bytes([0x40, 0x00, 0x10, 0, 0, 0, 0, 0]), timestamp_us=now))
    assert drive.begin_quiet_ticks(now, 5, row) == 0
    frames = drive.advance_to_port(now) + drive.finish_tick()
    # The boot-up (made when the NMT command was taken in), then the SDO answer (made by the tick's SDO step):
    # the order of a tick that took both frames in itself.
    assert [f.can_id for f in frames] == [0x701, 0x581]
    assert frames[0].data == b"\x00"


def _operational_drive() -> EposDrive:
    """An enabled drive in current mode, NMT Operational with the synchronous layout (TxPDOs at each SYNC)."""
    drive = EposDrive(1, DriveConfig(overcurrent_a=9.0))
    drive.attach_shaft(0.25, 0.0)
    network = LockstepNetwork(Scheduler([drive]))
    node = BaseNode402(1, eds_path())
    network.add_node(node)
    network.run_for(100)
    epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
    epos2.apply_pdo_layout(node, epos2.CURRENT_MODE_SYNC)
    node.nmt.state = "OPERATIONAL"
    epos2.enable(node)
    network.run_until(network.now_us - network.now_us % 1000 + 1000 + 100)  # just past a whole millisecond
    network.disconnect()
    return drive


@pytest.mark.parametrize("fn", KERNELS, ids=["compiled", "python"])
@pytest.mark.parametrize("at_ms", [False, True], ids=["mid-millisecond", "at-a-millisecond"])
def test_a_sync_whose_txpdos_go_out_runs_as_one_quiet_tick(fn, at_ms: bool) -> None:  # type: ignore[no-untyped-def]
    # Each drive the same from the same steps; one runs the SYNC's tick quiet, its twin the ordinary way.
    quiet, ordinary = _operational_drive(), _operational_drive()
    now = quiet.next_deadline_us()
    assert now is not None and now % 1000 == 100
    if at_ms:
        for drive in (quiet, ordinary):
            drive.advance(now + 800)  # up to the millisecond's tick, whose 1 kHz tasks then follow the SYNC's TxPDOs
        now += 900
    for drive in (quiet, ordinary):
        # Enable Operation again and 1 A: the RxPDO a cyclic host sends every cycle.
        drive.receive(CanFrame(0x201, bytes([0x0F, 0x00, 0xE8, 0x03]), timestamp_us=now - 100))
        drive.advance(now)  # the RxPDO is latched for the next SYNC
        drive.set_shaft_state(0.25, 3.0)
        drive.receive(CanFrame(0x080, b"", timestamp_us=now + 100))
    now += 100
    row = np.zeros(QUIET_FIELDS)
    assert quiet.begin_quiet_ticks(now, 10, row) == 1  # the TxPDOs go out at this tick, so it is the only one
    assert row[0] == 1.0  # the RxPDO's set value, applied by the SYNC
    out = np.zeros_like(row)
    assert fn(row, out)
    frames = quiet.end_quiet_ticks(now, 1, out)
    expected = ordinary.advance_to_port(now) + ordinary.finish_tick()
    assert [f.can_id for f in expected][:2] == [0x181, 0x281]  # the synchronous TxPDOs first
    fields = [(f.can_id, f.data, f.timestamp_us) for f in expected]
    assert [(f.can_id, f.data, f.timestamp_us) for f in frames] == fields
    assert (quiet.motor.current_a, quiet.current_controller.integrator_v, quiet.current_demand_a) == (
        ordinary.motor.current_a, ordinary.current_controller.integrator_v, ordinary.current_demand_a,
    )  # fmt: skip
    assert quiet.state_machine.settled(now + 100) and ordinary.state_machine.settled(now + 100)  # consumed
    assert quiet.next_deadline_us() == ordinary.next_deadline_us() == now + 100


# -- a whole run --------------------------------------------------------------------------------------------------


def _run(monkeypatch: pytest.MonkeyPatch, name: str, quiet: bool | str, seconds: float) -> tuple:
    build = scenario_run.build_machine
    counters: list[list[int]] = []

    def patched(*args, **kwargs):  # type: ignore[no-untyped-def]
        machine = build(*args, **kwargs)
        cosim = machine.cosim
        cosim.quiet_ticks = bool(quiet)
        if quiet == "python":
            plan = cosim._make_quiet_plan()
            assert plan
            # The loop's Python source on the plant's own tuples of Python floats, as under EPOS_HIL_NO_JIT (the
            # compiled loop gets them as arrays).
            _, prm, cpl = cosim.plant._midpoint_kernel
            cosim._quiet_plan = (getattr(plan[0], "py_func", plan[0]), prm, cpl, *plan[3:])
        counters.append(count_quiet_ticks(cosim))
        return machine

    monkeypatch.setattr(scenario_run, "build_machine", patched)
    # A 2 ms cycle leaves the bus idle for about 1.3 ms of each: stretches with and without deliveries in them
    # (the 1 ms cycle, busy for 0.9 ms of each, is in test_quiet_through_deliveries.py).
    result = scenario_run.run_lockstep(load_scenario(name, ["host.period_us=2000"]), duration_s=seconds)
    monkeypatch.setattr(scenario_run, "build_machine", build)
    assert result.error is None, result.error
    return result, sum(counted[0] for counted in counters)


@pytest.mark.parametrize("name", ["rehab3", "delta", "rrr", "rehab3-impedance"])
def test_a_scenario_run_with_quiet_ticks_gives_the_same_frames_and_samples(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    seconds = 0.15
    plain, none = _run(monkeypatch, name, False, seconds)
    fast, quiet_ticks = _run(monkeypatch, name, True, seconds)
    assert none == 0
    if name == "rehab3-impedance":
        assert quiet_ticks == 0  # the patient's force is an external force: the compiled path does not apply
    else:
        assert quiet_ticks > 0.3 * seconds * 1e4  # the ticks between frames ran compiled
    assert fast.frames == plain.frames
    for key in ("t_s", "q_true", "qd_true", "drive_current_a", "drive_voltage_v"):
        np.testing.assert_array_equal(getattr(fast, key), getattr(plain, key), err_msg=key)
    np.testing.assert_array_equal(fast.record.q, plain.record.q)


def test_the_quiet_loops_python_source_gives_the_same_run(monkeypatch: pytest.MonkeyPatch) -> None:
    # The pure-Python fallback (EPOS_HIL_NO_JIT) of the compiled loop, forced on: the same bits again.
    seconds = 0.06
    plain, _ = _run(monkeypatch, "rehab3", False, seconds)
    python, quiet_ticks = _run(monkeypatch, "rehab3", "python", seconds)
    assert quiet_ticks > 0
    assert python.frames == plain.frames
    np.testing.assert_array_equal(python.q_true, plain.q_true)


def test_the_generated_loop_is_the_hand_written_one_around_another_step() -> None:
    # hil.quiet_loops writes the RRR arm's loop: the body of rehab_quiet_ticks, plant_step for its plant's step.
    import inspect
    import re

    from hil.quiet_loops import LOOP_TEMPLATE

    def body(source: str) -> list[str]:
        lines = source.splitlines()
        start = next(i for i, line in enumerate(lines) if line.strip().startswith('"""Up to'))
        return [line.strip() for line in lines[start + 1 :] if line.strip()]

    written = body(inspect.getsource(getattr(ck.rehab_quiet_ticks, "py_func", ck.rehab_quiet_ticks)))
    generated = body(LOOP_TEMPLATE.split("def quiet_ticks", 1)[1])
    assert [re.sub(r"\brehab_midpoint_step\b", "plant_step", line) for line in written] == generated


def test_the_rrr_arm_gets_a_generated_loop_and_other_steps_none() -> None:
    from hil.quiet_loops import quiet_loop_for
    from hil.scenario.build import build_machine
    from plant import kernels

    cosim = build_machine(load_scenario("rrr")).cosim
    plan = cosim._make_quiet_plan()
    assert bool(plan) is JIT_ENABLED
    if plan:
        assert plan[0].__module__.startswith("hil._generated_quiet_")
        assert quiet_loop_for(cosim.plant._midpoint_kernel[0]) is plan[0]  # loaded once per process
    assert quiet_loop_for(kernels.rehab_midpoint_step) is None  # hand-written loops serve the hand-written steps
    assert quiet_loop_for(lambda *args: None) is None


def test_quiet_ticks_are_on_by_default_only_where_the_kernels_compile() -> None:
    from hil.scenario.build import build_machine

    cosim = build_machine(load_scenario("rehab3")).cosim
    assert cosim.quiet_ticks is None
    assert bool(cosim._make_quiet_plan()) is JIT_ENABLED
    cosim.quiet_ticks = True
    assert cosim.run_quiet_ticks(cosim.now_us, 5) == 0  # held (clamped), the drives not even booted


# -- constants that change between stretches ----------------------------------------------------------------------

_RETUNE_CYCLE = 15  # new current gains and current limits over SDO, before this cycle's PDOs
_THERMAL_CYCLE = 30  # a new thermal time constant of the winding (the I2t decay)


def _retuned_run(quiet: bool) -> tuple[Any, list[tuple[Any, ...]], int, list[tuple[int, int]], list[int]]:
    """Seed 003's platform held by three drives over a 2 ms SYNC cycle, retuned over SDO twice on the way.

    Returns the history, the drives' snapshots after every cycle, the quiet ticks run, when (node, time) a drive
    wrote the constant columns of its row, and the times of the two retunings.
    """
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, seed003_coupling(), make_plant(), clamped=True)
    cosim.quiet_ticks = quiet  # True: also with the Python loop where numba is off (EPOS_HIL_NO_JIT)
    counted = count_quiet_ticks(cosim)
    writes: list[tuple[int, int]] = []
    write_constants = EposDrive._write_quiet_constants

    def logged(drive: EposDrive, *args: Any) -> None:
        writes.append((drive.node_id, drive.next_deadline_us() or 0))
        write_constants(drive, *args)

    network = LockstepNetwork(cosim.make_scheduler())
    nodes = {}
    for drive in drives:
        drive._write_quiet_constants = logged.__get__(drive)  # type: ignore[method-assign]
        node = BaseNode402(drive.node_id, eds_path())
        network.add_node(node)
        nodes[drive.node_id] = node
    network.run_for(100)
    for node in nodes.values():
        node.sdo[0x60F6][1].raw = 644
        node.sdo[0x60F6][2].raw = 2236
        epos2.apply_pdo_layout(node, epos2.CURRENT_MODE_SYNC)
        epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
        node.nmt.state = "OPERATIONAL"
        epos2.enable(node, halt=False)
    cosim.release()
    setpoints_ma = (300, -250, 2600)  # node 3's above its continuous limit: the I2t limit acts
    snapshots = []
    marks = []
    for cycle in range(45):
        if cycle == _RETUNE_CYCLE:
            marks.append(network.now_us)
            for node in nodes.values():
                node.sdo[0x60F6][1].raw = 500
                node.sdo[0x60F6][2].raw = 1700
                node.sdo[0x6410][1].raw = 1500  # continuous current limit, mA
                node.sdo[0x6410][2].raw = 3000  # output (peak) current limit, mA
        if cycle == _THERMAL_CYCLE:
            marks.append(network.now_us)
            for node in nodes.values():
                node.sdo[0x6410][5].raw = 3  # thermal time constant of the winding, 0.3 s
        start_us = network.now_us
        for node_id, setpoint in zip(nodes, setpoints_ma):
            rpdo = nodes[node_id].rpdo[1]
            rpdo[0x6040].raw = 0x000F
            rpdo[0x2030].raw = setpoint
            rpdo.transmit()
        network.sync.transmit()
        network.run_until(start_us + 2000)
        snapshots.append(tuple(_drive_snapshot(d) for d in drives))
    network.disconnect()
    return cosim.history(), snapshots, counted[0], writes, marks


def _drive_snapshot(drive: EposDrive) -> tuple[Any, ...]:
    """What the quiet ticks hand back, floats as their bits."""
    floats = (
        drive.motor.current_a, drive.motor.omega_rad_s, drive.motor.angle_rad, drive.current_averager.current_a,
        drive.current_controller.integrator_v, drive.i2t.mean_square_a2, drive.current_sample_a,
        drive.current_demand_a, drive.regulator_demand_a, drive._current_limit_a, drive.motor_torque_nm,
    )  # fmt: skip
    return (
        np.array(floats).tobytes(), drive.current_controller.saturated, drive.power_stage.saturated,
        drive.i2t.active, drive._next_tick_us, drive.state_machine.state,
    )  # fmt: skip


def test_gains_and_limits_changed_over_sdo_between_stretches_give_the_same_bits() -> None:
    plain_history, plain, none, _, _ = _retuned_run(False)
    history, fast, quiet_ticks, writes, marks = _retuned_run(True)
    assert none == 0 and quiet_ticks > 0.5 * 45 * 20
    assert fast == plain
    for name in ("t_us", "q", "qd", "motor_torque_nm", "joint_torque"):
        np.testing.assert_array_equal(getattr(history, name), getattr(plain_history, name), err_msg=name)
    # Each drive wrote its constants again in the stretches after each retuning, and only a few times in all
    # (its first stretch, the configuration, the I2t decay at its first powered stretch): not at every stretch.
    for node in (1, 2, 3):
        times = [t for n, t in writes if n == node]
        assert len(times) <= 6
        for mark in marks:
            assert any(mark < t < mark + 2000 for t in times)
