"""One comparison of a JSON report with its golden file, for every golden test.

Policy (README, "Golden reports and tolerances"):

* **Decisions exactly**: the keys and their order, list lengths, and every value that is not a
  float — counts, ranks, parameter names and sets, verdicts, conditions, wrenches,
  numeric coefficients and evidence printed as text, booleans, None.
* **Figures** (the keys in :data:`FIGURES`: singular-value gaps and the conditioning
  ratio) are printed to ``FIGURE_DIGITS`` significant digits; they agree to one unit
  in that last digit (a value at a rounding boundary may round either way).
* **Every other float** (instance coordinates, frames, deviations, tolerances)
  agrees to ``|got − want| ≤ ATOL + RTOL · |want|``.  Those floats are carried through
  BLAS products whose kernels differ between CPUs (FMA or not): on the catalog the
  instance coordinates differ by at most 1.1e-15 between OpenBLAS's Haswell,
  Sandybridge and Prescott kernels, and the motion deviations (rounding, of order
  1e-14 against a tolerance of 1e-9) by 2.1e-14, so ATOL is a thousandfold margin
  on lengths of order one metre.
"""

from __future__ import annotations

import math

from symcal.figures import FIGURE_DIGITS

#: Relative and absolute tolerance of a float that is not a figure.
RTOL = 1e-9
ATOL = 1e-12

#: Keys whose float values are figures printed to FIGURE_DIGITS significant digits.
FIGURES = frozenset({"gap", "referee_gap", "gap_mp", "sigma_min_ratio", "symcal_gap", "symcal_complete_gap"})


def _figure_close(a: float, b: float) -> bool:
    if a == b:
        return True
    if not (math.isfinite(a) and math.isfinite(b)) or a == 0 or b == 0:
        return False
    unit = 10.0 ** (math.floor(math.log10(max(abs(a), abs(b)))) - (FIGURE_DIGITS - 1))
    return abs(a - b) <= unit * (1 + 1e-9)


def differences(got, want, path: str = "", key: str = "") -> list:
    """Where ``got`` differs from ``want`` beyond the policy: a list of
    ``"path: got … want …"`` lines (empty when they agree)."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = []
        if set(got) != set(want):
            out.append(f"{path or '/'}: keys {sorted(set(got) ^ set(want))} only on one side")
        elif list(got) != list(want):  # the key order is part of the report's format
            out.append(f"{path or '/'}: keys in the order {list(got)}, want {list(want)}")
        for k in want:
            if k in got:
                out += differences(got[k], want[k], f"{path}/{k}", k)
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(got) != len(want):
            return [f"{path}: {len(got)} items, want {len(want)}"]
        out = []
        for i, (g, w) in enumerate(zip(got, want)):
            out += differences(g, w, f"{path}[{i}]", key)
        return out
    if isinstance(want, float) and isinstance(got, float):
        close = _figure_close(got, want) if key in FIGURES else abs(got - want) <= ATOL + RTOL * abs(want)
        return [] if close else [f"{path}: got {got!r}, want {want!r}"]
    if type(got) is not type(want) or got != want:
        return [f"{path}: got {got!r}, want {want!r}"]
    return []


def assert_matches(got, want, what: str = "report") -> None:
    """Assert that a JSON document agrees with its golden one (see the module's policy)."""
    diff = differences(got, want)
    assert not diff, f"{what} differs from its golden file in {len(diff)} place(s):\n" + "\n".join(diff[:20])
