"""Closing a numeric instance by Newton's method: the configuration whose limbs' end
frames all equal one platform pose.

* :func:`refine_configuration` — a closed configuration refined at mpmath precision
  (damped Newton, :func:`_newton`, on either backend);
* :func:`least_squares_closure` — the closure of an overconstrained mechanism
  (:func:`is_overconstrained`): Gauss–Newton on ``½ Σ ‖r_i‖²``, then
  Levenberg–Marquardt (scipy) where it stalls.
"""

from __future__ import annotations

import mpmath
import numpy as np

from symcal.errors import SingularError, SpecError
from symcal.numeric.instance import FLOAT, Instance, MPBackend, check_configuration, limb_frames, mp_instance
from symcal.numeric.kinematics import MAX_STEP, _apply, _norm, _solve, _system, overdetermined_solve
from symcal.runtime.so3 import left_jacobian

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
    frame against the platform pose ``(R, p)`` (the residuals of :func:`~symcal.numeric.forward.parallel_fk`,
    metres and radians, equal weights), over the platform pose and the passive
    joints, the measured joints fixed.  With geometric errors the minimum is not zero
    (the machine does not assemble rigidly); its linearization at a nominal
    configuration is the model ``ξ = (Wᵀ)⁺ Λ η`` of :mod:`symcal.rank.overconstrained`
    (``tests/rank/test_beyond.py``).  Steps: :func:`overdetermined_solve` (the Gauss–Newton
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
            q2, P2, F2 = _marquardt_step(inst, qs, P, errs, bk, nr, grad)
            marquardt = True
        qs, P = q2, P2
        r, J, F = _system(inst, qs, P, errs, bk, frames=F2)
        nr = _norm(r, bk)
    else:
        raise SingularError(f"least-squares closure did not converge in {max_iter} steps (gradient {grad:.3g})")
    if state is not None:
        state[:] = [J, F]
    return qs, P, nr


def _marquardt_step(inst: Instance, qs, P, errs, bk, nr, grad):
    """The Levenberg–Marquardt minimum from ``(qs, P)`` where Gauss–Newton stalled (residual
    norm ``nr``, gradient ``grad``), refused unless it decreases the residual within
    :data:`~symcal.numeric.kinematics.MAX_STEP` (a far minimum is another branch)."""
    q2, P2 = _levenberg_marquardt(inst, qs, P, errs)
    r2, _, F2 = _system(inst, q2, P2, errs, bk, jacobian=False)
    move = max(float(np.max(np.abs(P2[:3, 3] - P[:3, 3]))),
               max((float(np.max(np.abs(a - b), initial=0.0)) for a, b in zip(q2, qs)), default=0.0))
    if not _norm(r2, bk) <= nr or move > MAX_STEP:  # a far minimum is another branch: refused
        raise SingularError(f"least-squares closure stalled at residual {nr:.3g} (gradient {grad:.3g})")
    return q2, P2, F2


def _levenberg_marquardt(inst: Instance, qs, P, errs):
    """The least-squares closure from ``(qs, P)`` by scipy's ``least_squares``
    (Levenberg–Marquardt) in the increments ``x = (δp, φ, δq)`` of
    :func:`_apply` (the platform rotation ``exp([φ]) R``; Jacobian of
    :func:`_system` times ``blockdiag(I, J_l(φ), I)``).  Returns ``(qs, P)``."""
    from scipy.optimize import least_squares  # deferred: scipy is heavy to import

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


__all__ = ["LS_GRADIENT_TOL", "is_overconstrained", "least_squares_closure", "refine_configuration"]
