"""Issue 2: the paper's minimal serial models come out of the code, and symcal
certifies (and where needed repairs) them, checked against an independent referee."""

import pytest

from symcal.derive.error_model import minimal_model, serial_check
from symcal.derive.frames import local_frames
from symcal.model.limbs import Limb
from symcal.model.catalog import catalog_limb
from symcal.model.parameters import Parameter

P = Parameter.parse


def names(ps):
    return [p.name for p in ps]


# --- the paper's lists -------------------------------------------------------------------
RPS_EQ21 = "dtheta0 dd0 da0 dalpha0 dd1 dalpha1 dtheta2 dalpha2 dbeta2 da3 dalpha3 dd4 da4 dalpha4 dd5 da5 dalpha5 dtheta6 dd6"
UPS_EQ26 = ("dtheta0 dd0 da0 dalpha0 dd1 da1 dalpha1 dd2 dalpha2 dtheta3 dalpha3 dbeta3 da4 dalpha4 dd5 da5 dalpha5 "
            "dd6 da6 dalpha6 dtheta7 dd7")
UP_EQ28 = "dtheta0 dd0 da0 dalpha0 dd1 da1 dalpha1 dd2 dalpha2 dtheta3 dalpha3 dtheta4 dd4"
SPR_TABLE1 = "dtheta0 dd0 da0 dalpha0 dd1 da1 dalpha1 dd2 da2 dalpha2 dalpha3 dbeta3 dtheta4 dalpha4 dd5 da5 dalpha5 dtheta6 dd6"


@pytest.mark.parametrize("limb,expected,offset", [
    ("RPS", RPS_EQ21, "dd2"), ("UPS", UPS_EQ26, "dd3"), ("UP", UP_EQ28, None), ("SPR", SPR_TABLE1, "dd4"),
])
def test_structural_errors_are_the_papers(limb, expected, offset):
    m = minimal_model(catalog_limb(limb))
    assert names(m.structural) == expected.split()
    assert m.N == len(expected.split())
    assert (m.actuated_offset.name if m.actuated_offset else None) == offset
    # every encoder offset is kept, the prismatic one included (Eq. 5)
    assert names(m.encoder_offsets) == [catalog_limb(limb).joint_variable(j).name for j in range(1, m.limb.n + 1)]


def _paper_twists(limb_name):
    """The paper's Eq. (21)/(26)/(28) twists built from symcal's frame features."""
    limb = catalog_limb(limb_name)
    L = local_frames(limb)
    R = L.ring
    n = limb.n
    tcp = L.origin(n + 2)
    def sub(u, v):
        return [R.reduce(x - y) for x, y in zip(u, v)]
    def scale(c, u):
        return [R.reduce(c * x) for x in u]
    w, u, v = (lambda k: L.axis(k, "w")), (lambda k: L.axis(k, "u")), (lambda k: L.axis(k, "v"))
    def line(r, s):
        return R.cross(r, s) + list(s)
    def free(s):
        return list(s) + [R.zero] * 3
    b = sub(L.origin(0), tcp)
    if limb_name == "RPS":
        a, q, d1, d6 = sub(L.origin(3), tcp), R.gen("q2"), R.gen("d1"), R.gen("d6")
        A2 = sub(a, scale(q, w(2)))
        return limb, [
            line(b, w(0)), free(w(0)), free(u(1)), line(sub(A2, scale(d1, w(1))), u(1)),
            free(w(1)), line(A2, u(2)),
            line(a, w(2)), line(a, u(3)), line(a, v(3)),
            free(u(4)), line(a, u(4)),
            free(w(4)), free(u(5)), line(a, u(5)),
            free(w(5)), free(u(6)), line(scale(-d6, w(6)), u(6)),
            [R.zero] * 3 + w(6), free(w(6)),
        ]
    if limb_name == "UPS":
        a, q, d1, d7 = sub(L.origin(4), tcp), R.gen("q3"), R.gen("d1"), R.gen("d7")
        Au = sub(a, scale(q, w(3)))
        return limb, [
            line(b, w(0)), free(w(0)), free(u(1)), line(sub(Au, scale(d1, w(1))), u(1)),
            free(w(1)), free(u(2)), line(Au, u(2)),
            free(w(2)), line(Au, u(3)),
            line(a, w(3)), line(a, u(4)), line(a, v(4)),
            free(u(5)), line(a, u(5)),
            free(w(5)), free(u(6)), line(a, u(6)),
            free(w(6)), free(u(7)), line(scale(-d7, w(7)), u(7)),
            [R.zero] * 3 + w(7), free(w(7)),
        ]
    a, d1, d4 = sub(L.origin(2), tcp), R.gen("d1"), R.gen("d4")  # UP: a is the U centre
    return limb, [
        line(b, w(0)), free(w(0)), free(u(1)), line(sub(a, scale(d1, w(1))), u(1)),
        free(w(1)), free(u(2)), line(a, u(2)),
        free(w(2)), line(a, u(3)),
        line(a, w(3)), line(scale(-d4, w(4)), u(4)),
        [R.zero] * 3 + w(4), free(w(4)),
    ]


@pytest.mark.parametrize("limb_name", ["RPS", "UPS", "UP"])
def test_unit_twists_are_exactly_the_papers(limb_name):
    """Eq. (21), (26), (28): exact identities in all joint variables and dimensions."""
    limb, paper = _paper_twists(limb_name)
    L = local_frames(limb)
    R = L.ring
    tcp = L.origin(limb.n + 2)
    m = minimal_model(limb)
    assert len(paper) == len(m.structural)
    for p, expected in zip(m.structural, paper):
        t = L.error_twist(p)
        about_tcp = [R.reduce(x + y) for x, y in zip(t[:3], R.cross(t[3:], tcp))] + t[3:]
        assert all(R.is_zero(x - y) for x, y in zip(about_tcp, expected)), p.name


def test_sympy_twists_about_tcp_match_the_ring():
    m = minimal_model(catalog_limb("UP"))
    M = m.twists()
    assert M.shape == (6, m.serial_count)
    # the tool's dtheta4 is a pure rotation about z4 through the TCP: (0; w4)
    col = m.parameters.index(P("dtheta4"))
    assert list(M[:3, col]) == [0, 0, 0]


def test_backward_algorithm_keeps_the_first_d_of_a_parallel_run():
    scara = Limb.define("RRPR", conditions=["w1 = w2", "w2 = w3", "w3 = w4"])
    fw, bw = minimal_model(scara, "forward"), minimal_model(scara, "backward")
    assert fw.N == bw.N == 4 * 3 + 2 + 6 - 4
    dfw = {p.name for p in fw.structural if p.kind == "d"}
    dbw = {p.name for p in bw.structural if p.kind == "d"}
    assert "dd1" not in dfw  # merged into the encoder offset dd3
    assert {p.name for p, _ in fw.redundant} >= {"dd1", "dd2", "dd4"}
    assert dfw == dbw  # the run holds the P joint, so both keep its offset


# --- complete and minimal: exact certificate, then an independent referee --------------

SERIAL = {
    "6R arm": Limb.define("RRRRRR", conditions=["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5", "w5 perp w6"],
                          nominal={"a3": 0, "a4": 0, "d5": 0}),
    "SCARA": Limb.define("RRPR", conditions=["w1 = w2", "w2 = w3", "w3 = w4"]),
    "two prismatic (RPRP)": Limb.define("RPRP"),
    "Cartesian PPPR": Limb.define("PPPR", conditions=["w1 perp w2", "w2 perp w3"]),
    **{name: catalog_limb(name) for name in ("RPS", "UPS", "UP", "SPR", "PRS", "PUS", "UPR", "UPU")},
}


@pytest.mark.parametrize("name", list(SERIAL))
def test_certified_model_is_complete_and_minimal(name):
    limb = SERIAL[name]
    c = serial_check(limb)
    full = 4 * limb.n_r + 2 * limb.n_p + 6
    assert c.full == full and len(c.certified) == full
    # every encoder offset survives the repair
    assert set(c.model.encoder_offsets) <= set(c.certified)


@pytest.mark.parametrize("name,dup", [("RPS", "dtheta2 = dtheta3"), ("UPS", "dtheta3 = dtheta4"),
                                       ("SPR", "dtheta4 = dtheta3"), ("UPR", "dd4 = dd2"), ("UPU", "dd4 = dd2")])
def test_section_2_2_leaves_exact_duplicates_for_coaxial_or_cross_p_parallel_axes(name, dup):
    """A finding, not a target: the paper's rules keep two identical columns here."""
    c = serial_check(catalog_limb(name))
    assert c.rank == c.full - 1 and not c.minimal
    assert any(d.startswith(dup) and "exact identity" in d for d in c.dependencies)


@pytest.mark.parametrize("name", ["6R arm", "SCARA", "two prismatic (RPRP)", "UP", "PRS", "PUS"])
def test_paper_model_is_already_minimal_elsewhere(name):
    c = serial_check(SERIAL[name])
    assert c.minimal and c.complete and not c.removed


@pytest.mark.parametrize("name", ["6R arm", "SCARA", "two prismatic (RPRP)", "RPS", "UPS", "SPR", "UPR"])
def test_certified_model_against_the_independent_referee(name):
    """Numeric, independent path: POE referee with 6 errors on every link."""
    from symcal.rank.stacked import stacked_rank
    from symcal.numeric.build import build_instance
    from symcal.numeric.sampling import sample_configurations

    limb = SERIAL[name]
    inst = build_instance(limb, seed=1)
    samples = sample_configurations(inst, 12, seed=1)
    full = 4 * limb.n_r + 2 * limb.n_p + 6
    ref = stacked_rank(inst, samples, None, model="referee")
    cert = stacked_rank(inst, samples, [list(serial_check(limb).certified)], model="mdh")
    assert ref.rank == full
    assert cert.rank == full == cert.shape[1]  # full column rank: minimal and complete


@pytest.mark.parametrize("name", ["RPS", "UPS", "SPR", "UPR", "two prismatic (RPRP)", "SCARA"])
def test_modular_error_twists_are_the_ring_elements_at_the_point(name):
    """The error twists of the serial certificate are evaluated over GF(p) from the link
    transforms (modular_error_twists): exactly the values of the ring's normal forms of
    every error twist (LocalFrames about K_0) at the same point of the variety."""
    import numpy as np

    from symcal.exact.ring import TrigRing
    from symcal.exact.modular import evaluate_mod, flint_point, modular_point
    from symcal.derive.frames import LocalFrames, frame_variables, modular_error_twists
    from symcal.model.parameters import all_parameters

    limb = SERIAL[name]
    R = TrigRing(*frame_variables(limb))
    L = LocalFrames(limb, 0, ring=R)
    params = all_parameters(limb.n)
    rng = np.random.default_rng(3)
    for _ in range(3):
        pt = modular_point(R, rng)
        fpt = flint_point(pt)
        want = [[evaluate_mod(e, pt, fpt) for e in L.ferror_twist(p)] for p in params]
        assert modular_error_twists(limb, R, pt, params) == want


def test_serial_certificate_of_a_generic_12_joint_chain_forms_no_polynomial(monkeypatch):
    """The documented chain limit (MAX_SERIAL_JOINTS = 12), every dimension symbolic: the
    certificate evaluates the transforms over GF(p) and never forms the frames'
    polynomials, which grow exponentially with the chain (a 10-joint URDF chain took
    3.5 GB).  Rank 4 * 12 + 6 = 54, the upper bound: complete and minimal."""
    import symcal.derive.error_model as em
    from symcal.model.limbs import MAX_SERIAL_JOINTS

    def refuse(limb):
        raise AssertionError("the symbolic frames were built")

    monkeypatch.setattr(em, "local_frames", refuse)
    limb = Limb.define("R" * MAX_SERIAL_JOINTS, serial=True)
    c = serial_check.__wrapped__(limb)
    assert c.rank == c.full == 4 * MAX_SERIAL_JOINTS + 6 and c.minimal and not c.removed
