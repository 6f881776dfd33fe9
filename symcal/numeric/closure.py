"""The float closure system of a mechanism, vectorised over its limbs.

:class:`FloatClosure` evaluates what :func:`symcal.numeric.forward.parallel_fk` needs at
every Newton iteration — all limbs' frames (Eq. 1), the stacked pose residuals and
the closure Jacobian, and the tangent right-hand side — with one numpy call per
link or per quantity for all limbs of the same joint count instead of one per limb
and per joint.

The results are *bitwise* those of the per-limb float path of
:func:`symcal.numeric.instance.limb_frames` and ``kinematics._system``: the same IEEE
operations in the same order on the same operands (elementwise arithmetic, ``math``
trigonometry, the same BLAS products of 4×4 and 3×3 blocks, stacked), so that
sampled configurations, identification matrices and the reports built from them
do not change by one bit.  The per-instance part (everything that does not depend
on the joint values or the deviations: the nominal MDH table, the cosines and sines
of nominal angles, index maps) is built once per :class:`~symcal.numeric.instance.Instance`
and cached (:func:`float_closure`).
"""

from __future__ import annotations

import math
import weakref
from collections import OrderedDict

import numpy as np

from symcal.numeric.instance import Instance, float_slots
from symcal.runtime.so3 import skew_stacked, vee_skew_part_stacked

_CACHE: "weakref.WeakKeyDictionary[Instance, FloatClosure]" = weakref.WeakKeyDictionary()
#: Deviation sets whose fixed part :meth:`FloatClosure.deviations` keeps (least recently used beyond).
DEVIATION_MEMO = 8


def float_closure(instance: Instance) -> "FloatClosure":
    """The :class:`FloatClosure` of ``instance`` (built once, cached while the instance lives)."""
    fc = _CACHE.get(instance)
    if fc is None:
        fc = FloatClosure(instance)
        _CACHE[instance] = fc
    return fc


def _link_matrices(CS, vals, out) -> None:
    """Fill ``out[..., :, :]`` (…, 4, 4) with Eq. (1)'s MDH+β link transforms: ``CS``
    (…, 3, 2) the (cos, sin) of θ, α, β, ``vals`` (…, 5) the values (θ, d, a, α, β).
    The products and sums of :func:`symcal.numeric.instance.limb_frames`' float path, entry
    for entry (a negated product ``-x * y`` is ``-(x y)`` exactly), two rows at a time."""
    U = CS[..., 0, :]  # (ct, st)
    Ur = U[..., ::-1]  # (st, ct)
    ca, sa = CS[..., 1, 0, None], CS[..., 1, 1, None]
    B = CS[..., 2, :]  # (cb, sb)
    cb, sb = B[..., 0, None], B[..., 1, None]
    V = Ur * sa  # (r02, r12) = (st sa, -ct sa)
    V[..., 1] = -V[..., 1]
    out[..., 0:2, 0] = cb * U - sb * V
    out[..., 0:2, 2] = sb * U + cb * V
    out[..., 0:2, 3] = vals[..., 2, None] * U
    W = Ur * ca  # (-st ca, ct ca)
    W[..., 0] = -W[..., 0]
    out[..., 0:2, 1] = W
    Z, Y = B * 0.0, B * ca
    out[..., 2, 0] = Z[..., 0] - Y[..., 1]
    out[..., 2, 1] = sa[..., 0]
    out[..., 2, 2] = Z[..., 1] + Y[..., 0]
    out[..., 2, 3] = vals[..., 1]
    out[..., 3, :] = (0.0, 0.0, 0.0, 1.0)


def _tool_matrices(c, s, d, out) -> None:
    """``Rot(z, θ) Trans(z, d)`` (the tool transform) into ``out`` (L, 4, 4)."""
    out[:] = 0.0
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
    out[:, 2, 2], out[:, 2, 3], out[:, 3, 3] = 1.0, d, 1.0


# The joint links by gathers on one work array per call (the same products and sums as
# _link_matrices, so bitwise the same): columns 0-11 the inputs ct st ca sa cb sb a d -ct -st
# 0.0 1.0; 12-25 the products; 26-29 the products with r02 = st sa and r12 = -ct sa; 30-35
# the sums (x - y is x + (-y) exactly, -y = y * -1.0 exactly).
_CT, _ST, _CA, _SA, _CB, _SB, _A, _D, _NCT, _NST, _Z0, _ONE = range(12)
_P1 = ((_ST, _SA), (_NCT, _SA), (_NST, _CA), (_CT, _CA), (_A, _CT), (_A, _ST), (_CB, _CT), (_SB, _CT),
       (_CB, _ST), (_SB, _ST), (_CB, _Z0), (_SB, _Z0), (_SB, _CA), (_CB, _CA))
_R02, _R12, _M01, _M11, _M03, _M13, _CBCT, _SBCT, _CBST, _SBST, _CB0, _SB0, _SBCA, _CBCA = range(12, 26)
_P2 = ((_SB, _R02), (_CB, _R02), (_SB, _R12), (_CB, _R12))
_SBR02, _CBR02, _SBR12, _CBR12 = range(26, 30)
_S3 = ((_CBCT, _SBR02, -1.0), (_SBCT, _CBR02, 1.0), (_CBST, _SBR12, -1.0), (_SBST, _CBR12, 1.0),
       (_CB0, _SBCA, -1.0), (_SB0, _CBCA, 1.0))
_M00, _M02, _M10, _M12, _M20, _M22 = range(30, 36)
_I1, _J1 = (np.array(x, dtype=np.intp) for x in zip(*_P1))
_I2, _J2 = (np.array(x, dtype=np.intp) for x in zip(*_P2))
_I3, _J3, _SG = np.array([a for a, _, _ in _S3], dtype=np.intp), np.array([b for _, b, _ in _S3], dtype=np.intp), \
    np.array([c for _, _, c in _S3])
_ENTRIES = np.array([_M00, _M01, _M02, _M03, _M10, _M11, _M12, _M13, _M20, _SA, _M22, _D, _Z0, _Z0, _Z0, _ONE],
                    dtype=np.intp)


def _joint_links(W, out) -> None:
    """Link transforms from the work array ``W`` (36, m) with its inputs set (one column per
    link), into ``out`` (m, 4, 4)."""
    W[_NCT:_NST + 1] = -W[_CT:_ST + 1]
    W[12:26] = W[_I1] * W[_J1]
    W[26:30] = W[_I2] * W[_J2]
    W[30:36] = W[_I3] + W[_J3] * _SG[:, None]
    out[...] = W[_ENTRIES].T.reshape(out.shape)


class _Fixed:
    """What stays fixed over one solve (fixed deviations): the parameter values and
    (cos, sin) of every slot that is not a joint variable, link 0 and the tool
    transform, ``K_1 = base A_0``, and the deviations added to joint variables."""

    __slots__ = ("vals", "cs", "A", "K1", "jpos", "jadd", "W")

    def __init__(self, group, vals, cs, tool, tcs, jpos, jadd):
        L, n = len(group.limbs), group.n
        # the joint links' work array, link-major columns (link j = 1..n, then the limb)
        W = np.zeros((36, n * L))
        W[:6] = cs[:, 1:].transpose(1, 0, 2, 3).reshape(n * L, 6).T
        W[_A], W[_D] = vals[:, 1:, 2].T.reshape(-1), vals[:, 1:, 1].T.reshape(-1)
        W[_Z0], W[_ONE] = 0.0, 1.0
        self.W = W
        A = np.empty((L, n + 2, 4, 4))
        _link_matrices(cs[:, :1], vals[:, :1], A[:, :1])
        _tool_matrices(tcs[:, 0], tcs[:, 1], tool[:, 1], A[:, n + 1])
        self.vals, self.cs = vals, cs
        self.A = np.ascontiguousarray(A.transpose(1, 0, 2, 3))  # link-major (n + 2, L, 4, 4)
        self.K1 = np.matmul(group.base, self.A[0])
        self.jpos, self.jadd = np.array(jpos, dtype=np.intp), np.array(jadd, dtype=float)


class _Group:
    """The limbs of one joint count ``n``: nominal tables stacked over the group."""

    def __init__(self, inst: Instance, limbs: list, offsets: list):
        self.limbs = np.array(limbs, dtype=np.intp)
        L = len(limbs)
        n = inst.limbs[limbs[0]].n
        self.n = n
        self.base = np.array([inst.limbs[i].base for i in limbs], dtype=float)
        vals = np.zeros((L, n + 1, 5))
        cs0 = np.zeros((L, n + 1, 3, 2))  # (cos, sin) of the nominal θ, α, β
        tool = np.zeros((L, 2))
        tcs0 = np.zeros((L, 2))
        joint = np.zeros((L, n + 1, 5), dtype=bool)
        names = []  # per limb: nominal name -> (link j, slot k)
        qdst, qsrc, rval, rdst, pval, pdst = [], [], [], [], [], []
        for g, i in enumerate(limbs):
            pos = {}
            for j, (row, slot, nm, trig) in enumerate(float_slots(inst.limbs[i])):
                if j <= n:
                    vals[g, j] = row
                    cs0[g, j] = trig
                    if slot is not None:
                        joint[g, j, slot] = True
                        qdst.append((g * (n + 1) + j) * 5 + slot)  # vals[g, j, slot]
                        qsrc.append(offsets[i] + j - 1)
                        if slot == 0:  # θ of an R joint
                            rval.append((g * (n + 1) + j) * 5)  # vals[g, j, 0]
                            rdst.append(_CT * n * L + (j - 1) * L + g)  # W[ct, column of (j, g)]
                        else:  # d of a P joint
                            pval.append((g * (n + 1) + j) * 5 + 1)  # vals[g, j, 1]
                            pdst.append(_D * n * L + (j - 1) * L + g)  # W[d, column of (j, g)]
                else:
                    tool[g] = row
                    tcs0[g] = trig[0]
                for k, name in enumerate(nm):
                    pos[name] = (j, k)
            names.append(pos)
        self.vals, self.cs0, self.tool, self.tcs0, self.joint, self.names = vals, cs0, tool, tcs0, joint, names
        ip = lambda x: np.array(x, dtype=np.intp)  # noqa: E731
        self.qdst, self.qsrc, self.rval, self.rdst = ip(qdst), ip(qsrc), ip(rval), ip(rdst)
        self.pval, self.pdst = ip(pval), ip(pdst)
        # the same destinations as (row of W, column of W), for frames_many's (36, B, n L) work array
        self.rrow, self.rcol = np.divmod(self.rdst, n * L)
        self.prow, self.pcol = np.divmod(self.pdst, n * L)
        self.nominal = _Fixed(self, vals, cs0, tool, tcs0, (), ())

    def deviations(self, errs: list) -> _Fixed:
        """The fixed part of a solve under per-limb deviation dicts (by nominal name);
        the nominal one when no limb of the group has a deviation of its slots."""
        cos, sin = math.cos, math.sin
        n = self.n
        vals, cs, tool, tcs = self.vals.copy(), self.cs0.copy(), self.tool.copy(), self.tcs0.copy()
        jpos, jadd = [], []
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
                v = float(v)
                if j > n:
                    tool[g, k] = tool[g, k] + v
                    if k == 0:
                        tcs[g] = cos(tool[g, 0]), sin(tool[g, 0])
                elif self.joint[g, j, k]:
                    jpos.append((g * (n + 1) + j) * 5 + k)
                    jadd.append(v)
                else:
                    vals[g, j, k] = vals[g, j, k] + v
                    if k in (0, 3, 4):
                        t = vals[g, j, k]
                        cs[g, j, (0, 3, 4).index(k)] = cos(t), sin(t)
        return _Fixed(self, vals, cs, tool, tcs, jpos, jadd) if any_ else self.nominal

    def frames(self, q: np.ndarray, fixed: _Fixed) -> np.ndarray:
        """All frames ``K_0 .. K_{n+2}`` of the group's limbs, link-major: shape ``(n+3, L, 4, 4)``:
        the operations of :func:`symcal.numeric.instance.limb_frames` (float), stacked; only the
        joint variables (and the cos, sin of R joints) are computed per call."""
        cos, sin = math.cos, math.sin
        L, n = len(self.limbs), self.n
        vals = fixed.vals.copy()
        vflat = vals.reshape(-1)
        vflat[self.qdst] = q[self.qsrc]
        if fixed.jpos.size:
            vflat[fixed.jpos] = vflat[fixed.jpos] + fixed.jadd
        xs = vflat[self.rval].tolist()
        W = fixed.W.copy()
        Wf = W.reshape(-1)
        Wf[self.rdst] = [cos(x) for x in xs]
        Wf[self.rdst + n * L] = [sin(x) for x in xs]  # the st row follows the ct row
        Wf[self.pdst] = vflat[self.pval]
        A = fixed.A.copy()
        _joint_links(W, A[1: n + 1].reshape(n * L, 4, 4))
        F = np.empty((n + 3, L, 4, 4))
        F[0] = self.base
        F[1] = fixed.K1
        for k in range(1, n + 2):
            np.matmul(F[k], A[k], out=F[k + 1])
        return F


    def frames_many(self, Q: np.ndarray, fixed: _Fixed) -> np.ndarray:
        """:meth:`frames` of ``B`` configurations at once (rows of ``Q`` (B, N)): shape
        ``(n+3, B, L, 4, 4)``, ``[:, b]`` bitwise :meth:`frames` ``(Q[b], fixed)`` (the same
        elementwise operations, ``math`` cosines and sines and stacked 4×4 products)."""
        cos, sin = math.cos, math.sin
        L, n = len(self.limbs), self.n
        B = Q.shape[0]
        vals = np.empty((B,) + fixed.vals.shape)
        vals[:] = fixed.vals
        vflat = vals.reshape(B, -1)
        vflat[:, self.qdst] = Q[:, self.qsrc]
        if fixed.jpos.size:
            vflat[:, fixed.jpos] = vflat[:, fixed.jpos] + fixed.jadd
        xs = vflat[:, self.rval].ravel().tolist()
        W = np.empty((36, B, n * L))
        W[:] = fixed.W[:, None, :]
        bi = np.arange(B)[:, None]
        shape = (B, len(self.rval))
        W[self.rrow, bi, self.rcol] = np.array([cos(x) for x in xs]).reshape(shape)
        W[self.rrow + 1, bi, self.rcol] = np.array([sin(x) for x in xs]).reshape(shape)  # st follows ct
        W[self.prow, bi, self.pcol] = vflat[:, self.pval]
        A = np.empty((n + 2, B, L, 4, 4))
        A[:] = fixed.A[:, None]
        links = np.empty((B * n * L, 4, 4))
        _joint_links(W.reshape(36, B * n * L), links)
        A[1: n + 1] = links.reshape(B, n, L, 4, 4).transpose(1, 0, 2, 3, 4)
        F = np.empty((n + 3, B * L, 4, 4))
        F[0] = np.broadcast_to(self.base[None], (B, L, 4, 4)).reshape(B * L, 4, 4)
        F[1] = np.broadcast_to(fixed.K1[None], (B, L, 4, 4)).reshape(B * L, 4, 4)
        Af = A.reshape(n + 2, B * L, 4, 4)
        for k in range(1, n + 2):
            np.matmul(F[k], Af[k], out=F[k + 1])
        return F.reshape(n + 3, B, L, 4, 4)


class Evaluation:
    """One evaluation of the closure system at ``(q, P)``: residuals ``r`` (6l,),
    per group the frames and ``E = R_end R_Pᵀ``; the Jacobian once asked for."""

    __slots__ = ("r", "frames", "E", "J")

    def __init__(self, r, frames, E):
        self.r, self.frames, self.E, self.J = r, frames, E, None


#: Platform-rotation block of the closure Jacobian (``kinematics._system``, float):
#: entry (row r0 + rr, column 3 + cc) is ``-((x - y) / 2)``, in the order (cc, rr) of
#: :data:`_ROT_ORDER`; x and y index ``[E.flat (9), -E.flat (9), 0.0]``.
_ROT_ORDER = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 0), (2, 1), (2, 2)]
_NEG, _ZERO = 9, 18
# (E22 - -E11), (-E01 - 0), (0 - E02); (0 - E10), (E00 - -E22), (-E12 - 0); (-E20 - 0), (0 - E21), (E11 - -E00)
_ROT_X = np.array([8, _NEG + 1, _ZERO, _ZERO, 0, _NEG + 5, _NEG + 6, _ZERO, 4], dtype=np.intp)
_ROT_Y = np.array([_NEG + 4, _ZERO, 2, 3, _NEG + 8, _ZERO, _ZERO, 7, _NEG + 0], dtype=np.intp)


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
        inst = instance  # not kept: the cache of float_closure holds the instance weakly
        self._dev_memo: OrderedDict = OrderedDict()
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
        self._pas = [self._joint_table(inst, g, "passive") for g in self.groups]
        self._meas = [self._joint_table(inst, g, "measured") for g in self.groups]

    def _joint_table(self, inst: Instance, g: _Group, which: str) -> tuple:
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
        """Per group, the part fixed over a solve under per-limb deviation dicts by nominal name
        (see :meth:`evaluate`).  The last :data:`DEVIATION_MEMO` results are kept, keyed by
        the names and the exact float64 bits of the values (all the part depends on), so
        that the closures of many poses under one deviated machine build it once."""
        try:
            key = tuple((tuple(e), np.array(list(e.values()), dtype=float).tobytes()) for e in errs)
        except (TypeError, ValueError):
            key = None
        memo = self._dev_memo
        if key is not None:
            hit = memo.get(key)
            if hit is not None:
                memo.move_to_end(key)
                return hit
        out = [g.deviations(errs) for g in self.groups]  # read-only to its users (frames copies)
        if key is not None:
            memo[key] = out
            while len(memo) > DEVIATION_MEMO:
                memo.popitem(last=False)
        return out

    def limb_frames(self, qs, errs: list) -> list:
        """Per limb, the frames ``K_0 .. K_{n_i+2}`` (array ``(n_i + 3, 4, 4)``) at the
        per-limb configuration ``qs`` under ``errs`` (per-limb dicts by nominal name):
        bitwise :func:`symcal.numeric.instance.limb_frames` ``(li, q, e, FLOAT)`` of every limb."""
        q = self.flat(qs)
        out = [None] * self.l
        for g, fixed in zip(self.groups, self.deviations(errs)):
            F = g.frames(q, fixed)
            for gi, i in enumerate(g.limbs):
                out[i] = F[:, gi]
        return out

    def evaluate(self, q: np.ndarray, P: np.ndarray, dev: list) -> Evaluation:
        """Frames and stacked residuals ``(p_i − p; vee(skew(R_i Rᵀ)))`` at ``(q, P)``."""
        r = np.empty((self.l, 6))
        frames, Es = [], []
        RPt = P[:3, :3].T
        for g, d in zip(self.groups, dev):
            F = g.frames(q, d)
            T = F[-1]
            E = np.matmul(T[:, :3, :3], RPt)
            r[g.limbs, :3] = T[:, :3, 3] - P[:3, 3]
            v0, v1, v2 = vee_skew_part_stacked(E)
            r[g.limbs, 3], r[g.limbs, 4], r[g.limbs, 5] = v0, v1, v2
            frames.append(F)
            Es.append(E)
        return Evaluation(r.reshape(-1), frames, Es)

    def evaluate_many(self, Q: np.ndarray, Ps: np.ndarray, dev: list) -> list:
        """:meth:`evaluate` at ``B`` points ``(Q[b], Ps[b])`` (Q (B, N), Ps (B, 4, 4)) under
        one deviation set: a list of :class:`Evaluation`, each bitwise :meth:`evaluate`'s."""
        B = Q.shape[0]
        r = np.empty((B, self.l, 6))
        RPt = np.swapaxes(Ps[:, :3, :3], 1, 2)
        per_group = []
        for g, d in zip(self.groups, dev):
            F = g.frames_many(Q, d)
            T = F[-1]
            E = np.matmul(T[..., :3, :3], RPt[:, None])
            r[:, g.limbs, :3] = T[..., :3, 3] - Ps[:, None, :3, 3]
            v0, v1, v2 = vee_skew_part_stacked(E)
            r[:, g.limbs, 3], r[:, g.limbs, 4], r[:, g.limbs, 5] = v0, v1, v2
            per_group.append((F, E))
        rf = r.reshape(B, -1)
        # copies, not views: a view of one evaluation would keep the whole batch alive as long as
        # its caller keeps it (a continuation keeps its last closed point), and the batches of many
        # targets that progress at different rates then add up (6-UPS, 4500 targets: GBs)
        return [Evaluation(rf[b].copy(), [F[:, b].copy() for F, _ in per_group], [E[b].copy() for _, E in per_group])
                for b in range(B)]

    def _stacked(self, evs: list) -> list:
        """Per group, the frames ``(B, n+3, L, 4, 4)`` and ``E`` ``(B, L, 3, 3)`` of evaluations."""
        return [(np.stack([ev.frames[k] for ev in evs]), np.stack([ev.E[k] for ev in evs]))
                for k in range(len(self.groups))]

    def _twists_many(self, F, E, table) -> tuple:
        """:meth:`_twists` of ``B`` evaluations: ``F`` (B, n+3, L, 4, 4), ``E`` (B, L, 3, 3);
        top and bottom (B, m, 3), elementwise and stacked products as there."""
        rows, js, _, _, rev = table
        B = F.shape[0]
        G = F[:, js, rows]  # (B, m, 4, 4)
        W = G[..., :3, 2]
        A = G[..., :3, 3]
        Bv = F[:, F.shape[1] - 1][:, rows][..., :3, 3] - A
        top = np.empty((B, len(rows), 3))
        top[..., 0] = W[..., 1] * Bv[..., 2] - W[..., 2] * Bv[..., 1]
        top[..., 1] = W[..., 2] * Bv[..., 0] - W[..., 0] * Bv[..., 2]
        top[..., 2] = W[..., 0] * Bv[..., 1] - W[..., 1] * Bv[..., 0]
        bottom = np.zeros((B, len(rows), 3))
        if rev.any():
            Wr = W[:, rev]
            mr = Wr.shape[1]
            X = np.matmul(skew_stacked(Wr.reshape(B * mr, 3)), E[:, rows[rev]].reshape(B * mr, 3, 3))
            v0, v1, v2 = vee_skew_part_stacked(X.reshape(B, mr, 3, 3))
            bottom[:, rev, 0], bottom[:, rev, 1], bottom[:, rev, 2] = v0, v1, v2
        top[:, ~rev] = W[:, ~rev]
        return top, bottom, rev

    def jacobian_many(self, evs: list) -> list:
        """:meth:`jacobian` of several evaluations (each cached on it, bitwise :meth:`jacobian`'s)."""
        todo = [ev for ev in evs if ev.J is None]
        if len(todo) == 1:
            self.jacobian(todo[0])
        elif todo:
            maps = self._jacobian_maps()
            B = len(todo)
            J = np.empty((B,) + self._J0.shape)
            J[:] = self._J0
            Jf = J.reshape(B, -1)
            for (F, E), tab, (rot, top_i, bottom_i) in zip(self._stacked(todo), self._pas, maps):
                L = E.shape[1]
                ext = np.empty((B, L, 19))
                ext[..., :9] = E.reshape(B, L, 9)
                ext[..., 9:18] = -ext[..., :9]
                ext[..., 18] = 0.0
                Jf[:, rot] = -((ext[..., _ROT_X] - ext[..., _ROT_Y]) / 2)
                if not len(tab[0]):
                    continue
                top, bottom, rev = self._twists_many(F, E, tab)
                Jf[:, top_i] = top
                Jf[:, bottom_i] = bottom[:, rev]
            for ev, Jb in zip(todo, J):
                ev.J = Jb.copy()  # not a view that keeps the batch alive (see evaluate_many)
        return [ev.J for ev in evs]

    def tangent_rhs_many(self, evs: list, das: np.ndarray) -> np.ndarray:
        """:meth:`tangent_rhs` of several evaluations, ``das`` (B, n_measured): (B, 6l), row
        ``b`` bitwise ``tangent_rhs(evs[b], das[b])``."""
        B = len(evs)
        rhs = np.zeros((B, 6 * self.l))
        cols = np.zeros((B, len(self.measured), 6))
        limb_of = np.zeros(len(self.measured), dtype=np.intp)
        for (F, E), tab in zip(self._stacked(evs), self._meas):
            if not len(tab[0]):
                continue
            top, bottom, _ = self._twists_many(F, E, tab)
            _, _, limbs, idx, _ = tab
            cols[:, idx, :3], cols[:, idx, 3:] = top, bottom
            limb_of[idx] = limbs
        cols = cols * das[:, :, None]
        for k in range(len(self.measured)):
            i = limb_of[k]
            rhs[:, 6 * i: 6 * i + 6] += cols[:, k]
        return rhs

    def _twists(self, F, E, table) -> tuple:
        """Joint twist columns about ``P`` (6, m) of the joints in ``table``: an R joint
        ``(w × (p_e − a); vee(skew([w]× E)))``, a P joint ``(w; ·)`` (rotation rows unset)."""
        rows, js, _, _, rev = table
        W = F[js, rows, :3, 2]
        A = F[js, rows, :3, 3]
        B = F[-1, rows, :3, 3] - A
        top = np.empty((len(rows), 3))
        top[:, 0] = W[:, 1] * B[:, 2] - W[:, 2] * B[:, 1]
        top[:, 1] = W[:, 2] * B[:, 0] - W[:, 0] * B[:, 2]
        top[:, 2] = W[:, 0] * B[:, 1] - W[:, 1] * B[:, 0]
        bottom = np.zeros((len(rows), 3))
        if rev.any():
            X = np.matmul(skew_stacked(W[rev]), E[rows[rev]])
            v0, v1, v2 = vee_skew_part_stacked(X)
            bottom[rev, 0], bottom[rev, 1], bottom[rev, 2] = v0, v1, v2
        top[~rev] = W[~rev]
        return top, bottom, rev

    def _jacobian_maps(self) -> list:
        """Per group: flat indices into J of the 9 platform-rotation entries per limb, of the
        passive twists' translation rows and of the R joints' rotation rows (built once)."""
        maps = getattr(self, "_jmaps", None)
        if maps is None:
            width = 6 + self.npas
            maps = []
            for g, (_, _, limbs, cols, rev) in zip(self.groups, self._pas):
                r0 = 6 * g.limbs + 3
                rot = np.stack([(r0 + rr) * width + 3 + cc for cc, rr in _ROT_ORDER], axis=-1)
                c = 6 + cols
                top = np.stack([(6 * limbs + k) * width + c for k in range(3)], axis=-1)
                bottom = np.stack([(6 * limbs[rev] + 3 + k) * width + c[rev] for k in range(3)], axis=-1)
                maps.append((rot, top, bottom))
            J0 = np.zeros((6 * self.l, width))
            for k in range(3):
                J0[k::6, k] = -1.0
            self._J0 = J0
            self._jmaps = maps
        return maps

    def jacobian(self, ev: Evaluation) -> np.ndarray:
        """The closure Jacobian (6l × (6 + Σ passive)) at an evaluation (cached on it):
        ``kinematics._system``'s, entry by entry: the platform-rotation block
        ``-vee(E [e_k]×)`` as there, ``−((x − y)/2)`` with x, y entries of E, their
        negatives or 0.0 (:data:`_ROT_X`, :data:`_ROT_Y`), and the passive joint twists."""
        if ev.J is not None:
            return ev.J
        maps = self._jacobian_maps()
        J = self._J0.copy()
        Jf = J.reshape(-1)
        for F, E, tab, (rot, top_i, bottom_i) in zip(ev.frames, ev.E, self._pas, maps):
            L = E.shape[0]
            ext = np.empty((L, 19))
            ext[:, :9] = E.reshape(L, 9)
            ext[:, 9:18] = -ext[:, :9]
            ext[:, 18] = 0.0
            Jf[rot] = -((ext[:, _ROT_X] - ext[:, _ROT_Y]) / 2)
            if not len(tab[0]):
                continue
            top, bottom, rev = self._twists(F, E, tab)
            Jf[top_i] = top
            Jf[bottom_i] = bottom[rev]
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
