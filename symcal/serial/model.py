"""The numeric model of a serial robot: forward kinematics, identification matrix, readings.

Two independent forward kinematics of a :class:`symcal.serial.robot.SerialRobot`:

* :func:`forward_kinematics` — symcal's model: the fitted MDH+β instance
  (:meth:`SerialRobot.instance`, Eq. 1) with parameter deviations, whose end frame is
  the *measured frame* ``tool · X`` (:data:`symcal.serial.robot.TOOL_OFFSET`); the tool frame
  is that end frame times ``X⁻¹``;
* :func:`poe_forward_kinematics` — the URDF's own product of fixed placements and
  joint motions (``T = Π_j A_j exp(ŝ_j q_j) · A_tool``), the referee's kinematics
  (:mod:`symcal.serial.referee`), without MDH and without the fit.

Readings are the URDF joint values (radians, metres): 0 at the URDF's zero; the MDH
joint variable is ``q_j = reading_j + h_j`` with ``h`` the instance's home.

:func:`identification_matrix` is the pose error of the tool frame, per unit deviation
of each parameter (Eq. 2): the twist ``(δp; δφ)`` in base coordinates, ``δp`` the
displacement of the tool origin, ``[δφ]× ≈ R_true R_nomᵀ − I``.
"""

from __future__ import annotations

import math

import numpy as np

from symcal.errors import SpecError
from symcal.numeric.instance import FLOAT, inverse_transform, limb_frames
from symcal.rank.identification import error_twist
from symcal.model.parameters import Parameter, all_parameters

__all__ = ["check_readings", "check_serial_errors", "forward_kinematics", "identification_matrix",
           "poe_forward_kinematics", "reading_limits", "certified_parameters"]


def certified_parameters(robot, algorithm: str = "forward") -> tuple:
    """The certified minimal set (:func:`symcal.derive.error_model.serial_check`) of the robot's chain."""
    from symcal.derive.error_model import serial_check

    return tuple(serial_check(robot.limb, algorithm).certified)


def reading_limits(robot) -> list:
    """Per joint ``(lower, upper)`` of the readings (URDF limits), or None (continuous, not given)."""
    return [None if lim is None else (float(lim[0]), float(lim[1])) for lim in robot.limits]


def check_readings(robot, readings, what: str = "readings") -> np.ndarray:
    """``readings`` as a finite float array ``(B, n)``; SpecError otherwise."""
    try:
        R = np.asarray(readings, dtype=float)
    except (TypeError, ValueError):
        raise SpecError(f"{what}: expected numbers, shape (B, {robot.n})") from None
    if R.ndim == 1 and R.shape == (robot.n,):
        R = R[None, :]
    if R.ndim != 2 or R.shape[1] != robot.n:
        raise SpecError(f"{what}: expected shape (B, {robot.n}) (one reading per joint of {robot.name}), got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise SpecError(f"{what}: values must be finite")
    return R


def check_serial_errors(robot, errors) -> dict:
    """Deviations by nominal name (``{"theta1": ...}``) from a dict keyed by error-parameter
    name (``{"dtheta1": ...}``) or nominal name; any MDH+β parameter of the chain."""
    if errors is None:
        return {}
    if not isinstance(errors, dict):
        raise SpecError(f"errors must be a dict of parameter names to values, got {type(errors).__name__}")
    allowed = {p.name: p for p in all_parameters(robot.n)}
    out = {}
    for name, v in errors.items():
        p = allowed.get(name)
        if p is None:
            try:
                p = Parameter.parse_nominal(name)
            except SpecError:
                p = None
            if p is None or p.name not in allowed:
                raise SpecError(f"unknown parameter {name!r} of a {robot.n}-joint chain (dtheta0 .. dd{robot.n + 1})")
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
            raise SpecError(f"errors[{name!r}]: expected a finite number, got {v!r}")
        out[p.nominal_name] = out.get(p.nominal_name, 0.0) + float(v)
    return out


def _frames(li, robot, reading, errors):
    return limb_frames(li, np.asarray(reading, float) + li.home, errors, FLOAT)


def forward_kinematics(robot, readings, errors=None, instance=None) -> np.ndarray:
    """The tool frame (the tip link) in base coordinates, ``(B, 4, 4)``, by the MDH+β
    model with deviations ``errors`` (dict by parameter name, see :func:`check_serial_errors`)."""
    R = check_readings(robot, readings)
    li = (instance or robot.instance()).limbs[0]
    err = check_serial_errors(robot, errors)
    Xinv = inverse_transform(robot.tool_offset)
    return np.array([_frames(li, robot, r, err)[-1] @ Xinv for r in R]).reshape(-1, 4, 4)


def identification_matrix(robot, readings, parameters=None, errors=None, instance=None) -> np.ndarray:
    """Unit pose-error twists of the tool frame (Eq. 2) per parameter, ``(B, 6, len(parameters))``,
    about the tool origin in base coordinates (default parameters: the certified set)."""
    R = check_readings(robot, readings)
    li = (instance or robot.instance()).limbs[0]
    params = certified_parameters(robot) if parameters is None else tuple(
        Parameter.parse(p) if isinstance(p, str) else p for p in parameters)
    err = check_serial_errors(robot, errors)
    Xinv = inverse_transform(robot.tool_offset)
    out = np.empty((R.shape[0], 6, len(params)))
    for k, r in enumerate(R):
        F = _frames(li, robot, r, err)
        c = (F[-1] @ Xinv)[:3, 3]
        out[k] = np.array([error_twist(F, p, c) for p in params]).T.reshape(6, len(params))
    return out


def _joint_motion(kind, s, q):
    T = np.eye(4)
    if kind == "R":
        K = np.array([[0.0, -s[2], s[1]], [s[2], 0.0, -s[0]], [-s[1], s[0], 0.0]])
        T[:3, :3] = np.eye(3) + math.sin(q) * K + (1 - math.cos(q)) * (K @ K)
    else:
        T[:3, 3] = q * np.asarray(s, float)
    return T


def poe_forward_kinematics(robot, readings) -> np.ndarray:
    """The tool frame by the URDF's own product of placements and joint motions, ``(B, 4, 4)``
    (independent of the MDH+β fit)."""
    R = check_readings(robot, readings)
    out = np.empty((R.shape[0], 4, 4))
    for k, r in enumerate(R):
        T = np.eye(4)
        for j in range(robot.n):
            T = T @ robot.placements[j] @ _joint_motion(robot.joints[j], robot.local_axes[j], r[j])
        out[k] = T @ robot.placements[-1]
    return out
