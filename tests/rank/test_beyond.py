"""Beyond the paper's family (issue 15): conditions held by the closure, a claimed
platform motion, overconstrained mechanisms.

Oracles: the relations of a variety are derived symbolically and checked here on
the *numeric* closure (sampled configurations of the instance); the exact Eq. (13)
verdicts on the variety are checked against the numeric projections; the true
rank comes from symcal's model and from the independent POE referee.
"""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest
from helpers import EXAMPLES, import_file

from symcal.cli.app import main
from symcal.errors import ContradictionError, GeometryError, NotSupportedError, SpecError
from symcal.numeric.instance import FLOAT, limb_frames
from symcal.numeric.build import build_instance
from symcal.derive.identifiability import analyze_limb, analyze_mechanism
from symcal.rank.stacked import stacked_matrix
from symcal.model.limbs import Limb
from symcal.model.catalog import CATALOG
from symcal.model.mechanisms import Mechanism, catalog_mechanism
from symcal.derive.variety import limb_variety
from symcal.numeric.motion import check_motion
from symcal.rank.overconstrained import redundant_constraints
from symcal.rank.true_rank import true_rank
from symcal.numeric.sampling import sample_configurations
from symcal.targets import load_spec, parse_spec

UPU = CATALOG["UPU"]


def _upu(**kw):
    return Limb.define("UPU", 3, UPU.conditions, dict(UPU.nominal), **kw)


def _wrap(x):
    return math.atan2(math.sin(x), math.cos(x))


# --------------------------------------------------------------------------------------
# the variety: derived relations, checked on the numeric closure
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["3-UPU-T", "DELTA"])
def test_derived_relations_hold_over_the_sampled_motion(name):
    mech = catalog_mechanism(name)
    inst = build_instance(mech, seed=0)
    S = sample_configurations(inst, 10, seed=3)
    for i, li in enumerate(inst.limbs):
        rel = limb_variety(li.limb).relations
        assert rel, "a held condition or a translational platform gives relations"
        for r in rel:
            home = r.dependent, sum(c * li.home[a - 1] for a, c in r.terms)
            const0 = li.home[r.dependent - 1] - home[1]
            if r.offset_name is None:  # a held condition fixes the constant exactly
                assert abs(_wrap(const0 - math.radians(r.offset_deg))) < 1e-12
            for k in range(10):
                q = S[i][k]
                const = q[r.dependent - 1] - sum(c * q[a - 1] for a, c in r.terms)
                assert abs(_wrap(const - const0)) < 1e-9, (name, str(r), k)


def test_tsai_held_axes_parallel_over_the_motion():
    inst = build_instance(catalog_mechanism("3-UPU-T"), seed=1)
    S = sample_configurations(inst, 8, seed=2)
    for i, li in enumerate(inst.limbs):
        for k in range(8):
            F = limb_frames(li, S[i][k], {}, FLOAT)
            assert np.dot(F[1][:3, 2], F[5][:3, 2]) == pytest.approx(1.0, abs=1e-12)  # w1 = w5


def test_variety_changes_the_exact_verdicts():
    free, tsai = analyze_limb(_upu()), analyze_limb(_upu(held=["w1 = w5"], motion="translational"))
    assert [w.screw_type for w in free.wrenches.constraints] == ["force"]
    assert [w.screw_type for w in tsai.wrenches.constraints] == ["couple"]
    assert free.unidentifiable == ()
    assert {p.name for p in tsai.unidentifiable} == {"dd2", "dd4"}  # translations along w2 = w4: normal to the leg force, no work on a couple
    assert {p.name for p in tsai.unidentifiable_certified} == {"dd2", "da2"}


def test_exact_zero_verdicts_on_the_variety_are_zero_columns_numerically():
    mech = catalog_mechanism("3-UPU-T")
    a = analyze_mechanism(mech)
    inst = build_instance(mech, seed=0)
    S = sample_configurations(inst, 8, seed=4)
    zero = [list(x.unidentifiable_certified) for x in a.limbs]
    live = [[p for p in x.check.certified_structural if p not in x.unidentifiable_certified] for x in a.limbs]
    _, _, _, lam_zero = stacked_matrix(inst, S, zero)
    _, _, _, lam_live = stacked_matrix(inst, S, live)
    for L0, L1 in zip(lam_zero, lam_live):
        assert np.max(np.abs(L0)) < 1e-12
        assert np.min(np.linalg.norm(L1, axis=0)) > 1e-6  # the identifiable ones are seen


# --------------------------------------------------------------------------------------
# a wrongly claimed motion is refused
# --------------------------------------------------------------------------------------

def test_generic_3upu_declared_translational_is_refused_exactly():
    text = 'name = "x"\nmotion = "translational"\n[[limbs]]\ncatalog = "UPU"\ncopies = 3\n'
    with pytest.raises(SpecError, match=r"motion.*'translational' is refused"):
        parse_spec(text, "x.toml")


def test_generic_3upu_declared_translational_is_refused_on_the_instance():
    """The numeric check alone: the generic 3-UPU instance rotates its platform."""
    inst = build_instance(catalog_mechanism("3-UPU"), seed=0)
    S = sample_configurations(inst, 6, seed=1)
    with pytest.raises(GeometryError, match=r"motion 'translational' does not hold on the instance"):
        check_motion(inst, "translational", S)


def test_tsai_off_its_variety_is_refused_on_the_instance():
    mech = catalog_mechanism("3-UPU-T")
    generic = build_instance(catalog_mechanism("3-UPU"), seed=5)
    inst = build_instance(mech, seed=5, home=generic.home)  # home off the variety: the closure does not translate
    S = sample_configurations(inst, 6, seed=1)
    with pytest.raises(GeometryError, match="translational"):
        check_motion(inst, "translational", S)


def test_spatial_mechanism_declared_planar_is_refused():
    mech = Mechanism.define("3-RPS planar?", catalog_mechanism("3-RPS").limbs, motion="planar")
    with pytest.raises(GeometryError, match=r"motion 'planar' does not hold"):
        true_rank(mech, configs=12)


def test_claimed_motions_hold_on_the_instance():
    for name in ("3-UPU-T", "DELTA", "3-RRR"):
        tr = true_rank(catalog_mechanism(name), configs=14)
        assert tr.motion_check["deviation"] < 1e-10


# --------------------------------------------------------------------------------------
# spec syntax
# --------------------------------------------------------------------------------------

BAD = [
    ('motion = 5', r"x.toml: motion: expected \"translational\" or \"planar\""),
    ('motion = "rotational"', r"motion: expected"),
    ('overconstrained = "yes"', r"overconstrained: expected true or false"),
    ('overconstrained = true', r"no constraint is redundant"),
]
BAD_LIMB = [
    ('held = "w1 = w5"', r"limbs\[1\].held: expected an array"),
    ('held = ["w1 ~ w5"]', r"limbs\[1\].held\[1\]: cannot parse condition"),
    ('held = [5]', r"limbs\[1\].held\[1\]: expected a condition string"),
    ('held = ["w1 = w9"]', r"refers to w9"),
    ('held = ["w1 = w2"]', r"relates adjacent axes"),
    ('held = ["w2 = w4"]', r"also a condition of the limb"),
    ('held = ["w1 perp w4"]', r"already holds at every configuration"),  # w1 ⊥ w2 = w4
]


@pytest.mark.parametrize("line,message", BAD)
def test_bad_mechanism_keys(line, message):
    text = f'name = "x"\n{line}\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\n'
    with pytest.raises(SpecError, match=message):
        parse_spec(text, "x.toml")


@pytest.mark.parametrize("line,message", BAD_LIMB)
def test_bad_held(line, message):
    text = f'name = "x"\n[[limbs]]\ncatalog = "UPU"\ncopies = 3\n{line}\n'
    with pytest.raises(SpecError, match=message):
        parse_spec(text, "x.toml")


def test_held_condition_that_no_relation_meets():
    with pytest.raises(ContradictionError, match=r"cannot be met by a relation"):
        limb_variety(Limb.define("RPS", 2, CATALOG["RPS"].conditions, dict(CATALOG["RPS"].nominal), held=["w0 perp w5"]))


def _axes_spec(inst, header, limb_lines):
    """A general-form spec reproducing ``inst`` (its joint axes and home platform frame)."""
    d = inst.to_json()["instance"]

    def f(v):
        return "[" + ", ".join(f"{x:.15g}" for x in v) + "]"

    out = [header, "[platform]", "home = [" + ", ".join(f(r) for r in d["platform"]) + "]", "[[limbs]]", *limb_lines,
           f"copies = {len(d['limbs'])}", "axes = ["]
    for L in d["limbs"]:
        out.append("  [" + ", ".join(f"{{point = {f(j['point'])}, direction = {f(j['direction'])}}}"
                                     for j in L["joints"]) + "],")
    return "\n".join(out + ["]"]) + "\n"


def test_given_geometry_with_held_conditions():
    """A machine's own axes (here Tsai's random instance written out): fitted, its home checked on the
    variety, and the rank on it from both paths equals the random instance's."""
    tsai = build_instance(catalog_mechanism("3-UPU-T"), seed=3)
    text = _axes_spec(tsai, 'name = "Tsai given"\nmotion = "translational"', ['catalog = "UPU"', 'held = ["w1 = w5"]'])
    mech = parse_spec(text, "tsai_axes.toml")
    tr = true_rank(mech)
    assert tr.instance.geometry == "given" and tr.rank == tr.referee_rank == true_rank(catalog_mechanism("3-UPU-T")).rank
    # a generic 3-UPU's axes with the held condition: the home is off the analysed variety
    upu = build_instance(catalog_mechanism("3-UPU"), seed=3)
    text = _axes_spec(upu, 'name = "not Tsai"', ['catalog = "UPU"', 'held = ["w1 = w5"]'])
    with pytest.raises(GeometryError, match=r"limb L1:UPU: the home does not satisfy held 'w1 = w5'"):
        build_instance(parse_spec(text, "upu_axes.toml"))


def test_compact_geometry_with_held_conditions_is_refused():
    text = (EXAMPLES / "tsai_3upu.toml").read_text() + "base_joints = []\n"
    with pytest.raises(SpecError, match="compact geometry forms do not take held conditions"):
        parse_spec(text, "x.toml")


# --------------------------------------------------------------------------------------
# the four mechanisms: both independent paths, counts, CLI
# --------------------------------------------------------------------------------------

FOUR = ["tsai_3upu.toml", "delta_3ruu.toml", "planar_3rrr.toml", "exechon.toml"]


def _analyze_json(target):
    raw = io.BytesIO()
    buf = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")
    with redirect_stdout(buf):
        code = main(["analyze", str(target), "--json", "--quiet"])
    buf.flush()
    return code, json.loads(raw.getvalue().decode("utf-8"))


@pytest.mark.parametrize("example", FOUR)
def test_examples_true_rank_agrees_between_both_paths(example):
    code, rep = _analyze_json(EXAMPLES / example)
    assert code == 0
    rc = rep["rank_check"]
    assert rc["agree"] and rc["referee_rank"] == rep["counts"]["rank"]
    assert rc["gap"] is None or rc["gap"] > 1e6
    assert rep["counts"]["rank"] <= rep["counts"]["non_redundant"]
    assert [e["rank"] for e in rep["limbs"]] == [e["referee_rank"] for e in rep["limbs"]]
    mech = load_spec(EXAMPLES / example)
    if mech.overconstrained:
        o = rep["overconstrained"]
        assert rep["counts"]["eq18_defined"] is False
        assert o["mobility"] == mech.dof == 3 and o["redundant"] == o["constraint_wrenches"] - o["rank"] > 0
    else:
        assert "eq18_defined" not in rep["counts"]
        assert all(e["variety"] for e in rep["limbs"])
    if mech.motion:
        assert rep["motion"]["checked"]["deviation"] < 1e-10


def test_dai_huang_lipkin_counts():
    """3-RRR in space: three identical planar 3-systems, 9 wrenches of rank 3;
    Exechon: the two coplanar UPR limbs share a couple and a force direction."""
    for name, nu in (("planar_3rrr.toml", 6), ("exechon.toml", 2)):
        mech = load_spec(EXAMPLES / name)
        inst = build_instance(mech, seed=0)
        c = redundant_constraints(inst, sample_configurations(inst, 5, seed=1))
        assert (c["redundant"], c["mobility"]) == (nu, 3)


def test_overconstrained_eq18_calibration_is_refused(capsys):
    """Eq. (18) is not defined with redundant constraints: --model eq18 is one line, exit 2;
    emit, simulate and calibrate --simulate run (the least-squares closure)."""
    code = main(["calibrate", "3-RRR", "--simulate", "--model", "eq18", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Eq. (18) is not defined for an overconstrained mechanism" in err
    with pytest.raises(SpecError, match="not defined for an overconstrained"):
        from symcal.calibration import calibrate

        calibrate(catalog_mechanism("3-RRR"), model="eq18")


def _assert_module_is_symcal(mod, inst):
    """At 4 sampled configurations the module's identification matrix equals symcal's on its
    PARAMETERS, and its nominal forward kinematics of their readings reaches them; returns
    (readings, poses)."""
    from symcal.rank.identification import identification_matrix
    from symcal.numeric.kinematics import limb_fk
    from symcal.model.parameters import Parameter

    S = sample_configurations(inst, 4, seed=1)
    params = [[] for _ in inst.limbs]
    for label in mod.PARAMETERS:
        key, name = label.split(".")
        params[int(key[1:]) - 1].append(Parameter.parse(name))
    G = mod.identification_matrix(np.hstack(S))
    for k in range(4):
        ref = identification_matrix(inst, [s[k] for s in S], params)
        np.testing.assert_allclose(G[k], ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    readings = np.array([inst.readings([s[k] for s in S]) for k in range(4)])
    poses, _, ok = mod.forward_kinematics(readings, return_ok=True)
    assert ok.all()
    for k in range(4):
        np.testing.assert_allclose(poses[k], limb_fk(inst, 0, S[0][k]), atol=1e-9)
    return readings, poses


@pytest.mark.parametrize("name", ["3-UPU-T", "DELTA"])
def test_variety_module_matches_symcal(tmp_path, name):
    """The emitted module of a held-condition mechanism reproduces symcal's identification
    matrix, and its forward kinematics reaches the sampled configurations."""
    from symcal.emit.module import render_module

    mech = catalog_mechanism(name)
    src = render_module(mech, seed=0, cse=True, source=f"catalog:{name}")
    path = tmp_path / "variety_mod.py"
    path.write_text(src, encoding="utf-8")
    mod = import_file(path, f"variety_mod_{name.replace('-', '_')}")
    _assert_module_is_symcal(mod, build_instance(mech, seed=0))


def test_held_condition_is_checked_on_the_instance():
    """A held condition without a motion claim: the closure of Tsai's geometry keeps w1 = w5 ..."""
    from symcal.numeric.motion import check_held

    limbs = [_upu(held=["w1 = w5"]).renamed(f"L{k}:UPU") for k in (1, 2, 3)]
    mech = Mechanism.define("held only", limbs)
    inst = build_instance(mech, seed=0)
    S = sample_configurations(inst, 6, seed=1)
    assert check_held(inst, S)["deviation"] < 1e-10
    # ... and a home off the variety is refused, naming the condition
    off = build_instance(mech, seed=0, home=build_instance(catalog_mechanism("3-UPU"), seed=0).home)
    with pytest.raises(GeometryError, match=r"held condition 'w1 = w5' does not hold on the instance"):
        check_held(off, sample_configurations(off, 3, seed=1))
    tr = true_rank(mech, configs=14)
    assert tr.held_check["conditions"] == 3 and tr.rank == tr.referee_rank


def _ls_closure_pose(inst, q0, errors):
    """Third path: the nonlinear least-squares closure of the errored mechanism, solved by
    scipy's least_squares on the limbs' pose residuals (platform pose and passive joints
    unknown, actuated joints fixed), written from limb_fk alone."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    from symcal.numeric.kinematics import limb_fk

    P0 = limb_fk(inst, 0, q0[0])
    passive = [li.passive for li in inst.limbs]

    def unpack(x):
        P = np.eye(4)
        P[:3, :3] = Rotation.from_rotvec(x[3:6]).as_matrix() @ P0[:3, :3]
        P[:3, 3] = P0[:3, 3] + x[:3]
        qs, k = [q.copy() for q in q0], 6
        for q, ps in zip(qs, passive):
            for j in ps:
                q[j - 1] += x[k]
                k += 1
        return P, qs

    def residual(x):
        P, qs = unpack(x)
        out = []
        for i, q in enumerate(qs):
            T = limb_fk(inst, i, q, errors[i])
            out += [T[:3, 3] - P[:3, 3], Rotation.from_matrix(T[:3, :3] @ P[:3, :3].T).as_rotvec()]
        return np.concatenate(out)

    x0 = np.zeros(6 + sum(len(p) for p in passive))
    sol = least_squares(residual, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    P, _ = unpack(sol.x)
    return np.r_[P[:3, 3] - P0[:3, 3], Rotation.from_matrix(P[:3, :3] @ P0[:3, :3].T).as_rotvec()]


@pytest.mark.parametrize("example", ["planar_3rrr.toml", "exechon.toml"])
def test_least_squares_closure_matches_finite_differences(example):
    """The least-squares closure model (Wᵀ)⁺Λ of symcal's path equals the derivative of the
    nonlinear least-squares closure of the errored mechanism (central differences)."""
    from symcal.rank.identification import identification_matrix
    from symcal.model.parameters import all_parameters

    mech = load_spec(EXAMPLES / example)
    inst = build_instance(mech, seed=0)
    S = sample_configurations(inst, 2, seed=1)
    rng = np.random.default_rng(7)
    params = [list(all_parameters(li.n)) for li in inst.limbs]
    for k in range(2):
        q = [s[k] for s in S]
        G = identification_matrix(inst, q, params)
        eta = [rng.normal(size=len(p)) for p in params]
        lin = G @ np.concatenate(eta)
        eps = 1e-6
        plus = _ls_closure_pose(inst, q, [{p.name: eps * v for p, v in zip(ps, e)} for ps, e in zip(params, eta)])
        minus = _ls_closure_pose(inst, q, [{p.name: -eps * v for p, v in zip(ps, e)} for ps, e in zip(params, eta)])
        fd = (plus - minus) / (2 * eps)
        np.testing.assert_allclose(fd, lin, rtol=1e-5, atol=1e-6 * np.abs(lin).max())


def test_precise_is_refused_for_overconstrained():
    with pytest.raises(NotSupportedError, match="--precise"):
        true_rank(catalog_mechanism("3-RRR"), precision="mp")


def test_planar_mechanism_in_the_plane():
    tr = true_rank(catalog_mechanism("3-RRR"))
    ip = tr.motion_check["in_plane"]
    assert ip["rank"] == ip["referee_rank"] and ip["saturated"]
    assert ip["rank"] < tr.rank  # the out-of-plane errors are seen in space only
    n = np.array(tr.motion_check["normal"])
    z = tr.instance.platform[:3, 2]  # every axis of 3-RRR is parallel to the platform's z axis (w3 = w4)
    assert abs(abs(float(n @ z)) - 1.0) < 1e-9


@pytest.mark.parametrize("name", ["3-UPU-T", "DELTA"])
def test_variety_wrenches_are_the_numeric_complement_at_home(name):
    """The exact wrenches on the variety, evaluated at home (plot.home_wrenches), annihilate every
    joint twist of the numeric limb: the variety's wrench system is the instance's."""
    from symcal.rank.identification import joint_twists
    from symcal.numeric.plot import home_wrenches

    inst = build_instance(catalog_mechanism(name), seed=0)
    for i, li in enumerate(inst.limbs):
        J = joint_twists(inst, i, li.home, about=np.zeros(3))
        for w in home_wrenches(inst, i):
            wr = np.r_[w.force, w.moment]
            work = wr @ J
            if w.kind == "constraint":
                assert np.max(np.abs(work)) < 1e-10 * np.linalg.norm(wr)
            else:  # actuation: no work on the passive joints
                passive = [j - 1 for j in li.passive]
                assert np.max(np.abs(work[passive])) < 1e-10 * np.linalg.norm(wr)


def test_list_shows_the_new_mechanisms(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "3-UPU-T   3xUPU-T held w1 = w5, motion translational  (alias tsai)" in out
    assert "3-RRR     3xRRR, motion planar, overconstrained" in out


def test_table_shows_held_conditions_and_the_variety():
    from symcal.emit.latex import render_table

    tex = render_table(analyze_mechanism(catalog_mechanism("3-UPU-T")))
    assert r"held by the closure:} $\boldsymbol{w}_{1} = \boldsymbol{w}_{5}$" in tex
    assert r"$q_{4} = 0^{\circ} - q_{2}$, $q_{5} = \kappa_{5} - q_{1}$" in tex
    assert "held by the closure" not in render_table(analyze_mechanism(catalog_mechanism("3-UPU")))


# --------------------------------------------------------------------------------------
# overconstrained: the least-squares closure in the forward kinematics, the module and
# the calibration (one model)
# --------------------------------------------------------------------------------------

def _closure_twist(P, P0):
    from scipy.spatial.transform import Rotation

    return np.r_[P[:3, 3] - P0[:3, 3], Rotation.from_matrix(P[:3, :3] @ P0[:3, :3].T).as_rotvec()]


@pytest.mark.parametrize("example", ["planar_3rrr.toml", "exechon.toml"])
def test_parallel_fk_is_the_least_squares_closure(example):
    """parallel_fk of an errored overconstrained machine: (1) the same pose as the independent
    scipy least-squares closure of _ls_closure_pose (to the O(θ³) difference between its rotation
    vector and vee(skew) residual); (2) a stationary point, J^T r = 0; (3) its central differences
    in the errors equal (W^T)^+ Λ; (4) the nominal machine closes exactly."""
    from symcal.numeric.instance import errors_per_limb
    from symcal.rank.identification import identification_matrix
    from symcal.numeric.kinematics import _system, closure_residual
    from symcal.numeric.forward import parallel_fk
    from symcal.numeric.newton import LS_GRADIENT_TOL
    from symcal.model.parameters import all_parameters

    mech = load_spec(EXAMPLES / example)
    inst = build_instance(mech, seed=0)
    S = sample_configurations(inst, 2, seed=1)
    rng = np.random.default_rng(11)
    params = [list(all_parameters(li.n)) for li in inst.limbs]
    for k in range(2):
        q = [s[k] for s in S]
        a = inst.measured_values(q)
        nominal = parallel_fk(inst, a, start=q)
        assert closure_residual(inst, nominal.q) < 1e-12
        eta = [rng.normal(size=len(p)) for p in params]

        def errs(scale):
            return [{p.name: scale * v for p, v in zip(ps, e)} for ps, e in zip(params, eta)]

        big = errs(1e-4)
        c = parallel_fk(inst, a, start=q, errors=big)
        r, J, _ = _system(inst, list(c.q), c.platform, errors_per_limb(inst, big), FLOAT)
        assert np.linalg.norm(r) > 1e-6  # it does not assemble rigidly ...
        assert np.linalg.norm(J.T @ r) <= LS_GRADIENT_TOL  # ... and the pose is the least-squares closure
        ref = _ls_closure_pose(inst, q, big)
        np.testing.assert_allclose(_closure_twist(c.platform, nominal.platform), ref, atol=1e-9)
        eps = 1e-6
        fd = (_closure_twist(parallel_fk(inst, a, start=q, errors=errs(eps)).platform, nominal.platform)
              - _closure_twist(parallel_fk(inst, a, start=q, errors=errs(-eps)).platform, nominal.platform)) / (2 * eps)
        lin = identification_matrix(inst, q, params) @ np.concatenate(eta)
        np.testing.assert_allclose(fd, lin, rtol=1e-5, atol=1e-6 * np.abs(lin).max())



@pytest.mark.parametrize("example", ["planar_3rrr.toml", "exechon.toml"])
def test_overconstrained_module_matches_symcal(tmp_path, capsys, example):
    """`symcal emit` of an overconstrained mechanism: the module's identification matrix is
    symcal's (W^T)^+ Λ on the truly minimal columns; its forward kinematics is the same
    least-squares closure as symcal's (nominal: the sampled configurations; with errors: the
    same poses)."""
    from symcal.numeric.forward import forward_kinematics

    out = tmp_path / "over_mod.py"
    assert main(["emit", str(EXAMPLES / example), "-o", str(out), "--quiet"]) == 0
    mod = import_file(out, f"over_{example.split('.')[0]}")
    mech = load_spec(EXAMPLES / example)
    inst = build_instance(mech, seed=0)
    tr = true_rank(mech)
    assert len(mod.PARAMETERS) == tr.rank  # the truly minimal set over all columns
    readings, poses = _assert_module_is_symcal(mod, inst)
    eta = np.random.default_rng(2).normal(size=len(mod.PARAMETERS)) * 1e-3
    errors = [{} for _ in inst.limbs]
    for label, v in zip(mod.PARAMETERS, eta):
        key, name = label.split(".")
        errors[int(key[1:]) - 1][name] = v
    got, _, ok = mod.forward_kinematics(readings, eta, return_ok=True)
    lib, _, ok_lib = forward_kinematics(inst, readings, errors=errors)
    # both continue from home under the errors; near the Exechon example's ill-conditioned home
    # (closure condition 437, against 35-140 at the samples) some continuations fail in both: ok False
    # and NaN rows, never a wrong pose (README, "What the other commands do")
    both = ok & ok_lib
    assert both.sum() >= (4 if example == "planar_3rrr.toml" else 2)
    assert np.all(np.isnan(got[~ok])) and np.all(np.isnan(lib[~ok_lib]))
    assert np.max(np.abs(got[both] - lib[both])) < 1e-9
    assert np.max(np.abs(got[both] - poses[both])) > 1e-5  # the errors moved the platform


#: Simulated errors scaled by this (``error_scale``): the minimal set of the least-squares closure is a
#: first-order notion; at the default errors the Exechon's nonlinear remainder exceeds the noise (README:
#: 7951 -> 567 um), at a tenth of them it is below.
OVER_ERROR_SCALE = 0.1


@pytest.fixture(scope="module")
def over_calibrated(tmp_path_factory):
    from symcal import calibration as C

    out = {}
    for example in ("planar_3rrr.toml", "exechon.toml"):
        mech = load_spec(EXAMPLES / example)
        res = C.calibrate(mech, seed=0, n_poses=40, n_validation=20, error_scale=OVER_ERROR_SCALE)
        res.calibration["spec"]["hash"] = C.spec_fingerprint(str(EXAMPLES / example))  # as the CLI records it
        d = tmp_path_factory.mktemp("overcal")
        (d / "calibration.json").write_text(json.dumps(res.calibration), encoding="utf-8")
        out[example] = (mech, res, d)
    return out


@pytest.mark.parametrize("example", ["planar_3rrr.toml", "exechon.toml"])
def test_overconstrained_simulated_calibration_reaches_the_noise(over_calibrated, example):
    """Simulate (the true machine's poses by the least-squares closure) -> calibrate (the same
    model): the held-out rms reaches the noise, the reduced chi-square is about 1, and the
    identified set is the truly minimal one of the combined model (machine rank + frame + probe)."""
    mech, r, _ = over_calibrated[example]
    print(f"{example}: position rms {r.position_rms_before:.3g} -> {r.position_rms_after:.3g} m, orientation "
          f"{r.orientation_rms_before:.3g} -> {r.orientation_rms_after:.3g} rad, "
          f"chi2 {r.calibration['metrics']['chi2_reduced']:.3f}")
    assert not r.skipped
    assert r.position_rms_after <= 3 * r.position_noise
    assert r.orientation_rms_after <= 5 * r.orientation_noise
    assert r.position_rms_before >= 10 * r.position_rms_after
    assert r.calibration["metrics"]["chi2_reduced"] < 2.0
    assert r.position_rms_after_true <= 2 * r.position_noise


@pytest.mark.parametrize("example", ["planar_3rrr.toml", "exechon.toml"])
def test_overconstrained_emit_calibration(over_calibrated, example, capsys):
    """emit --calibration of an overconstrained machine: the module's calibrated forward
    kinematics equals the library's (the same least-squares closure under the calibration) on
    the held-out readings, and compensate() inverts it."""
    from symcal import calibration as C

    mech, r, d = over_calibrated[example]
    out = d / "machine.py"
    assert main(["emit", str(EXAMPLES / example), "--calibration", str(d / "calibration.json"), "-o", str(out),
                 "--quiet"]) == 0
    m = import_file(out, f"overcal_{example.split('.')[0]}")
    inst = build_instance(mech, seed=0)
    S = sample_configurations(inst, 6, seed=4)
    qs = [[s[k] for s in S] for k in range(6)]
    readings = np.array([inst.readings(q) for q in qs])
    poses, _, ok = m.calibrated_forward_kinematics(readings, return_ok=True)
    lib, cfgs = C.measured_poses(inst, inst.measured_from_readings(readings),
                                 C.load_calibration(r.calibration, inst), starts=qs)
    both = ok & np.array([c is not None for c in cfgs])
    assert both.sum() >= 4
    assert np.max(np.abs(poses[both] - lib[both])) < 1e-9
    back, ok_back = m.compensate(poses[both], return_ok=True)
    assert ok_back.all() and np.max(np.abs(back - readings[both])) < 1e-8


def test_planar_closure_in_plane_is_exact_out_of_plane_is_the_limb_mean():
    """What a planar machine's calibration measures (README): under the least-squares closure
    the 3-RRR's in-plane pose error (δp in the plane, δω along n) is that of the square planar
    Eq. (8) (every limb's passive twists and its actuation wrench are in-plane, the complement is
    block diagonal, so no weighting enters), while its out-of-plane pose error (δp · n, δω ⊥ n),
    which every limb constrains fully, is the MEAN of the three limbs' out-of-plane error twists:
    the equal weighting of the closure decides it (the assembly-error part)."""
    from symcal.rank.identification import error_twist, identification_matrix, joint_twist
    from symcal.model.parameters import all_parameters

    mech = catalog_mechanism("3-RRR")
    inst = build_instance(mech, seed=0)
    tr = true_rank(mech)
    n = np.array(tr.motion_check["normal"])
    e1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    inp = np.array([np.r_[e1, 0, 0, 0], np.r_[e2, 0, 0, 0], np.r_[0, 0, 0, n]])  # (3, 6) in-plane rows
    out = np.array([np.r_[n, 0, 0, 0], np.r_[0, 0, 0, e1], np.r_[0, 0, 0, e2]])
    S = sample_configurations(inst, 3, seed=2)
    rng = np.random.default_rng(5)
    params = [list(all_parameters(li.n)) for li in inst.limbs]
    for k in range(3):
        q = [s[k] for s in S]
        F = [limb_frames(li, qi, {}, FLOAT) for li, qi in zip(inst.limbs, q)]
        c = F[0][-1][:3, 3]
        G = identification_matrix(inst, q, params)
        # the square planar model: in-plane twists, one actuation wrench per limb
        Wp, col = [], 0
        blocks = []
        for i, (li, Fi) in enumerate(zip(inst.limbs, F)):
            Jp = inp @ np.array([joint_twist(Fi, "R", j, c) for j in li.passive]).T  # (3, 2)
            w = np.linalg.svd(Jp)[0][:, 2]  # the in-plane complement, as a twist-space direction
            E = np.array([error_twist(Fi, p, c) for p in params[i]]).T
            Wp.append(w)
            blocks.append((i, col, col + len(params[i]), E))
            col += len(params[i])
        Wp = np.array(Wp)  # (3 limbs, 3)
        for i, c0, c1, E in blocks:
            eta = rng.normal(size=c1 - c0)
            xi = G[:, c0:c1] @ eta
            # in-plane: w_l · xi_in = w_l · (E_l eta_l) for every limb l (zero for l != i)
            rhs = np.zeros(3)
            rhs[i] = Wp[i] @ (inp @ (E @ eta))
            np.testing.assert_allclose(inp @ xi, np.linalg.solve(Wp, rhs), atol=1e-10 * np.abs(E).max() * 10)
            # out of plane: the mean of the limbs' out-of-plane end errors (only limb i has errors here)
            np.testing.assert_allclose(out @ xi, (out @ (E @ eta)) / 3, atol=1e-10 * np.abs(E).max() * 10)
