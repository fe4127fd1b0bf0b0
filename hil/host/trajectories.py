"""The seeds' reference trajectories for the host controllers: pure numpy, no canopen, no clock.

Every trajectory is a callable ``trajectory(t_s) -> Reference`` giving the desired position and its first and
second time derivatives at ``t_s`` (seconds from the start of the run), all exact (no finite differences), and
says in which coordinates it is written: ``space = "task"`` (end-effector coordinates ``p``, the seeds'
Cartesian moves) or ``"joint"`` (actuated joint coordinates ``q``). :class:`JointSpace` turns a task-space
trajectory into joint references through a plant model (the host's own copy).

The seeds' trajectories:

- seed 003, sec. 3.4.1: set-points applied at ``t = 0`` from the home pose, :class:`SetPoint` with
  :data:`SEED003_CT_TARGETS_M`; :class:`QuinticMove` is the smooth alternative (same end points, zero
  velocity and acceleration at both ends);
- seed 003, sec. 3.4.2: the impedance study's imposed motion, a quintic x line from 0 to 0.3 m with a y sine
  ``y = A cos(omega t)`` (eq. 93), :class:`Seed003ImpedanceMotion` (what the patient does; the impedance law's
  own reference is the set-point ``X_d = X_i``, eq. 100);
- seed 000, eq. 74: :class:`Eq74Trajectory` with the exact derivatives of eq. 74 (the printed eq. 75-76 are
  kept for comparison only: they are not its derivatives while ``exp(-a t)`` matters, DESIGN section 8);
- seed 002, Tables 5-6: piecewise-constant joint set-points every 2.5 s (scenarios 2 and 3,
  :func:`seed002_reference`) and the open-loop double-integrator input of scenario 1
  (:class:`PiecewiseConstantAcceleration`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "SEED002_SCENARIOS",
    "SEED002_SCENARIO_1_QU",
    "SEED002_SCENARIO_2_QD",
    "SEED002_SCENARIO_3_QD",
    "SEED002_SEGMENT_S",
    "SEED003_CT_TARGETS_M",
    "SEED003_HOME_M",
    "SEED003_IMPEDANCE_DURATION_S",
    "SEED003_IMPEDANCE_OMEGA_RAD_S",
    "SEED003_IMPEDANCE_STROKE_M",
    "Eq74Trajectory",
    "JointSpace",
    "PiecewiseConstant",
    "PiecewiseConstantAcceleration",
    "QuinticMove",
    "Reference",
    "Seed003ImpedanceMotion",
    "SetPoint",
    "Space",
    "Trajectory",
    "quintic",
    "seed002_reference",
]

Array = NDArray[np.float64]
Space = Literal["task", "joint"]


class Reference(NamedTuple):
    """Desired position and its first two time derivatives at one instant (shape ``(m,)`` each).

    Units: those of the coordinates (m or rad), per second and per second squared.
    """

    position: Array
    velocity: Array
    acceleration: Array


class Trajectory(Protocol):
    """What the host's cyclic loop needs from a reference: ``trajectory(t_s) -> Reference``."""

    @property
    def space(self) -> Space:
        """``"task"`` (end-effector coordinates) or ``"joint"`` (actuated joints)."""
        ...

    def __call__(self, t_s: float, /) -> Reference:
        """The reference at ``t_s`` (s from the start of the run)."""
        ...


def _vector(values: ArrayLike, name: str) -> Array:
    v = np.array(values, dtype=float)
    if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a non-empty vector of finite numbers, got {values!r}")
    return v


def _check_space(space: str, what: str) -> None:
    if space not in ("task", "joint"):
        raise ValueError(f"{what}: space must be 'task' or 'joint', got {space!r}")


def _check_positive(value: float, name: str) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


# -- quintic ------------------------------------------------------------------------------------------------


def quintic(t: ArrayLike, duration_s: float, stroke_m: float) -> tuple[Array, Array, Array]:
    """Quintic from 0 to ``stroke_m`` over ``duration_s`` with zero velocity and acceleration at both ends.

    Returns position (m), velocity (m/s) and acceleration (m/s^2):
    ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` with ``u = t / T`` clipped to [0, 1].
    """
    u = np.clip(np.asarray(t, dtype=float) / duration_s, 0.0, 1.0)
    pos = stroke_m * (10 * u**3 - 15 * u**4 + 6 * u**5)
    vel = stroke_m / duration_s * (30 * u**2 - 60 * u**3 + 30 * u**4)
    acc = stroke_m / duration_s**2 * (60 * u - 180 * u**2 + 120 * u**3)
    return pos, vel, acc


# -- seed 003 -----------------------------------------------------------------------------------------------

#: Seed 003's home pose (m), sec. 3.4.
SEED003_HOME_M = (0.0, 0.0, 0.552)
#: Seed 003's computed-torque set-points (m), sec. 3.4.1: from home to these, applied at ``t = 0``.
SEED003_CT_TARGETS_M = ((0.1, 0.1, 0.552), (0.1, 0.1, 0.8))
#: Seed 003's impedance study (sec. 3.4.2): the x stroke (m) and the y disturbance's frequency (rad/s).
SEED003_IMPEDANCE_STROKE_M = 0.300
SEED003_IMPEDANCE_OMEGA_RAD_S = 3.0
#: Duration of the quintic x stroke (s). The seed does not print it; 6 s is a calm reaching move (peak
#: 0.094 m/s) and holds almost three periods of the 3 rad/s disturbance (as in ``hil.reproduce.seed003``).
SEED003_IMPEDANCE_DURATION_S = 6.0


@dataclass(frozen=True)
class SetPoint:
    """A constant reference: ``position`` at every instant, zero velocity and acceleration.

    Seed 003's computed-torque moves (sec. 3.4.1) are set-points applied at ``t = 0`` from rest at home:
    ``SetPoint(SEED003_CT_TARGETS_M[0])``.

    Every call returns the same :class:`Reference`, whose arrays are read-only (a cyclic host asks for it
    every period; copy an array to change it).
    """

    position: tuple[float, ...]
    space: Space = "task"

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", tuple(float(v) for v in _vector(self.position, "SetPoint.position")))
        _check_space(self.space, "SetPoint")
        p = np.array(self.position)
        zero = np.zeros(p.size)
        reference = Reference(p, zero, zero.copy())
        for array in reference:
            array.flags.writeable = False
        object.__setattr__(self, "_reference", reference)

    def __call__(self, t_s: float) -> Reference:
        return self._reference  # type: ignore[attr-defined,no-any-return]


@dataclass(frozen=True)
class QuinticMove:
    """Point-to-point quintic from ``start`` to ``end`` over ``duration_s``, starting at ``t0_s``.

    ``p(t) = start + (end - start) s(u)``, ``s(u) = 10 u^3 - 15 u^4 + 6 u^5``, ``u = (t - t0) / T`` clipped to
    [0, 1]: at rest at ``start`` before ``t0``, at rest at ``end`` after ``t0 + T``, velocity and acceleration
    zero at both ends (continuous everywhere; the jerk jumps at the ends).
    """

    start: tuple[float, ...]
    end: tuple[float, ...]
    duration_s: float
    t0_s: float = 0.0
    space: Space = "task"

    def __post_init__(self) -> None:
        start = _vector(self.start, "QuinticMove.start")
        end = _vector(self.end, "QuinticMove.end")
        if start.shape != end.shape:
            raise ValueError(f"QuinticMove: start and end differ in size ({start.size} and {end.size})")
        object.__setattr__(self, "start", tuple(float(v) for v in start))
        object.__setattr__(self, "end", tuple(float(v) for v in end))
        _check_positive(self.duration_s, "QuinticMove.duration_s")
        if not math.isfinite(self.t0_s):
            raise ValueError(f"QuinticMove.t0_s must be finite, got {self.t0_s!r}")
        _check_space(self.space, "QuinticMove")

    def __call__(self, t_s: float) -> Reference:
        start, end = np.array(self.start), np.array(self.end)
        s, sd, sdd = quintic(t_s - self.t0_s, self.duration_s, 1.0)
        step = end - start
        return Reference(start + step * float(s), step * float(sd), step * float(sdd))


@dataclass(frozen=True)
class Seed003ImpedanceMotion:
    """The motion seed 003's impedance study imposes (sec. 3.4.2, eq. 93): a quintic x line and a y sine.

    ``x = x_i + quintic(t; T, stroke)``, ``y = y_i + A cos(omega t)``, ``z = z_i`` with ``X_i`` the home pose.
    It is what the patient does to the platform (the plant side of a scenario), not the impedance law's own
    reference, which is the set-point ``X_d = X_i`` (eq. 100).

    Parameters
    ----------
    amplitude_m : float
        ``A`` (m): 0.020 in Figures 19-22; eq. 95 gives 0.0257 m for a 1 N bound (Figures 23-25).
    omega_rad_s : float
        ``omega`` (rad/s), 3 in the seed.
    stroke_m, duration_s : float
        The x stroke (0.3 m) and its duration (our 6 s; the seed prints none).
    home_m : tuple of float
        ``X_i`` (m).
    """

    amplitude_m: float = 0.020
    omega_rad_s: float = SEED003_IMPEDANCE_OMEGA_RAD_S
    stroke_m: float = SEED003_IMPEDANCE_STROKE_M
    duration_s: float = SEED003_IMPEDANCE_DURATION_S
    home_m: tuple[float, float, float] = SEED003_HOME_M
    space: Space = field(default="task", init=False)

    def __post_init__(self) -> None:
        for name in ("amplitude_m", "omega_rad_s", "stroke_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Seed003ImpedanceMotion.{name} must be finite, got {getattr(self, name)!r}")
        _check_positive(self.duration_s, "Seed003ImpedanceMotion.duration_s")
        home = _vector(self.home_m, "Seed003ImpedanceMotion.home_m")
        if home.size != 3:
            raise ValueError(f"Seed003ImpedanceMotion.home_m must hold 3 coordinates, got {self.home_m!r}")

    def __call__(self, t_s: float) -> Reference:
        x, xd, xdd = (float(v) for v in quintic(t_s, self.duration_s, self.stroke_m))
        a, w = self.amplitude_m, self.omega_rad_s
        c, s = math.cos(w * t_s), math.sin(w * t_s)
        hx, hy, hz = self.home_m
        return Reference(
            np.array([hx + x, hy + a * c, hz]),
            np.array([xd, -a * w * s, 0.0]),
            np.array([xdd, -a * w * w * c, 0.0]),
        )


#: exp, cos and sin of the C library (``math``'s) applied element by element, for the array methods of
#: :class:`Eq74Trajectory`: numpy's own ufuncs may be other implementations (SIMD ones, on a CPU with AVX-512) whose
#: results differ in the last bit, and the host's cycle computes one instant with ``math``.
_exp, _cos, _sin = (np.vectorize(fn, otypes=[float]) for fn in (math.exp, math.cos, math.sin))


# -- seed 000 -----------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Eq74Trajectory:
    """The Cartesian test trajectory of seed 000, eq. 74, and the printed derivatives of eq. 75-76.

    Parameters
    ----------
    ax_m, ay_m, az_m : float
        Amplitudes ``A_x, A_y, A_z`` (m); 0.5 in sec. V.
    wx_rad_s, wy_rad_s, wz_rad_s : float
        Frequencies ``omega_x, omega_y, omega_z`` (rad/s); 1, 1, 2 in sec. V.
    a_1_s : float
        Rate ``a`` of the start-up factor ``1 - exp(-a t)`` (1/s); 3 in sec. V.
    cz_m : float
        Height ``C_z`` of the centre (m); -1.65 in sec. V.
    start : {"seed", "smooth"}
        ``"seed"``: the start-up factor ``s = 1 - exp(-a t)`` of eq. 74. ``"smooth"`` (not the seed's; for
        the drive sizing): ``s = 1 - exp(-a t) (1 + a t + (a t)^2 / 2)``, whose first two derivatives also
        vanish at ``t = 0``, so the trajectory really starts at rest.

    Notes
    -----
    With ``s(t) = 1 - exp(-a t)``, ``s' = a exp(-a t)``, ``s'' = -a^2 exp(-a t)``::

        p_x = A_x cos(w_x t) s          p_y = A_y sin(w_y t) s          p_z = C_z + A_z sin(w_z t) s

    and the exact derivatives (:meth:`velocity`, :meth:`acceleration`) follow by the product rule,
    e.g. ``pd_x = A_x (-w_x sin(w_x t) s + cos(w_x t) s')``. The seed's eq. 75-76 keep only the first
    term (``-A_x w_x sin(w_x t) s``): they are the derivatives of the steady sinusoid scaled by ``s``, not
    of eq. 74. The factor ``s`` makes the initial position ``(0, 0, C_z)`` but not the initial velocity
    zero: ``pd_x(0) = A_x a = 1.5`` m/s, and ``pdd(0) = (-A_x a^2, 2 A_y w_y a, 2 A_z w_z a)``.

    Calling the trajectory, ``trajectory(t_s)``, gives the :class:`Reference` with the exact derivatives
    (task space, m).
    """

    ax_m: float = 0.5
    ay_m: float = 0.5
    az_m: float = 0.5
    wx_rad_s: float = 1.0
    wy_rad_s: float = 1.0
    wz_rad_s: float = 2.0
    a_1_s: float = 3.0
    cz_m: float = -1.65
    start: Literal["seed", "smooth"] = "seed"

    def __post_init__(self) -> None:
        if self.start not in ("seed", "smooth"):
            raise ValueError(f"Eq74Trajectory: start must be 'seed' or 'smooth', got {self.start!r}")

    @property
    def space(self) -> Space:
        """Eq. 74 is written for the platform's position: ``"task"``."""
        return "task"

    def __call__(self, t_s: float) -> Reference:
        if type(t_s) is float or type(t_s) is int:
            return self._reference_at(float(t_s))
        return Reference(self.position(t_s), self.velocity(t_s), self.acceleration(t_s))

    def _reference_at(self, t: float) -> Reference:
        """:meth:`position`, :meth:`velocity` and :meth:`acceleration` at one instant, in Python floats.

        The host's cycle asks for one instant a millisecond; numpy's calls on 0-d arrays (some thirty of them, and
        three ``stack``) cost several times the arithmetic. The operations are those of the three methods, in the
        same order, on the same IEEE doubles and with the same exp, cos and sin (``math``'s, the C library's, which the
        array methods apply element by element: see :data:`_exp`): the same bits, which
        ``tests/unit/host/test_trajectories.py`` holds.
        """
        a = self.a_1_s
        decay = math.exp(-a * t)
        if self.start == "seed":
            s, ds, dds = 1.0 - decay, a * decay, -(a**2) * decay
        else:
            u = a * t
            s = 1.0 - decay * (1.0 + u + 0.5 * u * u)
            ds = a * decay * 0.5 * u * u
            dds = a * a * decay * (u - 0.5 * u * u)
        ax, ay, az = self.ax_m, self.ay_m, self.az_m
        wx, wy, wz = self.wx_rad_s, self.wy_rad_s, self.wz_rad_s
        cx, sx = math.cos(wx * t), math.sin(wx * t)
        cy, sy = math.cos(wy * t), math.sin(wy * t)
        cz, sz = math.cos(wz * t), math.sin(wz * t)
        return Reference(
            np.array([ax * cx * s, ay * sy * s, self.cz_m + az * sz * s]),
            np.array([ax * (-wx * sx * s + cx * ds), ay * (wy * cy * s + sy * ds), az * (wz * cz * s + sz * ds)]),
            np.array([
                ax * (-wx * wx * cx * s - 2.0 * wx * sx * ds + cx * dds),
                ay * (-wy * wy * sy * s + 2.0 * wy * cy * ds + sy * dds),
                az * (-wz * wz * sz * s + 2.0 * wz * cz * ds + sz * dds),
            ]),
        )  # fmt: skip

    def _ramp(self, t: Array) -> tuple[Array, Array, Array]:
        a = self.a_1_s
        decay = _exp(-a * t)
        if self.start == "seed":
            return 1.0 - decay, a * decay, -(a**2) * decay
        u = a * t
        return 1.0 - decay * (1.0 + u + 0.5 * u * u), a * decay * 0.5 * u * u, a * a * decay * (u - 0.5 * u * u)

    def position(self, t_s: ArrayLike) -> Array:
        """``p_d(t)`` (m), eq. 74; shape ``t.shape + (3,)``."""
        t = np.asarray(t_s, dtype=float)
        s, _, _ = self._ramp(t)
        return np.stack(
            [
                self.ax_m * _cos(self.wx_rad_s * t) * s,
                self.ay_m * _sin(self.wy_rad_s * t) * s,
                self.cz_m + self.az_m * _sin(self.wz_rad_s * t) * s,
            ],
            axis=-1,
        )

    def velocity(self, t_s: ArrayLike) -> Array:
        """Exact ``d p_d / dt`` (m/s) of eq. 74."""
        t = np.asarray(t_s, dtype=float)
        s, ds, _ = self._ramp(t)
        cx, sx = _cos(self.wx_rad_s * t), _sin(self.wx_rad_s * t)
        cy, sy = _cos(self.wy_rad_s * t), _sin(self.wy_rad_s * t)
        cz, sz = _cos(self.wz_rad_s * t), _sin(self.wz_rad_s * t)
        return np.stack(
            [
                self.ax_m * (-self.wx_rad_s * sx * s + cx * ds),
                self.ay_m * (self.wy_rad_s * cy * s + sy * ds),
                self.az_m * (self.wz_rad_s * cz * s + sz * ds),
            ],
            axis=-1,
        )

    def acceleration(self, t_s: ArrayLike) -> Array:
        """Exact ``d^2 p_d / dt^2`` (m/s^2) of eq. 74."""
        t = np.asarray(t_s, dtype=float)
        s, ds, dds = self._ramp(t)
        wx, wy, wz = self.wx_rad_s, self.wy_rad_s, self.wz_rad_s
        cx, sx = _cos(wx * t), _sin(wx * t)
        cy, sy = _cos(wy * t), _sin(wy * t)
        cz, sz = _cos(wz * t), _sin(wz * t)
        return np.stack(
            [
                self.ax_m * (-wx * wx * cx * s - 2.0 * wx * sx * ds + cx * dds),
                self.ay_m * (-wy * wy * sy * s + 2.0 * wy * cy * ds + sy * dds),
                self.az_m * (-wz * wz * sz * s + 2.0 * wz * cz * ds + sz * dds),
            ],
            axis=-1,
        )

    def velocity_printed(self, t_s: ArrayLike) -> Array:
        """The seed's eq. 75 (m/s): not the derivative of eq. 74 while ``exp(-a t)`` matters."""
        t = np.asarray(t_s, dtype=float)
        s, _, _ = self._ramp(t)
        return np.stack(
            [
                -self.ax_m * self.wx_rad_s * _sin(self.wx_rad_s * t) * s,
                self.ay_m * self.wy_rad_s * _cos(self.wy_rad_s * t) * s,
                self.az_m * self.wz_rad_s * _cos(self.wz_rad_s * t) * s,
            ],
            axis=-1,
        )

    def acceleration_printed(self, t_s: ArrayLike) -> Array:
        """The seed's eq. 76 (m/s^2): not the derivative of eq. 74 (nor of eq. 75) while ``exp(-a t)`` matters."""
        t = np.asarray(t_s, dtype=float)
        s, _, _ = self._ramp(t)
        return np.stack(
            [
                -self.ax_m * self.wx_rad_s**2 * _cos(self.wx_rad_s * t) * s,
                -self.ay_m * self.wy_rad_s**2 * _sin(self.wy_rad_s * t) * s,
                -self.az_m * self.wz_rad_s**2 * _sin(self.wz_rad_s * t) * s,
            ],
            axis=-1,
        )


# -- task space to joint space ------------------------------------------------------------------------------


class JointSpace:
    """A task-space trajectory seen in joint space through a plant model (the host's own copy).

    Parameters
    ----------
    trajectory : Trajectory
        With ``space == "task"``.
    model : plant.Plant
        The kinematic model: ``q = IK(p)``, ``qd = J(q)^-1 pd``, ``qdd = J(q)^-1 (pdd - Jd(q, qd) qd)``. A
        model with ``joint_motion(p, pd, pdd)`` (the Delta robot, eq. 28 and 38) is asked for all three at
        once; otherwise the three are computed from ``inverse_kinematics``, ``jacobian`` and ``jacobian_dot``.

    Raises
    ------
    ValueError
        If ``trajectory`` is not a task-space trajectory.
    plant.WorkspaceError, plant.SingularityError
        When called at an instant whose pose the model cannot reach or where it is singular.

    Notes
    -----
    A perturbed model (other lengths) gives other joint references for the same Cartesian path: the host
    tracks what it believes is the path.
    """

    space: Space = "joint"

    def __init__(self, trajectory: Trajectory, model: object) -> None:
        if getattr(trajectory, "space", None) != "task":
            raise ValueError(f"JointSpace needs a task-space trajectory, got space={getattr(trajectory, 'space', None)!r}")
        self.trajectory = trajectory
        self.model = model

    def __call__(self, t_s: float) -> Reference:
        p, pd, pdd = self.trajectory(t_s)
        model = self.model
        joint_motion = getattr(model, "joint_motion", None)
        if callable(joint_motion):
            q, qd, qdd = joint_motion(p, pd, pdd)
            return Reference(np.asarray(q, dtype=float), np.asarray(qd, dtype=float), np.asarray(qdd, dtype=float))
        q = np.asarray(model.inverse_kinematics(p), dtype=float)  # type: ignore[attr-defined]
        jac = np.asarray(model.jacobian(q), dtype=float)  # type: ignore[attr-defined]
        qd = np.linalg.solve(jac, pd)
        jd = np.asarray(model.jacobian_dot(q, qd), dtype=float)  # type: ignore[attr-defined]
        qdd = np.linalg.solve(jac, pdd - jd @ qd)
        return Reference(q, qd, qdd)


# -- seed 002 -----------------------------------------------------------------------------------------------

#: Seed 002, Table 6: a new set-point every 2.5 s.
SEED002_SEGMENT_S = 2.5
_PI = math.pi
#: Table 6, scenario 1: ``q_u`` (rad/s^2) from 0, 2.5, 5 and 7.5 s (the first two columns carry no pi).
SEED002_SCENARIO_1_QU = np.array(
    [[-0.00, 0.00, -0.00 * _PI], [-0.20, 0.00, -0.00 * _PI], [-0.00, 0.35, -0.00 * _PI], [-0.00, 0.00, -0.50 * _PI]]
)
#: Table 6, scenario 2: ``q_d`` (rad).
SEED002_SCENARIO_2_QD = _PI * np.array(
    [[-1.10, -0.00, 0.00], [-1.10, -0.00, 0.50], [-1.10, -0.25, 0.50], [-0.50, -0.25, 0.50]]
)
#: Table 6, scenario 3: ``q_d`` (rad).
SEED002_SCENARIO_3_QD = _PI * np.array(
    [[1.00, 0.50, 0.70], [-1.10, -0.00, 0.20], [-0.30, -0.25, -0.50], [0.10, 0.50, -0.20]]
)
#: Table 6 by scenario number.
SEED002_SCENARIOS = {1: SEED002_SCENARIO_1_QU, 2: SEED002_SCENARIO_2_QD, 3: SEED002_SCENARIO_3_QD}


def _segment(t_s: float, segment_s: float, count: int) -> int:
    """Index of the segment holding ``t_s``: ``min(int(t / T + 1e-9), count - 1)`` (0 before the start).

    The ``1e-9`` puts an instant that is a whole number of segments in floating point (``k dt`` with
    ``dt = 1 ms``: 2.5 s is ``2499.9999999999995e-3``) in the segment it starts, as ``hil.reproduce.seed002``.
    """
    if t_s <= 0.0:
        return 0
    return min(int(t_s / segment_s + 1e-9), count - 1)


@dataclass(frozen=True)
class PiecewiseConstant:
    """Set-points held for ``segment_s`` each: row ``k`` of ``values`` from ``k T`` on, the last one for ever.

    Velocity and acceleration are zero (the steps are not differentiated: a controller sees a step).
    Seed 002's scenarios 2 and 3 (Table 6) are ``seed002_reference(2)`` and ``seed002_reference(3)``.
    """

    values: tuple[tuple[float, ...], ...]
    segment_s: float = SEED002_SEGMENT_S
    space: Space = "joint"

    def __post_init__(self) -> None:
        rows = np.array(self.values, dtype=float)
        if rows.ndim != 2 or rows.size == 0 or not np.all(np.isfinite(rows)):
            raise ValueError(f"PiecewiseConstant.values must be a non-empty (segments, n) table, got {self.values!r}")
        object.__setattr__(self, "values", tuple(tuple(float(v) for v in row) for row in rows))
        _check_positive(self.segment_s, "PiecewiseConstant.segment_s")
        _check_space(self.space, "PiecewiseConstant")

    def __call__(self, t_s: float) -> Reference:
        row = np.array(self.values[_segment(t_s, self.segment_s, len(self.values))])
        zero = np.zeros(row.size)
        return Reference(row, zero, zero.copy())


@dataclass(frozen=True)
class PiecewiseConstantAcceleration:
    """A double integrator's motion under a piecewise-constant acceleration (seed 002, scenario 1).

    Row ``k`` of ``values`` is the acceleration from ``k T`` to ``(k + 1) T`` (the last one for ever);
    position and velocity are its exact integrals from ``q0_rad``, ``qd0_rad_s`` at ``t = 0``. It is the
    reference of simulation 02 (the left inverse without a controller, ``q_u`` = the acceleration).
    """

    values: tuple[tuple[float, ...], ...]
    segment_s: float = SEED002_SEGMENT_S
    q0_rad: tuple[float, ...] | None = None
    qd0_rad_s: tuple[float, ...] | None = None
    space: Space = field(default="joint", init=False)

    def __post_init__(self) -> None:
        rows = np.array(self.values, dtype=float)
        if rows.ndim != 2 or rows.size == 0 or not np.all(np.isfinite(rows)):
            raise ValueError(
                f"PiecewiseConstantAcceleration.values must be a non-empty (segments, n) table, got {self.values!r}"
            )
        object.__setattr__(self, "values", tuple(tuple(float(v) for v in row) for row in rows))
        _check_positive(self.segment_s, "PiecewiseConstantAcceleration.segment_s")
        n = rows.shape[1]
        for name in ("q0_rad", "qd0_rad_s"):
            value = getattr(self, name)
            vec = np.zeros(n) if value is None else _vector(value, f"PiecewiseConstantAcceleration.{name}")
            if vec.size != n:
                raise ValueError(f"PiecewiseConstantAcceleration.{name} must have {n} entries, got {value!r}")
            object.__setattr__(self, name, tuple(float(v) for v in vec))

    def __call__(self, t_s: float) -> Reference:
        rows = np.array(self.values)
        q = np.array(self.q0_rad, dtype=float)
        qd = np.array(self.qd0_rad_s, dtype=float)
        t = max(0.0, float(t_s))
        k = _segment(t, self.segment_s, len(rows))
        for j in range(k):  # whole segments before the one holding t
            a = rows[j]
            q = q + qd * self.segment_s + 0.5 * a * self.segment_s**2
            qd = qd + a * self.segment_s
        tau = t - k * self.segment_s
        a = rows[k]
        return Reference(q + qd * tau + 0.5 * a * tau * tau, qd + a * tau, a.copy())


def seed002_reference(scenario: int, *, q0_rad: Sequence[float] | None = None) -> PiecewiseConstant | PiecewiseConstantAcceleration:
    """Seed 002's Table 6 reference: scenario 1 is the open-loop ``q_u``, scenarios 2 and 3 joint set-points.

    Parameters
    ----------
    scenario : int
        1, 2 or 3.
    q0_rad : sequence of float, optional
        Scenario 1 only: the initial joint angles the double integrals start from (zero by default).

    Raises
    ------
    ValueError
        For another scenario number.
    """
    if scenario == 1:
        return PiecewiseConstantAcceleration(
            tuple(map(tuple, SEED002_SCENARIO_1_QU)), q0_rad=None if q0_rad is None else tuple(q0_rad)
        )
    if scenario in (2, 3):
        return PiecewiseConstant(tuple(map(tuple, SEED002_SCENARIOS[scenario])))
    raise ValueError(f"seed 002 has scenarios 1, 2 and 3 (Table 6), got {scenario!r}")
