"""Generated identification modules (symcal.emit.module) against the symbolic model.

Oracles: (2) the generated ``identification_matrix`` equals
:func:`symcal.identification.identification_matrix` on the same instance at the
same closed configurations, CSE on and off (``rtol=1e-10``); and it equals
central finite differences of the module's own nonlinear ``forward_kinematics``
(state tolerance 1e-6).  Plus: full column rank over sampled configurations,
deterministic bytes, home, input validation, and user text that cannot inject code.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from symcal.emit.module import render_module
from symcal.identification import identification_matrix as symcal_identification_matrix
from symcal.geometry import build_instance
from symcal.sampling import sample_configurations
from symcal.mechanisms import catalog_mechanism
from symcal.parameters import Parameter
from symcal.specs import parse_spec

MECHANISMS = ["3-RPS", "3-UPS&UP"]
SEED = 0
ROOT = Path(__file__).resolve().parent.parent


def _load(source: str, path: Path):
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(f"generated_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """(source, module) per (mechanism, cse), generated once."""
    cache = {}

    def get(name: str, cse: bool):
        if (name, cse) not in cache:
            src = render_module(catalog_mechanism(name), seed=SEED, cse=cse, source=f"catalog:{name}")
            stem = re.sub(r"\W", "_", name) + ("_cse" if cse else "_plain")
            cache[name, cse] = (src, _load(src, tmp_path_factory.mktemp("gen") / f"{stem}.py"))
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
        "from symcal.mechanisms import catalog_mechanism\n"
        "sys.stdout.write(render_module(catalog_mechanism('3-RPS'), seed=0, cse=True, source='catalog:3-RPS'))\n"
    )
    env = dict(os.environ, PYTHONHASHSEED="12345", PYTHONPATH=str(ROOT))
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
    mod = _load(src, tmp_path / "injected.py")
    assert mod.MECHANISM == mech.name
    assert mod.SOURCE == source
    assert mod.LIMBS == tuple(limb.name for limb in mech.limbs)
    assert mod.NOMINAL["L1"]["name"] == mech.limbs[0].name
    public = {k for k in vars(mod) if not k.startswith("_")}
    assert public == set(mod.__all__) | {"np", "cos", "sin"}
    assert not hasattr(mod, "os")
    assert all(line.startswith("#") for line in src.splitlines()[:4])
