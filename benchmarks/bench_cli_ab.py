"""The CLI rows of bench_performance.py for two source trees, side by side.

Each row is run with every tree in turn (``A, B, A, B, …``), so that both see the
same load on a shared machine; the figure is the child's CPU time (user + system),
median of ``--repeat`` runs, with single-threaded BLAS as in bench_performance.py.

Run:  python3 benchmarks/bench_cli_ab.py --tree main=/work/main --tree new=. [--repeat 3] [--rows 0 2]
      [--blas-default]   (the children keep the user's BLAS variables: a threaded BLAS by default)
      [--bytecode]       (symcal's compiled bytecode is kept between runs, as after ``pip install``)

``--bytecode``: a tree on PYTHONPATH is imported from source.  Where
PYTHONDONTWRITEBYTECODE is set (as on the machine of the README's figures), every
run compiles symcal's modules again, which an installed package does not (pip
writes their bytecode at install).  With ``--bytecode`` each tree's bytecode goes to
its own temporary PYTHONPYCACHEPREFIX, written by one run that is not counted.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: (label, CLI arguments); ``{examples}`` is the tree's examples directory.
ROWS = [
    ("symcal analyze 6-UPS (cold CLI)", ["analyze", "6-UPS"]),
    ("6-RUS spec: analyze examples/hexapod_rus.toml", ["analyze", "{examples}/hexapod_rus.toml"]),
    ("symcal calibrate 3-RPS --simulate", ["calibrate", "3-RPS", "--simulate"]),
    ("symcal calibrate 6-UPS --simulate", ["calibrate", "6-UPS", "--simulate"]),
]


def run(root: Path, args: list, blas_default: bool = False, pycache: str | None = None) -> tuple:
    """(CPU s, wall s) of one cold ``python -m symcal ARGS --quiet`` with ``root`` on PYTHONPATH;
    ``blas_default``: with the user's own BLAS variables (not forced to one thread); ``pycache``:
    a PYTHONPYCACHEPREFIX where the bytecode is written and kept."""
    env = dict(os.environ, PYTHONPATH=str(root))
    if pycache is not None:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = pycache
    if not blas_default:
        env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    args = [a.replace("{examples}", str(root / "examples")) for a in args]
    with tempfile.TemporaryDirectory() as tmp:
        before, t = os.times(), time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "symcal", *args, "--quiet"], cwd=tmp, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        wall, after = time.perf_counter() - t, os.times()
    if proc.returncode != 0:
        raise SystemExit(f"{root}: {' '.join(args)}: exit code {proc.returncode}: {proc.stderr.strip()[-300:]}")
    return after.children_user - before.children_user + after.children_system - before.children_system, wall


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", action="append", required=True, metavar="NAME=PATH", help="a source tree (twice or more)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rows", type=int, nargs="*", help="indices into ROWS (default all)")
    ap.add_argument("--blas-default", action="store_true",
                    help="do not set the BLAS thread variables to 1 (the user's default BLAS threads)")
    ap.add_argument("--bytecode", action="store_true",
                    help="keep symcal's bytecode between runs (as an installed package has it)")
    args = ap.parse_args(argv)
    trees = [(t.split("=", 1)[0], Path(t.split("=", 1)[1]).resolve()) for t in args.tree]
    rows = [ROWS[i] for i in args.rows] if args.rows else ROWS
    blas = "the user's BLAS variables" if args.blas_default else "OPENBLAS/OMP/MKL_NUM_THREADS=1"
    kept = tempfile.TemporaryDirectory() if args.bytecode else None
    caches = {name: (os.path.join(kept.name, name) if kept else None) for name, _ in trees}
    code = "bytecode kept (PYTHONPYCACHEPREFIX)" if kept else "bytecode as the environment says"
    print(f"python {sys.version.split()[0]}, {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, {blas}, {code}")
    if kept:
        for name, root in trees:  # writes the bytecode; not counted
            run(root, ["list"], args.blas_default, caches[name])
    for label, cli in rows:
        cpu = {name: [] for name, _ in trees}
        loads = []
        for _ in range(args.repeat):
            for name, root in trees:
                cpu[name].append(run(root, cli, args.blas_default, caches[name])[0])
                loads.append(os.getloadavg()[0])
        figures = ", ".join(f"{name} {statistics.median(v):6.2f} s ({' '.join(f'{x:.2f}' for x in v)})"
                            for name, v in cpu.items())
        print(f"  {label:48s} CPU: {figures}; load average {min(loads):.1f}-{max(loads):.1f}")


if __name__ == "__main__":
    main()
