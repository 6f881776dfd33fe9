"""The calibrated machine of a generated module emitted with --calibration: calibrated_forward_kinematics,
calibrated_inverse_kinematics and compensate (in the measurement frame).

Numpy only.  Every generated mechanism module embeds the code below the marker line verbatim
(after its data); the imports above it name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import (
    ACTUATED, CALIBRATION, HOME_ACTUATED, HOME_READING, _CALIBRATED_OFFSETS, _CALIBRATED_SLOTS, _LINK_TABLES,
    _MEASUREMENT_FRAME, _MEASUREMENT_FRAME_INVERSE, _PROBE, _PROBE_INVERSE,
)
from symcal.runtime.closure import _batch, _solve_block, _vee_skew
from symcal.runtime.kinematics import _fk_start, _poses, forward_kinematics, inverse_kinematics
from symcal.runtime.pose import _pose_solve

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

# --------------------------------------------------------------------------------------
# The calibrated machine (CALIBRATION), in the measurement (tracker) frame
# --------------------------------------------------------------------------------------

def _calibrated_offsets():
    """The identified deviations of CALIBRATION as per-limb (n + 2, 5) tables like _LINK_TABLES."""
    tables = [np.zeros_like(table) for table in _LINK_TABLES]
    for limb, link, kind, key, name in _CALIBRATED_SLOTS:
        tables[limb][link, kind] += float(CALIBRATION["errors"][key][name])
    count = sum(len(values) for values in CALIBRATION["errors"].values())
    if count != len(_CALIBRATED_SLOTS):
        raise ValueError("CALIBRATION['errors'] does not match the module's table of identified deviations; regenerate it")
    return tuple(tables)


def _rigid_constant(name):
    matrix = np.array(CALIBRATION[name], dtype=float)
    rotation = matrix[:3, :3]
    if (matrix.shape != (4, 4) or float(np.max(np.abs(rotation @ rotation.T - np.eye(3)))) > 1e-9
            or float(np.max(np.abs(matrix[3] - np.array([0.0, 0.0, 0.0, 1.0])))) > 1e-9):
        raise ValueError(f"CALIBRATION[{name!r}] is not a rigid transform")
    matrix.flags.writeable = False
    return matrix




def _rigid_inverse(matrix):
    out = np.eye(4)
    out[:3, :3] = matrix[:3, :3].T
    out[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return out




def calibrated_forward_kinematics(actuated, *, max_step=0.05, tol=1e-12, return_ok=False):
    """Forward kinematics of the calibrated machine: the measured frame in the tracker frame.

    ``T_tracker = measurement_frame @ T_platform @ probe`` with ``T_platform``
    from forward_kinematics with the identified deviations of CALIBRATION.

    Parameters
    ----------
    actuated : array_like, shape (B, len(ACTUATED))
        Actuated readings.
    max_step, tol, return_ok
        As in forward_kinematics.

    Returns
    -------
    poses : ndarray, shape (B, 4, 4)
        Predicted poses of the measured frame (probe or target point) in the
        tracker frame; NaN where the closure failed.
    joints : ndarray, shape (B, len(JOINTS))
    ok : ndarray of bool, shape (B,)
        Only with ``return_ok=True``.
    """
    platform, joints, ok = forward_kinematics(actuated, "calibrated", max_step=max_step, tol=tol, return_ok=True)
    poses = _MEASUREMENT_FRAME @ platform @ _PROBE
    return (poses, joints, ok) if return_ok else (poses, joints)


def calibrated_inverse_kinematics(poses, *, reference=None, tol=1e-12, return_ok=False):
    """Inverse kinematics of the calibrated machine from measured-frame poses in the tracker frame.

    Parameters
    ----------
    poses : array_like, shape (B, 4, 4)
        Poses of the measured frame (probe or target point) in the tracker frame.
    reference, tol, return_ok
        As in inverse_kinematics.

    Returns
    -------
    actuated : ndarray, shape (B, len(ACTUATED))
        Actuated readings of the calibrated machine; NaN rows where a pose is
        not reached (for fewer than six degrees of freedom: a pose the
        calibrated constraints do not allow).
    joints : ndarray, shape (B, len(JOINTS))
    ok : ndarray of bool, shape (B,)
        Only with ``return_ok=True``.
    """
    platform = _MEASUREMENT_FRAME_INVERSE @ _poses(poses) @ _PROBE_INVERSE
    return inverse_kinematics(platform, "calibrated", reference=reference, tol=tol, return_ok=return_ok)


def _rotation_vector(m):
    """Rotation vectors (B, 3) of rotation matrices (B, 3, 3) (log map, angles below pi)."""
    v = _vee_skew(m)
    sine = np.linalg.norm(v, axis=1)
    cosine = 0.5 * (np.trace(m, axis1=1, axis2=2) - 1.0)
    angle = np.arctan2(sine, cosine)
    scale = np.where(sine > 1e-300, angle / np.where(sine > 1e-300, sine, 1.0), 1.0)
    return v * scale[:, None]


def _measured_difference(poses, targets):
    """``(p - p_target; log(R R_target^T))`` (B, 6) of measured-frame poses against
    targets (B, 4, 4), or ``p - p_target`` (B, 3) against points (B, 3)."""
    if targets.ndim == 2:
        return poses[:, :3, 3] - targets
    rotation = _rotation_vector(poses[:, :3, :3] @ np.swapaxes(targets[:, :3, :3], 1, 2))
    return np.concatenate([poses[:, :3, 3] - targets[:, :3, 3], rotation], axis=1)


def _compensation_weights(rows):
    noise = CALIBRATION["noise"]
    weights = np.array([1.0 / noise["position"] if noise["position"] > 0 else 1e5] * 3
                       + [1.0 / noise["orientation"] if noise["orientation"] > 0 else 5e5] * 3)
    return weights[:rows]


#: Gauss-Newton of compensate, per target: at most _COMPENSATE_STEPS steps, each with at most
#: _COMPENSATE_HALVINGS halvings; central-difference step of the readings; the step norm (in the
#: readings) at which it stops.  So one target costs at most _COMPENSATE_STEPS * (_COMPENSATE_HALVINGS
#: + 2) + 2 forward kinematics evaluations, each continued from home over at most _COMPENSATE_RANGE.
_COMPENSATE_STEPS = 40
_COMPENSATE_HALVINGS = 6
_COMPENSATE_DIFFERENCE = 1e-6
_COMPENSATE_TOL = 1e-13
#: compensate searches readings within this distance of HOME_READING (m or rad, every joint; as
#: symcal.calibration.settings.COMPENSATION_RANGE): a target that needs more is not reached.
_COMPENSATE_RANGE = 1.0
#: A target with at most len(ACTUATED) coordinates (a point on any machine with three actuated
#: joints or more, a pose with six) is reached when the calibrated forward kinematics of the
#: returned readings is within this of it: position (m) and rotation angle (rad).
_COMPENSATE_REACHED = 1e-9
#: With fewer actuated joints than coordinates, the weighted least-squares optimum is accepted when
#: |J_j . r| <= _COMPENSATE_STATIONARY |J_j| |r| for every joint j (r the weighted residual, J its
#: central-difference Jacobian): no joint can lower |r|^2 by more than 1e-8 of it.
_COMPENSATE_STATIONARY = 1e-4


def _fk_alone(actuated, offsets, max_step=0.05, tol=1e-12):
    """Platform poses (B, 4, 4) of forward_kinematics with every row continued from home on
    its own (never from another row's configuration, as forward_kinematics does for speed), so
    that a row's pose does not depend on the batch; NaN where the closure failed."""
    target = actuated - HOME_READING + HOME_ACTUATED
    joints, platform, model = _fk_start(offsets, tol)
    if model is not None:  # _pose_continue adapts its steps per row
        count = target.shape[0]
        _, poses, _ = _pose_solve(model, np.repeat(joints, count, axis=0), np.repeat(platform, count, axis=0),
                                  offsets, target, max_step, tol)
        return poses
    poses = np.full((target.shape[0], 4, 4), np.nan)
    for k in range(target.shape[0]):  # _solve_block takes equal steps for the block
        _, poses[k:k + 1], _ = _solve_block(joints, platform, offsets, target[k:k + 1], max_step, tol)
    return poses


def _compensation_residual(readings, targets, weights):
    """Weighted differences (B, rows) of the calibrated predictions at ``readings`` against
    ``targets``, every row on its own (_fk_alone); rows where the closure fails, or readings
    beyond _COMPENSATE_RANGE of home, are NaN."""
    out = np.full((readings.shape[0], weights.size), np.nan)
    inside = np.max(np.abs(readings - HOME_READING), axis=1, initial=0.0) <= _COMPENSATE_RANGE
    if inside.any():
        poses = _MEASUREMENT_FRAME @ _fk_alone(readings[inside], _CALIBRATED_OFFSETS) @ _PROBE
        out[inside] = _measured_difference(poses, targets[inside]) * weights
    return out


def _compensation_jacobian(readings, targets, weights):
    """Central-difference Jacobians (B, rows, len(ACTUATED)) of the weighted residuals at
    ``readings`` (B, len(ACTUATED))."""
    count, width = readings.shape
    shift = np.concatenate([_COMPENSATE_DIFFERENCE * np.eye(width), -_COMPENSATE_DIFFERENCE * np.eye(width)])
    moved = _compensation_residual((readings[:, None, :] + shift[None, :, :]).reshape(-1, width),
                                   np.repeat(targets, 2 * width, axis=0), weights).reshape(count, 2 * width, -1)
    return np.swapaxes(moved[:, :width] - moved[:, width:], 1, 2) / (2.0 * _COMPENSATE_DIFFERENCE)


def _compensation_verdict(readings, targets, residual, weights):
    """(B,) mask of readings that compensate their targets: with as many actuated joints as
    coordinates or more, reached within _COMPENSATE_REACHED; with fewer, reached or a stationary
    point of the weighted least squares (_COMPENSATE_STATIONARY)."""
    finite = np.all(np.isfinite(residual), axis=1)
    error = residual / weights
    ok = (finite & (np.linalg.norm(error[:, :3], axis=1) <= _COMPENSATE_REACHED)
          & (np.linalg.norm(error[:, 3:], axis=1) <= _COMPENSATE_REACHED))
    if len(ACTUATED) >= weights.size:
        return ok
    rows = np.flatnonzero(finite & ~ok)  # a target reached is the optimum (the gradient test is rounding there)
    if rows.size:
        jacobian = _compensation_jacobian(readings[rows], targets[rows], weights)
        gradient = np.abs(np.einsum("brc,br->bc", jacobian, residual[rows]))
        scale = np.linalg.norm(jacobian, axis=1) * np.linalg.norm(residual[rows], axis=1)[:, None]
        stationary = np.all(gradient <= _COMPENSATE_STATIONARY * scale, axis=1)
        ok[rows] = np.all(np.isfinite(jacobian), axis=(1, 2)) & stationary
    return ok


# Longer than 80 lines: about half is the docstring, the public contract of compensate.
def compensate(target_poses, *, reference=None, return_ok=False):
    """The readings to command so that the real machine reaches ``target_poses``.

    Weighted least squares on the actuated readings: minimize
    ``|w * d(calibrated_forward_kinematics(readings), target)|`` with ``d`` the
    pose difference ``(p - p_t; log(R R_t^T))`` (or ``p - p_t`` for point
    targets) and ``w`` the inverse of the calibration's stated noise
    (``CALIBRATION["noise"]``), by Gauss-Newton with a central-difference
    Jacobian and step halving, started from calibrated_inverse_kinematics where
    it reaches the target (exactly, for six degrees of freedom) and from home
    elsewhere.  A machine with fewer than six degrees of freedom thus reaches a
    full-pose target in the weighted least-squares sense (as
    ``symcal.calibration.compensation.compensate`` does).

    Every target is solved on its own (the same answer alone or in any batch:
    its forward kinematics are continued from home, never from another
    target's), in at most _COMPENSATE_STEPS Gauss-Newton steps, with readings
    within _COMPENSATE_RANGE of home in every joint.  ``ok`` means: with at
    least as many actuated joints as target coordinates (a point: three, a
    pose: six), the calibrated forward kinematics of the returned readings is
    within _COMPENSATE_REACHED (1e-9 m and 1e-9 rad) of the target; with fewer,
    the target is reached so, or the readings are a stationary point of the
    weighted least squares (gradient test _COMPENSATE_STATIONARY), whose residual is
    ``calibrated_forward_kinematics(readings)`` against the target.

    Parameters
    ----------
    target_poses : array_like, shape (B, 4, 4) or (B, 3)
        Wanted poses of the measured frame (probe or target point) in the
        tracker frame, or wanted points (position only).
    reference : array_like, shape (len(JOINTS),) or (B, len(JOINTS)), optional
        Branch choice of the inverse kinematics start (as in inverse_kinematics).
    return_ok : bool
        Also return the (B,) mask of targets compensated (see above).

    Returns
    -------
    readings : ndarray, shape (B, len(ACTUATED))
        Actuated readings to command; NaN rows where ``ok`` is False (outside
        the workspace or beyond _COMPENSATE_RANGE, or not converged).
    ok : ndarray of bool, shape (B,)
        Only with ``return_ok=True``.

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values or poses that are not rigid transforms.
    """
    try:
        shape = np.shape(target_poses)
    except (TypeError, ValueError):
        shape = None
    if shape is not None and len(shape) == 2:
        targets = _batch(target_poses, 3, "target_poses")
    else:
        targets = _poses(target_poses)
    batch = targets.shape[0]
    weights = _compensation_weights(3 if targets.ndim == 2 else 6)
    readings = np.repeat(HOME_READING[None, :], batch, axis=0)
    if targets.ndim == 3 and batch:
        start, _, reached = calibrated_inverse_kinematics(targets, reference=reference, return_ok=True)
        readings[reached] = start[reached]
    residual = _compensation_residual(readings, targets, weights)
    cost = np.sum(residual * residual, axis=1)
    active = np.isfinite(cost)
    for _ in range(_COMPENSATE_STEPS):
        rows = np.flatnonzero(active)
        if rows.size == 0:
            break
        jacobian = _compensation_jacobian(readings[rows], targets[rows], weights)
        good = np.all(np.isfinite(jacobian), axis=(1, 2))
        active[rows[~good]] = False
        rows, jacobian = rows[good], jacobian[good]
        x, r = readings[rows], residual[rows]
        step = np.stack([-np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(jacobian, r)]) if rows.size else x
        scale = np.ones(rows.size)
        pending = np.arange(rows.size)
        for _ in range(_COMPENSATE_HALVINGS + 1):
            if pending.size == 0:
                break
            trial = x[pending] + scale[pending, None] * step[pending]
            trial_residual = _compensation_residual(trial, targets[rows[pending]], weights)
            trial_cost = np.sum(trial_residual * trial_residual, axis=1)
            better = np.isfinite(trial_cost) & (trial_cost <= cost[rows[pending]])
            accepted = pending[better]
            readings[rows[accepted]] = trial[better]
            residual[rows[accepted]] = trial_residual[better]
            cost[rows[accepted]] = trial_cost[better]
            pending = pending[~better]
            scale[pending] *= 0.5
        size = np.max(np.abs(scale[:, None] * step), axis=1) if rows.size else np.zeros(0)
        done = size <= _COMPENSATE_TOL * np.maximum(1.0, np.max(np.abs(x), axis=1))
        stalled = np.isin(np.arange(rows.size), pending)  # no decrease even at the smallest step
        active[rows[done | stalled]] = False
    ok = _compensation_verdict(readings, targets, residual, weights)
    readings[~ok] = np.nan
    return (readings, ok) if return_ok else readings
