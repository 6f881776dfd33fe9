"""Beyond the paper: the true identifiable set of an assembled mechanism.

The Eq. (13) test removes parameters that are invisible one at a time; it does
not see parameters that are visible but linearly dependent over every motion the
mechanism can make.  This module measures the truth on a numeric instance:

1. **Rank over the motion** — the identification matrix (platform pose error
   twist per parameter error, actuated joints fixed, passive joints free) stacked
   over sampled configurations, computed twice and independently: (a) from
   symcal's certified minimal model (the Eq. 8 projection) and (b) from the
   complete, redundant POE referee of :class:`~symcal.rank.referee.Referee`.
2. **Truly minimal model** — per limb, the columns kept greedily in preference
   order (encoder offset first, then the paper's identifiable structural errors
   base to end), and how each dropped parameter regroups into kept ones.
3. **Dependencies, decided exactly where possible** — a combination
   ``Σ c_j ξ_j`` is unobservable at every configuration of the *limb* when it
   does no work on the limb's wrench system identically.  symcal solves that as a
   linear system over the exact ring of nominal dimensions
   (:mod:`symcal.exact.ring`): coefficients ``c_j`` may be functions of the
   dimensions.  Dependencies that exist only over the *mechanism's* restricted
   motion are reported as decided numerically, with the singular-value gap.

>>> from symcal.model.mechanisms import catalog_mechanism
>>> tr = true_rank(catalog_mechanism("3-RPS"), configs=12)
>>> tr.rank == tr.referee_rank, tr.rank
(True, 39)
"""

from __future__ import annotations

import copy
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from types import SimpleNamespace

import numpy as np

from symcal.derive.identifiability import LimbAnalysis, MechanismAnalysis, analyze_mechanism
from symcal.rank.dependencies import _exact_relation, limb_dependencies, model_columns
from symcal.rank.selection import minimal_selection
from symcal.rank.settings import MAX_CONFIGS, MIN_CONFIGS  # the bounds of the sample (light: the parser reads them)
from symcal.rank.stacked import stacked_matrix, stacked_rank
from symcal.errors import GeometryError, SampleSizeError, SpecError
from symcal.numeric.build import build_instance
from symcal.numeric.sampling import ConfigurationSampler
from symcal.model.mechanisms import Mechanism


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
    """The true number of identifiable parameters of an instance.

    ``gap`` is ``σ_r / σ_{r+1}`` of the reported stacked matrix as double precision
    resolves it (:func:`~symcal.figures.resolved_gap`), or None when it
    does not exist: then the matrix has full column rank (``full_column_rank``)
    and ``sigma_min_ratio = σ_min / σ_max`` is the evidence instead.
    ``configs`` configurations were used; the rank is the same on
    ``configs_compared`` configurations (fewer when the number was raised
    automatically, more when it was fixed)."""

    rank: int
    referee_rank: int
    gap: float | None
    referee_gap: float | None
    threshold: float
    singular_values: tuple
    limbs: tuple
    instance: object
    configs: int
    precision: str
    gap_mp: float | None = None
    seconds: float = 0.0
    configs_compared: int = 0
    configs_requested: int | None = None
    automatic: bool = True
    full_column_rank: bool = False
    sigma_min_ratio: float | None = None
    columns: int = 0
    rows: int = 0
    #: The claimed motion checked on the instance (:func:`symcal.numeric.motion.check_motion`), or None.
    motion_check: dict | None = None
    #: Overconstrained: the Dai-Huang-Lipkin count (:func:`symcal.rank.overconstrained.redundant_constraints`), or None.
    constraints: dict | None = None
    #: The held conditions checked on the instance (:func:`symcal.numeric.motion.check_held`), or None.
    held_check: dict | None = None

    @property
    def agree(self) -> bool:
        return self.rank == self.referee_rank


#: One more configuration's worth of rows than the rank, at least, for every limb
#: and for the whole stacked matrix (6 rows per configuration).
RANK_MARGIN_CONFIGS = 1


def _growth(k: int) -> int:
    """Configurations added to check that the rank no longer grows."""
    return max(2, -(-k // 4))


def _check_configs(value, what: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(f"{what} must be an integer number of configurations, got {value!r}")
    if not MIN_CONFIGS <= value <= MAX_CONFIGS:
        raise SpecError(f"{what} must be between {MIN_CONFIGS} and {MAX_CONFIGS}, got {value}")
    return value


#: Configurations drawn between two progress messages.
_CHUNK = 20


class _Stack:
    """Both stacked matrices over the first ``count`` configurations of a sampler,
    extended on demand (the configurations of a prefix are shared)."""

    def __init__(self, inst, sampler, params, say):
        self.inst, self.sampler, self.params, self.say = inst, sampler, params, say
        self.count = 0
        self.A = self.B = None
        self.lams = None
        self.slices_a = self.slices_b = None
        self.labels_a = self.labels_b = None

    def extend(self, count: int):
        if count <= self.count:
            return
        self.sampler.prepare(count)  # the targets of all count configurations closed in one batch
        for k in range(min(self.sampler.count + _CHUNK, count), count + _CHUNK, _CHUNK):  # progress during a long draw
            k = min(k, count)
            self.say(f"sampling configurations {self.sampler.count + 1}..{k} of {count}")
            self.sampler.take(k)
            if k == count:
                break
        self.say(f"stacking the identification matrices over {count} configurations")
        samples = self.sampler.take(count)
        part = [s[self.count:count] for s in samples]
        A, la, sa, lams = stacked_matrix(self.inst, part, self.params, model="mdh")
        B, lb, sb, _ = stacked_matrix(self.inst, part, None, model="referee")
        if self.A is None:
            self.A, self.B, self.lams = A, B, list(lams)
            self.labels_a, self.slices_a, self.labels_b, self.slices_b = la, sa, lb, sb
        else:
            self.A, self.B = np.vstack([self.A, A]), np.vstack([self.B, B])
            self.lams = [np.vstack([x, y]) for x, y in zip(self.lams, lams)]
        self.count = count

    def prefix(self, k: int):
        """``(stacked_a, stacked_b)`` of the first ``k`` configurations, in the
        form :func:`~symcal.rank.stacked.stacked_rank` reuses."""
        rows_i = [L.shape[0] // self.count for L in self.lams]
        a = (self.A[: 6 * k], self.labels_a, self.slices_a, [L[: r * k] for L, r in zip(self.lams, rows_i)])
        b = (self.B[: 6 * k], self.labels_b, self.slices_b, None)
        return a, b, rows_i

    def ranks(self, k: int):
        a, b, rows_i = self.prefix(k)
        rep_a = stacked_rank(self.inst, None, self.params, model="mdh", stacked=a)
        rep_b = stacked_rank(self.inst, None, None, model="referee", stacked=b)
        return rep_a, rep_b, a, rows_i


def _signature(rep_a, rep_b) -> tuple:
    return (rep_a.rank, rep_b.rank, tuple(rep_a.per_limb), tuple(rep_b.per_limb))


def _uncapped(rep_a, k: int, rows_i) -> bool:
    """Rows to spare: at least one configuration's worth beyond every rank."""
    m = RANK_MARGIN_CONFIGS
    return 6 * k >= rep_a.rank + 6 * m and all(r * k >= ri + r * m for r, ri in zip(rows_i, rep_a.per_limb))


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


#: Results of :func:`true_rank` kept per process (least recently used beyond this many).
TRUE_RANK_CACHE_SIZE = 16
_TRUE_RANK_CACHE: "OrderedDict[tuple, TrueRank]" = OrderedDict()


def clear_true_rank_cache() -> None:
    """Forget every cached :func:`true_rank` result."""
    _TRUE_RANK_CACHE.clear()


def _settings() -> tuple:
    """The module-level settings a true rank depends on (read at call time, so that a
    changed setting is a different cache key)."""
    import symcal.rank.identification as identification
    import symcal.rank.selection as selection
    import symcal.rank.stacked as stacked
    import symcal.numeric.kinematics as kinematics
    import symcal.numeric.sampling as sampling

    return (RANK_MARGIN_CONFIGS, MAX_CONFIGS, MIN_CONFIGS, NUMERIC_LENGTHS, identification.LIMB_RCOND,
            identification.W_COND_MAX, identification.CLOSURE_TOL, stacked.RTOL_DOUBLE,
            selection.COEF_RTOL, sampling.COND_MAX, repr(sampling.TARGET_RANGE), kinematics.SINGULAR_COND,
            kinematics.SURE_COND, kinematics.MAX_STEP)


def _cache_key(mechanism, seed, configs, precision, analysis, exact_dependencies, grow):
    """The identity of a :func:`true_rank` call, or None when it is not cached (an
    analysis other than the mechanism's own, an unhashable argument).

    The mechanism's equality covers its name, limbs (with held conditions), motion and
    overconstrained flag; its given geometry and origin are not part of it and are keyed
    separately.  Arguments are keyed with their types (``True`` is not the seed ``1``:
    it is refused)."""
    if not isinstance(mechanism, Mechanism):
        return None
    try:
        if analysis is not None and analysis != analyze_mechanism(mechanism):
            return None
        key = (mechanism, mechanism.geometry, mechanism.origin) + tuple(
            (type(v), v) for v in (seed, configs, precision, exact_dependencies, grow)) + (_settings(),)
        hash(key)
    except Exception:  # noqa: BLE001 - an argument that cannot be keyed: computed, uncached (and checked there)
        return None
    return key


def _fresh(tr: TrueRank) -> TrueRank:
    """A copy of a cached result whose mutable parts (dicts of the limbs' dependencies, the
    checks) are the caller's own; the instance and the numbers are shared (immutable)."""
    return replace(tr, limbs=copy.deepcopy(tr.limbs), motion_check=copy.deepcopy(tr.motion_check),
                   constraints=copy.deepcopy(tr.constraints), held_check=copy.deepcopy(tr.held_check))


def true_rank(
    mechanism: Mechanism,
    seed: int = 0,
    configs: int | None = None,
    precision: str = "double",
    analysis: MechanismAnalysis | None = None,
    exact_dependencies: bool = True,
    progress=None,
    grow: bool = True,
    cache: bool = True,
) -> TrueRank:
    """Measure the true identifiable set of ``mechanism`` on a seeded instance.

    The rank of a stacked matrix can be capped by the sample: ``K``
    configurations give at most ``6K`` rows (and limb ``i`` at most ``r_i K``,
    ``r_i`` its wrench rows per configuration).  symcal therefore never reports a
    rank that the sample size can cap.  The rank is accepted at ``K``
    configurations only when

    * adding ``max(2, ⌈K/4⌉)`` further configurations changes neither rank (model
      (a), the referee, nor any limb's), and
    * every limb and the whole matrix have at least one configuration's worth of
      rows beyond their rank.

    The first condition is decisive: the rows of one generic configuration lie in
    the span of the first ``K`` only if that span already holds the rows of every
    configuration (they depend analytically on the configuration), i.e. the rank
    is saturated.

    Parameters
    ----------
    mechanism : Mechanism
    seed : int
        Picks the numeric instance (:func:`~symcal.numeric.build.build_instance`; a
        mechanism with a given geometry uses it, whatever the seed) and the
        sampled configurations.
    configs : int, optional
        Number of sampled configurations (each contributes 6 rows), between
        :data:`MIN_CONFIGS` and :data:`MAX_CONFIGS`.  Default: enough rows for
        every column plus the margin, ``⌈(C + 6) / 6⌉``.
    precision : {"double", "mp"}
        ``"mp"`` recomputes the singular values at 50 digits (slow, decisive gap).
    exact_dependencies : bool
        Decide limb-level dependencies exactly (symbolic in the dimensions).
    progress : callable, optional
        Called with a short message at each stage.
    grow : bool
        True: start at ``configs`` and raise the number until the conditions
        hold (up to :data:`MAX_CONFIGS`); the result is measured on all the
        configurations drawn.  False: use exactly ``configs`` and check it.
    cache : bool
        Reuse the result of an earlier call with the same mechanism (name, limbs,
        held conditions, motion, given geometry, origin), seed, configs, precision,
        exact_dependencies, grow and module settings in this process (the last
        :data:`TRUE_RANK_CACHE_SIZE`; :func:`clear_true_rank_cache`).  A cached result
        is a copy whose ``seconds`` is that of the computation; errors are not cached.

    Raises
    ------
    SampleSizeError
        ``grow=False`` and ``configs`` is too few (the message says how many are
        needed), or the rank still grows at :data:`MAX_CONFIGS`.
    """
    key = _cache_key(mechanism, seed, configs, precision, analysis, exact_dependencies, grow) if cache else None
    if key is not None and key in _TRUE_RANK_CACHE:
        _TRUE_RANK_CACHE.move_to_end(key)
        if progress:
            progress("true rank: the result of an earlier identical call")
        return _fresh(_TRUE_RANK_CACHE[key])
    tr = _true_rank(mechanism, seed, configs, precision, analysis, exact_dependencies, progress, grow)
    if key is not None:
        _TRUE_RANK_CACHE[key] = tr
        while len(_TRUE_RANK_CACHE) > TRUE_RANK_CACHE_SIZE:
            _TRUE_RANK_CACHE.popitem(last=False)
        return _fresh(tr)
    return tr


def _true_rank(mechanism, seed, configs, precision, analysis, exact_dependencies, progress, grow) -> TrueRank:
    """:func:`true_rank`, computed."""
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    configs = _check_configs(configs, "configs")
    if not grow and configs is None:
        raise SpecError("grow=False needs a number of configurations")
    if precision == "mp" and mechanism.overconstrained:
        from symcal.errors import NotSupportedError

        raise NotSupportedError(
            f"{mechanism.name}: the high-precision rank (--precise) is not supported for an overconstrained "
            f"mechanism yet"
        )
    analysis = analysis or analyze_mechanism(mechanism)
    check_numeric_scale(mechanism)
    say("building the numeric instance")
    inst = build_instance(mechanism, seed=seed)
    params = [list(model_columns(a)) for a in analysis.limbs]
    n_cols = sum(len(p) for p in params)
    start = configs if configs is not None else min(MAX_CONFIGS, max(MIN_CONFIGS, -(-(n_cols + 6) // 6)))
    stack = _Stack(inst, ConfigurationSampler(inst, seed), params, say)

    k, k2, history, (rep_a, rep_b, stacked), (rep_a2, rep_b2, stacked2) = _saturate(mechanism, stack, start, grow, say)
    if not grow and k != configs:
        _too_few(mechanism, configs, stack, rep_a, rep_b, k, history)
    if grow:  # measure on everything drawn; the rank is the same
        rep_a, rep_b, stacked = rep_a2, rep_b2, stacked2
        used, compared = k2, k
    else:
        used, compared = k, k2
    samples = stack.sampler.take(used)
    gap_mp = None
    if precision == "mp":
        say("high-precision singular values (mpmath, 50 digits)")
        gap_mp = stacked_rank(inst, samples, params, model="mdh", precision="mp").gap
        gap_mp = None if not math.isfinite(gap_mp) else gap_mp
    projections = stacked[3]
    held_check, motion_check = _instance_checks(mechanism, inst, samples, stack, used, compared, rep_a, say)
    constraint_count = None
    global_sel = None
    if mechanism.overconstrained:
        from symcal.rank.overconstrained import redundant_constraints

        constraint_count = redundant_constraints(inst, samples)
        global_sel = _global_selection(analysis, params, stacked, rep_a)
    limbs = []
    for i, a in enumerate(analysis.limbs):
        limbs.append(_limb_rank(mechanism, i, a, params[i], projections[i], global_sel, rep_a, rep_b,
                                exact_dependencies, say))
    s = rep_a.singular_values
    full = rep_a.rank == n_cols
    return TrueRank(
        rank=rep_a.rank,
        referee_rank=rep_b.rank,
        gap=rep_a.gap if math.isfinite(rep_a.gap) else None,
        referee_gap=rep_b.gap if math.isfinite(rep_b.gap) else None,
        threshold=rep_a.threshold,
        singular_values=tuple(float(x) for x in s),
        limbs=tuple(limbs),
        instance=inst,
        configs=used,
        precision=precision,
        gap_mp=gap_mp,
        seconds=time.perf_counter() - t0,
        configs_compared=compared,
        configs_requested=configs,
        automatic=grow,
        full_column_rank=full,
        sigma_min_ratio=float(s[-1] / s[0]) if full and len(s) and s[0] > 0 else None,
        columns=n_cols,
        rows=6 * used,
        motion_check=motion_check,
        constraints=constraint_count,
        held_check=held_check,
    )


def _saturate(mechanism, stack: _Stack, start: int, grow: bool, say) -> tuple:
    """Compare the ranks at ``k`` and ``k + _growth(k)`` configurations from ``k = start`` on,
    until both paths' ranks (whole and per limb) agree and the row margin holds at ``k``
    (a fixed count is checked once, even at :data:`MAX_CONFIGS`).

    Returns ``(k, k2, history, (rep_a, rep_b, stacked) at k, (rep_a2, rep_b2, stacked2) at k2)``;
    ``history`` holds ``(k, rank at k, k2, rank at k2, same)`` per comparison."""
    k = start
    history = []
    while True:
        k2 = k + _growth(k)
        if k2 > MAX_CONFIGS and (grow or history):  # a fixed count is checked even at the limit
            k2 = MAX_CONFIGS
            if k2 <= k:
                raise SampleSizeError(
                    f"{mechanism.name}: the rank still grows with the number of configurations "
                    f"({history[-1][1]} at {history[-1][0]}, {history[-1][3]} at {history[-1][2]}); "
                    f"at most {MAX_CONFIGS} are sampled"
                )
        stack.extend(k2)
        say(f"rank over {k} and {k2} configurations: model (a), symcal's minimal model, and (b), the complete POE referee")
        rep_a, rep_b, stacked, rows_i = stack.ranks(k)
        rep_a2, rep_b2, stacked2, _ = stack.ranks(k2)
        same = _signature(rep_a, rep_b) == _signature(rep_a2, rep_b2)
        history.append((k, rep_a.rank, k2, rep_a2.rank, same))
        stable = same and _uncapped(rep_a, k, rows_i)
        if stable:
            break
        k = min(k2, MAX_CONFIGS)
    return k, k2, history, (rep_a, rep_b, stacked), (rep_a2, rep_b2, stacked2)


def _too_few(mechanism, configs: int, stack: _Stack, rep_a, rep_b, k: int, history) -> None:
    """Raise the :class:`SampleSizeError` of a fixed ``configs`` that the ranks saturated beyond (at ``k``)."""
    needed = _fewest(stack, rep_a, rep_b, k)
    first = history[0]
    why = (f"the sample caps the rank ({first[1]} with {first[0]} configurations, {first[3]} with {first[2]})"
           if not first[4] else
           f"they leave no configuration's worth of rows beyond the rank {first[1]} (for the whole matrix "
           f"or a limb), so a cap cannot be ruled out")
    raise SampleSizeError(
        f"{configs} configurations are too few for {mechanism.name}: {why}; the rank stops growing at "
        f"{rep_a.rank}, which {needed} configurations reach with that margin: use at least {needed} "
        f"(--configs {needed}), or let symcal choose (omit --configs)"
    )


def _instance_checks(mechanism, inst, samples, stack: _Stack, used: int, compared: int, rep_a, say) -> tuple:
    """``(held_check, motion_check)``: the held conditions and the claimed motion checked on the
    instance's samples (None where the mechanism declares none)."""
    motion_check = held_check = None
    if any(l.held for l in mechanism.limbs):
        say("checking the held conditions on the instance")
        from symcal.numeric.motion import check_held

        held_check = check_held(inst, samples, where=mechanism.origin or mechanism.name)
    if mechanism.motion:
        say(f"checking the claimed motion '{mechanism.motion}' on the instance")
        from symcal.numeric.motion import check_motion

        motion_check = check_motion(inst, mechanism.motion, samples, where=mechanism.origin or mechanism.name)
        if mechanism.motion == "planar":  # the same two paths, analysed in the plane (3-component twists)
            from symcal.numeric.motion import in_plane_rank

            a_all, b_all, _ = stack.prefix(used)
            motion_check = dict(motion_check, in_plane=in_plane_rank(
                a_all[0], b_all[0], motion_check["normal"], min(compared, used), rep_a.threshold))
    return held_check, motion_check


def _global_selection(analysis, params, stacked, rep_a):
    """One minimal selection over all columns of an overconstrained mechanism: cross-limb
    dependencies exist under the least-squares closure."""
    A_all, labels_all = stacked[0], stacked[1]
    ranks = {}
    for i, a in enumerate(analysis.limbs):  # encoder offsets of every limb first, then the paper's set
        for pos, k in enumerate(_preference(a, params[i])):
            p = params[i][k]
            cls = 0 if a.limb.is_joint_variable(p) else (1 if p in a.model.structural and p not in a.unidentifiable else 2)
            ranks[labels_all.index((i, p))] = (cls, i, pos)
    order = sorted(ranks, key=ranks.get)
    return minimal_selection(A_all, labels_all, order, rtol=rep_a.threshold)


def _limb_rank(mechanism, i: int, a, cols, lam, global_sel, rep_a, rep_b, exact_dependencies, say) -> LimbRank:
    """Limb ``i``'s truly minimal set (from its own projections ``lam``, or its view of the
    overconstrained ``global_sel``) and how every dropped parameter regroups."""
    limb_name = mechanism.limbs[i].name
    say(f"truly minimal set of limb {limb_name}")
    if global_sel is None:
        sel = minimal_selection(lam, cols, _preference(a, cols), rtol=rep_a.threshold)
        kept = [p for p in cols if p in sel.kept]
        dropped = [p for p in cols if p in sel.dropped]
    else:
        kept_g = {p for (j, p) in global_sel.kept if j == i}
        kept = [p for p in cols if p in kept_g]
        dropped = [p for p in cols if p not in kept_g]
        # this limb's view of the global selection: numeric coefficients by name, "L<k>.name" for other limbs
        sel = SimpleNamespace(coefficients={
            p: {(f"L{j + 1}." if j != i else "") + q.name: v
                for (j, q), v in global_sel.coefficients.get((i, p), {}).items()}
            for p in dropped})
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
            how = ("identity on the limb's variety (the relations its mechanism holds), exact in the dimensions "
                   "and the relations' constants" if a.limb.has_variety else
                   "identity at every limb configuration, exact in the dimensions")
            deps.append(Dependency(p.name, combo, "exact", how))
        else:
            coeffs = {(k if isinstance(k, str) else k.name): f"{v:.6g}" for k, v in sel.coefficients.get(p, {}).items()}
            deps.append(Dependency(p.name, coeffs, "numeric", f"over the mechanism's motion, {gap_text(rep_a.gap)}"))
    return LimbRank(
        name=limb_name,
        rank=rep_a.per_limb[i],
        referee_rank=rep_b.per_limb[i],
        exact_rank=exact_rank,
        columns=tuple(cols),
        minimal=tuple(p.name for p in sorted(kept, key=lambda p: p.sort_key)),
        dependent=dependent,
        dependencies=tuple(deps),
    )


def _fewest(stack: _Stack, rep_a, rep_b, upto: int) -> int:
    """The fewest configurations (of the drawn prefix) that reach the saturated
    ranks with the row margin: what a fixed ``configs`` needs."""
    target = _signature(rep_a, rep_b)
    lo = MIN_CONFIGS
    for k in range(lo, upto + 1):
        ra, rb, _, rows_i = stack.ranks(k)
        if _signature(ra, rb) == target and _uncapped(ra, k, rows_i):
            return k
    return upto


def gap_text(gap: float | None) -> str:
    """The singular-value gap as evidence, or what stands in for it."""
    if gap is None or not math.isfinite(gap):
        return "full column rank (no singular-value gap)"
    return f"gap {gap:.1e}"


def check_numeric_scale(mechanism: Mechanism) -> None:
    """Refuse fixed nominal lengths that a double-precision instance cannot
    represent faithfully next to its drawn lengths (:data:`NUMERIC_LENGTHS`).

    The exact analysis takes any length; the numeric rank check draws free
    lengths of order 0.2–0.8, so a fixed length of 1e-35 would be numerically
    zero there (a wrong rank) and one of 1e3 leaves no well-conditioned
    configuration.

    Raises
    ------
    GeometryError
        Naming the spec file and the key.
    """
    lo, hi = NUMERIC_LENGTHS
    for l in mechanism.distinct_limbs():
        for key, v in l.fixed_items:
            if key[0] in "ad" and not key.startswith("alpha") and v != 0 and not lo <= abs(v) <= hi:
                where = f"{l.origin}.nominal.{key}" if l.origin else f"{l.name}: nominal {key}"
                raise GeometryError(
                    f"{where} = {float(v):.6g}: the numeric rank check needs non-zero fixed lengths between "
                    f"{lo:g} and {hi:g} in magnitude (its drawn lengths are 0.2-0.8); rescale the lengths, "
                    f"or skip the rank check (--no-rank: the exact analysis takes any value)"
                )


#: Magnitudes a non-zero fixed nominal length may have for the numeric rank check.
NUMERIC_LENGTHS = (1e-4, 20.0)
