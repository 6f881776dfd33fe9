"""Peak memory and time of the documented maxima under the default CLI budget (issue 23).

Cases, each in a fresh subprocess under the CLI's *default* budget (2 GB; 60 s for
``analyze``, 600 s for ``simulate`` and ``calibrate``), so that the exit code says
whether the documented maximum runs within it:

* ``symcal simulate 6-UPS --poses 1000`` (the largest ``--poses``);
* ``symcal calibrate 6-UPS --simulate --poses 500 --validation 500`` (the largest of each);
* ``symcal analyze chainN.urdf --tip tip`` for generic URDF chains of N = 9 .. 12
  revolute joints (``symcal.model.limbs.MAX_SERIAL_JOINTS`` = 12): generic origins, no two
  axes parallel or meeting, so every dimension stays symbolic in the exact analysis;
* the exact analysis of the generic RPPPRR limb (the slow case of the README's limits:
  ``analyze_limb`` and ``limb_dependencies``, as ``benchmarks/bench_generic.py``).

Peak memory is the "maximum resident set size" of ``/usr/bin/time -v``: the largest
resident set of the case's processes (``getrusage(RUSAGE_CHILDREN)`` of a wrapper
process that runs only that case; the CLI computes in a forked child).  CPU is user +
system time of the case.  Prints figures; asserts nothing.

    PYTHONPATH=. python3 benchmarks/bench_memory.py [--only simulate,urdf12] [--root DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

_WRAPPER = r"""
import json, resource, subprocess, sys, time
t0 = time.perf_counter()
p = subprocess.run(json.loads(sys.argv[1]), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                   check=False)
dt = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
err = [line for line in p.stderr.splitlines() if line.strip()]
print(json.dumps({"rc": p.returncode, "seconds": dt, "cpu": ru.ru_utime + ru.ru_stime,
                  "peak_mb": ru.ru_maxrss / 1024, "stderr": err[-1] if err else ""}))
"""

_LIMB = r"""
import sys
from symcal.derive.identifiability import analyze_limb
from symcal.model.limbs import Limb
from symcal.rank.dependencies import limb_dependencies
limb = Limb.define(sys.argv[1], int(sys.argv[2]), name=sys.argv[1])
a = analyze_limb(limb)
cols, basis, rank = limb_dependencies(limb)
print(f"N={a.N} exact rank {rank}/{len(cols)}")
"""


def generic_chain_urdf(n: int, seed: int = 7) -> str:
    """A URDF of ``n`` revolute joints with generic origins (no coincidence is detected)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    out = [f'<robot name="generic{n}">'] + [f'<link name="l{j}"/>' for j in range(n + 1)] + ['<link name="tip"/>']
    for j in range(n):
        xyz = " ".join(f"{v:.6f}" for v in rng.uniform(0.05, 0.3, 3))
        rpy = " ".join(f"{v:.6f}" for v in rng.uniform(0.3, 1.2, 3) * rng.choice([-1, 1], 3))
        out.append(f'<joint name="j{j + 1}" type="revolute"><parent link="l{j}"/><child link="l{j + 1}"/>'
                   f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/>'
                   '<limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>')
    out.append(f'<joint name="t" type="fixed"><parent link="l{n}"/><child link="tip"/>'
               '<origin xyz="0.1 0.05 0.08" rpy="0.3 0.2 0.1"/></joint>')
    return "\n".join(out + ["</robot>"])


def cases(tmp: Path) -> list:
    symcal = [sys.executable, "-m", "symcal"]
    out = [
        ("simulate", "simulate 6-UPS --poses 1000",
         symcal + ["simulate", "6-UPS", "--poses", "1000", "-o", str(tmp / "x.csv"), "--truth", str(tmp / "t.json"),
                   "--quiet"]),
        ("calibrate", "calibrate 6-UPS --simulate --poses 500 --validation 500",
         symcal + ["calibrate", "6-UPS", "--simulate", "--poses", "500", "--validation", "500", "-o",
                   str(tmp / "c.json"), "--quiet"]),
    ]
    for n in (9, 10, 11, 12):
        path = tmp / f"chain{n}.urdf"
        path.write_text(generic_chain_urdf(n))
        out.append((f"urdf{n}", f"analyze generic {n}R URDF chain", symcal + ["analyze", str(path), "--tip", "tip", "--quiet"]))
    out.append(("RPPPRR", "RPPPRR limb, exact analysis (API, no budget)", [sys.executable, "-c", _LIMB, "RPPPRR", "3"]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma-separated case keys (simulate, calibrate, urdf9..urdf12, RPPPRR)")
    ap.add_argument("--root", default=None, help="source tree to measure (default: this checkout)")
    args = ap.parse_args(argv)
    root = Path(args.root or Path(__file__).resolve().parents[1]).resolve()
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    only = {k for k in args.only.split(",") if k}
    print(f"{'case':<58} {'exit':>4} {'wall s':>8} {'cpu s':>8} {'peak MB':>8}")
    with tempfile.TemporaryDirectory() as d:
        for key, label, cmd in cases(Path(d)):
            if only and key not in only:
                continue
            res = subprocess.run([sys.executable, "-c", _WRAPPER, json.dumps(cmd)], capture_output=True, text=True,
                                 env=env, cwd=d, check=True)
            r = json.loads(res.stdout)
            note = f"  ({r['stderr'][:90]})" if r["rc"] else ""
            print(f"{label:<58} {r['rc']:>4} {r['seconds']:>8.1f} {r['cpu']:>8.1f} {r['peak_mb']:>8.0f}{note}", flush=True)


if __name__ == "__main__":
    main()
