"""Given machine geometry (issue 10): specs with the nominal geometry of real machines.

The four example machines (6-UPS, 6-PUS, 3-RPS, 3-PRS; real dimensions, uneven
joint angles, directions not multiples of 90°) are loaded from ``examples/``.
Checked: the fit reproduces the given axes, the instance closes at home and
round-trips through its JSON, the true rank on the given geometry agrees with the
independent POE referee (and with the random-instance rank of the same limb
definitions), and bad geometry gives one-line errors naming file, key, copy and
the violated condition with its deviation (CLI exit code 2).
"""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from helpers import EXAMPLES

from symcal.cli.app import main
from symcal.errors import SingularError, SpecError
from symcal.numeric.build import build_instance
from symcal.numeric.given import GEOMETRY_RTOL, axes_from_json, instance_from_axes
from symcal.numeric.kinematics import closure_residual, limb_fk
from symcal.model.mechanisms import Mechanism, catalog_mechanism
from symcal.rank.true_rank import true_rank
from symcal.rank.report import build_report
from symcal.targets import load_spec, parse_spec

MACHINES = {
    "hexapod_ups.toml": "6-UPS",
    "hexapod_pus.toml": None,  # no catalog 6-PUS: compared with a random 6 x PUS instance
    "tripod_rps.toml": "3-RPS",
    "tripod_prs.toml": "3-PRS",
    "hexapod_rus.toml": None,  # RUS: catalog limb, no catalog mechanism
    "tripod_rps_axes.toml": "3-RPS",  # the general form
}


def line_distance(p, u, q, v):
    """Max of the direction difference and the distance of point q from line (p, u)."""
    p, u, q, v = (np.asarray(x, dtype=float) for x in (p, u, q, v))
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    d = q - p
    return max(float(np.linalg.norm(u - v)), float(np.linalg.norm(d - (d @ u) * u)))


@pytest.fixture(scope="module")
def machines():
    out = {}
    for f in MACHINES:
        m = load_spec(EXAMPLES / f)
        out[f] = (m, build_instance(m))
    return out


@pytest.mark.parametrize("f", list(MACHINES))
def test_given_geometry_is_used_and_closes(machines, f):
    m, inst = machines[f]
    assert m.geometry is not None and inst.geometry == "given"
    assert closure_residual(inst, inst.home) < 1e-12
    # the seed does not change a given geometry
    other = build_instance(m, seed=7)
    for a, b in zip(inst.limbs, other.limbs):
        assert np.array_equal(a.base, b.base) and a.nominal == b.nominal and np.array_equal(a.home, b.home)
    # geometry is not part of the mechanism's identity
    assert replace(m, geometry=None) == m and hash(replace(m, geometry=None)) == hash(m)


@pytest.mark.parametrize("f", list(MACHINES))
def test_instance_reproduces_the_given_axes(machines, f):
    m, inst = machines[f]
    body = inst.to_json()["instance"]
    assert np.max(np.abs(np.array(body["platform"]) - np.array(m.geometry.platform))) < 1e-15
    # compact forms are expanded exactly; the general-form example is printed to 9 digits, so
    # it meets its conditions to ~1e-9 and the exact instance moves its lines by that much
    tol = 1e-8 if m.geometry.form == "axes" else 1e-12
    for copy_axes, out in zip(m.geometry.axes, body["limbs"]):
        assert len(copy_axes) == len(out["joints"])
        for (p, u), j in zip(copy_axes, out["joints"]):
            assert line_distance(p, u, j["point"], j["direction"]) < tol


@pytest.mark.parametrize("f", list(MACHINES))
def test_fixed_values_are_exact_and_angles_are_not_quarter_turns(machines, f):
    m, inst = machines[f]
    generic = []
    for li in inst.limbs:
        for key, v in li.limb.fixed.items():
            assert li.exact[key] == v and li.nominal[key] == float(v)
        for key in li.limb.free_nominal:
            if key.startswith("alpha") and not key.endswith("0"):
                generic.append(math.degrees(li.nominal[key]) % 90)
    # the machine's own (non-90°) angles reach the numeric model
    assert generic and all(1e-6 < g < 90 - 1e-6 for g in generic)


@pytest.mark.parametrize("f", list(MACHINES))
def test_instance_round_trips_through_json(machines, f):
    m, inst = machines[f]
    text = json.dumps(inst.to_json())
    axes, platform, readings = axes_from_json(json.loads(text))
    again = instance_from_axes(m, axes, platform, readings)
    assert json.dumps(again.to_json()) == text or _same_lines(again.to_json(), inst.to_json())
    assert np.allclose(again.home_readings, inst.home_readings, rtol=0, atol=1e-15)
    for a, b in zip(again.limbs, inst.limbs):
        assert np.allclose(a.base, b.base, rtol=0, atol=1e-12)
        # angles compare modulo 2 pi (a joint at exactly 180 deg may come out as -180 deg)
        dh = np.where(np.array(a.limb.kinds) == "R", np.angle(np.exp(1j * (a.home - b.home))), a.home - b.home)
        assert np.max(np.abs(dh)) < 1e-12
        assert a.nominal.keys() == b.nominal.keys()
        assert all(abs(math.remainder(a.nominal[k] - b.nominal[k], 2 * math.pi) if k.startswith(("theta", "alpha"))
                       else a.nominal[k] - b.nominal[k]) < 1e-12 for k in a.nominal)


def _same_lines(ja, jb):
    for la, lb in zip(ja["instance"]["limbs"], jb["instance"]["limbs"]):
        for a, b in zip(la["joints"], lb["joints"]):
            if line_distance(a["point"], a["direction"], b["point"], b["direction"]) > 1e-12:
                return False
    return True


def test_home_reading(machines):
    m, inst = machines["hexapod_ups.toml"]
    assert np.allclose(inst.home_readings, [0.7120, 0.7085, 0.7133, 0.7101, 0.7092, 0.7117], rtol=0, atol=0)
    assert np.allclose(inst.readings(inst.home), inst.home_readings, rtol=0, atol=1e-15)
    assert inst.to_json()["instance"]["home_reading"] == [0.7120, 0.7085, 0.7133, 0.7101, 0.7092, 0.7117]
    m2, inst2 = machines["tripod_rps.toml"]  # no home_reading: a reading is the displacement from home
    assert np.array_equal(inst2.home_readings, np.zeros(3))


@pytest.fixture(scope="module")
def ranks(machines):
    out = {}
    for f, cat in MACHINES.items():
        m, _ = machines[f]
        given = true_rank(m, configs=20)
        ref_mech = catalog_mechanism(cat) if cat else Mechanism.define(f"6-{m.limbs[0].joints}", list(m.limbs))
        out[f] = (given, true_rank(ref_mech, configs=20))
    return out


@pytest.mark.parametrize("f", list(MACHINES))
def test_true_rank_on_given_geometry_agrees_with_referee(ranks, machines, f):
    given, random = ranks[f]
    assert given.instance.geometry == "given"
    assert given.rank == given.referee_rank  # two independent paths on the given geometry
    assert given.gap > 1e6
    # the real machines have no special coincidence beyond their limb's conditions:
    # their rank is the generic (random-instance) rank of the same limb definitions
    assert random.instance.geometry == "random" and random.rank == random.referee_rank
    assert given.rank == random.rank
    assert [l.rank for l in given.limbs] == [l.rank for l in random.limbs]


def test_analyze_json_uses_the_given_geometry(machines):
    m, inst = machines["tripod_rps.toml"]
    rep = build_report(m, configs=12)
    assert rep["rank_check"]["geometry"] == "given" and rep["instance"]["geometry"] == "given"
    assert rep["counts"]["rank"] == rep["rank_check"]["referee_rank"]
    for copy_axes, out in zip(m.geometry.axes, rep["instance"]["limbs"]):
        for (p, u), j in zip(copy_axes, out["joints"]):
            assert line_distance(p, u, j["point"], j["direction"]) < 1e-12


def test_random_instances_refit_exactly():
    """instance_from_axes inverts to_json on random instances of every catalog family
    (incl. UPU's non-adjacent condition and the passive UP limb)."""
    for name, seed in [(n, s) for n in ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS", "3-UPU"] for s in range(4)]:
        m = catalog_mechanism(name)
        inst = build_instance(m, seed=seed)
        axes, platform, readings = axes_from_json(inst.to_json())
        fit = instance_from_axes(m, axes, platform, readings)
        assert closure_residual(fit, fit.home) < 1e-12
        assert _same_lines(fit.to_json(), inst.to_json())
        for i in range(len(fit.limbs)):
            assert np.max(np.abs(limb_fk(fit, i, fit.limbs[i].home) - inst.platform)) < 1e-12


# ---------------------------------------------------------------------------------------
# bad geometry: one line, file + key + copy + condition + deviation; CLI exit 2
# ---------------------------------------------------------------------------------------

def _axes_toml(limbs) -> str:
    rows = []
    for L in limbs:
        rows.append("[" + ", ".join(
            f"{{point = {json.dumps([float(x) for x in j['point']])}, direction = {json.dumps([float(x) for x in j['direction']])}}}"
            for j in L["joints"]) + "]")
    return "axes = [\n  " + ",\n  ".join(rows) + "]\n"


@pytest.fixture(scope="module")
def hexapod_axes(machines):
    m, inst = machines["hexapod_ups.toml"]
    body = inst.to_json()["instance"]
    head = f'name = "hexapod axes"\n[platform]\nhome = {json.dumps(body["platform"])}\n[[limbs]]\ncatalog = "UPS"\ncopies = 6\n'
    return head, body["limbs"]


def _shift(L, copy, joint, offset):
    j = L[copy - 1]["joints"][joint - 1]
    j["point"] = [float(x) for x in np.add(j["point"], offset)]


def _normal(L, copy, a, b):
    u = np.array(L[copy - 1]["joints"][a - 1]["direction"])
    v = np.array(L[copy - 1]["joints"][b - 1]["direction"])
    n = np.cross(u, v)
    return n / np.linalg.norm(n)


def _bad_variants(head, limbs):
    out = {}
    L = json.loads(json.dumps(limbs))
    _shift(L, 4, 2, 1e-3 * _normal(L, 4, 1, 2))
    out["u_miss"] = (head + _axes_toml(L), "limbs[1].axes[4][2] (copy 4, joint 2)",
                     "U joint 1-2: axes intersect (a1 = 0): axes 1 and 2 miss each other by 1.000e-03 m")
    L = json.loads(json.dumps(limbs))
    _shift(L, 2, 5, 1e-3 * _normal(L, 2, 4, 5))  # the S centre is off the leg's S axis
    out["s_miss"] = (head + _axes_toml(L), "limbs[1].axes[2][5] (copy 2, joint 5)",
                     "S joint 4-6: axes concurrent (a4 = 0): axes 4 and 5 miss each other by 1.000e-03 m")
    L = json.loads(json.dumps(limbs))
    _shift(L, 5, 3, 2e-3 * _normal(L, 5, 2, 3))  # leg shifted off the U centre
    out["leg_miss_u"] = (head + _axes_toml(L), "limbs[1].axes[5][3] (copy 5, joint 3)", "(a2 = 0)")
    L = json.loads(json.dumps(limbs))
    del L[6 - 1]["joints"][5]
    out["count"] = (head + _axes_toml(L), "limbs[1].axes[6] (copy 6)", "6 axes are needed; got 5")
    L = json.loads(json.dumps(limbs))
    L[3 - 1]["joints"][3 - 1]["direction"] = [0.0, 0.0, 0.0]
    out["zero"] = (head + _axes_toml(L), "limbs[1].axes[3][3].direction (copy 3, joint 3)", "zero direction")
    L = json.loads(json.dumps(limbs))
    u1 = np.array(L[0]["joints"][0]["direction"])
    u2 = np.array(L[0]["joints"][1]["direction"])
    L[0]["joints"][1]["direction"] = [float(x) for x in math.cos(0.01) * u2 + math.sin(0.01) * u1]
    out["perp"] = (head + _axes_toml(L), "limbs[1].axes[1][2] (copy 1, joint 2)",
                   "'w1 ⊥ w2': axes 1 and 2 must be perpendicular; they are at 89.427042 deg (deviation 1.000e-02 rad)")
    L = json.loads(json.dumps(limbs))
    u3 = np.array(L[1]["joints"][2]["direction"])
    tilt = _normal(L, 2, 3, 4) if abs(u3 @ L[1]["joints"][3]["direction"]) < 0.999 else np.cross(u3, [0.0, 0.0, 1.0])
    tilt = tilt / np.linalg.norm(tilt)
    L[1]["joints"][3]["direction"] = [float(x) for x in math.cos(0.02) * u3 + math.sin(0.02) * tilt]
    out["parallel"] = (head + _axes_toml(L), "limbs[1].axes[2][4] (copy 2, joint 4)",
                       "'w3 = w4': axes 3 and 4 must be parallel in the same sense")
    prs = (EXAMPLES / "tripod_prs.toml").read_text().replace("rod_length = 0.36", "rod_length = 0.35")
    out["no_closure"] = (prs, "limbs[1].rod_length (copy 1)", "the platform does not close at home")
    rps = (EXAMPLES / "tripod_rps.toml").read_text() + "base_axes = [[0, 1, 0], [1, 0, 0], [0.6, 0.8, 0]]\n"
    out["rps_axis_not_perp"] = (rps, "limbs[1] (copy 1, derived axis 2)", "'w1 ⊥ w2'")
    rus = (EXAMPLES / "hexapod_rus.toml").read_text().replace("rod_length = 0.45", "rod_length = [0.45, 0.45, 0.449, 0.45, 0.45, 0.45]")
    platform_side = (EXAMPLES / "tripod_rps.toml").read_text().replace(
        'catalog = "RPS"', 'joints = "RPS"\nactuated = 2\nnominal = {a1 = 0, a2 = 0, d3 = 0}\n'
        'conditions = ["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5", "w5 = w6"]')
    out["platform_side"] = (platform_side, "platform.home (copy 1 of limbs[1])",
                            "'w5 = w6': axis 5 and the platform z axis must be parallel in the same sense")
    out["rus_no_closure"] = (rus, "limbs[1].rod_length[3] (copy 3)", "the platform does not close at home")
    # a finite but absurd coordinate overflowed into "coincides with the base joint (distance inf m)"
    ups = (EXAMPLES / "hexapod_ups.toml").read_text()
    out["absurd_point"] = (ups.replace("[0.495134, 0.065186, 0.0]", "[1e300, 0.065186, 0.0]", 1),
                           "limbs[1].base_joints[1][1]", "1e+300 is not a machine's coordinate (at most 1e+06")
    out["absurd_angle"] = (ups.replace("rpy_deg = [0.5, -0.3, 1.2]", "rpy_deg = [0.5, -0.3, 1.2e7]", 1),
                           "platform.rpy_deg[3]", "1.2e+07 is not a machine's coordinate")
    L = json.loads(json.dumps(limbs))
    L[0]["joints"][0]["point"][0] = 2e6
    out["absurd_axis_point"] = (head + _axes_toml(L), "limbs[1].axes[1][1].point[1]",
                                "2e+06 is not a machine's coordinate")
    return out


BAD = ["u_miss", "s_miss", "leg_miss_u", "count", "zero", "perp", "parallel", "no_closure", "rps_axis_not_perp",
       "rus_no_closure", "platform_side", "absurd_point", "absurd_angle", "absurd_axis_point"]


@pytest.mark.parametrize("case", BAD)
def test_bad_geometry_one_line_error(hexapod_axes, case):
    text, key, needle = _bad_variants(*hexapod_axes)[case]
    with pytest.raises(SpecError) as exc:
        parse_spec(text, source="machine.toml")
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"machine.toml: {key}: "), msg
    assert needle in msg, msg


@pytest.mark.parametrize("case", BAD)
def test_bad_geometry_cli_exit_2(hexapod_axes, case, tmp_path, capsys):
    text, key, needle = _bad_variants(*hexapod_axes)[case]
    path = tmp_path / "machine.toml"
    path.write_text(text, encoding="utf-8")
    assert main(["analyze", str(path), "--no-rank"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert key in err and needle in err


def test_good_general_form_is_accepted(hexapod_axes):
    head, limbs = hexapod_axes
    m = parse_spec(head + _axes_toml(limbs), source="machine.toml")
    assert m.geometry.form == "axes"
    inst = build_instance(m)
    assert inst.geometry == "given" and closure_residual(inst, inst.home) < 1e-12


def test_tolerance_is_relative_to_the_machine_size(hexapod_axes):
    """A U that misses by well under GEOMETRY_RTOL x size is accepted (and made exact)."""
    head, limbs = hexapod_axes
    L = json.loads(json.dumps(limbs))
    size = max(np.linalg.norm(j["point"]) for l in L for j in l["joints"])
    _shift(L, 4, 2, 0.1 * GEOMETRY_RTOL * size * _normal(L, 4, 1, 2))
    inst = build_instance(parse_spec(head + _axes_toml(L)))
    assert inst.limbs[3].nominal["a1"] == 0.0 and closure_residual(inst, inst.home) < 1e-12


@pytest.mark.parametrize("snippet, key, needle", [
    ('[platform]\nhome = [[1,0,0,0],[0,1,0,0],[0,0,1,0.5]]\n', "platform.home", "4x4"),
    ('[platform]\nhome = [[1,0.1,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]\n', "platform.home", "orthonormal"),
    ('[platform]\nposition = [0, 0, 0.5]\ncolour = 1\n', "platform", "unknown key"),
])
def test_bad_platform(snippet, key, needle):
    text = (EXAMPLES / "tripod_rps.toml").read_text().split("[platform]")[0] + snippet + \
        "[[limbs]]\ncatalog = \"RPS\"\ncopies = 3\nbase_joints = [[0.4,0,0],[-0.2,0.35,0],[-0.2,-0.35,0]]\n" \
        "platform_joints = [[0.2,0,0],[-0.1,0.17,0],[-0.1,-0.17,0]]\n"
    with pytest.raises(SpecError) as exc:
        parse_spec(text, source="m.toml")
    assert str(exc.value).startswith(f"m.toml: {key}") and needle in str(exc.value)


def test_geometry_needs_every_limb_and_the_platform():
    base = 'name = "x"\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\nbase_joints = [[0.4,0,0],[-0.2,0.35,0],[-0.2,-0.35,0]]\n' \
           'platform_joints = [[0.2,0,0],[-0.1,0.17,0],[-0.1,-0.17,0]]\n'
    with pytest.raises(SpecError, match=r"limbs\[1\]: geometry keys need the platform's home pose"):
        parse_spec(base)
    with pytest.raises(SpecError, match="give either axes"):
        parse_spec(base + 'axes = []\n[platform]\nposition = [0, 0, 0.5]\n')
    with pytest.raises(SpecError, match=r"^<string>: platform: the platform's home pose is given but no limb's geometry"):
        parse_spec('name = "x"\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\n[platform]\nposition = [0, 0, 0.5]\n')
    two = base.replace('copies = 3', 'copies = 2').replace(',[-0.2,-0.35,0]]', ']').replace(',[-0.1,-0.17,0]]', ']')
    with pytest.raises(SpecError, match=r"limbs\[2\]: the machine's geometry is given for the other limbs"):
        parse_spec(two + '[[limbs]]\ncatalog = "RPS"\n[platform]\nposition = [0, 0, 0.5]\n')


def test_singular_home_is_an_error(tmp_path, capsys):
    """Six vertical legs: the platform can turn about z and slide with every leg locked."""
    pts = [[round(0.4 * math.cos(math.radians(a)), 6), round(0.4 * math.sin(math.radians(a)), 6), 0.0]
           for a in (10, 110, 130, 230, 250, 350)]
    text = (f'name = "flat"\n[platform]\nposition = [0, 0, 0.6]\n[[limbs]]\ncatalog = "UPS"\ncopies = 6\n'
            f"base_joints = {pts}\nplatform_joints = {pts}\n")
    with pytest.raises(SingularError, match=r"^flat\.toml: platform\.home: flat: the given geometry is singular at home"):
        parse_spec(text, source="flat.toml")
    path = tmp_path / "flat.toml"
    path.write_text(text)
    assert main(["analyze", str(path), "--no-rank"]) == 2
    assert "singular at home" in capsys.readouterr().err


def test_antiparallel_axes_are_named(hexapod_axes):
    head, limbs = hexapod_axes
    L = json.loads(json.dumps(limbs))
    L[0]["joints"][3]["direction"] = [-x for x in L[0]["joints"][3]["direction"]]  # S first axis against the leg
    with pytest.raises(SpecError, match=r"limbs\[1\]\.axes\[1\]\[4\] \(copy 1, joint 4\): 'w3 = w4'.*180\.000000 deg.*"
                                        r"reverse one of the two directions$"):
        parse_spec(head + _axes_toml(L))


# ---------------------------------------------------------------------------------------
# property: any compact-form machine of sensible dimensions fits exactly
# ---------------------------------------------------------------------------------------

from hypothesis import HealthCheck, assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from symcal.numeric.compact import axes_from_joints  # noqa: E402
from symcal.model.catalog import catalog_limb  # noqa: E402

COPIES = {"UPS": 6, "PUS": 6, "RUS": 6, "RPS": 3, "PRS": 3}


def _random_machine(family, seed):
    rng = np.random.default_rng(seed)
    k = COPIES[family]
    base_r, plat_r = rng.uniform(0.3, 0.6), rng.uniform(0.1, 0.3)
    ang_b = np.sort(rng.uniform(0, 360, k))
    ang_p = np.sort(rng.uniform(0, 360, k))
    B = np.c_[base_r * np.cos(np.radians(ang_b)), base_r * np.sin(np.radians(ang_b)), rng.uniform(-0.02, 0.02, k)]
    S = np.c_[plat_r * np.cos(np.radians(ang_p)), plat_r * np.sin(np.radians(ang_p)), np.zeros(k)]
    R = np.linalg.qr(np.eye(3) + 0.05 * rng.normal(size=(3, 3)))[0]
    R = R * np.sign(np.diag(R))  # close to the identity, det +1
    P = np.eye(4)
    P[:3, :3], P[:3, 3] = R, [rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(0.4, 0.7)]
    A, C = None, None
    if family in ("PUS", "PRS"):
        A = np.c_[rng.normal(scale=0.3, size=(k, 2)), np.ones(k)]  # inclined rails
    if family == "RUS":
        tang = np.cross([0.0, 0.0, 1.0], B)
        tang /= np.linalg.norm(tang, axis=1)[:, None]
        radial = np.cross(tang, [0.0, 0.0, 1.0])
        phi = rng.uniform(0.3, 1.2, k)
        C = B + 0.12 * (np.cos(phi)[:, None] * radial + np.sin(phi)[:, None] * np.array([0.0, 0.0, 1.0]))
    return B, S, P, A, C


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(COPIES)), st.integers(0, 10_000))
def test_compact_form_fits_exactly(family, seed):
    B, S, P, A, C = _random_machine(family, seed)
    limb = catalog_limb(family)
    mech = Mechanism.define(f"{COPIES[family]}-{family}", [limb.renamed(f"L{i + 1}:{family}") for i in range(len(B))])
    axes = axes_from_joints(family, B, S, P, A, None, C)
    try:
        inst = instance_from_axes(mech, axes, P)
    except SingularError:
        assume(False)  # a random design can be singular at home; that is reported, not fitted
    assert closure_residual(inst, inst.home) < 1e-12
    for given_axes, out in zip(axes, inst.to_json()["instance"]["limbs"]):
        for (p, u), j in zip(given_axes, out["joints"]):
            assert line_distance(p, u, j["point"], j["direction"]) < 1e-12
    for li in inst.limbs:
        for key, v in li.limb.fixed.items():
            assert li.nominal[key] == float(v)


# ---------------------------------------------------------------------------------------
# front door: any value under a geometry key is a one-line SymcalError, never a crash
# ---------------------------------------------------------------------------------------

from symcal.errors import SymcalError  # noqa: E402


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if not isinstance(v, float) or math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    return "[" + ", ".join(_toml(x) for x in v) + "]"


_scalar = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64), st.integers(-3, 3), st.booleans(),
                    st.text(max_size=3))
_value = st.recursive(_scalar, lambda inner: st.one_of(
    st.lists(inner, max_size=7), st.dictionaries(st.sampled_from(["point", "direction", "x"]), inner, max_size=3)),
    max_leaves=40)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["axes", "base_joints", "platform_joints", "base_axes", "rod_length", "home_reading",
                        "crank_joints", "platform.home", "platform.position", "platform.rpy_deg"]), _value)
def test_geometry_keys_never_crash(key, value):
    base = (
        'name = "fuzz"\n[platform]\nposition = [0.006, 0.004, 0.62]\n[[limbs]]\ncatalog = "PRS"\ncopies = 3\n'
        "base_joints = [[0.3, 0.0, 0.3], [-0.15, 0.27, 0.3], [-0.15, -0.27, 0.3]]\n"
        "platform_joints = [[0.14, 0.0, 0.0], [-0.07, 0.12, 0.0], [-0.07, -0.12, 0.0]]\n"
    )
    if key.startswith("platform."):
        sub = key.split(".")[1]
        spec = base.replace("position = [0.006, 0.004, 0.62]\n", "" if sub == "position" else "position = [0.006, 0.004, 0.62]\n")
        spec = spec.replace("[platform]\n", f"[platform]\n{sub} = {_toml(value)}\n")
    elif key in ("base_joints", "platform_joints"):
        spec = "\n".join(l for l in base.splitlines() if not l.startswith(key)) + f"\n{key} = {_toml(value)}\n"
    elif key == "axes":
        spec = "\n".join(l for l in base.splitlines() if not l.startswith(("base_joints", "platform_joints"))) + \
            f"\naxes = {_toml(value)}\n"
    else:
        spec = base + f"{key} = {_toml(value)}\n"
    try:
        parse_spec(spec, source="fuzz.toml")
    except SymcalError as e:
        assert "\n" not in str(e) and str(e).startswith("fuzz.toml: ")
