"""A certified serial count is proven, or it is not called certified (symcal issue 23, B7).

The oracle is independent of symcal: the URDF is read here with ElementTree, every rpy
angle at a multiple of 90 degrees is taken exactly and every other one as the rational
point of the unit circle at tan(x/2) (the URDF's float, exactly), the lengths as the
decimals written, so the chain is exact over the rationals and keeps the coincidences
of its numbers.  A complete, redundant error model (six errors at the base, before every
joint and at the tool: the spatial twists Ad(G) of the prefix frames) is stacked over
random rational configurations and its rank is computed exactly (python-flint
``fmpq_mat``).  That rank is a lower bound of the chain's identifiable count; with the
upper bound 4 n_r + 2 n_p + 6 of any error model it is the count where they meet.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from fractions import Fraction

import numpy as np
import pytest
from helpers import random_chain_joints

pytest.importorskip("yourdfpy")
flint = pytest.importorskip("flint")

from symcal.emit.serial_table import render_serial_table  # noqa: E402
from symcal.serial.analysis import analyze_robot, format_robot_report  # noqa: E402
from symcal.serial.referee import referee_rank  # noqa: E402
from symcal.serial.urdf import parse_urdf  # noqa: E402

_I4 = [[Fraction(int(i == j)) for j in range(4)] for i in range(4)]


def _cos_sin(x: float):
    k = round(x / (math.pi / 2))
    if abs(x - k * math.pi / 2) < 1e-12:
        return [(1, 0), (0, 1), (-1, 0), (0, -1)][k % 4]
    t = Fraction(math.tan(x / 2))
    return (1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)


def _mul(A, B):
    return [[sum(A[i][k] * B[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def _rot(axis: int, c, s):
    R = [row[:] for row in _I4]
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[i][i], R[i][j], R[j][i], R[j][j] = c, -s, s, c
    return R


def _trans(p):
    T = [row[:] for row in _I4]
    for i in range(3):
        T[i][3] = Fraction(p[i])
    return T


def _urdf_chain(text: str, tip: str):
    """``[(placement, kind)]`` base to tip, kind ``R``/``P`` or None (fixed); exact placements."""
    by_child = {j.find("child").get("link"): j for j in ET.fromstring(text).iter("joint")}
    out, link = [], tip
    while link in by_child:
        j = by_child[link]
        o = j.find("origin")
        roll, pitch, yaw = (float(v) for v in o.get("rpy").split())
        T = _mul(_trans(o.get("xyz").split()),
                 _mul(_rot(2, *_cos_sin(yaw)), _mul(_rot(1, *_cos_sin(pitch)), _rot(0, *_cos_sin(roll)))))
        kind = {"revolute": "R", "prismatic": "P", "fixed": None}[j.get("type")]
        assert kind is None or j.find("axis").get("xyz").split() == ["0", "0", "1"]
        out.append((T, kind))
        link = j.find("parent").get("link")
    return out[::-1]


def _adjoint(G):
    """Ad(G): a local error twist (v; w) in frame G -> the spatial twist about the base origin."""
    R = [row[:3] for row in G[:3]]
    p = [G[i][3] for i in range(3)]
    ph = [[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]]
    pR = [[sum(ph[i][k] * R[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    return [R[i] + pR[i] for i in range(3)] + [[Fraction(0)] * 3 + R[i] for i in range(3)]


def exact_count(text: str, tip: str = "tip", seed: int = 0, tool: bool = True) -> tuple[int, int]:
    """(exact rank over Q of the complete error model, 4 n_r + 2 n_p + 6); ``tool=False`` leaves out
    the six tool errors."""
    chain = _urdf_chain(text, tip)
    kinds = "".join(k for _, k in chain if k)
    rng = np.random.default_rng(seed)

    def ratio():
        return Fraction(int(rng.integers(-60, 61)), int(rng.integers(1, 61)))

    rows = []
    for _ in range(len(kinds) + 6):  # 6 (n + 2) columns, 6 rows per configuration
        G = [row[:] for row in _I4]
        blocks = [_adjoint(G)]
        for T, kind in chain:
            G = _mul(G, T)
            if kind is None:
                continue
            blocks.append(_adjoint(G))
            t = ratio()
            G = _mul(G, _rot(2, (1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)) if kind == "R" else _trans([0, 0, t]))
        blocks += [_adjoint(G)] if tool else []
        rows += [[x for b in blocks for x in b[i]] for i in range(6)]
    M = flint.fmpq_mat(len(rows), len(rows[0]), [flint.fmpq(x.numerator, x.denominator) for r in rows for x in r])
    return M.rank(), 4 * kinds.count("R") + 2 * kinds.count("P") + 6


def _urdf(joints) -> str:
    links = ["l0"] + [child for *_, child, _, _ in joints]
    out = ['<robot name="t">'] + [f'<link name="{ln}"/>' for ln in links]
    for name, kind, parent, child, xyz, rpy in joints:
        limit = '<limit lower="-2" upper="2" effort="1" velocity="1"/>' if kind != "fixed" else ""
        out.append(f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                   f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/>{limit}</joint>')
    return "\n".join(out + ["</robot>"])


# test_urdf.py's random chain of seed 228: joints 2 and 3 coaxial (joint 3's origin is joint 2's frame)
RRRPRRR = _urdf([
    ("j1", "revolute", "l0", "l1", "0.19866786754673926 0.0 0.1", "-2.0872916575801366 -1.4105548876486287 -1.5707963267948966"),
    ("j2", "revolute", "l1", "l2", "-0.09399374790636539 0.25533172396331605 0.0", "3.141592653589793 1.4534930326976738 3.141592653589793"),
    ("j3", "revolute", "l2", "l3", "0.0 0.0 0.0", "0.0 0.0 0.0"),
    ("j4", "prismatic", "l3", "l4", "-0.18146410640289395 0.0 0.3637389993807212", "3.141592653589793 0.278090517194308 -0.10500445793125213"),
    ("j5", "revolute", "l4", "l5", "0.14439861818656108 -0.36765367230726986 0.24033603099028633", "-1.5707963267948966 1.5707963267948966 3.141592653589793"),
    ("j6", "revolute", "l5", "l6", "0.0 0.0 0.0", "3.141592653589793 -1.2644610332529116 1.5707963267948966"),
    ("j7", "revolute", "l6", "l7", "0.0 -0.29697018203135905 0.20440074238703587", "1.5707963267948966 3.141592653589793 3.141592653589793"),
    ("t", "fixed", "l7", "tip", "-0.3873767471101335 -0.03039866076937725 -0.2136615424617758", "3.141592653589793 3.141592653589793 3.141592653589793"),
])

# test_urdf.py's random chain of seed 5: joint 3's axis lies in the plane of axes 1 and 2 (theta_2 = 0)
RPPR = _urdf([
    ("j1", "revolute", "l0", "l1", "0.2678341796352691 -0.27021223672787364 0.1", "1.5707963267948966 -0.9599778606004752 -1.9764748846260796"),
    ("j2", "prismatic", "l1", "l2", "-0.003047708058015075 0.36305964287018355 -0.26662863128734876", "1.9914049663643167 1.5707963267948966 1.753724637198773"),
    ("j3", "prismatic", "l2", "l3", "0.0 0.08282420738392277 0.3193516201168357", "0.0 -0.1283109315773152 3.141592653589793"),
    ("j4", "revolute", "l3", "l4", "0.22719462566400828 0.0 0.1870841017465732", "-2.1526566594380174 1.5707963267948966 -1.5707963267948966"),
    ("t", "fixed", "l4", "tip", "-0.09459621490049741 0.0 0.0", "1.5707963267948966 1.5707963267948966 1.5707963267948966"),
])


def test_the_oracle_can_count_less_than_the_bound():
    """Without tool errors the placements before a last revolute joint express only 2 of the tool's 6
    errors: 4 fewer (README, the FIGAROH comparison), here as in the referee without tool errors."""
    assert exact_count(RPPR, tool=False) == (14, 18)
    assert referee_rank(parse_urdf(RPPR, tip="tip"), tool_errors=False).rank == 14


def test_coaxial_chain_is_not_certified_below_its_count():
    """Coaxial revolute joints 2 and 3: MDH+beta has no error for one of the four displacements of
    axis 3 (no translation along y_2), so its columns reach 31 only.  That is a lower bound, not the
    count: the chain has 32 (oracle, = the upper bound, = the referee).  It was reported as
    'exact (certified) 31'."""
    count, full = exact_count(RRRPRRR)
    assert count == full == 32
    rep = analyze_robot(parse_urdf(RRRPRRR, tip="tip"), configs=30)
    c = rep["counts"]
    assert c["referee"] == count and c["expected"] == full
    assert c["exact"] is None and c["exact_lower_bound"] == 31 <= count
    assert not rep["rank_check"]["agree"] and any("not certified" in w for w in rep["warnings"])
    assert "exact: not certified (at least 31, at most 32)" in format_robot_report(rep)
    assert r"Exact rank certificate of the model above & $\geq 31\text{ (not certified)}$" in render_serial_table(rep)


def test_rppr_coincidence_is_detected_and_the_certified_set_holds_on_the_robot():
    """theta_2 = 0 at prismatic joint 2 (axes 1, 2, 3 in one plane) was not detected: the set
    certified at a generic theta_2 had rank 17 on the robot's numbers, which have 18 (oracle)."""
    count, full = exact_count(RPPR)
    assert count == full == 18
    robot = parse_urdf(RPPR, tip="tip")
    rep = analyze_robot(robot, configs=30)
    c = rep["counts"]
    assert c["exact"] == c["symcal"] == c["referee"] == count
    assert rep["rank_check"]["agree"] and not rep["warnings"]
    assert "theta2 = 0 deg" in [d.spec for d in robot.detected]


def _random_chain(seed: int) -> str:
    """test_urdf.py's random chains (helpers.random_chain_joints)."""
    return _urdf(random_chain_joints(seed))


@pytest.mark.parametrize("seed", [5, 12, 14, 44, 49, 57, 94, 134, 168, 172, 185, 193, 208, 228, 251, 259, 268, 277, 318, 320, 354])
def test_random_chain_certified_count_and_set_hold(seed):
    """Chains where the certified count was wrong (coaxial revolute joints: one short; seed 320: the
    rank of the §2.2 set, 19, reported where the repaired set has 20) or the certified set lost rank on
    the robot's numbers (36 of seeds 0..399 of test_urdf.py's generator, 15 here): a certified count is
    the oracle's, the lower bound is never above it, and the certified set has that rank on the robot."""
    text = _random_chain(seed)
    rep = analyze_robot(parse_urdf(text, tip="tip"), configs=30)
    count, full = exact_count(text)
    c = rep["counts"]
    assert c["referee"] == count
    if c["exact"] is not None:
        assert c["exact"] == count == full and c["symcal"] == count
    else:
        assert any("not certified" in w for w in rep["warnings"]) and not rep["rank_check"]["agree"]
    assert c["exact_lower_bound"] <= count
