"""The referee of the identification matrix: an independent product-of-exponentials model.

:class:`Referee`, written independently of MDH and of :mod:`symcal.rank.identification`,
reads only :meth:`~symcal.numeric.instance.Instance.to_json` (the joint lines at home),
builds a product-of-exponentials model, puts a complete redundant 6-parameter error twist
on every link (before joint 1, between all joints, after joint n: ``6(n+1)`` per limb) and
eliminates the passive joint deviations by solving the stacked square system
``ξ − J_{p,i} δq_i = C_i η_i`` (all limbs) for ``(ξ, δq)``.  Its ``hat``, ``exp``, adjoint
and point shift are its own (``_ref_*``) and deliberately NOT the shared helpers of
:mod:`symcal.model.screws` or :mod:`symcal.runtime`: an oracle that shares code with what it
checks would share its mistakes.  It shares only the singularity threshold
:data:`~symcal.rank.identification.W_COND_MAX`.
"""

from __future__ import annotations

import math

import numpy as np

from symcal.errors import GeometryError, SingularError, SpecError
from symcal.rank.identification import W_COND_MAX


# The referee's own hat, exp, adjoint and shift, deliberately not symcal.runtime.so3 nor
# symcal.model.screws (see the module docstring).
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
                # the line twist written out on purpose, not symcal.model.screws.line_twists:
                # the referee is an independent oracle of the code it checks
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
            If the stacked system is ill-conditioned (cond > :data:`~symcal.rank.identification.W_COND_MAX`).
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


__all__ = ["Referee"]
