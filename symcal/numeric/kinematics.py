"""Kinematics of a numeric instance: limb forward kinematics, closure, parallel FK.

* :func:`limb_fk` — the numeric forward kinematics of one limb by the MDH+β
  transforms of Eq. (1), optionally with parameter deviations (the nonlinear
  error model used to simulate an imperfect mechanism);
* :func:`parallel_fk` — the forward kinematics of the parallel mechanism: the
  closure "all limbs' end frames equal one platform pose" solved for the passive
  joints and the platform pose by damped Newton, with continuation from a start
  configuration;
* :func:`forward_kinematics` — :func:`parallel_fk` over a batch of actuated
  *readings*, in blocks, each configuration warm-started from the nearest one
  already solved; a configuration that does not close gets ``ok = False`` and
  NaN rows instead of failing the batch;
* :func:`inverse_kinematics` — platform poses to actuated readings and all joint
  values, limb by limb: closed form (Paden–Kahan subproblems, :mod:`symcal.runtime.subproblems`)
  for limbs ending in an S joint, then Gauss–Newton with a stated convergence test;
* :func:`closure_jacobian`, :func:`closure_condition`, :func:`closure_residual`;
* :func:`refine_configuration` — a closed configuration refined at mpmath precision.

>>> from symcal.model.mechanisms import catalog_mechanism
>>> from symcal.numeric.instance import build_instance
>>> inst = build_instance(catalog_mechanism("3-RPS"), seed=1)
>>> bool(closure_residual(inst, inst.home) < 1e-12)
True
"""

from __future__ import annotations

import math
from typing import Mapping

import mpmath
import numpy as np

from symcal.numeric.closure import FloatClosure, float_closure
from symcal.errors import SingularError, SpecError
from symcal.numeric.instance import (
    FLOAT,
    Configuration,
    Instance,
    MPBackend,
    check_configuration,
    check_errors,
    check_joint_vector,
    check_limb_index,
    errors_per_limb,
    limb_frames,
    mp_instance,
)
from symcal.model.limbs import Limb
from symcal.runtime.so3 import left_jacobian, rotation_from_vector, rotations_from_vectors, skew, vee_skew_part
from symcal.runtime.subproblems import limb_inverse_kinematics, poe_axes

#: Newton treats the closure Jacobian as singular above this condition number.
SINGULAR_COND = 1e10
#: Largest change of any measured joint per continuation step of :func:`parallel_fk`.
MAX_STEP = 0.05
#: Targets that :func:`parallel_fk_many` solves together (in flight at once): its memory is
#: bounded by this many continuations' states (about 0.1 MB each for 6-UPS), whatever the count.
CLOSURE_BLOCK = 256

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


def _newton(inst: Instance, qs, P, errs, bk, tol, max_iter: int = 30, state: list | None = None):
    """Damped Newton on the closure residuals; returns (qs, P, residual norm).
    ``state``, a list, receives the Jacobian and the frames at the solution."""
    r, J, F = _system(inst, qs, P, errs, bk)
    nr = _norm(r, bk)
    for _ in range(max_iter):
        if nr <= tol:
            if state is not None:
                state[:] = [J, F]
            return qs, P, nr
        dx = _solve(J, r, bk)
        t = 1.0
        while t >= 1.0 / 64:
            q2, P2 = _apply(inst, qs, P, dx, t, bk)
            r2, _, F2 = _system(inst, q2, P2, errs, bk, jacobian=False)
            n2 = _norm(r2, bk)
            if n2 < nr:
                break
            t /= 2
        else:
            raise SingularError(f"closure Newton stalled at residual {float(nr):.3g}")
        qs, P = q2, P2
        r, J, F = _system(inst, qs, P, errs, bk, frames=F2)
        nr = _norm(r, bk)
    if nr <= tol:
        if state is not None:
            state[:] = [J, F]
        return qs, P, nr
    raise SingularError(f"closure did not converge in {max_iter} Newton steps (residual {float(nr):.3g})")


#: Gradient ``‖Jᵀ r‖`` at which :func:`least_squares_closure` stops at the latest (near an
#: ill-conditioned closure the rounding of the objective stops the descent near 1e-12–1e-11).
LS_GRADIENT_TOL = 1e-10


def is_overconstrained(instance: Instance) -> bool:
    """Whether the closure of ``instance`` is the least-squares closure of an
    overconstrained mechanism (:mod:`symcal.rank.overconstrained`): more closure
    residual rows than unknowns."""
    mech = instance.mechanism
    return bool(mech is not None and getattr(mech, "overconstrained", False))


def least_squares_closure(inst: Instance, qs, P, errs, bk, tol, max_iter: int = 30, state: list | None = None):
    """Gauss–Newton on the least-squares closure of an overconstrained mechanism.

    Minimizes ``½ Σ_i ‖r_i‖²``, ``r_i = (p_i − p; vee(skew(R_i Rᵀ)))`` limb ``i``'s end
    frame against the platform pose ``(R, p)`` (the residuals of :func:`parallel_fk`,
    metres and radians, equal weights), over the platform pose and the passive
    joints, the measured joints fixed.  With geometric errors the minimum is not zero
    (the machine does not assemble rigidly); its linearization at a nominal
    configuration is the model ``ξ = (Wᵀ)⁺ Λ η`` of :mod:`symcal.rank.overconstrained`
    (``tests/test_beyond.py``).  Steps: :func:`overdetermined_solve` (the Gauss–Newton
    step; ``J`` the exact Jacobian of these residuals), halved until the residual
    norm decreases; when no fraction down to 1/64 decreases it — the residual's
    curvature dominates ``JᵀJ`` (an ill-conditioned closure), or the decrease is
    below the rounding of the norm — scipy's Levenberg–Marquardt
    (:func:`_levenberg_marquardt`) finishes, once, if it moves no joint and no
    platform coordinate by more than :data:`MAX_STEP` (a farther minimum, of
    another assembly branch or a spurious one, is refused).
    **Convergence test:** the residual norm ``≤ tol`` (a closed, e.g. nominal,
    machine) or the gradient ``‖Jᵀ r‖ ≤ max(tol,`` :data:`LS_GRADIENT_TOL` ``)`` (the
    first-order condition of the minimum; the pose is then within about
    ``‖Jᵀ r‖ / λ_min`` of it, ``λ_min`` the smallest eigenvalue of the objective's
    Hessian).  Where Gauss–Newton converges (the sampled configurations of the
    examples) it reaches ``‖Jᵀ r‖ ~ 1e-15``.  Near an ill-conditioned closure (the
    Exechon example's home under errors of 1e-3: ``σ_min(J)`` 3e-3, ``λ_min`` 3.5e-5,
    residual 3.6e-3) the objective's rounding hides the last decrease and the
    gradient stops near 1e-12–1e-11 (at most 1e-10 accepted: within 3e-6 of the
    minimum there).  Float backend only.

    Returns
    -------
    (qs, P, residual norm); ``state``, a list, receives ``[J, frames]`` at the solution.

    Raises
    ------
    SingularError
        If the closure Jacobian is singular, neither step decreases the residual,
        or ``max_iter`` steps do not meet the test.
    """
    if bk.kind != "float":
        raise SpecError(f"{inst.name}: the high-precision closure is not supported for overconstrained mechanisms")
    r, J, F = _system(inst, qs, P, errs, bk)
    nr = _norm(r, bk)
    marquardt = False
    gtol = max(tol, LS_GRADIENT_TOL)
    for _ in range(max_iter + 1):
        grad = float(np.linalg.norm(J.T @ r))
        if nr <= tol or grad <= gtol:
            break
        if marquardt:
            raise SingularError(f"least-squares closure stalled at residual {nr:.3g} (gradient {grad:.3g})")
        dx = overdetermined_solve(J, r)
        t = 1.0
        while t >= 1.0 / 64:
            q2, P2 = _apply(inst, qs, P, dx, t, bk)
            r2, _, F2 = _system(inst, q2, P2, errs, bk, jacobian=False)
            n2 = _norm(r2, bk)
            if n2 < nr:
                break
            # near the minimum the decrease (about ‖J Δx‖² / 2‖r‖) is below the rounding of ‖r‖:
            # a full step that leaves the norm unchanged to tol is taken if it decreases the gradient
            if t == 1.0 and n2 <= nr + tol and float(np.linalg.norm(
                    _system(inst, q2, P2, errs, bk, frames=F2)[1].T @ r2)) < grad:
                break
            t /= 2
        else:
            # no fraction of the Gauss-Newton step decreases the residual: the curvature of r dominates
            # JᵀJ (an ill-conditioned closure), or the decrease is below rounding: Levenberg-Marquardt
            q2, P2 = _levenberg_marquardt(inst, qs, P, errs)
            r2, _, F2 = _system(inst, q2, P2, errs, bk, jacobian=False)
            move = max(float(np.max(np.abs(P2[:3, 3] - P[:3, 3]))),
                       max((float(np.max(np.abs(a - b), initial=0.0)) for a, b in zip(q2, qs)), default=0.0))
            if not _norm(r2, bk) <= nr or move > MAX_STEP:  # a far minimum is another branch: refused
                raise SingularError(f"least-squares closure stalled at residual {nr:.3g} (gradient {grad:.3g})")
            marquardt = True
        qs, P = q2, P2
        r, J, F = _system(inst, qs, P, errs, bk, frames=F2)
        nr = _norm(r, bk)
    else:
        raise SingularError(f"least-squares closure did not converge in {max_iter} steps (gradient {grad:.3g})")
    if state is not None:
        state[:] = [J, F]
    return qs, P, nr


def _levenberg_marquardt(inst: Instance, qs, P, errs):
    """The least-squares closure from ``(qs, P)`` by scipy's ``least_squares``
    (Levenberg–Marquardt) in the increments ``x = (δp, φ, δq)`` of
    :func:`_apply` (the platform rotation ``exp([φ]) R``; Jacobian of
    :func:`_system` times ``blockdiag(I, J_l(φ), I)``).  Returns ``(qs, P)``."""
    from scipy.optimize import least_squares

    def moved(x):
        return _apply(inst, qs, P, x, 1.0, FLOAT)

    def fun(x):
        q2, P2 = moved(x)
        return _system(inst, q2, P2, errs, FLOAT, jacobian=False)[0]

    def jac(x):
        q2, P2 = moved(x)
        J = _system(inst, q2, P2, errs, FLOAT)[1]
        J[:, 3:6] = J[:, 3:6] @ left_jacobian(x[3:6])
        return J

    n = 6 + sum(len(li.passive) for li in inst.limbs)
    sol = least_squares(fun, np.zeros(n), jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        max_nfev=200 * n)
    return moved(sol.x)


def _set_measured(inst: Instance, qs, values):
    out, k = [q.copy() for q in qs], 0
    for q, li in zip(out, inst.limbs):
        for j in li.measured:
            q[j - 1] = values[k]
            k += 1
    return out


def parallel_fk(
    instance: Instance,
    actuated,
    start=None,
    errors=None,
    max_step: float = MAX_STEP,
    tol: float = 1e-13,
) -> Configuration:
    """Forward kinematics of the parallel mechanism by closure (§3.1).

    Solves "every limb's end frame ``K_{n_i+2,i}`` equals one platform pose" for
    the passive joints of all limbs and the platform pose by damped Newton on the
    stacked residuals ``(p_i − p; vee(skew(R_i Rᵀ)))``, continuing from ``start``
    in steps of at most ``max_step`` in the measured joints (tangent predictor,
    Newton corrector; a failed step is halved, down to 1/32 of the first).
    For an overconstrained mechanism (:func:`is_overconstrained`) with errors the stacked
    residuals are more than the unknowns and the corrector is the Gauss–Newton
    of the *least-squares closure* (:func:`least_squares_closure`): with errors
    the pose is the one minimizing the limbs' summed squared residuals, and
    the corrector stops at the gradient ``‖Jᵀ r‖ ≤ max(tol,`` :data:`LS_GRADIENT_TOL` ``)``;
    the nominal machine closes exactly (Newton, residual ``≤ tol``).

    Parameters
    ----------
    instance : Instance
    actuated : array_like, shape (n_measured,)
        Measured joint values, in limb order (one per actuated limb; every joint
        of a serial instance).
    start : Configuration or sequence of arrays, optional
        Closed (nominal) start configuration; default the home configuration.
    errors : list of dict or dict, optional
        Parameter deviations per limb (``{Parameter.name: value}``, see
        :func:`limb_fk`): a list with one dict (or None) per limb, or a dict
        ``{limb index: dict}``; simulates an imperfect mechanism.
    max_step : float
        Continuation step in the measured joints.
    tol : float
        Residual norm at which Newton stops.

    Returns
    -------
    Configuration
        ``q`` (tuple of arrays ``(n_i,)``) and ``platform`` (4×4).

    Raises
    ------
    SingularError
        If Newton does not converge or the closure Jacobian is singular.
    """
    inst = instance
    target = np.asarray(actuated, dtype=float).reshape(-1)
    if target.shape != (inst.n_measured,) or not np.all(np.isfinite(target)):
        raise SpecError(f"{inst.name}: expected {inst.n_measured} finite measured joint values, got {np.shape(actuated)}")
    if not (isinstance(max_step, (int, float)) and max_step > 0):
        raise SpecError(f"max_step must be a positive number, got {max_step!r}")
    qs = check_configuration(inst, inst.home if start is None else start)
    errs = errors_per_limb(inst, errors)
    P = limb_frames(inst.limbs[0], qs[0], errs[0], FLOAT)[-1]
    a0 = inst.measured_values(qs)
    if is_overconstrained(inst) and any(errs):
        # with errors an overconstrained machine closes in the least-squares sense (the nominal one
        # closes exactly, by the Newton below, as every mechanism)
        return _least_squares_continuation(inst, qs, P, errs, target, a0, max_step, tol)
    fc = float_closure(inst)
    dev = fc.deviations(errs)
    return _run_one(fc, dev, _fk_steps(inst, fc, dev, fc.flat(qs), P, target, a0, max_step, tol))


def parallel_fk_many(instance: Instance, actuated, starts=None, errors=None, max_step: float = MAX_STEP,
                     tol: float = 1e-13) -> list:
    """:func:`parallel_fk` of many targets, solved together.

    Every target's closure runs the steps of :func:`parallel_fk` (the same
    continuation, Newton iterations and line search, in the same order); their
    evaluations, Jacobians and solves are served in batches over the targets
    (:meth:`~symcal.numeric.closure.FloatClosure.evaluate_many` and friends), bitwise the
    same numbers as one :func:`parallel_fk` call per target
    (``tests/test_fast_frames.py``).  An overconstrained machine with errors (the
    least-squares closure) is solved target by target.

    Parameters
    ----------
    instance : Instance
    actuated : array_like, shape (B, n_measured)
        Measured joint values per target, as :func:`parallel_fk`'s ``actuated``.
    starts : sequence, optional
        Per target a start configuration (or None: home), as :func:`parallel_fk`'s ``start``.
    errors : list of dict or dict, optional
        One set of parameter deviations for every target, as in :func:`parallel_fk`.
    max_step, tol : float
        As in :func:`parallel_fk`.

    Returns
    -------
    list
        Per target the :class:`Configuration` of :func:`parallel_fk`, or None where it
        raises :class:`SingularError`.
    """
    inst = instance
    targets = np.asarray(actuated, dtype=float)
    if targets.size == 0 and (starts is None or len(starts) == 0):
        return []
    if targets.ndim != 2 or targets.shape[1] != inst.n_measured or not np.all(np.isfinite(targets)):
        raise SpecError(f"{inst.name}: expected (B, {inst.n_measured}) finite measured joint values, "
                        f"got {np.shape(actuated)}")
    if starts is None:
        starts = [None] * targets.shape[0]
    elif len(starts) != targets.shape[0]:
        raise SpecError(f"{inst.name}: {len(starts)} starts for {targets.shape[0]} targets")
    errs = errors_per_limb(inst, errors)
    if is_overconstrained(inst) and any(errs) or targets.shape[0] < 2:
        out = []
        for a, st in zip(targets, starts):
            try:
                out.append(parallel_fk(inst, a, start=st, errors=errors, max_step=max_step, tol=tol))
            except SingularError:
                out.append(None)
        return out
    if not (isinstance(max_step, (int, float)) and max_step > 0):
        raise SpecError(f"max_step must be a positive number, got {max_step!r}")
    fc = float_closure(inst)
    dev = fc.deviations(errs)
    gens = []
    for a, st in zip(targets, starts):
        qs = check_configuration(inst, inst.home if st is None else st)
        P = limb_frames(inst.limbs[0], qs[0], errs[0], FLOAT)[-1]
        gens.append(_fk_steps(inst, fc, dev, fc.flat(qs), P, a, inst.measured_values(qs), max_step, tol))
    done = []
    for lo in range(0, len(gens), CLOSURE_BLOCK):  # blocks: memory bounded, the same numbers
        done += _run_many(fc, dev, gens[lo: lo + CLOSURE_BLOCK])
    return [None if isinstance(r, SingularError) else r for r in done]


def _fk_steps(inst: Instance, fc: FloatClosure, dev, q, P, target, a0, max_step, tol):
    """:func:`parallel_fk`'s closure from the flat start ``q`` (platform ``P``) to the
    measured ``target``, as a generator of requests (:func:`_newton_steps`) that
    :func:`_run_one` or :func:`_run_many` serve; returns the :class:`Configuration`."""
    q, P, _, ev = yield from _newton_steps(fc, q, P, tol)

    def advance(state, a, da):
        q, P, ev = state
        dx = yield ("tangent", ev, da)  # _solve(fc.jacobian(ev), fc.tangent_rhs(ev, da), FLOAT)
        moved = q.copy()
        moved[fc.measured] = a
        # from the predictor _fast_apply(fc, moved, P, dx, 1.0)
        new_q, new_P, _, new_ev = yield from _newton_steps(fc, moved, P, tol, max_iter=12, predictor=dx)
        return new_q, new_P, new_ev

    q, P, _ = yield from _continuation(inst, (q, P, ev), target, a0, max_step, advance)
    return Configuration(tuple(fc.split(q)), P)


def _execute(fc: FloatClosure, dev, request):
    """Serve one request of :func:`_newton_steps` / :func:`_fk_steps`: ``("eval", q, P)``
    the evaluation, ``("trial", q, P, dx, t)`` the point ``_fast_apply(fc, q, P, dx, t)``
    and its evaluation, ``("step", ev)`` the Newton step, ``("tangent", ev, da)`` the
    tangent predictor (either may raise :class:`SingularError`)."""
    kind, ev = request[0], request[1]
    if kind == "eval":
        return fc.evaluate(request[1], request[2], dev)
    if kind == "trial":
        q2, P2 = _fast_apply(fc, *request[1:])
        return q2, P2, fc.evaluate(q2, P2, dev)
    rhs = ev.r if kind == "step" else fc.tangent_rhs(ev, request[2])
    return _solve(fc.jacobian(ev), rhs, FLOAT)


def _run_one(fc: FloatClosure, dev, gen):
    """Drive one request generator to its return value (a :class:`SingularError` it does
    not catch propagates)."""
    try:
        request = next(gen)
        while True:
            try:
                result = _execute(fc, dev, request)
            except SingularError as exc:
                request = gen.throw(exc)
            else:
                request = gen.send(result)
    except StopIteration as stop:
        return stop.value


def _execute_many(fc: FloatClosure, dev, requests: dict) -> dict:
    """Serve the pending requests ``{key: request}`` of several generators at once (the
    same results as :func:`_execute` of each, bitwise: :meth:`FloatClosure.evaluate_many`,
    :meth:`~FloatClosure.jacobian_many`, :meth:`~FloatClosure.tangent_rhs_many`,
    :func:`_solve_many`).  Returns ``{key: (True, result) or (False, SingularError)}``."""
    out = {}
    evals = [(k, r) for k, r in requests.items() if r[0] == "eval"]
    if len(evals) == 1:
        k, r = evals[0]
        out[k] = (True, fc.evaluate(r[1], r[2], dev))
    elif evals:
        evs = fc.evaluate_many(np.array([r[1] for _, r in evals]), np.array([r[2] for _, r in evals]), dev)
        for (k, _), ev in zip(evals, evs):
            out[k] = (True, ev)
    trials = [(k, r) for k, r in requests.items() if r[0] == "trial"]
    if len(trials) == 1:
        k, r = trials[0]
        out[k] = (True, _execute(fc, dev, r))
    elif trials:
        Q2, P2 = _fast_apply_many(fc, np.array([r[1] for _, r in trials]), np.array([r[2] for _, r in trials]),
                                  np.array([r[3] for _, r in trials]), np.array([r[4] for _, r in trials]))
        for (k, _), q2, p2, ev in zip(trials, Q2, P2, fc.evaluate_many(Q2, P2, dev)):
            out[k] = (True, (q2.copy(), p2.copy(), ev))  # own arrays: a view would keep the batch alive
    steps = [(k, r) for k, r in requests.items() if r[0] == "step"]
    tangents = [(k, r) for k, r in requests.items() if r[0] == "tangent"]
    if not steps and not tangents:
        return out
    keys = [k for k, _ in steps] + [k for k, _ in tangents]
    Js = fc.jacobian_many([r[1] for _, r in steps] + [r[1] for _, r in tangents])
    rhs = [r[1].r for _, r in steps]
    if len(tangents) == 1:
        rhs.append(fc.tangent_rhs(tangents[0][1][1], tangents[0][1][2]))
    elif tangents:
        rhs.extend(fc.tangent_rhs_many([r[1] for _, r in tangents], np.array([r[2] for _, r in tangents])))
    for k, res in zip(keys, _solve_many(Js, rhs)):
        out[k] = res
    return out


def _run_many(fc: FloatClosure, dev, gens: list) -> list:
    """Drive request generators together, their requests served in batches
    (:func:`_execute_many`); per generator its return value, or the
    :class:`SingularError` it raised."""
    out = [None] * len(gens)
    pending = {}

    def resume(k, how, value=None):
        gen = gens[k]
        try:
            pending[k] = next(gen) if how == "start" else gen.send(value) if how == "send" else gen.throw(value)
        except StopIteration as stop:
            out[k] = stop.value
            pending.pop(k, None)
        except SingularError as exc:
            out[k] = exc
            pending.pop(k, None)

    for k in range(len(gens)):
        resume(k, "start")
    while pending:
        for k, (ok, value) in _execute_many(fc, dev, dict(pending)).items():
            resume(k, "send" if ok else "throw", value)
    return out


def _continuation(inst: Instance, state, target, a0, max_step, advance):
    """The adaptive continuation of :func:`parallel_fk` in the measured joints, from
    ``a0`` to ``target``: ``advance(state, a, da)`` (tangent predictor, corrector; a
    generator of requests, see :func:`_fk_steps`) moves a closed ``state`` to the
    measured values ``a`` (a step ``da``) or raises :class:`SingularError`; a failed
    step is halved, down to 1/32 of the first, a successful one doubled (at most
    ``max_step`` in any measured joint).  A generator: ``yield from`` it."""
    done, h, min_h = 0.0, None, None
    span = float(np.max(np.abs(target - a0), initial=0.0))
    if span > 0:
        h = min(1.0, max_step / span)
        min_h = h / 32
    while span > 0 and done < 1.0:
        step = min(h, 1.0 - done)
        a = a0 + (target - a0) * (done + step)
        da = (target - a0) * step
        try:
            new_state = yield from advance(state, a, da)
        except SingularError as exc:
            h = step / 2
            if h < min_h:
                raise SingularError(
                    f"{inst.name}: forward kinematics failed at {100 * done:.0f}% of the way to the target: {exc}"
                ) from None
            continue
        state, done = new_state, done + step
        h = min(2 * step, max_step / span)
    return state


def _least_squares_continuation(inst: Instance, qs, P, errs, target, a0, max_step, tol) -> Configuration:
    """:func:`parallel_fk` of an overconstrained machine with errors: the same adaptive
    continuation (:func:`_continuation`), with :func:`least_squares_closure` as the corrector."""
    jac_state = []
    qs, P, _ = least_squares_closure(inst, qs, P, errs, FLOAT, tol, state=jac_state)

    def advance(state, a, da):
        qs, P, jac_state = state
        dx = _tangent(inst, qs, P, errs, da, jac_state)
        guess_q, guess_P = _apply(inst, _set_measured(inst, qs, a), P, dx, 1.0, FLOAT)
        new_state = []
        new_q, new_P, _ = least_squares_closure(inst, guess_q, guess_P, errs, FLOAT, tol, max_iter=12,
                                                state=new_state)
        return new_q, new_P, new_state
        yield  # a generator (of no request) for _continuation

    gen = _continuation(inst, (qs, P, jac_state), target, a0, max_step, advance)
    try:
        next(gen)
    except StopIteration as stop:
        qs, P, _ = stop.value
    return Configuration(tuple(qs), P)


def _fast_apply(fc: FloatClosure, q, P, dx, t):
    """:func:`_apply` on a flat joint vector (the same operations)."""
    P2 = P.copy()
    dv, dw = dx[:3] * t, dx[3:6] * t
    P2[:3, 3] = P[:3, 3] + dv
    P2[:3, :3] = rotation_from_vector(dw) @ P[:3, :3]
    q2 = q.copy()
    q2[fc.passive] = q[fc.passive] + t * dx[6:]
    return q2, P2


def _fast_apply_many(fc: FloatClosure, Q, Ps, DX, ts):
    """:func:`_fast_apply` of several points (rows of ``Q``, ``Ps``, ``DX``, ``ts``), bitwise
    each (:func:`~symcal.runtime.so3.rotations_from_vectors`, the same elementwise operations)."""
    P2 = Ps.copy()
    t = ts[:, None]
    dv, dw = DX[:, :3] * t, DX[:, 3:6] * t
    P2[:, :3, 3] = Ps[:, :3, 3] + dv
    P2[:, :3, :3] = np.matmul(rotations_from_vectors(dw), Ps[:, :3, :3])
    Q2 = Q.copy()
    Q2[:, fc.passive] = Q[:, fc.passive] + t * DX[:, 6:]
    return Q2, P2


def _fast_newton(fc: FloatClosure, q, P, dev, tol, max_iter: int = 30):
    """:func:`_newton` in float on a :class:`~symcal.numeric.closure.FloatClosure` (the same
    steps and line search, bitwise the same iterates); returns ``(q, P, residual norm,
    evaluation at the solution)``.  The Jacobian is formed only when a step needs it."""
    return _run_one(fc, dev, _newton_steps(fc, q, P, tol, max_iter))


def _newton_steps(fc: FloatClosure, q, P, tol, max_iter: int = 30, predictor=None):
    """:func:`_fast_newton` as a generator of requests (served by :func:`_execute`):
    ``("eval", q, P)`` receives the evaluation at ``(q, P)``, ``("trial", q, P, dx, t)``
    the point ``_fast_apply(fc, q, P, dx, t)`` and its evaluation, ``("step", ev)`` the
    Newton step ``_solve(fc.jacobian(ev), ev.r)`` (or a thrown :class:`SingularError`).
    ``predictor``: start from ``_fast_apply(fc, q, P, predictor, 1.0)`` instead of ``(q, P)``."""
    if predictor is None:
        ev = yield ("eval", q, P)
    else:
        q, P, ev = yield ("trial", q, P, predictor, 1.0)
    nr = _norm2(ev.r)
    for _ in range(max_iter):
        if nr <= tol:
            return q, P, nr, ev
        dx = yield ("step", ev)
        t = 1.0
        while t >= 1.0 / 64:
            q2, P2, ev2 = yield ("trial", q, P, dx, t)
            n2 = _norm2(ev2.r)
            if n2 < nr:
                break
            t /= 2
        else:
            raise SingularError(f"closure Newton stalled at residual {float(nr):.3g}")
        q, P, ev, nr = q2, P2, ev2, n2
    if nr <= tol:
        return q, P, nr, ev
    raise SingularError(f"closure did not converge in {max_iter} Newton steps (residual {float(nr):.3g})")


def _tangent(inst: Instance, qs, P, errs, da, state=None):
    """First-order change of (platform, passive joints) for a change ``da`` of the
    measured joints: ``−J⁻¹ J_a da`` (J_a by the same twist formulas).  ``state``:
    ``[J, frames]`` at ``(qs, P)`` from :func:`_newton` (not recomputed)."""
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
            cols.append(np.concatenate([np.cross(a - pe, w), w]) if li.limb.kinds[j - 1] == "R" else np.r_[w, 0, 0, 0])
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


def refine_configuration(instance: Instance, q, dps: int = 50, mp_inst: Instance | None = None):
    """Refine a closed configuration with mpmath Newton at ``dps`` digits.

    Parameters
    ----------
    instance : Instance
    q : sequence of arrays
        A float configuration (closed to ~1e-12).
    dps : int
        Decimal digits; the residual is driven below ``10^-(dps-5)``.
    mp_inst : Instance, optional
        A precomputed :func:`mp_instance` (at the same ``dps``).

    Returns
    -------
    q_mp : list of ndarray (object, mpmath.mpf), shape (n_i,)
    platform : ndarray (object), shape (4, 4)

    Raises
    ------
    SingularError
        If the refinement does not converge.
    """
    qs = check_configuration(instance, q)
    with mpmath.workdps(dps):
        mi = mp_inst if mp_inst is not None else mp_instance(instance)
        bk = MPBackend()
        qm = [np.array([mpmath.mpf(float(x)) for x in qi], dtype=object) for qi in qs]
        P = limb_frames(mi.limbs[0], qm[0], {}, bk)[-1]
        qm, P, _ = _newton(mi, qm, P, [{} for _ in mi.limbs], bk, mpmath.mpf(10) ** (-(dps - 5)), max_iter=12)
        return qm, P

# --------------------------------------------------------------------------------------
# Batched forward kinematics and inverse kinematics (actuated readings <-> platform poses)
# --------------------------------------------------------------------------------------

#: Positioning joints before a final S joint for which :func:`inverse_kinematics`
#: has a closed form (joint letters of the limb without its final ``S``).
CLOSED_FORM_PATTERNS = ("UP", "PU", "RU", "RP", "PR")
#: Convergence test of the inverse kinematics: pose residual norm and Gauss–Newton
#: step norm both at most this.
IK_TOL = 1e-12
#: Configurations per block of :func:`forward_kinematics`.
FK_BLOCK = 256


def ik_pattern(limb: Limb) -> str | None:
    """The closed-form pattern of a limb for :func:`inverse_kinematics`: its joint
    letters before a final ``S`` if they are one of :data:`CLOSED_FORM_PATTERNS`
    (UPS, PUS, RUS, RPS, PRS legs), else ``None`` (Gauss–Newton only)."""
    j = limb.joints
    return j[:-1] if j.endswith("S") and j[:-1] in CLOSED_FORM_PATTERNS else None


def check_poses(poses) -> tuple:
    """Validate platform poses: ``(B, 4, 4)`` or one ``4×4``, finite, last row
    ``(0, 0, 0, 1)``, rotation orthonormal with det +1 to 1e-9.

    Returns
    -------
    (ndarray (B, 4, 4), bool)
        The poses as a float batch and whether a single pose was given.
    """
    try:
        X = np.asarray(poses, dtype=float)
    except (TypeError, ValueError):
        raise SpecError("poses: expected a numeric array of shape (B, 4, 4) or (4, 4)") from None
    single = X.shape == (4, 4)
    if single:
        X = X[None]
    if X.ndim != 3 or X.shape[1:] != (4, 4):
        raise SpecError(f"poses: expected shape (B, 4, 4) or (4, 4), got {np.shape(poses)}")
    if not np.all(np.isfinite(X)):
        raise SpecError("poses: values must be finite")
    if X.shape[0]:
        bottom = np.max(np.abs(X[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])))
        R = X[:, :3, :3]
        orth = np.max(np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)))
        det = np.min(np.linalg.det(R))
        if bottom > 1e-12 or orth > 1e-9 or det < 0:
            k = int(np.argmax(np.max(np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)), axis=(1, 2))))
            raise SpecError(
                f"poses: not homogeneous rigid transforms (|R R^T - I| = {orth:.1e}, det R min {det:.3g}, "
                f"last row off by {bottom:.1e}; worst pose {k})"
            )
    return X, single


def _reference_joints(instance: Instance, reference, batch: int) -> list:
    """Reference configuration per limb as (B, n_i) arrays (None: one None per limb)."""
    if reference is None:
        return [None for _ in instance.limbs]
    if isinstance(reference, Configuration):
        reference = reference.q
    if not isinstance(reference, (list, tuple)) or len(reference) != len(instance.limbs):
        raise SpecError(f"reference: one joint array per limb ({len(instance.limbs)}), shape (n_i,) or (B, n_i)")
    out = []
    for li, r in zip(instance.limbs, reference):
        a = np.asarray(r, dtype=float)
        if a.shape == (li.n,):
            a = np.repeat(a[None], batch, axis=0)
        if a.shape != (batch, li.n) or not np.all(np.isfinite(a)):
            raise SpecError(f"reference of limb {li.limb.name}: expected shape ({li.n},) or ({batch}, {li.n}) "
                            f"of finite values, got {np.shape(r)}")
        out.append(a)
    return out


def inverse_kinematics(instance: Instance, poses, errors=None, reference=None, tol: float = IK_TOL,
                       return_ok: bool = False):
    """Inverse kinematics: platform poses to actuated readings and all joint values.

    Limb by limb, solves "the limb's end frame ``K_{n_i+2,i}`` equals the platform
    pose" (§3.1) for its joint values, in the product-of-exponentials form of the
    limb at its home joint values (:func:`~symcal.runtime.subproblems.poe_axes`, exact for
    the nominal limb and for the limb with ``errors``):

    * closed form for limbs ending in an S joint (:func:`ik_pattern`: UPS, PUS,
      RUS, RPS, PRS): the positioning joints put the S centre, which is fixed in
      the platform, where the pose puts it (Paden–Kahan subproblems 1–3 and a
      quadratic for the prismatic joint), then the three S angles follow from the
      orientation.  Branch: without ``reference`` the *home branch* (the signs of
      the subproblems' square roots that the home configuration has; revolute
      values within π of home), with ``reference`` the branch nearest it
      (revolute differences wrapped to (−π, π]);
    * then Gauss–Newton with step halving on the full pose residual
      ``(p − p_X; vee(skew(R R_Xᵀ)))``, from the closed-form branch (or from the
      reference where there is none, or for other limbs), until the stated test:
      **residual norm ≤ tol and step norm ≤ tol** (at most 30 steps; near a
      limb singularity, where the least-squares step amplifies rounding, a
      residual ≤ tol that no fraction of the step decreases also passes), and
      the limb's end frame must equal X entrywise to tol (the rotation residual
      alone also vanishes at a half turn).  With
      a ``reference``, Newton also starts from the reference itself and the
      converged solution nearest it is kept (two branches can be close near a
      limb singularity).  With
      ``errors`` the S axes no longer meet exactly, and Newton corrects the
      closed-form start.

    A pose that fails the test for some limb — unreachable by a limb with fewer
    than six joints (3-RPS, 3-PRS: the pose violates the mechanism's
    constraints), outside the workspace, or singular — is reported with
    ``ok = False`` and NaN rows, never approximated.

    Parameters
    ----------
    instance : Instance
    poses : array_like, shape (B, 4, 4) or (4, 4)
        Platform frames ``P`` in the base frame.
    errors : list of dict or dict, optional
        Parameter deviations per limb, as in :func:`parallel_fk`.
    reference : Configuration or sequence of arrays, optional
        Per limb ``(n_i,)`` or ``(B, n_i)``: the branch nearest it is chosen,
        and Gauss–Newton starts there for limbs without a closed form; default
        the home branch (and home).
    tol : float
        Convergence tolerance (see above).
    return_ok : bool
        Also return the (B,) mask.

    Returns
    -------
    actuated : ndarray, shape (B, n_measured) (or (n_measured,) for one pose)
        Actuated *readings* in the instance's convention
        (:meth:`~symcal.numeric.instance.Instance.readings`: ``q − q(home) + home_reading``;
        the MDH joint values when ``home_reading`` is None).
    joints : list of ndarray, shape (B, n_i) (or (n_i,))
        All joint values per limb (MDH variables).
    ok : ndarray of bool, shape (B,) (or bool)
        Only with ``return_ok=True``.

    Raises
    ------
    SpecError
        On malformed poses, errors or reference.
    """
    inst = instance
    X, single = check_poses(poses)
    if not (isinstance(tol, (int, float)) and not isinstance(tol, bool) and tol > 0):
        raise SpecError(f"tol must be a positive number, got {tol!r}")
    errs = errors_per_limb(inst, errors)
    refs = _reference_joints(inst, reference, X.shape[0])
    batch = X.shape[0]
    ok = np.ones(batch, dtype=bool)
    joints = []
    for li, e, ref in zip(inst.limbs, errs, refs):
        if batch == 0:
            joints.append(np.zeros((0, li.n)))
            continue
        points, directions, end_home = poe_axes(limb_frames(li, li.home, e, FLOAT))
        q, ok_i = limb_inverse_kinematics(li.limb.kinds, points, directions, end_home, li.home, X, ref,
                                          pattern=ik_pattern(li.limb), tol=float(tol))
        joints.append(q)
        ok &= ok_i
    for q in joints:
        q[~ok] = np.nan
    measured = np.stack([q[:, j - 1] for q, li in zip(joints, inst.limbs) for j in li.measured], axis=1) \
        if batch else np.zeros((0, inst.n_measured))
    actuated = measured - inst.measured_values(inst.home) + inst.home_readings
    if single:
        actuated, joints, ok = actuated[0], [q[0] for q in joints], bool(ok[0])
    return (actuated, joints, ok) if return_ok else (actuated, joints)


def forward_kinematics(instance: Instance, readings, errors=None, block: int = FK_BLOCK,
                       max_step: float = MAX_STEP, tol: float = 1e-13):
    """Forward kinematics of a batch of actuated readings, failures reported per row.

    Readings are converted to MDH joint values
    (:meth:`~symcal.numeric.instance.Instance.measured_from_readings`).  Configurations are
    processed in order of their distance from home (in the readings), in blocks
    of ``block``; each is solved by :func:`parallel_fk` warm-started from the
    nearest configuration solved in an earlier block (or home; a k-d tree over the
    measured values).  A configuration whose closure fails
    (:class:`~symcal.errors.SingularError`: a singularity or the workspace
    boundary between its start and the target) does not fail the batch: its
    ``ok`` is False and its rows are NaN.

    Parameters
    ----------
    instance : Instance
    readings : array_like, shape (B, n_measured) or (n_measured,)
    errors : list of dict or dict, optional
        Parameter deviations per limb, as in :func:`parallel_fk`.
    block : int
        Configurations per block (the warm-start pool is updated between blocks).
    max_step, tol : float
        As in :func:`parallel_fk`.

    Returns
    -------
    poses : ndarray, shape (B, 4, 4) (or (4, 4))
    joints : list of ndarray, shape (B, n_i) (or (n_i,))
    ok : ndarray of bool, shape (B,) (or bool)
    """
    inst = instance
    try:
        r = np.asarray(readings, dtype=float) if not isinstance(readings, str) else None
    except (TypeError, ValueError):
        r = None
    if r is None or r.ndim not in (1, 2) or r.shape[-1] != inst.n_measured or not np.all(np.isfinite(r)):
        raise SpecError(f"{inst.name}: readings must be finite, shape (B, {inst.n_measured}) or ({inst.n_measured},), "
                        f"got {np.shape(readings)}")
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise SpecError(f"block must be a positive integer, got {block!r}")
    single = r.ndim == 1
    targets = inst.measured_from_readings(np.atleast_2d(r))
    errors_per_limb(inst, errors)  # validated once, before the loop
    if isinstance(max_step, bool) or not (isinstance(max_step, (int, float)) and max_step > 0):
        raise SpecError(f"max_step must be a positive number, got {max_step!r}")
    batch = targets.shape[0]
    poses = np.full((batch, 4, 4), np.nan)
    joints = [np.full((batch, li.n), np.nan) for li in inst.limbs]
    ok = np.zeros(batch, dtype=bool)
    home = inst.home
    a_home = inst.measured_values(home)
    pool_a, pool_q = [a_home], [home]
    order = np.argsort(np.linalg.norm(targets - a_home, axis=1), kind="stable")
    from scipy.spatial import cKDTree  # imported here: scipy.spatial costs ~0.3 s of a cold CLI start

    for first in range(0, batch, block):
        tree = cKDTree(np.array(pool_a))
        rows = order[first:first + block]
        _, nearest = tree.query(targets[rows])
        solved = []
        for k, s in zip(rows, np.atleast_1d(nearest)):
            try:
                conf = parallel_fk(inst, targets[k], start=pool_q[int(s)], errors=errors, max_step=max_step, tol=tol)
            except SingularError:
                continue
            poses[k] = conf.platform
            for i, q in enumerate(conf.q):
                joints[i][k] = q
            ok[k] = True
            solved.append((targets[k], list(conf.q)))
        for a, q in solved:
            pool_a.append(a)
            pool_q.append(q)
    if single:
        return poses[0], [q[0] for q in joints], bool(ok[0])
    return poses, joints, ok


__all__ = [
    "CLOSED_FORM_PATTERNS", "CLOSURE_BLOCK", "FK_BLOCK", "IK_TOL", "MAX_STEP", "SINGULAR_COND", "actuation_sensitivity",
    "check_poses", "closure_condition",
    "closure_jacobian", "closure_residual", "forward_kinematics", "ik_pattern", "inverse_kinematics",
    "is_overconstrained", "least_squares_closure", "limb_fk", "overdetermined_solve", "parallel_fk",
    "parallel_fk_many",
    "refine_configuration",
]
