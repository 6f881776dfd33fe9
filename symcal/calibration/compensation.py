"""Compensation: the readings to command so that the calibrated machine reaches target poses.
"""

from __future__ import annotations

import numpy as np

from symcal.calibration.closures import close_with_errors, measured_poses
from symcal.calibration.model import _pose_difference, _predicted, _rows, _weights, MachineState, pose_jacobian
from symcal.calibration.result import Calibration, load_calibration
from symcal.calibration.settings import (COMPENSATION_EVALUATIONS, COMPENSATION_RANGE, COMPENSATION_STATIONARY,
                                         COMPENSATION_TOL, FAILED_RESIDUAL)
from symcal.errors import SingularError, SpecError, SymcalError
from symcal.numeric.instance import Instance
from symcal.numeric.forward import parallel_fk


def _closed_from_home(inst: Instance, actuated, state: MachineState):
    """The configuration closed at ``actuated`` under ``state``'s errors, continued from home (never
    from an earlier closure, so a function of ``actuated`` alone): :func:`measured_poses`, else the
    nominal closure from home continued in the errors (:func:`close_with_errors`).

    Raises
    ------
    SingularError
        If neither closes.
    """
    c = measured_poses(inst, actuated[None, :], state)[1][0]
    if c is None:
        if not any(state.errors):
            raise SingularError("the closure from home failed")
        c = close_with_errors(inst, actuated, list(parallel_fk(inst, actuated).q), state.names())
    return c



def _solve_readings(inst: Instance, states, a_home, offsets, w, rows, p_t, R_t) -> tuple:
    """:func:`compensate`'s Gauss–Newton of one target ``(p_t, R_t)`` on the actuated values, from home in
    each state of ``states`` in turn (the nominal machine, then the calibrated one): ``(readings, closed
    configuration)`` at the last.

    Raises
    ------
    SymcalError
        If the solver leaves the workspace or the closure fails at the solution.
    """
    from scipy.optimize import least_squares

    a = a_home.copy()
    for st in states:
        cache = {}

        def cfg_at(x, st=st, cache=cache):
            key = x.tobytes()
            if key not in cache:
                if not np.all(np.isfinite(x)) or np.max(np.abs(x - a_home)) > COMPENSATION_RANGE:
                    raise SingularError("the solver left the workspace")
                c = _closed_from_home(inst, x, st)
                cache.clear()
                cache[key] = c
            return cache[key]

        def fun(x, st=st):
            try:
                c = cfg_at(x)
            except SymcalError:
                return np.full(rows.stop, FAILED_RESIDUAL)
            T_pred = _predicted(c, st)
            if not np.all(np.isfinite(T_pred)):
                return np.full(rows.stop, FAILED_RESIDUAL)
            return _pose_difference(T_pred, p_t, R_t)[rows] * w

        def jac(x, st=st):
            c = cfg_at(x)
            return pose_jacobian(inst, c, st, offsets)[rows] * w[:, None]

        res = least_squares(fun, a, jac=jac, method="trf", xtol=1e-14, ftol=1e-14, gtol=1e-14,
                            max_nfev=COMPENSATION_EVALUATIONS)
        a = res.x
    return a, cfg_at(a)


def compensate(instance: Instance, calibration, target_poses, weights=None, return_info: bool = False):
    """Readings to command so that the calibrated machine reaches target poses.

    Parameters
    ----------
    instance : Instance
        The nominal instance the calibration was made on.
    calibration : Calibration or dict
        A :class:`Calibration` or the ``calibration.json`` dict.
    target_poses : array_like, shape (N, 4, 4) or (N, 3)
        Probe poses (or points, position only) in the measurement frame.
    weights : array_like, shape (6,), optional
        Row weights of a pose difference; default ``1/σ`` of the calibration's noise.

    Returns
    -------
    readings : ndarray, shape (N, f)
        NaN rows where ``ok`` is False.
    info : dict (with ``return_info``)
        ``residual`` (N, 6) predicted − target in the calibrated model (NaN rows where
        ``ok`` is False), ``ok`` (N,), ``exact`` (bool: at least as many actuated
        joints as target coordinates, see Notes).

    Notes
    -----
    Per target, on its own: Gauss–Newton (``scipy.optimize.least_squares``, at most
    :data:`COMPENSATION_EVALUATIONS` evaluations per stage) on the actuated joint
    values within :data:`COMPENSATION_RANGE` of home, first in the nominal model
    (frame and probe from the calibration), then in the calibrated model from
    there; forward kinematics by :func:`measured_poses` (the closure continued
    from home, never from a previous evaluation, so the function minimized is the
    machine's), the Jacobian from the encoder-offset columns of Eq. (8).

    ``ok`` is decided on the closure from home at the returned readings.  With at
    least as many actuated joints as target coordinates (*exact*: a point on a
    machine with three or more, a pose with six) the target must be reached to
    :data:`COMPENSATION_TOL` (m, and rad for poses).  With fewer, a full-pose target
    is met in the weighted least-squares sense: it must be reached so, or the readings
    must be a stationary point (every column ``J_j`` of the weighted Jacobian has
    ``|J_jᵀ r| ≤`` :data:`COMPENSATION_STATIONARY` ``|J_j| |r|``), and ``residual``
    is the remaining difference.
    """
    inst = instance
    state = load_calibration(calibration, inst)
    noise = calibration.noise if isinstance(calibration, Calibration) else calibration["noise"]
    T = np.asarray(target_poses, dtype=float)
    position = T.ndim == 2
    if (position and T.shape[1:] != (3,)) or (not position and T.shape[1:] != (4, 4)):
        raise SpecError(f"target_poses must have shape (N, 4, 4) or (N, 3), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise SpecError("target_poses must be finite")
    po = bool(position)
    w = _weights(noise["position"], noise["orientation"], po) if weights is None else np.asarray(weights, float)[_rows(po)]
    offsets = [(i, li.limb.joint_variable(j)) for i, li in enumerate(inst.limbs) for j in li.measured]
    nominal = MachineState([{} for _ in inst.limbs], state.frame, state.probe)
    a_home = inst.measured_values(inst.home)
    out = np.full((len(T), inst.n_measured), np.nan)
    resid = np.full((len(T), 6), np.nan)
    ok = np.zeros(len(T), dtype=bool)
    rows = _rows(po)
    exact = inst.n_measured >= rows.stop
    for k in range(len(T)):
        p_t = T[k] if position else T[k][:3, 3]
        R_t = None if position else T[k][:3, :3]
        try:
            a, c = _solve_readings(inst, (nominal, state), a_home, offsets, w, rows, p_t, R_t)
        except SymcalError:
            continue
        d = _pose_difference(_predicted(c, state), p_t, R_t)
        ok[k] = np.linalg.norm(d[:3]) <= COMPENSATION_TOL and np.linalg.norm(d[3:]) <= COMPENSATION_TOL
        if not (exact or ok[k]):  # reached is the optimum (the gradient test is rounding there)
            J, r = pose_jacobian(inst, c, state, offsets)[rows] * w[:, None], d[rows] * w
            ok[k] = bool(np.all(np.abs(J.T @ r) <= COMPENSATION_STATIONARY * np.linalg.norm(J, axis=0)
                                * np.linalg.norm(r)))
        if ok[k]:
            resid[k] = d
            out[k] = a - a_home + inst.home_readings
    if return_info:
        return out, {"residual": resid, "ok": ok, "exact": exact}
    return out


__all__ = ["compensate"]
