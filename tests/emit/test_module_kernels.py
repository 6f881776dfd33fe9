"""The vectorized identification kernels of generated modules (issue 14) against the old path.

Oracles:

* golden numbers (``tests/golden/module_numbers.json``, written on main before the
  rewrite by ``tests/golden/generate_module_numbers.py``): identification matrices at
  stored closed configurations and forward kinematics of their readings, to 1e-12;
* the previous algorithm, re-implemented here from the module's own twist kernels:
  per configuration LAPACK ``qr(mode="complete")`` of the passive joint twists, the
  complement rotated by the mounting, ``inv`` of the transposed wrench matrix and the
  block products; on random (not necessarily closed) joint values spanning several
  blocks, to 1e-12;
* the ``out=`` argument writes the same numbers into the caller's array.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from helpers import GOLDEN as GOLDEN_FOLDER, load_module

from symcal.emit.module import render_module
from symcal.model.mechanisms import catalog_mechanism

GOLDEN = json.loads((GOLDEN_FOLDER / "module_numbers.json").read_text(encoding="utf-8"))
MECHANISMS = list(GOLDEN["mechanisms"])


@pytest.fixture(scope="module")
def modules(tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            path = tmp_path_factory.mktemp("kernels") / (re.sub(r"\W", "_", name) + ".py")
            cache[name] = load_module(render_module(catalog_mechanism(name), seed=GOLDEN["seed"]), path,
                                      f"kernels_{path.stem}")
        return cache[name]

    return get


def _tolerance(reference) -> float:
    return 1e-12 * max(1.0, float(np.max(np.abs(reference))))


@pytest.mark.parametrize("name", MECHANISMS)
def test_golden_numbers(modules, name):
    mod, golden = modules(name), GOLDEN["mechanisms"][name]
    assert list(mod.PARAMETERS) == golden["parameters"]
    G = mod.identification_matrix(np.array(golden["joints"]))
    reference = np.array(golden["identification_matrix"])
    assert G.shape == reference.shape
    assert np.max(np.abs(G - reference)) <= _tolerance(reference)
    poses, _, ok = mod.forward_kinematics(np.array(golden["readings"]), return_ok=True)
    reference = np.array(golden["forward_kinematics"])
    assert ok.all()
    assert np.max(np.abs(poses - reference)) <= _tolerance(reference)


def _old_identification_matrix(mod, joints):
    """The previous algorithm (QR complement, inverse), per configuration, from the
    module's twist kernels; and per configuration the condition number of the wrench
    matrix times the largest of the limbs' passive twists (how much rounding the
    complements and the inverse may amplify)."""
    out = np.empty((joints.shape[0], 6, len(mod.PARAMETERS)))
    condition = np.empty(joints.shape[0])
    q = np.ascontiguousarray(joints.T)
    twists = [kernel(q[j0:j1], values)
              for kernel, (j0, j1), values in zip(mod._KERNELS, mod._LIMB_JOINTS, mod._NOMINAL_VALUES)]
    for b in range(joints.shape[0]):
        wrenches, blocks, row, limb_condition = np.empty((6, 6)), [], 0, 1.0
        for i, (passive, errors) in enumerate(twists):
            rotation = np.kron(np.eye(2), mod._MOUNTING[i][:3, :3])
            t, e = rotation @ passive[:, :, b], rotation @ errors[:, :, b]
            k = t.shape[1]
            limb_condition = max(limb_condition, np.linalg.cond(t) if k else 1.0)
            complement = np.linalg.qr(t, mode="complete")[0][:, k:] if k else np.eye(6)
            wrenches[:, row:row + 6 - k] = complement
            blocks.append((row, row + 6 - k, *mod._LIMB_PARAMETERS[i], complement.T @ e))
            row += 6 - k
        inverse = np.linalg.inv(wrenches.T)
        condition[b] = np.linalg.cond(wrenches) * limb_condition
        for r0, r1, c0, c1, projection in blocks:
            out[b, :, c0:c1] = inverse[:, r0:r1] @ projection
    return out, condition


@pytest.mark.parametrize("name", MECHANISMS)
def test_agrees_with_the_old_path_on_random_configurations(modules, name):
    mod = modules(name)
    rng = np.random.default_rng(7)
    count = 2 * mod._CHUNK + 37  # whole blocks and a partial one
    joints = mod.HOME_JOINTS + rng.uniform(-0.3, 0.3, size=(count, len(mod.JOINTS)))
    G = mod.identification_matrix(joints)
    reference, condition = _old_identification_matrix(mod, joints)
    scale = np.maximum(1.0, np.max(np.abs(reference), axis=(1, 2)))
    error = np.max(np.abs(G - reference), axis=(1, 2)) / scale
    # both paths are backward stable: they agree to 1e-12 where the limbs and the
    # wrenches are well conditioned (as on sampled configurations), and to a few
    # rounding errors times the condition numbers elsewhere (random joint values come
    # close to limb singularities)
    well = condition <= 1e3
    assert well.sum() > count // 2
    assert np.all(error[well] <= 1e-12)
    assert np.all(error <= 1e-15 * condition)


def test_out_argument(modules):
    mod = modules("3-RPS")
    rng = np.random.default_rng(8)
    joints = mod.HOME_JOINTS + rng.uniform(-0.2, 0.2, size=(mod._CHUNK + 5, len(mod.JOINTS)))
    out = np.full((joints.shape[0], 6, len(mod.PARAMETERS)), np.nan)
    got = mod.identification_matrix(joints, out=out)
    assert got is out
    np.testing.assert_array_equal(out, mod.identification_matrix(joints))
    for bad in (np.empty((joints.shape[0], 6, len(mod.PARAMETERS) + 1)),
                np.empty((joints.shape[0], 6, len(mod.PARAMETERS)), dtype=np.float32), [[0.0]]):
        with pytest.raises(ValueError, match="out"):
            mod.identification_matrix(joints, out=bad)


def test_singular_limb_is_reported_with_its_configuration(modules):
    mod = modules("6-UPS")
    joints = np.repeat(mod.HOME_JOINTS[None], mod._CHUNK + 10, axis=0)
    row = mod._CHUNK + 3
    joints[row, 2] = 0.0  # the leg of limb 1 at zero length: its U and S twists are dependent
    with pytest.raises(ValueError, match=f"limb L1 is singular at configuration {row} "):
        mod.identification_matrix(joints)


@pytest.mark.parametrize("errors", [False, True])
@pytest.mark.parametrize("name", ["3-RPS", "6-UPS", "3-PRS"])
def test_pose_formulation_agrees_with_newton_on_all_passive_joints(modules, name, errors, monkeypatch):
    """forward_kinematics in the pose formulation (every leg ends in an S) against the
    general path of the module (continuation on all passive joints), on readings
    around the golden ones, nominal and with errors (then the S axes need not meet:
    the full closure polishes the answer)."""
    mod = modules(name)
    assert mod._pose_model(mod._offsets(None)) is not None
    rng = np.random.default_rng(11)
    golden = np.array(GOLDEN["mechanisms"][name]["readings"])
    readings = np.concatenate([golden, golden[rng.integers(0, golden.shape[0], 30)]
                               + rng.uniform(-0.01, 0.01, size=(30, golden.shape[1]))])
    values = rng.uniform(-1e-3, 1e-3, size=len(mod.PARAMETERS)) if errors else None
    poses, joints, ok = mod.forward_kinematics(readings, values, return_ok=True)
    monkeypatch.setattr(mod, "_pose_model", lambda offsets: None)
    ref_poses, ref_joints, ref_ok = mod.forward_kinematics(readings, values, return_ok=True)
    assert ok.sum() >= golden.shape[0]
    np.testing.assert_array_equal(ok, ref_ok)
    np.testing.assert_allclose(poses[ok], ref_poses[ok], rtol=0, atol=1e-9)
    np.testing.assert_allclose(joints[ok], ref_joints[ok], rtol=0, atol=1e-9)
    assert np.all(np.isnan(poses[~ok]))
