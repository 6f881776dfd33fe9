"""The serial chain as the machine of a calibration: a serial robot (URDF or serial TOML).

The measurement model of one pose (readings ``r`` = the URDF joint values, measured
pose ``T_meas`` in the tracker frame)::

    T_pred(r) = M · T_tool(r; η) · P

* ``T_tool`` — the tool frame (tip link) in the base link by the MDH+β model of the
  robot with the deviations ``η`` (:func:`symcal.serial.model.forward_kinematics`);
* ``M`` — the measurement frame: the base link in tracker coordinates (identified);
* ``P`` — the probe (the measured point or frame) in tool coordinates (identified;
  nominal: the tool origin, or ``target``).

A serial robot has no closure, so every prediction is direct: :class:`_Problem` holds the residuals and
the analytic Jacobian (Eq. 2 error twists; exact SO(3) Jacobians of the frame, probe and residual,
:mod:`symcal.runtime.so3`) over the candidate columns (:func:`_candidates`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from symcal.calibration.fit import evaluation_limit
from symcal.calibration.measurements import Measurements
from symcal.calibration.model import measurement_model
from symcal.calibration.settings import FIT_TOL, ROBUST_SCALE
from symcal.errors import DataError
from symcal.model.parameters import all_parameters, Parameter
from symcal.numeric.instance import FLOAT, limb_frames
from symcal.rank.identification import error_twist
from symcal.runtime.so3 import right_jacobian

__all__ = ["LIMIT_MARGIN", "MAX_EVALUATIONS"]

#: A reading may exceed the URDF limits by this much (rad or m) before it is refused.
LIMIT_MARGIN = 1e-6
#: Evaluations of each least-squares stage, at least (more for many unknowns: calibration.evaluation_limit).
MAX_EVALUATIONS = 100


@dataclass
class _Model:
    """Frames and labels of a serial calibration problem."""

    robot: object
    li: object
    Xinv: np.ndarray
    position_only: bool

    def frames(self, reading, errors):
        return limb_frames(self.li, np.asarray(reading, float) + self.li.home, errors, FLOAT)

    @staticmethod
    def transform(T0, x):
        """``T0 · [exp(x_r^) | x_t]`` for x = (t, r) (6,) or (t,) (3,)."""
        from scipy.spatial.transform import Rotation

        T = np.eye(4)
        T[:3, 3] = x[:3]
        if len(x) > 3:
            T[:3, :3] = Rotation.from_rotvec(x[3:]).as_matrix()
        return T0 @ T


class _Problem:
    """Residuals and the analytic Jacobian over ``labels`` at a state (anchor errors, M0, P0): the chain predicts
    the probe poses and their Jacobian, the measurement model (:func:`~symcal.calibration.model.measurement_model`)
    makes the rows."""

    def __init__(self, model, readings, positions, rotations, errors0, M0, P0, labels, w):
        self.m, self.readings, self.positions, self.rotations = model, readings, positions, rotations
        self.errors0, self.M0, self.P0, self.labels, self.w = dict(errors0), M0, P0, list(labels), w
        self.machine = [k for k, lab in enumerate(labels) if isinstance(lab, Parameter)]
        self.fk = [k for k, lab in enumerate(labels) if isinstance(lab, tuple) and lab[0] == "frame"]
        self.pk = [k for k, lab in enumerate(labels) if isinstance(lab, tuple) and lab[0] == "probe"]
        self.measurement = measurement_model(positions, rotations, batched=False)

    def state(self, x):
        err = dict(self.errors0)
        for k in self.machine:
            name = self.labels[k].nominal_name
            err[name] = err.get(name, 0.0) + float(x[k])
        f = np.zeros(6)
        for k in self.fk:
            f[self.labels[k][1]] = x[k]
        p = np.zeros(6)
        for k in self.pk:
            p[self.labels[k][1]] = x[k]
        M = _Model.transform(self.M0, f)
        P = _Model.transform(self.P0, p if any(self.labels[k][1] >= 3 for k in self.pk) else p[:3])
        return err, M, P, f, p

    def predict(self, x, idx=None):
        err, M, P, _, _ = self.state(x)
        idx = range(len(self.readings)) if idx is None else idx
        return [M @ self.m.frames(self.readings[k], err)[-1] @ self.m.Xinv @ P for k in idx]

    def residual(self, x):
        T = self.predict(x)
        return (self.measurement.residuals(T, range(len(T))) * self.w).reshape(-1)

    def jacobian(self, x):
        err, M, P, f, p = self.state(x)
        RM = M[:3, :3]
        Jf = right_jacobian(f[3:])
        Jp = right_jacobian(p[3:])
        D, Ts = np.zeros((len(self.readings), 6, len(self.labels))), []
        for k in range(len(self.readings)):
            F = self.m.frames(self.readings[k], err)
            A = M @ F[-1] @ self.m.Xinv  # the tool frame in the tracker
            T = A @ P
            c = (F[-1] @ self.m.Xinv @ P)[:3, 3]  # the probe point, base coordinates
            J = D[k]  # the Jacobian of the predicted pose (p; ω), tracker coordinates
            Ts.append(T)
            for col in self.machine:
                tw = error_twist(F, self.labels[col], c)
                J[:3, col], J[3:, col] = RM @ tw[:3], RM @ tw[3:]
            pt = T[:3, 3]
            for col in self.fk:
                i = self.labels[col][1]
                if i < 3:
                    J[:3, col] = self.M0[:3, :3][:, i]
                else:
                    w = RM @ Jf[:, i - 3]
                    J[:3, col], J[3:, col] = np.cross(w, pt - M[:3, 3]), w
            for col in self.pk:
                i = self.labels[col][1]
                if i < 3:
                    J[:3, col] = A[:3, :3] @ self.P0[:3, :3][:, i]
                else:
                    J[3:, col] = T[:3, :3] @ Jp[:, i - 3]
        D = self.measurement.jacobians(Ts, range(len(Ts)), D)  # the measurement model's rows
        return (D * self.w[:, None]).reshape(-1, len(self.labels))

    def fit(self, x0=None, loss="linear", tol=FIT_TOL, max_nfev=None):
        """``least_squares`` from ``x0``; at most ``max_nfev`` evaluations (default :data:`MAX_EVALUATIONS`,
        more for many unknowns: :func:`~symcal.calibration.evaluation_limit`)."""
        from scipy.optimize import least_squares

        x0 = np.zeros(len(self.labels)) if x0 is None else np.asarray(x0, float)
        scale = np.array([1e-3 if isinstance(lab, Parameter) else 1e-2 for lab in self.labels])
        limit = max_nfev or max(MAX_EVALUATIONS, evaluation_limit(len(self.labels)))
        return least_squares(self.residual, x0, jac=self.jacobian, method="trf", x_scale=scale, loss=loss,
                             f_scale=ROBUST_SCALE, xtol=tol, ftol=tol, gtol=tol, max_nfev=limit)


def _sample_readings(robot, count, rng):
    """Readings uniform within the URDF limits (±π where none or wider; ±size/2 for P without limits)."""
    out = np.empty((count, robot.n))
    for j, (kind, lim) in enumerate(zip(robot.joints, robot.limits)):
        if kind == "R":
            lo, hi = (-math.pi, math.pi) if lim is None else (max(lim[0], -math.pi), min(lim[1], math.pi))
        else:
            lo, hi = (-0.5 * robot.size, 0.5 * robot.size) if lim is None else lim
        out[:, j] = rng.uniform(lo, hi, size=count)
    return out


def _check_limits(robot, data: Measurements):
    for j, lim in enumerate(robot.limits):
        if lim is None:
            continue
        col = data.readings[:, j]
        bad = np.flatnonzero((col < lim[0] - LIMIT_MARGIN) | (col > lim[1] + LIMIT_MARGIN))
        if bad.size:
            k = int(bad[0])
            row = data.rows[k] if data.rows else k + 1
            raise DataError(f"{data.source}, row {row}, column q{j + 1}: reading {col[k]:.6g} is outside the limits "
                            f"[{lim[0]:g}, {lim[1]:g}] of joint {robot.joint_names[j]!r} (columns in the chain's "
                            f"joint order {', '.join(robot.joint_names)}; radians and metres)")


def _candidates(robot, certified, position_only, complete=True):
    offsets = [p for p in certified if robot.limb.is_joint_variable(p)]
    # the certified set, then the other MDH+beta parameters: added only where a certified column is
    # dependent on this robot's numbers (a coincidence the detected conditions do not express)
    rest = [p for p in certified if p not in offsets]
    if complete:
        rest += [p for p in all_parameters(robot.n) if p not in set(certified)]
    fp = [("frame", i) for i in range(6)] + [("probe", i) for i in range(3 if position_only else 6)]
    # frame and probe first: the gauge freedoms (a rotation of the base about joint 1, the probe's azimuth
    # about the last axis) go to their exact parametrizations, so that the robot's deviations stay small
    return fp + offsets + rest
