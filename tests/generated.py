"""Generated modules for the tests of the numba backend (test_module_numba.py,
test_module_numba_fk.py): a module loaded from its source file, and the numpy and
numba modules of one mechanism."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

from symcal.emit.module import render_module
from symcal.model.mechanisms import catalog_mechanism
from symcal.rank.true_rank import true_rank
from symcal.targets import load_spec

ROOT = Path(__file__).resolve().parent.parent


def target(name: str):
    """A catalog mechanism, or a spec by its path in the repository (``examples/...toml``)."""
    return load_spec(ROOT / name) if name.endswith(".toml") else catalog_mechanism(name)


def load_module(source: str, path: Path, register: bool = False):
    """Write ``source`` to ``path`` and import it as ``numba_<stem>``; ``register``: in
    sys.modules while it is imported (numba then caches its machine code)."""
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location(f"numba_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    if register:
        sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
    finally:
        if register:
            del sys.modules[spec.name]
    return module


def stem(name: str) -> str:
    return re.sub(r"\W", "_", Path(name).stem)


def module_pair(name: str, directory: Path):
    """(numpy module, numba module, true_rank result) of mechanism ``name`` (seed 0),
    written to ``directory`` as ``<stem>_numpy.py`` and ``<stem>_numba.py``."""
    mech = target(name)
    tr = true_rank(mech, seed=0)
    numpy_module = load_module(render_module(mech, seed=0, rank=tr), directory / f"{stem(name)}_numpy.py")
    numba_module = load_module(render_module(mech, seed=0, rank=tr, backend="numba"),
                               directory / f"{stem(name)}_numba.py")
    return numpy_module, numba_module, tr
