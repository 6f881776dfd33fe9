"""Overconstrained mechanisms: redundant constraints and the least-squares closure.

**The count** (Dai, Huang & Lipkin, *Mobility of overconstrained parallel
mechanisms*, J. Mech. Des. 128(1), 2006, the paper's ref. [42]): the limbs'
constraint wrenches (Eq. 7, without the actuation wrenches) are stacked at a
configuration; ``ν = (number of constraint wrenches) − (their rank)`` of them
are redundant, and the mobility is ``M = 6 − rank``.  The G–K count
``6 − Σ (6 − n_i)`` is ``M − ν``.  symcal measures the rank by SVD on the numeric
instance at the sampled configurations (double precision, relative threshold
1e-8, the gap reported) and requires ``M`` to equal the number of actuated
limbs at every one of them.

**The model** (symcal's choice, stated here because the paper's Eqs. 8–18 assume
``W`` square): with redundant constraints a geometric error generally prevents
rigid assembly; symcal defines the platform pose error by the *least-squares
closure* of the linearized loop equations,

    ξ = argmin Σ_i min_{δq_i} ‖ξ − J_{p,i} δq_i − E_i η_i‖²
      = (W Wᵀ)⁻¹ W Λ η = (Wᵀ)⁺ Λ η,

the Moore–Penrose solution of the stacked Eq. (8) ``Wᵀ ξ = Λ η`` (``W`` 6 × m,
``m > 6``, orthonormal per-limb bases).  Equivalently, the part of ``Λ η`` that
lies in the left null space of ``Wᵀ`` (the ``ν`` directions in which the limbs'
wrenches are redundant) is declared an *assembly error*: it is taken up in
assembly (stress, clearance) and moves the platform by zero.  A combination of
errors is *identifiable* when it changes this ξ at some configuration, and the
true rank is the rank of ``(Wᵀ)⁺ Λ`` stacked over the motion.  The referee
(:class:`~symcal.rank.referee.Referee`) solves its own overdetermined closure
system ``ξ − J_{p,i} δq_i = C_i η_i`` (all limbs) in the same least-squares
sense, independently of MDH.  The metric is the Euclidean one on
``(linear; angular)`` twist coordinates about the platform point in metres and
radians; a different weighting of the closure would give a different ξ.
Compliance models (errors taken up by elastic deformation weighted by
stiffness) are not implemented.

**The same model everywhere.** The nonlinear forward kinematics of an errored
overconstrained machine is the least-squares closure itself
(:func:`symcal.numeric.newton.least_squares_closure`, called by
:func:`~symcal.numeric.forward.parallel_fk`): the platform pose and passive joints
minimizing ``Σ_i ‖(p_i − p; vee(skew(R_i Rᵀ)))‖²`` with the actuated joints fixed;
its derivative at a nominal configuration is ``(Wᵀ)⁺ Λ`` (``tests/rank/test_beyond.py``).
The calibration's Jacobian (:func:`symcal.calibration.machine.machine_jacobian`) and the
generated module (``identification_matrix``, ``forward_kinematics``) use the same
``(Wᵀ)⁺ Λ`` and the same closure, so that ``simulate``, ``calibrate`` and ``emit``
describe one model.  The nominal machine closes exactly.
"""

from __future__ import annotations

import numpy as np

from symcal.errors import GeometryError
from symcal.figures import resolved_gap
from symcal.numeric.instance import FLOAT, limb_frames
from symcal.rank.identification import joint_twist

#: Relative singular-value threshold of the constraint-wrench rank.
RANK_RTOL = 1e-8


def _complement(J):
    k = J.shape[1]
    U, s, _ = np.linalg.svd(J, full_matrices=True)
    return U[:, k:]


def constraint_wrenches(instance, q) -> list:
    """Per limb, an orthonormal basis ``(6, 6 − n_i)`` of the constraint wrenches
    (the complement of all of the limb's joint twists, about the platform point)
    at configuration ``q``."""
    frames = [limb_frames(li, qi, {}, FLOAT) for li, qi in zip(instance.limbs, q)]
    c = frames[0][-1][:3, 3]
    out = []
    for li, F in zip(instance.limbs, frames):
        J = np.array([joint_twist(F, li.limb.kinds[j - 1], j, c) for j in range(1, li.n + 1)]).T
        out.append(_complement(J))
    return out


def redundant_constraints(instance, samples) -> dict:
    """The Dai–Huang–Lipkin count on the instance, over sampled configurations.

    Returns
    -------
    dict
        ``constraint_wrenches`` (their number, Σ (6 − n_i)), ``rank`` (of the
        stacked constraint wrenches), ``redundant`` (ν = number − rank),
        ``mobility`` (6 − rank), ``gk`` (the G–K count), ``gap`` (the smallest σ_r/σ_{r+1}
        over the configurations, as double precision resolves it; None when r = 6 or
        r = number) and ``configurations``.

    Raises
    ------
    GeometryError
        When the rank differs between configurations, or the mobility differs
        from the number of actuated limbs.
    """
    mech = instance.mechanism
    K = samples[0].shape[0]
    ranks, gaps = set(), []
    number = sum(6 - li.n for li in instance.limbs)
    for k in range(K):
        q = [s[k] for s in samples]
        Wc = np.hstack(constraint_wrenches(instance, q))
        s = np.linalg.svd(Wc, compute_uv=False)
        r = int(np.sum(s > RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0
        ranks.add(r)
        if 0 < r < len(s):
            gaps.append(float(resolved_gap(s, r, Wc.shape)))
    if len(ranks) != 1:
        raise GeometryError(f"{instance.name}: the rank of the constraint wrenches varies over the motion ({sorted(ranks)})")
    r = ranks.pop()
    f = mech.dof if mech is not None else 0
    if 6 - r != f:
        raise GeometryError(
            f"{instance.name}: the Dai-Huang-Lipkin mobility 6 - rank(constraint wrenches) = {6 - r} "
            f"({number} constraint wrenches of rank {r}) differs from the {f} actuated limb(s) on the instance"
        )
    return {"constraint_wrenches": number, "rank": r, "redundant": number - r, "mobility": 6 - r,
            "gk": 6 - number, "gap": min(gaps) if gaps else None, "configurations": K,
            "model": "least-squares closure (Moore-Penrose solution of the stacked Eq. 8)"}


__all__ = ["constraint_wrenches", "redundant_constraints", "RANK_RTOL"]
