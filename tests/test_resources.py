"""The resource guard (issue 12): a time and memory budget with a one-line
message and exit code 2, and Ctrl-C honoured while the command computes.
No test asserts a time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from symcal import resources
from symcal.errors import BudgetError

ROOT = Path(__file__).resolve().parent.parent


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _symcal(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "symcal", *args], capture_output=True, text=True, env=_env(),
                          cwd=cwd, timeout=300)


def test_checkpoint_is_free_outside_a_guard():
    resources.checkpoint()
    resources.stage("nothing to report")


def test_time_budget_raises_at_the_next_checkpoint():
    with pytest.raises(BudgetError, match="time budget of 0.01 s exceeded"):
        with resources.guard(seconds=0.01, watchdog=False):
            time.sleep(0.05)
            resources.checkpoint()
    resources.checkpoint()  # the budget ends with the block


def test_memory_budget_raises_at_the_next_checkpoint():
    with pytest.raises(BudgetError, match="memory budget"):
        with resources.guard(memory_bytes=1, watchdog=False):
            resources.checkpoint()


def test_progress_is_forwarded():
    seen = []
    with resources.guard(seconds=60, progress=seen.append, watchdog=False):
        resources.stage("step 1")  # the first message goes out at once,
        resources.stage("step 2")  # then at most one a second
    assert seen == ["step 1"]


def test_exact_derivations_stop_inside_the_budget():
    """A derivation that runs past its budget stops with BudgetError from inside
    the exact code, not only at the end."""
    from symcal.identifiability import analyze_limb
    from symcal.limbs import Limb

    with pytest.raises(BudgetError):
        with resources.guard(seconds=1e-6, watchdog=False):
            analyze_limb.__wrapped__(Limb.define("RRRRRR", 1, name="budget test"))


def test_cli_budget_is_one_line_and_exit_2():
    r = _symcal("analyze", "3-RPS", "--budget-seconds", "0.01")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "time budget of 0.01 s exceeded" in r.stderr
    r = _symcal("analyze", "UPS", "--budget-memory", "1M")
    assert r.returncode == 2 and "memory budget of 1 MB exceeded" in r.stderr
    r = _symcal("analyze", "UPS", "--budget-memory", "64K")  # was "memory budget of 0 MB"
    assert r.returncode == 2 and "memory budget of 64 kB exceeded" in r.stderr
    for bad in (["--budget-seconds", "-1"], ["--budget-memory", "lots"]):
        r = _symcal("analyze", "UPS", *bad)
        assert r.returncode == 2 and r.stderr.startswith("symcal: error: argument --budget")


def test_cli_without_budget_gives_the_same_report():
    a = _symcal("analyze", "RPS", "--json")
    b = _symcal("analyze", "RPS", "--json", "--budget-seconds", "0", "--budget-memory", "0")
    assert a.returncode == b.returncode == 0 and a.stdout == b.stdout


@pytest.mark.skipif(not resources.can_isolate(), reason="needs fork and /proc")
def test_ctrl_c_interrupts_a_long_run(tmp_path):
    spec = tmp_path / "r6.toml"
    spec.write_text('name = "6-RRRRRR"\n[[limbs]]\njoints = "RRRRRR"\nactuated = 1\ncopies = 6\n')
    # interrupted at its first progress line (inside the work, about 3.5 s before its end on a fast
    # machine), not after a fixed sleep: the run got faster than the sleep on an idle machine
    p = subprocess.Popen([sys.executable, "-m", "symcal", "analyze", str(spec), "--budget-seconds", "0", "--progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    first = p.stderr.readline()
    assert "deriving" in first, first
    assert p.poll() is None, "the run ended before it could be interrupted"
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130
    assert err.strip().splitlines()[-1] == "symcal: interrupted"


@pytest.mark.skipif(not resources.can_isolate(), reason="needs fork and /proc")
def test_isolated_run_stops_a_long_c_call():
    """python-flint keeps the GIL inside one long multiplication: only the parent
    process of run_isolated can stop it.  The child's exit code is relayed."""
    code = (
        "import sys, flint\n"
        "from symcal import resources\n"
        "def work():\n"
        "    ctx = flint.fmpq_mpoly_ctx.get(tuple(f'x{i}' for i in range(8)), 'lex')\n"
        "    g = ctx.gens()\n"
        "    (sum(g) ** 11 + 1) * (sum(g) + 1) ** 11\n"
        "    return 0\n"
        "sys.exit(resources.run_isolated(work, seconds=0.5))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=120)
    assert r.returncode == 2 and "time budget of 0.5 s exceeded" in r.stderr
    r = subprocess.run([sys.executable, "-c", "import sys\nfrom symcal import resources\n"
                        "sys.exit(resources.run_isolated(lambda: 7))"], capture_output=True, text=True, env=_env())
    assert r.returncode == 7
