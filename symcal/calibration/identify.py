"""Kinematic calibration of a parallel mechanism from tracker measurements
(:func:`calibrate_measurements`; the measurement model: :mod:`symcal.calibration.model`).

Identification (:func:`calibrate_measurements`):

1. nominal forward kinematics of every pose; a pose whose closure fails is
   flagged (``skipped``) and left out — never fatal;
2. registration: closed-form Kabsch fit of the nominal probe points to the
   measured points (``scipy.spatial.transform.Rotation.align_vectors``), the probe
   orientation as the mean rotation, then ``least_squares`` on frame + probe only
   (the machine nominal: the "before" model);
3. the combined model's truly minimal set: the identification columns of every
   MDH+β parameter of every limb (Eq. 8, :func:`machine_jacobian`) plus 6
   measurement-frame and 3 (position only) or 6 probe columns, stacked over the
   measured poses (at most :data:`SELECTION_POSES` of them, evenly spaced; topped up to
   :data:`SELECTION_CONFIGS` with sampled configurations when there are fewer), column-scaled; :func:`~symcal.rank.selection.minimal_selection`
   keeps a full-rank set: encoder offsets, frame, probe first, then the other
   parameters in the order of QR with column pivoting (:func:`pivoted_order`), so
   that the kept basis is well conditioned and the dropped parameters regroup with
   small coefficients (a plain base-to-end walk regrouped the 6-UPS example's
   platform errors with coefficients of ~300, and the nonlinear fit then stalled
   on a 12 µm model error at zero noise).  The gauge between the limbs' base errors and the
   frame (and between the platform-side errors and the probe) is removed by the
   selection, not by damping;
4. coarse step: encoder offsets + frame + probe; fine step: the minimal set —
   both with ``scipy.optimize.least_squares``, Jacobian from Eq. (8) at the current
   estimate (all poses at once, :func:`pose_jacobians`); an optional robust loss
   continues from the least-squares fine fit; a stage that ends at its
   :func:`evaluation_limit` is a warning;
5. standard deviations from ``(JᵀJ)⁻¹ s²`` (``s²`` the reduced χ²), the
   condition number, strongly correlated pairs, outlier poses (χ² test per pose;
   excluded only with ``reject_outliers``), held-out rms before/after.

A truly minimal model identifies *regrouped* values: a kept parameter absorbs the
dropped ones it is dependent with (:data:`REGROUPING_NOTE`), so compare predicted
poses, not individual values, with another calibration.

Units: metres and radians.
"""

from __future__ import annotations

import math
import time

import numpy as np

from symcal.calibration.checks import check_data_and_loss, _check_number, check_noise
from symcal.calibration.closures import measured_poses, nominal_closures
from symcal.calibration.fit import _fit, _Problem, stage_record
from symcal.calibration.measurements import check_readings, Measurements
from symcal.calibration.model import (_pose, _pose_difference, _predicted, _rows, _weights, label_name, label_unit,
                                      MachineState, nominal_target, pose_jacobians)
from symcal.calibration.registration import register
from symcal.calibration.result import Calibration, spec_fingerprint
from symcal.calibration.selection import (_labels, combined_selection, ModelSelection, nominal_is_special,
                                          refine_selection, selection_sample)
from symcal.calibration.settings import (COARSE_EVALUATIONS, COARSE_TOL, MAX_VALIDATION_FRACTION, MODELS,
                                         SELECTION_CONFIGS, SELECTION_RTOL, VALIDATION_SPLIT)
from symcal.calibration.statistics import (correlated_pairs, fit_metrics, fit_warnings, flag_outliers,
                                           held_out_outliers, outlier_metrics, restore_consistent, uncertainty,
                                           validation_split)
from symcal.errors import DataError, SingularError, SpecError
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter
from symcal.numeric.instance import check_seed, Configuration, FLOAT, Instance, limb_frames
from symcal.numeric.build import build_instance
from symcal.numeric.sampling import sample_configurations


def calibrate_measurements(
    mechanism: Mechanism,
    data: Measurements,
    noise_position: float = 1e-5,
    noise_orientation: float = 2e-6,
    validation_fraction: float = 0.2,
    reject_outliers: bool = False,
    loss: str = "linear",
    model: str = "minimal",
    seed: int | None = None,
    instance: Instance | None = None,
    spec_hash: str | None = None,
    n_validation: int | None = None,
    progress=None,
) -> Calibration:
    """Identify machine, measurement frame and probe from measured poses (module docstring).

    Parameters
    ----------
    mechanism : Mechanism
    data : Measurements
        Readings and measured poses (position-only when ``data.quaternions`` is None).
    noise_position, noise_orientation : float
        Stated per-axis standard deviations (m, rad): the weights.
    validation_fraction : float
        Share of the poses held out (0 ≤ F ≤ 0.5), chosen by a fixed permutation.
    reject_outliers : bool
        Exclude the flagged outlier poses and fit again.
    loss : {"linear", "soft_l1", "huber", "cauchy"}
        ``least_squares`` loss (robust ones with ``f_scale = 3``, weighted units).
    model : {"minimal", "eq18"}
        The combined truly minimal set, or the paper's Eq. (18) machine set plus
        frame and probe without selection (to show why it is worse).
    seed : int, optional
        The instance when ``instance`` is not given (``build_instance``) and the sampled
        configurations of the minimal set.  Default: the instance's, else the seed that
        ``symcal simulate`` recorded in the data file's header, else 0 (:func:`data_seed`;
        a drawn geometry at another seed than the data's is refused).
    instance : Instance, optional
    spec_hash : str, optional
        Recorded in the result (see :func:`spec_fingerprint`).
    n_validation : int, optional
        Number of held-out poses (overrides ``validation_fraction``).

    Returns
    -------
    Calibration

    Raises
    ------
    DataError
        Too few poses for the minimal set (the message says how many are needed),
        poses that do not determine it, or collinear points.
    """
    t0 = time.perf_counter()
    sp_, so_, F = _check_arguments(mechanism, data, noise_position, noise_orientation, validation_fraction, loss,
                                   model)
    seed = data_seed(mechanism, data, seed, instance)
    inst = instance or build_instance(mechanism, seed=seed)
    job = _MechanismFit(mechanism, inst, data, sp_, so_, F, n_validation, loss, model, seed, progress)
    job.close_and_split()
    start, sel, topped_up, need = job.select()
    selected = sel
    reg, fine, res, pr, sel, refined = job.stages(start, selected, job.fit, [list(job.cfgs[k].q) for k in job.fit])
    out_j, outliers, threshold = flag_outliers(res.jac, res.fun, job.rows_per, need, [job.row_of[k] for k in job.fit])
    excluded = []
    if reject_outliers and out_j:
        reg, fine, res, pr, sel, refined, excluded, outliers = job.without_outliers(selected, out_j, outliers,
                                                                                    threshold)
    return job.result(t0, reg, fine, res, pr, sel, refined, excluded, outliers, threshold, topped_up,
                      reject_outliers, n_validation, spec_hash)


def _check_arguments(mechanism, data, noise_position, noise_orientation, validation_fraction, loss, model) -> tuple:
    """The checked noise figures and validation fraction of :func:`calibrate_measurements` (SpecError)."""
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"calibrate needs a mechanism, got {type(mechanism).__name__}")
    check_data_and_loss(data, loss)
    if model not in MODELS:
        raise SpecError(f"unknown model {model!r}; use 'minimal' or 'eq18'")
    _check_eq18_defined(mechanism, model)
    sp_ = check_noise("noise_position", noise_position)
    so_ = check_noise("noise_orientation", noise_orientation)
    F = _check_number("validation_fraction", validation_fraction)
    if F > MAX_VALIDATION_FRACTION:
        raise SpecError(f"validation_fraction must be at most {MAX_VALIDATION_FRACTION}, got {F}")
    return sp_, so_, F


class _MechanismFit:
    """One calibration of a parallel mechanism from data: the steps of :func:`calibrate_measurements`
    over the poses, their nominal closures and the stages fitted so far."""

    def __init__(self, mechanism, inst, data, sp_, so_, F, n_validation, loss, model, seed, progress):
        self.mechanism, self.inst, self.data, self.loss, self.model, self.seed = mechanism, inst, data, loss, model, seed
        self.sp_, self.so_, self.F, self.n_validation = sp_, so_, F, n_validation
        self.say = progress or (lambda msg: None)
        self.src = src = data.source
        if data.readings.shape[1] != inst.n_measured:
            raise DataError(f"{src}: {data.readings.shape[1]} readings per pose, {mechanism.name} has {inst.n_measured}")
        check_readings(data, inst.home_readings, inst.measured_values(inst.home),  # millimetres, absolute lengths
                       [li.limb.kinds[j - 1] == "P" for li in inst.limbs for j in li.measured], inst.size)
        self.position_only = position_only = data.position_only
        self.rows_per = 3 if position_only else 6
        self.w = _weights(sp_, so_, position_only)
        self.rows = _rows(position_only)
        self.measured = inst.measured_from_readings(data.readings)
        self.rotations = None if position_only else data.rotations()
        self.N = data.n_poses
        self.row_of = list(data.rows) if data.rows else list(range(1, self.N + 1))
        self.conv, self.unconverged = [], []
        self.warm = {}  # the closures of at_fit, per pose: warm starts

    def close_and_split(self) -> None:
        """Step 1, the nominal closure of every pose (a pose that fails is skipped), and the validation split."""
        inst, N, row_of = self.inst, self.N, self.row_of
        self.say(f"nominal forward kinematics of {N} poses")
        self.nominal = MachineState([{} for _ in inst.limbs], np.eye(4), _pose(np.eye(3), nominal_target(self.mechanism)))
        self.cfgs = cfgs = nominal_closures(inst, self.measured, progress=self.say)
        self.skipped = skipped = [row_of[k] for k, c in enumerate(cfgs) if c is None]
        self.good = [k for k, c in enumerate(cfgs) if c is not None]
        if skipped:
            self.say(f"{len(skipped)} poses do not close in the nominal model: skipped (rows {skipped[:10]}"
                     f"{'…' if len(skipped) > 10 else ''})")
        self.held, self.fit, self.n_val, self.F = validation_split(self.good, self.F, self.n_validation)

    def minimal_set(self, state):
        """The combined model's columns at ``state`` (and whether sampled configurations topped the poses up)."""
        inst, position_only, w, cfgs, fit = self.inst, self.position_only, self.w, self.cfgs, self.fit
        if self.model != "minimal":
            mach = _eq18_columns(self.mechanism)
            if len(fit) < 3:  # no selection: the count is that of the candidates
                return ModelSelection(_labels(inst, position_only, mach), [], [], [], {}, 0), False
            return combined_selection(inst, [cfgs[k] for k in fit], state, position_only, w, machine=mach,
                                      select=False), False
        samp = selection_sample(cfgs[k] for k in self.good)
        topped_up = len(samp) < SELECTION_CONFIGS
        if topped_up:  # top up with sampled configurations: the rank of the model, not of few poses
            try:
                S = sample_configurations(inst, SELECTION_CONFIGS - len(samp), seed=self.seed + 11)
            except SingularError as exc:
                raise SingularError(f"{inst.name}: cannot sample configurations for the rank: {exc}") from None
            for k in range(S[0].shape[0]):
                q = [s[k] for s in S]
                samp.append(Configuration(tuple(q), limb_frames(inst.limbs[0], q[0], {}, FLOAT)[-1]))
        return combined_selection(inst, samp, state, position_only, w), topped_up

    def check_count(self, C):
        """The poses needed for ``C`` parameters; DataError when the fit has fewer."""
        fit, rows_per, F, n_val, skipped = self.fit, self.rows_per, self.F, self.n_val, self.skipped
        need = math.ceil(C / rows_per) + 1
        if len(fit) < max(need, 3):
            extra = f" plus {n_val} held out" if n_val else ""
            name = self.mechanism.name
            drawn = (f"; and the seed: {name}'s geometry is drawn from it, this is seed {self.seed}, give the "
                     "seed the data were made with") if self.inst.geometry == "random" else ""
            lost = (f"; {len(skipped)} of the {self.N} poses were skipped: their closure fails in the nominal model "
                    f"(check the readings' convention, README{drawn})") if skipped else ""
            raise DataError(
                f"{self.src}: {len(fit)} usable poses{extra} for {C} parameters ({rows_per} rows per pose): "
                f"at least {max(need, 3)} poses are needed for the fit"
                + (f" ({math.ceil(max(need, 3) / (1 - F))} with validation fraction {F:g})" if F > 0 else "") + lost
            )
        return need

    def registered(self, fit):
        """Step 2: the nominal machine with the frame and probe registered on the poses ``fit`` (Kabsch)."""
        cfgs, nominal, rotations = self.cfgs, self.nominal, self.rotations
        self.say("registration (Kabsch)")
        pts = np.array([cfgs[k].platform[:3, :3] @ nominal.probe[:3, 3] + cfgs[k].platform[:3, 3] for k in fit])
        try:
            frame0 = register(pts, self.data.positions[fit])
        except DataError as exc:
            raise DataError(f"{self.src}: {exc}") from None
        probe0 = nominal.probe.copy()
        if not self.position_only:
            from scipy.spatial.transform import Rotation

            Rp = [(frame0[:3, :3] @ cfgs[k].platform[:3, :3]).T @ rotations[k] for k in fit]
            probe0[:3, :3] = Rotation.from_matrix(np.array(Rp)).mean().as_matrix()
        return MachineState(nominal.errors, frame0, probe0)

    def select(self) -> tuple:
        """Steps 2 and 3, the registration and the combined minimal set (from sampled configurations: a property
        of the model), checked against the poses: ``(registered state, selection, topped_up, poses needed)``."""
        fit, cfgs = self.fit, self.cfgs
        if len(fit) < 3:  # too few even to register the frame: say how many the minimal set needs (its size does
            self.check_count(len(self.minimal_set(self.nominal)[0].labels))  # not depend on the frame)
        start = self.registered(fit)
        self.say("truly minimal set of machine + measurement frame + probe")
        sel, topped_up = self.minimal_set(start)
        C = len(sel.labels)
        need = self.check_count(C)
        A = (pose_jacobians(self.inst, [cfgs[k] for k in fit], start, sel.labels)[:, self.rows]
             * self.w[:, None]).reshape(-1, C)
        cs = np.linalg.norm(A, axis=0)
        cs[cs == 0] = 1.0
        s_data = np.linalg.svd(A / cs, compute_uv=False)
        if self.model == "minimal" and s_data[-1] <= SELECTION_RTOL * s_data[0]:
            rank = int(np.sum(s_data > SELECTION_RTOL * s_data[0]))
            raise DataError(f"{self.src}: the {len(fit)} poses determine only {rank} of the {C} parameters of the "
                            f"minimal set; add poses that move every actuated joint")
        # only the frame and probe parameters that the data determine (a translational platform confounds the
        # probe position with the frame translation: fitted, it drifts along the null direction and turns the
        # true machine's small parasitic rotations into position error)
        self.frame_probe = [lab for lab in sel.labels if lab[0] in ("frame", "probe")]
        self.offsets = [(i, li.limb.joint_variable(j)) for i, li in enumerate(self.inst.limbs) for j in li.measured]
        return start, sel, topped_up, need

    def stage(self, name, anchor, labels, idx, starts=None, tol=None, max_nfev=None, robust=True, start=False):
        """One least-squares stage; ``robust``: with the calibration's loss (else linear), ``start``: its
        result only starts the next stage (stopped early by design; not a convergence failure)."""
        self.say(f"{name}: least squares on {len(labels)} parameters, {len(idx)} poses")
        rotations = self.rotations
        st, res, prob = _fit(self.inst, self.measured[idx], self.data.positions[idx],
                             None if rotations is None else rotations[idx], anchor, labels, self.w, self.position_only,
                             loss=self.loss if robust else "linear", starts=starts, tol=tol, max_nfev=max_nfev,
                             rows=[self.row_of[k] for k in idx], name=name)
        self.conv.append(stage_record(name, len(self.conv) + 1, len(labels), res))
        if res.status == 0 and not start:
            self.unconverged.append({"step": name, "evaluations": int(res.nfev)})
        return st, res, prob

    def stages(self, start, sel, fit, starts, tag=""):
        """Registration, coarse and fine least squares (and the refinement on a variety) from ``start``
        on the poses ``fit``: (registered state, fitted state, result, problem, selection, refinement)."""
        stage, loss = self.stage, self.loss
        self.unconverged.clear()  # a fit again from the start replaces the previous one (it followed the outliers)
        # registration, coarse and (before a robust loss) the first fine fit are linear: they start far
        # from the solution, where every residual is many times the noise and a robust loss would treat
        # them all as outliers (soft_l1 from the registration took the 60 evaluations of every stage and
        # ended 0.7 mm off on clean 3-RPS data); the robust loss continues from the least-squares fit
        reg, _, pr = stage("registration" + tag, start, self.frame_probe, fit, starts, robust=False)
        coarse, _, pr = stage("coarse" + tag, reg, self.offsets + self.frame_probe, fit, pr.starts, tol=COARSE_TOL,
                              max_nfev=COARSE_EVALUATIONS, robust=False, start=True)
        fine, res, pr = stage("fine" + tag, coarse, sel.labels, fit, pr.starts, robust=False,
                              start=loss != "linear")
        if loss != "linear":
            fine, res, pr = stage(f"fine ({loss})" + tag, fine, sel.labels, fit, pr.starts)
        refined = None
        if nominal_is_special(self.inst):
            fine, res, pr, sel, refined = refine_selection(
                self.inst, fine, res, pr, sel, self.position_only, self.w,
                lambda labels, anchor, starts: stage("refine" + tag, anchor, labels, fit, starts))
        return reg, fine, res, pr, sel, refined

    def at_fit(self, idx):
        """Weighted residuals, Jacobian and closure of the poses ``idx`` at the fitted state."""
        rotations = self.rotations
        ph = _Problem(self.inst, self.measured[idx], self.data.positions[idx],
                      None if rotations is None else rotations[idx], self.fine, self.sel.labels, self.w,
                      self.position_only)
        ph.starts = [list(self.cfgs[k].q) for k in idx]
        x0 = np.zeros(len(self.sel.labels))
        r, J = ph.residuals(x0), ph.jacobian(x0)
        self.warm.update(zip(idx, ph.starts))
        return r, J, [c is not None for c in ph.cache_cfg]

    def without_outliers(self, selected, out_j, outliers, threshold) -> tuple:
        """The fit again without the flagged outlier poses, from the registration; the excluded poses that
        the refit predicts come back (:func:`restore_consistent`)."""
        row_of, rows_per = self.row_of, self.rows_per
        excluded = sorted(o["row"] for o in outliers)
        self.say(f"{len(excluded)} outlier poses excluded (rows {excluded}); fitting again from the registration")
        flagged_fit = list(self.fit)
        fit = [k for i, k in enumerate(self.fit) if i not in set(out_j)]
        # again from the start: the fit with the outliers followed them (a gross error moves its frame and
        # machine far off, and a fit started there can stay in that basin); "before" is then registered
        # on the kept poses too
        reg, fine, res, pr, sel, refined = self.stages(self.registered(fit), selected, fit,
                                                       [list(self.cfgs[k].q) for k in fit], " (outliers excluded)")
        self.fine, self.sel = fine, sel
        start_of = {k: pr.starts[i] for i, k in enumerate(fit)}
        fit, excluded, outliers, back = restore_consistent(self.at_fit, flagged_fit, fit, outliers, res.jac, rows_per,
                                                           threshold, row_of)
        if back:
            self.say(f"{len(back)} of them agree with the fit without the outliers (rows "
                     f"{sorted(row_of[k] for k in back)}): restored; fitting again")
            start_of.update({k: self.warm[k] for k in back})
            fine, res, pr = self.stage("fine (consistent poses restored)", fine, sel.labels, fit,
                                       [start_of[k] for k in fit])
        self.fit = fit
        return reg, fine, res, pr, sel, refined, excluded, outliers

    def diffs(self, state, idx, closed=None):
        """Pose differences of the poses ``idx`` under ``state`` and the rows that do not close."""
        cfgs, rotations, row_of = self.cfgs, self.rotations, self.row_of
        if closed is not None:  # configurations already closed under this state's machine
            cc = closed
            T = np.array([_predicted(c, state) for c in cc]).reshape(-1, 4, 4)
        else:
            T, cc = measured_poses(self.inst, self.measured[idx], state, starts=[list(cfgs[k].q) for k in idx])
        out, failed = [], []
        for j, k in enumerate(idx):
            if cc[j] is None:
                failed.append(row_of[k])
                continue
            out.append(_pose_difference(T[j], self.data.positions[k], None if rotations is None else rotations[k]))
        return np.array(out).reshape(-1, 6), failed

    def identified(self, fine, res, sel) -> tuple:
        """Step 5, the identified values with their uncertainty: ``(params, machine covariance, frame std,
        probe std, singular values, chi2, cond, pairs)``; frame/probe: increments from the registration."""
        J = res.jac
        m, n = J.shape
        dof = max(m - n, 1)
        chi2_red = float(2 * res.cost / dof) if self.loss == "linear" else float(np.sum(res.fun ** 2) / dof)
        s, cond, cov, std, covs = uncertainty(J, chi2_red)
        pairs = correlated_pairs(covs, [label_name(lab) for lab in sel.labels])
        xt = np.zeros(n)
        for k, lab in enumerate(sel.labels):
            a, b = lab
            if a not in ("frame", "probe"):
                xt[k] = fine.errors[a].get(b.nominal_name, 0.0)
        params = []
        for k, lab in enumerate(sel.labels):
            if lab[0] in ("frame", "probe"):
                continue
            params.append({"name": label_name(lab), "limb": f"L{lab[0] + 1}", "parameter": lab[1].name,
                           "value": float(xt[k]), "std": float(std[k]), "unit": label_unit(lab)})
        machine_idx = [k for k, lab in enumerate(sel.labels) if lab[0] not in ("frame", "probe")]
        fstd, pstd = [None] * 6, [None] * 6
        for k, lab in enumerate(sel.labels):
            if lab[0] == "frame":
                fstd[lab[1]] = float(std[k])
            elif lab[0] == "probe":
                pstd[lab[1]] = float(std[k])
        return params, cov[np.ix_(machine_idx, machine_idx)], fstd, pstd, s, chi2_red, cond, pairs

    def result(self, t0, reg, fine, res, pr, sel, refined, excluded, outliers, threshold, topped_up,
               reject_outliers, n_validation, spec_hash) -> Calibration:
        """Steps 5 and 6, uncertainty and held-out rms before (registration only) and after: the Calibration."""
        self.fine, self.sel = fine, sel
        params, machine_cov, fstd, pstd, s, chi2_red, cond, pairs = self.identified(fine, res, sel)
        held, fit, cfgs, row_of, seed, position_only = self.held, self.fit, self.cfgs, self.row_of, self.seed, \
            self.position_only
        self.say(f"validation on {len(held)} held-out poses")
        # "before" is the nominal machine: its closures are the nominal ones; "after" on the fitted poses: the
        # closures of the final fit
        hb, fb = self.diffs(reg, held, [cfgs[k] for k in held])
        ha, fa = self.diffs(fine, held)
        fb_, _ = self.diffs(reg, fit, [cfgs[k] for k in fit])
        final_cfgs = pr.configs(res.x)
        fa_, _ = self.diffs(fine, fit, final_cfgs) if all(c is not None for c in final_cfgs) else self.diffs(fine, fit)
        held_outliers = held_out_outliers(self.at_fit, held, res.jac, self.rows_per, threshold,
                                          [row_of[k] for k in held])
        metrics = {
            **fit_metrics(len(held), len(fit), hb, ha, fb_, fa_, position_only, chi2_red, cond, res.jac.shape[1]),
            "candidates": len(sel.candidates),
            **outlier_metrics(pairs, outliers, threshold),
            "held_out_failed": sorted(set(fb) | set(fa)),
            "held_out_outliers": held_outliers,
            "loss": self.loss,
            "model": self.model,
            "refinement": refined,
        }
        metrics["warnings"] = fit_warnings(metrics, excluded, seed=seed if self.inst.geometry == "random" else None,
                                           not_converged=self.unconverged)
        poses = {"poses": self.N, "skipped": self.skipped, "held_out": [row_of[k] for k in held], "excluded": excluded}
        # everything that, with the spec and the data, reproduces this calibration
        settings = {
            "seed": seed, "validation_fraction": self.F, "n_validation": n_validation,
            "validation_split": VALIDATION_SPLIT, "reject_outliers": bool(reject_outliers), "loss": self.loss,
            "model": self.model, "selection_configs": SELECTION_CONFIGS,
            "selection_sampling_seed": seed + 11 if topped_up else None,
        }
        resid = {"held_out_before": hb.tolist(), "held_out_after": ha.tolist(), "fit_before": fb_.tolist(),
                 "fit_after": fa_.tolist()}
        return Calibration(
            spec=self.mechanism.name, spec_hash=spec_hash or spec_fingerprint(self.mechanism), source=self.src,
            position_only=position_only, noise={"position": self.sp_, "orientation": self.so_}, parameters=params,
            errors=[{k: v for k, v in e.items() if v != 0.0} for e in fine.errors], frame=fine.frame, frame_std=fstd,
            probe=fine.probe, probe_std=pstd, metrics=metrics, regrouping=sel.regrouping, dropped=sel.dropped,
            poses=poses, singular_values=[float(x) for x in s], residuals=resid, convergence=self.conv,
            seconds=time.perf_counter() - t0, settings=settings, covariance=machine_cov,
        )


def _check_eq18_defined(mechanism, model: str) -> None:
    """Refuse ``model="eq18"`` for an overconstrained mechanism: Eq. (18) assumes the G–K
    count and is not defined with redundant constraints (:mod:`symcal.rank.overconstrained`)."""
    if model == "eq18" and getattr(mechanism, "overconstrained", False):
        raise SpecError(f"{mechanism.name}: --model eq18: Eq. (18) is not defined for an overconstrained mechanism "
                        f"(it assumes the G-K count); use --model minimal")


def _eq18_columns(mechanism) -> list:
    from symcal.derive.identifiability import analyze_mechanism

    cols = []
    for i, a in enumerate(analyze_mechanism(mechanism).limbs):
        ps = [a.model.actuated_offset] if a.limb.actuated else []
        ps += [p for p in a.model.structural if p not in a.unidentifiable]
        cols += [(i, p) for p in sorted(ps, key=lambda p: p.sort_key)]
    return cols


def data_seed(mechanism: Mechanism, data: Measurements, seed: int | None = None,
              instance: Instance | None = None) -> int:
    """The seed of a calibration of ``mechanism`` from ``data``.

    ``seed`` when given, else ``instance.seed``, else 0.  When the mechanism's geometry is
    drawn from the seed (no given geometry) the default is the seed that ``symcal simulate``
    recorded in the data file's header for this mechanism (``data.seed``), and another seed is
    another machine: a ``seed`` other than the instance's is a :class:`SpecError`, one other
    than the data's a :class:`DataError`, naming both seeds.  (A given geometry does not depend
    on the seed, which then only seeds the sampled configurations.)
    """
    if mechanism.geometry is not None:  # the seed only seeds the sampled configurations
        return check_seed(seed if seed is not None else instance.seed if instance is not None else 0)
    recorded = data.seed[1] if data.seed is not None and data.seed[0] == mechanism.name else None
    chosen = seed if seed is not None else instance.seed if instance is not None else recorded
    chosen = 0 if chosen is None else check_seed(chosen)
    if instance is not None and instance.seed != chosen:
        raise SpecError(f"seed {chosen} given with an instance at seed {instance.seed}: {mechanism.name}'s geometry is "
                        "drawn from the seed; give one of them")
    if recorded is not None and recorded != chosen:
        raise DataError(f"{data.source}: the data were simulated for {mechanism.name} at seed {recorded} (the file's "
                        f"header), not at seed {chosen}: {mechanism.name}'s geometry is drawn from the seed, so seed "
                        f"{chosen} is another machine; calibrate with seed {recorded} (--seed {recorded}) or give no seed")
    return chosen


def model_parameters(mechanism: Mechanism, model: str = "minimal", seed: int = 0, analysis=None) -> list:
    """The *machine* parameter columns ``[(limb index, Parameter), ...]`` of a model
    measured in the base frame: ``"minimal"`` the truly minimal set per limb
    (:func:`~symcal.rank.true_rank.true_rank`), ``"eq18"`` the paper's Eq. (18) set."""
    from symcal.derive.identifiability import analyze_mechanism
    from symcal.rank.true_rank import true_rank

    if model not in MODELS:
        raise SpecError(f"unknown model {model!r}; use 'minimal' or 'eq18'")
    if model == "eq18":
        return _eq18_columns(mechanism)
    analysis = analysis or analyze_mechanism(mechanism)
    tr = true_rank(mechanism, seed=seed, configs=20, analysis=analysis, exact_dependencies=False)
    return [(i, Parameter.parse(n)) for i, lr in enumerate(tr.limbs) for n in lr.minimal]


__all__ = ["calibrate_measurements", "data_seed", "model_parameters"]
