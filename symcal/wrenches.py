"""Unit wrenches of actuation and constraint a limb imposes on the platform (Eq. 7).

* Constraint wrenches span the wrenches reciprocal to **all** joint twists of the
  limb (``6 − n`` of them for ``n`` independent joints).
* The actuation wrench is reciprocal to every *passive* joint twist but not to
  the actuated one.  It is fixed only modulo the constraint wrenches; symcal
  picks the pure force along the actuated prismatic axis when the span holds one
  (as the paper does), otherwise any element outside the constraint span,
  made a pure force where a constraint couple allows it.

Everything is exact (:mod:`symcal.exact`), in the limb's reference frame ``K_m``
about its origin.  Wrenches are reported up to a positive scale: common
polynomial factors are removed, and a vector whose force (or couple) has a
constant squared norm is normalised to unit length.

>>> from symcal.limbs import catalog_limb
>>> ws = limb_wrenches(catalog_limb("RPS"))
>>> [(w.kind, w.screw_type) for w in ws.all]
[('actuation', 'force'), ('constraint', 'force')]
>>> ws.frame, ws.all[0].coordinates()     # force along the leg through the S centre
(3, ('0', '0', '1', '0', '0', '0'))
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from .errors import SingularError
from .exact import TrigRing, in_span, nullspace
from .frames import LocalFrames, local_frames
from .limbs import Limb


@dataclass(frozen=True)
class LimbWrench:
    """One unit wrench ``(force; moment)`` of a limb, exact, in frame ``K_m``."""

    kind: str  # "actuation" | "constraint"
    screw_type: str  # "force" | "couple" | "screw"
    vector: tuple  # six ring elements
    frame: int
    ring: TrigRing

    def coordinates(self) -> tuple[str, ...]:
        """Plücker (ray) coordinates as strings, in ``K_m`` about its origin."""
        return tuple(str(e) for e in self.as_exprs())

    def as_exprs(self) -> tuple:
        return tuple(self.ring.to_expr(e) for e in self.vector)

    def as_matrix(self) -> sp.Matrix:
        return sp.Matrix(self.as_exprs())

    @property
    def force_part(self):
        return list(self.vector[:3])

    @property
    def moment(self):
        return list(self.vector[3:])


@dataclass(frozen=True)
class WrenchSystem:
    """Actuation and constraint wrenches of one limb (Eq. 7)."""

    limb: Limb
    actuation: LimbWrench | None
    constraints: tuple
    frame: int
    joint_rank: int

    @property
    def all(self) -> tuple:
        """``W_i = [W_a, W_c]`` in the paper's order."""
        return ((self.actuation,) if self.actuation else ()) + tuple(self.constraints)


def screw_type(R: TrigRing, w) -> str:
    f, m = w[:3], w[3:]
    if all(e == 0 for e in f):
        return "couple"
    return "force" if R.is_zero(R.dot(f, m)) else "screw"


def _combine(R: TrigRing, coeffs, vectors):
    out = [R.zero] * 6
    for c, v in zip(coeffs, vectors):
        if c != 0:
            out = [R.reduce(a + c * b) for a, b in zip(out, v)]
    return out


def _couples_in(R: TrigRing, basis):
    """Basis of the couples (zero force) in ``span(basis)``."""
    if not basis:
        return []
    rows = [[b[c] for b in basis] for c in range(3)]
    lam, _ = nullspace(R, rows)
    out = []
    for l in lam:
        v = _combine(R, l, basis)
        if any(e != 0 for e in v):
            out.append(R.primitive(v))
    return out


def _make_pure(R: TrigRing, w, couples):
    """Add a multiple of a couple so that ``w`` becomes a pure force (zero pitch)."""
    if screw_type(R, w) != "screw":
        return w
    f, m = w[:3], w[3:]
    fm = R.dot(f, m)
    for c in couples:
        fc = R.dot(f, c[3:])
        if fc != 0:
            return R.primitive([R.reduce(fc * a - fm * b) for a, b in zip(w, c)])
    return w


def _normalise(R: TrigRing, w):
    w = R.primitive(w)
    part = w[:3] if any(e != 0 for e in w[:3]) else w[3:]
    n2 = R.dot(part, part)
    if n2 != 0 and n2.is_ground:
        val = sp.Rational(n2.LC.numerator, n2.LC.denominator)
        root = sp.sqrt(val)
        if root.is_Rational:
            w = [R.reduce(e * R.const(1 / root)) for e in w]
    return w


def _purify(R: TrigRing, basis):
    """A basis of the same span made of couples and, where possible, pure forces."""
    couples = _couples_in(R, basis)
    chosen = list(couples)
    for b in basis:
        if not in_span(R, chosen, b):
            chosen.append(b)
    out = [_normalise(R, c) for c in couples]
    for b in chosen[len(couples):]:
        out.append(_normalise(R, _make_pure(R, b, couples)))
    return out


@lru_cache(maxsize=256)
def limb_wrenches(limb: Limb) -> WrenchSystem:
    """Derive the wrench system of Eq. (7) for a limb, exactly.

    Raises
    ------
    SingularError
        If the joint twists are dependent at every configuration, or the
        actuated joint's twist lies in the span of the passive ones (the
        actuator then drives no platform motion).
    """
    L: LocalFrames = local_frames(limb)
    R = L.ring
    twists = {j: L.joint_twist(j) for j in range(1, limb.n + 1)}
    C, rank_all = nullspace(R, [twists[j] for j in range(1, limb.n + 1)])
    if rank_all < limb.n:
        raise SingularError(
            f"{limb.name}: the {limb.n} joint twists span only {rank_all} dimensions at every configuration "
            f"(redundant joints)"
        )
    constraints = _purify(R, C)
    actuation = None
    if limb.actuated:
        V, rank_p = nullspace(R, [twists[j] for j in limb.passive])
        if len(V) != len(C) + 1:
            raise SingularError(f"{limb.name}: the actuated joint {limb.actuated} is dependent on the passive joints")
        a = limb.actuated
        cand = None
        if limb.kinds[a - 1] == "P":
            w = L.axis(a, "w")
            rows = []
            for comp in range(3):
                rows.append([R.cross(v[:3], w)[comp] for v in V])
            lam, _ = nullspace(R, rows)
            for l in lam:
                x = _combine(R, l, V)
                if any(e != 0 for e in x[:3]):
                    cand = x
                    break
        if cand is None:
            cand = next(v for v in V if not in_span(R, C, v))
        couples = [c for c in constraints if screw_type(R, c) == "couple"]
        actuation = _normalise(R, _make_pure(R, cand, couples))
    mk = lambda kind, v: LimbWrench(kind, screw_type(R, v), tuple(v), L.m, R)
    return WrenchSystem(
        limb=limb,
        actuation=mk("actuation", actuation) if actuation else None,
        constraints=tuple(mk("constraint", c) for c in constraints),
        frame=L.m,
        joint_rank=rank_all,
    )
