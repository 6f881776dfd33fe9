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
:func:`symcal.derive.frames.exact_frames`).  A verdict is an identity on the whole
component of the variety described by the relations — exact — and holds for
the mechanism as far as its closure keeps the limb on that component (the
numeric motion check, :func:`check_motion`, confirms it on the instance).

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

import numpy as np

from symcal.errors import ContradictionError, GeometryError, SpecError
from symcal.exact.ring import TrigRing
from symcal.figures import resolved_gap
from symcal.derive.frames import LocalFrames, frame_variables
from symcal.model.limbs import Condition, Limb

#: Candidate constant offsets of a held relation (degrees).
_KAPPA = (0, 90, 180, 270)
_CS = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}
#: A translational platform keeps its orientation to this (max |R − R_home|) on the instance.
ORIENTATION_TOL = 1e-9
#: A planar platform stays in its plane to this (metres, radians).
PLANAR_TOL = 1e-9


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


#: A given machine's home must satisfy a held relation's fixed offset to this (radians).
HOME_ANGLE_TOL = 1e-7


def check_home_on_variety(instance, where: str = "") -> None:
    """A given geometry's home must lie on the component of the variety that the
    exact analysis uses: every relation whose offset a held condition fixes,
    ``q_b − Σ c_a q_a = κ`` (mod 360°), within :data:`HOME_ANGLE_TOL` at home.

    Raises
    ------
    GeometryError
        One line naming the limb, the relation and the measured value.
    """
    where = f"{where}: " if where else ""
    for li in instance.limbs:
        if not li.limb.has_variety:
            continue
        for r in limb_variety(li.limb).relations:
            if r.offset_name is not None:
                continue
            v = li.home[r.dependent - 1] - sum(c * li.home[a - 1] for a, c in r.terms)
            dev = abs(float(np.arctan2(np.sin(v - np.deg2rad(r.offset_deg)), np.cos(v - np.deg2rad(r.offset_deg)))))
            if not dev <= HOME_ANGLE_TOL:
                raise GeometryError(
                    f"{where}limb {li.limb.name}: the home does not satisfy {r.why} ({r}): it is off by "
                    f"{np.rad2deg(dev):.3g} deg (tolerance {HOME_ANGLE_TOL:g} rad)"
                )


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


# --------------------------------------------------------------------------------------
# The numeric check of a claimed motion
# --------------------------------------------------------------------------------------

def platform_poses(instance, samples) -> np.ndarray:
    """Platform poses ``(K, 4, 4)`` of sampled configurations (through limb 1)."""
    from symcal.numeric.kinematics import limb_fk

    K = samples[0].shape[0]
    return np.array([limb_fk(instance, 0, samples[0][k]) for k in range(K)])


def check_motion(instance, motion: str, samples, where: str = "") -> dict:
    """Check a claimed platform motion on the numeric instance.

    Parameters
    ----------
    instance : Instance
    motion : {"translational", "planar"}
    samples : list of ndarray, shape (K, n_i) each
        Closed configurations (:class:`~symcal.numeric.sampling.ConfigurationSampler`).

    Returns
    -------
    dict
        ``motion``, ``configurations``, ``deviation`` (the largest measured
        deviation: ``max |R_k − R_home|`` for translational; for planar the
        largest of the rotation axes' deviation from the plane normal and the
        displacements' distance from the plane) and ``tolerance``.

    Raises
    ------
    GeometryError
        One line naming the claim when it fails on the instance.
    """
    where = f"{where}: " if where else ""
    P0 = instance.platform
    T = platform_poses(instance, samples)
    if motion == "translational":
        dev = float(np.max(np.abs(T[:, :3, :3] - P0[:3, :3]))) if len(T) else 0.0
        if not dev <= ORIENTATION_TOL:
            raise GeometryError(
                f"{where}motion 'translational' does not hold on the instance: the platform orientation changes by "
                f"{dev:.3e} over {len(T)} sampled configurations (tolerance {ORIENTATION_TOL:g})"
            )
        return {"motion": motion, "configurations": len(T), "deviation": dev, "tolerance": ORIENTATION_TOL}
    if motion == "planar":
        from scipy.spatial.transform import Rotation

        rel = [P0[:3, :3].T @ t[:3, :3] for t in T]
        vecs = [Rotation.from_matrix(r).as_rotvec() for r in rel]
        big = max(vecs, key=np.linalg.norm) if vecs else None
        if big is None or np.linalg.norm(big) < 1e-6:
            raise GeometryError(f"{where}motion 'planar': the platform does not rotate over the sampled configurations")
        n_local = big / np.linalg.norm(big)
        n = P0[:3, :3] @ n_local
        dev = 0.0
        for v, t in zip(vecs, T):
            th = np.linalg.norm(v)
            if th > 1e-6:
                dev = max(dev, float(np.linalg.norm(np.cross(v / th, n_local))))
            dev = max(dev, abs(float(np.dot(t[:3, 3] - P0[:3, 3], n))))
        if not dev <= PLANAR_TOL:
            raise GeometryError(
                f"{where}motion 'planar' does not hold on the instance: the platform leaves its plane (or turns about "
                f"another axis) by {dev:.3e} over {len(T)} sampled configurations (tolerance {PLANAR_TOL:g})"
            )
        return {"motion": motion, "configurations": len(T), "deviation": dev, "tolerance": PLANAR_TOL,
                "normal": [float(x) for x in n]}
    raise SpecError(f"motion must be 'translational' or 'planar', got {motion!r}")


def in_plane_rows(A, normal) -> np.ndarray:
    """The in-plane components of stacked identification matrices.

    Parameters
    ----------
    A : ndarray, shape (6K, C)
        Blocks of 6 rows per configuration: the platform error twist ``(δp; δω)``
        about the platform point, base coordinates (:func:`~symcal.rank.identification.stacked_matrix`).
    normal : array_like, shape (3,)
        The plane's unit normal in the base frame.

    Returns
    -------
    ndarray, shape (3K, C)
        Per configuration ``(δp · e1, δp · e2, δω · n)`` with ``e1, e2, n`` a right-handed
        orthonormal frame (3-component planar twists).
    """
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    K = A.shape[0] // 6
    out = np.empty((3 * K, A.shape[1]))
    for k in range(K):
        blk = A[6 * k: 6 * k + 6]
        out[3 * k] = e1 @ blk[:3]
        out[3 * k + 1] = e2 @ blk[:3]
        out[3 * k + 2] = n @ blk[3:]
    return out


def in_plane_rank(A, B, normal, compare: int, rtol: float) -> dict:
    """Rank of the in-plane part of both stacked matrices (symcal's model ``A`` and
    the referee's ``B``), on all their configurations and on the first ``compare``
    (the rank must not grow between the two: then it is saturated).

    Returns
    -------
    dict
        ``rank``, ``referee_rank``, ``gap`` (σ_r/σ_{r+1} of the model as double precision
        resolves it, :func:`~symcal.figures.resolved_gap`; None at full column rank),
        ``configurations``, ``configurations_compared``, ``saturated``.
    """
    out = {}
    for key, M in (("rank", A), ("referee_rank", B)):
        X = in_plane_rows(M, normal)
        ranks = []
        for rows in (X, X[: 3 * compare]):
            s = np.linalg.svd(rows, compute_uv=False)
            r = int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0
            ranks.append((r, s))
        out[key] = ranks[0][0]
        out[key + "_compared"] = ranks[1][0]
        if key == "rank":
            r, s = ranks[0]
            out["gap"] = float(resolved_gap(s, r, X.shape)) if 0 < r < len(s) else None
    K = A.shape[0] // 6
    sat = out["rank"] == out["rank_compared"] and out["referee_rank"] == out["referee_rank_compared"] \
        and 3 * compare >= out["rank"] + 3
    return {"rank": out["rank"], "referee_rank": out["referee_rank"], "gap": out["gap"], "configurations": K,
            "configurations_compared": compare, "saturated": bool(sat)}


def check_held(instance, samples, where: str = "") -> dict | None:
    """Check every limb's held conditions on the numeric instance, over sampled
    configurations: ``|w_i · w_k − 1|`` (parallel, same sense) or ``|w_i · w_k|``
    (perpendicular) at most :data:`ORIENTATION_TOL`.

    Returns
    -------
    dict or None
        ``conditions`` (how many were checked), ``configurations``, ``deviation``
        (the largest), ``tolerance``; None when no limb has held conditions.

    Raises
    ------
    GeometryError
        One line naming the limb and the condition that the closure does not hold.
    """
    from symcal.numeric.instance import FLOAT, limb_frames

    where = f"{where}: " if where else ""
    K = samples[0].shape[0] if samples else 0
    worst, count = 0.0, 0
    for i, li in enumerate(instance.limbs):
        if not li.limb.held:
            continue
        for k in range(K):
            F = limb_frames(li, samples[i][k], {}, FLOAT)
            for c in li.limb.held:
                d = float(np.dot(F[c.i][:3, 2], F[c.k][:3, 2]))
                dev = abs(d) if c.kind == "perp" else abs(d - 1.0)
                if not dev <= ORIENTATION_TOL:
                    raise GeometryError(
                        f"{where}limb {li.limb.name}: held condition '{c.ascii}' does not hold on the instance: "
                        f"deviation {dev:.3e} at sampled configuration {k + 1} (tolerance {ORIENTATION_TOL:g})"
                    )
                worst = max(worst, dev)
        count += len(li.limb.held)
    if count == 0:
        return None
    return {"conditions": count, "configurations": K, "deviation": worst, "tolerance": ORIENTATION_TOL}


__all__ = ["Relation", "Variety", "limb_variety", "variety_frames", "check_motion", "check_held", "platform_poses",
           "in_plane_rows", "in_plane_rank", "offset_values", "check_home_on_variety", "HOME_ANGLE_TOL",
           "ORIENTATION_TOL", "PLANAR_TOL"]
