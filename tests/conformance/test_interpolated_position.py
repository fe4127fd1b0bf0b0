"""Interpolated position mode (7): PVT records written by python canopen to 0x20C1, checked against an
independent cubic Hermite evaluation, and the shaft against the position loop's linear model.

- The demand (0x6062 and the regulator's exact demand) at sample k after the start is the Hermite
  polynomial of the segment containing k ms, built from the records' integer qc / rpm / ms values
  (float rounding only: 1e-6 qc).
- The demand passes every PVT point exactly at its time (sum of the earlier segments' times).
- The shaft follows the position loop's model fed with that demand within the encoder quantisation's
  worst case (the bound test_position_modes uses), i.e. within the encoder's resolution of the model.
- Buffer errors (reference 4.8): underflow, overflow, velocity above 0x607F: EMCY 0xFF0C, the 0x20C4:01
  error bit, the trajectory aborted and the drive in Fault; a fault reset and re-enabling clear it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from .motion import RAD_PER_QC, MotionBench, first
from .test_position_modes import BOUND_THETA, FLOAT_SLACK, model_response

QC_PER_TURN = 2000
EMCY_ID = 0x81


def record_value(position_qc: int, velocity_rpm: int, time_ms: int) -> int:
    """0x20C1 as UINT64: bits 0-31 position (INT32), 32-55 velocity (INT24), 56-63 time (UINT8)."""
    return (position_qc & 0xFFFFFFFF) | ((velocity_rpm & 0xFFFFFF) << 32) | ((time_ms & 0xFF) << 56)


def hermite_qc(points: list[tuple[int, int, int]], t_ms: np.ndarray) -> np.ndarray:
    """Reference PVT interpolation (qc) at times t_ms after the first point; the last point holds."""
    out = np.empty(len(t_ms))
    starts = np.cumsum([0] + [p[2] for p in points[:-1]])
    for i, t in enumerate(t_ms):
        n = int(np.searchsorted(starts, t, side="right")) - 1
        if n >= len(points) - 1:
            out[i] = points[-1][0]
            continue
        (p0, v0, dt), (p1, v1, _) = points[n], points[n + 1]
        big_t = dt * 1e-3
        m0 = v0 / 60 * QC_PER_TURN * big_t
        m1 = v1 / 60 * QC_PER_TURN * big_t
        s = (t - starts[n]) / dt
        out[i] = ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * m0
                  + (-2 * s**3 + 3 * s**2) * p1 + (s**3 - s**2) * m1)
    return out


def _cosine_move(distance_qc: int = 4000, segments: int = 8, segment_ms: int = 100) -> list[tuple[int, int, int]]:
    """Points of p(t) = D (1 - cos(pi t / T)) / 2, velocities rounded to whole rpm, ending with time 0."""
    total_s = segments * segment_ms * 1e-3
    points = []
    for n in range(segments + 1):
        t = n * segment_ms * 1e-3
        p = round(distance_qc * (1 - math.cos(math.pi * t / total_s)) / 2)
        v_qc_s = distance_qc * math.pi / (2 * total_s) * math.sin(math.pi * t / total_s)
        points.append((p, round(v_qc_s / QC_PER_TURN * 60), segment_ms if n < segments else 0))
    return points


def _load(bench: MotionBench, points: list[tuple[int, int, int]]) -> None:
    for p, v, t in points:
        bench.node.sdo[0x20C1].raw = record_value(p, v, t)


def _status(bench: MotionBench) -> int:
    return int(bench.node.sdo[0x20C4][1].raw)


def test_pvt_run_follows_the_hermite_spline_and_the_loop_model() -> None:
    bench = MotionBench(7)
    try:
        bench.enable()
        points = _cosine_move()
        bench.write(0x60C4, 6, 1)  # enable the buffer
        _load(bench, points)
        assert bench.node.sdo[0x60C4][4].raw == 9 and bench.node.sdo[0x60C4][2].raw == 55  # used / free
        assert _status(bench) & 0xC000 == 0x4000  # buffer enabled, IP mode not yet active
        bench.align(1)
        bench.write(0x6040, 0, 0x001F)  # enable IP mode
        record = bench.record(1000)
        t_ms = np.arange(len(record))
        demand_qc = np.asarray(record.position_demand_rad) / RAD_PER_QC
        expected = hermite_qc(points, t_ms)
        assert np.abs(demand_qc - expected).max() <= 1e-6
        assert np.abs(record.array("position_demand_qc") - expected).max() <= 0.5 + 1e-6  # 0x6062, rounded
        for n, (p, _, _) in enumerate(points):
            assert demand_qc[100 * n] == pytest.approx(p, abs=1e-9)  # each point at its time
        sw = record.array("statusword")
        assert all(int(x) & 0x1000 for x in sw[:800]) and not sw[800] & 0x1000  # IP mode active until the end
        assert sw[-1] & 0x0400  # target reached once it has ended
        theta_model, _ = model_response(demand_qc * RAD_PER_QC)
        deviation = np.abs(record.array("angle_rad") - theta_model).max()
        print(f"IPM cosine move: max |drive - model| {deviation / RAD_PER_QC:.2f} qc (bound "
              f"{BOUND_THETA / RAD_PER_QC:.2f}); max following error "
              f"{np.abs(record.array('following_error_qc')).max()} qc; end at {record.position_qc[-1]} qc")
        assert deviation <= BOUND_THETA + FLOAT_SLACK
        assert abs(record.position_qc[-1] - points[-1][0]) <= 2
        assert bench.node.sdo[0x60C4][4].raw == 0 and bench.bench.frames_from(EMCY_ID) == []
    finally:
        bench.close()


def test_underflow_error_when_the_buffer_runs_empty() -> None:
    bench = MotionBench(7)
    try:
        bench.enable()
        bench.write(0x60C4, 6, 1)
        _load(bench, [(0, 0, 50), (500, 600, 50), (1500, 600, 50)])  # no end point follows
        bench.align(1)
        bench.write(0x6040, 0, 0x001F)
        record = bench.record(200, stop=lambda r: r.statusword[-1] & 0x0008 != 0)
        # Segments 0 and 1 run; at 100 ms the third point would start a segment whose end is missing.
        k = first(0x0008, record.statusword)
        assert k == 100
        frames = bench.bench.frames_from(EMCY_ID)
        assert [(f.data, f.timestamp_us) for f in frames] == [(bytes([0x0C, 0xFF, 0x81, 0, 0, 0, 0, 0]),
                                                              record.tick_us[k])]
        assert bench.node.sdo[0x1003][1].raw == 0xFF0C
        assert _status(bench) & 0x8F00 == 0x0100  # underflow error, IP mode no longer active
        assert bench.node.sdo[0x6041].raw & 0x006F == 0x0008  # Fault ("disable" class)
        bench.write(0x6040, 0, 0x0080)
        bench.run_for(1000)
        assert bench.node.sdo[0x6041].raw == 0x0140
        bench.write(0x60C4, 6, 0)  # clear the buffer (and its error bits)
        assert _status(bench) == 0
    finally:
        bench.close()


def test_overflow_error_on_the_65th_record() -> None:
    bench = MotionBench(7)
    try:
        bench.enable()
        bench.write(0x60C4, 6, 1)
        for n in range(64):
            bench.node.sdo[0x20C1].raw = record_value(n, 0, 10)
        assert bench.node.sdo[0x60C4][2].raw == 0 and _status(bench) & 0x0302 == 0x0002  # full: warning only
        assert bench.bench.frames_from(EMCY_ID) == []
        bench.node.sdo[0x20C1].raw = record_value(64, 0, 10)
        bench.run_for(1000)
        assert [f.data for f in bench.bench.frames_from(EMCY_ID)] == [bytes([0x0C, 0xFF, 0x81, 0, 0, 0, 0, 0])]
        assert _status(bench) & 0x0200 and bench.node.sdo[0x60C4][4].raw == 64  # the record was dropped
        assert bench.node.sdo[0x6041].raw & 0x006F == 0x0008
    finally:
        bench.close()


def test_velocity_error_above_0x607f() -> None:
    bench = MotionBench(7, ((0x607F, 0, 1000),))
    try:
        bench.enable()
        bench.write(0x60C4, 6, 1)
        # 1500 rpm = 50 qc/ms: a segment of 100 ms covers 5000 qc.
        _load(bench, [(0, 1500, 100), (5000, 1500, 100), (10000, 0, 0)])
        bench.align(1)
        bench.write(0x6040, 0, 0x001F)
        record = bench.record(50, stop=lambda r: r.statusword[-1] & 0x0008 != 0)
        assert first(0x0008, record.statusword) == 0  # the first sample already asks 1500 rpm
        assert _status(bench) & 0x0F00 == 0x0400  # velocity error
        assert [f.data[:3] for f in bench.bench.frames_from(EMCY_ID)] == [bytes([0x0C, 0xFF, 0x81])]
    finally:
        bench.close()


def test_bit_4_low_interrupts_the_trajectory_and_ramps_down() -> None:
    bench = MotionBench(7, ((0x6084, 0, 10000),))
    try:
        bench.enable()
        bench.write(0x60C4, 6, 1)
        _load(bench, [(20 * 100 * n, 600, 100) for n in range(20)])  # 600 rpm for 2 s
        bench.write(0x6040, 0, 0x001F)
        bench.run_for(500_000)
        assert bench.node.sdo[0x6041].raw & 0x1000
        bench.write(0x6040, 0, 0x000F)  # bit 4 low: stop
        bench.run_for(200_000)
        sw = bench.node.sdo[0x6041].raw
        assert sw & 0x1400 == 0x0400 and sw & 0x006F == 0x0027  # not active, at rest, still enabled
        assert abs(bench.drive.velocity_meter.rpm) <= 30
        assert bench.bench.frames_from(EMCY_ID) == []
    finally:
        bench.close()


def test_pvt_records_over_an_rxpdo() -> None:
    # RxPDO 1 remapped to the 64-bit 0x20C1 alone (maxon's AddPvtValueToIpmBuffer record), asynchronous.
    bench = MotionBench(7)
    try:
        node = bench.node
        node.rpdo.read()
        rpdo = node.rpdo[1]
        rpdo.clear()
        rpdo.add_variable(0x20C1)
        rpdo.trans_type = 255
        rpdo.enabled = True
        rpdo.save()
        node.nmt.state = "OPERATIONAL"
        bench.enable()
        bench.write(0x60C4, 6, 1)
        points = _cosine_move(distance_qc=2000, segments=4, segment_ms=50)
        for p, v, t in points:
            rpdo[0].raw = record_value(p, v, t)
            rpdo.transmit()
        assert bench.node.sdo[0x60C4][4].raw == len(points)
        bench.align(1)
        bench.write(0x6040, 0, 0x001F)
        record = bench.record(300)
        demand_qc = np.asarray(record.position_demand_rad) / RAD_PER_QC
        assert np.abs(demand_qc - hermite_qc(points, np.arange(len(record)))).max() <= 1e-6
        assert record.statusword[-1] & 0x1400 == 0x0400  # ended: IP mode off, target reached
        bench.run_for(1_000_000)  # the position loop settles (its integral action is slow)
        assert abs(node.sdo[0x6064].raw - 2000) <= 2
    finally:
        bench.close()
