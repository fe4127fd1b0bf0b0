"""Seed 003's test program (``epos-hil demo``): deterministic CAN traces, the physics of its rows, the CLI.

The demo runs three emulated drives and a python canopen host in lockstep. DESIGN section 3: two
runs of one scenario give the same CAN trace byte for byte. The traces are written with python-can's
writers (through :mod:`hil.recorder`), so they must also parse back with ``can.LogReader`` and
replay with python-can's player.
"""

from __future__ import annotations

import io
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest

from canopen_dict.units import current_i_gain_to_v_per_a_s
from epos import EposDrive
from epos.drive import DriveConfig
from epos.frames import CanFrame
from hil.cli import main
from hil.demo import CURRENT_I_GAIN, CURRENT_SETPOINT_MA, DemoResult, run_demo
from hil.recorder import read_trace, write_trace

REPO_ROOT = Path(__file__).resolve().parents[2]
SUBPROCESS_TIMEOUT_S = 120


@dataclass(frozen=True)
class Runs:
    first: DemoResult
    second: DemoResult
    first_output: str
    log: tuple[Path, Path]  # candump .log of each run, written by run_demo
    asc: tuple[Path, Path]  # Vector .asc of each run's frames, written by hil.recorder


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Runs:
    results = []
    outputs = []
    logs = []
    ascs = []
    for k in (1, 2):
        folder = tmp_path_factory.mktemp(f"demo-run-{k}")
        out = io.StringIO()
        result = run_demo(trace_path=folder / "demo.log", out=out)
        results.append(result)
        outputs.append(out.getvalue())
        logs.append(folder / "demo.log")
        ascs.append(write_trace(result.frames, folder / "demo.asc"))
    return Runs(results[0], results[1], outputs[0], (logs[0], logs[1]), (ascs[0], ascs[1]))


def _key(frame: CanFrame) -> tuple[int, bytes, int, bool]:
    return frame.can_id, frame.data, frame.timestamp_us, frame.rtr


def _message_key(message: can.Message) -> tuple[int, bytes, int, bool]:
    # Both formats write timestamps with 6 decimals: whole microseconds, exactly.
    return message.arbitration_id, bytes(message.data), round(message.timestamp * 1e6), message.is_remote_frame


# -- determinism -----------------------------------------------------------------------------------


def test_two_runs_put_the_same_frames_on_the_bus(runs: Runs) -> None:
    assert len(runs.first.frames) > 500
    assert [_key(f) for f in runs.first.frames] == [_key(f) for f in runs.second.frames]
    assert runs.first.rows == runs.second.rows
    assert runs.first.sim_time_us == runs.second.sim_time_us


def test_candump_traces_of_two_runs_are_byte_identical(runs: Runs) -> None:
    first, second = (p.read_bytes() for p in runs.log)
    assert first and first == second
    assert first.startswith(b"(0.000000) sim 701#00")


def test_asc_traces_of_two_runs_differ_only_in_the_wall_clock_date_line(runs: Runs) -> None:
    first, second = (p.read_text().splitlines() for p in runs.asc)
    assert first[0].startswith("date ") and second[0].startswith("date ")
    assert first[1:] == second[1:]
    assert first[1] == "base hex  timestamps absolute"


def test_asc_traces_of_two_runs_are_byte_identical(runs: Runs) -> None:
    first, second = (p.read_bytes() for p in runs.asc)
    assert first == second


@pytest.mark.parametrize("which", ["log", "asc"])
def test_trace_parses_back_to_the_recorded_frames(runs: Runs, which: str) -> None:
    path = getattr(runs, which)[0]
    messages = read_trace(path)
    assert [_message_key(m) for m in messages] == [_key(f) for f in runs.first.frames]
    assert all(not m.is_extended_id and m.dlc == len(m.data) for m in messages)


# -- the rows: what seed 003's program should see ------------------------------------------------


@dataclass(frozen=True)
class Expected:
    """Steady acceleration of a free shaft under the PI current loop.

    A PI loop following the ramp of the back-EMF k_e w (w' = k_t i / J) keeps a constant error e:
    the integrator must rise as fast as the back-EMF, K_i e = k_e w'. With i = i_d - e this gives
    i = (i_d + k_e tau / (J K_i)) / (1 + k_e k_t / (J K_i)); without load 0.9747 i_d, seed 003's
    final value (487.4 mA for 500 mA). The exact discretisation of the motor and the discrete PI
    keep the same relation at the 100 us sample instants.
    """

    current_ma: float
    accel_rad_s2: float
    limit_time_s: float  # when k_e w + R i reaches the supply voltage
    no_load_rpm: float
    counts_per_turn: int


def _expected(load_torque_nm: float) -> Expected:
    config = DriveConfig(load_torque_nm=load_torque_nm)
    motor = config.motor
    kt, ke, j, r = motor.torque_constant_nm_a, motor.back_emf_v_s_rad, motor.rotor_inertia_kg_m2, motor.resistance_ohm
    ki = current_i_gain_to_v_per_a_s(CURRENT_I_GAIN)
    i_d = CURRENT_SETPOINT_MA * 1e-3
    current = (i_d + ke * load_torque_nm / (j * ki)) / (1.0 + ke * kt / (j * ki))
    accel = (kt * current - load_torque_nm) / j
    limit_time = (config.supply_voltage_v - r * current) / ke / accel
    no_load_rpm = (config.supply_voltage_v / ke - load_torque_nm * r / (kt * ke)) * 60.0 / (2.0 * math.pi)
    return Expected(current * 1e3, accel, limit_time, no_load_rpm, EposDrive(1).encoder.counts_per_turn)


# 0x606C is the difference of two whole-count encoder readings 1 ms apart: one count per ms is 30 rpm
# at 2000 qc/turn, and with both ends truncated a reading lies within 30 rpm of the mean speed over
# that millisecond, either side; the difference of two readings within 60 rpm.
VELOCITY_QUANTUM_RPM = 30
# A least-squares line through readings 0.1 .. 0.8 s that are each off by at most 30 rpm has a slope
# off by at most 30 rpm x sum|t - mean| / sum (t - mean)^2 = 30 x 1.6 / 0.42 = 114 rpm/s, 1.3 % of
# the 8950 rpm/s the free shaft gains.
SLOPE_TOLERANCE = 0.015
# 0x6078 is rounded to whole mA: +-0.5 mA; the discrete PI transient of the step is gone long
# before the first read at 100 ms. 1 mA leaves room for the rounding and nothing else.
CURRENT_TOLERANCE_MA = 1.0


def test_seed_003_expected_value_is_0_9747_of_the_step() -> None:
    assert _expected(0.0).current_ma / CURRENT_SETPOINT_MA == pytest.approx(0.9747, abs=1e-4)


def test_rows_show_487_ma_and_rising_speed_until_the_supply_limit(runs: Runs) -> None:
    rows = runs.first.rows
    assert [r.iteration for r in rows] == list(range(1, 21))
    assert [r.elapsed_us for r in rows] == [k * 100_000 for k in range(1, 21)]
    exp = _expected(0.0)
    assert 0.8 < exp.limit_time_s < 0.9  # the free shaft reaches 24 V during the run, as the help says
    rpm_per_row = exp.accel_rad_s2 * 0.1 * 60.0 / (2.0 * math.pi)  # 895 rpm
    for node in (1, 2):
        free = [r.reading(node) for r in rows if r.elapsed_us * 1e-6 < exp.limit_time_s - 0.02]
        limited = [r.reading(node) for r in rows if r.elapsed_us * 1e-6 > exp.limit_time_s + 0.05]
        assert len(free) == 8 and len(limited) == 12
        for reading in free:
            assert not reading.voltage_limited
            assert abs(reading.current_ma - exp.current_ma) <= CURRENT_TOLERANCE_MA, reading
        speeds = [r.velocity_rpm for r in free]
        assert speeds[0] == pytest.approx(rpm_per_row, rel=0.05)
        for before, after in zip(speeds, speeds[1:]):
            assert abs(after - before - rpm_per_row) <= 2 * VELOCITY_QUANTUM_RPM
        slope = np.polyfit([0.1 * k for k in range(1, len(speeds) + 1)], speeds, 1)[0]
        assert slope == pytest.approx(rpm_per_row * 10, rel=SLOPE_TOLERANCE)
        for k, reading in enumerate(free, start=1):
            angle_rad = 0.5 * exp.accel_rad_s2 * (0.1 * k) ** 2
            assert reading.position_qc == pytest.approx(angle_rad / (2 * math.pi) * exp.counts_per_turn, rel=0.02)
        # At the limit: the no-load speed U / k_e, and no current left to drive a free shaft.
        for reading in limited:
            assert reading.voltage_limited
            assert abs(reading.velocity_rpm - exp.no_load_rpm) <= VELOCITY_QUANTUM_RPM
            assert abs(reading.current_ma) <= 2
        positions = [r.reading(node).position_qc for r in rows]
        assert positions == sorted(positions)


def test_printed_table_and_summary(runs: Runs) -> None:
    lines = runs.first_output.splitlines()
    assert lines[0].startswith("epos-hil demo: seed 003's test program, 500 mA on nodes 1, 2 for 2 s")
    table = [line for line in lines if line[:4].strip().isdigit()]
    assert len(table) == 20
    assert table[0].split()[:3] == ["1", "0.1", "|"]
    assert "487" in table[0] and "0*" in table[-1]
    assert any("supply limit" in line and "Expected" in line for line in lines)
    summary = lines[-1]
    assert summary.startswith("summary: ") and f"{len(runs.first.frames)} frames on the bus" in summary
    assert "real-time factor" in summary and "wall time" in summary
    result = runs.first
    assert result.wall_time_s > 0 and result.real_time_factor > 0
    assert result.sim_time_us == runs.second.sim_time_us > 2_000_000


def test_load_torque_slows_the_shaft_and_raises_the_current() -> None:
    result = run_demo(seconds=0.3, load_torque_nm=0.005, out=None)
    exp = _expected(0.005)
    assert exp.current_ma == pytest.approx(491.5, abs=0.1)
    rpm_per_row = exp.accel_rad_s2 * 0.1 * 60.0 / (2.0 * math.pi)  # 599 rpm
    for node in (1, 2):
        readings = [r.reading(node) for r in result.rows]
        assert all(abs(r.current_ma - exp.current_ma) <= CURRENT_TOLERANCE_MA for r in readings), readings
        speeds = [r.velocity_rpm for r in readings]
        for before, after in zip(speeds, speeds[1:]):
            assert abs(after - before - rpm_per_row) <= 2 * VELOCITY_QUANTUM_RPM


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seconds": 0.25}, "whole number of 100 ms"),
        ({"seconds": 0.0}, "whole number of 100 ms"),
        ({"load_torque_nm": math.nan}, "finite"),
        ({"trace_path": "trace.unknown"}, "unknown suffix"),
    ],
)
def test_bad_arguments_are_refused_before_the_run(tmp_path: Path, kwargs: dict, message: str) -> None:
    if "trace_path" in kwargs:
        kwargs = {"trace_path": tmp_path / kwargs["trace_path"]}
    with pytest.raises(ValueError, match=message):
        run_demo(out=None, **kwargs)
    assert not list(tmp_path.iterdir())


def test_cli_usage_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "test-program", "--seconds", "0.35"]) == 2
    assert main(["demo", "test-program", "--trace", str(tmp_path / "x.unknown")]) == 2
    assert main(["demo", "test-program", "--load-torque", "inf"]) == 2
    err = capsys.readouterr().err
    assert err.count("epos-hil: error:") == 3
    assert not list(tmp_path.iterdir())


def test_cli_quiet_prints_only_the_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "test-program", "--seconds", "0.1", "--quiet"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("summary: ")


# -- the command line in its own process, and replay -----------------------------------------------


@pytest.fixture(scope="module")
def cli_trace(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    folder = tmp_path_factory.mktemp("demo-cli")
    trace = folder / "demo.log"
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    done = subprocess.run(
        [sys.executable, "-m", "hil.cli", "demo", "test-program", "--seconds", "0.5", "--trace", str(trace)],
        cwd=folder,
        env=env,
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT_S,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return trace, done.stdout


def test_cli_demo_in_a_subprocess_writes_the_trace(cli_trace: tuple[Path, str], tmp_path: Path) -> None:
    trace, stdout = cli_trace
    lines = stdout.splitlines()
    assert len([line for line in lines if line[:4].strip().isdigit()]) == 5
    assert lines[-1].startswith("summary: ") and str(trace) in lines[-1]
    # Another process, the same bytes: the trace of an in-process run of the same program.
    in_process = run_demo(seconds=0.5, trace_path=tmp_path / "demo.log", out=None)
    assert trace.read_bytes() == (tmp_path / "demo.log").read_bytes()
    assert len(read_trace(trace)) == len(in_process.frames)


def test_trace_replays_onto_a_virtual_bus(cli_trace: tuple[Path, str]) -> None:
    trace, _ = cli_trace
    channel = f"epos-hil-replay-{os.getpid()}"
    config = {"interface": "virtual", "channel": channel, "ignore_config": True, "preserve_timestamps": True}
    with can.Bus(**config) as listener, can.Bus(**config) as player, can.LogReader(str(trace)) as reader:
        # python-can's player loop: MessageSync over the LogReader (gap 0: no pacing, no sleeps).
        for message in can.MessageSync(reader, timestamps=False, gap=0.0):
            player.send(message)
        replayed = []
        while (message := listener.recv(timeout=0)) is not None:
            replayed.append(message)
    recorded = read_trace(trace)
    assert len(replayed) == len(recorded) > 100
    assert [_message_key(m) for m in replayed] == [_message_key(m) for m in recorded]


def test_trace_replays_with_the_can_player_command(cli_trace: tuple[Path, str]) -> None:
    trace, _ = cli_trace
    done = subprocess.run(
        [
            sys.executable, "-m", "can.player", "--ignore-timestamps", "-g", "0",
            "-i", "virtual", "-c", f"epos-hil-player-{os.getpid()}", str(trace),
        ],
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT_S,
        check=False,
    )
    assert done.returncode == 0, done.stderr
