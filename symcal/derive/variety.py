"""Conditions held by the mechanism, not the limb: the variety of a limb's joint values.

The paper's Eq. (13) test, and symcal's exact decisions, run over every
configuration of the *free* limb.  Some mechanisms keep a limb on a smaller set:

* **held conditions** (spec key ``held``): in Tsai's translational 3-UPU the
  platform U's outer axis stays parallel to the base U's outer axis
  (``w1 = w5``) only because the closure keeps it so;
* **a translational platform** (spec key ``motion = "translational"``): every
  limb's end frame keeps its orientation.

Both are turned into *relations* among the limb's revolute joint variables,

    q_b = κ + Σ_a c_a q_a,      c_a = ±1,

derived here, never written by hand, and then verified as identities:

1. a held condition ``w_i = w_k`` (or ``⊥``) between non-adjacent axes: the
   relation ``q_b = κ ± q_a`` (or ``q_b = κ ± q_a ± q_a'``) between the revolute
   joints strictly between ``i`` and ``k`` that makes ``w_i · w_k − 1`` (or
   ``w_i · w_k``) zero in the exact ring, with ``κ`` a multiple of 90°
   (the first one in a fixed search order; none: :class:`ContradictionError`);
2. a translational platform: on the variety so far, the *effective* angular
   velocity of each independent revolute joint ``a`` is
   ``Ω_a = w_a + Σ_b (∂q_b/∂q_a) w_b`` (base frame ``K_0``, exact).  Joints
   whose ``Ω`` are identically equal or opposite form a class; in each class the
   last joint is made dependent, ``q_b = κ_b − Σ s_a q_a`` (``s_a = ±1`` the
   sense), with ``κ_b`` a new *symbolic* angle (any constant: the variety through
   any home).  Then the end frame's orientation in ``K_0`` must be free of
   every joint variable, exactly; otherwise the limb cannot translate its
   platform and the claim is refused (:class:`SpecError`, one line naming it).

The exact tests (wrenches, Eq. 13, the exact dependencies) then run in the
ring of the independent joint variables, the nominal dimensions and the
``κ``'s (:func:`variety_frames`, used through
:func:`exact_frames`).  A verdict is an identity on the whole
component of the variety described by the relations — exact — and holds for
the mechanism as far as its closure keeps the limb on that component (the
numeric motion check, :func:`symcal.numeric.motion.check_motion`, confirms it on the instance).

>>> from symcal.model.limbs import Limb
>>> upu = Limb.define("UPU", 3, ["w1 perp w2", "w2 perp w3", "w3 perp w4", "w4 = w2", "w4 perp w5"],
...                   {"a2": 0, "d2": 0, "a3": 0, "d4": 0}, held=["w1 = w5"], motion="translational")
>>> [str(r) for r in limb_variety(upu).relations]
['q4 = 0 deg - q2', 'q5 = k5 - q1']
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

from symcal.errors import ContradictionError, SpecError
from symcal.exact.ring import TrigRing
from symcal.derive.frames import LocalFrames, frame_variables, local_frames
from symcal.model.limbs import Condition, Limb

if TYPE_CHECKING:
    import numpy as np

#: Candidate constant offsets of a held relation (degrees).
_KAPPA = (0, 90, 180, 270)
_CS = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}


@dataclass(frozen=True)
class Relation:
    """``q_b = κ + Σ_a c_a q_a`` on the variety.

    Attributes
    ----------
    dependent : int
        ``b`` (1-based revolute joint).
    terms : tuple of (int, int)
        ``(a, c_a)`` with ``c_a = ±1``, independent joints.
    offset_deg : int or None
        ``κ`` in degrees (a multiple of 90) when a held condition fixes it.
    offset_name : str or None
        The symbolic angle ``κ`` otherwise (``k{b}``): any constant.
    why : str
        What the relation comes from.
    """

    dependent: int
    terms: tuple
    offset_deg: int | None
    offset_name: str | None
    why: str

    def __str__(self) -> str:
        k = f"{self.offset_deg} deg" if self.offset_name is None else self.offset_name
        rhs = k
        for a, c in self.terms:
            rhs += f" {'+' if c > 0 else '-'} q{a}"
        return f"q{self.dependent} = {rhs}"

    def cos_sin(self, R: TrigRing):
        """``(cos q_b, sin q_b)`` in the ring of the independent variables (flint)."""
        if self.offset_name is None:
            c0, s0 = _CS[self.offset_deg % 360]
            c, s = R.fconst(c0), R.fconst(s0)
        else:
            c, s = R.fcos(self.offset_name), R.fsin(self.offset_name)
        for a, k in self.terms:
            ca, sa = R.fcos(f"q{a}"), k * R.fsin(f"q{a}")
            c, s = R.freduce(c * ca - s * sa), R.freduce(s * ca + c * sa)
        return c, s

    def value(self, home) -> float:
        """``κ + Σ c_a q_a`` at joint values ``home`` (``κ`` numeric only)."""
        import numpy as np  # on first use: `import symcal` loads no numpy (the CLI limits BLAS threads first)

        return float(np.deg2rad(self.offset_deg) + sum(c * home[a - 1] for a, c in self.terms))

    def to_json(self) -> dict:
        return {"relation": str(self), "dependent": self.dependent, "terms": [list(t) for t in self.terms],
                "offset_deg": self.offset_deg, "offset": self.offset_name, "why": self.why}


@dataclass(frozen=True)
class Variety:
    """The relations that keep a limb on the configurations its mechanism allows."""

    limb: Limb
    relations: tuple

    @property
    def dependent(self) -> tuple:
        return tuple(r.dependent for r in self.relations)

    def home(self, home) -> np.ndarray:
        """Home joint values on the variety: each dependent joint whose offset is
        fixed (a held condition) gets ``κ + Σ c_a q_a``; a symbolic offset takes
        the drawn value (any constant is on the variety)."""
        import numpy as np  # on first use, as in Relation.value

        h = np.array(home, dtype=float)
        for r in self.relations:
            if r.offset_name is None:
                v = r.value(h)
                h[r.dependent - 1] = float(np.arctan2(np.sin(v), np.cos(v)))
        return h


def offset_values(limb: Limb, home) -> dict:
    """The symbolic offsets ``κ`` of the limb's relations at joint values ``home``:
    ``{"k5": q5 − Σ c_a q_a, ...}`` (radians); empty for a limb without a variety."""
    if not limb.has_variety:
        return {}
    out = {}
    for r in limb_variety(limb).relations:
        if r.offset_name:
            out[r.offset_name] = float(home[r.dependent - 1] - sum(c * home[a - 1] for a, c in r.terms))
    return out


def _frames(limb: Limb, relations, m: int = 0) -> LocalFrames:
    angles, lengths = frame_variables(limb, relations)
    return LocalFrames(limb, m, ring=TrigRing(angles, lengths), relations=relations)


def _axis(L: LocalFrames, k: int) -> list:
    return L.faxis(k, "w")


def _held_holds(limb: Limb, relations, cond: Condition) -> bool:
    L = _frames(limb, relations)
    R = L.ring
    dot = R.freduce(R.fdot(_axis(L, cond.i), _axis(L, cond.k)))
    target = R.fzero if cond.kind == "perp" else R.fone
    return R.freduce(dot - target) == 0


def _held_relation(limb: Limb, relations: list, cond: Condition) -> Relation | None:
    dependent = {r.dependent for r in relations}
    used = {a for r in relations for a, _ in r.terms}
    between = [j for j in range(cond.i + 1, cond.k) if 1 <= j <= limb.n and limb.kinds[j - 1] == "R" and j not in dependent]
    for size in (1, 2):
        for b in reversed(between):
            if b in used:
                continue
            others = [a for a in between if a != b]
            for A in itertools.combinations(others, size):
                for signs in itertools.product((-1, 1), repeat=size):
                    for kappa in _KAPPA:
                        r = Relation(b, tuple(zip(A, signs)), kappa, None, f"held '{cond.ascii}'")
                        if _held_holds(limb, relations + [r], cond):
                            return r
    return None


def _free_of_joints(R: TrigRing, polys) -> bool:
    idx = [k for k, nm in enumerate(R.names) if nm.startswith(("s_q", "c_q")) or (nm.startswith("q") and nm[1:].isdigit())]
    for p in polys:
        degs = p.degrees()
        if any(degs[k] for k in idx):
            return False
    return True


def _translational_relations(limb: Limb, relations: list) -> list:
    L = _frames(limb, relations)
    R = L.ring
    dependent = {r.dependent: r for r in relations}
    indep = [j for j in range(1, limb.n + 1) if limb.kinds[j - 1] == "R" and j not in dependent]
    omega = {}
    for a in indep:
        w = list(_axis(L, a))
        for b, r in dependent.items():
            for t, c in r.terms:
                if t == a:
                    wb = _axis(L, b)
                    w = [x + c * y for x, y in zip(w, wb)]
        omega[a] = [R.freduce(x) for x in w]
    live = [a for a in indep if any(x != 0 for x in omega[a])]
    classes: list[list] = []
    for a in live:
        for cl in classes:
            ref = omega[cl[0][0]]
            if all(R.freduce(x - y) == 0 for x, y in zip(omega[a], ref)):
                cl.append((a, 1))
                break
            if all(R.freduce(x + y) == 0 for x, y in zip(omega[a], ref)):
                cl.append((a, -1))
                break
        else:
            classes.append([(a, 1)])
    used = {a for r in relations for a, _ in r.terms}
    out = []
    for cl in classes:
        if len(cl) < 2:
            continue
        b, sb = cl[-1]
        if b in used:
            raise SpecError(
                f"limb {limb.name}: motion 'translational': joint {b} is both independent in a held relation and "
                f"dependent here (nested relations are not supported yet)"
            )
        # Ω_b (dq_b + Σ s_a dq_a) = 0 with s_a = sense of a relative to b
        terms = tuple((a, -(s * sb)) for a, s in cl[:-1])
        out.append(Relation(b, terms, None, f"k{b}", "translational: the end frame keeps its orientation"))
    return out


@lru_cache(maxsize=256)
def limb_variety(limb: Limb) -> Variety:
    """Derive and verify the relations of ``limb``'s variety (module docstring).

    Raises
    ------
    ContradictionError
        A held condition cannot be met by any candidate relation.
    SpecError
        ``motion = "translational"`` and the limb's end-frame orientation cannot
        be made constant: the limb cannot keep its platform's orientation.
    """
    relations: list = []
    for cond in limb.held:
        if _held_holds(limb, relations, cond):
            raise SpecError(
                f"limb {limb.name}: held condition '{cond.ascii}' already holds at every configuration of the free limb; "
                f"make it a condition of the limb"
            )
        r = _held_relation(limb, relations, cond)
        if r is None:
            between = [j for j in range(cond.i + 1, cond.k) if 1 <= j <= limb.n and limb.kinds[j - 1] == "R"]
            raise ContradictionError(
                f"limb {limb.name}: held condition '{cond.ascii}' cannot be met by a relation q_b = k +/- q_a "
                f"(+/- q_a') among the revolute joints {', '.join(map(str, between)) or '(none)'} between the axes"
            )
        relations.append(r)
    if limb.motion == "translational":
        relations += _translational_relations(limb, relations)
        L = _frames(limb, relations)
        O = [L.fposes[limb.n + 2][r][c] for r in range(3) for c in range(3)]
        if not _free_of_joints(L.ring, O):
            raise SpecError(
                f"limb {limb.name}: motion 'translational' is refused: the limb's end-frame orientation is not constant "
                f"on any variety of its parallel revolute axes (relations found: "
                f"{'; '.join(map(str, relations)) or 'none'})"
            )
    return Variety(limb, tuple(relations))


@lru_cache(maxsize=256)
def variety_frames(limb: Limb) -> LocalFrames:
    """:class:`~symcal.derive.frames.LocalFrames` on the limb's variety, in the reference
    frame whose joint twists are smallest (as :func:`~symcal.derive.frames.local_frames`)."""
    rel = limb_variety(limb).relations
    angles, lengths = frame_variables(limb, rel)
    R = TrigRing(angles, lengths)
    best = None
    for m in range(1, limb.n + 2):
        L = LocalFrames(limb, m, ring=R, relations=rel)
        size = sum(len(e) for j in range(1, limb.n + 1) for e in L.fjoint_twist(j))
        if best is None or (size, m) < best[0]:
            best = ((size, m), L)
    return best[1]


def exact_frames(limb: Limb) -> LocalFrames:
    """The frames on which the exact wrench and Eq. (13) decisions are made: the
    free limb's (:func:`~symcal.derive.frames.local_frames`), or, for a limb whose conditions are held
    by the mechanism (``limb.has_variety``), the frames on that variety
    (:func:`variety_frames`)."""
    if not limb.has_variety:
        return local_frames(limb)
    return variety_frames(limb)


__all__ = ["Relation", "Variety", "exact_frames", "limb_variety", "variety_frames", "offset_values"]
