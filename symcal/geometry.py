"""Nominal numeric geometry of a mechanism (or a serial chain).

An :class:`Instance` holds the numbers of one machine: every nominal MDH+β
dimension of every limb (per copy), the mounting transform of each limb's base
frame ``K_{0,i}`` in the base frame, the home joint values and the platform frame
``P`` at home.  All limbs meet ``P`` exactly at home (§3.1, Fig. 4: all
``K_{n_i+2,i}`` coincide with ``P``).  This module builds instances
(:func:`build_instance`: a random draw from a seed) and evaluates the frames of a
limb by the MDH+β transforms of Eq. (1) (:func:`limb_frames`), in float64 or in
mpmath (:data:`FLOAT`, :class:`MPBackend`).

Kinematics of the assembled mechanism (closure, forward kinematics) live in
:mod:`symcal.kinematics`, configuration sampling in :mod:`symcal.sampling`.

Conventions: a twist is ``(linear; angular)`` about a reference point
(:mod:`symcal.screws`); pose differences are ``(δp; δω)`` with
``[δω]× ≈ δR Rᵀ``.

>>> from symcal.mechanisms import catalog_mechanism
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

from .errors import SingularError, SpecError
from .limbs import Limb
from .mechanisms import Mechanism
from .parameters import Parameter

#: Free lengths (a_j, d_j) are drawn with magnitude uniform in this range and a random sign.
LENGTH_RANGE = (0.2, 0.8)
#: Free constant angles (α_j, θ_j) and revolute home values: magnitude uniform in one of
#: these bands (degrees), random sign — away from 0°, ±90° and 180°.
ANGLE_BANDS_DEG = ((15.0, 75.0), (105.0, 165.0))
#: Prismatic home values are uniform in this range.
PRISMATIC_HOME = (0.5, 1.0)
#: A drawn home is redrawn by :func:`build_instance` above this condition number, so
#: that home lies well inside the workspace (away from folds of the forward kinematics).
HOME_COND_MAX = 1e2
_HOME_TRIES = 200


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
    """

    name: str
    limbs: tuple
    platform: np.ndarray
    seed: int
    mechanism: Mechanism | None
    home_reading: np.ndarray | None = None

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
        return {"instance": {"platform": [[float(x) for x in row] for row in self.platform], "limbs": limbs}}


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


# --------------------------------------------------------------------------------------
# Construction
# --------------------------------------------------------------------------------------

def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise SpecError(f"seed must be an integer, got {type(seed).__name__} {seed!r}")
    if seed < 0:
        raise SpecError(f"seed must be non-negative, got {seed}")
    return int(seed)


def _draw_angle(rng) -> float:
    lo, hi = ANGLE_BANDS_DEG[rng.integers(len(ANGLE_BANDS_DEG))]
    return float(np.deg2rad(rng.uniform(lo, hi)) * rng.choice((-1.0, 1.0)))


def _draw_length(rng) -> float:
    return float(rng.uniform(*LENGTH_RANGE) * rng.choice((-1.0, 1.0)))


def rotation_from_vector(axis_angle) -> np.ndarray:
    v = np.asarray(axis_angle, dtype=float)
    t = np.linalg.norm(v)
    if t < 1e-300:
        return np.eye(3)
    k = v / t
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * (K @ K)


def _draw_limb(limb: Limb, rng):
    nominal, exact = {}, {}
    for name in limb.free_nominal:
        kind = Parameter.parse_nominal(name).kind
        nominal[name] = _draw_angle(rng) if kind in ("theta", "alpha") else _draw_length(rng)
    for j in range(limb.n + 2):
        for kind in ("theta", "d", "a", "alpha", "beta") if j <= limb.n else ("theta", "d"):
            p = Parameter(kind, j)
            v = limb.nominal_value(p)
            if v == "joint" or v is None:
                continue
            exact[p.nominal_name] = v
            nominal[p.nominal_name] = float(v)
    home = np.array(
        [_draw_angle(rng) if k == "R" else float(rng.uniform(*PRISMATIC_HOME)) for k in limb.kinds], dtype=float
    )
    return nominal, exact, home


def inverse_transform(T: np.ndarray) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ p
    return out


def _parse_home(home, limbs) -> list:
    if len(home) != len(limbs):
        raise SpecError(f"home: expected {len(limbs)} joint arrays (one per limb), got {len(home)}")
    out = []
    for limb, h in zip(limbs, home):
        a = np.asarray(h, dtype=float).reshape(-1)
        if a.shape != (limb.n,) or not np.all(np.isfinite(a)):
            raise SpecError(f"home of limb {limb.name}: expected {limb.n} finite joint values, got {h!r}")
        out.append(a)
    return out


def build_instance(mechanism: Mechanism | Limb, seed: int = 0, home: Sequence | None = None) -> Instance:
    """Draw a random numeric instance of a mechanism (or of a serial chain).

    Every free nominal dimension (``Limb.free_nominal``) of every limb is drawn
    with ``np.random.default_rng(seed)``: lengths with magnitude uniform in
    :data:`LENGTH_RANGE` and a random sign, angles in :data:`ANGLE_BANDS_DEG`
    (away from 0°, ±90°, 180°).  Fixed values (``limb.fixed``, β = 0) are kept
    exactly.  Home joint values: revolute in :data:`ANGLE_BANDS_DEG`, prismatic in
    :data:`PRISMATIC_HOME`.  A random platform frame ``P`` is drawn and limb ``i``
    is mounted at ``K_{0,i} = M_i = P · T_i(q_home)^{-1}`` (``T_i`` the product of
    the Eq. (1) transforms from ``K_0`` to ``K_{n+2}``), so all limbs meet ``P``
    exactly at home.  Draws whose home has a closure condition number above
    :data:`HOME_COND_MAX` are redrawn (same generator, so the result is reproducible).

    Parameters
    ----------
    mechanism : Mechanism or Limb
        A :class:`~symcal.mechanisms.Mechanism`; or a single :class:`Limb` for a
        serial instance (every joint measured, no closure).
    seed : int
        Seed of the random generator.
    home : sequence of array_like, optional
        Home joint values per limb, overriding the drawn ones.  They are used
        as given (no conditioning check), e.g. to build a singular home on purpose.

    Returns
    -------
    Instance

    Raises
    ------
    SpecError
        On a bad seed, mechanism or home.
    SingularError
        If no well-conditioned home was found.
    """
    from .kinematics import closure_condition  # deferred: kinematics builds on this module

    seed = check_seed(seed)
    if isinstance(mechanism, Limb):
        limbs, mech, name = (mechanism,), None, mechanism.name
    elif isinstance(mechanism, Mechanism):
        limbs, mech, name = tuple(mechanism.limbs), mechanism, mechanism.name
    else:
        raise SpecError(f"build_instance needs a Mechanism or a Limb, got {type(mechanism).__name__}")
    given = _parse_home(home, limbs) if home is not None else None
    rng = np.random.default_rng(seed)
    for _ in range(_HOME_TRIES):
        drawn = [_draw_limb(limb, rng) for limb in limbs]
        axis = rng.normal(size=3)
        R = rotation_from_vector(axis / np.linalg.norm(axis) * rng.uniform(0.3, 1.2))
        P = np.eye(4)
        P[:3, :3] = R
        P[:3, 3] = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.6, 1.0)]
        lis = []
        for k, (limb, (nominal, exact, h)) in enumerate(zip(limbs, drawn)):
            if given is not None:
                h = given[k]
            measured = tuple(range(1, limb.n + 1)) if mech is None else ((limb.actuated,) if limb.actuated else ())
            li = LimbInstance(limb, nominal, exact, np.eye(4), h, measured)
            T = limb_frames(li, h, {}, FLOAT)[-1]
            lis.append(LimbInstance(limb, nominal, exact, P @ inverse_transform(T), h, measured))
        inst = Instance(name, tuple(lis), P, seed, mech)
        if given is not None:
            return inst
        try:
            c = closure_condition(inst, inst.home)  # kinematics imports this module
        except SingularError:
            continue
        if c <= HOME_COND_MAX:
            return inst
    raise SingularError(f"{name}: no well-conditioned home found in {_HOME_TRIES} draws (seed {seed})")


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
                    instance.home_reading)



__all__ = [
    "ANGLE_BANDS_DEG", "Configuration", "FLOAT", "FloatBackend", "HOME_COND_MAX", "Instance", "LENGTH_RANGE",
    "LimbInstance", "MPBackend", "PRISMATIC_HOME", "build_instance", "check_configuration", "check_errors",
    "check_joint_vector", "check_limb_index", "check_seed", "errors_per_limb", "inverse_transform", "limb_frames",
    "mdh_matrix", "mp_instance", "rotation_from_vector", "tool_matrix",
]
