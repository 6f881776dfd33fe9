"""Import one emitted module and print what its public API returns at fixed inputs.

    python tools/module_probe.py emitted.py

Used by tools/interface_snapshot.py: the printout of two symcal versions is compared byte for byte
(on one machine), so the generated-module API is proven unchanged even where the module's text changes.
"""
from __future__ import annotations

import importlib.util
import inspect
import sys

import numpy as np


def show(label, value):
    if isinstance(value, tuple):
        for i, v in enumerate(value):
            show(f"{label}[{i}]", v)
        return
    if isinstance(value, dict):
        for k in sorted(value):
            show(f"{label}.{k}", value[k])
        return
    a = np.asarray(value)
    if a.dtype.kind in "fc":
        text = np.array2string(a, precision=17, floatmode="unique", threshold=10**9, max_line_width=200)
    else:
        text = repr(value)
    print(f"{label} {a.shape}: {text}")


def call(label, f, *args, **kwargs):
    try:
        show(label, f(*args, **kwargs))
    except Exception as exc:  # noqa: BLE001 (the refusal, whatever its type, is part of the API)
        print(f"{label} raised {type(exc).__name__}: {exc}")


def main(path: str) -> None:
    spec = importlib.util.spec_from_file_location("emitted", path)
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    public = sorted(n for n in dir(m) if not n.startswith("_"))
    for n in public:
        v = getattr(m, n)
        if inspect.isfunction(v):
            print(f"def {n}{inspect.signature(v)}")
        elif not inspect.ismodule(v) and not callable(v):
            show(n, v)
    rng = np.random.default_rng(7)
    errors = 1e-4 * rng.standard_normal(len(m.PARAMETERS))
    if hasattr(m, "HOME_ACTUATED"):  # a mechanism
        q = m.HOME_ACTUATED + 0.01 * rng.standard_normal((4, len(m.HOME_ACTUATED)))
        call("fk", m.forward_kinematics, q, return_ok=True)
        call("fk_err", m.forward_kinematics, q, errors, return_ok=True)
        poses, joints = m.forward_kinematics(q)
        call("ik", m.inverse_kinematics, poses, return_ok=True)
        call("ik_err", m.inverse_kinematics, poses, errors, return_ok=True)
        call("A", m.identification_matrix, joints)
        call("pose_error", m.pose_error, poses, np.broadcast_to(m.HOME_POSE, poses.shape))
        call("bad_shape", m.forward_kinematics, np.zeros(len(m.HOME_ACTUATED) + 1))
    else:  # a serial robot
        q = m.HOME_READING + 0.3 * rng.standard_normal((4, len(m.HOME_READING)))
        call("fk", m.forward_kinematics, q)
        call("fk_err", m.forward_kinematics, q, errors)
        poses = m.forward_kinematics(q)
        call("ik", m.inverse_kinematics, poses, reference=q + 0.01, return_ok=True)
        call("A", m.identification_matrix, q)
        call("A_err", m.identification_matrix, q, errors)
        call("pose_error", m.pose_error, poses, np.broadcast_to(m.HOME_POSE, poses.shape))
        call("bad_shape", m.forward_kinematics, np.zeros(len(m.HOME_READING) + 1))
    if hasattr(m, "compensate"):
        target = poses.copy()
        target[..., :3, 3] += 1e-3
        call("compensate", m.compensate, target, return_ok=True)
        far = poses.copy()
        far[..., :3, 3] += 10.0
        call("compensate_far", m.compensate, far, return_ok=True)
        for n in ("calibrated_forward_kinematics", "calibrated_inverse_kinematics"):
            if hasattr(m, n):
                arg = q if "forward" in n else poses
                call(n, getattr(m, n), arg, return_ok=True)


if __name__ == "__main__":
    main(sys.argv[1])
