"""Python literals of generated code: identifiers checked against :data:`IDENTIFIER`, numbers and
strings as ``repr`` (floats round-trip), matrices as rows of literals."""

from __future__ import annotations

import keyword
import re

import numpy as np

from symcal.errors import SpecError


#: What an identifier in generated code must look like.
IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _identifier(name: str) -> str:
    if not isinstance(name, str) or not IDENTIFIER.fullmatch(name) or keyword.iskeyword(name):
        raise SpecError(f"not a valid identifier for generated code: {name!r}")
    return name


def python_literal(value) -> str:
    """Python source of a str, None, int or float (``repr``; floats round-trip)."""
    if value is None or isinstance(value, str):
        return repr(value)
    if isinstance(value, (bool, np.bool_)):
        raise SpecError(f"unexpected boolean {value!r} in a generated table")
    if isinstance(value, (int, np.integer)):
        return repr(int(value))
    x = float(value)
    if not np.isfinite(x):
        raise SpecError(f"non-finite number {x!r} in a generated table")
    return repr(x)


def matrix_literal(M) -> tuple:
    return tuple(tuple(python_literal(x) for x in row) for row in np.asarray(M, dtype=float))
