"""Text goldens of emitted modules (one per template) and ``ruff check`` of every kind of emitted module.

The goldens in tests/golden/emitted/ are ``symcal emit`` output, run from the repository root;
after a deliberate change of the emitted text, regenerate them with

    python tests/emit/test_emitted_golden.py

(and check with tools/interface_snapshot.py that the numbers the modules return did not change).
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import sysconfig

import pytest

from symcal.cli.app import main

ROOT = pathlib.Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "golden" / "emitted"
CAL_3RPS = "tests/golden/emitted/cal_3rps.json"

#: golden file -> the emit arguments (paths relative to the repository root).
GOLDENS = {
    "3-RPS.py": ["3-RPS"],
    "3-RPS_numba.py": ["3-RPS", "--backend", "numba"],
    "3-RPS_calibrated.py": ["3-RPS", "--calibration", CAL_3RPS],
    "ur5_serial.py": ["examples/ur5_serial.toml"],
}


def _ur5_urdf():
    for key in ("purelib", "platlib"):
        path = pathlib.Path(sysconfig.get_paths()[key]) / "cmeel.prefix/share/example-robot-data/robots"
        if path.is_dir():
            return str(path / "ur_description/urdf/ur5_robot.urdf")
    return None


def _emit(args, out: pathlib.Path) -> str:
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        assert main(["emit", *args, "-o", str(out), "--quiet"]) == 0
    finally:
        os.chdir(cwd)
    return out.read_text(encoding="utf-8")


@pytest.mark.parametrize("name", sorted(GOLDENS))
def test_emitted_text_is_the_golden(name, tmp_path):
    text = _emit(GOLDENS[name], tmp_path / name)
    assert text == (GOLDEN / name).read_text(encoding="utf-8"), (
        f"{name}: the emitted text changed; if deliberate: python tests/emit/test_emitted_golden.py")


KINDS = {
    "numpy": ["3-RPS"],
    "numba": ["3-RPS", "--backend", "numba"],
    "calibrated": ["3-RPS", "--calibration", CAL_3RPS],
    "overconstrained": ["examples/exechon.toml"],
    "serial": ["examples/ur5_serial.toml"],
    "calibrated_serial": ["{urdf}", "--tip", "tool0", "--calibration", "tests/golden/emitted/cal_ur5.json"],
}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_emitted_module_passes_ruff(kind, tmp_path):
    pytest.importorskip("ruff")
    args = KINDS[kind]
    if "{urdf}" in args:
        urdf = _ur5_urdf()
        if urdf is None:
            pytest.skip("example-robot-data is not installed")
        args = [urdf if a == "{urdf}" else a for a in args]
    out = tmp_path / f"emitted_{kind}.py"
    _emit(args, out)
    run = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--config", str(ROOT / "pyproject.toml"),
                          str(out)], capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stdout + run.stderr


if __name__ == "__main__":  # regenerate the goldens
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for name, args in GOLDENS.items():
            (GOLDEN / name).write_text(_emit(args, pathlib.Path(tmp) / name), encoding="utf-8")
            print(f"wrote {GOLDEN / name}")
