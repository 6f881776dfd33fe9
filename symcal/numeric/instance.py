"""Nominal numeric geometry of a mechanism (or a serial chain): the data of an instance.

An :class:`Instance` holds the numbers of one machine: every nominal MDH+β
dimension of every limb (per copy), the mounting transform of each limb's base
frame ``K_{0,i}`` in the base frame, the home joint values and the platform frame
``P`` at home.  All limbs meet ``P`` exactly at home (§3.1, Fig. 4: all
``K_{n_i+2,i}`` coincide with ``P``).  This module evaluates the frames of a
limb by the MDH+β transforms of Eq. (1) (:func:`limb_frames`), in float64 or in
mpmath (:data:`FLOAT`, :class:`MPBackend`, :func:`mp_instance`), and checks the
inputs of the numeric functions (``check_*``).

Instances are built in :mod:`symcal.numeric.build` (:func:`~symcal.numeric.build.build_instance`:
the given geometry, or a random draw from a seed); a real machine's geometry — its joint
axes at home — is fitted and checked in :mod:`symcal.numeric.given`.  Kinematics of the
assembled mechanism: :mod:`symcal.numeric.kinematics` (closure equations),
:mod:`symcal.numeric.newton`, :mod:`symcal.numeric.forward`, :mod:`symcal.numeric.inverse`;
configuration sampling in :mod:`symcal.numeric.sampling`.

Conventions: a twist is ``(linear; angular)`` about a reference point
(:mod:`symcal.model.screws`); pose differences are ``(δp; δω)`` with
``[δω]× ≈ δR Rᵀ``.

>>> from symcal.model.mechanisms import catalog_mechanism
>>> from symcal.numeric.build import build_instance
>>> inst = build_instance(catalog_mechanism("3-RPS"), seed=1)
>>> [li.name for li in inst.limbs], inst.n_measured
(['RPS', 'RPS', 'RPS'], 3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping, NamedTuple, Sequence

import mpmath
import numpy as np
import sympy as sp

from symcal.errors import SpecError
from symcal.model.limbs import Limb
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter


# --------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class LimbInstance:
    """One limb of an :class:`Instance`.

    Attributes
    ----------
    limb : Limb
    nominal : dict
        Float value of every non-joint parameter of Eq. (1) by nominal name
        (``theta0``, ``d0``, ``a0``, ``alpha0``, ``beta0``, ... ``theta{n+1}``,
        ``d{n+1}``); β values are 0.
    exact : dict
        The fixed values as exact sympy numbers (used at high precision).
    base : ndarray, shape (4, 4)
        Pose of ``K_{0,i}`` in the base frame (the mounting transform ``M_i``).
    home : ndarray, shape (n,)
        Home joint values ``q_1..q_n`` (radians or lengths).
    measured : tuple of int
        1-based joints whose values are given (the actuated joint; every joint of
        a serial instance).
    """

    limb: Limb
    nominal: dict
    exact: dict
    base: np.ndarray
    home: np.ndarray
    measured: tuple
    _ftable: list | None = field(default=None, repr=False, compare=False)
    _fslots: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def n(self) -> int:
        return self.limb.n

    @property
    def name(self) -> str:
        """Catalog / base name (the part after ``':'`` of the limb name)."""
        return self.limb.name.split(":", 1)[1] if ":" in self.limb.name else self.limb.name

    @cached_property
    def passive(self) -> tuple:
        """1-based joints that are not measured."""
        return tuple(j for j in range(1, self.n + 1) if j not in self.measured)


@dataclass(frozen=True, eq=False)
class Instance:
    """A numeric mechanism (or serial chain): geometry, mounting and home.

    Attributes
    ----------
    name : str
    limbs : tuple of LimbInstance
        In mechanism order.
    platform : ndarray, shape (4, 4)
        The platform frame ``P`` at home, in the base frame.
    seed : int
    mechanism : Mechanism or None
        None for a serial instance (one limb, every joint measured, no closure).
    home_reading : ndarray, shape (n_measured,), or None
        The actuated *readings* at home.  A reading is what the machine's encoder
        reports: ``reading = q_j − q_j(home) + home_reading`` for every measured
        joint ``j`` (:meth:`readings`, :meth:`measured_from_readings`).  ``None``
        means the home joint values themselves, so that a reading *is* the MDH
        joint variable (the convention of random instances).
    geometry : {"random", "given"}
        ``"given"``: the nominal geometry of a real machine (:class:`~symcal.numeric.given.GivenGeometry`,
        :func:`~symcal.numeric.given.instance_from_axes`); ``"random"``: drawn by :func:`~symcal.numeric.build.build_instance`.
    """

    name: str
    limbs: tuple
    platform: np.ndarray
    seed: int
    mechanism: Mechanism | None
    home_reading: np.ndarray | None = None
    geometry: str = "random"

    @property
    def home_readings(self) -> np.ndarray:
        """Readings at home, shape ``(n_measured,)`` (see ``home_reading``)."""
        if self.home_reading is None:
            return self.measured_values(self.home)
        return np.array(self.home_reading, dtype=float).reshape(-1)

    def readings(self, q: Sequence) -> np.ndarray:
        """Actuated readings of configuration ``q``, shape ``(n_measured,)``:
        ``q_measured − q_measured(home) + home_readings``."""
        return self.measured_values(q) - self.measured_values(self.home) + self.home_readings

    def measured_from_readings(self, readings) -> np.ndarray:
        """Measured joint values (MDH variables) from actuated readings, shape ``(..., n_measured)``."""
        r = np.asarray(readings, dtype=float)
        if r.shape[-1:] != (self.n_measured,):
            raise SpecError(f"{self.name}: expected {self.n_measured} readings per configuration, got shape {r.shape}")
        return r - self.home_readings + self.measured_values(self.home)

    @property
    def serial(self) -> bool:
        return self.mechanism is None

    @property
    def size(self) -> float:
        """The machine's size (length units): the largest distance from the base origin of the
        platform at home or of a limb's mounting, or the largest measured prismatic value at home."""
        home = self.measured_values(self.home)
        legs = [abs(float(v)) for v, (li, j) in zip(home, ((li, j) for li in self.limbs for j in li.measured))
                if li.limb.kinds[j - 1] == "P"]
        return max([float(np.linalg.norm(self.platform[:3, 3]))] + legs
                   + [float(np.linalg.norm(li.base[:3, 3])) for li in self.limbs])

    @property
    def home(self) -> list:
        """Home joint values, one array ``(n_i,)`` per limb."""
        return [li.home.copy() for li in self.limbs]

    @property
    def n_measured(self) -> int:
        return sum(len(li.measured) for li in self.limbs)

    def measured_values(self, q: Sequence) -> np.ndarray:
        """The measured (actuated) joint values of configuration ``q``, in limb order,
        shape ``(n_measured,)``."""
        q = check_configuration(self, q)
        return np.array([q[i][j - 1] for i, li in enumerate(self.limbs) for j in li.measured], dtype=float)

    def to_json(self) -> dict:
        """The joint axes at home, JSON-ready (the public interface of the instance).

        Returns
        -------
        dict
            ``{"instance": {"platform": [[4 rows of 4]], "limbs": [{"name": str,
            "joints": [{"type": "R"|"P", "actuated": bool, "point": [x, y, z],
            "direction": [x, y, z]}, ...]}, ...]}}`` — limbs in mechanism order,
            joints base to platform; each joint is its axis line in the base frame
            at home (a point on it and a unit direction).  In a serial instance
            every joint is driven and measured, so every joint is ``actuated``.
            Added keys: ``"geometry"`` (``"given"`` or ``"random"``) and, when the
            instance has them, the actuated ``"home_reading"`` values.
        """
        limbs = []
        for i, li in enumerate(self.limbs):
            frames = limb_frames(li, li.home, {}, FLOAT)
            joints = []
            for j in range(1, li.n + 1):
                F = frames[j]
                s = F[:3, 2] / np.linalg.norm(F[:3, 2])
                joints.append(
                    {
                        "type": li.limb.kinds[j - 1],
                        "actuated": j in li.measured,
                        "point": [float(x) for x in F[:3, 3]],
                        "direction": [float(x) for x in s],
                    }
                )
            limbs.append({"name": li.name, "joints": joints})
        out = {"platform": [[float(x) for x in row] for row in self.platform], "limbs": limbs, "geometry": self.geometry}
        if self.home_reading is not None:
            out["home_reading"] = [float(x) for x in self.home_readings]
        return {"instance": out}


class Configuration(NamedTuple):
    """A closed configuration: joint values per limb and the platform pose."""

    q: tuple
    platform: np.ndarray


# --------------------------------------------------------------------------------------
# Backends: float64 and mpmath (object arrays)
# --------------------------------------------------------------------------------------

class FloatBackend:
    kind = "float"
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    zero, one = 0.0, 1.0

    @staticmethod
    def array(rows):
        return np.array(rows, dtype=float)

    @staticmethod
    def value(li: LimbInstance, name: str):
        return li.nominal[name]

    @staticmethod
    def scalar(x):
        return float(x)


class MPBackend:
    kind = "mp"
    sin = staticmethod(mpmath.mp.sin)
    cos = staticmethod(mpmath.mp.cos)

    def __init__(self):
        self.zero, self.one = mpmath.mpf(0), mpmath.mpf(1)

    @staticmethod
    def array(rows):
        return np.array(rows, dtype=object)

    @staticmethod
    def value(li: LimbInstance, name: str):
        if name in li.exact:
            return mpmath.mpf(str(sp.N(li.exact[name], mpmath.mp.dps + 10)))
        return mpmath.mpf(li.nominal[name])

    @staticmethod
    def scalar(x):
        return mpmath.mpf(x)


FLOAT = FloatBackend()


def mdh_matrix(bk, th, d, a, al, be):
    """Backend ``bk`` (:data:`FLOAT` or :class:`MPBackend`): ``Rot(z, θ) Trans(z, d) Trans(x, a) Rot(x, α) Rot(y, β)`` of Eq. (1), 4×4."""
    ct, st, ca, sa, cb, sb = bk.cos(th), bk.sin(th), bk.cos(al), bk.sin(al), bk.cos(be), bk.sin(be)
    z, o = bk.zero, bk.one
    # Rz Tz Tx Rx
    A = [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [z, sa, ca, d]]
    # right-multiply by Ry(β): columns x' = cb x - sb z, z' = sb x + cb z
    rows = []
    for r in A:
        rows.append([cb * r[0] - sb * r[2], r[1], sb * r[0] + cb * r[2], r[3]])
    rows.append([z, z, z, o])
    return bk.array(rows)


def tool_matrix(bk, th, d):
    ct, st, z, o = bk.cos(th), bk.sin(th), bk.zero, bk.one
    return bk.array([[ct, -st, z, z], [st, ct, z, z], [z, z, o, d], [z, z, z, o]])


def check_errors(li: LimbInstance, errors) -> dict:
    """Validate a ``{Parameter.name: deviation}`` dict for limb ``li``."""
    if errors is None:
        return {}
    if not isinstance(errors, Mapping):
        raise SpecError(f"errors must be a dict of parameter name -> deviation, got {type(errors).__name__}")
    out = {}
    n = li.n
    for key, val in errors.items():
        p = Parameter.parse(key) if isinstance(key, str) else key
        if not isinstance(p, Parameter):
            raise SpecError(f"error keys must be parameter names like 'dtheta1', got {key!r}")
        top = n + 1 if p.kind in ("theta", "d") else n
        if not 0 <= p.index <= top:
            raise SpecError(f"{li.limb.name}: error {p.name} is out of range (index 0..{top} for {p.kind})")
        if isinstance(val, bool) or not isinstance(val, (int, float, np.floating, np.integer, mpmath.mpf)):
            raise SpecError(f"{li.limb.name}: deviation of {p.name} must be a number, got {val!r}")
        out[p.nominal_name] = val
    return out


_KINDS_LINK = ("theta", "d", "a", "alpha", "beta")


def _table(li: LimbInstance, bk) -> list:
    """Per transform ``j = 0..n+1``: the parameter values, with the joint
    variable's slot marked by ``None`` (float table cached on the limb)."""
    if bk.kind == "float" and li._ftable is not None:
        return li._ftable
    n, kinds = li.n, li.limb.kinds
    rows = []
    for j in range(n + 2):
        row = []
        for kind in _KINDS_LINK if j <= n else ("theta", "d"):
            joint = 1 <= j <= n and ((kind == "theta" and kinds[j - 1] == "R") or (kind == "d" and kinds[j - 1] == "P"))
            row.append(None if joint else bk.value(li, f"{kind}{j}"))
        rows.append(row)
    if bk.kind == "float":
        object.__setattr__(li, "_ftable", rows)
    return rows


def limb_frames(li: LimbInstance, q, errors: dict, bk=None, base=None) -> list:
    """Poses of ``K_0 .. K_{n+2}`` in the base frame (Eq. 1), list of 4×4 arrays.

    Parameters
    ----------
    li : LimbInstance
    q : sequence, shape (n,)
        Joint values (not validated: see :func:`check_joint_vector`).
    errors : dict
        Deviations by *nominal* name (``{"theta1": 1e-3}``, see :func:`check_errors`).
    bk : backend, optional
        :data:`FLOAT` (default) or an :class:`MPBackend`.
    base : ndarray (4, 4), optional
        Pose of ``K_0`` (default the limb's mounting ``li.base``).
    """
    bk = FLOAT if bk is None else bk
    if bk.kind == "float":
        return _float_frames(li, q, errors, li.base if base is None else base)
    n = li.n
    F = [li.base if base is None else base]
    for j, row in enumerate(_table(li, bk)):
        vals = []
        for kind, v in zip(_KINDS_LINK, row):
            if v is None:
                v = q[j - 1]
            if errors:
                e = errors.get(f"{kind}{j}")
                if e is not None:
                    v = v + bk.scalar(e)
            vals.append(v)
        A = mdh_matrix(bk, *vals) if j <= n else tool_matrix(bk, *vals)
        F.append(F[-1] @ A)
    return F


def _float_slots(li: LimbInstance) -> tuple:
    """Per transform ``j = 0..n+1``: the float parameter values (the joint slot 0.0),
    the index of the joint variable's slot (or None), the nominal names of the
    slots, and ``(cos, sin)`` of the nominal θ, α, β (``math``); cached on the limb
    (none of it depends on the copy's placement)."""
    cached = li._fslots
    if cached is None:
        rows = []
        for j, row in enumerate(_table(li, FLOAT)):
            values = tuple(0.0 if v is None else float(v) for v in row)
            angles = (values[0],) if len(values) == 2 else (values[0], values[3], values[4])
            rows.append((values, next((k for k, v in enumerate(row) if v is None), None),
                         tuple(f"{kind}{j}" for kind in _KINDS_LINK[:len(row)]),
                         tuple((math.cos(t), math.sin(t)) for t in angles)))
        cached = tuple(rows)
        object.__setattr__(li, "_fslots", cached)
    return cached


def float_slots(li: LimbInstance) -> tuple:
    """Per transform ``j = 0..n+1`` of limb ``li``: ``(values, joint slot, names, trig)`` —
    the float parameter values (the joint variable's slot 0.0), the index of that slot
    (None for ``j = 0`` and the tool transform), the nominal names of the slots and
    ``(cos, sin)`` (``math``) of the nominal θ, α, β (θ only for the tool transform).
    Cached on the limb; none of it depends on the copy's placement (used by
    :mod:`symcal.numeric.closure`)."""
    return _float_slots(li)


def _float_frames(li: LimbInstance, q, errors: dict, base) -> list:
    """:func:`limb_frames` for float64: the same operations in the same order as
    :func:`mdh_matrix` / :func:`tool_matrix` (``math`` trigonometry, one float product
    per entry), so the frames are bitwise those of the generic path, built with one
    array per limb instead of nested lists per link."""
    cos, sin = math.cos, math.sin
    n = li.n
    flat = []
    for j, (row, slot, names, trig) in enumerate(_float_slots(li)):
        vals = list(row)
        moved = [False] * len(vals)
        if slot is not None:
            vals[slot] = q[j - 1]
            moved[slot] = True
        if errors:
            for k, name in enumerate(names):
                e = errors.get(name)
                if e is not None:
                    vals[k] = vals[k] + float(e)
                    moved[k] = True
        if j <= n:
            th, d, a, al, be = vals
            ct, st = (cos(th), sin(th)) if moved[0] else trig[0]
            ca, sa = (cos(al), sin(al)) if moved[3] else trig[1]
            cb, sb = (cos(be), sin(be)) if moved[4] else trig[2]
            r02, r12 = st * sa, -ct * sa
            flat += (cb * ct - sb * r02, -st * ca, sb * ct + cb * r02, a * ct,
                     cb * st - sb * r12, ct * ca, sb * st + cb * r12, a * st,
                     cb * 0.0 - sb * ca, sa, sb * 0.0 + cb * ca, d,
                     0.0, 0.0, 0.0, 1.0)
        else:
            th, d = vals
            ct, st = (cos(th), sin(th)) if moved[0] else trig[0]
            flat += (ct, -st, 0.0, 0.0, st, ct, 0.0, 0.0, 0.0, 0.0, 1.0, d, 0.0, 0.0, 0.0, 1.0)
    links = np.array(flat, dtype=float).reshape(-1, 4, 4)
    F = [base]
    for A in links:
        F.append(F[-1] @ A)
    return F


# --------------------------------------------------------------------------------------
# Checks of the inputs
# --------------------------------------------------------------------------------------

def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise SpecError(f"seed must be an integer, got {type(seed).__name__} {seed!r}")
    if seed < 0:
        raise SpecError(f"seed must be non-negative, got {seed}")
    return int(seed)


def inverse_transform(T: np.ndarray) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ p
    return out


def check_limb_index(inst: Instance, i) -> LimbInstance:
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < len(inst.limbs):
        raise SpecError(f"limb index must be an integer 0..{len(inst.limbs) - 1}, got {i!r}")
    return inst.limbs[int(i)]


def check_joint_vector(li: LimbInstance, q, allow_object: bool = False) -> np.ndarray:
    if allow_object and isinstance(q, np.ndarray) and q.dtype == object:
        if q.shape != (li.n,):
            raise SpecError(f"limb {li.limb.name}: expected {li.n} joint values, got shape {q.shape}")
        return q
    try:
        a = np.asarray(q, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SpecError(f"limb {li.limb.name}: joint values must be numbers, got {q!r}") from None
    if a.shape != (li.n,) or not np.all(np.isfinite(a)):
        raise SpecError(f"limb {li.limb.name}: expected {li.n} finite joint values, got {np.shape(q)}")
    return a


def check_configuration(inst: Instance, q, allow_object: bool = False) -> list:
    if isinstance(q, Configuration):
        q = q.q
    if isinstance(q, np.ndarray) and q.dtype != object and len(inst.limbs) == 1 and q.ndim == 1:
        q = [q]
    if not isinstance(q, (list, tuple)) or len(q) != len(inst.limbs):
        raise SpecError(f"a configuration is a sequence of {len(inst.limbs)} joint arrays (one per limb)")
    return [check_joint_vector(li, qi, allow_object) for li, qi in zip(inst.limbs, q)]

def errors_per_limb(inst: Instance, errors) -> list:
    if errors is None:
        return [{} for _ in inst.limbs]
    if isinstance(errors, Mapping) and all(isinstance(k, (int, np.integer)) for k in errors):
        if any(not 0 <= k < len(inst.limbs) for k in errors):
            raise SpecError(f"errors: limb indices must be 0..{len(inst.limbs) - 1}")
        errors = [errors.get(k) for k in range(len(inst.limbs))]
    if isinstance(errors, Mapping):
        if len(inst.limbs) == 1:
            errors = [errors]
        else:
            raise SpecError("errors for a mechanism: a list with one dict per limb, or a dict limb index -> dict")
    if len(errors) != len(inst.limbs):
        raise SpecError(f"errors: expected {len(inst.limbs)} entries (one per limb), got {len(errors)}")
    return [check_errors(li, e) for li, e in zip(inst.limbs, errors)]


# --------------------------------------------------------------------------------------
# High precision
# --------------------------------------------------------------------------------------

def _mp_orthonormal(R) -> np.ndarray:
    """Gram–Schmidt of the columns of a 3×3 (float) rotation at mpmath precision."""
    cols = [[mpmath.mpf(float(R[r, c])) for r in range(3)] for c in range(3)]
    out = []
    for v in cols:
        for u in out:
            d = mpmath.fsum(a * b for a, b in zip(v, u))
            v = [a - d * b for a, b in zip(v, u)]
        nv = mpmath.sqrt(mpmath.fsum(a * a for a in v))
        out.append([a / nv for a in v])
    return np.array([[out[c][r] for c in range(3)] for r in range(3)], dtype=object)


def _mp_pose(T) -> np.ndarray:
    M = np.empty((4, 4), dtype=object)
    M[:3, :3] = _mp_orthonormal(T[:3, :3])
    for r in range(3):
        M[r, 3] = mpmath.mpf(float(T[r, 3]))
        M[3, r] = mpmath.mpf(0)
    M[3, 3] = mpmath.mpf(1)
    return M


def mp_instance(instance: Instance) -> Instance:
    """The instance with its mounting transforms as mpmath object arrays whose
    rotations are orthonormal at the current ``mpmath.mp.dps`` (the float values
    rounded to the nearest rotation)."""
    lis = tuple(
        LimbInstance(li.limb, li.nominal, li.exact, _mp_pose(li.base), li.home, li.measured) for li in instance.limbs
    )
    return Instance(instance.name, lis, _mp_pose(instance.platform), instance.seed, instance.mechanism,
                    instance.home_reading, instance.geometry)


__all__ = [
    "Configuration", "FLOAT", "FloatBackend", "Instance", "LimbInstance", "MPBackend", "check_configuration",
    "check_errors", "check_joint_vector", "check_limb_index", "check_seed", "errors_per_limb", "float_slots",
    "inverse_transform", "limb_frames", "mdh_matrix", "mp_instance", "tool_matrix",
]
