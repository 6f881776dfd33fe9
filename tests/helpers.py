"""Helpers shared by the test files (``from helpers import ...``: tests/ is on sys.path as the
directory of conftest.py, as for ``machines``, ``generated`` and ``golden_compare``).

The repository's folders (``ROOT``, ``EXAMPLES``, ``GOLDEN``); importing a generated module from its
file (``import_file``, ``load_module``); a child process that imports this tree's symcal
(``child_env``, ``run_symcal``); the robots of example-robot-data (``UR5``: the pytest fixtures
``robot_data`` and ``ur5`` are in conftest.py); the random serial chains of the URDF tests
(``random_chain_joints``).
"""

from __future__ import annotations

import importlib.util
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
GOLDEN = ROOT / "tests" / "golden"

# the UR5 of example-robot-data: its URDF below the package's robots folder, and its tip link
UR5 = ("ur_description/urdf/ur5_robot.urdf", "tool0")


def import_file(path: Path, name: str | None = None, register: bool = False):
    """Import the Python file ``path`` as a module called ``name`` (default: ``generated_<stem>``);
    ``register``: in sys.modules while it is imported (numba then caches its machine code)."""
    spec = importlib.util.spec_from_file_location(name or f"generated_{Path(path).stem}", path)
    module = importlib.util.module_from_spec(spec)
    if register:
        sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
    finally:
        if register:
            del sys.modules[spec.name]
    return module


def load_module(source: str, path: Path, name: str | None = None, register: bool = False):
    """Write ``source`` (a generated module) to ``path`` and import it (:func:`import_file`)."""
    path.write_text(source, encoding="utf-8")
    return import_file(path, name, register)


def child_env(drop=(), **changes) -> dict:
    """The environment of a child ``python`` that imports this tree's symcal: os.environ without the
    variables ``drop``, this tree first on PYTHONPATH, then ``changes``."""
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(changes)
    return env


def run_symcal(*args, cwd=None, env=None, timeout=300, text=True) -> subprocess.CompletedProcess:
    """``python -m symcal ARGS`` in a child process (environment ``env``, default :func:`child_env`),
    its output captured (as str; bytes with ``text=False``)."""
    return subprocess.run([sys.executable, "-m", "symcal", *args], capture_output=True, text=text, cwd=cwd,
                          env=child_env() if env is None else env, timeout=timeout)


def random_chain_joints(seed: int) -> list:
    """The joints of a random serial chain with many exact coincidences (2 to 7 joints, 3 in 4
    revolute; rpy at multiples of 90 deg with probability 0.7, lengths 0 with 0.4), as
    (name, type, parent, child, xyz, rpy) tuples from link ``l0`` to the fixed joint ``t`` and link ``tip``
    (test_urdf.py and test_serial_certified.py write them as URDF text)."""
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(2, 8))
    kinds = "".join(rng.choice(["R", "R", "R", "P"]) for _ in range(n))
    quarter = [0.0, math.pi / 2, -math.pi / 2, math.pi]

    def ang():
        return float(rng.choice(quarter)) if rng.random() < 0.7 else float(rng.uniform(-3, 3))

    def length():
        return 0.0 if rng.random() < 0.4 else float(rng.uniform(-0.4, 0.4))

    joints = []
    for j in range(n):
        kind = "revolute" if kinds[j] == "R" else "prismatic"
        joints.append((f"j{j + 1}", kind, f"l{j}", f"l{j + 1}", f"{length()} {length()} {length() if j else 0.1}",
                       f"{ang()} {ang()} {ang()}"))
    joints.append(("t", "fixed", f"l{n}", "tip", f"{length()} {length()} {length()}", f"{ang()} {ang()} {ang()}"))
    return joints
