"""Unit wrenches of actuation and constraint a limb imposes on the platform (Eq. 7).

* Constraint wrenches span the wrenches reciprocal to **all** joint twists of the
  limb (``6 − n`` of them for ``n`` independent joints).
* The actuation wrench is reciprocal to every *passive* joint twist but not to
  the actuated one.  It is fixed only modulo the constraint wrenches; symcal
  picks the pure force along the actuated prismatic axis when the span holds one
  (as the paper does), otherwise any element outside the constraint span,
  made a pure force where a constraint couple allows it.

Everything is exact (:mod:`symcal.exact.ring`), in the limb's reference frame ``K_m``
about its origin.  Wrenches are reported up to a positive scale: common
polynomial factors are removed, and a vector whose force (or couple) has a
constant squared norm is normalised to unit length.

>>> from symcal.model.catalog import catalog_limb
>>> ws = limb_wrenches(catalog_limb("RPS"))
>>> [(w.kind, w.screw_type) for w in ws.all]
[('actuation', 'force'), ('constraint', 'force')]
>>> ws.frame, ws.all[0].coordinates()     # force along the leg through the S centre
(3, ('0', '0', '1', '0', '0', '0'))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import sympy as sp

from symcal.errors import SingularError
from symcal.exact.linalg import fnullspace, in_span
from symcal.exact.modular import PRIME
from symcal.exact.ring import TrigRing
from symcal.derive.frames import LocalFrames
from symcal.derive.variety import exact_frames
from symcal.model.limbs import Limb
from symcal.resources import stage


@dataclass(frozen=True)
class LimbWrench:
    """One unit wrench ``(force; moment)`` of a limb, exact, in frame ``K_m``."""

    kind: str  # "actuation" | "constraint"
    screw_type: str  # "force" | "couple" | "screw"
    vector: tuple  # six ring elements (sympy)
    frame: int
    ring: TrigRing
    fvector: tuple = field(default=(), compare=False, repr=False)  # the same, python-flint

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

    def flint_vector(self) -> list:
        """The six entries as python-flint normal forms."""
        return list(self.fvector) if self.fvector else [self.ring.to_flint(e) for e in self.vector]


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
    """``"couple"``, ``"force"`` (zero pitch) or ``"screw"``, decided exactly."""
    w = [R.to_flint(e) for e in w]
    f, m = w[:3], w[3:]
    if all(e == 0 for e in f):
        return "couple"
    return "force" if R.fdot_is_zero(f, m) else "screw"


def _combine(R: TrigRing, coeffs, vectors):
    out = [R.fzero] * 6
    for c, v in zip(coeffs, vectors):
        if c != 0:
            out = [R.freduce(a + c * b) for a, b in zip(out, v)]
    return out


def _couples_in(R: TrigRing, basis):
    """Basis of the couples (zero force) in ``span(basis)``."""
    if not basis:
        return []
    rows = [[b[c] for b in basis] for c in range(3)]
    lam, _ = fnullspace(R, rows)
    out = []
    for l in lam:
        v = _combine(R, l, basis)
        if any(e != 0 for e in v):
            out.append(R.fprimitive(v))
    return out


def _make_pure(R: TrigRing, w, couples):
    """Add a multiple of a couple so that ``w`` becomes a pure force (zero pitch)."""
    if not couples or screw_type(R, w) != "screw":
        return w
    f, m = w[:3], w[3:]
    fm = R.fdot(f, m)
    for c in couples:
        fc = R.fdot(f, c[3:])
        if fc != 0:
            return R.fprimitive([R.freduce(fc * a - fm * b) for a, b in zip(w, c)])
    return w


def _normalise(R: TrigRing, w):
    w = R.fprimitive(w)
    part = w[:3] if any(e != 0 for e in w[:3]) else w[3:]
    v0, v1 = R.values(part, 0), R.values(part, 1)
    if v0 is not None and v1 is not None and sum(a * a for a in v0) % PRIME != sum(a * a for a in v1) % PRIME:
        return w  # |part|² takes two values: not a constant, nothing to normalise
    n2 = R.fdot(part, part)
    if n2 != 0 and n2.is_constant():
        c = n2.leading_coefficient()
        root = sp.sqrt(sp.Rational(int(c.p), int(c.q)))
        if root.is_Rational:
            inv = R.fconst(1 / root)
            w = [R.freduce(e * inv) for e in w]
    return w


def _purify(R: TrigRing, basis):
    """A basis of the same span made of couples and, where possible, pure forces."""
    couples = _couples_in(R, basis)
    chosen = list(couples)
    for b in basis:
        stage("constraint wrenches")
        if not in_span(R, chosen, b):
            chosen.append(b)
    out = [_normalise(R, c) for c in couples]
    for b in chosen[len(couples):]:
        out.append(_normalise(R, _make_pure(R, b, couples)))
    return out


@lru_cache(maxsize=256)
def limb_wrenches(limb: Limb) -> WrenchSystem:
    """Derive the wrench system of Eq. (7) for a limb, exactly.

    The null spaces are computed by :func:`~symcal.exact.linalg.fnullspace`
    (fraction-free elimination on half-angle numerators, pivot rows chosen
    modulo a prime, every other row verified exactly), so each wrench is the
    canonical representative of its direction: the result does not depend on
    how it was computed.

    Raises
    ------
    SingularError
        If the joint twists are dependent at every configuration, or the
        actuated joint's twist lies in the span of the passive ones (the
        actuator then drives no platform motion).
    """
    L: LocalFrames = exact_frames(limb)
    R = L.ring
    stage(f"limb {limb.name}: wrenches")
    twists = {j: L.fjoint_twist(j) for j in range(1, limb.n + 1)}
    C, rank_all = fnullspace(R, [twists[j] for j in range(1, limb.n + 1)])
    if rank_all < limb.n:
        raise SingularError(
            f"{limb.name}: the {limb.n} joint twists span only {rank_all} dimensions at every configuration "
            f"(redundant joints)"
        )
    constraints = _purify(R, C)
    actuation = None
    if limb.actuated:
        V, rank_p = fnullspace(R, [twists[j] for j in limb.passive])
        if len(V) != len(C) + 1:
            raise SingularError(f"{limb.name}: the actuated joint {limb.actuated} is dependent on the passive joints")
        a = limb.actuated
        cand = None
        if limb.kinds[a - 1] == "P":
            w = L.faxis(a, "w")
            rows = []
            for comp in range(3):
                rows.append([R.fcross(v[:3], w)[comp] for v in V])
            lam, _ = fnullspace(R, rows)
            for l in lam:
                x = _combine(R, l, V)
                if any(e != 0 for e in x[:3]):
                    cand = x
                    break
        if cand is None:
            cand = next(v for v in V if not in_span(R, C, v))
        couples = [c for c in constraints if screw_type(R, c) == "couple"]
        actuation = _normalise(R, _make_pure(R, cand, couples))

    def mk(kind, v):
        return LimbWrench(kind, screw_type(R, v), tuple(R.from_flint(e) for e in v), L.m, R, tuple(v))

    return WrenchSystem(
        limb=limb,
        actuation=mk("actuation", actuation) if actuation else None,
        constraints=tuple(mk("constraint", c) for c in constraints),
        frame=L.m,
        joint_rank=rank_all,
    )
