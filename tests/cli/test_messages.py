"""Messages that send the user the right way (issue 23, E): each wrong input is one line that names the
file, key or row and the fix (exit code 2 at the CLI, a specific exception from the API)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys

import numpy as np
import pytest
from helpers import EXAMPLES, import_file

from symcal import calibration as C
from symcal.cli.app import main
from symcal.errors import DataError, SingularError, SpecError
from symcal.numeric.build import build_instance
from symcal.numeric.forward import parallel_fk
from symcal.numeric.kinematics import actuation_sensitivity
from symcal.calibration.measurements import (QUATERNION_NORMALIZE_TOL, check_readings, format_measurements,
                                 read_measurements)
from symcal.targets import load_spec
from symcal.targets import resolve

TRIPOD = EXAMPLES / "tripod_rps.toml"


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def tripod():
    """The 3-RPS example (no home_reading: its readings are displacements from home) measured at 16 poses."""
    mech = load_spec(TRIPOD)
    inst = build_instance(mech)
    data, _ = C.simulate_measurements(mech, 16, seed=0, instance=inst)
    return mech, inst, data


def _write(path, data, **changes):
    path.write_text(format_measurements(dataclasses.replace(data, **changes)), encoding="utf-8")
    return path


# -- readings: absolute leg lengths, millimetres ---------------------------------------------------------

def test_absolute_leg_lengths_are_refused_naming_the_column(tripod, tmp_path, capsys):
    """Absolute leg lengths where the spec expects displacements were accepted with encoder offsets of
    -0.54 m (the leg lengths), which emit then refused."""
    mech, inst, data = tripod
    lengths = inst.measured_values(inst.home)
    assert np.all(lengths > 0.5)  # the legs at home
    path = _write(tmp_path / "absolute.csv", data, readings=data.readings + lengths)
    assert main(["calibrate", str(TRIPOD), "--data", str(path), "--quiet"]) == 2
    err = _one_line(capsys)
    assert "absolute.csv, column q1: the readings look like absolute leg lengths" in err
    assert "displacement from home" in err and "home_reading" in err and f"{lengths[0]:.6g}" in err
    absolute = read_measurements(path, 3, prismatic=[True] * 3)
    with pytest.raises(DataError, match="absolute leg lengths"):
        C.calibrate_measurements(mech, absolute, instance=inst)


def test_displacements_and_home_readings_pass_the_reading_check(tripod):
    mech, inst, data = tripod
    check_readings(data, inst.home_readings, inst.measured_values(inst.home), [True] * 3, inst.size)
    # the 6-UPS example gives home_reading (its readings are leg lengths, 0.71 m): no displacement expected
    hexapod = load_spec(EXAMPLES / "hexapod_ups.toml")
    hinst = build_instance(hexapod)
    hdata, _ = C.simulate_measurements(hexapod, 4, seed=0, instance=hinst)
    assert np.all(hdata.readings > 0.5)
    check_readings(hdata, hinst.home_readings, hinst.measured_values(hinst.home), [True] * 6, hinst.size)


def test_millimetre_readings_say_length_unit(tripod, tmp_path, capsys):
    """Readings and positions in mm without --length-unit: '0 usable poses ... check the readings' convention'."""
    mech, inst, data = tripod
    path = _write(tmp_path / "mm.csv", data, readings=data.readings * 1e3, positions=data.positions * 1e3)
    assert main(["calibrate", str(TRIPOD), "--data", str(path), "--quiet"]) == 2
    err = _one_line(capsys)
    assert "mm.csv, column q1: the readings lie a median" in err and "look like millimetres: pass --length-unit mm" in err
    again = read_measurements(path, 3, length_unit="mm", prismatic=[True] * 3)
    check_readings(again, inst.home_readings, inst.measured_values(inst.home), [True] * 3, inst.size)


def test_millimetre_positions_say_length_unit(tripod, tmp_path, capsys):
    """Positions in mm: 'N poses do not close under the start model of the fine stage', no file, no unit."""
    mech, inst, data = tripod
    path = _write(tmp_path / "positions_mm.csv", data, positions=data.positions * 1e3)
    assert main(["calibrate", str(TRIPOD), "--data", str(path), "--quiet"]) == 2
    err = _one_line(capsys)
    assert "positions_mm.csv: the measured points spread" in err
    assert "the positions look like millimetres: pass --length-unit mm" in err
    rng = np.random.default_rng(0)
    P = rng.normal(size=(10, 3)) * 0.1
    C.register(P, P + 0.5)  # the same spread: registered
    with pytest.raises(DataError, match="look like metres read as millimetres: drop --length-unit mm"):
        C.register(P, P * 1e-3)


# -- built-in names --------------------------------------------------------------------------------------

def _calibration(name, **extra):
    """A calibration.json of the nominal machine (no deviations, identity frame and probe)."""
    eye = np.eye(4).tolist()
    return {"format": C.CALIBRATION_FORMAT, "spec": {"name": name, "hash": C.spec_fingerprint(name)},
            "position_only": False, "noise": {"position": 1e-5, "orientation": 2e-6}, "errors": {},
            "measurement_frame": {"matrix": eye}, "probe": {"matrix": eye}, **extra}


def test_builtin_names_are_canonical_in_calibration_json(tmp_path, capsys):
    """calibrate 6-UPS, then emit hexapod / 6-ups: refused as 'the spec differs'."""
    assert C.spec_fingerprint("hexapod") == C.spec_fingerprint("6-ups") == C.spec_fingerprint("6-UPS")
    assert C.spec_fingerprint("tricept") == C.spec_fingerprint("3-ups&up") != C.spec_fingerprint("6-UPS")
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(_calibration("3-RPS")), encoding="utf-8")
    assert main(["emit", "3-rps", "--calibration", str(path), "-o", str(tmp_path / "m.py"), "--quiet"]) == 0
    # a file written before names were canonical hashes the name as it was typed
    typed = hashlib.sha256(b"catalog:3-rps").hexdigest()
    assert "sha256:" + hashlib.sha256(b"catalog:hexapod").hexdigest() in C.legacy_fingerprints("6-UPS")
    legacy = _calibration("3-RPS")
    legacy["spec"]["hash"] = "sha256:" + typed
    assert legacy["spec"]["hash"] != C.spec_fingerprint("3-RPS")
    path.write_text(json.dumps(legacy), encoding="utf-8")
    assert main(["emit", "3-RPS", "--calibration", str(path), "-o", str(tmp_path / "m2.py"), "--quiet"]) == 0
    legacy["spec"]["hash"] = C.spec_fingerprint("3-PRS")  # another built-in: still refused
    path.write_text(json.dumps(legacy), encoding="utf-8")
    capsys.readouterr()
    assert main(["emit", "3-RPS", "--calibration", str(path), "-o", str(tmp_path / "m3.py"), "--quiet"]) == 2
    assert "spec.hash: the spec differs" in _one_line(capsys)


def test_misspelt_builtin_name_is_answered_with_close_names():
    with pytest.raises(SpecError, match=r"did you mean 'hexapod'\?"):
        resolve("hexapd")
    with pytest.raises(SpecError, match=r"did you mean '6-UPS'"):
        resolve("6-UPSS")


def test_kind_null_is_named(tmp_path, capsys):
    """kind: null read as 'a calibration of a None robot'."""
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(_calibration("3-RPS", kind=None)), encoding="utf-8")
    assert main(["emit", "3-RPS", "--calibration", str(path), "-o", str(tmp_path / "m.py"), "--quiet"]) == 2
    err = _one_line(capsys)
    assert 'calibration.json: kind: expected "serial" (a serial robot) or no kind (a parallel machine), got null' in err
    assert "None" not in err


# -- geometry: millimetres, home near a singularity ------------------------------------------------------

def _scaled_spec(path, factor):
    """The 3-RPS example with every length times ``factor``."""
    import tomllib

    spec = tomllib.loads(TRIPOD.read_text())
    limb = spec["limbs"][0]
    p = spec["platform"]["position"]
    text = (f'name = "tripod 3-RPS"\n[platform]\nposition = {[x * factor for x in p]}\n'
            f'rpy_deg = {spec["platform"]["rpy_deg"]}\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\n'
            f'base_joints = {[[x * factor for x in b] for b in limb["base_joints"]]}\n'
            f'platform_joints = {[[x * factor for x in b] for b in limb["platform_joints"]]}\n')
    path.write_text(text, encoding="utf-8")
    return path


def test_geometry_in_millimetres_says_so(tmp_path, capsys):
    """'only 0 of 14 well-conditioned configurations' and nothing about the unit."""
    path = _scaled_spec(tmp_path / "tripod_mm.toml", 1000.0)
    assert main(["analyze", str(path), "--quiet"]) == 2
    err = _one_line(capsys)
    assert "tripod_mm.toml" in err and "well-conditioned configurations" in err
    assert "lengths are metres (a geometry in millimetres is 1000 times too large: divide its lengths by 1000)" in err


def _turned_hexapod(path, yaw_deg):
    text = (EXAMPLES / "hexapod_ups.toml").read_text()
    assert "rpy_deg = [0.5, -0.3, 1.2]" in text
    path.write_text(text.replace("rpy_deg = [0.5, -0.3, 1.2]", f"rpy_deg = [0.5, -0.3, {yaw_deg}]"), encoding="utf-8")
    return path


def _sensitivity_by_differences(inst, h=1e-6):
    """Largest singular value of d(platform position, rotation vector)/d(actuated) by forward differences."""
    a0 = inst.measured_values(inst.home)
    P0 = parallel_fk(inst, a0).platform
    cols = []
    for k in range(len(a0)):
        a = a0.copy()
        a[k] += h
        P = parallel_fk(inst, a).platform
        cols.append(np.r_[(P[:3, 3] - P0[:3, 3]) / h, C.rotation_vector(P[:3, :3] @ P0[:3, :3].T) / h])
    return np.linalg.svd(np.array(cols).T, compute_uv=False)[0]


def test_home_close_to_an_actuation_singularity_is_refused(tmp_path, capsys):
    """The README says a singular home is refused; a home where the platform moves 150-530 per unit actuation
    (the examples: 0.2-19) was accepted."""
    near = _turned_hexapod(tmp_path / "hexapod_89.toml", 89)
    assert main(["analyze", str(near), "--no-rank", "--quiet"]) == 2
    err = _one_line(capsys)
    assert "hexapod_89.toml" in err and "close to a singularity of the actuation" in err
    from symcal.numeric.given import MAX_HOME_SENSITIVITY
    with pytest.raises(SingularError, match="per unit actuation"):
        load_spec(_turned_hexapod(tmp_path / "hexapod_88.toml", 88))
    # the other side: turned 60 deg it is accepted; the measure against forward differences of the FK
    inst = build_instance(load_spec(_turned_hexapod(tmp_path / "hexapod_60.toml", 60)))
    s = actuation_sensitivity(inst, inst.home)
    assert s < MAX_HOME_SENSITIVITY and s == pytest.approx(_sensitivity_by_differences(inst), rel=1e-4)
    tinst = build_instance(load_spec(TRIPOD))
    assert actuation_sensitivity(tinst, tinst.home) == pytest.approx(_sensitivity_by_differences(tinst), rel=1e-4)


# -- outputs checked before the fit ----------------------------------------------------------------------

QUICK = ["calibrate", "3-RPS", "--simulate", "--poses", "12", "--validation", "2", "--quiet"]


def test_report_naming_a_directory_is_refused_before_the_fit(tmp_path, capsys):
    """--report DIR wrote -o after the whole fit and then failed."""
    (tmp_path / "reports").mkdir()
    out = tmp_path / "c.json"
    assert main(QUICK + ["-o", str(out), "--report", str(tmp_path / "reports")]) == 2
    assert "reports: it is a directory" in _one_line(capsys)
    assert not out.exists()


@pytest.mark.parametrize("output, report, text", [
    ("missing/c.json", "r.html", "cannot write {d}/missing/c.json: the directory {d}/missing does not exist"),
    ("c.json", "data.csv/r.html", "cannot write {d}/data.csv/r.html: Not a directory")])
def test_output_in_a_missing_directory_is_refused_before_the_fit(tmp_path, capsys, output, report, text):
    (tmp_path / "data.csv").write_text("q1\n")
    assert main(QUICK + ["-o", str(tmp_path / output), "--report", str(tmp_path / report)]) == 2
    err = _one_line(capsys)
    assert text.format(d=tmp_path) in err
    assert not (tmp_path / "c.json").exists() and not (tmp_path / "r.html").exists()


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes into any directory")
def test_output_in_an_unwritable_directory_is_refused_before_the_fit(tmp_path, capsys):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    try:
        assert main(QUICK + ["-o", str(d / "c.json")]) == 2
        assert "is not writable" in _one_line(capsys)
    finally:
        d.chmod(0o700)


def test_simulate_checks_both_outputs_first(tmp_path, capsys):
    csv = tmp_path / "s.csv"
    assert main(["simulate", "3-RPS", "--poses", "3", "-o", str(csv), "--truth", str(tmp_path / "no" / "t.json"),
                 "--quiet"]) == 2
    assert "does not exist" in _one_line(capsys)
    assert not csv.exists()


def test_missing_matplotlib_is_found_before_the_fit(tmp_path, capsys, monkeypatch):
    """Found only after the whole fit, with a hint for an installed package only."""
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises ImportError
    out = tmp_path / "c.json"
    assert main(QUICK + ["-o", str(out), "--report", str(tmp_path / "r.html")]) == 2
    err = _one_line(capsys)
    assert "--report needs matplotlib: pip install 'symcal[report]' (or pip install '.[report]' in a clone)" in err
    assert not out.exists()


# -- measurement files -----------------------------------------------------------------------------------

HEADER = "q1,q2,q3,x,y,z,qw,qx,qy,qz\n"


def test_quaternions_rounded_to_four_decimals_are_normalised(tripod, tmp_path):
    mech, inst, data = tripod
    q4 = np.round(data.quaternions, 4)
    assert np.max(np.abs(np.linalg.norm(q4, axis=1) - 1)) > 1e-6  # refused before
    rows = [",".join(repr(float(v)) for v in (*r, *p, *q)) for r, p, q in zip(data.readings, data.positions, q4)]
    path = tmp_path / "four.csv"
    path.write_text(HEADER + "\n".join(rows) + "\n")
    m = read_measurements(path, 3, prismatic=[True] * 3)
    np.testing.assert_allclose(m.quaternions, q4 / np.linalg.norm(q4, axis=1)[:, None], rtol=0, atol=1e-15)
    assert any("quaternions normalised" in n and f"within {QUATERNION_NORMALIZE_TOL:g}" for n in m.notes)
    np.testing.assert_allclose(m.rotations(), data.rotations(), atol=5e-4)


def test_quaternion_beyond_the_tolerance_names_row_and_tolerance():
    text = HEADER + "0.1,0.2,0.3,1,2,3,1,0,0,0\n0.2,0.2,0.3,1,2,3,1.002,0,0,0\n"
    with pytest.raises(DataError, match=r"d\.csv, row 3, column qw\.\.qz: quaternion is not unit \(norm 1\.002, "
                                        r"tolerance 0\.001\)"):
        read_measurements(__import__("io").StringIO(text), 3, source="d.csv")


def test_header_is_case_insensitive():
    import io

    m = read_measurements(io.StringIO("Q1,Q2,Q3,X,Y,Z,QW,QX,QY,QZ,Time\n0.1,0.2,0.3,1,2,3,1,0,0,0,5\n"), 3)
    assert m.positions.tolist() == [[1.0, 2.0, 3.0]] and m.quaternions.tolist() == [[1.0, 0, 0, 0]]
    assert m.notes == ("ignored column: Time",)
    with pytest.raises(DataError, match="column x: column appears twice"):
        read_measurements(io.StringIO("q1,q2,q3,x,X,y,z\n0.1,0.2,0.3,1,1,2,3\n"), 3)


# -- noise options ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("option, value", [("--noise-position", "0"), ("--noise-position", "-1e-5"),
                                           ("--noise-position", "nan"), ("--noise-orientation", "-2e-6"),
                                           ("--noise-orientation", "0")])
def test_calibrate_noise_must_be_positive(capsys, option, value):
    """0 ran with the weights silently at 1/1e-5; '-1e-5' got argparse's 'expected one argument'."""
    with pytest.raises(SystemExit) as exc:  # argparse's exit, code 2
        main(QUICK + [option, value])
    assert exc.value.code == 2
    err = _one_line(capsys)
    unit = "length in metres" if option == "--noise-position" else "angle in radians"
    assert f"argument {option}: must be a positive {unit}" in err and repr(value) in err


def test_simulate_noise_may_be_zero_not_negative(tmp_path, capsys):
    args = ["simulate", "3-RPS", "--poses", "2", "-o", str(tmp_path / "s.csv"), "--truth", str(tmp_path / "t.json"),
            "--quiet"]
    with pytest.raises(SystemExit) as exc:
        main(args + ["--noise-position", "-1e-5"])
    assert exc.value.code == 2
    assert "argument --noise-position: must be a non-negative length in metres" in _one_line(capsys)
    assert main(args + ["--noise-position", "0"]) == 0


# -- URDF names, generated module ------------------------------------------------------------------------

URDF = """<robot name="two">
  <link name="base"/><link name="l1"/><link name="tip&#10;FAKE: ok"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="tip&#10;FAKE: ok"/><origin xyz="0.5 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1"/></joint>
</robot>
"""


def test_urdf_name_with_a_control_character_is_refused(tmp_path, capsys):
    """A link named 'tip&#10;FAKE: ok' printed a line break into the report."""
    pytest.importorskip("yourdfpy")
    from symcal.serial.urdf import UrdfError, parse_urdf

    with pytest.raises(UrdfError, match=r"r\.urdf: link name 'tip\\nFAKE: ok' has a character that is not printable"):
        parse_urdf(URDF, tip="tip\nFAKE: ok", source="r.urdf")
    path = tmp_path / "r.urdf"
    path.write_text(URDF)
    assert main(["analyze", str(path), "--tip", "tip\nFAKE: ok", "--quiet"]) == 2
    assert "link name 'tip\\nFAKE: ok'" in _one_line(capsys)
    assert capsys.readouterr().out == ""


def test_identification_matrix_refuses_joints_out_of_range(tmp_path):
    """Joints of 1e300 gave NaN entries silently."""
    from symcal.emit.module import render_module
    from symcal.model.mechanisms import catalog_mechanism

    path = tmp_path / "rps_module.py"
    path.write_text(render_module(catalog_mechanism("3-RPS"), seed=0, backend="numba"), encoding="utf-8")
    module = import_file(path, "rps_module_messages")
    q = np.repeat(np.array(module.HOME_JOINTS, dtype=float)[None], 3, axis=0)
    q[2, 4] = 1e300
    for function in (module._numpy_identification_matrix, module._numba_identification_matrix):
        with pytest.raises(ValueError, match=rf"joints: 1e\+300 at configuration 2, joint {module.JOINTS[4]} is out "
                                             r"of range \(\|value\| <= 1e\+06"):
            function(q)
    assert np.all(np.isfinite(module._numpy_identification_matrix(q[:2])))
