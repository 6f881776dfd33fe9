"""URDF import, serial robots and the independent serial referee (issue 13)."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from helpers import EXAMPLES, random_chain_joints

pytest.importorskip("yourdfpy")

from scipy.spatial.transform import Rotation  # noqa: E402

from symcal.cli.app import main  # noqa: E402
from symcal.derive.error_model import serial_check  # noqa: E402
from symcal.errors import SpecError  # noqa: E402
from symcal.model.limbs import MAX_JOINTS, Limb  # noqa: E402
from symcal.model.mechanisms import Mechanism  # noqa: E402
from symcal.serial.analysis import OFF_AXIS_TARGET, analyze_robot  # noqa: E402
from symcal.serial.referee import referee_rank  # noqa: E402
from symcal.serial.conditions import ANGLE_TOL  # noqa: E402
from symcal.serial.robot import UrdfError  # noqa: E402
from symcal.serial.urdf import load_urdf, parse_urdf  # noqa: E402


def urdf(joints, links=None, name="t"):
    """A URDF string from (name, type, parent, child, xyz, rpy, axis, extra) tuples."""
    links = links or sorted({j[2] for j in joints} | {j[3] for j in joints})
    out = [f'<robot name="{name}">'] + [f'<link name="{ln}"/>' for ln in links]
    for jn, jt, parent, child, xyz, rpy, axis, *extra in joints:
        out.append(
            f'<joint name="{jn}" type="{jt}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            + ('<limit lower="-2" upper="2" effort="1" velocity="1"/>' if jt in ("revolute", "prismatic") else "")
            + "".join(extra) + "</joint>"
        )
    return "\n".join(out + ["</robot>"])


def counts(robot, **kw):
    rep = analyze_robot(robot, configs=30, **kw)
    return rep


# -- chain extraction -------------------------------------------------------------------

def test_fixed_joint_between_movers_is_merged_and_axes_follow_the_urdf_transforms():
    text = urdf([
        ("j1", "revolute", "base", "l1", "0 0 0.3", "0 0 0", "0 0 1"),
        ("f", "fixed", "l1", "l2", "0.2 0.1 0.05", "0.3 -0.2 0.5", "1 0 0"),
        ("j2", "revolute", "l2", "l3", "0.1 0 0", "0 0.4 0", "0 1 0"),
        ("j3", "continuous", "l3", "tip", "0.0 0.25 0.1", "0.2 0 0", "1 0 0"),
    ])
    robot = parse_urdf(text, tip="tip")
    assert robot.joints == "RRR" and robot.merged == ("f",) and robot.joint_names == ("j1", "j2", "j3")

    # independent composition with scipy (URDF rpy: extrinsic x-y-z)
    def T(xyz, rpy):
        M = np.eye(4)
        M[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in rpy.split()]).as_matrix()
        M[:3, 3] = [float(v) for v in xyz.split()]
        return M

    T2 = T("0 0 0.3", "0 0 0") @ T("0.2 0.1 0.05", "0.3 -0.2 0.5") @ T("0.1 0 0", "0 0.4 0")
    p2, u2 = robot.axes[1]
    np.testing.assert_allclose(p2, T2[:3, 3], atol=1e-14)
    np.testing.assert_allclose(u2, T2[:3, 1], atol=1e-14)
    rep = counts(robot)
    assert rep["counts"]["exact"] == rep["counts"]["referee"] == rep["counts"]["symcal"] == 4 * 3 + 6


def test_prismatic_first_joint():
    text = urdf([
        ("lift", "prismatic", "base", "l1", "0 0 0.5", "0 0 0", "0 0 1"),
        ("j1", "revolute", "l1", "l2", "0.1 0 0", "1.5707963267948966 0 0", "0 0 1"),
        ("j2", "revolute", "l2", "tip", "0.3 0 0", "0 0 0", "0 0 1"),
    ])
    robot = parse_urdf(text, tip="tip")
    assert robot.joints == "PRR"
    rep = counts(robot, position_only=True, target=OFF_AXIS_TARGET)
    c = rep["counts"]
    assert c["expected"] == c["exact"] == c["symcal"] == c["referee"] == 4 * 2 + 2 + 6
    po = rep["position_only"]
    assert po["symcal"] == po["referee"] == po["expected_off_axis"] == 4 * 2 + 2 + 3


def test_mimic_joint_on_the_chain_is_refused_and_off_the_chain_reported():
    joints = [
        ("j1", "revolute", "base", "l1", "0 0 0.3", "0 0 0", "0 0 1"),
        ("j2", "revolute", "l1", "tip", "0.3 0 0", "0 0 0", "0 1 0", '<mimic joint="j1" multiplier="2"/>'),
        ("finger", "prismatic", "tip", "f1", "0 0 0.1", "0 0 0", "1 0 0", '<mimic joint="j2"/>'),
    ]
    with pytest.raises(UrdfError, match="j2.*mimics joint 'j1'"):
        parse_urdf(urdf(joints), tip="tip")
    ok = [joints[0], ("j2", "revolute", "l1", "tip", "0.3 0 0", "0 0 0", "0 1 0"), joints[2]]
    robot = parse_urdf(urdf(ok), tip="tip")
    assert robot.mimic == ("finger",) and robot.joints == "RR"


@pytest.mark.parametrize("jtype", ["floating", "planar"])
def test_floating_and_planar_joints_are_refused(jtype):
    text = urdf([("j1", jtype, "base", "l1", "0 0 0", "0 0 0", "0 0 1"),
                 ("j2", "revolute", "l1", "tip", "0.3 0 0", "0 0 0", "0 0 1")])
    with pytest.raises(UrdfError, match=f"j1.*{jtype}"):
        parse_urdf(text, tip="tip")


def _two_axes(angle):
    """Two R axes 0.4 m apart, the second tilted by ``angle`` about x (radians)."""
    return urdf([
        ("j1", "revolute", "base", "l1", "0 0 0.2", "0 0 0", "0 0 1"),
        ("j2", "revolute", "l1", "l2", "0.4 0 0", f"{angle!r} 0 0", "0 0 1"),
        ("j3", "revolute", "l2", "tip", "0.3 0.1 0", "0 1.5707963267948966 0", "0 0 1"),
    ])


@pytest.mark.parametrize("factor, parallel", [(0.0, True), (0.5, True), (0.99, True), (1.01, False), (3.0, False)])
def test_nearly_parallel_axes_at_the_tolerance(factor, parallel):
    robot = parse_urdf(_two_axes(factor * ANGLE_TOL), tip="tip")
    got = [d for d in robot.detected if d.i == 1 and d.k == 2 and d.kind == "parallel"]
    assert bool(got) == parallel
    if parallel:
        assert got[0].deviation == pytest.approx(factor * ANGLE_TOL, rel=1e-6, abs=1e-15)
        assert "w1 = w2" in [str(c).replace("=", "=") for c in map(lambda c: c.ascii, robot.limb.conditions)]
    else:
        assert not any(c.i == 1 and c.k == 2 for c in robot.limb.conditions)
    rep = counts(robot)
    assert rep["counts"]["exact"] == rep["counts"]["referee"] == 4 * 3 + 6


def test_antiparallel_axes_fix_alpha_180_and_intersecting_axes_fix_a_zero():
    text = urdf([
        ("j1", "revolute", "base", "l1", "0 0 0.2", "0 0 0", "0 0 1"),
        ("j2", "revolute", "l1", "l2", "0 0 0.3", "1.5707963267948966 0 0", "0 0 1"),  # meets axis 1
        ("j3", "revolute", "l2", "tip", "0.3 0 0", "3.141592653589793 0 0", "0 0 1"),  # antiparallel to axis 2
    ])
    robot = parse_urdf(text, tip="tip")
    kinds = {(d.i, d.k, d.kind) for d in robot.detected}
    assert {(1, 2, "perpendicular"), (1, 2, "intersecting"), (2, 3, "antiparallel")} <= kinds
    assert robot.limb.fixed["a1"] == 0 and str(robot.limb.fixed["alpha2"]) == "pi"
    rep = counts(robot)
    assert rep["counts"]["exact"] == rep["counts"]["referee"] == rep["counts"]["symcal"] == 18


# -- bad URDFs: one line, exit code 2 ----------------------------------------------------

GOOD = urdf([("j1", "revolute", "base", "l1", "0 0 0.3", "0 0 0", "0 0 1"),
             ("j2", "revolute", "l1", "tip", "0.3 0 0", "0 0 0", "0 1 0")])

BAD = {
    "malformed XML": ('<robot name="x"><link name="a"/>', "tip", "malformed XML"),
    "not a robot": ('<notrobot/>', "tip", "expected <robot>"),
    "missing tip link": (GOOD, "nope", "tip link 'nope' is not in the URDF"),
    "loop (two parents)": (urdf([("j1", "revolute", "base", "a", "0 0 0", "0 0 0", "0 0 1"),
                                 ("j2", "revolute", "a", "tip", "0 0 1", "0 0 0", "0 0 1"),
                                 ("j3", "revolute", "base", "tip", "1 0 0", "0 0 0", "0 0 1")]), "tip", "two parent joints"),
    "loop (no root)": (urdf([("j1", "revolute", "a", "b", "0 0 0", "0 0 0", "0 0 1"),
                             ("j2", "revolute", "b", "a", "0 0 1", "0 0 0", "0 0 1")]), "b", "kinematic loop"),
    "unknown joint type": (urdf([("j1", "hinge", "base", "tip", "0 0 0", "0 0 0", "0 0 1")]), "tip", "unknown type"),
    "zero axis": (urdf([("j1", "revolute", "base", "tip", "0 0 1", "0 0 0", "0 0 0")]), "tip", "zero axis"),
    "bad origin": (GOOD.replace('xyz="0.3 0 0"', 'xyz="0.3 0"'), "tip", "origin xyz must be 3"),
    "xacro": ('<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:macro name="m"/></robot>', "tip", "xacro"),
    # limits are sampled: reversed ones were an internal error (numpy's uniform: high - low < 0)
    "limits reversed": (GOOD.replace('lower="-2" upper="2"', 'lower="2" upper="-2"', 1), "tip",
                        "joint 'j1': limit lower 2 is above upper -2"),
    "limit NaN": (GOOD.replace('lower="-2"', 'lower="nan"', 1), "tip", "limit lower/upper must be finite"),
    "link twice": (GOOD.replace('<link name="l1"/>', '<link name="l1"/><link name="l1"/>'), "tip",
                   "link 'l1' is defined twice"),
    "joint twice": (GOOD.replace('<joint name="j2"', '<joint name="j1"'), "tip", "joint 'j1' is defined twice"),
    # 1e300 m overflowed to a message about the platform's 4x4 home frame, without the file
    "absurd size": (GOOD.replace('xyz="0.3 0 0"', 'xyz="1e300 0 0"'), "tip", "more than 1e308 m from the base origin"),
    "size in mm": (GOOD.replace('xyz="0.3 0 0"', 'xyz="3e6 0 0"'), "tip", "is 3e.06 m from the base origin"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdf_is_one_line_exit_2(case, tmp_path, capsys):
    text, tip, message = BAD[case]
    path = tmp_path / "robot.urdf"
    path.write_text(text)
    with pytest.raises(UrdfError, match=message):
        load_urdf(path, tip)
    assert main(["analyze", str(path), "--tip", tip]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("symcal: error: ") and re.search(message.split("'")[0], err)


def test_no_path_from_base_to_tip(tmp_path, capsys):
    path = tmp_path / "robot.urdf"
    path.write_text(GOOD)
    with pytest.raises(UrdfError, match="no path from base link 'l1' to tip link 'l1'|no path"):
        load_urdf(path, "base", base="l1")
    assert main(["analyze", str(path), "--tip", "base", "--base", "tip"]) == 2
    assert "no path from base link 'tip'" in capsys.readouterr().err


def test_cli_options_errors(tmp_path, capsys):
    path = tmp_path / "robot.urdf"
    path.write_text(GOOD)
    assert main(["analyze", str(path)]) == 2
    assert "--tip LINK" in capsys.readouterr().err
    assert main(["analyze", "3-RPS", "--tip", "x"]) == 2
    assert "for URDF files" in capsys.readouterr().err
    assert main(["analyze", "3-RPS", "--position-only"]) == 2
    assert "serial robots" in capsys.readouterr().err
    assert main(["analyze", str(path), "--tip", "tip", "--position-only", "--target", "1,2"]) == 2
    assert "three numbers" in capsys.readouterr().err
    assert main(["analyze", str(tmp_path / "missing.urdf"), "--tip", "tip"]) == 2
    assert "file not found" in capsys.readouterr().err


def test_cli_json_report(tmp_path, capsys):
    path = tmp_path / "robot.urdf"
    path.write_text(GOOD)
    assert main(["analyze", str(path), "--tip", "tip", "--json", "--position-only", "--target", "0.05,0.03,0.02"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["kind"] == "serial" and rep["joints"] == "RR"
    assert rep["counts"]["exact"] == rep["counts"]["referee"] == 14
    assert rep["position_only"]["symcal"] == rep["position_only"]["referee"] == 11
    assert {"axes": [1, 2], "kind": "perpendicular"}.items() <= rep["detected"][0].items()


# -- chain length -----------------------------------------------------------------------

def test_chain_length_serial_vs_limb():
    with pytest.raises(SpecError, match=f"at most {MAX_JOINTS}"):
        Limb.define("RRRRRRR")
    seven = Limb.define("RRRRRRR", conditions=[f"w{j} perp w{j + 1}" for j in range(1, 7)], serial=True)
    assert serial_check(seven).rank == serial_check(seven).full == 34
    with pytest.raises(SpecError, match="a limb of a mechanism has at most"):
        Mechanism.define("m", [seven.renamed("L1")])



def _generic_chain(n, seed=7):
    """n revolute joints with generic origins (no two axes parallel or meeting)."""
    rng = np.random.default_rng(seed)
    joints = [(f"j{j + 1}", "revolute", f"l{j}", f"l{j + 1}", " ".join(f"{v:.6f}" for v in rng.uniform(0.05, 0.3, 3)),
               " ".join(f"{v:.6f}" for v in rng.uniform(0.3, 1.2, 3) * rng.choice([-1, 1], 3)), "0 0 1")
              for j in range(n)]
    return urdf(joints + [("t", "fixed", f"l{n}", "tip", "0.1 0.05 0.08", "0.3 0.2 0.1", "1 0 0")])


def test_generic_chain_at_the_joint_limit_is_analysed():
    """A generic URDF chain of MAX_SERIAL_JOINTS = 12 revolute joints (the documented limit):
    the exact certificate, symcal's numeric rank and the independent referee all give
    4 * 12 + 6 = 54 (before the certificate evaluated its columns over GF(p) a 10-joint
    chain took 3.5 GB and 145 s; now 0.4 s)."""
    from symcal.model.limbs import MAX_SERIAL_JOINTS

    robot = parse_urdf(_generic_chain(MAX_SERIAL_JOINTS), tip="tip")
    assert robot.joints == "R" * MAX_SERIAL_JOINTS and not robot.detected
    c = analyze_robot(robot)["counts"]
    assert c["expected"] == c["exact"] == c["symcal"] == c["referee"] == 4 * MAX_SERIAL_JOINTS + 6


# -- complete base and tool frames ------------------------------------------------------

def test_user_frames_as_mdh_frames_would_lose_two_parameters():
    """The issue's UR5: K_0 on joint 1's axis and the tool frame on joint 6's axis
    leave MDH+beta's base (5) and tool (2) transforms one sideways translation short
    each (28); symcal's generic K_0 and measured frame give the full 30."""
    ur = ["w1 perp w2", "w2 = w3", "w3 = w4", "w4 perp w5", "w5 perp w6"]
    frames = Limb.define("RRRRRR", conditions=ur + ["w0 = w1", "w6 = w7"], nominal=dict(a1=0, a4=0, a5=0, a0=0, a6=0))
    assert serial_check(frames).rank == 28
    assert serial_check(Limb.define("RRRRRR", conditions=ur, nominal=dict(a1=0, a4=0, a5=0))).rank == 30


# -- the robots of example-robot-data ---------------------------------------------------

ROBOTS = {
    "UR5": ("ur_description/urdf/ur5_robot.urdf", "tool0", None, 30, 25, 27),
    "Panda": ("panda_description/urdf/panda.urdf", "panda_link8", None, 34, 29, 31),
    "TIAGo": ("tiago_description/robots/tiago_no_hand.urdf", "arm_tool_link", "base_link", 36, 31, 33),
    "SO-101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link", None, 26, 23, 23),
}


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_example_robot_data_counts_equal_the_referee(name, robot_data):
    path, tip, base, full, pos_tool, pos_off = ROBOTS[name]
    robot = load_urdf(robot_data / path, tip, base)
    n_r, n_p = robot.joints.count("R"), robot.joints.count("P")
    rep = analyze_robot(robot, configs=30, position_only=True)
    c = rep["counts"]
    # three independent numbers: exact certificate, symcal's model on the URDF geometry, the referee
    assert c["exact"] == c["symcal"] == c["referee"] == rep["rank_check"]["symcal_complete_rank"] == 4 * n_r + 2 * n_p + 6
    assert c["exact"] == full
    po = rep["position_only"]
    assert po["symcal"] == po["referee"] == pos_tool
    on_last = robot.n in po["on_axes"]
    assert po["symcal"] == (4 * n_r + 2 * n_p + 1 if on_last else 4 * n_r + 2 * n_p + 3)
    off = analyze_robot(robot, configs=30, position_only=True, target=OFF_AXIS_TARGET)["position_only"]
    assert not off["on_axes"] and off["symcal"] == off["referee"] == 4 * n_r + 2 * n_p + 3 == pos_off
    # the referee on its own samples, another seed: the same count
    assert referee_rank(robot, configs=25, seed=7).rank == full
    # without tool errors (a joint-placement regressor such as FIGAROH's) the last revolute
    # joint's placement expresses only 2 of the tool's 6 errors (rotation about, translation along its axis)
    assert robot.joints[-1] == "R" and referee_rank(robot, tool_errors=False).rank == full - 4


def test_referee_sees_a_point_on_the_last_axis(robot_data):
    robot = load_urdf(robot_data / ROBOTS["UR5"][0], "tool0")
    assert robot.on_axis((0, 0, 0))[-1] < 1e-12 and robot.on_axis((0, 0, 0.1))[-1] < 1e-12
    on = referee_rank(robot, position_only=True, target=(0, 0, 0.1)).rank
    off = referee_rank(robot, position_only=True, target=(0.01, 0, 0.1)).rank
    assert (on, off) == (25, 27)
    assert math.isfinite(referee_rank(robot).gap)


# -- the TOML form of a serial robot ----------------------------------------------------

def test_toml_serial_robot_equals_its_urdf(ur5):
    from symcal.targets import load_spec

    spec = load_spec(EXAMPLES / "ur5_serial.toml")
    urdf_robot = ur5
    assert spec.joints == urdf_robot.joints == "RRRRRR"
    assert [str(c) for c in spec.limb.conditions] == [str(c) for c in urdf_robot.limb.conditions]
    assert spec.limb.fixed == urdf_robot.limb.fixed
    rep = analyze_robot(spec, configs=30, position_only=True)
    assert rep["counts"]["exact"] == rep["counts"]["referee"] == rep["counts"]["symcal"] == 30
    assert rep["position_only"]["symcal"] == rep["position_only"]["referee"] == 25


SERIAL_TOML = '''name = "arm"
[[limbs]]
joints = "{joints}"
actuated = "all"
axes = [[ {axes} ]]
[platform]
position = [0.4, 0.1, 0.5]
'''


@pytest.mark.parametrize("joints, axes, where, message", [
    ("RR", "{point = [0, 0, 0], direction = [0, 0, 1]}", "limbs[1].axes[1]", "2 axes are needed"),
    ("RU", "{point = [0, 0, 0], direction = [0, 0, 1]}", "limbs[1].joints", "string of R and P"),
    ("RR", "{point = [0, 0, 0], direction = [0, 0, 1]}, {point = [0.3, 0, 0], direction = [0, 0, 0]}",
     "limbs[1].axes[1][2].direction", "zero direction"),
])
def test_toml_serial_robot_errors(joints, axes, where, message, tmp_path, capsys):
    path = tmp_path / "arm.toml"
    path.write_text(SERIAL_TOML.format(joints=joints, axes=axes))
    assert main(["analyze", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and where in err and message in err


def test_toml_serial_robot_two_limbs_refused(tmp_path, capsys):
    path = tmp_path / "arm.toml"
    path.write_text(SERIAL_TOML.format(joints="R", axes="{point = [0, 0, 0], direction = [0, 0, 1]}")
                    + '[[limbs]]\njoints = "R"\n')
    assert main(["analyze", str(path)]) == 2
    assert "one [[limbs]] table" in capsys.readouterr().err


# -- random chains: the three numbers agree, or the report says they do not ---------------

def _random_chain(seed):
    """helpers.random_chain_joints, the moving joints about z, the fixed one's axis x."""
    return urdf([(*j, "1 0 0" if j[1] == "fixed" else "0 0 1") for j in random_chain_joints(seed)])


@pytest.mark.parametrize("seed", range(12))
def test_random_chains_never_disagree_silently(seed):
    """Chains with many exact coincidences (rpy at multiples of 90 deg, zero offsets).
    symcal's complete model and the referee always agree on the count; where the exact
    certificate or the certified set falls short (coaxial revolute joints, interior
    prismatic joints: MDH+beta is not complete there), the report has a warning."""
    from symcal.errors import SingularError

    try:
        robot = parse_urdf(_random_chain(seed), tip="tip")
        rep = analyze_robot(robot, configs=30, position_only=True, target=OFF_AXIS_TARGET)
    except SingularError:
        pytest.skip("no well-conditioned configuration (a degenerate random chain)")
    except SpecError as e:  # e.g. two parallel prismatic joints: a one-line error, not a number
        assert "\n" not in str(e)
        return
    c, rc = rep["counts"], rep["rank_check"]
    assert rc["symcal_complete_rank"] == c["referee"]
    assert rep["position_only"]["symcal"] == rep["position_only"]["referee"]
    if c["exact"] == c["symcal"] == c["referee"]:
        assert rc["agree"] and not rep["warnings"]
    else:
        assert not rc["agree"] and rep["warnings"]


@pytest.mark.parametrize("factor, meet", [(0.0, True), (0.5, True), (0.9, True), (1.2, False), (5.0, False)])
def test_nearly_intersecting_axes_at_the_length_tolerance(factor, meet):
    from symcal.serial.conditions import LENGTH_TOL

    def text(offset):
        return urdf([
            ("j1", "revolute", "base", "l1", "0 0 0.3", "0 0 0", "0 0 1"),
            ("j2", "revolute", "l1", "l2", f"{offset!r} 0 0.2", "1.5707963267948966 0 0", "0 0 1"),  # offset along the common normal
            ("j3", "revolute", "l2", "tip", "0.4 0 0.1", "0 0.3 0", "0 0 1"),
        ])

    size = parse_urdf(text(0.0), tip="tip").size  # the offset changes the size by ~1e-7 relative only
    robot = parse_urdf(text(factor * LENGTH_TOL * size), tip="tip")
    hit = [d for d in robot.detected if (d.i, d.k, d.kind) == (1, 2, "intersecting")]
    assert bool(hit) == meet and (robot.limb.fixed.get("a1") == 0) == meet
    rep = counts(robot)
    assert rep["counts"]["exact"] == rep["counts"]["referee"] == rep["counts"]["symcal"] == 18


def test_angle_tolerance_option(robot_data, capsys):
    """SO-101's wrist axes are 3.7e-6 rad from perpendicular in its URDF: generic at the
    default 1e-7, perpendicular at --angle-tol 1e-5 (the fit then uses exactly 90 deg)."""
    path = robot_data / ROBOTS["SO-101"][0]
    strict = load_urdf(path, "gripper_frame_link")
    loose = load_urdf(path, "gripper_frame_link", angle_tol=1e-5)
    assert "w4 ⊥ w5" not in [str(c) for c in strict.limb.conditions]
    assert "w4 ⊥ w5" in [str(c) for c in loose.limb.conditions]
    d = next(d for d in loose.detected if (d.i, d.k) == (4, 5))
    assert 1e-7 < d.deviation < 1e-5 and d.tolerance == 1e-5
    rep = analyze_robot(loose, configs=30)
    assert rep["counts"]["exact"] == rep["counts"]["symcal"] == rep["counts"]["referee"] == 26
    assert rep["tolerances"]["angle_rad"] == 1e-5
    assert main(["analyze", str(path), "--tip", "gripper_frame_link", "--angle-tol", "1e-5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["tolerances"]["angle_rad"] == 1e-5
    for bad in ("0", "-1", "nan", "0.5"):
        assert main(["analyze", str(path), "--tip", "gripper_frame_link", "--angle-tol", bad]) == 2
        assert "angle tolerance must be a number in (0, 0.01]" in capsys.readouterr().err
    assert main(["analyze", "3-RPS", "--length-tol", "1e-6"]) == 2
    assert "are for URDF files" in capsys.readouterr().err
