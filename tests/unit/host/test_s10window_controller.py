"""The host's look-ahead window (``LockstepNetwork.look_ahead``) against the cycle without it, to the bit.

``CyclicController.run`` without a progress callback opens a window at each SYNC (step 1): the simulation runs on to
the next period in the SYNC's run, the RxPDOs of step 5 reach the drives late (they only latch them). With a progress
callback it does not. Everything the two runs record must be the same: the controller's record, the
co-simulation's history, the frames the host sent and received (identifiers, data, stamps) and a tap's frames, in
order; also when a drive makes frames in the middle of a period (a heartbeat, which another drive consumes).
"""

from __future__ import annotations

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from canopen_dict import eds_path
from epos import EposDrive, MotorParameters
from hil.cosim import CoSimulation, CoupledPlant, seed003_coupling
from hil.host import control_laws as cl
from hil.host.controller import CyclicController
from hil.host.lockstep import LockstepLookAheadError, LockstepNetwork
from hil.host.trajectories import QuinticMove
from hil.scheduler import Scheduler
from plant.rehab_platform import RehabPlatform

MOTOR = MotorParameters.maxon_148867()


def _platform(
    heartbeat: bool,
    phase_us: int = 200,
    async_rx: bool = False,
    network_class: type[LockstepNetwork] = LockstepNetwork,
) -> tuple[CyclicController, CoSimulation, list]:
    plant = RehabPlatform()
    coupling = seed003_coupling()
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, coupling, plant, q0=plant.home_configuration(), clamped=True, record=True)
    cosim.quiet_ticks = True  # quiet stretches also with EPOS_HIL_NO_JIT (the Python kernel): the window's case
    network = network_class(cosim.make_scheduler())
    network.run_for(100)
    nodes = []
    for n in (1, 2, 3):
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x60F6][1].raw = 644
        node.sdo[0x60F6][2].raw = 2236
        nodes.append(node)
    if heartbeat:
        # Node 2 beats every 3 ms from a tick that is no whole millisecond (the write's), node 1 watches it (its
        # frames are more than latched there), node 3 every 2 ms.
        nodes[0].sdo[0x1016][1].raw = (2 << 16) | 50
        nodes[1].sdo[0x1017].raw = 3
        network.run_for(300)
        nodes[2].sdo[0x1017].raw = 2
    model = CoupledPlant(RehabPlatform(plant.params), coupling, MOTOR.rotor_inertia_kg_m2)
    law = cl.ComputedTorqueIntegral(model, cl.SEED003_EQ98, period_s=1e-3)
    trajectory = QuinticMove(tuple(plant.home_pose), (0.05, 0.03, 0.6), duration_s=0.05)
    controller = CyclicController(network, nodes, law, trajectory, coupling, period_us=1000, motors=MOTOR)
    controller.configure(home_q=plant.home_configuration())
    if async_rx:
        # Node 2 takes node 1's first TxPDO (a SYNC's) as an asynchronous RxPDO: more than a latch, so that the SYNC's
        # tick ends its stretch (it writes 0x2078:01, the digital outputs, which nothing here reads).
        network.nmt.state = "PRE-OPERATIONAL"
        rx = nodes[1].sdo
        rx[0x1403][1].raw = 0x80000000 | 0x181
        rx[0x1603][0].raw = 0
        rx[0x1603][1].raw = 0x20780110
        rx[0x1603][0].raw = 1
        rx[0x1403][2].raw = 255
        rx[0x1403][1].raw = 0x181
        network.nmt.state = "OPERATIONAL"
    # The SYNCs phase_us after a whole millisecond (0: at one, the drives' 1 kHz tick, which ends a stretch).
    network.run_for((phase_us - network.now_us) % 1000)
    cosim.release()
    tapped: list = []
    network.taps.append(tapped.append)
    return controller, cosim, tapped


def _frames(frames: list) -> list[tuple[int, bytes, int]]:
    return [(f.can_id, bytes(f.data), f.timestamp_us) for f in frames]


def _run(heartbeat: bool, window: bool, cycles: int, phase_us: int = 200, async_rx: bool = False) -> dict:
    controller, cosim, tapped = _platform(heartbeat, phase_us, async_rx)
    network = controller.network
    stretches: list[tuple[int, int]] = []
    quiet = cosim.run_quiet_ticks

    def counted(now_us: int, max_ticks: int, *args: object) -> int:
        ran = quiet(now_us, max_ticks, *args)
        stretches.append((now_us, ran))
        return ran

    cosim.run_quiet_ticks = counted  # type: ignore[method-assign]
    sent_from, received_from = len(network.sent), len(network.received)
    record = controller.run(cycles=cycles, progress=None if window else (lambda done, total: None))
    history = cosim.history()
    return {
        "record": {name: np.asarray(value).tobytes() for name, value in record.as_dict().items()},
        "history": (history.q.tobytes(), history.qd.tobytes(), history.motor_torque_nm.tobytes()),
        "sent": _frames(network.sent[sent_from:]),
        "received": _frames(network.received[received_from:]),
        "tapped": _frames(tapped),
        "now_us": network.now_us,
        "scheduler_now_us": network.scheduler.now_us,
        "stretches": stretches,
        "ignored": [d.frames_ignored for d in cosim.drives],
        "drives_received": [d.heartbeat_consumer.deadlines_us.copy() for d in cosim.drives],
        "outputs": [d.store.get(0x2078, 1) for d in cosim.drives],
    }


@pytest.mark.parametrize(
    ("heartbeat", "phase_us"), [(False, 200), (False, 0), (True, 200)], ids=["rehab", "rehab-whole-ms", "heartbeats"]
)
def test_the_window_gives_the_same_bits_as_the_cycle_without_it(heartbeat: bool, phase_us: int) -> None:
    cycles = 60
    ahead = _run(heartbeat, window=True, cycles=cycles, phase_us=phase_us)
    plain = _run(heartbeat, window=False, cycles=cycles, phase_us=phase_us)
    for key in ("record", "history", "sent", "received", "tapped", "now_us", "scheduler_now_us", "ignored",
                "drives_received", "outputs"):  # fmt: skip
        assert ahead[key] == plain[key], key
    # The window did run ahead: fewer stretches, the SYNC's tick at the start of a longer one.
    syncs = {t for can_id, _, t in plain["sent"] if can_id == 0x080}
    if phase_us == 0:  # the SYNC's tick ends a millisecond, and so its stretch
        return
    assert len(ahead["stretches"]) < len(plain["stretches"])
    assert sum(1 for t, ran in ahead["stretches"] if t in syncs and ran > 1) > cycles // 3
    assert not any(t in syncs and ran > 1 for t, ran in plain["stretches"])
    if heartbeat:
        heartbeats = [f for f in plain["received"] if f[0] in (0x702, 0x703)]
        assert len(heartbeats) >= cycles // 3
        # many in the middle of a period (not at a SYNC's tick nor at the next), so that the window runs into them
        phase = min(syncs) % 1000
        assert sum(1 for _, _, t in heartbeats if (t - phase) % 1000 >= 200) >= cycles // 6


def test_a_sync_frame_another_drive_does_more_with_ends_the_syncs_stretch() -> None:
    cycles = 30
    ahead = _run(False, window=True, cycles=cycles, async_rx=True)
    plain = _run(False, window=False, cycles=cycles, async_rx=True)
    for key in ("record", "history", "sent", "received", "tapped", "now_us", "scheduler_now_us", "ignored",
                "outputs"):  # fmt: skip
        assert ahead[key] == plain[key], key
    syncs = {t for can_id, _, t in plain["sent"] if can_id == 0x080}
    assert sum(1 for t, ran in ahead["stretches"] if t in syncs) > cycles // 2
    assert not any(t in syncs and ran > 1 for t, ran in ahead["stretches"])
    assert ahead["outputs"][1] != 0  # node 2 did take node 1's TxPDO in


def test_the_window_goes_past_the_syncs_tick_in_one_stretch() -> None:
    ahead = _run(False, window=True, cycles=20)
    plain = _run(False, window=False, cycles=20)
    # Without the window a cycle's SYNC runs one tick on its own; with it, it starts a stretch of several.
    assert sum(1 for _, ran in plain["stretches"] if ran == 1) > sum(1 for _, ran in ahead["stretches"] if ran == 1)
    assert len(ahead["stretches"]) <= 2 * 20 + 2


def test_a_broken_promise_raises_and_the_run_stops_safely() -> None:
    controller, cosim, _ = _platform(False)
    network = controller.network
    law = controller.law
    update = law.update
    calls = [0]

    def breaking(*args: object) -> object:
        calls[0] += 1
        if calls[0] == 5:  # inside the window of the fifth cycle: a frame the drives do more with than latch
            network.send_message(0x601, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]))
        return update(*args)

    law.update = breaking  # type: ignore[method-assign]
    with pytest.raises(LockstepLookAheadError, match="look-ahead window"):
        controller.run(cycles=10)
    # The window is closed: the host's time is the simulation's again, and the safe stop's SYNC went out.
    assert network.now_us == network.scheduler.now_us
    assert network.sent[-1].can_id == 0x080
    assert len(controller.record) == 4
    # The refused frame was not sent.
    assert all(f.can_id != 0x601 for f in network.sent[-10:])


def test_the_window_keeps_the_hosts_time() -> None:
    controller, cosim, _ = _platform(False)
    network = controller.network
    controller.start()
    start = network.now_us
    seen: list[tuple[int, int]] = []
    network.look_ahead(start + 1000)
    network.sync.transmit()
    seen.append((network.now_us, network.scheduler.now_us))
    # the host is where the SYNC's run leaves it; the simulation has run on to the window's end
    assert seen[-1] == (start + 100, start + 1000)
    with network.deferred(start + 1000):
        for drive in controller._pdos:
            drive.send(0)
    assert network.sent[-1].timestamp_us == start + 100
    assert network.now_us == network.scheduler.now_us == start + 1000
    with pytest.raises(RuntimeError, match="deferred"):
        with network.deferred():
            network.look_ahead(start + 2000)


def test_look_ahead_checks_its_time_and_does_nothing_on_a_timed_medium() -> None:
    from hil.bus.simbus import SimBus

    network = LockstepNetwork(Scheduler([EposDrive(1)], medium=SimBus()))
    network.run_for(1000)
    network.look_ahead(5000)  # nothing special
    network.send_message(0x080, b"")
    assert network.now_us == network.scheduler.now_us < 5000
    ideal = LockstepNetwork(Scheduler([EposDrive(1)]))
    ideal.run_for(1000)
    with pytest.raises(ValueError, match="before now_us"):
        ideal.look_ahead(500)
    with pytest.raises(ValueError, match="whole number"):
        ideal.look_ahead(1050)


def test_the_run_ahead_stops_after_a_drives_frame_and_goes_on_when_the_host_catches_up() -> None:
    # A drive's frame in the middle of the window (a heartbeat): the run ahead stops after its tick, so that it reaches
    # the other drives after the host's RxPDOs (which they are handed late), and the rest runs when the window ends.
    controller, cosim, _ = _platform(True)
    network = controller.network
    scheduler = network.scheduler
    runs: list[tuple[int, int, int]] = []
    inner = scheduler.run_ahead

    def counted(t_us: int, hold_from_us: int) -> None:
        inner(t_us, hold_from_us)
        runs.append((t_us, hold_from_us, scheduler.now_us))

    scheduler.run_ahead = counted  # type: ignore[method-assign]
    sent_from = len(network.received)
    controller.run(cycles=30)
    made = {f.timestamp_us for f in network.received[sent_from:] if f.can_id in (0x702, 0x703)}
    early = [(t, hold, now) for t, hold, now in runs if now < t]
    assert early and all(now - scheduler.tick_us in made and now - scheduler.tick_us >= hold for _, hold, now in early)
    assert all(now == t for t, _, now in runs if now - scheduler.tick_us not in made)


def _manual_cycles(window: bool, waits_us: tuple[int, ...]) -> dict:
    # Cycles written out: SYNC, a wait inside the period (run_for, run_until), the RxPDOs one by one, then on to
    # the next period, with the promise or without.
    controller, cosim, tapped = _platform(True)
    network = controller.network
    controller.start()
    sent_from, received_from = len(network.sent), len(network.received)
    times: list[int] = []
    for k in range(24):
        start = network.now_us
        if window:
            network.look_ahead(start + 1000)
        network.sync.transmit()
        times.append(network.now_us)
        wait = waits_us[k % len(waits_us)]
        if wait:
            network.run_for(wait)
            times.append(network.now_us)
        for j, drive in enumerate(controller._pdos):
            drive.send(10 * k + j)  # one send each: its response time inside the window
            times.append(network.now_us)
        if k % 2:
            network.run_until(start + 1000)
        else:
            with network.deferred(start + 1000):
                pass
        times.append(network.now_us)
    # The drives take the frames handed to them late in at their next tick (until then their count of ignored
    # frames lags): one more.
    network.run_for(100)
    history = cosim.history()
    return {
        "sent": _frames(network.sent[sent_from:]),
        "received": _frames(network.received[received_from:]),
        "tapped": _frames(tapped),
        "history": (history.q.tobytes(), history.motor_torque_nm.tobytes()),
        "times": times,
        "ignored": [d.frames_ignored for d in cosim.drives],
    }


def test_waits_and_single_sends_inside_the_window_keep_the_hosts_times_and_the_frames_order() -> None:
    waits = (0, 300, 500, 100)
    ahead = _manual_cycles(True, waits)
    plain = _manual_cycles(False, waits)
    for key in ("sent", "received", "tapped", "history", "times", "ignored"):
        assert ahead[key] == plain[key], key
