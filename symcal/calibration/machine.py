"""The parallel-mechanism machine of the calibration: the Eq. (8) identification matrix of the
platform pose w.r.t. the MDH+β deviations, batched over configurations (for an overconstrained
mechanism the least-squares closure's ``(Wᵀ)⁺ Λ``, :mod:`symcal.rank.overconstrained`).
"""

from __future__ import annotations

import math

import numpy as np

from symcal.calibration.settings import SINGULAR_W_OVERCONSTRAINED
from symcal.errors import SingularError
from symcal.model.parameters import Parameter
from symcal.numeric.closure import float_closure
from symcal.numeric.instance import Instance
from symcal.rank.identification import LIMB_RCOND, W_COND_MAX


def machine_jacobian(inst: Instance, qs, params, errors) -> np.ndarray:
    """Eq. (8) identification matrix ``G`` (6 × len(params)) at a configuration closed
    under ``errors`` (per limb, by nominal name), frames of the deviated geometry.

    Columns: platform pose error twist ``(δp; δω)`` about ``P`` in base coordinates per
    unit deviation of ``params`` (``[(limb index, Parameter), …]``).  For an
    overconstrained mechanism (more than 6 unit wrenches) the least-squares closure's
    ``(Wᵀ)⁺ Λ`` (:func:`least_squares_closure_model`, :mod:`symcal.rank.overconstrained`).
    """
    return machine_jacobians(inst, float_closure(inst).flat(qs)[None], params, errors)[0]


def _lines(r, s, c) -> np.ndarray:
    """:func:`~symcal.rank.identification.error_twist`'s unit line twists ``((r−c)×s; s)`` of a stack: r, s, c (B, 3)."""
    d = r - c
    return np.concatenate([np.stack([d[:, 1] * s[:, 2] - d[:, 2] * s[:, 1], d[:, 2] * s[:, 0] - d[:, 0] * s[:, 2],
                                     d[:, 0] * s[:, 1] - d[:, 1] * s[:, 0]], axis=1), s], axis=1)


def _frees(s) -> np.ndarray:
    return np.concatenate([s, s * 0], axis=1)


def _deviated_error_twists(F, p: Parameter, c, errors) -> np.ndarray:
    """Unit error twists of Eq. (2) at ``B`` configurations of a geometry with β deviations: frames
    ``F`` (n+3, B, 4, 4), ``c`` (B, 3); shape (B, 6).  ``a_j`` translates and ``α_j`` rotates along
    ``x'`` — the x axis *before* ``Rot(y, β_j)`` — ``x' = cos β x_{j+1} + sin β z_{j+1}`` (the
    twists of :func:`~symcal.rank.identification.error_twist` at β = 0)."""
    j = p.index
    b = errors.get(f"beta{p.index}", 0.0) if p.kind in ("a", "alpha") else 0.0
    if p.kind == "theta":
        return _lines(F[j][:, :3, 3], F[j][:, :3, 2], c)
    if p.kind == "d":
        return _frees(F[j][:, :3, 2])
    T = F[j + 1]
    if p.kind == "beta":
        return _lines(T[:, :3, 3], T[:, :3, 1], c)
    x = T[:, :3, 0] if b == 0.0 else math.cos(b) * T[:, :3, 0] + math.sin(b) * T[:, :3, 2]
    return _frees(x) if p.kind == "a" else _lines(T[:, :3, 3], x, c)


def machine_jacobians(inst: Instance, Q, params, errors) -> np.ndarray:
    """:func:`machine_jacobian` at ``B`` configurations at once: ``Q`` (B, N) their flat joint vectors
    (all closed under ``errors``); shape (B, 6, len(params)).  The same quantities, batched over the poses
    (one numpy call per limb and per parameter instead of per pose): a fit's Jacobian costs a small
    constant per pose.

    Raises
    ------
    SingularError
        If a limb or the wrench system is singular at one of the configurations.
    """
    fc = float_closure(inst)
    Q = np.asarray(Q, dtype=float).reshape(-1, fc.offsets[-1])
    B = Q.shape[0]
    frames = [None] * len(inst.limbs)
    for g, dev in zip(fc.groups, fc.deviations(errors)):
        F = g.frames_many(Q, dev)  # (n+3, B, L, 4, 4)
        for gi, i in enumerate(g.limbs):
            frames[i] = F[:, :, gi]
    c = frames[0][-1][:, :3, 3]
    Ws = []
    for li, F in zip(inst.limbs, frames):
        k = len(li.passive)
        if k == 0:
            Ws.append(np.broadcast_to(np.eye(6), (B, 6, 6)))
            continue
        Jp = np.stack([_lines(F[j][:, :3, 3], F[j][:, :3, 2], c) if li.limb.kinds[j - 1] == "R"
                       else _frees(F[j][:, :3, 2]) for j in li.passive], axis=2)
        U, sv, _ = np.linalg.svd(Jp, full_matrices=True)
        bad = sv[:, -1] <= LIMB_RCOND * sv[:, 0]
        if np.any(bad):
            t = int(np.argmax(bad))
            raise SingularError(f"limb {li.limb.name} is singular here: its passive joint twists are dependent "
                                f"(σ_min/σ_max = {sv[t, -1] / sv[t, 0]:.2e})")
        Ws.append(U[:, :, k:])
    W = np.concatenate(Ws, axis=2)
    cw = np.linalg.cond(W) if W.shape[2] == 6 else np.array([np.linalg.cond(x) for x in W])
    limit = SINGULAR_W_OVERCONSTRAINED if W.shape[2] > 6 else W_COND_MAX
    if not np.all(np.isfinite(cw)) or np.any(cw > limit):
        worst = float(np.max(np.where(np.isfinite(cw), cw, np.inf)))
        raise SingularError(f"{inst.name}: wrenches of actuation and constraint are dependent (cond {worst:.3g})")
    off = np.cumsum([0] + [w.shape[2] for w in Ws])
    Lam = np.zeros((B, W.shape[2], len(params)))
    for col, (i, p) in enumerate(params):
        E = _deviated_error_twists(frames[i], p, c, errors[i])
        Lam[:, off[i]: off[i + 1], col] = np.matmul(np.swapaxes(Ws[i], 1, 2), E[..., None])[..., 0]
    if W.shape[2] > 6:
        return np.array([least_squares_closure_model(Wb, Lb) for Wb, Lb in zip(W, Lam)])
    return np.linalg.solve(np.swapaxes(W, 1, 2), Lam)


def least_squares_closure_model(W, Lam) -> np.ndarray:
    """The pose error of the least-squares closure, ``(Wᵀ)⁺ Λ`` (:mod:`symcal.rank.overconstrained`).

    Parameters
    ----------
    W : ndarray, shape (6, m), m > 6
        The stacked orthonormal per-limb wrench bases (Eq. 7), of rank 6.
    Lam : ndarray, shape (m, k)
        Their projections ``W_iᵀ E_i`` of the error twists (Eq. 8).

    Returns
    -------
    ndarray, shape (6, k)
        The Moore–Penrose solution of ``Wᵀ ξ = Λ`` (``lstsq``).  Used as the
        Gauss–Newton Jacobian of the fits at an errored configuration (its frames
        closed in the least-squares sense), where it is exact to first order.
    """
    return np.linalg.lstsq(W.T, Lam, rcond=None)[0]


__all__ = ["least_squares_closure_model", "machine_jacobian", "machine_jacobians"]
