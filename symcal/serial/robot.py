"""A serial robot: its joint axes at home, its tool frame and the chain with its exact conditions.

Read from a URDF (:mod:`symcal.serial.urdf`) or built from its axes (:func:`serial_robot_from_axes`, the
TOML form of :mod:`symcal.model.specs`); the conditions are detected by :mod:`symcal.serial.conditions`.

Base and tool frames never cost parameters: the MDH+β frame ``K_0`` of the fit is a
generic frame (:data:`symcal.numeric.given.FIT_BASE`), and the measured frame is the tool
frame moved by the fixed generic offset :data:`TOOL_OFFSET` (a frame rigidly attached
to the tip link; its pose error determines the tool frame's).  The MDH+β base (5)
and tool (2) transforms then express all six base and all six tool errors; placing
``K_0`` on a URDF base frame whose z axis is joint 1's axis, or ``K_{n+2}`` on a
tool frame on the last axis, would lose one sideways translation each (a UR5 would
certify 28 instead of 30).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from symcal.errors import ContradictionError, SpecError
from symcal.numeric.given import serial_instance_from_axes
from symcal.model.limbs import MAX_SERIAL_JOINTS, Limb
from symcal.serial.conditions import ANGLE_TOL, LENGTH_TOL, _coincident_values, detect_conditions

__all__ = ["MAX_SIZE", "MAX_TOL", "TOOL_OFFSET", "UrdfError", "SerialRobot", "check_tolerances", "serial_robot_from_axes"]

#: Largest distance of a joint axis point or the tip from the base origin (m) of a URDF or an axes
#: spec: beyond it the file is not a robot's geometry (a length in mm read as metres stays far below
#: it; 1e300 m overflowed the numbers with a message about a 4x4 matrix).
MAX_SIZE = 1e6
#: The measured frame is the tool frame times this fixed transform (rotation vector in
#: radians, translation as a fraction of the size): generic, so that the MDH+β tool
#: transform is complete whatever the URDF's tool frame (see the module docstring).
TOOL_OFFSET = ((0.31, -0.47, 0.23), (0.07, 0.05, 0.09))


class UrdfError(SpecError):
    """A URDF that cannot be read or does not give a serial chain (one line)."""


@dataclass(frozen=True, eq=False)
class SerialRobot:
    """A serial robot read from a URDF.

    Attributes
    ----------
    name : str
        The URDF robot name.
    source : str
        Where it was read from (for messages).
    base, tip : str
        Link names.
    joint_names : tuple of str
        The moving joints base to tip (URDF names).
    joints : str
        Their types, ``R``/``P``.
    axes : tuple
        Per moving joint ``(point, direction)`` in base coordinates at ``q = 0``.
    tool : ndarray, shape (4, 4)
        The tip link's frame at ``q = 0`` in base coordinates.
    placements : tuple of ndarray (4, 4)
        The fixed transform before each moving joint (fixed joints merged; the
        moving joint's own origin included), then the one from the last moving
        joint's child link to the tip: ``n + 1`` transforms.
    local_axes : tuple of ndarray (3,)
        Each moving joint's unit axis in its own joint frame (URDF ``axis``).
    limits : tuple
        Per moving joint ``(lower, upper)`` or None (continuous / not given).
    detected : tuple of Detected
    limb : Limb
        The chain with its detected conditions (every joint measured).
    mimic : tuple of str
        Mimic joints of the URDF that are not on the chain (ignored, reported).
    merged : tuple of str
        Fixed joints merged into placements.
    size : float
        The robot's size (metres) used for the length tolerance.
    notes : tuple of str
    """

    name: str
    source: str
    base: str
    tip: str
    joint_names: tuple
    joints: str
    axes: tuple
    tool: np.ndarray
    placements: tuple
    local_axes: tuple
    limits: tuple
    detected: tuple
    limb: Limb
    mimic: tuple = ()
    merged: tuple = ()
    size: float = 1.0
    notes: tuple = field(default=())
    angle_tol: float = ANGLE_TOL
    length_tol: float = LENGTH_TOL

    @property
    def n(self) -> int:
        return len(self.joints)

    @cached_property
    def measured_frame(self) -> np.ndarray:
        """The frame whose pose the analysis measures at home: ``tool · X`` with the
        fixed generic offset ``X`` of :data:`TOOL_OFFSET` (4×4)."""
        return self.tool @ self.tool_offset

    @cached_property
    def tool_offset(self) -> np.ndarray:
        """``X``, the pose of the measured frame in the tool frame (4×4)."""
        return _tool_offset(self.size)

    def instance(self, seed: int = 0):
        """The numeric serial instance (:func:`symcal.numeric.given.serial_instance_from_axes`):
        the URDF geometry, readings = URDF joint values (0 at home); lengths are checked
        against the detection's tolerance (``LENGTH_TOL * size``)."""
        return serial_instance_from_axes(self.limb, [(p, u) for p, u in self.axes], self.measured_frame,
                                         np.zeros(self.n), seed, name=self.name, size=self.size,
                                         tolerances=(self.angle_tol, self.length_tol))

    def on_axis(self, target) -> list:
        """Distances (metres) of a point fixed to the tip link (tool-frame coordinates)
        from every joint axis at home, base to tip."""
        t = self.tool[:3, :3] @ np.asarray(target, dtype=float) + self.tool[:3, 3]
        return [float(np.linalg.norm(np.cross(t - p, u))) for p, u in self.axes]


def _tool_offset(size: float) -> np.ndarray:
    """The fixed generic transform :data:`TOOL_OFFSET` (translation scaled by ``size``), 4×4."""
    from scipy.spatial.transform import Rotation

    X = np.eye(4)
    X[:3, :3] = Rotation.from_rotvec(TOOL_OFFSET[0]).as_matrix()
    X[:3, 3] = np.array(TOOL_OFFSET[1]) * size
    return X


def _one_line(text) -> str:
    return " ".join(str(text).split())


#: Largest accepted detection tolerances (angle in radians, length relative to the size).
MAX_TOL = (1e-2, 1e-2)


def check_tolerances(angle_tol, length_tol) -> tuple:
    """``(angle_tol, length_tol)`` validated: finite, positive, at most :data:`MAX_TOL`."""
    out = []
    for name, v, top in (("angle tolerance", angle_tol, MAX_TOL[0]), ("length tolerance", length_tol, MAX_TOL[1])):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v) or not 0 < v <= top:
            raise UrdfError(f"the {name} must be a number in (0, {top:g}], got {v!r}")
        out.append(float(v))
    return tuple(out)


def _robot(name, source, base, tip, names, joints, axes, tool, placements, local_axes, limits, mimic=(), merged=(),
           tols=(ANGLE_TOL, LENGTH_TOL)):
    with np.errstate(over="ignore", invalid="ignore"):
        size = max([float(np.linalg.norm(tool[:3, 3]))] + [float(np.linalg.norm(p)) for p, _ in axes])
    if not size > 0:
        raise UrdfError(f"{source}: every joint and the tip are at the base origin; the robot has no size")
    if not size <= MAX_SIZE:
        far = "more than 1e308" if math.isinf(size) else f"{size:.3g}"
        raise UrdfError(f"{source}: a joint or the tip is {far} m from the base origin (at most {MAX_SIZE:g} m): "
                        "not a robot's geometry (URDF lengths are metres)")
    detected, conditions, nominal, notes = detect_conditions(joints, axes, size, *tols)
    limb = _limb(joints, conditions, nominal, name, axes, tool @ _tool_offset(size), source, detected, notes, size, tols)
    return SerialRobot(
        name=name, source=source, base=base, tip=tip, joint_names=tuple(names), joints=joints,
        axes=tuple((tuple(map(float, p)), tuple(map(float, u))) for p, u in axes), tool=tool,
        placements=tuple(placements), local_axes=tuple(local_axes), limits=tuple(limits), detected=tuple(detected),
        limb=limb, mimic=tuple(mimic), merged=tuple(merged), size=size, notes=tuple(notes),
        angle_tol=tols[0], length_tol=tols[1],
    )


def serial_robot_from_axes(name: str, joints: str, axes, tool, source: str = "<axes>", angle_tol: float = ANGLE_TOL,
                           length_tol: float = LENGTH_TOL) -> SerialRobot:
    """A serial robot from its joint axes at home (the TOML form of :mod:`symcal.model.specs`).

    Parameters
    ----------
    name : str
    joints : str
        ``R``/``P`` per joint (at most :data:`~symcal.model.limbs.MAX_SERIAL_JOINTS`).
    axes : sequence of (point, direction)
        Base coordinates at home; the direction's sense is the joint's positive sense.
    tool : array_like, shape (4, 4)
        The tool frame at home, base coordinates (a rigid transform).

    The referee's placements are built from the axes: joint frame ``j`` at home has
    its origin at the given point and its z axis along the direction (its x axis is
    any perpendicular; the counts do not depend on it).  Joint names are ``q1 .. qn``.

    Raises
    ------
    UrdfError
        A joint letter other than R/P, a wrong axis count, a zero or non-finite axis.
    """
    from symcal.numeric.given import check_platform_frame

    if not isinstance(joints, str) or not joints or set(joints) - {"R", "P"}:
        raise UrdfError(f"{source}: a serial robot's joints are a string of R and P, got {joints!r}")
    if len(joints) > MAX_SERIAL_JOINTS:
        raise UrdfError(f"{source}: {len(joints)} joints; at most {MAX_SERIAL_JOINTS} are supported")
    if len(axes) != len(joints):
        raise UrdfError(f"{source}: {len(joints)} joints need {len(joints)} axes, got {len(axes)}")
    T_tool = check_platform_frame(tool)
    lines, frames = [], []
    for j, (p, u) in enumerate(axes, 1):
        p, u = np.asarray(p, float), np.asarray(u, float)
        if p.shape != (3,) or u.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(u))):
            raise UrdfError(f"{source}: axis {j}: point and direction must be 3 finite numbers each")
        nu = float(np.linalg.norm(u))
        if nu < 1e-12:
            raise UrdfError(f"{source}: axis {j}: zero direction")
        z = u / nu
        e = np.eye(3)[int(np.argmin(np.abs(z)))]
        x = e - (e @ z) * z
        x /= np.linalg.norm(x)
        F = np.eye(4)
        F[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        F[:3, 3] = p
        lines.append((p, z))
        frames.append(F)
    placements, prev = [], np.eye(4)
    for F in frames + [T_tool]:
        placements.append(np.linalg.solve(prev, F))
        prev = F
    local = [np.array([0.0, 0.0, 1.0])] * len(joints)
    return _robot(name, source, "base", "tool", [f"q{j}" for j in range(1, len(joints) + 1)], joints, lines, T_tool,
                  placements, local, [None] * len(joints), tols=check_tolerances(angle_tol, length_tol))


def _limb(joints, conditions, nominal, name, axes, measured, source, detected, notes, size, tols) -> Limb:
    """The chain with its detected conditions, checked by the given-geometry fit.

    A condition across a prismatic joint (non-adjacent axes) is solved for the constant
    angles in between over multiples of 90 degrees (:meth:`Limb.define`); where that
    fails or does not match the numbers, those conditions are dropped (generic) and a
    note says so.  The fitted constant values at a special number are then fixed too
    (:func:`_coincident_values`)."""
    from symcal.numeric.given import GivenGeometryError

    far = [c for c in conditions if abs(int(c.split()[0][1:]) - int(c.split()[-1][1:])) > 1]
    near = [c for c in conditions if c not in far]
    for conds in ([near + far, near] if far else [near]):
        try:
            limb = Limb.define(joints, actuated=None, conditions=conds, nominal=nominal, name=name, serial=True)
            inst = serial_instance_from_axes(limb, axes, measured, size=size, tolerances=tols)  # as analyze builds it
        except (ContradictionError, GivenGeometryError) as e:
            if conds is near:
                raise UrdfError(f"{source}: the detected conditions cannot be fitted exactly: {_one_line(e)}") from None
            continue
        if conds is near and far:
            notes.append("conditions across prismatic joints (" + ", ".join(far) + ") are not multiples of 90 degrees "
                         "in MDH terms; treated as generic")
            detected[:] = [d for d in detected if d.spec not in far]
        special = _coincident_values(limb, inst, size, tols)
        if special:
            values = {key: value for key, value, _ in special}
            try:
                exact = Limb.define(joints, actuated=None, conditions=conds, nominal={**nominal, **values}, name=name,
                                    serial=True)
                serial_instance_from_axes(exact, axes, measured, size=size, tolerances=tols)
            except (ContradictionError, GivenGeometryError) as e:
                notes.append(f"the special values {', '.join(d.spec for _, _, d in special)} cannot be fixed exactly "
                             f"({_one_line(e)}); treated as generic")
            else:
                limb = exact
                detected.extend(d for _, _, d in special)
        return limb
    raise AssertionError("unreachable")  # pragma: no cover
