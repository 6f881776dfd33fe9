"""Numeric instances: assembly at home, closure, sampling, JSON interface, bad input."""

import json

import mpmath
import numpy as np
import pytest

from symcal.errors import SingularError, SpecError
from symcal.numeric.build import ANGLE_BANDS_DEG, LENGTH_RANGE, PRISMATIC_HOME, build_instance
from symcal.numeric.instance import mp_instance
from symcal.numeric.forward import parallel_fk
from symcal.numeric.kinematics import closure_condition, closure_residual, limb_fk
from symcal.numeric.newton import refine_configuration
from symcal.numeric.sampling import COND_MAX, configuration, sample_configurations
from symcal.model.catalog import catalog_limb
from symcal.model.limbs import Limb
from symcal.model.mechanisms import catalog_mechanism
from symcal.model.parameters import Parameter

MECHANISMS = ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS"]


@pytest.fixture(scope="module")
def instances():
    return {name: build_instance(catalog_mechanism(name), seed=0) for name in MECHANISMS}


@pytest.mark.parametrize("name", MECHANISMS)
def test_home_assembly_is_exact(instances, name):
    inst = instances[name]
    for i in range(len(inst.limbs)):
        T = limb_fk(inst, i, inst.limbs[i].home)
        assert np.max(np.abs(T - inst.platform)) < 1e-14
        assert np.allclose(inst.limbs[i].base[:3, :3] @ inst.limbs[i].base[:3, :3].T, np.eye(3), atol=1e-14)
    assert closure_residual(inst, inst.home) < 1e-14


@pytest.mark.parametrize("name", MECHANISMS)
def test_nominal_values_fixed_kept_free_drawn(instances, name):
    inst = instances[name]
    for li in inst.limbs:
        for key, v in li.limb.fixed.items():
            assert li.exact[key] == v and li.nominal[key] == float(v)
        for j in range(li.n + 1):
            assert li.nominal[f"beta{j}"] == 0.0
        for key in li.limb.free_nominal:
            v = li.nominal[key]
            if Parameter.parse_nominal(key).kind in ("alpha", "theta"):
                deg = abs(np.degrees(v))
                assert any(lo <= deg <= hi for lo, hi in ANGLE_BANDS_DEG)
            else:
                assert LENGTH_RANGE[0] <= abs(v) <= LENGTH_RANGE[1]
        for j, k in enumerate(li.limb.kinds):
            h = li.home[j]
            if k == "P":
                assert PRISMATIC_HOME[0] <= h <= PRISMATIC_HOME[1]
            else:
                assert any(lo <= abs(np.degrees(h)) <= hi for lo, hi in ANGLE_BANDS_DEG)


def test_seed_is_reproducible_and_matters():
    m = catalog_mechanism("3-RPS")
    a, b, c = build_instance(m, seed=3), build_instance(m, seed=3), build_instance(m, seed=4)
    assert a.to_json() == b.to_json()
    assert a.to_json() != c.to_json()


@pytest.mark.parametrize("name", MECHANISMS)
def test_sampled_configurations_close(instances, name):
    inst = instances[name]
    S = sample_configurations(inst, 8, seed=1)
    assert [s.shape for s in S] == [(8, li.n) for li in inst.limbs]
    acts = []
    for k in range(8):
        q = configuration(S, k)
        assert closure_residual(inst, q) < 1e-12
        assert closure_condition(inst, q) <= COND_MAX
        acts.append(inst.measured_values(q))
    assert np.ptp(np.array(acts), axis=0).min() > 1e-3  # the workspace is actually explored


def test_parallel_fk_hits_target_and_returns_home(instances):
    inst = instances["3-UPS&UP"]
    target = inst.measured_values(inst.home) + np.array([0.1, -0.08, 0.05])
    c = parallel_fk(inst, target)
    assert np.allclose(inst.measured_values(c.q), target, atol=0, rtol=0)
    assert closure_residual(inst, c.q) < 1e-12
    assert np.allclose(c.platform, limb_fk(inst, 0, c.q[0]), atol=1e-12)
    back = parallel_fk(inst, inst.measured_values(inst.home), start=c)
    for qb, qh in zip(back.q, inst.home):
        assert np.allclose(qb, qh, atol=1e-9)


def test_errors_in_the_nonlinear_model(instances):
    inst = instances["3-RPS"]
    li = inst.limbs[0]
    q = li.home.copy()
    T0 = limb_fk(inst, 0, q)
    # an encoder offset is the same as shifting the joint value
    q2 = q.copy()
    q2[1] += 0.01
    assert np.allclose(limb_fk(inst, 0, q, errors={"dd2": 0.01}), limb_fk(inst, 0, q2), atol=1e-15)
    # beta (nominally zero) acts
    assert np.max(np.abs(limb_fk(inst, 0, q, errors={"dbeta2": 1e-3}) - T0)) > 1e-5
    T, frames = limb_fk(inst, 0, q, frames=True)
    assert len(frames) == li.n + 3 and np.allclose(frames[-1], T)
    with pytest.raises(SpecError):
        limb_fk(inst, 0, q, errors={"dfoo1": 0.1})
    with pytest.raises(SpecError):
        limb_fk(inst, 0, q, errors={"dalpha9": 0.1})
    with pytest.raises(SpecError):
        limb_fk(inst, 0, q[:3])
    # imperfect mechanism: closure with errors on one limb
    c = parallel_fk(inst, inst.measured_values(inst.home), errors={1: {"da1": 1e-3}})
    assert closure_residual(inst, c.q, errors=[None, {"da1": 1e-3}, None]) < 1e-12
    assert closure_residual(inst, c.q) > 1e-5


def test_json_schema(instances):
    inst = instances["3-UPS&UP"]
    data = inst.to_json()
    json.dumps(data)  # serialisable
    assert list(data) == ["instance"]
    body = data["instance"]
    assert sorted(body) == ["geometry", "limbs", "platform"]  # "geometry" added with given geometry (issue 10)
    assert body["geometry"] == "random"
    assert np.array(body["platform"]).shape == (4, 4)
    assert [L["name"] for L in body["limbs"]] == ["UPS", "UPS", "UPS", "UP"]
    for L, li in zip(body["limbs"], inst.limbs):
        assert sorted(L) == ["joints", "name"]
        assert [j["type"] for j in L["joints"]] == list(li.limb.kinds)
        assert [j["actuated"] for j in L["joints"]] == [k + 1 == li.limb.actuated for k in range(li.n)]
        _, F = limb_fk(inst, inst.limbs.index(li), li.home, frames=True)
        for k, j in enumerate(L["joints"], 1):
            assert sorted(j) == ["actuated", "direction", "point", "type"]
            assert isinstance(j["actuated"], bool) and len(j["point"]) == 3 and len(j["direction"]) == 3
            assert abs(np.linalg.norm(j["direction"]) - 1) < 1e-14
            assert np.allclose(np.cross(np.subtract(j["point"], F[k][:3, 3]), j["direction"]), 0, atol=1e-14)


def test_serial_instance():
    inst = build_instance(Limb.define("RRRRRR"), seed=2)
    assert inst.serial and inst.n_measured == 6
    assert all(j["actuated"] for j in inst.to_json()["instance"]["limbs"][0]["joints"])
    S = sample_configurations(inst, 5, seed=0)
    assert S[0].shape == (5, 6)
    assert build_instance(catalog_limb("RPS"), seed=0).to_json()["instance"]["limbs"][0]["name"] == "RPS"


@pytest.mark.parametrize("seed", ["1", 1.5, True, None, -1])
def test_bad_seed(seed):
    with pytest.raises(SpecError):
        build_instance(catalog_mechanism("3-RPS"), seed=seed)


def test_bad_input(instances):
    inst = instances["3-RPS"]
    with pytest.raises(SpecError):
        sample_configurations(inst, 3, seed="x")
    with pytest.raises(SpecError):
        sample_configurations(inst, 0)
    with pytest.raises(SpecError):
        parallel_fk(inst, [0.5, 0.6])
    with pytest.raises(SpecError):
        build_instance("3-RPS")
    with pytest.raises(SpecError):
        closure_residual(inst, inst.home[:2])


def test_singular_configuration_raises(instances):
    inst = instances["3-RPS"]
    home = inst.home
    home[0][3] = 0.0  # S joint of limb 1: axes 3 and 5 aligned
    bad = build_instance(catalog_mechanism("3-RPS"), seed=0, home=home)
    assert closure_residual(bad, bad.home) < 1e-14
    assert closure_condition(bad, bad.home) > 1e12
    with pytest.raises(SingularError):
        parallel_fk(bad, bad.measured_values(bad.home) + 0.01)


def test_refine_configuration_high_precision(instances):
    inst = instances["3-PRS"]
    q = configuration(sample_configurations(inst, 1, seed=5), 0)
    qm, Pm = refine_configuration(inst, q, dps=40)
    assert all(abs(float(a) - b) < 1e-11 for qi, qf in zip(qm, q) for a, b in zip(qi, qf))
    from symcal.numeric.instance import MPBackend  # residual at 40 digits

    with mpmath.workdps(40):
        mi = mp_instance(inst)
        assert closure_residual(mi, qm, backend=MPBackend()) < mpmath.mpf(10) ** -34
