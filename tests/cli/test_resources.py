"""The resource guard (issue 12): a time and memory budget with a one-line
message and exit code 2, and Ctrl-C honoured while the command computes.
No test asserts a time."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from helpers import child_env, run_symcal

from symcal import resources
from symcal.errors import BudgetError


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
    from symcal.derive.identifiability import analyze_limb
    from symcal.model.limbs import Limb

    with pytest.raises(BudgetError):
        with resources.guard(seconds=1e-6, watchdog=False):
            analyze_limb.__wrapped__(Limb.define("RRRRRR", 1, name="budget test"))


def test_cli_budget_is_one_line_and_exit_2():
    r = run_symcal("analyze", "3-RPS", "--budget-seconds", "0.01")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "time budget of 0.01 s exceeded" in r.stderr
    r = run_symcal("analyze", "UPS", "--budget-memory", "1M")
    assert r.returncode == 2 and "memory budget of 1 MB exceeded" in r.stderr
    r = run_symcal("analyze", "UPS", "--budget-memory", "64K")  # was "memory budget of 0 MB"
    assert r.returncode == 2 and "memory budget of 64 kB exceeded" in r.stderr
    for bad in (["--budget-seconds", "-1"], ["--budget-memory", "lots"]):
        r = run_symcal("analyze", "UPS", *bad)
        assert r.returncode == 2 and r.stderr.startswith("symcal: error: argument --budget")


def test_cli_without_budget_gives_the_same_report():
    a = run_symcal("analyze", "RPS", "--json")
    b = run_symcal("analyze", "RPS", "--json", "--budget-seconds", "0", "--budget-memory", "0")
    assert a.returncode == b.returncode == 0 and a.stdout == b.stdout


@pytest.mark.skipif(not resources.can_isolate(), reason="needs fork and /proc")
def test_ctrl_c_interrupts_a_long_run(tmp_path):
    spec = tmp_path / "r6.toml"
    spec.write_text('name = "6-RRRRRR"\n[[limbs]]\njoints = "RRRRRR"\nactuated = 1\ncopies = 6\n')
    # interrupted at its first progress line (inside the work, about 3.5 s before its end on a fast
    # machine), not after a fixed sleep: the run got faster than the sleep on an idle machine
    p = subprocess.Popen([sys.executable, "-m", "symcal", "analyze", str(spec), "--budget-seconds", "0", "--progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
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
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=child_env(), timeout=120)
    assert r.returncode == 2 and "time budget of 0.5 s exceeded" in r.stderr
    r = subprocess.run([sys.executable, "-c", "import sys\nfrom symcal import resources\n"
                        "sys.exit(resources.run_isolated(lambda: 7))"], capture_output=True, text=True, env=child_env())
    assert r.returncode == 7


# A python-flint (GMP) allocation that fails under an address-space limit (ulimit -v) aborts the process
# with the library's own message: "internal error"-free but exit 134 and a raw "GNU MP: Cannot reallocate
# memory" line (issue 23, D).  The command is replaced by a workload of python-flint integers, in a child
# that runs the real CLI (isolated, as the program) under RLIMIT_AS.
ABORT = (
    "import resource, sys\n"
    "resource.setrlimit(resource.RLIMIT_AS, ({cap}, {cap}))\n"
    "import flint\n"
    "import symcal.cli.app as cli\n"
    "def huge(args, say):\n"
    "    flint.fmpz(3) ** (2 ** 35)  # one allocation of 6.8 GB\n"
    "def growing(args, say):\n"
    "    keep = []\n"
    "    while True:  # 8 MB at a time\n"
    "        keep.append(flint.fmpz(1) << (2 ** 26 + len(keep)))\n"
    "cli.COMMANDS['list'] = {work}\n"
    "sys.argv = ['symcal', 'list', '--budget-seconds', '100']\n"
    "sys.exit(cli.main())\n"
)


@pytest.mark.skipif(not resources.can_isolate(), reason="needs fork and /proc")
@pytest.mark.parametrize("work, text", [
    ("growing", "address-space limit of 640 MB (ulimit -v) nearly reached"),
    ("huge", "the computation was aborted by a failed allocation inside a C library (python-flint/GMP; the line "
             "before is its own message) under the address-space limit of 640 MB (ulimit -v); raise the limit"),
])
def test_flint_allocation_failure_under_an_address_space_limit(work, text):
    """Growing by steps: stopped before an allocation fails (exit 2, one line).  One allocation beyond the
    limit cannot be pre-empted: the abort is named in one line after GMP's own, exit 2 (was 134)."""
    env = dict(child_env(), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", ABORT.format(cap=640 << 20, work=work)], capture_output=True,
                       text=True, env=env, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and "Traceback" not in r.stderr
    if work == "huge":
        assert len(lines) == 2 and "GNU MP" in lines[0] and lines[1] == f"symcal: error: {text}"
    else:
        assert len(lines) == 1 and lines[0].startswith(f"symcal: error: {text}")


def test_memory_error_is_one_line_exit_2(monkeypatch, capsys):
    import symcal.cli.app as cli

    def out_of_memory(args, say):
        raise MemoryError

    monkeypatch.setitem(cli.COMMANDS, "list", out_of_memory)
    assert cli.main(["list"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("symcal: error: out of memory: an allocation failed") and len(err.splitlines()) == 1
