"""Every row of the performance table of issue 14, measured in one run.

Rows (medians of ``--repeat`` runs; CPU time is the process's, or the child's
for CLI rows, user + system):

* the bandwidth limit: a numpy copy of a large array (``--copy-mib``, default
  512 MiB), in bytes written per second; the limit of ``identification_matrix``
  is that rate divided by the bytes of G per configuration (``6 * P * 8``);
* emitted ``identification_matrix`` of 3-RPS and 6-UPS (seed 0) at B = 1e5:
  configurations per second and the percentage of the bandwidth limit; with an
  ``out=`` argument too when the generated module has one;
* emitted ``forward_kinematics`` of 3-RPS at several B (distinct readings around
  the workspace, as in bench_module.py), with the rows that did not close and
  the largest difference of the module's inverse kinematics of the poses from
  the readings (the answer checked by an independent path);
* ``symcal analyze 6-UPS`` as a cold CLI (a fresh interpreter);
* ``symcal analyze examples/hexapod_rus.toml`` (the 6-RUS spec);
* ``symcal calibrate 3-RPS --simulate`` and ``symcal calibrate 6-UPS --simulate``.

The machine has shared cores: read the medians, and compare runs made side by
side.  Single-threaded BLAS (set before numpy is imported), as in bench_rank.py.

Run:  PYTHONPATH=. python3 benchmarks/bench_performance.py [--repeat 3] [--cli-repeat 3]
      [--fk-batches 1000 10000] [--only im fk cli] [--blas-default]

``--blas-default``: the CLI rows run without the BLAS thread variables that this
benchmark sets for itself (the user's own values, if any, are kept): what a user
with the default, threaded OpenBLAS of the numpy wheel gets.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The BLAS variables this benchmark sets (to 1, where the user did not), and the user's own values
#: (None: not set), restored for the CLI rows' children by ``--blas-default``.
BLAS_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
USER_BLAS = {_var: os.environ.get(_var) for _var in BLAS_VARIABLES}
for _var in BLAS_VARIABLES:
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from symcal.emit.module import render_module  # noqa: E402
from symcal.mechanisms import catalog_mechanism  # noqa: E402
from symcal.rank import true_rank  # noqa: E402
from symcal.sampling import sample_configurations  # noqa: E402

import symcal  # noqa: E402

#: The tree whose code is measured (the symcal imported: PYTHONPATH chooses it), for the CLI rows too.
ROOT = Path(symcal.__file__).resolve().parent.parent
CLI_ROWS = [
    ("symcal analyze 6-UPS (cold CLI)", ["analyze", "6-UPS"]),
    ("6-RUS spec: analyze examples/hexapod_rus.toml", ["analyze", str(ROOT / "examples" / "hexapod_rus.toml")]),
    ("symcal calibrate 3-RPS --simulate", ["calibrate", "3-RPS", "--simulate"]),
    ("symcal calibrate 6-UPS --simulate", ["calibrate", "6-UPS", "--simulate"]),
]


def _median_timing(fn, repeat: int) -> tuple:
    """(median wall s, median CPU s) of ``repeat`` calls of ``fn``."""
    walls, cpus = [], []
    for _ in range(repeat):
        c, t = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus)


def copy_bandwidth(mib: int, repeat: int) -> float:
    """Bytes written per second by ``np.copyto`` of a ``mib`` MiB float64 array
    into a preallocated (already touched) one; the median of ``repeat`` copies."""
    n = mib * 2**20 // 8
    src = np.ones(n)
    dst = np.empty_like(src)
    dst[:] = 0.0
    wall, _ = _median_timing(lambda: np.copyto(dst, src), repeat)
    return n * 8 / wall


def _load(source: str, directory: Path, stem: str):
    path = directory / f"{stem}.py"
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _module(name: str, directory: Path):
    mech = catalog_mechanism(name)
    tr = true_rank(mech, seed=0)
    text = render_module(mech, seed=0, rank=tr, source=f"catalog:{name}")
    return _load(text, directory, "bench_" + name.replace("-", "_").replace("&", "_")), tr.instance


def identification_rows(bandwidth: float, directory: Path, batch: int, repeat: int) -> None:
    for name in ("3-RPS", "6-UPS"):
        module, inst = _module(name, directory)
        joints = np.hstack(sample_configurations(inst, 64, seed=1))
        q = np.ascontiguousarray(np.tile(joints, (batch // joints.shape[0] + 1, 1))[:batch])
        n_par = len(module.PARAMETERS)
        limit = bandwidth / (6 * n_par * 8)
        module.identification_matrix(q[:1024])  # warm up
        wall, cpu = _median_timing(lambda: module.identification_matrix(q), repeat)
        print(f"  emitted identification_matrix {name:6s} B = {batch:.0e}: {batch / wall:12,.0f} /s "
              f"({100 * batch / wall / limit:5.1f}% of the limit {limit:,.0f}/s; wall {wall:.3f} s, CPU {cpu:.3f} s: "
              f"{batch / cpu:,.0f} per CPU second)")
        if "out" in inspect.signature(module.identification_matrix).parameters:
            out = np.empty((batch, 6, n_par))
            out[:] = 0.0
            wall, cpu = _median_timing(lambda: module.identification_matrix(q, out=out), repeat)
            print(f"  emitted identification_matrix {name:6s} B = {batch:.0e}, out=: {batch / wall:12,.0f} /s "
                  f"({100 * batch / wall / limit:5.1f}% of the limit; wall {wall:.3f} s, CPU {cpu:.3f} s: "
                  f"{batch / cpu:,.0f} per CPU second)")


def _readings(module, instance, count: int, seed: int) -> np.ndarray:
    """Distinct readings near the workspace (as bench_module.py): the readings of 64
    sampled closed configurations, each repeated with ±0.02 uniform noise."""
    joints = np.hstack(sample_configurations(instance, 64, seed=seed))
    base = joints[:, module._ACTUATED_COLUMNS] - module.HOME_ACTUATED + module.HOME_READING
    rng = np.random.default_rng(seed)
    picks = base[rng.integers(0, base.shape[0], size=count)]
    return picks + rng.uniform(-0.02, 0.02, size=picks.shape)


def fk_rows(directory: Path, batches, repeat: int) -> None:
    module, inst = _module("3-RPS", directory)
    for batch in batches:
        readings = _readings(module, inst, batch, seed=3)
        failed, result = [], []

        def run():
            poses, joints, ok = module.forward_kinematics(readings, return_ok=True)
            failed.append(int((~ok).sum()))
            result[:] = [poses, joints, ok]

        wall, cpu = _median_timing(run, repeat if batch <= 10_000 else 1)
        # the answer checked by the inverse kinematics (branch of the FK joints): readings back
        poses, joints, ok = result
        back, _, reached = module.inverse_kinematics(poses[ok], reference=joints[ok], return_ok=True)
        gap = float(np.max(np.abs(back - readings[ok]), initial=0.0)) if reached.all() else float("nan")
        print(f"  emitted forward_kinematics 3-RPS B = {batch:>7,d}: {batch / wall:10,.0f} /s "
              f"(wall {wall:.3f} s, CPU {cpu:.3f} s: {batch / cpu:,.0f} per CPU second; {failed[-1]} rows did not close; "
              f"max |IK(FK(r)) - r| {gap:.1e})")


def cli_rows(repeat: int, blas_default: bool = False) -> None:
    """The CLI rows: child CPU time (user + system) of ``python -m symcal ... --quiet``.
    ``blas_default``: the children get the user's own BLAS variables (those this
    benchmark set to 1 removed), as a user's shell runs ``symcal``."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if blas_default:
        for var, value in USER_BLAS.items():
            if value is None:
                env.pop(var, None)
            else:
                env[var] = value
    shown = {v: env.get(v) for v in BLAS_VARIABLES if env.get(v) is not None}
    print(f"  CLI rows' BLAS variables: {shown or 'none set (the default of the BLAS and of symcal)'}")
    for label, args in CLI_ROWS:
        walls, cpus = [], []
        with tempfile.TemporaryDirectory() as tmp:
            for _ in range(repeat):
                before = os.times()
                t = time.perf_counter()
                proc = subprocess.run([sys.executable, "-m", "symcal", *args, "--quiet"], cwd=tmp, env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                walls.append(time.perf_counter() - t)
                after = os.times()
                cpus.append(after.children_user - before.children_user + after.children_system - before.children_system)
                if proc.returncode != 0:
                    print(f"  {label}: exit code {proc.returncode}: {proc.stderr.strip()[-300:]}")
                    break
        print(f"  {label:48s}: wall {statistics.median(walls):6.2f} s, CPU {statistics.median(cpus):6.2f} s "
              f"(median of {len(walls)}: " + ", ".join(f"{w:.2f}" for w in walls) + ")")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per in-process row (median)")
    ap.add_argument("--cli-repeat", type=int, default=3, help="runs per CLI row (median)")
    ap.add_argument("--batch", type=int, default=100_000, help="B of the identification_matrix rows")
    ap.add_argument("--fk-batches", type=int, nargs="*", default=[1_000, 10_000, 100_000])
    ap.add_argument("--copy-mib", type=int, default=512)
    ap.add_argument("--only", nargs="*", choices=["im", "fk", "cli"], default=["im", "fk", "cli"])
    ap.add_argument("--blas-default", action="store_true",
                    help="run the CLI rows without the BLAS thread variables this benchmark sets (a user's default)")
    args = ap.parse_args(argv)
    print(f"code under test: {ROOT}")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, BLAS threads "
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}, load average {os.getloadavg()[0]:.2f}, "
          f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}")
    bandwidth = copy_bandwidth(args.copy_mib, args.repeat)
    print(f"  bandwidth limit: numpy copy of {args.copy_mib} MiB: {bandwidth / 1e9:.2f} GB/s written")
    with tempfile.TemporaryDirectory() as tmp:
        if "im" in args.only:
            identification_rows(bandwidth, Path(tmp), args.batch, args.repeat)
        if "fk" in args.only:
            fk_rows(Path(tmp), args.fk_batches, max(1, min(args.repeat, 3)))
    if "cli" in args.only:
        cli_rows(args.cli_repeat, args.blas_default)


if __name__ == "__main__":
    main()
