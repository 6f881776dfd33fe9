"""Calibration from measured poses, one core for parallel mechanisms and serial robots.

The rooms: ``settings`` (bounds, tuning constants), ``measurements`` (the CSV data), ``model`` (the
measurement model: frame, probe, pose or position rows and their Jacobian), ``machine`` and
``closures`` (a parallel mechanism as the machine), ``serial`` (a serial chain as the machine),
``registration``, ``selection`` (parameters and poses), ``fit``, ``statistics``, ``simulate``,
``identify`` (a mechanism's identification), ``result`` (THE result type and calibration.json),
``compensation``, ``study`` (the simulated study), ``text`` and ``report`` (HTML).

The public functions are importable from this package (``from symcal import calibration``);
each is loaded from its module on first use, so that importing :mod:`symcal.calibration.settings`
(the bounds the command line's parser needs) stays light.
"""

_PUBLIC = {
    "identify": ("calibrate_measurements", "data_seed", "model_parameters"),
    "checks": ("MAX_NOISE", "MIN_NOISE", "check_error_scale", "check_noise"),
    "closures": ("close_many_with_errors", "close_with_errors", "measured_poses", "nominal_closures"),
    "compensation": ("compensate",),
    "fit": ("evaluation_limit",),
    "machine": ("least_squares_closure_model", "machine_jacobian", "machine_jacobians"),
    "measurements": ("Measurements", "format_measurements", "read_measurements"),
    "model": ("MachineState", "PoseMeasurement", "PositionMeasurement", "label_name", "label_unit",
              "measurement_model", "nominal_target", "pose_jacobian", "pose_jacobians"),
    "registration": ("register",),
    "result": ("Calibration", "calibration_header", "calibration_seed", "errors_by_limb", "errors_from_json",
               "legacy_fingerprints", "load_calibration", "read_calibration", "recorded_seed", "robot_fingerprint",
               "serial_errors_from_json", "spec_fingerprint", "write_json"),
    "selection": ("ModelSelection", "combined_selection", "greedy_selection", "nominal_is_special", "observability",
                  "on_variety", "pivoted_order", "refine_selection"),
    "serial": ("SerialCalibration", "calibrate_serial", "simulate_serial"),
    "settings": ("CALIBRATION_FORMAT", "EVALUATIONS_PER_PARAMETER", "MAX_EVALUATIONS", "MAX_POSES", "MAX_VALIDATION",
                 "OUTLIER_TAIL", "REGROUPING_NOTE", "STRONG_CORRELATION"),
    "simulate": ("ball_joint_offsets", "draw_true_errors", "simulate_measurements", "truth_state"),
    "statistics": ("CHI2_WARNING", "fit_warnings", "flag_outliers", "held_out_outliers", "prediction_chi2",
                   "restore_consistent", "studentized_outliers"),
    "study": ("CalibrationResult", "calibrate"),
    "text": ("format_calibration", "format_result", "format_serial_calibration", "refinement_line"),
    "symcal.runtime.so3": ("rotation_vector", "rotation_vectors"),
}
_HOME = {name: module for module, names in _PUBLIC.items() for name in names}

__all__ = sorted(_HOME)


def __getattr__(name):
    if name in _HOME:
        import importlib

        module = _HOME[name]
        return getattr(importlib.import_module(module if "." in module else f"symcal.calibration.{module}"), name)
    raise AttributeError(f"module 'symcal.calibration' has no attribute {name!r}")
