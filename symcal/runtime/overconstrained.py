"""The least-squares closure of an overconstrained mechanism (more than six wrenches): Gauss-Newton
with Levenberg-Marquardt (_newton, _continue), the continuation in the errors at home
(_close_home) and (W^T)^+ (_inverse_transpose).  The alternative to symcal.runtime.square.

Numpy only.  Every generated mechanism module embeds the code below the marker line verbatim
(after its data); the imports above it name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import HOME_JOINTS, HOME_POSE, _ACTUATED_COLUMNS
from symcal.runtime.closure import (
    _HALVINGS, _MAX_SPLITS, _NEWTON_HOME_STEPS, _NEWTON_STEPS, _WRENCH_DET_MIN, _apply, _closure,
)
from symcal.runtime.identification import _householder, _reflect

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

#: Gradient |J^T r| at which the least-squares closure stops at the latest.
_LS_GRADIENT_TOL = 1e-10
#: Levenberg-Marquardt iterations for the configurations where no fraction of the
#: Gauss-Newton step decreases the residual (the residual's curvature dominates J^T J).
_LM_STEPS = 200
#: Levenberg-Marquardt moves no unknown farther than this from where it started.
_LS_MAX_MOVE = 0.05


def _gradient(residual, jac):
    return np.linalg.norm(np.einsum("brc,br->bc", jac, residual), axis=1)


def _marquardt(joints, platform, offsets, tol, gtol):
    """Levenberg-Marquardt (damping ``mu diag(J^T J)``, mu divided by 3 on success and
    multiplied by 4 on failure) on the least-squares closure of the batch, within
    ``_LS_MAX_MOVE`` of the start in every joint and platform coordinate (a farther
    minimum is another branch); returns the joints, platform poses and the mask of
    ``|J^T r| <= gtol``."""
    joints, platform = joints.copy(), platform.copy()
    start_joints, start_position = joints.copy(), platform[:, :3, 3].copy()
    residual, jac, _ = _closure(joints, platform, offsets)
    norm, grad = np.linalg.norm(residual, axis=1), _gradient(residual, jac)
    mu = np.full(joints.shape[0], 1e-3)
    for _ in range(_LM_STEPS):
        todo = np.flatnonzero((grad > gtol) & (mu < 1e12))
        if todo.size == 0:
            break
        a = np.swapaxes(jac[todo], 1, 2) @ jac[todo]
        d = np.diagonal(a, axis1=1, axis2=2)
        a = a + mu[todo, None, None] * (d[:, :, None] * np.eye(a.shape[1])[None])
        g = np.einsum("brc,br->bc", jac[todo], residual[todo])
        step = np.linalg.solve(a, -g[..., None])[..., 0]
        trial_joints, trial_platform = _apply(joints[todo], platform[todo], step)
        trial, trial_jac, _ = _closure(trial_joints, trial_platform, offsets)
        trial_norm = np.linalg.norm(trial, axis=1)
        trial_grad = _gradient(trial, trial_jac)
        # near the minimum the decrease is below the rounding of the norm: equal to tol, a lower gradient
        better = (trial_norm < norm[todo]) | ((trial_norm <= norm[todo] + tol) & (trial_grad < grad[todo]))
        moved = np.maximum(np.max(np.abs(trial_joints - start_joints[todo]), axis=1),
                           np.max(np.abs(trial_platform[:, :3, 3] - start_position[todo]), axis=1))
        better &= moved <= _LS_MAX_MOVE
        keep = todo[better]
        joints[keep], platform[keep] = trial_joints[better], trial_platform[better]
        residual[keep], jac[keep], norm[keep] = trial[better], trial_jac[better], trial_norm[better]
        grad[keep] = trial_grad[better]
        mu[keep] /= 3.0
        mu[todo[~better]] *= 4.0
    return joints, platform, grad <= gtol


def _newton(joints, platform, offsets, tol, max_iter):
    """Gauss-Newton on the least-squares closure of every configuration of the batch
    (overconstrained: more residual rows than unknowns).

    Minimizes the summed squared closure residuals over the platform twist and the
    passive joints; a step is halved until the residual norm decreases (near the
    minimum a full step that changes the norm by at most ``tol`` is taken if it
    decreases the gradient); configurations where no fraction decreases it are
    finished by Levenberg-Marquardt (``_marquardt``, at most ``_LS_MAX_MOVE`` from
    where it starts in any unknown).  Returns the corrected joints and platform poses and a (B,)
    mask of the configurations whose residual norm reached ``tol`` or whose gradient
    ``|J^T r|`` reached ``max(tol, _LS_GRADIENT_TOL)``."""
    joints, platform = joints.copy(), platform.copy()
    residual, jac, _ = _closure(joints, platform, offsets)
    norm = np.linalg.norm(residual, axis=1)
    gtol = max(tol, _LS_GRADIENT_TOL)
    grad = _gradient(residual, jac)
    stalled = ~np.isfinite(norm)
    for _ in range(max_iter):
        todo = np.flatnonzero((norm > tol) & (grad > gtol) & ~stalled)
        if todo.size == 0:
            break
        step = (np.linalg.pinv(jac[todo]) @ -residual[todo][..., None])[..., 0]
        scale = np.ones(todo.size)
        accepted = np.zeros(todo.size, dtype=bool)
        for attempt in range(_HALVINGS):
            left = np.flatnonzero(~accepted)
            idx = todo[left]
            trial_joints, trial_platform = _apply(joints[idx], platform[idx], step[left] * scale[left, None])
            trial, trial_jac, _ = _closure(trial_joints, trial_platform, offsets)
            trial_norm = np.linalg.norm(trial, axis=1)
            trial_grad = _gradient(trial, trial_jac)
            better = trial_norm < norm[idx]
            if attempt == 0:
                better |= (trial_norm <= norm[idx] + tol) & (trial_grad < grad[idx])
            keep = idx[better]
            joints[keep], platform[keep] = trial_joints[better], trial_platform[better]
            residual[keep], jac[keep], norm[keep] = trial[better], trial_jac[better], trial_norm[better]
            grad[keep] = trial_grad[better]
            accepted[left[better]] = True
            scale[left[~better]] *= 0.5
            if accepted.all():
                break
        failed = todo[~accepted]
        if failed.size:
            got, got_platform, done = _marquardt(joints[failed], platform[failed], offsets, tol, gtol)
            joints[failed], platform[failed] = got, got_platform
            residual[failed], jac[failed], _ = _closure(got, got_platform, offsets)
            norm[failed] = np.linalg.norm(residual[failed], axis=1)
            grad[failed] = _gradient(residual[failed], jac[failed])
            stalled[failed[~done]] = True
    return joints, platform, (norm <= tol) | (grad <= gtol)


def _continue(joints, platform, offsets, target, tol, depth=0):
    """As for a mechanism without redundant constraints, with the least-squares
    predictor (pinv of the tall closure Jacobian)."""
    start = joints[:, _ACTUATED_COLUMNS]
    _, jac, jac_actuated = _closure(joints, platform, offsets)
    predictor = (np.linalg.pinv(jac) @ -(jac_actuated @ (target - start)[..., None]))[..., 0]
    moved, moved_platform = _apply(joints, platform, predictor)
    moved[:, _ACTUATED_COLUMNS] = target
    moved, moved_platform, converged = _newton(moved, moved_platform, offsets, tol, _NEWTON_STEPS)
    if not converged.all() and depth < _MAX_SPLITS:
        bad = np.flatnonzero(~converged)
        middle = 0.5 * (start[bad] + target[bad])
        half, half_platform, half_ok = _continue(joints[bad], platform[bad], offsets, middle, tol, depth + 1)
        bad, half, half_platform = bad[half_ok], half[half_ok], half_platform[half_ok]
        if bad.size:
            end, end_platform, end_ok = _continue(half, half_platform, offsets, target[bad], tol, depth + 1)
            moved[bad], moved_platform[bad], converged[bad] = end, end_platform, end_ok
    return moved, moved_platform, converged


#: Steps of the continuation in the errors from the nominal home (_close_home).
_HOME_ERROR_STEPS = 8


def _close_home(offsets, tol):
    """The least-squares closure at home under ``offsets``, continued from the nominal
    home in ``_HOME_ERROR_STEPS`` equal steps of the errors (near an ill-conditioned
    home the closure under the full errors is not reached directly); returns the
    joints (1, n), the pose (1, 4, 4) and the (1,) mask."""
    joints, platform = HOME_JOINTS[None, :], HOME_POSE[None, :, :]
    converged = np.ones(1, dtype=bool)
    for step in range(1, _HOME_ERROR_STEPS + 1):
        scaled = [o * (step / _HOME_ERROR_STEPS) for o in offsets]
        joints, platform, converged = _newton(joints, platform, scaled, tol, _NEWTON_HOME_STEPS)
        if not converged.all():
            break
    return joints, platform, converged


def _inverse_transpose(wrenches, first):
    """``(W^T)^+`` (6, m, B) of the wrench matrices W (6, m, B), m > 6 (the least-squares
    closure of an overconstrained mechanism): ``W^T = Q R`` (Householder, Q m x 6),
    ``(W^T)^+ = R^{-1} Q^T``; ValueError where ``prod |R_jj|`` (= sqrt(det W W^T)) is
    below _WRENCH_DET_MIN (the wrenches do not span the six wrench dimensions)."""
    m, batch = wrenches.shape[1], wrenches.shape[2]
    r = np.ascontiguousarray(np.swapaxes(wrenches, 0, 1))
    reflectors, diagonal = _householder(r)
    dependent = np.prod(np.abs(diagonal), axis=0) < _WRENCH_DET_MIN
    if dependent.any():
        raise ValueError(
            f"identification_matrix: the wrenches of actuation and constraint do not span the six wrench "
            f"dimensions at configuration {first + int(np.flatnonzero(dependent)[0])}"
        )
    x = np.zeros((m, m, batch))
    for c in range(m):
        x[c, c] = 1.0
    for j, (v, beta) in enumerate(reflectors):
        _reflect(v, beta, x[j:])
    x = x[:6]
    for i in range(5, -1, -1):
        if i < 5:
            x[i] -= np.einsum("cb,cjb->jb", r[i, i + 1:6], x[i + 1:])
        x[i] /= diagonal[i]
    return x
