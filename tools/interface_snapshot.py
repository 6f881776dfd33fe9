"""Record symcal's public interfaces into a folder, to compare two versions byte for byte.

    python tools/interface_snapshot.py OUT            # runs `python -m symcal` of the importable symcal
    diff -r BEFORE OUT                                # or: python tools/interface_snapshot.py --compare A B

What is recorded: the CLI's stdout, stderr and exit code of every command on built-in
examples, a user spec and a URDF robot, with the files it writes (JSON reports,
calibration.json, CSV, LaTeX, emitted modules), and the numbers that the emitted modules
return when imported and called (the generated-module API). Lines that name a temporary
folder are normalised. Run both versions on the same machine: the numbers are compared exactly.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import re
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _robot() -> str:
    """UR5 of the example-robot-data wheel (a cmeel package: no Python module to import)."""
    import sysconfig
    for key in ("purelib", "platlib"):
        root = pathlib.Path(sysconfig.get_paths()[key]) / "cmeel.prefix/share/example-robot-data/robots"
        if root.is_dir():
            return str(root / "ur_description/urdf/ur5_robot.urdf")
    raise SystemExit("example-robot-data is not installed (pip install -e '.[test]')")


def commands(robot: str) -> list[tuple[str, list[str]]]:
    mechs = ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS", "3-UPU"]
    limbs = ["RPS", "UPS", "UP", "SPR", "PRS", "PUS", "RUS", "UPR", "UPU"]
    spec = str(EXAMPLES / "tripod_rps_axes.toml")
    serial = str(EXAMPLES / "ur5_serial.toml")
    out: list[tuple[str, list[str]]] = [("list", ["list"]), ("version", ["--version"]), ("help", ["--help"])]
    for c in ["analyze", "table", "emit", "calibrate", "simulate"]:
        out.append((f"help_{c}", [c, "--help"]))
    for m in mechs + limbs:
        out.append((f"analyze_{m}", ["analyze", m]))
        out.append((f"analyze_json_{m}", ["analyze", m, "--json"]))
    for f in sorted(EXAMPLES.glob("*.toml")):
        out.append((f"analyze_json_{f.stem}", ["analyze", str(f), "--json"]))
    out += [
        ("analyze_backward", ["analyze", "3-RPS", "--algorithm", "backward", "--json"]),
        ("analyze_norank", ["analyze", "6-UPS", "--no-rank", "--json"]),
        ("analyze_precise", ["analyze", "3-RPS", "--precise", "--json"]),
        ("analyze_urdf", ["analyze", robot, "--tip", "tool0", "--json"]),
        ("analyze_urdf_text", ["analyze", robot, "--tip", "tool0", "--position-only"]),
        ("table_limbs", ["table", "RPS", "UPS", "PRS", "UP", "-o", "{out}/table_limbs.tex"]),
        ("table_body", ["table", "3-RPS", "--body-only", "-o", "{out}/table_body.tex"]),
        ("table_urdf", ["table", robot, "--tip", "tool0", "-o", "{out}/table_urdf.tex"]),
        ("emit_3rps", ["emit", "3-RPS", "-o", "{out}/emit_3rps.py"]),
        ("emit_3rps_nocse", ["emit", "3-RPS", "--no-cse", "--seed", "3", "-o", "{out}/emit_3rps_nocse.py"]),
        ("emit_3rps_numba", ["emit", "3-RPS", "--backend", "numba", "-o", "{out}/emit_3rps_numba.py"]),
        ("emit_spec", ["emit", spec, "-o", "{out}/emit_spec.py"]),
        ("emit_urdf", ["emit", robot, "--tip", "tool0", "-o", "{out}/emit_urdf.py"]),
        ("emit_serial_spec", ["emit", serial, "-o", "{out}/emit_serial_spec.py"]),
        ("simulate_3rps", ["simulate", "3-RPS", "--poses", "30", "--seed", "4", "-o", "{out}/sim_3rps.csv",
                           "--truth", "{out}/sim_3rps_truth.json"]),
        ("calibrate_3rps", ["calibrate", "3-RPS", "--data", "{out}/sim_3rps.csv", "-o", "{out}/cal_3rps.json", "--json"]),
        ("calibrate_3rps_text", ["calibrate", "3-RPS", "--data", "{out}/sim_3rps.csv", "--position-only"]),
        ("emit_3rps_cal", ["emit", "3-RPS", "--calibration", "{out}/cal_3rps.json", "-o", "{out}/emit_3rps_cal.py"]),
        ("emit_3rps_cal_numba", ["emit", "3-RPS", "--calibration", "{out}/cal_3rps.json", "--backend", "numba",
                                 "-o", "{out}/emit_3rps_cal_numba.py"]),
        ("calibrate_sim_3rps", ["calibrate", "3-RPS", "--simulate", "--seed", "2", "--json"]),
        ("calibrate_sim_6ups", ["calibrate", "6-UPS", "--simulate", "--seed", "1", "--poses", "50", "--json"]),
        ("calibrate_sim_tricept_eq18", ["calibrate", "3-UPS&UP", "--simulate", "--model", "eq18", "--seed", "3"]),
        ("calibrate_sim_robust", ["calibrate", "3-RPS", "--simulate", "--loss", "soft_l1", "--reject-outliers",
                                  "--seed", "5", "--json"]),
        ("simulate_urdf", ["simulate", robot, "--tip", "tool0", "--poses", "40", "--seed", "2", "-o", "{out}/sim_ur5.csv",
                           "--truth", "{out}/sim_ur5_truth.json"]),
        ("calibrate_urdf", ["calibrate", robot, "--tip", "tool0", "--data", "{out}/sim_ur5.csv", "-o", "{out}/cal_ur5.json",
                            "--json"]),
        ("emit_urdf_cal", ["emit", robot, "--tip", "tool0", "--calibration", "{out}/cal_ur5.json", "-o",
                           "{out}/emit_urdf_cal.py"]),
        ("calibrate_sim_urdf", ["calibrate", robot, "--tip", "tool0", "--simulate", "--seed", "3"]),
        ("calibrate_sim_serial_spec", ["calibrate", serial, "--simulate", "--seed", "1", "--json"]),
        ("report_3rps", ["calibrate", "3-RPS", "--data", "{out}/sim_3rps.csv", "--report", "{out}/report_3rps.html"]),
        # refusals: one line on stderr, exit code 2
        ("bad_target", ["analyze", "3-XYZ"]),
        ("bad_joint", ["analyze", "RQS"]),
        ("bad_seed", ["emit", "3-RPS", "--calibration", "{out}/cal_3rps.json", "--seed", "9", "-o", "{out}/x.py"]),
        ("bad_poses", ["simulate", "3-RPS", "--poses", "0", "-o", "{out}/x.csv", "--truth", "{out}/x.json"]),
        ("bad_noise", ["calibrate", "3-RPS", "--simulate", "--noise-position", "5"]),
        ("bad_urdf_tip", ["analyze", robot, "--tip", "nowhere"]),
        ("bad_data", ["calibrate", "3-RPS", "--data", str(EXAMPLES / "tripod_rps.toml")]),
    ]
    return out


def _normalise(text: str, out: pathlib.Path) -> str:
    text = text.replace(str(out), "{out}").replace(str(EXAMPLES), "{examples}")
    return re.sub(r"/[^\s'\"]*example-robot-data/robots", "{robots}", text)


def run(out: pathlib.Path, python: str) -> None:
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    robot = _robot()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONHASHSEED="0",
               SYMCAL_PROGRESS_AFTER="3600")  # no progress lines: their presence depends on the machine's load
    for name, argv in commands(robot):
        argv = [a.replace("{out}", str(out)) for a in argv]
        p = subprocess.run([python, "-m", "symcal", *argv], check=False, capture_output=True, text=True, env=env, cwd=out)
        rec = f"exit {p.returncode}\n--- stdout\n{p.stdout}--- stderr\n{p.stderr}"
        (out / f"{name}.txt").write_text(_normalise(rec, out))
        print(f"{name}: exit {p.returncode}", flush=True)
    for f in sorted(out.glob("*")):
        if f.suffix in (".json", ".tex", ".csv", ".html", ".py"):
            f.write_text(_normalise(f.read_text(), out))
    probe_api(out, python, env)


def probe_api(out: pathlib.Path, python: str, env: dict | None = None) -> None:
    """The numbers the emitted modules of `out` return (tools/module_probe.py), one .api.txt each."""
    env = env or dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    probe = ROOT / "tools" / "module_probe.py"
    for f in sorted(out.glob("emit_*.py")):
        p = subprocess.run([python, str(probe), str(f)], check=False, capture_output=True, text=True, env=env)
        (out / f"{f.stem}.api.txt").write_text(f"exit {p.returncode}\n{p.stdout}{p.stderr[-3000:]}")


_TIMINGS = [  # wall-clock figures: the only printed values that may differ between two runs
    (re.compile(r'("[a-z_]*seconds[a-z_]*": )[0-9.eE+-]+'), r"\1T"),
    (re.compile(r"\b\d+(\.\d+)? s\b"), "T s"),
    (re.compile(r"(?m)^\s*\[ *\d+(\.\d+)?s\].*\n"), ""),  # progress lines
]


def _untimed(text: str) -> str:
    for pattern, repl in _TIMINGS:
        text = pattern.sub(repl, text)
    return text


def compare(a: pathlib.Path, b: pathlib.Path) -> int:
    bad = 0
    names = sorted({p.name for p in a.iterdir()} | {p.name for p in b.iterdir()})
    for n in names:
        pa, pb = a / n, b / n
        if not pa.exists() or not pb.exists():
            print(f"ONLY IN {'B' if pa.exists() is False else 'A'}: {n}")
            bad += 1
            continue
        if n.endswith(".html"):
            ta = re.sub(r"base64,[A-Za-z0-9+/=]+", "base64,…", pa.read_text())
            tb = re.sub(r"base64,[A-Za-z0-9+/=]+", "base64,…", pb.read_text())
        elif n.endswith((".txt", ".json")):
            ta, tb = _untimed(pa.read_text()), _untimed(pb.read_text())
        else:
            ta, tb = pa.read_bytes(), pb.read_bytes()
        if ta != tb:
            kind = "module text" if n.startswith("emit_") and n.endswith(".py") else "DIFFERS"
            print(f"{kind}: {n}")
            bad += kind == "DIFFERS"
    print(f"{len(names)} files, {bad} interface differences")
    return 1 if bad else 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"))
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--probe-only", action="store_true", help="only re-run the module probe on OUT")
    ns = ap.parse_args()
    if ns.compare:
        sys.exit(compare(pathlib.Path(ns.compare[0]), pathlib.Path(ns.compare[1])))
    if ns.probe_only:
        probe_api(pathlib.Path(ns.out).resolve(), ns.python)
    else:
        run(pathlib.Path(ns.out).resolve(), ns.python)
