"""Kinematic calibration of a serial robot (URDF or serial TOML) from tracker measurements.

The machine is the serial chain (:mod:`symcal.calibration.chain`: ``T_pred(r) = M · T_tool(r; η) · P``);
the result, calibration.json, the statistics and the registration are those of a mechanism
(:mod:`symcal.calibration.result`, :mod:`~symcal.calibration.statistics`, :mod:`~symcal.calibration.registration`).

A serial robot has no closure, so every step is direct.  Identification
(:func:`calibrate_serial`), as for parallel machines (:mod:`symcal.calibration.identify`):

1. a fixed permutation holds out the validation poses;
2. registration: Kabsch fit of the nominal probe points to the measured points
   (:func:`symcal.calibration.register`), the probe orientation as the mean rotation,
   then least squares on frame and probe only (the "before" model);
3. coarse step: encoder offsets + frame + probe;
4. the combined minimal set at the coarse estimate: candidate columns encoder
   offsets, frame (6), probe (6; position only 3), then the other parameters of the
   certified set (:func:`symcal.derive.error_model.serial_check`), stacked over the fit
   poses (topped up to :data:`symcal.calibration.settings.SELECTION_CONFIGS` random
   configurations), column-scaled, kept greedily while they add rank
   (:func:`symcal.rank.selection.minimal_selection`); the gauge between the base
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

import math
import time

import numpy as np

from symcal.calibration.chain import _candidates, _check_limits, _Model, _Problem, _sample_readings
from symcal.calibration.checks import check_data_and_loss, check_error_scale, check_noise
from symcal.calibration.fit import stage_record
from symcal.calibration.measurements import Measurements, quaternions_from_rotations
from symcal.calibration.model import _weights, label_name
from symcal.calibration.registration import register
from symcal.calibration.result import Calibration, errors_by_limb, robot_chain, robot_fingerprint, SerialCalibration
from symcal.calibration.selection import greedy_selection
from symcal.calibration.settings import (FRAME_DISTANCE, MAX_VALIDATION_FRACTION, PROBE_OFFSET,
                                         SELECTION_CONFIGS, SELECTION_RTOL, VALIDATION_SPLIT)
from symcal.calibration.simulate import draw_true_errors
from symcal.calibration.statistics import (correlated_pairs, fit_metrics, fit_warnings, flag_outliers,
                                           held_out_outliers, outlier_metrics, restore_consistent, uncertainty,
                                           validation_split)
from symcal.errors import DataError, SpecError
from symcal.model.parameters import Parameter
from symcal.numeric.instance import inverse_transform
from symcal.runtime.so3 import rotation_from_vector
from symcal.rank.selection import minimal_selection
from symcal.runtime.so3 import rotation_vector

__all__ = ["SerialCalibration", "calibrate_serial", "simulate_serial"]


# --------------------------------------------------------------------------------------
# simulation
# --------------------------------------------------------------------------------------

def simulate_serial(robot, n_poses: int = 60, seed: int = 0, noise_position: float = 1e-5,
                    noise_orientation: float = 2e-6, position_only: bool = False, pose_selection: str = "greedy",
                    progress=None, error_scale: float = 1.0):
    """A rehearsal data set of a serial robot: a true robot measured by a tracker.

    The true robot is the robot's MDH+β instance with complete deviations
    (:func:`symcal.calibration.draw_true_errors`), a random measurement frame
    (:data:`~symcal.calibration.settings.FRAME_DISTANCE` metres away, any rotation) and a probe
    :data:`~symcal.calibration.settings.PROBE_OFFSET` from the tool origin (random rotation;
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
        chosen = _greedy_readings(robot, model, pool, frame, probe, w, position_only, n_poses)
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
        "chain": robot_chain(robot),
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


# --------------------------------------------------------------------------------------
# calibration from data
# --------------------------------------------------------------------------------------



def _greedy_readings(robot, model, pool, frame, probe, w, position_only: bool, n_poses: int) -> list:
    """The ``n_poses`` readings of ``pool`` chosen greedily (D-optimal on the certified set plus frame and probe)."""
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
    return greedy_selection(blocks, n_poses)


def calibrate_serial(robot, data: Measurements, noise_position: float = 1e-5, noise_orientation: float = 2e-6,
                     validation_fraction: float = 0.2, loss: str = "linear", seed: int = 0, spec_hash: str | None = None,
                     target=None, progress=None, reject_outliers: bool = False) -> Calibration:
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
        :func:`symcal.calibration.studentized_outliers`, as for a mechanism) and fit again.

    Raises
    ------
    DataError
        Wrong reading count, readings beyond the limits, too few poses for the minimal
        set, poses that do not determine it, collinear points.
    """
    t0 = time.perf_counter()
    target, sp_, so_ = _check_serial_arguments(robot, data, noise_position, noise_orientation, validation_fraction,
                                               loss, target, reject_outliers)
    job = _SerialFit(robot, data, sp_, so_, validation_fraction, loss, seed, target, progress)
    job.registration_and_coarse()
    job.select_minimal()
    res = job.fine_stage("", job.fit, job.e_c, job.Mc, job.Pc)[3]
    # -- outlier poses: studentized weighted χ² per fitted pose (as for a mechanism), excluded on request
    out_k, outliers, threshold = flag_outliers(res.jac, res.fun, job.rows_per, job.need,
                                               [job.row_of[k] for k in job.fit])
    excluded = []
    if reject_outliers and out_k:
        excluded, outliers = job.without_outliers(out_k, outliers, threshold)
    return job.result(t0, excluded, outliers, threshold, spec_hash, reject_outliers)


def _check_serial_arguments(robot, data, noise_position, noise_orientation, validation_fraction, loss, target,
                            reject_outliers) -> tuple:
    """The checked ``(target, noise_position, noise_orientation)`` of :func:`calibrate_serial` (SpecError, DataError)."""
    from symcal.serial.urdf import SerialRobot

    if not isinstance(robot, SerialRobot):
        raise SpecError(f"calibrate_serial needs a SerialRobot, got {type(robot).__name__}")
    check_data_and_loss(data, loss)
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
    if data.readings.shape[1] != robot.n:
        raise DataError(f"{data.source}: {data.readings.shape[1]} readings per pose, {robot.name} has {robot.n} joints")
    _check_limits(robot, data)
    return target, sp_, so_


class _SerialFit:
    """One calibration of a serial robot from data: the steps of :func:`calibrate_serial` and the stages
    fitted so far (registered ``Mr, Pr``; coarse ``e_c, Mc, Pc``; fine ``e_f, Mf, Pf``)."""

    def __init__(self, robot, data, sp_, so_, validation_fraction, loss, seed, target, progress):
        from symcal.serial.model import certified_parameters

        self.robot, self.data, self.sp_, self.so_, self.loss, self.seed = robot, data, sp_, so_, loss, seed
        self.validation_fraction, self.target = validation_fraction, target
        self.say = progress or (lambda msg: None)
        self.src = src = data.source
        self.position_only = position_only = data.position_only
        self.rows_per = rows_per = 3 if position_only else 6
        self.w = _weights(sp_, so_, position_only)
        inst = robot.instance()
        self.model = _Model(robot, inst.limbs[0], inverse_transform(robot.tool_offset), position_only)
        self.rotations = None if position_only else data.rotations()
        self.N = N = data.n_poses
        self.row_of = list(data.rows) if data.rows else list(range(1, N + 1))
        self.held, self.fit, self.n_val, _ = validation_split(list(range(N)), validation_fraction)
        self.certified = certified = certified_parameters(robot)
        self.labels_all = _candidates(robot, certified, position_only)
        need = math.ceil(len(certified) / rows_per) + 2
        if len(self.fit) < need:
            raise DataError(f"{src}: {len(self.fit)} usable poses (plus {self.n_val} held out) for about "
                            f"{len(certified)} parameters ({rows_per} rows per pose): at least {need} poses are "
                            "needed for the fit")
        self.conv, self.unconverged = [], []

    def registered(self, fit):
        """The measurement frame and probe of the nominal robot registered on the poses ``fit`` (Kabsch)."""
        from scipy.spatial.transform import Rotation

        model, data = self.model, self.data
        self.say("registration (Kabsch)")
        P0 = np.eye(4)
        if self.target is not None:
            P0[:3, 3] = np.asarray(self.target, float)
        tool0 = [model.frames(data.readings[k], {})[-1] @ model.Xinv for k in fit]
        pts = np.array([T[:3, :3] @ P0[:3, 3] + T[:3, 3] for T in tool0])
        try:
            M0 = register(pts, data.positions[fit])
        except DataError as exc:
            raise DataError(f"{self.src}: {exc}") from None
        if not self.position_only:
            Rp = [(M0[:3, :3] @ T[:3, :3]).T @ self.rotations[k] for T, k in zip(tool0, fit)]
            P0[:3, :3] = Rotation.from_matrix(np.array(Rp)).mean().as_matrix()
        return M0, P0

    def problem(self, idx, errors0, M, P, labels):
        rotations = self.rotations
        return _Problem(self.model, self.data.readings[idx], self.data.positions[idx],
                        None if rotations is None else rotations[idx], errors0, M, P, labels, self.w)

    def stage(self, name, idx, errors0, M, P, labels, robust=True, start=False, **kw):
        """One least-squares stage, as for a mechanism: ``robust`` with the calibration's loss (else linear),
        ``start``: its result only starts the next stage (stopped early by design)."""
        self.say(f"{name}: least squares on {len(labels)} parameters, {len(idx)} poses")
        pr = self.problem(idx, errors0, M, P, labels)
        r0 = pr.residual(np.zeros(len(labels)))
        res = pr.fit(loss=self.loss if robust else "linear", **kw)
        res.initial_cost = 0.5 * float(r0 @ r0)
        self.conv.append(stage_record(name, len(self.conv) + 1, len(labels), res, weighted=False))
        if res.status == 0 and not start:
            self.unconverged.append({"step": name, "evaluations": int(res.nfev)})
        err, M2, P2, _, _ = pr.state(res.x)
        return err, M2, P2, res, pr

    def fine_stage(self, tag, idx, errors0, M, P):
        """The fine fit: linear, then (a robust loss) continued with the loss from the least-squares fit (far
        from the solution every residual is many times the noise and a robust loss takes them all for outliers)."""
        loss, labels = self.loss, self.labels
        out = self.stage("fine" + tag, idx, errors0, M, P, labels, robust=False, start=loss != "linear")
        if loss != "linear":
            out = self.stage(f"fine ({loss})" + tag, idx, *out[:3], labels)
        self.e_f, self.Mf, self.Pf, self.res, self.pr = out
        return out

    def registration_and_coarse(self, tag="") -> None:
        """Registration (Kabsch, then frame and probe) and the coarse step (encoder offsets + frame + probe)."""
        fit = self.fit
        M0, P0 = self.registered(fit)
        if not tag:
            self.fp = [lab for lab in self.labels_all if isinstance(lab, tuple)]
            self.offsets = [lab for lab in self.labels_all
                            if isinstance(lab, Parameter) and self.robot.limb.is_joint_variable(lab)]
        else:
            self.unconverged.clear()  # the fit again from the start replaces the one that followed the outliers
        _, self.Mr, self.Pr, _, _ = self.stage("registration" + tag, fit, {}, M0, P0, self.fp, robust=False)
        if not tag:
            self.extra = extra = max(0, SELECTION_CONFIGS - len(fit))
            self.sel_readings = np.vstack([self.data.readings[fit], _sample_readings(
                self.robot, extra, np.random.default_rng([self.seed, 11]))])
            self.coarse_labels = self.select(self.fp + self.offsets, {}, self.Mr, self.Pr)[0].kept
        self.e_c, self.Mc, self.Pc, _, _ = self.stage("coarse" + tag, fit, {}, self.Mr, self.Pr, self.coarse_labels,
                                                      tol=1e-6, max_nfev=20, robust=False, start=True)

    def select(self, candidates, errors0, M, P):
        """The kept candidates (in order) of the column-scaled stack at a state; and the column scales."""
        sel_readings = self.sel_readings
        pr_ = _Problem(self.model, sel_readings, np.zeros((len(sel_readings), 3)),
                       None if self.position_only else np.repeat(np.eye(3)[None], len(sel_readings), axis=0),
                       errors0, M, P, candidates, self.w)
        A = pr_.jacobian(np.zeros(len(candidates)))
        cs = np.linalg.norm(A, axis=0)
        cs[cs == 0] = 1.0
        return minimal_selection(A / cs, candidates, rtol=SELECTION_RTOL), cs

    def select_minimal(self) -> None:
        """The combined minimal set at the coarse estimate, checked against the poses."""
        self.say("minimal set of robot + measurement frame + probe")
        fit, rows_per = self.fit, self.rows_per
        self.sel, self.cs = sel, _ = self.select(self.labels_all, self.e_c, self.Mc, self.Pc)
        self.labels = labels = list(sel.kept)
        C = len(labels)
        self.need = need = math.ceil(C / rows_per) + 1
        if len(fit) < need:
            raise DataError(f"{self.src}: {len(fit)} usable poses (plus {self.n_val} held out) for {C} parameters "
                            f"({rows_per} rows per pose): at least {need} poses are needed for the fit")
        Afit = self.problem(fit, self.e_c, self.Mc, self.Pc, labels).jacobian(np.zeros(C))
        cf = np.linalg.norm(Afit, axis=0)
        cf[cf == 0] = 1.0
        s_data = np.linalg.svd(Afit / cf, compute_uv=False)
        if s_data[-1] <= SELECTION_RTOL * s_data[0]:
            rank = int(np.sum(s_data > SELECTION_RTOL * s_data[0]))
            raise DataError(f"{self.src}: the {len(fit)} poses determine only {rank} of the {C} parameters of the "
                            "minimal set; add poses that move every joint")

    def at_fit(self, idx):
        """Weighted residuals and Jacobian of the poses ``idx`` at the fitted state (a serial chain always closes)."""
        ph = self.problem(idx, self.e_f, self.Mf, self.Pf, self.labels)
        x0 = np.zeros(len(self.labels))
        return ph.residual(x0), ph.jacobian(x0), [True] * len(idx)

    def without_outliers(self, out_k, outliers, threshold) -> tuple:
        """The fit again from the registration without the flagged outliers (the fit with them followed them);
        the excluded poses the refit predicts come back.  ``(excluded rows, outliers)``."""
        row_of = self.row_of
        excluded = sorted(o["row"] for o in outliers)
        self.say(f"{len(excluded)} outlier poses excluded (rows {excluded}); fitting again from the registration")
        flagged_fit = list(self.fit)
        self.fit = [k for i, k in enumerate(self.fit) if i not in set(out_k)]
        self.registration_and_coarse(" (outliers excluded)")
        self.fine_stage(" (outliers excluded)", self.fit, self.e_c, self.Mc, self.Pc)
        self.fit, excluded, outliers, back = restore_consistent(self.at_fit, flagged_fit, self.fit, outliers,
                                                                self.res.jac, self.rows_per, threshold, row_of)
        if back:
            self.say(f"{len(back)} of them agree with the fit without the outliers (rows "
                     f"{sorted(row_of[k] for k in back)}): restored; fitting again")
            self.e_f, self.Mf, self.Pf, self.res, self.pr = self.stage("fine (consistent poses restored)", self.fit,
                                                                       self.e_f, self.Mf, self.Pf, self.labels)
        return excluded, outliers

    def identified(self) -> tuple:
        """The identified values with their uncertainty: ``(params, frame std, probe std, s, chi2, cond, pairs)``."""
        J, labels = self.res.jac, self.labels
        m, n = J.shape
        dof = max(m - n, 1)
        chi2_red = float(np.sum(self.res.fun ** 2) / dof)
        s, cond, cov, std, covs = uncertainty(J, chi2_red)
        params, fstd, pstd = [], [None] * 6, [None] * 6
        for k, lab in enumerate(labels):
            if isinstance(lab, Parameter):
                unit = "m" if lab.kind in ("d", "a") else "rad"
                params.append({"name": lab.name, "parameter": lab.name,
                               "value": float(self.e_f.get(lab.nominal_name, 0.0)), "std": float(std[k]), "unit": unit})
            elif lab[0] == "frame":
                fstd[lab[1]] = float(std[k])
            else:
                pstd[lab[1]] = float(std[k])
        return params, fstd, pstd, s, chi2_red, cond, correlated_pairs(covs, [label_name(lab) for lab in labels])

    def diffs(self, err, M, P, idx):
        model, data, rotations = self.model, self.data, self.rotations
        out = []
        for k in idx:
            T = M @ model.frames(data.readings[k], err)[-1] @ model.Xinv @ P
            d = T[:3, 3] - data.positions[k]
            rot = np.zeros(3) if rotations is None else rotation_vector(T[:3, :3] @ rotations[k].T)
            out.append(np.r_[d, rot])
        return np.array(out).reshape(-1, 6)

    def result(self, t0, excluded, outliers, threshold, spec_hash, reject_outliers) -> Calibration:
        """Uncertainty, held-out rms before (registration only) and after: the Calibration."""
        params, fstd, pstd, s, chi2_red, cond, pairs = self.identified()
        held, fit, row_of, seed, target, res = self.held, self.fit, self.row_of, self.seed, self.target, self.res
        e_f, Mf, Pf, Mr, Pr = self.e_f, self.Mf, self.Pf, self.Mr, self.Pr
        self.say(f"validation on {len(held)} held-out poses")
        held_outliers = held_out_outliers(self.at_fit, held, res.jac, self.rows_per, threshold,
                                          [row_of[k] for k in held])
        hb, ha = self.diffs({}, Mr, Pr, held), self.diffs(e_f, Mf, Pf, held)
        fb, fa = self.diffs({}, Mr, Pr, fit), self.diffs(e_f, Mf, Pf, fit)
        metrics = {
            **fit_metrics(len(held), len(fit), hb, ha, fb, fa, self.position_only, chi2_red, cond, res.jac.shape[1]),
            "machine_parameters": len(params),
            "candidates": len(self.labels_all),
            "certified": len(self.certified),
            **outlier_metrics(pairs, outliers, threshold),
            "held_out_outliers": held_outliers,
            "loss": self.loss,
            "model": "minimal",
            "warnings": [],
        }
        metrics["warnings"] = fit_warnings(metrics, excluded, unit=1e-3, unit_name="mm", not_converged=self.unconverged)
        col = {lab: k for k, lab in enumerate(self.labels_all)}
        cs, sel, robot = self.cs, self.sel, self.robot
        regrouping = {label_name(d): {label_name(k): float(c * cs[col[d]] / cs[col[k]]) for k, c in combo.items()}
                      for d, combo in sel.coefficients.items()}
        return Calibration(
            spec=robot.name, robot=robot, spec_hash=spec_hash or robot_fingerprint(None, robot), source=self.src,
            position_only=self.position_only, noise={"position": self.sp_, "orientation": self.so_},
            parameters=params, errors=[{k: v for k, v in e_f.items() if v != 0.0}], frame=Mf, frame_std=fstd,
            probe=Pf, probe_std=pstd, metrics=metrics, regrouping=regrouping,
            dropped=[label_name(lab) for lab in sel.dropped],
            poses={"poses": self.N, "skipped": [], "held_out": [row_of[k] for k in held], "excluded": excluded},
            singular_values=[float(x) for x in s],
            residuals={"held_out_before": hb.tolist(), "held_out_after": ha.tolist(), "fit_before": fb.tolist(),
                       "fit_after": fa.tolist()}, convergence=self.conv,
            seconds=time.perf_counter() - t0,
            settings={"seed": seed, "validation_fraction": self.validation_fraction,
                      "validation_split": VALIDATION_SPLIT, "reject_outliers": reject_outliers, "loss": self.loss,
                      "model": "minimal", "target": None if target is None else [float(x) for x in
                                                                                 np.asarray(target, float)],
                      "selection_configs": SELECTION_CONFIGS,
                      "selection_sampling_seed": [seed, 11] if self.extra else None},
        )
