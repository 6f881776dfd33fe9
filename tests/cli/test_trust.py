"""Trust: deterministic outputs, a clean error taxonomy at the CLI, no injection
through user text, and Limb.define never failing in an unplanned way."""

from __future__ import annotations

import builtins
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ROOT, child_env, load_module, run_symcal
from hypothesis import given, settings
from hypothesis import strategies as st

from symcal.errors import SpecError
from symcal.model.limbs import Limb


def _env(hashseed: str) -> dict:
    env = child_env(PYTHONHASHSEED=hashseed)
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
    from symcal.targets import parse_spec

    spec = f"name = '''{INJECT}'''\n[[limbs]]\ncatalog = \"PRS\"\ncopies = 3\nname = '''{INJECT}'''\n"
    mech = parse_spec(spec)
    assert mech.name == INJECT
    src = render_module(mech, seed=0, source=INJECT)
    calls = []
    monkeypatch.setattr(os, "system", lambda *a, **k: calls.append(a) or 0)
    real_import = builtins.__import__
    try:
        load_module(src, tmp_path / "inject_mod.py", "inject_mod")
    finally:
        builtins.__import__ = real_import
    assert calls == []
    assert repr(INJECT) in src  # present only as a string literal


@pytest.mark.parametrize("text", [r"\input{/etc/passwd}", r"\write18{x}", r"\def\x{}"])
def test_latex_table_escapes_user_text(text):
    from symcal.emit.latex import render_table
    from symcal.derive.identifiability import analyze_mechanism
    from symcal.targets import parse_spec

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


# =================================================================================
# issue 12: wrong answers, unbounded runs and rough edges
# =================================================================================

import json  # noqa: E402
import stat  # noqa: E402

import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

from symcal.errors import GeometryError, SymcalError  # noqa: E402
from symcal.model.mechanisms import catalog_mechanism  # noqa: E402


def _spec_file(tmp_path, body: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text('name = "t"\n' + body, encoding="utf-8")
    return path


def _one_line_error(code, err, *fragments):
    import re

    lines = [l for l in err.splitlines() if not re.match(r"\[ *[0-9.]+s\] ", l)]  # progress lines of a long run
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith("symcal: error:"), err
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


# ---- 1. the rank is never capped by the sample size -------------------------------

def test_rank_is_not_capped_by_few_configurations():
    from symcal.rank.true_rank import true_rank

    tr = true_rank(catalog_mechanism("3-RPS"), configs=3, exact_dependencies=False)  # grows by default
    ref = true_rank(catalog_mechanism("3-RPS"), configs=30, exact_dependencies=False)
    assert tr.rank == ref.rank == tr.referee_rank == 39
    assert tr.configs > 3 and 6 * tr.configs >= tr.rank + 6
    assert tr.automatic and tr.configs_compared < tr.configs
    assert tr.gap is not None and np.isfinite(tr.gap)


@pytest.mark.parametrize("name, few", [("3-RPS", 3), ("6-UPS", 8)])
def test_forced_too_few_configurations_are_refused_with_the_number_needed(name, few):
    """3 configurations capped 3-RPS at 18, 8 capped 6-UPS at 48 (54): refused, and
    the number named is enough (an independent run with it gives the automatic rank)."""
    import re

    from symcal.rank.true_rank import SampleSizeError, true_rank

    with pytest.raises(SampleSizeError) as info:
        true_rank(catalog_mechanism(name), configs=few, grow=False, exact_dependencies=False)
    msg = str(info.value)
    needed = int(re.search(r"use at least (\d+)", msg).group(1))
    assert needed > few and "\n" not in msg
    auto = true_rank(catalog_mechanism(name), exact_dependencies=False)
    fixed = true_rank(catalog_mechanism(name), configs=needed, grow=False, exact_dependencies=False)
    assert fixed.rank == auto.rank and fixed.configs == needed and not fixed.automatic
    with pytest.raises(SampleSizeError):
        true_rank(catalog_mechanism(name), configs=needed - 1, grow=False, exact_dependencies=False)


def test_cli_refuses_too_few_configs_and_never_prints_inf(tmp_path):
    p_few = _popen(["analyze", "3-RPS", "--configs", "3"], tmp_path)
    p_json = _popen(["analyze", "3-RPS", "--json"], tmp_path)
    out, err = p_few.communicate(timeout=120)
    _one_line_error(p_few.returncode, err.decode(), "too few", "use at least")
    assert b"gap inf" not in out and not out
    out, err = p_json.communicate(timeout=120)
    assert p_json.returncode == 0, err.decode()
    rep = json.loads(out)  # strict JSON: no Infinity / NaN
    json.dumps(rep, allow_nan=False)
    rc = rep["rank_check"]
    assert rep["counts"]["rank"] == 39 and rc["automatic"] is True
    assert 6 * rc["configurations"] >= rep["counts"]["rank"] + 6 and rc["rows"] == 6 * rc["configurations"]


def test_full_column_rank_is_reported_without_a_gap():
    from symcal.rank.true_rank import gap_text
    from symcal.rank.report import format_report

    assert "inf" not in gap_text(None) and "inf" not in gap_text(float("inf"))
    rep = {"symcal_version": "x", "kind": "mechanism", "name": "m", "dof": 3, "limbs": [],
           "counts": {"non_redundant": 10, "eq18": 9, "rank": 9},
           "rank_check": {"referee_rank": 9, "agree": True, "gap": None, "gap_mp": None, "configurations": 5,
                          "configurations_compared": 4, "automatic": True, "seed": 0, "columns": 9,
                          "full_column_rank": True, "sigma_min_ratio": 1e-3}}
    text = format_report(rep)
    assert "full column rank" in text and "inf" not in text


# ---- 2. exact input ---------------------------------------------------------------

def test_tiny_and_long_decimals_stay_exact():
    from symcal.exact.ring import TrigRing
    from symcal.derive.identifiability import analyze_limb
    from symcal.model.limbs import exact_number

    assert exact_number(1e-35, "a2") == sp.Rational(1, 10**35)
    assert exact_number(0.333333333333333, "a2") == sp.Rational(333333333333333, 10**15) != sp.Rational(1, 3)
    assert exact_number(0.1, "a2") == sp.Rational(1, 10)
    assert TrigRing([], []).const(sp.Rational(1, 10**35)) != 0
    tiny = Limb.define("RPS", 2, ["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"], {"a1": 0, "a2": 1e-35, "d3": 0})
    zero = Limb.define("RPS", 2, ["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"], {"a1": 0, "a2": 0, "d3": 0})
    one = Limb.define("RPS", 2, ["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"], {"a1": 0, "a2": 1, "d3": 0})
    assert tiny.fixed["a2"] == sp.Rational(1, 10**35)
    # a non-zero a2 (however small) is the generic case, not the coincidence a2 = 0
    assert analyze_limb(tiny).eq18 == analyze_limb(one).eq18 != analyze_limb(zero).eq18


def test_spec_floats_are_taken_exactly(tmp_path):
    from symcal.targets import load_spec

    path = _spec_file(tmp_path, '[[limbs]]\ncatalog = "RPS"\ncopies = 3\n'
                      'nominal = { d1 = 0.333333333333333, d0 = 1e-35, a0 = 0.10000000000000000555 }\n')
    limb = load_spec(path).limbs[0]
    assert limb.fixed["d1"] == sp.Rational("0.333333333333333") and limb.fixed["d0"] == sp.Rational(1, 10**35)
    # more digits than a double holds: still exactly as written (TOML floats are read as decimals)
    assert limb.fixed["a0"] == sp.Rational("0.10000000000000000555") != sp.Rational(1, 10)
    bad = _spec_file(tmp_path, '[[limbs]]\ncatalog = "RPS"\ncopies = 3\nnominal = { alpha0 = 90.00000000000001 }\n', "b.toml")
    with pytest.raises(SpecError) as info:
        load_spec(bad)
    assert "limbs[1].nominal.alpha0" in str(info.value) and "multiples of 90" in str(info.value)


def test_numeric_rank_refuses_lengths_it_cannot_represent(tmp_path):
    """a2 = 1e-35 would be numerically zero in the double-precision instance (a
    wrong rank); a2 = 1e300 leaves no configuration: both refused, naming file and key."""
    for value in ("1e-35", "1e300"):
        path = _spec_file(tmp_path, f'[[limbs]]\ncatalog = "RPS"\ncopies = 3\nnominal = {{ a2 = {value} }}\n', f"v{value}.toml")
        code, out, err = _run(["analyze", str(path)], tmp_path)
        _one_line_error(code, err, str(path), "limbs[1].nominal.a2", "--no-rank")
        code, out, err = _run(["analyze", str(path), "--no-rank"], tmp_path)
        assert code == 0, err


# ---- 3. outputs: never over an input, atomic --------------------------------------

def test_table_refuses_to_overwrite_its_input(tmp_path):
    spec = _spec_file(tmp_path, '[[limbs]]\ncatalog = "RPS"\ncopies = 3\n')
    before = spec.read_bytes()
    (tmp_path / "link.toml").symlink_to(spec)
    os.link(spec, tmp_path / "hard.toml")
    procs = [_popen(cmd, tmp_path) for cmd in (
        ["table", str(spec), "-o", str(spec), "--no-rank"],
        ["table", "s.toml", "-o", "./s.toml", "--no-rank"],
        ["table", str(spec), "-o", str(tmp_path / "link.toml"), "--no-rank"],
        ["table", str(spec), "-o", str(tmp_path / "hard.toml"), "--no-rank"],
        ["emit", "link.toml", "-o", "s.toml"],
    )]
    for p in procs:
        out, err = p.communicate(timeout=120)
        _one_line_error(p.returncode, err.decode(), "is the input")
    assert spec.read_bytes() == before


def test_outputs_are_written_atomically(tmp_path, monkeypatch):
    import symcal.cli.common as cli

    target = tmp_path / "out.tex"
    target.write_text("old", encoding="utf-8")
    os.chmod(target, 0o640)
    cli.write(str(target), "new")
    assert target.read_text(encoding="utf-8") == "new" and stat.S_IMODE(target.stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.tex"]  # no temporary left

    def boom(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(SymcalError, match="No space left"):
        cli.write(str(target), "newer")
    assert target.read_text(encoding="utf-8") == "new"  # the old file is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.tex"]


# ---- 4. limb reports print measured counts ----------------------------------------

def test_limb_report_counts_are_measured_not_the_upper_bound():
    """A UR5-like chain with its real frames: base z coaxial with joint 1, so the
    certified model measures fewer columns than the 4n_r + 2n_p + 6 bound."""
    from symcal.rank.report import build_report, format_report

    ur5 = Limb.define("RRRRRR", None, [], {
        "alpha0": 0, "alpha1": 90, "alpha2": 0, "alpha3": 0, "alpha4": 90, "alpha5": -90, "a0": 0, "a1": 0,
        "a2": -0.425, "a3": -0.392, "a4": 0, "a5": 0, "d1": 0.089, "d2": 0, "d3": 0, "d4": 0.109, "d5": 0.095,
        "d6": 0.082, "theta7": 0, "d7": 0}, name="UR5")
    rep = build_report(ur5)
    sc = rep["limbs"][0]["serial_check"]
    assert sc["measured_rank"] == len(sc["certified_structural"]) + len(rep["limbs"][0]["encoder_offsets"])
    assert sc["measured_rank"] < sc["full"] == 30
    assert rep["counts"]["serial"] == rep["counts"]["rank"] == sc["measured_rank"]
    assert rep["counts"]["serial_upper_bound"] == 30
    assert f"rank of the certified serial model (measured)  {sc['measured_rank']}" in format_report(rep)


# ---- 5. the readable report, the JSON and the LaTeX table show one parameter set --

def _readable_parameters(text: str, limb_name: str) -> list:
    lines = text.splitlines()
    start = next(i for i, l in enumerate(lines) if l.startswith(f"{limb_name}:"))
    head = next(i for i in range(start, len(lines)) if lines[i].split()[:3] == ["parameter", "role", "verdict"])
    out = []
    for l in lines[head + 2:]:
        if not l.startswith("  ") or l.startswith("  serial check") or l.startswith("  dependency"):
            break
        out.append(l.split()[0])
    return out


@pytest.mark.parametrize("target, rank", [("RPS", False), ("UPR", False), ("3-RPS", True)])
def test_readable_json_and_latex_show_the_same_set(target, rank):
    from symcal.emit.latex import table_record
    from symcal.derive.identifiability import analyze_mechanism
    from symcal.rank.true_rank import true_rank
    from symcal.rank.report import build_report, format_report
    from symcal.targets import resolve

    t = resolve(target)
    rep = build_report(t, rank=rank)
    e = rep["limbs"][0]
    sc = e["serial_check"]
    readable = _readable_parameters(format_report(rep), e["name"])
    in_json = list(e["verdicts"])
    expected = ([e["encoder_offset"]] if e["encoder_offset"] else []) + sc["certified_structural"]
    if isinstance(t, Limb):
        rec = table_record(t)
    else:
        rec = table_record(analyze_mechanism(t), true_rank(t) if rank else None)
    in_latex = [x.name for x in rec.limbs[0].shown]
    assert readable == in_json == expected
    assert sorted(in_latex) == sorted(expected)
    for p in sc["removed"]:
        assert p not in readable and p not in in_latex
    for p in sc["added"]:
        assert p in readable and p in in_latex
    statuses = {x.name: x.status for x in rec.limbs[0].shown}
    for p, v in e["verdicts"].items():
        assert (statuses[p] == "unidentifiable") == (v["status"] == "unidentifiable"), p
        assert (statuses[p] == "dependent") == (v["status"] == "dependent"), p


def test_rps_certified_set_is_da1_not_dtheta2():
    from symcal.rank.report import build_report

    e = build_report(Limb.define("RPS", 2, ["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"],
                                 {"a1": 0, "a2": 0, "d3": 0}), rank=False)["limbs"][0]
    assert "da1" in e["verdicts"] and "dtheta2" not in e["verdicts"]
    assert e["verdicts"]["da1"]["added"] is True


# ---- 6. explicit conditions equal to a catalog limb's ----------------------------

UPS_CONDITIONS = '["w1 perp w2", "w2 perp w3", "w3 = w4", "w4 perp w5", "w5 perp w6"]'


def test_catalog_conditions_keep_the_catalog_coincidences(tmp_path):
    from symcal.rank.report import build_report, format_report
    from symcal.targets import load_spec

    path = _spec_file(tmp_path, f'[[limbs]]\njoints = "UPS"\nactuated = 3\ncopies = 6\nconditions = {UPS_CONDITIONS}\n')
    mech = load_spec(path)
    assert mech.limbs == catalog_mechanism("6-UPS").limbs
    rep = build_report(mech, rank=False)
    assert (rep["counts"]["non_redundant"], rep["counts"]["eq18"]) == (138, 78)  # not 160 / 120
    text = format_report(rep)
    assert "COINCIDENCES (fixed nominal lengths): a1=0 (U joint 1-2: axes intersect); d2=0, a2=0, a3=0, d4=0 (catalog UPS coincidence)" in text
    assert "NOTE: the conditions are catalog limb UPS's, so its nominal coincidences" in text
    assert rep["limbs"][0]["coincidences"]["d4"] == {"value": "0", "by": "catalog UPS coincidence"}


def test_differing_coincidences_are_said(tmp_path):
    from symcal.rank.report import build_report
    from symcal.targets import load_spec

    path = _spec_file(tmp_path, f'[[limbs]]\njoints = "UPS"\nactuated = 3\ncopies = 6\nconditions = {UPS_CONDITIONS}\n'
                      'nominal = { a2 = 0 }\n')
    limb = load_spec(path).limbs[0]
    assert "d2" not in limb.fixed and "d4" not in limb.fixed
    (note,) = build_report(load_spec(path), rank=False)["limbs"][0]["notes"]
    assert "not all fixed here" in note and "d2=0" in note and "d4=0" in note
    # the same nominal as the catalog: no note
    same = _spec_file(tmp_path, f'[[limbs]]\njoints = "UPS"\nactuated = 3\ncopies = 6\nconditions = {UPS_CONDITIONS}\n'
                      'nominal = { a2 = 0, d2 = 0, a3 = 0, d4 = 0 }\n', "same.toml")
    assert load_spec(same).limbs[0].notes == () and load_spec(same).limbs == catalog_mechanism("6-UPS").limbs


# ---- 7. rough edges -----------------------------------------------------------------

def test_closed_pipe_exits_quietly(tmp_path):
    p = _popen(["analyze", "RPS", "--no-rank"], tmp_path)
    p.stdout.close()  # the reader is gone before symcal prints
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert p.returncode == 141 and "Error" not in err and "error" not in err, (p.returncode, err)


def test_ascii_stream_falls_back_to_ascii(tmp_path):
    env = _env("0")
    env["PYTHONIOENCODING"] = "ascii"
    for args in (["analyze", "RPS", "--no-rank"], ["analyze", "RPS", "--no-rank", "--json"], ["list"]):
        p = run_symcal(*args, cwd=tmp_path, env=env, timeout=120, text=False)
        assert p.returncode == 0, p.stderr.decode()
        text = p.stdout.decode("ascii")  # pure ASCII
        if "--json" in args:
            assert json.loads(text)["limbs"][0]["conditions"][0] == "w1 ⊥ w2"  # escaped, same content
        elif args[0] == "analyze":
            assert "w1 perp w2" in text and "sec. 2.2" in text


def test_control_characters_in_output_paths_are_escaped(tmp_path):
    code, out, err = _run(["table", "3-RPS", "--no-rank", "-o", str(tmp_path / "no\x1b[31mdir" / "t.tex")], tmp_path)
    line = _one_line_error(code, err, "\\x1b[31m")
    assert "\x1b" not in line
    code, out, err = _run(["table", "3-RPS", "--no-rank", "-o", "ok\x07.tex"], tmp_path)
    assert code == 0 and "\x07" not in err and "\\x07" in err


def test_spec_geometry_errors_name_file_and_key(tmp_path):
    cases = {
        "p.toml": ('[[limbs]]\njoints = "P"\nactuated = 1\n', ["limbs[1]"]),
        "pppppp.toml": ("".join('[[limbs]]\njoints = "PPPPPP"\nactuated = 1\n' for _ in range(6)), ["limbs[1]"]),
        "big.toml": ('[[limbs]]\ncatalog = "RPS"\ncopies = 3\nnominal = { a2 = 1e300 }\n', ["limbs[1].nominal.a2"]),
        "s_act.toml": ('[[limbs]]\njoints = "RPS"\nactuated = 4\ncopies = 3\n', ["limbs[1].actuated", "S joint"]),
        "seventh.toml": ('[[limbs]]\ncatalog = "UPS"\ncopies = 6\n[[limbs]]\njoints = "UPS"\n', ["limbs", "imposes no constraint wrench"]),
    }
    procs = {}
    for name, (body, _) in cases.items():
        path = _spec_file(tmp_path, body, name)
        procs[name] = _popen(["analyze", str(path)], tmp_path)
    for name, p in procs.items():
        out, err = p.communicate(timeout=120)
        _one_line_error(p.returncode, err.decode(), str(tmp_path / name), *cases[name][1])


def test_api_errors_carry_the_spec_location(tmp_path):
    from symcal.rank.report import build_report
    from symcal.targets import load_spec

    path = _spec_file(tmp_path, '[[limbs]]\njoints = "P"\nactuated = 1\n')
    with pytest.raises(GeometryError) as info:
        build_report(load_spec(path), rank=False)
    assert str(info.value).startswith(f"{path}: limbs[1]: ")


def test_actuated_joint_inside_an_s_is_refused():
    with pytest.raises(SpecError, match="S joint"):
        Limb.define("RPS", 4)
    with pytest.raises(SpecError, match="S joint"):
        Limb.define("SPR", 2)
    assert Limb.define("SPR", 4).actuated == 4 and Limb.define("UPS", 1).actuated == 1  # R, P and U axes stay allowed


def test_passive_six_joint_limb_is_explained():
    from symcal.model.catalog import catalog_limb
    from symcal.model.mechanisms import Mechanism

    limbs = [catalog_limb("UPS").renamed(f"L{k}:UPS") for k in range(1, 7)] + [Limb.define("UPS", name="L7:UPS")]
    with pytest.raises(SpecError, match="imposes no constraint wrench"):
        Mechanism.define("7 limbs", limbs)


def test_long_joint_strings_say_the_limit(tmp_path):
    procs = [_popen(["analyze", t, "--no-rank"], tmp_path) for t in ("R" * 11, "RRRRRRR", "RPSX")]
    for p in procs:
        out, err = p.communicate(timeout=120)
        line = _one_line_error(p.returncode, err.decode())
        assert "does not exist" not in line
    assert "at most 6" in line or "unknown joint letter" in line


def test_non_regular_spec_files_are_refused_without_blocking(tmp_path):
    from symcal.targets import load_spec
    from symcal.targets import resolve

    fifo = tmp_path / "f.toml"
    os.mkfifo(fifo)
    with pytest.raises(SpecError, match="not a regular file"):
        load_spec(fifo)
    with pytest.raises(SpecError, match="named pipe"):
        resolve(str(fifo))
    code, out, err = _run(["analyze", str(fifo)], tmp_path, timeout=60)  # would block forever when opened
    _one_line_error(code, err, "not a regular file")
    with pytest.raises(SpecError, match="not a regular file"):
        load_spec("/dev/null")


def test_reasons_are_not_duplicated():
    from symcal.model.catalog import catalog_limb
    from symcal.rank.report import build_report

    for name in ("RPS", "UPS", "UPU", "PRS"):
        for p, reasons in build_report(catalog_limb(name), rank=False)["limbs"][0]["unidentifiable_reasons"].items():
            assert len(reasons) == len(set(reasons)), (name, p, reasons)


def test_progress_modes_with_a_fake_clock():
    import io

    from symcal.cli.common import Progress

    now = [0.0]
    for mode, expect_early, expect_late in (("late", 0, 2), ("always", 1, 2), ("off", 0, 0)):
        now[0] = 0.0
        buf = io.StringIO()
        say = Progress(mode, after=2.0, every=10.0, clock=lambda: now[0], stream=buf)
        say("deriving")
        assert buf.getvalue().count("\n") == expect_early, mode
        now[0] = 2.5
        say.tick()  # the heartbeat: the running stage once the run is long
        say("sampling")
        assert buf.getvalue().count("\n") == expect_late, (mode, buf.getvalue())
        now[0] = 20.0
        say.tick()
        if mode != "off":
            assert buf.getvalue().splitlines()[-1].endswith("sampling (still working)")
        else:
            assert buf.getvalue() == ""


def test_progress_writes_each_line_whole():
    """Every progress line goes out in one write, its newline included: stderr is unbuffered, and a
    child killed between two writes (Ctrl-C: the parent kills it, then prints "symcal: interrupted")
    left half a line before the parent's message (seen once in CI in test_ctrl_c_interrupts_a_long_run)."""
    from symcal.cli.common import Progress

    class Writes:
        def __init__(self):
            self.calls = []

        def write(self, text):
            self.calls.append(text)

        def flush(self):
            pass

    stream, now = Writes(), [0.0]
    say = Progress("always", after=0.0, every=1.0, clock=lambda: now[0], stream=stream)
    say("deriving limb RRRRRR")
    now[0] = 2.0
    say.tick()
    assert stream.calls == ["[   0.0s] deriving limb RRRRRR\n", "[   2.0s] deriving limb RRRRRR (still working)\n"]


def test_progress_on_a_pipe_and_quiet(tmp_path):
    env = _env("0")
    env["SYMCAL_PROGRESS_AFTER"] = "0"  # every run counts as long
    loud = run_symcal("analyze", "RPS", "--no-rank", cwd=tmp_path, env=env, timeout=120, text=False)
    quiet = run_symcal("analyze", "RPS", "--no-rank", "--quiet", cwd=tmp_path, env=env, timeout=120, text=False)
    assert loud.returncode == quiet.returncode == 0
    assert b"deriving limb RPS" in loud.stderr and quiet.stderr == b""
    assert loud.stdout == quiet.stdout


def test_calibrate_counts_are_bounded(tmp_path):
    from symcal.calibration.settings import MAX_POSES, MAX_VALIDATION

    procs = [_popen(["calibrate", "3-RPS", "--simulate", "--poses", "10000"], tmp_path),
             _popen(["calibrate", "3-RPS", "--simulate", "--validation", "10000"], tmp_path)]
    for p, top in zip(procs, (MAX_POSES, MAX_VALIDATION)):
        out, err = p.communicate(timeout=60)
        _one_line_error(p.returncode, err.decode(), f"between 1 and {top}")


def test_cli_refuses_configs_outside_the_rank_settings(capsys):
    """analyze --configs is refused outside symcal.rank.settings' MIN_CONFIGS..MAX_CONFIGS (the bounds
    the true rank checks), before any work."""
    from symcal.cli.app import main
    from symcal.rank.settings import MAX_CONFIGS, MIN_CONFIGS

    for configs in (MIN_CONFIGS - 1, MAX_CONFIGS + 1, -5):
        assert main(["analyze", "3-RPS", "--configs", str(configs), "--quiet"]) == 2
        assert capsys.readouterr().err == (f"symcal: error: --configs must be between {MIN_CONFIGS} and "
                                           f"{MAX_CONFIGS}, got {configs}\n")


# ---- 8. README ------------------------------------------------------------------------

def test_readme_shell_examples_and_documentation():
    """The README (the front page) and docs/ (the manual): shell examples quote 3-UPS&UP, the two set-up
    commands stand in the README and the CI runs the test command verbatim, and the documented features
    are documented somewhere.  tests/test_docs.py runs the README's walkthrough and checks every option."""
    import re
    import tomllib

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    text = "\n".join([readme, *(p.read_text(encoding="utf-8") for p in sorted((ROOT / "docs").rglob("*.md")))])
    shell = [l for l in text.splitlines() if l.lstrip().startswith(("$ symcal", "symcal ", "pip install"))]
    for line in shell:
        assert not re.search(r"(?<!')3-UPS&UP(?!')", line), line  # an unquoted & backgrounds the command
    assert "    pip install . && symcal analyze 3-RPS" in readme  # the two set-up commands, unchanged
    assert "    pip install -e '.[test]' && pytest" in readme
    assert "\npip install -e '.[test]' && pytest\n" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    for needed in ("symcal calibrate", "--simulate", "3-UPU", "tricept", "gough-stewart", "hexapod",
                   "jupyter nbconvert --to notebook --execute", "--body-only", "--layout", "--quiet",
                   "--reject-outliers", "--backend numba", "--calibration", "--budget-seconds", "--position-only"):
        assert needed in text, needed
    for notebook in (ROOT / "notebooks").glob("*.ipynb"):  # every notebook is listed
        assert f"notebooks/{notebook.name}" in text, notebook.name
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["optional-dependencies"]
    names = {re.split(r"[<>=\[ ]", d)[0] for d in extras["notebooks"]}
    assert {"nbconvert", "ipykernel", "matplotlib", "nbclient"} <= names
    assert "mkdocs" in {re.split(r"[<>=\[ ]", d)[0] for d in extras["docs"] + extras["test"]}


def test_notebooks_are_stored_without_outputs():
    for path in (ROOT / "notebooks").glob("*.ipynb"):
        nb = json.loads(path.read_text(encoding="utf-8"))
        for cell in nb["cells"]:
            if cell["cell_type"] == "code":
                assert cell.get("outputs") == [] and cell.get("execution_count") is None, path.name
    # the derivations notebook's figure must reach the reader: no Agg backend followed by plt.show()
    nb = json.loads((ROOT / "notebooks" / "paper_derivations.ipynb").read_text(encoding="utf-8"))
    src = "".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    assert "matplotlib.use('Agg')" not in src and "plt.show()" not in src
    assert "plot_instance(" in src and "display(Image(" in src


def test_help_states_the_limits(tmp_path):
    from symcal.calibration.settings import MAX_POSES
    from symcal.rank.settings import MAX_CONFIGS, MIN_CONFIGS

    code, out, err = _run(["analyze", "--help"], tmp_path)
    assert code == 0 and f"{MIN_CONFIGS}..{MAX_CONFIGS}" in " ".join(out.split()) and "{MIN_CONFIGS}" not in out
    code, out, err = _run(["calibrate", "--help"], tmp_path)
    assert code == 0 and f"at most {MAX_POSES}" in out


def test_precise_closure_step_of_an_overdetermined_system_has_one_entry_per_unknown():
    """The 50-digit Newton step (kinematics._solve with an MPBackend) of a system with more
    residual rows than unknowns is the least-squares step, one entry per column: a
    consistent 9x5 system gives its exact solution to 50 digits, an inconsistent one the
    float least-squares step (three oracles: construction, 50 digits, LAPACK).  It used to
    index the step by the rows (IndexError), unreachable while --precise refuses
    overconstrained mechanisms, but wrong as soon as that guard moves."""
    import mpmath

    from symcal.numeric.instance import MPBackend
    from symcal.numeric.kinematics import _solve

    rng = np.random.default_rng(8)
    J = rng.normal(size=(9, 5))
    x_true = rng.normal(size=5)
    with mpmath.workdps(50):
        Jm = np.array([[mpmath.mpf(float(v)) for v in row] for row in J], dtype=object)
        rm = -(Jm @ np.array([mpmath.mpf(float(v)) for v in x_true], dtype=object))  # J x + r = 0
        x = _solve(Jm, rm, MPBackend())
        assert x.shape == (5,)
        assert max(abs(x[k] - mpmath.mpf(float(x_true[k]))) for k in range(5)) < mpmath.mpf(10) ** -40
        r = rng.normal(size=9)
        x = _solve(Jm, np.array([mpmath.mpf(float(v)) for v in r], dtype=object), MPBackend())
    step = np.linalg.lstsq(J, -r, rcond=None)[0]
    np.testing.assert_allclose(np.array(x, dtype=float), step, rtol=0, atol=1e-12)
    with mpmath.workdps(50):  # a square system: unchanged, the plain solve
        Jm = Jm[:5]
        x = _solve(Jm, rm[:5], MPBackend())
    np.testing.assert_allclose(np.array(x, dtype=float), np.linalg.solve(J[:5], -np.array(rm[:5], dtype=float)),
                               rtol=0, atol=1e-12)
