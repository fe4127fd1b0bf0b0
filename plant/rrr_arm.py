"""Seed 002's anthropomorphic RRR arm: DH model (Table 2), link data (Table 3), voltage-driven motors (Table 4).

Three models live here:

- :class:`RrrArm`, the plant: a general recursive Newton-Euler implementation (:class:`RevoluteChain`,
  modified Denavit-Hartenberg parameters as in Craig) fed with Tables 2-3. ``M`` comes from unit
  accelerations, ``c`` and ``g`` from the recursion itself.
- :class:`RrrClosedForm`, the closed form the seed prints as eq. 3.10 (coefficients ``b1..b9``), kept only
  to compare with: its coefficients do not follow from Table 3 as printed (they fit ``m2 = 0.115 kg`` in
  the translational terms), its ``G`` uses ``b6`` where ``m3 l3 / 2`` (ten times larger) belongs, and its
  Coriolis terms ``Phi12``, ``Phi13`` and ``Phi31`` are off. :func:`closed_form_coefficients` derives the
  coefficients from the parameters, which is how those errata are shown.
- :class:`VoltageMotor`, the DC motor with gearhead of Table 4 (eq. 2.29, 3.11-3.12) used by the offline
  reproduction, with a documented plausible winding inductance for when an EPOS2 current loop drives it.

Geometry (Table 2, modified DH: ``a_{i-1}``, ``alpha_{i-1}``, ``d_i``, ``q_i``)::

    i   a_{i-1}  alpha_{i-1}  d_i   q_i
    1   0        0            l1    q1      (waist, vertical axis z0)
    2   0        90 deg       0     q2      (shoulder, horizontal axis)
    3   l2       0            0     q3      (elbow)
    4   l3       0            0     0       (tool point)

Gravity acts along ``-z0`` with ``g = 9.8 m/s^2`` (eq. 3.3). The tool point (eq. 4.6) is::

    p = [ cos q1 (l2 cos q2 + l3 cos(q2 + q3)),
          sin q1 (l2 cos q2 + l3 cos(q2 + q3)),
          l1 + l2 sin q2 + l3 sin(q2 + q3) ]

Everything is SI: m, kg, kg m^2, rad, rad/s, N m, V, A, ohm, H.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, Literal, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant.base import Matrix, Plant, SingularityError, Vector, WorkspaceError
from plant.transmission import GearTransmission

__all__ = [
    "PLAUSIBLE_INDUCTANCE_H",
    "ClosedFormCoefficients",
    "DhJoint",
    "MotorParameters",
    "RevoluteChain",
    "RigidLink",
    "RrrArm",
    "RrrClosedForm",
    "RrrParameters",
    "VoltageMotor",
    "closed_form_coefficients",
    "make_plant",
]

Array = NDArray[np.float64]
#: one component of a vector inside the recursion: a Python float (one configuration) or an array (a batch)
_C = Union[float, Array]
_V3 = tuple[_C, _C, _C]

#: seed 002's gravitational acceleration (eq. 3.3), m/s^2
SEED002_GRAVITY_M_S2 = 9.8

#: Plausible winding inductance (H) for the Table 4 motor when a current loop drives it.
#:
#: Table 4 sets ``La = 0``. A coreless motor with ``kt = 0.687 mN m/A`` and ``Ra = 3.9 ohm`` is a
#: 6-8 mm class winding (maxon's DCX 6 M 1.5 V winding has about 0.8 mN m/A and 2.6 ohm); such windings
#: have electrical time constants ``La / Ra`` of the order of 10 us. 0.04 mH gives ``La / Ra = 10.3 us``:
#: ten times shorter than the EPOS2's 100 us current-loop period, so the seed's ``La = 0`` remains a
#: good approximation of the torque, while the current loop still sees a first-order winding. At the
#: EPOS2's 50 kHz PWM such a low inductance gives a large current ripple; a real installation would add
#: a series choke, which a user can model by raising this value.
PLAUSIBLE_INDUCTANCE_H = 4.0e-5

_TWO_PI = 2.0 * math.pi


# ------------------------------------------------------------------------------------------------------
# A general serial chain of revolute joints (modified DH) with the recursive Newton-Euler algorithm
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DhJoint:
    """One row of a modified (Craig) Denavit-Hartenberg table.

    Parameters
    ----------
    a_m : float
        ``a_{i-1}``: distance from ``z_{i-1}`` to ``z_i`` along ``x_{i-1}`` (m).
    alpha_rad : float
        ``alpha_{i-1}``: angle from ``z_{i-1}`` to ``z_i`` about ``x_{i-1}`` (rad).
    d_m : float
        ``d_i``: distance from ``x_{i-1}`` to ``x_i`` along ``z_i`` (m).
    theta_offset_rad : float
        Constant added to the joint variable: ``theta_i = q_i + offset`` (rad).

    Notes
    -----
    Frame ``i`` relative to frame ``i-1`` (eq. 2.10-2.11)::

        R = Rot_x(alpha) Rot_z(theta),     p = [a, -sin(alpha) d, cos(alpha) d]
    """

    a_m: float
    alpha_rad: float
    d_m: float
    theta_offset_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class RigidLink:
    """Inertial data of one link, in the axes of its own DH frame.

    Parameters
    ----------
    mass_kg : float
        Mass ``m`` (kg), >= 0.
    com_m : tuple of 3 float
        Centre of mass ``c`` in the link frame (m).
    inertia_com_kg_m2 : tuple of 3 tuples of 3 float
        Inertia tensor about the centre of mass, axes parallel to the link frame (kg m^2), symmetric.
    """

    mass_kg: float
    com_m: tuple[float, float, float]
    inertia_com_kg_m2: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]

    def __post_init__(self) -> None:
        if not self.mass_kg >= 0.0:
            raise ValueError(f"RigidLink.mass_kg must be >= 0, got {self.mass_kg!r}")
        inertia = np.asarray(self.inertia_com_kg_m2, dtype=float)
        if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-15):
            raise ValueError("RigidLink.inertia_com_kg_m2 must be a symmetric 3 x 3 tensor")

    def origin_parameters(self) -> tuple[float, ...]:
        """``(m, hx, hy, hz, Ixx, Iyy, Izz, Ixy, Ixz, Iyz)`` about the frame origin.

        Returns
        -------
        tuple of 10 float
            Mass (kg), first moment ``h = m c`` (kg m) and the inertia tensor about the frame origin by the
            parallel-axis theorem, ``I_o = I_c + m (|c|^2 1 - c c^T)`` (kg m^2).
        """
        m = self.mass_kg
        c = np.asarray(self.com_m, dtype=float)
        i_o = np.asarray(self.inertia_com_kg_m2, dtype=float) + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
        h = m * c
        values = (m, *h.tolist(), i_o[0, 0], i_o[1, 1], i_o[2, 2], i_o[0, 1], i_o[0, 2], i_o[1, 2])
        return tuple(float(v) for v in values)


# The recursion works on components that are Python floats (one configuration) or arrays (a batch). Literal
# zeros stay Python floats and are skipped: Table 2 and the links' data are mostly zeros, and for the unit
# accelerations of M even the velocities are, so this halves the work in both cases.


def _is_zero(x: _C) -> bool:
    return x.__class__ is float and x == 0.0


def _mul(a: _C, b: _C) -> _C:
    if _is_zero(a) or _is_zero(b):
        return 0.0
    if a.__class__ is float and a == 1.0:
        return b
    return a * b


def _add(*terms: _C) -> _C:
    acc: _C = 0.0
    for t in terms:
        if not _is_zero(t):
            acc = t if _is_zero(acc) else acc + t
    return acc


def _sub(a: _C, b: _C) -> _C:
    if _is_zero(b):
        return a
    if _is_zero(a):
        return -b
    return a - b


def _vadd(*vectors: _V3) -> _V3:
    return (_add(*(v[0] for v in vectors)), _add(*(v[1] for v in vectors)), _add(*(v[2] for v in vectors)))


def _cross(a: _V3, b: _V3) -> _V3:
    return (
        _sub(_mul(a[1], b[2]), _mul(a[2], b[1])),
        _sub(_mul(a[2], b[0]), _mul(a[0], b[2])),
        _sub(_mul(a[0], b[1]), _mul(a[1], b[0])),
    )


def _rot_t(c: _C, s: _C, ca: float, sa: float, v: _V3) -> _V3:
    """``R^T v`` for ``R = Rot_x(alpha) Rot_z(theta)`` (a vector of frame i-1 expressed in frame i)."""
    w1 = _add(_mul(ca, v[1]), _mul(sa, v[2]))
    w2 = _sub(_mul(ca, v[2]), _mul(sa, v[1]))
    return (_add(_mul(c, v[0]), _mul(s, w1)), _sub(_mul(c, w1), _mul(s, v[0])), w2)


def _rot(c: _C, s: _C, ca: float, sa: float, v: _V3) -> _V3:
    """``R v`` for ``R = Rot_x(alpha) Rot_z(theta)`` (a vector of frame i expressed in frame i-1)."""
    u0 = _sub(_mul(c, v[0]), _mul(s, v[1]))
    u1 = _add(_mul(s, v[0]), _mul(c, v[1]))
    return (u0, _sub(_mul(ca, u1), _mul(sa, v[2])), _add(_mul(sa, u1), _mul(ca, v[2])))


def _inertia_times(i6: Sequence[_C], v: _V3) -> _V3:
    ixx, iyy, izz, ixy, ixz, iyz = i6
    return (
        _add(_mul(ixx, v[0]), _mul(ixy, v[1]), _mul(ixz, v[2])),
        _add(_mul(ixy, v[0]), _mul(iyy, v[1]), _mul(iyz, v[2])),
        _add(_mul(ixz, v[0]), _mul(iyz, v[1]), _mul(izz, v[2])),
    )


def _snap(x: float) -> float:
    # cos(pi/2) is 6e-17 in floating point; Table 2's right angles are exact.
    return 0.0 if abs(x) < 1e-15 else x


def _cholesky_solve(m: list[list[float]], b: list[float]) -> list[float]:
    """Solve ``m x = b`` for a small symmetric positive-definite ``m`` on Python floats (``m = L L^T``)."""
    n = len(b)
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        row_i = low[i]
        for j in range(i + 1):
            row_j = low[j]
            acc = m[i][j]
            for k in range(j):
                acc -= row_i[k] * row_j[k]
            if i == j:
                if not acc > 0.0:
                    raise np.linalg.LinAlgError("mass matrix is not positive definite")
                row_i[i] = math.sqrt(acc)
            else:
                row_i[j] = acc / row_j[j]
    y = [0.0] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= low[i][k] * y[k]
        y[i] = acc / low[i][i]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= low[k][i] * x[k]
        x[i] = acc / low[i][i]
    return x


class _Trace:
    """Records the recursion once as straight-line Python (a tiny tracer) and compiles it.

    The recursion is run on :class:`_Sym` placeholders; every arithmetic operation that survives the
    zero-skipping helpers appends one assignment. The compiled function evaluates the same operations, in
    the same order, on Python floats or on numpy arrays, without the interpretive overhead; the structural
    zeros of the DH table, of the link data and (for ``M``) of the unit accelerations are gone from it.
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.lines: list[str] = []
        self.names = list(names)
        self.inputs = {name: _Sym(name, self.lines) for name in self.names}

    def source(self, name: str, outputs: Sequence[_C]) -> str:
        """The traced function's text: ``def name(inputs): ...; return (outputs,)``."""
        body = "\n".join(self.lines) if self.lines else "    pass"
        ret = ", ".join(_Sym.text(o) for o in outputs)
        return f"def {name}({', '.join(self.names)}):\n{body}\n    return ({ret},)\n"

    def compile(self, name: str, outputs: Sequence[_C]) -> tuple[Any, str]:
        """The traced function, compiled, and its text (:meth:`source`)."""
        source = self.source(name, outputs)
        namespace: dict[str, Any] = {}
        exec(compile(source, f"<RevoluteChain.{name}>", "exec"), namespace)  # noqa: S102 - our own generated code
        return namespace[name], source


class _Sym:
    """A traced scalar: arithmetic on it appends ``tK = <expr>`` to its tape and returns ``tK``."""

    __slots__ = ("name", "tape")

    def __init__(self, name: str, tape: list[str]) -> None:
        self.name = name
        self.tape = tape

    @staticmethod
    def text(x: object) -> str:
        return x.name if isinstance(x, _Sym) else repr(float(x))  # type: ignore[arg-type]

    def _emit(self, expr: str) -> _Sym:
        name = f"t{len(self.tape)}"
        self.tape.append(f"    {name} = {expr}")
        return _Sym(name, self.tape)

    def __add__(self, other: object) -> _Sym:
        return self._emit(f"{self.name} + {_Sym.text(other)}")

    def __radd__(self, other: object) -> _Sym:
        return self._emit(f"{_Sym.text(other)} + {self.name}")

    def __sub__(self, other: object) -> _Sym:
        return self._emit(f"{self.name} - {_Sym.text(other)}")

    def __rsub__(self, other: object) -> _Sym:
        return self._emit(f"{_Sym.text(other)} - {self.name}")

    def __mul__(self, other: object) -> _Sym:
        return self._emit(f"{self.name} * {_Sym.text(other)}")

    def __rmul__(self, other: object) -> _Sym:
        return self._emit(f"{_Sym.text(other)} * {self.name}")

    def __neg__(self) -> _Sym:
        return self._emit(f"-{self.name}")


class RevoluteChain:
    """A serial chain of revolute joints described by modified DH rows, with recursive Newton-Euler dynamics.

    Parameters
    ----------
    joints : sequence of DhJoint
        One row per joint, base to tip.
    links : sequence of RigidLink
        Link ``i`` moves with joint ``i``; its data are in frame ``i``.
    tool : DhJoint
        The constant transform from the last joint frame to the tool point (its ``theta_offset_rad`` is
        the tool's fixed angle). A point mass (payload) can be attached there.
    gravity_m_s2 : float
        Magnitude of gravity, acting along ``-z0`` (m/s^2).

    Notes
    -----
    Recursive Newton-Euler (Craig, seed 002 eq. 2.12-2.20), every quantity of link ``i`` in frame ``i``,
    with the base accelerated upwards by ``g`` to account for gravity (eq. 3.3)::

        outward, i = 1..n:
            w_i   = R^T w_{i-1} + qd_i z
            wd_i  = R^T wd_{i-1} + (R^T w_{i-1}) x qd_i z + qdd_i z
            a_i   = R^T (a_{i-1} + wd_{i-1} x p_i + w_{i-1} x (w_{i-1} x p_i))     (origin of frame i)
            F_i   = m_i a_i + wd_i x h_i + w_i x (w_i x h_i)
            N_i   = I_i wd_i + w_i x (I_i w_i) + h_i x a_i                          (about origin i)
        inward, i = n..1:
            f_i   = F_i + R_{i+1} f_{i+1}
            n_i   = N_i + R_{i+1} n_{i+1} + p_{i+1} x (R_{i+1} f_{i+1})
            tau_i = n_i . z

    with ``h_i = m_i c_i`` the first moment and ``I_i`` the inertia about the frame origin
    (:meth:`RigidLink.origin_parameters`). Writing the link equations about the frame origin rather than
    the centre of mass makes them linear in ``(m, h, I)``, so a payload of any (batched) mass is simply
    added to the last link.

    Every method accepts a batch: ``q`` of shape ``(..., n)`` gives results of shape ``(..., n)``; a
    single configuration of shape ``(n,)`` is evaluated with Python floats. The recursion is written once
    (``_rnea_components``) and traced at construction into straight-line code (:class:`_Trace`) in which
    the structural zeros of the DH table and of the link data are folded away; the traced functions are
    what runs, on floats or arrays alike.
    """

    def __init__(
        self,
        joints: Sequence[DhJoint],
        links: Sequence[RigidLink],
        tool: DhJoint,
        gravity_m_s2: float = SEED002_GRAVITY_M_S2,
    ) -> None:
        if len(joints) == 0 or len(joints) != len(links):
            raise ValueError(f"RevoluteChain needs one link per joint, got {len(joints)} joints and {len(links)} links")
        if not math.isfinite(gravity_m_s2):
            raise ValueError(f"RevoluteChain.gravity_m_s2 must be finite, got {gravity_m_s2!r}")
        self.joints: tuple[DhJoint, ...] = tuple(joints)
        self.links: tuple[RigidLink, ...] = tuple(links)
        self.tool = tool
        self.gravity_m_s2 = float(gravity_m_s2)
        self.n = len(self.joints)
        rows = (*self.joints, tool)
        self._ca = tuple(_snap(math.cos(r.alpha_rad)) for r in rows)
        self._sa = tuple(_snap(math.sin(r.alpha_rad)) for r in rows)
        self._p: tuple[tuple[float, float, float], ...] = tuple(
            (r.a_m, -sa * r.d_m, ca * r.d_m) for r, ca, sa in zip(rows, self._ca, self._sa)
        )
        self._offsets = tuple(r.theta_offset_rad for r in self.joints)
        self._inertial = tuple(link.origin_parameters() for link in self.links)
        # Tool point in the last link frame (for the payload), and its point-mass inertia per kg.
        self._tool_p = self._p[-1]
        tp = np.asarray(self._tool_p)
        i_unit = float(tp @ tp) * np.eye(3) - np.outer(tp, tp)
        unit = (1.0, *tp.tolist(), i_unit[0, 0], i_unit[1, 1], i_unit[2, 2], i_unit[0, 1], i_unit[0, 2], i_unit[1, 2])
        self._payload_unit = tuple(float(v) for v in unit)
        self._generate()

    # -- the recursion on components ------------------------------------------------------------------

    def _link_parameters(self, payload_kg: _C) -> list[tuple[_C, ...]]:
        params: list[tuple[_C, ...]] = list(self._inertial)
        if not _is_zero(payload_kg):
            last = params[-1]
            params[-1] = tuple(_add(base, _mul(payload_kg, unit)) for base, unit in zip(last, self._payload_unit))
        return params

    def _rnea_components(
        self,
        cs: Sequence[tuple[_C, _C]],
        qd: Sequence[_C],
        qdd: Sequence[_C],
        gravity_scale: _C,
        payload_kg: _C,
    ) -> list[_C]:
        """The recursion of the class notes on components; ``cs[i] = (cos theta_i, sin theta_i)``."""
        n = self.n
        links = self._link_parameters(payload_kg)
        w: _V3 = (0.0, 0.0, 0.0)
        wd: _V3 = (0.0, 0.0, 0.0)
        a: _V3 = (0.0, 0.0, _mul(self.gravity_m_s2, gravity_scale))
        forces: list[_V3] = []
        moments: list[_V3] = []
        for i in range(n):
            c, s = cs[i]
            ca, sa, p = self._ca[i], self._sa[i], self._p[i]
            a = _rot_t(c, s, ca, sa, _vadd(a, _cross(wd, p), _cross(w, _cross(w, p))))
            wr = _rot_t(c, s, ca, sa, w)
            wdr = _rot_t(c, s, ca, sa, wd)
            qdi = qd[i]
            wd = (_add(wdr[0], _mul(wr[1], qdi)), _sub(wdr[1], _mul(wr[0], qdi)), _add(wdr[2], qdd[i]))
            w = (wr[0], wr[1], _add(wr[2], qdi))
            m = links[i][0]
            h: _V3 = (links[i][1], links[i][2], links[i][3])
            i6 = links[i][4:]
            forces.append(_vadd((_mul(m, a[0]), _mul(m, a[1]), _mul(m, a[2])), _cross(wd, h), _cross(w, _cross(w, h))))
            moments.append(_vadd(_inertia_times(i6, wd), _cross(w, _inertia_times(i6, w)), _cross(h, a)))
        tau: list[_C] = [0.0] * n
        f: _V3 = forces[n - 1]
        nn: _V3 = moments[n - 1]
        tau[n - 1] = nn[2]
        for i in range(n - 2, -1, -1):
            c, s = cs[i + 1]
            ca, sa, p = self._ca[i + 1], self._sa[i + 1], self._p[i + 1]
            fr = _rot(c, s, ca, sa, f)
            f = _vadd(forces[i], fr)
            nn = _vadd(moments[i], _rot(c, s, ca, sa, nn), _cross(p, fr))
            tau[i] = nn[2]
        return tau

    def _generate(self) -> None:
        """Trace the recursion once into two straight-line functions (see :class:`_Trace`).

        ``_rnea_code(c0, s0, ..., qd0, ..., qdd0, ..., gs, pl)`` returns the ``n`` torques;
        ``_mass_code(c0, s0, ..., pl)`` returns ``M`` column by column (``n`` passes with ``qd = 0``, no
        gravity and ``qdd = e_j``, whose zeros and ones fold away).
        """
        n = self.n
        trig = [f"{k}{i}" for i in range(n) for k in ("c", "s")]
        full = _Trace(trig + [f"qd{i}" for i in range(n)] + [f"qdd{i}" for i in range(n)] + ["gs", "pl"])
        x = full.inputs
        cs = [(x[f"c{i}"], x[f"s{i}"]) for i in range(n)]
        out = self._rnea_components(cs, [x[f"qd{i}"] for i in range(n)], [x[f"qdd{i}"] for i in range(n)], x["gs"], x["pl"])
        self._rnea_code, self._rnea_source = full.compile("rnea", out)
        mass = _Trace(trig + ["pl"])
        x = mass.inputs
        cs = [(x[f"c{i}"], x[f"s{i}"]) for i in range(n)]
        cols: list[_C] = []
        for j in range(n):
            unit = [1.0 if k == j else 0.0 for k in range(n)]
            cols.extend(self._rnea_components(cs, [0.0] * n, unit, 0.0, x["pl"]))
        self._mass_code, self._mass_source = mass.compile("mass", cols)
        pot = _Trace(trig + ["pl"])
        x = pot.inputs
        self._potential_code, _ = pot.compile("potential", [self._potential_components([(x[f"c{i}"], x[f"s{i}"]) for i in range(n)], x["pl"])])

    def _potential_components(self, cs: Sequence[tuple[_C, _C]], payload_kg: _C) -> _C:
        """``V = g (sum_i m_i z_Gi + m_payload z_tool)`` from the frame recursion on components."""
        rows: list[_V3] = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]  # rows of 0R_i
        o: _V3 = (0.0, 0.0, 0.0)
        height: _C = 0.0
        tool_c, tool_s = _snap(math.cos(self.tool.theta_offset_rad)), _snap(math.sin(self.tool.theta_offset_rad))
        for i in range(self.n + 1):
            c, s = cs[i] if i < self.n else (tool_c, tool_s)
            p = self._p[i]
            o = tuple(_add(o[r], _add(_mul(rows[r][0], p[0]), _mul(rows[r][1], p[1]), _mul(rows[r][2], p[2]))) for r in range(3))  # type: ignore[assignment]
            # each row of 0R_i times Rot_x(alpha) Rot_z(theta): row R = (R Rx) Rz
            ca, sa = self._ca[i], self._sa[i]
            new_rows = []
            for r in rows:
                rx = (r[0], _add(_mul(r[1], ca), _mul(r[2], sa)), _sub(_mul(r[2], ca), _mul(r[1], sa)))
                new_rows.append((_add(_mul(rx[0], c), _mul(rx[1], s)), _sub(_mul(rx[1], c), _mul(rx[0], s)), rx[2]))
            rows = new_rows
            if i < self.n:
                link = self.links[i]
                com_z = _add(o[2], _mul(rows[2][0], link.com_m[0]), _mul(rows[2][1], link.com_m[1]), _mul(rows[2][2], link.com_m[2]))
                height = _add(height, _mul(link.mass_kg, com_z))
            else:
                height = _add(height, _mul(payload_kg, o[2]))
        return _mul(self.gravity_m_s2, height)

    def _trig(self, q: Array) -> list[_C]:
        """``[cos theta_1, sin theta_1, ...]``: floats for one configuration, arrays for a batch."""
        if q.ndim == 1:
            thetas = [float(v) + off for v, off in zip(q.tolist(), self._offsets)]
            return [f(t) for t in thetas for f in (math.cos, math.sin)]
        out: list[_C] = []
        for i in range(self.n):
            theta = q[..., i] + self._offsets[i] if self._offsets[i] else q[..., i]
            out.extend((np.cos(theta), np.sin(theta)))
        return out

    def _check(self, name: str, x: Array) -> None:
        if x.ndim == 0 or x.shape[-1] != self.n:
            raise ValueError(f"{name} must have shape (..., {self.n}), got {x.shape}")

    @staticmethod
    def _scalar_or_array(x: ArrayLike) -> _C:
        arr = np.asarray(x, dtype=float)
        return float(arr) if arr.ndim == 0 else arr

    def _columns(self, x: Array) -> list[_C]:
        return x.tolist() if x.ndim == 1 else [x[..., i] for i in range(self.n)]

    # -- dynamics -------------------------------------------------------------------------------------

    def rnea(
        self,
        q: ArrayLike,
        qd: ArrayLike,
        qdd: ArrayLike,
        *,
        gravity: bool = True,
        payload_kg: ArrayLike = 0.0,
    ) -> Array:
        """Joint torques of the inverse dynamics, ``tau = M qdd + c + g`` (N m).

        Parameters
        ----------
        q, qd, qdd : array_like, shape (..., n)
            Joint angles (rad), velocities (rad/s), accelerations (rad/s^2); broadcast together.
        gravity : bool
            Include gravity.
        payload_kg : float or array_like, shape (...)
            Point mass at the tool point (kg), broadcast with the batch.

        Returns
        -------
        ndarray, shape (..., n)
            Torques (N m).
        """
        qa, qda, qdda = (np.asarray(v, dtype=float) for v in (q, qd, qdd))
        for name, v in (("q", qa), ("qd", qda), ("qdd", qdda)):
            self._check(name, v)
        pl = self._scalar_or_array(payload_kg)
        comps = self._rnea_code(*self._trig(qa), *self._columns(qda), *self._columns(qdda), 1.0 if gravity else 0.0, pl)
        if qa.ndim == qda.ndim == qdda.ndim == 1 and isinstance(pl, float):
            return np.array(comps, dtype=float)
        shape = np.broadcast_shapes(qa.shape, qda.shape, qdda.shape, np.shape(pl) + (self.n,))
        if len(shape) == 1:
            return np.array(comps, dtype=float)
        tau = np.empty(shape)
        for i, c in enumerate(comps):
            tau[..., i] = c
        return tau

    def mass_matrix(self, q: ArrayLike, *, payload_kg: ArrayLike = 0.0) -> Array:
        """``M(q)`` by unit accelerations: column ``j`` is ``RNEA(q, 0, e_j)`` without gravity.

        Parameters
        ----------
        q : array_like, shape (..., n)
            Joint angles (rad).
        payload_kg : float or array_like, shape (...)
            Point mass at the tool point (kg).

        Returns
        -------
        ndarray, shape (..., n, n)
            Mass matrix (kg m^2), symmetrised (the two halves agree to rounding).
        """
        qa = np.asarray(q, dtype=float)
        self._check("q", qa)
        pl = self._scalar_or_array(payload_kg)
        n = self.n
        comps = self._mass_code(*self._trig(qa), pl)  # comps[j n + i] = M[i, j]
        if qa.ndim == 1 and isinstance(pl, float):
            m = np.array(comps, dtype=float).reshape(n, n)
            return 0.5 * (m + m.T)
        batch = np.broadcast_shapes(qa.shape[:-1], np.shape(pl))
        if not batch:
            m = np.array(comps, dtype=float).reshape(n, n).T
        else:
            m = np.empty(batch + (n, n))
            for j in range(n):
                for i in range(n):
                    m[..., i, j] = comps[j * n + i]
        return 0.5 * (m + np.swapaxes(m, -1, -2))

    def mass_matrix_and_bias(self, q: ArrayLike, qd: ArrayLike, *, payload_kg: ArrayLike = 0.0) -> tuple[Array, Array]:
        """``M(q)`` and ``h(q, qd) = c + g`` (the recursion with ``qdd = 0``).

        Parameters
        ----------
        q, qd : array_like, shape (..., n)
            Joint angles (rad) and velocities (rad/s).
        payload_kg : float or array_like, shape (...)
            Point mass at the tool point (kg).

        Returns
        -------
        M : ndarray, shape (..., n, n)
            Mass matrix (kg m^2).
        h : ndarray, shape (..., n)
            Coriolis, centrifugal and gravity torques (N m).
        """
        qa = np.asarray(q, dtype=float)
        return self.mass_matrix(qa, payload_kg=payload_kg), self.rnea(qa, qd, np.zeros(self.n), payload_kg=payload_kg)

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike, *, payload_kg: ArrayLike = 0.0) -> Array:
        """``qdd = M^-1 (tau - c - g)`` (rad/s^2), batched like :meth:`mass_matrix_and_bias`.

        Notes
        -----
        One configuration is solved on Python floats by Cholesky factorisation of ``M`` (symmetric
        positive definite), which avoids numpy's per-call overhead in fixed-step integration.
        """
        qa, qda, ta = (np.asarray(v, dtype=float) for v in (q, qd, tau))
        if qa.ndim == qda.ndim == ta.ndim == 1 and np.ndim(payload_kg) == 0:
            for name, v in (("q", qa), ("qd", qda), ("tau", ta)):
                self._check(name, v)
            n, pl = self.n, float(payload_kg)
            trig = self._trig(qa)
            cols = self._mass_code(*trig, pl)
            h = self._rnea_code(*trig, *qda.tolist(), *([0.0] * n), 1.0, pl)
            m = [[0.5 * (cols[j * n + i] + cols[i * n + j]) for j in range(n)] for i in range(n)]
            rhs = [t - hi for t, hi in zip(ta.tolist(), h)]
            return np.array(_cholesky_solve(m, rhs))
        m, h = self.mass_matrix_and_bias(qa, qda, payload_kg=payload_kg)
        return np.linalg.solve(m, (ta - h)[..., None])[..., 0]

    # -- kinematics -----------------------------------------------------------------------------------

    def frames(self, q: ArrayLike) -> tuple[Array, Array]:
        """Orientations and origins of frames ``1..n`` and of the tool, in the base frame.

        Parameters
        ----------
        q : array_like, shape (..., n)
            Joint angles (rad).

        Returns
        -------
        R : ndarray, shape (..., n + 1, 3, 3)
            ``0R_i``, the columns are the frame axes in base coordinates.
        o : ndarray, shape (..., n + 1, 3)
            ``0p_i``, frame origins (m); the last one is the tool point.
        """
        qa = np.asarray(q, dtype=float)
        if qa.ndim == 0 or qa.shape[-1] != self.n:
            raise ValueError(f"q must have shape (..., {self.n}), got {qa.shape}")
        batch = qa.shape[:-1]
        r_acc = np.broadcast_to(np.eye(3), batch + (3, 3))
        o_acc = np.zeros(batch + (3,))
        rs, os_ = [], []
        thetas = [qa[..., i] + self._offsets[i] for i in range(self.n)] + [np.full(batch, self.tool.theta_offset_rad)]
        for i, theta in enumerate(thetas):
            c, s = np.cos(theta), np.sin(theta)
            ca, sa = self._ca[i], self._sa[i]
            zero, one = np.zeros_like(c), np.ones_like(c)
            r_local = np.stack(
                [
                    np.stack([c, -s, zero], axis=-1),
                    np.stack([s * ca, c * ca, -sa * one], axis=-1),
                    np.stack([s * sa, c * sa, ca * one], axis=-1),
                ],
                axis=-2,
            )
            o_acc = o_acc + np.einsum("...ij,j->...i", r_acc, np.asarray(self._p[i]))
            r_acc = r_acc @ r_local
            rs.append(r_acc)
            os_.append(o_acc)
        return np.stack(rs, axis=-3), np.stack(os_, axis=-2)

    def tool_position(self, q: ArrayLike) -> Array:
        """Tool point in the base frame (m), shape ``(..., 3)``."""
        return self.frames(q)[1][..., -1, :]

    def jacobian(self, q: ArrayLike) -> Array:
        """Linear-velocity Jacobian of the tool point, ``pd = J qd``, shape ``(..., 3, n)`` (m/rad).

        Notes
        -----
        Column ``i`` is ``z_i x (p - o_i)`` with ``z_i`` and ``o_i`` the axis and origin of joint ``i``
        in the base frame.
        """
        r, o = self.frames(q)
        z = r[..., : self.n, :, 2]
        lever = o[..., -1:, :] - o[..., : self.n, :]
        return np.swapaxes(np.cross(z, lever), -1, -2)

    def jacobian_dot(self, q: ArrayLike, qd: ArrayLike) -> Array:
        """``Jd = dJ/dt`` along ``qd``, so that ``pdd = J qdd + Jd qd``, shape ``(..., 3, n)`` (m/(rad s)).

        Notes
        -----
        With ``w_i = sum_{j<=i} z_j qd_j`` the angular velocity of frame ``i``, ``zd_i = w_i x z_i``,
        ``v_p = J qd`` and ``v_i = sum_{j<i} z_j x (o_i - o_j) qd_j`` the velocity of origin ``i``::

            Jd[:, i] = zd_i x (p - o_i) + z_i x (v_p - v_i)
        """
        qda = np.asarray(qd, dtype=float)
        r, o = self.frames(q)
        n = self.n
        z = r[..., :n, :, 2]
        p = o[..., -1, :]
        zq = z * qda[..., :, None]
        w = np.cumsum(zq, axis=-2)
        zd = np.cross(w, z)
        lever = p[..., None, :] - o[..., :n, :]
        v_p = np.sum(np.cross(zq, lever), axis=-2)
        v_o = np.zeros_like(o[..., :n, :])
        for i in range(1, n):
            v_o[..., i, :] = np.sum(np.cross(zq[..., :i, :], o[..., i : i + 1, :] - o[..., :i, :]), axis=-2)
        cols = np.cross(zd, lever) + np.cross(z, v_p[..., None, :] - v_o)
        return np.swapaxes(cols, -1, -2)

    def potential_energy(self, q: ArrayLike, *, payload_kg: ArrayLike = 0.0) -> Array:
        """Gravitational potential energy ``V = g sum_i m_i z_Gi`` (J), zero at base height, shape ``(...)``."""
        qa = np.asarray(q, dtype=float)
        self._check("q", qa)
        (v,) = self._potential_code(*self._trig(qa), self._scalar_or_array(payload_kg))
        return np.asarray(np.broadcast_to(v, np.broadcast_shapes(qa.shape[:-1], np.shape(payload_kg))), dtype=float)


# ------------------------------------------------------------------------------------------------------
# Seed 002's parameters (Tables 2-3)
# ------------------------------------------------------------------------------------------------------

LinkAxis = Literal["eq3.8", "along-link"]


@dataclass(frozen=True, slots=True)
class RrrParameters:
    """Geometry and inertial data of the RRR arm (seed 002 Tables 2-3, eq. 3.8).

    Parameters
    ----------
    lengths_m : tuple of 3 float
        ``l1, l2, l3`` (m): column height, upper arm, forearm.
    radii_m : tuple of 3 float
        Cylinder radii ``r1, r2, r3`` (m).
    masses_kg : tuple of 3 float
        ``m1, m2, m3`` (kg).
    gravity_m_s2 : float
        ``g`` (m/s^2); the seed uses 9.8.
    payload_kg : float
        Point mass at the tool point (kg); simulations 05-06 use 0.100.
    link_axis : {"eq3.8", "along-link"}
        Where the cylinders' symmetry axes lie. ``"eq3.8"`` takes eq. 3.8 literally: every link's tensor
        is ``diag(m (3 r^2 + l^2) / 12, m (3 r^2 + l^2) / 12, m r^2 / 2)`` in the axes of its frame, so the
        axis of links 2 and 3 is their joint axis ``z_i``. That is what the seed computed with (its
        ``b7 = 2.69e-4`` needs ``I3zz = m3 r3^2 / 2``). ``"along-link"`` is the physical alternative, the
        axes along ``x_2`` and ``x_3`` where links 2 and 3 actually lie.

    Notes
    -----
    Centres of mass at the middle of each link (the seed's ``iP_Gi = i-1P_i / 2``): link 1 at
    ``(0, 0, -l1/2)`` in frame 1 (the column below the shoulder, on the waist axis), link 2 at
    ``(l2/2, 0, 0)`` in frame 2 and link 3 at ``(l3/2, 0, 0)`` in frame 3. The payload sits on the tool
    point, ``(l3, 0, 0)`` in frame 3.
    """

    lengths_m: tuple[float, float, float] = (0.080, 0.050, 0.090)
    radii_m: tuple[float, float, float] = (0.025, 0.025, 0.025)
    masses_kg: tuple[float, float, float] = (0.115, 0.100, 0.115)
    gravity_m_s2: float = SEED002_GRAVITY_M_S2
    payload_kg: float = 0.0
    link_axis: LinkAxis = "eq3.8"

    def __post_init__(self) -> None:
        for name in ("lengths_m", "radii_m", "masses_kg"):
            values = getattr(self, name)
            if len(values) != 3 or not all(math.isfinite(v) and v > 0.0 for v in values):
                raise ValueError(f"RrrParameters.{name} must be three positive numbers, got {values!r}")
        if not (math.isfinite(self.payload_kg) and self.payload_kg >= 0.0):
            raise ValueError(f"RrrParameters.payload_kg must be >= 0, got {self.payload_kg!r}")
        if not math.isfinite(self.gravity_m_s2):
            raise ValueError(f"RrrParameters.gravity_m_s2 must be finite, got {self.gravity_m_s2!r}")
        if self.link_axis not in ("eq3.8", "along-link"):
            raise ValueError(f"RrrParameters.link_axis must be 'eq3.8' or 'along-link', got {self.link_axis!r}")

    @classmethod
    def table_3(cls, *, link_axis: LinkAxis = "eq3.8", payload_kg: float = 0.0) -> RrrParameters:
        """Table 3 as printed: m = (0.115, 0.100, 0.115) kg, r = 0.025 m, l = (0.080, 0.050, 0.090) m."""
        return cls(link_axis=link_axis, payload_kg=payload_kg)

    def with_payload(self, payload_kg: float) -> RrrParameters:
        """A copy with a point mass of ``payload_kg`` (kg) at the tool point."""
        return replace(self, payload_kg=payload_kg)

    def dh_table(self) -> tuple[tuple[DhJoint, DhJoint, DhJoint], DhJoint]:
        """Table 2: the three joint rows and the tool row."""
        l1, l2, l3 = self.lengths_m
        joints = (DhJoint(0.0, 0.0, l1), DhJoint(0.0, math.pi / 2.0, 0.0), DhJoint(l2, 0.0, 0.0))
        return joints, DhJoint(l3, 0.0, 0.0)

    def cylinder_inertia(self, i: int) -> tuple[float, float, float]:
        """Principal inertias ``(Ixx, Iyy, Izz)`` of link ``i`` (0-based) about its centre of mass (kg m^2)."""
        m, r, length = self.masses_kg[i], self.radii_m[i], self.lengths_m[i]
        transverse = m * (3.0 * r * r + length * length) / 12.0
        axial = m * r * r / 2.0
        if i == 0 or self.link_axis == "eq3.8":
            return (transverse, transverse, axial)
        return (axial, transverse, transverse)

    def links(self) -> tuple[RigidLink, RigidLink, RigidLink]:
        """The three links' inertial data in their DH frames."""
        l1, l2, l3 = self.lengths_m
        coms = ((0.0, 0.0, -l1 / 2.0), (l2 / 2.0, 0.0, 0.0), (l3 / 2.0, 0.0, 0.0))
        out = []
        for i in range(3):
            ixx, iyy, izz = self.cylinder_inertia(i)
            out.append(RigidLink(self.masses_kg[i], coms[i], ((ixx, 0.0, 0.0), (0.0, iyy, 0.0), (0.0, 0.0, izz))))
        return out[0], out[1], out[2]

    def chain(self) -> RevoluteChain:
        """The :class:`RevoluteChain` of these parameters (without the payload, which is passed per call)."""
        joints, tool = self.dh_table()
        return RevoluteChain(joints, self.links(), tool, self.gravity_m_s2)


# ------------------------------------------------------------------------------------------------------
# Kinematics shared by both models
# ------------------------------------------------------------------------------------------------------

Elbow = Literal["up", "down"]
Shoulder = Literal["front", "back"]


def _vector3(x: ArrayLike, name: str) -> Vector:
    v = np.asarray(x, dtype=float)
    if v.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {v.shape}")
    a, b, c = v.tolist()
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


class _RrrKinematics(Plant):
    """Kinematics of the RRR arm (Table 2) shared by the Newton-Euler model and the closed form."""

    n_joints = 3
    joint_names = ("waist", "shoulder", "elbow")

    #: below this distance (m) of the tool point from the waist axis, the waist angle is undefined
    AXIS_TOLERANCE_M = 1e-9
    #: |sin q3| below this: arm stretched or folded (elbow singularity)
    ELBOW_TOLERANCE = 1e-9

    def __init__(self, params: RrrParameters) -> None:
        self.params = params
        self.chain = params.chain()

    # -- kinematics -----------------------------------------------------------------------------------

    def forward_kinematics(self, q: Vector) -> Vector:
        """Tool point ``p = 0P_4`` in the base frame (eq. 4.5-4.6), m.

        Parameters
        ----------
        q : array_like, shape (3,)
            Joint angles (rad).

        Returns
        -------
        ndarray, shape (3,)
            ``[x, y, z]`` (m).
        """
        return self.chain.tool_position(_vector3(q, "q"))

    def inverse_kinematics(self, p: Vector, *, elbow: Elbow = "up", shoulder: Shoulder = "front") -> Vector:
        """Joint angles that put the tool point at ``p``.

        Parameters
        ----------
        p : array_like, shape (3,)
            Tool point in the base frame (m).
        elbow : {"up", "down"}
            ``"up"`` (default): ``q3 in [-pi, 0]``, the elbow above the shoulder-to-tool line when the
            arm faces the point; ``"down"``: ``q3 in [0, pi]``.
        shoulder : {"front", "back"}
            ``"front"`` (default): the waist faces the point, ``q1 = atan2(y, x)`` in ``(-pi, pi]``;
            ``"back"``: ``q1`` turned by ``pi`` (wrapped to ``(-pi, pi]``) and the arm reaches over
            the top.

        Returns
        -------
        ndarray, shape (3,)
            ``[q1, q2, q3]`` (rad), ``q2`` in ``(-pi, pi]``.

        Raises
        ------
        WorkspaceError
            ``p`` is farther from the shoulder than ``l2 + l3`` or nearer than ``|l2 - l3|``.
        SingularityError
            ``p`` lies on the waist axis (``q1`` undefined).

        Notes
        -----
        With ``r = +-sqrt(x^2 + y^2)`` (the sign by the shoulder branch) and ``h = z - l1``::

            cos q3 = (r^2 + h^2 - l2^2 - l3^2) / (2 l2 l3)
            q2     = atan2(h, r) - atan2(l3 sin q3, l2 + l3 cos q3)

        Points within 1e-12 m of the reach limits are clipped onto them (``q3 = 0`` or ``pi``).
        """
        pv = _vector3(p, "p")
        l1, l2, l3 = self.params.lengths_m
        rho = math.hypot(pv[0], pv[1])
        if rho < self.AXIS_TOLERANCE_M:
            raise SingularityError(
                f"tool point {pv.tolist()} is on the waist axis (distance {rho:.3g} m): the waist angle q1 is undefined"
            )
        h = pv[2] - l1
        reach = math.hypot(rho, h)
        outer, inner = l2 + l3, abs(l2 - l3)
        if reach > outer + 1e-12 or reach < inner - 1e-12:
            raise WorkspaceError(
                f"tool point {pv.tolist()} is {reach:.6g} m from the shoulder; the arm reaches {inner:.6g} to {outer:.6g} m"
            )
        if shoulder == "front":
            q1, r = math.atan2(pv[1], pv[0]), rho
        elif shoulder == "back":
            q1, r = math.atan2(-pv[1], -pv[0]), -rho
        else:
            raise ValueError(f"shoulder must be 'front' or 'back', got {shoulder!r}")
        cos3 = min(1.0, max(-1.0, (r * r + h * h - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)))
        if elbow == "up":
            q3 = -math.acos(cos3)
        elif elbow == "down":
            q3 = math.acos(cos3)
        else:
            raise ValueError(f"elbow must be 'up' or 'down', got {elbow!r}")
        q2 = math.atan2(h, r) - math.atan2(l3 * math.sin(q3), l2 + l3 * math.cos(q3))
        q2 = math.remainder(q2, _TWO_PI)
        return np.array([q1, q2, q3])

    def jacobian(self, q: Vector) -> Matrix:
        """``J(q)`` with ``pd = J qd``, shape ``(3, 3)`` (m/rad); see :meth:`RevoluteChain.jacobian`."""
        return self.chain.jacobian(_vector3(q, "q"))

    def jacobian_dot(self, q: Vector, qd: Vector) -> Matrix:
        """``Jd(q, qd)`` with ``pdd = J qdd + Jd qd``, shape ``(3, 3)``; see :meth:`RevoluteChain.jacobian_dot`."""
        return self.chain.jacobian_dot(_vector3(q, "q"), _vector3(qd, "qd"))

    def check_singularity(self, q: Vector) -> None:
        """Raise :class:`SingularityError` where ``J(q)`` loses rank.

        Notes
        -----
        ``det J = l2 l3 sin(q3) (l2 cos q2 + l3 cos(q2 + q3))`` (up to sign): singular with the arm
        stretched or folded (``sin q3 = 0``) or with the tool point on the waist axis.
        """
        qv = _vector3(q, "q")
        l1, l2, l3 = self.params.lengths_m
        rho = l2 * math.cos(qv[1]) + l3 * math.cos(qv[1] + qv[2])
        if abs(math.sin(qv[2])) < self.ELBOW_TOLERANCE:
            raise SingularityError(f"elbow singularity at q = {qv.tolist()}: the arm is stretched or folded (sin q3 = 0)")
        if abs(rho) < self.AXIS_TOLERANCE_M:
            raise SingularityError(f"shoulder singularity at q = {qv.tolist()}: the tool point is on the waist axis")

    def joint_velocities(self, q: Vector, pd: Vector) -> Vector:
        """``qd = J(q)^-1 pd`` (rad/s) for a tool-point velocity ``pd`` (m/s); raises at singularities."""
        self.check_singularity(q)
        return np.linalg.solve(self.jacobian(q), _vector3(pd, "pd"))


# ------------------------------------------------------------------------------------------------------
# The plant: Tables 2-3 through the general recursive Newton-Euler algorithm
# ------------------------------------------------------------------------------------------------------


class RrrArm(_RrrKinematics):
    """Seed 002's RRR arm built from Tables 2-3 with the recursive Newton-Euler algorithm.

    Parameters
    ----------
    params : RrrParameters
        Geometry, inertia, gravity and payload; Table 3 by default.

    Notes
    -----
    ``M(q) qdd + c(q, qd) + g(q) = tau + J^T f_ext`` (eq. 2.21 without friction, eq. 3.10):

    - ``M``: column ``j`` is the RNEA torque for ``qdd = e_j``, ``qd = 0``, no gravity;
    - ``c``: RNEA torque for ``qdd = 0`` without gravity;
    - ``g``: RNEA torque at rest.

    The batched methods (:meth:`mass_matrix_and_bias`, :meth:`inverse_dynamics_batch`) take arrays of
    configurations and per-configuration payloads for vectorised simulations.
    """

    def __init__(self, params: RrrParameters | None = None) -> None:
        super().__init__(RrrParameters.table_3() if params is None else params)

    def __repr__(self) -> str:
        return f"RrrArm({self.params!r})"

    def mass_matrix(self, q: Vector) -> Matrix:
        """``M(q)`` (kg m^2), shape ``(3, 3)``, symmetric positive definite."""
        return self.chain.mass_matrix(_vector3(q, "q"), payload_kg=self.params.payload_kg)

    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """``c(q, qd) = C(q, qd) qd`` (N m): the recursion with ``qdd = 0`` and no gravity."""
        return self.chain.rnea(_vector3(q, "q"), _vector3(qd, "qd"), np.zeros(3), gravity=False, payload_kg=self.params.payload_kg)

    def gravity(self, q: Vector) -> Vector:
        """``g(q)`` (N m): the recursion at rest."""
        zero = np.zeros(3)
        return self.chain.rnea(_vector3(q, "q"), zero, zero, payload_kg=self.params.payload_kg)

    def potential_energy(self, q: Vector) -> float:
        """``V = g sum m_i z_Gi`` (J), zero at the base plane."""
        return float(self.chain.potential_energy(_vector3(q, "q"), payload_kg=self.params.payload_kg))

    def forward_dynamics(self, q: Vector, qd: Vector, tau: Vector, f_ext: Vector | None = None) -> Vector:
        """``qdd = M^-1 (tau + J^T f_ext - c - g)`` (rad/s^2); see :meth:`RevoluteChain.forward_dynamics`."""
        qv = _vector3(q, "q")
        tau_total = _vector3(tau, "tau")
        if f_ext is not None:
            tau_total = tau_total + self.jacobian(qv).T @ _vector3(f_ext, "f_ext")
        return self.chain.forward_dynamics(qv, _vector3(qd, "qd"), tau_total, payload_kg=self.params.payload_kg)

    def inverse_dynamics(self, q: Vector, qd: Vector, qdd: Vector, f_ext: Vector | None = None) -> Vector:
        """``tau = RNEA(q, qd, qdd) - J^T f_ext`` (N m), one recursion."""
        qv = _vector3(q, "q")
        tau = self.chain.rnea(qv, _vector3(qd, "qd"), _vector3(qdd, "qdd"), payload_kg=self.params.payload_kg)
        if f_ext is not None:
            tau = tau - self.jacobian(qv).T @ _vector3(f_ext, "f_ext")
        return tau

    def mass_and_bias_floats(self, q: Sequence[float], qd: Sequence[float]) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
        """``M(q)`` and ``c(q, qd) + g(q)`` on Python floats (:meth:`Plant.mass_and_bias_floats`), no validation.

        The traced recursions of :class:`RevoluteChain` on floats, as its single-configuration
        ``forward_dynamics`` evaluates them (``M`` symmetrised the same way).
        """
        chain = self.chain
        n, pl = chain.n, float(self.params.payload_kg)
        trig = []
        for v, off in zip(q, chain._offsets):
            theta = v + off
            trig.append(math.cos(theta))
            trig.append(math.sin(theta))
        cols = chain._mass_code(*trig, pl)  # cols[j n + i] = M[i, j]
        h = chain._rnea_code(*trig, *qd, *([0.0] * n), 1.0, pl)
        mass = tuple(tuple(0.5 * (cols[j * n + i] + cols[i * n + j]) for j in range(n)) for i in range(n))
        return mass, tuple(h)

    def mass_and_bias_kernel(self) -> tuple[Any, tuple[float, ...]] | None:
        """``M`` and ``c + g`` in one compiled call for a host's model (:class:`hil.cosim.CoupledPlant`): ``(fn, params)``.

        ``fn(params, q0, q1, q2, qd0, qd1, qd2)`` is the ``terms`` of the module that
        :func:`plant.rrr_kernels.midpoint_kernel` generates from the chain's traced recursion (what its step
        calls): ``(OK, upper triangle of M, c + g)``, with the bits of :meth:`mass_and_bias_floats` and of
        :meth:`mass_matrix_and_bias` at a finite state; ``params`` are :meth:`coupled_midpoint_kernel`'s. ``None``
        where that is ``None``, or for a subclass that overrides :meth:`mass_matrix_and_bias`.
        """
        if type(self).mass_matrix_and_bias is not RrrArm.mass_matrix_and_bias:
            return None
        offered = self.coupled_midpoint_kernel()
        if offered is None:
            return None
        step, params = offered
        module = sys.modules.get(getattr(step, "__module__", ""))
        terms = getattr(module, "terms", None)
        return (terms, params) if callable(terms) else None

    def coupled_midpoint_kernel(self) -> tuple[Any, tuple[float, ...]] | None:
        """The compiled plant step of :class:`hil.cosim.CoSimulation` for this arm: ``(step, params)``.

        ``step`` is built by :func:`plant.rrr_kernels.midpoint_kernel` from the chain's traced recursion (the
        code :meth:`mass_and_bias_floats` runs), called as ``step(params, coupling_params, x, u, dt)``;
        ``params`` are the joint offsets and the payload. ``None`` for a subclass that overrides
        :meth:`mass_and_bias_floats`, or when the generated module cannot be written (the float path then
        runs): see docs/cosim.md, "Compiled plant step".
        """
        if type(self).mass_and_bias_floats is not RrrArm.mass_and_bias_floats or self.chain.n != 3:
            return None
        from plant.rrr_kernels import midpoint_kernel

        step = midpoint_kernel(self.chain._mass_source, self.chain._rnea_source)
        if step is None:
            return None
        return step, (*(float(v) for v in self.chain._offsets), float(self.params.payload_kg))

    # -- batched ------------------------------------------------------------------------------------

    def mass_matrix_and_bias(self, q: ArrayLike, qd: ArrayLike, *, payload_kg: ArrayLike | None = None) -> tuple[Array, Array]:
        """Batched ``M(q)`` and ``h = c + g``: ``q, qd`` of shape ``(..., 3)``; payload (kg) per configuration.

        ``payload_kg=None`` uses the parameters' payload.
        """
        pl = self.params.payload_kg if payload_kg is None else payload_kg
        return self.chain.mass_matrix_and_bias(q, qd, payload_kg=pl)

    def mass_matrix_batch(self, q: ArrayLike, *, payload_kg: ArrayLike | None = None) -> Array:
        """Batched ``M(q)`` (kg m^2), shape ``(..., 3, 3)``."""
        pl = self.params.payload_kg if payload_kg is None else payload_kg
        return self.chain.mass_matrix(q, payload_kg=pl)

    def inverse_dynamics_batch(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, *, payload_kg: ArrayLike | None = None) -> Array:
        """Batched ``tau = M qdd + c + g`` (N m), shape ``(..., 3)``."""
        pl = self.params.payload_kg if payload_kg is None else payload_kg
        return self.chain.rnea(q, qd, qdd, payload_kg=pl)


def make_plant(**overrides: Any) -> RrrArm:
    """Registry factory: :class:`RrrArm` of Table 3 with :class:`RrrParameters` fields overridden."""
    return RrrArm(replace(RrrParameters.table_3(), **overrides))


# ------------------------------------------------------------------------------------------------------
# The seed's printed closed form (eq. 3.10), for comparison only
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ClosedFormCoefficients:
    """Coefficients of the closed form of eq. 3.10 (kg m^2 for ``b1..b8``, kg m for ``b9`` and ``bg``).

    Parameters
    ----------
    b1, b2, b3, b4, b5, b6, b7, b8, b9 : float
        As in eq. 3.10.
    bg : float
        Coefficient of ``g cos(q2 + q3)`` in ``G2`` and ``G3``. The seed prints ``b6`` there, so
        :meth:`printed` sets ``bg = b6 = 5.18e-4``; Tables 2-3 give ``m3 l3 / 2 = 5.175e-3``.
    """

    b1: float
    b2: float
    b3: float
    b4: float
    b5: float
    b6: float
    b7: float
    b8: float
    b9: float
    bg: float

    @classmethod
    def printed(cls) -> ClosedFormCoefficients:
        """The values printed under eq. 3.10, with ``G`` using ``b6`` as printed."""
        return cls(
            b1=4.64e-4, b2=2.59e-4, b3=1.80e-4, b4=1.16e-4, b5=6.59e-4,
            b6=5.18e-4, b7=2.69e-4, b8=3.59e-4, b9=8.62e-3, bg=5.18e-4,
        )  # fmt: skip

    def as_dict(self) -> dict[str, float]:
        """``{"b1": ..., ..., "bg": ...}``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def closed_form_coefficients(params: RrrParameters, *, m2_translational_kg: float | None = None) -> ClosedFormCoefficients:
    """The coefficients of eq. 3.10 that follow from the parameters (no payload).

    Parameters
    ----------
    params : RrrParameters
        Link data (Table 3 by default); the payload is ignored.
    m2_translational_kg : float, optional
        Use this mass for link 2 in the translational terms only (its rotational inertia keeps
        ``params.masses_kg[1]``). ``0.115`` reproduces the printed ``b1, b3, b5, b8, b9``: the errata's
        reconstruction of how the printed numbers arose.

    Returns
    -------
    ClosedFormCoefficients
        With ``b8 = 2 b3`` and ``bg = m3 l3 / 2``, the values for which the closed form's ``M``, ``G`` and
        (with the corrected ``Phi``) ``c`` equal the Newton-Euler model's.

    Notes
    -----
    From the kinetic energy of the three links, with ``I_k,xx`` etc. the principal inertias of link ``k``
    about its centre of mass (axes of frame ``k``) and ``m2t`` the translational mass of link 2::

        b1 = I1zz + (I2xx + I2yy)/2 + (I3xx + I3yy)/2 + m2t l2^2/8 + m3 l2^2/2 + m3 l3^2/8
        b2 = m3 l2 l3 / 2                   b3 = (I2yy - I2xx)/2 + m2t l2^2/8 + m3 l2^2/2
        b4 = (I3yy - I3xx)/2 + m3 l3^2/8    b5 = I2zz + I3zz + m2t l2^2/4 + m3 l2^2 + m3 l3^2/4
        b6 = m3 l2 l3                       b7 = I3zz + m3 l3^2/4
        b8 = 2 b3                           b9 = m2t l2/2 + m3 l2           bg = m3 l3/2
    """
    _, l2, l3 = params.lengths_m
    _, m2, m3 = params.masses_kg
    m2t = m2 if m2_translational_kg is None else m2_translational_kg
    i1 = params.cylinder_inertia(0)
    i2 = params.cylinder_inertia(1)
    i3 = params.cylinder_inertia(2)
    b3 = (i2[1] - i2[0]) / 2.0 + m2t * l2**2 / 8.0 + m3 * l2**2 / 2.0
    return ClosedFormCoefficients(
        b1=i1[2] + (i2[0] + i2[1]) / 2.0 + (i3[0] + i3[1]) / 2.0 + m2t * l2**2 / 8.0 + m3 * l2**2 / 2.0 + m3 * l3**2 / 8.0,
        b2=m3 * l2 * l3 / 2.0,
        b3=b3,
        b4=(i3[1] - i3[0]) / 2.0 + m3 * l3**2 / 8.0,
        b5=i2[2] + i3[2] + m2t * l2**2 / 4.0 + m3 * l2**2 + m3 * l3**2 / 4.0,
        b6=m3 * l2 * l3,
        b7=i3[2] + m3 * l3**2 / 4.0,
        b8=2.0 * b3,
        b9=m2t * l2 / 2.0 + m3 * l2,
        bg=m3 * l3 / 2.0,
    )


PhiForm = Literal["printed", "consistent"]


class RrrClosedForm(_RrrKinematics):
    """The closed form of seed 002's eq. 3.10 (``b1..b9``), for comparison with :class:`RrrArm` only.

    Parameters
    ----------
    coefficients : ClosedFormCoefficients
        :meth:`ClosedFormCoefficients.printed` by default.
    params : RrrParameters
        Lengths (kinematics), ``g`` and payload; the masses and radii are not used (the coefficients
        stand for them). Table 3 by default.
    phi : {"printed", "consistent"}
        ``"printed"``: ``Phi`` exactly as eq. 3.10 prints it. ``"consistent"``: with ``Phi12`` and
        ``Phi13`` carrying ``2 b4`` and ``Phi31`` carrying ``b2 / 2`` where the print has ``b4``, ``b4``
        and ``b8``, which is what ``M`` implies.

    Notes
    -----
    As printed (``s(.)``, ``c(.)`` for sine and cosine)::

        M11 = b1 + b2 (c(2q2+q3) + c(q3)) + b3 c(2q2) + b4 c(2q2+2q3)
        M22 = b5 + b6 c(q3)      M23 = M32 = b7 + b2 c(q3)      M33 = b7      M12 = M13 = 0
        Phi11 = -b8 s(2q2) qd2 - b2 s(q3) qd3
        Phi12 = -(b6 s(2q2+q3) + b4 s(2q2+2q3)) qd1          (consistent: 2 b4)
        Phi13 = -(b2 s(2q2+q3) + b4 s(2q2+2q3)) qd1          (consistent: 2 b4)
        Phi21 = (b2 s(2q2+q3) + b4 s(2q2+2q3) + b3 s(2q2)) qd1
        Phi22 = -b6 s(q3) qd3    Phi23 = -b2 s(q3) qd3
        Phi31 = (b8 s(2q2+q3) + b4 s(2q2+2q3) + b8 s(q3)) qd1   (consistent: b2/2 for both b8)
        Phi32 = b2 s(q3) qd2     Phi33 = 0
        G1 = 0     G2 = (bg c(q2+q3) + b9 c(q2)) g     G3 = bg c(q2+q3) g     (printed: bg = b6)

    ``c = Phi qd``. The printed ``Phi`` is not the one ``M`` implies, so the closed form is not
    energy-conserving: ``qd^T (Md / 2 qd - c)`` is not zero. A payload is added exactly, as a point mass
    at the tool point through the recursive Newton-Euler algorithm of massless links (the seed does not
    say how it extended eq. 3.10 to the load of simulations 05-06).
    """

    def __init__(
        self,
        coefficients: ClosedFormCoefficients | None = None,
        params: RrrParameters | None = None,
        *,
        phi: PhiForm = "printed",
    ) -> None:
        super().__init__(RrrParameters.table_3() if params is None else params)
        if phi not in ("printed", "consistent"):
            raise ValueError(f"phi must be 'printed' or 'consistent', got {phi!r}")
        self.coefficients = ClosedFormCoefficients.printed() if coefficients is None else coefficients
        self.phi: PhiForm = phi
        joints, tool = self.params.dh_table()
        massless = RigidLink(0.0, (0.0, 0.0, 0.0), ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        self._payload_chain = RevoluteChain(joints, (massless, massless, massless), tool, self.params.gravity_m_s2)

    def __repr__(self) -> str:
        return f"RrrClosedForm({self.coefficients!r}, {self.params!r}, phi={self.phi!r})"

    # -- the closed form, batched over leading axes ---------------------------------------------------

    def _mass(self, q: Array) -> Array:
        b = self.coefficients
        q2, q3 = q[..., 1], q[..., 2]
        m = np.zeros(q.shape[:-1] + (3, 3))
        m[..., 0, 0] = b.b1 + b.b2 * (np.cos(2 * q2 + q3) + np.cos(q3)) + b.b3 * np.cos(2 * q2) + b.b4 * np.cos(2 * q2 + 2 * q3)
        m[..., 1, 1] = b.b5 + b.b6 * np.cos(q3)
        m[..., 1, 2] = m[..., 2, 1] = b.b7 + b.b2 * np.cos(q3)
        m[..., 2, 2] = b.b7
        return m

    def _coriolis(self, q: Array, qd: Array) -> Array:
        b = self.coefficients
        q2, q3 = q[..., 1], q[..., 2]
        d1, d2, d3 = qd[..., 0], qd[..., 1], qd[..., 2]
        s2q2, s3 = np.sin(2 * q2), np.sin(q3)
        s2q2q3, s22 = np.sin(2 * q2 + q3), np.sin(2 * q2 + 2 * q3)
        k4 = b.b4 if self.phi == "printed" else 2.0 * b.b4
        k31 = b.b8 if self.phi == "printed" else 0.5 * b.b2
        phi11 = -b.b8 * s2q2 * d2 - b.b2 * s3 * d3
        phi12 = -(b.b6 * s2q2q3 + k4 * s22) * d1
        phi13 = -(b.b2 * s2q2q3 + k4 * s22) * d1
        phi21 = (b.b2 * s2q2q3 + b.b4 * s22 + b.b3 * s2q2) * d1
        phi22 = -b.b6 * s3 * d3
        phi23 = -b.b2 * s3 * d3
        phi31 = (k31 * s2q2q3 + b.b4 * s22 + k31 * s3) * d1
        phi32 = b.b2 * s3 * d2
        return np.stack(
            [phi11 * d1 + phi12 * d2 + phi13 * d3, phi21 * d1 + phi22 * d2 + phi23 * d3, phi31 * d1 + phi32 * d2],
            axis=-1,
        )

    def _gravity(self, q: Array) -> Array:
        b, g = self.coefficients, self.params.gravity_m_s2
        q2, q3 = q[..., 1], q[..., 2]
        g3 = b.bg * np.cos(q2 + q3) * g
        return np.stack([np.zeros_like(g3), g3 + b.b9 * np.cos(q2) * g, g3], axis=-1)

    def _has_payload(self, payload_kg: ArrayLike) -> bool:
        return bool(np.any(np.asarray(payload_kg) != 0.0))

    # -- Plant interface --------------------------------------------------------------------------------

    def mass_matrix(self, q: Vector) -> Matrix:
        """``M(q)`` of eq. 3.10 (kg m^2), plus the payload's point-mass contribution."""
        qv = _vector3(q, "q")
        m = self._mass(qv)
        if self.params.payload_kg:
            m = m + self._payload_chain.mass_matrix(qv, payload_kg=self.params.payload_kg)
        return m

    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """``Phi(q, qd) qd`` of eq. 3.10 (N m), plus the payload's."""
        qv, qdv = _vector3(q, "q"), _vector3(qd, "qd")
        c = self._coriolis(qv, qdv)
        if self.params.payload_kg:
            c = c + self._payload_chain.rnea(qv, qdv, np.zeros(3), gravity=False, payload_kg=self.params.payload_kg)
        return c

    def gravity(self, q: Vector) -> Vector:
        """``G(q)`` of eq. 3.10 (N m), plus the payload's."""
        qv = _vector3(q, "q")
        g = self._gravity(qv)
        if self.params.payload_kg:
            zero = np.zeros(3)
            g = g + self._payload_chain.rnea(qv, zero, zero, payload_kg=self.params.payload_kg)
        return g

    def potential_energy(self, q: Vector) -> float:
        """``V = g (bg sin(q2 + q3) + b9 sin q2)`` (J) plus the payload's; ``G = dV/dq`` holds exactly."""
        qv = _vector3(q, "q")
        b, g = self.coefficients, self.params.gravity_m_s2
        v = g * (b.bg * math.sin(qv[1] + qv[2]) + b.b9 * math.sin(qv[1]))
        if self.params.payload_kg:
            v += float(self._payload_chain.potential_energy(qv, payload_kg=self.params.payload_kg))
        return v

    # -- batched --------------------------------------------------------------------------------------

    def mass_matrix_and_bias(self, q: ArrayLike, qd: ArrayLike, *, payload_kg: ArrayLike | None = None) -> tuple[Array, Array]:
        """Batched ``M(q)`` and ``h = Phi qd + G`` (payload per configuration, kg; ``None``: the parameters')."""
        qa, qda = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        m = self._mass(qa)
        h = self._coriolis(qa, qda) + self._gravity(qa)
        pl = self.params.payload_kg if payload_kg is None else payload_kg
        if self._has_payload(pl):
            mp, hp = self._payload_chain.mass_matrix_and_bias(qa, qda, payload_kg=pl)
            m, h = m + mp, h + hp
        return m, h

    def mass_matrix_batch(self, q: ArrayLike, *, payload_kg: ArrayLike | None = None) -> Array:
        """Batched ``M(q)`` (kg m^2) of eq. 3.10 plus the payload's, shape ``(..., 3, 3)``."""
        qa = np.asarray(q, dtype=float)
        m = self._mass(qa)
        pl = self.params.payload_kg if payload_kg is None else payload_kg
        if self._has_payload(pl):
            m = m + self._payload_chain.mass_matrix(qa, payload_kg=pl)
        return m

    def inverse_dynamics_batch(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, *, payload_kg: ArrayLike | None = None) -> Array:
        """Batched ``tau = M qdd + Phi qd + G`` (N m)."""
        qa, qda, qdda = (np.asarray(x, dtype=float) for x in (q, qd, qdd))
        tau = np.einsum("...ij,...j->...i", self._mass(qa), qdda) + self._coriolis(qa, qda) + self._gravity(qa)
        pl = self.params.payload_kg if payload_kg is None else payload_kg
        if self._has_payload(pl):
            tau = tau + self._payload_chain.rnea(qa, qda, qdda, payload_kg=pl)
        return tau


# ------------------------------------------------------------------------------------------------------
# The voltage-driven DC motor with gearhead (Table 4)
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MotorParameters:
    """DC motor and gearhead of one joint (seed 002 Table 4; the same for all three joints).

    Parameters
    ----------
    resistance_ohm : float
        Armature resistance ``Ra`` (ohm).
    inductance_h : float
        Armature inductance ``La`` (H); Table 4 has 0, see :data:`PLAUSIBLE_INDUCTANCE_H`.
    back_emf_v_s_rad : float
        ``kb`` (V s/rad).
    torque_constant_nm_a : float
        ``kt`` (N m/A).
    gear_ratio : float
        ``kgb``, motor turns per joint turn (ideal gear, eq. 2.26).
    """

    resistance_ohm: float = 3.9
    inductance_h: float = 0.0
    back_emf_v_s_rad: float = 6.87e-4
    torque_constant_nm_a: float = 6.87e-4
    gear_ratio: float = 96.0

    def __post_init__(self) -> None:
        for name in ("resistance_ohm", "back_emf_v_s_rad", "torque_constant_nm_a", "gear_ratio"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"MotorParameters.{name} must be > 0, got {value!r}")
        if not (math.isfinite(self.inductance_h) and self.inductance_h >= 0.0):
            raise ValueError(f"MotorParameters.inductance_h must be >= 0, got {self.inductance_h!r}")

    @classmethod
    def table_4(cls) -> MotorParameters:
        """Table 4: ``Ra = 3.9 ohm``, ``La = 0``, ``kb = kt = 6.87e-4``, ``kgb = 96``."""
        return cls()

    @classmethod
    def for_current_loop(cls) -> MotorParameters:
        """Table 4 with the plausible winding inductance :data:`PLAUSIBLE_INDUCTANCE_H` (for an EPOS2)."""
        return cls(inductance_h=PLAUSIBLE_INDUCTANCE_H)


class VoltageMotor:
    """Joint torque of a voltage-driven DC motor through its gearhead (eq. 2.22-2.29, 3.11-3.12, 3.16).

    Parameters
    ----------
    params : MotorParameters
        Table 4 by default.
    rounded : bool
        Use the rounded coefficients of eq. 3.12 (``1.69e-2`` and ``1.12e-3``) instead of computing them
        from Table 4 (``1.6911e-2`` and ``1.1153e-3``).

    Notes
    -----
    With ``La = 0`` the winding is quasi-static and, per joint (eq. 2.28-2.29)::

        tau = (kt / Ra) (kgb v - kgb^2 kb qd) = a v - b qd,   a = kgb kt / Ra,  b = kgb^2 kt kb / Ra

    Its exact left inverse (eq. 3.16), given the velocity ``qd_hat`` the inverse system believes in::

        v = Ra / (kgb kt) tau_u + kb kgb qd_hat

    With an inductance the current is a state: ``La di/dt = v - Ra i - kb kgb qd`` and
    ``tau = kgb kt i``.

    Examples
    --------
    >>> motor = VoltageMotor()
    >>> round(motor.torque_per_volt_nm_v, 6), round(motor.damping_nm_s_rad, 7)
    (0.016911, 0.0011153)
    """

    def __init__(self, params: MotorParameters | None = None, *, rounded: bool = False) -> None:
        self.params = MotorParameters.table_4() if params is None else params
        self.rounded = rounded
        p = self.params
        exact_a = p.gear_ratio * p.torque_constant_nm_a / p.resistance_ohm
        exact_b = p.gear_ratio**2 * p.torque_constant_nm_a * p.back_emf_v_s_rad / p.resistance_ohm
        self._a = 1.69e-2 if rounded else exact_a
        self._b = 1.12e-3 if rounded else exact_b

    @property
    def torque_per_volt_nm_v(self) -> float:
        """``a = kgb kt / Ra`` (N m/V); 1.69e-2 in eq. 3.12."""
        return self._a

    @property
    def damping_nm_s_rad(self) -> float:
        """``b = kgb^2 kt kb / Ra`` (N m s/rad), the back-EMF damping seen at the joint; 1.12e-3 in eq. 3.12."""
        return self._b

    @property
    def electrical_time_constant_s(self) -> float:
        """``La / Ra`` (s)."""
        return self.params.inductance_h / self.params.resistance_ohm

    def transmission(self, name: str = "joint") -> GearTransmission:
        """The ideal gearhead (``kgb``, efficiency 1) as a :class:`plant.transmission.GearTransmission`."""
        return GearTransmission(ratio=self.params.gear_ratio, efficiency=1.0, name=name)

    def joint_torque(self, voltage_v: ArrayLike, joint_speed_rad_s: ArrayLike) -> Array:
        """``tau = a v - b qd`` (N m), eq. 3.11-3.12, elementwise."""
        return self._a * np.asarray(voltage_v, dtype=float) - self._b * np.asarray(joint_speed_rad_s, dtype=float)

    def voltage_for_torque(self, torque_nm: ArrayLike, joint_speed_rad_s: ArrayLike) -> Array:
        """``v = Ra / (kgb kt) tau + kb kgb qd`` (V), eq. 3.16 with Table 4's values, elementwise."""
        p = self.params
        return p.resistance_ohm / (p.gear_ratio * p.torque_constant_nm_a) * np.asarray(torque_nm, dtype=float) + (
            p.back_emf_v_s_rad * p.gear_ratio * np.asarray(joint_speed_rad_s, dtype=float)
        )

    def current(self, voltage_v: ArrayLike, joint_speed_rad_s: ArrayLike) -> Array:
        """Quasi-static armature current ``i = (v - kb kgb qd) / Ra`` (A), ``La = 0``."""
        p = self.params
        return (np.asarray(voltage_v, dtype=float) - p.back_emf_v_s_rad * p.gear_ratio * np.asarray(joint_speed_rad_s, dtype=float)) / p.resistance_ohm

    def current_derivative(self, current_a: ArrayLike, voltage_v: ArrayLike, joint_speed_rad_s: ArrayLike) -> Array:
        """``di/dt = (v - Ra i - kb kgb qd) / La`` (A/s), eq. 2.22; needs ``La > 0``."""
        p = self.params
        if p.inductance_h <= 0.0:
            raise ValueError("current_derivative needs MotorParameters.inductance_h > 0 (Table 4 has La = 0)")
        emf = p.back_emf_v_s_rad * p.gear_ratio * np.asarray(joint_speed_rad_s, dtype=float)
        return (np.asarray(voltage_v, dtype=float) - p.resistance_ohm * np.asarray(current_a, dtype=float) - emf) / p.inductance_h

    def torque_from_current(self, current_a: ArrayLike) -> Array:
        """``tau = kgb kt i`` (N m) at the joint, eq. 2.24 and 2.26."""
        p = self.params
        return p.gear_ratio * p.torque_constant_nm_a * np.asarray(current_a, dtype=float)
