"""The minimal parameter selection: a truly minimal column set and the regrouping.

:func:`minimal_selection` picks a truly minimal column set of a stacked identification
matrix (:func:`~symcal.rank.stacked.stacked_matrix`) greedily in a preference order
(:func:`preference_order`: encoder offsets first) and regroups every dropped column onto
the kept ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from symcal.errors import SpecError
from symcal.model.parameters import Parameter
from symcal.numeric.instance import Instance
from symcal.rank.stacked import RTOL_DOUBLE

#: Regrouping coefficients below this fraction of the largest one are reported as 0.
COEF_RTOL = 1e-8


@dataclass
class Selection:
    """A truly minimal column set of a stacked matrix and the regrouping.

    Attributes
    ----------
    kept : list
        Labels of the kept (identifiable) columns, in the order chosen.
    dropped : list
        Labels of the dropped columns (preference order).
    unobservable : list
        The dropped columns that are zero (norm ≤ ``rtol · ‖A‖₂``): no effect on
        the pose error at all (e.g. passive joints' offsets).
    coefficients : dict
        ``dropped label -> {kept label: coefficient}``: column = Σ coefficient ·
        kept column (least squares; coefficients below :data:`COEF_RTOL` of the
        largest are omitted; empty for unobservable columns).  Identifying the
        kept parameters then estimates ``η_kept + Σ_dropped c · η_dropped``.
    residuals : dict
        ``dropped label -> ‖K c − a‖ / ‖a‖`` (0 for unobservable columns).
    rank : int
    """

    kept: list
    dropped: list
    unobservable: list
    coefficients: dict
    residuals: dict
    rank: int


def preference_order(labels: Sequence, instance: Instance) -> list:
    """Column indices with encoder offsets first: the measured (actuated) joints'
    offsets, then the other joint variables, then everything else base to end
    (limb order).  ``labels`` are ``(limb, Parameter)`` as from :func:`~symcal.rank.stacked.stacked_matrix`."""
    def rank(k):
        i, p = labels[k][0], labels[k][1]
        li = instance.limbs[i]
        if isinstance(p, Parameter) and li.limb.is_joint_variable(p):
            return (0 if p.index in li.measured else 1, i, p.sort_key)
        key = p.sort_key if isinstance(p, Parameter) else (k,)
        return (2, i, key)

    return sorted(range(len(labels)), key=rank)


def minimal_selection(A, labels: Sequence, order: Sequence[int] | None = None, rtol: float = RTOL_DOUBLE) -> Selection:
    """Greedy truly-minimal column selection with regrouping.

    Walks the columns in ``order`` and keeps a column when its component
    orthogonal to the kept ones (Gram–Schmidt, re-orthogonalized) exceeds
    ``rtol · ‖A‖₂`` — the incremental rank grows.  Each dropped column is then
    expressed as a least-squares combination of the kept ones.

    Parameters
    ----------
    A : array_like, shape (m, C)
        Stacked identification matrix (:func:`~symcal.rank.stacked.stacked_matrix`).
    labels : sequence, length C
    order : sequence of int, optional
        Preference order (e.g. :func:`preference_order`); default column order.
    rtol : float

    Returns
    -------
    Selection
    """
    A = np.asarray(A, dtype=float)
    m, c = A.shape
    if len(labels) != c:
        raise SpecError(f"{len(labels)} labels for {c} columns")
    order = list(range(c)) if order is None else [int(k) for k in order]
    if sorted(order) != list(range(c)):
        raise SpecError("order must be a permutation of the column indices")
    norm = np.linalg.norm(A, 2) if A.size else 0.0
    Q = np.zeros((m, 0))
    kept = []
    for k in order:
        a = A[:, k]
        r = a - Q @ (Q.T @ a)
        r = r - Q @ (Q.T @ r)
        nr = np.linalg.norm(r)
        if nr > rtol * norm and norm > 0:
            Q = np.column_stack([Q, r / nr])
            kept.append(k)
    kept_set = set(kept)
    dropped = [k for k in order if k not in kept_set]
    zero = [k for k in dropped if not np.linalg.norm(A[:, k]) > rtol * norm]
    coefficients, residuals = {}, {}
    for d in zero:
        coefficients[labels[d]] = {}
        residuals[labels[d]] = 0.0
    live = [k for k in dropped if k not in set(zero)]
    if live:
        K = A[:, kept]
        X, *_ = np.linalg.lstsq(K, A[:, live], rcond=None)
        for col, d in enumerate(live):
            x = X[:, col]
            big = float(np.max(np.abs(x)))
            coefficients[labels[d]] = {
                labels[kept[t]]: float(x[t]) for t in range(len(kept)) if abs(x[t]) > COEF_RTOL * big
            }
            a = A[:, d]
            residuals[labels[d]] = float(np.linalg.norm(K @ x - a) / np.linalg.norm(a))
    return Selection(
        [labels[k] for k in kept], [labels[k] for k in dropped], [labels[k] for k in zero], coefficients, residuals, len(kept)
    )


__all__ = ["minimal_selection", "preference_order", "Selection"]
