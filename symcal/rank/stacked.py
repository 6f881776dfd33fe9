"""Identification matrices stacked over configurations, and their rank.

:func:`stacked_matrix` stacks either matrix — (a) the symcal MDH+β path
(:func:`~symcal.rank.identification.identification_matrix`) or (b) the independent referee
(:class:`~symcal.rank.referee.Referee`) — over sampled configurations, and
:func:`stacked_rank` reports the rank, the singular values and their gap, and the per-limb
ranks: because ``W`` is invertible at a non-singular configuration and ``diag(Λ_i)`` is
block diagonal, ``rank = Σ_i rank(stack_k Λ_{i,k})``.  A high-precision mode refines the
configurations with mpmath Newton and computes the singular values in mpmath (through the
Gram matrix and ``mp.eigsy``), where the gap is decisive.

>>> from symcal.model.mechanisms import catalog_mechanism
>>> from symcal.numeric.build import build_instance
>>> from symcal.numeric.sampling import sample_configurations
>>> inst = build_instance(catalog_mechanism("3-PRS"), seed=0)
>>> S = sample_configurations(inst, 12, seed=1)
>>> rep = stacked_rank(inst, S)
>>> rep.rank == stacked_rank(inst, S, model="referee").rank, rep.rank == sum(rep.per_limb)
(True, True)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import mpmath
import numpy as np

from symcal.errors import SpecError
from symcal.figures import EPS_DOUBLE, resolved_gap
from symcal.numeric.instance import Instance, MPBackend, mp_instance
from symcal.numeric.newton import refine_configuration
from symcal.rank.identification import _check_params, _mdh_blocks, identification_matrix
from symcal.rank.referee import Referee

#: Default relative rank threshold in double precision (σ_k > RTOL_DOUBLE · σ_1).
RTOL_DOUBLE = 1e-8


@dataclass
class RankReport:
    """Rank of a stacked identification matrix.

    Attributes
    ----------
    rank : int
    singular_values : ndarray, shape (min(m, C),)
        Descending (float; in mp mode converted from the mpmath values).
    gap : float
        ``σ_r / σ_{r+1}``, with ``σ_{r+1}`` no smaller than the rounding level
        ``ε · max(m, C) · σ_1`` (:func:`~symcal.figures.resolved_gap`; ``inf`` when ``r``
        equals the number of singular values).
    threshold : float
        Relative threshold used: ``σ_k`` counts when ``σ_k > threshold · σ_1``.
    per_limb : tuple of int
        Rank of each limb's stacked projections ``Λ_i`` (model "mdh") or of the
        stacked matrix's columns of limb ``i`` (model "referee").
    per_limb_gap : tuple of float
    decomposes : bool
        ``rank == Σ per_limb``.
    shape : tuple
        ``(rows, columns)`` of the stacked matrix.
    model, precision : str
    dps : int or None
    seconds : float
        Wall time of the call.
    """

    rank: int
    singular_values: np.ndarray
    gap: float
    threshold: float
    per_limb: tuple
    per_limb_gap: tuple
    decomposes: bool
    shape: tuple
    model: str
    precision: str
    dps: int | None = None
    seconds: float = 0.0
    singular_values_mp: list = field(default_factory=list, repr=False)


def _rank_of(s, rtol, shape, eps=EPS_DOUBLE) -> tuple:
    """(rank, gap) from descending singular values of a matrix of ``shape`` with relative
    threshold ``rtol``; the gap as the precision ``eps`` resolves it (:func:`~symcal.figures.resolved_gap`)."""
    if len(s) == 0 or s[0] == 0:
        return 0, math.inf
    r = int(sum(1 for x in s if x > rtol * s[0]))
    return r, float(resolved_gap(s, r, shape, eps))


def _samples(instance: Instance, samples) -> list:
    if isinstance(samples, (list, tuple)) and len(samples) == len(instance.limbs):
        arrs = [np.asarray(a) for a in samples]
        if all(a.ndim == 2 for a in arrs):
            K = arrs[0].shape[0]
            if any(a.shape != (K, li.n) for a, li in zip(arrs, instance.limbs)):
                raise SpecError("samples: expected one array (count, n_i) per limb, all with the same count")
            return [[a[k] for a in arrs] for k in range(K)]
    raise SpecError("samples must be sample_configurations() output: one array (count, n_i) per limb")


def stacked_matrix(instance: Instance, samples, params=None, model: str = "mdh"):
    """Stack the identification matrix over configurations (double precision).

    Parameters
    ----------
    instance : Instance
    samples : list of ndarray, shape (K, n_i) each
        :func:`~symcal.numeric.sampling.sample_configurations` output.
    params : sequence of parameter lists, optional
        Model "mdh" only; default all ``5n_i + 7`` per limb.
    model : {"mdh", "referee"}

    Returns
    -------
    A : ndarray, shape (6K, C)
    labels : list
        ``(limb, Parameter)`` ("mdh") or ``(limb, "link k", axis)`` ("referee").
    limb_columns : list of slice
        Columns of each limb.
    projections : list of ndarray or None
        "mdh": per limb the stacked ``Λ_i`` over configurations; "referee": None.
    """
    configs = _samples(instance, samples)
    if model == "mdh":
        ps = _check_params(instance, params)
        rows, lams = [], [[] for _ in instance.limbs]
        for q in configs:
            blk = identification_matrix(instance, q, ps, return_blocks=True)
            rows.append(blk.G)
            for i, L in enumerate(blk.projections):
                lams[i].append(L)
        labels = [(i, p) for i, pl in enumerate(ps) for p in pl]
        counts = [len(pl) for pl in ps]
        projections = [np.vstack(L) for L in lams]
    elif model == "referee":
        if params is not None:
            raise SpecError("the referee always uses its complete 6(n+1) link error twists; params must be None")
        ref = Referee(instance.to_json())
        home = instance.home
        rows = [ref.matrix([q[i] - home[i] for i in range(len(home))]) for q in configs]
        counts = ref.column_counts()
        axes = ("tx", "ty", "tz", "rx", "ry", "rz")
        labels = [(i, f"link {k}", a) for i, c in enumerate(counts) for k in range(c // 6) for a in axes]
        projections = None
    else:
        raise SpecError(f"unknown model {model!r}; use 'mdh' or 'referee'")
    A = np.vstack(rows)
    bounds = np.cumsum([0] + counts)
    slices = [slice(int(bounds[k]), int(bounds[k + 1])) for k in range(len(counts))]
    if projections is not None and instance.mechanism is not None and instance.mechanism.overconstrained:
        # least-squares closure: G = pinv(W^T) diag(Λ_i) does not split into the limbs' Λ_i;
        # a limb's share is the rank of its columns of G (as for the referee)
        projections = [A[:, sl] for sl in slices]
    return A, labels, slices, projections


def _mp_singular_values(A, dps: int) -> list:
    """Singular values (descending, mpmath) of an object matrix of mpf.

    The entries are rounded to fixed point with ``≈ 3.4·dps + 30`` bits, the Gram
    matrix of the smaller side is formed exactly in integers and its eigenvalues
    are computed with ``mp.eigsy`` at ``2·dps + 20`` digits, so that singular
    values down to ``≈ 10^-dps`` are resolved."""
    m, c = A.shape
    if m == 0 or c == 0:
        return []
    bits = int(dps * 3.33) + 30
    with mpmath.workdps(2 * dps + 20):
        X = np.array([[int(mpmath.nint(mpmath.ldexp(x, bits))) for x in row] for row in A], dtype=object)
        Gm = X @ X.T if m <= c else X.T @ X
        k = Gm.shape[0]
        M = mpmath.matrix(k, k)
        for r in range(k):
            for s in range(k):
                M[r, s] = mpmath.ldexp(mpmath.mpf(int(Gm[r, s])), -2 * bits)
        ev = mpmath.eigsy(M, eigvals_only=True)
        sv = sorted((mpmath.sqrt(e) if e > 0 else mpmath.mpf(0) for e in ev), reverse=True)
    return sv


def _mp_stack(instance: Instance, configs, params, dps: int):
    """Refine every configuration at ``dps`` digits and build G and Λ_i in mpmath."""
    with mpmath.workdps(dps):
        mi = mp_instance(instance)
        bk = MPBackend()
        rows, lams = [], [[] for _ in instance.limbs]
        for q in configs:
            qm, Pm = refine_configuration(instance, q, dps, mi)
            _, Ls, G = _mdh_blocks(mi, qm, params, bk, c=Pm[:3, 3])
            rows.append(G)
            for i, L in enumerate(Ls):
                lams[i].append(L)
        return np.vstack(rows), [np.vstack(L) for L in lams]


def stacked_rank(
    instance: Instance,
    samples,
    params=None,
    model: str = "mdh",
    precision: str = "double",
    dps: int = 50,
    rtol: float | None = None,
    stacked: tuple | None = None,
) -> RankReport:
    """Rank of the identification matrix stacked over configurations.

    Parameters
    ----------
    instance : Instance
    samples : list of ndarray, shape (K, n_i) each
        :func:`~symcal.numeric.sampling.sample_configurations` output.
    params : sequence of parameter lists, optional
        Columns per limb (model "mdh"); default all ``5n_i + 7``.
    model : {"mdh", "referee"}
        (a) the symcal MDH+β path or (b) the independent POE referee.
    precision : {"double", "mp"}
        "mp" (model "mdh" only): configurations refined by mpmath Newton at
        ``dps`` digits and singular values computed in mpmath
        (:func:`_mp_singular_values`).
    dps : int
        Digits of the "mp" mode.
    rtol : float, optional
        Relative rank threshold; default :data:`RTOL_DOUBLE` (1e-8) in double,
        ``10^(-dps/2)`` in mp.
    stacked : tuple, optional
        The output of :func:`stacked_matrix` for the same arguments, to reuse it
        (double precision only) instead of stacking again.

    Returns
    -------
    RankReport
        Rank, singular values, gap ``σ_r/σ_{r+1}``, threshold, per-limb ranks and
        whether they add up to the rank.
    """
    t0 = time.perf_counter()
    if precision not in ("double", "mp"):
        raise SpecError(f"unknown precision {precision!r}; use 'double' or 'mp'")
    if precision == "double":
        return _double_rank(instance, samples, params, model, rtol, stacked, t0)
    return _mp_rank(instance, samples, params, model, dps, rtol, t0)


def _double_rank(instance, samples, params, model: str, rtol, stacked, t0: float) -> RankReport:
    """:func:`stacked_rank` in double precision (``t0``: the call's start)."""
    rt = RTOL_DOUBLE if rtol is None else float(rtol)
    A, labels, slices, projections = stacked or stacked_matrix(instance, samples, params, model)
    s = np.linalg.svd(A, compute_uv=False)
    r, gap = _rank_of(s, rt, A.shape)
    if projections is None:
        blocks = [A[:, sl] for sl in slices]
    else:
        blocks = list(projections)
    parts = [(np.linalg.svd(L, compute_uv=False) if L.size else np.zeros(0), L.shape) for L in blocks]
    pl = [_rank_of(p, rt, shape) if p.size else (0, math.inf) for p, shape in parts]
    return RankReport(
        r, s, gap, rt, tuple(x[0] for x in pl), tuple(x[1] for x in pl), r == sum(x[0] for x in pl),
        A.shape, model, "double", None, time.perf_counter() - t0,
    )


def _mp_rank(instance, samples, params, model: str, dps: int, rtol, t0: float) -> RankReport:
    """:func:`stacked_rank` in mpmath at ``dps`` digits (``t0``: the call's start)."""
    if model != "mdh":
        raise SpecError("the mp mode is implemented for model 'mdh' only")
    if isinstance(dps, bool) or not isinstance(dps, int) or dps < 20:
        raise SpecError(f"dps must be an integer >= 20, got {dps!r}")
    rt = 10.0 ** (-dps / 2) if rtol is None else float(rtol)
    configs = _samples(instance, samples)
    ps = _check_params(instance, params)
    for q in configs:  # double-precision checks (closure, singularity) first
        identification_matrix(instance, q, ps)
    A, projections = _mp_stack(instance, configs, ps, dps)
    sv = _mp_singular_values(A, dps)
    s = np.array([float(x) for x in sv])
    eps = mpmath.mpf(10) ** -dps  # the singular values are resolved down to about 10^-dps
    r, gap = _rank_of(sv, rt, A.shape, eps)
    pl = []
    for L in projections:
        sl = _mp_singular_values(L, dps) if L.size else []
        pl.append(_rank_of(sl, rt, L.shape, eps) if sl else (0, math.inf))
    return RankReport(
        r, s, float(gap), rt, tuple(x[0] for x in pl), tuple(float(x[1]) for x in pl), r == sum(x[0] for x in pl),
        A.shape, model, "mp", dps, time.perf_counter() - t0, list(sv),
    )


__all__ = ["stacked_matrix", "stacked_rank", "RankReport"]
