"""The float closure system of a mechanism, vectorised over its limbs.

:class:`FloatClosure` evaluates what :func:`symcal.kinematics.parallel_fk` needs at
every Newton iteration — all limbs' frames (Eq. 1), the stacked pose residuals and
the closure Jacobian, and the tangent right-hand side — with one numpy call per
link or per quantity for all limbs of the same joint count instead of one per limb
and per joint.

The results are *bitwise* those of the per-limb float path of
:func:`symcal.geometry.limb_frames` and ``kinematics._system``: the same IEEE
operations in the same order on the same operands (elementwise arithmetic, ``math``
trigonometry, the same BLAS products of 4×4 and 3×3 blocks, stacked), so that
sampled configurations, identification matrices and the reports built from them
do not change by one bit.  The per-instance part (everything that does not depend
on the joint values or the deviations: the nominal MDH table, the cosines and sines
of nominal angles, index maps) is built once per :class:`~symcal.geometry.Instance`
and cached (:func:`float_closure`).
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from .geometry import Instance, float_slots

_CACHE: "weakref.WeakKeyDictionary[Instance, FloatClosure]" = weakref.WeakKeyDictionary()


def float_closure(instance: Instance) -> "FloatClosure":
    """The :class:`FloatClosure` of ``instance`` (built once, cached while the instance lives)."""
    fc = _CACHE.get(instance)
    if fc is None:
        fc = FloatClosure(instance)
        _CACHE[instance] = fc
    return fc


class _Group:
    """The limbs of one joint count ``n``: nominal tables stacked over the group."""

    def __init__(self, inst: Instance, limbs: list, offsets: list):
        self.limbs = np.array(limbs, dtype=np.intp)
        L = len(limbs)
        n = inst.limbs[limbs[0]].n
        self.n = n
        self.base = np.array([inst.limbs[i].base for i in limbs], dtype=float)
        vals = np.zeros((L, n + 1, 5))
        cos0 = np.zeros((L, n + 1, 3))
        sin0 = np.zeros((L, n + 1, 3))
        tool = np.zeros((L, 2))
        tcos0 = np.zeros(L)
        tsin0 = np.zeros(L)
        joint = np.zeros((L, n + 1, 5), dtype=bool)
        names = []  # per limb: nominal name -> (link j, slot k)
        qdst, qsrc = [], []  # flat index into vals, flat index into the configuration vector
        for g, i in enumerate(limbs):
            pos = {}
            for j, (row, slot, nm, trig) in enumerate(float_slots(inst.limbs[i])):
                if j <= n:
                    vals[g, j] = row
                    for t, (c, s) in enumerate(trig):
                        cos0[g, j, t], sin0[g, j, t] = c, s
                    if slot is not None:
                        joint[g, j, slot] = True
                        qdst.append((g * (n + 1) + j) * 5 + slot)
                        qsrc.append(offsets[i] + j - 1)
                else:
                    tool[g] = row
                    tcos0[g], tsin0[g] = trig[0]
                for k, name in enumerate(nm):
                    pos[name] = (j, k)
            names.append(pos)
        self.vals, self.cos0, self.sin0 = vals, cos0, sin0
        self.tool, self.tcos0, self.tsin0 = tool, tcos0, tsin0
        self.joint = joint
        self.names = names
        self.qdst, self.qsrc = np.array(qdst, dtype=np.intp), np.array(qsrc, dtype=np.intp)

    def deviations(self, errs: list) -> tuple:
        """Per-call deviation arrays: ``(add (L, n+1, 5), mask, tool add (L, 2), tool mask)``
        from the per-limb dicts by nominal name (None when no limb of the group has one)."""
        L, n = len(self.limbs), self.n
        add = np.zeros((L, n + 1, 5))
        mask = np.zeros((L, n + 1, 5), dtype=bool)
        tadd = np.zeros((L, 2))
        tmask = np.zeros((L, 2), dtype=bool)
        any_ = False
        for g, i in enumerate(self.limbs):
            e = errs[i]
            if not e:
                continue
            pos = self.names[g]
            for name, v in e.items():
                p = pos.get(name)
                if p is None:
                    continue
                any_ = True
                j, k = p
                if j <= n:
                    add[g, j, k], mask[g, j, k] = float(v), True
                else:
                    tadd[g, k], tmask[g, k] = float(v), True
        return (add, mask, tadd, tmask) if any_ else None

    def frames(self, q: np.ndarray, dev) -> np.ndarray:
        """All frames ``K_0 .. K_{n+2}`` of the group's limbs, shape ``(L, n+3, 4, 4)``:
        the operations of :func:`symcal.geometry.limb_frames` (float), stacked."""
        cos, sin = math.cos, math.sin
        L, n = len(self.limbs), self.n
        vals = self.vals.copy()
        vals.reshape(-1)[self.qdst] = q[self.qsrc]
        tool = self.tool
        moved = self.joint
        tmoved = None
        if dev is not None:
            add, mask, tadd, tmask = dev
            vals[mask] = vals[mask] + add[mask]
            moved = moved | mask
            if tmask.any():
                tool = tool.copy()
                tool[tmask] = tool[tmask] + tadd[tmask]
                tmoved = tmask[:, 0]
        ang = vals[..., (0, 3, 4)]
        amoved = moved[..., (0, 3, 4)]
        C, S = self.cos0.copy(), self.sin0.copy()
        xs = ang[amoved].tolist()
        C[amoved] = [cos(x) for x in xs]
        S[amoved] = [sin(x) for x in xs]
        ct, ca, cb = C[..., 0], C[..., 1], C[..., 2]
        st, sa, sb = S[..., 0], S[..., 1], S[..., 2]
        d, a = vals[..., 1], vals[..., 2]
        A = np.zeros((L, n + 2, 4, 4))
        M = A[:, : n + 1]
        r02, r12 = st * sa, -ct * sa
        M[..., 0, 0] = cb * ct - sb * r02
        M[..., 0, 1] = -st * ca
        M[..., 0, 2] = sb * ct + cb * r02
        M[..., 0, 3] = a * ct
        M[..., 1, 0] = cb * st - sb * r12
        M[..., 1, 1] = ct * ca
        M[..., 1, 2] = sb * st + cb * r12
        M[..., 1, 3] = a * st
        M[..., 2, 0] = cb * 0.0 - sb * ca
        M[..., 2, 1] = sa
        M[..., 2, 2] = sb * 0.0 + cb * ca
        M[..., 2, 3] = d
        M[..., 3, 3] = 1.0
        tc, ts = self.tcos0, self.tsin0
        if tmoved is not None and tmoved.any():
            tc, ts = tc.copy(), ts.copy()
            xs = tool[tmoved, 0].tolist()
            tc[tmoved] = [cos(x) for x in xs]
            ts[tmoved] = [sin(x) for x in xs]
        T = A[:, n + 1]
        T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = tc, -ts, ts, tc
        T[:, 2, 2], T[:, 2, 3], T[:, 3, 3] = 1.0, tool[:, 1], 1.0
        F = np.empty((L, n + 3, 4, 4))
        F[:, 0] = self.base
        for k in range(n + 2):
            np.matmul(F[:, k], A[:, k], out=F[:, k + 1])
        return F


class Evaluation:
    """One evaluation of the closure system at ``(q, P)``: residuals ``r`` (6l,),
    per group the frames and ``E = R_end R_Pᵀ``; the Jacobian once asked for."""

    __slots__ = ("r", "frames", "E", "J")

    def __init__(self, r, frames, E):
        self.r, self.frames, self.E, self.J = r, frames, E, None


def _vee_of(X) -> tuple:
    """``vee((X − Xᵀ)/2)`` of stacked 3×3 blocks, as ``kinematics._vee_skew`` (three arrays)."""
    return (X[..., 2, 1] - X[..., 1, 2]) / 2, (X[..., 0, 2] - X[..., 2, 0]) / 2, (X[..., 1, 0] - X[..., 0, 1]) / 2


def _skew_of(W) -> np.ndarray:
    """Stacked ``[w]×`` of rows ``W`` (m, 3), as ``kinematics._skew``."""
    K = np.zeros((W.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -W[:, 2], W[:, 1]
    K[:, 1, 0], K[:, 1, 2] = W[:, 2], -W[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -W[:, 1], W[:, 0]
    return K


class FloatClosure:
    """The closure system of an instance in float64, all limbs at once.

    A configuration is one flat vector ``q`` of all joint values (limb order, base
    to platform; limb ``i`` at ``offsets[i]:offsets[i+1]``).  Bitwise equal to the
    per-limb path (see the module docstring).

    Parameters
    ----------
    instance : Instance
    """

    def __init__(self, instance: Instance):
        inst = instance
        self.instance = inst
        sizes = [li.n for li in inst.limbs]
        self.offsets = np.cumsum([0] + sizes)
        self.l = len(inst.limbs)
        by_n: dict = {}
        for i, li in enumerate(inst.limbs):
            by_n.setdefault(li.n, []).append(i)
        self.groups = [_Group(inst, limbs, list(self.offsets)) for limbs in by_n.values()]
        # the passive joints in column order (limb order, base to platform), and the measured ones
        self.passive = np.array([self.offsets[i] + j - 1 for i, li in enumerate(inst.limbs) for j in li.passive],
                                dtype=np.intp)
        self.measured = np.array([self.offsets[i] + j - 1 for i, li in enumerate(inst.limbs) for j in li.measured],
                                 dtype=np.intp)
        self.npas = len(self.passive)
        # per group and joint set: (rows in the group, link frame index j, limb index, column or measured index, is R)
        self._pas = [self._joint_table(g, "passive") for g in self.groups]
        self._meas = [self._joint_table(g, "measured") for g in self.groups]

    def _joint_table(self, g: _Group, which: str) -> tuple:
        inst = self.instance
        count = 0
        order = {}
        for i, li in enumerate(inst.limbs):
            for j in getattr(li, which):
                order[(i, j)] = count
                count += 1
        rows, js, limbs, cols, rev = [], [], [], [], []
        for gi, i in enumerate(g.limbs):
            li = inst.limbs[i]
            for j in getattr(li, which):
                rows.append(gi)
                js.append(j)
                limbs.append(i)
                cols.append(order[(i, j)])
                rev.append(li.limb.kinds[j - 1] == "R")
        a = lambda x, t=np.intp: np.array(x, dtype=t)  # noqa: E731
        return a(rows), a(js), a(limbs), a(cols), a(rev, bool)

    def flat(self, qs) -> np.ndarray:
        """The flat joint vector of a per-limb configuration."""
        return np.concatenate([np.asarray(q, dtype=float) for q in qs]) if self.l else np.zeros(0)

    def split(self, q: np.ndarray) -> list:
        """Per-limb arrays (copies) of a flat joint vector."""
        return [q[self.offsets[i]: self.offsets[i + 1]].copy() for i in range(self.l)]

    def deviations(self, errs: list) -> list:
        """Per-group deviation arrays of per-limb dicts by nominal name (computed once per solve)."""
        return [g.deviations(errs) for g in self.groups]

    def evaluate(self, q: np.ndarray, P: np.ndarray, dev: list) -> Evaluation:
        """Frames and stacked residuals ``(p_i − p; vee(skew(R_i Rᵀ)))`` at ``(q, P)``."""
        r = np.empty((self.l, 6))
        frames, Es = [], []
        RPt = P[:3, :3].T
        for g, d in zip(self.groups, dev):
            F = g.frames(q, d)
            T = F[:, -1]
            E = np.matmul(T[:, :3, :3], RPt)
            r[g.limbs, :3] = T[:, :3, 3] - P[:3, 3]
            v0, v1, v2 = _vee_of(E)
            r[g.limbs, 3], r[g.limbs, 4], r[g.limbs, 5] = v0, v1, v2
            frames.append(F)
            Es.append(E)
        return Evaluation(r.reshape(-1), frames, Es)

    def _twists(self, F, E, table) -> tuple:
        """Joint twist columns about ``P`` (6, m) of the joints in ``table``: an R joint
        ``(w × (p_e − a); vee(skew([w]× E)))``, a P joint ``(w; ·)`` (rotation rows unset)."""
        rows, js, _, _, rev = table
        W = F[rows, js, :3, 2]
        A = F[rows, js, :3, 3]
        B = F[rows, -1, :3, 3] - A
        top = np.empty((len(rows), 3))
        top[:, 0] = W[:, 1] * B[:, 2] - W[:, 2] * B[:, 1]
        top[:, 1] = W[:, 2] * B[:, 0] - W[:, 0] * B[:, 2]
        top[:, 2] = W[:, 0] * B[:, 1] - W[:, 1] * B[:, 0]
        bottom = np.zeros((len(rows), 3))
        if rev.any():
            X = np.matmul(_skew_of(W[rev]), E[rows[rev]])
            v0, v1, v2 = _vee_of(X)
            bottom[rev, 0], bottom[rev, 1], bottom[rev, 2] = v0, v1, v2
        top[~rev] = W[~rev]
        return top, bottom, rev

    def jacobian(self, ev: Evaluation) -> np.ndarray:
        """The closure Jacobian (6l × (6 + Σ passive)) at an evaluation (cached on it):
        ``kinematics._system``'s, entry by entry."""
        if ev.J is not None:
            return ev.J
        J = np.zeros((6 * self.l, 6 + self.npas))
        for k in range(3):
            J[k::6, k] = -1.0
        for g, F, E, tab in zip(self.groups, ev.frames, ev.E, self._pas):
            r0 = 6 * g.limbs + 3
            J[r0, 3], J[r0 + 1, 3], J[r0 + 2, 3] = (
                -((E[:, 2, 2] - -E[:, 1, 1]) / 2), -((-E[:, 0, 1] - 0.0) / 2), -((0.0 - E[:, 0, 2]) / 2))
            J[r0, 4], J[r0 + 1, 4], J[r0 + 2, 4] = (
                -((0.0 - E[:, 1, 0]) / 2), -((E[:, 0, 0] - -E[:, 2, 2]) / 2), -((-E[:, 1, 2] - 0.0) / 2))
            J[r0, 5], J[r0 + 1, 5], J[r0 + 2, 5] = (
                -((-E[:, 2, 0] - 0.0) / 2), -((0.0 - E[:, 2, 1]) / 2), -((E[:, 1, 1] - -E[:, 0, 0]) / 2))
            if not len(tab[0]):
                continue
            top, bottom, rev = self._twists(F, E, tab)
            _, _, limbs, cols, _ = tab
            c = 6 + cols
            for k in range(3):
                J[6 * limbs + k, c] = top[:, k]
            for k in range(3):
                J[6 * limbs[rev] + 3 + k, c[rev]] = bottom[rev, k]
        ev.J = J
        return J

    def tangent_rhs(self, ev: Evaluation, da: np.ndarray) -> np.ndarray:
        """``J_a da`` (6l,): the measured joints' twists (as :meth:`jacobian`'s, a P joint
        with zero rotation rows) times ``da``, summed per limb in measured order."""
        rhs = np.zeros(6 * self.l)
        cols = np.zeros((len(self.measured), 6))
        limb_of = np.zeros(len(self.measured), dtype=np.intp)
        for g, F, E, tab in zip(self.groups, ev.frames, ev.E, self._meas):
            if not len(tab[0]):
                continue
            top, bottom, _ = self._twists(F, E, tab)
            _, _, limbs, idx, _ = tab
            cols[idx, :3], cols[idx, 3:] = top, bottom
            limb_of[idx] = limbs
        cols = cols * da[:, None]
        for k in range(len(self.measured)):
            i = limb_of[k]
            rhs[6 * i: 6 * i + 6] += cols[k]
        return rhs
