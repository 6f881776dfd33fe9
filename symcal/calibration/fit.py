"""The least-squares problem of a mechanism's calibration: residuals and Jacobian over the poses with
warm-started closures (:class:`_Problem`), one stage of ``scipy.optimize.least_squares`` (:func:`_fit`)
and its evaluation limit.
"""

from __future__ import annotations

import numpy as np

from symcal.calibration.model import _apply, _predicted, _rows, measurement_model, pose_jacobians
from symcal.calibration.settings import (CLOSURE_TOL, EVALUATIONS_PER_PARAMETER, FAILED_RESIDUAL, FIT_TOL,
                                         MAX_EVALUATIONS, PARAMETER_SCALE, ROBUST_SCALE)
from symcal.errors import DataError, SingularError
from symcal.numeric.forward import parallel_fk_many


class _Problem:
    """Residuals and Jacobian of a fit of ``labels`` from ``anchor`` over poses, with
    warm-started closures (the last accepted configuration of every pose).

    The machine (a parallel mechanism: its closures and :func:`~symcal.calibration.model.pose_jacobians`)
    predicts the probe poses; the measurement model (:func:`~symcal.calibration.model.measurement_model`
    of ``positions`` and ``rotations``) makes the residual rows and their Jacobian."""

    def __init__(self, inst, measured, positions, rotations, anchor, labels, w, position_only):
        self.inst, self.measured, self.positions, self.rotations = inst, measured, positions, rotations
        self.anchor, self.labels, self.w, self.rows = anchor, list(labels), w, _rows(position_only)
        self.measurement = measurement_model(positions, rotations)
        self.starts = [None] * len(measured)
        self.cache_x, self.cache_cfg = None, None
        self.evaluations = 0

    def configs(self, x):
        if self.cache_x is not None and np.array_equal(x, self.cache_x):
            return self.cache_cfg
        state = _apply(self.anchor, self.labels, x)
        xm = np.array([v for lab, v in zip(self.labels, x) if lab[0] not in ("frame", "probe")])
        if self.cache_x is not None and np.array_equal(xm, self.cache_xm):
            out = self.cache_cfg  # the machine did not change: the closures stand
        else:
            out = parallel_fk_many(self.inst, self.measured, starts=self.starts, errors=state.names(),
                                   tol=CLOSURE_TOL)
            self.evaluations += 1
        self.cache_x, self.cache_xm, self.cache_cfg, self.cache_state = np.array(x, copy=True), xm, out, state
        return out

    def residuals(self, x) -> np.ndarray:
        cfgs = self.configs(x)
        state = self.cache_state
        n = self.rows.stop
        r = np.empty(len(cfgs) * n)
        good, T = [], []
        for k, cfg in enumerate(cfgs):
            if cfg is None:
                r[k * n: (k + 1) * n] = FAILED_RESIDUAL
                continue
            T_pred = _predicted(cfg, state)
            if not np.all(np.isfinite(T_pred)):
                r[k * n: (k + 1) * n] = FAILED_RESIDUAL
                continue
            good.append(k)
            T.append(T_pred)
        for k, d in zip(good, self.measurement.residuals(T, good)):
            r[k * n: (k + 1) * n] = d * self.w
        return r

    def jacobian(self, x) -> np.ndarray:
        cfgs = self.configs(x)
        state = self.cache_state
        n = self.rows.stop
        J = np.zeros((len(cfgs) * n, len(self.labels)))
        fi, pi = np.zeros(6), np.zeros(6)
        for lab, v in zip(self.labels, x):
            if lab[0] == "frame":
                fi[lab[1]] += v
            elif lab[0] == "probe":
                pi[lab[1]] += v
        ok = [k for k, cfg in enumerate(cfgs) if cfg is not None]
        for k in ok:
            self.starts[k] = list(cfgs[k].q)  # warm start from the last point the Jacobian was taken at
        D = pose_jacobians(self.inst, [cfgs[k] for k in ok], state, self.labels, fi, pi)  # all poses at once
        if ok:  # the measurement model's rows (a pose: d log(R_pred R_measᵀ) = J_l⁻¹(residual) dω)
            D = self.measurement.jacobians([_predicted(cfgs[k], state) for k in ok], ok, D)
        J3 = J.reshape(len(cfgs), n, len(self.labels))
        J3[ok] = D[:, self.rows] * self.w[:, None]
        return J


def evaluation_limit(n_parameters: int) -> int:
    """The evaluation limit of a least-squares stage on ``n_parameters`` unknowns:
    :data:`EVALUATIONS_PER_PARAMETER` per unknown, at least :data:`MAX_EVALUATIONS` (a fixed 60 stopped the
    fine stage of the 6-UPS example before it converged).  A converging stage takes a handful."""
    return max(MAX_EVALUATIONS, EVALUATIONS_PER_PARAMETER * int(n_parameters))


def _fit(inst, measured, positions, rotations, anchor, labels, w, position_only, loss="linear", starts=None,
         max_nfev=None, tol=None, rows=None, name="fit"):
    """``least_squares`` of increments on ``labels`` from ``anchor``; returns (state, result, problem).
    ``rows``: the data-file row of every pose, ``name``: the stage, for the messages."""
    from scipy.optimize import least_squares

    prob = _Problem(inst, measured, positions, rotations, anchor, labels, w, position_only)
    if starts is not None:
        prob.starts = list(starts)
    x0 = np.zeros(len(labels))
    r0 = prob.residuals(x0)
    rows = list(rows) if rows is not None else list(range(1, len(measured) + 1))

    def where(poses):
        shown = ", ".join(str(rows[k]) for k in poses[:8])
        return f"row{'s' if len(poses) > 1 else ''} {shown}{', …' if len(poses) > 8 else ''}"

    bad = [k for k, c in enumerate(prob.cache_cfg) if c is None]
    if bad:
        raise SingularError(
            f"{len(bad)} poses do not close under the start model of the {name} stage ({where(bad)})"
            + ("" if name == "registration" else
               ": the previous stage moved the machine far from its nominal geometry, which gross errors in "
               "the data do (a measured point metres off); check the data"))
    if not np.all(np.isfinite(r0)):
        per = r0.size // len(measured)
        inf = [k for k in range(len(measured)) if not np.all(np.isfinite(r0[k * per:(k + 1) * per]))]
        big = int(np.argmax(np.max(np.abs(positions), axis=1)))
        raise DataError(f"the residuals of {len(inf)} poses overflow ({where(inf)}): a measured value is absurd "
                        f"(row {rows[big]}: |x, y, z| up to {float(np.max(np.abs(positions[big]))):.3g} m)")
    method = "lm" if loss == "linear" else "trf"
    scale = np.array([PARAMETER_SCALE[lab[0] if lab[0] in ("frame", "probe") else "machine"] for lab in labels])
    res = least_squares(prob.residuals, x0, jac=prob.jacobian, x_scale=scale, loss=loss,
                        f_scale=1.0 if loss == "linear" else ROBUST_SCALE, method=method, xtol=tol or FIT_TOL,
                        ftol=tol or FIT_TOL, gtol=tol or FIT_TOL, max_nfev=max_nfev or evaluation_limit(len(labels)))
    state = _apply(anchor, labels, res.x)
    prob.jacobian(res.x)  # refresh warm starts at the solution
    res.initial_cost = float(0.5 * r0 @ r0)
    return state, res, prob


def stage_record(name: str, iteration: int, n_parameters: int, res, weighted: bool = True) -> dict:
    """calibration.json's ``convergence`` entry of a least-squares stage ``res`` (with its ``initial_cost``):
    the weighted rms of the residuals before and after (a robust loss's cost is not their sum of squares);
    ``weighted``: also as ``rms_weighted`` (a mechanism's entries have it, a serial robot's do not)."""
    after = float(np.sqrt(float(np.dot(res.fun, res.fun)) / res.fun.size))
    return {"step": name, "iteration": iteration, **({"rms_weighted": after} if weighted else {}),
            "parameters": n_parameters, "evaluations": int(res.nfev),
            "rms_weighted_before": float(np.sqrt(2 * res.initial_cost / res.fun.size)),
            "rms_weighted_after": after, "status": int(res.status)}


__all__ = ["stage_record", "evaluation_limit"]
