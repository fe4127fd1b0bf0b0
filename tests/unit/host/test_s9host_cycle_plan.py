"""hil.host.controller: the loop's per-run plan of its per-drive constants, and the record's flat tables.

The cycle takes ``counts_per_turn``, ``current_limits_ma``, ``home_qc``, ``home_angle_rad``,
``torque_constants_nm_a`` and ``rest_speed`` as Python numbers from a plan made when one of them is assigned
(``hil.host.control_laws._ReadOnlyArray``): these tests hold that a changed value reaches the next cycle, that changing one in place is
refused, and that ``_Rows`` stores what ``ControllerRecord.put`` stores.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil.host.controller import (
    ControllerRecord,
    CycleSample,
    _Rows,
    currents_for_torques,
    joint_state_from_actuals,
    setpoints_ma,
)
from hil.host.trajectories import Reference

from .test_fast_paths import _platform_run

CONSTANTS = ("counts_per_turn", "current_limits_ma", "home_qc", "home_angle_rad", "torque_constants_nm_a")


def test_the_per_drive_constants_are_read_only_copies() -> None:
    controller, _ = _platform_run(rest_speed=0.05)
    for name in (*CONSTANTS, "rest_speed"):
        value = getattr(controller, name)
        with pytest.raises(ValueError, match="read-only"):
            value[0] = value[1]
        given = np.array(value)  # writable
        setattr(controller, name, given)
        given[0] = given[1] + 1
        assert getattr(controller, name)[0] != given[0], name  # a copy was taken
    controller.network.disconnect()


def _expected_cycle(controller, sample: CycleSample):  # type: ignore[no-untyped-def]
    """q, qd, motor torques, currents and set-points of ``sample`` by the numpy chain, from the attributes now."""
    q, qd = joint_state_from_actuals(
        controller.coupling, sample.position_qc, sample.velocity_rpm, controller.counts_per_turn,
        home_qc=controller.home_qc, home_angle_rad=controller.home_angle_rad,
    )  # fmt: skip
    tau_m, current = currents_for_torques(controller.coupling, sample.tau, qd, controller.torque_constants_nm_a)
    setpoint, clipped = setpoints_ma(current, controller.current_limits_ma)
    return q, qd, tau_m, current, setpoint, clipped


def _assert_cycle_is(controller, sample: CycleSample) -> None:  # type: ignore[no-untyped-def]
    q, qd, tau_m, current, setpoint, clipped = _expected_cycle(controller, sample)
    np.testing.assert_array_equal(sample.q, q)
    np.testing.assert_array_equal(sample.qd, qd)
    np.testing.assert_array_equal(sample.motor_torque_nm, tau_m)
    np.testing.assert_array_equal(sample.current_demand_a, current)
    np.testing.assert_array_equal(sample.current_setpoint_ma, setpoint)
    np.testing.assert_array_equal(sample.clipped, clipped)


@pytest.mark.parametrize("name", CONSTANTS)
def test_a_constant_assigned_between_cycles_is_used_from_the_next_cycle(name: str) -> None:
    controller, _ = _platform_run()
    controller.start()
    for _ in range(3):
        _assert_cycle_is(controller, controller.step())
    old = np.array(getattr(controller, name))
    new = {
        "counts_per_turn": old * 2,
        "current_limits_ma": np.array([50, 60, 70]),  # clips every set-point of this move
        "home_qc": old + np.array([40, -25, 10]),
        "home_angle_rad": old + np.array([0.01, -0.02, 0.03]),
        "torque_constants_nm_a": old * 1.5,
    }[name]
    setattr(controller, name, new)
    sample = controller.step()
    _assert_cycle_is(controller, sample)  # with the new value ...
    setattr(controller, name, old)
    q, qd, tau_m, current, setpoint, _ = _expected_cycle(controller, sample)
    changed = [not np.array_equal(a, b) for a, b in zip((q, qd, tau_m, current, setpoint), (sample.q, sample.qd,
               sample.motor_torque_nm, sample.current_demand_a, sample.current_setpoint_ma))]  # fmt: skip
    assert any(changed)  # ... which the old one would not have given
    _assert_cycle_is(controller, controller.step())  # and back
    controller.network.disconnect()


def test_start_takes_the_constants_again() -> None:
    controller, _ = _platform_run()
    controller.start()
    controller.step()
    # Around the read-only flag (which a user may clear): start() takes the values from the attributes again.
    controller.home_qc.flags.writeable = True
    controller.home_qc[0] += 100
    controller.start()
    _assert_cycle_is(controller, controller.step())
    controller.network.disconnect()


def _random_sample(rng: np.random.Generator, k: int, n: int, r: int, shape: tuple[int, ...]) -> CycleSample:
    ints = lambda: rng.integers(-(2**31), 2**31, n)  # noqa: E731
    floats = lambda m: rng.standard_normal(m) * 10.0 ** rng.integers(-12, 12, m)  # noqa: E731
    reference = Reference(*(floats(r).reshape(shape) for _ in range(3)))
    return CycleSample(
        k=k, t_s=k * 1e-3, bus_time_s=float(floats(1)[0]), statusword=ints(), position_qc=ints(), velocity_rpm=ints(),
        current_actual_ma=ints(), q=floats(n), qd=floats(n), reference=reference, law_output=floats(n), tau=floats(n),
        motor_torque_nm=floats(n), current_demand_a=floats(n), current_setpoint_ma=ints(),
        clipped=rng.integers(0, 2, n).astype(bool), missing_pdos=int(rng.integers(0, 4)), overrun=bool(rng.integers(0, 2)),
    )  # fmt: skip


def _as_cycle(s: CycleSample, tau_is_output: bool) -> tuple:  # type: ignore[type-arg]
    """``s`` as ``CyclicController._cycle`` returns it: tuples and lists of Python numbers, then q, qd, tau."""
    out = s.law_output
    tau = out if tau_is_output else s.tau
    return (s.k, s.t_s, s.bus_time_s, tuple(s.statusword.tolist()), tuple(s.position_qc.tolist()),
            tuple(s.velocity_rpm.tolist()), tuple(s.current_actual_ma.tolist()), s.q, s.qd, s.reference, out, tau,
            s.motor_torque_nm.tolist(), s.current_demand_a.tolist(), s.current_setpoint_ma.tolist(), s.clipped.tolist(),
            s.missing_pdos, s.overrun, s.q.tolist(), s.qd.tolist(), np.asarray(tau).tolist())  # fmt: skip


@pytest.mark.parametrize(("n", "r", "shape"), [(3, 3, (3,)), (2, 4, (4, 1)), (1, 1, (1,))])
def test_the_rows_tables_store_what_put_stores(n: int, r: int, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(7)
    total = 600  # more than two blocks
    samples = [_random_sample(rng, k, n, r, shape) for k in range(total)]
    rows = _Rows(total, n, r)
    expected = ControllerRecord.empty(total, n, r)
    for k, s in enumerate(samples):
        tau_is_output = k % 2 == 0
        rows.append(_as_cycle(s, tau_is_output))
        flat = s._replace(reference=Reference(*(a.ravel() for a in s.reference)))  # what a column's reshape stored
        expected.put(k, flat._replace(tau=s.law_output) if tau_is_output else flat)
        if k == 300:  # a partial record in between, as after a failed cycle
            partial = rows.record()
            assert len(partial) == k + 1
            for name, value in partial.as_dict().items():
                np.testing.assert_array_equal(value, expected.as_dict()[name][: k + 1], err_msg=name)
    record = rows.record()
    for name, value in record.as_dict().items():
        want = expected.as_dict()[name]
        assert value.dtype == want.dtype and value.shape == want.shape, name
        assert value.tobytes() == want.tobytes(), name


def test_a_cycle_of_another_width_is_refused() -> None:
    rng = np.random.default_rng(1)
    s = _random_sample(rng, 0, 3, 3, (3,))
    rows = _Rows(4, 3, 3)
    wrong = s._replace(law_output=np.zeros(2))
    with pytest.raises(ValueError, match="does not fit"):
        rows.append(_as_cycle(wrong, True))


def test_the_drives_actuals_read_together_are_each_drives_read() -> None:
    from hil.host.controller import _Actuals, _DrivePdos

    from .test_cycle_paths import LOOP_LAYOUTS, _loop_node

    rng = np.random.default_rng(3)
    for chosen in ([0, 1, 2], [3, 4], [2], [4, 0, 3, 1]):  # drives of different layouts (and widths) together
        pdos = []
        for which in chosen:
            rx, tx, tx_of, rx_control, rx_current = LOOP_LAYOUTS[which]
            node, _ = _loop_node(which, 0)
            for number in sorted(tx):
                node.tpdo[number].data = bytearray(rng.integers(0, 256, 8, dtype=np.uint8).tobytes())
            pdos.append(_DrivePdos(node, sorted(tx), sorted(rx), tx_of, rx_control, rx_current))
        together = _Actuals(pdos)()
        assert together == tuple(zip(*[drive.read() for drive in pdos]))
        assert all(type(values) is tuple and len(values) == len(chosen) for values in together)
