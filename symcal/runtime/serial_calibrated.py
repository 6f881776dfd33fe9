"""The calibrated robot of a generated serial module emitted with --calibration:
calibrated_forward_kinematics, calibrated_inverse_kinematics and compensate (measurement frame).

Embedded verbatim, below the marker line, into every generated serial-robot module that needs it;
the imports above the marker name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import (
    CALIBRATION, HOME_READING, _CALIBRATED_OFFSETS, _KINDS, _LINK_TABLE, _MEASUREMENT_FRAME,
    _MEASUREMENT_FRAME_INVERSE, _N, _PROBE, _PROBE_INVERSE,
)
from symcal.runtime.serial import (
    _LM_RESTARTS, _LM_STEPS, _batch, _check_tol, _levenberg_marquardt, _residual, _solve, _starts, _targets, _wrap,
    forward_kinematics,
)

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

# --------------------------------------------------------------------------------------
# The calibrated robot (CALIBRATION), in the measurement (tracker) frame
# --------------------------------------------------------------------------------------

def _calibrated_offsets():
    table = np.zeros_like(_LINK_TABLE)
    for name, value in CALIBRATION["errors"].items():
        kind = next(k for k in sorted(_KINDS, key=len, reverse=True) if name[1:].startswith(k))
        table[int(name[1 + len(kind):]), _KINDS.index(kind)] += float(value)
    table.flags.writeable = False
    return table


def _rigid_constant(name):
    matrix = np.array(CALIBRATION[name], dtype=float)
    rotation = matrix[:3, :3]
    if (matrix.shape != (4, 4) or float(np.max(np.abs(rotation @ rotation.T - np.eye(3)))) > 1e-9
            or float(np.max(np.abs(matrix[3] - np.array([0.0, 0.0, 0.0, 1.0])))) > 1e-9):
        raise ValueError(f"CALIBRATION[{name!r}] is not a rigid transform")
    matrix.flags.writeable = False
    return matrix





def calibrated_forward_kinematics(readings):
    """The measured frame in the tracker frame as the calibrated robot predicts it, (B, 4, 4):
    ``measurement_frame @ forward_kinematics(readings, "calibrated") @ probe``."""
    return _MEASUREMENT_FRAME @ forward_kinematics(readings, "calibrated") @ _PROBE


def _base_targets(targets):
    """Tracker-frame targets as tool-frame targets (poses) or base points, and the placed point."""
    if targets.ndim == 2:
        return targets @ _MEASUREMENT_FRAME_INVERSE[:3, :3].T + _MEASUREMENT_FRAME_INVERSE[:3, 3], _PROBE[:3, 3]
    return _MEASUREMENT_FRAME_INVERSE @ targets @ _PROBE_INVERSE, np.zeros(3)


def calibrated_inverse_kinematics(poses, *, reference=None, tol=1e-12, return_ok=False):
    """Readings of the calibrated robot for measured-frame poses (B, 4, 4) or points (B, 3)
    in the tracker frame (inverse_kinematics with the identified deviations); NaN rows where
    a target is not reached."""
    base, tip = _base_targets(_targets(poses, "poses"))
    readings, ok = _solve(base, _CALIBRATED_OFFSETS, tip, np.ones(6), np.full(6, _check_tol(tol)), reference,
                          exact=True)
    return (readings, ok) if return_ok else readings


def _compensation_weights():
    noise = CALIBRATION["noise"]
    return np.array([1.0 / noise["position"] if noise["position"] > 0 else 1e5] * 3
                    + [1.0 / noise["orientation"] if noise["orientation"] > 0 else 5e5] * 3)


def _compensate_on_branch(base, tip, weights, reference):
    """compensate's exact solve: the calibrated robot from ``reference``, else from the nominal
    inverse kinematics' solution of each target (its branch); only where there is neither (no
    reference, and the nominal model does not reach the target) from home and the fixed starts."""
    tol_rows = weights * 1e-11
    if reference is not None:
        return _solve(base, _CALIBRATED_OFFSETS, tip, weights, tol_rows, reference, exact=True)
    nominal, found = _solve(base, np.zeros_like(_LINK_TABLE), tip, np.ones(6), np.full(6, 1e-12), None, exact=True)
    readings = np.full(nominal.shape, np.nan)
    ok = np.zeros(found.shape, dtype=bool)
    rows = np.flatnonzero(found)
    if rows.size:  # no other start: a target not reached from its nominal solution is not ok
        q, reached, _ = _levenberg_marquardt(nominal[rows], _CALIBRATED_OFFSETS, base[rows], tip, weights, tol_rows,
                                             _LM_STEPS)
        readings[rows[reached]], ok[rows[reached]] = _wrap(q[reached]), True
    rest = np.flatnonzero(~found)
    if rest.size:
        readings[rest], ok[rest] = _solve(base[rest], _CALIBRATED_OFFSETS, tip, weights, tol_rows, None, exact=True)
    return readings, ok


def compensate(target_poses, *, reference=None, return_ok=False):
    """The readings to command so that the real robot reaches ``target_poses``.

    Weighted least squares of the calibrated prediction against the targets
    (position and orientation rows weighted by the inverse of the calibration's
    stated noise), damped Newton within LIMITS from ``reference`` (then the
    fixed starts); without a reference, from the nominal inverse kinematics'
    solution of the same target (inverse_kinematics from home, then the fixed
    starts), and from nowhere else: the readings stay on the branch the
    nominal model chooses, within the calibration's deviations of its
    solution.  Only targets the nominal model does not reach are solved from
    home and the fixed starts.  A robot with at least as many joints as measured
    coordinates (6 for poses, 3 for points) must reach the target exactly
    (residual 1e-11 m and rad, else ``ok`` is False); one with fewer gets the
    best converged least-squares minimum.

    Parameters
    ----------
    target_poses : array_like, shape (B, 4, 4) or (B, 3)
        Wanted poses of the measured frame, or wanted points, in the tracker frame.
    reference : array_like, shape (n,) or (B, n), optional
        The first start (default HOME_READING).
    return_ok : bool
        Also return the (B,) mask of targets where the iteration converged.

    Returns
    -------
    readings : ndarray, shape (B, n)
        NaN rows where it did not converge.
    ok : ndarray of bool, shape (B,)
        Only with ``return_ok=True``.
    """
    base, tip = _base_targets(_targets(target_poses, "target_poses"))
    weights = _compensation_weights()
    readings, ok = _compensate_on_branch(base, tip, weights, reference)
    rows = 3 if base.ndim == 2 else 6
    if _N < rows and not ok.all():
        # fewer joints than measured coordinates: a generic target is not reached exactly; the
        # weighted least-squares minimum, the best of the converged starts
        missing = np.flatnonzero(~ok)
        best = np.full(missing.size, np.inf)
        starts = [HOME_READING if reference is None else None] + list(_starts(_LM_RESTARTS))
        for start in starts:
            if start is None:
                ref = np.asarray(reference, dtype=float)
                first = np.broadcast_to(ref, (base.shape[0], _N))[missing] if ref.ndim == 1 else _batch(ref, _N, "reference")[missing]
            else:
                first = np.repeat(start[None, :], missing.size, axis=0)
            q, _, converged = _levenberg_marquardt(first, _CALIBRATED_OFFSETS, base[missing], tip, weights,
                                                   weights * 1e-11, _LM_STEPS)
            r, _ = _residual(q, _CALIBRATED_OFFSETS, base[missing], tip, weights)
            cost = np.where(converged, np.sum(r * r, axis=1), np.inf)
            better = cost < best
            best[better] = cost[better]
            readings[missing[better]] = _wrap(q[better])
        ok[missing] = np.isfinite(best)
        readings[~ok] = np.nan
    return (readings, ok) if return_ok else readings
