"""Limb definitions: joint strings, conditions, nominal geometry, catalog, bad input."""

import pytest
import sympy as sp

from symcal.errors import ContradictionError, SpecError
from symcal.model.catalog import CATALOG, catalog_limb
from symcal.model.limbs import Condition, Limb, expand_joints


def test_expansion_numbers_joints_as_the_paper():
    assert expand_joints("UPS") == ("R", "R", "P", "R", "R", "R")
    assert expand_joints("RPS") == ("R", "P", "R", "R", "R")
    l = catalog_limb("UPS")
    assert (l.n, l.n_r, l.n_p, l.actuated, l.passive) == (6, 5, 1, 3, (1, 2, 4, 5, 6))


@pytest.mark.parametrize("text,cond", [
    ("w1 perp w2", Condition(1, 2, "perp")),
    ("w2 ⊥ w1", Condition(1, 2, "perp")),
    ("w2 = w3", Condition(2, 3, "parallel")),
    ("w2 parallel w3", Condition(2, 3, "parallel")),
    ("w3 || w2", Condition(2, 3, "parallel")),
])
def test_condition_syntax(text, cond):
    assert Condition.parse(text) == cond


def test_conditions_fix_alpha_and_joint_types_fix_intersections():
    l = catalog_limb("RPS")
    assert l.fixed["alpha1"] == sp.pi / 2 and l.fixed["alpha2"] == 0
    assert l.fixed["a3"] == 0 and l.fixed["a4"] == 0 and l.fixed["d4"] == 0  # S concurrent
    assert "S joint" in l.fixed_by["a3"]
    assert l.fixed_by["a1"] == "catalog RPS coincidence"  # the catalog's: P axis meets the R axis
    assert "alpha0" in l.free_nominal and "d1" in l.free_nominal


def test_non_adjacent_condition_across_a_prismatic_joint_is_solved():
    l = catalog_limb("UPR")  # w4 = w2 across the P joint 3
    assert l.fixed["theta3"] == sp.pi
    assert "solved" in l.fixed_by["theta3"]


@pytest.mark.parametrize("kwargs,exc,words", [
    (dict(joints="RXS"), SpecError, "unknown joint letter 'X'"),
    (dict(joints="SSS"), SpecError, "at most 6"),
    (dict(joints=""), SpecError, "non-empty"),
    (dict(joints="RPS", actuated=6), SpecError, "out of range 1..5"),
    (dict(joints="RPS", actuated=0), SpecError, "out of range"),
    (dict(joints="RPS", actuated="2"), SpecError, "integer"),
    # the paper's Eq. (24) as printed has 'w2 perp w3' and 'w2 = w3'
    (dict(joints="UPS", conditions=["w1 perp w2", "w2 perp w3", "w2 = w3"]), ContradictionError, "contradict"),
    (dict(joints="RRR", conditions=["w1 = w3", "w1 perp w2"]), ContradictionError, "every configuration"),
    (dict(joints="RPS", conditions=["w1 perp w9"]), SpecError, "w0..w6"),
    (dict(joints="RPS", conditions=["w1 perp"]), SpecError, "cannot parse"),
    (dict(joints="RPS", conditions=["w1 perp w1"]), SpecError, "itself"),
    (dict(joints="RPS", nominal={"theta1": 0}), SpecError, "variable of joint 1"),
    (dict(joints="RPS", nominal={"alpha0": 30}), SpecError, "multiples of 90"),
    (dict(joints="RPS", nominal={"beta2": 1}), SpecError, "beta"),
    (dict(joints="RPS", nominal={"x1": 1}), SpecError, "not a nominal parameter"),
    (dict(joints="RPS", nominal={"a9": 1}), SpecError, "out of range"),
    (dict(joints="UPS", nominal={"a1": 1}), ContradictionError, "U joint"),
    (dict(joints="RPS", conditions=["w1 perp w2"], nominal={"alpha1": 0}), ContradictionError, "contradicts"),
])
def test_bad_limbs_raise_specific_one_line_errors(kwargs, exc, words):
    with pytest.raises(exc) as info:
        Limb.define(**kwargs)
    msg = str(info.value)
    assert words in msg and "\n" not in msg


def test_catalog_is_complete_and_unknown_names_are_refused():
    assert {"RPS", "UPS", "UP", "SPR", "PRS", "PUS", "UPR", "UPU"} <= set(CATALOG)
    with pytest.raises(SpecError, match="unknown limb"):
        catalog_limb("XYZ")


def test_identical_definitions_share_a_key_whatever_the_name():
    a, b = catalog_limb("RPS"), catalog_limb("RPS").renamed("other")
    assert a.key == b.key and hash(a) == hash(b)
