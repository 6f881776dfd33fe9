"""``symcal emit TARGET -o FILE``: the standalone numeric module of a mechanism or of a serial robot
(:mod:`symcal.emit`), calibrated with ``--calibration``."""

from __future__ import annotations


from symcal import calibration
from symcal.cli.common import check_output, load_target, write
from symcal.errors import SymcalError, escape_text


def run(args, say):
    from symcal.targets import kind

    out = check_output(args.output, [args.target] + ([args.calibration] if args.calibration else []))
    target = load_target(args)
    return BY_KIND[kind(target)](args, target, out, say)


def _emit_limb(args, limb, out, say):
    raise SymcalError(f"{escape_text(args.target)} is a limb; emit needs a mechanism (e.g. 3-RPS or a spec file)")


def _emit_mechanism(args, target, out, say):
    from symcal.calibration import legacy_fingerprints
    from symcal.emit.module import render_module
    from symcal.errors import located
    from symcal.rank.report import analyze_located

    cal = spec_hash = None
    if args.calibration:
        cal = calibration.read_calibration(args.calibration)
        spec_hash = calibration.spec_fingerprint(args.target)
        recorded = cal.get("spec", {}).get("hash") if isinstance(cal.get("spec"), dict) else None
        if recorded in legacy_fingerprints(args.target):  # the built-in, written before names were canonical
            spec_hash = recorded
    analyze_located(target)
    say(f"generating the module for {target.name}" + (f" calibrated by {args.calibration}" if cal else ""))
    with located(f"{target.origin}: limbs" if target.origin else ""):
        text = render_module(target, seed=args.seed, cse=not args.no_cse, source=args.target, calibration=cal,
                             spec_hash=spec_hash, calibration_source=args.calibration, backend=args.backend)
    write(out, text, args.output)


def _emit_serial(args, robot, out, say):
    from symcal.emit.serial_module import render_serial_module

    if args.no_cse or args.seed not in (None, 0):
        raise SymcalError("--seed and --no-cse are for mechanisms; a serial robot's module is fixed by its file")
    if args.backend != "numpy":
        raise SymcalError(f"--backend {args.backend} is for mechanisms; a serial robot's module has the numpy code only")
    cal = None
    if args.calibration:
        cal = calibration.read_calibration(args.calibration)
    say(f"generating the serial module for {robot.name}" + (f" calibrated by {args.calibration}" if cal else ""))
    text = render_serial_module(robot, source=args.target, calibration=cal,
                                spec_hash=calibration.robot_fingerprint(args.target, robot) if cal else None,
                                calibration_source=args.calibration)
    write(out, text, args.output)


#: The module of each kind of target (:func:`symcal.targets.kind`).
BY_KIND = {"mechanism": _emit_mechanism, "limb": _emit_limb, "serial": _emit_serial}
