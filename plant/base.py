"""The common interface of the robot plants: pure rigid-body models in actuated-joint coordinates.

A plant knows nothing of time or I/O. The scheduler (in ``hil``) holds the state and steps
it with one of the fixed-step integrators of :mod:`plant.integrators`.

Conventions
-----------
- ``q``: actuated joint coordinates, shape ``(n,)`` (rad for revolute joints, m for prismatic);
  ``qd``, ``qdd`` their first and second time derivatives.
- State vector ``x = [q, qd]``, shape ``(2 n,)``.
- ``tau``: actuator forces/torques at the joints, shape ``(n,)`` (N m or N).
- ``f_ext``: external force on the end effector in task space, shape ``(m,)``, entering
  as ``J(q)^T f_ext``.
- Task space ``p``: the end-effector coordinates the seed uses, shape ``(m,)``.

Dynamics: ``M(q) qdd + c(q, qd) + g(q) = tau + J(q)^T f_ext`` with ``c = C(q, qd) qd``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]

#: ``M(q)`` as a tuple of rows of Python floats (the fixed-step inner loop's form, :meth:`Plant.mass_and_bias_floats`).
FloatRows = tuple[tuple[float, ...], ...]


class PlantError(ValueError):
    """Base class of the errors a plant raises instead of returning NaN."""


class WorkspaceError(PlantError):
    """A pose or configuration outside the reachable workspace."""


class SingularityError(PlantError):
    """A configuration at (or numerically too close to) a kinematic singularity."""


class Plant(ABC):
    """A rigid-body robot model in its actuated joint coordinates.

    Subclasses implement the kinematics and the three dynamic terms; forward and inverse
    dynamics, the state derivative and the energy check follow from them here.
    """

    #: number of actuated joints
    n_joints: int
    #: joint names, in order
    joint_names: tuple[str, ...]

    # -- kinematics -------------------------------------------------------------------------

    @abstractmethod
    def forward_kinematics(self, q: Vector) -> Vector:
        """End-effector coordinates ``p`` of configuration ``q``."""

    @abstractmethod
    def inverse_kinematics(self, p: Vector) -> Vector:
        """Configuration ``q`` reaching ``p`` (raises :class:`WorkspaceError` if unreachable)."""

    @abstractmethod
    def jacobian(self, q: Vector) -> Matrix:
        """``J(q)`` with ``pd = J(q) qd``, shape ``(m, n)``."""

    @abstractmethod
    def jacobian_dot(self, q: Vector, qd: Vector) -> Matrix:
        """Time derivative of ``J`` along ``qd``: ``pdd = J qdd + Jd qd``."""

    # -- dynamics ---------------------------------------------------------------------------

    @abstractmethod
    def mass_matrix(self, q: Vector) -> Matrix:
        """Symmetric positive-definite ``M(q)``, shape ``(n, n)``."""

    @abstractmethod
    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """Coriolis and centrifugal forces ``c(q, qd) = C(q, qd) qd``, shape ``(n,)``."""

    @abstractmethod
    def gravity(self, q: Vector) -> Vector:
        """Gravity forces ``g(q)``, shape ``(n,)``."""

    @abstractmethod
    def potential_energy(self, q: Vector) -> float:
        """Gravitational potential energy (J), consistent with :meth:`gravity` = dV/dq."""

    def kinetic_energy(self, q: Vector, qd: Vector) -> float:
        """``qd^T M(q) qd / 2`` (J)."""
        return 0.5 * float(qd @ self.mass_matrix(q) @ qd)

    def total_energy(self, q: Vector, qd: Vector) -> float:
        return self.kinetic_energy(q, qd) + self.potential_energy(q)

    def forward_dynamics(self, q: Vector, qd: Vector, tau: Vector, f_ext: Vector | None = None) -> Vector:
        """Joint accelerations from the actuator forces and an optional end-effector force."""
        rhs = np.asarray(tau, dtype=float) - self.coriolis(q, qd) - self.gravity(q)
        if f_ext is not None:
            rhs = rhs + self.jacobian(q).T @ np.asarray(f_ext, dtype=float)
        return np.linalg.solve(self.mass_matrix(q), rhs)

    def inverse_dynamics(self, q: Vector, qd: Vector, qdd: Vector, f_ext: Vector | None = None) -> Vector:
        """Actuator forces that produce ``qdd`` (with ``f_ext`` acting on the end effector)."""
        tau = self.mass_matrix(q) @ np.asarray(qdd, dtype=float) + self.coriolis(q, qd) + self.gravity(q)
        if f_ext is not None:
            tau = tau - self.jacobian(q).T @ np.asarray(f_ext, dtype=float)
        return tau

    def mass_and_bias_floats(self, q: Sequence[float], qd: Sequence[float]) -> tuple[FloatRows, tuple[float, ...]]:
        """``M(q)`` (rows) and ``c(q, qd) + g(q)`` on Python floats, for a fixed-step integration loop.

        A co-simulation evaluates the dynamics at every stage of every 100 us plant step; on 3 x 3 systems numpy's
        per-call overhead costs more than the arithmetic, so the plants override this with straight-line
        float code (the same model as :meth:`mass_matrix`, :meth:`coriolis` and :meth:`gravity`, equal to
        rounding). This default converts the numpy terms.

        Parameters
        ----------
        q, qd : sequence of float, length n
            A configuration and its rates, already checked finite by the caller (no validation here).

        Returns
        -------
        mass : tuple of n tuples of n floats
            ``M(q)``, symmetric.
        bias : tuple of n floats
            ``c(q, qd) + g(q)``.

        Raises
        ------
        PlantError
            As the plant's dynamics do outside the workspace or at a singularity.
        """
        qv = np.array(q, dtype=float)
        mass = self.mass_matrix(qv)
        bias = self.coriolis(qv, np.array(qd, dtype=float)) + self.gravity(qv)
        return tuple(tuple(row) for row in np.asarray(mass, dtype=float).tolist()), tuple(
            np.asarray(bias, dtype=float).tolist()
        )

    def derivatives(self, t_s: float, x: Vector, tau: Vector) -> Vector:
        """State derivative ``[qd, qdd]`` (``t_s`` unused: the plants are time-invariant)."""
        n = self.n_joints
        q, qd = x[:n], x[n:]
        return np.concatenate([qd, self.forward_dynamics(q, qd, tau)])
