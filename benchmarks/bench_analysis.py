"""Analysis time per mechanism: the paper's exact analysis (cold and cached) and
the true-rank check.  Prints figures; asserts nothing.

    python benchmarks/bench_analysis.py
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

from symcal.derive.error_model import minimal_model, serial_check  # noqa: E402
from symcal.derive.frames import local_frames  # noqa: E402
from symcal.derive.identifiability import analyze_limb, analyze_mechanism  # noqa: E402
from symcal.model.mechanisms import catalog_mechanism  # noqa: E402
from symcal.rank.dependencies import limb_dependencies  # noqa: E402
from symcal.rank.true_rank import true_rank  # noqa: E402
from symcal.derive.wrenches import limb_wrenches  # noqa: E402


def clear():
    for f in (local_frames, minimal_model, serial_check, limb_wrenches, analyze_limb, limb_dependencies):
        f.cache_clear()


print(f"{'mechanism':<10} {'limbs':>5} {'distinct':>8} {'exact cold':>11} {'exact warm':>11} "
      f"{'true rank':>10} {'Eq.9':>5} {'Eq.18':>6} {'rank':>5}")
for name in ("3-RPS", "3-UPS&UP", "6-UPS", "3-PRS", "3-UPU"):
    mech = catalog_mechanism(name)
    clear()
    t = time.perf_counter()
    ma = analyze_mechanism(mech)
    cold = time.perf_counter() - t
    t = time.perf_counter()
    analyze_mechanism(mech)
    warm = time.perf_counter() - t
    t = time.perf_counter()
    tr = true_rank(mech, configs=20, analysis=ma)
    rk = time.perf_counter() - t
    print(f"{name:<10} {len(mech.limbs):>5} {len(mech.distinct_limbs()):>8} {cold:>10.2f}s {warm * 1e3:>9.2f}ms "
          f"{rk:>9.2f}s {ma.non_redundant:>5} {ma.eq18:>6} {tr.rank:>5}")
