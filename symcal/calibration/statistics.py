"""Statistics of a fitted calibration: outlier poses (studentized χ²), prediction χ² of held-out
poses, uncertainty and correlations of the identified values, rms and the warnings of
calibration.json.  Shared by mechanisms and serial robots.
"""

from __future__ import annotations

import math

import numpy as np

from symcal.calibration.settings import OUTLIER_TAIL, STRONG_CORRELATION, VALIDATION_SEED


def studentized_outliers(J, r, rows_per: int, need: int, threshold: float) -> tuple:
    """Outlier poses of a fit by the studentized χ² per pose, worst first.

    On the linearized problem (Jacobian ``J`` and weighted residuals ``r`` of the fit,
    ``rows_per`` consecutive rows per pose) the pose whose studentized χ²,
    ``e_i^T (I - H_ii)^{-1} e_i`` with ``H`` the hat matrix of the poses still in, is the
    largest is removed while it exceeds ``threshold``, at most a tenth of the poses and
    only while ``need`` poses stay after the removal; then the test is repeated on the
    rest (a removed blunder no longer inflates its neighbours).

    Parameters
    ----------
    J : ndarray, shape (P * rows_per, n)
    r : ndarray, shape (P * rows_per,)
    rows_per : int
        Residual rows per pose (3: position only, 6: full pose).
    need : int
        The fewest poses the fit needs.
    threshold : float
        The χ² quantile (``rows_per`` degrees of freedom) above which a pose is an outlier.

    Returns
    -------
    found : list of int
        The outlier poses (indices into the P poses), in the order they were removed.
    stats : dict
        Per pose index its studentized χ² (for a removed pose the value at its removal;
        for the others at the first pass).
    """
    P = len(r) // rows_per
    live, found, stats = list(range(P)), [], {}
    for _ in range(max(1, P // 10)):
        rows_live = np.concatenate([np.arange(i * rows_per, (i + 1) * rows_per) for i in live])
        Jl, rl = J[rows_live], r[rows_live]
        dx = np.linalg.lstsq(Jl, rl, rcond=None)[0]
        e = (rl - Jl @ dx).reshape(-1, rows_per)
        Q = np.linalg.qr(Jl)[0]
        best, bj = -1.0, None
        for t, i in enumerate(live):
            Qi = Q[t * rows_per: (t + 1) * rows_per]
            c2 = float(e[t] @ np.linalg.solve(np.eye(rows_per) - Qi @ Qi.T, e[t]))
            stats.setdefault(i, c2)
            if c2 > best:
                best, bj = c2, i
        if best <= threshold or len(live) - 1 < need:
            break
        found.append(bj)
        stats[bj] = best
        live.remove(bj)
    return found, stats


def prediction_chi2(J, Jo, ro, rows_per: int) -> list:
    """Per pose left out of a fit, the χ² of its prediction residual.

    ``J``: the weighted Jacobian of the fit (its poses); ``Jo``, ``ro``: the weighted
    Jacobian and residuals of the left-out poses at the fitted state, ``rows_per`` rows
    each.  The residual of a pose the fit did not see has covariance
    ``I + J_o (JᵀJ)⁻¹ J_oᵀ`` (noise plus the fit's uncertainty, in units of the stated
    noise), and ``e_oᵀ (I + J_o (JᵀJ)⁻¹ J_oᵀ)⁻¹ e_o`` is the pose's studentized χ² had it
    been fitted (``rows_per`` degrees of freedom): below the outlier threshold the pose is
    consistent with the fit.
    """
    # (JᵀJ)⁺ = R⁺ R⁺ᵀ with J = QR (n × n; a dense pinv(J) made the held-out test quadratic in the poses)
    Ri = np.linalg.pinv(np.linalg.qr(J, mode="r"))
    P = len(ro) // rows_per
    Ji = np.asarray(Jo, dtype=float).reshape(P, rows_per, -1)
    ei = np.asarray(ro, dtype=float).reshape(P, rows_per)
    S = np.eye(rows_per) + np.matmul(Ji @ (Ri @ Ri.T), Ji.transpose(0, 2, 1))
    return [float(x) for x in np.einsum("pi,pi->p", ei, np.linalg.solve(S, ei[..., None])[..., 0])]


def prediction_scores(evaluate, idx, J, rows_per: int) -> dict:
    """:func:`prediction_chi2` of the poses ``idx`` against a fit: ``{position in idx: χ²}``
    for those that close under the fitted machine.

    ``evaluate(idx)``: the weighted residuals and Jacobian of the poses ``idx`` at the
    fitted state and per pose whether it closed, ``(r, J_o, closed)``; ``J``: the weighted
    Jacobian of the fit.
    """
    if not idx:
        return {}
    r, Jo, closed = evaluate(idx)
    keep = [t for t, c in enumerate(closed) if c]
    if not keep:
        return {}
    sel = np.concatenate([np.arange(t * rows_per, (t + 1) * rows_per) for t in keep])
    return dict(zip(keep, prediction_chi2(J, Jo[sel], r[sel], rows_per)))


def held_out_outliers(evaluate, held, J, rows_per: int, threshold: float, rows) -> list:
    """The held-out poses that a fit does not predict: ``[{"row", "chi2"}]`` where the
    :func:`prediction_chi2` of the pose exceeds ``threshold`` (the outlier quantile).

    A blunder among the held-out poses inflates the held-out rms before and after alike,
    and the outlier test of the fit never sees it.  ``evaluate``, ``J``: as for
    :func:`prediction_scores`; ``rows``: the data-file row of every held-out pose.  A pose
    that does not close under the fitted machine is not tested (it is in ``held_out_failed``).
    """
    return [{"row": rows[t], "chi2": c} for t, c in prediction_scores(evaluate, held, J, rows_per).items()
            if c > threshold]


def restore_consistent(evaluate, flagged_fit, fit, outliers, J, rows_per: int, threshold: float, row_of) -> tuple:
    """After the refit without the flagged outliers: the excluded poses that it predicts within
    ``threshold`` come back.

    A gross error inflates its neighbours in the fit that followed it, so the flagged set can
    hold good poses.  ``flagged_fit``: the poses of that fit, ``fit``: those of the refit,
    ``outliers``: the flagged ``{"row", "chi2"}``; ``evaluate``, ``J``: as for
    :func:`prediction_scores` at the refit.  Returns ``(fit, excluded, outliers, back)``: the
    poses to fit (in the order of ``flagged_fit``), the rows still excluded, their outlier
    records and the restored poses (none: the first three unchanged).
    """
    excluded = sorted(o["row"] for o in outliers)
    out_idx = [k for k in flagged_fit if row_of[k] in set(excluded)]
    back = {out_idx[t] for t, c in prediction_scores(evaluate, out_idx, J, rows_per).items() if c <= threshold}
    if not back:
        return fit, excluded, outliers, back
    rows_back = {row_of[k] for k in back}
    kept = set(fit) | back
    return ([k for k in flagged_fit if k in kept], [r for r in excluded if r not in rows_back],
            [o for o in outliers if o["row"] not in rows_back], back)


def flag_outliers(J, r, rows_per: int, need: int, rows) -> tuple:
    """The outlier poses of a fit (:func:`studentized_outliers` at the χ² quantile of
    tail :data:`OUTLIER_TAIL`, ``rows_per`` degrees of freedom).

    ``rows``: the data-file row of every fitted pose (in the order of the fit).  Returns
    ``(found, outliers, threshold)``: the indices of the outlier poses, per outlier
    ``{"row", "chi2"}`` in row order (the report's ``metrics.outliers``), and the
    quantile.  The quantile is scipy.stats.chi2.isf's own kernel (scipy.special's
    ``chdtri``, the same number), which imports in a fraction of the time of
    scipy.stats (~0.5 s of a cold CLI run).
    """
    from scipy.special import chdtri

    threshold = float(chdtri(rows_per, OUTLIER_TAIL))
    found, stats = studentized_outliers(J, r, rows_per, need, threshold)
    return found, [{"row": rows[j], "chi2": stats[j]} for j in sorted(found)], threshold


#: :func:`fit_warnings` warns when the reduced χ² of a fit exceeds this: residuals about
#: 100 times the stated noise, beyond what unmodelled effects or an optimistic noise figure give.
CHI2_WARNING = 1e4


def fit_warnings(metrics: dict, excluded=(), unit: float = 1e-6, unit_name: str = "µm", seed: int | None = None,
                 not_converged=()) -> list:
    """What a calibration's metrics say against using it (``metrics.warnings`` of calibration.json).

    * A least-squares stage stopped at its evaluation limit (``not_converged``: per stage
      ``{"step", "evaluations"}``, scipy's status 0): the fit is not a least-squares solution, so its
      residuals, outlier flags and χ² are those of an unfinished fit; the other warnings name it first
      among the causes.
    * The calibrated model predicts the held-out poses worse than the nominal one (rms
      ``after > before``, position or orientation): it is not a calibration.
    * The reduced χ² exceeds :data:`CHI2_WARNING`: the residuals are about 100 times the
      stated noise or more.

    A least-squares fit follows gross errors in the data (a point measured metres off, a
    swapped row), and then every identified value is wrong; the warning names the flagged
    outlier rows and, unless they were excluded (``excluded``: the rows left out), how to
    exclude them.  ``unit``, ``unit_name``: how positions are printed (metres times
    1/``unit``); orientations in the matching angle unit (µrad for µm, mrad for mm).  ``seed``:
    the seed that drew the machine's geometry (None for a given geometry), named as a cause:
    data of another seed are another machine.
    """
    angle = {"µm": "µrad", "mm": "mrad"}.get(unit_name, "rad")
    flagged = [o["row"] for o in metrics.get("outliers", [])]
    hint = ""
    if flagged and not excluded:
        hint = (f"; outlier poses flagged at row{'s' if len(flagged) > 1 else ''} {', '.join(map(str, flagged))}: "
                + ("flagged by a fit that did not converge, they need not be outliers; if they hold gross errors, "
                   if not_converged else "")
                + "exclude them (--reject-outliers, reject_outliers=True) or correct the data")
    elif flagged:
        hint = "; the flagged outliers are excluded and it is still so: check the data and the spec"
    if seed is not None:
        hint = (f"; or the data are of another seed (the geometry is drawn from the seed, this is seed {seed}: "
                "give the seed the data were made with)") + hint
    unfinished = "the fit did not converge (above), or " if not_converged else ""
    out = [f"the {c['step']} stage did not converge: it stopped at its evaluation limit ({c['evaluations']} "
           "evaluations), so the calibration is not a least-squares solution and its residuals, chi-square and "
           f"outlier flags are those of an unfinished fit; do not use it as it is{hint}" for c in not_converged]
    worse = []
    for key, un in (("position", unit_name), ("orientation", angle)):
        before, after = metrics.get(f"{key}_rms_before"), metrics.get(f"{key}_rms_after")
        if before is not None and after is not None and after > before:
            worse.append(f"{key} rms {before / unit:.4g} -> {after / unit:.4g} {un}")
    if worse:
        inflated = [o["row"] for o in metrics.get("held_out_outliers", [])]
        held_hint = (f"; held-out row{'s' if len(inflated) > 1 else ''} {', '.join(map(str, inflated))} "
                     f"{'are' if len(inflated) > 1 else 'is'} not predicted by the fit either: a blunder among the "
                     "held-out poses inflates their rms before and after alike" if inflated else "")
        out.append(f"the calibrated model predicts the held-out poses worse than the nominal one "
                   f"({', '.join(worse)}): do not use it; {unfinished}gross errors in the data spoil a least-squares "
                   f"fit{hint}{held_hint}")
    chi2 = metrics.get("chi2_reduced")
    if chi2 is not None and chi2 > CHI2_WARNING:
        out.append(f"the fit's residuals are about {math.sqrt(chi2):.3g} times the stated noise (reduced chi-square "
                   f"{chi2:.3g}): {unfinished}gross errors in the data, a spec that is not this machine, or a stated "
                   f"noise far too small; do not use it before you know which{hint}")
    return out


def _rms(d, sl):
    d = np.asarray(d)
    if d.size == 0:
        return None
    return float(np.sqrt(np.mean(np.sum(d[:, sl] ** 2, axis=1))))


def validation_split(good, F: float, n_validation: int | None = None) -> tuple:
    """The held-out and fitted poses of ``good`` (pose indices), by a fixed permutation
    (:data:`VALIDATION_SEED`): ``(held, fit, n_val, F)``, ``n_val`` poses held out, ``round(F len(good))``
    (at least one when ``F > 0`` and there are two poses) or ``n_validation`` (then ``F`` is its share)."""
    perm = list(np.random.default_rng(VALIDATION_SEED).permutation(len(good)))
    if n_validation is not None:
        n_val = min(n_validation, len(good))
        F = n_val / max(len(good), 1)
    else:
        n_val = int(round(F * len(good)))
        if F > 0 and n_val == 0 and len(good) > 1:
            n_val = 1
    held = sorted(good[k] for k in perm[:n_val])
    fit = sorted(good[k] for k in perm[n_val:])
    return held, fit, n_val, F


def uncertainty(J, chi2_red: float) -> tuple:
    """Standard deviations of a fit from ``(JᵀJ)⁻¹ s²`` (``s²`` = ``chi2_red``), column-scaled:
    ``(s, cond, cov, std, covs)``: the singular values of the scaled ``J``, its condition number, the
    covariance, the standard deviations and the scaled ``(JᵀJ)⁻¹`` (for :func:`correlated_pairs`)."""
    js = np.linalg.norm(J, axis=0)
    js[js == 0] = 1.0
    _, s, Vt = np.linalg.svd(J / js, full_matrices=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    with np.errstate(divide="ignore"):
        covs = (Vt.T / s ** 2) @ Vt
    cov = covs / np.outer(js, js) * chi2_red
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return s, cond, cov, std, covs


def correlated_pairs(covs, names) -> list:
    """The pairs of identified values correlated at least :data:`STRONG_CORRELATION` (``metrics.strongly_correlated``),
    strongest first; ``names``: per column its public name."""
    corr = covs / np.sqrt(np.outer(np.diag(covs), np.diag(covs)))
    n = len(names)
    pairs = [{"a": names[a], "b": names[b], "correlation": float(corr[a, b])}
             for a in range(n) for b in range(a + 1, n) if abs(corr[a, b]) >= STRONG_CORRELATION]
    pairs.sort(key=lambda d: -abs(d["correlation"]))
    return pairs


def rms_metrics(hb, ha, fb, fa, position_only: bool) -> dict:
    """calibration.json's rms metrics of the pose differences (rows ``(δp; δω)``) held out and fitted,
    before and after."""
    P, O = slice(0, 3), slice(3, 6)
    return {
        "position_rms_before": _rms(hb, P),
        "position_rms_after": _rms(ha, P),
        "orientation_rms_before": None if position_only else _rms(hb, O),
        "orientation_rms_after": None if position_only else _rms(ha, O),
        "fit_position_rms_before": _rms(fb, P),
        "fit_position_rms_after": _rms(fa, P),
        "fit_orientation_rms_before": None if position_only else _rms(fb, O),
        "fit_orientation_rms_after": None if position_only else _rms(fa, O),
    }


def fit_metrics(n_held: int, n_fit: int, hb, ha, fb, fa, position_only: bool, chi2_red: float, cond: float,
                n_parameters: int) -> dict:
    """The head of calibration.json's ``metrics``: pose counts, :func:`rms_metrics`, the reduced χ², the
    condition number and the parameter count."""
    return {
        "held_out_poses": n_held,
        "fit_poses": n_fit,
        **rms_metrics(hb, ha, fb, fa, position_only),
        "chi2_reduced": chi2_red,
        "condition_number": cond,
        "parameters": n_parameters,
    }


def outlier_metrics(pairs, outliers, threshold: float) -> dict:
    """calibration.json's ``metrics`` on correlations and outliers (after the parameter counts)."""
    return {
        "strongly_correlated": pairs,
        "strong_correlation_threshold": STRONG_CORRELATION,
        "outliers": outliers,
        "outlier_threshold_chi2": threshold,
    }


__all__ = ["fit_metrics", "outlier_metrics", "correlated_pairs", "rms_metrics", "uncertainty", "validation_split", "CHI2_WARNING", "fit_warnings", "flag_outliers", "held_out_outliers", "prediction_chi2", "prediction_scores", "restore_consistent", "studentized_outliers"]
