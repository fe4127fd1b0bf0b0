"""Quiet ticks of free-shaft drives run in one compiled call (hil.free_quiet) give the same bits as ticking one by one.

Three levels: one drive tick of :func:`hil.drive_kernels.free_drive_tick` against ``EposDrive``'s own tick (states
drawn by hypothesis, end stops, saturation and the I2t switch among them); a whole scripted run of three drives on
a :class:`~hil.scheduler.Scheduler` (and on the real-time loop) with the quiet ticks on and off (every frame, every
drive attribute equal); and the bookkeeping (when the scheduler has a group, the layout, the hash that keeps
numba's cache honest).
"""

from __future__ import annotations

import hashlib
import math
import struct
import threading
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hil.cosim_kernels as ck
import hil.drive_kernels as dk
from epos import DriveConfig, EposDrive
from epos.drive import FREE_QUIET_FIELDS, FREE_QUIET_LAYOUT, QUIET_FIELDS, QUIET_LAYOUT
from epos.frames import CanFrame
from epos.io import SwitchLayout
from hil.bus.simbus import SimBus
from hil.clock import Pacer
from hil.free_quiet import FreeQuietGroup
from hil.scheduler import Scheduler
from hil.serve import _RealtimeLoop
from plant._jit import JIT_ENABLED

from .cosim_doubles import count_quiet_ticks
from .fakes import EchoDrive
from .test_serve_pacing import FakeClock, ScriptedBus, _no_sleep

ROOT = Path(__file__).resolve().parents[3]
TICK_US = 100
KERNELS = (dk.free_drive_tick, getattr(dk.free_drive_tick, "py_func", dk.free_drive_tick))
LOOPS = {"compiled": dk.free_quiet_ticks, "python": getattr(dk.free_quiet_ticks, "py_func", dk.free_quiet_ticks)}


# -- bookkeeping --------------------------------------------------------------------------------------------------


def test_the_kernel_columns_follow_the_drive_layouts() -> None:
    names = {
        "_DEMAND": "demand_a", "_PEAK": "peak_a", "_CONT": "continuous_a", "_I2T_DECAY": "i2t_decay", "_KP": "kp",
        "_KI_T": "ki_t", "_SUPPLY": "supply_v", "_KE": "k_e", "_EL_DECAY": "el_decay", "_EL_GAIN": "el_gain",
        "_EL_MEAN_I": "el_mean_i", "_EL_MEAN_U": "el_mean_u", "_KT": "k_t", "_OVERCURRENT": "overcurrent_a",
        "_AVG_COEF": "average_coefficient", "_CURRENT": "current_a", "_AVERAGE": "average_a",
        "_INTEGRATOR": "integrator_v", "_PI_SAT": "pi_saturated", "_PS_SAT": "ps_saturated",
        "_MEAN_SQUARE": "mean_square_a2", "_I2T_ACTIVE": "i2t_active", "_OMEGA": "omega_rad_s",
        "_ANGLE": "angle_rad", "_SAMPLE": "sample_a", "_CLAMPED": "clamped_demand_a", "_LIMIT": "limit_a",
        "_TORQUE": "torque_nm", "_CURRENT_MODE": "current_mode", "_POWERED": "powered",
    }  # fmt: skip
    free = {
        "_LOAD": "load_torque_nm", "_P_II": "p_ii", "_P_IW": "p_iw", "_G_IV": "g_iv", "_G_IL": "g_il",
        "_P_WI": "p_wi", "_P_WW": "p_ww", "_G_WV": "g_wv", "_G_WL": "g_wl", "_P_TI": "p_ti", "_P_TW": "p_tw",
        "_G_TV": "g_tv", "_G_TL": "g_tl", "_OC_WW": "oc_ww", "_OC_WL": "oc_wl", "_OC_TW": "oc_tw",
        "_OC_TL": "oc_tl", "_HAS_STOPS": "has_stops", "_STOP_LOW": "stop_low_rad", "_STOP_HIGH": "stop_high_rad",
    }  # fmt: skip
    for constant, name in names.items():
        assert QUIET_LAYOUT[getattr(dk, constant)] == name, constant
        if hasattr(ck, constant):
            assert getattr(ck, constant) == getattr(dk, constant), constant
    for constant, name in {**names, **free}.items():
        assert FREE_QUIET_LAYOUT[getattr(dk, constant)] == name, constant
    assert FREE_QUIET_LAYOUT[:QUIET_FIELDS] == QUIET_LAYOUT
    assert FREE_QUIET_FIELDS == len(FREE_QUIET_LAYOUT) == len(set(FREE_QUIET_LAYOUT)) == QUIET_FIELDS + len(free)


def test_the_recorded_hash_of_the_drive_kernels_is_current() -> None:
    # numba caches hil/cosim_kernels.py's functions by that file alone; they have hil/drive_kernels.py compiled in.
    digest = hashlib.sha256((ROOT / "hil" / "drive_kernels.py").read_bytes()).hexdigest()
    assert ck.DRIVE_KERNELS_SHA256 == digest, (
        "hil/drive_kernels.py changed: set hil.cosim_kernels.DRIVE_KERNELS_SHA256 to its new sha256 "
        f"({digest}), which also makes numba recompile the co-simulation's quiet-tick kernels"
    )


def test_the_motor_coefficients_are_the_ones_its_steps_use() -> None:
    drive = EposDrive(1)
    motor = drive.motor
    p_ii, p_iw, g_iv, g_il, p_wi, p_ww, g_wv, g_wl, p_ti, p_tw, g_tv, g_tl = motor.step_coefficients
    oc_ww, oc_wl, oc_tw, oc_tl = motor.open_circuit_coefficients
    i, w, theta, v, load = 1.25, -40.0, 0.5, 7.5, 0.01
    motor.current_a, motor.omega_rad_s, motor.angle_rad = i, w, theta
    motor.step(v, load)
    assert (motor.current_a, motor.omega_rad_s, motor.angle_rad) == (
        p_ii * i + p_iw * w + g_iv * v + g_il * load,
        p_wi * i + p_ww * w + g_wv * v + g_wl * load,
        theta + (p_ti * i + p_tw * w + g_tv * v + g_tl * load),
    )
    motor.current_a, motor.omega_rad_s, motor.angle_rad = i, w, theta
    motor.step_open_circuit(load)
    assert (motor.current_a, motor.omega_rad_s, motor.angle_rad) == (
        0.0, oc_ww * w + oc_wl * load, theta + (oc_tw * w + oc_tl * load),
    )  # fmt: skip


# -- frames for a script ------------------------------------------------------------------------------------------


def _sdo(node: int, index: int, sub: int, value: int, size: int) -> CanFrame:
    """An expedited SDO download request."""
    command = 0x23 | (4 - size) << 2
    payload = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little").ljust(4, b"\x00")
    return CanFrame(0x600 + node, bytes([command]) + index.to_bytes(2, "little") + bytes([sub]) + payload)


_SETUP = (
    (0x60F6, 1, 644, 2),  # current regulator P gain
    (0x60F6, 2, 2236, 2),  # and I gain
    (0x6410, 1, 2000, 2),  # continuous current limit, mA
    (0x6410, 2, 4000, 2),  # output (peak) current limit, mA
    (0x6410, 5, 1, 2),  # thermal time constant of the winding, 0.1 s: the I2t limit acts within some 30 ms
    (0x6060, 0, -3 & 0xFF, 1),  # current mode
    (0x1400, 2, 1, 1),  # RxPDO 1 synchronous: controlword + current set value
    (0x1600, 0, 0, 1),
    (0x1600, 1, 0x60400010, 4),
    (0x1600, 2, 0x20300010, 4),
    (0x1600, 0, 2, 1),
    (0x1800, 2, 1, 1),  # TxPDO 1 synchronous: statusword + position actual value
    (0x1A00, 0, 0, 1),
    (0x1A00, 1, 0x60410010, 4),
    (0x1A00, 2, 0x60640020, 4),
    (0x1A00, 0, 2, 1),
)
_ENABLE = ((0x6040, 0, 0x0006, 2), (0x6040, 0, 0x000F, 2))  # shutdown, then switch on and enable
#: Each node's current set value in the cycles, mA: node 3 asks for twice the peak (the limit, then the I2t
#: limit and, as its free rotor speeds up, the supply saturate it).
_SET_MA = {1: 900, 2: -600, 3: 8000}


def _drives() -> list[EposDrive]:
    """Node 1 with end stops its shaft reaches, node 2 with a load torque (it is disabled later), node 3 plain."""
    stops = SwitchLayout(negative_stop_qc=-300, positive_stop_qc=400)
    return [
        EposDrive(1, DriveConfig(switches=stops)),
        EposDrive(2, DriveConfig(load_torque_nm=0.004)),
        EposDrive(3, DriveConfig()),
    ]


def _script() -> dict[int, list[CanFrame]]:
    """The host's frames by the tick they are injected for; long stretches without any."""
    script: dict[int, list[CanFrame]] = {}
    t = 1100
    for write in ((0x1017, 0, 7, 2), *_SETUP, None, *_ENABLE):  # node 1's heartbeat: 7 ms
        if write is None:
            script[t] = [CanFrame(0x000, bytes([0x01, 0x00]))]  # NMT start all, after the PDO mappings
        else:
            script[t] = [_sdo(n, *write) for n in (1, 2, 3) if write[0] != 0x1017 or n == 1]
        t += TICK_US
    # 1 kHz cycles (SYNC, then each node's RxPDO: controlword, set value) in three bursts; node 2 is shut down
    # (controlword 0x0006: the power stage off, its winding open) from the second burst on.
    bursts = ((10, 60), (120, 150), (250, 262))
    for number, (start_ms, end_ms) in enumerate(bursts):
        for ms in range(start_ms, end_ms):
            frames = [CanFrame(0x080, b"")]
            for node, set_ma in _SET_MA.items():
                word = 0x0006 if node == 2 and number > 0 else 0x000F
                frames.append(CanFrame(0x200 + node, struct.pack("<Hh", word, set_ma)))
            script[ms * 1000 + (300 if number == 1 else 0)] = frames  # the second burst between whole ms
    return script


_END_US = 400_000


def _snapshot(drive: EposDrive) -> tuple[Any, ...]:
    """Every attribute the quiet ticks touch, floats as their bits."""
    floats = (
        drive.motor.current_a, drive.motor.omega_rad_s, drive.motor.angle_rad, drive.current_averager.current_a,
        drive.current_controller.integrator_v, drive.i2t.mean_square_a2, drive.current_sample_a,
        drive.current_demand_a, drive.regulator_demand_a, drive._current_limit_a, drive._shaft_torque_nm,
        drive.motor_torque_nm,
    )  # fmt: skip
    return (
        struct.pack(f"<{len(floats)}d", *floats),
        drive.current_controller.saturated,
        drive.power_stage.saturated,
        drive.power_stage.enabled,
        drive.i2t.active,
        drive._overcurrent_latched,
        drive._next_tick_us,
        drive.state_machine.state,
        drive.state_machine._now_us,
        drive.pdo._now_us,
        drive.nmt.state,
    )


def _run_script(
    quiet: bool, *, loop: Any = None, medium: Any = None, script: dict[int, list[CanFrame]] | None = None
) -> tuple[list[CanFrame], list[list[tuple[Any, ...]]], int]:
    """The script (default :func:`_script`) on three drives; the frames sent, the drives' snapshots at every script
    time, the quiet ticks run."""
    drives = _drives()
    sent: list[CanFrame] = []
    scheduler = Scheduler(drives, TICK_US, sink=sent.append, medium=medium, quiet_ticks=quiet)
    group = scheduler._quiet_group
    assert isinstance(group, FreeQuietGroup) is quiet
    counted = [0]
    if group is not None:
        if loop is not None:
            group._loop = loop
        counted = count_quiet_ticks(group)
    snapshots = []
    for t_us, frames in sorted((script or _script()).items()):
        scheduler.run_until(t_us)
        snapshots.append([_snapshot(d) for d in drives])
        for frame in frames:
            scheduler.inject(frame)
    scheduler.run_until(_END_US)
    snapshots.append([_snapshot(d) for d in drives])
    return sent, snapshots, counted[0]


@pytest.fixture(scope="module")
def reference() -> tuple[list[CanFrame], list[list[tuple[Any, ...]]], int]:
    return _run_script(False)


def test_the_script_covers_what_the_quiet_ticks_must_get_right(reference: tuple) -> None:  # type: ignore[type-arg]
    sent, snapshots, quiet = reference
    assert quiet == 0
    node3 = [s[2] for s in snapshots]
    assert any(s[4] for s in node3)  # the I2t limit active
    assert any(s[2] for s in node3)  # the power stage saturated
    node1_angles = [struct.unpack("<12d", s[0][0])[2] for s in snapshots]
    assert max(node1_angles) == pytest.approx(400 * 2 * math.pi / 2000)  # at the end stop
    node2 = snapshots[-1][1]
    assert not node2[3] and struct.unpack("<12d", node2[0])[1] != 0.0  # winding open, the shaft still turning
    assert {f.can_id for f in sent} >= {0x181, 0x182, 0x183, 0x701, 0x581}  # TxPDOs, heartbeats, SDO answers


@pytest.mark.parametrize("kind", ["compiled", "python"])
def test_a_run_with_quiet_ticks_gives_the_same_frames_and_states(reference: tuple, kind: str) -> None:  # type: ignore[type-arg]
    sent, snapshots, quiet = _run_script(True, loop=LOOPS[kind])
    assert quiet > 0.6 * _END_US / TICK_US  # most ticks ran in the kernel
    assert sent == reference[0]  # every frame, with its timestamp
    assert snapshots == reference[1]


def test_a_run_on_a_timed_medium_gives_the_same_frames_and_states() -> None:
    plain = _run_script(False, medium=SimBus())
    fast = _run_script(True, medium=SimBus())
    assert fast[2] > 0.5 * _END_US / TICK_US
    assert fast[0] == plain[0] and fast[1] == plain[1]


def _retuned_script() -> dict[int, list[CanFrame]]:
    """:func:`_script` with the drives retuned over SDO on the way: new current gains and current limits between
    two bursts, a new thermal time constant in the middle of a burst (between whole milliseconds)."""
    script = _script()
    for t_us, writes in (
        (90_000, ((0x60F6, 1, 500, 2), (0x60F6, 2, 1700, 2), (0x6410, 1, 1500, 2), (0x6410, 2, 3000, 2))),
        (135_600, ((0x6410, 5, 3, 2),)),
    ):
        for k, write in enumerate(writes):
            script.setdefault(t_us + k * TICK_US, []).extend(_sdo(n, *write) for n in (1, 2, 3))
    return script


@pytest.mark.parametrize("kind", ["compiled", "python"])
def test_gains_and_limits_changed_over_sdo_between_stretches_give_the_same_bits(kind: str) -> None:
    # The constant columns of a drive's row are written again only when what they come from changed: here the
    # SDO writes change them between stretches, and the quiet run must follow as ticking one by one does.
    plain = _run_script(False, script=_retuned_script())
    sent, snapshots, quiet = _run_script(True, loop=LOOPS[kind], script=_retuned_script())
    assert quiet > 0.6 * _END_US / TICK_US
    assert sent == plain[0]
    assert snapshots == plain[1]
    assert sent != _run_script(False)[0]  # the retuning shows in what the drives send


# -- one drive tick -----------------------------------------------------------------------------------------------


def _enabled_free_drive(config: DriveConfig) -> EposDrive:
    """A free-shaft drive in current mode, Operation Enabled, just past a whole millisecond."""
    drive = EposDrive(1, config)
    scheduler = Scheduler([drive], quiet_ticks=False)
    scheduler.run_until(1000)
    for index, sub, value, size in (*_SETUP, *_ENABLE):
        scheduler.inject(_sdo(1, index, sub, value, size))
        scheduler.run_for(TICK_US)
    scheduler.run_until(scheduler.now_us - scheduler.now_us % 1000 + 4000 + 100)
    assert drive.state_machine.operation_enabled
    return drive


class _Drive:
    """One enabled drive with end stops, reused from example to example (a fresh one after a tick that faulted it)."""

    CONFIG = DriveConfig(overcurrent_a=9.0, load_torque_nm=0.003, switches=SwitchLayout(negative_stop_qc=-800, positive_stop_qc=900))

    def __init__(self) -> None:
        self.drive = _enabled_free_drive(self.CONFIG)

    def next_quiet_tick(self) -> tuple[EposDrive, int]:
        drive = self.drive
        if not drive.state_machine.operation_enabled:
            drive = self.drive = _enabled_free_drive(self.CONFIG)
        now = drive.next_deadline_us()
        assert now is not None
        if now % 1000 == 0:  # the 1 kHz tick is never quiet: run it the drive's own way
            drive.advance(now)
            now += 100
        return drive, now


@pytest.fixture(scope="module")
def reused() -> _Drive:
    return _Drive()


_STOP = 2 * math.pi / 2000  # rad per quadcount


@pytest.mark.parametrize("fn", KERNELS, ids=["compiled", "python"])
@settings(max_examples=150, deadline=None)
@given(
    demand_ma=st.integers(-12_000, 12_000),
    current_a=st.floats(-9.5, 9.5),
    average_a=st.floats(-9.5, 9.5),
    omega=st.floats(-900.0, 900.0),
    angle_qc=st.floats(-801.0, 901.0),
    mean_square=st.floats(0.0, 8.0),
    active=st.booleans(),
    integrator=st.floats(-30.0, 30.0),
)
def test_one_quiet_tick_equals_the_drives_own(
    fn, reused: _Drive, demand_ma: int, current_a: float, average_a: float, omega: float, angle_qc: float,
    mean_square: float, active: bool, integrator: float,
) -> None:  # type: ignore[no-untyped-def]  # fmt: skip
    drive, now = reused.next_quiet_tick()
    drive.store.write_checked(drive.store.entry(0x2030, 0), demand_ma)  # current mode setting value, mA
    drive._refresh_tick_parameters(drive.store.revision)
    drive.motor.current_a = current_a
    drive.motor.omega_rad_s = omega
    drive.motor.angle_rad = angle_qc * _STOP  # near and past the stops at -800 and 900 qc
    drive.current_averager.current_a = average_a
    drive.current_controller.integrator_v = integrator
    drive.i2t.mean_square_a2 = mean_square  # at or above (2 A)^2 with the limit off: it switches on at this tick
    drive.i2t.active = active
    row = np.zeros(FREE_QUIET_FIELDS)
    assert drive.begin_quiet_ticks(now, 1, row) == 1
    out = np.zeros_like(row)
    ran = fn(row, out)
    frames = drive.advance(now)  # the drive's own tick
    tripped = abs(drive.motor.current_a) > 9.0
    switched = drive.i2t.active != active
    if not ran:
        assert tripped or switched  # it stopped before a tick that trips the protection or switches the limit
        return
    assert not (tripped or switched) and frames == []
    expected = (
        drive.motor.current_a, drive.motor.omega_rad_s, drive.motor.angle_rad, drive.current_averager.current_a,
        drive.current_controller.integrator_v, float(drive.current_controller.saturated),
        float(drive.power_stage.saturated), drive.i2t.mean_square_a2, float(drive.i2t.active),
        drive.current_sample_a, drive.current_demand_a, drive._current_limit_a,
    )  # fmt: skip
    columns = [dk._CURRENT, dk._OMEGA, dk._ANGLE, dk._AVERAGE, dk._INTEGRATOR, dk._PI_SAT, dk._PS_SAT,
               dk._MEAN_SQUARE, dk._I2T_ACTIVE, dk._SAMPLE, dk._CLAMPED, dk._LIMIT]  # fmt: skip
    got = tuple(out[columns].tolist())
    assert struct.pack("<12d", *got) == struct.pack("<12d", *expected)  # bit for bit, the sign of zero too


@pytest.mark.parametrize("fn", KERNELS, ids=["compiled", "python"])
@pytest.mark.parametrize("limit_on", [False, True])
def test_a_quiet_tick_with_the_power_stage_off_equals_the_drives_own(fn, limit_on: bool) -> None:  # type: ignore[no-untyped-def]
    # Booted, never enabled: Switch On Disabled, the winding open, the shaft coasting against its load.
    drive = EposDrive(1, DriveConfig(load_torque_nm=0.002, switches=SwitchLayout(negative_stop_qc=-10)))
    Scheduler([drive], quiet_ticks=False).run_until(300)
    drive.motor.current_a = 0.5  # left from before: it is measured once more, then the winding is open
    drive.motor.omega_rad_s = -30.0
    drive.motor.angle_rad = -1.0  # past the stop: only the powered step holds the shaft there
    drive.i2t.mean_square_a2 = 3.0
    drive.i2t.active = limit_on
    now = drive.next_deadline_us()
    row = np.zeros(FREE_QUIET_FIELDS)
    assert drive.begin_quiet_ticks(now, 1, row) == 1 and row[dk._POWERED] == 0.0
    out = np.zeros_like(row)
    ran = fn(row, out)
    assert drive.advance(now) == []
    if limit_on:
        assert not ran and not drive.i2t.active  # the limit switched off at this tick: left to the drive
        return
    assert ran
    got = tuple(out[[dk._CURRENT, dk._OMEGA, dk._ANGLE, dk._AVERAGE, dk._INTEGRATOR, dk._PI_SAT, dk._MEAN_SQUARE,
                     dk._SAMPLE, dk._CLAMPED]].tolist())  # fmt: skip
    expected = (
        drive.motor.current_a, drive.motor.omega_rad_s, drive.motor.angle_rad, drive.current_averager.current_a,
        drive.current_controller.integrator_v, float(drive.current_controller.saturated), drive.i2t.mean_square_a2,
        drive.current_sample_a, drive.current_demand_a,
    )  # fmt: skip
    assert struct.pack("<9d", *got) == struct.pack("<9d", *expected)


def test_a_tick_that_trips_the_over_current_protection_is_left_to_the_drive() -> None:
    drive = _enabled_free_drive(DriveConfig(overcurrent_a=9.0))
    drive.store.write_checked(drive.store.entry(0x2030, 0), 8_000)
    drive._refresh_tick_parameters(drive.store.revision)
    drive.motor.current_a = 8.99
    drive.current_controller.integrator_v = 24.0  # the full supply: the winding current rises past 9 A
    row = np.zeros(FREE_QUIET_FIELDS)
    assert drive.begin_quiet_ticks(drive.next_deadline_us(), 1, row) == 1
    for fn in KERNELS:
        assert not fn(row, np.zeros_like(row))
    for loop in LOOPS.values():
        assert loop(row.reshape(1, -1).copy(), np.zeros((1, FREE_QUIET_FIELDS)), 5) == 0
    frames = drive.advance(drive.next_deadline_us())
    assert any(f.can_id == 0x81 for f in frames)  # the drive's own tick reports it (EMCY)


def test_a_drive_takes_only_the_row_of_its_own_shaft() -> None:
    free = _enabled_free_drive(DriveConfig())
    now = free.next_deadline_us()
    # Through the next whole millisecond, that tick included (its 1 kHz tasks run after the stretch).
    assert free.begin_quiet_ticks(now, 50, np.zeros(FREE_QUIET_FIELDS)) == (1000 - now % 1000) // 100 + 1
    assert free.begin_quiet_ticks(now, 50, np.zeros(QUIET_FIELDS)) == 0  # the co-simulation's layout
    external = EposDrive(2)
    external.attach_shaft(0.0, 0.0)
    scheduler = Scheduler([external])
    scheduler.run_until(300)
    assert external.begin_quiet_ticks(300, 5, np.zeros(QUIET_FIELDS)) == 5
    assert external.begin_quiet_ticks(300, 5, np.zeros(FREE_QUIET_FIELDS)) == 0
    scheduler.run_until(1000)
    assert external.begin_quiet_ticks(1000, 5, np.zeros(QUIET_FIELDS)) == 1  # the 1 kHz tick ends a stretch
    free.advance(now - now % 1000 + 900)
    assert free.begin_quiet_ticks(free.next_deadline_us(), 5, np.zeros(FREE_QUIET_FIELDS)) == 1  # so here too


def test_a_drive_writes_its_constants_again_only_when_they_change() -> None:
    drive = _enabled_free_drive(DriveConfig(load_torque_nm=0.0))
    now = drive.next_deadline_us()
    row = np.zeros(FREE_QUIET_FIELDS)
    kp, load = FREE_QUIET_LAYOUT.index("kp"), FREE_QUIET_LAYOUT.index("load_torque_nm")
    assert drive.begin_quiet_ticks(now, 5, row) > 0
    gain = row[kp]
    assert gain == drive.current_controller.sample_gains[0]
    row[kp] = row[load] = 99.0  # what a drive does not write again shows
    assert drive.begin_quiet_ticks(now, 5, row) > 0
    assert row[kp] == row[load] == 99.0
    # Another row object gets all its columns; the same values as a list.
    fresh = np.zeros(FREE_QUIET_FIELDS)
    listed = [0.0] * FREE_QUIET_FIELDS
    assert drive.begin_quiet_ticks(now, 5, fresh) > 0 and drive.begin_quiet_ticks(now, 5, listed) > 0
    assert fresh[kp] == gain and fresh.tolist() == listed
    # A new gain, a new load torque (even one that differs only in the sign of zero): written again.
    drive.current_controller.set_gains(1.5, 200.0)
    drive.load_torque_nm = -0.0
    assert drive.begin_quiet_ticks(now, 5, fresh) > 0
    assert fresh[kp] == 1.5 and math.copysign(1.0, fresh[load]) == -1.0


def test_a_drive_takes_its_state_back_from_its_row_or_a_copy() -> None:
    states = []
    for copy in (False, True):
        drive = _enabled_free_drive(DriveConfig())
        now = drive.next_deadline_us()
        drv = np.zeros((1, FREE_QUIET_FIELDS))
        row = memoryview(drv[0])
        ticks = drive.begin_quiet_ticks(now, 5, row)
        assert ticks > 0
        ran = dk.free_quiet_ticks(drv, np.zeros_like(drv), ticks)
        assert ran == ticks
        drive.end_quiet_ticks(now, ran, drv[0].tolist() if copy else row)
        states.append(_snapshot(drive))
        assert type(drive.motor.current_a) is float and type(drive.i2t.mean_square_a2) is float
    assert states[0] == states[1]


# -- the scheduler ------------------------------------------------------------------------------------------------


def _booted(drives: list[Any], **kwargs: Any) -> Scheduler:
    scheduler = Scheduler(drives, **kwargs)
    scheduler.run_until(1000)  # boot-up frames sent and echoed
    scheduler.run_until(1100)
    return scheduler


def test_run_quiet_runs_free_drives_in_a_quiet_stretch_and_stops_for_a_frame() -> None:
    drives = [EposDrive(n) for n in (1, 2, 3)]
    scheduler = _booted(drives, quiet_ticks=True)
    assert isinstance(scheduler._quiet_group, FreeQuietGroup)
    slow = [d._slow_sample for d in drives]
    assert scheduler.run_quiet(50) == 10  # through the next whole millisecond
    assert scheduler.now_us == 2100 and all(d.next_deadline_us() == 2100 for d in drives)
    assert [d._slow_sample for d in drives] == [k + 1 for k in slow]  # its 1 kHz tasks ran after the stretch
    assert scheduler.run_quiet(1) == 0  # a single tick is left to the ordinary way (min_ticks)
    scheduler.inject(CanFrame(0x080, b""))  # a SYNC (pre-operational: the drives only take it in)
    assert scheduler.run_quiet(5) == 5  # delivered at this tick, then quiet all the same
    assert scheduler.stats()["frames_in"] == 1
    scheduler.inject(CanFrame(0x601, bytes([0x40, 0x00, 0x10, 0, 0, 0, 0, 0])))  # an SDO upload from node 1
    assert scheduler.run_quiet(5) == 1  # delivered, then that tick ran the ordinary way: node 1 answered
    assert scheduler.now_us == 2700 and scheduler._echo and scheduler._echo[0][1].can_id == 0x581
    # The answer echoed to the others (who ignore it) at this tick, quiet all the same, through the millisecond.
    assert scheduler.run_quiet(5) == 4 and not scheduler._echo
    assert scheduler.now_us == 3100
    assert all(d._slow_sample == 4 for d in drives)  # the 1 kHz tasks ran at 0, 1, 2 and 3 ms


def _sagging_supply_run(quiet: bool, medium: Any) -> tuple[list[CanFrame], list[int], list[tuple[Any, ...]], int]:
    """Three free drives; node 2's supply drops below its undervoltage between two whole milliseconds. The frames
    sent, the ticks run the ordinary way from then on, the drives' snapshots and the quiet ticks run."""
    drives = [EposDrive(n) for n in (1, 2, 3)]
    sent: list[CanFrame] = []
    scheduler = Scheduler(drives, TICK_US, sink=sent.append, medium=medium, quiet_ticks=quiet)
    counted = count_quiet_ticks(scheduler._quiet_group) if quiet else [0]
    scheduler.run_until(5_300)
    ordinary: list[int] = []
    inner = scheduler._advance_and_send

    def recording(t_us: int) -> None:
        ordinary.append(t_us)
        inner(t_us)

    scheduler._advance_and_send = recording  # type: ignore[method-assign]
    drives[1].set_supply_voltage(8.0)  # under DriveConfig's 10 V: EMCY 0x3220 at the next 1 kHz check
    scheduler.run_until(8_000)
    return sent, ordinary, [_snapshot(d) for d in drives], counted[0]


@pytest.mark.parametrize("timed", [False, True], ids=["ideal", "simbus"])
def test_frames_made_by_the_1_khz_tasks_that_end_a_stretch_go_out_at_that_tick(timed: bool) -> None:
    plain = _sagging_supply_run(False, SimBus() if timed else None)
    fast = _sagging_supply_run(True, SimBus() if timed else None)
    emcy = [f for f in fast[0] if f.can_id == 0x082]
    assert emcy and int.from_bytes(emcy[0].data[:2], "little") == 0x3220  # node 2's under-voltage
    assert 6_000 not in fast[1] and fast[3] > 0  # the tick at 6 ms ended a stretch: its 1 kHz tasks made the EMCY
    assert fast[0] == plain[0]  # every frame, with its time stamp
    assert fast[2] == plain[2]


def test_run_quiet_is_off_for_drives_it_does_not_know() -> None:
    stops = EposDrive(1, DriveConfig(switches=SwitchLayout(negative_stop_qc=-100, positive_stop_qc=100)))
    assert isinstance(Scheduler([stops], quiet_ticks=True)._quiet_group, FreeQuietGroup)  # stops are exact
    mixed = _booted([EposDrive(1), EchoDrive(2)], quiet_ticks=True)
    assert mixed._quiet_group is None and mixed.run_quiet(5) == 0  # not all EposDrives
    external = EposDrive(1)
    external.attach_shaft()
    attached = _booted([external, EposDrive(2)], quiet_ticks=True)
    assert attached._quiet_group is None and attached.run_quiet(5) == 0  # a shaft without a co-simulation
    off = _booted([EposDrive(1)], quiet_ticks=False)
    assert off._quiet_group is None and off.run_quiet(5) == 0
    late = EposDrive(1)  # a shaft handed to a model after the scheduler was built: its group runs nothing
    scheduler = Scheduler([late], quiet_ticks=True)
    late.attach_shaft()
    scheduler.run_until(1100)
    assert scheduler.run_quiet(5) == 0


def test_the_group_is_on_by_default_only_where_the_kernels_compile() -> None:
    import hil.free_quiet as fq
    import plant._jit

    assert fq._NO_JIT_VARIABLE == plant._jit.NO_JIT_VARIABLE and fq._jit_expected() is JIT_ENABLED
    scheduler = Scheduler([EposDrive(1), EposDrive(2)])
    group = scheduler._quiet_group
    assert isinstance(group, FreeQuietGroup) is JIT_ENABLED
    if group is not None:
        assert group.wait_ready() and group.ready


# -- the real-time loop -------------------------------------------------------------------------------------------


class _SdoBus(ScriptedBus):
    """The scripted bus with whole SDO requests (8 data bytes): an upload of 0x1000:00."""

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = super().recv(timeout)
        if msg is not None:
            msg = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=bytes(msg.data).ljust(8, b"\0"))
        return msg


def _serve(quiet: bool) -> tuple[list[tuple[int, bytes, float]], list[tuple[Any, ...]], int, list[float]]:
    clock = FakeClock()
    # Two SDO uploads (0x1000) from the outside, one to each drive, between the quiet stretches.
    bus = _SdoBus(clock, [(2450e-6, 0x601), (7730e-6, 0x602)])
    drives = [EposDrive(1), EposDrive(2, DriveConfig(load_torque_nm=0.001))]
    scheduler = Scheduler(drives, TICK_US, quiet_ticks=quiet)
    counted = [0]
    group = scheduler._quiet_group
    if group is not None:
        counted = count_quiet_ticks(group)
        assert group.wait_ready()  # the real-time loop does not wait for the kernel to load
    loop = _RealtimeLoop(bus, scheduler, Pacer(clock=clock, sleep=_no_sleep), 4)
    try:
        loop.run(threading.Event(), 12_000)
    finally:
        bus.shutdown()
    assert loop.stats()["ticks"] == 120
    sent = [(m.arbitration_id, bytes(m.data), round(m.timestamp * 1e6)) for m in bus.sent]
    return sent, [_snapshot(d) for d in drives], counted[0], bus.timeouts


def test_the_real_time_loop_runs_free_drives_quiet_with_the_same_results() -> None:
    plain = _serve(False)
    fast = _serve(True)
    assert plain[2] == 0 and fast[2] > 60  # most of the 120 ticks ran in the kernel
    assert fast[0] == plain[0]  # the boot-up frames and the SDO answers, at the same simulated times
    assert {can_id for can_id, _, _ in fast[0]} >= {0x701, 0x702, 0x581, 0x582}
    assert fast[1] == plain[1]
    assert fast[3] == plain[3]  # and the same waits on the bus
