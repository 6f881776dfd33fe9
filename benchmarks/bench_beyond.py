"""Beyond the paper's family (issue 15): the four machines of the README's table.

For each spec prints Eq. (9), Eq. (18) (or "n/d" when the mechanism is
overconstrained), the true rank of symcal's model and of the referee, the
per-limb ranks, the singular-value gap, the redundant constraints (Dai-Huang-
Lipkin), the measured deviation of the claimed motion, the in-plane ranks of a
planar mechanism, and the wall time of the exact analysis and of the rank check.

    PYTHONPATH=. python3 benchmarks/bench_beyond.py
"""

from __future__ import annotations

import time
from pathlib import Path

from symcal.derive.identifiability import analyze_mechanism
from symcal.rank.true_rank import true_rank
from symcal.targets import load_spec

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SPECS = ["tsai_3upu.toml", "delta_3ruu.toml", "planar_3rrr.toml", "exechon.toml"]


def main():
    print(f"{'spec':<18} {'Eq9':>4} {'Eq18':>5} {'rank':>5} {'ref':>4} {'per limb':<12} {'gap':>8} {'nu':>7} "
          f"{'motion dev':>10} {'in plane':>9} {'exact s':>8} {'rank s':>7}")
    for name in SPECS:
        m = load_spec(EXAMPLES / name)
        t0 = time.perf_counter()
        ma = analyze_mechanism(m)
        t_exact = time.perf_counter() - t0
        t0 = time.perf_counter()
        tr = true_rank(m, analysis=ma)
        t_rank = time.perf_counter() - t0
        eq18 = "n/d" if m.overconstrained else str(ma.eq18)
        per = ",".join(str(l.rank) for l in tr.limbs)
        nu = f"{tr.constraints['redundant']}/{tr.constraints['constraint_wrenches']}" if tr.constraints else "0"
        dev = f"{tr.motion_check['deviation']:.1e}" if tr.motion_check else "-"
        ip = tr.motion_check.get("in_plane") if tr.motion_check else None
        plane = f"{ip['rank']}/{ip['referee_rank']}" if ip else "-"
        gap = f"{tr.gap:.1e}" if tr.gap else "full"
        print(f"{name:<18} {ma.non_redundant:4d} {eq18:>5} {tr.rank:5d} {tr.referee_rank:4d} {per:<12} {gap:>8} "
              f"{nu:>7} {dev:>10} {plane:>9} {t_exact:8.2f} {t_rank:7.2f}")


if __name__ == "__main__":
    main()
