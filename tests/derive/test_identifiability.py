"""Issue 3: wrenches (Eq. 7) against the paper's as spans, the exact Eq. 13 test, the counts."""

import pytest

from symcal.errors import SingularError
from symcal.exact.linalg import in_span
from symcal.derive.frames import local_frames
from symcal.derive.identifiability import analyze_limb, analyze_mechanism
from symcal.model.catalog import catalog_limb
from symcal.model.limbs import Limb
from symcal.model.mechanisms import catalog_mechanism
from symcal.derive.wrenches import limb_wrenches


def _paper_wrenches(name):
    """Eqs. (22), (27), (29) and Table 1 (SPR) from symcal's frame features, about the
    origin of the reference frame."""
    limb = catalog_limb(name)
    L = local_frames(limb)
    R = L.ring
    def w(k):
        return L.axis(k, "w")
    def force(r, s):
        return list(s) + R.cross(r, s)
    def couple(s):
        return [R.zero] * 3 + list(s)
    if name == "RPS":
        a = L.origin(3)  # S centre
        return limb, [force(a, w(2)), force(a, w(1))]
    if name == "UPS":
        return limb, [force(L.origin(4), w(3))]
    if name == "UP":
        a = L.origin(2)  # U centre
        n1, n2 = R.cross(w(1), w(2)), R.cross(w(2), w(3))
        return limb, [force(a, w(2)), force(a, n2), couple(n1)]
    if name == "SPR":
        a, centre = L.origin(5), L.origin(4)  # R joint on the leg; S centre = a - q w4
        return limb, [force(a, w(4)), force(centre, w(5))]
    raise KeyError(name)


@pytest.mark.parametrize("name,kinds", [
    ("RPS", [("actuation", "force"), ("constraint", "force")]),
    ("UPS", [("actuation", "force")]),
    ("UP", [("constraint", "couple"), ("constraint", "force"), ("constraint", "force")]),
    ("SPR", [("actuation", "force"), ("constraint", "force")]),
])
def test_wrenches_span_the_papers(name, kinds):
    limb, paper = _paper_wrenches(name)
    ws = limb_wrenches(limb)
    R = local_frames(limb).ring
    ours = [list(x.vector) for x in ws.all]
    assert [(x.kind, x.screw_type) for x in ws.all] == kinds
    assert len(ours) == len(paper)
    assert all(in_span(R, ours, p) for p in paper)
    assert all(in_span(R, paper, o) for o in ours)
    # constraint wrenches exactly: reciprocal to every joint twist; actuation: to the passive ones only
    for x in ws.all:
        for j in range(1, limb.n + 1):
            work = R.dot(x.vector, local_frames(limb).joint_twist(j))
            assert (work == 0) == (x.kind == "constraint" or j != limb.actuated)


PAPER_UNIDENTIFIABLE = {
    # Eq. (21)/(22): xi_t,j for j = 7, 8, 9, 11, 14
    "RPS": ["dtheta2", "dalpha2", "dbeta2", "dalpha3", "dalpha4"],
    # Eq. (26)/(27): j = 7, 9..12, 14, 17 (lines) and 8, 13, 15 (free vectors)
    "UPS": ["dalpha1", "dd2", "dalpha2", "dtheta3", "dalpha3", "dbeta3", "da4", "dalpha4", "dd5", "dalpha5"],
    "UP": [],
}


@pytest.mark.parametrize("name", list(PAPER_UNIDENTIFIABLE))
def test_unidentifiable_are_the_papers(name):
    a = analyze_limb(catalog_limb(name))
    assert [p.name for p in a.unidentifiable] == PAPER_UNIDENTIFIABLE[name]


def test_reasons_name_the_geometry():
    a = analyze_limb(catalog_limb("UPS"))
    r = {p.name: set(v) for p, v in a.reasons.items() if p in a.unidentifiable}
    assert r["dd2"] == {"translation normal to the force"}
    assert r["dalpha4"] == {"rotation axis intersects the force line (coplanar)"}
    assert r["dtheta3"] == {"rotation axis parallel to the force line (coplanar)"}  # the leg itself
    up = analyze_limb(catalog_limb("UP"))
    assert all(any(nz) for p, nz in up.products.items() if p in up.model.structural)


def test_zero_decisions_are_identities_not_samples():
    """Every zero is the zero polynomial; every non-zero is a non-zero normal form."""
    a = analyze_limb(catalog_limb("RPS"))
    L = local_frames(a.limb)
    R = L.ring
    for p, nz in a.products.items():
        for w, flag in zip(a.wrenches.all, nz):
            prod = R.dot(w.vector, L.error_twist(p))
            assert (prod != 0) == flag
            assert R.reduce(prod) == prod  # canonical normal form


@pytest.mark.parametrize("mech,non_redundant,eq18,per_limb_n0", [
    ("3-RPS", 60, 45, [5, 5, 5]),
    ("3-UPS&UP", 82, 52, [10, 10, 10, 0]),
])
def test_counts_of_eq9_and_eq18(mech, non_redundant, eq18, per_limb_n0):
    ma = analyze_mechanism(catalog_mechanism(mech))
    assert ma.non_redundant == non_redundant
    assert ma.eq18 == eq18
    assert [a.N_0 for a in ma.limbs] == per_limb_n0
    assert all(a.offset_visible for a in ma.limbs if a.limb.actuated)


def test_identical_limbs_are_derived_once():
    analyze_limb.cache_clear()
    ma = analyze_mechanism(catalog_mechanism("6-UPS"))
    assert analyze_limb.cache_info().misses == 1
    assert len({id(a) for a in ma.limbs}) == 1


def test_singular_limbs_are_refused():
    with pytest.raises(SingularError, match="span only"):
        limb_wrenches(Limb.define("RR", conditions=["w1 = w2"], nominal={"a1": 0}))  # coaxial revolutes
