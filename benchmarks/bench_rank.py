"""Identifiability ranks of the catalog mechanisms: symcal (a) vs the POE referee (b).

For each mechanism: build a random instance, sample well-conditioned
configurations, and report

* the referee rank (complete 6(n+1)-per-limb POE error model, Referee),
* the rank with all 5n+7 MDH+β parameters per limb (a),
* the singular-value gap σ_r/σ_{r+1} in double precision and in mpmath,
* the per-limb ranks (they add up to the rank),
* the minimal parameter set of each distinct limb (encoder offsets first),
* the wall time of every step.

Run:  PYTHONPATH=. python3 benchmarks/bench_rank.py [--count 20] [--seed 0] [--dps 50] [--no-mp]
"""

from __future__ import annotations

import argparse
import os
import time

# Single-threaded BLAS: on a small shared machine threaded SVDs of these small
# matrices time erratically (0.001 s to 1 s for the same call).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from symcal.rank.selection import minimal_selection, preference_order  # noqa: E402
from symcal.rank.stacked import stacked_matrix, stacked_rank  # noqa: E402
from symcal.numeric.build import build_instance  # noqa: E402
from symcal.numeric.sampling import sample_configurations  # noqa: E402
from symcal.model.mechanisms import catalog_mechanism  # noqa: E402

MECHANISMS = ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS"]


def _timed(fn, *args, **kw):
    t = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20, help="configurations per mechanism")
    ap.add_argument("--seed", type=int, default=0, help="instance seed (samples use seed + 1)")
    ap.add_argument("--dps", type=int, default=50, help="mpmath digits of the high-precision check")
    ap.add_argument("--no-mp", action="store_true", help="skip the mpmath check")
    ap.add_argument("--mechanisms", nargs="*", default=MECHANISMS)
    args = ap.parse_args(argv)

    print(f"configurations per mechanism: {args.count}, instance seed {args.seed}, mp dps {args.dps}")
    for name in args.mechanisms:
        mech = catalog_mechanism(name)
        inst, t_build = _timed(build_instance, mech, seed=args.seed)
        S, t_samp = _timed(sample_configurations, inst, args.count, seed=args.seed + 1)
        b, t_b = _timed(stacked_rank, inst, S, model="referee")
        a, t_a = _timed(stacked_rank, inst, S)
        print(f"\n== {name}: {len(inst.limbs)} limbs {[li.name for li in inst.limbs]}")
        print(f"   instance {t_build:.2f} s, {args.count} configurations {t_samp:.2f} s")
        print(f"   (b) referee rank       {b.rank:3d}  of {b.shape[1]:3d} columns  gap {b.gap:.2e}  per limb {list(b.per_limb)}  {t_b:.2f} s")
        print(f"   (a) all 5n+7 params    {a.rank:3d}  of {a.shape[1]:3d} columns  gap {a.gap:.2e}  per limb {list(a.per_limb)}"
              f"  sum ok {a.decomposes}  {t_a:.2f} s")
        # too few configurations (--count 3): the rank is the number of rows, no σ_r+1
        after = f"{a.singular_values[a.rank]:.3e}" if a.rank < len(a.singular_values) else "none (rank = rows)"
        print(f"       double: σ_r = {a.singular_values[a.rank - 1]:.3e}, σ_r+1 = {after}"
              f" (threshold {a.threshold:.0e}·σ_1)")
        if not args.no_mp:
            m, t_m = _timed(stacked_rank, inst, S, precision="mp", dps=args.dps)
            print(f"   (a) mpmath dps={args.dps}      {m.rank:3d}  gap {m.gap:.2e}  per limb {list(m.per_limb)}"
                  f"  per-limb gaps ≥ {min(m.per_limb_gap):.1e}  sum ok {m.decomposes}  {t_m:.2f} s")
            print(f"       mp: σ_r = {m.singular_values[m.rank - 1]:.3e}, σ_r+1 = {m.singular_values[m.rank]:.3e}"
                  f" (threshold {m.threshold:.0e}·σ_1)")
        print(f"   agree (a) == (b): {a.rank == b.rank and a.per_limb == b.per_limb}")
        A, labels, _, _ = stacked_matrix(inst, S)
        sel, t_sel = _timed(minimal_selection, A, labels, preference_order(labels, inst))
        seen = set()
        for i, li in enumerate(inst.limbs):
            if li.limb.key in seen:
                continue
            seen.add(li.limb.key)
            kept = [p.name for k, p in sel.kept if k == i]
            print(f"   minimal set, limb {li.limb.name} ({len(kept)}): {' '.join(kept)}")
        print(f"   minimal selection {sel.rank} columns kept, {len(sel.unobservable)} unobservable, {t_sel:.2f} s")


if __name__ == "__main__":
    main()
