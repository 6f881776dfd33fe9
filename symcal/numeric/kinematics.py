"""The closure equations of a numeric instance and their linear algebra.

* :func:`limb_fk` — the numeric forward kinematics of one limb by the MDH+β
  transforms of Eq. (1), optionally with parameter deviations (the nonlinear
  error model used to simulate an imperfect mechanism);
* :func:`_system` — the stacked closure residuals "every limb's end frame equals the
  platform pose" and their Jacobian in the passive joints and the platform pose, on
  either backend (float or mpmath); :func:`_apply` takes a step;
* :func:`_solve`, :func:`_solve_many`, :func:`overdetermined_solve` — the Newton
  step, refused (:class:`~symcal.errors.SingularError`) above :data:`SINGULAR_COND`;
* :func:`closure_jacobian`, :func:`closure_condition`, :func:`actuation_sensitivity`
  (by the tangent of the closure, :func:`_tangent`), :func:`closure_residual`.

Built on it: :mod:`symcal.numeric.newton` (closing a configuration),
:mod:`symcal.numeric.forward` (forward kinematics by continuation) and
:mod:`symcal.numeric.inverse` (inverse kinematics).

>>> from symcal.model.mechanisms import catalog_mechanism
>>> from symcal.numeric.build import build_instance
>>> inst = build_instance(catalog_mechanism("3-RPS"), seed=1)
>>> bool(closure_residual(inst, inst.home) < 1e-12)
True
"""

from __future__ import annotations

import math
from typing import Mapping

import mpmath
import numpy as np

from symcal.numeric.closure import float_closure
from symcal.errors import SingularError
from symcal.numeric.instance import (
    FLOAT,
    Instance,
    check_configuration,
    check_errors,
    check_joint_vector,
    check_limb_index,
    errors_per_limb,
    limb_frames,
)
from symcal.model.screws import free_twists, line_twists
from symcal.runtime.so3 import rotation_from_vector, skew, vee_skew_part

#: Newton treats the closure Jacobian as singular above this condition number.
SINGULAR_COND = 1e10
#: Largest change of any measured joint per continuation step of
#: :func:`~symcal.numeric.forward.parallel_fk`.
MAX_STEP = 0.05


def limb_fk(instance: Instance, i: int, q, errors: Mapping | None = None, frames: bool = False):
    """Forward kinematics of limb ``i`` by the MDH+β transforms of Eq. (1).

    Parameters
    ----------
    instance : Instance
    i : int
        Limb index (0-based, mechanism order).
    q : array_like, shape (n,)
        Joint values ``q_1..q_n``.
    errors : dict, optional
        ``{Parameter.name: deviation}`` added to the MDH parameters in the
        nonlinear model, e.g. ``{"dbeta2": 1e-3, "dtheta1": 2e-3}``; a joint
        variable's deviation (``dtheta_j`` of an R joint, ``dd_j`` of a P joint)
        is its encoder offset.
    frames : bool
        Also return all frame poses.

    Returns
    -------
    T : ndarray, shape (4, 4)
        Pose of ``K_{n+2}`` (the limb's platform frame) in the base frame.
    poses : list of ndarray, shape (4, 4), length n + 3
        Poses of ``K_0 .. K_{n+2}`` (only with ``frames=True``).
    """
    li = check_limb_index(instance, i)
    qv = check_joint_vector(li, q)
    F = limb_frames(li, qv, check_errors(li, errors), FLOAT)
    return (F[-1], F) if frames else F[-1]


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], dtype=a.dtype)


def _pose_residual(T, P):
    """``(p_T − p_P; vee(skew(R_T R_Pᵀ)))``, zero iff the poses agree (near identity)."""
    return np.concatenate([T[:3, 3] - P[:3, 3], vee_skew_part(T[:3, :3] @ P[:3, :3].T)])


def _system(inst: Instance, qs, P, errs, bk, jacobian: bool = True, frames=None):
    """Stacked closure residuals (6l,) and, optionally, their Jacobian
    (6l × (6 + Σ passive)) w.r.t. the platform increment ``(δp; δω)`` and the
    passive joints (limb order, base to platform).  ``frames``: the limbs' frames
    at ``qs`` from an earlier call (they are not recomputed)."""
    l = len(inst.limbs)
    if frames is None:
        frames = [limb_frames(li, q, e, bk) for li, q, e in zip(inst.limbs, qs, errs)]
    r = np.concatenate([_pose_residual(F[-1], P) for F in frames])
    if not jacobian:
        return r, None, frames
    npas = sum(len(li.passive) for li in inst.limbs)
    J = np.zeros((6 * l, 6 + npas), dtype=object if bk.kind == "mp" else float)
    if bk.kind == "mp":
        J[:, :] = bk.zero
    col = 6
    RP = P[:3, :3]
    for i, (li, F) in enumerate(zip(inst.limbs, frames)):
        rows = slice(6 * i, 6 * i + 6)
        E = F[-1][:3, :3] @ RP.T
        pe = F[-1][:3, 3]
        for k in range(3):
            J[6 * i + k, k] = -bk.one
        if bk.kind == "float":
            # -vee(E [e_k]x): [e_k]x has entries 0, +-1, so E [e_k]x is E's columns, signed
            # and permuted, exactly; the same differences and halvings as vee_skew_part
            r0 = 6 * i + 3
            J[r0, 3], J[r0 + 1, 3], J[r0 + 2, 3] = (
                -((E[2, 2] - -E[1, 1]) / 2), -((-E[0, 1] - 0.0) / 2), -((0.0 - E[0, 2]) / 2))
            J[r0, 4], J[r0 + 1, 4], J[r0 + 2, 4] = (
                -((0.0 - E[1, 0]) / 2), -((E[0, 0] - -E[2, 2]) / 2), -((-E[1, 2] - 0.0) / 2))
            J[r0, 5], J[r0 + 1, 5], J[r0 + 2, 5] = (
                -((-E[2, 0] - 0.0) / 2), -((0.0 - E[2, 1]) / 2), -((E[1, 1] - -E[0, 0]) / 2))
        else:
            for k in range(3):
                ek = np.array([bk.zero] * 3, dtype=E.dtype)
                ek[k] = bk.one
                J[6 * i + 3: 6 * i + 6, 3 + k] = -vee_skew_part(E @ skew(ek))
        for j in li.passive:
            w, a = F[j][:3, 2], F[j][:3, 3]
            if li.limb.kinds[j - 1] == "R":
                J[rows, col] = np.concatenate([_cross(w, pe - a), vee_skew_part(skew(w) @ E)])
            else:
                J[6 * i: 6 * i + 3, col] = w
            col += 1
    return r, J, frames


def _apply(inst: Instance, qs, P, dx, t, bk):
    """Platform ``p += t δp, R = exp(t[δω]) R``; passive joints ``+= t δq``."""
    P2 = P.copy()
    dv, dw = dx[:3] * t, dx[3:6] * t
    P2[:3, 3] = P[:3, 3] + dv
    P2[:3, :3] = _rodrigues(dw, bk) @ P[:3, :3]
    q2, col = [q.copy() for q in qs], 6
    for q, li in zip(q2, inst.limbs):
        for j in li.passive:
            q[j - 1] = q[j - 1] + t * dx[col]
            col += 1
    return q2, P2


def _rodrigues(w, bk):
    if bk.kind == "float":
        return rotation_from_vector(w)
    t = mpmath.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    I = np.array([[bk.one if r == c else bk.zero for c in range(3)] for r in range(3)], dtype=object)
    if t == 0:
        return I
    K = skew(np.array([x / t for x in w], dtype=object))
    return I + mpmath.sin(t) * K + (1 - mpmath.cos(t)) * (K @ K)


def _norm(r, bk):
    if bk.kind == "float":
        return float(np.linalg.norm(r))
    return mpmath.sqrt(mpmath.fsum(x * x for x in r))


def _norm2(x) -> float:
    """``float(np.linalg.norm(x))`` of a float64 array (its 2-norm, or Frobenius norm), by
    numpy's own computation ``sqrt(x.ravel(order="K").dot(...))`` without the call's overhead."""
    x = x.ravel(order="K")
    return math.sqrt(x.dot(x))


def _solve(J, r, bk):
    if bk.kind == "float" and J.shape[0] != J.shape[1]:
        return overdetermined_solve(J, r)
    if bk.kind == "float":
        if not _surely_conditioned(J):
            c = np.linalg.cond(J)
            if not np.isfinite(c) or c > SINGULAR_COND:
                raise SingularError(f"closure Jacobian is singular (condition number {c:.3g})")
        return np.linalg.solve(J, -r)
    # mpmath's lu_solve is the least-squares solution of an overdetermined system (normal
    # equations): the step has one entry per unknown (column), not per residual (row)
    x = mpmath.lu_solve(mpmath.matrix(J.tolist()), mpmath.matrix([-v for v in r]))
    return np.array([x[k] for k in range(J.shape[1])], dtype=object)


#: :func:`_surely_conditioned` accepts a square Jacobian without its SVD when the bound
#: ``‖J‖_F ‖J⁻¹‖_F`` on its condition number is at most this (a factor 100 below
#: :data:`SINGULAR_COND`).
SURE_COND = SINGULAR_COND / 100


def _surely_conditioned(J) -> bool:
    """Is the 2-norm condition number of the square ``J`` certainly at most
    :data:`SINGULAR_COND`?  ``κ₂(J) ≤ ‖J‖_F ‖J⁻¹‖_F`` (each Frobenius norm bounds the
    2-norm); the bound is accepted when it is at most :data:`SURE_COND`, where the
    computed inverse is accurate to ~``κ ε n`` (≤ 1e-5 relative) and the SVD condition
    number of :func:`numpy.linalg.cond` cannot exceed the limit.  An LU inverse costs
    a fifth of the SVD of a 36×36 closure Jacobian; False (decide by the SVD) when the
    bound is larger or the inverse fails.  The decision of :func:`_solve` is unchanged."""
    try:
        inv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        return False
    b = float(np.linalg.norm(J)) * float(np.linalg.norm(inv))
    return bool(np.isfinite(b) and b <= SURE_COND)


def _solve_many(Js: list, rs: list) -> list:
    """:func:`_solve` (float) of several systems: per system ``(True, step)`` or
    ``(False, SingularError)``, bitwise :func:`_solve`'s.  The square ones share one
    stacked inverse for :func:`_surely_conditioned`'s bound and one stacked solve (the
    same LAPACK calls per matrix); the others, and any stack LAPACK refuses, one by one."""
    out = [None] * len(Js)
    shape = next((J.shape for J in Js if J.shape[0] == J.shape[1]), None)
    square = [k for k, J in enumerate(Js) if J.shape == shape]
    for k in sorted(set(range(len(Js))) - set(square)):
        try:
            out[k] = (True, _solve(Js[k], rs[k], FLOAT))
        except SingularError as exc:
            out[k] = (False, exc)
    if not square:
        return out
    J = np.stack([Js[k] for k in square])
    try:
        inv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        inv = None
    good = []
    for i, k in enumerate(square):
        if inv is not None:
            b = _norm2(J[i]) * _norm2(inv[i])
            sure = bool(np.isfinite(b) and b <= SURE_COND)
        else:
            sure = _surely_conditioned(J[i])
        if not sure:
            c = np.linalg.cond(J[i])
            if not np.isfinite(c) or c > SINGULAR_COND:
                out[k] = (False, SingularError(f"closure Jacobian is singular (condition number {c:.3g})"))
                continue
        good.append(i)
    if good:
        rhs = -np.array([rs[square[i]] for i in good])
        try:
            x = np.linalg.solve(J[good], rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            x = [np.linalg.solve(J[i], -rs[square[i]]) for i in good]
        for i, xi in zip(good, x):
            out[square[i]] = (True, xi.copy())  # not a view that keeps the batch alive
    return out


def overdetermined_solve(J, r):
    """Least-squares step ``argmin ‖J x + r‖`` of an overconstrained closure
    (more residual rows than unknowns: redundant constraints, :mod:`symcal.rank.overconstrained`).
    For a nominal mechanism the system is consistent and the step is Newton's.

    Raises
    ------
    SingularError
        If ``J`` does not have full column rank (condition number above the limit).
    """
    s = np.linalg.svd(J, compute_uv=False)
    c = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    if not np.isfinite(c) or c > SINGULAR_COND:
        raise SingularError(f"closure Jacobian is singular (condition number {c:.3g})")
    return np.linalg.lstsq(J, -r, rcond=None)[0]


def _tangent(inst: Instance, qs, P, errs, da, state=None):
    """First-order change of (platform, passive joints) for a change ``da`` of the
    measured joints: ``−J⁻¹ J_a da`` (J_a by the same twist formulas).  ``state``:
    ``[J, frames]`` at ``(qs, P)`` from :func:`~symcal.numeric.newton._newton` (not recomputed)."""
    if state:
        J, frames = state
    else:
        _, J, frames = _system(inst, qs, P, errs, FLOAT)
    rhs = np.zeros(J.shape[0])
    k = 0
    for i, (li, F) in enumerate(zip(inst.limbs, frames)):
        E = F[-1][:3, :3] @ P[:3, :3].T
        pe = F[-1][:3, 3]
        for j in li.measured:
            w, a = F[j][:3, 2], F[j][:3, 3]
            if li.limb.kinds[j - 1] == "R":
                col = np.concatenate([np.cross(w, pe - a), vee_skew_part(skew(w) @ E)])
            else:
                col = np.concatenate([w, np.zeros(3)])
            rhs[6 * i: 6 * i + 6] += col * da[k]
            k += 1
    return _solve(J, rhs, FLOAT)


def closure_jacobian(instance: Instance, q) -> np.ndarray:
    """The linearized closure system at a closed configuration.

    Returns
    -------
    ndarray, shape (6l, 6 + Σ passive)
        Rows: limb ``i``'s pose residual; columns: platform twist ``(δp; δω)``
        about ``P`` (block ``−I`` per limb) and the passive joint twists about
        ``P``.  It is square for the accepted mechanism families; it is singular
        exactly when a limb's passive twists are dependent or the wrenches of
        actuation and constraint are (Eq. 7, 8).
    """
    qs = check_configuration(instance, q)
    P = limb_fk(instance, 0, qs[0])
    fc = float_closure(instance)
    return fc.jacobian(fc.evaluate(fc.flat(qs), P, fc.deviations([{} for _ in instance.limbs])))


def closure_condition(instance: Instance, q) -> float:
    """Condition number used for rejection (:data:`COND_MAX`): of
    :func:`closure_jacobian` for a mechanism, of the full limb Jacobian (6 × n
    joint twists about the end point) for a serial instance."""
    qs = check_configuration(instance, q)
    if instance.serial:
        li = instance.limbs[0]
        F = limb_frames(li, qs[0], {}, FLOAT)
        pe = F[-1][:3, 3]
        cols = []
        for j in range(1, li.n + 1):
            w, a = F[j][:3, 2], F[j][:3, 3]
            cols.append(line_twists(a - pe, w) if li.limb.kinds[j - 1] == "R" else free_twists(w))
        J = np.array(cols).T
    else:
        J = closure_jacobian(instance, qs)
    s = np.linalg.svd(J, compute_uv=False)
    return float(np.inf) if s[-1] <= 0 else float(s[0] / s[-1])


def actuation_sensitivity(instance: Instance, q) -> float:
    """Largest platform motion per unit actuation at the closed configuration ``q`` of a
    mechanism: the largest singular value of the first-order map from the measured joints
    to the platform twist ``(δp; δω)`` about ``P`` (:func:`_tangent`; metres or radians
    per metre or radian).  It grows without bound towards a singularity of the actuation,
    where the platform moves with the actuators locked: 0.2–19 at the homes of the
    examples/ specs (the Exechon's 19), against 150 and 530 for the 6-UPS example's
    platform turned 88° and 90° about z."""
    qs = check_configuration(instance, q)
    P = limb_fk(instance, 0, qs[0])
    errs = errors_per_limb(instance, None)
    _, J, frames = _system(instance, qs, P, errs, FLOAT)
    eye = np.eye(instance.n_measured)
    T = np.array([_tangent(instance, qs, P, errs, eye[k], [J, frames])[:6] for k in range(instance.n_measured)]).T
    return float(np.linalg.svd(T, compute_uv=False)[0]) if T.size else 0.0


def closure_residual(instance: Instance, q, errors=None, backend=None):
    """Largest deviation of any limb's end frame from limb 0's (max-norm of
    ``(δp; vee(skew(R_i R_0ᵀ)))``); 0 at a closed configuration.

    With ``backend`` an :class:`~symcal.numeric.instance.MPBackend` (inside
    ``mpmath.workdps``, on an :func:`~symcal.numeric.instance.mp_instance`, with mpmath joint
    values) the residual is computed and returned at mpmath precision; otherwise as a float.
    """
    bk = FLOAT if backend is None else backend
    qs = check_configuration(instance, q, allow_object=bk.kind == "mp")
    errs = errors_per_limb(instance, errors)
    P = limb_frames(instance.limbs[0], qs[0], errs[0], bk)[-1]
    r, _, _ = _system(instance, qs, P, errs, bk, jacobian=False)
    if bk.kind == "mp":
        return max((abs(x) for x in r), default=mpmath.mpf(0))
    return float(np.max(np.abs(r))) if r.size else 0.0


__all__ = ["MAX_STEP", "SINGULAR_COND", "SURE_COND", "actuation_sensitivity", "closure_condition", "closure_jacobian",
           "closure_residual", "limb_fk", "overdetermined_solve"]
