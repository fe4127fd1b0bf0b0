"""The host cycle's shortcuts against what they replace, bit for bit (the bench digests must not move).

- the task-space laws' one pass over the platform (``RehabPlatform.task_terms_floats``) against the same law
  asking ``dynamics_terms`` and ``jacobian_dot`` one after the other; the computed torque's integral, kept as
  floats between samples, against the array it was;
- the loop's scalar maps of the transmissions (``hil.host.controller._transmission_map``) against the
  transmissions' own methods;
- ``PdoValues.write_values`` against one ``write`` per value, and the loop's own maps (``_DrivePdos``, through
  ``PdoValues.reader`` / ``writer``) against ``.raw`` and what ``write_values`` / ``write`` sent;
- the frames ``epos.frames.new_frame`` fills slot by slot (the lockstep network's, restamped, sampled TPDOs)
  against ``CanFrame``'s constructor.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import pickle
import struct
from collections.abc import Callable

import canopen
import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402
from hypothesis import given, settings
from hypothesis import strategies as st

from canopen_dict import eds_path
from canopen_dict.indices import ODIndex
from epos import MotorParameters
from epos.frames import CanFrame
from hil.cosim import CoupledPlant, seed003_coupling
from hil.host import control_laws as cl
from hil.host.controller import CONTROLWORD_ENABLE, _DrivePdos, _transmission_map
from hil.host.epos2 import PdoValues
from epos.frames import new_frame
from hil.host.trajectories import Reference
from plant.rehab_platform import RehabPlatform
from plant.transmission import GearTransmission, LinearTransmission

MOTOR = MotorParameters.maxon_148867()
PLATFORM = RehabPlatform()
COUPLED = CoupledPlant(PLATFORM, seed003_coupling(), MOTOR.rotor_inertia_kg_m2, 2e-6)
BOX = PLATFORM.params.workspace_box_m
FRICTION = cl.JointFriction(viscous=(0.05, 0.04, 3.0), coulomb=(0.2, 0.1, 4.0))


def _bits(values: object) -> bytes:
    return np.ascontiguousarray(np.asarray(values, dtype=float)).tobytes()


# -- the laws: one pass against the separate calls --------------------------------------------------------

states = st.tuples(
    st.tuples(*(st.floats(lo, hi) for lo, hi in BOX)),
    st.tuples(st.floats(-2.0, 2.0) | st.just(0.0), st.floats(-2.0, 2.0), st.floats(-0.5, 0.5) | st.just(0.0)),
    st.tuples(*(st.floats(lo - 0.05, hi + 0.05) for lo, hi in BOX)),
    st.tuples(*(st.floats(-0.5, 0.5) for _ in range(3))),
    st.tuples(*(st.floats(-3.0, 3.0) for _ in range(3))),
    st.booleans(),
)


def _pair(law_type: type, friction: cl.JointFriction | None, **kwargs: object) -> tuple[object, object]:
    one = law_type(COUPLED, friction=friction, **kwargs)
    separate = law_type(COUPLED, friction=friction, **kwargs)
    assert one._floats._one_pass is not None  # type: ignore[attr-defined]
    separate._floats._one_pass = None  # type: ignore[attr-defined]
    return one, separate


@settings(max_examples=150, deadline=None)
@given(drawn=states)
def test_the_computed_torque_one_pass_gives_the_bits_of_the_separate_calls(drawn) -> None:  # type: ignore[no-untyped-def]
    pose, qd, xd, xd_dot, xd_ddot, friction = drawn
    q = PLATFORM.inverse_kinematics(np.array(pose))
    reference = Reference(np.array(xd), np.array(xd_dot), np.array(xd_ddot))
    one, separate = _pair(cl.ComputedTorqueIntegral, FRICTION if friction else None, gains=cl.SEED003_EQ98)
    for _ in range(2):  # the second sample with the integral the first left
        a, b = one.update(0.0, q, np.array(qd), reference), separate.update(0.0, q, np.array(qd), reference)
        assert _bits(a) == _bits(b)
        assert _bits(one.integral) == _bits(separate.integral)
        for x, y in zip(one.last, separate.last):
            assert _bits(x) == _bits(y)


@settings(max_examples=60, deadline=None)
@given(drawn=states)
def test_the_impedance_one_pass_gives_the_bits_of_the_separate_calls(drawn) -> None:  # type: ignore[no-untyped-def]
    pose, qd, xd, xd_dot, xd_ddot, friction = drawn
    q = PLATFORM.inverse_kinematics(np.array(pose))
    reference = Reference(np.array(xd), np.array(xd_dot), np.array(xd_ddot))
    one, separate = _pair(cl.ImpedanceControl, FRICTION if friction else None)
    assert _bits(one.update(0.0, q, np.array(qd), reference)) == _bits(separate.update(0.0, q, np.array(qd), reference))


def test_the_integral_is_the_array_it_was_and_can_be_read_changed_and_set_between_samples() -> None:
    # The float path keeps S as floats between samples; what a reader sees (and changes) is the array the
    # law kept before: np.array([s + e dt]) of the previous array's floats after each sample.
    law = cl.ComputedTorqueIntegral(COUPLED, gains=cl.SEED003_EQ98)
    q = PLATFORM.inverse_kinematics(np.array([0.02, -0.03, 0.58]))
    qd = np.array([0.3, -0.1, 0.02])
    reference = Reference(np.array([0.03, 0.01, 0.6]), np.array([0.1, 0.0, -0.1]), np.array([0.2, 0.5, 0.0]))
    expected = np.zeros(3)
    for k in range(8):
        law.update(k * 1e-3, q, qd, reference)
        assert law.last is not None
        expected = np.array([s + e * law.period_s for s, e in zip(expected.tolist(), law.last.error.tolist())])
        if k % 3 == 1:
            continue  # not read: the next sample starts from the floats
        seen = law.integral
        assert seen is law.integral and _bits(seen) == _bits(expected)
        if k == 2:
            seen[1] += 1e-3  # in place, as on the attribute it was
            expected[1] += 1e-3
        if k == 5:
            law.integral = np.array([1e-3, -2e-3, 5e-4])
            expected = law.integral.copy()
    assert _bits(law.integral) == _bits(expected)
    law.reset()
    assert _bits(law.integral) == _bits(np.zeros(3)) and law.last is None


def test_a_plant_that_overrides_jacobian_dot_is_asked_separately() -> None:
    class Stiff(RehabPlatform):
        def jacobian_dot(self, q, qd):  # type: ignore[no-untyped-def]
            return np.zeros((3, 3))

    stiff = CoupledPlant(Stiff(), seed003_coupling(), MOTOR.rotor_inertia_kg_m2)
    assert cl.ComputedTorqueIntegral(stiff)._floats._one_pass is None  # type: ignore[union-attr]
    assert cl.ComputedTorqueIntegral(COUPLED)._floats._one_pass is not None  # type: ignore[union-attr]


# -- the transmissions' maps ------------------------------------------------------------------------------

TRANSMISSIONS = [
    GearTransmission(43.0, 0.72, name="g"),
    GearTransmission(43.0, 0.72, sign=-1, offset_rad=0.3, name="g-"),
    GearTransmission(96.0, 1.0, name="ideal"),
    LinearTransmission(0.12, 0.72, ratio=43.0, name="belt"),
    LinearTransmission(0.005, 0.6, sign=-1, offset_m=-0.02, name="screw"),
]
values = st.floats(-1e3, 1e3, allow_nan=False) | st.sampled_from([0.0, -0.0, 1e-300, -1e-300])


def _apply(fmap, angle: float, omega: float, effort: float, speed: float) -> tuple[float, float, float]:  # type: ignore[no-untyped-def]
    # the controller's arithmetic (CyclicController._cycle, steps 2 and 4)
    gear, a, b, offset, efficiency = fmap
    if gear:
        q, qd, ideal = a * angle / b + offset, a * omega / b, a * effort / b
    else:
        q, qd, ideal = a * angle + offset, a * omega, a * effort
    m = efficiency * ideal if ((effort > 0.0) - (effort < 0.0)) * ((speed > 0.0) - (speed < 0.0)) < 0 else ideal / efficiency
    return q, qd, m


@settings(max_examples=300, deadline=None)
@given(which=st.integers(0, len(TRANSMISSIONS) - 1), angle=values, omega=values, effort=values, speed=values)
def test_the_loops_transmission_maps_are_the_methods_bit_for_bit(
    which: int, angle: float, omega: float, effort: float, speed: float
) -> None:
    t = TRANSMISSIONS[which]
    fmap = _transmission_map(t)
    assert fmap is not None
    expected = (t.joint_position(angle), t.joint_velocity(omega), t.motor_torque_for(effort, speed))
    assert struct.pack("<3d", *_apply(fmap, angle, omega, effort, speed)) == struct.pack("<3d", *expected)


def test_other_transmissions_keep_their_methods() -> None:
    @dataclasses.dataclass(frozen=True, slots=True)
    class Geared(GearTransmission):
        pass

    assert _transmission_map(Geared(10.0, 0.9, name="sub")) is None
    assert _transmission_map(object()) is None


# -- PdoValues.write_values -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("controlword", "current"),
    [(0x000F, -120), (0x0006, 0), (0xFFFF, 32767), (0x000F, -32768), (0x000F, 40000), (0x000F, 2.5)],
)
def test_write_values_writes_what_one_write_per_value_writes(controlword: int, current: object) -> None:
    maps = []
    for _ in range(2):
        node = BaseNode402(1, eds_path())
        pdo_map = node.rpdo[1]
        pdo_map.clear()
        pdo_map.add_variable(ODIndex.CONTROLWORD, 0)
        pdo_map.add_variable(ODIndex.CURRENT_MODE_SETTING_VALUE, 0)
        maps.append(pdo_map)
    one, each = PdoValues(maps[0]), PdoValues(maps[1])
    outcomes = []
    for action in (
        lambda: one.write_values(((ODIndex.CONTROLWORD, controlword), (ODIndex.CURRENT_MODE_SETTING_VALUE, current))),
        lambda: (each.write(ODIndex.CONTROLWORD, controlword), each.write(ODIndex.CURRENT_MODE_SETTING_VALUE, current)),
    ):
        try:
            action()
            outcomes.append(None)
        except Exception as exc:  # canopen's own error for a value that does not fit: the same for both
            outcomes.append((type(exc), str(exc)))
    assert outcomes[0] == outcomes[1]
    assert bytes(maps[0].data) == bytes(maps[1].data)


def test_write_values_names_a_missing_object() -> None:
    pdo_map = BaseNode402(1, eds_path()).rpdo[1]
    pdo_map.clear()
    pdo_map.add_variable(ODIndex.CONTROLWORD, 0)
    values = PdoValues(pdo_map)
    with pytest.raises(KeyError, match="0x2030 is not mapped"):
        values.write_values(((ODIndex.CONTROLWORD, 0x000F), (ODIndex.CURRENT_MODE_SETTING_VALUE, 1)))
    assert struct.unpack("<H", bytes(pdo_map.data)) == (0x000F,)


# -- the loop's PDO maps (hil.host.controller._DrivePdos) against .raw ------------------------------------


@functools.cache
def _loop_node(which: int, twin: int) -> tuple[BaseNode402, list[tuple[int, bytes]]]:
    """A node mapped as ``LOOP_LAYOUTS[which]`` on a network that keeps what is sent; one per layout and twin
    (reading the EDS is most of an example's time)."""
    rx, tx = LOOP_LAYOUTS[which][:2]
    sent: list[tuple[int, bytes]] = []
    node = BaseNode402(1, eds_path())
    network = canopen.Network()
    network.send_message = (  # type: ignore[method-assign]
        lambda can_id, data, remote=False: sent.append((can_id, bytes(data)))
    )
    network.add_node(node)
    for maps, layout in ((node.rpdo, rx), (node.tpdo, tx)):
        for number, objects in layout.items():
            maps[number].clear()
            for index in objects:
                maps[number].add_variable(index, 0)
    return node, sent


_SW, _PA = ODIndex.STATUSWORD, ODIndex.POSITION_ACTUAL_VALUE
_VA, _CA = ODIndex.VELOCITY_ACTUAL_VALUE, ODIndex.CURRENT_ACTUAL_VALUE
_CW, _CUR = ODIndex.CONTROLWORD, ODIndex.CURRENT_MODE_SETTING_VALUE
# (RxPDOs, TxPDOs, where the loop finds the four actual values, the controlword's RxPDO, the set value's RxPDO)
LOOP_LAYOUTS = [
    ({1: (_CW, _CUR)}, {1: (_SW, _PA), 2: (_VA, _CA)}, (1, 1, 2, 2), 1, 1),  # CURRENT_MODE_SYNC
    ({1: (_CW, _CUR)}, {1: (_SW, _PA)}, (1, 1, None, None), 1, 1),  # CURRENT_MODE_COMPACT's synchronous part
    ({1: (_CW,), 2: (_CUR,)}, {1: (_PA,), 2: (_CA, _SW)}, (2, 1, None, 2), 1, 2),  # one object per RxPDO
    ({1: (_CUR, _CW)}, {1: (_VA, _SW), 2: (_PA,)}, (1, 2, 1, None), 1, 1),  # the set value first
    ({1: (_CUR,)}, {1: (_SW, _PA)}, (1, 1, None, None), None, 1),  # no controlword in the PDOs
]


def _sent_as_before(node: BaseNode402, rx: dict[int, tuple[int, ...]], rx_control: int | None, rx_current: int,
                    current: int) -> Callable[[], None]:  # fmt: skip
    """What the loop's send did through ``PdoValues.write_values`` / ``write`` (a value beyond its type reaches
    ``.raw`` after the struct has cleared its field, where ``.raw`` alone would leave it)."""

    def send() -> None:
        if rx_control == rx_current:
            PdoValues(node.rpdo[rx_current]).write_values(((_CW, CONTROLWORD_ENABLE), (_CUR, current)))
        else:
            if rx_control is not None:
                PdoValues(node.rpdo[rx_control]).write(_CW, CONTROLWORD_ENABLE)
            PdoValues(node.rpdo[rx_current]).write(_CUR, current)
        for number in sorted(rx):
            node.rpdo[number].transmit()

    return send


@settings(max_examples=200, deadline=None)
@given(
    which=st.integers(0, len(LOOP_LAYOUTS) - 1),
    current=st.integers(-40_000, 40_000) | st.sampled_from([-32768, 32767]),
    frames=st.lists(st.binary(min_size=6, max_size=8), min_size=2, max_size=2),
)
def test_the_loops_pdos_read_what_raw_reads_and_send_what_write_values_sent(
    which: int, current: int, frames: list[bytes]
) -> None:
    rx, tx, tx_of, rx_control, rx_current = LOOP_LAYOUTS[which]
    (by_raw, sent_raw), (by_loop, sent_loop) = _loop_node(which, 0), _loop_node(which, 1)
    sent_raw.clear()
    sent_loop.clear()
    pdos = _DrivePdos(by_loop, sorted(tx), sorted(rx), tx_of, rx_control, rx_current)
    for node in (by_raw, by_loop):
        for number, data in zip(sorted(tx), frames):
            node.tpdo[number].data = bytearray(data)  # as canopen's on_message stores a received frame
        for number in rx:
            node.rpdo[number].data[:] = b"\xa5" * len(node.rpdo[number].data)
    objects = (_SW, _PA, _VA, _CA)
    assert pdos.read() == [0 if of is None else by_raw.tpdo[of][index].raw for index, of in zip(objects, tx_of)]
    outcomes = []
    for send in (_sent_as_before(by_raw, rx, rx_control, rx_current, current), lambda: pdos.send(current)):
        try:
            send()
            outcomes.append(None)
        except Exception as exc:  # a set value the type cannot hold: canopen's error, the same for both
            outcomes.append((type(exc), str(exc)))
    assert outcomes[0] == outcomes[1]
    assert sent_loop == sent_raw
    assert [bytes(by_loop.rpdo[n].data) for n in sorted(rx)] == [bytes(by_raw.rpdo[n].data) for n in sorted(rx)]


# -- the frames built slot by slot (epos.frames.new_frame: the lockstep network's, restamped, sampled TPDOs) ----


@pytest.mark.parametrize(
    ("can_id", "data", "rtr", "extended", "dlc", "t_us", "error"),
    [(0x80, b"", False, False, None, 0, False), (0x201, b"\x0f\x00\x88\xff", False, False, None, 1200, False),
     (0x601, b"", True, False, 4, 7, False), (0x1ABCDE, b"\x01", False, True, None, 9, False), (0, b"", False, False, None, 3, True)],
)  # fmt: skip
def test_new_frame_is_the_constructors_frame(
    can_id: int, data: bytes, rtr: bool, extended: bool, dlc: int | None, t_us: int, error: bool
) -> None:
    assert tuple(f.name for f in dataclasses.fields(CanFrame)) == (
        "can_id", "data", "rtr", "extended", "dlc", "timestamp_us", "error"
    )  # fmt: skip  # the slots new_frame fills: a new field must be added there too
    made = new_frame(can_id, data, rtr, extended, dlc, t_us, error)
    built = CanFrame(can_id, data, rtr, extended, dlc, t_us, error)
    assert type(made) is CanFrame and made == built and hash(made) == hash(built)
    assert all(getattr(made, f.name) == getattr(built, f.name) for f in dataclasses.fields(CanFrame))
    assert not hasattr(made, "__dict__") and str(made) == str(built) and repr(made) == repr(built)
    # Filled as another class of the same slots, then made a CanFrame: copies and pickles are CanFrames too.
    for again in (copy.copy(made), copy.deepcopy(made), pickle.loads(pickle.dumps(made)), dataclasses.replace(made)):
        assert type(again) is CanFrame and again == built
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.can_id = 1  # type: ignore[misc]
