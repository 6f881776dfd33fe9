"""Nominal numeric geometry of a mechanism (or a serial chain).

An :class:`Instance` holds the numbers of one machine: every nominal MDH+β
dimension of every limb (per copy), the mounting transform of each limb's base
frame ``K_{0,i}`` in the base frame, the home joint values and the platform frame
``P`` at home.  All limbs meet ``P`` exactly at home (§3.1, Fig. 4: all
``K_{n_i+2,i}`` coincide with ``P``).  This module builds instances
(:func:`build_instance`: the given geometry, or a random draw from a seed) and evaluates the frames of a
limb by the MDH+β transforms of Eq. (1) (:func:`limb_frames`), in float64 or in
mpmath (:data:`FLOAT`, :class:`MPBackend`).  A real machine's geometry — its joint
axes at home (:class:`GivenGeometry`, from a spec) — is fitted and checked by
:func:`instance_from_axes`; :func:`axes_from_joints` expands the compact forms.

Kinematics of the assembled mechanism (closure, forward kinematics) live in
:mod:`symcal.numeric.kinematics`, configuration sampling in :mod:`symcal.numeric.sampling`.

Conventions: a twist is ``(linear; angular)`` about a reference point
(:mod:`symcal.model.screws`); pose differences are ``(δp; δω)`` with
``[δω]× ≈ δR Rᵀ``.

>>> from symcal.model.mechanisms import catalog_mechanism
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

from symcal.errors import SingularError, SpecError
from symcal.model.limbs import Limb, show_value
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter
from symcal.runtime.so3 import rotation_from_vector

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
#: A given geometry is refused by :func:`instance_from_axes` when its home is this close to a
#: singularity: :func:`~symcal.numeric.kinematics.actuation_sensitivity` (platform motion per unit
#: actuation) above this.  The examples/ specs have 0.2–19 (the Exechon 19, the 3-RPS 4.5); the
#: 6-UPS example's platform turned 85° about z has 51, 88° 150, 90° 530.
MAX_HOME_SENSITIVITY = 100.0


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
        ``"given"``: the nominal geometry of a real machine (:class:`GivenGeometry`,
        :func:`instance_from_axes`); ``"random"``: drawn by :func:`build_instance`.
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
    if limb.has_variety:  # conditions held by the closure: put home on the limb's variety
        from symcal.derive.variety import limb_variety  # deferred: motion builds on frames

        home = limb_variety(limb).home(home)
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
    """The numeric instance of a mechanism: its given geometry, or a random draw.

    A mechanism with a given geometry (``mechanism.geometry``, e.g. from a spec's
    ``axes`` or compact form) gets exactly that machine
    (:func:`instance_from_geometry`; ``seed`` is only recorded).  Otherwise:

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
        A :class:`~symcal.model.mechanisms.Mechanism`; or a single :class:`Limb` for a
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
    from symcal.numeric.kinematics import closure_condition  # deferred: kinematics builds on this module

    seed = check_seed(seed)
    if isinstance(mechanism, Mechanism) and mechanism.geometry is not None:
        if home is not None:
            raise SpecError(f"{mechanism.name}: the machine's geometry is given (its home too); home cannot be overridden")
        inst = instance_from_geometry(mechanism, mechanism.geometry, seed)
        if any(l.has_variety for l in mechanism.limbs):  # held conditions: home on the analysed variety
            from symcal.derive.variety import check_home_on_variety

            check_home_on_variety(inst, "" if mechanism.origin else mechanism.name)  # a spec: located() names it
        return inst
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
# Given geometry: the joint axes of a real machine at home
# --------------------------------------------------------------------------------------

#: Given geometry must satisfy the limb's exact conditions and coincidences to within
#: ``GEOMETRY_RTOL × size`` for lengths, where ``size`` is the largest distance from
#: the base origin of any given point (joint-axis points, the platform origin), and
#: to within :data:`GEOMETRY_ATOL` radians for angles.
GEOMETRY_RTOL = 1e-7
#: Angle tolerance (radians) of the given-geometry checks (see :data:`GEOMETRY_RTOL`).
GEOMETRY_ATOL = 1e-7
#: A joint-axis direction shorter than this is a zero direction.
MIN_DIRECTION = 1e-12
#: Free choices of :func:`instance_from_axes` (the axes at home do not fix them): the
#: home value of ``θ_1`` of a revolute first joint (the constant ``θ_1`` of a prismatic
#: one, unless fixed) and of ``θ_j`` where axes ``j`` and ``j+1`` are coaxial (radians);
FIT_ANGLE = 0.7
#: ``d_1`` of a revolute first joint unless fixed, as a fraction of the machine size;
FIT_OFFSET = 0.11
#: and the four MDH values of ``K_0 → K_1`` unless fixed (angles in radians, lengths as
#: fractions of the size) — generic, so that the mounting frame adds no coincidence.
FIT_BASE = (("theta0", 0.61), ("d0", 0.13), ("a0", 0.17), ("alpha0", 0.83))


class GivenGeometryError(SpecError):
    """Given geometry violates a condition of its limb, or cannot be read.

    Attributes
    ----------
    limb : int
        0-based limb index in the mechanism (copies expanded).
    joint : int or None
        1-based joint of the expanded chain the problem is attached to (``n + 1``:
        the platform frame), or None for the whole limb.
    problem : str
        The violated condition with the measured deviation (one line).
    key : str or None
        For the compact form: the input the problem comes from (``"base_axes"``,
        ``"platform_joints"``, ``"rod_length"``).
    """

    def __init__(self, limb: int, joint: int | None, problem: str, key: str | None = None):
        self.limb, self.joint, self.problem, self.key = limb, joint, problem, key
        where = f"limb {limb + 1}" + (f", joint {joint}" if joint is not None else "")
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class GivenGeometry:
    """The nominal numeric geometry of a real machine, as given (spec or API).

    Attributes
    ----------
    platform : tuple, 4 rows of 4 floats
        The platform frame ``P`` at home, in base coordinates.
    axes : tuple
        Per limb of the mechanism (copies expanded, mechanism order): one
        ``((px, py, pz), (ux, uy, uz))`` per one-DOF joint of the expanded chain,
        base to platform — a point on the joint axis at home and its direction
        (any length; the sense is the joint's positive sense), base coordinates.
    home_reading : tuple
        Per limb: the actuated reading at home (float), or None for a passive limb.
    form : str
        How it was given: ``"axes"`` (general form) or a compact family
        (``"UPS"``, ``"PUS"``, ``"RPS"``, ``"PRS"``).
    """

    platform: tuple
    axes: tuple
    home_reading: tuple
    form: str = "axes"


def _unit(v) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perp(z) -> np.ndarray:
    """A deterministic unit vector ⊥ ``z``: the base axis least aligned with it, made ⊥."""
    e = np.eye(3)[int(np.argmin(np.abs(z)))]
    return _unit(e - (e @ z) * z)


def _turn(x, z, t) -> np.ndarray:
    """``x`` (⊥ unit ``z``) turned about ``z`` by ``t``."""
    return math.cos(t) * x + math.sin(t) * np.cross(z, x)


def _angle_about(a, b, axis) -> float:
    """Angle from ``a`` to ``b`` about ``axis`` (all ⊥ axis, or measured in its plane), radians."""
    return math.atan2(float(np.cross(a, b) @ axis), float(a @ b))


def _wrap(t) -> float:
    return (t + math.pi) % (2 * math.pi) - math.pi


def _deg(t) -> str:
    return f"{math.degrees(t):.6f} deg"


def _check_lines(k: int, limb: Limb, lines) -> list:
    """Validate one limb's ``[(point, direction), ...]``: count, finite, non-zero."""
    if not isinstance(lines, (list, tuple)) or len(lines) != limb.n:
        got = len(lines) if isinstance(lines, (list, tuple)) else type(lines).__name__
        raise GivenGeometryError(
            k, None, f"{limb.joints} has {limb.n} one-DOF joints ({' '.join(limb.kinds)}): expected {limb.n} axes, got {got}"
        )
    out = []
    for j, line in enumerate(lines, 1):
        try:
            p, u = (np.asarray(v, dtype=float).reshape(-1) for v in line)
        except (TypeError, ValueError):
            raise GivenGeometryError(k, j, "an axis is (point, direction), two 3-vectors of numbers") from None
        if p.shape != (3,) or u.shape != (3,):
            raise GivenGeometryError(k, j, "an axis is (point, direction), two 3-vectors of numbers")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(u))):
            raise GivenGeometryError(k, j, "point and direction must be finite numbers")
        nu = float(np.linalg.norm(u))
        if nu < MIN_DIRECTION:
            raise GivenGeometryError(k, j, f"zero direction (length {nu:.3e}); give the axis direction")
        out.append((p, u / nu))
    return out


def check_platform_frame(platform, tol: float = GEOMETRY_ATOL) -> np.ndarray:
    """The platform home frame as a 4×4 rigid transform (rotation re-orthonormalised).

    Raises
    ------
    SpecError
        Not 4×4 finite numbers, last row not ``0 0 0 1``, or the rotation is not
        orthonormal with determinant +1 to within ``tol``.
    """
    try:
        T = np.asarray(platform, dtype=float)
    except (TypeError, ValueError):
        raise SpecError("the platform home frame must be a 4x4 matrix of numbers") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise SpecError(f"the platform home frame must be a 4x4 matrix of finite numbers, got shape {T.shape}")
    if np.max(np.abs(T[3] - [0, 0, 0, 1])) > tol:
        raise SpecError(f"the platform home frame's last row must be [0, 0, 0, 1], got {[float(x) for x in T[3]]}")
    R = T[:3, :3]
    dev = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if dev > tol or np.linalg.det(R) <= 0:
        raise SpecError(
            f"the platform home frame's rotation must be orthonormal with determinant +1 "
            f"(|R^T R - I| = {dev:.3e}, det = {np.linalg.det(R):.6g}; tolerance {tol:.0e})"
        )
    U, _, Vt = np.linalg.svd(R)
    out = np.eye(4)
    out[:3, :3] = U @ Vt
    out[:3, 3] = T[:3, 3]
    return out


def _why(limb: Limb, name: str) -> str:
    why = limb.fixed_by[name]
    return "fixed nominal value" if why == "given" else why


def _fit_limb(k: int, limb: Limb, lines, P: np.ndarray, size: float, tol_len: float, tol_ang: float):
    """MDH+β values, home and mounting of one limb from its axis lines (see :func:`instance_from_axes`)."""
    n, kinds = limb.n, limb.kinds
    fixed = {name: float(v) for name, v in limb.fixed.items()}

    def is_var(kind, j):
        return 1 <= j <= n and ((kind == "theta" and kinds[j - 1] == "R") or (kind == "d" and kinds[j - 1] == "P"))

    # direction conditions, checked on the given lines (w0 is K_0's z axis, chosen here)
    Z = [None] + [u for _, u in lines] + [P[:3, 2]]
    Pt = [None] + [p for p, _ in lines] + [P[:3, 3]]
    for c in limb.conditions:
        if c.i == 0:
            continue
        ang = math.atan2(float(np.linalg.norm(np.cross(Z[c.i], Z[c.k]))), float(Z[c.i] @ Z[c.k]))  # accurate near 0 and pi
        dev = abs(ang - math.pi / 2) if c.kind == "perp" else ang
        if dev > tol_ang:
            what = "perpendicular" if c.kind == "perp" else "parallel in the same sense"
            ax = f"axes {c.i} and {c.k}" if c.k <= n else f"axis {c.i} and the platform z axis"
            hint = "; reverse one of the two directions" if c.kind == "parallel" and math.pi - ang <= tol_ang else ""
            raise GivenGeometryError(
                k, c.k, f"'{c}': {ax} must be {what}; they are at {_deg(ang)} (deviation {dev:.3e} rad){hint}"
            )

    def check(name, value, j_axis, describe):
        if name not in fixed:
            return
        want = fixed[name]
        kind = Parameter.parse_nominal(name).kind
        dev = abs(_wrap(value - want)) if kind in ("theta", "alpha") else abs(value - want)
        tol = tol_ang if kind in ("theta", "alpha") else tol_len
        if dev > tol:
            shown = show_value(limb.fixed[name])
            raise GivenGeometryError(k, j_axis, f"{_why(limb, name)} ({name} = {shown}): {describe(value, dev)}")

    def next_foot(m):
        """Foot on line m of its common normal with line m+1 (the platform origin for m = n+1)."""
        if m == n + 1:
            return P[:3, 3]
        w = np.cross(Z[m], Z[m + 1])
        if np.linalg.norm(w) <= tol_ang:
            return None
        t = float(np.cross(Pt[m + 1] - Pt[m], Z[m + 1]) @ w) / float(w @ w)
        return Pt[m] + t * Z[m]

    o = [None] * (n + 2)
    x = [None] * (n + 2)
    o[1], x[1] = Pt[1], _perp(Z[1])
    vals: dict = {}
    home = np.zeros(n)
    for j in range(1, n + 1):
        zj, zk = Z[j], Z[j + 1]
        w = np.cross(zj, zk)
        if np.linalg.norm(w) > tol_ang:  # skew or intersecting: the common normal is unique
            r = Pt[j + 1] - o[j]
            tj = float(np.cross(r, zk) @ w) / float(w @ w)
            tk = float(np.cross(r, zj) @ w) / float(w @ w)
            foot, onext = o[j] + tj * zj, Pt[j + 1] + tk * zk
            gap = onext - foot
            dist = float(np.linalg.norm(gap))
            # x ∥ z_j × z_{j+1} (better conditioned than the gap when the axes nearly meet),
            # pointing towards axis j+1 when they do not meet
            xs = _unit(w) * (-1.0 if dist > tol_len and float(gap @ w) < 0 else 1.0)
            cands = [xs, -xs]
        else:  # parallel: the common normal's position along the axes is a choice
            r = Pt[j + 1] - o[j]
            rp = r - (r @ zj) * zj
            dist = float(np.linalg.norm(rp))
            cands = [rp / dist, -rp / dist] if dist > tol_len else [_turn(x[j], zj, fixed.get(f"theta{j}", FIT_ANGLE))]
            nf = next_foot(j + 1)
            if f"d{j}" in fixed:
                foot = o[j] + fixed[f"d{j}"] * zj
            elif f"d{j + 1}" in fixed and nf is not None:
                foot = o[j] + float((nf - fixed[f"d{j + 1}"] * zk - o[j]) @ zj) * zj
            elif not is_var("d", j):
                foot = o[j]
            elif not is_var("d", j + 1) and nf is not None:
                foot = o[j] + float((nf - o[j]) @ zj) * zj
            else:
                foot = o[j] + float((Pt[j + 1] - o[j]) @ zj) * zj
            onext = Pt[j + 1] + float((foot - Pt[j + 1]) @ zk) * zk

        def values(xc):
            return {
                "theta": _angle_about(x[j], xc, zj),
                "d": float((foot - o[j]) @ zj),
                "a": float((onext - foot) @ xc),
                "alpha": _angle_about(zj, zk, xc),
            }

        def score(xc):
            v = values(xc)
            pa = abs(_wrap(v["alpha"] - fixed[f"alpha{j}"])) if f"alpha{j}" in fixed else 0.0
            pl = abs(v["a"] - fixed[f"a{j}"]) if f"a{j}" in fixed else 0.0
            return (pa if pa > tol_ang else 0.0, pl if pl > tol_len else 0.0,
                    0 if v["a"] >= -tol_len else 1, 0 if -tol_ang <= v["alpha"] <= math.pi + tol_ang else 1)

        xc = min(cands, key=score)
        v = values(xc)
        x[j + 1], o[j + 1] = xc, onext
        for kind in ("theta", "d", "a", "alpha"):
            if is_var(kind, j):
                home[j - 1] = v[kind]
            else:
                vals[f"{kind}{j}"] = v[kind]
        nxt = f"axes {j} and {j + 1}" if j < n else f"axis {j} and the platform z axis"
        check(f"alpha{j}", v["alpha"], j + 1, lambda val, dev: f"{nxt} are at {_deg(val)} (deviation {dev:.3e} rad)")
        check(f"a{j}", v["a"], j + 1,
              lambda val, dev: f"{nxt} miss each other by {abs(val):.3e} m" if fixed[f"a{j}"] == 0
              else f"{nxt} are {abs(val):.6g} m apart (deviation {dev:.3e} m)")
        if j > 1:
            check(f"d{j}", v["d"], j, lambda val, dev: f"along axis {j} the common normals to axes {j - 1} and "
                  f"{j + 1} are {val:.6g} m apart (deviation {dev:.3e} m)")
            check(f"theta{j}", v["theta"], j, lambda val, dev: f"about axis {j} the common normals to axes {j - 1} "
                  f"and {j + 1} are at {_deg(val)} (deviation {dev:.3e} rad)")
    # tool transform K_{n+1} -> K_{n+2} = P: Rot(z, θ_{n+1}) Trans(z, d_{n+1})
    vals[f"theta{n + 1}"] = _angle_about(x[n + 1], P[:3, 0], P[:3, 2])
    vals[f"d{n + 1}"] = float((P[:3, 3] - o[n + 1]) @ P[:3, 2])
    check(f"theta{n + 1}", vals[f"theta{n + 1}"], n + 1, lambda val, dev: f"the platform x axis is at {_deg(val)} "
          f"about the platform z axis from the common normal to axis {n} (deviation {dev:.3e} rad)")
    check(f"d{n + 1}", vals[f"d{n + 1}"], n + 1, lambda val, dev: f"the platform origin is {val:.6g} m along the "
          f"platform z axis from the common normal to axis {n} (deviation {dev:.3e} m)")

    # K_1: its x axis and its origin along axis 1 are free choices (K_0 is ours)
    t1 = fixed.get("theta1", FIT_ANGLE)
    x[1] = _turn(x[2], Z[1], -t1)
    if kinds[0] == "R":
        home[0] = t1
        d_old = vals["d1"]
        d1 = fixed.get("d1", FIT_OFFSET * size)
        o[1] = o[1] + (d_old - d1) * Z[1]
        vals["d1"] = d1
    else:
        vals["theta1"] = t1
    # K_0 = K_1 · A_0^{-1} with generic index-0 values; the mounting is re-solved from P in the caller
    vals.update({name: fixed.get(name, v * size if name in ("d0", "a0") else v) for name, v in FIT_BASE})
    # every fixed value exactly (β = 0); the fitted ones differ from them within tolerance
    nominal, exact = {}, {}
    for j in range(n + 2):
        for kind in ("theta", "d", "a", "alpha", "beta") if j <= n else ("theta", "d"):
            p = Parameter(kind, j)
            val = limb.nominal_value(p)
            if val == "joint":
                continue
            if val is not None:
                exact[p.nominal_name] = val
                nominal[p.nominal_name] = float(val)
            else:
                nominal[p.nominal_name] = vals[p.nominal_name]
    return nominal, exact, home


def instance_from_axes(mechanism: Mechanism, axes, platform, home_reading=None, seed: int = 0) -> Instance:
    """The instance of a real machine from its joint axes at home (no random draw).

    For every limb the MDH+β values of Eq. (1) are fitted to the given axis lines:
    ``z_j`` along joint ``j``'s axis (its given sense), ``x_{j+1}`` along the common
    normal of axes ``j`` and ``j+1`` (sense: towards axis ``j+1``; for intersecting
    axes ``z_j × z_{j+1}``; the sense matching a fixed ``α_j`` wins), the origin of
    ``K_{j+1}`` at its foot on axis ``j+1``; ``K_{n+1}`` on the platform z axis and
    ``K_{n+2} = P``; β = 0.  Where the axes do not decide, the choice is deterministic:
    for parallel axes ``j``, ``j+1`` the common normal is placed to honour a fixed
    ``d_j``, else a fixed ``d_{j+1}``, else ``d_j = 0`` (a constant ``d_j``), else
    ``d_{j+1} = 0``; for coaxial axes ``x_{j+1}`` is ``x_j`` turned by a fixed
    ``θ_j`` or :data:`FIT_ANGLE`.  ``K_1``'s x axis makes ``θ_1 =`` :data:`FIT_ANGLE`
    (or the fixed value), a revolute joint 1 gets ``d_1 =`` :data:`FIT_OFFSET` × size,
    and the mounting ``K_0`` follows from the generic values :data:`FIT_BASE` (or
    fixed index-0 values).  Every condition of the limb is checked on the given
    directions, and every fitted value the limb fixes (``limb.fixed``: U/S
    concurrency, a leg through a joint centre, ...) is compared with the exact value
    to within :data:`GEOMETRY_RTOL` × size (lengths) and :data:`GEOMETRY_ATOL`
    (angles); the instance then uses the **exact** fixed values, and its mounting is
    re-solved as ``M_i = P · T_i(q_home)^{-1}`` so that every limb closes at home.

    Parameters
    ----------
    mechanism : Mechanism
    axes : sequence
        Per limb (mechanism order, copies expanded): one ``(point, direction)``
        per one-DOF joint, base coordinates at home (:class:`GivenGeometry`).
    platform : array_like, shape (4, 4)
        The platform frame ``P`` at home, base coordinates.
    home_reading : sequence, optional
        Per limb: the actuated reading at home, or None (passive limb); default
        0 for every actuated limb (a reading is the displacement from home).
    seed : int
        Recorded on the instance (it seeds configuration sampling, not the geometry).

    Returns
    -------
    Instance
        ``geometry == "given"``; :meth:`Instance.to_json` reproduces the given lines.

    Raises
    ------
    GivenGeometryError
        Wrong axis count, a zero or non-finite direction, a violated condition or
        fixed value (one line with the measured deviation).
    SpecError
        A bad platform frame or home reading.
    SingularError
        If the machine is singular at home (condition number of the closure
        Jacobian above :data:`symcal.numeric.kinematics.SINGULAR_COND`) or close to a
        singularity (:func:`~symcal.numeric.kinematics.actuation_sensitivity` above
        :data:`MAX_HOME_SENSITIVITY`).
    """
    from symcal.numeric.kinematics import SINGULAR_COND, actuation_sensitivity, closure_condition  # deferred: kinematics imports this

    seed = check_seed(seed)
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"instance_from_axes needs a Mechanism, got {type(mechanism).__name__}")
    limbs = tuple(mechanism.limbs)
    P = check_platform_frame(platform)
    if not isinstance(axes, (list, tuple)) or len(axes) != len(limbs):
        got = len(axes) if isinstance(axes, (list, tuple)) else type(axes).__name__
        raise SpecError(f"{mechanism.name}: expected the axes of {len(limbs)} limbs, got {got}")
    lines = [_check_lines(k, limb, a) for k, (limb, a) in enumerate(zip(limbs, axes))]
    size = max([float(np.linalg.norm(P[:3, 3]))] + [float(np.linalg.norm(p)) for ls in lines for p, _ in ls])
    if not size > 0:
        raise SpecError(f"{mechanism.name}: every given point is at the base origin; the machine has no size")
    tol_len, tol_ang = GEOMETRY_RTOL * size, GEOMETRY_ATOL
    if home_reading is None:
        home_reading = [0.0 if limb.actuated else None for limb in limbs]
    if not isinstance(home_reading, (list, tuple)) or len(home_reading) != len(limbs):
        raise SpecError(f"{mechanism.name}: home_reading needs one entry per limb ({len(limbs)})")
    readings = []
    for k, (limb, r) in enumerate(zip(limbs, home_reading)):
        if limb.actuated is None:
            if r is not None:
                raise GivenGeometryError(k, None, "a passive limb has no home reading")
            continue
        if isinstance(r, bool) or not isinstance(r, (int, float, np.integer, np.floating)) or not math.isfinite(r):
            raise GivenGeometryError(k, None, f"the home reading must be a finite number, got {r!r}")
        readings.append(float(r))
    lis = []
    for k, (limb, ls) in enumerate(zip(limbs, lines)):
        nominal, exact, h = _fit_limb(k, limb, ls, P, size, tol_len, tol_ang)
        measured = (limb.actuated,) if limb.actuated else ()
        li = LimbInstance(limb, nominal, exact, np.eye(4), h, measured)
        T = limb_frames(li, h, {}, FLOAT)[-1]  # K_0 -> K_{n+2}
        lis.append(LimbInstance(limb, nominal, exact, P @ inverse_transform(T), h, measured))
    inst = Instance(mechanism.name, tuple(lis), P, seed, mechanism, np.array(readings, dtype=float), "given")
    cond = closure_condition(inst, inst.home)
    if not cond <= SINGULAR_COND:
        raise SingularError(
            f"{mechanism.name}: the given geometry is singular at home (closure Jacobian condition number {cond:.1e} "
            f"> {SINGULAR_COND:.0e}): the platform could move with every actuator locked"
        )
    sensitivity = actuation_sensitivity(inst, inst.home)
    if not sensitivity <= MAX_HOME_SENSITIVITY:
        raise SingularError(
            f"{mechanism.name}: the given home is close to a singularity of the actuation (platform motion "
            f"{sensitivity:.3g} per unit actuation > {MAX_HOME_SENSITIVITY:g}; the examples have at most 19): a small "
            f"actuator error moves the platform far; choose a home farther from the singularity"
        )
    return inst


def serial_instance_from_axes(limb: Limb, axes, platform, home_reading=None, seed: int = 0, name: str | None = None,
                              size: float | None = None, tolerances: tuple | None = None) -> Instance:
    """The serial instance (one limb, every joint measured, no closure) of a real robot
    from its joint axes at home.

    The MDH+β values are fitted exactly as in :func:`instance_from_axes` (same
    conditions, fixed values, tolerances and free choices); the base frame is the
    robot's base frame and ``platform`` is the frame whose pose is measured, both
    at home.  A serial robot may be singular at home (a stretched arm), so no
    conditioning check is made here; configuration sampling rejects singular poses.

    Parameters
    ----------
    limb : Limb
        The chain, ``n`` one-DOF joints.
    axes : sequence, length n
        One ``(point, direction)`` per joint, base coordinates at home.
    platform : array_like, shape (4, 4)
        The measured (end-effector) frame at home, base coordinates.
    home_reading : sequence of float, shape (n,), optional
        The joint readings at home (default 0: a reading is the displacement from home).
    seed : int
        Recorded on the instance.
    name : str, optional
        Instance name (default the limb's).
    size : float, optional
        The robot's size for the length tolerance (default: the largest distance of a
        given point or the platform origin from the base origin).
    tolerances : (float, float), optional
        ``(angle in radians, length relative to the size)`` of the checks (default
        :data:`GEOMETRY_ATOL`, :data:`GEOMETRY_RTOL`).

    Returns
    -------
    Instance
        ``serial`` and ``geometry == "given"``.

    Raises
    ------
    GivenGeometryError
        As :func:`instance_from_axes` (``limb`` is 0).
    SpecError
        A bad platform frame or home reading.
    """
    seed = check_seed(seed)
    if not isinstance(limb, Limb):
        raise SpecError(f"serial_instance_from_axes needs a Limb, got {type(limb).__name__}")
    P = check_platform_frame(platform)
    lines = _check_lines(0, limb, axes)
    if size is None:
        size = max([float(np.linalg.norm(P[:3, 3]))] + [float(np.linalg.norm(p)) for p, _ in lines])
    if not size > 0:
        raise SpecError(f"{limb.name}: every given point is at the base origin; the robot has no size")
    readings = np.zeros(limb.n) if home_reading is None else np.asarray(home_reading, dtype=float).reshape(-1)
    if readings.shape != (limb.n,) or not np.all(np.isfinite(readings)):
        raise SpecError(f"{limb.name}: home_reading needs {limb.n} finite numbers (one per joint)")
    atol, rtol = (GEOMETRY_ATOL, GEOMETRY_RTOL) if tolerances is None else tolerances
    nominal, exact, h = _fit_limb(0, limb, lines, P, size, rtol * size, atol)
    measured = tuple(range(1, limb.n + 1))
    li = LimbInstance(limb, nominal, exact, np.eye(4), h, measured)
    T = limb_frames(li, h, {}, FLOAT)[-1]
    li = LimbInstance(limb, nominal, exact, P @ inverse_transform(T), h, measured)
    return Instance(name or limb.name, (li,), P, seed, None, readings, "given")


def instance_from_geometry(mechanism: Mechanism, geometry: GivenGeometry, seed: int = 0) -> Instance:
    """:func:`instance_from_axes` of a :class:`GivenGeometry`."""
    return instance_from_axes(mechanism, geometry.axes, geometry.platform, geometry.home_reading, seed)


#: Joint strings with a compact form (:func:`axes_from_joints`).
COMPACT_FAMILIES = ("UPS", "PUS", "RPS", "PRS", "RUS")
#: The platform-fixed direction (platform coordinates) from which the compact form
#: derives each S joint's second axis: its component ⊥ the S's first axis (generic,
#: so that no S axis meets another joint's axis at home by accident).
S_REFERENCE = (0.48, 0.36, 0.80)


def axes_from_joints(joints: str, base_joints, platform_joints, platform, base_axes=None, rod_length=None,
                     crank_joints=None) -> list:
    """The joint axes at home of a symmetric-design limb family, from joint centres.

    The compact form of a spec (``base_joints``, ``platform_joints``) is expanded
    here to the general form of :func:`instance_from_axes`.  Copy ``c`` has its base
    joint centre ``B_c`` (base coordinates) and its platform joint centre ``S_c``
    (platform coordinates; ``P · S_c`` at home).  With ``e`` the unit vector from
    ``B_c`` to ``P · S_c`` (the leg or rod) and ``a`` the base axis
    (``base_axes[c]``), unstated directions are derived as follows:

    * ``UPS``: U first axis ``a`` (default: horizontal and tangential,
      ``ẑ × B_c``), second ``a × e``; leg ``e`` through ``B_c``; S first axis ``e``.
    * ``PUS``: rail ``a`` (default ``ẑ``) through the carriage's U centre ``B_c``;
      U first axis ``a × e`` (⊥ rail and rod), second axis ⊥ it and the rod; the S
      first axis parallel to the U's second axis through ``S_c``.
    * ``RPS``: R axis ``a`` through ``B_c`` (default: horizontal and ⊥ the leg,
      ``ẑ × e``); leg ``e``; S first axis ``e``.
    * ``PRS``: rail ``a`` (default ``ẑ``) through the carriage ``B_c``; R axis
      ``a × e`` (⊥ rail and rod) through ``B_c``; S first axis parallel to it
      through ``S_c``.
    * ``RUS``: motor axis ``a`` through ``B_c`` (default: horizontal and
      tangential, ``ẑ × B_c``); the U centre at the crank's end at home is
      ``crank_joints[c]`` (base coordinates) and ``e`` runs from it to ``P · S_c``;
      U first axis ``a`` (parallel to the motor axis), second ``a × e``; the S
      first axis parallel to the U's second axis through ``S_c``.

    Every S joint (centre ``S_c``) then gets its second axis along the component ⊥
    its first of the platform direction :data:`S_REFERENCE` and its third along
    first × second (the S's best-conditioned posture).  Axis senses follow these
    formulas (the given ``base_axes`` sense is kept).

    Parameters
    ----------
    joints : str
        One of :data:`COMPACT_FAMILIES`.
    base_joints : array_like, shape (copies, 3)
    platform_joints : array_like, shape (copies, 3)
    platform : array_like, shape (4, 4)
        The platform frame at home.
    base_axes : array_like, shape (copies, 3), optional
    rod_length : float or sequence of float, optional
        ``PUS``/``PRS``/``RUS``: the rod length(s); the home pose must place every
        platform joint at this distance from its carriage (crank) joint (closure at home).
    crank_joints : array_like, shape (copies, 3)
        ``RUS`` only (required): the U centres at home, base coordinates.

    Returns
    -------
    list
        Per copy: the list of ``(point, direction)`` of :func:`instance_from_axes`.

    Raises
    ------
    GivenGeometryError
        ``limb`` is the copy (0-based): a leg of zero length, a base axis along
        the leg or rod, a rod that does not reach its platform joint.
    """
    if joints not in COMPACT_FAMILIES:
        raise SpecError(f"no compact form for {joints!r}; compact forms: {', '.join(COMPACT_FAMILIES)} (give axes instead)")
    P = check_platform_frame(platform)
    B = np.asarray(base_joints, dtype=float)
    S = np.asarray(platform_joints, dtype=float)
    if B.ndim != 2 or B.shape[1] != 3 or S.shape != B.shape:
        raise SpecError(f"base_joints and platform_joints must both be lists of 3-vectors of one length, got {B.shape}, {S.shape}")
    copies = len(B)
    A = None if base_axes is None else np.asarray(base_axes, dtype=float)
    if A is not None and A.shape != B.shape:
        raise SpecError(f"base_axes must have one 3-vector per copy ({copies}), got shape {A.shape}")
    C = None
    if joints == "RUS":
        if crank_joints is None:
            raise SpecError("the compact form of RUS needs crank_joints (the U centres at home)")
        C = np.asarray(crank_joints, dtype=float)
        if C.shape != B.shape:
            raise SpecError(f"crank_joints must have one 3-vector per copy ({copies}), got shape {C.shape}")
    elif crank_joints is not None:
        raise SpecError(f"crank_joints is for RUS limbs, not {joints}")
    rods = None
    if rod_length is not None:
        if joints not in ("PUS", "PRS", "RUS"):
            raise SpecError(f"rod_length is for PUS, PRS and RUS limbs, not {joints}")
        rods = np.broadcast_to(np.asarray(rod_length, dtype=float), (copies,))
    size = max(float(np.max(np.linalg.norm(B, axis=1))), float(np.linalg.norm(P[:3, 3])), 1e-300)
    tol = GEOMETRY_RTOL * size
    ez = np.array([0.0, 0.0, 1.0])
    ref = P[:3, :3] @ _unit(np.array(S_REFERENCE))
    out = []
    for c in range(copies):
        b, s = B[c], P[:3, :3] @ S[c] + P[:3, 3]
        leg = s - (b if C is None else C[c])
        L = float(np.linalg.norm(leg))
        if L <= tol:
            raise GivenGeometryError(c, None, f"the platform joint coincides with the base joint at home (distance {L:.3e} m)",
                                     "platform_joints")
        e = leg / L

        def axis_or(default, what):
            v = default if A is None else A[c]
            nv = float(np.linalg.norm(v))
            if not math.isfinite(nv) or nv < MIN_DIRECTION:
                raise GivenGeometryError(c, 1, f"{what}: zero direction; give base_axes", "base_axes")
            return v / nv

        def across(u, v, what):
            w = np.cross(u, v)
            nw = float(np.linalg.norm(w))
            if nw <= GEOMETRY_ATOL:
                raise GivenGeometryError(c, None, f"{what} (angle {_deg(math.acos(min(1.0, abs(float(u @ v)))))}); "
                                         "no axis can be derived; give base_axes or the general axes form", "base_axes")
            return w / nw

        def spherical(first):
            second = ref - (ref @ first) * first
            if np.linalg.norm(second) <= GEOMETRY_ATOL:
                second = _perp(first)
            second = _unit(second)
            return [(s, first), (s, second), (s, np.cross(first, second))]

        if joints == "UPS":
            tang = np.cross(ez, b)
            a1 = axis_or(tang if np.linalg.norm(tang) > tol else np.array([0.0, 0.0, 0.0]), "U first axis")
            a2 = across(a1, e, "the U first axis lies along the leg")
            axes = [(b, a1), (b, a2), (b, e)] + spherical(e)
        elif joints == "RPS":
            a1 = axis_or(np.cross(ez, e), "R axis")
            axes = [(b, a1), (b, e)] + spherical(e)
        elif joints == "RUS":
            tang = np.cross(ez, b)
            motor = axis_or(tang if np.linalg.norm(tang) > tol else np.array([0.0, 0.0, 0.0]), "motor axis")
            if rods is not None and abs(L - rods[c]) > tol:
                raise GivenGeometryError(
                    c, None, f"the platform does not close at home: the platform joint is {L:.6g} m from the crank's "
                    f"U centre, but rod_length = {rods[c]:.6g} m (deviation {abs(L - rods[c]):.3e} m)", "rod_length"
                )
            u2 = across(motor, e, "the rod lies along the motor axis")
            axes = [(b, motor), (C[c], motor), (C[c], u2)] + spherical(u2)
        else:
            rail = axis_or(ez, "rail")
            if rods is not None and abs(L - rods[c]) > tol:
                raise GivenGeometryError(
                    c, None, f"the platform does not close at home: the platform joint is {L:.6g} m from the carriage "
                    f"joint, but rod_length = {rods[c]:.6g} m (deviation {abs(L - rods[c]):.3e} m)", "rod_length"
                )
            u1 = across(rail, e, "the rod lies along the rail")
            if joints == "PRS":
                axes = [(b, rail), (b, u1)] + spherical(u1)
            else:
                u2 = _unit(np.cross(u1, e))
                axes = [(b, rail), (b, u1), (b, u2)] + spherical(u2)
        out.append([(tuple(float(v) for v in p), tuple(float(v) for v in u)) for p, u in axes])
    return out


def axes_from_json(block: Mapping) -> tuple:
    """``(axes, platform, home_reading)`` from an ``instance`` JSON block
    (:meth:`Instance.to_json`), ready for :func:`instance_from_axes`.

    Without ``home_reading`` in the block, every actuated limb reads 0 at home."""
    if "instance" in block:
        block = block["instance"]
    axes = [[(j["point"], j["direction"]) for j in limb["joints"]] for limb in block["limbs"]]
    acts = [any(j["actuated"] for j in limb["joints"]) for limb in block["limbs"]]
    if "home_reading" in block:
        it = iter(block["home_reading"])
        readings = [next(it) if a else None for a in acts]
    else:
        readings = [0.0 if a else None for a in acts]
    return axes, block["platform"], readings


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
    "ANGLE_BANDS_DEG", "Configuration", "FLOAT", "FloatBackend", "HOME_COND_MAX", "Instance", "LENGTH_RANGE",
    "MAX_HOME_SENSITIVITY",
    "GEOMETRY_ATOL", "GEOMETRY_RTOL", "GivenGeometry", "GivenGeometryError", "axes_from_json", "check_platform_frame",
    "instance_from_axes", "instance_from_geometry", "serial_instance_from_axes", "COMPACT_FAMILIES", "axes_from_joints",
    "LimbInstance", "MPBackend", "PRISMATIC_HOME", "build_instance", "check_configuration", "check_errors",
    "check_joint_vector", "check_limb_index", "check_seed", "errors_per_limb", "float_slots", "inverse_transform",
    "limb_frames", "mdh_matrix", "mp_instance", "tool_matrix",
]
