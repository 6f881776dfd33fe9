"""Reported figures carry only stable digits (issue 23).

Oracle: matrices built with known singular values, ``A = U diag(σ) Vᵀ`` with
``σ_{r+1} = … = 0`` exactly; the same matrix in other orthonormal coordinates
(``Q A``) has the same singular values in exact arithmetic but other rounding, like
another CPU's BLAS kernel or thread count.  The gap of the computed ``σ_r / σ_{r+1}``
is noise; the resolved gap is the known ``σ_r / (ε · max(m, n) · σ_1)``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from symcal.figures import EPS_DOUBLE, FIGURE_DIGITS, resolved_gap, significant
from symcal.model.mechanisms import catalog_mechanism
from symcal.rank.report import build_report, format_report


def _orthonormal(rng, n):
    q, r = np.linalg.qr(rng.normal(size=(n, n)))
    return q * np.sign(np.diag(r))


def _rank_deficient(rng, m, n, sigma):
    s = np.zeros(n)
    s[: len(sigma)] = sigma
    return _orthonormal(rng, m)[:, :n] @ np.diag(s) @ _orthonormal(rng, n).T


@pytest.mark.parametrize("seed", range(4))
def test_the_resolved_gap_is_the_known_one_whatever_the_rounding(seed):
    rng = np.random.default_rng(seed)
    m, n, r = 84, 60, 39
    sigma = np.sort(rng.uniform(1e-4, 1.0, r))[::-1] * 80.0
    A = _rank_deficient(rng, m, n, sigma)
    raw, resolved = [], []
    for k in range(5):  # the same matrix in five coordinate systems: five roundings
        B = (_orthonormal(np.random.default_rng(100 + k), m) @ A) if k else A
        s = np.linalg.svd(B, compute_uv=False)
        assert int(np.sum(s > 1e-8 * s[0])) == r
        raw.append(s[r - 1] / s[r])
        resolved.append(resolved_gap(s, r, B.shape))
    known = sigma[-1] / (EPS_DOUBLE * max(m, n) * sigma[0])
    assert max(raw) / min(raw) > 1.05  # the plain ratio is rounding noise (no stable digit) ...
    assert np.allclose(resolved, known, rtol=1e-9, atol=0)  # ... the resolved gap is not
    assert len({significant(g) for g in resolved}) == 1


def test_a_gap_above_the_rounding_level_is_the_plain_ratio():
    s = np.array([3.0, 2.0, 1.0, 1e-9])
    assert resolved_gap(s, 3, (40, 4)) == 1.0 / 1e-9
    assert resolved_gap(s, 4, (40, 4)) == math.inf  # full column rank: no gap


@pytest.mark.parametrize("x, want", [(811392615231.8578, 8.11e11), (1004437175.5091904, 1.0e9),
                                     (0.00013579, 1.36e-4), (-2.5e-3, -2.5e-3), (0.0, 0.0), (None, None)])
def test_significant_rounds_to_three_digits(x, want):
    assert FIGURE_DIGITS == 3
    assert significant(x) == want
    assert significant(math.inf) == math.inf


def test_the_report_prints_gaps_to_three_significant_digits():
    rep = build_report(catalog_mechanism("3-RPS"))
    rc = json.loads(json.dumps(rep))["rank_check"]
    for key in ("gap", "referee_gap"):
        g = rc[key]
        assert isinstance(g, float) and g > 1e8
        assert float(f"{g:.2e}") == g  # no digit past the third
    assert rc["evidence"] == f"gap {rc['gap']:.1e}"
    assert f"singular-value gap {rc['gap']:.1e}" in format_report(rep)
