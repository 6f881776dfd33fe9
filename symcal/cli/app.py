"""Command line: argument parsing and printing only.

Every :class:`~symcal.errors.SymcalError` becomes one line on stderr and exit
code 2 (``--debug`` shows the traceback).  Output a closed pipe no longer reads
(``symcal ... | head``) ends the run quietly (exit 141, as coreutils); a
terminal or pipe that cannot encode Unicode gets ASCII.  Files are written
atomically (a temporary file in the same directory, then a rename), never over
an input.

Progress goes to stderr: always on a terminal or with ``--progress``; when
stderr is not a terminal, only once the run has taken longer than
:data:`PROGRESS_AFTER` seconds (environment ``SYMCAL_PROGRESS_AFTER``);
never with ``--quiet``.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import re
import stat
import sys
import tempfile
import threading
import time

from symcal.calibration.settings import MAX_POSES, MAX_VALIDATION  # bounds of calibrate --poses, --validation
from symcal.errors import SymcalError, escape_text

#: Seconds after which a run whose stderr is not a terminal starts to print progress.
PROGRESS_AFTER = 2.0
#: Seconds between "still working" lines while one stage runs long.
PROGRESS_EVERY = 10.0
#: Defaults of the calibrate options that belong to one mode (``--data`` or ``--simulate``): None on
#: the command line means "not given", so that an option of the other mode is refused, not ignored.
CALIBRATE_DEFAULTS = {"validation_fraction": 0.2, "length_unit": "m", "poses": 40, "validation": 20, "error_scale": 1.0}
#: Bounds of ``analyze --configs`` (the same as :data:`symcal.rank.true_rank.MIN_CONFIGS` / ``MAX_CONFIGS``;
#: repeated here so that the parser does not import the numeric stack).
MIN_CONFIGS = 3
MAX_CONFIGS = 100
#: Text for streams that cannot encode the report's symbols.
ASCII_FALLBACK = {"⊥": "perp", "§": "sec. ", "–": "-", "—": "-", "×": "x", "≡": "==", "≤": "<=", "≥": ">=",
                  "‖": "||", "·": "*", "δ": "d", "θ": "theta", "α": "alpha", "β": "beta", "σ": "sigma",
                  "ξ": "xi", "η": "eta", "λ": "lambda", "Λ": "Lambda", "Σ": "Sum", "∑": "Sum", "→": "->", "…": "..."}

#: The thread-count variables of the BLAS libraries numpy and scipy load (OpenBLAS, its
#: OpenMP build, MKL, BLIS).  See :func:`limit_blas_threads`.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                         "BLIS_NUM_THREADS")


def limit_blas_threads(environ=None, modules=None) -> bool:
    """Single-threaded BLAS for the command line, unless the user chose otherwise.

    symcal's numeric work is many small matrices (closure Jacobians of 18–36 rows,
    identification matrices of a few hundred): a threaded BLAS splits each SVD or
    solve over the cores and its threads spin between calls.  With the default
    numpy wheel (threaded OpenBLAS) one ``symcal analyze 6-UPS`` spent about 5 s of
    CPU in small SVDs instead of 0.24 s on a 2-core machine.  The numbers do not
    depend on the thread count (the golden reports are byte-identical with 1 and 2
    threads; README, Performance).

    Sets every variable of :data:`BLAS_THREAD_VARIABLES` to ``"1"`` when none of them
    is set (a value the user set is never overridden: then none is touched) and numpy
    is not imported yet (a BLAS reads them when it is loaded; once it is loaded they
    would only reach child processes, so nothing is set).  Called by :func:`main` run
    as the program only: ``import symcal`` leaves the BLAS to the caller.  Returns
    whether it set them.

    ``environ`` (default ``os.environ``) and ``modules`` (default ``sys.modules``)
    are for tests.
    """
    environ = os.environ if environ is None else environ
    modules = sys.modules if modules is None else modules
    if "numpy" in modules or any(environ.get(v) for v in BLAS_THREAD_VARIABLES):
        return False
    for v in BLAS_THREAD_VARIABLES:
        environ[v] = "1"
    return True


EPILOG = "TARGET is a built-in mechanism (3-RPS, 3-UPS&UP alias tricept, 6-UPS alias gough-stewart or hexapod, 3-PRS, 3-UPU; quote 3-UPS&UP in a shell), a catalog limb (RPS, UPS, UP, SPR, PRS, PUS, RUS, UPR, UPU) or a path to a TOML spec."


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # a negative number is a value, also with an exponent: argparse's own pattern misses '-1e-5', which
        # then read as an option ("expected one argument") instead of reaching the option's own check
        self._negative_number_matcher = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")

    def error(self, message):  # one line, exit code 2
        self.exit(2, f"symcal: error: {message}\n")


class _Progress:
    """Stage messages on stderr, with a heartbeat for long stages.

    ``mode``: ``"always"`` (a terminal, or ``--progress``), ``"late"`` (not a
    terminal: silent for the first ``after`` seconds, then every stage, and the
    stage running at that moment) or ``"off"`` (``--quiet``).  While one stage
    runs longer than ``every`` seconds, :meth:`tick` repeats it with "still
    working"."""

    def __init__(self, mode: str, after: float = PROGRESS_AFTER, every: float = PROGRESS_EVERY,
                 clock=time.perf_counter, stream=None):
        self.mode, self.after, self.every, self.clock = mode, after, every, clock
        self.stream = stream
        self.t0 = clock()
        self.last = None
        self.printed_at = None
        self.lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        return self.mode != "off"

    def _emit(self, msg: str, now: float):
        stream = self.stream or sys.stderr
        try:
            # the line and its newline in one write: sys.stderr is unbuffered (write_through, raw
            # FileIO), so print() would write them apart, and a run killed between the two (Ctrl-C:
            # the parent kills the child, then prints "symcal: interrupted") left half a line
            stream.write(f"[{now - self.t0:6.1f}s] {msg}\n")
            stream.flush()
        except (BrokenPipeError, ValueError, OSError):
            self.mode = "off"
        self.printed_at = now

    def __call__(self, msg: str):
        with self.lock:
            now = self.clock()
            self.last = msg
            if self.mode == "always" or (self.mode == "late" and now - self.t0 >= self.after):
                self._emit(msg, now)

    def tick(self):
        """Called about twice a second by the heartbeat thread."""
        with self.lock:
            if self.mode == "off" or self.last is None:
                return
            now = self.clock()
            if self.printed_at is None:
                if self.mode == "always" or now - self.t0 >= self.after:
                    self._emit(self.last, now)
            elif now - self.printed_at >= self.every:
                self._emit(f"{self.last} (still working)", now)


class _Heartbeat:
    """A daemon thread calling ``progress.tick()`` until stopped."""

    def __init__(self, progress: _Progress, period: float = 0.5):
        self.progress, self.period = progress, period
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="symcal-progress", daemon=True)

    def _run(self):
        while not self.stop.wait(self.period):
            self.progress.tick()

    def __enter__(self):
        if self.progress.enabled:
            self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join(timeout=1.0)
        return False


def _progress_mode(args) -> str:
    if getattr(args, "quiet", False):
        return "off"
    if getattr(args, "progress", False):
        return "always"
    try:
        return "always" if sys.stderr.isatty() else "late"
    except (AttributeError, ValueError):
        return "late"


def _progress_after() -> float:
    try:
        v = float(os.environ.get("SYMCAL_PROGRESS_AFTER", PROGRESS_AFTER))
    except ValueError:
        return PROGRESS_AFTER
    return v if v >= 0 else PROGRESS_AFTER


# Default wall-time budget per command (seconds); --budget-seconds overrides, 0 disables.
DEFAULT_BUDGET_SECONDS = {"analyze": 60.0, "table": 60.0, "emit": 60.0, "simulate": 600.0, "calibrate": 600.0}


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


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="symcal", description="Closed-form error models and exact identifiability for parallel manipulators.", epilog=EPILOG)
    ap.add_argument("--version", action="store_true", help="print the version")
    sub = ap.add_subparsers(dest="command", parser_class=_Parser)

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

    lst = sub.add_parser("list", help="list the built-in limbs and mechanisms")
    _add_common(lst)
    return ap


# -- serial robots (URDF) ------------------------------------------------------------------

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


def _resolve_target(args, target_text=None):
    """The command's target: a URDF (``--tip``, ``--base``, tolerances), a serial TOML spec,
    a built-in or a spec; tolerance options only for URDF files."""
    from symcal.model.specs import resolve
    from symcal.serial.urdf import ANGLE_TOL, LENGTH_TOL, load_urdf

    text = args.target if target_text is None else target_text
    tol_given = getattr(args, "angle_tol", None) is not None or getattr(args, "length_tol", None) is not None
    is_urdf = str(text).lower().endswith(".urdf")
    if tol_given and not is_urdf:
        raise SymcalError("--angle-tol and --length-tol are for URDF files (*.urdf)")
    if tol_given and args.tip is not None:
        return load_urdf(text, args.tip, args.base, ANGLE_TOL if args.angle_tol is None else args.angle_tol,
                         LENGTH_TOL if args.length_tol is None else args.length_tol)
    return resolve(text, tip=getattr(args, "tip", None), base=getattr(args, "base", None))


def _parse_target(text):
    import math

    if text is None:
        return None
    parts = text.split(",")
    try:
        v = [float(x) for x in parts]
    except ValueError:
        v = []
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise SymcalError(f"--target must be three numbers x,y,z (metres, tool frame), got {text!r}")
    return v


def _analyze_serial(args, robot, say):
    from symcal.serial.analysis import analyze_robot, format_robot_report

    if args.target_point is not None and not args.position_only:
        raise SymcalError("--target is the measured point of --position-only; add --position-only")
    for flag, on in (("--precise", args.precise), ("--no-rank", args.no_rank)):
        if on:
            raise SymcalError(f"{flag} is not available for serial robots (their report always has both numeric ranks)")
    rep = analyze_robot(robot, configs=args.configs, seed=args.seed, position_only=args.position_only,
                        target=args.target_point, timing=not args.json, progress=say, algorithm=args.algorithm)
    sys.stderr.flush()
    print(json.dumps(rep, indent=2, ensure_ascii=False) if args.json else format_robot_report(rep), flush=True)


def _cmd_analyze(args, say):
    from symcal.rank.report import build_report, format_report
    from symcal.model.specs import resolve

    if args.configs is not None and not MIN_CONFIGS <= args.configs <= MAX_CONFIGS:
        raise SymcalError(f"--configs must be between {MIN_CONFIGS} and {MAX_CONFIGS}, got {args.configs}")
    args.target_point = _parse_target(args.target_xyz)
    from symcal.serial.urdf import ANGLE_TOL, LENGTH_TOL, SerialRobot, load_urdf

    tol_given = args.angle_tol is not None or args.length_tol is not None
    if tol_given and str(args.target).lower().endswith(".urdf") and args.tip is not None:
        target = load_urdf(args.target, args.tip, args.base,
                           ANGLE_TOL if args.angle_tol is None else args.angle_tol,
                           LENGTH_TOL if args.length_tol is None else args.length_tol)
    elif tol_given and not str(args.target).lower().endswith(".urdf"):
        raise SymcalError("--angle-tol and --length-tol are for URDF files (*.urdf)")
    else:
        target = resolve(args.target, tip=args.tip, base=args.base)

    if isinstance(target, SerialRobot):
        return _analyze_serial(args, target, say)
    if args.position_only or args.target_point is not None:
        raise SymcalError("--position-only and --target are for serial robots (a .urdf target) in analyze")
    rep = build_report(target, rank=not args.no_rank, seed=args.seed, configs=args.configs,
                       precision="mp" if args.precise else "double", algorithm=args.algorithm, progress=say,
                       timing=not args.json, grow=args.configs is None)
    sys.stderr.flush()
    if args.json:
        _print(json.dumps(rep, indent=2, ensure_ascii=not _can_encode(sys.stdout, "⊥§δ")))
    else:
        _print(format_report(rep))


def _cmd_table(args, say):
    from symcal.emit.latex import render_table
    from symcal.errors import located
    from symcal.model.limbs import Limb
    from symcal.rank.report import analyze_located
    from symcal.serial.urdf import SerialRobot

    out = _check_output(args.output, args.targets)
    suffix = os.path.splitext(str(args.output))[1].lower()
    if suffix in (".pdf", ".dvi", ".ps", ".png", ".svg"):  # the text would land in a file that names a format it is not
        raise SymcalError(f"table writes LaTeX source, not {suffix[1:].upper()}: name the output .tex "
                          "(then pdflatex it; --body-only gives a fragment for \\input)")
    targets = [_resolve_target(args, t) for t in args.targets]
    if any(isinstance(t, SerialRobot) for t in targets):
        if len(targets) != 1:
            raise SymcalError("give one serial robot (a URDF with --tip, or a serial TOML spec) per table")
        if args.no_rank or args.layout is not None:
            raise SymcalError("--no-rank and --layout are for mechanisms and limbs; a serial robot's table always has "
                              "its counts")
        from symcal.emit.serial_table import render_serial_table
        from symcal.serial.analysis import analyze_robot

        rep = analyze_robot(targets[0], seed=args.seed, position_only=True, progress=say)
        return _write(out, render_serial_table(rep, body_only=args.body_only), args.output)
    if args.tip is not None or args.base is not None:
        raise SymcalError("--tip and --base are for URDF files (*.urdf)")
    if len(targets) == 1 and not isinstance(targets[0], Limb):
        mech = targets[0]
        say(f"deriving {mech.name}")
        ma = analyze_located(mech)
        tr = None
        if not args.no_rank:
            from symcal.rank.true_rank import true_rank

            with located(f"{mech.origin}: limbs" if mech.origin else ""):
                tr = true_rank(mech, seed=args.seed, analysis=ma, progress=say)
        text = render_table(ma, tr, body_only=args.body_only, layout=args.layout)
    else:
        if not all(isinstance(t, Limb) for t in targets):
            raise SymcalError("give one mechanism, or one or more limbs")
        text = render_table([analyze_located(t) for t in targets], None, body_only=args.body_only, layout=args.layout)
    _write(out, text, args.output)


def _cmd_emit(args, say):
    from symcal.emit.module import render_module
    from symcal.errors import located
    from symcal.model.limbs import Limb
    from symcal.rank.report import analyze_located
    from symcal.serial.urdf import SerialRobot

    out = _check_output(args.output, [args.target] + ([args.calibration] if args.calibration else []))
    target = _resolve_target(args)
    if isinstance(target, SerialRobot):
        return _emit_serial(args, target, out, say)
    if isinstance(target, Limb):
        raise SymcalError(f"{escape_text(args.target)} is a limb; emit needs a mechanism (e.g. 3-RPS or a spec file)")
    calibration = spec_hash = None
    if args.calibration:
        from symcal.calibration.result import legacy_fingerprints, read_calibration, spec_fingerprint

        calibration = read_calibration(args.calibration)
        spec_hash = spec_fingerprint(args.target)
        recorded = calibration.get("spec", {}).get("hash") if isinstance(calibration.get("spec"), dict) else None
        if recorded in legacy_fingerprints(args.target):  # the built-in, written before names were canonical
            spec_hash = recorded
    analyze_located(target)
    say(f"generating the module for {target.name}" + (f" calibrated by {args.calibration}" if calibration else ""))
    with located(f"{target.origin}: limbs" if target.origin else ""):
        text = render_module(target, seed=args.seed, cse=not args.no_cse, source=args.target, calibration=calibration,
                             spec_hash=spec_hash, calibration_source=args.calibration, backend=args.backend)
    _write(out, text, args.output)


def _emit_serial(args, robot, out, say):
    from symcal.emit.serial_module import render_serial_module
    from symcal.calibration.result import read_calibration, robot_fingerprint

    if args.no_cse or args.seed not in (None, 0):
        raise SymcalError("--seed and --no-cse are for mechanisms; a serial robot's module is fixed by its file")
    if args.backend != "numpy":
        raise SymcalError(f"--backend {args.backend} is for mechanisms; a serial robot's module has the numpy code only")
    calibration = None
    if args.calibration:
        calibration = read_calibration(args.calibration)
    say(f"generating the serial module for {robot.name}" + (f" calibrated by {args.calibration}" if calibration else ""))
    text = render_serial_module(robot, source=args.target, calibration=calibration,
                                spec_hash=robot_fingerprint(args.target, robot) if calibration else None,
                                calibration_source=args.calibration)
    _write(out, text, args.output)


def _mechanism(target_text, target=None):
    from symcal.model.limbs import Limb
    from symcal.model.specs import resolve

    target = resolve(target_text) if target is None else target
    if isinstance(target, Limb):
        raise SymcalError(f"{escape_text(target_text)} is a limb; this command needs a mechanism (e.g. 3-RPS or a spec file)")
    return target


def _cmd_calibrate(args, say):
    from symcal import calibration as cal

    outputs = [p for p in (args.output, args.report) if p]
    inputs = [p for p in (args.target, args.data) if p]
    for o in outputs:
        if any(_same_file(o, i) for i in inputs):
            raise SymcalError(f"refusing to overwrite the input {o!r}; choose another output path")
    if args.output and args.report and args.output == args.report:
        raise SymcalError("-o and --report name the same file")
    for o in outputs:  # before the fit, not after it
        _check_output(o, inputs)
    if args.report:
        from symcal.calibration.report import check_report_requirements

        check_report_requirements()
    if args.simulate and args.data:
        raise SymcalError("give either --data FILE or --simulate, not both")
    if not args.simulate and not args.data:
        raise SymcalError("give --data FILE (measured poses, see the README) or --simulate")
    # an option of the other mode would be ignored without a word: refused
    given = [f"--{k.replace('_', '-')}" for k in (("poses", "validation", "error_scale") if args.data else
                                                  ("validation_fraction", "length_unit")) if getattr(args, k) is not None]
    if given:
        mode, other = ("--data", "--simulate") if args.data else ("--simulate", "--data")
        raise SymcalError(f"{', '.join(given)} {'is' if len(given) == 1 else 'are'} for {other}, not {mode}"
                          + ("; with --simulate the held-out poses are --validation N" if "--validation-fraction" in given
                             else ""))
    for k, default in CALIBRATE_DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, default)
    _check_noise_options(args)
    if args.poses < 1 or args.poses > MAX_POSES:
        raise SymcalError(f"--poses must be between 1 and {MAX_POSES}, got {args.poses}")
    if args.validation < 1 or args.validation > MAX_VALIDATION:
        raise SymcalError(f"--validation must be between 1 and {MAX_VALIDATION}, got {args.validation}")
    from symcal.serial.urdf import SerialRobot

    target = _resolve_target(args)
    if args.seed is None and (args.simulate or isinstance(target, SerialRobot)):  # --data: data_seed below
        args.seed = 0
    if isinstance(target, SerialRobot):
        return _calibrate_serial(args, target, say)
    mech = _mechanism(args.target, target)
    from symcal.errors import located
    from symcal.rank.report import analyze_located

    analyze_located(mech)  # limb errors name the spec file and key
    if any(l.has_variety for l in mech.limbs) and not getattr(args, "quiet", False):
        print("symcal: note: the minimal set is minimal on a variety (conditions the closure keeps); a machine with "
              "errors leaves it, so the set is selected again at the fitted machine (see the README, 'Calibrating a "
              "machine on a variety')", file=sys.stderr)
    where = f"{mech.origin}: limbs" if mech.origin else ""
    if args.simulate:
        with located(where):
            res = cal.calibrate(mech, seed=args.seed, n_poses=args.poses, n_validation=args.validation,
                                noise_position=args.noise_position, noise_orientation=args.noise_orientation,
                                position_only=args.position_only, model=args.model, loss=args.loss, progress=say,
                                error_scale=args.error_scale, reject_outliers=args.reject_outliers)
        _calibration_outputs(args, res.fit, cal.format_result, printed=res)  # stdout: the study with the truth
        return
    from symcal.numeric.instance import build_instance
    from symcal.calibration.measurements import read_measurements

    inst = build_instance(mech, seed=args.seed or 0)  # the columns; the seed may come from the data
    prismatic = [li.limb.kinds[j - 1] == "P" for li in inst.limbs for j in li.measured]
    data = read_measurements(args.data, inst.n_measured, length_unit=args.length_unit,
                             position_only=args.position_only, prismatic=prismatic)
    for note in data.notes:
        print(f"symcal: note: {args.data}: {note}", file=sys.stderr)
    seed = cal.data_seed(mech, data, args.seed)
    if args.seed is None and seed != 0:
        print(f"symcal: note: {args.data}: seed {seed}, as its header records (simulated by symcal; "
              f"{mech.name}'s geometry is drawn from the seed)", file=sys.stderr)
    args.seed = seed
    if inst.seed != seed:
        inst = build_instance(mech, seed=seed)
    result = cal.calibrate_measurements(
        mech, data, noise_position=args.noise_position, noise_orientation=args.noise_orientation,
        validation_fraction=args.validation_fraction, reject_outliers=args.reject_outliers, loss=args.loss,
        model=args.model, seed=args.seed, instance=inst, spec_hash=cal.spec_fingerprint(args.target), progress=say)
    _calibration_outputs(args, result, cal.format_calibration)


def _check_noise_options(args):
    """``--noise-position`` and ``--noise-orientation``, refused by option name (:func:`symcal.calibration.checks.check_noise`)."""
    from symcal.calibration.checks import check_noise

    check_noise("--noise-position", args.noise_position)
    check_noise("--noise-orientation", args.noise_orientation)


def _calibration_outputs(args, result, format_result, printed=None):
    """calibration.json (``-o``) and the HTML report (``--report``) of a calibration ``result`` of a
    mechanism or a serial robot, and on stdout (JSON or readable, ``format_result``) ``printed``
    (default ``result``; a simulated study prints itself, with the truth)."""
    from symcal.calibration.result import write_json

    for warning in result.metrics.get("warnings", []):
        print(f"symcal: warning: {warning}", file=sys.stderr)
    if args.output:
        write_json(args.output, result.to_json())
        print(f"wrote {args.output}", file=sys.stderr)
    if args.report:
        from symcal.calibration.report import render_report

        _write(args.report, render_report(result))
    sys.stderr.flush()
    shown = result if printed is None else printed
    _print(json.dumps(shown.to_json(), indent=2, ensure_ascii=not _can_encode(sys.stdout, "⊥§δ")) if args.json
           else format_result(shown))


def _calibrate_serial(args, robot, say):
    from symcal import calibration as sc
    from symcal.calibration.measurements import read_measurements

    if args.model != "minimal":
        raise SymcalError("--model eq18 is for mechanisms; a serial robot is calibrated on its certified minimal set")
    spec_hash = sc.robot_fingerprint(args.target, robot)
    if args.simulate:
        sim, truth = sc.simulate_serial(robot, args.poses + args.validation, seed=args.seed,
                                        noise_position=args.noise_position, noise_orientation=args.noise_orientation,
                                        position_only=args.position_only, progress=say,
                                        error_scale=args.error_scale)
        data, fraction = sim, args.validation / (args.poses + args.validation)
    else:
        data = read_measurements(args.data, robot.n, length_unit=args.length_unit, position_only=args.position_only,
                                 prismatic=[k == "P" for k in robot.joints])
        for note in data.notes:
            print(f"symcal: note: {args.data}: {note}", file=sys.stderr)
        fraction = args.validation_fraction
    result = sc.calibrate_serial(robot, data, noise_position=args.noise_position,
                                 noise_orientation=args.noise_orientation, validation_fraction=fraction,
                                 loss=args.loss, seed=args.seed, spec_hash=spec_hash, progress=say,
                                 reject_outliers=args.reject_outliers)
    _calibration_outputs(args, result, sc.format_serial_calibration)


def _simulate_serial(args, robot, say):
    from symcal import calibration as sc
    from symcal.calibration.result import write_json
    from symcal.calibration.measurements import format_measurements

    data, truth = sc.simulate_serial(robot, args.poses, seed=args.seed, noise_position=args.noise_position,
                                     noise_orientation=args.noise_orientation, position_only=args.position_only,
                                     pose_selection=args.selection, progress=say, error_scale=args.error_scale)
    truth["spec_hash"] = sc.robot_fingerprint(args.target, robot)
    comments = [f"simulated by symcal for serial robot {robot.name} ({robot.base} -> {robot.tip}; seed {args.seed}, "
                f"{args.selection} pose selection)",
                f"noise per axis: position {args.noise_position:g} m"
                + ("" if args.position_only else f", orientation {args.noise_orientation:g} rad"),
                "readings q1..q%d = joints %s (rad or m), measured point x y z (m) in the tracker frame"
                % (robot.n, ", ".join(robot.joint_names))
                + ("" if args.position_only else ", orientation quaternion qw qx qy qz (scalar first)")]
    _write(args.output, format_measurements(data, comments))
    write_json(args.truth, truth)
    print(f"wrote {args.truth}", file=sys.stderr)


def _cmd_simulate(args, say):
    from symcal import calibration as cal
    from symcal.calibration.measurements import format_measurements, simulated_comment

    if args.poses < 1 or args.poses > MAX_POSES + MAX_VALIDATION:
        raise SymcalError(f"--poses must be between 1 and {MAX_POSES + MAX_VALIDATION}, got {args.poses}")
    _check_noise_options(args)
    if args.output == args.truth or _same_file(args.output, args.target) or _same_file(args.truth, args.target):
        raise SymcalError("-o, --truth and the spec must be three different files")
    for o in (args.output, args.truth):  # before the simulation, not between the two files
        _check_output(o, [args.target])
    from symcal.serial.urdf import SerialRobot

    target = _resolve_target(args)
    if isinstance(target, SerialRobot):
        return _simulate_serial(args, target, say)
    mech = _mechanism(args.target, target)
    data, truth = cal.simulate_measurements(mech, args.poses, seed=args.seed, noise_position=args.noise_position,
                                            noise_orientation=args.noise_orientation, position_only=args.position_only,
                                            pose_selection=args.selection, progress=say,
                                            error_scale=args.error_scale)
    truth["spec_hash"] = cal.spec_fingerprint(args.target)
    comments = [simulated_comment(mech.name, args.seed, args.selection),
                f"noise per axis: position {args.noise_position:g} m"
                + ("" if args.position_only else f", orientation {args.noise_orientation:g} rad"),
                "readings q1..qf (m or rad), measured point x y z (m) in the tracker frame"
                + ("" if args.position_only else ", orientation quaternion qw qx qy qz (scalar first)")]
    _write(args.output, format_measurements(data, comments))
    cal.write_json(args.truth, truth)
    print(f"wrote {args.truth}", file=sys.stderr)


def _cmd_list(args, say):
    from symcal.model.limbs import CATALOG
    from symcal.model.mechanisms import ALIASES, MECHANISMS

    lines = ["limbs:"]
    for k, e in CATALOG.items():
        act = f"actuated {e.actuated}" if e.actuated else "passive"
        lines.append(f"  {k:<4} {act:<11} {', '.join(e.conditions)}  [{e.source}]")
    lines.append("mechanisms:")
    for k, parts in MECHANISMS.items():
        alias = [a.lower() for a, v in ALIASES.items() if v == k]
        if isinstance(parts, dict):  # beyond the paper's family (issue 15)
            desc = " + ".join(f"{d['copies']}x{d['name']}" + (f" held {', '.join(d['held'])}" if d.get("held") else "")
                              for d in parts["limbs"])
            desc += "".join([f", motion {parts['motion']}" if parts.get("motion") else "",
                             ", overconstrained" if parts.get("overconstrained") else ""])
        else:
            desc = " + ".join(f"{c}x{n}" for n, c, _ in parts)
        lines.append(f"  {k:<9} " + desc + (f"  (alias {', '.join(alias)})" if alias else ""))
    _print("\n".join(lines))


# ---------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------

def _can_encode(stream, text: str) -> bool:
    enc = getattr(stream, "encoding", None) or "ascii"
    try:
        text.encode(enc)
    except (UnicodeEncodeError, LookupError):
        return False
    return True


def _ascii(text: str) -> str:
    """``text`` for a stream that cannot encode it: symbols spelled in ASCII,
    anything else backslash-escaped."""
    for k, v in ASCII_FALLBACK.items():
        text = text.replace(k, v)
    return text.encode("ascii", "backslashreplace").decode("ascii")


def _print(text: str, stream=None):
    stream = stream or sys.stdout
    if not _can_encode(stream, text):
        text = _ascii(text)
    print(text, file=stream, flush=True)


def _say_error(msg: str):
    _print(f"symcal: error: {msg}", sys.stderr)


def _same_file(a: str, b: str) -> bool:
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)  # also hard links and symlinks
        return os.path.realpath(a) == os.path.realpath(b)
    except (OSError, ValueError):
        return False


def _check_output(path: str, inputs) -> str:
    """Refuse an output path that is one of the inputs, a directory, or in a directory that
    does not exist or cannot be written (checked before the work, not after it); return
    the path to write (symbolic links resolved, so that the link is kept)."""
    shown = escape_text(path)
    if not path:
        raise SymcalError("the output path is empty")
    for t in inputs:
        if isinstance(t, str) and t and _same_file(path, t):
            raise SymcalError(f"output {shown} is the input {escape_text(t)}; choose another output file")
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except (OSError, ValueError) as exc:
        raise SymcalError(f"cannot write {shown}: {getattr(exc, 'strerror', None) or exc}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise SymcalError(f"cannot write {shown}: it is a directory")
    if st is None or stat.S_ISREG(st.st_mode):  # written as a temporary file in its directory, then renamed
        directory = os.path.dirname(os.path.realpath(path))
        if not os.path.isdir(directory):
            raise SymcalError(f"cannot write {shown}: the directory {escape_text(directory)} does not exist")
        if not os.access(directory, os.W_OK | os.X_OK):
            raise SymcalError(f"cannot write {shown}: the directory {escape_text(directory)} is not writable")
    return os.path.realpath(path) if st is not None and stat.S_ISREG(st.st_mode) else path


def _write(path: str, text: str, shown_path: str | None = None):
    """Write ``text`` to ``path`` atomically: a temporary file in the same
    directory, then :func:`os.replace` (a reader never sees half a file; a
    failed run leaves the old file).  A FIFO or device is written directly."""
    shown = escape_text(shown_path if shown_path is not None else path)
    data = text.encode("utf-8")
    try:
        try:
            st = os.stat(path)
        except FileNotFoundError:
            st = None
        if st is not None and not stat.S_ISREG(st.st_mode):
            with open(path, "wb") as fh:
                fh.write(data)
        else:
            directory = os.path.dirname(os.path.abspath(path))
            fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=directory)
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())
                if st is not None:
                    mode = stat.S_IMODE(st.st_mode)
                else:
                    umask = os.umask(0)
                    os.umask(umask)
                    mode = 0o666 & ~umask
                os.chmod(tmp, mode)
                os.replace(tmp, path)
            except BaseException:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
                raise
    except (OSError, ValueError) as exc:
        raise SymcalError(f"cannot write {shown}: {getattr(exc, 'strerror', None) or exc}") from None
    _print(f"wrote {shown}", sys.stderr)


def _quiet_exit_on_broken_pipe() -> int:
    """stdout's reader went away: send further output to /dev/null and exit
    quietly with 128 + SIGPIPE, as coreutils do."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    return 141


COMMANDS = {"analyze": _cmd_analyze, "table": _cmd_table, "emit": _cmd_emit, "calibrate": _cmd_calibrate, "simulate": _cmd_simulate,
            "list": _cmd_list}


def main(argv=None) -> int:
    if argv is None:  # run as the program (not main([...]) from Python): before numpy is imported
        limit_blas_threads()
        gc.freeze()  # the imported modules' objects are never garbage: collections skip them
    for stream in (sys.stdout, sys.stderr):  # never fail on a character the stream cannot encode
        try:
            if not _can_encode(stream, "⊥§δ"):
                stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError):
            pass
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except BrokenPipeError:
        return _quiet_exit_on_broken_pipe()
    try:
        if args.version:
            from symcal.version import symcal_version

            _print(symcal_version())
            return 0
        if not args.command:
            ap.print_help()
            return 2
    except BrokenPipeError:
        return _quiet_exit_on_broken_pipe()
    say = _Progress(_progress_mode(args), after=_progress_after())
    import symcal.resources as resources

    seconds = args.budget_seconds
    if seconds is None:
        seconds = DEFAULT_BUDGET_SECONDS.get(args.command, 60.0)
    seconds = seconds or None  # 0: no limit
    # Run as the program (argv None): the command runs in a child process that the
    # parent can stop at once (Ctrl-C, budget), even inside a long C call.
    isolated = argv is None and resources.can_isolate()

    def run() -> int:
        try:
            with resources.guard(seconds=seconds, memory_bytes=None if isolated else args.budget_memory,
                                 progress=say, watchdog=not isolated), _Heartbeat(say):
                COMMANDS[args.command](args, say)
            sys.stdout.flush()
        except BrokenPipeError:
            return _quiet_exit_on_broken_pipe()
        except SymcalError as exc:
            if args.debug:
                raise
            _say_error(escape_text(" ".join(str(exc).split())))
            return 2
        except KeyboardInterrupt:
            print("symcal: interrupted", file=sys.stderr)
            return 130
        except MemoryError:
            if args.debug:
                raise
            _say_error(resources.memory_error_message())
            return 2
        except Exception as exc:  # a bug in symcal: still one line, the traceback with --debug
            if args.debug:
                raise
            _print(f"symcal: internal error: {type(exc).__name__}: {escape_text(' '.join(str(exc).split()))} "
                   f"(rerun with --debug and report it)", sys.stderr)
            return 1
        return 0

    if isolated:
        return resources.run_isolated(run, seconds=seconds, memory_bytes=args.budget_memory)
    return run()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
