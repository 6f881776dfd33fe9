"""Parameter and pose selection: the combined truly minimal set of machine + measurement frame +
probe (QR with column pivoting, re-selection at the fitted machine on a variety) and the greedy
D-optimal choice of poses with its observability indices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from symcal.calibration.model import _rows, label_name, MachineState, pose_jacobians
from symcal.calibration.settings import (PIVOT_TIE, REFINE_PASSES, REFINE_TAIL, SELECTION_POSES, SELECTION_RTOL,
                                         ZERO_COLUMN)
from symcal.model.parameters import all_parameters
from symcal.numeric.instance import Instance
from symcal.numeric.newton import is_overconstrained
from symcal.rank.selection import minimal_selection


def _labels(inst: Instance, position_only: bool, machine=None) -> list:
    """Candidate columns: the machine's (default: every MDH+β parameter of every limb), frame, probe."""
    if machine is None:
        machine = [(i, p) for i, li in enumerate(inst.limbs) for p in all_parameters(li.n)]
    return list(machine) + [("frame", k) for k in range(6)] + [("probe", k) for k in range(3 if position_only else 6)]


def _order(inst: Instance, labels) -> list:
    """Encoder offsets, then frame, probe, then the other parameters (limb order, base to end)."""
    def key(k):
        a, b = labels[k]
        if a == "frame":
            return (1, 0, k)
        if a == "probe":
            return (2, 0, k)
        li = inst.limbs[a]
        if li.limb.is_joint_variable(b) and b.index in li.measured:
            return (0, a, k)
        return (3, a) + tuple(b.sort_key)

    return sorted(range(len(labels)), key=key)


def _is_offset(inst: Instance, label) -> bool:
    a, b = label
    if a in ("frame", "probe"):
        return False
    li = inst.limbs[a]
    return li.limb.is_joint_variable(b) and b.index in li.measured


def pivoted_order(A, order, forced) -> tuple:
    """Column order for the minimal selection of the column-scaled stack ``A`` (m × C):
    the ``forced`` columns first (in ``order``), then the others by QR with column pivoting
    of their components orthogonal to the forced ones (near ties, within :data:`PIVOT_TIE`, in ``order``).

    Returns the column indices in that order (deterministic).  A greedy walk in the plain preference order keeps the first
    column that is independent *at all*; a nearly dependent one kept early makes the dropped
    parameters regroup into it with coefficients of hundreds, and the nonlinear fit then needs
    kept values far from zero, where the model is no longer the linearized one.  Pivoting
    keeps a well-conditioned basis of the same span.
    """
    A = np.asarray(A, dtype=float)
    forced = [k for k in order if k in set(forced)]
    others = [k for k in order if k not in set(forced)]
    Q = np.zeros((A.shape[0], 0))
    tol = SELECTION_RTOL * (np.linalg.norm(A, 2) if A.size else 0.0)
    for k in forced:
        r = A[:, k] - Q @ (Q.T @ A[:, k])
        r = r - Q @ (Q.T @ r)
        if np.linalg.norm(r) > tol:
            Q = np.column_stack([Q, r / np.linalg.norm(r)])
    if not others:
        return forced
    # greedy pivoting (Businger-Golub): take the column of largest residual norm; among columns within
    # PIVOT_TIE of the largest, the first in the preference order, so that round-off (symmetric
    # geometries have exact ties) cannot change the choice
    R = A[:, others] - Q @ (Q.T @ A[:, others])
    R = R - Q @ (Q.T @ R)
    left = list(range(len(others)))
    picked = []
    while left:
        norms = np.linalg.norm(R[:, left], axis=0)
        top = float(np.max(norms))
        if top <= tol:
            break
        t = next(i for i, v in zip(left, norms) if v >= (1.0 - PIVOT_TIE) * top)
        q = R[:, t] / np.linalg.norm(R[:, t])
        left.remove(t)
        picked.append(t)
        R[:, left] -= np.outer(q, q @ R[:, left])
    picked += left  # dependent on the picked ones: dropped by the selection
    return forced + [others[t] for t in picked]


@dataclass
class ModelSelection:
    """The combined model's columns: ``labels`` (kept), ``candidates``, the regrouping."""

    labels: list
    candidates: list
    dropped: list
    unobservable: list
    regrouping: dict
    rank: int


def selection_sample(configs) -> list:
    """The configurations that decide the minimal set: all of them up to :data:`SELECTION_POSES`, else
    that many evenly spaced (the set is a property of the model, and the selection's stack and column
    pivoting would otherwise grow with the data)."""
    configs = list(configs)
    if len(configs) <= SELECTION_POSES:
        return configs
    return [configs[int(k)] for k in np.linspace(0, len(configs) - 1, SELECTION_POSES).round()]


def combined_selection(inst: Instance, configs, state: MachineState, position_only: bool, w,
                       machine=None, select: bool = True) -> ModelSelection:
    """The truly minimal set of machine + frame + probe over ``configs`` (closed
    configurations of the machine in ``state``), by :func:`minimal_selection` on the
    weighted, column-scaled stack."""
    cand = _labels(inst, position_only, machine)
    rows = _rows(position_only)
    A = (pose_jacobians(inst, list(configs), state, cand)[:, rows] * w[:, None]).reshape(-1, len(cand))
    scale = np.linalg.norm(A, axis=0)
    # a column below ZERO_COLUMN of the largest one is unobservable (e.g. a passive joint's offset):
    # zero it rather than scale round-off up to unit norm
    typical = float(np.max(scale)) if np.any(scale > 0) else 1.0
    A[:, scale <= ZERO_COLUMN * typical] = 0.0
    scale[scale <= ZERO_COLUMN * typical] = 1.0
    if not select:
        return ModelSelection(cand, cand, [], [], {}, int(np.linalg.matrix_rank(A / scale)))
    As = A / scale
    order = _order(inst, cand)
    # encoder offsets, frame and probe first, then the others by column pivoting (:func:`pivoted_order`)
    forced = [k for k in order if cand[k][0] in ("frame", "probe") or _is_offset(inst, cand[k])]
    sel = minimal_selection(As, cand, pivoted_order(As, order, forced), rtol=SELECTION_RTOL)
    kept = [lab for lab in cand if lab in set(sel.kept)]
    regroup = {label_name(d): {label_name(k): c * scale[cand.index(d)] / scale[cand.index(k)] for k, c in co.items()}
               for d, co in sel.coefficients.items() if co}
    return ModelSelection(kept, cand, [label_name(d) for d in sel.dropped], [label_name(d) for d in sel.unobservable],
                          regroup, sel.rank)


def on_variety(inst: Instance) -> bool:
    """Whether the nominal machine lies on a variety that geometric errors leave: a limb
    with conditions held by the closure or a translational platform
    (:func:`symcal.derive.variety.limb_variety`).  Its minimal set is minimal *on the variety*;
    the machine with errors is off it, where more parameters act (see :func:`refine_selection`)."""
    return any(li.limb.has_variety for li in inst.limbs)


def nominal_is_special(inst: Instance) -> bool:
    """Whether :func:`calibrate_measurements` refines the minimal set at the fitted machine
    (:func:`refine_selection`): the machine is on a variety (:func:`on_variety`), or it is
    overconstrained (:func:`~symcal.numeric.newton.is_overconstrained`: its nominal machine
    assembles without stress, a machine with errors has finite assembly errors; the planar
    3-RRR's axes are parallel only at nominal).  A mechanism of the paper's family is not."""
    return on_variety(inst) or is_overconstrained(inst)


def refine_selection(inst: Instance, state: MachineState, res, prob, sel: ModelSelection, position_only: bool, w,
                     fit_stage) -> tuple:
    """Re-select the combined minimal set at the fitted machine and fit again while it grows.

    On a variety (:func:`on_variety`) the nominal machine is a special point: parameters
    whose error twists do no work on the variety's wrenches (Eq. 13 there) act on a machine
    with errors, which has left the variety (its held parallelism is broken).  So is the
    nominal machine of an overconstrained mechanism (:func:`nominal_is_special`).  After the fit
    of the nominal minimal set, the set is selected again at the fitted machine (its closed
    configurations); if it is larger, the larger set is fitted from there.  The refit is
    accepted when the weighted residual's χ² falls by more than the ``1 - REFINE_TAIL``
    quantile of χ² with as many degrees of freedom as parameters were added (a likelihood
    ratio test of nested models); at most :data:`REFINE_PASSES` passes.

    Parameters
    ----------
    fit_stage : callable
        ``fit_stage(labels, anchor_state, starts) -> (state, result, problem)``.

    Returns
    -------
    state, result, problem, selection, record
        The accepted fit and ``record`` (``rank_at_nominal``, ``rank_at_estimate``,
        ``passes``: per pass ``rank``, ``parameters``, ``chi2_drop``, ``chi2_needed``,
        ``accepted``), the ``metrics.refinement`` of calibration.json.
    """
    from scipy.special import chdtri  # scipy.stats.chi2.isf's kernel, the same number (scipy.stats imports slowly)

    record = {"rank_at_nominal": sel.rank, "rank_at_estimate": sel.rank, "passes": []}
    for _ in range(REFINE_PASSES):
        closed = prob.configs(res.x)
        if any(c is None for c in closed):
            break
        new = combined_selection(inst, selection_sample(closed), state, position_only, w)
        added = len(new.labels) - len(sel.labels)
        if added <= 0:
            break
        st2, res2, pr2 = fit_stage(new.labels, state, prob.starts)
        drop = float(2.0 * (res.cost - res2.cost))
        need = float(chdtri(added, REFINE_TAIL))
        accepted = drop > need
        record["passes"].append({"rank": int(new.rank), "parameters": len(new.labels), "chi2_drop": drop,
                                 "chi2_needed": need, "accepted": bool(accepted)})
        if not accepted:
            break
        state, res, prob, sel = st2, res2, pr2, new
        record["rank_at_estimate"] = int(new.rank)
    return state, res, prob, sel, record


def observability(A) -> dict:
    """Observability indices of a (weighted, column-scaled) stacked matrix:
    ``O1 = (Π σ)^(1/C) / sqrt(m)`` (Borm & Menq) and ``σ_min``."""
    s = np.linalg.svd(A, compute_uv=False)
    m, c = A.shape
    if c == 0 or s[-1] <= 0:
        return {"O1": 0.0, "sigma_min": float(s[-1]) if s.size else 0.0}
    return {"O1": float(np.exp(np.mean(np.log(s))) / math.sqrt(m)), "sigma_min": float(s[-1])}


def greedy_selection(blocks, n, eps=1e-6) -> list:
    """Greedy D-optimal choice of ``n`` of the blocks (each rows × C): each step adds the
    block that maximizes ``log det`` of the information matrix.

    The blocks are first expressed in an orthonormal basis of their column span over all
    candidates (SVD of the stacked blocks), so the small regularization ``eps`` and with it
    the choice do not depend on which parameters represent that span."""
    A = np.vstack(blocks)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > s[0] * 1e-12 if s.size and s[0] > 0 else np.zeros(0, dtype=bool)
    T = Vt[keep].T / s[keep]
    blocks = [b @ T for b in blocks]
    C = blocks[0].shape[1]
    M = eps * np.eye(C) * max(1.0, float(np.mean([np.sum(b * b) for b in blocks])) / C)
    chosen, left = [], list(range(len(blocks)))
    same = len({b.shape for b in blocks}) == 1
    S = np.stack(blocks) if same and blocks else None
    for _ in range(n):
        Minv = np.linalg.inv(M)
        best, bk = -np.inf, None
        if S is not None and left:
            # all candidates at once: the same products and LU per block as one by one (stacked
            # matmul and slogdet run the same BLAS/LAPACK calls per matrix); the first largest wins
            B = S[left]
            vals = np.linalg.slogdet(np.eye(B.shape[1]) + np.matmul(np.matmul(B, Minv), np.swapaxes(B, 1, 2)))[1]
            for k, val in zip(left, vals.tolist()):
                if val > best:
                    best, bk = val, k
        else:
            for k in left:
                B = blocks[k]
                val = np.linalg.slogdet(np.eye(B.shape[0]) + B @ Minv @ B.T)[1]
                if val > best:
                    best, bk = val, k
        chosen.append(bk)
        left.remove(bk)
        M = M + blocks[bk].T @ blocks[bk]
    return chosen


__all__ = ["ModelSelection", "combined_selection", "greedy_selection", "nominal_is_special", "observability", "on_variety", "pivoted_order", "refine_selection", "selection_sample"]
