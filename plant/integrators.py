"""Fixed-step integrators for the plants (the in-loop step is fixed; adaptive solvers are test oracles only).

Each scheme exists twice with the same operations in the same order: on numpy arrays (:data:`INTEGRATORS`, for
any state) and on lists of Python floats (:data:`FLOAT_INTEGRATORS`, the co-simulation's per-tick path, where
numpy's per-call overhead on 6-vectors would cost more than the arithmetic). Same derivative values in, same
bits out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]
Derivative = Callable[[float, Vector, Vector], Vector]
#: A derivative on lists of Python floats (the co-simulation's inner loop).
FloatDerivative = Callable[[float, list[float], Sequence[float]], list[float]]


def rk4_step(f: Derivative, t_s: float, x: Vector, u: Vector, dt_s: float) -> Vector:
    """One classical Runge-Kutta step of ``xd = f(t, x, u)`` with ``u`` held over the step."""
    k1 = f(t_s, x, u)
    k2 = f(t_s + 0.5 * dt_s, x + 0.5 * dt_s * k1, u)
    k3 = f(t_s + 0.5 * dt_s, x + 0.5 * dt_s * k2, u)
    k4 = f(t_s + dt_s, x + dt_s * k3, u)
    return x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def midpoint_step(f: Derivative, t_s: float, x: Vector, u: Vector, dt_s: float) -> Vector:
    """The explicit midpoint rule (second-order Runge-Kutta): ``x + dt f(t + dt/2, x + dt/2 f(t, x))``."""
    k1 = f(t_s, x, u)
    k2 = f(t_s + 0.5 * dt_s, x + 0.5 * dt_s * k1, u)
    return x + dt_s * k2


def semi_implicit_euler_step(f: Derivative, t_s: float, x: Vector, u: Vector, dt_s: float) -> Vector:
    """Symplectic Euler for ``x = [q, qd]``: the velocity first, then the position with the new velocity."""
    n = x.shape[0] // 2
    qdd = f(t_s, x, u)[n:]
    qd_new = x[n:] + dt_s * qdd
    q_new = x[:n] + dt_s * qd_new
    return np.concatenate([q_new, qd_new])


def rk4_step_floats(f: FloatDerivative, t_s: float, x: list[float], u: Sequence[float], dt_s: float) -> list[float]:
    """:func:`rk4_step` on lists of Python floats: the same operations in the same order, element by element.

    For small states (6 floats) numpy's per-operation overhead is most of the cost of a step; this gives the
    same bits as :func:`rk4_step` for the same derivative values.
    """
    h2 = 0.5 * dt_s
    k1 = f(t_s, x, u)
    k2 = f(t_s + h2, [a + h2 * b for a, b in zip(x, k1)], u)
    k3 = f(t_s + h2, [a + h2 * b for a, b in zip(x, k2)], u)
    k4 = f(t_s + dt_s, [a + dt_s * b for a, b in zip(x, k3)], u)
    h6 = dt_s / 6.0
    return [xi + h6 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


def midpoint_step_floats(f: FloatDerivative, t_s: float, x: list[float], u: Sequence[float], dt_s: float) -> list[float]:
    """:func:`midpoint_step` on lists of Python floats (same operations, same order)."""
    h2 = 0.5 * dt_s
    k1 = f(t_s, x, u)
    k2 = f(t_s + h2, [a + h2 * b for a, b in zip(x, k1)], u)
    return [a + dt_s * b for a, b in zip(x, k2)]


def semi_implicit_euler_step_floats(
    f: FloatDerivative, t_s: float, x: list[float], u: Sequence[float], dt_s: float
) -> list[float]:
    """:func:`semi_implicit_euler_step` on lists of Python floats (same operations, same order)."""
    n = len(x) // 2
    qdd = f(t_s, x, u)[n:]
    qd_new = [v + dt_s * a for v, a in zip(x[n:], qdd)]
    return [p + dt_s * v for p, v in zip(x[:n], qd_new)] + qd_new


INTEGRATORS: dict[str, Callable[[Derivative, float, Vector, Vector, float], Vector]] = {
    "rk4": rk4_step,
    "semi-implicit-euler": semi_implicit_euler_step,
}

#: The schemes on lists of floats, by name: those of :data:`INTEGRATORS` and ``"midpoint"``
#: (:func:`midpoint_step`, which :class:`hil.cosim.CoSimulation` also accepts).
FLOAT_INTEGRATORS: dict[str, Callable[[FloatDerivative, float, list[float], Sequence[float], float], list[float]]] = {
    "rk4": rk4_step_floats,
    "midpoint": midpoint_step_floats,
    "semi-implicit-euler": semi_implicit_euler_step_floats,
}
