"""Calibration of 6-UPS from 100 measured poses: wall and CPU time (target <= 10 s on one core).

The data are simulated first (not timed): a true machine with complete MDH+β
errors, a tracker frame metres away, a probe a few cm off; 100 greedy D-optimal
poses, 10 µm / 2 µrad noise.  Then ``calibrate_measurements`` runs from the
data (nominal closures, registration, combined minimal set, coarse and fine
least squares, validation on 20 held-out poses); every stage is timed.

Run:  PYTHONPATH=. python3 benchmarks/bench_calibration.py [--mechanism 6-UPS] [--poses 100] [--seed 0] [--position-only]
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from symcal import calibration as C  # noqa: E402
from symcal.numeric.build import build_instance  # noqa: E402
from symcal.model.mechanisms import catalog_mechanism  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mechanism", default="6-UPS")
    ap.add_argument("--poses", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--position-only", action="store_true")
    args = ap.parse_args()
    mech = catalog_mechanism(args.mechanism)
    inst = build_instance(mech, seed=args.seed)
    t = time.perf_counter()
    data, truth = C.simulate_measurements(mech, args.poses, seed=args.seed, instance=inst,
                                          position_only=args.position_only)
    print(f"simulation of {args.poses} poses ({args.mechanism}): {time.perf_counter() - t:.2f} s (not part of the target)")
    stages = []
    t0, c0 = time.perf_counter(), time.process_time()
    cal = C.calibrate_measurements(mech, data, instance=inst,
                                   progress=lambda msg: stages.append((time.perf_counter() - t0, msg)))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    stages.append((wall, "done"))
    print("stages (wall clock since start):")
    for (ts, msg), (tn, _) in zip(stages, stages[1:]):
        print(f"  {ts:7.2f} s  +{tn - ts:6.2f} s  {msg}")
    m = cal.metrics
    print(f"calibration: wall {wall:.2f} s, CPU {cpu:.2f} s (target <= 10 s on one core)")
    print(f"  {m['parameters']} parameters from {m['candidates']} candidates, {m['fit_poses']} fitted / "
          f"{m['held_out_poses']} held-out poses, evaluations "
          + ", ".join(f"{c['step']} {c['evaluations']}" for c in cal.convergence))
    print(f"  held-out position rms {m['position_rms_before'] * 1e6:.1f} -> {m['position_rms_after'] * 1e6:.2f} µm"
          + ("" if cal.position_only else
             f", orientation {m['orientation_rms_before'] * 1e6:.1f} -> {m['orientation_rms_after'] * 1e6:.2f} µrad")
          + f"; chi2 {m['chi2_reduced']:.3g}, condition number {m['condition_number']:.3g}")


if __name__ == "__main__":
    main()
