"""Start-up of the command line and of ``import symcal`` (issue 14).

The single-threaded BLAS: set when symcal runs as the program and the user set no
thread count, never over a user's value, never for an ``import symcal``; and the
reports do not depend on the BLAS thread count.  The cyclic garbage collector: paused
while symcal is imported and left as it was found."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from helpers import GOLDEN, child_env, run_symcal
from golden_compare import assert_matches

from symcal.cli.app import BLAS_THREAD_VARIABLES, limit_blas_threads


def _env(**blas):
    return child_env(drop=BLAS_THREAD_VARIABLES, **blas)


def test_limit_sets_every_variable_when_none_is_set():
    env = {"PATH": "/bin"}
    assert limit_blas_threads(env, modules={})
    assert {v: env[v] for v in BLAS_THREAD_VARIABLES} == {v: "1" for v in BLAS_THREAD_VARIABLES}
    assert env["PATH"] == "/bin"


@pytest.mark.parametrize("var", BLAS_THREAD_VARIABLES)
def test_limit_never_overrides_a_users_value(var):
    env = {var: "4"}
    assert not limit_blas_threads(env, modules={})
    assert env == {var: "4"}  # none of the others is set either: the user chose the BLAS's threads


def test_limit_does_nothing_once_numpy_is_loaded():
    env = {}
    assert not limit_blas_threads(env, modules={"numpy": object()})
    assert env == {}


def _run(code: str, **blas) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(**blas), timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_the_program_limits_and_import_symcal_does_not():
    # main() run as the program (argv None) sets the variables before numpy is imported ...
    code = ("import os, sys; from symcal.cli.app import main; sys.argv = ['symcal', 'list']; main(); "
            "print(os.environ.get('OPENBLAS_NUM_THREADS'), 'numpy' in sys.modules)")
    assert _run(code).splitlines()[-1] == "1 False"
    # ... but not over the user's value, and a library user's import symcal leaves the BLAS alone
    assert _run(code, OMP_NUM_THREADS="2").splitlines()[-1] == "None False"
    assert _run("import os, symcal, symcal.cli.app, numpy; print(os.environ.get('OPENBLAS_NUM_THREADS'))") == "None"


def _analyze_json(target: str, threads: str) -> str:
    proc = run_symcal("analyze", target, "--json", "--quiet", env=_env(OPENBLAS_NUM_THREADS=threads,
                                                                       OMP_NUM_THREADS=threads), text=False)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.decode("utf-8")


@pytest.mark.parametrize("target", ["3-RPS", "6-UPS"])
def test_reports_do_not_depend_on_the_blas_thread_count(target):
    """The report with a threaded BLAS (2 threads, set by the user) is byte for byte the
    single-threaded one on the same machine (the gaps were rounding noise that changed with
    the thread count: 6-UPS referee gap 8.1259e11 against 8.1265e11), and it matches the
    golden file by the golden comparator (on another CPU the coordinates' last bits differ)."""
    one, two = _analyze_json(target, "1"), _analyze_json(target, "2")
    assert two == one
    assert_matches(json.loads(two), json.loads((GOLDEN / f"{target.replace('&', '_and_')}.json").read_text(encoding="utf-8")),
                   target)


@pytest.mark.parametrize("before", ["enable", "disable"])
def test_import_leaves_the_garbage_collector_as_it_was(before):
    code = (f"import gc; gc.{before}(); import symcal, symcal.cli.app; "
            "print(gc.isenabled(), sorted(k for k in vars(symcal) if 'gc' in k))")
    out = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True, check=True).stdout
    assert out.split("[")[0].strip() == str(before == "enable")
    assert out.strip().endswith("[]")  # no helper name left in the package
