"""The drive's protections, each triggered on its own through python canopen in lockstep: the EMCY frame
(code, error register), the 0x1003 entry, the CiA 402 state, and when a fault reset is accepted.

Reference 5.4 gives each code's register bit and reaction class: "disable" errors (0x2310 over-current,
0x3210 / 0x3220 over / under voltage) cut the power stage at once (Fault, 0x0108); "quick stop" errors
(0xFF07 positive limit, 0xFF09 software position limit) ramp down with 0x6085 in Fault Reaction Active
(0x011F) before Fault. 0x1001 carries the code's bit and the generic bit 0 (docs/epos2-choices.md). A
fault reset (controlword bit 7 rising) is refused while the fault's cause persists (reference 4.5,
transition 15), as with a supply still out of its window.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from epos.drive import DriveConfig
from epos.io import SwitchLayout

from .motion import MotionBench, first, rpm

EMCY_ID = 0x81


def _emcy(bench: MotionBench) -> list[tuple[int, int, int]]:
    """(code, error register, timestamp) of every EMCY the drive sent."""
    return [
        (int.from_bytes(f.data[:2], "little"), f.data[2], f.timestamp_us)
        for f in bench.bench.frames_from(EMCY_ID)
    ]


def _assert_emcy(bench: MotionBench, code: int, register: int) -> int:
    """The drive sent exactly one EMCY, with this code and register, in history entry 1; returns its time."""
    frames = bench.bench.frames_from(EMCY_ID)
    assert len(frames) == 1, [f.data.hex() for f in frames]
    assert frames[0].data == code.to_bytes(2, "little") + bytes([register, 0, 0, 0, 0, 0])
    node = bench.node
    assert node.sdo[0x1001].raw == register
    assert node.sdo[0x1003][0].raw == 1 and node.sdo[0x1003][1].raw == code
    return frames[0].timestamp_us


def _fault_reset(bench: MotionBench) -> int:
    """Controlword 0x0000 then 0x0080 (a rising edge of bit 7, as the CERN driver writes it); the statusword."""
    bench.write(0x6040, 0, 0x0000)
    bench.write(0x6040, 0, 0x0080)
    bench.run_for(1000)
    return int(bench.node.sdo[0x6041].raw)


@pytest.mark.parametrize(
    ("volts", "code"),
    [(8.0, 0x3220), (80.0, 0x3210)],
    ids=["under-voltage", "over-voltage"],
)
def test_supply_out_of_window_faults_and_reset_needs_the_supply_back(volts: float, code: int) -> None:
    bench = MotionBench(3)  # profile velocity
    try:
        bench.write(0x60FF, 0, 1000)
        bench.enable()
        bench.write(0x6040, 0, 0x000F)
        bench.run_for(500_000)
        bench.run_for(300)  # off the millisecond grid: the check runs at the next 1 kHz sample
        t_change = bench.bench.network.now_us
        bench.drive.set_supply_voltage(volts)
        bench.run_for(2000)
        t_emcy = _assert_emcy(bench, code, 0x05)  # voltage + generic
        assert t_emcy == math.ceil(t_change / 1000) * 1000  # the first 1 kHz sample after the change
        assert bench.node.sdo[0x6041].raw == 0x0108  # "disable" class: straight to Fault, power off
        assert not bench.drive.state_machine.power_enabled
        # The cause persists: the reset is refused, as often as it is tried; no second EMCY.
        for _ in range(3):
            assert _fault_reset(bench) == 0x0108
        assert bench.drive.fault_persists and len(_emcy(bench)) == 1
        # Back inside the window: the reset is accepted and the 'error reset' EMCY follows.
        bench.drive.set_supply_voltage(24.0)
        bench.run_for(1000)
        assert not bench.drive.fault_persists
        assert _fault_reset(bench) == 0x0140
        assert _emcy(bench)[-1][:2] == (0x0000, 0x00) and bench.node.sdo[0x1001].raw == 0
    finally:
        bench.close()


def test_supply_voltage_refuses_nonsense() -> None:
    bench = MotionBench(3)
    try:
        for bad in (-1.0, math.nan, math.inf):
            with pytest.raises(ValueError, match="supply voltage"):
                bench.drive.set_supply_voltage(bad)
        assert bench.drive.supply_voltage_v == 24.0
    finally:
        bench.close()


def test_over_current_when_the_supply_sags_below_the_back_emf() -> None:
    # 2 A in current mode spins the free shaft up; at 6000 rpm its back-EMF is 19 V. The supply then sags to
    # 11 V (still inside the 10..75 V window): the power stage can no longer hold the current, which swings
    # negative towards (11 - 19) V / 0.3 ohm = -27 A and crosses the 20 A trip level of this drive.
    bench = MotionBench(-3, config=DriveConfig(overcurrent_a=20.0))
    try:
        bench.enable()
        bench.write(0x2030, 0, 2000)
        while rpm(bench.drive.motor.omega_rad_s) < 6000:
            bench.run_for(100)
        peak_a = 0.0
        bench.drive.set_supply_voltage(11.0)
        for _ in range(50):
            bench.run_for(100)
            peak_a = max(peak_a, abs(bench.drive.motor.current_a))  # the winding current the trip compares
            if bench.bench.frames_from(EMCY_ID):
                break
        _assert_emcy(bench, 0x2310, 0x03)  # current + generic
        assert peak_a > 20.0
        assert bench.node.sdo[0x6041].raw == 0x0108 and not bench.drive.state_machine.power_enabled
        assert not bench.drive.power_stage.enabled
        # The cause (the current) ends with the power stage off: the reset is accepted at once.
        assert _fault_reset(bench) == 0x0140
    finally:
        bench.close()


@pytest.mark.parametrize("side", ["max", "min"])
def test_software_position_limit_quick_stops_when_the_demand_leaves_0x607D(side: str) -> None:
    sign = 1 if side == "max" else -1
    limit_qc = sign * 20_000
    writes = ((0x607D, 2 if side == "max" else 1, limit_qc), (0x6081, 0, 3000), (0x6085, 0, 20000))
    bench = MotionBench(1, writes)  # profile position
    try:
        bench.enable()
        bench.align(2)
        bench.write(0x607A, 0, sign * 50_000)
        bench.write(0x6040, 0, 0x001F)
        record = bench.record(1500, stop=lambda r: r.statusword[-1] & 0x0008 != 0 and len(r) > 5)
        demand = record.array("position_demand_qc")
        k = first(0x0008, record.statusword)  # the sample that saw the fault
        # The first sample whose demand is beyond the limit is the one that faults (0x6062 is the rounded
        # demand: the check compares the exact demand, which may pass the limit by less than half a count
        # a sample before the rounded value does).
        beyond = np.flatnonzero(sign * demand > abs(limit_qc) - 0.5)
        assert beyond[0] in (k, k - 1) and sign * demand[k] >= abs(limit_qc)
        t_emcy = _assert_emcy(bench, 0xFF09, 0x81)  # motion error + generic
        assert t_emcy == record.tick_us[k]
        assert record.statusword[k] & 0x417F == 0x011F  # quick-stop ramp of the fault reaction
        bench.run_for(500_000)
        assert bench.node.sdo[0x6041].raw & 0x417F == 0x0108
        # Not persistent: reset at once; then a move back inside the limits runs without a new error.
        assert _fault_reset(bench) == 0x0140
        bench.enable()
        bench.write(0x607A, 0, 0)
        bench.write(0x6040, 0, 0x001F)
        bench.run_for(2_000_000)
        assert bench.node.sdo[0x6041].raw & 0x047F == 0x0437  # enabled, target reached
        assert abs(bench.node.sdo[0x6064].raw) <= 2
        assert len(_emcy(bench)) == 2  # the error and the 'error reset' 0x0000 only
    finally:
        bench.close()


def test_positive_limit_switch_quick_stops_and_the_host_drives_off_it() -> None:
    layout = SwitchLayout(negative_limit_qc=-10_000, positive_limit_qc=10_000)
    bench = MotionBench(3, ((0x6085, 0, 10000),), config=DriveConfig(switches=layout))
    try:
        assert bench.node.sdo[0x2071][1].raw == 0
        bench.write(0x60FF, 0, 600)  # 600 rpm = 20 qc/ms
        bench.enable()
        bench.write(0x6040, 0, 0x000F)
        record = bench.record(1200, stop=lambda r: r.statusword[-1] & 0x0008 != 0)
        k = first(0x0008, record.statusword)
        # Sampled at 1 kHz: the switch is seen at the first sample at or beyond 10000 qc (20 qc a sample).
        assert record.position_qc[k] >= 10_000 > record.position_qc[k - 1]
        _assert_emcy(bench, 0xFF07, 0x81)
        assert bench.node.sdo[0x2071][1].raw == 0x0002  # 0x2071:01 bit 1: positive limit switch
        bench.run_for(300_000)
        assert bench.node.sdo[0x6041].raw == 0x0108
        assert _fault_reset(bench) == 0x0140
        bench.write(0x60FF, 0, -600)
        bench.enable()
        bench.write(0x6040, 0, 0x000F)
        bench.run_for(300_000)
        assert bench.node.sdo[0x6041].raw & 0x006F == 0x0027  # moved off without a new error
        assert bench.node.sdo[0x2071][1].raw == 0 and bench.node.sdo[0x6064].raw < 10_000
        bench.run_for(1_000_000)  # on to the negative switch
        assert bench.drive.state_machine.in_fault
        assert [e[:2] for e in _emcy(bench)] == [(0xFF07, 0x81), (0x0000, 0x00), (0xFF06, 0x81)]
    finally:
        bench.close()


def test_i2t_limits_the_current_without_a_fault() -> None:
    # Reference 4.3 / 10.1: the I2t protection is a *limitation* (statusword bit 11, current held at the
    # continuous limit 0x6410:01), not a fault; the EPOS2 sends no EMCY for it.
    # 2 A demanded against a load of kt x 2 A (the shaft stays at rest, so no back-EMF ramp pulls the
    # current PI off its set-point), continuous limit 1 A, winding time constant 0.1 s: from a cold
    # winding a constant 2 A is allowed for t = -tau ln(1 - Ic^2 / I^2) = 28.77 ms.
    kt = 30.2e-3
    writes = ((0x6410, 1, 1000), (0x6410, 2, 3000), (0x6410, 5, 1))
    bench = MotionBench(-3, writes, config=DriveConfig(load_torque_nm=kt * 2.0))
    try:
        bench.enable()
        bench.write(0x2030, 0, 2000)
        drive = bench.drive
        currents = []
        while not int(drive.store.get(0x6041)) & 0x0800:  # read locally: an SDO read would run a tick
            currents.append(drive.current_sample_a)  # the current the thermal image integrates this tick
            bench.run_for(100)
            assert len(currents) < 1000
        t_trip_s = len(currents) * 1e-4
        ideal_s = -0.1 * math.log(1 - 1 / 4)
        # While the current loop brings the current up to 2 A the winding heats more slowly: the thermal
        # image lags the ideal step by the current-squared deficit sum (I^2 - i^2) T / I^2 (exp weights
        # within 20 % of 1 over the 29 ms, hence the 20 % share in the tolerance), plus one 100 us tick.
        deficit_s = float(np.sum(4.0 - np.square(currents)) * 1e-4 / 4.0)
        print(f"I2t: bit 11 after {t_trip_s * 1e3:.1f} ms; ideal {ideal_s * 1e3:.2f} ms + current-rise lag "
              f"{deficit_s * 1e3:.2f} ms")
        assert abs(t_trip_s - (ideal_s + deficit_s)) <= 0.2 * deficit_s + 1e-4
        bench.run_for(20_000)
        assert drive.current_demand_a == pytest.approx(1.0, abs=1e-9)  # clamped to 0x6410:01
        assert bench.node.sdo[0x6041].raw & 0x086F == 0x0827  # still Operation Enabled, bit 11 set
        assert _emcy(bench) == []
    finally:
        bench.close()
