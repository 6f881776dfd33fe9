"""Calibration cost against the number of poses: wall time and peak memory of ``calibrate_measurements``.

For each mechanism and N, clean data are simulated first (not timed): the true machine of
``simulate_measurements`` (seed 0: complete MDH+β errors, tracker frame, probe), N configurations
sampled over the workspace (``sample_configurations``, at random: not ``simulate``'s greedy D-optimal
selection, which is not what is measured here), closed under the true machine, 10 µm / 2 µrad Gaussian
noise, written to a CSV.  Then, in another process, the CSV is read and ``calibrate_measurements`` runs with
its defaults (20 % held out), so that the peak resident memory (``resource.getrusage`` maxrss) is that of
the calibration (the sampling of the data takes far more); "(read)" is the peak before it (imports and the
CSV).  Printed per run: seconds of the calibration, peak MB, position error against the true machine at
100 fresh configurations, reduced χ², flagged outliers, evaluations per stage, warnings.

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
    from symcal.calibration.model import _predicted
    from symcal.numeric.build import build_instance
    from symcal.runtime.so3 import rotation_from_vector
    from symcal.model.mechanisms import catalog_mechanism
    from symcal.calibration.measurements import Measurements, quaternions_from_rotations
    from symcal.numeric.sampling import sample_configurations

    mech = catalog_mechanism(name)
    inst = build_instance(mech, seed=seed)
    _, truth = C.simulate_measurements(mech, 10, seed=seed, instance=inst, pose_selection="random")
    ts = C.truth_state(truth, inst)
    qs, T = [], []
    for chunk in range(0, n, 1000):  # 1,000 at a time: the sampling's memory grows with the count
        m = min(1000, n - chunk)
        S = sample_configurations(inst, m + m // 10 + 10, seed=seed + 3 + chunk // 1000)
        pool = [[s[k] for s in S] for k in range(S[0].shape[0])]
        closed = C.close_many_with_errors(inst, [inst.measured_values(q) for q in pool], pool, ts.names())
        for q, c in zip(pool, closed):
            if c is not None and len(qs) < chunk + m:
                qs.append(q)
                T.append(_predicted(c, ts))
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
    from symcal.numeric.sampling import sample_configurations

    S = sample_configurations(inst, n, seed=99)
    qs = [[s[k] for s in S] for k in range(n)]
    measured = np.array([inst.measured_values(q) for q in qs])
    Tt, ct = C.measured_poses(inst, measured, C.truth_state(truth, inst), starts=qs)
    Tc, cc = C.measured_poses(inst, measured, cal.state(), starts=qs)
    ok = [k for k in range(n) if ct[k] is not None and cc[k] is not None]
    return float(np.sqrt(np.mean(np.sum((Tc[ok, :3, 3] - Tt[ok, :3, 3]) ** 2, axis=1))))


def make(name: str, n: int, folder: str) -> None:
    """Simulate the data of one run into ``folder`` (data.csv, truth.json): in its own process, so that
    the peak memory of the sampling is not the calibration's."""
    from symcal.calibration.measurements import format_measurements

    _, _, truth, data = clean_data(name, n)
    with open(os.path.join(folder, "data.csv"), "w", encoding="utf-8") as f:
        f.write(format_measurements(data))
    with open(os.path.join(folder, "truth.json"), "w", encoding="utf-8") as f:
        json.dump(truth, f)


def one(name: str, n: int, folder: str) -> dict:
    """Read the data of ``folder`` and calibrate: time, peak memory of this process, error against the truth."""
    import resource

    from symcal import calibration as C
    from symcal.numeric.build import build_instance
    from symcal.model.mechanisms import catalog_mechanism
    from symcal.calibration.measurements import read_measurements

    mech = catalog_mechanism(name)
    inst = build_instance(mech, seed=0)
    data = read_measurements(os.path.join(folder, "data.csv"), inst.n_measured)
    with open(os.path.join(folder, "truth.json"), encoding="utf-8") as f:
        truth = json.load(f)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    cal = C.calibrate_measurements(mech, data, instance=inst)
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    m = cal.metrics
    return {"mechanism": name, "poses": n, "seconds": seconds, "peak_mb": peak, "peak_mb_before": before,
            "error_vs_truth_um": error_vs_truth(inst, truth, cal) * 1e6, "chi2_reduced": m["chi2_reduced"],
            "outliers": len(m["outliers"]), "warnings": m["warnings"],
            "evaluations": {c["step"]: c["evaluations"] for c in cal.convergence}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mechanisms", nargs="+", default=["3-RPS", "6-UPS"])
    ap.add_argument("--poses", nargs="+", type=int, default=[100, 1000, 3000, 10000])
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per run (data simulation included)")
    ap.add_argument("--one", nargs=3, metavar=("MECHANISM", "N", "DIR"), help=argparse.SUPPRESS)
    ap.add_argument("--make", nargs=3, metavar=("MECHANISM", "N", "DIR"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.make:
        make(args.make[0], int(args.make[1]), args.make[2])
        return
    if args.one:
        print(json.dumps(one(args.one[0], int(args.one[1]), args.one[2])))
        return
    import tempfile

    print(f"{'mechanism':10s} {'poses':>6s} {'seconds':>8s} {'peak MB':>8s} {'(read)':>7s} {'vs truth':>9s} "
          f"{'chi2':>6s} {'outl.':>5s}  evaluations / warnings")
    for name in args.mechanisms:
        for n in args.poses:
            with tempfile.TemporaryDirectory() as folder:
                try:
                    for mode in ("--make", "--one"):
                        p = subprocess.run([sys.executable, __file__, mode, name, str(n), folder], capture_output=True,
                                           check=False, text=True, timeout=args.timeout)
                        if p.returncode != 0:
                            break
                except subprocess.TimeoutExpired:
                    print(f"{name:10s} {n:6d}  {mode[2:]} stopped after {args.timeout:.0f} s", flush=True)
                    continue
            if p.returncode != 0:
                print(f"{name:10s} {n:6d}  {mode[2:]} failed: {p.stderr.strip().splitlines()[-1:]}", flush=True)
                continue
            r = json.loads(p.stdout.strip().splitlines()[-1])
            print(f"{name:10s} {n:6d} {r['seconds']:8.1f} {r['peak_mb']:8.0f} {r['peak_mb_before']:7.0f} "
                  f"{r['error_vs_truth_um']:7.2f}um {r['chi2_reduced']:6.3f} {r['outliers']:5d}  {r['evaluations']} "
                  f"{r['warnings'] or ''}", flush=True)


if __name__ == "__main__":
    main()
