"""Command line: argument parsing and printing only.

Every :class:`~symcal.errors.SymcalError` becomes one line on stderr and exit
code 2 (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from .errors import SymcalError

EPILOG = "TARGET is a built-in mechanism (3-RPS, 3-UPS&UP/tricept, 6-UPS, 3-PRS, 3-UPU), a catalog limb (RPS, UPS, UP, SPR, PRS, PUS, UPR, UPU) or a path to a TOML spec."


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        self.exit(2, f"symcal: error: {message}\n")


class _Progress:
    """Stage messages on stderr when it is a terminal (or with --progress)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.t0 = time.perf_counter()

    def __call__(self, msg: str):
        if self.enabled:
            print(f"[{time.perf_counter() - self.t0:6.1f}s] {msg}", file=sys.stderr, flush=True)


def _add_common(p):
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--progress", action="store_true", help="print progress on stderr even when it is not a terminal")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="symcal", description="Closed-form error models and exact identifiability for parallel manipulators.", epilog=EPILOG)
    ap.add_argument("--version", action="store_true", help="print the version")
    sub = ap.add_subparsers(dest="command", parser_class=_Parser)

    a = sub.add_parser("analyze", help="minimal error model, wrenches, Eq. 13 test, counts and the true rank", epilog=EPILOG)
    a.add_argument("target")
    a.add_argument("--json", action="store_true", help="print the JSON report")
    a.add_argument("--seed", type=int, default=0, help="numeric instance for the rank check (default 0)")
    a.add_argument("--configs", type=int, default=20, help="sampled configurations for the rank (default 20)")
    a.add_argument("--precise", action="store_true", help="also compute the singular-value gap in 50-digit arithmetic")
    a.add_argument("--no-rank", action="store_true", help="skip the rank over the motion (paper's analysis only)")
    a.add_argument("--algorithm", choices=["forward", "backward"], default="forward", help="§2.2 redundancy pass")
    _add_common(a)

    t = sub.add_parser("table", help="LaTeX table like the paper's Table 1", epilog=EPILOG)
    t.add_argument("targets", nargs="+")
    t.add_argument("-o", "--output", required=True)
    t.add_argument("--body-only", action="store_true", help="only the table, for \\input")
    t.add_argument("--no-rank", action="store_true", help="do not mark dependent parameters (no rank check)")
    t.add_argument("--seed", type=int, default=0)
    _add_common(t)

    e = sub.add_parser("emit", help="standalone numeric Python module (numpy only)", epilog=EPILOG)
    e.add_argument("target")
    e.add_argument("-o", "--output", required=True)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--no-cse", action="store_true")
    _add_common(e)

    c = sub.add_parser("calibrate", help="identify machine, measurement frame and probe from measured poses (or --simulate)",
                       epilog=EPILOG + " Data format: see the README (q1..qf, x, y, z [, qw, qx, qy, qz]).")
    c.add_argument("target")
    c.add_argument("--data", metavar="CSV", help="measured poses (header q1..qf,x,y,z[,qw,qx,qy,qz]; '#' comments)")
    c.add_argument("-o", "--output", metavar="JSON", help="write calibration.json here")
    c.add_argument("--report", metavar="HTML", help="write a self-contained HTML report here")
    c.add_argument("--simulate", action="store_true", help="simulated study: draw a true machine, measure it, calibrate")
    c.add_argument("--seed", type=int, default=0, help="numeric instance (random geometry); with --simulate also the truth (default 0)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument("--model", choices=["minimal", "eq18"], default="minimal", help="truly minimal set or the paper's Eq. 18 set")
    c.add_argument("--position-only", action="store_true", help="use the measured points only (no orientation)")
    c.add_argument("--validation-fraction", type=float, default=0.2, help="share of the poses held out, 0..0.5 (default 0.2)")
    c.add_argument("--reject-outliers", action="store_true", help="exclude the flagged outlier poses and fit again")
    c.add_argument("--loss", choices=["linear", "soft_l1", "huber", "cauchy"], default="linear", help="least-squares loss (default linear)")
    c.add_argument("--length-unit", choices=["m", "mm"], default="m", help="unit of the lengths in the data file (default m)")
    c.add_argument("--noise-position", type=float, default=1e-5, help="stated per-axis position noise, m (default 1e-5)")
    c.add_argument("--noise-orientation", type=float, default=2e-6, help="stated per-axis orientation noise, rad (default 2e-6)")
    c.add_argument("--poses", type=int, default=40, help="--simulate: measurement poses, 1..500 (default 40)")
    c.add_argument("--validation", type=int, default=20, help="--simulate: held-out poses, 1..500 (default 20)")
    _add_common(c)

    sm = sub.add_parser("simulate", help="rehearsal data: a true machine measured by a tracker, written as CSV", epilog=EPILOG)
    sm.add_argument("target")
    sm.add_argument("--poses", type=int, default=60, help="poses, 1..1000 (default 60)")
    sm.add_argument("--seed", type=int, default=0, help="instance, true machine, poses and noise (default 0)")
    sm.add_argument("--noise-position", type=float, default=1e-5, help="per-axis position noise, m (default 1e-5)")
    sm.add_argument("--noise-orientation", type=float, default=2e-6, help="per-axis orientation noise, rad (default 2e-6)")
    sm.add_argument("--position-only", action="store_true", help="write positions only (no quaternion columns)")
    sm.add_argument("--selection", choices=["greedy", "random"], default="greedy", help="pose selection (default greedy D-optimal)")
    sm.add_argument("-o", "--output", required=True, metavar="CSV", help="data file to write")
    sm.add_argument("--truth", required=True, metavar="JSON", help="write the true machine here")
    _add_common(sm)

    lst = sub.add_parser("list", help="list the built-in limbs and mechanisms")
    _add_common(lst)
    return ap


def _cmd_analyze(args, say):
    from .report import build_report, format_report
    from .specs import resolve

    if args.configs < 3 or args.configs > 500:
        raise SymcalError(f"--configs must be between 3 and 500, got {args.configs}")
    target = resolve(args.target)
    rep = build_report(target, rank=not args.no_rank, seed=args.seed, configs=args.configs,
                       precision="mp" if args.precise else "double", algorithm=args.algorithm, progress=say,
                       timing=not args.json)
    sys.stderr.flush()
    print(json.dumps(rep, indent=2, ensure_ascii=False) if args.json else format_report(rep), flush=True)


def _cmd_table(args, say):
    from .emit.latex import render_table
    from .identifiability import analyze_limb, analyze_mechanism
    from .limbs import Limb
    from .specs import resolve

    targets = [resolve(t) for t in args.targets]
    if len(targets) == 1 and not isinstance(targets[0], Limb):
        mech = targets[0]
        say(f"deriving {mech.name}")
        tr = None
        if not args.no_rank:
            from .rank import true_rank

            tr = true_rank(mech, seed=args.seed, progress=say)
        text = render_table(analyze_mechanism(mech), tr, body_only=args.body_only)
    else:
        if not all(isinstance(t, Limb) for t in targets):
            raise SymcalError("give one mechanism, or one or more limbs")
        text = render_table([analyze_limb(t) for t in targets], None, body_only=args.body_only)
    _write(args.output, text)


def _cmd_emit(args, say):
    from .emit.module import render_module
    from .limbs import Limb
    from .specs import resolve

    target = resolve(args.target)
    if isinstance(target, Limb):
        raise SymcalError(f"{args.target} is a limb; emit needs a mechanism (e.g. 3-RPS or a spec file)")
    say(f"generating the module for {target.name}")
    _write(args.output, render_module(target, seed=args.seed, cse=not args.no_cse, source=args.target))


def _mechanism(target_text):
    from .limbs import Limb
    from .specs import resolve

    target = resolve(target_text)
    if isinstance(target, Limb):
        raise SymcalError(f"{target_text} is a limb; this command needs a mechanism (e.g. 3-RPS or a spec file)")
    return target


def _same_file(a, b) -> bool:
    import os

    try:
        return os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b)
    except OSError:
        return False


def _cmd_calibrate(args, say):
    from . import calibration as cal

    outputs = [p for p in (args.output, args.report) if p]
    inputs = [p for p in (args.target, args.data) if p]
    for o in outputs:
        if any(_same_file(o, i) for i in inputs):
            raise SymcalError(f"refusing to overwrite the input {o!r}; choose another output path")
    if args.output and args.report and args.output == args.report:
        raise SymcalError("-o and --report name the same file")
    if args.simulate and args.data:
        raise SymcalError("give either --data FILE or --simulate, not both")
    if not args.simulate and not args.data:
        raise SymcalError("give --data FILE (measured poses, see the README) or --simulate")
    if args.poses < 1 or args.poses > cal.MAX_POSES:
        raise SymcalError(f"--poses must be between 1 and {cal.MAX_POSES}, got {args.poses}")
    if args.validation < 1 or args.validation > cal.MAX_VALIDATION:
        raise SymcalError(f"--validation must be between 1 and {cal.MAX_VALIDATION}, got {args.validation}")
    mech = _mechanism(args.target)
    if args.simulate:
        res = cal.calibrate(mech, seed=args.seed, n_poses=args.poses, n_validation=args.validation,
                            noise_position=args.noise_position, noise_orientation=args.noise_orientation,
                            position_only=args.position_only, model=args.model, loss=args.loss, progress=say)
        if args.output:
            cal.write_json(args.output, res.calibration)
            print(f"wrote {args.output}", file=sys.stderr)
        sys.stderr.flush()
        print(json.dumps(res.to_json(), indent=2, ensure_ascii=False) if args.json else cal.format_result(res), flush=True)
        return
    from .geometry import build_instance
    from .measurements import read_measurements

    inst = build_instance(mech, seed=args.seed)
    prismatic = [li.limb.kinds[j - 1] == "P" for li in inst.limbs for j in li.measured]
    data = read_measurements(args.data, inst.n_measured, length_unit=args.length_unit,
                             position_only=args.position_only, prismatic=prismatic)
    for note in data.notes:
        print(f"symcal: note: {args.data}: {note}", file=sys.stderr)
    result = cal.calibrate_measurements(
        mech, data, noise_position=args.noise_position, noise_orientation=args.noise_orientation,
        validation_fraction=args.validation_fraction, reject_outliers=args.reject_outliers, loss=args.loss,
        model=args.model, seed=args.seed, instance=inst, spec_hash=cal.spec_fingerprint(args.target), progress=say)
    if args.output:
        cal.write_json(args.output, result.to_json())
        print(f"wrote {args.output}", file=sys.stderr)
    if args.report:
        from .calibration_report import render_report

        _write(args.report, render_report(result))
    sys.stderr.flush()
    print(json.dumps(result.to_json(), indent=2, ensure_ascii=False) if args.json else cal.format_calibration(result),
          flush=True)


def _cmd_simulate(args, say):
    from . import calibration as cal
    from .measurements import format_measurements

    if args.poses < 1 or args.poses > cal.MAX_POSES + cal.MAX_VALIDATION:
        raise SymcalError(f"--poses must be between 1 and {cal.MAX_POSES + cal.MAX_VALIDATION}, got {args.poses}")
    if args.output == args.truth or _same_file(args.output, args.target) or _same_file(args.truth, args.target):
        raise SymcalError("-o, --truth and the spec must be three different files")
    mech = _mechanism(args.target)
    data, truth = cal.simulate_measurements(mech, args.poses, seed=args.seed, noise_position=args.noise_position,
                                            noise_orientation=args.noise_orientation, position_only=args.position_only,
                                            pose_selection=args.selection, progress=say)
    truth["spec_hash"] = cal.spec_fingerprint(args.target)
    comments = [f"simulated by symcal for {mech.name} (seed {args.seed}, {args.selection} pose selection)",
                f"noise per axis: position {args.noise_position:g} m"
                + ("" if args.position_only else f", orientation {args.noise_orientation:g} rad"),
                "readings q1..qf (m or rad), measured point x y z (m) in the tracker frame"
                + ("" if args.position_only else ", orientation quaternion qw qx qy qz (scalar first)")]
    _write(args.output, format_measurements(data, comments))
    cal.write_json(args.truth, truth)
    print(f"wrote {args.truth}", file=sys.stderr)


def _cmd_list(args, say):
    from .limbs import CATALOG
    from .mechanisms import ALIASES, MECHANISMS

    print("limbs:")
    for k, e in CATALOG.items():
        act = f"actuated {e.actuated}" if e.actuated else "passive"
        print(f"  {k:<4} {act:<11} {', '.join(e.conditions)}  [{e.source}]")
    print("mechanisms:")
    for k, parts in MECHANISMS.items():
        alias = [a.lower() for a, v in ALIASES.items() if v == k]
        print(f"  {k:<9} " + " + ".join(f"{c}x{n}" for n, c, _ in parts) + (f"  (alias {', '.join(alias)})" if alias else ""))


def _write(path: str, text: str):
    try:
        with open(path, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
    except OSError as exc:
        raise SymcalError(f"cannot write {path}: {exc.strerror}") from None
    print(f"wrote {path}", file=sys.stderr)


COMMANDS = {"analyze": _cmd_analyze, "table": _cmd_table, "emit": _cmd_emit, "calibrate": _cmd_calibrate, "simulate": _cmd_simulate,
            "list": _cmd_list}


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.version:
        from .report import symcal_version

        print(symcal_version())
        return 0
    if not args.command:
        ap.print_help()
        return 2
    say = _Progress(args.progress or sys.stderr.isatty())
    try:
        COMMANDS[args.command](args, say)
    except SymcalError as exc:
        if args.debug:
            raise
        msg = " ".join(str(exc).split())
        print(f"symcal: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("symcal: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug in symcal: still one line, the traceback with --debug
        if args.debug:
            raise
        print(f"symcal: internal error: {type(exc).__name__}: {' '.join(str(exc).split())} (rerun with --debug and report it)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
