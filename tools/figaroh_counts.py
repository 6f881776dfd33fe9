"""FIGAROH's identifiable counts for the robots of bench_serial_robots.py (run in a venv with figaroh).

FIGAROH (PyPI ``figaroh``, needs pinocchio ``pin``) builds the kinematic regressor of
the joint placements (``pin.computeFrameKinematicRegressor``: 6 errors per joint, in
the tool frame) on random configurations within the joint limits and keeps the base
parameters by QR with tolerance 1e-8 (``calculate_base_kinematics_regressor``,
``calib_model = "full_params"``).  The chain's other joints are locked
(``buildReducedModel``).  Its end-effector (tool) parameters are added later by its
pipeline and are not in this count.

    python3 -m venv /tmp/fig && /tmp/fig/bin/pip install figaroh example-robot-data
    /tmp/fig/bin/python tools/figaroh_counts.py
"""

import contextlib
import io
import sysconfig
import time
import warnings
from pathlib import Path

import pinocchio as pin
from figaroh.calibration.calibration_tools import calculate_base_kinematics_regressor

warnings.filterwarnings("ignore")
ROOT = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"
ROBOTS = {
    "UR5": ("ur_description/urdf/ur5_robot.urdf", "tool0",
            ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]),
    "Panda": ("panda_description/urdf/panda.urdf", "panda_link8", [f"panda_joint{i}" for i in range(1, 8)]),
    "TIAGo": ("tiago_description/robots/tiago_no_hand.urdf", "arm_tool_link",
              ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]),
    "SO-101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link",
               ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]),
}

for name, (f, tip, chain) in ROBOTS.items():
    full = pin.buildModelFromUrdf(str(ROOT / f))
    lock = [full.getJointId(n) for n in full.names[1:] if n not in chain]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    data = model.createData()
    out = []
    for meas in ([True] * 6, [True] * 3 + [False] * 3):
        cfg = dict(NbSample=40, q0=pin.neutral(model), config_idx=list(range(model.nq)), start_frame="universe",
                   end_frame=tip, IDX_TOOL=model.getFrameId(tip), measurability=meas, calibration_index=sum(meas),
                   calib_model="full_params", free_flyer=False, param_name=[], random_seed=0, NbMarkers=1)
        t = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            _, _, _, base, _ = calculate_base_kinematics_regressor([], model, data, cfg)
        out.append(f"{len(base)} ({time.perf_counter() - t:.3f} s)")
    print(f"{name:<7} joints {model.njoints - 1}: full pose {out[0]}, position {out[1]}")
