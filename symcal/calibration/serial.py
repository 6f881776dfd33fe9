"""Kinematic calibration of a serial robot (URDF or serial TOML) from tracker measurements.

The measurement model of one pose (readings ``r`` = the URDF joint values, measured
pose ``T_meas`` in the tracker frame)::

    T_pred(r) = M · T_tool(r; η) · P

* ``T_tool`` — the tool frame (tip link) in the base link by the MDH+β model of the
  robot with the deviations ``η`` (:func:`symcal.serial.model.forward_kinematics`);
* ``M`` — the measurement frame: the base link in tracker coordinates (identified);
* ``P`` — the probe (the measured point or frame) in tool coordinates (identified;
  nominal: the tool origin, or ``target``).

A serial robot has no closure, so every step is direct.  Identification
(:func:`calibrate_serial`), as for parallel machines (:mod:`symcal.calibration.core`):

1. a fixed permutation holds out the validation poses;
2. registration: Kabsch fit of the nominal probe points to the measured points
   (:func:`symcal.calibration.core.register`), the probe orientation as the mean rotation,
   then least squares on frame and probe only (the "before" model);
3. coarse step: encoder offsets + frame + probe;
4. the combined minimal set at the coarse estimate: candidate columns encoder
   offsets, frame (6), probe (6; position only 3), then the other parameters of the
   certified set (:func:`symcal.derive.error_model.serial_check`), stacked over the fit
   poses (topped up to :data:`symcal.calibration.core.SELECTION_CONFIGS` random
   configurations), column-scaled, kept greedily while they add rank
   (:func:`symcal.rank.identification.minimal_selection`); the gauge between the base
   errors and the frame, and the tool errors and the probe, is removed by the selection;
5. fine step on that set: ``scipy.optimize.least_squares`` with the analytic Jacobian
   (Eq. 2 error twists; exact SO(3) Jacobians of the frame, probe and residual);
6. standard deviations ``(JᵀJ)⁻¹ s²``, held-out rms before/after.

The data file is that of :mod:`symcal.calibration.measurements`, with ``q1 … qn`` the joint
readings in the chain's joint order; readings outside the URDF's joint limits are
refused (a sign of swapped columns or wrong units).

Units: metres and radians.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from symcal.calibration.core import (CALIBRATION_FORMAT, FIT_TOL, FRAME_DISTANCE, FRAME_NAMES, LOSSES, MAX_VALIDATION_FRACTION,
                          PROBE_NAMES, PROBE_OFFSET, REGROUPING_NOTE, SELECTION_CONFIGS, SELECTION_RTOL,
                          VALIDATION_SEED, VALIDATION_SPLIT, ROBUST_SCALE, check_error_scale, check_noise,
                          draw_true_errors, errors_by_limb, evaluation_limit, fit_warnings, greedy_selection, register)
from symcal.errors import DataError, SpecError
from symcal.numeric.instance import FLOAT, inverse_transform, limb_frames, rotation_from_vector
from symcal.rank.identification import error_twist
from symcal.rank.selection import minimal_selection
from symcal.calibration.measurements import Measurements, quaternions_from_rotations
from symcal.model.parameters import Parameter, all_parameters

__all__ = ["SerialCalibration", "calibrate_serial", "format_serial_calibration", "robot_fingerprint",
           "serial_errors_from_json", "simulate_serial", "LIMIT_MARGIN"]

#: A reading may exceed the URDF limits by this much (rad or m) before it is refused.
LIMIT_MARGIN = 1e-6
#: Evaluations of each least-squares stage, at least (more for many unknowns: calibration.evaluation_limit).
MAX_EVALUATIONS = 100


def robot_fingerprint(path, robot) -> str:
    """``sha256:…`` of the robot file's bytes and the chain (base, tip): another file or
    another chain of the same file is another robot."""
    h = hashlib.sha256()
    if isinstance(path, (str, os.PathLike)) and os.path.isfile(path):
        with open(path, "rb") as fh:
            h.update(fh.read())
    else:
        h.update(f"robot:{robot.name}".encode())
    h.update(f"\0base={robot.base}\0tip={robot.tip}\0joints={robot.joints}".encode())
    return "sha256:" + h.hexdigest()


# --------------------------------------------------------------------------------------
# the model
# --------------------------------------------------------------------------------------

def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rotvec(R):
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def _right_jacobian(phi):
    """``J_r(φ)`` of SO(3): ``exp((φ + δ)^) ≈ exp(φ^) exp((J_r δ)^)``."""
    t = float(np.linalg.norm(phi))
    K = _skew(phi)
    if t < 1e-8:
        return np.eye(3) - 0.5 * K
    return np.eye(3) - (1 - math.cos(t)) / t ** 2 * K + (t - math.sin(t)) / t ** 3 * (K @ K)


def _left_jacobian_inverse(phi):
    t = float(np.linalg.norm(phi))
    K = _skew(phi)
    if t < 1e-8:
        return np.eye(3) - 0.5 * K + K @ K / 12.0
    s = math.sin(t)
    c = 0.0 if abs(s) < 1e-12 else (1 + math.cos(t)) / (2 * t * s)
    return np.eye(3) - 0.5 * K + (1 / t ** 2 - c) * (K @ K)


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
    """Residuals and the analytic Jacobian over ``labels`` at a state (anchor errors, M0, P0)."""

    def __init__(self, model, readings, positions, rotations, errors0, M0, P0, labels, w):
        self.m, self.readings, self.positions, self.rotations = model, readings, positions, rotations
        self.errors0, self.M0, self.P0, self.labels, self.w = dict(errors0), M0, P0, list(labels), w
        self.machine = [k for k, lab in enumerate(labels) if isinstance(lab, Parameter)]
        self.fk = [k for k, lab in enumerate(labels) if isinstance(lab, tuple) and lab[0] == "frame"]
        self.pk = [k for k, lab in enumerate(labels) if isinstance(lab, tuple) and lab[0] == "probe"]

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
        rows = []
        for k, T in enumerate(self.predict(x)):
            r = T[:3, 3] - self.positions[k]
            if self.rotations is not None:
                r = np.r_[r, _rotvec(T[:3, :3] @ self.rotations[k].T)]
            rows.append(r * self.w)
        return np.concatenate(rows)

    def jacobian(self, x):
        err, M, P, f, p = self.state(x)
        RM = M[:3, :3]
        Jf = _right_jacobian(f[3:])
        Jp = _right_jacobian(p[3:])
        blocks = []
        for k in range(len(self.readings)):
            F = self.m.frames(self.readings[k], err)
            A = M @ F[-1] @ self.m.Xinv  # the tool frame in the tracker
            T = A @ P
            c = (F[-1] @ self.m.Xinv @ P)[:3, 3]  # the probe point, base coordinates
            J = np.zeros((6, len(self.labels)))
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
            if self.rotations is not None:
                J[3:] = _left_jacobian_inverse(_rotvec(T[:3, :3] @ self.rotations[k].T)) @ J[3:]
                blocks.append(J * self.w[:, None])
            else:
                blocks.append(J[:3] * self.w[:, None])
        return np.vstack(blocks)

    def fit(self, x0=None, loss="linear", tol=FIT_TOL, max_nfev=None):
        """``least_squares`` from ``x0``; at most ``max_nfev`` evaluations (default :data:`MAX_EVALUATIONS`,
        more for many unknowns: :func:`~symcal.calibration.core.evaluation_limit`)."""
        from scipy.optimize import least_squares

        x0 = np.zeros(len(self.labels)) if x0 is None else np.asarray(x0, float)
        scale = np.array([1e-3 if isinstance(lab, Parameter) else 1e-2 for lab in self.labels])
        limit = max_nfev or max(MAX_EVALUATIONS, evaluation_limit(len(self.labels)))
        return least_squares(self.residual, x0, jac=self.jacobian, method="trf", x_scale=scale, loss=loss,
                             f_scale=ROBUST_SCALE, xtol=tol, ftol=tol, gtol=tol, max_nfev=limit)


def _label_name(lab) -> str:
    if isinstance(lab, Parameter):
        return lab.name
    return (FRAME_NAMES if lab[0] == "frame" else PROBE_NAMES)[lab[1]]


def _weights(sp_, so_, position_only):
    w = np.array([1 / sp_] * 3 + ([] if position_only else [1 / so_] * 3))
    return w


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


# --------------------------------------------------------------------------------------
# simulation
# --------------------------------------------------------------------------------------

def simulate_serial(robot, n_poses: int = 60, seed: int = 0, noise_position: float = 1e-5,
                    noise_orientation: float = 2e-6, position_only: bool = False, pose_selection: str = "greedy",
                    progress=None, error_scale: float = 1.0):
    """A rehearsal data set of a serial robot: a true robot measured by a tracker.

    The true robot is the robot's MDH+β instance with complete deviations
    (:func:`symcal.calibration.core.draw_true_errors`), a random measurement frame
    (:data:`~symcal.calibration.core.FRAME_DISTANCE` metres away, any rotation) and a probe
    :data:`~symcal.calibration.core.PROBE_OFFSET` from the tool origin (random rotation;
    identity for position only).  Readings: ``3 n_poses + 10`` candidates uniform within
    the joint limits, ``n_poses`` chosen greedily (D-optimal on the certified set plus
    frame and probe) or at random; measurements are the true poses plus Gaussian noise.

    Returns
    -------
    data : Measurements
    truth : dict
        ``kind``, ``spec``, ``seed``, ``errors`` (``{"L1": {"dtheta1": …}}``),
        ``measurement_frame`` and ``probe`` (4×4), ``noise``, ``position_only``.
    """
    from symcal.serial.urdf import SerialRobot

    say = progress or (lambda msg: None)
    if not isinstance(robot, SerialRobot):
        raise SpecError(f"simulate_serial needs a SerialRobot, got {type(robot).__name__}")
    if pose_selection not in ("greedy", "random"):
        raise SpecError(f"unknown pose_selection {pose_selection!r}; use 'greedy' or 'random'")
    if isinstance(n_poses, bool) or not isinstance(n_poses, int) or not 1 <= n_poses <= 1000:
        raise SpecError(f"n_poses must be an integer 1..1000, got {n_poses!r}")
    sp_ = check_noise("noise_position", noise_position, positive=True)
    so_ = check_noise("noise_orientation", noise_orientation, positive=True)
    inst = robot.instance()
    model = _Model(robot, inst.limbs[0], inverse_transform(robot.tool_offset), position_only)
    rng = np.random.default_rng([seed, 13])
    true_err = draw_true_errors(inst, rng, check_error_scale(error_scale))[0]
    from scipy.spatial.transform import Rotation

    d = rng.normal(size=3)
    frame = np.eye(4)
    frame[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    frame[:3, 3] = d / np.linalg.norm(d) * rng.uniform(*FRAME_DISTANCE)
    off = rng.normal(size=3)
    probe = np.eye(4)
    if not position_only:
        probe[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    probe[:3, 3] = off / np.linalg.norm(off) * rng.uniform(*PROBE_OFFSET)
    pool = _sample_readings(robot, 3 * n_poses + 10, rng)
    say(f"pose selection from {len(pool)} candidates ({pose_selection})")
    w = _weights(sp_, so_, position_only)
    if pose_selection == "greedy":
        from symcal.serial.model import certified_parameters

        labels = _candidates(robot, certified_parameters(robot), position_only, complete=False)
        nominal_probe = np.eye(4)
        nominal_probe[:3, 3] = probe[:3, 3]
        prob = _Problem(model, pool, np.zeros((len(pool), 3)), None if position_only else np.repeat(
            np.eye(3)[None], len(pool), axis=0), {}, frame, nominal_probe, labels, w)
        J = prob.jacobian(np.zeros(len(labels)))
        rows = 3 if position_only else 6
        scale = np.linalg.norm(J, axis=0)
        scale[scale == 0] = 1.0
        blocks = [J[k * rows:(k + 1) * rows] / scale for k in range(len(pool))]
        chosen = greedy_selection(blocks, n_poses)
    else:
        chosen = [int(k) for k in rng.choice(len(pool), size=n_poses, replace=False)]
    readings = pool[chosen]
    true_T = [frame @ model.frames(r, true_err)[-1] @ model.Xinv @ probe for r in readings]
    positions = np.array([T[:3, 3] + rng.normal(scale=sp_, size=3) for T in true_T])
    quats = None
    if not position_only:
        quats = quaternions_from_rotations(
            np.array([rotation_from_vector(rng.normal(scale=so_, size=3)) @ T[:3, :3] for T in true_T]))
    data = Measurements(readings, positions, quats, "<simulated>", tuple(range(1, n_poses + 1)))
    truth = {
        "kind": "serial",
        "spec": robot.name,
        "chain": _chain(robot),
        "seed": seed,
        "errors": errors_by_limb([true_err]),
        "measurement_frame": frame.tolist(),
        "probe": probe.tolist(),
        "noise": {"position": sp_, "orientation": so_},
        "position_only": bool(position_only),
        "pose_selection": pose_selection,
        "error_scale": float(error_scale),
    }
    return data, truth


def serial_errors_from_json(errors: dict, robot) -> dict:
    """Deviations by nominal name from ``{"L1": {"dtheta1": v, …}}``."""
    if not isinstance(errors, dict) or set(errors) - {"L1"}:
        raise SpecError('errors: expected {"L1": {"dtheta1": value, ...}} (one chain)')
    allowed = {p.name for p in all_parameters(robot.n)}
    out = {}
    for name, v in errors.get("L1", {}).items():
        if name not in allowed:
            raise SpecError(f"errors.L1.{name}: unknown parameter of a {robot.n}-joint chain")
        out[Parameter.parse(name).nominal_name] = float(v)
    return out


def _chain(robot) -> dict:
    return {"joints": robot.joints, "joint_names": list(robot.joint_names), "base": robot.base, "tip": robot.tip,
            "source": robot.source}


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


# --------------------------------------------------------------------------------------
# calibration from data
# --------------------------------------------------------------------------------------

@dataclass
class SerialCalibration:
    """Outcome of :func:`calibrate_serial`; :meth:`to_json` is ``calibration.json``."""

    robot: object
    spec_hash: str
    source: str
    position_only: bool
    noise: dict
    parameters: list
    errors: dict  # by nominal name
    frame: np.ndarray
    frame_std: list
    probe: np.ndarray
    probe_std: list
    metrics: dict
    regrouping: dict
    dropped: list
    poses: dict
    singular_values: list
    residuals: dict = field(repr=False, default_factory=dict)
    convergence: list = field(default_factory=list)
    seconds: float = 0.0
    settings: dict = field(default_factory=dict)

    @property
    def spec(self) -> str:
        """The robot's name (as :attr:`symcal.calibration.core.Calibration.spec`)."""
        return self.robot.name

    def to_json(self) -> dict:
        from symcal.version import symcal_version

        return {
            "format": CALIBRATION_FORMAT,
            "kind": "serial",
            "symcal_version": symcal_version(),
            "spec": {"name": self.robot.name, "hash": self.spec_hash},
            "chain": _chain(self.robot),
            "data": {"source": self.source, **self.poses},
            "units": {"length": "m", "angle": "rad"},
            "position_only": self.position_only,
            "noise": self.noise,
            "parameters": self.parameters,
            "errors": errors_by_limb([self.errors]),
            "measurement_frame": {"matrix": self.frame.tolist(), "std": self.frame_std,
                                  "meaning": "pose of the base link in tracker coordinates (4x4, p_tracker = T p_base)"},
            "probe": {"matrix": self.probe.tolist(), "position": self.probe[:3, 3].tolist(), "std": self.probe_std,
                      "meaning": "pose of the probe in tool (tip link) coordinates (4x4); position_only: the rotation "
                                 "is not identified"},
            "metrics": self.metrics,
            "regrouping_note": REGROUPING_NOTE,
            "regrouping": self.regrouping,
            "dropped": self.dropped,
            "singular_values": self.singular_values,
            "convergence": self.convergence,
            "settings": self.settings,
        }


def _rms(d):
    d = np.asarray(d)
    return None if d.size == 0 else float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))


def calibrate_serial(robot, data: Measurements, noise_position: float = 1e-5, noise_orientation: float = 2e-6,
                     validation_fraction: float = 0.2, loss: str = "linear", seed: int = 0, spec_hash: str | None = None,
                     target=None, progress=None, reject_outliers: bool = False) -> SerialCalibration:
    """Identify the robot, the measurement frame and the probe from measured poses.

    Parameters
    ----------
    robot : SerialRobot
    data : Measurements
        ``q1 … qn`` the joint readings (chain order), positions, optional quaternions.
    noise_position, noise_orientation : float
        Stated per-axis standard deviations (m, rad): the weights.
    validation_fraction : float
        Share of the poses held out (0 ≤ F ≤ 0.5), a fixed permutation.
    loss : {"linear", "soft_l1", "huber", "cauchy"}
    seed : int
        The configurations that top up the model selection.
    spec_hash : str, optional
        Recorded (:func:`robot_fingerprint`).
    target : array_like (3,), optional
        The nominal probe point in tool coordinates (default the tool origin).
    progress : callable, optional
        Called with a line of text at each stage.
    reject_outliers : bool
        Exclude the flagged outlier poses (the studentized χ² per pose of
        :func:`symcal.calibration.core.studentized_outliers`, as for a mechanism) and fit again.

    Raises
    ------
    DataError
        Wrong reading count, readings beyond the limits, too few poses for the minimal
        set, poses that do not determine it, collinear points.
    """
    from scipy.spatial.transform import Rotation

    from symcal.serial.model import certified_parameters
    from symcal.serial.urdf import SerialRobot

    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    if not isinstance(robot, SerialRobot):
        raise SpecError(f"calibrate_serial needs a SerialRobot, got {type(robot).__name__}")
    if not isinstance(data, Measurements):
        raise SpecError(f"data must be Measurements, got {type(data).__name__}")
    if loss not in LOSSES:
        raise SpecError(f"unknown loss {loss!r}; use one of {', '.join(LOSSES)}")
    if not isinstance(reject_outliers, bool):
        raise SpecError(f"reject_outliers must be True or False, got {reject_outliers!r}")
    if target is not None:
        try:
            target = np.asarray(target, dtype=float)
        except (TypeError, ValueError):
            raise SpecError(f"target must be 3 finite numbers (the probe point in tool coordinates), got {target!r}") from None
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise SpecError(f"target must be 3 finite numbers (the probe point in tool coordinates), got {target.tolist()!r}")
    sp_ = check_noise("noise_position", noise_position, positive=True)
    so_ = check_noise("noise_orientation", noise_orientation, positive=True)
    if isinstance(validation_fraction, bool) or not isinstance(validation_fraction, (int, float)) or not (
            0 <= validation_fraction <= MAX_VALIDATION_FRACTION):
        raise SpecError(f"validation_fraction must be in [0, {MAX_VALIDATION_FRACTION}], got {validation_fraction!r}")
    src = data.source
    if data.readings.shape[1] != robot.n:
        raise DataError(f"{src}: {data.readings.shape[1]} readings per pose, {robot.name} has {robot.n} joints")
    _check_limits(robot, data)
    position_only = data.position_only
    rows_per = 3 if position_only else 6
    w = _weights(sp_, so_, position_only)
    inst = robot.instance()
    model = _Model(robot, inst.limbs[0], inverse_transform(robot.tool_offset), position_only)
    rotations = None if position_only else data.rotations()
    N = data.n_poses
    row_of = list(data.rows) if data.rows else list(range(1, N + 1))
    perm = list(np.random.default_rng(VALIDATION_SEED).permutation(N))
    n_val = int(round(validation_fraction * N))
    if validation_fraction > 0 and n_val == 0 and N > 1:
        n_val = 1
    held = sorted(perm[:n_val])
    fit = sorted(perm[n_val:])
    certified = certified_parameters(robot)
    labels_all = _candidates(robot, certified, position_only)
    need = math.ceil(len(certified) / rows_per) + 2
    if len(fit) < need:
        raise DataError(f"{src}: {len(fit)} usable poses (plus {n_val} held out) for about {len(certified)} parameters "
                        f"({rows_per} rows per pose): at least {need} poses are needed for the fit")

    # -- registration
    def registered(fit):
        """The measurement frame and probe of the nominal robot registered on the poses ``fit`` (Kabsch)."""
        say("registration (Kabsch)")
        P0 = np.eye(4)
        if target is not None:
            P0[:3, 3] = np.asarray(target, float)
        tool0 = [model.frames(data.readings[k], {})[-1] @ model.Xinv for k in fit]
        pts = np.array([T[:3, :3] @ P0[:3, 3] + T[:3, 3] for T in tool0])
        try:
            M0 = register(pts, data.positions[fit])
        except DataError as exc:
            raise DataError(f"{src}: {exc}") from None
        if not position_only:
            Rp = [(M0[:3, :3] @ T[:3, :3]).T @ rotations[k] for T, k in zip(tool0, fit)]
            P0[:3, :3] = Rotation.from_matrix(np.array(Rp)).mean().as_matrix()
        return M0, P0

    M0, P0 = registered(fit)

    conv, unconverged = [], []

    def problem(idx, errors0, M, P, labels):
        return _Problem(model, data.readings[idx], data.positions[idx], None if rotations is None else rotations[idx],
                        errors0, M, P, labels, w)

    def stage(name, idx, errors0, M, P, labels, robust=True, start=False, **kw):
        """One least-squares stage, as for a mechanism: ``robust`` with the calibration's loss (else linear),
        ``start``: its result only starts the next stage (stopped early by design)."""
        say(f"{name}: least squares on {len(labels)} parameters, {len(idx)} poses")
        pr = problem(idx, errors0, M, P, labels)
        r0 = pr.residual(np.zeros(len(labels)))
        res = pr.fit(loss=loss if robust else "linear", **kw)
        res.initial_cost = 0.5 * float(r0 @ r0)
        conv.append({"step": name, "iteration": len(conv) + 1, "parameters": len(labels), "evaluations": int(res.nfev),
                     "rms_weighted_before": float(np.sqrt(2 * res.initial_cost / res.fun.size)),
                     "rms_weighted_after": float(np.sqrt(float(np.dot(res.fun, res.fun)) / res.fun.size)),
                     "status": int(res.status)})
        if res.status == 0 and not start:
            unconverged.append({"step": name, "evaluations": int(res.nfev)})
        err, M2, P2, _, _ = pr.state(res.x)
        return err, M2, P2, res, pr

    def fine_stage(tag, idx, errors0, M, P):
        """The fine fit: linear, then (a robust loss) continued with the loss from the least-squares fit (far
        from the solution every residual is many times the noise and a robust loss takes them all for outliers)."""
        out = stage("fine" + tag, idx, errors0, M, P, labels, robust=False, start=loss != "linear")
        if loss != "linear":
            out = stage(f"fine ({loss})" + tag, idx, *out[:3], labels)
        return out

    fp = [lab for lab in labels_all if isinstance(lab, tuple)]
    offsets = [lab for lab in labels_all if isinstance(lab, Parameter) and robot.limb.is_joint_variable(lab)]
    _, Mr, Pr, _, _ = stage("registration", fit, {}, M0, P0, fp, robust=False)
    extra = max(0, SELECTION_CONFIGS - len(fit))
    sel_readings = np.vstack([data.readings[fit], _sample_readings(robot, extra, np.random.default_rng([seed, 11]))])

    def select(candidates, errors0, M, P):
        """The kept candidates (in order) of the column-scaled stack at a state; and the column scales."""
        pr_ = _Problem(model, sel_readings, np.zeros((len(sel_readings), 3)),
                       None if position_only else np.repeat(np.eye(3)[None], len(sel_readings), axis=0),
                       errors0, M, P, candidates, w)
        A = pr_.jacobian(np.zeros(len(candidates)))
        cs = np.linalg.norm(A, axis=0)
        cs[cs == 0] = 1.0
        return minimal_selection(A / cs, candidates, rtol=SELECTION_RTOL), cs

    coarse_labels = select(fp + offsets, {}, Mr, Pr)[0].kept
    e_c, Mc, Pc, _, _ = stage("coarse", fit, {}, Mr, Pr, coarse_labels, tol=1e-6, max_nfev=20, robust=False,
                              start=True)

    # -- the combined minimal set at the coarse estimate
    say("minimal set of robot + measurement frame + probe")
    sel, cs = select(labels_all, e_c, Mc, Pc)
    labels = list(sel.kept)
    C = len(labels)
    need = math.ceil(C / rows_per) + 1
    if len(fit) < need:
        raise DataError(f"{src}: {len(fit)} usable poses (plus {n_val} held out) for {C} parameters ({rows_per} rows "
                        f"per pose): at least {need} poses are needed for the fit")
    Afit = problem(fit, e_c, Mc, Pc, labels).jacobian(np.zeros(C))
    cf = np.linalg.norm(Afit, axis=0)
    cf[cf == 0] = 1.0
    s_data = np.linalg.svd(Afit / cf, compute_uv=False)
    if s_data[-1] <= SELECTION_RTOL * s_data[0]:
        rank = int(np.sum(s_data > SELECTION_RTOL * s_data[0]))
        raise DataError(f"{src}: the {len(fit)} poses determine only {rank} of the {C} parameters of the minimal set; "
                        "add poses that move every joint")
    e_f, Mf, Pf, res, pr = fine_stage("", fit, e_c, Mc, Pc)

    # -- outlier poses: studentized weighted χ² per fitted pose (as for a mechanism), excluded on request
    from symcal.calibration.core import STRONG_CORRELATION, flag_outliers, held_out_outliers, restore_consistent

    def at_fit(idx):
        """Weighted residuals and Jacobian of the poses ``idx`` at the fitted state (a serial chain always closes)."""
        ph = problem(idx, e_f, Mf, Pf, labels)
        x0 = np.zeros(len(labels))
        return ph.residual(x0), ph.jacobian(x0), [True] * len(idx)

    out_k, outliers, threshold = flag_outliers(res.jac, res.fun, rows_per, need, [row_of[k] for k in fit])
    excluded = []
    if reject_outliers and out_k:
        excluded = sorted(o["row"] for o in outliers)
        say(f"{len(excluded)} outlier poses excluded (rows {excluded}); fitting again from the registration")
        flagged_fit = list(fit)
        fit = [k for i, k in enumerate(fit) if i not in set(out_k)]
        # again from the start, as for a mechanism: the fit with the outliers followed them
        M0, P0 = registered(fit)
        unconverged.clear()  # the fit again from the start replaces the one that followed the outliers
        _, Mr, Pr, _, _ = stage("registration (outliers excluded)", fit, {}, M0, P0, fp, robust=False)
        e_c, Mc, Pc, _, _ = stage("coarse (outliers excluded)", fit, {}, Mr, Pr, coarse_labels, tol=1e-6, max_nfev=20,
                                  robust=False, start=True)
        e_f, Mf, Pf, res, pr = fine_stage(" (outliers excluded)", fit, e_c, Mc, Pc)
        fit, excluded, outliers, back = restore_consistent(at_fit, flagged_fit, fit, outliers, res.jac, rows_per,
                                                           threshold, row_of)
        if back:
            say(f"{len(back)} of them agree with the fit without the outliers (rows "
                f"{sorted(row_of[k] for k in back)}): restored; fitting again")
            e_f, Mf, Pf, res, pr = stage("fine (consistent poses restored)", fit, e_f, Mf, Pf, labels)

    # -- uncertainty
    J = res.jac
    m, n = J.shape
    dof = max(m - n, 1)
    chi2_red = float(np.sum(res.fun ** 2) / dof)
    js = np.linalg.norm(J, axis=0)
    js[js == 0] = 1.0
    _, s, Vt = np.linalg.svd(J / js, full_matrices=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    cov = ((Vt.T / s ** 2) @ Vt) / np.outer(js, js) * chi2_red
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    params, fstd, pstd = [], [None] * 6, [None] * 6
    for k, lab in enumerate(labels):
        if isinstance(lab, Parameter):
            unit = "m" if lab.kind in ("d", "a") else "rad"
            params.append({"name": lab.name, "parameter": lab.name, "value": float(e_f.get(lab.nominal_name, 0.0)),
                           "std": float(std[k]), "unit": unit})
        elif lab[0] == "frame":
            fstd[lab[1]] = float(std[k])
        else:
            pstd[lab[1]] = float(std[k])

    # -- held-out rms before (registration only) and after
    say(f"validation on {len(held)} held-out poses")

    def diffs(err, M, P, idx):
        out = []
        for k in idx:
            T = M @ model.frames(data.readings[k], err)[-1] @ model.Xinv @ P
            d = T[:3, 3] - data.positions[k]
            rot = np.zeros(3) if rotations is None else _rotvec(T[:3, :3] @ rotations[k].T)
            out.append(np.r_[d, rot])
        return np.array(out).reshape(-1, 6)

    # strongly correlated pairs
    covs = (Vt.T / s ** 2) @ Vt
    corr = covs / np.sqrt(np.outer(np.diag(covs), np.diag(covs)))
    pairs = [{"a": _label_name(labels[a]), "b": _label_name(labels[b]), "correlation": float(corr[a, b])}
             for a in range(n) for b in range(a + 1, n) if abs(corr[a, b]) >= STRONG_CORRELATION]
    pairs.sort(key=lambda d: -abs(d["correlation"]))
    held_outliers = held_out_outliers(at_fit, held, res.jac, rows_per, threshold, [row_of[k] for k in held])
    hb, ha = diffs({}, Mr, Pr, held), diffs(e_f, Mf, Pf, held)
    fb, fa = diffs({}, Mr, Pr, fit), diffs(e_f, Mf, Pf, fit)
    metrics = {
        "held_out_poses": len(held),
        "fit_poses": len(fit),
        "position_rms_before": _rms(hb[:, :3]),
        "position_rms_after": _rms(ha[:, :3]),
        "orientation_rms_before": None if position_only else _rms(hb[:, 3:]),
        "orientation_rms_after": None if position_only else _rms(ha[:, 3:]),
        "fit_position_rms_before": _rms(fb[:, :3]),
        "fit_position_rms_after": _rms(fa[:, :3]),
        "fit_orientation_rms_before": None if position_only else _rms(fb[:, 3:]),
        "fit_orientation_rms_after": None if position_only else _rms(fa[:, 3:]),
        "chi2_reduced": chi2_red,
        "condition_number": cond,
        "parameters": n,
        "machine_parameters": len(params),
        "candidates": len(labels_all),
        "certified": len(certified),
        "strongly_correlated": pairs,
        "strong_correlation_threshold": STRONG_CORRELATION,
        "outliers": outliers,
        "outlier_threshold_chi2": threshold,
        "held_out_outliers": held_outliers,
        "loss": loss,
        "model": "minimal",
        "warnings": [],
    }
    metrics["warnings"] = fit_warnings(metrics, excluded, unit=1e-3, unit_name="mm", not_converged=unconverged)
    col = {lab: k for k, lab in enumerate(labels_all)}
    regrouping = {_label_name(d): {_label_name(k): float(c * cs[col[d]] / cs[col[k]]) for k, c in combo.items()}
                  for d, combo in sel.coefficients.items()}
    return SerialCalibration(
        robot=robot, spec_hash=spec_hash or robot_fingerprint(None, robot), source=src, position_only=position_only,
        noise={"position": sp_, "orientation": so_}, parameters=params,
        errors={k: v for k, v in e_f.items() if v != 0.0}, frame=Mf, frame_std=fstd, probe=Pf, probe_std=pstd,
        metrics=metrics, regrouping=regrouping, dropped=[_label_name(lab) for lab in sel.dropped],
        poses={"poses": N, "skipped": [], "held_out": [row_of[k] for k in held], "excluded": excluded},
        singular_values=[float(x) for x in s],
        residuals={"held_out_before": hb.tolist(), "held_out_after": ha.tolist(), "fit_before": fb.tolist(),
                   "fit_after": fa.tolist()}, convergence=conv,
        seconds=time.perf_counter() - t0,
        settings={"seed": seed, "validation_fraction": validation_fraction, "validation_split": VALIDATION_SPLIT,
                  "reject_outliers": reject_outliers, "loss": loss, "model": "minimal",
                  "target": None if target is None else [float(x) for x in np.asarray(target, float)],
                  "selection_configs": SELECTION_CONFIGS, "selection_sampling_seed": [seed, 11] if extra else None},
    )


def format_serial_calibration(cal: SerialCalibration) -> str:
    """The calibration as a person reads it."""
    m = cal.metrics
    r = cal.robot
    lines = [f"serial calibration of {r.name} ({r.base} -> {r.tip}, {r.joints}) from {cal.source}: "
             f"{cal.poses['poses']} poses ({m['fit_poses']} fit, {m['held_out_poses']} held out"
             + (f", {len(cal.poses['excluded'])} excluded as outliers" if cal.poses["excluded"] else "") + ")"
             + (", position only" if cal.position_only else ""),
             f"  identified {m['parameters']} parameters: {m['machine_parameters']} of the robot (certified set "
             f"{m['certified']}) + measurement frame and probe; condition number {m['condition_number']:.3g}, "
             f"reduced chi2 {m['chi2_reduced']:.3g}"]

    def mm(v):
        return "-" if v is None else f"{v * 1e3:.4f} mm"

    def mrad(v):
        return "-" if v is None else f"{v * 1e3:.4f} mrad"

    lines.append(f"  held-out position rms: before {mm(m['position_rms_before'])}, after {mm(m['position_rms_after'])} "
                 f"(stated noise {cal.noise['position'] * 1e3:g} mm per axis, {math.sqrt(3) * cal.noise['position'] * 1e3:.4f} mm "
                 "as a 3-D rms)")
    if not cal.position_only:
        lines.append(f"  held-out orientation rms: before {mrad(m['orientation_rms_before'])}, after "
                     f"{mrad(m['orientation_rms_after'])}")
    for p in cal.parameters:
        lines.append(f"    {p['name']:<10} {p['value']: .6e} {p['unit']:<3} ± {p['std']:.1e}")
    lines.append(f"  dropped (combinations of the kept ones): {', '.join(cal.dropped) or '-'}")
    lines.append(f"  outlier poses (flagged{'' if cal.poses['excluded'] else ', not excluded'}): "
                 + (", ".join(f"row {o['row']}" for o in m["outliers"]) or "none"))
    if m.get("held_out_outliers"):
        lines.append("  held-out poses the fit does not predict (blunders in the validation data?): "
                     + ", ".join(f"row {o['row']}" for o in m["held_out_outliers"]))
    for w in m["warnings"]:
        lines.append(f"  WARNING: {w}")
    lines.append(f"  time {cal.seconds:.2f} s")
    return "\n".join(lines)
