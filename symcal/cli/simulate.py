"""``symcal simulate TARGET -o CSV --truth JSON``: rehearsal data, a true machine (mechanism or serial
robot) measured by a simulated tracker, written as the CSV that ``calibrate --data`` reads."""

from __future__ import annotations

import sys

from symcal import calibration
from symcal.calibration.settings import MAX_POSES, MAX_VALIDATION
from symcal.cli.common import check_noise_options, check_output, load_target, mechanism, same_file, write
from symcal.errors import SymcalError


def run(args, say):
    from symcal.targets import kind

    if args.poses < 1 or args.poses > MAX_POSES + MAX_VALIDATION:
        raise SymcalError(f"--poses must be between 1 and {MAX_POSES + MAX_VALIDATION}, got {args.poses}")
    check_noise_options(args)
    if args.output == args.truth or same_file(args.output, args.target) or same_file(args.truth, args.target):
        raise SymcalError("-o, --truth and the spec must be three different files")
    for o in (args.output, args.truth):  # before the simulation, not between the two files
        check_output(o, [args.target])
    target = load_target(args)
    return BY_KIND[kind(target)](args, target, say)


def _simulate_mechanism(args, target, say):
    """A mechanism (a limb is refused)."""
    from symcal.calibration.measurements import format_measurements, simulated_comment

    mech = mechanism(args.target, target)
    data, truth = calibration.simulate_measurements(mech, args.poses, seed=args.seed, noise_position=args.noise_position,
                                                    noise_orientation=args.noise_orientation,
                                                    position_only=args.position_only, pose_selection=args.selection,
                                                    progress=say, error_scale=args.error_scale)
    truth["spec_hash"] = calibration.spec_fingerprint(args.target)
    comments = [simulated_comment(mech.name, args.seed, args.selection),
                f"noise per axis: position {args.noise_position:g} m"
                + ("" if args.position_only else f", orientation {args.noise_orientation:g} rad"),
                "readings q1..qf (m or rad), measured point x y z (m) in the tracker frame"
                + ("" if args.position_only else ", orientation quaternion qw qx qy qz (scalar first)")]
    write(args.output, format_measurements(data, comments))
    calibration.write_json(args.truth, truth)
    print(f"wrote {args.truth}", file=sys.stderr)


def _simulate_serial(args, robot, say):
    from symcal.calibration.measurements import format_measurements

    data, truth = calibration.simulate_serial(robot, args.poses, seed=args.seed, noise_position=args.noise_position,
                                              noise_orientation=args.noise_orientation,
                                              position_only=args.position_only, pose_selection=args.selection,
                                              progress=say, error_scale=args.error_scale)
    truth["spec_hash"] = calibration.robot_fingerprint(args.target, robot)
    comments = [f"simulated by symcal for serial robot {robot.name} ({robot.base} -> {robot.tip}; seed {args.seed}, "
                f"{args.selection} pose selection)",
                f"noise per axis: position {args.noise_position:g} m"
                + ("" if args.position_only else f", orientation {args.noise_orientation:g} rad"),
                "readings q1..q%d = joints %s (rad or m), measured point x y z (m) in the tracker frame"
                % (robot.n, ", ".join(robot.joint_names))
                + ("" if args.position_only else ", orientation quaternion qw qx qy qz (scalar first)")]
    write(args.output, format_measurements(data, comments))
    calibration.write_json(args.truth, truth)
    print(f"wrote {args.truth}", file=sys.stderr)


#: The simulation of each kind of target (:func:`symcal.targets.kind`); a limb is refused.
BY_KIND = {"mechanism": _simulate_mechanism, "limb": _simulate_mechanism, "serial": _simulate_serial}
