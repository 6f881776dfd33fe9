"""Generated modules for the tests of the numba backend (test_module_numba.py,
test_module_numba_fk.py): the numpy and numba modules of one mechanism (written and
imported with helpers.load_module)."""

from __future__ import annotations

import re
from pathlib import Path

from helpers import ROOT, load_module

from symcal.emit.module import render_module
from symcal.model.mechanisms import catalog_mechanism
from symcal.rank.true_rank import true_rank
from symcal.targets import load_spec


def target(name: str):
    """A catalog mechanism, or a spec by its path in the repository (``examples/...toml``)."""
    return load_spec(ROOT / name) if name.endswith(".toml") else catalog_mechanism(name)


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
