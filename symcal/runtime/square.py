"""The closure of a mechanism with exactly six wrenches of actuation and constraint: damped Newton
with continuation (_newton, _continue, _close_home) and W^{-T} (_inverse_transpose).  Generated
modules of an overconstrained mechanism embed symcal.runtime.overconstrained instead.

Numpy only.  Every generated mechanism module embeds the code below the marker line verbatim
(after its data); the imports above it name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import HOME_JOINTS, HOME_POSE, _ACTUATED_COLUMNS
from symcal.runtime.closure import (
    _HALVINGS, _MAX_SPLITS, _NEWTON_HOME_STEPS, _NEWTON_STEPS, _WRENCH_DET_MIN, _apply, _closure, _solve,
)
from symcal.runtime.identification import _householder, _reflect

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

def _newton(joints, platform, offsets, tol, max_iter):
    """Damped Newton on the closure of every configuration of the batch.

    Returns the corrected joints and platform poses and a (B,) mask of the
    configurations whose residual norm reached ``tol``."""
    joints, platform = joints.copy(), platform.copy()
    residual, jac, _ = _closure(joints, platform, offsets)
    norm = np.linalg.norm(residual, axis=1)
    stalled = ~np.isfinite(norm)
    for _ in range(max_iter):
        todo = np.flatnonzero((norm > tol) & ~stalled)
        if todo.size == 0:
            break
        step = _solve(jac[todo], -residual[todo])
        scale = np.ones(todo.size)
        accepted = np.zeros(todo.size, dtype=bool)
        for _ in range(_HALVINGS):
            left = np.flatnonzero(~accepted)
            idx = todo[left]
            trial_joints, trial_platform = _apply(joints[idx], platform[idx], step[left] * scale[left, None])
            trial, trial_jac, _ = _closure(trial_joints, trial_platform, offsets)
            trial_norm = np.linalg.norm(trial, axis=1)
            better = trial_norm < norm[idx]
            keep = idx[better]
            joints[keep], platform[keep] = trial_joints[better], trial_platform[better]
            residual[keep], jac[keep], norm[keep] = trial[better], trial_jac[better], trial_norm[better]
            accepted[left[better]] = True
            scale[left[~better]] *= 0.5
            if accepted.all():
                break
        stalled[todo[~accepted]] = True
    return joints, platform, norm <= tol


def _continue(joints, platform, offsets, target, tol, depth=0):
    """Move the actuated joints of closed configurations to ``target`` (B, #actuated):
    tangent predictor, Newton corrector; configurations whose corrector fails are
    retried in two half steps, down to ``_MAX_SPLITS`` levels.  Returns the joints,
    the platform poses and a (B,) mask of the configurations that closed."""
    start = joints[:, _ACTUATED_COLUMNS]
    _, jac, jac_actuated = _closure(joints, platform, offsets)
    predictor = _solve(jac, -(jac_actuated @ (target - start)[..., None])[..., 0])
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


def _inverse_transpose(wrenches, first):
    """``W^{-T}`` (6, 6, B) of the wrench matrices W (6, 6, B) (rows, columns, batch):
    ``W^T = Q R`` (Householder), ``W^{-T} = R^{-1} Q^T``; ValueError where
    ``|det W| = prod |R_jj|`` is below _WRENCH_DET_MIN."""
    batch = wrenches.shape[2]
    r = np.ascontiguousarray(np.swapaxes(wrenches, 0, 1))
    reflectors, diagonal = _householder(r)
    dependent = np.prod(np.abs(diagonal), axis=0) < _WRENCH_DET_MIN
    if dependent.any():
        raise ValueError(
            f"identification_matrix: the wrenches of actuation and constraint are dependent at configuration "
            f"{first + int(np.flatnonzero(dependent)[0])}"
        )
    x = np.zeros((6, 6, batch))
    for c in range(6):
        x[c, c] = 1.0
    for j, (v, beta) in enumerate(reflectors):
        _reflect(v, beta, x[j:])
    for i in range(5, -1, -1):
        if i < 5:
            x[i] -= np.einsum("cb,cjb->jb", r[i, i + 1:], x[i + 1:])
        x[i] /= diagonal[i]
    return x


def _close_home(offsets, tol):
    """The closure at home for the deviations ``offsets``: Newton from the nominal home
    (joints (1, n), platform (1, 4, 4), converged (1,))."""
    return _newton(HOME_JOINTS[None, :], HOME_POSE[None, :, :], offsets, tol, _NEWTON_HOME_STEPS)
