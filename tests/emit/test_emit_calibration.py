"""`symcal emit SPEC --calibration calibration.json`: the generated module of the calibrated machine.

simulate -> calibrate -> emit --calibration -> the module's compensate() against the library's
``calibration.compensate`` (an independent solver: scipy least_squares on the library's MDH+beta
closure) and through the TRUE machine of the simulation; bad calibration files exit 2 in one line.
"""

import json

import numpy as np
import pytest
from helpers import import_file

from symcal import calibration as C
from symcal.calibration.model import _pose_difference, _weights
from symcal.cli.app import main
from symcal.emit.module import render_module
from symcal.errors import SpecError
from symcal.numeric.build import build_instance
from symcal.model.mechanisms import catalog_mechanism
from symcal.numeric.sampling import sample_configurations

NOISE_P, NOISE_O = 1e-5, 2e-6
POSES = {"3-RPS": 60, "6-UPS": 100}


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            mech = catalog_mechanism(name)
            inst = build_instance(mech, seed=0)
            data, truth = C.simulate_measurements(mech, POSES[name], seed=0, noise_position=NOISE_P,
                                                  noise_orientation=NOISE_O, instance=inst)
            cal = C.calibrate_measurements(mech, data, NOISE_P, NOISE_O, instance=inst).to_json()
            d = tmp_path_factory.mktemp("emitcal")
            (d / "calibration.json").write_text(json.dumps(cal), encoding="utf-8")
            out = d / "machine.py"
            assert main(["emit", name, "--calibration", str(d / "calibration.json"), "-o", str(out)]) == 0
            cache[name] = (mech, inst, truth, json.loads((d / "calibration.json").read_text()), out,
                           import_file(out, f"calibrated_{name.replace('-', '_')}"))
        return cache[name]

    return get


def _targets(inst, truth, n=10, seed=99):
    """Poses of the measured frame the TRUE machine reaches (tracker frame), with their configurations."""
    ts = C.truth_state(truth, inst)
    S = sample_configurations(inst, n, seed=seed)
    qs = [[s[k] for s in S] for k in range(n)]
    targets, cfgs = C.measured_poses(inst, np.array([inst.measured_values(q) for q in qs]), ts, starts=qs)
    keep = [k for k, c in enumerate(cfgs) if c is not None]
    assert len(keep) >= 6
    return [qs[k] for k in keep], targets[keep], ts


@pytest.mark.parametrize("name", list(POSES))
def test_calibrated_forward_kinematics_matches_library(calibrated, name):
    """The module's calibrated measured-frame poses = the library's MDH+beta closure under the calibration."""
    mech, inst, truth, cal, _, m = calibrated(name)
    qs, _, _ = _targets(inst, truth)
    readings = np.array([inst.measured_values(q) for q in qs]) - inst.measured_values(inst.home) + inst.home_readings
    poses, _, ok = m.calibrated_forward_kinematics(readings, return_ok=True)
    assert ok.all()
    lib, cfgs = C.measured_poses(inst, inst.measured_from_readings(readings), C.load_calibration(cal, inst), starts=qs)
    assert all(c is not None for c in cfgs)
    assert np.max(np.abs(poses - lib)) < 1e-9
    # the module's own inverse: back to the readings
    back, ok = m.compensate(poses, return_ok=True)
    assert ok.all() and np.max(np.abs(back - readings)) < 1e-9
    assert m.CALIBRATION["spec"] == mech.name and m.CALIBRATION["spec_hash"] == cal["spec"]["hash"]
    assert np.array_equal(np.array(m.CALIBRATION["measurement_frame"]), np.array(cal["measurement_frame"]["matrix"]))


@pytest.mark.parametrize("name", list(POSES))
def test_compensate_matches_library_and_reaches_true_targets(calibrated, name):
    mech, inst, truth, cal, _, m = calibrated(name)
    qs, targets, ts = _targets(inst, truth)
    lib, info = C.compensate(inst, cal, targets, return_info=True)
    readings, ok = m.compensate(targets, return_ok=True)
    # the library flags a target whose closure Newton fails (NaN, ok False); compare where both solved
    both = ok & info["ok"]
    assert ok.all() and both.sum() >= 0.8 * len(ok)
    print(f"{name}: module solved {ok.sum()}, library {info['ok'].sum()} of {len(ok)} targets; readings differ by "
          f"{np.max(np.abs(readings[both] - lib[both])):.2e}")
    assert np.max(np.abs(readings[both] - lib[both])) < 1e-9
    reached, cfgs = C.measured_poses(inst, inst.measured_from_readings(readings), ts, starts=qs)
    assert all(c is not None for c in cfgs)
    dp = np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1)
    do = np.array([np.linalg.norm(C.rotation_vector(r[:3, :3] @ t[:3, :3].T)) for r, t in zip(reached, targets)])
    nominal, _ = C.measured_poses(inst, np.array([inst.measured_values(q) for q in qs]),
                                  C.MachineState([{} for _ in inst.limbs], ts.frame, ts.probe), starts=qs)
    before = np.sqrt(np.mean(np.sum((nominal[:, :3, 3] - targets[:, :3, 3]) ** 2, axis=1)))
    rp, ro = np.sqrt(np.mean(dp ** 2)), np.sqrt(np.mean(do ** 2))
    print(f"{name}: {len(qs)} targets reached through the true machine with rms {rp:.3g} m (max {dp.max():.3g}), "
          f"{ro:.3g} rad (max {do.max():.3g}); nominal readings miss by {before:.3g} m")
    assert rp <= 3 * NOISE_P and ro <= 3 * NOISE_O
    assert before >= 10 * rp


def test_point_targets_and_nominal_model_kept(calibrated):
    mech, inst, truth, cal, _, m = calibrated("3-RPS")
    qs, targets, ts = _targets(inst, truth, n=6, seed=98)
    readings, ok = m.compensate(targets[:, :3, 3], return_ok=True)
    lib = C.compensate(inst, cal, targets[:, :3, 3])
    assert ok.all() and np.max(np.abs(readings - lib)) < 1e-9
    # the nominal model is the module without --calibration, unchanged
    plain = render_module(mech, seed=0, source="3-RPS")
    assert "CALIBRATION" not in plain and "def compensate" not in plain
    r = np.array([inst.measured_values(q) for q in qs]) - inst.measured_values(inst.home) + inst.home_readings
    nominal, _ = m.forward_kinematics(r)
    lib_nominal, _ = C.measured_poses(inst, inst.measured_from_readings(r), C.MachineState(
        [{} for _ in inst.limbs], np.eye(4), np.eye(4)), starts=qs)
    assert np.max(np.abs(nominal - lib_nominal)) < 1e-9
    calibrated_platform, _ = m.forward_kinematics(r, errors="calibrated")
    assert np.max(np.abs(calibrated_platform[:, :3, 3] - nominal[:, :3, 3])) > 1e-5  # the errors are applied
    with pytest.raises(ValueError, match="calibrated"):
        m.forward_kinematics(r, errors="nominal")


def test_emit_calibration_is_deterministic(calibrated, tmp_path):
    mech, inst, truth, cal, out, _ = calibrated("3-RPS")
    again = tmp_path / "again.py"
    path = out.parent / "calibration.json"
    assert main(["emit", "3-RPS", "--calibration", str(path), "-o", str(again)]) == 0
    assert again.read_bytes() == out.read_bytes()


def _bad(cal, edit):
    d = json.loads(json.dumps(cal))
    edit(d)
    return d


def _set(*keys, value):
    def edit(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return edit


BAD = [
    (lambda d: d.update(format="x"), "format: not a symcal calibration"),
    (_set("spec", "name", value="3-PRS"), "spec.name: the calibration is of '3-PRS'"),
    (_set("spec", "hash", value="sha256:00"), "spec.hash: the spec differs from the one calibrated"),
    (_set("errors", "L1", "dq7", value=0.001), "errors.L1.dq7: unknown parameter"),
    (_set("errors", "L1", "dd2'); import os; ('", value=0.001), "unknown parameter"),
    (_set("errors", "L9", value={}), "errors.L9: unknown limb key"),
    (_set("errors", "L1", "dd2", value="0.1"), "errors.L1.dd2: expected a finite number"),
    (_set("errors", "L1", "dd2", value=3.0), "errors.L1.dd2: 3.0 is not a small deviation"),
    (_set("measurement_frame", "matrix", value=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
     "measurement_frame.matrix: not a rigid transform"),
    (_set("probe", "matrix", value=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "probe.matrix: expected a finite 4x4 matrix"),
    (_set("noise", "position", value=-1), "noise.position: expected a finite number >= 0"),
    (lambda d: d["probe"]["matrix"][0].__setitem__(3, float("nan")), "probe.matrix: expected a finite 4x4 matrix, "
                                                                      "got 1 entries that are not finite"),
    (lambda d: d.update(kind="serial"), "kind: a calibration of a serial robot, not of a parallel machine"),
    (lambda d: d.update(seed="3"), "seed: expected a non-negative integer"),
    (lambda d: d.update(seed=-1), "seed: expected a non-negative integer"),
]


@pytest.mark.parametrize("edit, text", BAD)
def test_bad_calibration_file_exit_2_one_line(calibrated, tmp_path, capsys, edit, text):
    mech, inst, truth, cal, _, _ = calibrated("3-RPS")
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_bad(cal, edit)), encoding="utf-8")
    out = tmp_path / "m.py"
    assert main(["emit", "3-RPS", "--calibration", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and text in err and str(path) in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("content, text", [(None, "calibration file does not exist"), ("{", "not JSON (line 1"),
                                           (b"\xff\xfe", "not UTF-8"),
                                           # null read as "no calibration" and gave an uncalibrated module
                                           ("null", "expected a JSON object (a calibration.json written by symcal "
                                                    "calibrate), got null"),
                                           ("[1, 2]", "got list"),
                                           # json.load recursed out: "internal error: RecursionError", exit 1
                                           ("[" * 100000 + "]" * 100000, "JSON nested too deeply")])
def test_unreadable_calibration_file(tmp_path, capsys, content, text):
    path = tmp_path / "c.json"
    if isinstance(content, str):
        path.write_text(content)
    elif content is not None:
        path.write_bytes(content)
    assert main(["emit", "3-RPS", "--calibration", str(path), "-o", str(tmp_path / "m.py")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and text in err and "Traceback" not in err


def test_calibration_of_another_mechanism_is_refused_by_the_api(calibrated):
    mech, inst, truth, cal, _, _ = calibrated("3-RPS")
    with pytest.raises(SpecError, match="refusing"):
        render_module(catalog_mechanism("3-PRS"), calibration=cal, calibration_source="c.json")


# -- the seed: a built-in mechanism's geometry is drawn from it (issue 23, B1) ---------------------------------

@pytest.fixture(scope="module")
def seed3(tmp_path_factory):
    """3-RPS simulated and calibrated at seed 3 (the API, instance given, no seed argument)."""
    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=3)
    data, _ = C.simulate_measurements(mech, 60, seed=3, noise_position=NOISE_P, noise_orientation=NOISE_O,
                                      instance=inst)
    cal = C.calibrate_measurements(mech, data, NOISE_P, NOISE_O, instance=inst).to_json()
    path = tmp_path_factory.mktemp("seed3") / "calibration.json"
    path.write_text(json.dumps(cal), encoding="utf-8")
    return mech, data, cal, path


def test_calibration_records_the_seed_of_the_instance_it_was_given(seed3):
    """calibrate_measurements(instance=seed 3) recorded seed 0 (its default argument): a calibration.json
    that named another machine."""
    _, _, cal, _ = seed3
    assert cal["seed"] == 3 and cal["settings"]["seed"] == 3


def test_emit_takes_the_calibration_seed_and_refuses_another(seed3, tmp_path, capsys):
    """emit --calibration without --seed built the seed-0 machine from a seed-3 calibration: exit 0 and a
    calibrated forward kinematics metres off the calibration's own data.  Now it takes seed 3; an explicit
    other --seed is refused in one line that names both seeds."""
    mech, data, _, path = seed3
    out = tmp_path / "m.py"
    assert main(["emit", "3-RPS", "--calibration", str(path), "-o", str(out)]) == 0
    m = import_file(out, "calibrated_seed3")
    assert m.SEED == 3
    poses, _, ok = m.calibrated_forward_kinematics(data.readings, return_ok=True)
    rms = np.sqrt(np.mean(np.sum((poses[ok, :3, 3] - data.positions[ok]) ** 2, axis=1)))
    print(f"calibrated FK against the calibration's data: rms {rms:.3g} m, {ok.sum()} of {len(ok)} poses")
    assert ok.all() and rms < 3 * np.sqrt(3) * NOISE_P  # the data's noise: 10 um per axis
    capsys.readouterr()
    assert main(["emit", "3-RPS", "--seed", "1", "--calibration", str(path), "-o", str(tmp_path / "x.py")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{path}: seed:" in err
    assert "made at seed 3, not at seed 1" in err and not (tmp_path / "x.py").exists()
    same = tmp_path / "same.py"
    assert main(["emit", "3-RPS", "--seed", "3", "--calibration", str(path), "-o", str(same)]) == 0
    assert same.read_bytes() == out.read_bytes()


def test_api_refuses_a_calibration_at_another_seed(seed3):
    """render_module and compensate with a seed-3 calibration on a seed-1 machine (a drawn geometry)."""
    mech, data, cal, _ = seed3
    with pytest.raises(SpecError, match="made at seed 3, not at seed 1"):
        render_module(mech, seed=1, calibration=cal)
    with pytest.raises(SpecError, match="made at seed 3, not at seed 1"):
        C.compensate(build_instance(mech, seed=1), cal, data.positions[:2])
    # the same calibration without a recorded seed (a file of an older symcal) is taken at the seed given
    old = {k: v for k, v in cal.items() if k != "seed"}
    assert C.calibration_seed(old, None, True, mech.name) == 0 and C.calibration_seed(old, 1, True, mech.name) == 1
    # a given geometry does not depend on the seed (it seeds the sampled configurations): not refused
    assert C.calibration_seed(cal, 1, False, mech.name) == 1 and C.calibration_seed(cal, None, False, mech.name) == 3


# --------------------------------------------------------------------------------------
# compensate: ok means reached (exact cases) or a least-squares optimum (fewer actuators),
# rows independent of the batch (issue 23, items 2 and 3)
# --------------------------------------------------------------------------------------

#: The module's forward kinematics and the library's closure agree to this (m) on the targets
#: below: under calibrated S-joint errors the two wrist branches of a near-gimbal-lock S give
#: poses about 2e-6 m apart (6-UPS, measured), and the module picks the S branch nearest home
#: where the library continues it from home.  Far below the 5e-2 to 3 m misses of issue 23.
FK_AGREEMENT = 1e-5


def _away(m, distance, n, seed=5, pose=False):
    """Targets at ``distance`` from the calibrated home of the measured frame, seeded random
    directions: points (n, 3), or poses (n, 4, 4) with the home orientation."""
    home, _ = m.calibrated_forward_kinematics(m.HOME_READING[None, :])
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    p = home[0, :3, 3] + distance * u / np.linalg.norm(u, axis=1)[:, None]
    if not pose:
        return p
    out = np.repeat(home, n, axis=0)
    out[:, :3, 3] = p
    return out


def _misses(poses, targets):
    """Position (and, for pose targets, rotation) miss per row: (n,) m, (n,) rad."""
    where = targets if targets.ndim == 2 else targets[:, :3, 3]
    dp = np.linalg.norm(poses[:, :3, 3] - where, axis=1)
    if targets.ndim == 2:
        return dp, np.zeros_like(dp)
    return dp, np.array([np.linalg.norm(C.rotation_vector(a[:3, :3] @ b[:3, :3].T)) for a, b in zip(poses, targets)])


def _library_fk(inst, cal, readings):
    """The library's closure from home (an independent implementation of the module's FK)."""
    poses, _ = C.measured_poses(inst, inst.measured_from_readings(readings), C.load_calibration(cal, inst))
    return poses


EXACT_CASES = [("3-RPS", 0.1, False), ("3-RPS", 0.3, False), ("3-RPS", 3.0, False), ("3-RPS", 100.0, False),
               ("6-UPS", 0.3, False), ("6-UPS", 2.0, True), ("6-UPS", 100.0, True)]


@pytest.mark.parametrize("name,distance,pose", EXACT_CASES)
def test_module_compensate_ok_means_reached(calibrated, name, distance, pose):
    """Exact cases (a point with 3 or 6 actuators, a pose with 6): every ok row's readings bring
    the calibrated machine to the target, by the module's own FK (1e-9) and by the library's
    closure (FK_AGREEMENT); rows not ok are NaN."""
    mech, inst, truth, cal, _, m = calibrated(name)
    targets = _away(m, distance, 8, pose=pose)
    readings, ok = m.compensate(targets, return_ok=True)
    assert np.all(np.isnan(readings[~ok])) and np.all(np.isfinite(readings[ok]))
    print(f"{name} {distance} m {'poses' if pose else 'points'}: module ok {ok.sum()} of {len(ok)}")
    if not ok.any():
        return
    own = np.array([m.calibrated_forward_kinematics(r[None, :])[0][0] for r in readings[ok]])
    dp, do = _misses(own, targets[ok])
    assert dp.max() <= 1e-9 and do.max() <= 1e-9
    dp, do = _misses(_library_fk(inst, cal, readings[ok]), targets[ok])
    assert dp.max() <= FK_AGREEMENT and do.max() <= FK_AGREEMENT


@pytest.mark.parametrize("name,distance,pose", [c for c in EXACT_CASES if c[1] != 3.0])
def test_library_compensate_ok_means_reached(calibrated, name, distance, pose):
    """The same for ``symcal.calibration.compensation.compensate``: its own closure from home (1e-9), and the
    module's FK as the independent oracle (FK_AGREEMENT)."""
    mech, inst, truth, cal, _, m = calibrated(name)
    targets = _away(m, distance, 3, pose=pose)
    readings, info = C.compensate(inst, cal, targets, return_info=True)
    ok = info["ok"]
    assert np.all(np.isnan(readings[~ok]))
    print(f"{name} {distance} m: library ok {ok.sum()} of {len(ok)}")
    if ok.any():
        dp, do = _misses(_library_fk(inst, cal, readings[ok]), targets[ok])
        assert dp.max() <= 1e-9 and do.max() <= 1e-9
        assert np.max(np.abs(info["residual"][ok])) <= 1e-9
        own = np.array([m.calibrated_forward_kinematics(r[None, :])[0][0] for r in readings[ok]])
        dp, do = _misses(own, targets[ok])
        assert dp.max() <= FK_AGREEMENT and do.max() <= FK_AGREEMENT
    assert info["exact"]


def test_compensate_fewer_actuators_is_the_least_squares_optimum(calibrated):
    """3-RPS, full poses 0.1 m off: no exact solution; ok rows of the module are the library's
    optimum (scipy least_squares on the library's closure), with the same weighted cost."""
    mech, inst, truth, cal, _, m = calibrated("3-RPS")
    targets = _away(m, 0.1, 3, seed=6, pose=True)
    readings, ok = m.compensate(targets, return_ok=True)
    lib, info = C.compensate(inst, cal, targets, return_info=True)
    assert ok.any() and np.array_equal(ok, info["ok"])
    assert np.max(np.abs(readings[ok] - lib[ok])) < 1e-6
    w = _weights(cal["noise"]["position"], cal["noise"]["orientation"], False)
    poses = _library_fk(inst, cal, readings[ok])
    d = np.array([_pose_difference(p, t[:3, 3], t[:3, :3]) for p, t in zip(poses, targets[ok])]) * w
    np.testing.assert_allclose(np.sum(d * d, axis=1), np.sum((info["residual"][ok] * w) ** 2, axis=1), rtol=1e-6)
    assert not info["exact"]


@pytest.mark.parametrize("name,distance,pose", [("6-UPS", 0.1, True), ("3-RPS", 0.1, False)])
def test_module_compensate_rows_are_independent(calibrated, name, distance, pose):
    """A row's answer alone equals its answer in a batch with an unreachable row (100 m) between
    reachable ones."""
    mech, inst, truth, cal, _, m = calibrated(name)
    near = _away(m, distance, 2, seed=7, pose=pose)
    far = _away(m, 100.0, 1, seed=8, pose=pose)
    batch = np.concatenate([near[:1], far, near[1:]])
    readings, ok = m.compensate(batch, return_ok=True)
    assert not ok[1]
    for k in range(3):
        alone, alone_ok = m.compensate(batch[k:k + 1], return_ok=True)
        assert alone_ok[0] == ok[k]
        np.testing.assert_allclose(alone[0], readings[k], rtol=0, atol=1e-12)
