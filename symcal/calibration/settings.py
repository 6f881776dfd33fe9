"""The calibration's settings: bounds of user input, tuning constants, and the names and format of
calibration.json.  A light module (no numpy): the command line's parser reads the bounds from here.
"""

import math

__all__ = [
    "SINGULAR_W_OVERCONSTRAINED",
    "OFFSET_LENGTH",
    "OFFSET_ANGLE",
    "STRUCT_LENGTH",
    "STRUCT_ANGLE",
    "FRAME_DISTANCE",
    "PROBE_OFFSET",
    "MAX_POSES",
    "MAX_VALIDATION",
    "MAX_VALIDATION_FRACTION",
    "SELECTION_CONFIGS",
    "SELECTION_POSES",
    "ZERO_COLUMN",
    "SELECTION_RTOL",
    "PIVOT_TIE",
    "OUTLIER_TAIL",
    "STRONG_CORRELATION",
    "MAX_ERROR_SCALE",
    "REFINE_PASSES",
    "REFINE_TAIL",
    "LOSSES",
    "ROBUST_SCALE",
    "MODELS",
    "SELECTIONS",
    "PARAMETER_SCALE",
    "FIT_TOL",
    "COARSE_TOL",
    "COARSE_EVALUATIONS",
    "CLOSURE_TOL",
    "MAX_EVALUATIONS",
    "EVALUATIONS_PER_PARAMETER",
    "COMPENSATION_RANGE",
    "COMPENSATION_EVALUATIONS",
    "COMPENSATION_TOL",
    "COMPENSATION_STATIONARY",
    "FAILED_RESIDUAL",
    "FRAME_NAMES",
    "PROBE_NAMES",
    "REGROUPING_NOTE",
    "CALIBRATION_FORMAT",
    "VALIDATION_SEED",
    "VALIDATION_SPLIT",
]

#: Overconstrained (least-squares closure): machine_jacobian refuses W only above this condition number.
SINGULAR_W_OVERCONSTRAINED = 1e12
#: Encoder (joint-variable) offsets of a simulated true machine: magnitude uniform up to these.
OFFSET_LENGTH = 3e-3
OFFSET_ANGLE = math.radians(1.0)
#: Structural errors of a simulated true machine: lengths magnitude uniform in this range; angles up to this.
STRUCT_LENGTH = (1e-4, 5e-4)
STRUCT_ANGLE = math.radians(0.05)
#: Simulated measurement frame: distance of the tracker from the base origin (m).
FRAME_DISTANCE = (2.0, 4.0)
#: Simulated probe offset from the nominal target (m).
PROBE_OFFSET = (0.02, 0.06)
#: Limits of the pose counts (refused up front above these).
MAX_POSES = 500
MAX_VALIDATION = 500
#: Largest accepted validation fraction.
MAX_VALIDATION_FRACTION = 0.5
#: Configurations sampled to decide the truly minimal set of the combined model.
SELECTION_CONFIGS = 30
#: At most this many of the measured poses (evenly spaced in the data) decide it (:func:`selection_sample`).
SELECTION_POSES = 500
#: A stacked column whose norm is below this fraction of the largest column norm is treated as zero.
ZERO_COLUMN = 1e-10
#: Relative threshold of the minimal selection on the column-scaled stack.
SELECTION_RTOL = 1e-8
#: Column pivoting of the selection: residual norms within this fraction of the largest are a tie.
PIVOT_TIE = 1e-6
#: A pose is an outlier when its studentized weighted χ² exceeds the chi-square quantile of this tail probability.
OUTLIER_TAIL = 1e-4
#: Correlations above this magnitude are reported as strongly correlated pairs.
STRONG_CORRELATION = 0.95
#: Largest ``error_scale`` of a simulated machine (:func:`draw_true_errors`).
MAX_ERROR_SCALE = 10.0
#: Passes of :func:`refine_selection` (re-selection of the minimal set at the fitted machine, on a variety).
REFINE_PASSES = 3
#: Tail of the χ² test that accepts a refined fit (:func:`refine_selection`).
REFINE_TAIL = 1e-3
#: Robust losses accepted (``scipy.optimize.least_squares``); ``f_scale`` = :data:`ROBUST_SCALE`.
LOSSES = ("linear", "soft_l1", "huber", "cauchy")
#: ``f_scale`` of a robust loss, in weighted units (the residuals are divided by the stated σ): a
#: residual beyond 3σ of the stated noise is down-weighted, one of clean data mostly not.
ROBUST_SCALE = 3.0
MODELS = ("minimal", "eq18")
SELECTIONS = ("greedy", "random")
#: Typical sizes of the unknowns (``x_scale`` of ``least_squares``: the first trust region is
#: about 100 of these): machine deviations (m, rad), frame and probe increments after registration.
PARAMETER_SCALE = {"machine": 1e-3, "frame": 1e-2, "probe": 1e-2}
#: Tolerances and evaluation cap of every ``least_squares`` stage.
FIT_TOL = 1e-10
#: Tolerance of the coarse step (a start for the fine step: a large-residual problem, stopped early).
COARSE_TOL = 1e-4
COARSE_EVALUATIONS = 8
#: Closure residual at which the forward kinematics of a fit stops (m, rad; far below any measurement noise).
CLOSURE_TOL = 1e-11
#: Evaluation limit of a least-squares stage: this many per unknown, at least :data:`MAX_EVALUATIONS`
#: (:func:`evaluation_limit`); a stage that ends there has not converged (a warning names it).
MAX_EVALUATIONS = 60
EVALUATIONS_PER_PARAMETER = 5
#: Compensation searches actuated values within this distance of home (m or rad, per joint).
COMPENSATION_RANGE = 1.0
#: Evaluations of each ``least_squares`` stage of :func:`compensate` (per target).
COMPENSATION_EVALUATIONS = 50
#: A target of :func:`compensate` with at most as many coordinates as actuated joints is reached
#: when the calibrated model at the returned readings is within this of it (m, and rad for poses).
COMPENSATION_TOL = 1e-9
#: With fewer actuated joints than coordinates: the gradient test of the least-squares optimum
#: (``|J_jᵀ r| ≤ COMPENSATION_STATIONARY |J_j| |r|`` for every actuated joint j: no joint lowers
#: ``|r|²`` by more than 1e-8 of it; least_squares stops at up to 1.4e-5 on noise-level residuals).
COMPENSATION_STATIONARY = 1e-4
#: Residual (weighted units) used for a pose whose closure fails at a trial point.
FAILED_RESIDUAL = 1e6
FRAME_NAMES = ("frame.tx", "frame.ty", "frame.tz", "frame.rx", "frame.ry", "frame.rz")
PROBE_NAMES = ("probe.x", "probe.y", "probe.z", "probe.rx", "probe.ry", "probe.rz")
REGROUPING_NOTE = (
    "The values are those of a truly minimal model: each identified parameter carries, in addition to its own "
    "deviation, the deviations of the dropped parameters it is linearly dependent with (see 'regrouping'), so "
    "individual values need not equal the physical deviations; the predicted poses are what they determine."
)
CALIBRATION_FORMAT = "symcal-calibration/1"
#: The held-out poses: the first of a fixed permutation of the closed poses (recorded in calibration.json).
VALIDATION_SEED = 0
VALIDATION_SPLIT = f"numpy.random.default_rng({VALIDATION_SEED}).permutation of the closed poses, the first held out"
