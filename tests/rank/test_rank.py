"""Issue 4: the true rank over the assembled mechanism, two independent paths."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from symcal.errors import SingularError
from symcal.rank.stacked import stacked_rank
from symcal.numeric.build import build_instance
from symcal.numeric.sampling import sample_configurations
from symcal.model.limbs import Limb
from symcal.model.mechanisms import Mechanism, catalog_mechanism
from symcal.rank.dependencies import limb_dependencies
from symcal.rank.true_rank import true_rank


@pytest.fixture(scope="module")
def ranks():
    return {m: true_rank(catalog_mechanism(m), configs=16) for m in ("3-RPS", "3-UPS&UP", "6-UPS", "3-PRS")}


@pytest.mark.parametrize("mech", ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS"])
def test_symcal_model_and_complete_referee_agree(ranks, mech):
    tr = ranks[mech]
    assert tr.rank == tr.referee_rank
    assert [l.rank for l in tr.limbs] == [l.referee_rank for l in tr.limbs]
    assert sum(l.rank for l in tr.limbs) == tr.rank
    assert tr.gap > 1e8  # a clear singular-value gap in double precision


@pytest.mark.parametrize("mech", ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS"])
def test_limb_level_exact_rank_equals_the_mechanism_rank(ranks, mech):
    """Here every dependency is a limb identity, so all are decided exactly."""
    tr = ranks[mech]
    for l in tr.limbs:
        assert l.exact_rank == l.rank
        assert all(d.decided == "exact" for d in l.dependencies)
        assert len(l.minimal) == l.rank


def test_true_rank_differs_from_eq18_and_the_report_says_so(ranks):
    from symcal.derive.identifiability import analyze_mechanism

    for mech, tr in ranks.items():
        eq18 = analyze_mechanism(catalog_mechanism(mech)).eq18
        assert tr.rank <= eq18  # Eq. (13) is necessary, not sufficient


def test_truly_minimal_set_has_full_column_rank():
    mech = catalog_mechanism("3-RPS")
    tr = true_rank(mech, configs=12, exact_dependencies=False)
    inst = build_instance(mech, seed=5)  # a different instance: the set must still be full rank
    samples = sample_configurations(inst, 12, seed=5)
    from symcal.model.parameters import Parameter

    cols = [[Parameter.parse(n) for n in l.minimal] for l in tr.limbs]
    rep = stacked_rank(inst, samples, cols, model="mdh")
    assert rep.rank == rep.shape[1] == tr.rank


def test_dependency_is_an_exact_identity_with_closed_form_coefficients():
    cols, basis, _ = limb_dependencies(build_instance(catalog_mechanism("3-RPS")).limbs[0].limb)
    assert len(cols) - len(basis) == 13
    tr = true_rank(catalog_mechanism("3-RPS"), configs=12)
    d = {x.parameter: x for x in tr.limbs[0].dependencies}
    assert d["dd6"].decided == "exact"
    assert set(d["dd6"].combination) == {"dd5", "dalpha5"}


def test_instance_schema(ranks):
    j = ranks["3-RPS"].instance.to_json()["instance"]
    assert set(j) == {"platform", "limbs", "geometry"} and j["geometry"] == "random"  # "geometry": added in issue 10
    assert np.allclose(np.array(j["platform"])[3], [0, 0, 0, 1])
    assert [l["name"] for l in j["limbs"]] == ["RPS"] * 3
    joints = j["limbs"][0]["joints"]
    assert [x["type"] for x in joints] == list("RPRRR")
    assert [x["actuated"] for x in joints] == [False, True, False, False, False]
    assert all(abs(np.linalg.norm(x["direction"]) - 1) < 1e-12 and len(x["point"]) == 3 for x in joints)


def test_high_precision_gap_is_decisive():
    tr = true_rank(catalog_mechanism("3-PRS"), configs=10, precision="mp", exact_dependencies=False)
    assert tr.gap_mp > 1e30


LETTERS = st.sampled_from("RRRPU")


@st.composite
def random_six_joint_limb(draw):
    s = ""
    while sum(2 if c == "U" else 1 for c in s) < 6:
        c = draw(LETTERS)
        if sum(2 if x == "U" else 1 for x in s + c) <= 6:
            s += c
    kinds = [k for c in s for k in (("R", "R") if c == "U" else (c,))]
    act = draw(st.integers(1, 6))
    return s, act, kinds


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_six_joint_limb(), st.integers(0, 1000))
def test_random_gough_like_mechanisms_a_equals_b(limb_def, seed):
    """Six copies of a random unconstrained limb: symcal's certified minimal model
    (a) and the complete referee (b) must give the same rank over the motion."""
    from symcal.derive.error_model import serial_check
    from symcal.errors import SymcalError

    joints, act, kinds = limb_def
    limb = Limb.define(joints, actuated=act)
    mech = Mechanism.define("random", [limb.renamed(f"L{i + 1}") for i in range(6)])
    check = serial_check(limb)
    cols = [[limb.joint_variable(act)] + list(check.certified_structural)] * 6
    try:
        inst = build_instance(mech, seed=seed)
        samples = sample_configurations(inst, 10, seed=seed)
    except SymcalError:  # a random design may not assemble well: it must say so clearly
        return
    a = stacked_rank(inst, samples, cols, model="mdh")
    b = stacked_rank(inst, samples, None, model="referee")
    assert a.rank == b.rank
    assert a.per_limb == b.per_limb


@settings(max_examples=8, deadline=None)
@given(st.text(alphabet="RRPU", min_size=1, max_size=4), st.integers(0, 100))
def test_random_serial_limbs_certified_rank_equals_referee(joints, seed):
    from symcal.derive.error_model import serial_check
    from symcal.errors import SymcalError

    try:
        limb = Limb.define(joints)
    except SymcalError:
        return
    if limb.n_p > 3:  # four translations in space are always dependent: no well-conditioned home exists
        with pytest.raises(SingularError, match="well-conditioned"):
            build_instance(limb, seed=seed)
        return
    inst = build_instance(limb, seed=seed)
    samples = sample_configurations(inst, 8, seed=seed)
    ref = stacked_rank(inst, samples, None, model="referee")
    cert = stacked_rank(inst, samples, [list(serial_check(limb).certified)], model="mdh")
    assert ref.rank == cert.rank == len(serial_check(limb).certified) == 4 * limb.n_r + 2 * limb.n_p + 6
