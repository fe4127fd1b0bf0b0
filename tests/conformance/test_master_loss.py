"""Loss of the master in every emulated mode: the drive watches the host's heartbeat (0x1016) or its node
guarding (0x100C x 0x100D); when it stops, the drive raises EMCY 0x8130 (error register 0x11) at the
exact end of the configured time, ramps the motor down with 0x6085 and ends in Fault (reference 6.4, 6.6,
5.4: "CAN life guard error", quick-stop class).

Each mode is brought into motion over SDO by python canopen while the host produces its heartbeat every
20 ms (node 100, 0x764); then the host falls silent. The consumer time is 50 ms: the EMCY goes out in the
tick 50 ms after the last heartbeat was received. The quick-stop deceleration is 20000 rpm/s, so from
the speeds used (< 2000 rpm) the ramp takes < 100 ms; the drive must be in Fault with the shaft at rest
by the end of the ramp plus 30 ms (the ramp has ended only once 0x606C reads 0, i.e. the shaft is within
one count per millisecond of rest; the velocity loop needs a few tens of ms to settle that far).
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from .motion import MotionBench, rpm

MASTER_NODE = 100
HEARTBEAT_ID = 0x700 + MASTER_NODE
HEARTBEAT_PERIOD_US = 20_000
CONSUMER_MS = 50
QUICK_STOP_RPM_S = 20_000
EMCY_ID = 0x81


class Host:
    """The host's cyclic work: its heartbeat every 20 ms, and per millisecond what the mode needs."""

    def __init__(self, bench: MotionBench, per_ms: Callable[[int], None] | None = None) -> None:
        self.bench = bench
        self.per_ms = per_ms
        self.ms = 0
        self.last_heartbeat_us = 0

    def run(self, duration_ms: int, *, heartbeat: bool = True) -> None:
        net = self.bench.bench.network
        for _ in range(duration_ms):
            used_us = 0
            if heartbeat and self.ms % (HEARTBEAT_PERIOD_US // 1000) == 0:
                self.last_heartbeat_us = net.now_us  # received and dispatched in this tick
                net.send_message(HEARTBEAT_ID, b"\x05")  # runs one 100 us tick
                used_us += 100
            if self.per_ms is not None:
                before = net.now_us
                self.per_ms(self.ms)
                used_us += net.now_us - before
            self.ms += 1
            net.run_for(1000 - used_us)


def _current(bench: MotionBench) -> Host:
    bench.write(0x2030, 0, 300)  # spins the free shaft up
    return Host(bench)


def _velocity(bench: MotionBench) -> Host:
    bench.write(0x206B, 0, 1000)
    return Host(bench)


def _position(bench: MotionBench) -> Host:
    # The host streams 0x2062 at 1 kHz: 20 qc/ms = 600 rpm.
    def per_ms(ms: int) -> None:
        bench.node.sdo[0x2062].raw = 20 * ms

    return Host(bench, per_ms)


def _profile_position(bench: MotionBench) -> Host:
    bench.write(0x6081, 0, 1000)
    bench.write(0x607A, 0, 1_000_000)
    bench.write(0x6040, 0, 0x001F)
    return Host(bench)


def _profile_velocity(bench: MotionBench) -> Host:
    bench.write(0x60FF, 0, 1000)
    bench.write(0x6040, 0, 0x000F)
    return Host(bench)


def _homing(bench: MotionBench) -> Host:
    # Current threshold, positive speed (-3) on a free shaft without an end stop: it searches forever.
    bench.write(0x6098, 0, -3)
    bench.write(0x6099, 1, 1000)
    bench.write(0x609A, 0, 2000)  # J a / kt = 0.11 A: below the 500 mA threshold of 0x2080
    bench.write(0x6040, 0, 0x001F)
    return Host(bench)


def _interpolated_position(bench: MotionBench) -> Host:
    # PVT points 100 ms apart at a constant 600 rpm (20 qc/ms): 2000 qc per segment.
    bench.write(0x60C4, 6, 1)
    for n in range(20):
        record = (2000 * n) & 0xFFFFFFFF | (600 << 32) | (100 << 56)
        bench.node.sdo[0x20C1].raw = record
    bench.write(0x6040, 0, 0x001F)
    return Host(bench)


MODES: dict[int, Callable[[MotionBench], Host]] = {
    -3: _current,
    -2: _velocity,
    -1: _position,
    1: _profile_position,
    3: _profile_velocity,
    6: _homing,
    7: _interpolated_position,
}


def _arm_heartbeat_consumer(bench: MotionBench) -> None:
    bench.write(0x1016, 1, (MASTER_NODE << 16) | CONSUMER_MS)


@pytest.mark.parametrize("mode", list(MODES))
def test_heartbeat_loss_raises_0x8130_and_stops_the_motor_within_the_ramp_time(mode: int) -> None:
    bench = MotionBench(mode, ((0x6085, 0, QUICK_STOP_RPM_S),))
    try:
        _arm_heartbeat_consumer(bench)
        bench.enable()
        host = MODES[mode](bench)
        host.run(400)
        drive = bench.drive
        net = bench.bench.network
        assert 300 < abs(rpm(drive.motor.omega_rad_s)) < 2000  # moving when the master goes
        # The heartbeat stops; the host's set-point stream (position mode) goes on: the drive must stop anyway.
        t_loss = host.last_heartbeat_us + CONSUMER_MS * 1000
        speed0 = 0.0
        while net.now_us <= t_loss:
            speed0 = abs(drive.velocity_meter.rpm)  # the speed the ramp starts from
            assert bench.bench.frames_from(EMCY_ID) == []
            host.run(1, heartbeat=False)
        assert [(f.data, f.timestamp_us) for f in bench.bench.frames_from(EMCY_ID)] == [
            (bytes([0x30, 0x81, 0x11, 0, 0, 0, 0, 0]), t_loss)
        ]
        ramp_us = speed0 / QUICK_STOP_RPM_S * 1e6
        deadline = t_loss + int(ramp_us) + 30_000
        while drive.state_machine.state.name != "FAULT" and net.now_us < deadline + 100_000:
            host.run(1, heartbeat=False)
        t_fault = net.now_us  # within 1 ms after the transition to Fault
        print(f"mode {mode}: {speed0:.0f} rpm, heartbeat lost at {t_loss} us, Fault after "
              f"{(t_fault - t_loss) / 1000:.1f} ms (ramp {ramp_us / 1000:.1f} ms)")
        assert t_fault <= deadline
        assert t_fault - t_loss >= ramp_us  # it did ramp: not a cut of the power stage
        assert abs(rpm(drive.motor.omega_rad_s)) < 30  # within one 0x606C count of rest when power goes
        node = bench.node
        assert node.sdo[0x1003][1].raw == 0x8130 and node.sdo[0x1001].raw == 0x11
        assert drive.state_machine.transition_log[-2:] == (17, 18)  # fault reaction with the ramp, then Fault
        assert node.sdo[0x6041].raw & 0x417F == 0x0108
        if mode == 7:
            assert node.sdo[0x20C4][1].raw & 0x8000 == 0  # IP mode no longer active
        # The reset is accepted (the lost master is an event, not a persisting cause).
        bench.write(0x6040, 0, 0x0000)
        bench.write(0x6040, 0, 0x0080)
        bench.run_for(1000)
        assert bench.node.sdo[0x6041].raw == 0x0140
    finally:
        bench.close()


def test_life_guarding_loss_raises_0x8130_and_quick_stops() -> None:
    bench = MotionBench(3, ((0x6085, 0, QUICK_STOP_RPM_S), (0x100C, 0, 20), (0x100D, 0, 3)))
    try:
        bench.write(0x60FF, 0, 1000)
        bench.enable()
        bench.write(0x6040, 0, 0x000F)
        net = bench.bench.network
        last_rtr_us = 0
        for _ in range(20):  # the master guards every 20 ms
            last_rtr_us = net.now_us
            net.send_message(0x701, b"", remote=True)
            net.run_for(19_900)
        answers = bench.bench.frames_from(0x701)[1:]  # after the boot-up frame
        assert len(answers) == 20 and {f.data[0] & 0x7F for f in answers} == {0x7F}  # pre-operational
        assert [f.data[0] & 0x80 for f in answers[:4]] == [0x00, 0x80, 0x00, 0x80]  # the toggle bit
        bench.run_for(300_000)
        emcy = bench.bench.frames_from(EMCY_ID)
        # Life time = 20 ms x 3: the error in the tick 60 ms after the last guarding request.
        assert [(f.data, f.timestamp_us) for f in emcy] == [
            (bytes([0x30, 0x81, 0x11, 0, 0, 0, 0, 0]), last_rtr_us + 60_000)
        ]
        assert bench.drive.state_machine.transition_log[-2:] == (17, 18)
        assert bench.node.sdo[0x6041].raw == 0x0108
    finally:
        bench.close()
