"""Quiet stretches that run through a timed medium's deliveries give the same bits as stepping one by one.

On a simulated bus (``hil.bus.simbus.SimBus``) a 1 ms cycle of the seeds' scenarios has a frame on the wire in
almost every tick. ``Scheduler.run_quiet(through_deliveries=True)`` runs its ticks compiled all the same, as long
as every drive a frame reaches would only count or latch it (``EposDrive.latches_only``). Checked here: the
predicate against what taking a frame in does; whole runs both ways (frames, samples, the host's record), with
faults on the bus and with SDO traffic mid-run; the tick at which a waiting host sees the bus settle; and an
exception from the sink in the middle of a stretch.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

import hil.scenario.run as scenario_run
from canopen_dict import eds_path
from epos import DriveConfig, EposDrive
from epos.frames import CanFrame
from hil.bus.simbus import SimBus
from hil.cosim import CoSimulation, seed003_coupling
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from hil.scenario import load_scenario
from hil.scheduler import Scheduler
from plant.rehab_platform import make_plant

from .cosim_doubles import count_quiet_ticks

# -- the predicate ------------------------------------------------------------------------------------------------


def _drive(nmt: str = "OPERATIONAL", async_rx: bool = False) -> EposDrive:
    """Node 1 enabled in current mode with the synchronous current layout, in NMT state ``nmt``."""
    drive = EposDrive(1, DriveConfig(overcurrent_a=9.0))
    drive.attach_shaft(0.25, 0.0)
    network = LockstepNetwork(Scheduler([drive]))
    node = BaseNode402(1, eds_path())
    network.add_node(node)
    network.run_for(100)
    epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
    epos2.apply_pdo_layout(node, epos2.CURRENT_MODE_SYNC)
    if async_rx:
        node.sdo[0x1400][2].raw = 255  # RxPDO1 asynchronous: applied when it arrives
    epos2.enable(node)
    node.nmt.state = nmt
    network.run_for(200)
    network.disconnect()
    return drive


_FRAMES = {
    "another node's TxPDO": (CanFrame(0x182, bytes(6)), True),
    "another node's RxPDO": (CanFrame(0x202, bytes(4)), True),
    "own RxPDO": (CanFrame(0x201, bytes([0x0F, 0, 0x2C, 0x01])), True),
    "own RxPDO, longer": (CanFrame(0x201, bytes(8)), True),
    "own RxPDO, short": (CanFrame(0x201, bytes(3)), False),
    "own RxPDO, remote": (CanFrame(0x201, b"", rtr=True, dlc=4), True),
    "SYNC": (CanFrame(0x080, b""), False),
    "SYNC with a counter": (CanFrame(0x080, b"\x01"), False),
    "two bytes on the SYNC id": (CanFrame(0x080, b"\x01\x02"), True),
    "NMT": (CanFrame(0x000, bytes([0x01, 0])), False),
    "SDO request": (CanFrame(0x601, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])), False),
    "another node's SDO request": (CanFrame(0x602, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])), True),
    "a heartbeat": (CanFrame(0x705, b"\x05"), False),
    "own TxPDO id, data": (CanFrame(0x181, bytes(6)), False),
    "extended": (CanFrame(0x201, bytes(4), extended=True), True),
    "error frame": (CanFrame(0x000, b"", error=True), True),
    "EMCY of another node": (CanFrame(0x083, bytes(8)), True),
}


def _only_counted_or_latched(build: Callable[[], EposDrive], frame: CanFrame) -> bool:
    """Take ``frame`` in (on a drive from ``build``) and tell whether it left nothing to do: no frame made, no work
    latched for the services, the states as they were (the ignored count and the SYNC buffer may change)."""
    twin = build()
    now = twin.next_deadline_us()
    assert now is not None
    before = (
        twin.nmt.state, twin.state_machine.state, dict(twin.heartbeat_consumer.deadlines_us), twin.store.revision,
    )  # fmt: skip
    out: list[CanFrame] = []
    twin.receive(CanFrame(frame.can_id, frame.data, rtr=frame.rtr, extended=frame.extended, dlc=frame.dlc,
                          error=frame.error, timestamp_us=now))  # fmt: skip
    twin._take_inbound(now, out)
    after = (
        twin.nmt.state, twin.state_machine.state, dict(twin.heartbeat_consumer.deadlines_us), twin.store.revision,
    )  # fmt: skip
    return (
        not out
        and before == after
        and not twin.pdo._latched
        and not twin.sdo.requests_pending
        and not twin.nmt.commands_pending
        and not twin.guarding.rtr_pending
    )


@pytest.fixture(scope="module")
def operational() -> EposDrive:
    return _drive()


@pytest.mark.parametrize("name", list(_FRAMES))
def test_latches_only_in_operational(operational: EposDrive, name: str) -> None:
    frame, expected = _FRAMES[name]
    assert operational.latches_only(frame) is expected
    if expected:  # what it accepts, taking in does no more than count or latch
        assert _only_counted_or_latched(_drive, frame)


def test_latches_only_outside_operational_and_with_an_asynchronous_rxpdo() -> None:
    pre = _drive("PRE-OPERATIONAL")
    assert pre.latches_only(CanFrame(0x080, b""))  # a SYNC without PDOs to send
    assert pre.latches_only(CanFrame(0x201, bytes(4)))  # PDOs are dropped outside Operational
    assert not pre.latches_only(CanFrame(0x601, bytes(8)))
    for frame in (CanFrame(0x080, b""), CanFrame(0x201, bytes(4))):
        assert _only_counted_or_latched(lambda: _drive("PRE-OPERATIONAL"), frame)
    stopped = _drive("STOPPED")
    assert stopped.latches_only(CanFrame(0x201, bytes(4)))  # NMT Stopped: PDOs and SYNC are not even counted
    assert stopped.latches_only(CanFrame(0x080, b""))
    assert _only_counted_or_latched(lambda: _drive("STOPPED"), CanFrame(0x201, bytes(4)))
    # An SDO request is dropped in NMT Stopped too, but the predicate does not look so far: the fixed identifiers
    # (NMT, error control, SDO) always end a stretch, which is only slower.
    assert not stopped.latches_only(CanFrame(0x601, bytes(8)))
    assert not stopped.latches_only(CanFrame(0x000, bytes([0x01, 0])))
    asynchronous = _drive(async_rx=True)
    assert not asynchronous.latches_only(CanFrame(0x201, bytes(4)))  # applied at once: not a latch
    assert not _only_counted_or_latched(lambda: _drive(async_rx=True), CanFrame(0x201, bytes(4)))


# -- whole runs ---------------------------------------------------------------------------------------------------


def _scenario_run(monkeypatch: pytest.MonkeyPatch, name: str, quiet: bool, seconds: float, *overrides: str) -> tuple:
    build = scenario_run.build_machine
    counters: list[list[int]] = []

    def patched(*args, **kwargs):  # type: ignore[no-untyped-def]
        machine = build(*args, **kwargs)
        machine.cosim.quiet_ticks = quiet
        counters.append(count_quiet_ticks(machine.cosim))
        return machine

    monkeypatch.setattr(scenario_run, "build_machine", patched)
    result = scenario_run.run_lockstep(load_scenario(name, list(overrides)), duration_s=seconds)
    monkeypatch.setattr(scenario_run, "build_machine", build)
    assert result.error is None, result.error
    return result, sum(counted[0] for counted in counters)


def _assert_same_run(fast: Any, plain: Any) -> None:
    assert fast.frames == plain.frames  # every frame, its time and its order on the bus
    for key in ("t_s", "q_true", "qd_true", "drive_current_a", "drive_voltage_v"):
        np.testing.assert_array_equal(getattr(fast, key), getattr(plain, key), err_msg=key)
    for key in ("q", "qd", "bus_time_s", "current_setpoint_ma", "position_qc", "statusword", "missing_pdos"):
        np.testing.assert_array_equal(getattr(fast.record, key), getattr(plain.record, key), err_msg=key)


@pytest.mark.parametrize("name", ["rehab3", "delta", "rrr"])
def test_a_1_ms_scenario_on_the_simulated_bus_runs_its_ticks_compiled_with_the_same_bits(
    monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    seconds = 0.12
    plain, none = _scenario_run(monkeypatch, name, False, seconds)
    fast, quiet_ticks = _scenario_run(monkeypatch, name, True, seconds)
    assert none == 0
    # The bus carries a frame in most ticks of the 1 ms cycle; all but the SYNC's tick and the set-up's run
    # compiled now (before, only the few idle ticks at the end of each cycle did: about 5 %).
    assert quiet_ticks > 0.85 * seconds * 1e4
    _assert_same_run(fast, plain)


def test_error_frames_and_delayed_frames_on_the_bus_give_the_same_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    # Error frames reach every drive in the middle of stretches (counted as ignored); delayed frames move the
    # deliveries about (the fault model's draws come from its seeded generator, in the same order both ways).
    faults = [
        "bus.faults.error_frame_rate_hz=400.0",
        "bus.faults.delay_probability=0.05",
        "bus.faults.delay_max_us=300",
        "bus.seed=7",
    ]
    seconds = 0.1
    plain, _ = _scenario_run(monkeypatch, "rehab3", False, seconds, *faults)
    fast, quiet_ticks = _scenario_run(monkeypatch, "rehab3", True, seconds, *faults)
    assert quiet_ticks > 0.5 * seconds * 1e4
    assert any(frame.error for frame in plain.frames)
    _assert_same_run(fast, plain)


def _reconfigured_run(
    quiet: bool, setpoints_ma: tuple[int, int, int] = (300, -250, 900)
) -> tuple[Any, list[CanFrame], list[CanFrame], int]:
    """Seed 003's platform held by three drives on a SimBus at 1 ms, reconfigured over SDO mid-run: the SDO
    requests reach the drives in the middle of what would be a stretch (a delivery a drive does more with).
    A set value above the continuous limit (1.5 A) switches node 3's I2t limit after some 0.1 s: the compiled
    loop stops before that tick, in the middle of a part."""
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, seed003_coupling(), make_plant(), clamped=True)
    cosim.quiet_ticks = quiet
    counted = count_quiet_ticks(cosim)
    network = LockstepNetwork(cosim.make_scheduler(medium=SimBus()))
    nodes = []
    for drive in drives:
        node = BaseNode402(drive.node_id, eds_path())
        network.add_node(node)
        nodes.append(node)
    network.run_for(100)
    for node in nodes:
        node.sdo[0x6410][1].raw = 1500  # continuous current limit, mA
        node.sdo[0x6410][2].raw = 3000  # output (peak) current limit, mA
        node.sdo[0x6410][5].raw = 1  # thermal time constant of the winding, 0.1 s
        epos2.apply_pdo_layout(node, epos2.CURRENT_MODE_SYNC)
        epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
        node.nmt.state = "OPERATIONAL"
        epos2.enable(node, halt=False)
    cosim.release()
    for cycle in range(CYCLES):
        start_us = network.now_us - network.now_us % 1000 + 1000
        network.run_until(start_us)
        if cycle in (10, 25, 150):
            for node in nodes:
                node.sdo[0x60F6][1].raw = 500 + 10 * cycle  # new current gains between the PDOs
        with network.deferred():
            for node, setpoint in zip(nodes, setpoints_ma):
                rpdo = node.rpdo[1]
                rpdo[0x6040].raw = 0x000F
                rpdo[0x2030].raw = setpoint
                rpdo.transmit()
        network.sync.transmit()
    network.run_for(2000)
    frames = list(network.received)
    sent = list(network.sent)
    network.disconnect()
    return cosim.history(), frames, sent, counted[0]


CYCLES = 200


@pytest.mark.parametrize("setpoints_ma", [(300, -250, 900), (300, -250, 2600)], ids=["within", "i2t-switch"])
def test_sdo_traffic_in_the_middle_of_stretches_gives_the_same_bits(setpoints_ma: tuple[int, int, int]) -> None:
    plain_history, plain_frames, plain_sent, none = _reconfigured_run(False, setpoints_ma)
    history, frames, sent, quiet_ticks = _reconfigured_run(True, setpoints_ma)
    assert none == 0 and quiet_ticks > 0.5 * CYCLES * 10
    assert frames == plain_frames and sent == plain_sent  # the host sent at the same instants and got the same
    for name in ("t_us", "q", "qd", "motor_torque_nm", "joint_torque"):
        np.testing.assert_array_equal(getattr(history, name), getattr(plain_history, name), err_msg=name)


# -- the scheduler's bookkeeping ----------------------------------------------------------------------------------


def _held_platform(quiet: bool, sink: Any = None) -> tuple[CoSimulation, Scheduler, list[tuple[int, int]]]:
    """Three drives on a SimBus, booted; ``sink`` replaces the list of (tick, can_id) the sink gets."""
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, seed003_coupling(), make_plant(), clamped=True)
    cosim.quiet_ticks = quiet
    seen: list[tuple[int, int]] = []
    scheduler = cosim.make_scheduler(medium=SimBus())
    scheduler.sink = sink if sink is not None else (lambda frame: seen.append((scheduler.now_us, frame.can_id)))
    scheduler.run_until(1000)  # the boot-ups
    return cosim, scheduler, seen


def _queue_others_pdos(scheduler: Scheduler) -> int:
    """Ten 8-byte frames from the host on COB-IDs no drive looks at; the mark after them."""
    for k in range(10):
        scheduler.inject(CanFrame(0x190 + k, bytes(8)))
    return scheduler.mark()


@pytest.mark.parametrize("quiet", [False, True])
def test_a_waiting_caller_sees_the_bus_settle_at_the_same_tick(quiet: bool) -> None:
    cosim, scheduler, _ = _held_platform(quiet)
    mark = _queue_others_pdos(scheduler)
    counted = count_quiet_ticks(cosim)
    calls = 0
    while not scheduler.settled(mark):  # LockstepNetwork's loop
        if not scheduler.run_quiet(100, through_deliveries=True, settle_mark=mark):
            scheduler.step()
        calls += 1
    reference_cosim, reference, _ = _held_platform(False)
    reference_mark = _queue_others_pdos(reference)
    while not reference.settled(reference_mark):
        reference.step()
    # Ten 8-byte frames (111-130 bits each at 1 Mbit/s) enqueued at 1000 us: the last ends after 2.1 ms and is
    # handed out at the first tick after it; settled() turns true after that tick, both ways.
    assert scheduler.now_us == reference.now_us and 2100 < scheduler.now_us < 2600
    if quiet:
        # Every tick compiled, in stretches that run past one whole millisecond to the next and end where the bus
        # settles: [1000, 2000] (past 1000 us itself), [2100, the tick that settles it].
        assert counted[0] == (scheduler.now_us - 1000) // 100 and calls == 2
    assert cosim.drives[0].frames_ignored == reference_cosim.drives[0].frames_ignored >= 10


def test_an_exception_from_the_sink_in_a_stretch_leaves_the_times_consistent() -> None:
    calls = [0]

    def failing(frame: CanFrame) -> None:
        calls[0] += 1
        if calls[0] == 3:
            raise RuntimeError("host gone")

    results = []
    for quiet in (False, True):
        calls[0] = 0
        cosim, scheduler, _ = _held_platform(quiet)
        counted = count_quiet_ticks(cosim)
        scheduler.sink = failing
        medium = scheduler.medium
        assert medium is not None
        for node_id in (1, 2, 3, 1, 2):  # drives' frames on the bus (their step c), for the sink in turn
            medium.enqueue(CanFrame(0x380 + node_id, bytes(8)), node_id, scheduler.now_us)
        with pytest.raises(RuntimeError, match="host gone"):
            scheduler.run_until(scheduler.now_us + 3000)
        assert scheduler.now_us == cosim.now_us
        assert (counted[0] > 0) is quiet
        results.append((scheduler.now_us, cosim.history().q.tobytes(), [d.frames_ignored for d in cosim.drives]))
    # Stopped at the tick that handed out the third frame, before that tick ran, both ways.
    assert results[0] == results[1]
