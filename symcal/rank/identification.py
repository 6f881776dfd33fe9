"""Numeric identification matrices at one configuration: the symcal MDH+β path.

The platform pose error twist ``ξ`` (about the platform reference point ``P``, base
coordinates, ``(linear; angular)``) along the MDH+β path (Eq. 1, 2, 8): for limb ``i`` at
a configuration, Eq. (6) reads ``ξ = J_{p,i} δq_i + E_i η_i`` — ``J_{p,i}`` the passive
joint twists (:func:`joint_twists`), ``E_i`` the unit error twists of Eq. (2) of the chosen
parameters (:func:`limb_error_twists`; the actuated joint's encoder offset is one of
them).  Projecting with an orthonormal basis ``W_i`` of the complement of
``span(J_{p,i})`` — under the plain-dot reciprocal product these are exactly the unit
wrenches of actuation and constraint of Eq. (7) — eliminates ``δq_i``:
``W_iᵀ ξ = W_iᵀ E_i η_i = Λ_i η_i`` (Eq. 8).  Stacking the limbs, ``W = [W_1 … W_l]`` is
6×6 and ``ξ = G η`` with ``G = W^{-T} diag(Λ_i)`` (:func:`identification_matrix`).

The independent check of this path is :class:`symcal.rank.referee.Referee`; the rank over
sampled configurations is :func:`symcal.rank.stacked.stacked_rank`, the minimal column set
:func:`symcal.rank.selection.minimal_selection`.  The thresholds below are the rank
package's (the true rank's cache key reads them here).
"""

from __future__ import annotations

from dataclasses import dataclass

import mpmath
import numpy as np

from symcal.errors import GeometryError, SingularError, SpecError
from symcal.numeric.instance import (
    FLOAT,
    Instance,
    check_configuration,
    check_joint_vector,
    check_limb_index,
    limb_frames,
)
from symcal.numeric.kinematics import closure_residual
from symcal.model.parameters import Parameter, all_parameters, unit_twist

#: A limb whose passive joint twists have σ_min/σ_max below this is singular.
LIMB_RCOND = 1e-8
#: The stacked wrench matrix ``W`` (or the referee's square system) is singular above this.
W_COND_MAX = 1e8
#: A configuration must close to this (max-norm residual) to be used.
CLOSURE_TOL = 1e-8


def _line(r, s, c):
    """Unit rotation about the line through ``r`` along ``s``, about point ``c``: ``((r−c)×s; s)``."""
    # Spelled out, not symcal.model.screws.line_twists: the mp backend passes mpmath object
    # arrays here, which line_twists would round to float.
    d = r - c
    return np.concatenate([
        np.array([d[1] * s[2] - d[2] * s[1], d[2] * s[0] - d[0] * s[2], d[0] * s[1] - d[1] * s[0]], dtype=s.dtype),
        s,
    ])


def _free(s):
    return np.concatenate([s, s * 0])  # s * 0 keeps the dtype (mpmath objects in mp mode): not free_twists


def error_twist(F, p: Parameter, c):
    """Unit error twist of Eq. (2) of parameter ``p`` from the frame poses ``F`` (the table of
    :func:`~symcal.model.parameters.unit_twist`), about the point ``c``."""
    return unit_twist(p, lambda k: F[k][:3, 3], lambda k, col: F[k][:3, col], lambda r, s: _line(r, s, c), _free)


def joint_twist(F, kind: str, j: int, c):
    return _line(F[j][:3, 3], F[j][:3, 2], c) if kind == "R" else _free(F[j][:3, 2])


def _check_param_list(li, params) -> tuple:
    n = li.n
    if params is None:
        return tuple(all_parameters(n))
    out = []
    for p in params:
        if isinstance(p, str):
            p = Parameter.parse(p)
        if not isinstance(p, Parameter):
            raise SpecError(f"parameters must be Parameter objects or names like 'dtheta1', got {p!r}")
        top = n + 1 if p.kind in ("theta", "d") else n
        if not 0 <= p.index <= top:
            raise SpecError(f"{li.limb.name}: parameter {p.name} is out of range (index 0..{top} for {p.kind})")
        out.append(p)
    if len(set(out)) != len(out):
        raise SpecError(f"{li.limb.name}: repeated parameters in {[p.name for p in out]}")
    return tuple(out)


def _check_params(inst: Instance, params) -> list:
    if params is None:
        return [tuple(all_parameters(li.n)) for li in inst.limbs]
    if not isinstance(params, (list, tuple)) or len(params) != len(inst.limbs):
        raise SpecError(f"params: expected a sequence of {len(inst.limbs)} parameter lists (one per limb, None = all)")
    return [_check_param_list(li, p) for li, p in zip(inst.limbs, params)]


def _point(about):
    c = np.asarray(about, dtype=float).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise SpecError(f"about must be a point [x, y, z], got {about!r}")
    return c


def joint_twists(instance: Instance, i: int, q, about=None) -> np.ndarray:
    """Unit joint twists of limb ``i`` at joint values ``q``.

    Parameters
    ----------
    instance : Instance
    i : int
        Limb index.
    q : array_like, shape (n,)
    about : array_like, shape (3,), optional
        Reference point; default the limb's end-frame origin ``A_{n+2}`` (= the
        platform point ``P`` at a closed configuration).

    Returns
    -------
    ndarray, shape (6, n)
        Column ``j−1``: ``(r_j × w_j; w_j)`` about the point for a revolute joint,
        ``(w_j; 0)`` for a prismatic one, base coordinates.
    """
    li = check_limb_index(instance, i)
    qv = check_joint_vector(li, q)
    F = limb_frames(li, qv, {}, FLOAT)
    c = F[-1][:3, 3] if about is None else _point(about)
    return np.array([joint_twist(F, li.limb.kinds[j - 1], j, c) for j in range(1, li.n + 1)]).T


def limb_error_twists(instance: Instance, i: int, q, params=None, about=None) -> np.ndarray:
    """Unit error twists of Eq. (2) of limb ``i`` at joint values ``q``.

    ``θ_j``: line through ``A_j`` along ``z_j``; ``d_j``: free ``z_j``; ``a_j``:
    free ``x_{j+1}``; ``α_j``: line through ``A_{j+1}`` along ``x_{j+1}``;
    ``β_j``: line through ``A_{j+1}`` along ``y_{j+1}`` — from the MDH frames of
    Eq. (1) at ``q``, in base coordinates.

    Parameters
    ----------
    instance : Instance
    i : int
        Limb index.
    q : array_like, shape (n,)
    params : sequence of Parameter or str, optional
        Default: all ``5n + 7`` parameters (:func:`~symcal.model.parameters.all_parameters`).
    about : array_like, shape (3,), optional
        Reference point; default the limb's end-frame origin (the platform point ``P``).

    Returns
    -------
    ndarray, shape (6, len(params))
    """
    li = check_limb_index(instance, i)
    qv = check_joint_vector(li, q)
    ps = _check_param_list(li, params)
    F = limb_frames(li, qv, {}, FLOAT)
    c = F[-1][:3, 3] if about is None else _point(about)
    if not ps:
        return np.zeros((6, 0))
    return np.array([error_twist(F, p, c) for p in ps]).T


@dataclass
class IdentificationBlocks:
    """The pieces of ``ξ = G η`` at one configuration (Eq. 6–8).

    Attributes
    ----------
    G : ndarray, shape (6, C)
        Identification matrix, ``C = Σ_i len(params_i)``.
    W : ndarray, shape (6, 6)
        ``[W_1 … W_l]``: orthonormal bases of the complements of the passive
        joint twists (unit wrenches of actuation and constraint, Eq. 7).
    projections : list of ndarray, shape (6 − #passive_i, len(params_i))
        ``Λ_i = W_iᵀ E_i`` (Eq. 8): one row per unit wrench of actuation or
        constraint of limb ``i``.
    columns : list of (int, Parameter)
        Column labels of ``G``.
    """

    G: np.ndarray
    W: np.ndarray
    projections: list
    columns: list


def wrench_complement(Jp, name: str, bk):
    """Orthonormal basis of the complement of ``span(Jp)`` (6 × (6 − k))."""
    k = Jp.shape[1]
    if bk.kind == "float":
        if k == 0:
            return np.eye(6)
        U, s, _ = np.linalg.svd(Jp, full_matrices=True)
        if s[-1] <= LIMB_RCOND * s[0]:
            raise SingularError(
                f"limb {name} is singular here: its passive joint twists are dependent (σ_min/σ_max = {s[-1] / s[0]:.2e})"
            )
        return U[:, k:]
    if k == 0:
        return np.array(mpmath.eye(6).tolist(), dtype=object)
    Q, _ = mpmath.qr(mpmath.matrix(Jp.tolist()), mode="full")
    return np.array([[Q[r, c] for c in range(k, 6)] for r in range(6)], dtype=object)


def _mdh_blocks(inst: Instance, qs, params, bk, c=None):
    """(W, [Λ_i], G) at one configuration for backend ``bk``."""
    frames = [limb_frames(li, q, {}, bk) for li, q in zip(inst.limbs, qs)]
    if c is None:
        c = frames[0][-1][:3, 3]
    Ws, Ls = [], []
    for li, F, ps in zip(inst.limbs, frames, params):
        Jp = np.array([joint_twist(F, li.limb.kinds[j - 1], j, c) for j in li.passive], dtype=object if bk.kind == "mp" else float)
        Jp = Jp.T if Jp.size else np.zeros((6, 0), dtype=Jp.dtype)
        Wi = wrench_complement(Jp, li.limb.name, bk)
        E = np.array([error_twist(F, p, c) for p in ps], dtype=Wi.dtype).T if ps else np.zeros((6, 0), dtype=Wi.dtype)
        Ws.append(Wi)
        Ls.append(Wi.T @ E if ps else np.zeros((Wi.shape[1], 0), dtype=Wi.dtype))
    W = np.hstack(Ws)
    over = W.shape[1] > 6 and inst.mechanism is not None and inst.mechanism.overconstrained
    if W.shape != (6, 6) and not over:
        raise GeometryError(
            f"{inst.name}: the limbs give {W.shape[1]} wrenches of actuation and constraint, not 6 (over- or under-constrained)"
        )
    total = sum(L.shape[1] for L in Ls)
    Lam = np.zeros((W.shape[1], total), dtype=W.dtype)
    if bk.kind == "mp":
        Lam[:, :] = mpmath.mpf(0)
    r0 = c0 = 0
    for L in Ls:
        Lam[r0: r0 + L.shape[0], c0: c0 + L.shape[1]] = L
        r0 += L.shape[0]
        c0 += L.shape[1]
    if over:  # redundant constraints: the least-squares closure (symcal.rank.overconstrained)
        if bk.kind != "float":
            raise SpecError(f"{inst.name}: the high-precision mode is not supported for overconstrained mechanisms yet")
        sw = np.linalg.svd(W, compute_uv=False)
        cw = float(sw[0] / sw[5]) if sw[5] > 0 else float("inf")
        if not np.isfinite(cw) or cw > W_COND_MAX:
            raise SingularError(
                f"{inst.name}: the wrenches of actuation and constraint do not span the 6 wrench dimensions here "
                f"(σ_1/σ_6 = {cw:.3g})"
            )
        G = np.linalg.lstsq(W.T, Lam, rcond=None)[0] if total else np.zeros((6, 0))
        return W, Ls, G
    if bk.kind == "float":
        cw = np.linalg.cond(W)
        if not np.isfinite(cw) or cw > W_COND_MAX:
            raise SingularError(
                f"{inst.name}: the wrenches of actuation and constraint are dependent here (cond(W) = {cw:.3g})"
            )
        G = np.linalg.solve(W.T, Lam) if total else np.zeros((6, 0))
    else:
        Winv_T = mpmath.inverse(mpmath.matrix(W.T.tolist()))
        G = np.array(Winv_T.tolist(), dtype=object) @ Lam
    return W, Ls, G


def identification_matrix(instance: Instance, q, params=None, return_blocks: bool = False):
    """The identification matrix ``G`` with ``ξ = G η`` at one configuration (Eq. 8).

    Parameters
    ----------
    instance : Instance
    q : sequence of array_like
        Closed configuration, one joint array ``(n_i,)`` per limb.
    params : sequence of sequences of Parameter, optional
        The parameters (columns) of each limb; default all ``5n_i + 7``.
    return_blocks : bool
        Return an :class:`IdentificationBlocks` instead of ``G``.

    Returns
    -------
    G : ndarray, shape (6, Σ_i len(params_i))
        Platform pose error twist about ``P`` (base coordinates) per unit error.

    Raises
    ------
    GeometryError
        If the configuration does not close (residual > :data:`CLOSURE_TOL`).
    SingularError
        If a limb's passive twists are dependent or ``W`` is ill-conditioned
        (cond > :data:`W_COND_MAX`).
    """
    qs = check_configuration(instance, q)
    ps = _check_params(instance, params)
    res = closure_residual(instance, qs)
    if res > CLOSURE_TOL:
        raise GeometryError(f"{instance.name}: the configuration does not close (residual {res:.3g})")
    W, Ls, G = _mdh_blocks(instance, qs, ps, FLOAT)
    if not return_blocks:
        return G
    cols = [(i, p) for i, pl in enumerate(ps) for p in pl]
    return IdentificationBlocks(G, W, Ls, cols)


__all__ = [
    "joint_twists",
    "limb_error_twists",
    "identification_matrix",
    "IdentificationBlocks",
]
