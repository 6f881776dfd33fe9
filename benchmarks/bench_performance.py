"""Every row of the performance table of issue 14, measured in one run.

Rows (medians of ``--repeat`` runs; CPU time is the process's, or the child's
for CLI rows, user + system):

* the bandwidth limit: a numpy copy of a large array (``--copy-mib``, default
  512 MiB), in bytes written per second; the limit of ``identification_matrix``
  is that rate divided by the bytes of G per configuration (``6 * P * 8``);
* emitted ``identification_matrix`` of 3-RPS and 6-UPS (seed 0) at B = 1e5:
  configurations per second and the percentage of the bandwidth limit; with an
  ``out=`` argument too when the generated module has one;
* the numba backend (``emit --backend numba``, when numba is installed): emitted
  ``identification_matrix`` of 3-RPS and 6-UPS at B = 1e5 with ``out=``, numba and
  numpy alternating in the same run: rate per CPU second, percentage of the bandwidth
  limit, speed-up over numpy, the compile time of the first call (separately) and
  ``max |G_numba - G_numpy| / max |G|``; and the numba ``forward_kinematics`` of
  3-RPS at the ``--fk-batches`` (and at B = 1e4 with errors of 1e-4) against the
  numpy module's on the same readings, alternating: rate per CPU second, speed-up,
  rows not closed, the largest differences and the full closure residual of the
  numba answers (computed by the numpy code);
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
      [--fk-batches 1000 10000] [--only im numba numba-fk fk cli] [--blas-default]

``--only numba-fk``: the numba ``forward_kinematics`` rows without the numba
``identification_matrix`` rows (``--only numba`` runs both).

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
from symcal.model.mechanisms import catalog_mechanism  # noqa: E402
from symcal.rank.true_rank import true_rank  # noqa: E402
from symcal.numeric.sampling import sample_configurations  # noqa: E402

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


def _pair(name: str, directory: Path, tag: str = ""):
    """The numpy and the numba module of catalog mechanism ``name`` (seed 0), and its instance."""
    mech = catalog_mechanism(name)
    tr = true_rank(mech, seed=0)
    stem = "bench_" + tag + name.replace("-", "_").replace("&", "_")
    return (_load(render_module(mech, seed=0, rank=tr), directory, stem + "_numpy"),
            _load(render_module(mech, seed=0, rank=tr, backend="numba"), directory, stem + "_numba"), tr.instance)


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


def numba_rows(bandwidth: float, directory: Path, batch: int, repeat: int) -> None:
    """The numba backend against the numpy module of the same mechanism, both with out=,
    alternating run by run (the same load); CPU seconds of this process."""
    try:
        import numba
    except ImportError:
        print("  numba backend: numba is not installed (pip install 'symcal[numba]'): skipped")
        return
    for name in ("3-RPS", "6-UPS"):
        numpy_module, numba_module, instance = _pair(name, directory)
        joints = np.hstack(sample_configurations(instance, 64, seed=1))
        q = np.ascontiguousarray(np.tile(joints, (batch // joints.shape[0] + 1, 1))[:batch])
        n_par = len(numpy_module.PARAMETERS)
        limit = bandwidth / (6 * n_par * 8)
        c = time.process_time()
        numba_module.identification_matrix(q[:2])
        compile_cpu = time.process_time() - c
        numpy_module.identification_matrix(q[:1024])  # warm up
        out = {key: np.zeros((batch, 6, n_par)) for key in ("numpy", "numba")}
        cpus = {"numpy": [], "numba": []}
        for _ in range(repeat):
            for key, module in (("numpy", numpy_module), ("numba", numba_module)):
                c = time.process_time()
                module.identification_matrix(q, out=out[key])
                cpus[key].append(time.process_time() - c)
        diff = float(np.max(np.abs(out["numba"] - out["numpy"])) / np.max(np.abs(out["numpy"])))
        rate = {key: batch / statistics.median(values) for key, values in cpus.items()}
        print(f"  numba identification_matrix {name:6s} B = {batch:.0e}, out=: {rate['numba']:12,.0f} per CPU second "
              f"({100 * rate['numba'] / limit:5.1f}% of the limit {limit:,.0f}/s); numpy in the same run "
              f"{rate['numpy']:,.0f} ({100 * rate['numpy'] / limit:.1f}%): speed-up {rate['numba'] / rate['numpy']:.2f}x; "
              f"compile {compile_cpu:.1f} s CPU (numba {numba.__version__}); max |G_numba - G_numpy| / max |G| "
              f"{diff:.1e}; load average {os.getloadavg()[0]:.2f}")


def numba_fk_rows(directory: Path, batches, repeat: int) -> None:
    """The numba backend's forward_kinematics of 3-RPS against the numpy module's, on
    the same readings, alternating run by run (CPU seconds of this process), without
    errors and with seeded errors of 1e-4 (then most rows are finished by Newton on the
    full closure); the rows not closed, max |difference| of the poses (and joints),
    and IK(FK(r)) against r of the numba answers."""
    try:
        import numba
    except ImportError:
        print("  numba forward_kinematics: numba is not installed (pip install 'symcal[numba]'): skipped")
        return
    numpy_module, numba_module, instance = _pair("3-RPS", directory, tag="fk_")
    errors = np.random.default_rng(0).normal(0.0, 1e-4, len(numpy_module.PARAMETERS))
    c = time.process_time()
    for e in (None, errors):
        numba_module.forward_kinematics(_readings(numpy_module, instance, 8, seed=3), e)
    print(f"  numba forward_kinematics: compile {time.process_time() - c:.1f} s CPU (numba {numba.__version__})")
    for batch, e in [(b, None) for b in batches] + [(min(batches[-1], 10_000), errors)]:
        readings = _readings(numpy_module, instance, batch, seed=3)
        cpus, results = {"numpy": [], "numba": []}, {}
        for _ in range(repeat if batch <= 10_000 else 1):
            for key, module in (("numpy", numpy_module), ("numba", numba_module)):
                c = time.process_time()
                results[key] = module.forward_kinematics(readings, e, return_ok=True)
                cpus[key].append(time.process_time() - c)
        (p0, j0, ok0), (p1, j1, ok1) = results["numpy"], results["numba"]
        both = ok0 & ok1
        pose_diff = float(np.max(np.abs(p1[both] - p0[both]), initial=0.0))
        joint_diff = float(np.max(np.abs(np.remainder(j1[both] - j0[both] + np.pi, 2 * np.pi) - np.pi), initial=0.0))
        # independent path: the full MDH+beta closure of the numba answers, by the numpy code
        closure = float(np.max(numpy_module._closure_norm(j1[ok1], p1[ok1], numpy_module._offsets(e)), initial=0.0))
        rate = {key: batch / statistics.median(values) for key, values in cpus.items()}
        label = "errors 1e-4" if e is not None else "nominal"
        print(f"  numba forward_kinematics 3-RPS B = {batch:>7,d} ({label:11s}): {rate['numba']:10,.0f} per CPU second; "
              f"numpy in the same run {rate['numpy']:,.0f}: speed-up {rate['numba'] / rate['numpy']:.1f}x; "
              f"not closed {int((~ok1).sum())} (numpy {int((~ok0).sum())}); max |pose diff| {pose_diff:.1e}, "
              f"|joint diff| {joint_diff:.1e}; max closure residual {closure:.1e}; load average "
              f"{os.getloadavg()[0]:.2f}")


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
    ap.add_argument("--only", nargs="*", choices=["im", "numba", "numba-fk", "fk", "cli"],
                    default=["im", "numba", "fk", "cli"],
                    help="rows to run; numba-fk: the numba forward_kinematics rows only (numba: both numba sections)")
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
        if "numba" in args.only:
            numba_rows(bandwidth, Path(tmp), args.batch, args.repeat)
        if "numba" in args.only or "numba-fk" in args.only:
            numba_fk_rows(Path(tmp), args.fk_batches, args.repeat)
        if "fk" in args.only:
            fk_rows(Path(tmp), args.fk_batches, max(1, min(args.repeat, 3)))
    if "cli" in args.only:
        cli_rows(args.cli_repeat, args.blas_default)


if __name__ == "__main__":
    main()
