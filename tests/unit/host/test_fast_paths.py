"""The host's fast paths against the slow ones they replace (issue #7): each must give what canopen's ``.raw``,
the numpy conversion chain and the numpy reference evaluation of the laws give.

- :class:`hil.host.epos2.PdoValues` reads and writes a PDO map's data as ``pdo_map[index].raw`` does, byte for
  byte and exception for exception, on hypothesis-generated frames and values; its ``reader`` and ``writer``
  (the objects looked up once per mapping) as its ``read`` and ``write_values`` do, across a change of the map;
- the task-space laws' float path (``fast=True``, the default for a model without task-space dynamics of its
  own, such as ``hil.cosim.CoupledPlant``) gives the efforts of the numpy path (``fast=False``: the equations
  through :func:`hil.host.control_laws.task_space_terms`) to rounding, on hypothesis-generated states;
- the cyclic loop's record is the numpy conversion chain of each cycle, bit for bit, on seed 003's platform
  (gears and a belt, homing, windowed speeds, the gears' rest branch);
- ``LockstepNetwork.deferred`` runs once per outer block and not after an error; ``SetPoint`` hands out one
  read-only reference.
"""

from __future__ import annotations

import dataclasses
import functools
import struct

import numpy as np
import pytest
from canopen.objectdictionary import ODVariable, datatypes
from canopen.profiles.p402 import BaseNode402
from canopen.variable import Variable
from hypothesis import given, settings
from hypothesis import strategies as st

from canopen_dict import eds_path
from canopen_dict.indices import ODIndex
from epos import EposDrive, MotorParameters
from hil.cosim import CoSimulation, CoupledPlant, seed003_coupling
from hil.host import control_laws as cl
from hil.host.controller import (
    CyclicController,
    currents_for_torques,
    joint_state_from_actuals,
    setpoints_ma,
)
from hil.host.epos2 import CURRENT_MODE_COMPACT, PdoValues
from hil.host.lockstep import LockstepNetwork
from hil.host.trajectories import QuinticMove, Reference, SetPoint
from hil.scheduler import Scheduler
from plant.delta_robot import DeltaRobot
from plant.rehab_platform import RehabPlatform

# -- PdoValues against .raw ----------------------------------------------------------------------------------


def _node(node_id: int = 1) -> BaseNode402:
    return BaseNode402(node_id, eds_path())


def _mapped(pdo_map, objects) -> None:  # type: ignore[no-untyped-def]
    pdo_map.clear()
    for index, length in objects:
        pdo_map.add_variable(index, 0, length)


# TxPDO1 and TxPDO2 of the current-mode layouts, and RxPDO1.
TPDO1 = ((ODIndex.STATUSWORD, None), (ODIndex.POSITION_ACTUAL_VALUE, None))
TPDO2 = ((ODIndex.VELOCITY_ACTUAL_VALUE, None), (ODIndex.CURRENT_ACTUAL_VALUE, None))
RPDO1 = ((ODIndex.CONTROLWORD, None), (ODIndex.CURRENT_MODE_SETTING_VALUE, None))
# Maps PdoValues hands to .raw: a 16-bit object mapped on 8 bits, and a 4-bit field that shifts what follows.
ODD_LENGTH = ((ODIndex.STATUSWORD, 8), (ODIndex.CURRENT_ACTUAL_VALUE, None))
BIT_FIELD = ((ODIndex.STATUSWORD, 4), (ODIndex.CURRENT_ACTUAL_VALUE, None))


class _RawCounter:
    """Counts the reads and writes of canopen's ``Variable.raw`` while active."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.count = 0
        prop = Variable.raw

        def get(var: Variable) -> object:
            self.count += 1
            return prop.fget(var)  # type: ignore[misc]

        def put(var: Variable, value: object) -> None:
            self.count += 1
            prop.fset(var, value)  # type: ignore[misc]

        monkeypatch.setattr(Variable, "raw", property(get, put))


@settings(max_examples=150, deadline=None)
@given(layout=st.sampled_from([TPDO1, TPDO2, RPDO1, ODD_LENGTH, BIT_FIELD]), data=st.binary(min_size=0, max_size=8))
def test_pdo_values_read_what_raw_reads(layout, data: bytes) -> None:  # type: ignore[no-untyped-def]
    pdo_map = _node().tpdo[1]
    _mapped(pdo_map, layout)
    values = PdoValues(pdo_map)
    pdo_map.data = bytearray(data)  # as canopen's on_message stores a received frame
    indices = [index for index, _ in layout]
    try:
        expected = tuple(pdo_map[index].raw for index in indices)
    except Exception as exc:  # a frame shorter than the map: the same error from both
        with pytest.raises(type(exc)):
            values.read(*indices)
        with pytest.raises(type(exc)):
            values.reader(*indices)()
        return
    assert values.read(*indices) == expected
    assert values.read() == expected  # every mapped value, in map order
    assert values.read(indices[-1]) == expected[-1:]
    assert values.reader(*indices)() == expected and values.reader()() == expected
    assert values.reader(indices[-1])() == expected[-1:]


def test_pdo_values_of_the_loops_layouts_never_touch_raw(monkeypatch: pytest.MonkeyPatch) -> None:
    node = _node()
    maps = [(node.tpdo[1], TPDO1), (node.tpdo[2], TPDO2), (node.rpdo[1], RPDO1)]
    for pdo_map, layout in maps:
        _mapped(pdo_map, layout)
    counter = _RawCounter(monkeypatch)
    node.tpdo[1].data = bytearray(struct.pack("<Hl", 0x0637, -123456))
    assert PdoValues(node.tpdo[1]).read(ODIndex.STATUSWORD, ODIndex.POSITION_ACTUAL_VALUE) == (0x0637, -123456)
    assert PdoValues(node.tpdo[1]).reader(ODIndex.POSITION_ACTUAL_VALUE)() == (-123456,)
    rx = PdoValues(node.rpdo[1])
    rx.write(ODIndex.CONTROLWORD, 0x000F)
    rx.write(ODIndex.CURRENT_MODE_SETTING_VALUE, -2500)
    assert bytes(node.rpdo[1].data) == struct.pack("<Hh", 0x000F, -2500)
    rx.writer(ODIndex.CONTROLWORD, ODIndex.CURRENT_MODE_SETTING_VALUE)((0x0006, 3000))
    rx.writer(ODIndex.CURRENT_MODE_SETTING_VALUE)((-7,))
    assert bytes(node.rpdo[1].data) == struct.pack("<Hh", 0x0006, -7)
    assert counter.count == 0


@settings(max_examples=200, deadline=None)
@given(
    index=st.sampled_from([ODIndex.CONTROLWORD, ODIndex.CURRENT_MODE_SETTING_VALUE]),
    value=st.one_of(st.integers(-70_000, 70_000), st.floats(-40_000, 40_000), st.booleans()),
    layout=st.sampled_from([RPDO1, ((ODIndex.CURRENT_MODE_SETTING_VALUE, None), (ODIndex.CONTROLWORD, 8))]),
)
def test_pdo_values_write_what_raw_writes(index: int, value: float, layout) -> None:  # type: ignore[no-untyped-def]
    # Two twin maps, one written through .raw and one through PdoValues: the same bytes, or the same error.
    by_raw, by_values = _node(1).rpdo[1], _node(2).rpdo[1]
    for pdo_map in (by_raw, by_values):
        _mapped(pdo_map, layout)
        pdo_map.data[:] = b"\xa5" * len(pdo_map.data)  # earlier contents must survive where nothing is written
    try:
        by_raw[index].raw = value
    except Exception as exc:
        with pytest.raises(type(exc)):
            PdoValues(by_values).write(index, value)
        # A refused value leaves the frame as it was, as .raw does (a struct refusing it would have cleared the
        # field before raising).
        assert bytes(by_values.data) == bytes(by_raw.data) == b"\xa5" * len(by_raw.data)
        return
    PdoValues(by_values).write(index, value)
    assert bytes(by_values.data) == bytes(by_raw.data)


def test_pdo_values_follow_a_changed_map_and_name_a_missing_object() -> None:
    pdo_map = _node().tpdo[1]
    _mapped(pdo_map, TPDO1)
    values = PdoValues(pdo_map)
    position = values.reader(ODIndex.POSITION_ACTUAL_VALUE)
    velocity = values.reader(ODIndex.CURRENT_ACTUAL_VALUE, ODIndex.VELOCITY_ACTUAL_VALUE)
    pdo_map.data = bytearray(struct.pack("<Hl", 0x0237, 42))
    assert values.read(ODIndex.POSITION_ACTUAL_VALUE) == (42,) == position()
    with pytest.raises(KeyError, match="0x6078 is not mapped"):
        velocity()
    _mapped(pdo_map, TPDO2)  # remapped (canopen's clear + add_variable, as apply_pdo_layout does)
    pdo_map.data = bytearray(struct.pack("<lh", -30, 7))
    assert values.read(ODIndex.VELOCITY_ACTUAL_VALUE, ODIndex.CURRENT_ACTUAL_VALUE) == (-30, 7)
    assert velocity() == (7, -30)
    with pytest.raises(KeyError, match="0x6064 is not mapped"):
        values.read(ODIndex.POSITION_ACTUAL_VALUE)
    with pytest.raises(KeyError, match="0x6064 is not mapped"):
        position()
    with pytest.raises(KeyError, match="0x2030 is not mapped"):
        values.write(ODIndex.CURRENT_MODE_SETTING_VALUE, 1)
    with pytest.raises(KeyError, match="0x2030 is not mapped"):
        values.writer(ODIndex.CURRENT_MODE_SETTING_VALUE)((1,))


# Objects the EDS does not have, added to a node's dictionary: REAL32 and REAL64, and integers with limits.
REAL32, REAL64, LIMITED_I8, LIMITED_U32 = 0x2100, 0x2101, 0x2102, 0x2103


@functools.cache
def _extended_node(node_id: int) -> BaseNode402:
    """One node per ID for the whole module (reading the EDS is most of an example's time); tests remap its maps."""
    node = _node(node_id)
    for index, data_type, low, high in (
        (REAL32, datatypes.REAL32, None, None), (REAL64, datatypes.REAL64, None, None),
        (LIMITED_I8, datatypes.INTEGER8, -10, 10), (LIMITED_U32, datatypes.UNSIGNED32, None, 1000),
    ):  # fmt: skip
        var = ODVariable(f"extra 0x{index:04X}", index, 0)
        var.data_type, var.access_type, var.min, var.max = data_type, "rw", low, high
        node.object_dictionary.add_object(var)
    return node


WRITER_LAYOUTS = [
    RPDO1,
    ((ODIndex.CURRENT_MODE_SETTING_VALUE, None), (ODIndex.CONTROLWORD, 8)),  # a field PdoValues leaves to .raw
    ((ODIndex.CURRENT_MODE_SETTING_VALUE, None), (REAL32, None), (ODIndex.CONTROLWORD, None)),
    ((REAL64, None),),
    ((LIMITED_I8, None), (REAL32, None), (ODIndex.CURRENT_MODE_SETTING_VALUE, None)),
    ((LIMITED_U32, None), (ODIndex.CONTROLWORD, None), (LIMITED_I8, None)),
]
# Within and beyond each type and each object's limits (REAL32's largest float and the next), and other types.
writer_values = st.one_of(
    st.integers(-70_000, 70_000), st.integers(-(2**70), 2**70), st.floats(allow_nan=True), st.booleans(),
    st.sampled_from([3.4028234663852886e38, 3.4028235677973366e38, 2**128, -1e300, 1000, 1001, -10, -11, 255]),
)


def _written(mapped: list[int], data: st.DataObject) -> tuple[int, ...]:
    """Objects to write: most often a run of the map's (what a writer packs at once), else any of them."""
    if data.draw(st.integers(0, 3)):
        first = data.draw(st.integers(0, len(mapped) - 1))
        return tuple(mapped[first : data.draw(st.integers(first + 1, len(mapped)))])
    return tuple(data.draw(st.lists(st.sampled_from(mapped), min_size=1, max_size=len(mapped) + 1)))


@settings(max_examples=400, deadline=None)
@given(layout=st.sampled_from(WRITER_LAYOUTS), data=st.data())
def test_pdo_values_writer_writes_what_write_values_writes(layout, data: st.DataObject) -> None:  # type: ignore[no-untyped-def]
    # Triplet maps, written by write_values, by a writer and by canopen's .raw one value after the other: the same
    # bytes, or the same error with the same bytes (the values before the refused one written, the rest untouched).
    by_values, by_writer, by_raw = _extended_node(1).rpdo[1], _extended_node(2).rpdo[1], _extended_node(3).rpdo[1]
    for pdo_map in (by_values, by_writer, by_raw):
        _mapped(pdo_map, layout)
        pdo_map.data[:] = b"\xa5" * len(pdo_map.data)  # earlier contents must survive where nothing is written
    indices = _written([index for index, _ in layout], data)
    count = data.draw(st.sampled_from([len(indices)] * 4 + [len(indices) - 1, len(indices) + 1]))
    values = tuple(data.draw(st.lists(writer_values, min_size=count, max_size=count)))
    outcomes = []
    writer = PdoValues(by_writer).writer(*indices)
    def by_raw_values() -> None:
        for index, value in zip(indices, values):
            by_raw[index].raw = value

    by_write_values = lambda: PdoValues(by_values).write_values(tuple(zip(indices, values)))  # noqa: E731
    for action in (by_write_values, lambda: writer(values), by_raw_values):
        try:
            action()
            outcomes.append(None)
        except Exception as exc:
            outcomes.append((type(exc), str(exc)))
    assert outcomes[0] == outcomes[1]
    assert bytes(by_writer.data) == bytes(by_values.data)
    assert (outcomes[2] is None) == (outcomes[0] is None)
    assert bytes(by_raw.data) == bytes(by_values.data)


def test_pdo_values_writer_follows_a_changed_map() -> None:
    pdo_map = _node().rpdo[1]
    _mapped(pdo_map, RPDO1)
    write = PdoValues(pdo_map).writer(ODIndex.CONTROLWORD, ODIndex.CURRENT_MODE_SETTING_VALUE)
    write((0x000F, -300))
    assert bytes(pdo_map.data) == struct.pack("<Hh", 0x000F, -300)
    _mapped(pdo_map, ((ODIndex.CURRENT_MODE_SETTING_VALUE, None), (ODIndex.CONTROLWORD, None)))
    write((0x0006, 12))
    assert bytes(pdo_map.data) == struct.pack("<hH", 12, 0x0006)


# -- the task-space laws: float path against the numpy reference --------------------------------------------

MOTOR = MotorParameters.maxon_148867()
PLATFORM = RehabPlatform()
COUPLED = CoupledPlant(PLATFORM, seed003_coupling(), MOTOR.rotor_inertia_kg_m2, 2e-6)
BOX = PLATFORM.params.workspace_box_m
FRICTION = cl.JointFriction(viscous=(0.05, 0.04, 3.0), coulomb=(0.2, 0.1, 4.0))
# The tolerance: both paths evaluate exact formulas of the same efforts (the float path as M J^-1 (u - Jd qd) +
# c + g, the numpy path as J^T (M_bar u + c_bar + g_bar)), each with rounding of order eps cond(J) relative to the
# largest term it sums; cond(J) stays below 13 in the operating box, so 1e-12 of that term bounds the difference
# with a margin of about 50.
TOLERANCE = 1e-12


def _scale(model, q: np.ndarray, qd: np.ndarray, reference: Reference, law) -> float:  # type: ignore[no-untyped-def]
    """The largest effort a term of the law contributes: |J^T M_bar u| or |J^T (c_bar + g_bar)| (N m or N)."""
    terms = cl.task_space_terms(model, q, qd)
    x, xd = terms.position, terms.jacobian @ qd
    u = np.abs(reference.acceleration) + law.kv * np.abs(reference.velocity - xd) + law.kp * np.abs(reference.position - x)
    if hasattr(law, "ki"):
        u = u + law.ki * np.abs(law.integral)
    jt = np.abs(terms.jacobian.T)
    return float(max(np.max(jt @ (np.abs(terms.mass) @ u)), np.max(jt @ np.abs(terms.coriolis + terms.gravity)), 1e-3))


states = st.tuples(
    st.tuples(*(st.floats(lo, hi) for lo, hi in BOX)),  # platform pose in the operating box
    st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-0.5, 0.5)),  # qd (rad/s, rad/s, m/s)
    st.tuples(*(st.floats(lo - 0.05, hi + 0.05) for lo, hi in BOX)),  # X_d
    st.tuples(*(st.floats(-0.5, 0.5) for _ in range(3))),  # X_d_dot
    st.tuples(*(st.floats(-3.0, 3.0) for _ in range(3))),  # X_d_ddot
    st.tuples(*(st.floats(-0.05, 0.05) for _ in range(3))),  # the integral S
    st.booleans(),  # with friction
)


def _state(drawn):  # type: ignore[no-untyped-def]
    pose, qd, xd, xd_dot, xd_ddot, integral, friction = drawn
    q = PLATFORM.inverse_kinematics(np.array(pose))
    reference = Reference(np.array(xd), np.array(xd_dot), np.array(xd_ddot))
    return q, np.array(qd), reference, np.array(integral), FRICTION if friction else None


@settings(max_examples=120, deadline=None)
@given(drawn=states, gains=st.sampled_from([cl.SEED003_EQ96, cl.SEED003_EQ98, cl.SEED003_EQ99]))
def test_computed_torque_float_path_gives_the_numpy_efforts(drawn, gains: cl.CtGains) -> None:  # type: ignore[no-untyped-def]
    q, qd, reference, integral, friction = _state(drawn)
    fast = cl.ComputedTorqueIntegral(COUPLED, gains, friction=friction)
    slow = cl.ComputedTorqueIntegral(COUPLED, gains, friction=friction, fast=False)
    assert fast.fast and not slow.fast
    fast.integral, slow.integral = integral.copy(), integral.copy()
    scale = _scale(COUPLED, q, qd, reference, slow)
    tau_slow = slow.update(0.0, q, qd, reference)
    tau_fast = fast.update(0.0, q, qd, reference)
    np.testing.assert_allclose(tau_fast, tau_slow, rtol=0, atol=TOLERANCE * scale)
    a, b = fast.last, slow.last
    assert a is not None and b is not None
    np.testing.assert_allclose(a.position, b.position, rtol=0, atol=1e-15)  # X = FK(q): the same arithmetic
    np.testing.assert_allclose(a.error, b.error, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fast.integral, slow.integral, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.velocity, b.velocity, rtol=1e-12, atol=1e-14)
    force_scale = float(np.max(np.abs(b.force))) + scale
    np.testing.assert_allclose(a.force, b.force, rtol=0, atol=TOLERANCE * force_scale)


@settings(max_examples=80, deadline=None)
@given(drawn=states)
def test_impedance_float_path_gives_the_numpy_efforts(drawn) -> None:  # type: ignore[no-untyped-def]
    q, qd, reference, _, friction = _state(drawn)
    fast = cl.ImpedanceControl(COUPLED, cl.SEED003_IMPEDANCE.scaled(4.0), friction=friction)
    slow = cl.ImpedanceControl(COUPLED, cl.SEED003_IMPEDANCE.scaled(4.0), friction=friction, fast=False)
    scale = _scale(COUPLED, q, qd, reference, slow)
    np.testing.assert_allclose(fast.update(0.0, q, qd, reference), slow.update(0.0, q, qd, reference), rtol=0, atol=TOLERANCE * scale)


def test_the_float_path_serves_models_without_task_space_dynamics_only() -> None:
    assert cl.ComputedTorqueIntegral(COUPLED).fast
    assert not cl.ComputedTorqueIntegral(PLATFORM).fast  # the platform's own eq. 63 terms, as before
    assert not cl.ImpedanceControl(COUPLED, fast=False).fast


def test_the_float_path_asks_a_model_without_combined_terms_one_term_at_a_time() -> None:
    # The Delta's dynamics_terms gives M, c, g without J and X: the float path falls back to the calls of
    # task_space_terms, with the rotors of the coupled model in M.
    delta = DeltaRobot()
    coupled = CoupledPlant(delta, seed003_coupling(), MOTOR.rotor_inertia_kg_m2)
    q = delta.inverse_kinematics(np.array([0.05, -0.03, -1.6]))
    qd = np.array([0.3, -0.2, 0.1])
    reference = Reference(np.array([0.06, -0.02, -1.58]), np.array([0.1, 0.0, -0.1]), np.array([0.5, 0.2, 0.0]))
    fast, slow = cl.ComputedTorqueIntegral(coupled), cl.ComputedTorqueIntegral(coupled, fast=False)
    for _ in range(3):  # the first call finds out, the next ones take the fallback directly
        tau_fast, tau_slow = fast.update(0.0, q, qd, reference), slow.update(0.0, q, qd, reference)
        np.testing.assert_allclose(tau_fast, tau_slow, rtol=0, atol=TOLERANCE * _scale(coupled, q, qd, reference, slow))


def test_a_singular_jacobian_is_refused_by_the_float_path() -> None:
    singular, z = ((1.0, 2.0, 3.0), (2.0, 4.0, 6.0), (0.0, 0.0, 1.0)), (0.0, 0.0, 0.0)
    law = cl.ComputedTorqueIntegral(COUPLED)
    law._floats.law_pass = None  # the terms' path (the one-pass law reports it as a status, then takes this one)
    law._floats.all_terms = lambda q, qd: (singular, z, singular, z, z)  # type: ignore[method-assign]
    with pytest.raises(cl.SingularityError, match="singular"):
        law.update(0.0, np.array(PLATFORM.home_configuration()), np.zeros(3), Reference(np.zeros(3), np.zeros(3), np.zeros(3)))


@settings(max_examples=60, deadline=None)
@given(
    point=st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-1.7, -1.55)),
    rates=st.tuples(*(st.floats(-3.0, 3.0) for _ in range(9))),
    gains=st.sampled_from([(100.0, 20.0), ((90.0, 100.0, 110.0), (18.0, 20.0, 22.0))]),
)
def test_pd_computed_torque_gives_the_numpy_torques_bit_for_bit(point, rates, gains) -> None:  # type: ignore[no-untyped-def]
    delta = DeltaRobot()
    coupled = CoupledPlant(delta, seed003_coupling(), MOTOR.rotor_inertia_kg_m2, 1e-5)
    q = delta.inverse_kinematics(np.array(point))
    qd, dq, qdd = np.array(rates[:3]), np.array(rates[3:6]) * 0.01, np.array(rates[6:])
    reference = Reference(q + dq, qd * 0.5, qdd)
    kp, kd = gains
    law = cl.PdComputedTorque(coupled, kp, kd, friction=FRICTION)
    expected = cl.pd_computed_torque(
        coupled, q, qd, reference.position, reference.velocity, reference.acceleration, law.kp, law.kd
    ) + FRICTION.torque(qd)
    np.testing.assert_array_equal(law.update(0.0, q, qd, reference), expected)


def test_joint_friction_floats_are_its_numpy_torque() -> None:
    qd = [0.3, -0.0, 0.0, -2.0]
    friction = cl.JointFriction(viscous=(0.1, 0.2, 0.3, 0.4), coulomb=(1.0, -2.0, 3.0, 4.0))
    assert friction.torque_floats(qd) == friction.torque(np.array(qd)).tolist()


# -- the loop's record is the numpy chain, bit for bit --------------------------------------------------------


def _platform_run(**options: object) -> tuple[CyclicController, CoSimulation]:
    plant = RehabPlatform()
    coupling = seed003_coupling()
    drives = [EposDrive(n) for n in (1, 2, 3)]
    cosim = CoSimulation(drives, coupling, plant, q0=plant.home_configuration(), clamped=True, record=True)
    network = LockstepNetwork(cosim.make_scheduler())
    network.run_for(100)
    nodes = []
    for n in (1, 2, 3):
        node = BaseNode402(n, eds_path())
        network.add_node(node)
        node.sdo[0x60F6][1].raw = 644
        node.sdo[0x60F6][2].raw = 2236
        nodes.append(node)
    model = CoupledPlant(RehabPlatform(plant.params), coupling, MOTOR.rotor_inertia_kg_m2)
    law = cl.ComputedTorqueIntegral(model, cl.SEED003_EQ98, period_s=1e-3)
    trajectory = QuinticMove(tuple(plant.home_pose), (0.05, 0.03, 0.6), duration_s=0.1)
    controller = CyclicController(network, nodes, law, trajectory, coupling, period_us=1000, motors=MOTOR, **options)  # type: ignore[arg-type]
    controller.configure(home_q=plant.home_configuration())
    cosim.release()
    return controller, cosim


@pytest.mark.parametrize(
    "options",
    [{}, {"layout": CURRENT_MODE_COMPACT, "velocity_window": 3, "rest_speed": 0.05}],
    ids=["sync-layout", "compact-windowed-rest"],
)
def test_the_platform_loops_record_is_the_numpy_chain(options: dict) -> None:
    controller, _ = _platform_run(**options)
    r = controller.run(0.12)
    coupling = controller.coupling
    cpt = controller.counts_per_turn
    window = int(options.get("velocity_window", 1))
    for k in range(len(r)):
        if "velocity_window" in options:
            first = max(0, k - window)
            span = k - first
            speeds = (
                np.zeros(3)
                if span == 0
                else (r.position_qc[k] - r.position_qc[first]) / cpt.astype(float) * 60.0 / (r.bus_time_s[k] - r.bus_time_s[first])
            )
        else:
            speeds = r.velocity_rpm[k]
        q, qd = joint_state_from_actuals(
            coupling, r.position_qc[k], speeds, cpt, home_qc=controller.home_qc, home_angle_rad=controller.home_angle_rad
        )
        np.testing.assert_array_equal(r.q[k], q)
        np.testing.assert_array_equal(r.qd[k], qd)
        branch = qd
        if "rest_speed" in options:
            rest = controller.rest_speed
            hold = controller.law.model.gravity(q)
            branch = np.where(np.abs(qd) < rest, np.sign(r.tau[k] - hold) * rest, qd)
        tau_m, current = currents_for_torques(coupling, r.tau[k], branch, controller.torque_constants_nm_a)
        np.testing.assert_array_equal(r.motor_torque_nm[k], tau_m)
        np.testing.assert_array_equal(r.current_demand_a[k], current)
        setpoint, clipped = setpoints_ma(current, controller.current_limits_ma)
        np.testing.assert_array_equal(r.current_setpoint_ma[k], setpoint)
        np.testing.assert_array_equal(r.clipped[k], clipped)
    assert not r.missing_pdos.any() and np.all(r.statusword & 0x006F == 0x0027)
    # the RxPDOs carry the record's set-points, encoded as canopen encodes controlword and 0x2030
    sent = [f for f in controller.network.sent if 0x201 <= f.can_id <= 0x203]
    last = {f.can_id: f.data for f in sent[-3:]}
    assert last == {0x201 + j: struct.pack("<Hh", 0x000F, int(r.current_setpoint_ma[-1, j])) for j in range(3)}
    controller.network.disconnect()


def test_step_gives_the_cycle_as_arrays() -> None:
    controller, _ = _platform_run()
    controller.start()
    sample = controller.step()
    assert sample.k == 0 and controller.cycle == 1
    for name in ("statusword", "position_qc", "velocity_rpm", "current_actual_ma", "current_setpoint_ma"):
        value = getattr(sample, name)
        assert isinstance(value, np.ndarray) and value.dtype == np.int64 and value.shape == (3,), name
    for name in ("q", "qd", "law_output", "tau", "motor_torque_nm", "current_demand_a"):
        value = getattr(sample, name)
        assert isinstance(value, np.ndarray) and value.dtype == np.float64 and value.shape == (3,), name
    assert sample.clipped.dtype == bool
    assert isinstance(controller.motor_speed_rpm, np.ndarray) and controller.motor_speed_rpm.shape == (3,)
    controller.network.disconnect()


# -- lockstep batching, the set-point -------------------------------------------------------------------------


def test_deferred_sends_run_once_per_outer_block_and_not_after_an_error() -> None:
    network = LockstepNetwork(Scheduler([EposDrive(1)]))
    start = network.now_us
    with network.deferred():
        network.send_message(0x201, b"\x0f\x00\x00\x00")
        with network.deferred():
            network.send_message(0x201, b"\x0f\x00\x01\x00")
        assert network.now_us == start  # nothing has run yet: the outer block runs
    assert network.now_us == start + network.response_time_us
    assert [f.timestamp_us for f in network.sent] == [start, start]
    with pytest.raises(RuntimeError, match="boom"):
        with network.deferred():
            network.send_message(0x201, b"\x0f\x00\x02\x00")
            raise RuntimeError("boom")
    assert network.now_us == start + network.response_time_us  # queued, but not run
    network.send_message(0x080, b"")  # an ordinary send afterwards runs as usual
    assert network.now_us == start + 2 * network.response_time_us


def test_a_set_point_hands_out_one_read_only_reference() -> None:
    point = SetPoint((0.1, 0.1, 0.552))
    first, second = point(0.0), point(1.5)
    assert first is second
    np.testing.assert_array_equal(first.position, [0.1, 0.1, 0.552])
    for array in first:
        with pytest.raises(ValueError):
            array[0] = 1.0
    assert dataclasses.replace(point, position=(0.0, 0.0, 0.6))(0.0).position.tolist() == [0.0, 0.0, 0.6]


def test_deferred_until_runs_on_to_that_time_in_one_run() -> None:
    def run(until: bool) -> tuple[list[tuple[int, bytes, int]], int, list[int]]:
        network = LockstepNetwork(Scheduler([EposDrive(1), EposDrive(2)]))
        calls: list[int] = []
        inner = network.scheduler.run_until

        def counted(t_us: int) -> None:
            calls.append(t_us)
            inner(t_us)

        network.scheduler.run_until = counted  # type: ignore[method-assign]
        network.run_for(1000)
        calls.clear()
        target = network.now_us + 700
        with network.deferred(target if until else None):
            network.send_message(0x000, b"\x01\x00")  # NMT start all: the drives go Operational
            network.send_message(0x080, b"")  # and take this SYNC
        if not until:
            network.run_until(target)
        assert network.now_us == target
        frames = [(f.can_id, bytes(f.data), f.timestamp_us) for f in network.received]
        states = [d.nmt.state for d in network.scheduler.drives]
        network.disconnect()
        return frames, len(calls), states  # type: ignore[return-value]

    ahead, plain = run(True), run(False)
    assert ahead[0] == plain[0] and ahead[2] == plain[2]  # the same frames at the same times, the same drives
    assert (ahead[1], plain[1]) == (1, 2)  # one run of the scheduler instead of two


def test_deferred_until_is_checked_and_the_outer_blocks_value_counts() -> None:
    network = LockstepNetwork(Scheduler([EposDrive(1)]))
    with pytest.raises(ValueError, match="until_us"):
        network.deferred(150)
    start = network.now_us
    with network.deferred(start + 500):
        network.send_message(0x080, b"")
        with network.deferred(start + 900):  # inner: ignored
            network.send_message(0x080, b"")
    assert network.now_us == start + 500
    with network.deferred(start + 500):  # already past: the response time only
        network.send_message(0x080, b"")
    assert network.now_us == start + 500 + network.response_time_us
    with network.deferred():  # no value: the earlier one is not kept
        network.send_message(0x080, b"")
    assert network.now_us == start + 500 + 2 * network.response_time_us


def test_run_goes_on_to_the_next_cycle_in_one_run_and_records_what_step_records() -> None:
    # run() hands each cycle but the last the next one's start (LockstepNetwork.deferred(until_us)); a loop of
    # step() does not. Every record field and the co-simulation's history must be the same to the bit.
    ran, ran_cosim = _platform_run()
    stepped, stepped_cosim = _platform_run()
    calls: list[int] = []
    inner = ran.network.scheduler.run_until
    inner_ahead = ran.network.scheduler.run_ahead

    def counted(t_us: int) -> None:
        calls.append(t_us)
        inner(t_us)

    def counted_ahead(t_us: int, hold_from_us: int) -> None:
        calls.append(t_us)
        inner_ahead(t_us, hold_from_us)

    ran.network.scheduler.run_until = counted  # type: ignore[method-assign]
    ran.network.scheduler.run_ahead = counted_ahead  # type: ignore[method-assign]
    record = ran.run(cycles=40)
    stepped.start()
    samples = [stepped.step() for _ in range(40)]
    for name in ("statusword", "position_qc", "velocity_rpm", "current_actual_ma", "current_setpoint_ma", "q", "qd",
                 "law_output", "motor_torque_nm", "current_demand_a"):  # fmt: skip
        expected = np.array([getattr(s, name) for s in samples])
        assert np.asarray(getattr(record, name)).tobytes() == expected.tobytes(), name
    a, b = ran_cosim.history(), stepped_cosim.history()
    assert a.q.tobytes() == b.q.tobytes() and a.motor_torque_nm.tobytes() == b.motor_torque_nm.tobytes()
    assert ran.network.now_us == stepped.network.now_us  # the last cycle stops where step() stops
    # Per cycle but the last: one run, the SYNC's, on to the next cycle's start (LockstepNetwork.look_ahead); the
    # last: the SYNC's and the RxPDOs' response time. A loop of step() runs three times a cycle but the first: the
    # SYNC, the response time, the wait.
    assert len(calls) == 39 + 2
    ran.network.disconnect()
    stepped.network.disconnect()
