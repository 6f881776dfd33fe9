"""Numeric identification matrices and their rank over sampled configurations.

Two independent paths lead to the platform pose error twist ``ξ`` (about the
platform reference point ``P``, base coordinates, ``(linear; angular)``):

(a) **symcal path** (MDH+β, Eq. 1, 2, 8).  For limb ``i`` at a configuration,
    Eq. (6) reads ``ξ = J_{p,i} δq_i + E_i η_i`` — ``J_{p,i}`` the passive joint
    twists, ``E_i`` the unit error twists of Eq. (2) of the chosen parameters
    (:func:`limb_error_twists`; the actuated joint's encoder offset is one of
    them).  Projecting with an orthonormal basis ``W_i`` of the complement of
    ``span(J_{p,i})`` — under the plain-dot reciprocal product these are exactly
    the unit wrenches of actuation and constraint of Eq. (7) — eliminates
    ``δq_i``: ``W_iᵀ ξ = W_iᵀ E_i η_i = Λ_i η_i`` (Eq. 8).  Stacking the limbs,
    ``W = [W_1 … W_l]`` is 6×6 and ``ξ = G η`` with ``G = W^{-T} diag(Λ_i)``
    (:func:`identification_matrix`).

(b) **referee** (:class:`Referee`), written independently of MDH and of (a):
    reads only :meth:`~symcal.numeric.instance.Instance.to_json` (the joint lines at
    home), builds a product-of-exponentials model, puts a complete redundant
    6-parameter error twist on every link (before joint 1, between all joints,
    after joint n: ``6(n+1)`` per limb) and eliminates the passive joint
    deviations by solving the stacked square system
    ``ξ − J_{p,i} δq_i = C_i η_i`` (all limbs) for ``(ξ, δq)``.

:func:`stacked_rank` stacks either matrix over configurations and reports the
rank, the singular values and their gap, and the per-limb ranks: because
``W`` is invertible at a non-singular configuration and ``diag(Λ_i)`` is block
diagonal, ``rank = Σ_i rank(stack_k Λ_{i,k})``.  A high-precision mode refines
the configurations with mpmath Newton and computes the singular values in
mpmath (through the Gram matrix and ``mp.eigsy``), where the gap is decisive.
:func:`minimal_selection` picks a truly minimal column set greedily in a
preference order and regroups every dropped column onto the kept ones.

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
from typing import Sequence

import mpmath
import numpy as np

from symcal.errors import GeometryError, SingularError, SpecError
from symcal.figures import EPS_DOUBLE, resolved_gap
from symcal.numeric.instance import (
    FLOAT,
    Instance,
    MPBackend,
    check_configuration,
    check_joint_vector,
    check_limb_index,
    limb_frames,
    mp_instance,
)
from symcal.numeric.kinematics import closure_residual
from symcal.numeric.newton import refine_configuration
from symcal.model.parameters import Parameter, all_parameters

#: A limb whose passive joint twists have σ_min/σ_max below this is singular.
LIMB_RCOND = 1e-8
#: The stacked wrench matrix ``W`` (or the referee's square system) is singular above this.
W_COND_MAX = 1e8
#: A configuration must close to this (max-norm residual) to be used.
CLOSURE_TOL = 1e-8
#: Default relative rank threshold in double precision (σ_k > RTOL_DOUBLE · σ_1).
RTOL_DOUBLE = 1e-8
#: Regrouping coefficients below this fraction of the largest one are reported as 0.
COEF_RTOL = 1e-8


# --------------------------------------------------------------------------------------
# (a) symcal path
# --------------------------------------------------------------------------------------

def _line(r, s, c):
    """Unit rotation about the line through ``r`` along ``s``, about point ``c``: ``((r−c)×s; s)``."""
    d = r - c
    return np.concatenate([
        np.array([d[1] * s[2] - d[2] * s[1], d[2] * s[0] - d[0] * s[2], d[0] * s[1] - d[1] * s[0]], dtype=s.dtype),
        s,
    ])


def _free(s):
    return np.concatenate([s, s * 0])


def error_twist(F, p: Parameter, c):
    """Unit error twist of Eq. (2) of parameter ``p`` from the frame poses ``F``."""
    j = p.index
    if p.kind == "theta":
        return _line(F[j][:3, 3], F[j][:3, 2], c)
    if p.kind == "d":
        return _free(F[j][:3, 2])
    if p.kind == "a":
        return _free(F[j + 1][:3, 0])
    if p.kind == "alpha":
        return _line(F[j + 1][:3, 3], F[j + 1][:3, 0], c)
    return _line(F[j + 1][:3, 3], F[j + 1][:3, 1], c)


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


# --------------------------------------------------------------------------------------
# (b) referee: POE from the JSON lines only
# --------------------------------------------------------------------------------------

def _ref_hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _ref_exp(screw, kind: str, t: float) -> np.ndarray:
    """``exp(ξ̂ t)`` of a unit joint screw ``ξ = (v; ω)`` about the base origin (4×4)."""
    v, w = screw[:3], screw[3:]
    g = np.eye(4)
    if kind == "P":
        g[:3, 3] = v * t
        return g
    K = _ref_hat(w)
    R = np.eye(3) + math.sin(t) * K + (1.0 - math.cos(t)) * (K @ K)
    g[:3, :3] = R
    g[:3, 3] = (np.eye(3) - R) @ np.cross(w, v) + np.outer(w, w) @ v * t
    return g


def _ref_adjoint(g) -> np.ndarray:
    """6×6 adjoint of ``g`` on ``(linear; angular)`` twists about the base origin."""
    R, p = g[:3, :3], g[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[:3, 3:] = _ref_hat(p) @ R
    A[3:, 3:] = R
    return A


def _ref_shift(c) -> np.ndarray:
    """Twist coordinates about the base origin -> about point ``c``: ``v_c = v − c × ω``."""
    S = np.eye(6)
    S[:3, 3:] = -_ref_hat(c)
    return S


class Referee:
    """Independent POE model of a mechanism read from ``Instance.to_json()``.

    Parameters
    ----------
    data : dict
        ``Instance.to_json()`` (with or without the outer ``"instance"`` key).

    Attributes
    ----------
    platform : ndarray, shape (4, 4)
        Platform frame at home.
    limbs : list of dict
        ``kinds`` (list of "R"/"P"), ``actuated`` (bool array), ``screws``
        (6 × n unit joint screws at home about the base origin).
    """

    def __init__(self, data: dict):
        d = data.get("instance", data) if isinstance(data, dict) else None
        if not isinstance(d, dict) or "platform" not in d or "limbs" not in d:
            raise SpecError("referee input must be Instance.to_json(): {'instance': {'platform': ..., 'limbs': ...}}")
        self.platform = np.array(d["platform"], dtype=float)
        if self.platform.shape != (4, 4):
            raise SpecError(f"platform must be 4x4, got shape {self.platform.shape}")
        self.limbs = []
        for k, L in enumerate(d["limbs"]):
            kinds, act, screws = [], [], []
            for jt in L["joints"]:
                s = np.array(jt["direction"], dtype=float)
                r = np.array(jt["point"], dtype=float)
                if s.shape != (3,) or r.shape != (3,) or jt["type"] not in ("R", "P"):
                    raise SpecError(f"limb {k}: malformed joint {jt!r}")
                s = s / np.linalg.norm(s)
                screws.append(np.r_[np.cross(r, s), s] if jt["type"] == "R" else np.r_[s, 0.0, 0.0, 0.0])
                kinds.append(jt["type"])
                act.append(bool(jt["actuated"]))
            self.limbs.append({"name": L["name"], "kinds": kinds, "actuated": np.array(act), "screws": np.array(screws).T})

    def _check_dq(self, dq) -> list:
        if len(dq) != len(self.limbs):
            raise SpecError(f"referee: expected {len(self.limbs)} joint displacement arrays")
        out = []
        for L, d in zip(self.limbs, dq):
            a = np.asarray(d, dtype=float).reshape(-1)
            if a.shape != (len(L["kinds"]),):
                raise SpecError(f"referee: limb {L['name']} needs {len(L['kinds'])} joint displacements")
            out.append(a)
        return out

    def displacements(self, i: int, dq) -> list:
        """``g_k = Π_{m ≤ k} exp(ξ̂_m Δq_m)`` for ``k = 0..n`` (``g_0 = I``), 4×4 each."""
        L = self.limbs[i]
        g, out = np.eye(4), [np.eye(4)]
        for m, kind in enumerate(L["kinds"]):
            g = g @ _ref_exp(L["screws"][:, m], kind, float(dq[m]))
            out.append(g)
        return out

    def platform_pose(self, i: int, dq) -> np.ndarray:
        """Platform pose reached through limb ``i``: ``g_n · P_home``."""
        return self.displacements(i, np.asarray(dq, dtype=float))[-1] @ self.platform

    def limb_columns(self, i: int, dq, about) -> tuple:
        """Current joint screws (6 × n) and complete link error columns
        (6 × 6(n+1): link ``k`` block = ``Ad(g_k)``, i.e. the unit twists along
        and about the base axes carried by link ``k``), about point ``about``."""
        L = self.limbs[i]
        gs = self.displacements(i, dq)
        S = _ref_shift(np.asarray(about, dtype=float))
        J = np.column_stack([_ref_adjoint(gs[m]) @ L["screws"][:, m] for m in range(len(L["kinds"]))])
        C = np.hstack([_ref_adjoint(g) for g in gs])
        return S @ J, S @ C

    def matrix(self, dq) -> np.ndarray:
        """Referee identification matrix at joint displacements ``dq`` (per limb).

        Solves ``ξ − J_{p,i} δq_i = C_i η_i`` (all limbs stacked, a square system
        in ``(ξ, δq_passive)``) for ``ξ``.

        Returns
        -------
        ndarray, shape (6, Σ_i 6(n_i + 1))

        Raises
        ------
        SingularError
            If the stacked system is ill-conditioned (cond > :data:`W_COND_MAX`).
        """
        dq = self._check_dq(dq)
        about = self.platform_pose(0, dq[0])[:3, 3]
        blocks = [self.limb_columns(i, d, about) for i, d in enumerate(dq)]
        npas = sum(int((~L["actuated"]).sum()) for L in self.limbs)
        ncol = sum(C.shape[1] for _, C in blocks)
        l = len(self.limbs)
        A = np.zeros((6 * l, 6 + npas))
        B = np.zeros((6 * l, ncol))
        col, c0 = 6, 0
        for i, ((J, C), L) in enumerate(zip(blocks, self.limbs)):
            rows = slice(6 * i, 6 * i + 6)
            A[rows, :6] = np.eye(6)
            for m in np.flatnonzero(~L["actuated"]):
                A[rows, col] = -J[:, m]
                col += 1
            B[rows, c0: c0 + C.shape[1]] = C
            c0 += C.shape[1]
        if A.shape[0] < A.shape[1]:
            raise GeometryError(f"referee: closure system is {A.shape[0]}x{A.shape[1]}, under-determined")
        if A.shape[0] > A.shape[1]:
            # more closure equations than unknowns (redundant constraints): the least-squares
            # closure, min Σ_i ‖ξ − J_{p,i} δq_i − C_i η_i‖² over (ξ, δq)
            sv = np.linalg.svd(A, compute_uv=False)
            cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
            if not np.isfinite(cond) or cond > W_COND_MAX:
                raise SingularError(f"referee: the closure system is singular here (cond = {cond:.3g})")
            return np.linalg.lstsq(A, B, rcond=None)[0][:6]
        cond = np.linalg.cond(A)
        if not np.isfinite(cond) or cond > W_COND_MAX:
            raise SingularError(f"referee: the closure system is singular here (cond = {cond:.3g})")
        return np.linalg.solve(A, B)[:6]

    def column_counts(self) -> list:
        return [6 * (len(L["kinds"]) + 1) for L in self.limbs]


# --------------------------------------------------------------------------------------
# Stacking and rank
# --------------------------------------------------------------------------------------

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
            A.shape, model, precision, None, time.perf_counter() - t0,
        )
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
        A.shape, model, precision, dps, time.perf_counter() - t0, list(sv),
    )


# --------------------------------------------------------------------------------------
# Minimal selection and regrouping
# --------------------------------------------------------------------------------------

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
    (limb order).  ``labels`` are ``(limb, Parameter)`` as from :func:`stacked_matrix`."""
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
        Stacked identification matrix (:func:`stacked_matrix`).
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


__all__ = [
    "joint_twists",
    "limb_error_twists",
    "identification_matrix",
    "IdentificationBlocks",
    "Referee",
    "stacked_matrix",
    "stacked_rank",
    "RankReport",
    "minimal_selection",
    "preference_order",
    "Selection",
]
