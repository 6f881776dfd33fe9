"""Beyond the paper: the true identifiable set of an assembled mechanism.

The Eq. (13) test removes parameters that are invisible one at a time; it does
not see parameters that are visible but linearly dependent over every motion the
mechanism can make.  This module measures the truth on a numeric instance:

1. **Rank over the motion** — the identification matrix (platform pose error
   twist per parameter error, actuated joints fixed, passive joints free) stacked
   over sampled configurations, computed twice and independently: (a) from
   symcal's certified minimal model (the Eq. 8 projection) and (b) from the
   complete, redundant POE referee of :class:`~symcal.identification.Referee`.
2. **Truly minimal model** — per limb, the columns kept greedily in preference
   order (encoder offset first, then the paper's identifiable structural errors
   base to end), and how each dropped parameter regroups into kept ones.
3. **Dependencies, decided exactly where possible** — a combination
   ``Σ c_j ξ_j`` is unobservable at every configuration of the *limb* when it
   does no work on the limb's wrench system identically.  symcal solves that as a
   linear system over the exact ring of nominal dimensions
   (:mod:`symcal.exact`): coefficients ``c_j`` may be functions of the
   dimensions.  Dependencies that exist only over the *mechanism's* restricted
   motion are reported as decided numerically, with the singular-value gap.

>>> from symcal.mechanisms import catalog_mechanism
>>> tr = true_rank(catalog_mechanism("3-RPS"), configs=12)
>>> tr.rank == tr.referee_rank, tr.rank
(True, 39)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

from .exact import fnullspace, product_relations, ratio, readable
from .frames import local_frames
from .identifiability import LimbAnalysis, MechanismAnalysis, analyze_limb, analyze_mechanism
from .identification import minimal_selection, stacked_matrix, stacked_rank
from .instance import build_instance, sample_configurations
from .limbs import Limb
from .mechanisms import Mechanism
from .parameters import Parameter
from .resources import stage


@dataclass(frozen=True)
class Dependency:
    """A dropped parameter's regrouping: ``η_dropped`` is seen only through
    ``η_kept + Σ c · η_dropped`` (column relation ``col_dropped = Σ c_k col_kept``)."""

    parameter: str
    combination: dict  # kept name -> coefficient (string)
    decided: str  # "exact" | "numeric"
    how: str

    def __str__(self) -> str:
        rhs = " + ".join(f"({c})*{k}" for k, c in self.combination.items()) or "0"
        return f"{self.parameter} = {rhs}  [{self.how}]"


@dataclass(frozen=True)
class LimbRank:
    """One limb's contribution to the true rank."""

    name: str
    rank: int
    referee_rank: int
    exact_rank: int | None
    columns: tuple  # parameters of model (a) for this limb
    minimal: tuple  # kept parameter names, base to end
    dependent: tuple  # parameters passing Eq. (13) but dropped
    dependencies: tuple  # Dependency


@dataclass(frozen=True)
class TrueRank:
    """The true number of identifiable parameters of an instance."""

    rank: int
    referee_rank: int
    gap: float
    referee_gap: float
    threshold: float
    singular_values: tuple
    limbs: tuple
    instance: object
    configs: int
    precision: str
    gap_mp: float | None = None
    seconds: float = 0.0

    @property
    def agree(self) -> bool:
        return self.rank == self.referee_rank


def model_columns(analysis: LimbAnalysis) -> tuple:
    """Columns of model (a) for a limb: the actuated encoder offset and the
    certified structural errors (passive offsets are design freedoms)."""
    off = (analysis.model.actuated_offset,) if analysis.limb.actuated else ()
    return off + tuple(analysis.check.certified_structural)


def _preference(analysis: LimbAnalysis, cols) -> list[int]:
    paper_ok = [p for p in analysis.model.structural if p not in analysis.unidentifiable]

    def key(k):
        p = cols[k]
        if analysis.limb.is_joint_variable(p):
            return (0, p.sort_key)
        if p in paper_ok:
            return (1, p.sort_key)
        return (2, p.sort_key)

    return sorted(range(len(cols)), key=key)


@lru_cache(maxsize=128)
def limb_dependencies(limb: Limb) -> tuple:
    """Exact limb-level null space of the Eq. (8) projection.

    Columns are :func:`model_columns`; returns ``(columns, basis, rank)`` where
    each basis vector holds exact ring coefficients (polynomials in the nominal
    dimensions) of a combination that does no work on the limb's wrenches at
    every configuration of the limb.

    Computed by :func:`~symcal.exact.product_relations`: the rank is bounded
    from below at random configurations over a prime field, each candidate
    null vector is verified as an identity in all variables, and the basis is
    the reduced-row-echelon one (pivot columns from the left) — it does not
    depend on how it was found."""
    a = analyze_limb(limb)
    cols = model_columns(a)
    L = local_frames(limb)
    R = L.ring
    stage(f"limb {limb.name}: exact dependencies")
    joint_names = {f"s_q{j}" for j in range(1, limb.n + 1)} | {f"c_q{j}" for j in range(1, limb.n + 1)} \
        | {f"q{j}" for j in range(1, limb.n + 1)}
    joint_idx = [i for i, nm in enumerate(R.names) if nm in joint_names]
    basis, rank = product_relations(R, [w.flint_vector() for w in a.wrenches.all],
                                    [L.ferror_twist(p) for p in cols], joint_idx)
    return cols, tuple(tuple(R.from_flint(e) for e in b) for b in basis), rank


def _exact_relation(limb: Limb, kept: list, p: Parameter):
    """Exact coefficients c (strings) with col_p = Σ c_k col_k over the limb's
    motion, or None when no such identity exists.

    The coefficients are ratios of ring elements with their common factors
    cancelled exactly (:func:`~symcal.exact.ratio`), printed as
    :func:`~symcal.exact.readable` does (a cosmetic ``trigsimp`` of short
    expressions).  Cached per limb definition, kept set and parameter."""
    out = _exact_relation_cached(limb, tuple(kept), p)
    return dict(out) if out is not None else None


@lru_cache(maxsize=1024)
def _exact_relation_cached(limb: Limb, kept: tuple, p: Parameter):
    cols, basis, _ = limb_dependencies(limb)
    if not basis:
        return None
    R = local_frames(limb).ring
    fb = [[R.to_flint(e) for e in b] for b in basis]
    idx = {q: i for i, q in enumerate(cols)}
    # find a combination of basis vectors with zero weight outside kept ∪ {p} and non-zero at p
    sub = [q for q in cols if q not in kept and q != p]
    rows = [[b[idx[q]] for b in fb] for q in sub] if sub else []
    if rows:
        lam, _ = fnullspace(R, rows)
    else:
        lam = [[R.fone if i == j else R.fzero for i in range(len(fb))] for j in range(len(fb))]
    for l in lam:
        v = [R.freduce(sum((l[t] * fb[t][i] for t in range(len(fb)) if l[t] != 0), R.fzero)) for i in range(len(cols))]
        cp = v[idx[p]]
        if cp == 0:
            continue
        out = {}
        for q in kept:
            c = v[idx[q]]
            if c != 0:
                out[q.name] = readable(ratio(R, -c, cp))
        return tuple(out.items())
    return None


def true_rank(
    mechanism: Mechanism,
    seed: int = 0,
    configs: int = 20,
    precision: str = "double",
    analysis: MechanismAnalysis | None = None,
    exact_dependencies: bool = True,
    progress=None,
) -> TrueRank:
    """Measure the true identifiable set of ``mechanism`` on a seeded instance.

    Parameters
    ----------
    mechanism : Mechanism
    seed : int
        Picks the numeric instance (:func:`~symcal.instance.build_instance`) and
        the sampled configurations.
    configs : int
        Number of sampled configurations (each contributes 6 rows).
    precision : {"double", "mp"}
        ``"mp"`` recomputes the singular values at 50 digits (slow, decisive gap).
    exact_dependencies : bool
        Decide limb-level dependencies exactly (symbolic in the dimensions).
    progress : callable, optional
        Called with a short message at each stage.
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    analysis = analysis or analyze_mechanism(mechanism)
    say("building the numeric instance")
    inst = build_instance(mechanism, seed=seed)
    say(f"sampling {configs} configurations")
    samples = sample_configurations(inst, configs, seed=seed)
    params = [list(model_columns(a)) for a in analysis.limbs]
    say("model (a): symcal's minimal model")
    stacked = stacked_matrix(inst, samples, params, model="mdh")
    rep_a = stacked_rank(inst, samples, params, model="mdh", stacked=stacked)
    say("model (b): complete POE referee")
    rep_b = stacked_rank(inst, samples, None, model="referee")
    gap_mp = None
    if precision == "mp":
        say("high-precision singular values (mpmath, 50 digits)")
        gap_mp = stacked_rank(inst, samples, params, model="mdh", precision="mp").gap
    projections = stacked[3]
    limbs = []
    for i, a in enumerate(analysis.limbs):
        limb_name = mechanism.limbs[i].name
        say(f"truly minimal set of limb {limb_name}")
        cols = params[i]
        lam = projections[i]
        sel = minimal_selection(lam, cols, _preference(a, cols), rtol=rep_a.threshold)
        kept = [p for p in cols if p in sel.kept]
        dropped = [p for p in cols if p in sel.dropped]
        passing = set(cols) - set(a.unidentifiable_certified)
        dependent = tuple(p.name for p in dropped if p in passing)
        exact_rank = None
        deps = []
        if exact_dependencies:
            _, basis, _ = limb_dependencies(a.limb)
            exact_rank = len(cols) - len(basis)
        for p in dropped:
            if p not in passing:
                continue
            combo = _exact_relation(a.limb, kept, p) if exact_dependencies else None
            if combo is not None:
                deps.append(Dependency(p.name, combo, "exact", "identity at every limb configuration, exact in the dimensions"))
            else:
                coeffs = {k.name: f"{v:.6g}" for k, v in sel.coefficients.get(p, {}).items()}
                deps.append(Dependency(p.name, coeffs, "numeric", f"over the mechanism's motion, gap {rep_a.gap:.1e}"))
        limbs.append(
            LimbRank(
                name=limb_name,
                rank=rep_a.per_limb[i],
                referee_rank=rep_b.per_limb[i],
                exact_rank=exact_rank,
                columns=tuple(cols),
                minimal=tuple(p.name for p in sorted(kept, key=lambda p: p.sort_key)),
                dependent=dependent,
                dependencies=tuple(deps),
            )
        )
    return TrueRank(
        rank=rep_a.rank,
        referee_rank=rep_b.rank,
        gap=rep_a.gap,
        referee_gap=rep_b.gap,
        threshold=rep_a.threshold,
        singular_values=tuple(float(s) for s in rep_a.singular_values),
        limbs=tuple(limbs),
        instance=inst,
        configs=configs,
        precision=precision,
        gap_mp=gap_mp,
        seconds=time.perf_counter() - t0,
    )
