"""Scenarios: the shipped files load and build, bad files are refused clearly, runs are deterministic and their
report folders hold what docs/scenarios.md promises; the CLI's demo runs them.

The long end-to-end runs that judge the seeds' figures are in tests/integration/test_seed_systems.py.
"""

from __future__ import annotations

import json
import threading
import tomllib
from pathlib import Path

import can
import numpy as np
import pytest

from hil.cli import main
from hil.scenario import ScenarioError, apply_override, list_scenarios, load_scenario, parse_scenario
from hil.scenario.build import build_host, build_machine
from hil.scenario.report import to_toml, write_report
from hil.scenario.run import joint_error_metrics, run_lockstep

SHIPPED = ("delta", "rehab3", "rehab3-impedance", "rehab3-rise", "rrr")
SHORT_S = 0.05  # long enough for SYNC cycles, PDOs both ways and the law to act; short enough for CI


def _tables(name: str) -> dict:
    return tomllib.loads(Path(load_scenario(name).source).read_text(encoding="utf-8"))


def test_the_shipped_scenarios_are_listed() -> None:
    assert tuple(list_scenarios()) == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_each_shipped_scenario_builds_its_machine_and_host(name: str) -> None:
    scenario = load_scenario(name)
    machine = build_machine(scenario)
    host = build_host(scenario)
    assert [d.node_id for d in machine.drives] == list(scenario.drives.nodes) == [1, 2, 3]
    assert machine.cosim.clamped  # held at the start pose until the host has enabled the drives
    # The host's belief starts where the machine is (no perturbation in the shipped files).
    np.testing.assert_allclose(host.home_q, machine.q0, rtol=0, atol=1e-12)
    assert host.law.period_s == pytest.approx(scenario.host.period_us * 1e-6, rel=1e-15)


# -- validation -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda t: t["host"].update(bogus=1), r"host: unknown key\(s\) bogus"),
        (lambda t: t["scenario"].update(system="scara"), r"scenario.system = 'scara' is not one of rehab3, delta, rrr"),
        (lambda t: t["host"].update(law="impedance"), r"host.law = 'impedance' is not one of pd-computed-torque"),
        (lambda t: t["drives"].update(nodes=[1, 2]), r"3 joints, got 2 nodes"),
        (lambda t: t["drives"].update(nodes=[1, 1, 2]), r"distinct node IDs"),
        (lambda t: t["drives"].update(current_gains=[644]), r"drives.current_gains must be \[P, I\]"),
        (lambda t: t.setdefault("plant", {}).update(step_us=150), r"plant.step_us must be a whole number of 100 us ticks"),
        (lambda t: t["scenario"].update(duration_s=-1.0), r"scenario.duration_s must be > 0"),
        (lambda t: t["host"]["gains"].update(kp=[1.0, 2.0]), r"host.gains.kp must have 3 entries"),
        (lambda t: t["host"]["gains"].update(ki=[1.0, 1.0, 1.0]), r"unknown key\(s\) ki for law 'pd-computed-torque'"),
        (lambda t: t.setdefault("bus", {}).update(faults={"drop_probability": 2.0}), r"bus.faults: .*drop_probability"),
        (lambda t: t.setdefault("plant", {}).update(scale={"masses": -1.0}), r"plant.scale.masses must be > 0"),
        (lambda t: t["host"].setdefault("limits", {}).update(missing_cycles=0), r"host.limits.missing_cycles"),
    ],
)
def test_bad_scenarios_are_refused_naming_the_key(change, message: str) -> None:  # type: ignore[no-untyped-def]
    tables = _tables("delta")
    change(tables)
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(tables, source="delta.toml")


def test_a_target_outside_the_workspace_is_refused_before_running() -> None:
    scenario = load_scenario("rehab3", ["trajectory.target=[5.0, 0.0, 0.552]"])
    with pytest.raises(ScenarioError, match="outside the platform's workspace"):
        build_host(scenario)


def test_unknown_model_parameters_are_refused() -> None:
    with pytest.raises(ScenarioError, match="host.model.scale"):
        build_host(load_scenario("delta", ["host.model.scale.no_such_length=1.1"]))
    with pytest.raises(ScenarioError, match="drives.motor: unknown field"):
        build_machine(load_scenario("delta", ["drives.motor.winding_colour=1.0"]))


def test_overrides_use_toml_values_and_dotted_keys() -> None:
    tables: dict = {"host": {"gains": {"kp": [1.0, 1.0, 1.0]}}}
    apply_override(tables, "host.gains.kp=[30, 130.5, 30]")
    apply_override(tables, "host.law=impedance")  # a bare word is a string
    apply_override(tables, "patient.amplitude_m=0.01")
    assert tables == {"host": {"gains": {"kp": [30, 130.5, 30]}, "law": "impedance"}, "patient": {"amplitude_m": 0.01}}
    with pytest.raises(ScenarioError, match="expected KEY=VALUE"):
        apply_override(tables, "host.gains.kp")
    with pytest.raises(ScenarioError, match="law is not a table"):
        apply_override(tables, "host.law.x=1")


def test_unknown_scenarios_and_missing_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="unknown scenario 'nosuch'"):
        load_scenario("nosuch")
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


@pytest.mark.parametrize("name", SHIPPED)
def test_the_scenario_as_written_reads_back_equal(name: str) -> None:
    tables = _tables(name)
    assert tomllib.loads(to_toml(tables)) == tables


# -- runs: determinism and the report ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_runs() -> dict[str, tuple]:
    return {name: (run_lockstep(load_scenario(name), duration_s=SHORT_S), run_lockstep(load_scenario(name), duration_s=SHORT_S)) for name in SHIPPED}


@pytest.mark.parametrize("name", SHIPPED)
def test_two_lockstep_runs_give_the_same_trace_and_time_series(name: str, short_runs: dict, tmp_path: Path) -> None:
    a, b = short_runs[name]
    assert a.error is None and b.error is None
    assert len(a.record) == round(SHORT_S * 1000)
    assert a.frames == b.frames  # every frame, its identifier, data and simulated time stamp
    write_report(a, tmp_path / "a", plots=False)
    write_report(b, tmp_path / "b", plots=False)
    for file in ("trace.log", "trace.asc", "timeseries.csv"):
        assert (tmp_path / "a" / file).read_bytes() == (tmp_path / "b" / file).read_bytes(), file
    with np.load(tmp_path / "a" / "timeseries.npz") as x, np.load(tmp_path / "b" / "timeseries.npz") as y:
        assert sorted(x.files) == sorted(y.files)
        for key in x.files:
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)


def test_the_host_drives_the_machine_through_pdos(short_runs: dict) -> None:
    result, _ = short_runs["rehab3"]
    record = result.record
    # Every SYNC: three synchronous TxPDO1 answered (statusword + position, none missing), Operation Enabled,
    # set values sent in RxPDO1 and the drives' currents following them one cycle later.
    assert result.metrics["missing_pdos"] == 0 and result.metrics["late_cycles"] == 0
    assert np.all(record.statusword & 0x006F == 0x0027)
    ids = {f.can_id for f in result.frames}
    assert {0x080, 0x181, 0x182, 0x183, 0x201, 0x202, 0x203, 0x281, 0x282, 0x283} <= ids
    assert not ids & {0x381, 0x382, 0x383}  # one synchronous TxPDO per drive: the layout fits 1 ms
    # TxPDO2 carries the statusword on change only: the enable sequence and the final disable, nothing while
    # the loop's SYNCs run.
    syncs = [f.timestamp_us for f in result.frames if f.can_id == 0x080][: len(record)]
    assert not [f for f in result.frames if f.can_id in (0x281, 0x282, 0x283) and syncs[1] < f.timestamp_us < syncs[-1]]
    # After the first cycles the measured current (emulator side, sampled after the set value of the cycle
    # before took effect) is within the loop's tracking error of it: 2 % plus 20 mA (the PI follows the
    # rising back-EMF with a constant error, docs/current-loop.md).
    setpoint_a = record.current_setpoint_ma[5:-1] * 1e-3
    actual_a = result.drive_current_a[6:]
    assert np.all(np.abs(actual_a - setpoint_a) <= 0.02 * np.abs(setpoint_a) + 0.02)
    # The platform moves towards (0.1, 0.1, 0.552): x and y grow from home.
    assert result.x_true[-1, 0] > result.x_true[0, 0] and result.x_true[-1, 1] > result.x_true[0, 1]
    # The host's view (encoders over PDO) is the true plant to the encoders' resolution (1 qc at the motor
    # is 2 pi / 2000 / 43 = 7.3e-5 rad at an arm, 1.4 um on the x belt; the encoder truncates).
    np.testing.assert_allclose(record.q, result.q_true, rtol=0, atol=7.4e-5)


def test_the_report_folder(short_runs: dict, tmp_path: Path) -> None:
    result, _ = short_runs["rehab3"]
    files = write_report(result, tmp_path)
    names = sorted(p.name for p in files)
    assert names == sorted(
        ["summary.txt", "summary.json", "timeseries.npz", "timeseries.csv", "trace.log", "trace.asc", "scenario.toml",
         "joints.png", "cartesian.png", "currents.png", "bus_load.png"]
    )  # fmt: skip
    for png in ("joints.png", "cartesian.png", "currents.png", "bus_load.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scenario"] == "rehab3" and summary["passed"] is False  # 50 ms do not reach the target
    assert summary["metrics"]["cycles"] == 50
    assert [c["name"] for c in summary["checks"]] == ["final error", "cycle period kept"]
    assert not list(tmp_path.glob(".*.tmp")) and not list(tmp_path.glob("*.part*"))
    # The trace replays through python-can and is the run's frames, in order.
    messages = list(can.LogReader(str(tmp_path / "trace.log")))
    assert [(m.arbitration_id, bytes(m.data)) for m in messages] == [(f.can_id, f.data) for f in result.frames]
    assert [round(m.timestamp * 1e6) for m in messages] == [f.timestamp_us for f in result.frames]
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["t_s", "q1", "q2", "q3"] and "node1_setpoint_ma" in header
    assert tomllib.loads((tmp_path / "scenario.toml").read_text()) == _tables("rehab3")


def test_a_run_that_ends_on_a_fault_is_reported(tmp_path: Path) -> None:
    # A speed limit far below what the move needs stops the host; the report is still written.
    scenario = load_scenario("rehab3", ["host.limits.speed_rpm=50"])
    result = run_lockstep(scenario, duration_s=0.2)
    assert result.error is not None and "speed limit" in result.error
    assert not result.passed and 0 < len(result.record) < 200
    write_report(result, tmp_path, plots=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "speed limit" in summary["error"]
    assert "run ended on a fault" in (tmp_path / "summary.txt").read_text()


def test_seed002_metrics_by_hand() -> None:
    t = np.array([0.0, 0.5, 1.0])
    e = np.array([[1.0, -2.0, 0.0], [0.5, 0.0, 0.0], [0.0, 2.0, 0.0]])
    m = joint_error_metrics(t, e)
    assert m["ise_1"] == pytest.approx(0.5 * (1 + 0.25)) and m["iae_2"] == pytest.approx(0.5 * 4)
    assert m["itse_1"] == pytest.approx(0.5 * (0.5 * 0.25)) and m["itae_2"] == pytest.approx(0.5 * (1.0 * 2.0))
    assert m["ise_3"] == 0.0


# -- the CLI ----------------------------------------------------------------------------------------------------


def test_demo_cli_runs_a_scenario_and_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "report"
    code = main(["demo", "delta", "--duration", "0.02", "--out", str(out), "--quiet", "--no-plots"])
    text = capsys.readouterr().out
    # 20 ms cannot show the tracking after 0.5 s that the scenario checks: the run completes, the check fails.
    assert code == 1
    assert "scenario delta: Delta robot" in text and "RESULT FAIL delta" in text
    assert (out / "summary.json").is_file() and (out / "trace.log").is_file() and not (out / "joints.png").exists()


def test_demo_cli_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "nosuch"]) == 2
    assert main(["demo", "rehab3", "--set", "host.gains.kp=[1,2]"]) == 2
    assert main(["demo", "rehab3", "--trace", str(tmp_path / "x.log")]) == 2
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["demo", "rehab3", "--out", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert err.count("epos-hil: error:") == 4
    assert "unknown scenario 'nosuch'" in err and "host.gains.kp must have 3 entries" in err


def test_demo_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--list"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert names == [*SHIPPED, "test-program"]


def test_emulate_cli_refuses_conflicting_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--bus", "virtual:x"]) == 2
    assert main(["emulate", "--bus", "virtual:x", "--nodes", "1", "--scenario", "rehab3"]) == 2
    assert main(["emulate", "--bus", "virtual:x", "--nodes", "1", "--time-mode", "sync"]) == 2
    assert main(["emulate", "--bus", "virtual:x", "--scenario", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert err.count("epos-hil: error:") == 4


def test_host_cli_refuses_a_real_interface_without_the_opt_in(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["host", "--scenario", "rehab3", "--bus", "socketcan:can0"]) == 2
    err = capsys.readouterr().err
    assert "--allow-real-bus" in err and "can0" in err


def test_a_perturbed_host_model_changes_the_commands_not_the_machine(short_runs: dict) -> None:
    nominal, _ = short_runs["rehab3"]
    heavier = run_lockstep(load_scenario("rehab3", ["host.model.scale.masses=1.2"]), duration_s=SHORT_S)
    # The machine is the same robot: its mass matrix does not change with the host's belief.
    a = build_machine(load_scenario("rehab3"))
    b = build_machine(load_scenario("rehab3", ["host.model.scale.masses=1.2"]))
    q0 = a.q0
    np.testing.assert_array_equal(a.cosim.plant.mass_matrix(q0), b.cosim.plant.mass_matrix(q0))
    # The host believes the bodies 20 % heavier: its model's gravity torques are 20 % larger (every mass and
    # inertia of the robot scaled; the rotors' are the motor's and stay), and so are the commands it sends.
    host_nominal = build_host(load_scenario("rehab3")).model
    host_heavier = build_host(load_scenario("rehab3", ["host.model.scale.masses=1.2"])).model
    np.testing.assert_allclose(host_heavier.gravity(q0), 1.2 * host_nominal.gravity(q0), rtol=1e-12, atol=1e-12)
    assert np.all(np.abs(heavier.record.tau[0, :2]) > np.abs(nominal.record.tau[0, :2]))
    assert not np.array_equal(heavier.record.current_setpoint_ma, nominal.record.current_setpoint_ma)


def test_the_rrr_current_loop_gains_fit_its_winding() -> None:
    # rrr.toml's 0x60F6 = 500 mV/A, 15000 V/(A s) on Table 4's 3.9 ohm / 0.04 mH winding, through the drive's
    # own PI and exactly discretised winding at 10 kHz: a 1 A step settles to 2 % within 5 samples (0.5 ms)
    # with under 2 % overshoot: the seed's quasi-static motor (La = 0) stays valid at the 1 ms host period.
    from epos.control.pi_current import PiCurrentController
    from epos.motor.dc_motor import DcMotor

    scenario = load_scenario("rrr")
    p_gain, i_gain = scenario.drives.current_gains
    machine = build_machine(scenario)
    motor = DcMotor(machine.motor, 100)
    pi = PiCurrentController(p_gain * 1e-3, float(i_gain), 100)
    current = []
    for _ in range(30):
        motor.step_electrical(pi.update(1.0, motor.current_a, scenario.drives.supply_voltage_v), 0.0)
        current.append(motor.current_a)
    assert max(current) < 1.02
    assert all(abs(i - 1.0) < 0.02 for i in current[4:])


def test_a_set_up_that_fails_is_reported_not_raised(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A drive that refuses its configuration (here the gains write, made to fail): the run ends before any
    # cycle with the reason, nothing is raised, and the report is still written.
    import hil.scenario.run as run_module

    def refuse(node: object, gains: tuple[int, int]) -> None:
        raise RuntimeError("node 1 refused 0x60F6:01")

    monkeypatch.setattr(run_module, "write_current_gains", refuse)
    result = run_lockstep(load_scenario("rehab3"), duration_s=0.01)
    assert result.error == "set-up failed: RuntimeError: node 1 refused 0x60F6:01"
    assert len(result.record) == 0 and not result.passed
    write_report(result, tmp_path, plots=True)
    assert "set-up failed" in json.loads((tmp_path / "summary.json").read_text())["error"]


def test_the_served_machine_is_held_until_every_drive_is_enabled() -> None:
    # `emulate --scenario` serves the machine's ports with the last one wrapped in a BrakeRelease: the
    # mechanism stays clamped while the host configures the drives, and is released at the tick where the
    # last of them reaches Operation Enabled.
    from hil.host.lockstep import LockstepNetwork
    from hil.host.session import add_epos2_nodes, write_current_gains
    from hil.scenario.commands import emulation_ports
    from hil.scheduler import Scheduler

    scenario = load_scenario("rehab3")
    machine = build_machine(scenario)
    ports, brake = emulation_ports(machine)
    network = LockstepNetwork(Scheduler(ports, 100))
    try:
        network.run_for(100)
        nodes = add_epos2_nodes(network, scenario.drives.nodes)
        for node in nodes[:2]:
            write_current_gains(node, scenario.drives.current_gains)
        network.run_for(50_000)
        assert machine.cosim.clamped and brake.released_at_us is None
        from hil.host import epos2

        for node in nodes[:2]:
            epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
            node.nmt.state = "OPERATIONAL"
            epos2.enable(node, halt=False)
        network.run_for(10_000)
        assert machine.cosim.clamped and brake.released_at_us is None  # two of three: still held
        epos2.set_operation_mode(nodes[2], epos2.MaxonMode.CURRENT)
        nodes[2].nmt.state = "OPERATIONAL"
        epos2.enable(nodes[2], halt=False)
        network.run_for(1000)
        assert not machine.cosim.clamped and brake.released_at_us is not None
        assert brake.released_at_us <= network.now_us
    finally:
        network.disconnect()


def test_emulate_a_scenario_in_real_time_on_a_virtual_bus(capsys: pytest.CaptureFixture[str]) -> None:
    # The real-time path of `emulate --scenario` (no host on the bus): it serves the machine for the
    # simulated duration, counts its overruns, and reports the mechanism held (no drive was enabled).
    from hil.bus import BusSpec, open_bus
    from hil.scenario.commands import emulate

    bus = open_bus(BusSpec("virtual", "scenario-realtime-test"))
    try:
        stats = emulate(load_scenario("rehab3"), bus, time_mode="realtime", duration_s=0.02)
    finally:
        bus.shutdown()
    assert stats["now_us"] >= 20_000 and stats["released_at_us"] is None
    assert "overruns" in stats
    assert "held throughout" in capsys.readouterr().out
    np.testing.assert_allclose(stats["final_position_m"], [0.0, 0.0, 0.552], atol=1e-9)  # clamped at home


@pytest.mark.parametrize("time_mode", ["realtime", "sync"])
def test_emulate_a_scenario_says_ready_where_ctrl_c_gives_the_summary(time_mode: str, capsys: pytest.CaptureFixture[str]) -> None:
    # `emulate --scenario` says "emulating" from on_ready: once the machine is built and its loop is about to serve
    # it. A Ctrl-C (or SIGTERM, which the CLI turns into one) right after that message must end the run with its
    # summary, not escape as an exception (the CLI's "interrupted", exit code 130, no summary).
    from hil.bus import BusSpec, open_bus
    from hil.scenario.commands import emulate

    def interrupted_right_away() -> None:
        raise KeyboardInterrupt

    bus = open_bus(BusSpec("virtual", f"scenario-ready-{time_mode}"))
    try:
        try:
            stats = emulate(load_scenario("rehab3"), bus, time_mode=time_mode, duration_s=1.0, on_ready=interrupted_right_away)
        except KeyboardInterrupt:  # would end pytest's whole session, not this test: turned into a failure
            pytest.fail("a Ctrl-C right after on_ready escaped the scenario's emulation")
    finally:
        bus.shutdown()
    assert stats["interrupted"] and stats["error"] is None
    assert "held throughout" in capsys.readouterr().out  # the machine's summary line was printed

    # Called once; here it also stops the loop (no host sends SYNCs to a SYNC-stepped run).
    calls: list[int] = []
    stop = threading.Event()

    def ready() -> None:
        calls.append(1)
        stop.set()

    bus = open_bus(BusSpec("virtual", f"scenario-ready-count-{time_mode}"))
    try:
        stats = emulate(load_scenario("rehab3"), bus, time_mode=time_mode, duration_s=1.0, stop_event=stop, on_ready=ready)
    finally:
        bus.shutdown()
    assert calls == [1] and not stats["interrupted"] and stats["error"] is None
