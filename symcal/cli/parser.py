"""The command line's argument parser: options, help texts and the value checks argparse runs.

Light on purpose: it imports neither numpy nor sympy (the bounds come from the settings modules).
"""

from __future__ import annotations

import argparse
import math
import re

from symcal.calibration.settings import MAX_POSES, MAX_VALIDATION  # bounds of calibrate --poses, --validation
from symcal.rank.settings import MAX_CONFIGS, MIN_CONFIGS  # bounds of analyze --configs

EPILOG = "TARGET is a built-in mechanism (3-RPS, 3-UPS&UP alias tricept, 6-UPS alias gough-stewart or hexapod, 3-PRS, 3-UPU; quote 3-UPS&UP in a shell), a catalog limb (RPS, UPS, UP, SPR, PRS, PUS, RUS, UPR, UPU) or a path to a TOML spec."


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # a negative number is a value, also with an exponent: argparse's own pattern misses '-1e-5', which
        # then read as an option ("expected one argument") instead of reaching the option's own check
        self._negative_number_matcher = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")

    def error(self, message):  # one line, exit code 2
        self.exit(2, f"symcal: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``symcal`` and of each command (in the order ``symcal --help`` lists them)."""
    ap = _Parser(prog="symcal", description="Closed-form error models and exact identifiability for parallel manipulators.", epilog=EPILOG)
    ap.add_argument("--version", action="store_true", help="print the version")
    sub = ap.add_subparsers(dest="command", parser_class=_Parser)
    for add in (_add_analyze, _add_table, _add_emit, _add_calibrate, _add_simulate, _add_list):
        add(sub)
    return ap


def _add_analyze(sub):
    a = sub.add_parser("analyze", help="minimal error model, wrenches, Eq. 13 test, counts and the true rank", epilog=EPILOG)
    a.add_argument("target")
    a.add_argument("--json", action="store_true", help="print the JSON report")
    a.add_argument("--seed", type=int, default=0, help="numeric instance for the rank check (default 0)")
    a.add_argument("--configs", type=int, default=None,
                   help=f"sampled configurations for the rank, used exactly (refused when too few to rule out a cap "
                        f"by the sample; {MIN_CONFIGS}..{MAX_CONFIGS}); default: chosen automatically, raised until the rank stops growing")
    a.add_argument("--precise", action="store_true", help="also compute the singular-value gap in 50-digit arithmetic")
    a.add_argument("--no-rank", action="store_true", help="skip the rank over the motion (paper's analysis only)")
    a.add_argument("--algorithm", choices=["forward", "backward"], default="forward", help="§2.2 redundancy pass")
    _add_serial_options(a)
    _add_common(a)


def _add_table(sub):
    t = sub.add_parser("table", help="LaTeX table like the paper's Table 1", epilog=EPILOG)
    t.add_argument("targets", nargs="+")
    t.add_argument("-o", "--output", required=True)
    t.add_argument("--body-only", action="store_true", help="only the table, for \\input")
    t.add_argument("--layout", choices=["portrait", "landscape"], default=None,
                   help="page the table is made for: portrait (fits a portrait article's text width; default with "
                        "--body-only) or landscape (wide wrench column; default for the standalone document)")
    t.add_argument("--no-rank", action="store_true", help="do not mark dependent parameters (no rank check)")
    t.add_argument("--seed", type=int, default=0)
    _add_chain_options(t)
    _add_common(t)


def _add_emit(sub):
    e = sub.add_parser("emit", help="standalone numeric Python module (numpy only)", epilog=EPILOG)
    e.add_argument("target")
    e.add_argument("-o", "--output", required=True)
    e.add_argument("--seed", type=int, default=None,
                   help="numeric instance (default: the seed of --calibration, else 0; another seed than the "
                        "calibration's is refused for a drawn geometry)")
    e.add_argument("--no-cse", action="store_true")
    e.add_argument("--calibration", metavar="JSON",
                   help="calibration.json of symcal calibrate: also emit the calibrated machine and compensate()")
    e.add_argument("--backend", choices=["numpy", "numba"], default="numpy",
                   help="code of identification_matrix: numpy (default) or numba (compiled; needs "
                        "pip install 'symcal[numba]' where the module runs, else it falls back to numpy)")
    _add_chain_options(e)
    _add_common(e)


def _add_calibrate(sub):
    c = sub.add_parser("calibrate", help="identify machine, measurement frame and probe from measured poses (or --simulate)",
                       epilog=EPILOG + " Data format: see the README (q1..qf, x, y, z [, qw, qx, qy, qz]).")
    c.add_argument("target")
    c.add_argument("--data", metavar="CSV", help="measured poses (header q1..qf,x,y,z[,qw,qx,qy,qz]; '#' comments)")
    c.add_argument("-o", "--output", metavar="JSON", help="write calibration.json here")
    c.add_argument("--report", metavar="HTML", help="write a self-contained HTML report here")
    c.add_argument("--simulate", action="store_true", help="simulated study: draw a true machine, measure it, calibrate")
    c.add_argument("--seed", type=int, default=None,
                   help="numeric instance (random geometry); with --simulate also the truth (default: with --data the "
                        "seed that symcal simulate recorded in the file's header, else 0)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument("--model", choices=["minimal", "eq18"], default="minimal", help="truly minimal set or the paper's Eq. 18 set")
    c.add_argument("--position-only", action="store_true", help="use the measured points only (no orientation)")
    c.add_argument("--validation-fraction", type=float, default=None,
                   help="--data: share of the poses held out, 0..0.5 (default 0.2)")
    c.add_argument("--reject-outliers", action="store_true", help="exclude the flagged outlier poses and fit again")
    c.add_argument("--loss", choices=["linear", "soft_l1", "huber", "cauchy"], default="linear", help="least-squares loss (default linear)")
    c.add_argument("--length-unit", choices=["m", "mm"], default=None, help="--data: unit of the lengths in the data file (default m)")
    c.add_argument("--noise-position", type=_noise("length in metres"), default=1e-5,
                   help="stated per-axis position noise, m, > 0 (default 1e-5)")
    c.add_argument("--noise-orientation", type=_noise("angle in radians"), default=2e-6,
                   help="stated per-axis orientation noise, rad, > 0 (default 2e-6)")
    c.add_argument("--poses", type=int, default=None, help=f"--simulate: measurement poses (default 40, at most {MAX_POSES})")
    c.add_argument("--validation", type=int, default=None, help=f"--simulate: held-out poses (default 20, at most {MAX_VALIDATION})")
    c.add_argument("--error-scale", type=float, default=None, metavar="F",
                   help="--simulate: multiply the simulated machine's deviations by F, 0 < F <= 10 (default 1)")
    _add_chain_options(c)
    _add_common(c)


def _add_simulate(sub):
    sm = sub.add_parser("simulate", help="rehearsal data: a true machine measured by a tracker, written as CSV", epilog=EPILOG)
    sm.add_argument("target")
    sm.add_argument("--poses", type=int, default=60, help="poses, 1..1000 (default 60)")
    sm.add_argument("--seed", type=int, default=0, help="instance, true machine, poses and noise (default 0)")
    sm.add_argument("--noise-position", type=_noise("length in metres", zero=True), default=1e-5,
                    help="per-axis position noise, m, >= 0 (default 1e-5)")
    sm.add_argument("--noise-orientation", type=_noise("angle in radians", zero=True), default=2e-6,
                    help="per-axis orientation noise, rad, >= 0 (default 2e-6)")
    sm.add_argument("--position-only", action="store_true", help="write positions only (no quaternion columns)")
    sm.add_argument("--selection", choices=["greedy", "random"], default="greedy", help="pose selection (default greedy D-optimal)")
    sm.add_argument("--error-scale", type=float, default=1.0, metavar="F",
                    help="multiply the simulated machine's deviations by F, 0 < F <= 10 (default 1)")
    sm.add_argument("-o", "--output", required=True, metavar="CSV", help="data file to write")
    sm.add_argument("--truth", required=True, metavar="JSON", help="write the true machine here")
    _add_chain_options(sm)
    _add_common(sm)


def _add_list(sub):
    lst = sub.add_parser("list", help="list the built-in limbs and mechanisms")
    _add_common(lst)


def _add_serial_options(p):
    g = p.add_argument_group("serial robots", "TARGET may also be a URDF file (robot.urdf --tip LINK) or a serial TOML spec")
    g.add_argument("--tip", metavar="LINK", help="URDF: the tip link of the chain (required for a .urdf target)")
    g.add_argument("--base", metavar="LINK", help="URDF: the base link (default: the root link)")
    g.add_argument("--position-only", action="store_true", help="serial robots: also the counts when only a point is measured")
    g.add_argument("--target", dest="target_xyz", metavar="X,Y,Z", help="the measured point in tool-frame coordinates, metres (default 0,0,0)")
    g.add_argument("--angle-tol", type=float, default=None, metavar="RAD",
                   help="URDF: angle tolerance of the detected conditions (default 1e-7 rad)")
    g.add_argument("--length-tol", type=float, default=None, metavar="REL",
                   help="URDF: length tolerance of the detected coincidences, times the robot's size (default 1e-7)")


def _add_chain_options(p):
    g = p.add_argument_group("serial robots", "TARGET may also be a URDF file (robot.urdf --tip LINK) or a serial TOML spec")
    g.add_argument("--tip", metavar="LINK", help="URDF: the tip link of the chain (required for a .urdf target)")
    g.add_argument("--base", metavar="LINK", help="URDF: the base link (default: the root link)")
    g.add_argument("--angle-tol", type=float, default=None, metavar="RAD",
                   help="URDF: angle tolerance of the detected conditions (default 1e-7 rad)")
    g.add_argument("--length-tol", type=float, default=None, metavar="REL",
                   help="URDF: length tolerance of the detected coincidences, times the robot's size (default 1e-7)")


def _add_common(p):
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--progress", action="store_true",
                   help="print every progress message on stderr, even when it is not a terminal")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (by default a run that is not on a terminal reports progress after 2 s)")
    p.add_argument("--budget-seconds", type=_budget_seconds, default=None, metavar="S",
                   help="stop with exit code 2 after S seconds of wall time (default 60 for analyze, table and emit, 600 for simulate and calibrate; 0: no limit)")
    p.add_argument("--budget-memory", type=_budget_bytes, default=2 << 30, metavar="SIZE",
                   help="stop with exit code 2 past SIZE resident memory, e.g. 2G, 512M (default 2G; 0: no limit)")


def _budget_seconds(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number of seconds >= 0, got {text!r}")
    return v  # 0 (no limit) is told apart from None (the command's default)


def _noise(unit: str, zero: bool = False):
    """The argparse type of a per-axis noise option: a finite number > 0 in ``unit`` (>= 0 with
    ``zero``: noise-free simulated data)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = float("nan")
        if not (math.isfinite(v) and (v > 0 or (zero and v == 0))):
            raise argparse.ArgumentTypeError(
                f"must be a {'non-negative' if zero else 'positive'} {unit} (the per-axis standard deviation), "
                f"got {text!r}")
        return v
    return parse


def _budget_bytes(text: str) -> int | None:
    units = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30}
    t = text.strip().upper().removesuffix("B")
    unit = t[-1:] if t[-1:] in units and t[-1:] else ""
    try:
        v = float(t[: len(t) - len(unit)]) * units[unit]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a size such as 2G or 512M, got {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a size >= 0, got {text!r}")
    return int(v) or None

