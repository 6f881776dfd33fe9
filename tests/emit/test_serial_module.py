"""The emitted serial module, simulate and calibrate of serial robots (issue 13).

Oracles: the emitted forward kinematics against the library's MDH+beta model, the URDF's
own product of placements and joint motions, and yourdfpy's forward kinematics of the file;
the emitted identification matrix against central differences of the emitted forward
kinematics with perturbed parameters and against the library's error twists; the calibration
against the true robot of the simulation.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers import EXAMPLES, import_file

pytest.importorskip("yourdfpy")

import symcal.serial.model as sm  # noqa: E402
from symcal.cli.app import main  # noqa: E402
from symcal.emit.serial_module import render_serial_module  # noqa: E402
from symcal.errors import DataError, SpecError  # noqa: E402
from symcal.calibration.measurements import format_measurements, read_measurements  # noqa: E402
from symcal.calibration import (calibrate_serial, format_serial_calibration, robot_fingerprint,  # noqa: E402
                                simulate_serial)
from symcal.serial.referee import referee_samples  # noqa: E402
from symcal.serial.urdf import UrdfError, load_urdf, parse_urdf  # noqa: E402

ROBOTS = {
    "UR5": ("ur_description/urdf/ur5_robot.urdf", "tool0", None),
    "Panda": ("panda_description/urdf/panda.urdf", "panda_link8", None),
    "TIAGo": ("tiago_description/robots/tiago_no_hand.urdf", "arm_tool_link", "base_link"),
    "SO-101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link", None),
}
NOISE_P, NOISE_O = 1e-5, 2e-6


@pytest.fixture(scope="module")
def emitted(robot_data, tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            path, tip, base = ROBOTS[name]
            robot = load_urdf(robot_data / path, tip, base)
            out = tmp_path_factory.mktemp("serialmod") / "model.py"
            args = ["emit", str(robot_data / path), "--tip", tip, "-o", str(out)] + (["--base", base] if base else [])
            assert main(args) == 0
            cache[name] = (robot, robot_data / path, import_file(out, f"serial_{name.replace('-', '_')}"), out)
        return cache[name]

    return get


def _yourdfpy_fk(path, robot, Q):
    import yourdfpy

    u = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False, load_collision_meshes=False)
    out = []
    for q in Q:
        u.update_cfg(dict(zip(robot.joint_names, q)))
        out.append(u.get_transform(robot.tip, robot.base))
    return np.array(out)


# -- forward kinematics: three oracles ---------------------------------------------------

@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_emitted_fk_equals_library_poe_and_yourdfpy(name, emitted):
    robot, path, m, _ = emitted(name)
    assert m.JOINTS == robot.joint_names and m.ROBOT == robot.name and m.DEPENDENT == m.ADDED == ()
    assert m.PARAMETERS == tuple(p.name for p in sm.certified_parameters(robot))
    Q = referee_samples(robot, 40, seed=5)
    T = m.forward_kinematics(Q)
    np.testing.assert_allclose(T, sm.forward_kinematics(robot, Q), atol=1e-13)
    # the fit snaps the detected coincidences (within 1e-7 x size); the URDF numbers are exact to ~1e-9 m
    tol = 1e-9 * robot.size
    np.testing.assert_allclose(T, sm.poe_forward_kinematics(robot, Q), atol=tol)
    np.testing.assert_allclose(T, _yourdfpy_fk(path, robot, Q), atol=tol)
    np.testing.assert_allclose(m.HOME_POSE, robot.tool, atol=tol)


def test_prismatic_fixed_and_mimic_chain_agrees_with_yourdfpy(tmp_path):
    """A prismatic first joint, fixed joints between the movers and a mimic joint off the chain."""
    text = """<robot name="mixed">
      <link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="tip"/><link name="finger"/>
      <joint name="lift" type="prismatic"><parent link="base"/><child link="a"/><origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 0.3"/>
        <axis xyz="0 0.6 0.8"/><limit lower="-0.2" upper="0.4" effort="1" velocity="1"/></joint>
      <joint name="fx" type="fixed"><parent link="a"/><child link="b"/><origin xyz="0.05 0 0.1" rpy="0 0.3 0"/></joint>
      <joint name="j1" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0 0.3 0" rpy="0.4 0 0"/>
        <axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
      <joint name="j2" type="continuous"><parent link="c"/><child link="d"/><origin xyz="0.25 0 0.05"/><axis xyz="0 0 1"/></joint>
      <joint name="fx2" type="fixed"><parent link="d"/><child link="tip"/><origin xyz="0.1 0.02 0" rpy="0.2 0.1 0"/></joint>
      <joint name="grip" type="revolute"><parent link="d"/><child link="finger"/><axis xyz="0 0 1"/>
        <limit lower="0" upper="1" effort="1" velocity="1"/><mimic joint="j2"/></joint>
    </robot>"""
    path = tmp_path / "mixed.urdf"
    path.write_text(text)
    robot = load_urdf(path, "tip")
    assert robot.joints == "PRR" and robot.merged == ("fx", "fx2") and robot.mimic == ("grip",)
    out = tmp_path / "mixed_model.py"
    assert main(["emit", str(path), "--tip", "tip", "-o", str(out)]) == 0
    m = import_file(out, "mixed_model")
    Q = referee_samples(robot, 20, seed=1)
    np.testing.assert_allclose(m.forward_kinematics(Q), _yourdfpy_fk(path, robot, Q), atol=1e-13)
    assert m.LIMITS == ((-0.2, 0.4), (-2.0, 2.0), None)
    q, ok = m.inverse_kinematics(m.forward_kinematics(Q), return_ok=True)
    assert ok.all()
    np.testing.assert_allclose(m.forward_kinematics(q), m.forward_kinematics(Q), atol=1e-11)
    # 3 joints cannot reach a generic full pose: flagged, not a wrong answer
    far = m.forward_kinematics(Q[:1]).copy()
    far[0, :3, 3] += [0.0, 0.0, 5.0]
    bad, ok = m.inverse_kinematics(far, return_ok=True)
    assert not ok[0] and np.isnan(bad).all()


# -- identification matrix ---------------------------------------------------------------

@pytest.mark.parametrize("name", ["UR5", "TIAGo"])
def test_identification_matrix_is_the_derivative_of_the_fk(name, emitted):
    robot, _, m, _ = emitted(name)
    Q = referee_samples(robot, 6, seed=2)
    G = m.identification_matrix(Q)
    assert G.shape == (6, 6, len(m.PARAMETERS))
    np.testing.assert_allclose(G, sm.identification_matrix(robot, Q), atol=1e-13)
    h = 1e-6
    for k in range(len(m.PARAMETERS)):
        e = np.zeros(len(m.PARAMETERS))
        e[k] = h
        d = (m.pose_error(m.forward_kinematics(Q, e), m.forward_kinematics(Q, -e))) / (2 * h)
        np.testing.assert_allclose(d, G[:, :, k], atol=1e-7, err_msg=m.PARAMETERS[k])
    # the columns are the certified set: full rank over the configurations
    A = np.vstack(list(m.identification_matrix(referee_samples(robot, 30, seed=4))))
    s = np.linalg.svd(A, compute_uv=False)
    assert s[-1] > 1e-6 * s[0]


# -- inverse kinematics ------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_ik_round_trip_within_limits(name, emitted):
    robot, _, m, _ = emitted(name)
    Q = referee_samples(robot, 30, seed=9)
    T = m.forward_kinematics(Q)
    q, ok = m.inverse_kinematics(T, return_ok=True)
    assert ok.mean() >= 0.9
    np.testing.assert_allclose(m.forward_kinematics(q[ok]), T[ok], atol=1e-11)
    for j, lim in enumerate(m.LIMITS):
        if lim is not None:
            assert np.all(q[ok, j] >= lim[0]) and np.all(q[ok, j] <= lim[1])
    assert np.isnan(q[~ok]).all()
    # with parameter errors: the module's own perturbed FK
    e = np.random.default_rng(0).normal(scale=1e-4, size=len(m.PARAMETERS))
    Te = m.forward_kinematics(Q[:5], e)
    qe, oke = m.inverse_kinematics(Te, e, reference=Q[:5], return_ok=True)
    assert oke.all()
    np.testing.assert_allclose(m.forward_kinematics(qe, e), Te, atol=1e-11)
    # position only: a tip-link point
    pt = np.array([0.01, 0.02, 0.03])
    P = np.einsum("bij,j->bi", T[:, :3, :3], pt) + T[:, :3, 3]
    qp, okp = m.inverse_kinematics(P[:5], point=pt, return_ok=True)
    assert okp.all()
    Tp = m.forward_kinematics(qp)
    np.testing.assert_allclose(np.einsum("bij,j->bi", Tp[:, :3, :3], pt) + Tp[:, :3, 3], P[:5], atol=1e-11)


def test_ik_unreachable_and_bad_input(emitted):
    _, _, m, _ = emitted("UR5")
    far = np.repeat(np.eye(4)[None], 2, axis=0)
    far[:, :3, 3] = [[5.0, 0.0, 0.0], [0.0, 0.0, 3.0]]
    q, ok = m.inverse_kinematics(far, return_ok=True)
    assert not ok.any() and np.isnan(q).all()
    with pytest.raises(ValueError, match="expected shape"):
        m.forward_kinematics(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        m.forward_kinematics(np.full((1, 6), np.nan))
    with pytest.raises(ValueError, match="one value per PARAMETERS"):
        m.forward_kinematics(np.zeros((1, 6)), np.zeros(3))
    with pytest.raises(ValueError, match="rigid"):
        m.inverse_kinematics(2 * np.eye(4)[None])
    with pytest.raises(ValueError, match="tol"):
        m.inverse_kinematics(far, tol=0)


def test_emitted_module_is_deterministic_and_numpy_only(emitted, robot_data, tmp_path):
    robot, path, m, out = emitted("Panda")
    again = tmp_path / "again.py"
    assert main(["emit", str(path), "--tip", robot.tip, "-o", str(again)]) == 0
    assert again.read_bytes() == out.read_bytes()
    text = out.read_text()
    imports = {line.split()[1] for line in text.splitlines() if line.startswith(("import ", "from "))}
    assert imports == {"numpy"}


def test_emit_from_the_serial_toml(ur5, tmp_path):
    toml = EXAMPLES / "ur5_serial.toml"
    out = tmp_path / "ur5_toml.py"
    assert main(["emit", str(toml), "-o", str(out)]) == 0
    m = import_file(out, "ur5_toml")
    urdf = ur5
    Q = referee_samples(urdf, 10, seed=3)
    # the TOML's numbers are the URDF's rounded to 1e-9
    np.testing.assert_allclose(m.forward_kinematics(Q), sm.poe_forward_kinematics(urdf, Q), atol=1e-8)
    assert m.LIMITS == (None,) * 6


# -- simulate and calibrate: the UR5 from a data file --------------------------------------

@pytest.fixture(scope="module")
def ur5_calibration(robot_data, tmp_path_factory):
    d = tmp_path_factory.mktemp("ur5cal")
    urdf = str(robot_data / ROBOTS["UR5"][0])
    data, truth = d / "data.csv", d / "truth.json"
    assert main(["simulate", urdf, "--tip", "tool0", "--poses", "60", "--seed", "3", "-o", str(data),
                 "--truth", str(truth), "--quiet"]) == 0
    cal = d / "calibration.json"
    assert main(["calibrate", urdf, "--tip", "tool0", "--data", str(data), "-o", str(cal), "--quiet"]) == 0
    module = d / "ur5_calibrated.py"
    assert main(["emit", urdf, "--tip", "tool0", "--calibration", str(cal), "-o", str(module), "--quiet"]) == 0
    return {"urdf": urdf, "data": data, "truth": json.loads(truth.read_text()), "cal": json.loads(cal.read_text()),
            "calibration": cal, "module": import_file(module, "ur5_calibrated"), "dir": d}


def test_ur5_calibration_from_a_data_file(ur5_calibration, capsys):
    c = ur5_calibration["cal"]
    m = c["metrics"]
    assert c["kind"] == "serial" and c["chain"]["tip"] == "tool0" and not c["position_only"]
    # held-out rms within 3x the noise (per-axis sigma; the 3-D rms of pure noise is sqrt(3) sigma)
    assert m["position_rms_after"] <= 3 * NOISE_P
    assert m["orientation_rms_after"] <= 3 * NOISE_O
    assert m["position_rms_before"] > 100 * m["position_rms_after"]
    # the identified set: the certified 30 (4R + 6), of which frame and probe take the base and tool errors
    assert m["parameters"] == m["certified"] == 30
    assert 0.5 < m["chi2_reduced"] < 2.0


def test_ur5_calibration_predicts_the_true_robot(ur5_calibration, robot_data):
    """Predictions of the calibrated module against the TRUE robot of the simulation, at new readings."""
    from symcal.calibration import serial_errors_from_json

    robot = load_urdf(ur5_calibration["urdf"], "tool0")
    m = ur5_calibration["module"]
    truth = ur5_calibration["truth"]
    Q = referee_samples(robot, 20, seed=77)
    Q = np.clip(Q, -math.pi, math.pi)
    true_T = (np.array(truth["measurement_frame"]) @ sm.forward_kinematics(robot, Q, serial_errors_from_json(
        truth["errors"], robot)) @ np.array(truth["probe"]))
    pred = m.calibrated_forward_kinematics(Q)
    dp = np.linalg.norm(pred[:, :3, 3] - true_T[:, :3, 3], axis=1)
    assert np.sqrt(np.mean(dp ** 2)) <= 3 * NOISE_P
    # library prediction of the same calibration: the same numbers
    cal = ur5_calibration["cal"]
    errs = serial_errors_from_json(cal["errors"], robot)
    lib = np.array(cal["measurement_frame"]["matrix"]) @ sm.forward_kinematics(robot, Q, errs) @ np.array(cal["probe"]["matrix"])
    np.testing.assert_allclose(pred, lib, atol=1e-12)
    # compensate: readings that bring the true robot's probe to targets (tracker frame)
    targets = true_T[:8]
    r, ok = m.compensate(targets, return_ok=True)
    assert ok.all()
    np.testing.assert_allclose(m.calibrated_forward_kinematics(r), targets, atol=1e-9)
    reached = np.array(truth["measurement_frame"]) @ sm.forward_kinematics(robot, r, serial_errors_from_json(
        truth["errors"], robot)) @ np.array(truth["probe"])
    assert np.max(np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1)) <= 5 * NOISE_P
    # points (position only targets)
    rp, okp = m.compensate(targets[:, :3, 3], return_ok=True)
    assert okp.all()
    np.testing.assert_allclose(m.calibrated_forward_kinematics(rp)[:, :3, 3], targets[:, :3, 3], atol=1e-9)
    qi, oki = m.calibrated_inverse_kinematics(targets, return_ok=True)
    assert oki.all()
    np.testing.assert_allclose(m.calibrated_forward_kinematics(qi), targets, atol=1e-9)


def test_position_only_calibration(ur5):
    robot = ur5
    data, truth = simulate_serial(robot, 60, seed=1, position_only=True)
    assert data.quaternions is None
    cal = calibrate_serial(robot, data, NOISE_P, NOISE_O)
    m = cal.metrics
    # a probe off the last axis: 4R + 3 = 27 (frame 6 + probe 3 + 18 robot parameters)
    assert m["parameters"] == 27 and m["orientation_rms_after"] is None
    assert m["position_rms_after"] <= 3 * NOISE_P


@pytest.mark.parametrize("position_only", [False, True])
@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_simulated_calibration_of_every_robot(name, position_only, robot_data):
    """Held-out rms within 3x the noise for the four robots, full pose and position only; the identified
    count is the robot's identifiable count (4R + 2P + 6, or + 3 for a point off the last axis)."""
    path, tip, base = ROBOTS[name]
    robot = load_urdf(robot_data / path, tip, base)
    data, _ = simulate_serial(robot, 60, seed=2, position_only=position_only)
    cal = calibrate_serial(robot, data, NOISE_P, NOISE_O)
    m = cal.metrics
    n_r, n_p = robot.joints.count("R"), robot.joints.count("P")
    assert m["parameters"] == 4 * n_r + 2 * n_p + (3 if position_only else 6)
    assert m["position_rms_after"] <= 3 * NOISE_P and not m["warnings"]
    assert 0.5 < m["chi2_reduced"] < 2.0
    if not position_only:
        assert m["orientation_rms_after"] <= 3 * NOISE_O
    # the regrouped deviations stay small (the gauge goes to the frame and the probe)
    assert max(abs(p["value"]) for p in cal.parameters) < 0.05


def test_calibration_json_is_deterministic(ur5_calibration, tmp_path):
    again = tmp_path / "again.json"
    assert main(["calibrate", ur5_calibration["urdf"], "--tip", "tool0", "--data", str(ur5_calibration["data"]),
                 "-o", str(again), "--quiet"]) == 0
    a, b = json.loads(again.read_text()), ur5_calibration["cal"]
    a["data"]["source"] = b["data"]["source"]
    assert a == b


# -- bad input: one line, exit code 2 ----------------------------------------------------

def _one_line_error(capsys, needle):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("symcal: error:")]
    assert len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


def test_data_with_the_wrong_column_count(ur5_calibration, robot_data, tmp_path, capsys):
    text = ur5_calibration["data"].read_text().splitlines()
    header = [h for h in text if not h.startswith("#")][0].split(",")
    assert header[:6] == [f"q{j}" for j in range(1, 7)]
    # a 5-joint file for the 6-joint UR5
    five = tmp_path / "five.csv"
    rows = [line.split(",") for line in text if not line.startswith("#")]
    five.write_text("\n".join([",".join(header[:5] + header[6:])] + [",".join(r[:5] + r[6:]) for r in rows[1:]]))
    assert main(["calibrate", ur5_calibration["urdf"], "--tip", "tool0", "--data", str(five), "--quiet"]) == 2
    _one_line_error(capsys, "missing column q6")
    # a row with a field missing
    short = tmp_path / "short.csv"
    short.write_text("\n".join([",".join(header)] + [",".join(rows[1][:-1])]))
    assert main(["calibrate", ur5_calibration["urdf"], "--tip", "tool0", "--data", str(short), "--quiet"]) == 2
    _one_line_error(capsys, "fields, the header has")


def test_readings_beyond_the_limits_and_too_few_poses(robot_data, ur5, tmp_path, capsys):
    robot = ur5
    data, _ = simulate_serial(robot, 40, seed=2)
    bad = data.readings.copy()
    bad[3, 2] = 4.0  # elbow limits are +-pi
    from symcal.calibration.measurements import Measurements

    path = tmp_path / "beyond.csv"
    path.write_text(format_measurements(Measurements(bad, data.positions, data.quaternions)))
    with pytest.raises(DataError, match="column q3: reading 4 is outside the limits"):
        calibrate_serial(robot, read_measurements(path, 6, source=str(path)))
    assert main(["calibrate", str(robot_data / ROBOTS["UR5"][0]), "--tip", "tool0", "--data", str(path), "--quiet"]) == 2
    _one_line_error(capsys, "outside the limits")
    few = tmp_path / "few.csv"
    few.write_text(format_measurements(data.subset(range(5))))
    assert main(["calibrate", str(robot_data / ROBOTS["UR5"][0]), "--tip", "tool0", "--data", str(few), "--quiet"]) == 2
    _one_line_error(capsys, "poses are needed")


def test_emit_refuses_another_robots_calibration(ur5_calibration, robot_data, tmp_path, capsys):
    cal_path = ur5_calibration["calibration"]
    out = tmp_path / "m.py"
    panda = str(robot_data / ROBOTS["Panda"][0])
    assert main(["emit", panda, "--tip", "panda_link8", "--calibration", str(cal_path), "-o", str(out)]) == 2
    _one_line_error(capsys, "refusing")
    # the same file, another chain (a shorter tip)
    assert main(["emit", ur5_calibration["urdf"], "--tip", "wrist_3_link", "--calibration", str(cal_path),
                 "-o", str(out)]) == 2
    _one_line_error(capsys, "chain")
    # the TOML form of the UR5 is another file
    toml = EXAMPLES / "ur5_serial.toml"
    assert main(["emit", str(toml), "--calibration", str(cal_path), "-o", str(out)]) == 2
    _one_line_error(capsys, "refusing")
    # a parallel machine's calibration for a serial robot, and the other way round
    cal = json.loads(cal_path.read_text())
    parallel = dict(cal, kind=None)
    parallel.pop("kind")
    p = tmp_path / "parallel.json"
    p.write_text(json.dumps(parallel))
    assert main(["emit", ur5_calibration["urdf"], "--tip", "tool0", "--calibration", str(p), "-o", str(out)]) == 2
    _one_line_error(capsys, "parallel machine")
    assert main(["emit", "3-RPS", "--calibration", str(cal_path), "-o", str(out)]) == 2
    _one_line_error(capsys, "refusing")
    # tampered values and files
    for change, needle in ((lambda d: d["errors"]["L1"].update(dtheta1=2.0), "not a small deviation"),
                           (lambda d: d["errors"]["L1"].update(dfoo9=0.0), "unknown parameter"),
                           (lambda d: d["measurement_frame"].update(matrix=np.eye(4).tolist()[:3]), "4x4"),
                           (lambda d: d.update(position_only="no"), "position_only"),
                           (lambda d: d["spec"].update(hash="sha256:0"), "differs from the one calibrated")):
        d = json.loads(cal_path.read_text())
        change(d)
        p.write_text(json.dumps(d))
        assert main(["emit", ur5_calibration["urdf"], "--tip", "tool0", "--calibration", str(p), "-o", str(out)]) == 2
        _one_line_error(capsys, needle)
    p.write_text("{not json")
    assert main(["emit", ur5_calibration["urdf"], "--tip", "tool0", "--calibration", str(p), "-o", str(out)]) == 2
    _one_line_error(capsys, "not JSON")
    assert not out.exists()


def test_serial_cli_option_errors(robot_data, tmp_path, capsys):
    urdf = str(robot_data / ROBOTS["UR5"][0])
    out = tmp_path / "x.py"
    assert main(["emit", urdf, "-o", str(out)]) == 2
    _one_line_error(capsys, "--tip LINK")
    assert main(["emit", "3-RPS", "--tip", "tool0", "-o", str(out)]) == 2
    _one_line_error(capsys, "for URDF files")
    assert main(["emit", urdf, "--tip", "tool0", "--seed", "3", "-o", str(out)]) == 2
    _one_line_error(capsys, "--seed and --no-cse")
    assert main(["simulate", "3-RPS", "--angle-tol", "1e-5", "-o", str(tmp_path / "d.csv"), "--truth",
                 str(tmp_path / "t.json")]) == 2
    _one_line_error(capsys, "for URDF files")
    assert main(["calibrate", urdf, "--tip", "tool0", "--data", str(tmp_path / "none.csv")]) == 2
    _one_line_error(capsys, "does not exist")
    assert main(["calibrate", urdf, "--tip", "tool0", "--simulate", "--model", "eq18"]) == 2
    _one_line_error(capsys, "certified minimal set")


def test_library_api_errors(robot_data):
    robot = parse_urdf("""<robot name="r"><link name="b"/><link name="t"/>
      <joint name="j" type="revolute"><parent link="b"/><child link="t"/><origin xyz="0.3 0 0.1"/><axis xyz="0 0 1"/>
      <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""", tip="t")
    with pytest.raises(SpecError, match="expected shape"):
        sm.forward_kinematics(robot, np.zeros((2, 3)))
    with pytest.raises(SpecError, match="unknown parameter"):
        sm.forward_kinematics(robot, np.zeros((1, 1)), {"dfoo": 1.0})
    with pytest.raises(SpecError, match="SerialRobot"):
        render_serial_module("3-RPS")
    import dataclasses

    assert robot_fingerprint(None, robot) != robot_fingerprint(None, dataclasses.replace(robot, tip="x"))


# -- table --------------------------------------------------------------------------------

def test_serial_table(robot_data, tmp_path, capsys):
    import shutil
    import subprocess

    urdf = robot_data / ROBOTS["UR5"][0]
    hostile = tmp_path / "hostile.urdf"
    hostile.write_text(urdf.read_text().replace('name="shoulder_pan_joint"', 'name="pan_$\\&amp;_%#{}~^"')
                       .replace('joint="shoulder_pan_joint"', 'joint="pan_$\\&amp;_%#{}~^"'))
    out = tmp_path / "ur5.tex"
    assert main(["table", str(hostile), "--tip", "tool0", "-o", str(out), "--quiet"]) == 0
    tex = out.read_text()
    assert r"pan\_\$\textbackslash{}\&\_\%\#\{\}\textasciitilde{}\textasciicircum{}" in tex
    # the certified parameters, one row per transform of Eq. (1), and the counts of the three paths
    robot = load_urdf(urdf, "tool0")
    for p in sm.certified_parameters(robot):
        assert p.latex in tex
    assert r"Exact rank certificate of the model above & $30$" in tex and "referee (6 errors per joint" in tex
    assert r"\boldsymbol{w}_{2} = \boldsymbol{w}_{3}" in tex
    again = tmp_path / "again.tex"
    assert main(["table", str(hostile), "--tip", "tool0", "-o", str(again), "--quiet"]) == 0
    assert again.read_bytes() == out.read_bytes()
    assert main(["table", str(urdf), "--tip", "tool0", "--layout", "portrait", "-o", str(out)]) == 2
    _one_line_error(capsys, "--layout")
    assert main(["table", str(urdf), "3-RPS", "--tip", "tool0", "-o", str(out)]) == 2
    _one_line_error(capsys, "for URDF files")
    if shutil.which("pdflatex") is None:
        pytest.skip("pdflatex is not installed")
    run = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "-no-shell-escape", out.name],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout[-2000:]
    assert "Overfull \\hbox" not in (tmp_path / "ur5.log").read_text(errors="replace")


def test_calibrate_simulate_and_report(robot_data, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    urdf = str(robot_data / ROBOTS["SO-101"][0])
    report, out = tmp_path / "r.html", tmp_path / "c.json"
    assert main(["calibrate", urdf, "--tip", "gripper_frame_link", "--simulate", "--poses", "40", "--validation", "10",
                 "--position-only", "--json", "-o", str(out), "--report", str(report), "--quiet"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep == json.loads(out.read_text())
    assert rep["position_only"] and rep["metrics"]["held_out_poses"] == 10 and rep["metrics"]["parameters"] == 23
    assert rep["metrics"]["position_rms_after"] <= 3 * NOISE_P
    html = report.read_text()
    assert "Calibration of so101" in html and html.count("data:image/png;base64,") >= 4


def test_hostile_names_reach_the_module_as_literals(tmp_path):
    """Quotes, backslashes and comment signs in URDF names reach the generated module as string
    literals; a name with a control character (an XML &#10;) is refused at load (test_messages.py)."""
    name = 'r"""\\n\'; import os #x'
    text = f"""<robot name="{name.replace('"', '&quot;')}"><link name="b"/><link name="t&quot;'"/>
      <joint name="j &quot;&quot;&quot;" type="revolute"><parent link="b"/><child link="t&quot;'"/>
      <origin xyz="0.3 0 0.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""
    path = tmp_path / "hostile.urdf"
    path.write_text(text)
    robot = load_urdf(path, "t\"'")
    out = tmp_path / "hostile_model.py"
    assert main(["emit", str(path), "--tip", "t\"'", "-o", str(out)]) == 0
    m = import_file(out, "hostile_model")
    assert m.ROBOT == robot.name == name and m.JOINTS[0] == 'j """' and m.TIP_LINK == "t\"'"
    np.testing.assert_allclose(m.forward_kinematics([[0.5]]), sm.poe_forward_kinematics(robot, [[0.5]]), atol=1e-14)
    path.write_text(text.replace("#x", "#&#10;x"))
    with pytest.raises(UrdfError, match="not printable"):
        load_urdf(path, "t\"'")


RPPR = """<robot name="t"><link name="l0"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="tip"/>
<joint name="j1" type="revolute"><parent link="l0"/><child link="l1"/><origin xyz="0.2678341796352691 -0.27021223672787364 0.1" rpy="1.5707963267948966 -0.9599778606004752 -1.9764748846260796"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="-0.003047708058015075 0.36305964287018355 -0.26662863128734876" rpy="1.9914049663643167 1.5707963267948966 1.753724637198773"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/><origin xyz="0.0 0.08282420738392277 0.3193516201168357" rpy="0.0 -0.1283109315773152 3.141592653589793"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/><origin xyz="0.22719462566400828 0.0 0.1870841017465732" rpy="-2.1526566594380174 1.5707963267948966 -1.5707963267948966"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="t" type="fixed"><parent link="l4"/><child link="tip"/><origin xyz="-0.09459621490049741 0.0 0.0" rpy="1.5707963267948966 1.5707963267948966 1.5707963267948966"/></joint>
</robot>"""


def test_a_certified_column_dependent_on_the_geometry_is_left_out(tmp_path):
    """A random RPPR chain (test_urdf's seed 5) read with tolerances below its numbers' rounding (1e-16), so
    that no coincidence is detected (theta_2 = 0 is, at the default tolerance): analyze warns (the certified
    set has rank 18 - 1 here); the module replaces the dependent column by one that restores the rank: its
    identification matrix has full column rank 18, the referee's."""
    from symcal.serial.analysis import analyze_robot

    path = tmp_path / "rppr.urdf"
    path.write_text(RPPR)
    robot = load_urdf(path, "tip", angle_tol=1e-16, length_tol=1e-16)
    assert robot.detected == ()
    rep = analyze_robot(robot, configs=30)
    assert rep["counts"]["symcal"] == rep["counts"]["exact"] - 1 and rep["warnings"]
    out = tmp_path / "rppr_model.py"
    assert main(["emit", str(path), "--tip", "tip", "--angle-tol", "1e-16", "--length-tol", "1e-16", "-o", str(out)]) == 0
    m = import_file(out, "rppr_model")
    assert len(m.DEPENDENT) == len(m.ADDED) == 1 and len(m.PARAMETERS) == rep["counts"]["referee"] == 18
    assert m.DEPENDENT[0] not in m.PARAMETERS and m.ADDED[0] in m.PARAMETERS
    A = np.vstack(list(m.identification_matrix(referee_samples(robot, 30, seed=8))))
    s = np.linalg.svd(A, compute_uv=False)
    assert s[-1] > 1e-8 * s[0]


def test_outlier_pose_flagged_and_excluded_on_request(robot_data, tmp_path):
    """A 0.5 mm blunder (50 sigma) on one pose of UR5 data: the studentized chi-square per pose (as for a
    mechanism) flags that pose alone; ``reject_outliers`` excludes it and fits again, which gives the fit of
    the data without that pose (an independent path: the pose never read); clean data flag nothing; the CLI
    takes --reject-outliers for a serial robot."""
    from symcal.calibration.measurements import Measurements

    urdf = robot_data / ROBOTS["UR5"][0]
    robot = load_urdf(urdf, "tool0")
    data, _ = simulate_serial(robot, 40, seed=3)
    pos = data.positions.copy()
    pos[5] += [5e-4, 0, 0]
    bad = Measurements(data.readings, pos, data.quaternions, "blunder.csv", data.rows)
    flagged = calibrate_serial(robot, bad, NOISE_P, NOISE_O, validation_fraction=0.0)
    assert [o["row"] for o in flagged.metrics["outliers"]] == [6] and flagged.poses["excluded"] == []
    assert flagged.metrics["outliers"][0]["chi2"] > 0.5 * (5e-4 / NOISE_P) ** 2  # about (blunder / sigma)^2
    cal = calibrate_serial(robot, bad, NOISE_P, NOISE_O, validation_fraction=0.0, reject_outliers=True)
    assert cal.poses["excluded"] == [6] and cal.metrics["fit_poses"] == 39 and cal.settings["reject_outliers"]
    assert cal.metrics["fit_position_rms_after"] < flagged.metrics["fit_position_rms_after"] / 3
    assert 0.5 < cal.metrics["chi2_reduced"] < 2.0 and cal.metrics["outliers"] == flagged.metrics["outliers"]
    keep = np.arange(40) != 5
    rows = [k + 1 for k in range(40) if k != 5]
    dropped = calibrate_serial(robot, Measurements(data.readings[keep], data.positions[keep], data.quaternions[keep],
                                                   "dropped.csv", rows), NOISE_P, NOISE_O, validation_fraction=0.0)
    assert [p["name"] for p in cal.parameters] == [p["name"] for p in dropped.parameters]
    for p, q in zip(cal.parameters, dropped.parameters):
        assert abs(p["value"] - q["value"]) <= 1e-3 * q["std"] and p["std"] == pytest.approx(q["std"], rel=1e-6)
    np.testing.assert_allclose(cal.frame, dropped.frame, atol=1e-12)
    clean = calibrate_serial(robot, data, NOISE_P, NOISE_O, validation_fraction=0.0, reject_outliers=True)
    assert clean.metrics["outliers"] == [] and clean.poses["excluded"] == []
    with pytest.raises(SpecError, match="reject_outliers must be True or False"):
        calibrate_serial(robot, data, reject_outliers="yes")
    path, out = tmp_path / "blunder.csv", tmp_path / "cal.json"
    path.write_text(format_measurements(bad, ["a blunder on row 6"]), encoding="utf-8")
    assert main(["calibrate", str(urdf), "--tip", "tool0", "--data", str(path), "--validation-fraction", "0",
                 "--reject-outliers", "-o", str(out), "--quiet"]) == 0
    c = json.loads(out.read_text(encoding="utf-8"))
    line = read_measurements(path, 6).rows[5]  # rows of a file are its line numbers: 8 (a comment, the header)
    assert line == 8 and c["data"]["excluded"] == [line] and c["settings"]["reject_outliers"] is True
    assert [o["row"] for o in c["metrics"]["outliers"]] == [line]


def test_gross_blunder_warns_and_rejection_starts_again(robot_data):
    """A 1 m blunder on one UR5 pose: the fit follows it (held-out rms worse than the nominal robot's,
    residuals thousands of sigma), metrics.warnings says not to use it, in mm; excluding the flagged
    poses fits again from the registration, the good poses among them come back (prediction_chi2), and
    the fit lands at the noise without the blunder alone, with no warning."""
    from symcal.calibration.measurements import Measurements

    robot = load_urdf(robot_data / ROBOTS["UR5"][0], "tool0")
    data, _ = simulate_serial(robot, 40, seed=3)
    pos = data.positions.copy()
    pos[5] += [1.0, 0, 0]
    bad = Measurements(data.readings, pos, data.quaternions, "blunder.csv", data.rows)
    cal = calibrate_serial(robot, bad, NOISE_P, NOISE_O)
    assert cal.metrics["position_rms_after"] > cal.metrics["position_rms_before"]
    assert len(cal.metrics["warnings"]) == 2 and all("do not use it" in w for w in cal.metrics["warnings"])
    assert " mm" in cal.metrics["warnings"][0] and "flagged at rows 6," in cal.metrics["warnings"][0]
    assert len(cal.metrics["outliers"]) > 1  # the fit that followed the blunder flags good poses too ...
    fixed = calibrate_serial(robot, bad, NOISE_P, NOISE_O, reject_outliers=True)
    assert fixed.poses["excluded"] == [6] and fixed.metrics["warnings"] == []  # ... which come back
    assert fixed.metrics["position_rms_after"] < 3 * NOISE_P
    assert [c["step"] for c in fixed.convergence][-4:] == [
        "registration (outliers excluded)", "coarse (outliers excluded)", "fine (outliers excluded)",
        "fine (consistent poses restored)"]


def test_serial_calibration_records_its_settings_and_reproduces(ur5_calibration, robot_data):
    """calibration.json of a serial robot records the settings (as for a mechanism), and the same data with
    exactly the recorded settings give the same calibration.json."""
    c = ur5_calibration["cal"]
    st = c["settings"]
    assert st["validation_fraction"] == 0.2 and st["loss"] == "linear" and st["model"] == "minimal"
    assert st["reject_outliers"] is False and st["target"] is None and "permutation" in st["validation_split"]
    robot = load_urdf(ur5_calibration["urdf"], "tool0")
    data = read_measurements(ur5_calibration["data"], robot.n, source=c["data"]["source"])
    again = calibrate_serial(robot, data, c["noise"]["position"], c["noise"]["orientation"], spec_hash=c["spec"]["hash"],
                             **{k: st[k] for k in ("validation_fraction", "reject_outliers", "loss", "seed", "target")})
    assert json.dumps(again.to_json()) == json.dumps(c)
    for bad in ([0.1, 0.2], [0.0, float("nan"), 0.0], "tool"):
        with pytest.raises(SpecError, match="target must be 3 finite numbers"):
            calibrate_serial(robot, data, target=bad)


def test_serial_blunder_among_the_held_out_poses_is_named(robot_data):
    """As for a mechanism: a 1 mm blunder on a held-out UR5 pose is named by metrics.held_out_outliers;
    clean data name nothing."""
    from symcal.calibration.measurements import Measurements

    robot = load_urdf(robot_data / ROBOTS["UR5"][0], "tool0")
    data, _ = simulate_serial(robot, 40, seed=3)
    clean = calibrate_serial(robot, data, NOISE_P, NOISE_O)
    assert clean.metrics["held_out_outliers"] == []
    k = next(k for k, r in enumerate(data.rows) if r in clean.poses["held_out"])
    pos = data.positions.copy()
    pos[k] += [1e-3, 0, 0]
    cal = calibrate_serial(robot, Measurements(data.readings, pos, data.quaternions, "b.csv", data.rows), NOISE_P, NOISE_O)
    assert [o["row"] for o in cal.metrics["held_out_outliers"]] == [data.rows[k]]
    assert "held-out poses the fit does not predict" in format_serial_calibration(cal)


def test_ur5_compensate_stays_on_the_nominal_branch(ur5_calibration):
    """Issue 23 item 6: without a reference, compensate continues from the nominal inverse
    kinematics' solution of the target (its branch), never jumping to another branch or 2 pi
    away; with the readings that produced a target as reference, it returns them."""
    m = ur5_calibration["module"]
    rng = np.random.default_rng(7)
    Q = rng.uniform(-1.0, 1.0, size=(40, 6))
    largest = max(abs(v) for e in ur5_calibration["cal"]["errors"].values() for v in e.values())  # 0.015 rad here
    for targets in (m.calibrated_forward_kinematics(Q), m.calibrated_forward_kinematics(Q)[:, :3, 3]):
        r, ok = m.compensate(targets, return_ok=True)
        assert ok.all()
        base, tip = m._base_targets(targets)
        nominal, found = m.inverse_kinematics(base, point=tip if base.ndim == 2 else None, return_ok=True)
        assert found.all()
        # within a few times the calibration's deviations of the nominal solution (measured 0.036 rad
        # for poses and 0.15 rad in the redundant wrist roll for points; 12 rad before)
        assert np.max(np.abs(r - nominal)) <= 12 * largest
        if targets.ndim == 3:  # where the nominal branch is that of Q: Q itself
            # (away from the elbow (q3 = 0) and wrist (sin q5 = 0) singularities, where the two
            # branches meet and the nominal and calibrated solutions may lie on either side)
            regular = (np.abs(Q[:, 2]) > 0.1) & (np.abs(np.sin(Q[:, 4])) > 0.1)
            same = regular & (np.max(np.abs(nominal - Q), axis=1) <= 12 * largest)
            assert same.sum() >= 5
            assert np.max(np.abs(r[same] - Q[same])) <= 1e-8
        back, ok = m.compensate(targets, reference=Q, return_ok=True)
        assert ok.all()
        np.testing.assert_allclose(m.calibrated_forward_kinematics(back)[..., :3, 3],
                                   m.calibrated_forward_kinematics(Q)[..., :3, 3], atol=1e-9)
        if targets.ndim == 3:
            assert np.max(np.abs(back - Q)) <= 1e-8
