"""The co-simulation against scipy's solve_ivp on the continuous coupled model: the plant step's justification.

Seed 003's platform starts at home, at rest, through ``seed003_coupling()`` (43:1 at 0.72; the x axis on its
0.120 m belt pulley) with three RE 40 motors. Two runs:

1. open loop: constant terminal voltages on the windings (a test double with the drive's own winding step),
   ``V = R i_g + (0.15, -0.10, 0.20) V`` with ``i_g`` the gravity-holding currents, the windings starting at
   ``i_g``. The platform rises and the x axis moves, the motors reaching 1.5-2.6 rad/s at the joints' side.
2. closed loop: three ``EposDrive`` objects configured by a canopen host in lockstep (seed gains P = 644,
   I = 2236, current mode), the mechanism clamped until the currents have settled, then released with
   constant set-points ``i_g + (300, -200, 500) mA``; their PI current loops run at 10 kHz.

The reference integrates the continuous coupled model, written here independently of ``hil.cosim``::

    L di_k/dt = v_k - R i_k - k_e omega_k,   omega_k = qd_k / L_k                       (windings)
    (M(q) + diag(J / L_k^2)) qdd = tau(k_t i, qd) - c(q, qd) - g(q)                   (mechanics)
    tau_k = eta k_t i_k / L_k if k_t i_k qd_k >= 0 else k_t i_k / (eta L_k)           (transmissions)

with ``M, c, g`` from ``RehabPlatform.dynamics_terms`` (checked against an independent Lagrangian in the plant
tests), by ``solve_ivp`` (DOP853, rtol 1e-11, atol 1e-13; a run at rtol 1e-9 differs from it by less than
1e-7 encoder counts, so its own error is far below the figures measured here). In run 2 it is hybrid: copies of the drives' PI controllers, taken at the release,
sample the reference's current at every tick and hold their voltage over the tick, as the drives do; the
integration restarts at every tick, so the held voltages are exactly the drives' ZOH. The charge ``int i dt``
is integrated too, giving the reference's mean current over each tick or plant step.

Errors are stated in the units the drives report (motor shaft, 500-line encoder): position in quadcounts
(0x6064), speed in rpm (0x606C), current in mA (0x6078, here the mean over the plant step, the torque the
mechanics receives). The acceptance bound of each is the resolution of that object: an error below it cannot be
seen by the drive's regulators or by the host. Largest errors over the run, on any axis (this machine):

=================  ===========  ===========  ===============
run, plant step     position     speed        mean current
=================  ===========  ===========  ===============
open, 100 us        5e-4 qc      3e-3 rpm     0.40 mA
open, 200 us        2e-3 qc      0.015 rpm    1.8 mA
open, 1 ms          0.05 qc      0.38 rpm     15 mA
closed, 100 us      0.43 qc      0.26 rpm     0.42 mA
closed, 200 us      0.43 qc      0.26 rpm     1.2 mA
closed, 1 ms        0.43 qc      0.26 rpm     6.5 mA
=================  ===========  ===========  ===============

Open loop the error falls with the square of the plant step: the speed a winding holds over a tick is the
mean predicted from the last step's acceleration, which makes the coupling second order. Closed loop the
position and speed errors hardly depend on the step: they come from a constant 0.2 mA bias on the x axis'
current (4e-4 of its 0.5 A), because a winding holds one speed over its tick while the reference sees the
speed ramp inside it, and the PI loop pins the sampled current, not the mean. The mean-current errors are
transients at the onset of motion, where the prediction lags the jump in acceleration for a step; they decay
within 10 ms. 100 us is the largest step that keeps every error, transients included, below every resolution:
hence ``DEFAULT_PLANT_STEP_US = 100``. A longer step (1 ms costs a tenth of the plant evaluations) keeps the
positions within a count but gets a motion onset's current wrong by some percent.

The scheme: the figures above are those of the default, the explicit midpoint rule (two derivative evaluations
per step). Classical RK4 (four) gives the same figures to the digits shown: the two differ by at most 2.5e-5 qc,
8e-6 rpm and 7e-6 mA over the two runs, under a hundredth of the bounds, because the coupling's error, not the
integrator's, is what the table measures. A first-order scheme (semi-implicit Euler, one evaluation) puts the
positions 0.11 qc off, above the open-loop bound: hence ``DEFAULT_INTEGRATOR = "midpoint"``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from canopen_dict import eds_path
from epos import EposDrive, MotorParameters
from epos.control.pi_current import PiCurrentController
from hil.cosim import DEFAULT_INTEGRATOR, DEFAULT_PLANT_STEP_US, CoSimulation, seed003_coupling
from hil.host import epos2
from hil.host.lockstep import LockstepNetwork
from plant.rehab_platform import RehabPlatform, make_plant
from plant.transmission import SEED003_GEAR_EFFICIENCY, SEED003_GEAR_RATIO, SEED003_X_AXIS_PITCH_M_PER_REV

from tests.unit.hil.cosim_doubles import VoltageSourceDrive

Array = NDArray[np.float64]

PARAMS = MotorParameters.maxon_148867()
TICK_US = 100
TICK_S = 1e-4
SUPPLY_V = 24.0
COUNT_RAD = 2.0 * math.pi / 2000.0  # one quadcount of the 500-line encoder on the motor shaft
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
# Joint units per motor radian, written out from the seed's data (not taken from the coupling under test).
LEADS = np.array(
    [
        1.0 / SEED003_GEAR_RATIO,
        1.0 / SEED003_GEAR_RATIO,
        SEED003_X_AXIS_PITCH_M_PER_REV / (2.0 * math.pi * SEED003_GEAR_RATIO),
    ]
)
ETA = SEED003_GEAR_EFFICIENCY
REFLECTED = PARAMS.rotor_inertia_kg_m2 / LEADS**2
ORACLE_RTOL = 1e-11
ORACLE_ATOL = 1e-13
OPEN_LOOP_US = 200_000
CLOSED_LOOP_US = 100_000
OPEN_LOOP_EXTRA_V = np.array([0.15, -0.10, 0.20])
CLOSED_LOOP_EXTRA_MA = np.array([300, -200, 500])
SEED_P_GAIN, SEED_I_GAIN = 644, 2236

# Acceptance bounds (module docstring): the resolution of what the drives report.
POSITION_BOUND_QC = 1.0
SPEED_BOUND_RPM = 1.0
CURRENT_BOUND_MA = 1.0
# Open loop the default step is far better than a count: 100x below it leaves a 20x margin over the measured
# 5e-4 qc and fails if the coupling loses an order (without the speed prediction the error is 0.1 qc).
OPEN_LOOP_POSITION_BOUND_QC = 0.01
# The next step up, two ticks: the step the choice of the default rules out.
NEXT_PLANT_STEP_US = 2 * DEFAULT_PLANT_STEP_US


def _oracle_rhs(plant: RehabPlatform, voltages: Array) -> object:
    r, inductance = PARAMS.resistance_ohm, PARAMS.inductance_h
    kt, ke = PARAMS.torque_constant_nm_a, PARAMS.back_emf_v_s_rad
    reflected = np.diag(REFLECTED)

    def rhs(_t: float, y: Array) -> Array:
        i, q, qd = y[0:3], y[6:9], y[9:12]
        di = (voltages - r * i - ke * qd / LEADS) / inductance
        ideal = kt * i / LEADS
        driving = np.sign(kt * i) * np.sign(qd) >= 0.0
        tau = np.where(driving, ETA * ideal, ideal / ETA)
        terms = plant.dynamics_terms(q, qd)
        qdd = np.linalg.solve(terms.mass + reflected, tau - terms.coriolis - terms.gravity)
        return np.concatenate([di, i, qd, qdd])

    return rhs


@dataclass
class Errors:
    position_qc: Array  # per joint, max over the run, motor shaft
    speed_rpm: Array
    current_ma: Array

    def __str__(self) -> str:
        fmt = np.array2string
        return (
            f"position {fmt(self.position_qc, precision=5)} qc, speed {fmt(self.speed_rpm, precision=5)} rpm, "
            f"mean current {fmt(self.current_ma, precision=4)} mA"
        )


def _errors(t_us: NDArray[np.int64], q: Array, qd: Array, torque: Array, ref_t_us: NDArray[np.int64], ref: Array, step_us: int) -> Errors:
    """Compare co-simulation rows (end of each plant step) with reference rows (end of each tick)."""
    index = np.searchsorted(ref_t_us, t_us)
    assert np.array_equal(ref_t_us[index], t_us)
    ticks = step_us // TICK_US
    # Mean reference current over each plant step: charge difference over the step.
    charge = ref[:, 3:6]
    charge_before = np.vstack([np.zeros(3), charge])[index + 1 - ticks]
    mean_current = (charge[index] - charge_before) / (step_us * 1e-6)
    return Errors(
        position_qc=np.abs(q - ref[index, 6:9]).max(axis=0) / LEADS / COUNT_RAD,
        speed_rpm=np.abs(qd - ref[index, 9:12]).max(axis=0) / LEADS * RAD_S_TO_RPM,
        current_ma=np.abs(torque / PARAMS.torque_constant_nm_a - mean_current).max(axis=0) * 1e3,
    )


# -- run 1: open loop ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def plant() -> RehabPlatform:
    return make_plant()


@pytest.fixture(scope="module")
def open_loop(plant: RehabPlatform) -> tuple[Array, Array, NDArray[np.int64], Array]:
    """Voltages, initial currents, and the reference at every tick end (rows: i, charge, q, qd)."""
    coupling = seed003_coupling()
    q0 = plant.home_configuration()
    i_g = coupling.motor_torques_for(plant.gravity(q0), np.zeros(3)) / PARAMS.torque_constant_nm_a
    voltages = PARAMS.resistance_ohm * i_g + OPEN_LOOP_EXTRA_V
    y0 = np.concatenate([i_g, np.zeros(3), q0, np.zeros(3)])
    t_us = np.arange(TICK_US, OPEN_LOOP_US + 1, TICK_US)
    rhs = _oracle_rhs(plant, voltages)
    solution = solve_ivp(rhs, (0.0, OPEN_LOOP_US * 1e-6), y0, method="DOP853", rtol=ORACLE_RTOL, atol=ORACLE_ATOL, t_eval=t_us * 1e-6)
    assert solution.success
    return voltages, i_g, t_us, solution.y.T


def _run_open_loop(plant: RehabPlatform, voltages: Array, i_g: Array, step_us: int, integrator: str = DEFAULT_INTEGRATOR) -> CoSimulation:
    drives = [VoltageSourceDrive(n, float(v), initial_current_a=float(i)) for n, v, i in zip((1, 2, 3), voltages, i_g)]
    cosim = CoSimulation(drives, seed003_coupling(), plant, plant_step_us=step_us, integrator=integrator)
    cosim.run_until(OPEN_LOOP_US)
    return cosim


def test_open_loop_reference_is_converged(plant: RehabPlatform, open_loop: tuple[Array, Array, NDArray[np.int64], Array]) -> None:
    voltages, i_g, t_us, ref = open_loop
    rhs = _oracle_rhs(plant, voltages)
    y0 = ref[0] * 0.0
    y0[0:3], y0[6:9] = i_g, plant.home_configuration()
    coarse = solve_ivp(rhs, (0.0, OPEN_LOOP_US * 1e-6), y0, method="DOP853", rtol=1e-9, atol=1e-11, t_eval=t_us * 1e-6)
    deviation_qc = np.abs(coarse.y.T[:, 6:9] - ref[:, 6:9]).max(axis=0) / LEADS / COUNT_RAD
    print(f"\nreference rtol 1e-9 vs 1e-11: {deviation_qc} qc")
    # 100x looser, the reference moves by < 1e-7 counts (measured 7e-8): its own error is negligible against
    # the co-simulation's smallest figure (1e-4 qc).
    assert np.all(deviation_qc < 1e-6)
    # The run moves every axis by more than 100 counts, and no joint reverses (the transmissions stay on their
    # driving branch, so the reference has no discontinuity to resolve).
    travel_qc = np.abs(ref[-1, 6:9] - ref[0, 6:9]) / LEADS / COUNT_RAD
    assert np.all(travel_qc > 100.0)
    speeds = ref[:, 9:12] * np.sign(OPEN_LOOP_EXTRA_V)
    assert np.all(speeds >= 0.0)


def test_open_loop_default_plant_step_matches_reference(
    plant: RehabPlatform, open_loop: tuple[Array, Array, NDArray[np.int64], Array]
) -> None:
    voltages, i_g, t_us, ref = open_loop
    cosim = _run_open_loop(plant, voltages, i_g, DEFAULT_PLANT_STEP_US)
    history = cosim.history()
    errors = _errors(history.t_us, history.q, history.qd, history.motor_torque_nm, t_us, ref, DEFAULT_PLANT_STEP_US)
    print(f"\nopen loop, {DEFAULT_PLANT_STEP_US} us: {errors}")
    assert np.all(errors.position_qc < OPEN_LOOP_POSITION_BOUND_QC)
    assert np.all(errors.speed_rpm < SPEED_BOUND_RPM / 10.0)
    assert np.all(errors.current_ma < CURRENT_BOUND_MA)


def test_open_loop_error_is_second_order_in_the_plant_step(
    plant: RehabPlatform, open_loop: tuple[Array, Array, NDArray[np.int64], Array]
) -> None:
    voltages, i_g, t_us, ref = open_loop
    figures = {}
    for step_us in (200, 1000):
        history = _run_open_loop(plant, voltages, i_g, step_us).history()
        figures[step_us] = _errors(history.t_us, history.q, history.qd, history.motor_torque_nm, t_us, ref, step_us)
        print(f"\nopen loop, {step_us} us: {figures[step_us]}")
    ratio = figures[1000].position_qc / figures[200].position_qc
    # Five times the step, about 25 times the error (measured 25): second order, with room for the
    # higher-order terms. A first-order coupling (no speed prediction) gives 5.
    assert np.all((ratio > 15.0) & (ratio < 40.0))


# -- run 2: closed loop, EposDrives in current mode --------------------------------------------------------------


@dataclass
class ClosedLoopRun:
    cosim: CoSimulation
    release_us: int
    setpoints_a: Array
    controllers: list[PiCurrentController]
    currents_a: Array


def _run_closed_loop(plant: RehabPlatform, step_us: int, integrator: str = DEFAULT_INTEGRATOR) -> ClosedLoopRun:
    coupling = seed003_coupling()
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, coupling, plant, clamped=True, plant_step_us=step_us, integrator=integrator)
    network = LockstepNetwork(cosim.make_scheduler())
    q0 = cosim.q
    i_g = coupling.motor_torques_for(plant.gravity(q0), np.zeros(3)) / PARAMS.torque_constant_nm_a
    setpoints_ma = np.round(i_g * 1e3).astype(int) + CLOSED_LOOP_EXTRA_MA
    try:
        for drive, setpoint in zip(drives, setpoints_ma):
            node = BaseNode402(drive.node_id, eds_path())
            network.add_node(node)
            node.sdo[0x60F6][1].raw = SEED_P_GAIN
            node.sdo[0x60F6][2].raw = SEED_I_GAIN
            epos2.set_operation_mode(node, epos2.MaxonMode.CURRENT)
            node.sdo[0x2030].raw = int(setpoint)
            epos2.enable(node)
        # Let the held windings settle on their set-points, and release at a whole millisecond: a plant-step
        # boundary for every step compared here.
        network.run_until((network.now_us // 1000 + 5) * 1000)
        release_us = network.now_us
        controllers = [copy.deepcopy(d.current_controller) for d in drives]
        currents = np.array([d.motor.current_a for d in drives])
        cosim.release()
        network.run_for(CLOSED_LOOP_US)
    finally:
        network.disconnect()
    return ClosedLoopRun(cosim, release_us, setpoints_ma * 1e-3, controllers, currents)


@pytest.fixture(scope="module")
def closed_loop(plant: RehabPlatform) -> tuple[ClosedLoopRun, NDArray[np.int64], Array]:
    """The co-simulation at the default step and the hybrid reference (rows at each tick end after release)."""
    run = _run_closed_loop(plant, DEFAULT_PLANT_STEP_US)
    controllers = [copy.deepcopy(c) for c in run.controllers]
    y = np.concatenate([run.currents_a, np.zeros(3), plant.home_configuration(), np.zeros(3)])
    rows = []
    for _ in range(CLOSED_LOOP_US // TICK_US):
        voltages = np.array(
            [
                min(SUPPLY_V, max(-SUPPLY_V, pi.update(float(setpoint), float(current), SUPPLY_V)))
                for pi, setpoint, current in zip(controllers, run.setpoints_a, y[0:3])
            ]
        )
        solution = solve_ivp(_oracle_rhs(plant, voltages), (0.0, TICK_S), y, method="DOP853", rtol=ORACLE_RTOL, atol=ORACLE_ATOL)
        assert solution.success
        y = solution.y[:, -1]
        rows.append(y)
    ref_t_us = run.release_us + np.arange(1, len(rows) + 1) * TICK_US
    return run, ref_t_us, np.array(rows)


def _closed_loop_errors(run: ClosedLoopRun, ref_t_us: NDArray[np.int64], ref: Array, step_us: int) -> Errors:
    history = run.cosim.history()
    after = history.t_us > run.release_us
    return _errors(history.t_us[after], history.q[after], history.qd[after], history.motor_torque_nm[after], ref_t_us, ref, step_us)


def test_closed_loop_run_is_a_real_motion(closed_loop: tuple[ClosedLoopRun, NDArray[np.int64], Array]) -> None:
    run, _, ref = closed_loop
    # The windings were settled at release (the reference starts from the drives' own state) ...
    np.testing.assert_allclose(run.currents_a, run.setpoints_a, atol=1e-6)  # 1 uA: the PI's integral has converged
    # ... and the platform then moves hundreds of counts on every axis, no joint reversing.
    travel_qc = np.abs(ref[-1, 6:9] - make_plant().home_configuration()) / LEADS / COUNT_RAD
    assert np.all(travel_qc > 200.0)
    assert np.all(ref[:, 9:12] * np.sign(CLOSED_LOOP_EXTRA_MA) >= 0.0)


def test_closed_loop_default_plant_step_matches_reference(closed_loop: tuple[ClosedLoopRun, NDArray[np.int64], Array]) -> None:
    run, ref_t_us, ref = closed_loop
    errors = _closed_loop_errors(run, ref_t_us, ref, DEFAULT_PLANT_STEP_US)
    print(f"\nclosed loop, {DEFAULT_PLANT_STEP_US} us: {errors}")
    assert np.all(errors.position_qc < POSITION_BOUND_QC)
    assert np.all(errors.speed_rpm < SPEED_BOUND_RPM)
    assert np.all(errors.current_ma < CURRENT_BOUND_MA)


def test_closed_loop_longer_plant_steps_break_the_current_bound(
    plant: RehabPlatform, closed_loop: tuple[ClosedLoopRun, NDArray[np.int64], Array]
) -> None:
    """Why the default is not longer: at two ticks the current transient at the release exceeds 1 mA."""
    _, ref_t_us, ref = closed_loop
    figures = {}
    for step_us in (NEXT_PLANT_STEP_US, 1000):
        figures[step_us] = _closed_loop_errors(_run_closed_loop(plant, step_us), ref_t_us, ref, step_us)
        print(f"\nclosed loop, {step_us} us: {figures[step_us]}")
    # Positions stay within a count at any of these steps (the bias above dominates them) ...
    assert np.all(figures[1000].position_qc < POSITION_BOUND_QC)
    # ... but the mean current of the first steps after the release does not: if this fails, a longer step
    # meets every bound and DEFAULT_PLANT_STEP_US should be raised.
    assert figures[NEXT_PLANT_STEP_US].current_ma.max() > CURRENT_BOUND_MA


# -- the scheme: why the midpoint rule ---------------------------------------------------------------------------

# The default scheme against classical RK4 at the default step: a hundredth of each acceptance bound (measured:
# 1.1e-5 qc, 7e-7 rpm, 7e-6 mA open loop; 2.5e-5 qc, 8e-6 rpm, 1.5e-7 mA closed loop). Both are second order or
# better and the co-simulation's coupling error (the speed held over a tick) dominates either's truncation error.
SCHEME_POSITION_QC = 1e-4
SCHEME_SPEED_RPM = 1e-2
SCHEME_CURRENT_MA = 1e-2


def _scheme_difference(a: CoSimulation, b: CoSimulation, after_us: int = -1) -> Errors:
    ha, hb = a.history(), b.history()
    assert np.array_equal(ha.t_us, hb.t_us)
    rows = ha.t_us > after_us
    return Errors(
        position_qc=np.abs(ha.q[rows] - hb.q[rows]).max(axis=0) / LEADS / COUNT_RAD,
        speed_rpm=np.abs(ha.qd[rows] - hb.qd[rows]).max(axis=0) / LEADS * RAD_S_TO_RPM,
        current_ma=np.abs(ha.motor_torque_nm[rows] - hb.motor_torque_nm[rows]).max(axis=0) / PARAMS.torque_constant_nm_a * 1e3,
    )


def test_default_scheme_is_rk4_to_a_hundredth_of_the_bounds(
    plant: RehabPlatform, open_loop: tuple[Array, Array, NDArray[np.int64], Array]
) -> None:
    """Why ``DEFAULT_INTEGRATOR`` is the midpoint rule: RK4's results at half its derivative evaluations."""
    assert DEFAULT_INTEGRATOR == "midpoint"
    voltages, i_g, _, _ = open_loop
    default = _run_open_loop(plant, voltages, i_g, DEFAULT_PLANT_STEP_US)
    rk4 = _run_open_loop(plant, voltages, i_g, DEFAULT_PLANT_STEP_US, integrator="rk4")
    difference = _scheme_difference(default, rk4)
    print(f"\nopen loop, {DEFAULT_INTEGRATOR} vs rk4 at {DEFAULT_PLANT_STEP_US} us: {difference}")
    assert np.all(difference.position_qc < SCHEME_POSITION_QC)
    assert np.all(difference.speed_rpm < SCHEME_SPEED_RPM)
    assert np.all(difference.current_ma < SCHEME_CURRENT_MA)


def test_default_scheme_closed_loop_is_rk4_to_a_hundredth_of_the_bounds(
    plant: RehabPlatform, closed_loop: tuple[ClosedLoopRun, NDArray[np.int64], Array]
) -> None:
    run, _, _ = closed_loop
    rk4 = _run_closed_loop(plant, DEFAULT_PLANT_STEP_US, integrator="rk4")
    assert rk4.release_us == run.release_us
    difference = _scheme_difference(run.cosim, rk4.cosim, run.release_us)
    print(f"\nclosed loop, {DEFAULT_INTEGRATOR} vs rk4 at {DEFAULT_PLANT_STEP_US} us: {difference}")
    assert np.all(difference.position_qc < SCHEME_POSITION_QC)
    assert np.all(difference.speed_rpm < SCHEME_SPEED_RPM)
    assert np.all(difference.current_ma < SCHEME_CURRENT_MA)


def test_a_first_order_scheme_breaks_the_position_bound(
    plant: RehabPlatform, open_loop: tuple[Array, Array, NDArray[np.int64], Array]
) -> None:
    """Why not fewer evaluations still: semi-implicit Euler (one per step) is first order in the positions."""
    voltages, i_g, t_us, ref = open_loop
    history = _run_open_loop(plant, voltages, i_g, DEFAULT_PLANT_STEP_US, integrator="semi-implicit-euler").history()
    errors = _errors(history.t_us, history.q, history.qd, history.motor_torque_nm, t_us, ref, DEFAULT_PLANT_STEP_US)
    print(f"\nopen loop, semi-implicit-euler at {DEFAULT_PLANT_STEP_US} us: {errors}")
    # measured 0.11 qc on the x axis, ten times the open-loop position bound the default keeps by a factor 20
    assert errors.position_qc.max() > OPEN_LOOP_POSITION_BOUND_QC
