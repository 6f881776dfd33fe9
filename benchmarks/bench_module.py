"""Generated identification modules: code generation time, op counts, throughput.

For each mechanism (instance seed 0):

* code generation: the rank measurement (:func:`~symcal.rank.true_rank.true_rank`), the
  derivation + CSE + printing (:func:`~symcal.emit.module.module_record`), the
  template rendering, and the end-to-end :func:`~symcal.emit.module.render_module`;
* op counts (``sympy.count_ops``) per limb kernel, with and without CSE;
* ``identification_matrix`` throughput (configurations per second) of the
  generated module, CSE on and off, for batches of 1e4, 1e5 and 1e6
  configurations (1e6 only when the estimated memory fits, and with CSE only);
* the baseline: ``sympy.lambdify`` of the unsimplified per-limb expressions,
  evaluated per configuration in a Python loop with the same elimination done
  per configuration in numpy (``~200`` configurations timed, extrapolated);
* kinematics of the generated module: batched ``forward_kinematics`` throughput
  on *distinct* readings (64 sampled configurations, each repeated with ±0.02
  noise on every reading, in random order), with the number of failed rows, and
  ``inverse_kinematics`` throughput on the poses it returned, with the round-trip
  error max |IK(FK(r)) − r| on the home branch; plus the library's
  :func:`~symcal.numeric.inverse.inverse_kinematics` and
  :func:`~symcal.numeric.forward.forward_kinematics` for comparison.

Batches are closed configurations from ``sample_configurations`` tiled to the
batch size (the throughput does not depend on the values).

Run:  PYTHONPATH=. python3 benchmarks/bench_module.py [--mechanisms 3-RPS 3-UPS&UP] [--loop 200]
      [--fk-batches 1000 10000] [--ik-batches 1000 10000 100000] [--kinematics-only]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import sys
import tempfile
import time
from pathlib import Path

# Single-threaded BLAS, as in bench_rank.py: steadier timings of small batched solves.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

from symcal.emit.environment import python_environment  # noqa: E402
from symcal.emit.module import TEMPLATE, limb_twists, module_record, render_module  # noqa: E402
from symcal.numeric.forward import forward_kinematics as library_fk  # noqa: E402
from symcal.numeric.inverse import inverse_kinematics as library_ik  # noqa: E402
from symcal.numeric.sampling import sample_configurations  # noqa: E402
from symcal.model.mechanisms import catalog_mechanism  # noqa: E402
from symcal.model.parameters import Parameter  # noqa: E402
from symcal.rank.true_rank import true_rank  # noqa: E402

MECHANISMS = ["3-RPS", "3-UPS&UP"]
BATCHES = [10_000, 100_000, 1_000_000]


def _timed(fn, *args, **kw):
    t = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t


def _load(source: str, directory: Path, stem: str):
    path = directory / f"{stem}.py"
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _available_bytes() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 2 << 30


def _estimate_bytes(module, record, batch: int) -> int:
    """Output + input + one block of kernel temporaries (CSE terms, twist arrays,
    QR factors), all float64."""
    n_par, n_joints = len(module.PARAMETERS), len(module.JOINTS)
    per_config = 8 * (6 * n_par + n_joints)
    block = min(batch, module._CHUNK)
    temporaries = max(len(k.terms) + 6 * (k.n_passive + k.n_errors) + 2 * 36 for k in record.kernels)
    return batch * per_config + 8 * block * (temporaries + 2 * 6 * n_par + 36)


def _throughput(module, joints: np.ndarray, batch: int, repeat: int) -> tuple:
    """(configurations per second, system CPU seconds) of the best of ``repeat`` runs."""
    q = np.tile(joints, (batch // joints.shape[0] + 1, 1))[:batch]
    best, system = np.inf, 0.0
    for _ in range(repeat):
        s0 = os.times().system
        t = time.perf_counter()
        module.identification_matrix(q)
        dt = time.perf_counter() - t
        if dt < best:
            best, system = dt, os.times().system - s0
    return batch / best, system


def _lambdify_baseline(instance, tr, joints: np.ndarray, count: int):
    """Seconds per configuration: lambdified unsimplified twists per configuration in
    a Python loop, then the same elimination as the generated module, per
    configuration in numpy.  Returns (seconds per config, seconds per config of the
    expression evaluation alone, G of the first configuration)."""
    funcs, passive_counts = [], []
    for i, lr in enumerate(tr.limbs):
        tw = limb_twists(instance, i, [Parameter.parse(n) for n in lr.minimal])
        funcs.append(sp.lambdify(tw.joints, [tw.passive, tw.errors], modules="numpy", cse=False))
        passive_counts.append(tw.passive.shape[1])
    bounds = np.cumsum([0] + [li.n for li in instance.limbs])
    cols = np.cumsum([0] + [len(lr.minimal) for lr in tr.limbs])
    configs = [joints[k % joints.shape[0]] for k in range(count)]

    def evaluate(q):
        return [f(*q[bounds[i]:bounds[i + 1]]) for i, f in enumerate(funcs)]

    first, t_eval = None, 0.0
    t = time.perf_counter()
    for q in configs:
        t0 = time.perf_counter()
        twists = evaluate(q)
        t_eval += time.perf_counter() - t0
        W = np.empty((6, 6))
        blocks, row = [], 0
        for (passive, errors), k in zip(twists, passive_counts):
            passive, errors = np.asarray(passive, dtype=float), np.asarray(errors, dtype=float)
            Wi = np.linalg.qr(passive, mode="complete")[0][:, k:] if k else np.eye(6)
            W[:, row:row + 6 - k] = Wi
            blocks.append(Wi.T @ errors)
            row += 6 - k
        lam = np.zeros((6, cols[-1]))
        row = 0
        for i, b in enumerate(blocks):
            lam[row:row + b.shape[0], cols[i]:cols[i + 1]] = b
            row += b.shape[0]
        G = np.linalg.solve(W.T, lam)
        if first is None:
            first = G
    return (time.perf_counter() - t) / count, t_eval / count, first


def _random_readings(module, instance, count: int, seed: int) -> np.ndarray:
    """Distinct readings near the workspace: the readings of 64 sampled closed
    configurations, each repeated with uniform noise of ±0.02 (rad or length) on
    every actuated reading (a few may fall outside the workspace: reported)."""
    samples = sample_configurations(instance, 64, seed=seed)
    joints = np.hstack(samples)
    base = joints[:, module._ACTUATED_COLUMNS] - module.HOME_ACTUATED + module.HOME_READING
    rng = np.random.default_rng(seed)
    picks = base[rng.integers(0, base.shape[0], size=count)]
    return picks + rng.uniform(-0.02, 0.02, size=picks.shape)


def _kinematics(module, instance, fk_batches, ik_batches, seed: int) -> None:
    """Throughput of the module's forward_kinematics and inverse_kinematics, and of the library's."""
    print("   kinematics of the generated module (cse):")
    poses = None
    for batch in fk_batches:
        readings = _random_readings(module, instance, batch, seed)
        t = time.perf_counter()
        poses, joints, ok = module.forward_kinematics(readings, return_ok=True)
        dt = time.perf_counter() - t
        print(f"     forward_kinematics  B = {batch:>9,d}: {batch / dt:12,.0f} /s  ({dt:7.3f} s; {int((~ok).sum())} rows "
              f"did not close)")
        if not ok.all():
            t = time.perf_counter()
            module.forward_kinematics(readings[ok])
            dt = time.perf_counter() - t
            print(f"       the {int(ok.sum()):,d} rows that close, alone: {ok.sum() / dt:12,.0f} /s  ({dt:7.3f} s)")
    good = poses[np.all(np.isfinite(poses.reshape(poses.shape[0], -1)), axis=1)]
    first_readings = _random_readings(module, instance, poses.shape[0], seed)[np.all(np.isfinite(
        poses.reshape(poses.shape[0], -1)), axis=1)]
    for batch in ik_batches:
        X = np.tile(good, (batch // good.shape[0] + 1, 1, 1))[:batch]
        t = time.perf_counter()
        readings, _, ok = module.inverse_kinematics(X, return_ok=True)
        dt = time.perf_counter() - t
        print(f"     inverse_kinematics  B = {batch:>9,d}: {batch / dt:12,.0f} /s  ({dt:7.3f} s; {int((~ok).sum())} poses "
              f"not reached)")
    readings, _, ok = module.inverse_kinematics(good, return_ok=True)
    err = np.max(np.abs(readings[ok] - first_readings[ok]), initial=0.0)
    print(f"     round trip on {good.shape[0]:,d} poses: max |IK(FK(r)) - r| = {err:.1e} on the home branch "
          f"({int((~ok).sum())} not reached, {int(np.sum(np.max(np.abs(readings[ok] - first_readings[ok]), axis=1) > 1e-9))} "
          f"on another branch)")
    n = min(1000, good.shape[0])
    t = time.perf_counter()
    library_ik(instance, good[:n])
    dt = time.perf_counter() - t
    print(f"     [library] inverse_kinematics B = {n:,d}: {n / dt:10,.0f} /s")
    n = min(100, good.shape[0])
    t = time.perf_counter()
    library_fk(instance, first_readings[:n])
    dt = time.perf_counter() - t
    print(f"     [library] forward_kinematics B = {n:,d}: {n / dt:10,.0f} /s (parallel_fk per configuration)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mechanisms", nargs="*", default=MECHANISMS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--loop", type=int, default=200, help="configurations timed in the lambdify loop")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs per batch (B <= 1e5, CSE)")
    ap.add_argument("--fk-batches", type=int, nargs="*", default=[1_000, 10_000])
    ap.add_argument("--ik-batches", type=int, nargs="*", default=[1_000, 10_000, 100_000])
    ap.add_argument("--kinematics-only", action="store_true", help="skip the identification-matrix figures")
    args = ap.parse_args(argv)

    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, sympy {sp.__version__}, "
          f"BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS')}, seed {args.seed}")
    env = python_environment()
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.mechanisms:
            mech = catalog_mechanism(name)
            tr, t_rank = _timed(true_rank, mech, seed=args.seed)
            inst = tr.instance
            print(f"\n== {name}: {len(inst.limbs)} limbs, {tr.rank} truly minimal parameters")
            print(f"   code generation: true_rank {t_rank:.2f} s")
            modules, records = {}, {}
            for cse in (True, False):
                record, t_rec = _timed(module_record, mech, seed=args.seed, cse=cse, rank=tr)
                text, t_tpl = _timed(lambda r=record: env.get_template(TEMPLATE).render(module=r))
                tag = "cse" if cse else "plain"
                print(f"   [{tag:5s}] derivation + {'CSE + ' if cse else ''}printing {t_rec:.2f} s, "
                      f"template {t_tpl * 1e3:.1f} ms, {len(text.encode()) / 1024:.0f} KiB, {text.count(chr(10))} lines")
                modules[cse] = _load(text, Path(tmp), re.sub(r"\W", "_", f"{name}_{tag}"))
                records[cse] = record
            _, t_full = _timed(render_module, mech, seed=args.seed, cse=True, source=f"catalog:{name}")
            print(f"   render_module end to end (cse): {t_full:.2f} s")
            print("   op counts (sympy.count_ops) per kernel: unsimplified -> after CSE (terms)")
            for k in records[True].kernels:
                print(f"     L{k.limb}: {k.n_passive} passive + {k.n_errors} error twists  "
                      f"{k.ops_unsimplified:6d} -> {k.ops:5d}  ({len(k.terms)} terms, x{k.ops_unsimplified / k.ops:.1f})")
            rec = records[True]
            print(f"     total {rec.ops_unsimplified} -> {rec.ops}")

            if args.fk_batches:
                _kinematics(modules[True], inst, args.fk_batches, args.ik_batches, args.seed + 2)
            if args.kinematics_only:
                continue
            samples = sample_configurations(inst, 64, seed=args.seed + 1)
            joints = np.hstack(samples)
            available = _available_bytes()
            print(f"   identification_matrix throughput (configurations/s), {joints.shape[0]} distinct closed "
                  f"configurations tiled; memory available {available / 2**30:.1f} GiB")
            for cse in (True, False):
                mod = modules[cse]
                for batch in BATCHES:
                    need = _estimate_bytes(mod, records[cse], batch)
                    tag = "cse" if cse else "plain"
                    if need > available // 2:
                        print(f"     [{tag:5s}] B = {batch:>9,d}: skipped (needs ~{need / 2**30:.2f} GiB)")
                        continue
                    if not cse and batch > 100_000:
                        print(f"     [{tag:5s}] B = {batch:>9,d}: skipped (plain kernels: time)")
                        continue
                    rate, system = _throughput(mod, joints, batch, args.repeat if batch <= 100_000 and cse else 1)
                    print(f"     [{tag:5s}] B = {batch:>9,d}: {rate:12,.0f} /s  ({batch / rate:7.3f} s, of which "
                          f"{system:.2f} s system time; est. memory {need / 2**20:,.0f} MiB)")
            per, per_eval, G0 = _lambdify_baseline(inst, tr, joints, args.loop)
            agree = np.max(np.abs(G0 - modules[True].identification_matrix(joints[:1])[0]))
            print(f"     [lambdify loop] {args.loop} configurations: {1 / per:12,.0f} /s "
                  f"({per * 1e3:.3f} ms per configuration, of which {per_eval * 1e3:.3f} ms expression evaluation; "
                  f"max |G - module G| = {agree:.1e})")
            for batch in BATCHES:
                print(f"       extrapolated B = {batch:>9,d}: {batch * per:10.1f} s")
            fast, _ = _throughput(modules[True], joints, 100_000, args.repeat)
            print(f"     speed-up of the generated module (cse, B = 1e5) over the lambdify loop: x{fast * per:,.0f}")


if __name__ == "__main__":
    main()
