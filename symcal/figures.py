"""Figures of merit as a report states them: only the digits that are stable.

A singular-value gap ``σ_r / σ_{r+1}`` of an exactly rank-deficient matrix divides a
well-determined ``σ_r`` by a ``σ_{r+1}`` that is rounding noise: its computed value
depends on the CPU's BLAS kernels and on the BLAS thread count (measured on the
catalog: the 6-UPS gap was 1.3e12, 2.0e12 or 2.4e12 on three kernels; no digit was
stable).  :func:`resolved_gap` therefore takes ``σ_{r+1}`` no smaller than the
rounding level ``u = ε · max(m, n) · σ_1`` (the default tolerance of
``numpy.linalg.matrix_rank``): the gap the precision resolves, a lower bound of the
true one, and stable to many digits because ``σ_r`` and ``σ_1`` are.  Reports then
print gaps and conditioning figures to :data:`FIGURE_DIGITS` significant digits
(:func:`significant`).

>>> import numpy as np
>>> bool(resolved_gap(np.array([2.0, 1.0, 1e-30]), 2, (10, 3)) == 1.0 / (EPS_DOUBLE * 10 * 2.0))
True
>>> float(resolved_gap(np.array([2.0, 1.0, 1e-3]), 2, (10, 3)))   # above the rounding level: the plain ratio
1000.0
>>> significant(811392615231.8578)
811000000000.0
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["EPS_DOUBLE", "FIGURE_DIGITS", "resolved_gap", "significant"]

#: Unit roundoff of float64 (the ``ε`` of :func:`resolved_gap` in double precision).
EPS_DOUBLE = float(np.finfo(float).eps)

#: Significant digits of a printed gap or conditioning figure.
FIGURE_DIGITS = 3


def resolved_gap(s, r: int, shape: tuple, eps=EPS_DOUBLE):
    """The gap ``σ_r / max(σ_{r+1}, u)`` after the ``r`` counted singular values.

    Parameters
    ----------
    s : sequence
        Singular values of an ``m × n`` matrix, descending (floats, or mpmath
        numbers with ``eps`` their precision's).
    r : int
        The rank, ``1 ≤ r``.
    shape : tuple
        ``(m, n)`` of the matrix.
    eps : float or mpf
        Relative precision of the entries and of the decomposition.

    Returns
    -------
    float or mpf
        ``inf`` when ``r == len(s)`` (full column rank: no gap exists); otherwise the
        gap with ``σ_{r+1}`` raised to the rounding level ``u = eps · max(m, n) · σ_1``.
    """
    if r >= len(s):
        return math.inf
    floor = eps * max(shape) * s[0]
    return s[r - 1] / max(s[r], floor)


def significant(x, digits: int = FIGURE_DIGITS):
    """``x`` rounded to ``digits`` significant digits (a float); None, 0 and
    non-finite values are returned unchanged."""
    if x is None or not math.isfinite(x) or x == 0:
        return x
    return float(f"{float(x):.{digits - 1}e}")
