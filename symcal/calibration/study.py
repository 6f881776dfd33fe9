"""The simulated calibration study (the ``calibrate --simulate`` path): :func:`simulate_measurements`
then :func:`calibrate_measurements`, compared with the truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields

import numpy as np

from symcal.calibration.checks import _check_int, check_noise
from symcal.calibration.closures import measured_poses
from symcal.calibration.identify import _check_eq18_defined, calibrate_measurements
from symcal.calibration.model import _pose_difference
from symcal.calibration.result import _clean, errors_from_json
from symcal.calibration.settings import MAX_POSES, MAX_VALIDATION, MODELS, SELECTIONS
from symcal.calibration.simulate import simulate_measurements, truth_state
from symcal.calibration.statistics import _rms
from symcal.errors import DataError, SpecError
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter
from symcal.numeric.instance import Instance
from symcal.numeric.build import build_instance


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate` (lengths in metres, angles in radians).

    rms values are ``sqrt(mean ||δ||²)`` over the held-out poses against their
    (noisy) measurements; the ``*_true`` values compare the calibrated model with
    the noise-free true poses (available only in simulation).  ``orientation_*``
    is None when only positions are measured.  ``parameters`` lists every
    identified machine value (``limb`` is ``"L1"``…) with the true deviation of
    the same name (not comparable one by one for regrouped values).
    """

    mechanism: str
    model: str
    seed: int
    n_poses: int
    n_validation: int
    n_parameters: int
    position_only: bool
    pose_selection: str
    position_noise: float
    orientation_noise: float
    position_rms_before: float
    position_rms_after: float
    orientation_rms_before: float | None
    orientation_rms_after: float | None
    position_rms_after_true: float
    orientation_rms_after_true: float | None
    iterations: dict
    condition_number: float
    singular_values: list
    observability: dict
    convergence: list
    parameters: list
    dropped: list = field(default_factory=list)
    validation_errors_before: list = field(repr=False, default_factory=list)
    validation_errors_after: list = field(repr=False, default_factory=list)
    seconds: float = 0.0
    skipped: list = field(default_factory=list)
    calibration: dict = field(repr=False, default_factory=dict)

    #: The :class:`Calibration` itself (for the HTML report and ``emit --calibration``); not in the JSON,
    #: whose ``calibration`` key holds its :meth:`Calibration.to_json`.
    fit: object = field(repr=False, compare=False, default=None)

    def to_json(self) -> dict:
        return _clean({f.name: getattr(self, f.name) for f in fields(self) if f.name != "fit"})



def _against_truth(inst: Instance, data, truth: dict, cal) -> tuple:
    """The calibrated model against the noise-free truth on the held-out poses: ``(pose differences (n, 6),
    identified values with the true deviation of the same name)``."""
    ts = truth_state(truth, inst)
    idx = [r - 1 for r in cal.poses["held_out"]]
    measured = inst.measured_from_readings(data.readings[idx])
    Tt, ct = measured_poses(inst, measured, ts)
    Tc, cc = measured_poses(inst, measured, cal.state(), starts=[None if c is None else list(c.q) for c in ct])
    et = np.array([_pose_difference(Tc[j], Tt[j][:3, 3], Tt[j][:3, :3]) for j in range(len(idx))
                   if ct[j] is not None and cc[j] is not None]).reshape(-1, 6)
    true_err = errors_from_json(truth["errors"], inst)
    params = [dict(p, identified=p["value"], true=float(true_err[int(p["limb"][1:]) - 1].get(
        Parameter.parse(p["parameter"]).nominal_name, 0.0))) for p in cal.parameters]
    return et, params


# longer than 80 lines by its docstring (the parameters of the study): the body is the checks and three steps
def calibrate(
    mechanism: Mechanism,
    seed: int = 0,
    n_poses: int = 40,
    n_validation: int = 20,
    noise_position: float = 1e-5,
    noise_orientation: float = 2e-6,
    position_only: bool = False,
    model: str = "minimal",
    pose_selection: str = "greedy",
    loss: str = "linear",
    progress=None,
    error_scale: float = 1.0,
    reject_outliers: bool = False,
) -> CalibrationResult:
    """Simulated calibration study: :func:`simulate_measurements` then
    :func:`calibrate_measurements` (the same code path as real data), with the
    truth for comparison.

    Parameters
    ----------
    mechanism : Mechanism
    seed : int
        Picks the instance, the true machine, the poses and the noise.
    n_poses, n_validation : int
        Measurement and held-out poses (at most :data:`MAX_POSES` / :data:`MAX_VALIDATION`).
    noise_position, noise_orientation : float
        Per-axis standard deviations of the measurement noise (m, rad).
    position_only : bool
    model : {"minimal", "eq18"}
    pose_selection : {"greedy", "random"}
    loss : str
    progress : callable, optional
    error_scale : float
        Multiplies the simulated machine's deviations (:func:`draw_true_errors`; default 1).
    reject_outliers : bool
        As in :func:`calibrate_measurements`.

    Raises
    ------
    SpecError
        On bad input (counts out of range, unknown model, negative noise).
    """
    t0 = time.perf_counter()
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"calibrate needs a mechanism, got {type(mechanism).__name__}")
    if model not in MODELS:
        raise SpecError(f"unknown model {model!r}; use 'minimal' or 'eq18'")
    _check_eq18_defined(mechanism, model)
    if pose_selection not in SELECTIONS:
        raise SpecError(f"unknown pose_selection {pose_selection!r}; use 'greedy' or 'random'")
    seed = _check_int("seed", seed, 0)
    n_poses = _check_int("n_poses", n_poses, 1, MAX_POSES)
    n_validation = _check_int("n_validation", n_validation, 1, MAX_VALIDATION)
    sp_ = check_noise("noise_position", noise_position)
    so_ = check_noise("noise_orientation", noise_orientation)
    inst = build_instance(mechanism, seed=seed)
    total = n_poses + n_validation
    data, truth = simulate_measurements(mechanism, total, seed=seed, noise_position=sp_, noise_orientation=so_,
                                        position_only=position_only, pose_selection=pose_selection, instance=inst,
                                        progress=progress, error_scale=error_scale)
    try:
        cal = calibrate_measurements(mechanism, data, sp_, so_, n_validation=n_validation, loss=loss,
                                     model=model, seed=seed, instance=inst, progress=progress,
                                     reject_outliers=reject_outliers)
    except DataError as exc:
        raise SpecError(f"n_poses = {n_poses}: {str(exc).split(': ', 1)[-1]}") from None
    cal.simulation = {"seed": seed, "n_poses": n_poses, "n_validation": n_validation, "noise_position": sp_,
                      "noise_orientation": so_, "position_only": bool(position_only), "pose_selection": pose_selection,
                      "instance_seed": seed, "error_scale": truth["error_scale"]}
    et, params = _against_truth(inst, data, truth, cal)
    m = cal.metrics
    it = {c["step"].split(" ")[0]: c["evaluations"] for c in cal.convergence}
    if any(c["step"] == "refine" for c in cal.convergence):
        it["refine"] = sum(c["evaluations"] for c in cal.convergence if c["step"] == "refine")
    return CalibrationResult(
        mechanism=mechanism.name, model=model, seed=seed, n_poses=m["fit_poses"], n_validation=m["held_out_poses"],
        n_parameters=m["parameters"], position_only=bool(position_only), pose_selection=pose_selection,
        position_noise=sp_, orientation_noise=so_,
        position_rms_before=m["position_rms_before"], position_rms_after=m["position_rms_after"],
        orientation_rms_before=m["orientation_rms_before"], orientation_rms_after=m["orientation_rms_after"],
        position_rms_after_true=_rms(et, slice(0, 3)),
        orientation_rms_after_true=None if position_only else _rms(et, slice(3, 6)),
        iterations={"coarse": it.get("coarse", 0), "fine": it.get("fine", 0),
                    **({"refine": it["refine"]} if "refine" in it else {})}, condition_number=m["condition_number"],
        singular_values=cal.singular_values, observability=truth["observability"], convergence=cal.convergence,
        parameters=params, dropped=cal.dropped,
        validation_errors_before=cal.residuals["held_out_before"], validation_errors_after=cal.residuals["held_out_after"],
        seconds=time.perf_counter() - t0, skipped=cal.poses["skipped"], calibration=cal.to_json(), fit=cal,
    )


__all__ = ["CalibrationResult", "calibrate"]
