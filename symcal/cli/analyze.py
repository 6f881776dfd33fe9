"""``symcal analyze TARGET``: the analysis report of a mechanism or limb (the paper's counts and the
true rank), or of a serial robot; readable text or ``--json``."""

from __future__ import annotations

import json
import math
import sys

from symcal.cli.common import can_encode, load_target, print_text
from symcal.errors import SymcalError
from symcal.rank.settings import MAX_CONFIGS, MIN_CONFIGS


def _parse_target(text):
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


def run(args, say):
    from symcal.targets import kind

    if args.configs is not None and not MIN_CONFIGS <= args.configs <= MAX_CONFIGS:
        raise SymcalError(f"--configs must be between {MIN_CONFIGS} and {MAX_CONFIGS}, got {args.configs}")
    args.target_point = _parse_target(args.target_xyz)
    target = load_target(args)
    return BY_KIND[kind(target)](args, target, say)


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


def _analyze_mechanism(args, target, say):
    """A mechanism or a limb: :func:`symcal.rank.report.build_report`."""
    from symcal.rank.report import build_report, format_report

    if args.position_only or args.target_point is not None:
        raise SymcalError("--position-only and --target are for serial robots (a .urdf target) in analyze")
    rep = build_report(target, rank=not args.no_rank, seed=args.seed, configs=args.configs,
                       precision="mp" if args.precise else "double", algorithm=args.algorithm, progress=say,
                       timing=not args.json, grow=args.configs is None)
    sys.stderr.flush()
    if args.json:
        print_text(json.dumps(rep, indent=2, ensure_ascii=not can_encode(sys.stdout, "⊥§δ")))
    else:
        print_text(format_report(rep))


#: The analysis of each kind of target (:func:`symcal.targets.kind`).
BY_KIND = {"mechanism": _analyze_mechanism, "limb": _analyze_mechanism, "serial": _analyze_serial}
