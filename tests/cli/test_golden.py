"""Golden reports: ``symcal analyze X --json`` against ``tests/golden/``.

Decisions (counts, ranks, parameter sets, verdicts, names, every string) must be
exactly those of the golden file, floats within the tolerances of
``tests/golden_compare.py`` (one comparator for every golden test; the policy is in
the README, "Golden reports and tolerances"): the instance coordinates are carried
through BLAS products whose last bits depend on the CPU, and the singular-value gaps
are printed to 3 significant digits.

The files were produced by the CLI of main before the exact algorithms were reworked
on python-flint (issue 12), and the reworked CLI reproduced them byte for byte; they
were regenerated once when the gaps became the gaps resolved at double precision,
rounded to 3 significant digits (issue 23; only ``gap``, ``referee_gap`` and
``evidence`` changed).  Regenerate them only on a deliberate, reviewed change of the
report (``symcal analyze X --json > tests/golden/X.json``, with ``&`` written as
``_and_`` in the file name).
"""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout
from pathlib import Path

import pytest
from helpers import GOLDEN
from golden_compare import assert_matches, differences

from symcal.cli.app import main

TARGETS = ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS", "3-UPU", "RPS", "UPS", "UP", "SPR", "PRS", "PUS", "UPR", "UPU"]


def _golden(target: str) -> Path:
    return GOLDEN / (target.replace("&", "_and_") + ".json")


def test_every_golden_file_has_a_target():
    reports = [p.name for p in GOLDEN.glob("*.json") if p.name != "module_numbers.json"]  # that one: test_module_kernels
    assert sorted(reports) == sorted(_golden(t).name for t in TARGETS)


@pytest.mark.parametrize("target", TARGETS)
def test_analyze_json_matches_golden(target):
    raw = io.BytesIO()
    buf = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")  # like a UTF-8 terminal or file
    with redirect_stdout(buf):
        code = main(["analyze", target, "--json", "--quiet"])
    assert code == 0
    buf.flush()
    got = raw.getvalue().decode("utf-8")
    assert got.endswith("}\n") and got.count("\n") == _golden(target).read_text(encoding="utf-8").count("\n")
    assert_matches(json.loads(got), json.loads(_golden(target).read_text(encoding="utf-8")), target)


def test_the_comparator_is_exact_on_decisions_and_states_its_float_tolerances():
    want = json.loads(_golden("3-RPS").read_text(encoding="utf-8"))
    assert differences(want, want) == []

    def changed(edit):
        got = json.loads(json.dumps(want))
        edit(got)
        return differences(got, want)

    point = want["instance"]["limbs"][1]["joints"][0]["point"]
    # last-ulp differences of the coordinates (another CPU's BLAS kernel) pass; a real change does not
    assert changed(lambda g: g["instance"]["limbs"][1]["joints"][0]["point"].__setitem__(0, point[0] * (1 + 4e-16))) == []
    assert changed(lambda g: g["instance"]["limbs"][1]["joints"][0]["point"].__setitem__(0, point[0] + 1e-6))  # a micrometre
    # a gap (3 significant digits) may round the other way in its last digit, not further
    gap = want["rank_check"]["gap"]
    unit = 10.0 ** (math.floor(math.log10(gap)) - 2)  # one unit in the third significant digit
    assert changed(lambda g: g["rank_check"].__setitem__("gap", gap + unit)) == []
    assert changed(lambda g: g["rank_check"].__setitem__("gap", gap + 2 * unit))
    # decisions exactly: a count, a rank, a parameter, a verdict, a key's place
    assert changed(lambda g: g["counts"].__setitem__("rank", want["counts"]["rank"] + 1))
    assert changed(lambda g: g["rank_check"].__setitem__("referee_rank", 38))
    assert changed(lambda g: g["limbs"][0]["structural"].pop())
    assert changed(lambda g: g["limbs"][0].__setitem__("notes", ["x"]))
    assert changed(lambda g: g.__setitem__("counts", dict(reversed(list(want["counts"].items())))))
    assert changed(lambda g: g["rank_check"].__setitem__("agree", 1))  # a boolean is not a number
