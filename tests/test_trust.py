"""Trust: deterministic outputs, a clean error taxonomy at the CLI, no injection
through user text, and Limb.define never failing in an unplanned way."""

from __future__ import annotations

import builtins
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from symcal.errors import SpecError
from symcal.limbs import Limb

ROOT = Path(__file__).resolve().parent.parent


def _env(hashseed: str) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONHASHSEED"] = hashseed
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _popen(args, cwd, hashseed="0"):
    return subprocess.Popen([sys.executable, "-m", "symcal", *args], cwd=cwd, env=_env(hashseed),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _run(args, cwd, hashseed="0", timeout=120):
    p = _popen(args, cwd, hashseed)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out.decode("utf-8", "replace"), err.decode("utf-8", "replace")


# ---------------------------------------------------------------------------------
# determinism across hash seeds
# ---------------------------------------------------------------------------------

def test_outputs_are_byte_identical_across_hash_seeds(tmp_path):
    commands = {
        "analyze": (["analyze", "3-RPS", "--json"], None),
        "table": (["table", "3-RPS", "-o", "f.tex", "--no-rank"], "f.tex"),
        "emit": (["emit", "3-PRS", "-o", "m.py"], "m.py"),
    }
    runs = {}
    procs = []
    for seed in ("1", "4242"):
        for key, (args, _) in commands.items():
            d = tmp_path / f"{key}_{seed}"
            d.mkdir()
            procs.append((key, seed, d, _popen(args, d, seed)))
    for key, seed, d, p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()
        target = commands[key][1]
        runs[key, seed] = (d / target).read_bytes() if target else out
    for key in commands:
        a, b = runs[key, "1"], runs[key, "4242"]
        assert a, key
        assert a == b, f"{key}: output differs between PYTHONHASHSEED=1 and 4242"


def test_analyze_json_is_byte_identical_unmasked(tmp_path):
    a = _run(["analyze", "3-RPS", "--json", "--configs", "3"], tmp_path, "1")[1]
    b = _run(["analyze", "3-RPS", "--json", "--configs", "3"], tmp_path, "4242")[1]
    assert a == b


# ---------------------------------------------------------------------------------
# error taxonomy at the CLI
# ---------------------------------------------------------------------------------

LIMB = '[[limbs]]\njoints = "{j}"\nactuated = {a}\nconditions = {c}\ncopies = 3\n'
BAD_SPECS = {
    "unknown_letter": 'name = "m"\n' + LIMB.format(j="RXS", a=2, c="[]"),
    "contradiction": 'name = "m"\n' + LIMB.format(j="RPS", a=2, c='["w1 perp w2", "w1 = w2"]'),
    "actuated_range": 'name = "m"\n' + LIMB.format(j="RPS", a=9, c="[]"),
    "too_many_joints": 'name = "m"\n' + LIMB.format(j="SPS", a=2, c="[]"),
    "garbled_toml": 'name = "m\n[[limbs]\njoints = = "RPS"\n',
}


def _bad_cases(tmp_path):
    cases = {"unknown_target": ["analyze", "no-such-mechanism"]}
    for key, text in BAD_SPECS.items():
        path = tmp_path / f"{key}.toml"
        path.write_text(text, encoding="utf-8")
        cases[key] = ["analyze", str(path), "--no-rank"]
    cases["configs_zero"] = ["analyze", "3-RPS", "--configs", "0"]
    return cases


def test_cli_errors_are_one_line_exit_2(tmp_path):
    cases = _bad_cases(tmp_path)
    procs = {k: _popen(args, tmp_path) for k, args in cases.items()}
    for key, p in procs.items():
        out, err = p.communicate(timeout=120)
        err = err.decode("utf-8", "replace")
        lines = err.splitlines()
        assert p.returncode == 2, (key, p.returncode, err)
        assert len(lines) == 1, (key, err)
        assert lines[0].startswith("symcal: error:"), (key, err)
        assert "Traceback" not in err, (key, err)


def test_debug_shows_traceback(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(BAD_SPECS["contradiction"], encoding="utf-8")
    code, _, err = _run(["analyze", str(path), "--no-rank", "--debug"], tmp_path)
    assert code != 0
    assert "Traceback" in err and "ContradictionError" in err


# ---------------------------------------------------------------------------------
# injection through user text
# ---------------------------------------------------------------------------------

INJECT = "\"; import os; os.system('x')"


def test_generated_module_does_not_execute_the_mechanism_name(tmp_path, monkeypatch):
    from symcal.emit.module import render_module
    from symcal.specs import parse_spec

    spec = f"name = '''{INJECT}'''\n[[limbs]]\ncatalog = \"PRS\"\ncopies = 3\nname = '''{INJECT}'''\n"
    mech = parse_spec(spec)
    assert mech.name == INJECT
    src = render_module(mech, seed=0, source=INJECT)
    calls = []
    monkeypatch.setattr(os, "system", lambda *a, **k: calls.append(a) or 0)
    real_import = builtins.__import__
    path = tmp_path / "inject_mod.py"
    path.write_text(src, encoding="utf-8")
    spec_ = importlib.util.spec_from_file_location("inject_mod", path)
    module = importlib.util.module_from_spec(spec_)
    try:
        spec_.loader.exec_module(module)
    finally:
        builtins.__import__ = real_import
    assert calls == []
    assert repr(INJECT) in src  # present only as a string literal


@pytest.mark.parametrize("text", [r"\input{/etc/passwd}", r"\write18{x}", r"\def\x{}"])
def test_latex_table_escapes_user_text(text):
    from symcal.emit.latex import render_table
    from symcal.identifiability import analyze_mechanism
    from symcal.specs import parse_spec

    spec = f"name = '''{text}'''\n[[limbs]]\ncatalog = \"RPS\"\ncopies = 3\nname = '''{text}'''\n"
    mech = parse_spec(spec)
    for body_only in (False, True):
        tex = render_table(analyze_mechanism(mech), None, body_only=body_only, title=text)
        assert text not in tex
        for raw in (r"\input{", r"\write18", r"\def\x"):
            assert raw not in tex
        assert "textbackslash" in tex


# ---------------------------------------------------------------------------------
# property: Limb.define gives a result or a SpecError, nothing else
# ---------------------------------------------------------------------------------

axis = st.integers(min_value=0, max_value=9)
condition = st.one_of(
    st.builds(lambda i, op, k: f"w{i} {op} w{k}", axis, st.sampled_from(["perp", "=", "⊥", "||", "parallel", "~"]), axis),
    st.text(max_size=12),
)


@settings(max_examples=50, deadline=None)
@given(
    joints=st.text(alphabet="RPUSXr ", max_size=10),
    conditions=st.lists(condition, max_size=5),
    actuated=st.one_of(st.none(), st.integers(min_value=-1, max_value=8)),
)
def test_define_result_or_spec_error(joints, conditions, actuated):
    try:
        limb = Limb.define(joints, actuated, conditions)
    except SpecError:
        return
    assert isinstance(limb, Limb) and 1 <= limb.n <= 6
