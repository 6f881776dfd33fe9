"""Calibration from measurement files: CSV format and errors, simulate -> calibrate -> compensate
round trips, outliers and failed closures, calibration.json, the CLI."""

import io
import json

import numpy as np
from scipy.stats import chi2
import pytest
from helpers import ROOT

from symcal import calibration as C
from symcal.cli.app import main
from symcal.errors import DataError, SingularError, SpecError
from symcal.numeric.build import build_instance
from symcal.model.mechanisms import catalog_mechanism
from symcal.calibration.measurements import Measurements, format_measurements, quaternions_from_rotations, read_measurements
from symcal.numeric.sampling import sample_configurations
from symcal.targets import resolve

NOISE_P, NOISE_O = 1e-5, 2e-6
# Targets of the round trips: built-in mechanisms (random instances) and every given-geometry example
# spec (by path); the poses are enough for the combined minimal set.  The examples take 100 full poses:
# with 60, the tripods' held-out set holds greedy (extreme) poses whose orientation the fitted parameters
# predict only to ~11 urad (J cov J^T; measured on examples/tripod_rps.toml), an honest miss of 3x noise;
# the 6-PUS takes 150 (with 100, two held-out poses are predicted to 11-12 urad: 6.8 urad held-out rms).
EXAMPLES = ("examples/tripod_rps.toml", "examples/tripod_rps_axes.toml", "examples/tripod_prs.toml",
            "examples/hexapod_ups.toml", "examples/hexapod_pus.toml", "examples/hexapod_rus.toml")
TARGETS = {"3-RPS": (60, 120), "3-PRS": (60, 120), "6-UPS": (100, 120),
           **{e: (150 if "pus" in e else 100, 120) for e in EXAMPLES}}  # poses: full pose, position only


def _target(name):
    """A built-in mechanism, or a given-geometry example spec by its path in the repository."""
    return resolve(str(ROOT / name)) if name.endswith(".toml") else catalog_mechanism(name)


# --------------------------------------------------------------------------------------
# the CSV reader
# --------------------------------------------------------------------------------------

GOOD = "# comment\nq1,q2,q3,x,y,z,qw,qx,qy,qz,temp\n" \
       "0.1,0.2,0.3,1,2,3,1,0,0,0,20\n" \
       "0.2,0.2,0.3,1,2,3,0,1,0,0,21\n"


def read(text, **kw):
    return read_measurements(io.StringIO(text), n_actuated=3, source="d.csv", **kw)


def test_reader_good_file():
    m = read(GOOD)
    assert m.n_poses == 2 and not m.position_only and m.rows == (3, 4)
    assert m.notes == ("ignored column: temp",)
    assert read(GOOD, position_only=True).position_only
    mm = read(GOOD, length_unit="mm", prismatic=[True, False, False])
    assert np.allclose(mm.positions[0], [1e-3, 2e-3, 3e-3]) and np.isclose(mm.readings[0, 0], 1e-4)
    assert mm.readings[0, 1] == 0.2  # a revolute reading stays in radians


@pytest.mark.parametrize(
    "text, where, what",
    [
        ("q1,q2,x,y,z\n1,2,3,4,5\n", "row 1, column q3", "missing column"),
        ("q1,q2,q3,x,y,z\n1,2,nan,4,5,6\n", "row 2, column q3", "not a finite number"),
        ("q1,q2,q3,x,y,z\n1,2,abc,4,5,6\n", "row 2, column q3", "not a number"),
        ("q1,q2,q3,x,y,z,qw,qx,qy,qz\n1,2,3,4,5,6,1,0.1,0,0\n", "row 2, column qw..qz", "not unit"),
        ("q1,q2,q3,x,y,z\n1,2,3,4,5,6\n#c\n1,2,3,4,5,7\n", "row 4, column q1..q3", "duplicated pose: the same readings as row 2"),
        ("q1,q2,q3,x,y,z,qw\n1,2,3,4,5,6,1\n", "row 1, column qx", "all four columns"),
        ("q1,q2,q3,x,y,z\n", "d.csv", "no data rows"),
        ("q1,q2,q3,x,y,z\n1,2,3\n", "row 2", "fields"),
        ("q1,q2,q3,y,z\n1,2,3,5,6\n", "row 1, column x", "missing column x"),
        ("q1,q2,q3,x,y,z\n1,2,3,inf,5,6\n", "row 2, column x", "not a finite number"),
        ("q1,q2,q3,x,y,z\n1,,3,4,5,6\n", "row 2, column q2", "not a number"),
        ("q1,q2,q3,x,y,z,qw,qx,qy,qz\n1,2,3,4,5,6,1,nan,0,0\n", "row 2, column qx", "not a finite number"),
        ("q1,q2,q3,x,y,z,qw,qx,qy,qz\n1,2,3,4,5,6,0,0,0,0\n", "row 2, column qw..qz", "not unit"),
        ("q1,q2,q3,x,x,y,z\n1,2,3,4,4,5,6\n", "row 1, column x", "twice"),
        # float() reads digit grouping; a data file with it is more likely two numbers run together
        ("q1,q2,q3,x,y,z\n1,2,3,1_000,5,6\n", "row 2, column x", "not a plain decimal number: '1_000'"),
        ("q1,q2,q3,x,y,z\n1,2,3,1e400,5,6\n", "row 2, column x", "not a finite number"),
        ("q1;q2;q3;x;y;z\n1;2;3;4;5;6\n", "row 1, column q1", "no commas but ';'"),
        ("q1\tq2\tq3\tx\ty\tz\n1\t2\t3\t4\t5\t6\n", "row 1, column q1", "no commas but '\\t'"),
        # the csv module's field limit: "internal error: Error: field larger than field limit (131072)"
        ("q1,q2,q3,x,y,z\n1,2,3,4,5,6\n1,2," + "7" * 140_000 + ",4,5,6\n", "row 3", "a field longer than 131,072"),
        ("q1,q2,q3,x,y," + "z" * 140_000 + "\n1,2,3,4,5,6\n", "row 1", "a field longer than 131,072"),
    ],
)
def test_reader_errors(text, where, what):
    with pytest.raises(DataError) as exc:
        read(text)
    msg = str(exc.value)
    assert msg.startswith("d.csv") and where in msg and what in msg and "\n" not in msg


def test_reader_number_forms_and_byte_order_mark(tmp_path):
    """Every decimal form a CSV writer produces reads exactly; a spreadsheet's UTF-8 byte-order
    mark (Excel's "CSV UTF-8") is not part of the first column's name, from a path or a stream."""
    text = "q1,q2,q3,x,y,z\n1e-3,.5,-0.,+2,1E+2,7\n"
    m = read(text)
    assert m.readings[0].tolist() == [1e-3, 0.5, 0.0] and m.positions[0].tolist() == [2.0, 100.0, 7.0]
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD.encode("utf-8"))
    a, b = read_measurements(path, n_actuated=3), read(GOOD)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.quaternions, b.quaternions)
    assert read("\ufeff" + GOOD).rows == b.rows


def test_format_reads_back():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    m = Measurements(rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), q, "x")
    back = read(format_measurements(m, ["hello"]))
    assert np.array_equal(back.readings, m.readings) and np.array_equal(back.positions, m.positions)
    assert np.array_equal(back.quaternions, m.quaternions)


# --------------------------------------------------------------------------------------
# round trips: simulate -> CSV -> calibrate -> compensate through the true machine
# --------------------------------------------------------------------------------------

def _round_trip(name, position_only, tmp_path_factory):
    mech = _target(name)
    inst = build_instance(mech, seed=0)
    n = TARGETS[name][1 if position_only else 0]
    data, truth = C.simulate_measurements(mech, n, seed=0, noise_position=NOISE_P, noise_orientation=NOISE_O,
                                          position_only=position_only, instance=inst)
    path = tmp_path_factory.mktemp("rt") / "data.csv"
    path.write_text(format_measurements(data), encoding="utf-8")
    back = read_measurements(path, inst.n_measured)
    cal = C.calibrate_measurements(mech, back, NOISE_P, NOISE_O, instance=inst)
    return mech, inst, truth, cal, data


@pytest.fixture(scope="module")
def trips(tmp_path_factory):
    cache = {}

    def get(name, position_only, with_data=False):
        key = (name, position_only)
        if key not in cache:
            cache[key] = _round_trip(name, position_only, tmp_path_factory)
        return cache[key] if with_data else cache[key][:4]

    return get


@pytest.mark.parametrize("position_only", [False, True], ids=["full", "position"])
@pytest.mark.parametrize("name", list(TARGETS))
def test_round_trip_heldout(trips, name, position_only):
    mech, inst, truth, cal = trips(name, position_only)
    m = cal.metrics
    print(f"{name} {'position' if position_only else 'full'}: {m['parameters']} parameters, held-out position rms "
          f"{m['position_rms_before']:.3g} -> {m['position_rms_after']:.3g} m, orientation "
          f"{m['orientation_rms_before']} -> {m['orientation_rms_after']}")
    assert m["held_out_poses"] >= 5 and not cal.poses["skipped"]
    assert m["position_rms_after"] <= 3 * NOISE_P
    assert m["position_rms_before"] >= 10 * m["position_rms_after"]
    if position_only:
        assert m["orientation_rms_after"] is None
    else:
        assert m["orientation_rms_after"] <= 3 * NOISE_O
        assert m["orientation_rms_before"] >= 10 * m["orientation_rms_after"]
    assert np.isfinite(m["condition_number"]) and 0.5 < m["chi2_reduced"] < 2.0
    assert all(p["std"] > 0 and np.isfinite(p["std"]) for p in cal.parameters)


def noise_free(inst, truth, data):
    """The same poses measured without noise (the true machine's poses at the same readings)."""
    measured = inst.measured_from_readings(data.readings)
    starts = [list(c.q) for c in C.nominal_closures(inst, measured)]
    T, cfgs = C.measured_poses(inst, measured, C.truth_state(truth, inst), starts=starts)
    assert all(c is not None for c in cfgs)
    quats = None if data.position_only else quaternions_from_rotations(T[:, :3, :3])
    return Measurements(data.readings, T[:, :3, 3], quats, data.source, data.rows)


@pytest.fixture(scope="module")
def exact_trips(trips):
    """The calibration of the noise-free measurements of each round trip: the true values of the
    regrouped parameters of the nonlinear model (a first-order regrouping of the true deviations is off
    by second-order terms larger than the smallest standard deviations)."""
    cache = {}

    def get(name, position_only):
        key = (name, position_only)
        if key not in cache:
            mech, inst, truth, cal, data = trips(name, position_only, with_data=True)
            cache[key] = C.calibrate_measurements(mech, noise_free(inst, truth, data), NOISE_P, NOISE_O, instance=inst)
        return cache[key]

    return get


@pytest.mark.parametrize("position_only", [False, True], ids=["full", "position"])
@pytest.mark.parametrize("name", list(TARGETS))
def test_round_trip_identified_values_within_their_std(trips, exact_trips, name, position_only):
    """(identified − true) / std is compatible with N(0, 1): the stated standard deviations are honest and
    the model holds the true machine.  The true regrouped values are those the same model identifies from
    noise-free measurements of the same poses; that fit leaves no model error."""
    mech, inst, truth, cal = trips(name, position_only)
    exact = exact_trips(name, position_only)
    m = exact.metrics
    # the noise-free fit leaves a model error far below the noise (measured: at most 0.02 sigma in position and
    # 0.13 sigma in orientation, 6-UPS and examples/hexapod_pus.toml: second-order terms), so it is the truth
    assert m["fit_position_rms_after"] < 0.2 * NOISE_P and (position_only or m["fit_orientation_rms_after"] < 0.2 * NOISE_O)
    assert [p["name"] for p in exact.parameters] == [p["name"] for p in cal.parameters]
    target = {p["name"]: p["value"] for p in exact.parameters}
    z = np.array([(p["value"] - target[p["name"]]) / p["std"] for p in cal.parameters])
    n = len(z)
    print(f"{name} {'position' if position_only else 'full'}: {n} values, z mean {z.mean():+.2f}, "
          f"rms {np.sqrt(np.mean(z ** 2)):.2f}, max |z| {np.abs(z).max():.2f}")
    # each z is N(0, 1): no |z| above 4.5 (tail 7e-6 each, below 1e-3 for all of them together).  Jointly, the
    # differences are N(0, covariance): their Mahalanobis square is chi-square with n degrees of freedom (a mean
    # of z**2 alone is no test: the regrouped values are strongly correlated, so it spreads far more than 2/n)
    assert np.abs(z).max() < 4.5
    d = np.array([p["value"] - target[p["name"]] for p in cal.parameters])
    m2 = float(d @ np.linalg.solve(cal.covariance, d))
    lo, hi = chi2.ppf(1e-4, n), chi2.ppf(1 - 1e-4, n)
    print(f"  Mahalanobis square {m2:.1f} for {n} values (chi-square 1e-4 quantiles {lo:.1f}, {hi:.1f})")
    if name == "examples/hexapod_rus.toml" and position_only:
        # measured 656 against the 1e-4 quantile 133, while every single |z| <= 2.1; one direction of the
        # covariance (std 2.5e-6) gives 430 of it.  The fit is nonlinear beyond first order at this noise: the
        # position-only 6-RUS has combinations with std up to 0.13, the noise moves the fit that far along them,
        # and the model's second-order terms carry that into the well-determined directions.  The excess
        # vanishes as the noise does (test_round_trip_nonlinear_excess_vanishes_with_the_noise): the first-order
        # covariance holds for smaller noise, not at 10 um position-only for this machine.
        assert m2 > hi
        pytest.xfail(f"hexapod_rus position-only: Mahalanobis square {m2:.0f} > {hi:.0f} at 10 um (second-order: "
                     f"within chi-square at a tenth of the noise)")
    assert lo < m2 < hi


def test_round_trip_nonlinear_excess_vanishes_with_the_noise():
    """The hexapod_rus position-only excess of the Mahalanobis square (xfail above) is the fit's second-order
    (nonlinear) effect, not a wrong covariance: with a tenth of the noise (simulated and weighted), the same
    round trip against its noise-free fit is within the chi-square quantiles.  Measured: 656 at the noise,
    95 at a tenth, 86 at a hundredth, for 78 values (1e-4 quantiles 39.8 and 133.2)."""
    name, scale = "examples/hexapod_rus.toml", 0.1
    mech = _target(name)
    inst = build_instance(mech, seed=0)
    data, truth = C.simulate_measurements(mech, TARGETS[name][1], seed=0, noise_position=NOISE_P * scale,
                                          noise_orientation=NOISE_O * scale, position_only=True, instance=inst)
    cal = C.calibrate_measurements(mech, data, NOISE_P * scale, NOISE_O * scale, instance=inst)
    exact = C.calibrate_measurements(mech, noise_free(inst, truth, data), NOISE_P * scale, NOISE_O * scale,
                                     instance=inst)
    assert [p["name"] for p in exact.parameters] == [p["name"] for p in cal.parameters]
    target = {p["name"]: p["value"] for p in exact.parameters}
    d = np.array([p["value"] - target[p["name"]] for p in cal.parameters])
    m2 = float(d @ np.linalg.solve(cal.covariance, d))
    n = len(d)
    assert chi2.ppf(1e-4, n) < m2 < chi2.ppf(1 - 1e-4, n)


@pytest.mark.parametrize("name", list(TARGETS))
def test_round_trip_compensation(trips, name):
    """Compensated targets (new poses of the true machine, measurement frame) put through the true machine."""
    mech, inst, truth, cal = trips(name, False)
    ts = C.truth_state(json.loads(json.dumps(truth)), inst)
    S = sample_configurations(inst, 10, seed=99)
    qs = [[s[k] for s in S] for k in range(10)]
    targets, cfgs = C.measured_poses(inst, np.array([inst.measured_values(q) for q in qs]), ts, starts=qs)
    keep = [k for k, c in enumerate(cfgs) if c is not None]  # poses the true machine closes at
    assert len(keep) >= 6
    qs, targets = [qs[k] for k in keep], targets[keep]
    readings, info = C.compensate(inst, json.loads(json.dumps(cal.to_json())), targets, return_info=True)
    ok = info["ok"]
    # a target whose closure Newton fails is flagged (NaN readings, ok False), never a wrong number
    assert np.all(np.isfinite(readings[ok])) and np.all(np.isnan(readings[~ok]))
    assert ok.sum() >= 0.8 * len(ok)
    qs, targets, readings = [q for q, o in zip(qs, ok) if o], targets[ok], readings[ok]
    reached, _ = C.measured_poses(inst, inst.measured_from_readings(readings), ts, starts=qs)
    dp = np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1)
    do = np.array([np.linalg.norm(C.rotation_vector(reached[k, :3, :3] @ targets[k, :3, :3].T)) for k in range(len(qs))])
    # uncompensated: the nominal readings of the target configurations
    raw, _ = C.measured_poses(inst, np.array([inst.measured_values(q) for q in qs]),
                              C.MachineState(ts.errors, ts.frame, ts.probe), starts=qs)
    nominal, _ = C.measured_poses(inst, np.array([inst.measured_values(q) for q in qs]),
                                  C.MachineState([{} for _ in inst.limbs], ts.frame, ts.probe), starts=qs)
    before = np.sqrt(np.mean(np.sum((raw[:, :3, 3] - nominal[:, :3, 3]) ** 2, axis=1)))
    rp, ro = np.sqrt(np.mean(dp ** 2)), np.sqrt(np.mean(do ** 2))
    print(f"{name}: {len(qs)} of {len(ok)} targets compensated, reached with rms {rp:.3g} m, {ro:.3g} rad "
          f"(machine errors {before:.3g} m)")
    assert rp <= 3 * NOISE_P and ro <= 3 * NOISE_O
    assert before >= 10 * rp


def test_compensation_position_targets(trips):
    mech, inst, truth, cal = trips("3-RPS", True)
    ts = C.truth_state(truth, inst)
    S = sample_configurations(inst, 5, seed=98)
    qs = [[s[k] for s in S] for k in range(5)]
    targets, _ = C.measured_poses(inst, np.array([inst.measured_values(q) for q in qs]), ts, starts=qs)
    readings, info = C.compensate(inst, cal, targets[:, :3, 3], return_info=True)
    assert info["ok"].all()
    reached, _ = C.measured_poses(inst, inst.measured_from_readings(readings), ts, starts=qs)
    assert np.sqrt(np.mean(np.sum((reached[:, :3, 3] - targets[:, :3, 3]) ** 2, axis=1))) <= 3 * NOISE_P


# --------------------------------------------------------------------------------------
# the combined model, outliers, failed closures, too few poses
# --------------------------------------------------------------------------------------

def test_combined_minimal_set_is_full_rank_and_gauge_free(trips):
    mech, inst, truth, cal = trips("3-RPS", False)
    names = {p["name"] for p in cal.parameters}
    # the frame and the probe are kept whole; six base-side and six platform-side combinations are dropped
    assert all(v is not None for v in cal.frame_std) and all(v is not None for v in cal.probe_std)
    assert cal.metrics["parameters"] == len(names) + 12
    assert cal.metrics["condition_number"] < 1e6
    assert not names & set(cal.dropped)


def test_outlier_flagged_and_excluded_on_request(prs_blunder):
    mech, inst, _, bad = prs_blunder  # a 0.5 mm blunder (50 sigma) on the sixth row
    cal = C.calibrate_measurements(mech, bad, validation_fraction=0.0, instance=inst)
    assert [o["row"] for o in cal.metrics["outliers"]] == [6] and cal.poses["excluded"] == []
    cal2 = C.calibrate_measurements(mech, bad, validation_fraction=0.0, instance=inst, reject_outliers=True)
    assert cal2.poses["excluded"] == [6]
    assert cal2.metrics["fit_position_rms_after"] < cal.metrics["fit_position_rms_after"] / 3
    robust = C.calibrate_measurements(mech, bad, validation_fraction=0.0, instance=inst, loss="soft_l1")
    assert robust.metrics["loss"] == "soft_l1"


def test_gross_blunder_warns_that_the_calibration_is_not_usable():
    """One point measured 1 m off (10^5 sigma) spoils the least-squares fit: the calibrated model
    predicts the held-out poses worse than the nominal one.  metrics.warnings says so, naming the
    flagged rows (the blunder's among them) and the way out; excluding the outliers gives a
    calibration at the noise with no warning; clean data give none."""
    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=0)
    data, _ = C.simulate_measurements(mech, 60, seed=0, instance=inst)
    clean = C.calibrate_measurements(mech, data, instance=inst)
    assert clean.metrics["warnings"] == [] and clean.metrics["position_rms_after"] < 3 * NOISE_P
    k = next(k for k, r in enumerate(data.rows) if r not in clean.poses["held_out"])  # a fitted pose (same split)
    pos = data.positions.copy()
    pos[k] += [1.0, 0.0, 0.0]
    bad = Measurements(data.readings, pos, data.quaternions, "blunder.csv", data.rows)
    cal = C.calibrate_measurements(mech, bad, instance=inst)
    row = data.rows[k]
    assert row not in cal.poses["held_out"]
    assert cal.metrics["chi2_reduced"] > C.CHI2_WARNING  # the premise: the residuals, not the data, are measured
    assert cal.metrics["warnings"]
    for w in cal.metrics["warnings"]:
        assert "do not use it" in w and "--reject-outliers" in w and "WARNING: " + w in C.format_calibration(cal)
        assert row in [o["row"] for o in cal.metrics["outliers"]] and f" {row}," in w.split("flagged at row")[1] + ","
    worse = cal.metrics["position_rms_after"] > cal.metrics["position_rms_before"]
    assert worse == any("worse than the nominal one" in w for w in cal.metrics["warnings"])
    fixed = C.calibrate_measurements(mech, bad, instance=inst, reject_outliers=True)
    assert len(cal.metrics["outliers"]) > 1  # the fit that followed the blunder flags good poses too ...
    assert fixed.poses["excluded"] == [row] and fixed.metrics["warnings"] == []  # ... which come back
    assert [o["row"] for o in fixed.metrics["outliers"]] == [row]
    assert fixed.metrics["position_rms_after"] < 3 * NOISE_P
    assert [c["step"] for c in fixed.convergence][-4:] == [
        "registration (outliers excluded)", "coarse (outliers excluded)", "fine (outliers excluded)",
        "fine (consistent poses restored)"]
    # independent path, without held-out poses: the fit of the data whose blunder row was never read
    fixed0 = C.calibrate_measurements(mech, bad, instance=inst, reject_outliers=True, validation_fraction=0.0)
    keep = np.arange(len(data.rows)) != k
    sans = C.calibrate_measurements(mech, Measurements(data.readings[keep], data.positions[keep], data.quaternions[keep],
                                                       "sans.csv", tuple(np.array(data.rows)[keep].tolist())),
                                    instance=inst, validation_fraction=0.0)
    assert fixed0.poses["excluded"] == [row]
    assert [p["name"] for p in sans.parameters] == [p["name"] for p in fixed0.parameters]
    for p, q in zip(fixed0.parameters, sans.parameters):
        assert abs(p["value"] - q["value"]) <= 1e-3 * q["std"]
    from symcal.emit.report import render_report

    page = render_report(cal)
    assert page.count('<p class="warning"><strong>Warning:</strong> ') == len(cal.metrics["warnings"])
    assert "(--reject-outliers" in page


def test_absurd_measured_value_is_a_data_error_not_a_traceback():
    """A finite but absurd coordinate (1e100 m, 1e308 m) stops at the registration with one line
    (no Python warning from scipy's align_vectors); a point 1 km off makes the coarse stage move
    the machine so far that poses no longer close: the message names the stage and the rows."""
    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=0)
    data, _ = C.simulate_measurements(mech, 40, seed=0, instance=inst)
    import warnings

    for value in (1e100, 1e308):
        pos = data.positions.copy()
        pos[1, 0] = value
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(DataError, match=r"span no plane .* largest \|x, y, z\| 1e\+(100|308) m"):
                C.calibrate_measurements(mech, Measurements(data.readings, pos, data.quaternions, "a.csv", data.rows),
                                         instance=inst)
    pos = data.positions.copy()
    pos[1, 0] += 1000.0
    with pytest.raises(SingularError) as exc:
        C.calibrate_measurements(mech, Measurements(data.readings, pos, data.quaternions, "a.csv", data.rows),
                                 instance=inst)
    msg = str(exc.value)
    assert "do not close under the start model of the" in msg and "stage (row" in msg and "gross errors" in msg


def test_pose_whose_closure_fails_is_skipped():
    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=0)
    data, _ = C.simulate_measurements(mech, 30, seed=0, instance=inst)
    r = data.readings.copy()
    r[3] = [50.0, -40.0, 30.0]  # far outside the workspace: the closure fails
    cal = C.calibrate_measurements(mech, Measurements(r, data.positions, data.quaternions, "x.csv", data.rows),
                                   instance=inst)
    assert cal.poses["skipped"] == [4]
    assert cal.metrics["position_rms_after"] <= 3 * NOISE_P


def test_too_few_poses_says_how_many():
    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=0)
    data, _ = C.simulate_measurements(mech, 6, seed=0, instance=inst)
    with pytest.raises(DataError) as exc:
        C.calibrate_measurements(mech, data, validation_fraction=0.0, instance=inst)
    msg = str(exc.value)
    assert "6 usable poses for 39 parameters" in msg and "at least 8 poses are needed" in msg


def test_calibration_json_keys_and_determinism(trips):
    mech, inst, truth, cal = trips("3-PRS", False)
    d = cal.to_json()
    for key in ("format", "symcal_version", "spec", "data", "units", "position_only", "noise", "parameters", "errors",
                "measurement_frame", "probe", "metrics", "regrouping_note", "regrouping", "dropped",
                "singular_values", "convergence"):
        assert key in d
    assert d["spec"]["name"] == "3-PRS" and d["spec"]["hash"].startswith("sha256:")
    p = d["parameters"][0]
    assert set(p) == {"name", "limb", "parameter", "value", "std", "unit"} and p["name"] == f"{p['limb']}.{p['parameter']}"
    assert set(d["errors"]) == {"L1", "L2", "L3"}
    assert np.array(d["measurement_frame"]["matrix"]).shape == (4, 4) and np.array(d["probe"]["matrix"]).shape == (4, 4)
    for k in ("position_rms_before", "position_rms_after", "condition_number", "strongly_correlated", "outliers"):
        assert k in d["metrics"]
    # the seed and the settings are recorded (added keys) ...
    assert d["seed"] == 0 and d["settings"]["seed"] == 0 and "simulation" not in d
    st = d["settings"]
    assert st["validation_fraction"] == 0.2 and st["loss"] == "linear" and st["model"] == "minimal"
    assert st["reject_outliers"] is False and "permutation" in st["validation_split"]
    # ... and reproduce the calibration: the same data with exactly the recorded settings
    kw = {k: st[k] for k in ("validation_fraction", "n_validation", "reject_outliers", "loss", "model", "seed")}
    again = C.calibrate_measurements(mech, _reread(cal, inst), d["noise"]["position"], d["noise"]["orientation"],
                                     instance=build_instance(mech, seed=st["seed"]), **kw)
    assert json.dumps(again.to_json()) == json.dumps(_with_source(d, again.source))


def test_simulated_calibration_records_the_simulation():
    mech = catalog_mechanism("3-RPS")
    res = C.calibrate(mech, seed=3, n_poses=30, n_validation=8, position_only=True)
    d = res.calibration
    assert d["seed"] == 3 and d["settings"]["n_validation"] == 8
    assert d["simulation"] == {"seed": 3, "n_poses": 30, "n_validation": 8, "noise_position": 1e-5,
                               "noise_orientation": 2e-6, "position_only": True, "pose_selection": "greedy",
                               "instance_seed": 3, "error_scale": 1.0}
    # the recorded simulation reproduces it
    again = C.calibrate(mech, **{k: v for k, v in d["simulation"].items() if k != "instance_seed"})
    assert json.dumps(again.calibration) == json.dumps(d)


def test_ball_joints_of_the_true_machine_stay_spherical():
    """simulate draws every MDH+β error except the offsets between an S joint's axes (a ball joint's
    centre is one point): a spherical S absorbs its inner angle errors exactly, at any size."""
    inst = build_instance(_target("examples/tripod_prs.toml"), seed=0)
    assert all(C.ball_joint_offsets(li) == {"a3", "d4", "a4"} for li in inst.limbs)  # P R [S = axes 3, 4, 5]
    errs = C.draw_true_errors(inst, np.random.default_rng(1))
    for li, e in zip(inst.limbs, errs):
        assert all(e[k] == 0.0 for k in C.ball_joint_offsets(li))
        assert sum(v != 0.0 for v in e.values()) == len(e) - 3
    hexa = build_instance(_target("examples/hexapod_ups.toml"), seed=0)
    assert C.ball_joint_offsets(hexa.limbs[0]) == {"a4", "d5", "a5"}  # U = axes 1, 2; P = 3; S = 4, 5, 6


def _reread(cal, inst):
    # the same data again (the round trip wrote and read a CSV; recreate it the same way)
    mech = catalog_mechanism(cal.spec)
    data, _ = C.simulate_measurements(mech, TARGETS[cal.spec][0], seed=0, instance=inst)
    return read_measurements(io.StringIO(format_measurements(data)), inst.n_measured, source=cal.source)


def _with_source(d, source):
    d = json.loads(json.dumps(d))
    d["data"]["source"] = source
    return d


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------

def test_cli_simulate_calibrate(tmp_path, capsys):
    data, truth, out = tmp_path / "d.csv", tmp_path / "t.json", tmp_path / "c.json"
    assert main(["simulate", "3-PRS", "--poses", "30", "--position-only", "-o", str(data), "--truth", str(truth)]) == 0
    text = data.read_text()
    assert text.startswith("#") and "q1,q2,q3,x,y,z\n" in text and "qw" not in text.split("\n")[3]
    assert main(["calibrate", "3-PRS", "--data", str(data), "-o", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "held-out position rms" in summary and "orientation rms" not in summary and "n/a" not in summary
    assert "L1." in summary  # identified values are printed
    d = json.loads(out.read_text())
    assert d["position_only"] and d["metrics"]["orientation_rms_after"] is None


@pytest.mark.parametrize("poses, text", [
    (2, "1 usable poses plus 1 held out for 39 parameters (6 rows per pose): at least 8 poses are needed"),
    (0, "0 usable poses for 36 parameters (3 rows per pose): at least 13 poses are needed for the fit (17 with "
        "validation fraction 0.2); 4 of the 4 poses were skipped: their closure fails in the nominal model"),
])
def test_cli_too_few_poses_says_how_many(tmp_path, capsys, poses, text):
    """Too few poses, even too few to register the frame (2), or none that closes: one line, exit 2."""
    path = tmp_path / "few.csv"
    if poses:
        mech = catalog_mechanism("3-RPS")
        data, _ = C.simulate_measurements(mech, poses, seed=0, instance=build_instance(mech, seed=0))
        path.write_text(format_measurements(data))
    else:  # readings far outside the workspace of the built-in 3-RPS (its readings are the leg lengths)
        path.write_text("q1,q2,q3,x,y,z\n" + "".join(f"{0.01 * k},{0.02 * k},{0.03 * k},{k},{2 * k},{3 * k}\n"
                                                     for k in range(1, 5)))
    assert main(["calibrate", "3-RPS", "--data", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"symcal: error: {path}: ") and text in err


@pytest.mark.parametrize(
    "args, text",
    [
        (["--data", "missing.csv"], "missing.csv: data file does not exist"),
        (["--data", "{dir}"], "not a regular file"),
        (["--data", "{bad}"], "row 3, column x: not a number"),
        (["--data", "{bad}", "-o", "{bad}"], "refusing to overwrite the input"),
        (["--data", "{bad}", "--simulate"], "not both"),
    ],
)
def test_cli_bad_data(tmp_path, capsys, args, text):
    bad = tmp_path / "bad.csv"
    bad.write_text("q1,q2,q3,x,y,z\n1,2,3,4,5,6\n1,2,4,oops,5,6\n")
    args = [a.format(dir=tmp_path, bad=bad) for a in args]
    assert main(["calibrate", "3-RPS", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and text in err and "Traceback" not in err


def test_spec_target_is_the_nominal_probe_point():
    from symcal.errors import SpecError
    from symcal.targets import parse_spec

    text = 'name = "t"\ntarget = [0.01, 0.0, 0.05]\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\n'
    mech = parse_spec(text)
    assert mech.target == (0.01, 0.0, 0.05)
    assert np.array_equal(C.nominal_target(mech), [0.01, 0.0, 0.05])
    assert np.array_equal(C.nominal_target(catalog_mechanism("3-RPS")), [0.0, 0.0, 0.0])
    for bad in ("[1, 2]", '[1, "a", 2]', "[1e9, 0, 0]"):
        with pytest.raises(SpecError) as exc:
            parse_spec(text.replace("[0.01, 0.0, 0.05]", bad))
        assert "target" in str(exc.value) and "\n" not in str(exc.value)


def test_cli_absurd_point_and_warning_lines(tmp_path, capsys):
    """From the command line: an absurd measured value is one error line (exit 2, no scipy warning);
    a 1 m blunder on a fitted pose is a calibration with `symcal: warning:` lines on stderr and the
    same warnings in calibration.json (exit 0: it is a result, and it says not to use it)."""
    csv, truth = tmp_path / "d.csv", tmp_path / "t.json"
    assert main(["simulate", "3-RPS", "--poses", "40", "-o", str(csv), "--truth", str(truth), "--quiet"]) == 0
    capsys.readouterr()
    lines = csv.read_text().splitlines()
    first = next(k for k, line in enumerate(lines) if line[:1].isdigit() or line[:1] == "-")
    fields = lines[first].split(",")
    absurd = tmp_path / "absurd.csv"
    absurd.write_text("\n".join(lines[:first] + [",".join(fields[:3] + ["1e100"] + fields[4:])] + lines[first + 1:]) + "\n")
    assert main(["calibrate", "3-RPS", "--data", str(absurd), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "span no plane" in err and "1e+100 m" in err
    blunder = tmp_path / "blunder.csv"
    cal = C.calibrate_measurements(catalog_mechanism("3-RPS"), read_measurements(csv, 3), instance=build_instance(
        catalog_mechanism("3-RPS"), seed=0))
    k = next(k for k in range(first, len(lines)) if k + 1 not in cal.poses["held_out"])  # row k + 1: a fitted pose
    fields = lines[k].split(",")
    fields[3] = repr(float(fields[3]) + 1.0)
    blunder.write_text("\n".join(lines[:k] + [",".join(fields)] + lines[k + 1:]) + "\n")
    out = tmp_path / "c.json"
    assert main(["calibrate", "3-RPS", "--data", str(blunder), "--quiet", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    warned = [line for line in err.splitlines() if line.startswith("symcal: warning: ")]
    saved = json.loads(out.read_text())["metrics"]["warnings"]
    assert warned and [w[len("symcal: warning: "):] for w in warned] == saved and "row" in saved[0]
    assert str(k + 1) in saved[0].split("flagged at row")[1]


def test_prediction_chi2_is_the_studentized_chi2_of_the_pose_fitted():
    """prediction_chi2 of a pose left out of a linear fit equals its studentized χ² with the pose in the
    fit (e_i^T (I - H_ii)^{-1} e_i, the hat matrix of all poses: the deleted-residual identity), on random
    systems of 3 and 6 rows per pose; and a pose consistent with the rest scores near its dof."""
    rng = np.random.default_rng(14)
    for rows_per in (3, 6):
        P, n = 30, 17
        J = rng.normal(size=(P * rows_per, n))
        r = rng.normal(size=P * rows_per)
        Q = np.linalg.qr(J)[0]
        e = r - J @ np.linalg.lstsq(J, r, rcond=None)[0]
        for i in (0, 7, P - 1):
            s = slice(i * rows_per, (i + 1) * rows_per)
            Qi = Q[s]
            studentized = float(e[s] @ np.linalg.solve(np.eye(rows_per) - Qi @ Qi.T, e[s]))
            keep = np.ones(P * rows_per, dtype=bool)
            keep[s] = False
            dx = np.linalg.lstsq(J[keep], r[keep], rcond=None)[0]  # the fit without pose i
            (c2,) = C.prediction_chi2(J[keep], J[s], r[s] - J[s] @ dx, rows_per)
            assert c2 == pytest.approx(studentized, rel=1e-10)
    # a pose whose residual is noise plus the fit's own error: chi-square with rows_per dof
    J = rng.normal(size=(180, n))
    G = np.linalg.pinv(J)
    scores = []
    for _ in range(400):
        Jo = rng.normal(size=(6, n))
        ro = rng.normal(size=6) + Jo @ (G @ rng.normal(size=180))  # noise + J_o times the fit's error
        scores.append(C.prediction_chi2(J, Jo, ro, 6)[0])
    assert 5.4 < np.mean(scores) < 6.6


@pytest.mark.parametrize("args, text", [
    (["--simulate", "--validation-fraction", "0.3"], "--validation-fraction is for --data, not --simulate; with "
                                                     "--simulate the held-out poses are --validation N"),
    (["--simulate", "--length-unit", "mm"], "--length-unit is for --data, not --simulate"),
    (["--data", "{csv}", "--poses", "10"], "--poses is for --simulate, not --data"),
    (["--data", "{csv}", "--validation", "3", "--error-scale", "2"], "--validation, --error-scale are for --simulate, not --data"),
])
def test_cli_option_of_the_other_mode_is_refused(tmp_path, capsys, args, text):
    """calibrate's --simulate options given with --data, or --data options with --simulate, were ignored
    without a word (--validation-fraction 0.9 with --simulate ran with 20 held-out poses)."""
    csv = tmp_path / "d.csv"
    csv.write_text("q1,q2,q3,x,y,z\n1,2,3,4,5,6\n")
    assert main(["calibrate", "3-RPS", *[a.format(csv=csv) for a in args]]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"symcal: error: {text}"


def test_blunder_among_the_held_out_poses_is_named():
    """A 1 mm blunder (100 sigma) on a held-out pose inflates the held-out rms (0.29 mm after, against
    the noise's 17 um) although the calibration is good, and the fit's outlier test never sees it:
    metrics.held_out_outliers names it (prediction_chi2 against the fit), the summary says so; clean data
    name nothing; the identified values are the clean ones (the pose was never fitted)."""
    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=0)
    data, _ = C.simulate_measurements(mech, 60, seed=0, instance=inst)
    clean = C.calibrate_measurements(mech, data, instance=inst)
    assert clean.metrics["held_out_outliers"] == []
    k = next(k for k, r in enumerate(data.rows) if r in clean.poses["held_out"])
    pos = data.positions.copy()
    pos[k] += [1e-3, 0.0, 0.0]
    cal = C.calibrate_measurements(mech, Measurements(data.readings, pos, data.quaternions, "b.csv", data.rows),
                                   instance=inst)
    (o,) = cal.metrics["held_out_outliers"]
    assert o["row"] == data.rows[k] and o["chi2"] > 0.5 * (1e-3 / NOISE_P) ** 2 and cal.metrics["outliers"] == []
    assert cal.metrics["position_rms_after"] > 5 * clean.metrics["position_rms_after"]
    assert f"held-out poses the fit does not predict (blunders in the validation data?): row {o['row']}" in \
        C.format_calibration(cal)
    assert [p["value"] for p in cal.parameters] == [p["value"] for p in clean.parameters]


# --------------------------------------------------------------------------------------
# the seed: a built-in mechanism's geometry is drawn from it (issue 23, B1)
# --------------------------------------------------------------------------------------

SIMULATED_AT_3 = "simulated by symcal for 3-RPS (seed 3, greedy pose selection)"  # as `symcal simulate` writes it


@pytest.fixture(scope="module")
def at_seed_3():
    """60 full poses of the 3-RPS drawn at seed 3 (a true machine with errors, 10 um / 2 urad noise)."""
    mech = catalog_mechanism("3-RPS")
    data, _ = C.simulate_measurements(mech, 60, seed=3, noise_position=NOISE_P, noise_orientation=NOISE_O,
                                      instance=build_instance(mech, seed=3))
    return mech, data


def test_reader_records_the_seed_of_symcal_simulate():
    assert read(f"# {SIMULATED_AT_3}\n# noise\nq1,q2,q3,x,y,z\n1,2,3,4,5,6\n").seed == ("3-RPS", 3)
    assert read("# simulated 3-RPS, seed 3\nq1,q2,q3,x,y,z\n1,2,3,4,5,6\n").seed is None  # not symcal's line
    assert read(GOOD).seed is None


def test_cli_calibrate_takes_the_seed_of_the_data_header(at_seed_3, tmp_path, capsys):
    """A CSV that `symcal simulate --seed 3` wrote, calibrated without --seed, was calibrated on the seed-0
    machine (6-UPS: gross-error warnings; 3-RPS: 53 of 60 poses do not close).  Now the header's seed is
    taken, with a note; a contradicting --seed is refused in one line naming both seeds."""
    mech, data = at_seed_3
    csv, out = tmp_path / "d.csv", tmp_path / "c.json"
    csv.write_text(format_measurements(data, [SIMULATED_AT_3]))
    assert main(["calibrate", "3-RPS", "--data", str(csv), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"symcal: note: {csv}: seed 3, as its header records" in err
    d = json.loads(out.read_text())
    assert d["seed"] == 3 and d["data"]["skipped"] == [] and d["metrics"]["warnings"] == []
    assert d["metrics"]["position_rms_after"] < 3 * NOISE_P
    assert main(["calibrate", "3-RPS", "--data", str(csv), "--seed", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"symcal: error: {csv}: the data were simulated for 3-RPS "
                                                         "at seed 3 (the file's header), not at seed 1")
    # the API: the same refusal; a header that names another mechanism says nothing of this one's seed
    header = Measurements(data.readings, data.positions, data.quaternions, "d.csv", data.rows, (), ("3-RPS", 3))
    with pytest.raises(DataError, match="at seed 3 .* not at seed 1"):
        C.calibrate_measurements(mech, header, seed=1)
    assert C.data_seed(mech, header) == 3
    assert C.data_seed(mech, Measurements(data.readings, data.positions, None, "d.csv", seed=("3-PRS", 3))) == 0


def test_poses_that_do_not_close_hint_at_the_seed(at_seed_3):
    """Seed-3 data without a header, calibrated at the default seed: the refusal names the seed as a cause."""
    mech, data = at_seed_3
    with pytest.raises(DataError, match="closure fails in the nominal model .*and the seed: 3-RPS's geometry is "
                                        "drawn from it, this is seed 0"):
        C.calibrate_measurements(mech, data, NOISE_P, NOISE_O)


def test_fit_warnings_name_the_seed_of_a_drawn_geometry():
    metrics = {"chi2_reduced": 3.8e9, "outliers": [], "position_rms_before": 1.0, "position_rms_after": 2.0}
    drawn = C.fit_warnings(metrics, seed=3)
    assert len(drawn) == 2 and all("data are of another seed" in w and "this is seed 3" in w for w in drawn)
    assert not any("seed" in w for w in C.fit_warnings(metrics))  # a given geometry: the seed is no cause


# --------------------------------------------------------------------------------------
# the noise options (issue 23, D): 1e-300 overflowed the weights into an IndexError
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("command", [["calibrate", "3-RPS", "--data", "{csv}"], ["calibrate", "3-RPS", "--simulate"],
                                     ["simulate", "3-RPS", "-o", "{out}", "--truth", "{truth}"]])
@pytest.mark.parametrize("option, value, text", [
    ("--noise-position", "1e-300", "must be 0 or between 1e-09 and 1 (m per axis), got 1e-300"),
    ("--noise-orientation", "1e-300", "must be 0 or between 1e-09 and 1 (rad per axis), got 1e-300"),
    ("--noise-orientation", "10", "must be 0 or between 1e-09 and 1 (rad per axis), got 10.0"),
    ("--noise-position", "-1e-05", None),  # refused by the option's type (test_messages.py): see below
    ("--noise-position", "nan", None),
])
def test_cli_noise_out_of_range_is_refused(tmp_path, capsys, command, option, value, text):
    csv = tmp_path / "d.csv"
    csv.write_text("q1,q2,q3,x,y,z\n1,2,3,4,5,6\n")
    args = [a.format(csv=csv, out=tmp_path / "o.csv", truth=tmp_path / "t.json") for a in command]
    if text is None:  # not a number in the option's range at all: the option's type refuses it (argparse's exit)
        with pytest.raises(SystemExit) as exc:
            main([*args, f"{option}={value}"])
        assert exc.value.code == 2
    else:
        assert main([*args, f"{option}={value}"]) == 2
    err = capsys.readouterr().err.strip()
    if text is None:
        kind = "non-negative" if command[0] == "simulate" else "positive"
        text = f"argument {option}: must be a {kind} length in metres (the per-axis standard deviation), got '{value}'"
        assert err == f"symcal: error: {text}"
    else:
        assert err == f"symcal: error: {option} {text}"
    assert not (tmp_path / "o.csv").exists()


def test_api_noise_out_of_range_is_refused(at_seed_3):
    mech, data = at_seed_3
    with pytest.raises(SpecError, match=r"noise_position must be 0 or between 1e-09 and 1 \(m per axis\), got 1e-300"):
        C.calibrate_measurements(mech, data, noise_position=1e-300, seed=3)
    with pytest.raises(SpecError, match="noise_orientation must be 0 or between"):
        C.simulate_measurements(mech, 5, noise_orientation=1e-300)
    assert C.check_noise("noise_position", 0) == 0 and C.check_noise("noise_position", 1e-9) == 1e-9
