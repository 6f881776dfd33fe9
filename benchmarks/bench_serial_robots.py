"""Serial robots of example-robot-data: counts (full pose, position only) and analysis time.

For UR5, Panda, TIAGo (torso + arm) and SO-101 prints the certified exact count, the
numeric rank of symcal's model on the URDF geometry and the independent referee's
rank (:mod:`symcal.serial.referee`), full pose and position only (the tool-frame
origin and the off-axis target :data:`symcal.serial.analysis.OFF_AXIS_TARGET`), the referee
without tool errors (the model of a joint-placement kinematic regressor, FIGAROH's),
and the wall time of the URDF import and of the whole analysis.  Then the exact
serial analysis time of generic 6- to 8- and 12-joint chains (every dimension symbolic).

    pip install -e '.[test]' && python benchmarks/bench_serial_robots.py
"""

from __future__ import annotations

import time

from symcal.derive.error_model import minimal_model, serial_check
from symcal.model.limbs import Limb
from symcal.serial.analysis import OFF_AXIS_TARGET, analyze_robot
from symcal.serial.referee import referee_rank
from symcal.serial.urdf import example_robot_data_path, load_urdf

ROBOTS = [
    ("UR5", "ur_description/urdf/ur5_robot.urdf", "tool0", None),
    ("Panda", "panda_description/urdf/panda.urdf", "panda_link8", None),
    ("TIAGo", "tiago_description/robots/tiago_no_hand.urdf", "arm_tool_link", "base_link"),
    ("SO-101", "so_arm_description/urdf/so101.urdf", "gripper_frame_link", None),
]


def main():
    print(f"{'robot':<7} {'joints':<9} {'full: exp/exact/symcal/ref':>27} {'pos tool: symcal/ref':>21} "
          f"{'pos off-axis: symcal/ref':>25} {'ref no tool (full/pos)':>23} {'import s':>9} {'analysis s':>11}")
    for name, path, tip, base in ROBOTS:
        t0 = time.perf_counter()
        robot = load_urdf(example_robot_data_path(path), tip, base)
        t1 = time.perf_counter()
        rep = analyze_robot(robot, configs=40, position_only=True)
        t2 = time.perf_counter()
        off = analyze_robot(robot, configs=40, position_only=True, target=OFF_AXIS_TARGET)["position_only"]
        c, po = rep["counts"], rep["position_only"]
        nt = (referee_rank(robot, tool_errors=False).rank, referee_rank(robot, position_only=True, tool_errors=False).rank)
        full = f"{c['expected']}/{c['exact']}/{c['symcal']}/{c['referee']}"
        print(f"{name:<7} {robot.joints:<9} {full:>27} {po['symcal']:>12}/{po['referee']:<8} {off['symcal']:>16}/{off['referee']:<8} "
              f"{nt[0]:>15}/{nt[1]:<7} {t1 - t0:>9.3f} {t2 - t1:>11.3f}")
    print("\nexact serial analysis (minimal_model + serial_check), generic chains (every dimension symbolic):")
    for joints in ("RRRRRR", "RRRRRRR", "PRRRRRRR", "RRRRRRRR", "R" * 12):
        t = time.perf_counter()
        limb = Limb.define(joints, serial=True)
        minimal_model(limb)
        chk = serial_check(limb)
        print(f"  {joints:<9} rank {chk.rank} of {chk.full}: {time.perf_counter() - t:.2f} s")


if __name__ == "__main__":
    main()
