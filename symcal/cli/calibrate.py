"""``symcal calibrate TARGET (--data CSV | --simulate)``: identify the machine, the measurement frame
and the probe from measured poses (or a simulated study), through :mod:`symcal.calibration`;
calibration.json (``-o``), the HTML report (``--report``) and the result on stdout."""

from __future__ import annotations

import json
import sys

from symcal import calibration
from symcal.calibration.settings import MAX_POSES, MAX_VALIDATION
from symcal.cli.common import (can_encode, check_noise_options, check_output, load_target, mechanism, print_text, same_file,
                               write)
from symcal.errors import SymcalError

#: Defaults of the calibrate options that belong to one mode (``--data`` or ``--simulate``): None on
#: the command line means "not given", so that an option of the other mode is refused, not ignored.
CALIBRATE_DEFAULTS = {"validation_fraction": 0.2, "length_unit": "m", "poses": 40, "validation": 20, "error_scale": 1.0}


def run(args, say):
    from symcal.targets import kind

    _check_files(args)
    _check_mode(args)
    target = load_target(args)
    return BY_KIND[kind(target)](args, target, say)


def _check_files(args):
    """The output files, refused before the fit (not after it)."""
    outputs = [p for p in (args.output, args.report) if p]
    inputs = [p for p in (args.target, args.data) if p]
    for o in outputs:
        if any(same_file(o, i) for i in inputs):
            raise SymcalError(f"refusing to overwrite the input {o!r}; choose another output path")
    if args.output and args.report and args.output == args.report:
        raise SymcalError("-o and --report name the same file")
    for o in outputs:  # before the fit, not after it
        check_output(o, inputs)
    if args.report:
        from symcal.emit.report import check_report_requirements

        check_report_requirements()


def _check_mode(args):
    """``--data`` or ``--simulate``, the options of that mode (defaults filled in) and their bounds."""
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
    check_noise_options(args)
    if args.poses < 1 or args.poses > MAX_POSES:
        raise SymcalError(f"--poses must be between 1 and {MAX_POSES}, got {args.poses}")
    if args.validation < 1 or args.validation > MAX_VALIDATION:
        raise SymcalError(f"--validation must be between 1 and {MAX_VALIDATION}, got {args.validation}")


def _calibrate_mechanism(args, target, say):
    """A mechanism (a limb is refused): the simulated study or the fit to ``--data``."""
    from symcal.errors import located
    from symcal.rank.report import analyze_located

    if args.seed is None and args.simulate:  # --data: data_seed in _calibrate_data
        args.seed = 0
    mech = mechanism(args.target, target)
    analyze_located(mech)  # limb errors name the spec file and key
    if any(l.has_variety for l in mech.limbs) and not getattr(args, "quiet", False):
        print("symcal: note: the minimal set is minimal on a variety (conditions the closure keeps); a machine with "
              "errors leaves it, so the set is selected again at the fitted machine (see the README, 'Calibrating a "
              "machine on a variety')", file=sys.stderr)
    if not args.simulate:
        return _calibrate_data(args, mech, say)
    with located(f"{mech.origin}: limbs" if mech.origin else ""):
        res = calibration.calibrate(mech, seed=args.seed, n_poses=args.poses, n_validation=args.validation,
                                    noise_position=args.noise_position, noise_orientation=args.noise_orientation,
                                    position_only=args.position_only, model=args.model, loss=args.loss, progress=say,
                                    error_scale=args.error_scale, reject_outliers=args.reject_outliers)
    _calibration_outputs(args, res.fit, calibration.format_result, printed=res)  # stdout: the study with the truth


def _calibrate_data(args, mech, say):
    """A mechanism fitted to the measured poses of ``--data``."""
    from symcal.calibration.measurements import read_measurements
    from symcal.numeric.build import build_instance

    inst = build_instance(mech, seed=args.seed or 0)  # the columns; the seed may come from the data
    prismatic = [li.limb.kinds[j - 1] == "P" for li in inst.limbs for j in li.measured]
    data = read_measurements(args.data, inst.n_measured, length_unit=args.length_unit,
                             position_only=args.position_only, prismatic=prismatic)
    for note in data.notes:
        print(f"symcal: note: {args.data}: {note}", file=sys.stderr)
    seed = calibration.data_seed(mech, data, args.seed)
    if args.seed is None and seed != 0:
        print(f"symcal: note: {args.data}: seed {seed}, as its header records (simulated by symcal; "
              f"{mech.name}'s geometry is drawn from the seed)", file=sys.stderr)
    args.seed = seed
    if inst.seed != seed:
        inst = build_instance(mech, seed=seed)
    result = calibration.calibrate_measurements(
        mech, data, noise_position=args.noise_position, noise_orientation=args.noise_orientation,
        validation_fraction=args.validation_fraction, reject_outliers=args.reject_outliers, loss=args.loss,
        model=args.model, seed=args.seed, instance=inst, spec_hash=calibration.spec_fingerprint(args.target),
        progress=say)
    _calibration_outputs(args, result, calibration.format_calibration)


def _calibrate_serial(args, robot, say):
    from symcal.calibration.measurements import read_measurements

    if args.seed is None:
        args.seed = 0
    if args.model != "minimal":
        raise SymcalError("--model eq18 is for mechanisms; a serial robot is calibrated on its certified minimal set")
    spec_hash = calibration.robot_fingerprint(args.target, robot)
    if args.simulate:
        sim, truth = calibration.simulate_serial(robot, args.poses + args.validation, seed=args.seed,
                                                 noise_position=args.noise_position,
                                                 noise_orientation=args.noise_orientation,
                                                 position_only=args.position_only, progress=say,
                                                 error_scale=args.error_scale)
        data, fraction = sim, args.validation / (args.poses + args.validation)
    else:
        data = read_measurements(args.data, robot.n, length_unit=args.length_unit, position_only=args.position_only,
                                 prismatic=[k == "P" for k in robot.joints])
        for note in data.notes:
            print(f"symcal: note: {args.data}: {note}", file=sys.stderr)
        fraction = args.validation_fraction
    result = calibration.calibrate_serial(robot, data, noise_position=args.noise_position,
                                          noise_orientation=args.noise_orientation, validation_fraction=fraction,
                                          loss=args.loss, seed=args.seed, spec_hash=spec_hash, progress=say,
                                          reject_outliers=args.reject_outliers)
    _calibration_outputs(args, result, calibration.format_serial_calibration)


def _calibration_outputs(args, result, format_result, printed=None):
    """calibration.json (``-o``) and the HTML report (``--report``) of a calibration ``result`` of a
    mechanism or a serial robot, and on stdout (JSON or readable, ``format_result``) ``printed``
    (default ``result``; a simulated study prints itself, with the truth)."""
    for warning in result.metrics.get("warnings", []):
        print(f"symcal: warning: {warning}", file=sys.stderr)
    if args.output:
        calibration.write_json(args.output, result.to_json())
        print(f"wrote {args.output}", file=sys.stderr)
    if args.report:
        from symcal.emit.report import render_report

        write(args.report, render_report(result))
    sys.stderr.flush()
    shown = result if printed is None else printed
    print_text(json.dumps(shown.to_json(), indent=2, ensure_ascii=not can_encode(sys.stdout, "⊥§δ")) if args.json
               else format_result(shown))


#: The calibration of each kind of target (:func:`symcal.targets.kind`); a limb is refused.
BY_KIND = {"mechanism": _calibrate_mechanism, "limb": _calibrate_mechanism, "serial": _calibrate_serial}
