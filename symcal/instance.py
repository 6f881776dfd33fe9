"""Numeric instances of a mechanism: random nominal geometry, kinematics, sampling.

An :class:`Instance` gives every free nominal dimension of every limb a random
value, picks a home configuration and mounts each limb on the base so that all
limbs meet the platform frame ``P`` exactly at home (§3.1, Fig. 4: all
``K_{n_i+2,i}`` coincide with ``P``).  On it this module provides

* :func:`limb_fk` — the numeric forward kinematics of one limb by the MDH+β
  transforms of Eq. (1), optionally with parameter deviations (the nonlinear
  error model used to simulate an imperfect mechanism);
* :func:`parallel_fk` — the forward kinematics of the parallel mechanism: the
  closure "all limbs' end frames equal one platform pose" solved for the passive
  joints and the platform pose by damped Newton, with continuation from a start
  configuration;
* :func:`sample_configurations` — well-conditioned configurations over the
  workspace for identification (:mod:`symcal.identification`);
* :meth:`Instance.to_json` — the joint axes at home, the public interface read
  by the independent POE referee.

Conventions: a twist is ``(linear; angular)`` about a reference point
(:mod:`symcal.screws`); pose differences are ``(δp; δω)`` with
``[δω]× ≈ δR Rᵀ``.  Numbers are float64 unless a high-precision (mpmath)
backend is asked for (:func:`refine_configuration`).

>>> from symcal.mechanisms import catalog_mechanism
>>> inst = build_instance(catalog_mechanism("3-RPS"), seed=1)
>>> [li.name for li in inst.limbs], inst.n_measured
(['RPS', 'RPS', 'RPS'], 3)
>>> bool(closure_residual(inst, inst.home) < 1e-12)
True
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
#: A configuration is rejected by :func:`sample_configurations` when the condition
#: number of the linearized closure system (:func:`closure_condition`:
#: :func:`closure_jacobian`, for a serial instance the limb Jacobian) exceeds this.
COND_MAX = 1e3
#: A drawn home is redrawn by :func:`build_instance` above this condition number, so
#: that home lies well inside the workspace (away from folds of the forward kinematics).
HOME_COND_MAX = 1e2
#: Newton treats the closure Jacobian as singular above this condition number.
SINGULAR_COND = 1e10
#: Ranges of the random actuated targets of :func:`sample_configurations` around home
#: (radians for R, length units for P): mechanism, serial chain.
TARGET_RANGE = {"mechanism": {"R": 0.35, "P": 0.15}, "serial": {"R": 1.0, "P": 0.3}}
#: Largest change of any measured joint per continuation step of :func:`parallel_fk`.
MAX_STEP = 0.05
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
    """

    name: str
    limbs: tuple
    platform: np.ndarray
    seed: int
    mechanism: Mechanism | None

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
        q = _check_q(self, q)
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
            _, frames = limb_fk(self, i, li.home, frames=True)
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

class _Float:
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


class _MP:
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


_FLOAT = _Float()


def _mdh(bk, th, d, a, al, be):
    """``Rot(z, θ) Trans(z, d) Trans(x, a) Rot(x, α) Rot(y, β)`` of Eq. (1), 4×4."""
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


def _tool(bk, th, d):
    ct, st, z, o = bk.cos(th), bk.sin(th), bk.zero, bk.one
    return bk.array([[ct, -st, z, z], [st, ct, z, z], [z, z, o, d], [z, z, z, o]])


def _check_errors(li: LimbInstance, errors) -> dict:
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


def _limb_frames(li: LimbInstance, q, errors: dict, bk, base=None) -> list:
    """Poses of ``K_0 .. K_{n+2}`` in the base frame (Eq. 1), list of 4×4 arrays."""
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
        A = _mdh(bk, *vals) if j <= n else _tool(bk, *vals)
        F.append(F[-1] @ A)
    return F


# --------------------------------------------------------------------------------------
# Construction
# --------------------------------------------------------------------------------------

def _check_seed(seed) -> int:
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


def _rotation(axis_angle) -> np.ndarray:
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


def _inverse(T: np.ndarray) -> np.ndarray:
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
    seed = _check_seed(seed)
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
        R = _rotation(axis / np.linalg.norm(axis) * rng.uniform(0.3, 1.2))
        P = np.eye(4)
        P[:3, :3] = R
        P[:3, 3] = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.6, 1.0)]
        lis = []
        for k, (limb, (nominal, exact, h)) in enumerate(zip(limbs, drawn)):
            if given is not None:
                h = given[k]
            measured = tuple(range(1, limb.n + 1)) if mech is None else ((limb.actuated,) if limb.actuated else ())
            li = LimbInstance(limb, nominal, exact, np.eye(4), h, measured)
            T = _limb_frames(li, h, {}, _FLOAT)[-1]
            lis.append(LimbInstance(limb, nominal, exact, P @ _inverse(T), h, measured))
        inst = Instance(name, tuple(lis), P, seed, mech)
        if given is not None:
            return inst
        try:
            c = closure_condition(inst, inst.home)
        except SingularError:
            continue
        if c <= HOME_COND_MAX:
            return inst
    raise SingularError(f"{name}: no well-conditioned home found in {_HOME_TRIES} draws (seed {seed})")


# --------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------

def _check_limb_index(inst: Instance, i) -> LimbInstance:
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < len(inst.limbs):
        raise SpecError(f"limb index must be an integer 0..{len(inst.limbs) - 1}, got {i!r}")
    return inst.limbs[int(i)]


def _check_joint_vector(li: LimbInstance, q, allow_object: bool = False) -> np.ndarray:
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


def _check_q(inst: Instance, q, allow_object: bool = False) -> list:
    if isinstance(q, Configuration):
        q = q.q
    if isinstance(q, np.ndarray) and q.dtype != object and len(inst.limbs) == 1 and q.ndim == 1:
        q = [q]
    if not isinstance(q, (list, tuple)) or len(q) != len(inst.limbs):
        raise SpecError(f"a configuration is a sequence of {len(inst.limbs)} joint arrays (one per limb)")
    return [_check_joint_vector(li, qi, allow_object) for li, qi in zip(inst.limbs, q)]


def limb_fk(instance: Instance, i: int, q, errors: Mapping | None = None, frames: bool = False):
    """Forward kinematics of limb ``i`` by the MDH+β transforms of Eq. (1).

    Parameters
    ----------
    instance : Instance
    i : int
        Limb index (0-based, mechanism order).
    q : array_like, shape (n,)
        Joint values ``q_1..q_n``.
    errors : dict, optional
        ``{Parameter.name: deviation}`` added to the MDH parameters in the
        nonlinear model, e.g. ``{"dbeta2": 1e-3, "dtheta1": 2e-3}``; a joint
        variable's deviation (``dtheta_j`` of an R joint, ``dd_j`` of a P joint)
        is its encoder offset.
    frames : bool
        Also return all frame poses.

    Returns
    -------
    T : ndarray, shape (4, 4)
        Pose of ``K_{n+2}`` (the limb's platform frame) in the base frame.
    poses : list of ndarray, shape (4, 4), length n + 3
        Poses of ``K_0 .. K_{n+2}`` (only with ``frames=True``).
    """
    li = _check_limb_index(instance, i)
    qv = _check_joint_vector(li, q)
    F = _limb_frames(li, qv, _check_errors(li, errors), _FLOAT)
    return (F[-1], F) if frames else F[-1]


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], dtype=v.dtype if hasattr(v, "dtype") else float)


def _vee_skew(M):
    """``vee((M - Mᵀ)/2)``."""
    return np.array([(M[2, 1] - M[1, 2]) / 2, (M[0, 2] - M[2, 0]) / 2, (M[1, 0] - M[0, 1]) / 2], dtype=M.dtype)


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], dtype=a.dtype)


def _pose_residual(T, P):
    """``(p_T − p_P; vee(skew(R_T R_Pᵀ)))``, zero iff the poses agree (near identity)."""
    return np.concatenate([T[:3, 3] - P[:3, 3], _vee_skew(T[:3, :3] @ P[:3, :3].T)])


def _errors_list(inst: Instance, errors) -> list:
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
    return [_check_errors(li, e) for li, e in zip(inst.limbs, errors)]


def _system(inst: Instance, qs, P, errs, bk, jacobian: bool = True):
    """Stacked closure residuals (6l,) and, optionally, their Jacobian
    (6l × (6 + Σ passive)) w.r.t. the platform increment ``(δp; δω)`` and the
    passive joints (limb order, base to platform)."""
    l = len(inst.limbs)
    res, frames = [], []
    for li, q, e in zip(inst.limbs, qs, errs):
        F = _limb_frames(li, q, e, bk)
        frames.append(F)
        res.append(_pose_residual(F[-1], P))
    r = np.concatenate(res)
    if not jacobian:
        return r, None, frames
    npas = sum(len(li.passive) for li in inst.limbs)
    J = np.zeros((6 * l, 6 + npas), dtype=object if bk.kind == "mp" else float)
    if bk.kind == "mp":
        J[:, :] = bk.zero
    col = 6
    RP = P[:3, :3]
    for i, (li, F) in enumerate(zip(inst.limbs, frames)):
        rows = slice(6 * i, 6 * i + 6)
        E = F[-1][:3, :3] @ RP.T
        pe = F[-1][:3, 3]
        for k in range(3):
            J[6 * i + k, k] = -bk.one
            ek = np.array([bk.zero] * 3, dtype=E.dtype)
            ek[k] = bk.one
            J[6 * i + 3: 6 * i + 6, 3 + k] = -_vee_skew(E @ _skew(ek))
        for j in li.passive:
            w, a = F[j][:3, 2], F[j][:3, 3]
            if li.limb.kinds[j - 1] == "R":
                J[rows, col] = np.concatenate([_cross(w, pe - a), _vee_skew(_skew(w) @ E)])
            else:
                J[6 * i: 6 * i + 3, col] = w
            col += 1
    return r, J, frames


def _apply(inst: Instance, qs, P, dx, t, bk):
    """Platform ``p += t δp, R = exp(t[δω]) R``; passive joints ``+= t δq``."""
    P2 = P.copy()
    dv, dw = dx[:3] * t, dx[3:6] * t
    P2[:3, 3] = P[:3, 3] + dv
    P2[:3, :3] = _rodrigues(dw, bk) @ P[:3, :3]
    q2, col = [q.copy() for q in qs], 6
    for q, li in zip(q2, inst.limbs):
        for j in li.passive:
            q[j - 1] = q[j - 1] + t * dx[col]
            col += 1
    return q2, P2


def _rodrigues(w, bk):
    if bk.kind == "float":
        return _rotation(w)
    t = mpmath.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    I = np.array([[bk.one if r == c else bk.zero for c in range(3)] for r in range(3)], dtype=object)
    if t == 0:
        return I
    K = _skew(np.array([x / t for x in w], dtype=object))
    return I + mpmath.sin(t) * K + (1 - mpmath.cos(t)) * (K @ K)


def _norm(r, bk):
    if bk.kind == "float":
        return float(np.linalg.norm(r))
    return mpmath.sqrt(mpmath.fsum(x * x for x in r))


def _solve(J, r, bk):
    if bk.kind == "float":
        c = np.linalg.cond(J)
        if not np.isfinite(c) or c > SINGULAR_COND:
            raise SingularError(f"closure Jacobian is singular (condition number {c:.3g})")
        return np.linalg.solve(J, -r)
    x = mpmath.lu_solve(mpmath.matrix(J.tolist()), mpmath.matrix([-v for v in r]))
    return np.array([x[k] for k in range(len(r))], dtype=object)


def _newton(inst: Instance, qs, P, errs, bk, tol, max_iter: int = 30):
    """Damped Newton on the closure residuals; returns (qs, P, residual norm)."""
    r, J, _ = _system(inst, qs, P, errs, bk)
    nr = _norm(r, bk)
    for _ in range(max_iter):
        if nr <= tol:
            return qs, P, nr
        dx = _solve(J, r, bk)
        t = 1.0
        while t >= 1.0 / 64:
            q2, P2 = _apply(inst, qs, P, dx, t, bk)
            r2, _, _ = _system(inst, q2, P2, errs, bk, jacobian=False)
            n2 = _norm(r2, bk)
            if n2 < nr:
                break
            t /= 2
        else:
            raise SingularError(f"closure Newton stalled at residual {float(nr):.3g}")
        qs, P = q2, P2
        r, J, _ = _system(inst, qs, P, errs, bk)
        nr = _norm(r, bk)
    if nr <= tol:
        return qs, P, nr
    raise SingularError(f"closure did not converge in {max_iter} Newton steps (residual {float(nr):.3g})")


def _set_measured(inst: Instance, qs, values):
    out, k = [q.copy() for q in qs], 0
    for q, li in zip(out, inst.limbs):
        for j in li.measured:
            q[j - 1] = values[k]
            k += 1
    return out


def parallel_fk(
    instance: Instance,
    actuated,
    start=None,
    errors=None,
    max_step: float = MAX_STEP,
    tol: float = 1e-13,
) -> Configuration:
    """Forward kinematics of the parallel mechanism by closure (§3.1).

    Solves "every limb's end frame ``K_{n_i+2,i}`` equals one platform pose" for
    the passive joints of all limbs and the platform pose by damped Newton on the
    stacked residuals ``(p_i − p; vee(skew(R_i Rᵀ)))``, continuing from ``start``
    in steps of at most ``max_step`` in the measured joints (tangent predictor,
    Newton corrector; a failed step is halved, down to 1/32 of the first).

    Parameters
    ----------
    instance : Instance
    actuated : array_like, shape (n_measured,)
        Measured joint values, in limb order (one per actuated limb; every joint
        of a serial instance).
    start : Configuration or sequence of arrays, optional
        Closed (nominal) start configuration; default the home configuration.
    errors : list of dict or dict, optional
        Parameter deviations per limb (``{Parameter.name: value}``, see
        :func:`limb_fk`): a list with one dict (or None) per limb, or a dict
        ``{limb index: dict}``; simulates an imperfect mechanism.
    max_step : float
        Continuation step in the measured joints.
    tol : float
        Residual norm at which Newton stops.

    Returns
    -------
    Configuration
        ``q`` (tuple of arrays ``(n_i,)``) and ``platform`` (4×4).

    Raises
    ------
    SingularError
        If Newton does not converge or the closure Jacobian is singular.
    """
    inst = instance
    target = np.asarray(actuated, dtype=float).reshape(-1)
    if target.shape != (inst.n_measured,) or not np.all(np.isfinite(target)):
        raise SpecError(f"{inst.name}: expected {inst.n_measured} finite measured joint values, got {np.shape(actuated)}")
    if not (isinstance(max_step, (int, float)) and max_step > 0):
        raise SpecError(f"max_step must be a positive number, got {max_step!r}")
    qs = _check_q(inst, inst.home if start is None else start)
    errs = _errors_list(inst, errors)
    P = _limb_frames(inst.limbs[0], qs[0], errs[0], _FLOAT)[-1]
    a0 = inst.measured_values(qs)
    qs, P, _ = _newton(inst, qs, P, errs, _FLOAT, tol)
    # adaptive continuation: tangent predictor, Newton corrector, halve the step on failure
    done, h, min_h = 0.0, None, None
    span = float(np.max(np.abs(target - a0), initial=0.0))
    if span > 0:
        h = min(1.0, max_step / span)
        min_h = h / 32
    while span > 0 and done < 1.0:
        step = min(h, 1.0 - done)
        a = a0 + (target - a0) * (done + step)
        da = (target - a0) * step
        try:
            dx = _tangent(inst, qs, P, errs, da)
            guess_q, guess_P = _apply(inst, _set_measured(inst, qs, a), P, dx, 1.0, _FLOAT)
            new_q, new_P, _ = _newton(inst, guess_q, guess_P, errs, _FLOAT, tol, max_iter=12)
        except SingularError as exc:
            h = step / 2
            if h < min_h:
                raise SingularError(
                    f"{inst.name}: forward kinematics failed at {100 * done:.0f}% of the way to the target: {exc}"
                ) from None
            continue
        qs, P, done = new_q, new_P, done + step
        h = min(2 * step, max_step / span)
    return Configuration(tuple(qs), P)


def _tangent(inst: Instance, qs, P, errs, da):
    """First-order change of (platform, passive joints) for a change ``da`` of the
    measured joints: ``−J⁻¹ J_a da`` (J_a by the same twist formulas)."""
    _, J, frames = _system(inst, qs, P, errs, _FLOAT)
    rhs = np.zeros(J.shape[0])
    k = 0
    for i, (li, F) in enumerate(zip(inst.limbs, frames)):
        E = F[-1][:3, :3] @ P[:3, :3].T
        pe = F[-1][:3, 3]
        for j in li.measured:
            w, a = F[j][:3, 2], F[j][:3, 3]
            if li.limb.kinds[j - 1] == "R":
                col = np.concatenate([np.cross(w, pe - a), _vee_skew(_skew(w) @ E)])
            else:
                col = np.concatenate([w, np.zeros(3)])
            rhs[6 * i: 6 * i + 6] += col * da[k]
            k += 1
    return _solve(J, rhs, _FLOAT)


def closure_jacobian(instance: Instance, q) -> np.ndarray:
    """The linearized closure system at a closed configuration.

    Returns
    -------
    ndarray, shape (6l, 6 + Σ passive)
        Rows: limb ``i``'s pose residual; columns: platform twist ``(δp; δω)``
        about ``P`` (block ``−I`` per limb) and the passive joint twists about
        ``P``.  It is square for the accepted mechanism families; it is singular
        exactly when a limb's passive twists are dependent or the wrenches of
        actuation and constraint are (Eq. 7, 8).
    """
    qs = _check_q(instance, q)
    P = limb_fk(instance, 0, qs[0])
    _, J, _ = _system(instance, qs, P, [{} for _ in instance.limbs], _FLOAT)
    return J


def closure_condition(instance: Instance, q) -> float:
    """Condition number used for rejection (:data:`COND_MAX`): of
    :func:`closure_jacobian` for a mechanism, of the full limb Jacobian (6 × n
    joint twists about the end point) for a serial instance."""
    qs = _check_q(instance, q)
    if instance.serial:
        li = instance.limbs[0]
        F = _limb_frames(li, qs[0], {}, _FLOAT)
        pe = F[-1][:3, 3]
        cols = []
        for j in range(1, li.n + 1):
            w, a = F[j][:3, 2], F[j][:3, 3]
            cols.append(np.concatenate([np.cross(a - pe, w), w]) if li.limb.kinds[j - 1] == "R" else np.r_[w, 0, 0, 0])
        J = np.array(cols).T
    else:
        J = closure_jacobian(instance, qs)
    s = np.linalg.svd(J, compute_uv=False)
    return float(np.inf) if s[-1] <= 0 else float(s[0] / s[-1])


def closure_residual(instance: Instance, q, errors=None) -> float:
    """Largest deviation of any limb's end frame from limb 0's (max-norm of
    ``(δp; vee(skew(R_i R_0ᵀ)))``); 0 at a closed configuration."""
    qs = _check_q(instance, q)
    errs = _errors_list(instance, errors)
    P = _limb_frames(instance.limbs[0], qs[0], errs[0], _FLOAT)[-1]
    r, _, _ = _system(instance, qs, P, errs, _FLOAT, jacobian=False)
    return float(np.max(np.abs(r))) if r.size else 0.0


def sample_configurations(instance: Instance, count: int, seed: int = 0, max_tries: int | None = None) -> list:
    """Well-conditioned configurations over the workspace.

    Each sample draws measured joint targets uniformly in ``home ± range``
    (:data:`TARGET_RANGE`: mechanism R ±0.35 rad, P ±0.15; serial R ±1.0 rad, P
    ±0.3) and, for a mechanism, reaches them by :func:`parallel_fk` continuation
    from home.  A sample is rejected if the forward kinematics fails or
    :func:`closure_condition` exceeds :data:`COND_MAX` (= 1e3).

    Parameters
    ----------
    instance : Instance
    count : int
        Number of configurations.
    seed : int
        Seed of the target generator.
    max_tries : int, optional
        Give up after this many draws (default ``20 * count + 20``).

    Returns
    -------
    list of ndarray
        One array per limb, shape ``(count, n_i)``: the joint values of every
        sample (row ``k`` of all arrays together is configuration ``k``).

    Raises
    ------
    SpecError
        On a bad count or seed.
    SingularError
        If too few acceptable configurations were found.
    """
    seed = _check_seed(seed)
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise SpecError(f"count must be a positive integer, got {count!r}")
    return ConfigurationSampler(instance, seed, max_tries).take(int(count))


class ConfigurationSampler:
    """The configurations of :func:`sample_configurations`, drawn on demand.

    ``take(k)`` returns the first ``k`` configurations of the seeded sequence;
    asking for more continues the same sequence, so ``take(k)`` is always a
    prefix of ``take(k')`` for ``k < k'`` and equals
    ``sample_configurations(instance, k, seed)``.

    Parameters
    ----------
    instance : Instance
    seed : int
    max_tries : int, optional
        Give up after this many draws in total (default ``20 * count + 20`` for
        the largest ``count`` asked).
    """

    def __init__(self, instance: Instance, seed: int = 0, max_tries: int | None = None):
        self.instance = instance
        self.seed = _check_seed(seed)
        self.max_tries = max_tries
        self._rng = np.random.default_rng(self.seed)
        mode = "serial" if instance.serial else "mechanism"
        self._ranges = np.array(
            [TARGET_RANGE[mode][li.limb.kinds[j - 1]] for li in instance.limbs for j in li.measured], dtype=float
        )
        self._a_home = instance.measured_values(instance.home)
        self._out: list[list] = [[] for _ in instance.limbs]
        self._tries = 0

    @property
    def count(self) -> int:
        """Configurations drawn so far."""
        return len(self._out[0]) if self._out else 0

    def take(self, count: int) -> list:
        """The first ``count`` configurations: one array ``(count, n_i)`` per limb.

        Raises
        ------
        SingularError
            If too few acceptable configurations were found.
        """
        instance = self.instance
        tries = self.max_tries if self.max_tries is not None else 20 * count + 20
        while self.count < count and self._tries < tries:
            self._tries += 1
            target = self._a_home + self._rng.uniform(-1.0, 1.0, size=self._a_home.shape) * self._ranges
            if instance.serial:
                qs = [target.copy()]
            else:
                try:
                    qs = list(parallel_fk(instance, target).q)
                except SingularError:
                    continue
            try:
                if closure_condition(instance, qs) > COND_MAX:
                    continue
            except SingularError:
                continue
            for k, q in enumerate(qs):
                self._out[k].append(q)
        if self.count < count:
            raise SingularError(
                f"{instance.name}: only {self.count} of {count} well-conditioned configurations in {self._tries} draws"
            )
        return [np.array(rows[:count]) for rows in self._out]


def configuration(samples: Sequence, k: int) -> list:
    """Configuration ``k`` of :func:`sample_configurations` output: one joint array per limb."""
    return [np.asarray(s[k]) for s in samples]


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
    return Instance(instance.name, lis, _mp_pose(instance.platform), instance.seed, instance.mechanism)


def refine_configuration(instance: Instance, q, dps: int = 50, mp_inst: Instance | None = None):
    """Refine a closed configuration with mpmath Newton at ``dps`` digits.

    Parameters
    ----------
    instance : Instance
    q : sequence of arrays
        A float configuration (closed to ~1e-12).
    dps : int
        Decimal digits; the residual is driven below ``10^-(dps-5)``.
    mp_inst : Instance, optional
        A precomputed :func:`mp_instance` (at the same ``dps``).

    Returns
    -------
    q_mp : list of ndarray (object, mpmath.mpf), shape (n_i,)
    platform : ndarray (object), shape (4, 4)

    Raises
    ------
    SingularError
        If the refinement does not converge.
    """
    qs = _check_q(instance, q)
    with mpmath.workdps(dps):
        mi = mp_inst if mp_inst is not None else mp_instance(instance)
        bk = _MP()
        qm = [np.array([mpmath.mpf(float(x)) for x in qi], dtype=object) for qi in qs]
        P = _limb_frames(mi.limbs[0], qm[0], {}, bk)[-1]
        qm, P, _ = _newton(mi, qm, P, [{} for _ in mi.limbs], bk, mpmath.mpf(10) ** (-(dps - 5)), max_iter=12)
        return qm, P


__all__ = [
    "Instance",
    "LimbInstance",
    "Configuration",
    "build_instance",
    "limb_fk",
    "parallel_fk",
    "closure_jacobian",
    "closure_condition",
    "closure_residual",
    "sample_configurations",
    "configuration",
    "mp_instance",
    "refine_configuration",
    "COND_MAX",
    "HOME_COND_MAX",
]
