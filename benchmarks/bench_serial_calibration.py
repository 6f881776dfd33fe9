"""Simulated calibration of the serial robots of example-robot-data (issue 13): prints, per robot and
mode, the noise, the held-out rms before/after, the identified parameter count and the time.

    python benchmarks/bench_serial_calibration.py [--poses 60] [--seeds 0 1 2]

Each run: simulate_serial (a true robot with complete MDH+beta deviations, a tracker 2-4 m away, a probe
2-6 cm off the tool origin, greedy D-optimal poses within the joint limits), the data written to a CSV and
read back (the file format of ``symcal calibrate --data``), then calibrate_serial with 20 % held out.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

from symcal.calibration.measurements import format_measurements, read_measurements
from symcal.calibration import calibrate_serial, simulate_serial
from symcal.serial.urdf import example_robot_data_path, load_urdf

ROBOTS = {
    "UR5": ("ur_description/urdf/ur5_robot.urdf", "tool0", None),
    "Panda": ("panda_description/urdf/panda.urdf", "panda_link8", None),
    "TIAGo": ("tiago_description/robots/tiago_no_hand.urdf", "arm_tool_link", "base_link"),
    "SO-101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link", None),
}
NOISE_P, NOISE_O = 1e-5, 2e-6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = ap.parse_args()
    print(f"noise per axis: position {NOISE_P * 1e3:g} mm, orientation {NOISE_O * 1e6:g} urad; {args.poses} poses, "
          "20 % held out; rms are 3-D (pure noise: sqrt(3) sigma = "
          f"{math.sqrt(3) * NOISE_P * 1e3:.4f} mm, {math.sqrt(3) * NOISE_O * 1e6:.2f} urad)")
    print(f"{'robot':<7} {'mode':<9} {'seed':>4} {'params':>6} {'pos before':>11} {'pos after':>10} "
          f"{'rot before':>11} {'rot after':>10} {'chi2':>6} {'sim s':>6} {'cal s':>6}")
    for name, (path, tip, base) in ROBOTS.items():
        robot = load_urdf(example_robot_data_path(path), tip, base)
        for position_only in (False, True):
            for seed in args.seeds:
                t0 = time.perf_counter()
                data, _ = simulate_serial(robot, args.poses, seed=seed, noise_position=NOISE_P,
                                          noise_orientation=NOISE_O, position_only=position_only)
                t_sim = time.perf_counter() - t0
                with tempfile.TemporaryDirectory() as d:
                    csv = Path(d) / "data.csv"
                    csv.write_text(format_measurements(data))
                    data = read_measurements(csv, robot.n)
                t0 = time.perf_counter()
                cal = calibrate_serial(robot, data, NOISE_P, NOISE_O)
                t_cal = time.perf_counter() - t0
                m = cal.metrics

                def mm(v):
                    return "-" if v is None else f"{v * 1e3:.4f}"

                def ur(v):
                    return "-" if v is None else f"{v * 1e6:.2f}"

                print(f"{name:<7} {'position' if position_only else 'full':<9} {seed:>4} {m['parameters']:>6} "
                      f"{mm(m['position_rms_before']):>11} {mm(m['position_rms_after']):>10} "
                      f"{ur(m['orientation_rms_before']):>11} {ur(m['orientation_rms_after']):>10} "
                      f"{m['chi2_reduced']:>6.2f} {t_sim:>6.2f} {t_cal:>6.2f}")
    print("position rms in mm, orientation rms in urad (held-out poses); params = identified (robot + frame + probe)")


if __name__ == "__main__":
    main()
