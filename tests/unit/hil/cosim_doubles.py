"""Test doubles for the co-simulation: drives with a mechanical port but no CANopen, and a one-joint plant."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from epos.frames import CanFrame
from epos.motor.dc_motor import DcMotor, MotorParameters
from plant.base import Matrix, Plant, Vector

TICK_US = 100


class VoltageSourceDrive:
    """A constant terminal voltage on the winding: no current loop, no protocol (the open-loop oracle case).

    It steps its winding with ``DcMotor.step_electrical`` exactly as ``EposDrive`` does with an external
    shaft, and optionally produces one frame per tick to check that the co-simulation passes frames on.
    """

    def __init__(
        self,
        node_id: int,
        voltage_v: float,
        params: MotorParameters | None = None,
        *,
        initial_current_a: float = 0.0,
        chatty: bool = False,
    ) -> None:
        self.node_id = node_id
        self.voltage_v = voltage_v
        self.params = params or MotorParameters.maxon_148867()
        self.motor = DcMotor(self.params, TICK_US)
        self.motor.current_a = initial_current_a
        self.chatty = chatty
        self.received: list[CanFrame] = []
        self.shaft_states: list[tuple[float, float]] = []
        self.calls: list[tuple[str, int]] = []
        self._torque_nm = 0.0
        self._next_us = 0
        self._attached = False

    @property
    def motor_parameters(self) -> MotorParameters:
        return self.params

    @property
    def motor_torque_nm(self) -> float:
        return self._torque_nm

    def receive(self, frame: CanFrame) -> None:
        self.received.append(frame)

    def next_deadline_us(self) -> int | None:
        return self._next_us

    def attach_shaft(self, angle_rad: float, omega_rad_s: float) -> None:
        self._attached = True
        self.motor.angle_rad, self.motor.omega_rad_s = angle_rad, omega_rad_s

    def set_shaft_state(self, angle_rad: float, omega_rad_s: float) -> None:
        assert self._attached
        self.calls.append(("set_shaft_state", self._next_us - TICK_US))
        self.shaft_states.append((angle_rad, omega_rad_s))
        self.motor.angle_rad, self.motor.omega_rad_s = angle_rad, omega_rad_s

    def advance_to_port(self, now_us: int) -> list[CanFrame]:
        out: list[CanFrame] = []
        while self._next_us <= now_us:
            self.calls.append(("advance_to_port", self._next_us))
            mean_a = self.motor.step_electrical(self.voltage_v, self.motor.omega_rad_s)
            self._torque_nm = self.params.torque_constant_nm_a * mean_a
            if self.chatty:
                out.append(CanFrame(0x180 + self.node_id, self._next_us.to_bytes(4, "little"), timestamp_us=self._next_us))
            self._next_us += TICK_US
        return out

    def finish_tick(self) -> list[CanFrame]:
        self.calls.append(("finish_tick", self._next_us - TICK_US))
        return []

    def advance(self, now_us: int) -> list[CanFrame]:
        return self.advance_to_port(now_us) + self.finish_tick()


class Flywheel(Plant):
    """One revolute joint with an inertia and an optional constant gravity-like torque: M qdd + g = tau."""

    n_joints = 1
    joint_names = ("wheel",)

    def __init__(self, inertia_kg_m2: float, torque_nm: float = 0.0) -> None:
        self.inertia_kg_m2 = inertia_kg_m2
        self.torque_nm = torque_nm

    def forward_kinematics(self, q: Vector) -> Vector:
        return np.asarray(q, dtype=float).copy()

    def inverse_kinematics(self, p: Vector) -> Vector:
        return np.asarray(p, dtype=float).copy()

    def jacobian(self, q: Vector) -> Matrix:
        return np.eye(1)

    def jacobian_dot(self, q: Vector, qd: Vector) -> Matrix:
        return np.zeros((1, 1))

    def mass_matrix(self, q: Vector) -> Matrix:
        return np.array([[self.inertia_kg_m2]])

    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        return np.zeros(1)

    def gravity(self, q: Vector) -> Vector:
        return np.array([self.torque_nm])

    def potential_energy(self, q: Vector) -> float:
        return float(self.torque_nm * np.asarray(q)[0])


def digest_without_jit(module: str) -> str:
    """``module._digest()`` computed in a subprocess with ``EPOS_HIL_NO_JIT=1`` (the pure-Python kernels), after
    checking that the JIT was off there: the reference a compiled run's digest must equal."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from plant import _jit

    script = f"import plant._jit as j; from {module} import _digest; print(int(j.JIT_ENABLED), _digest())"
    env = {**os.environ, _jit.NO_JIT_VARIABLE: "1"}
    root = Path(__file__).resolve().parents[3]
    out = subprocess.run([sys.executable, "-c", script], cwd=root, env=env, capture_output=True, text=True, check=True)
    enabled, digest = out.stdout.split()
    assert enabled == "0", "the subprocess ran with the JIT on"
    return digest


def count_quiet_ticks(group: object) -> list[int]:
    """Wrap ``group.run_quiet_ticks`` (a co-simulation or a free-shaft group) to count the ticks its stretches ran;
    the count is the returned list's only item, updated as the group runs. A stretch that raises counts the ticks
    that ran before the exception (the group's ``now_us`` has moved on by them)."""
    counted = [0]
    inner = group.run_quiet_ticks  # type: ignore[attr-defined]

    def counting(now_us: int, max_ticks: int, *segment: object) -> int:  # a co-simulation's may take a segment
        try:
            ran = inner(now_us, max_ticks, *segment)
        except BaseException:
            counted[0] += max(0, group.now_us - now_us) // 100  # type: ignore[attr-defined]
            raise
        counted[0] += ran
        return int(ran)

    group.run_quiet_ticks = counting  # type: ignore[attr-defined]
    return counted


def count_whole_ms_passes(drives: Sequence[object]) -> list[int]:
    """Wrap each drive's ``quiet_whole_ms`` to count the whole milliseconds passed inside quiet stretches (the 1 kHz
    tasks run between two parts of the compiled loop); the count is the returned list's only item. Wrap before the
    co-simulation's quiet plan binds the drives' methods, or reset ``cosim._quiet_drives_plan`` after."""
    counted = [0]
    for drive in drives:
        inner = drive.quiet_whole_ms  # type: ignore[attr-defined]

        def counting(t_us: int, angle_rad: float, inner: Any = inner) -> None:
            counted[0] += 1
            inner(t_us, angle_rad)

        drive.quiet_whole_ms = counting  # type: ignore[attr-defined]
    return counted
