"""Generated identification modules (symcal.emit.module) against the symbolic model.

Oracles: (2) the generated ``identification_matrix`` equals
:func:`symcal.rank.identification.identification_matrix` on the same instance at the
same closed configurations, CSE on and off (``rtol=1e-10``); and it equals
central finite differences of the module's own nonlinear ``forward_kinematics``
(state tolerance 1e-6).  Plus: full column rank over sampled configurations,
deterministic bytes, home, input validation, and user text that cannot inject code.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT, child_env, load_module

from symcal.emit.module import render_module
from symcal.rank.identification import identification_matrix as symcal_identification_matrix
from symcal.numeric.build import build_instance
from symcal.numeric.sampling import sample_configurations
from symcal.model.mechanisms import catalog_mechanism
from symcal.model.parameters import Parameter
from symcal.targets import load_spec, parse_spec

MECHANISMS = ["3-RPS", "3-UPS&UP"]
SEED = 0


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """(source, module) per (mechanism, cse), generated once."""
    cache = {}

    def get(name: str, cse: bool):
        if (name, cse) not in cache:
            src = render_module(catalog_mechanism(name), seed=SEED, cse=cse, source=f"catalog:{name}")
            stem = re.sub(r"\W", "_", name) + ("_cse" if cse else "_plain")
            cache[name, cse] = (src, load_module(src, tmp_path_factory.mktemp("gen") / f"{stem}.py"))
        return cache[name, cse]

    return get


@pytest.fixture(scope="module")
def instances():
    cache = {}

    def get(name: str):
        if name not in cache:
            inst = build_instance(catalog_mechanism(name), seed=SEED)
            cache[name] = (inst, sample_configurations(inst, 15, seed=1))
        return cache[name]

    return get


def _symcal_columns(module, instance):
    """Per limb the Parameter list of the module's PARAMETERS columns ("Lk.name")."""
    per_limb = [[] for _ in instance.limbs]
    for label in module.PARAMETERS:
        key, name = label.split(".")
        per_limb[int(key[1:]) - 1].append(Parameter.parse(name))
    return per_limb


@pytest.mark.parametrize("cse", [True, False], ids=["cse", "plain"])
@pytest.mark.parametrize("name", MECHANISMS)
def test_identification_matrix_equals_symcal(generated, instances, name, cse):
    _, mod = generated(name, cse)
    inst, samples = instances(name)
    params = _symcal_columns(mod, inst)
    joints = np.hstack(samples)[:6]
    G = mod.identification_matrix(joints)
    assert G.shape == (6, 6, len(mod.PARAMETERS))
    for k in range(joints.shape[0]):
        ref = symcal_identification_matrix(inst, [s[k] for s in samples], params)
        np.testing.assert_allclose(G[k], ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("name", MECHANISMS)
def test_matches_finite_differences_of_forward_kinematics(generated, instances, name):
    _, mod = generated(name, True)
    _, samples = instances(name)
    actuated = np.hstack(samples)[:2][:, mod._ACTUATED_COLUMNS]
    _, joints = mod.forward_kinematics(actuated)
    G = mod.identification_matrix(joints)
    h = 1e-6
    fd = np.empty_like(G)
    for c in range(len(mod.PARAMETERS)):
        e = np.zeros(len(mod.PARAMETERS))
        e[c] = h
        plus, _ = mod.forward_kinematics(actuated, e)
        minus, _ = mod.forward_kinematics(actuated, -e)
        fd[:, :, c] = mod.pose_error(plus, minus) / (2 * h)
    np.testing.assert_allclose(fd, G, rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", MECHANISMS)
def test_forward_kinematics_reaches_sampled_configurations(generated, instances, name):
    _, mod = generated(name, True)
    _, samples = instances(name)
    joints = np.hstack(samples)
    _, got = mod.forward_kinematics(joints[:, mod._ACTUATED_COLUMNS])
    np.testing.assert_allclose(got, joints, rtol=0, atol=1e-9)


def test_pose_formulation_ends_at_the_root_to_rounding(generated, instances):
    """Every closed row of the pose formulation gets one more Newton step after tol
    (_pose_refine; under errors _closure_refine after the full-closure Newton): the
    full MDH+beta closure residual (numpy _closure_norm, not the pose formulation's
    residual) is at rounding level, far below tol = 1e-12, with and without errors;
    and the answers are those of tol = 1e-12 to the conditioning of the closure."""
    _, mod = generated("3-RPS", True)
    _, samples = instances("3-RPS")
    joints = np.hstack(samples)
    readings = joints[:, mod._ACTUATED_COLUMNS] - mod.HOME_ACTUATED + mod.HOME_READING
    readings = readings + np.random.default_rng(7).uniform(-0.01, 0.01, size=readings.shape)
    errors = np.random.default_rng(8).normal(0.0, 1e-4, len(mod.PARAMETERS))
    for e in (None, errors):
        poses, got, ok = mod.forward_kinematics(readings, e, return_ok=True)
        assert ok.all()
        closure = mod._closure_norm(got, poses, mod._offsets(e))
        assert np.max(closure) <= 1e-14
        looser, _, ok_looser = mod.forward_kinematics(readings, e, tol=1e-9, return_ok=True)
        assert ok_looser.all()
        np.testing.assert_allclose(looser, poses, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", MECHANISMS)
def test_inverse_kinematics_returns_sampled_configurations(generated, instances, name):
    _, mod = generated(name, True)
    _, samples = instances(name)
    joints = np.hstack(samples)
    poses, _ = mod.forward_kinematics(joints[:, mod._ACTUATED_COLUMNS])
    readings, got, ok = mod.inverse_kinematics(poses, reference=joints, return_ok=True)
    assert ok.all()
    np.testing.assert_allclose(got, joints, rtol=0, atol=1e-10)
    np.testing.assert_allclose(readings, joints[:, mod._ACTUATED_COLUMNS], rtol=0, atol=1e-10)


@pytest.mark.parametrize("name", MECHANISMS)
def test_full_column_rank_over_sampled_configurations(generated, instances, name):
    _, mod = generated(name, True)
    _, samples = instances(name)
    _, joints = mod.forward_kinematics(np.hstack(samples)[:, mod._ACTUATED_COLUMNS])
    stacked = mod.identification_matrix(joints).reshape(-1, len(mod.PARAMETERS))
    s = np.linalg.svd(stacked, compute_uv=False)
    assert stacked.shape == (6 * 15, len(mod.PARAMETERS))
    assert s[-1] > 1e-8 * s[0], f"rank deficient: sigma_min/sigma_max = {s[-1] / s[0]:.2e}"


@pytest.mark.parametrize("name", MECHANISMS)
def test_home(generated, instances, name):
    _, mod = generated(name, True)
    inst, _ = instances(name)
    poses, joints = mod.forward_kinematics(mod.HOME_ACTUATED[None])
    np.testing.assert_allclose(poses[0], mod.HOME_POSE, rtol=0, atol=1e-12)
    np.testing.assert_allclose(poses[0], inst.platform, rtol=0, atol=1e-12)
    np.testing.assert_allclose(joints[0], mod.HOME_JOINTS, rtol=0, atol=1e-12)
    assert len(mod.JOINTS) == sum(li.n for li in inst.limbs)
    assert mod.HOME_ACTUATED.shape == (len(mod.ACTUATED),)
    assert all(re.fullmatch(r"L[0-9]+\.d(theta|d|a|alpha|beta)[0-9]+", p) for p in mod.PARAMETERS)


def test_preamble_and_api(generated):
    src, mod = generated("3-RPS", True)
    lines = src.splitlines()
    assert re.fullmatch(r"# generated by symcal \S+ from template module\.py\.jinja -- do not edit", lines[0])
    assert lines[1] == "# source: 'catalog:3-RPS'"
    assert lines[3] == f"# seed: {SEED}"
    assert mod.MECHANISM == "3-RPS" and mod.SOURCE == "catalog:3-RPS" and mod.SEED == SEED
    imported = {
        alias.name if isinstance(node, ast.Import) else node.module
        for node in ast.walk(ast.parse(src))
        if isinstance(node, (ast.Import, ast.ImportFrom))
        for alias in node.names
    }
    assert imported == {"numpy"}
    assert re.search(r"# operations \(sympy\.count_ops\): \d+ emitted, \d+ before CSE", src)
    assert mod.__doc__ and "identification_matrix" in mod.__doc__


def test_deterministic_bytes(generated):
    """Same input, same bytes — also in a fresh interpreter with another hash seed."""
    src, _ = generated("3-RPS", True)
    assert render_module(catalog_mechanism("3-RPS"), seed=SEED, cse=True, source="catalog:3-RPS") == src
    code = (
        "import sys\n"
        "from symcal.emit.module import render_module\n"
        "from symcal.model.mechanisms import catalog_mechanism\n"
        "sys.stdout.write(render_module(catalog_mechanism('3-RPS'), seed=0, cse=True, source='catalog:3-RPS'))\n"
    )
    env = child_env(PYTHONHASHSEED="12345")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout == src


def test_bad_shapes_raise_value_error(generated):
    _, mod = generated("3-RPS", True)
    nj, na, npar = len(mod.JOINTS), len(mod.ACTUATED), len(mod.PARAMETERS)
    bad_joints = [mod.HOME_JOINTS, np.zeros((2, nj + 1)), np.zeros((1, 2, nj)), np.full((1, nj), np.nan), [["x"] * nj]]
    for joints in bad_joints:
        with pytest.raises(ValueError):
            mod.identification_matrix(joints)
    for actuated in [mod.HOME_ACTUATED, np.zeros((1, na + 1)), np.full((1, na), np.inf)]:
        with pytest.raises(ValueError):
            mod.forward_kinematics(actuated)
    for errors in [np.zeros(npar + 1), np.zeros((1, npar)), np.full(npar, np.nan)]:
        with pytest.raises(ValueError):
            mod.forward_kinematics(mod.HOME_ACTUATED[None], errors)
    # a configuration that cannot close does not fail the batch: NaN rows, ok False
    batch = np.stack([mod.HOME_READING, mod.HOME_READING + 50.0, mod.HOME_READING])
    poses, joints, ok = mod.forward_kinematics(batch, return_ok=True)
    assert ok.tolist() == [True, False, True]
    assert np.isnan(poses[1]).all() and np.isnan(joints[1]).all()
    np.testing.assert_allclose(poses[[0, 2]], np.stack([mod.HOME_POSE] * 2), rtol=0, atol=1e-12)
    plain_poses, plain_joints = mod.forward_kinematics(batch)
    np.testing.assert_array_equal(plain_poses, poses)
    poses, joints = mod.forward_kinematics(np.zeros((0, na)))
    assert poses.shape == (0, 4, 4) and joints.shape == (0, nj)
    assert mod.identification_matrix(np.zeros((0, nj))).shape == (0, 6, npar)


INJECTION = r"""
name = "\"; import os; os.system('x')"

[[limbs]]
catalog = "RPS"
copies = 3
name = "\"\"\"; import os; os.system('y') #"
"""


def test_user_text_cannot_inject_code(tmp_path, monkeypatch):
    mech = parse_spec(INJECTION, source="inject.toml")
    assert mech.name == "\"; import os; os.system('x')"
    source = "spec.toml\nimport os; os.system('z')  # \u2028"
    src = render_module(mech, seed=SEED, source=source)

    def forbidden(*args, **kwargs):
        raise AssertionError(f"os.system called by the generated module: {args!r}")

    monkeypatch.setattr(os, "system", forbidden)
    mod = load_module(src, tmp_path / "injected.py")
    assert mod.MECHANISM == mech.name
    assert mod.SOURCE == source
    assert mod.LIMBS == tuple(limb.name for limb in mech.limbs)
    assert mod.NOMINAL["L1"]["name"] == mech.limbs[0].name
    public = {k for k in vars(mod) if not k.startswith("_")}
    assert public == set(mod.__all__) | {"np", "cos", "sin"}
    assert not hasattr(mod, "os")
    assert all(line.startswith("#") for line in src.splitlines()[:4])


# --------------------------------------------------------------------------------------
# The model of one machine: numbers from NOMINAL, readings, IK, batched FK with ok mask
# --------------------------------------------------------------------------------------

from dataclasses import replace  # noqa: E402

from machines import mechanism, per_copy_instance  # noqa: E402
from symcal.errors import SpecError  # noqa: E402
from symcal.numeric.forward import forward_kinematics as symcal_forward_kinematics  # noqa: E402
from symcal.numeric.inverse import inverse_kinematics as symcal_inverse_kinematics  # noqa: E402
from symcal.rank.true_rank import true_rank  # noqa: E402

FAMILIES = ["6-UPS", "3-RPS", "3-PRS", "6-PUS"]
#: The example specs of real machines (given geometry, issue 10) of each family.
GIVEN = {"6-UPS": "hexapod_ups.toml", "3-RPS": "tripod_rps.toml", "3-PRS": "tripod_prs.toml", "6-PUS": "hexapod_pus.toml"}
TOL = 1e-10


@pytest.fixture(scope="module")
def machine_modules(tmp_path_factory):
    """(instance, samples, source, module) per (family, random | per-copy); the
    per-copy module is emitted from the random instance's rank result with the
    instance replaced (same minimal parameters: they are structural)."""
    ranks, cache = {}, {}

    def get(name: str, kind: str):
        if (name, kind) not in cache:
            if kind == "given":  # a real machine's geometry from its spec: the module is emitted as the CLI does
                mech = load_spec(ROOT / "examples" / GIVEN[name])
                tr = true_rank(mech, seed=SEED)
                assert tr.instance.to_json()["instance"]["geometry"] == "given"
                inst = tr.instance
                src = render_module(mech, seed=SEED, source=f"test:{GIVEN[name]}")
            else:
                mech = mechanism(name)
                if name not in ranks:
                    ranks[name] = true_rank(mech, seed=SEED)
                tr = ranks[name]
                inst = tr.instance if kind == "random" else per_copy_instance(mech)
                src = render_module(mech, seed=SEED, source=f"test:{name}", rank=replace(tr, instance=inst))
            stem = re.sub(r"\W", "_", f"{name}_{kind}")
            mod = load_module(src, tmp_path_factory.mktemp("machine") / f"{stem}.py")
            cache[name, kind] = inst, sample_configurations(inst, 8, seed=3), src, mod
        return cache[name, kind]

    return get


def _module_errors(mod, inst, scale, seed):
    """A random errors vector of the module and the same deviations as symcal's
    per-limb dicts."""
    rng = np.random.default_rng(seed)
    values = rng.uniform(-scale, scale, size=len(mod.PARAMETERS))
    per_limb = [{} for _ in inst.limbs]
    for label, v in zip(mod.PARAMETERS, values):
        key, name = label.split(".")
        per_limb[int(key[1:]) - 1][name] = float(v)
    return values, per_limb


@pytest.mark.parametrize("kind", ["random", "per-copy", "given"])
@pytest.mark.parametrize("name", FAMILIES)
def test_machine_module_agrees_with_library(machine_modules, name, kind):
    inst, samples, _, mod = machine_modules(name, kind)
    joints = np.hstack(samples)
    readings = np.array([inst.readings([s[k] for s in samples]) for k in range(joints.shape[0])])
    np.testing.assert_array_equal(mod.HOME_READING, inst.home_readings)
    np.testing.assert_allclose(mod.HOME_POSE, inst.platform, rtol=0, atol=1e-12)
    # forward kinematics of readings
    poses, fk_joints, ok = mod.forward_kinematics(readings, return_ok=True)
    ref_poses, ref_joints, ref_ok = symcal_forward_kinematics(inst, readings)
    assert ok.all() and ref_ok.all()
    np.testing.assert_allclose(poses, ref_poses, rtol=0, atol=TOL)
    np.testing.assert_allclose(fk_joints, np.hstack(ref_joints), rtol=0, atol=TOL)
    np.testing.assert_allclose(fk_joints, joints, rtol=0, atol=TOL)
    # inverse kinematics: home branch, and with the sampled configuration as reference
    ik_readings, ik_joints, ik_ok = mod.inverse_kinematics(poses, return_ok=True)
    ref_readings, ref_ik_joints = symcal_inverse_kinematics(inst, poses)
    assert ik_ok.all()
    np.testing.assert_allclose(ik_readings, ref_readings, rtol=0, atol=TOL)
    np.testing.assert_allclose(ik_joints, np.hstack(ref_ik_joints), rtol=0, atol=TOL)
    back, _ = mod.forward_kinematics(ik_readings)
    np.testing.assert_allclose(back, poses, rtol=0, atol=TOL)  # FK(IK(X)) = X
    near_readings, near_joints = mod.inverse_kinematics(poses, reference=joints)
    np.testing.assert_allclose(near_joints, joints, rtol=0, atol=TOL)  # IK(FK(q)) = q
    np.testing.assert_allclose(near_readings, readings, rtol=0, atol=TOL)
    # identification matrix
    params = _symcal_columns(mod, inst)
    G = mod.identification_matrix(joints[:3])
    for k in range(3):
        ref = symcal_identification_matrix(inst, [s[k] for s in samples], params)
        np.testing.assert_allclose(G[k], ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("name", FAMILIES)
def test_machine_module_with_errors(machine_modules, name):
    inst, samples, _, mod = machine_modules(name, "per-copy")
    joints = np.hstack(samples)
    readings = joints[:, mod._ACTUATED_COLUMNS] - mod.HOME_ACTUATED + mod.HOME_READING
    values, per_limb = _module_errors(mod, inst, 2e-3, seed=7)
    poses, fk_joints, ok = mod.forward_kinematics(readings, values, return_ok=True)
    ref_poses, ref_joints, ref_ok = symcal_forward_kinematics(inst, readings, errors=per_limb)
    assert ok.all() and ref_ok.all()
    np.testing.assert_allclose(poses, ref_poses, rtol=0, atol=TOL)
    ik_readings, ik_joints, ik_ok = mod.inverse_kinematics(poses, values, reference=fk_joints, return_ok=True)
    assert ik_ok.all()
    np.testing.assert_allclose(ik_readings, readings, rtol=0, atol=TOL)
    np.testing.assert_allclose(ik_joints, fk_joints, rtol=0, atol=TOL)
    ref_readings, _ = symcal_inverse_kinematics(inst, poses, errors=per_limb, reference=ref_joints)
    np.testing.assert_allclose(ik_readings, ref_readings, rtol=0, atol=TOL)


def _outside_nominal(src: str) -> list:
    """The lines of a module outside its NOMINAL dict and the HOME_READING line."""
    out, inside = [], False
    for line in src.splitlines():
        if line.startswith("NOMINAL = {"):
            inside = True
        if not inside and not line.startswith("HOME_READING = np.array(") and not line.startswith("# source:"):
            out.append(line)
        if inside and line == "}":
            inside = False
    return out


@pytest.mark.parametrize("name", ["3-RPS", "6-PUS"])
def test_numbers_come_from_nominal(machine_modules, name):
    """Two machines of one family (other dimensions per copy, other mountings, other
    home readings): their modules differ only inside NOMINAL and HOME_READING --
    no number of the model is baked anywhere else."""
    _, _, src_a, mod_a = machine_modules(name, "random")
    _, _, src_b, mod_b = machine_modules(name, "per-copy")
    assert mod_a.NOMINAL != mod_b.NOMINAL
    assert _outside_nominal(src_a) == _outside_nominal(src_b)


def test_stale_nominal_is_refused(machine_modules, tmp_path):
    _, _, src, mod = machine_modules("3-RPS", "per-copy")
    name, value = next(iter(mod._STRUCTURAL[0].items()))
    line = f"            {name!r}: {value!r},"
    assert line in src
    edited = src.replace(line, f"            {name!r}: {value + 0.1!r},", 1)
    with pytest.raises(ValueError, match="fixes it to"):
        load_module(edited, tmp_path / "stale.py")
    free = next(k for k in mod.NOMINAL["L2"]["parameters"] if k not in mod.NOMINAL["L2"]["structural"])
    old = f"            {free!r}: {mod.NOMINAL['L2']['parameters'][free]!r},"
    start = src.index('    "L2": {')
    assert old in src[start:]
    edited = src[:start] + src[start:].replace(old, f"            {free!r}: {mod.NOMINAL['L2']['parameters'][free] + 0.01!r},", 1)
    with pytest.raises(ValueError, match="does not meet limb L1 at home"):
        load_module(edited, tmp_path / "open.py")


def test_machine_module_failures_are_rows(machine_modules):
    inst, samples, _, mod = machine_modules("3-PRS", "per-copy")
    joints = np.hstack(samples)
    poses, _ = mod.forward_kinematics(joints[:, mod._ACTUATED_COLUMNS] - mod.HOME_ACTUATED + mod.HOME_READING)
    moved = poses.copy()
    moved[1::2, :3, 3] += np.array([0.004, -0.003, 0.002])
    readings, ik_joints, ok = mod.inverse_kinematics(moved, return_ok=True)
    assert ok.tolist() == [True, False] * 4
    assert np.isnan(readings[1::2]).all() and np.isnan(ik_joints[1::2]).all() and np.isfinite(readings[::2]).all()
    for bad in [poses[0], np.zeros((1, 4, 4)), np.full((1, 4, 4), np.nan), [[["x"] * 4] * 4]]:
        with pytest.raises(ValueError) as info:
            mod.inverse_kinematics(bad)
        assert "\n" not in str(info.value)
    with pytest.raises(ValueError):
        mod.inverse_kinematics(poses, reference=np.zeros(3))
    with pytest.raises(ValueError):
        mod.inverse_kinematics(poses, np.zeros(len(mod.PARAMETERS) + 1))
    empty_readings, empty_joints = mod.inverse_kinematics(np.zeros((0, 4, 4)))
    assert empty_readings.shape == (0, len(mod.ACTUATED)) and empty_joints.shape == (0, len(mod.JOINTS))
    with pytest.raises(SpecError):
        render_module(mechanism("3-PRS"), seed=SEED, rank=object())


def test_large_batches_in_blocks(machine_modules):
    """More poses than one IK block (4096) and more readings than the first FK blocks:
    the same rows as one at a time."""
    inst, samples, _, mod = machine_modules("3-RPS", "random")
    joints = np.hstack(samples)
    readings = joints[:, mod._ACTUATED_COLUMNS] - mod.HOME_ACTUATED + mod.HOME_READING
    poses, _ = mod.forward_kinematics(readings)
    many = np.tile(poses, (520, 1, 1))  # 4160 poses
    got, got_joints, ok = mod.inverse_kinematics(many, return_ok=True)
    assert ok.all() and got.shape == (4160, len(mod.ACTUATED))
    np.testing.assert_allclose(got, np.tile(readings, (520, 1)), rtol=0, atol=1e-10)
    lib, _ = symcal_inverse_kinematics(inst, many[-10:])
    np.testing.assert_allclose(got[-10:], lib, rtol=0, atol=1e-10)
    spread = np.tile(readings, (20, 1)) + np.random.default_rng(1).uniform(-0.005, 0.005, (160, len(mod.ACTUATED)))
    fk_poses, _, fk_ok = mod.forward_kinematics(spread, return_ok=True)
    assert fk_ok.all()
    back = mod.inverse_kinematics(fk_poses)[0]
    np.testing.assert_allclose(back, spread, rtol=0, atol=1e-10)


def test_forward_kinematics_start_is_cached_per_errors(generated, tmp_path):
    """forward_kinematics closes home and builds its pose model once per (errors, tol):
    calls alternating between two error vectors give bitwise the answers of a fresh
    module for each; a home that does not close raises every time (never cached)."""
    src, mod = generated("3-RPS", True)
    joints = np.hstack(sample_configurations(build_instance(catalog_mechanism("3-RPS"), seed=SEED), 6, seed=7))
    readings = joints[:, mod._ACTUATED_COLUMNS] - mod.HOME_ACTUATED + mod.HOME_READING
    rng = np.random.default_rng(2)
    errors = [rng.normal(0.0, 1e-4, len(mod.PARAMETERS)) for _ in range(2)]
    fresh = []
    for k, e in enumerate(errors):
        module = load_module(src, tmp_path / f"fresh_{k}.py")
        fresh.append(module.forward_kinematics(readings, e, return_ok=True))
    for e, expected in [(errors[0], fresh[0]), (errors[1], fresh[1]), (errors[0], fresh[0]), (errors[0], fresh[0])]:
        got = mod.forward_kinematics(readings, e, return_ok=True)
        for a, b in zip(got, expected):
            np.testing.assert_array_equal(a, b)
    assert mod._FK_START is not None and mod._FK_START[0][0] == 1e-12
    huge = np.full(len(mod.PARAMETERS), 1.0)
    for _ in range(2):
        with pytest.raises(ValueError, match="does not converge at home"):
            mod.forward_kinematics(readings, huge)
    assert mod.forward_kinematics(readings, tol=1e-10, return_ok=True)[2].all()
    assert mod._FK_START[0][0] == 1e-10
