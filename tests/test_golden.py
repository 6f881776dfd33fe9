"""Golden reports: ``symcal analyze X --json`` must stay byte-identical.

The files in ``tests/golden/`` were produced by the CLI of main before the exact
algorithms were reworked on python-flint (issue 12), and the reworked CLI
reproduced them byte for byte; any change in a decision, a wrench, a
count or a dependency shows up here.  Regenerate them only on a deliberate,
reviewed change of the report (``symcal analyze X --json > tests/golden/X.json``,
with ``&`` written as ``_and_`` in the file name).
"""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import pytest

from symcal.cli import main

GOLDEN = Path(__file__).resolve().parent / "golden"
TARGETS = ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS", "3-UPU", "RPS", "UPS", "UP", "SPR", "PRS", "PUS", "UPR", "UPU"]


def _golden(target: str) -> Path:
    return GOLDEN / (target.replace("&", "_and_") + ".json")


def test_every_golden_file_has_a_target():
    assert sorted(p.name for p in GOLDEN.glob("*.json")) == sorted(_golden(t).name for t in TARGETS)


@pytest.mark.parametrize("target", TARGETS)
def test_analyze_json_matches_golden(target):
    raw = io.BytesIO()
    buf = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")  # like a UTF-8 terminal or file
    with redirect_stdout(buf):
        code = main(["analyze", target, "--json", "--quiet"])
    assert code == 0
    buf.flush()
    got = raw.getvalue().decode("utf-8")
    want = _golden(target).read_text(encoding="utf-8")
    if got != want:  # show the first differing key path, not a 50 kB diff
        a, b = json.loads(got), json.loads(want)
        assert a == b
    assert got == want
