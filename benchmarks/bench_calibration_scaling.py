"""Calibration cost against the number of poses: wall time and peak memory of ``calibrate_measurements``.

For each mechanism and N, clean data are simulated first (not timed): the true machine of
``simulate_measurements`` (seed 0: complete MDH+β errors, tracker frame, probe), N configurations
sampled over the workspace (``sample_configurations``, random, not greedy: the greedy D-optimal selection
of ``simulate`` is itself quadratic), closed under the true machine, 10 µm / 2 µrad Gaussian noise.
Then ``calibrate_measurements`` runs from the data with its defaults (20 % held out).  Every (mechanism, N)
runs in its own process, so that the peak resident memory (``resource.getrusage`` maxrss) is that run's;
"(data)" is the peak before the calibration (imports and the simulation of the data).  Printed per run: seconds, peak MB, position error against the true machine at 100 fresh
configurations, reduced χ², flagged outliers, evaluations per stage, warnings.

The goal (symcal issue 23, C): cost linear in the poses, 10,000 poses of 6-UPS in at most 60 s and 1 GB.

Run:  PYTHONPATH=. python3 benchmarks/bench_calibration_scaling.py [--mechanisms 3-RPS 6-UPS]
      [--poses 100 1000 3000 10000] [--timeout 1800]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def clean_data(name: str, n: int, seed: int = 0):
    """(mechanism, instance, truth, Measurements): ``n`` clean simulated poses of the true machine."""
    import numpy as np

    from symcal import calibration as C
    from symcal.geometry import build_instance, rotation_from_vector
    from symcal.mechanisms import catalog_mechanism
    from symcal.measurements import Measurements, quaternions_from_rotations
    from symcal.sampling import sample_configurations

    mech = catalog_mechanism(name)
    inst = build_instance(mech, seed=seed)
    _, truth = C.simulate_measurements(mech, 10, seed=seed, instance=inst, pose_selection="random")
    ts = C.truth_state(truth, inst)
    S = sample_configurations(inst, n + n // 10 + 10, seed=seed + 3)
    pool = [[s[k] for s in S] for k in range(S[0].shape[0])]
    closed = C.close_many_with_errors(inst, [inst.measured_values(q) for q in pool], pool, ts.names())
    qs, T = [], []
    for q, c in zip(pool, closed):
        if c is not None and len(qs) < n:
            qs.append(q)
            T.append(C._predicted(c, ts))
    T = np.array(T)
    rng = np.random.default_rng([seed, 5])
    P = T[:, :3, 3] + rng.normal(scale=1e-5, size=(n, 3))
    R = np.array([rotation_from_vector(rng.normal(scale=2e-6, size=3)) @ t[:3, :3] for t in T])
    data = Measurements(np.array([inst.readings(q) for q in qs]), P, quaternions_from_rotations(R), "<bench>",
                        tuple(range(1, n + 1)))
    return mech, inst, truth, data


def error_vs_truth(inst, truth, cal, n: int = 100) -> float:
    """Position rms (m) of the calibrated model against the true machine at ``n`` fresh configurations."""
    import numpy as np

    from symcal import calibration as C
    from symcal.sampling import sample_configurations

    S = sample_configurations(inst, n, seed=99)
    qs = [[s[k] for s in S] for k in range(n)]
    measured = np.array([inst.measured_values(q) for q in qs])
    Tt, ct = C.measured_poses(inst, measured, C.truth_state(truth, inst), starts=qs)
    Tc, cc = C.measured_poses(inst, measured, cal.state(), starts=qs)
    ok = [k for k in range(n) if ct[k] is not None and cc[k] is not None]
    return float(np.sqrt(np.mean(np.sum((Tc[ok, :3, 3] - Tt[ok, :3, 3]) ** 2, axis=1))))


def one(name: str, n: int) -> dict:
    import resource

    from symcal import calibration as C

    mech, inst, truth, data = clean_data(name, n)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    cal = C.calibrate_measurements(mech, data, instance=inst)
    seconds = time.perf_counter() - t0
    m = cal.metrics
    return {"mechanism": name, "poses": n, "seconds": seconds,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "peak_mb_before": before,
            "error_vs_truth_um": error_vs_truth(inst, truth, cal) * 1e6, "chi2_reduced": m["chi2_reduced"],
            "outliers": len(m["outliers"]), "warnings": m["warnings"],
            "evaluations": {c["step"]: c["evaluations"] for c in cal.convergence}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mechanisms", nargs="+", default=["3-RPS", "6-UPS"])
    ap.add_argument("--poses", nargs="+", type=int, default=[100, 1000, 3000, 10000])
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per run (data simulation included)")
    ap.add_argument("--one", nargs=2, metavar=("MECHANISM", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args.one[0], int(args.one[1]))))
        return
    print(f"{'mechanism':10s} {'poses':>6s} {'seconds':>8s} {'peak MB':>8s} {'(data)':>7s} {'vs truth':>9s} {'chi2':>6s} "
          f"{'outl.':>5s}  evaluations / warnings")
    for name in args.mechanisms:
        for n in args.poses:
            try:
                p = subprocess.run([sys.executable, __file__, "--one", name, str(n)], capture_output=True, text=True,
                                   timeout=args.timeout)
            except subprocess.TimeoutExpired:
                print(f"{name:10s} {n:6d}  stopped after {args.timeout:.0f} s", flush=True)
                continue
            if p.returncode != 0:
                print(f"{name:10s} {n:6d}  failed: {p.stderr.strip().splitlines()[-1:]}", flush=True)
                continue
            r = json.loads(p.stdout.strip().splitlines()[-1])
            print(f"{name:10s} {n:6d} {r['seconds']:8.1f} {r['peak_mb']:8.0f} {r['peak_mb_before']:7.0f} {r['error_vs_truth_um']:7.2f}um "
                  f"{r['chi2_reduced']:6.3f} {r['outliers']:5d}  {r['evaluations']} {r['warnings'] or ''}", flush=True)


if __name__ == "__main__":
    main()
