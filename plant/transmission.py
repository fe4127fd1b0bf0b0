"""Transmissions between the motor shafts and the plant's actuated joints (gearheads, screws, belts).

A drive exposes the motor torque and consumes the shaft angle and speed; a plant consumes joint torques
and exposes joint positions and velocities (STYLE 4.1, P5). The transmissions here map one to the other,
following ros2_control's ``SimpleTransmission`` (reduction, sign, offset) with two additions a real gear
needs: an efficiency applied in the direction the power flows, and the inertia of the rotor and the gear
reflected to the joint.

Equations (per joint; ``theta_m``, ``omega_m``, ``tau_m`` on the motor shaft, ``q``, ``qd``, ``tau`` at
the joint; ``L`` the signed lead, joint units per motor radian):

::

    position             q = L theta_m + offset          theta_m = (q - offset) / L
    velocity             qd = L omega_m                  omega_m = qd / L
    effort, driving      tau = eta tau_m / L             tau_m = L tau / eta        (tau_m omega_m >= 0)
    effort, back-driven  tau = tau_m / (eta L)           tau_m = eta L tau          (tau_m omega_m < 0)
    inertia              J_joint = (J_rotor + J_gear) / L^2

For a revolute joint through a gear of ratio ``N`` (motor turns per joint turn), ``L = sign / N`` (rad
per rad); for a prismatic axis through a screw or belt of pitch ``p`` (metres per turn of the screw or
pulley) behind a gear of ratio ``N``, ``L = sign p / (2 pi N)`` (m per rad).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant.base import WorkspaceError

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

# -- seed 003 (rehabilitation platform) data ---------------------------------------------------------------
#
# Seed 003, sec. 3.1.2.1: each of the three Maxon 148867 (RE 40) motors drives its axis through a planetary
# gearhead of 43:1 with efficiency 0.72, chosen so that the gear output gives 3 N m and 160 rpm, the largest
# torque and speed the seed's earlier simulations needed. The seed lumps the gear's inertia (15 g cm^2) with
# the rotor's (142 g cm^2) on the motor shaft, and so does ``epos.motor.MotorParameters.maxon_148867``; pass
# that lumped value as the rotor inertia and leave ``gear_inertia_kg_m2`` at 0 so it is not counted twice.

#: Seed 003's gear ratio (motor turns per gear output turn), sec. 3.1.2.1.
SEED003_GEAR_RATIO = 43.0
#: Seed 003's gear efficiency, sec. 3.1.2.1.
SEED003_GEAR_EFFICIENCY = 0.72
#: Largest gear output torque the seed's simulations needed (N m), sec. 3.1.2.1.
SEED003_GEAR_OUTPUT_TORQUE_MAX_NM = 3.0
#: Largest gear output speed the seed's simulations needed: 160 rpm (rad/s), sec. 3.1.2.1.
SEED003_GEAR_OUTPUT_SPEED_MAX_RAD_S = 160.0 * 2.0 * math.pi / 60.0

#: Pitch of the rehabilitation platform's linear x axis (m per turn of the gear output), our choice.
#:
#: The seed prints no drive for its decoupled x axis beyond the common motor and 43:1 gear, so we pick a
#: timing belt: an HTD 5M belt (5 mm tooth pitch) on a 24-tooth pulley carries the carriage 24 x 5 mm =
#: 0.120 m per pulley turn (pitch radius 0.120 / (2 pi) = 19.1 mm). With the gear output limits of the
#: seed this gives
#:
#: - speed: 160 rpm x 0.120 m = 0.32 m/s, enough for a quintic stroke over the seed's 0.3 m x range
#:   (peak speed 1.875 x 0.3 m / T) in T >= 1.76 s, faster than a rehabilitation reaching move needs;
#: - force: 3 N m x 2 pi / 0.120 m = 157 N, well above what a patient pushes (the seed's impedance study
#:   works with 1-4 N) and enough to accelerate a 5 kg moving assembly together with the reflected rotor
#:   inertia (157 g cm^2 x (43 x 2 pi / 0.120 m)^2 = 80 kg equivalent mass) at 1.8 m/s^2, three times
#:   the quintic's peak 5.77 x 0.3 m / T^2 at T = 1.76 s.
#:
#: A ball screw (pitch 5-10 mm) would be far too slow at 160 rpm (27 mm/s at 10 mm). A bigger pulley
#: trades force for speed (force falls as 1/p, the reflected mass as 1/p^2); this one keeps both with a
#: margin over what the seed's moves need.
SEED003_X_AXIS_PITCH_M_PER_REV = 24 * 5.0e-3


class Transmission(Protocol):
    """What :class:`Coupling` needs of one joint's transmission (both classes below satisfy it).

    Efforts are N m for revolute joints and N for prismatic ones; positions rad or m.
    """

    @property
    def name(self) -> str:
        """Joint name, used in error messages."""
        ...

    def joint_position(self, motor_angle_rad: float, /) -> float:
        """Joint position from the motor shaft angle."""
        ...

    def joint_velocity(self, motor_speed_rad_s: float, /) -> float:
        """Joint velocity from the motor shaft speed."""
        ...

    def motor_angle(self, joint_position: float, /) -> float:
        """Motor shaft angle (rad) for a joint position."""
        ...

    def motor_speed(self, joint_velocity: float, /) -> float:
        """Motor shaft speed (rad/s) for a joint velocity."""
        ...

    def joint_torque(self, motor_torque_nm: float, joint_velocity: float, /) -> float:
        """Effort delivered at the joint by a motor torque, losses included."""
        ...

    def motor_torque_for(self, joint_effort: float, joint_velocity: float, /) -> float:
        """Motor torque (N m) that delivers a joint effort, losses included."""
        ...

    def reflected_inertia(self, rotor_inertia_kg_m2: float, /) -> float:
        """Rotor and gear inertia seen at the joint (kg m^2 or kg)."""
        ...

    def check_limits(self, joint_position: float, /) -> None:
        """Raise :class:`~plant.base.WorkspaceError` outside the joint limits."""
        ...


# -- shared arithmetic --------------------------------------------------------------------------------------


def _sgn(x: float) -> int:
    return (x > 0.0) - (x < 0.0)


def _effort_from_motor(
    ideal_effort: float, motor_torque_nm: float, joint_velocity: float, sign: int, efficiency: float
) -> float:
    # ideal_effort = tau_m / L, computed by the caller in the form that is exact for its transmission.
    # The power on the motor shaft, tau_m * omega_m with omega_m = qd / L, has the sign of
    # tau_m * qd * sign. It is taken from the signs rather than the product so that tiny values cannot
    # underflow to a zero power and disagree with the inverse below. Zero power (zero speed or zero
    # torque) counts as driving.
    if _sgn(motor_torque_nm) * _sgn(joint_velocity) * sign < 0:
        return ideal_effort / efficiency
    return efficiency * ideal_effort


def _motor_from_effort(
    ideal_torque_nm: float, joint_effort: float, joint_velocity: float, efficiency: float
) -> float:
    # ideal_torque_nm = L tau. The power at the joint, tau * qd, has the sign of the motor shaft power
    # (tau and tau_m / L share a sign), so the direction found here is the one _effort_from_motor finds
    # for the result.
    if _sgn(joint_effort) * _sgn(joint_velocity) < 0:
        return efficiency * ideal_torque_nm
    return ideal_torque_nm / efficiency


def _require(condition: bool, cls: str, parameter: str, requirement: str, value: object) -> None:
    if not condition:
        raise ValueError(f"{cls}: {parameter} must be {requirement}, got {value!r}")


def _validate_common(
    cls: str,
    ratio: float,
    efficiency: float,
    gear_inertia_kg_m2: float,
    sign: int,
    offset: float,
    offset_name: str,
    joint_min: float,
    joint_max: float,
) -> None:
    _require(math.isfinite(ratio) and ratio > 0.0, cls, "ratio", "finite and > 0", ratio)
    _require(0.0 < efficiency <= 1.0, cls, "efficiency", "in (0, 1]", efficiency)
    _require(
        math.isfinite(gear_inertia_kg_m2) and gear_inertia_kg_m2 >= 0.0,
        cls,
        "gear_inertia_kg_m2",
        "finite and >= 0",
        gear_inertia_kg_m2,
    )
    _require(sign in (1, -1), cls, "sign", "+1 or -1", sign)
    _require(math.isfinite(offset), cls, offset_name, "finite", offset)
    _require(not math.isnan(joint_min), cls, "joint_min", "a number (or -inf)", joint_min)
    _require(not math.isnan(joint_max), cls, "joint_max", "a number (or inf)", joint_max)
    _require(joint_min < joint_max, cls, "joint_min", f"< joint_max = {joint_max!r}", joint_min)


def _check_limits(name: str, q: float, low: float, high: float, unit: str) -> None:
    # "not (low <= q <= high)" also rejects NaN.
    if not (low <= q <= high):
        raise WorkspaceError(
            f"joint {name!r}: position {q!r} {unit} outside its limits [{low!r}, {high!r}] {unit}"
        )


# -- the transmissions --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GearTransmission:
    """A gearhead from a motor shaft to a revolute joint.

    Parameters
    ----------
    ratio : float
        Reduction ``N`` > 0: motor turns per joint turn (43 for seed 003's 43:1 gearhead).
    efficiency : float
        Gear efficiency ``eta`` in (0, 1], the same in both directions of power flow.
    gear_inertia_kg_m2 : float
        Inertia of the gear referred to its input (motor) shaft, as gearhead data sheets give it (kg m^2).
    sign : int
        +1 or -1: whether a positive motor angle turns the joint positively.
    offset_rad : float
        Joint angle at motor angle zero (rad).
    joint_min, joint_max : float
        Joint limits (rad) checked by :meth:`check_limits`; infinite by default.
    name : str
        Joint name, used in error messages.

    Raises
    ------
    ValueError
        A parameter out of range; the message names it.

    Notes
    -----
    With ``theta_m`` (rad), ``omega_m`` (rad/s), ``tau_m`` (N m) on the motor shaft and ``q`` (rad),
    ``qd`` (rad/s), ``tau`` (N m) at the joint::

        q = sign theta_m / N + offset          qd = sign omega_m / N
        tau = eta N sign tau_m                 if tau_m omega_m >= 0  (motor drives the load)
        tau = N sign tau_m / eta               if tau_m omega_m <  0  (load back-drives the motor)
        J_joint = (J_rotor + J_gear) N^2

    The efficiency follows the power: when the motor drives, only ``eta`` of its power reaches the joint;
    when the load back-drives the gear (the motor brakes it), the load must supply ``1 / eta`` of what
    reaches the motor, so the gear exerts ``1 / eta`` of the ideal torque on the joint. In both cases the
    power lost, ``tau_m omega_m - tau qd``, is non-negative. At exactly zero speed (or zero torque) there
    is no power to classify and the gear is taken as driving: a stalled motor holding a load delivers
    ``eta N tau_m``. The direction switches discontinuously as ``qd`` crosses zero, as Coulomb friction
    does; a fixed-step integrator simply sees the other branch on the next evaluation.

    The rotor inertia is reflected loss-free (``N^2``) and the efficiency is applied to the whole motor
    torque handed in: the usual lumped model (seed 003 eq. 66 lumps rotor and gear inertia on the motor
    shaft in the same way). A stricter model would apply ``eta`` to the torque left after accelerating
    the rotor, which makes the loss depend on the joint acceleration.

    Examples
    --------
    Seed 003's RE 40 through 43:1 at 0.72: 1 N m on the motor shaft gives 0.72 x 43 = 30.96 N m at the
    joint while driving, and 43 / 0.72 = 59.72 N m while the load back-drives it.
    """

    ratio: float
    efficiency: float = 1.0
    gear_inertia_kg_m2: float = 0.0
    sign: int = 1
    offset_rad: float = 0.0
    joint_min: float = -math.inf
    joint_max: float = math.inf
    name: str = "joint"

    def __post_init__(self) -> None:
        _validate_common(
            "GearTransmission",
            self.ratio,
            self.efficiency,
            self.gear_inertia_kg_m2,
            self.sign,
            self.offset_rad,
            "offset_rad",
            self.joint_min,
            self.joint_max,
        )

    @property
    def lead_rad_per_rad(self) -> float:
        """Signed joint angle per motor angle, ``sign / N``."""
        return self.sign / self.ratio

    def joint_position(self, motor_angle_rad: float) -> float:
        """Joint angle (rad) ``q = sign theta_m / N + offset``."""
        return self.sign * motor_angle_rad / self.ratio + self.offset_rad

    def joint_velocity(self, motor_speed_rad_s: float) -> float:
        """Joint speed (rad/s) ``qd = sign omega_m / N``."""
        return self.sign * motor_speed_rad_s / self.ratio

    def motor_angle(self, joint_angle_rad: float) -> float:
        """Motor shaft angle (rad) ``theta_m = sign N (q - offset)``."""
        return self.sign * self.ratio * (joint_angle_rad - self.offset_rad)

    def motor_speed(self, joint_speed_rad_s: float) -> float:
        """Motor shaft speed (rad/s) ``omega_m = sign N qd``."""
        return self.sign * self.ratio * joint_speed_rad_s

    def joint_torque(self, motor_torque_nm: float, joint_speed_rad_s: float) -> float:
        """Torque (N m) the gear delivers at the joint, the efficiency applied by power direction.

        Parameters
        ----------
        motor_torque_nm : float
            Torque the motor applies to the gear input (N m).
        joint_speed_rad_s : float
            Current joint speed (rad/s); its sign with the torque's decides the power direction.

        Returns
        -------
        float
            ``eta N sign tau_m`` when driving (including zero speed), ``N sign tau_m / eta`` when
            back-driven (see the class Notes).
        """
        ideal = self.sign * self.ratio * motor_torque_nm
        return _effort_from_motor(ideal, motor_torque_nm, joint_speed_rad_s, self.sign, self.efficiency)

    def motor_torque_for(self, joint_torque_nm: float, joint_speed_rad_s: float) -> float:
        """Motor torque (N m) that makes the gear deliver ``joint_torque_nm``: the inverse of :meth:`joint_torque`.

        Notes
        -----
        ``tau_m = sign tau / (eta N)`` when ``tau qd >= 0`` (driving), ``tau_m = sign eta tau / N`` when
        ``tau qd < 0`` (back-driven). For seed 003's gear, 1 N m at the joint needs 1 / (0.72 x 43) =
        32.30 mN m driving but only 0.72 / 43 = 16.74 mN m when the load back-drives the gear.
        """
        ideal = self.sign * joint_torque_nm / self.ratio
        return _motor_from_effort(ideal, joint_torque_nm, joint_speed_rad_s, self.efficiency)

    def reflected_inertia(self, rotor_inertia_kg_m2: float) -> float:
        """Rotor plus gear inertia seen at the joint (kg m^2): ``(J_rotor + J_gear) N^2``."""
        return (rotor_inertia_kg_m2 + self.gear_inertia_kg_m2) * self.ratio**2

    def check_limits(self, joint_angle_rad: float) -> None:
        """Raise :class:`~plant.base.WorkspaceError`, naming the joint, if ``q`` is outside the limits (or NaN)."""
        _check_limits(self.name, joint_angle_rad, self.joint_min, self.joint_max, "rad")


@dataclass(frozen=True, slots=True)
class LinearTransmission:
    """A screw or belt from a motor shaft (optionally through a gearhead) to a prismatic joint.

    Parameters
    ----------
    pitch_m_per_rev : float
        Travel of the joint per turn of the screw or pulley (m); for a belt on a pulley of pitch radius
        ``r``, ``2 pi r``. :data:`SEED003_X_AXIS_PITCH_M_PER_REV` is our choice for seed 003's x axis.
    efficiency : float
        Overall efficiency ``eta`` in (0, 1] from the motor shaft to the joint (gear and screw or belt).
    ratio : float
        Reduction ``N`` > 0 of a gearhead between motor and screw or pulley (motor turns per screw turn).
    gear_inertia_kg_m2 : float
        Gear inertia referred to the motor shaft (kg m^2).
    screw_inertia_kg_m2 : float
        Inertia of the screw or pulley (and whatever turns with it) about its own axis (kg m^2).
    sign : int
        +1 or -1: whether a positive motor angle moves the joint positively.
    offset_m : float
        Joint position at motor angle zero (m).
    joint_min, joint_max : float
        Joint limits (m) checked by :meth:`check_limits`; infinite by default.
    name : str
        Joint name, used in error messages.

    Raises
    ------
    ValueError
        A parameter out of range; the message names it.

    Notes
    -----
    With the lead ``L = sign p / (2 pi N)`` (m per motor rad), ``theta_m`` (rad), ``omega_m`` (rad/s),
    ``tau_m`` (N m) on the motor shaft and ``x`` (m), ``xd`` (m/s), ``F`` (N) at the joint::

        x = L theta_m + offset                 xd = L omega_m
        F = eta tau_m / L                      if tau_m omega_m >= 0  (motor drives the load)
        F = tau_m / (eta L)                    if tau_m omega_m <  0  (load back-drives the motor)
        m_reflected = (J_rotor + J_gear) / L^2 + J_screw (2 pi / p)^2

    The power direction, the zero-speed choice and the loss-free reflection of the inertia are as in
    :class:`GearTransmission`. The method names say "torque" for the common interface; at this joint
    the effort is a force in N and the reflected inertia an equivalent mass in kg.
    """

    pitch_m_per_rev: float
    efficiency: float = 1.0
    ratio: float = 1.0
    gear_inertia_kg_m2: float = 0.0
    screw_inertia_kg_m2: float = 0.0
    sign: int = 1
    offset_m: float = 0.0
    joint_min: float = -math.inf
    joint_max: float = math.inf
    name: str = "x"

    def __post_init__(self) -> None:
        _require(
            math.isfinite(self.pitch_m_per_rev) and self.pitch_m_per_rev > 0.0,
            "LinearTransmission",
            "pitch_m_per_rev",
            "finite and > 0",
            self.pitch_m_per_rev,
        )
        _require(
            math.isfinite(self.screw_inertia_kg_m2) and self.screw_inertia_kg_m2 >= 0.0,
            "LinearTransmission",
            "screw_inertia_kg_m2",
            "finite and >= 0",
            self.screw_inertia_kg_m2,
        )
        _validate_common(
            "LinearTransmission",
            self.ratio,
            self.efficiency,
            self.gear_inertia_kg_m2,
            self.sign,
            self.offset_m,
            "offset_m",
            self.joint_min,
            self.joint_max,
        )

    @property
    def lead_m_per_rad(self) -> float:
        """Signed joint travel per motor angle, ``L = sign p / (2 pi N)`` (m/rad)."""
        return self.sign * self.pitch_m_per_rev / (2.0 * math.pi * self.ratio)

    def joint_position(self, motor_angle_rad: float) -> float:
        """Joint position (m) ``x = L theta_m + offset``."""
        return self.lead_m_per_rad * motor_angle_rad + self.offset_m

    def joint_velocity(self, motor_speed_rad_s: float) -> float:
        """Joint speed (m/s) ``xd = L omega_m``."""
        return self.lead_m_per_rad * motor_speed_rad_s

    def motor_angle(self, joint_position_m: float) -> float:
        """Motor shaft angle (rad) ``theta_m = (x - offset) / L``."""
        return (joint_position_m - self.offset_m) / self.lead_m_per_rad

    def motor_speed(self, joint_speed_m_s: float) -> float:
        """Motor shaft speed (rad/s) ``omega_m = xd / L``."""
        return joint_speed_m_s / self.lead_m_per_rad

    def joint_torque(self, motor_torque_nm: float, joint_speed_m_s: float) -> float:
        """Force (N) delivered at the joint, the efficiency applied by power direction.

        Parameters
        ----------
        motor_torque_nm : float
            Torque the motor applies (N m).
        joint_speed_m_s : float
            Current joint speed (m/s); its sign with the torque's decides the power direction.

        Returns
        -------
        float
            ``eta tau_m / L`` when driving (including zero speed), ``tau_m / (eta L)`` when back-driven.
        """
        ideal = motor_torque_nm / self.lead_m_per_rad
        return _effort_from_motor(ideal, motor_torque_nm, joint_speed_m_s, self.sign, self.efficiency)

    def motor_torque_for(self, joint_force_n: float, joint_speed_m_s: float) -> float:
        """Motor torque (N m) that delivers ``joint_force_n``: the inverse of :meth:`joint_torque`.

        Notes
        -----
        ``tau_m = L F / eta`` when ``F xd >= 0`` (driving), ``tau_m = eta L F`` when ``F xd < 0``.
        """
        ideal = self.lead_m_per_rad * joint_force_n
        return _motor_from_effort(ideal, joint_force_n, joint_speed_m_s, self.efficiency)

    def reflected_inertia(self, rotor_inertia_kg_m2: float) -> float:
        """Equivalent mass (kg) of the rotor, gear and screw at the joint (see the class Notes)."""
        rotor = (rotor_inertia_kg_m2 + self.gear_inertia_kg_m2) / self.lead_m_per_rad**2
        return rotor + self.screw_inertia_kg_m2 * (2.0 * math.pi / self.pitch_m_per_rev) ** 2

    def check_limits(self, joint_position_m: float) -> None:
        """Raise :class:`~plant.base.WorkspaceError`, naming the joint, if ``x`` is outside the limits (or NaN)."""
        _check_limits(self.name, joint_position_m, self.joint_min, self.joint_max, "m")


class Coupling:
    """One transmission per actuated joint: vectors between motor space and joint space.

    Parameters
    ----------
    transmissions : sequence of Transmission
        One per joint, in the plant's joint order; their names must be distinct.

    Raises
    ------
    ValueError
        No transmissions, or two with the same name.

    Notes
    -----
    Each method applies the scalar map of its transmission element by element (see the module docstring
    for the equations). Vectors have shape ``(n,)``; a wrongly sized one raises ``ValueError`` naming the
    argument. The reflected inertias form a diagonal matrix that adds to the plant's ``M(q)``: the kinetic
    energy of rotor ``i`` is ``J_i omega_m,i^2 / 2 = J_i qd_i^2 / (2 L_i^2)``.
    """

    __slots__ = ("_transmissions", "_float_maps", "_limits")

    def __init__(self, transmissions: Sequence[Transmission]) -> None:
        items = tuple(transmissions)
        if not items:
            raise ValueError("Coupling: transmissions must hold at least one transmission")
        names = [t.name for t in items]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"Coupling: transmissions must have distinct names, repeated: {duplicates}")
        self._transmissions = items
        # The scalar maps of the two built-in transmissions, for the *_floats methods of a fixed-step loop:
        # (multiply, factor, offset, sign, efficiency), where the motor-side value is factor * (joint - offset)
        # if multiply else (joint - offset) / factor, and the ideal joint effort factor * tau_m or tau_m / factor,
        # the same operations in the same order as the transmission's own methods (bit-identical results).
        # None for any other transmission: its methods are called.
        maps: list[tuple[bool, float, float, int, float] | None] = []
        for t in items:
            if type(t) is GearTransmission:
                maps.append((True, t.sign * t.ratio, t.offset_rad, t.sign, t.efficiency))
            elif type(t) is LinearTransmission:
                maps.append((False, t.lead_m_per_rad, t.offset_m, t.sign, t.efficiency))
            else:
                maps.append(None)
        self._float_maps = tuple(maps)
        bounded = [t for t in items if not (getattr(t, "joint_min", None) == -math.inf and getattr(t, "joint_max", None) == math.inf)]
        self._limits = bool(bounded)

    @property
    def transmissions(self) -> tuple[Transmission, ...]:
        """The transmissions, in joint order."""
        return self._transmissions

    @property
    def n_joints(self) -> int:
        """Number of joints ``n``."""
        return len(self._transmissions)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The transmissions' names, in joint order."""
        return tuple(t.name for t in self._transmissions)

    def _vector(self, values: ArrayLike, argument: str) -> Vector:
        v = np.asarray(values, dtype=float)
        if v.shape != (self.n_joints,):
            raise ValueError(f"Coupling: {argument} must have shape ({self.n_joints},), got {v.shape}")
        return v

    def joint_positions(self, motor_angles_rad: ArrayLike) -> Vector:
        """Joint positions ``q`` (rad or m) from the motor shaft angles, shape ``(n,)``."""
        theta = self._vector(motor_angles_rad, "motor_angles_rad")
        return np.array([t.joint_position(float(a)) for t, a in zip(self._transmissions, theta)])

    def joint_velocities(self, motor_speeds_rad_s: ArrayLike) -> Vector:
        """Joint velocities ``qd`` (rad/s or m/s) from the motor shaft speeds, shape ``(n,)``."""
        omega = self._vector(motor_speeds_rad_s, "motor_speeds_rad_s")
        return np.array([t.joint_velocity(float(w)) for t, w in zip(self._transmissions, omega)])

    def motor_angles(self, q: ArrayLike) -> Vector:
        """Motor shaft angles (rad) for the joint positions ``q``, shape ``(n,)``."""
        qv = self._vector(q, "q")
        return np.array([t.motor_angle(float(x)) for t, x in zip(self._transmissions, qv)])

    def motor_speeds(self, qd: ArrayLike) -> Vector:
        """Motor shaft speeds (rad/s) for the joint velocities ``qd``, shape ``(n,)``."""
        qdv = self._vector(qd, "qd")
        return np.array([t.motor_speed(float(v)) for t, v in zip(self._transmissions, qdv)])

    def joint_state(self, motor_angles_rad: ArrayLike, motor_speeds_rad_s: ArrayLike) -> Vector:
        """Plant state ``x = [q, qd]``, shape ``(2 n,)``, from the motor shaft angles and speeds."""
        return np.concatenate([self.joint_positions(motor_angles_rad), self.joint_velocities(motor_speeds_rad_s)])

    def motor_state(self, x: ArrayLike) -> tuple[Vector, Vector]:
        """Motor shaft angles (rad) and speeds (rad/s) for a plant state ``x = [q, qd]``."""
        xv = np.asarray(x, dtype=float)
        if xv.shape != (2 * self.n_joints,):
            raise ValueError(f"Coupling: x must have shape ({2 * self.n_joints},), got {xv.shape}")
        n = self.n_joints
        return self.motor_angles(xv[:n]), self.motor_speeds(xv[n:])

    def joint_torques(self, motor_torques_nm: ArrayLike, qd: ArrayLike) -> Vector:
        """Joint efforts ``tau`` (N m or N) delivered by the motor torques at joint velocities ``qd``."""
        tau_m = self._vector(motor_torques_nm, "motor_torques_nm")
        qdv = self._vector(qd, "qd")
        return np.array(
            [t.joint_torque(float(m), float(v)) for t, m, v in zip(self._transmissions, tau_m, qdv)]
        )

    def motor_torques_for(self, tau: ArrayLike, qd: ArrayLike) -> Vector:
        """Motor torques (N m) that deliver the joint efforts ``tau`` at joint velocities ``qd``."""
        tau_v = self._vector(tau, "tau")
        qdv = self._vector(qd, "qd")
        return np.array(
            [t.motor_torque_for(float(e), float(v)) for t, e, v in zip(self._transmissions, tau_v, qdv)]
        )

    def reflected_inertias(self, rotor_inertias_kg_m2: ArrayLike) -> Vector:
        """Rotor and gear inertias at the joints (kg m^2 or kg), shape ``(n,)``.

        ``rotor_inertias_kg_m2`` is one value for all motors or one per joint.
        """
        j = np.broadcast_to(np.asarray(rotor_inertias_kg_m2, dtype=float), (self.n_joints,))
        return np.array([t.reflected_inertia(float(x)) for t, x in zip(self._transmissions, j)])

    def reflected_inertia_matrix(self, rotor_inertias_kg_m2: ArrayLike) -> Matrix:
        """``diag(reflected_inertias)``, shape ``(n, n)``, to add to the plant's ``M(q)``."""
        return np.diag(self.reflected_inertias(rotor_inertias_kg_m2))

    def check_limits(self, q: ArrayLike) -> None:
        """Raise :class:`~plant.base.WorkspaceError`, naming the first joint outside its limits."""
        qv = self._vector(q, "q")
        for t, x in zip(self._transmissions, qv):
            t.check_limits(float(x))

    # -- the same maps on Python floats (fixed-step loops; no shape checks) ------------------------------------

    def joint_torques_floats(self, motor_torques_nm: Sequence[float], qd: Sequence[float]) -> list[float]:
        """:meth:`joint_torques` on sequences of floats, bit for bit (called at every derivative evaluation)."""
        out = []
        for fmap, t, tau_m, v in zip(self._float_maps, self._transmissions, motor_torques_nm, qd):
            if fmap is None:
                out.append(t.joint_torque(tau_m, v))
                continue
            multiply, factor, _, sign, efficiency = fmap
            ideal = factor * tau_m if multiply else tau_m / factor
            # _effort_from_motor, inlined: back-driven when the power on the motor shaft is negative.
            if ((tau_m > 0.0) - (tau_m < 0.0)) * ((v > 0.0) - (v < 0.0)) * sign < 0:
                out.append(ideal / efficiency)
            else:
                out.append(efficiency * ideal)
        return out

    def motor_state_floats(self, q: Sequence[float], qd: Sequence[float]) -> tuple[list[float], list[float]]:
        """:meth:`motor_state` of ``x = [q, qd]`` on floats: motor angles and speeds, bit for bit."""
        angles, speeds = [], []
        for fmap, t, x, v in zip(self._float_maps, self._transmissions, q, qd):
            if fmap is None:
                angles.append(t.motor_angle(x))
                speeds.append(t.motor_speed(v))
            elif fmap[0]:
                angles.append(fmap[1] * (x - fmap[2]))
                speeds.append(fmap[1] * v)
            else:
                angles.append((x - fmap[2]) / fmap[1])
                speeds.append(v / fmap[1])
        return angles, speeds

    def check_limits_floats(self, q: Sequence[float]) -> None:
        """:meth:`check_limits` on floats (nothing to do when every joint is unbounded)."""
        if self._limits:
            for t, x in zip(self._transmissions, q):
                t.check_limits(x)
