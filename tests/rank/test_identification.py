"""Identification matrices: (a) MDH+β path vs (b) the independent POE referee."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from symcal.errors import GeometryError, SingularError, SpecError
from symcal.rank.identification import identification_matrix, joint_twists, limb_error_twists
from symcal.rank.referee import Referee
from symcal.rank.selection import minimal_selection, preference_order
from symcal.rank.stacked import stacked_matrix, stacked_rank
from symcal.numeric.build import build_instance
from symcal.numeric.kinematics import limb_fk
from symcal.numeric.forward import parallel_fk
from symcal.numeric.sampling import configuration, sample_configurations
from symcal.model.limbs import Limb
from symcal.model.catalog import catalog_limb
from symcal.model.mechanisms import catalog_mechanism
from symcal.model.parameters import Parameter, all_parameters

MECHANISMS = ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS"]
K = 20  # configurations per mechanism (each UPS limb gives 1 row per configuration)


@pytest.fixture(scope="module")
def setups():
    out = {}
    for name in MECHANISMS:
        inst = build_instance(catalog_mechanism(name), seed=0)
        out[name] = (inst, sample_configurations(inst, K, seed=1))
    return out


def _pose_delta(T1, T0):
    return np.r_[T1[:3, 3] - T0[:3, 3], Rotation.from_matrix(T1[:3, :3] @ T0[:3, :3].T).as_rotvec()]


# -- serial chains ---------------------------------------------------------------------

SERIAL = [Limb.define("RRRRRR"), catalog_limb("RPS"), catalog_limb("UPS"), catalog_limb("UP"), catalog_limb("PRS")]


@pytest.mark.parametrize("limb", SERIAL, ids=lambda l: l.name)
def test_serial_rank_all_parameters_vs_referee(limb):
    inst = build_instance(limb, seed=0)
    S = sample_configurations(inst, 12, seed=1)
    a = stacked_rank(inst, S)
    b = stacked_rank(inst, S, model="referee")
    expected = 4 * limb.n_r + 2 * limb.n_p + 6
    assert a.shape[1] == 5 * limb.n + 7 and b.shape[1] == 6 * (limb.n + 1)
    assert a.rank == b.rank == expected
    assert a.gap > 1e8 and b.gap > 1e8


def test_error_twists_match_finite_differences_of_fk():
    """Eq. (2): every unit error twist is the derivative of the Eq. (1) chain."""
    inst = build_instance(catalog_limb("UPS"), seed=4)
    q = configuration(sample_configurations(inst, 1, seed=2), 0)[0]
    params = all_parameters(inst.limbs[0].n)
    E = limb_error_twists(inst, 0, q, params)
    eps = 1e-6
    for col, p in enumerate(params):
        d = _pose_delta(limb_fk(inst, 0, q, errors={p.name: eps}), limb_fk(inst, 0, q, errors={p.name: -eps}))
        assert np.allclose(d / (2 * eps), E[:, col], atol=1e-8), p.name
    J = joint_twists(inst, 0, q)
    for j, kind in enumerate(inst.limbs[0].limb.kinds, 1):
        p = Parameter("theta" if kind == "R" else "d", j)
        assert np.allclose(J[:, j - 1], E[:, params.index(p)])


# -- mechanisms ------------------------------------------------------------------------

@pytest.mark.parametrize("name", MECHANISMS)
def test_mechanism_rank_mdh_equals_referee(setups, name):
    inst, S = setups[name]
    a = stacked_rank(inst, S)
    b = stacked_rank(inst, S, model="referee")
    assert a.shape == (6 * K, sum(5 * li.n + 7 for li in inst.limbs))
    assert b.shape == (6 * K, sum(6 * (li.n + 1) for li in inst.limbs))
    assert a.rank == b.rank
    assert a.per_limb == b.per_limb
    assert a.decomposes and b.decomposes
    assert a.gap > 1e6 and b.gap > 1e6
    assert a.rank < 6 * K  # not limited by the number of rows


def test_per_limb_rank_from_projections_equals_column_blocks(setups):
    inst, S = setups["3-UPS&UP"]
    A, labels, slices, projections = stacked_matrix(inst, S)
    rank = np.linalg.matrix_rank
    tol = 1e-8
    blocks = [rank(A[:, sl], tol * np.linalg.norm(A[:, sl], 2)) for sl in slices]
    projs = [rank(L, tol * np.linalg.norm(L, 2)) for L in projections]
    assert blocks == projs
    assert sum(blocks) == rank(A, tol * np.linalg.norm(A, 2))


@pytest.mark.parametrize("name", ["3-RPS", "3-UPS&UP"])
def test_G_matches_finite_differences_of_nonlinear_closure(setups, name):
    inst, S = setups[name]
    q = configuration(S, 3)
    blk = identification_matrix(inst, q, return_blocks=True)
    act = inst.measured_values(q)
    picks = [(0, Parameter("d", 2) if name == "3-RPS" else Parameter("d", 3)),  # actuated encoder offset
             (1, Parameter("beta", 2)), (2, Parameter("a", 0)), (len(inst.limbs) - 1, Parameter("d", inst.limbs[-1].n + 1)),
             (len(inst.limbs) - 1, Parameter("alpha", 1))]
    eps = 1e-6
    for i, p in picks:
        col = blk.columns.index((i, p))
        poses = []
        for sgn in (1, -1):
            errs = [None] * len(inst.limbs)
            errs[i] = {p.name: sgn * eps}
            poses.append(parallel_fk(inst, act, start=q, errors=errs).platform)
        xi = _pose_delta(poses[0], poses[1]) / (2 * eps)
        assert np.allclose(xi, blk.G[:, col], atol=1e-7), (i, p.name)


def test_referee_closure_matches_mdh(setups):
    inst, S = setups["6-UPS"]
    ref = Referee(inst.to_json())
    for k in range(3):
        q = configuration(S, k)
        P = limb_fk(inst, 0, q[0])
        for i, li in enumerate(inst.limbs):
            assert np.max(np.abs(ref.platform_pose(i, q[i] - li.home) - P)) < 1e-12


def test_singular_and_open_configurations(setups):
    inst, S = setups["3-RPS"]
    home = inst.home
    home[0][3] = 0.0  # the S joint of limb 1 in its singularity (axes 3 and 5 aligned)
    bad = build_instance(catalog_mechanism("3-RPS"), seed=0, home=home)
    with pytest.raises(SingularError):
        identification_matrix(bad, bad.home)
    q = configuration(S, 0)
    q[1] = q[1] + 0.01
    with pytest.raises(GeometryError):
        identification_matrix(inst, q)


def test_bad_parameters(setups):
    inst, S = setups["3-RPS"]
    q = configuration(S, 0)
    with pytest.raises(SpecError):
        identification_matrix(inst, q, params=[None, None])
    with pytest.raises(SpecError):
        identification_matrix(inst, q, params=[["dalpha9"], None, None])
    with pytest.raises(SpecError):
        identification_matrix(inst, q, params=[["dd2", "dd2"], None, None])
    G = identification_matrix(inst, q, params=[["dd2"], [], ["dtheta0", "dbeta5"]])
    assert G.shape == (6, 3)


def test_high_precision_gap_is_decisive(setups):
    inst = setups["3-PRS"][0]
    S = sample_configurations(inst, 12, seed=2)
    d = stacked_rank(inst, S)
    m = stacked_rank(inst, S, precision="mp", dps=50)
    assert m.rank == d.rank and m.per_limb == d.per_limb and m.decomposes
    assert m.gap > 1e20 and min(m.per_limb_gap) > 1e20


def test_minimal_selection_regroups(setups):
    inst, S = setups["3-RPS"]
    A, labels, _, _ = stacked_matrix(inst, S)
    order = preference_order(labels, inst)
    sel = minimal_selection(A, labels, order)
    assert sel.rank == stacked_rank(inst, S).rank
    actuated = [(i, li.limb.joint_variable(li.limb.actuated)) for i, li in enumerate(inst.limbs)]
    assert sel.kept[: len(actuated)] == actuated  # encoder offsets first
    passive_offsets = [(i, li.limb.joint_variable(j)) for i, li in enumerate(inst.limbs) for j in li.passive]
    assert set(passive_offsets) <= set(sel.unobservable)
    assert max(sel.residuals.values()) < 1e-8
    idx = {lab: k for k, lab in enumerate(labels)}
    for d, coefs in sel.coefficients.items():
        rebuilt = sum((c * A[:, idx[lab]] for lab, c in coefs.items()), np.zeros(A.shape[0]))
        assert np.allclose(rebuilt, A[:, idx[d]], atol=1e-8)
    assert len(sel.kept) + len(sel.dropped) == A.shape[1]
