"""The calibration fit: robust losses on clean data, stages that stop at their evaluation limit,
more clean data never worse than less.

The oracle is the simulated truth: the pose error of the calibrated model against the true machine at
the held-out readings without noise (``CalibrationResult.position_rms_after_true``), or at fresh
sampled configurations."""

import numpy as np
import pytest

import symcal.calibration.fit as F
from symcal import calibration as C
from symcal.numeric.build import build_instance
from symcal.model.mechanisms import catalog_mechanism
from symcal.numeric.sampling import sample_configurations

NOISE_P = 1e-5


@pytest.fixture(scope="module")
def clean_rps():
    """3-RPS with small true errors (error scale 0.1): 40 fitted and 20 held-out simulated poses."""
    cache = {}

    def get(loss):
        if loss not in cache:
            cache[loss] = C.calibrate(catalog_mechanism("3-RPS"), error_scale=0.1, loss=loss)
        return cache[loss]

    return get


@pytest.mark.parametrize("loss", ["soft_l1", "cauchy", "huber"])
def test_robust_loss_on_clean_data_is_as_good_as_the_linear_one(clean_rps, loss):
    """On clean data a robust loss (f_scale = 3 sigma of the stated noise) changes next to nothing: its
    error against the truth is within 2x of the linear fit's, without outliers or warnings.  Before, every
    stage ran with the robust loss from the registration on (residuals of ~1900 sigma, all 'outliers'),
    stopped at 60 evaluations and ended 0.7-1.7 mm off the truth with no warning."""
    linear, robust = clean_rps("linear"), clean_rps(loss)
    print(f"{loss}: {robust.position_rms_after_true * 1e6:.2f} um against the truth, linear "
          f"{linear.position_rms_after_true * 1e6:.2f} um")
    assert linear.position_rms_after_true < 0.5 * NOISE_P
    assert robust.position_rms_after_true <= 2 * linear.position_rms_after_true
    m = robust.fit.metrics
    assert m["loss"] == loss and m["warnings"] == [] and m["outliers"] == []
    assert 0.5 < m["chi2_reduced"] < 2.0
    assert all(c["status"] > 0 for c in robust.convergence if not c["step"].startswith("coarse"))


def test_robust_loss_still_resists_a_blunder(prs_blunder):
    """The robust loss continues from the least-squares fit and still does its job: a 0.5 mm blunder
    (50 sigma) on one pose moves the soft_l1 fit less than the linear one (error against the truth at
    fresh configurations)."""
    mech, inst, truth, bad = prs_blunder
    errs = {loss: _error_vs_truth(inst, truth, C.calibrate_measurements(mech, bad, validation_fraction=0.0,
                                                                          instance=inst, loss=loss))
            for loss in ("linear", "soft_l1")}
    print({k: f"{v * 1e6:.2f} um" for k, v in errs.items()})
    assert errs["soft_l1"] < errs["linear"]


def _error_vs_truth(inst, truth, cal, n=30):
    """Position rms of the calibrated model against the true machine at ``n`` fresh configurations."""
    ts = C.truth_state(truth, inst)
    S = sample_configurations(inst, n, seed=99)
    qs = [[s[k] for s in S] for k in range(n)]
    measured = np.array([inst.measured_values(q) for q in qs])
    Tt, ct = C.measured_poses(inst, measured, ts, starts=qs)
    Tc, cc = C.measured_poses(inst, measured, cal.state(), starts=qs)
    ok = [k for k in range(n) if ct[k] is not None and cc[k] is not None]
    assert len(ok) == n
    return float(np.sqrt(np.mean(np.sum((Tc[ok, :3, 3] - Tt[ok, :3, 3]) ** 2, axis=1))))


def test_a_stage_at_its_evaluation_limit_is_a_warning_that_says_so(monkeypatch):
    """A stage that ends at its evaluation limit (scipy status 0) has not converged: metrics.warnings
    names the stage and non-convergence, and blames neither outliers nor the data."""
    monkeypatch.setattr(F, "MAX_EVALUATIONS", 2)
    monkeypatch.setattr(F, "EVALUATIONS_PER_PARAMETER", 0)
    res = C.calibrate(catalog_mechanism("3-RPS"), error_scale=0.1)
    fine = [c for c in res.convergence if c["step"] == "fine"]
    assert fine and fine[0]["status"] == 0 and fine[0]["evaluations"] == 2
    w = res.fit.metrics["warnings"]
    print(w)
    stages = [x for x in w if "stage did not converge" in x]
    assert any(x.startswith("the fine stage did not converge") and "evaluation limit (2 evaluations)" in x
               for x in stages)
    assert not any(x.startswith("the coarse") for x in stages)  # stopped early by design: a start
    # every other warning names the unfinished fit first among its causes, and none tells to exclude poses
    assert all("did not converge" in x for x in w) and "--reject-outliers" not in " ".join(w)


def test_the_evaluation_limit_grows_with_the_unknowns():
    assert C.evaluation_limit(3) == C.MAX_EVALUATIONS
    assert C.evaluation_limit(100) == 100 * C.EVALUATIONS_PER_PARAMETER > C.MAX_EVALUATIONS


@pytest.mark.parametrize("loss", ["soft_l1", "cauchy"])
def test_serial_robust_loss_on_clean_data_is_as_good_as_the_linear_one(ur5, loss):
    """The serial calibration shares the stages: on clean UR5 data a robust loss is within 2x of the linear
    fit against the true robot at new readings (before: 6.4 mm for soft_l1, 7.4 mm for cauchy, against
    9 um, every stage at its evaluation limit)."""
    import math

    import symcal.serial.model as sm
    from symcal.calibration import calibrate_serial, serial_errors_from_json, simulate_serial
    from symcal.serial.referee import referee_samples

    data, truth = simulate_serial(ur5, 60, seed=1)
    Q = np.clip(referee_samples(ur5, 30, seed=77), -math.pi, math.pi)

    def pose(d):
        frame, probe = (np.array(d[k]["matrix"] if isinstance(d[k], dict) else d[k]) for k in ("measurement_frame", "probe"))
        return frame @ sm.forward_kinematics(ur5, Q, serial_errors_from_json(d["errors"], ur5)) @ probe

    true_T = pose(truth)
    err = {}
    for how in ("linear", loss):
        cal = calibrate_serial(ur5, data, 1e-5, 2e-6, loss=how)
        assert cal.metrics["warnings"] == [] and cal.metrics["outliers"] == []
        T = pose(cal.to_json())
        err[how] = float(np.sqrt(np.mean(np.sum((T[:, :3, 3] - true_T[:, :3, 3]) ** 2, axis=1))))
    print({k: f"{v * 1e6:.2f} um" for k, v in err.items()})
    assert err["linear"] < 2 * NOISE_P and err[loss] <= 2 * err["linear"]


def test_serial_stage_at_its_evaluation_limit_warns(ur5, monkeypatch):
    import symcal.calibration.chain as chain
    import symcal.calibration.serial as S

    monkeypatch.setattr(chain, "MAX_EVALUATIONS", 2)
    monkeypatch.setattr(F, "MAX_EVALUATIONS", 2)
    monkeypatch.setattr(F, "EVALUATIONS_PER_PARAMETER", 0)
    data, _ = S.simulate_serial(ur5, 40, seed=1)
    cal = S.calibrate_serial(ur5, data, 1e-5, 2e-6)
    w = cal.metrics["warnings"]
    assert any(x.startswith("the fine stage did not converge") and "(2 evaluations)" in x for x in w)
    assert all("did not converge" in x for x in w) and "--reject-outliers" not in " ".join(w)


def test_more_clean_data_is_at_least_as_good_as_less():
    """A fit on ten times the clean poses is at least as good against the truth, converges (no stage at its
    evaluation limit) and flags no outliers (3-RPS, 60 and 600 simulated poses, 20 % held out)."""
    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=0)
    err = {}
    for n in (60, 600):
        data, truth = C.simulate_measurements(mech, n, seed=0, instance=inst, pose_selection="random")
        cal = C.calibrate_measurements(mech, data, instance=inst)
        m = cal.metrics
        assert m["outliers"] == [] and m["warnings"] == [] and 0.8 < m["chi2_reduced"] < 1.2
        assert all(c["status"] > 0 for c in cal.convergence if not c["step"].startswith("coarse"))
        err[n] = _error_vs_truth(inst, truth, cal)
    print({n: f"{e * 1e6:.2f} um" for n, e in err.items()})
    assert err[600] <= err[60]
