"""Kinematics of a numeric instance: limb forward kinematics, closure, parallel FK.

* :func:`limb_fk` — the numeric forward kinematics of one limb by the MDH+β
  transforms of Eq. (1), optionally with parameter deviations (the nonlinear
  error model used to simulate an imperfect mechanism);
* :func:`parallel_fk` — the forward kinematics of the parallel mechanism: the
  closure "all limbs' end frames equal one platform pose" solved for the passive
  joints and the platform pose by damped Newton, with continuation from a start
  configuration;
* :func:`closure_jacobian`, :func:`closure_condition`, :func:`closure_residual`;
* :func:`refine_configuration` — a closed configuration refined at mpmath precision.

>>> from symcal.mechanisms import catalog_mechanism
>>> from symcal.geometry import build_instance
>>> inst = build_instance(catalog_mechanism("3-RPS"), seed=1)
>>> bool(closure_residual(inst, inst.home) < 1e-12)
True
"""

from __future__ import annotations

from typing import Mapping

import mpmath
import numpy as np

from .errors import SingularError, SpecError
from .geometry import (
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
    rotation_from_vector,
)

#: Newton treats the closure Jacobian as singular above this condition number.
SINGULAR_COND = 1e10
#: Largest change of any measured joint per continuation step of :func:`parallel_fk`.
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


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], dtype=v.dtype if hasattr(v, "dtype") else float)


def _vee_skew(M):
    """``vee((M - Mᵀ)/2)``."""
    return np.array([(M[2, 1] - M[1, 2]) / 2, (M[0, 2] - M[2, 0]) / 2, (M[1, 0] - M[0, 1]) / 2], dtype=M.dtype)


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], dtype=a.dtype)


def _pose_residual(T, P):
    """``(p_T − p_P; vee(skew(R_T R_Pᵀ)))``, zero iff the poses agree (near identity)."""
    return np.concatenate([T[:3, 3] - P[:3, 3], _vee_skew(T[:3, :3] @ P[:3, :3].T)])


def _system(inst: Instance, qs, P, errs, bk, jacobian: bool = True):
    """Stacked closure residuals (6l,) and, optionally, their Jacobian
    (6l × (6 + Σ passive)) w.r.t. the platform increment ``(δp; δω)`` and the
    passive joints (limb order, base to platform)."""
    l = len(inst.limbs)
    res, frames = [], []
    for li, q, e in zip(inst.limbs, qs, errs):
        F = limb_frames(li, q, e, bk)
        frames.append(F)
        res.append(_pose_residual(F[-1], P))
    r = np.concatenate(res)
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
            ek = np.array([bk.zero] * 3, dtype=E.dtype)
            ek[k] = bk.one
            J[6 * i + 3: 6 * i + 6, 3 + k] = -_vee_skew(E @ _skew(ek))
        for j in li.passive:
            w, a = F[j][:3, 2], F[j][:3, 3]
            if li.limb.kinds[j - 1] == "R":
                J[rows, col] = np.concatenate([_cross(w, pe - a), _vee_skew(_skew(w) @ E)])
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
    K = _skew(np.array([x / t for x in w], dtype=object))
    return I + mpmath.sin(t) * K + (1 - mpmath.cos(t)) * (K @ K)


def _norm(r, bk):
    if bk.kind == "float":
        return float(np.linalg.norm(r))
    return mpmath.sqrt(mpmath.fsum(x * x for x in r))


def _solve(J, r, bk):
    if bk.kind == "float":
        c = np.linalg.cond(J)
        if not np.isfinite(c) or c > SINGULAR_COND:
            raise SingularError(f"closure Jacobian is singular (condition number {c:.3g})")
        return np.linalg.solve(J, -r)
    x = mpmath.lu_solve(mpmath.matrix(J.tolist()), mpmath.matrix([-v for v in r]))
    return np.array([x[k] for k in range(len(r))], dtype=object)


def _newton(inst: Instance, qs, P, errs, bk, tol, max_iter: int = 30):
    """Damped Newton on the closure residuals; returns (qs, P, residual norm)."""
    r, J, _ = _system(inst, qs, P, errs, bk)
    nr = _norm(r, bk)
    for _ in range(max_iter):
        if nr <= tol:
            return qs, P, nr
        dx = _solve(J, r, bk)
        t = 1.0
        while t >= 1.0 / 64:
            q2, P2 = _apply(inst, qs, P, dx, t, bk)
            r2, _, _ = _system(inst, q2, P2, errs, bk, jacobian=False)
            n2 = _norm(r2, bk)
            if n2 < nr:
                break
            t /= 2
        else:
            raise SingularError(f"closure Newton stalled at residual {float(nr):.3g}")
        qs, P = q2, P2
        r, J, _ = _system(inst, qs, P, errs, bk)
        nr = _norm(r, bk)
    if nr <= tol:
        return qs, P, nr
    raise SingularError(f"closure did not converge in {max_iter} Newton steps (residual {float(nr):.3g})")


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
    qs, P, _ = _newton(inst, qs, P, errs, FLOAT, tol)
    # adaptive continuation: tangent predictor, Newton corrector, halve the step on failure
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
            dx = _tangent(inst, qs, P, errs, da)
            guess_q, guess_P = _apply(inst, _set_measured(inst, qs, a), P, dx, 1.0, FLOAT)
            new_q, new_P, _ = _newton(inst, guess_q, guess_P, errs, FLOAT, tol, max_iter=12)
        except SingularError as exc:
            h = step / 2
            if h < min_h:
                raise SingularError(
                    f"{inst.name}: forward kinematics failed at {100 * done:.0f}% of the way to the target: {exc}"
                ) from None
            continue
        qs, P, done = new_q, new_P, done + step
        h = min(2 * step, max_step / span)
    return Configuration(tuple(qs), P)


def _tangent(inst: Instance, qs, P, errs, da):
    """First-order change of (platform, passive joints) for a change ``da`` of the
    measured joints: ``−J⁻¹ J_a da`` (J_a by the same twist formulas)."""
    _, J, frames = _system(inst, qs, P, errs, FLOAT)
    rhs = np.zeros(J.shape[0])
    k = 0
    for i, (li, F) in enumerate(zip(inst.limbs, frames)):
        E = F[-1][:3, :3] @ P[:3, :3].T
        pe = F[-1][:3, 3]
        for j in li.measured:
            w, a = F[j][:3, 2], F[j][:3, 3]
            if li.limb.kinds[j - 1] == "R":
                col = np.concatenate([np.cross(w, pe - a), _vee_skew(_skew(w) @ E)])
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
    _, J, _ = _system(instance, qs, P, [{} for _ in instance.limbs], FLOAT)
    return J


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


def closure_residual(instance: Instance, q, errors=None, backend=None):
    """Largest deviation of any limb's end frame from limb 0's (max-norm of
    ``(δp; vee(skew(R_i R_0ᵀ)))``); 0 at a closed configuration.

    With ``backend`` an :class:`~symcal.geometry.MPBackend` (inside
    ``mpmath.workdps``, on an :func:`~symcal.geometry.mp_instance`, with mpmath joint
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


__all__ = [
    "MAX_STEP", "SINGULAR_COND", "closure_condition", "closure_jacobian", "closure_residual", "limb_fk",
    "parallel_fk", "refine_configuration",
]
