"""Time and peak memory of the exact analysis of fully generic limbs (issue 12).

Every case runs in a fresh subprocess; the parent polls the memory of its
process tree (proportional set size from ``/proc/<pid>/smaps_rollup``, every
20 ms) and kills it past ``--max-seconds`` or ``--max-gb``.  Two kinds of case:

* ``limb``: the exact analysis of one limb through the API, cold: the minimal
  model (§2.2) with its serial certification, the wrenches (Eq. 7), the Eq. 13
  zero test of every parameter, and the exact limb dependencies of
  :func:`symcal.rank.true_rank.limb_dependencies` (everything symbolic that
  ``symcal analyze`` derives for a limb of a mechanism);
* ``cli``: ``symcal analyze TARGET --json`` end to end (for a mechanism this
  includes the numeric true rank), without the CLI's budget.

Prints figures; asserts nothing.  ``--root DIR`` measures another source tree
(e.g. an older checkout) under the same conditions, for side-by-side figures.

    PYTHONPATH=. python3 benchmarks/bench_generic.py [--only RRRRR,cli:6-RRRRRR] [--root DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

# (label, joints, actuated, conditions or None for the catalog's / none)
LIMBS = [
    ("RRRRR", "RRRRR", None),
    ("RRRRRR a1", "RRRRRR", 1),
    ("PRRRRR a1", "PRRRRR", 1),
    ("RPRPRR a2", "RPRPRR", 2),
    ("RRPRRR a3", "RRPRRR", 3),
    ("RRRRRP a6", "RRRRRP", 6),
    ("UPS a3 generic", "UPS", 3),
    ("RPS a2 generic", "RPS", 2),
    ("PUS a1 generic", "PUS", 1),
    ("UPU a3 generic", "UPU", 3),
    ("SPR a4 generic", "SPR", 4),
    ("RRRPR a4", "RRRPR", 4),
    ("RRPPRR a1 (adjacent P)", "RRPPRR", 1),
    ("RPPPRR a3 (adjacent P, worst)", "RPPPRR", 3),
]

SPECS = {
    "6-UPS-generic": 'name = "generic 6-UPS"\n[[limbs]]\njoints = "UPS"\nactuated = 3\nconditions = []\ncopies = 6\n',
    "3-RPS-generic": 'name = "generic 3-RPS"\n[[limbs]]\njoints = "RPS"\nactuated = 2\nconditions = []\ncopies = 3\n',
    "6-RRRRRR": 'name = "6-RRRRRR"\n[[limbs]]\njoints = "RRRRRR"\nactuated = 1\ncopies = 6\n',
}
CLI = ["RRRRR", "6-UPS-generic", "3-RPS-generic", "6-RRRRRR", "6-UPS", "3-RPS"]


def _child_limb(joints: str, actuated):
    from symcal.derive.identifiability import analyze_limb
    from symcal.model.limbs import Limb
    from symcal.rank.dependencies import limb_dependencies

    limb = Limb.define(joints, actuated, name=joints)
    t0 = time.perf_counter()
    a = analyze_limb(limb)
    t1 = time.perf_counter()
    cols, basis, rank = limb_dependencies(limb)
    t2 = time.perf_counter()
    print(json.dumps({
        "analyze": t1 - t0, "dependencies": t2 - t1,
        "summary": f"N={a.N} serial rank {a.check.rank}/{a.check.full} wrenches "
                   f"{'+'.join(w.screw_type[0] for w in a.wrenches.all)} N0={a.N_0} exact rank {rank}/{len(cols)}",
    }))


def _mem_kb(pid: int) -> int:
    """Memory of ``pid`` and all its descendants (the CLI computes in a forked
    child): the sum of their proportional set sizes (Pss, shared pages counted
    once), else of their resident set sizes."""
    total = 0
    try:
        try:
            with open(f"/proc/{pid}/smaps_rollup") as fh:
                total = next(int(line.split()[1]) for line in fh if line.startswith("Pss:"))
        except (OSError, StopIteration):
            with open(f"/proc/{pid}/status") as fh:
                total = next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:"))
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            kids = [int(x) for x in fh.read().split()]
    except (OSError, ValueError, StopIteration):
        return total
    return total + sum(_mem_kb(k) for k in kids)


def run(cmd, max_seconds: float, max_kb: int, env=None):
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # cwd elsewhere: `python -m symcal` must import the tree on PYTHONPATH, not ./symcal;
    # output to files, not pipes (a full pipe would block the run)
    fout, ferr = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    p = subprocess.Popen(cmd, stdout=fout, stderr=ferr, env=env, cwd=tempfile.gettempdir())
    peak, killed = 0, None
    while p.poll() is None:
        peak = max(peak, _mem_kb(p.pid))
        if time.perf_counter() - t0 > max_seconds:
            killed = f"killed after {max_seconds:.0f} s"
        elif peak > max_kb:
            killed = f"killed at {peak / 2**20:.1f} GB"
        if killed:
            p.kill()
            break
        time.sleep(0.02)
    p.wait()
    dt = time.perf_counter() - t0
    fout.seek(0)
    ferr.seek(0)
    out, err = fout.read(), ferr.read()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return dt, cpu, peak, p.returncode, out.decode(), err.decode(), killed


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-seconds", type=float, default=120.0)
    ap.add_argument("--max-gb", type=float, default=6.0)
    ap.add_argument("--only", default="", help="comma-separated labels (limb labels, or cli:TARGET)")
    ap.add_argument("--root", default=None, help="source tree to measure (default: this one)")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        joints, act = args.child
        _child_limb(joints, None if act == "-" else int(act))
        return 0
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    env = dict(os.environ)
    root = str(Path(args.root).resolve() if args.root else Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cli = Path(root, "symcal", "cli.py")  # a tree before the packages (issue 24), or symcal/cli/*.py
    sources = [cli] if cli.is_file() else sorted(Path(root, "symcal", "cli").glob("*.py"))
    budget_flag = any("--budget-seconds" in p.read_text(encoding="utf-8") for p in sources)
    print(f"source tree: {root}")
    max_kb = int(args.max_gb * 2**20)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} (wall times inflate with load; "
          f"CPU = user + system time of the process tree; peak memory = Pss of the tree)")
    print(f"\n{'limb (API: exact analysis + deps)':<34} {'wall':>7} {'CPU':>7} {'peak mem':>9}  result")
    for label, joints, act in LIMBS:
        if only and label not in only:
            continue
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", joints, "-" if act is None else str(act)]
        dt, cpu, peak, rc, out, err, killed = run(cmd, args.max_seconds, max_kb, env)
        if killed or rc != 0:
            res = killed or (err.strip().splitlines() or ["?"])[-1]
        else:
            d = json.loads(out.strip().splitlines()[-1])
            res = f"analyze {d['analyze']:.2f} s + deps {d['dependencies']:.2f} s; {d['summary']}"
        print(f"{label:<34} {dt:>6.2f}s {cpu:>6.2f}s {peak / 1024:>7.0f}MB  {res}", flush=True)
    print(f"\n{'symcal analyze TARGET --json':<34} {'wall':>7} {'CPU':>7} {'peak mem':>9}  result")
    with tempfile.TemporaryDirectory() as tmp:
        for target in CLI:
            if only and f"cli:{target}" not in only:
                continue
            path = target
            if target in SPECS:
                path = os.path.join(tmp, f"{target}.toml")
                Path(path).write_text(SPECS[target])
            cmd = [sys.executable, "-m", "symcal", "analyze", path, "--json"] + (["--budget-seconds", "0"] if budget_flag else [])
            dt, cpu, peak, rc, out, err, killed = run(cmd, args.max_seconds, max_kb, env)
            if killed:
                res = killed
            elif rc != 0:
                res = f"exit {rc}: " + (err.strip().splitlines() or ["?"])[-1]
            else:
                rep = json.loads(out)
                res = "counts " + json.dumps(rep["counts"])
            print(f"{target:<34} {dt:>6.2f}s {cpu:>6.2f}s {peak / 1024:>7.0f}MB  {res}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
