"""Exact limb-level dependencies: which combinations of a limb's model columns do no work on
its wrenches at every configuration of the limb, decided over the exact ring of nominal
dimensions (:mod:`symcal.exact.ring`), and the exact regrouping of a dropped parameter onto
kept ones.  :func:`~symcal.rank.true_rank.true_rank` reports them beside its numeric rank.
"""

from __future__ import annotations

from functools import lru_cache

from symcal.exact.linalg import fnullspace
from symcal.exact.relations import product_relations, ratio, readable
from symcal.derive.variety import exact_frames
from symcal.derive.identifiability import LimbAnalysis, analyze_limb
from symcal.model.limbs import Limb
from symcal.model.parameters import Parameter
from symcal.resources import stage


def model_columns(analysis: LimbAnalysis) -> tuple:
    """Columns of model (a) for a limb: the actuated encoder offset and the
    certified structural errors (passive offsets are design freedoms)."""
    off = (analysis.model.actuated_offset,) if analysis.limb.actuated else ()
    return off + tuple(analysis.check.certified_structural)


@lru_cache(maxsize=128)
def limb_dependencies(limb: Limb) -> tuple:
    """Exact limb-level null space of the Eq. (8) projection.

    Columns are :func:`model_columns`; returns ``(columns, basis, rank)`` where
    each basis vector holds exact ring coefficients (polynomials in the nominal
    dimensions) of a combination that does no work on the limb's wrenches at
    every configuration of the limb.

    Computed by :func:`~symcal.exact.relations.product_relations`: the rank is bounded
    from below at random configurations over a prime field, each candidate
    null vector is verified as an identity in all variables, and the basis is
    the reduced-row-echelon one (pivot columns from the left) — it does not
    depend on how it was found."""
    a = analyze_limb(limb)
    cols = model_columns(a)
    L = exact_frames(limb)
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
    cancelled exactly (:func:`~symcal.exact.relations.ratio`), printed as
    :func:`~symcal.exact.relations.readable` does (a cosmetic ``trigsimp`` of short
    expressions).  Cached per limb definition, kept set and parameter."""
    out = _exact_relation_cached(limb, tuple(kept), p)
    return dict(out) if out is not None else None


@lru_cache(maxsize=1024)
def _exact_relation_cached(limb: Limb, kept: tuple, p: Parameter):
    cols, basis, _ = limb_dependencies(limb)
    if not basis:
        return None
    R = exact_frames(limb).ring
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


__all__ = ["model_columns", "limb_dependencies"]
