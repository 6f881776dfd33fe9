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
    p.add_argument("--budget-seconds", type=_budget_seconds, default=60.0, metavar="S",
                   help="stop with exit code 2 after S seconds of wall time (default 60; 0: no limit)")
    p.add_argument("--budget-memory", type=_budget_bytes, default=2 << 30, metavar="SIZE",
                   help="stop with exit code 2 past SIZE resident memory, e.g. 2G, 512M (default 2G; 0: no limit)")


def _budget_seconds(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number of seconds >= 0, got {text!r}")
    return v or None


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

    c = sub.add_parser("calibrate", help="simulated calibration: true errors, pose selection, identification, validation", epilog=EPILOG)
    c.add_argument("target")
    c.add_argument("--simulate", action="store_true", help="simulate the measurements (required: no measurement import yet)")
    c.add_argument("--seed", type=int, default=0, help="instance, true errors, poses and noise (default 0)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument("--model", choices=["minimal", "eq18"], default="minimal", help="truly minimal set or the paper's Eq. 18 set")
    c.add_argument("--position-only", action="store_true", help="measure the platform point only (no orientation)")
    c.add_argument("--poses", type=int, default=40, help="measurement poses (default 40)")
    c.add_argument("--validation", type=int, default=20, help="held-out poses (default 20)")
    _add_common(c)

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


def _cmd_calibrate(args, say):
    from .calibrate import calibrate, format_result
    from .limbs import Limb
    from .specs import resolve

    if not args.simulate:
        raise SymcalError("only --simulate is supported (no measurement import yet)")
    target = resolve(args.target)
    if isinstance(target, Limb):
        raise SymcalError(f"{args.target} is a limb; calibrate needs a mechanism (e.g. 3-RPS or a spec file)")
    res = calibrate(target, seed=args.seed, n_poses=args.poses, n_validation=args.validation,
                    position_only=args.position_only, model=args.model, progress=say)
    sys.stderr.flush()
    print(json.dumps(res.to_json(), indent=2, ensure_ascii=False) if args.json else format_result(res), flush=True)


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


COMMANDS = {"analyze": _cmd_analyze, "table": _cmd_table, "emit": _cmd_emit, "calibrate": _cmd_calibrate, "list": _cmd_list}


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
    from . import resources

    # Run as the program (argv None): the command runs in a child process that the
    # parent can stop at once (Ctrl-C, budget), even inside a long C call.
    isolated = argv is None and resources.can_isolate()

    def run() -> int:
        try:
            with resources.guard(seconds=args.budget_seconds, memory_bytes=None if isolated else args.budget_memory,
                                 progress=say, watchdog=not isolated):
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

    if isolated:
        return resources.run_isolated(run, seconds=args.budget_seconds, memory_bytes=args.budget_memory)
    return run()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
