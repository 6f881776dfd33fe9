"""Serial robots from URDF: the chain, its joint axes at home, and the exact conditions.

A URDF file is read with `yourdfpy <https://github.com/clemense/yourdfpy>`_ (no ROS;
meshes are never loaded).  The chain runs from the ``base`` link (default: the URDF's
root link) to the ``tip`` link; ``revolute`` and ``continuous`` joints are ``R``,
``prismatic`` joints ``P``, ``fixed`` joints are merged into the next placement.
Mimic joints on the chain, ``floating`` and ``planar`` joints are refused (one line
naming the joint).  Everything is evaluated at ``q = 0``:

* each moving joint's axis as a line in base coordinates (a point: the joint frame's
  origin; the direction: the URDF ``axis`` in base coordinates, its sense the joint's
  positive sense);
* the tip link's frame, the *tool frame* of the report.

The exact analysis (:mod:`symcal.derive.error_model`) needs the coincidences the numbers
only approximate.  :func:`detect_conditions` finds them within the stated
tolerances :data:`ANGLE_TOL` (radians) and :data:`LENGTH_TOL` × size (metres; size
is the largest distance of a joint-axis point or the tool origin from the base
origin) — the tolerances of the given-geometry fit
(:data:`symcal.numeric.instance.GEOMETRY_ATOL`, :data:`~symcal.numeric.instance.GEOMETRY_RTOL`), so
that the fit accepts exactly what was detected:

* adjacent axes ``j``, ``j+1`` perpendicular (``wj perp wj+1``), parallel in the same
  sense (``wj = wj+1``) or antiparallel (``alpha_j = 180`` degrees);
* adjacent axes that meet, or are coaxial (``a_j = 0``);
* axes ``j-1`` and ``j+1`` across a prismatic joint ``j``: perpendicular or parallel
  (the directions are then related by constants only);
* after the fit, the chain's constant MDH values at a special number: an angle at a
  multiple of 90 degrees (``theta_j`` of a prismatic joint), a length 0 (``d_j`` of a
  revolute joint), so that the certificate is proved where the robot is.

Base and tool frames never cost parameters: the MDH+β frame ``K_0`` of the fit is a
generic frame (:data:`symcal.numeric.instance.FIT_BASE`), and the measured frame is the tool
frame moved by the fixed generic offset :data:`TOOL_OFFSET` (a frame rigidly attached
to the tip link; its pose error determines the tool frame's).  The MDH+β base (5)
and tool (2) transforms then express all six base and all six tool errors; placing
``K_0`` on a URDF base frame whose z axis is joint 1's axis, or ``K_{n+2}`` on a
tool frame on the last axis, would lose one sideways translation each (a UR5 would
certify 28 instead of 30).

>>> robot = parse_urdf(TWO_LINK, tip="tip")
>>> robot.joints, [str(c) for c in robot.limb.conditions]
('RR', ['w1 = w2'])
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from symcal.errors import ContradictionError, SpecError, escape_text
from symcal.numeric.given import GEOMETRY_ATOL, GEOMETRY_RTOL, serial_instance_from_axes
from symcal.model.limbs import MAX_SERIAL_JOINTS, Limb

__all__ = ["ANGLE_TOL", "LENGTH_TOL", "MAX_TOL", "check_tolerances", "TOOL_OFFSET", "UrdfError", "SerialRobot", "Detected", "load_urdf", "parse_urdf",
           "detect_conditions", "example_robot_data_path", "MAX_URDF_BYTES", "serial_robot_from_axes"]

#: Angle tolerance (radians) of the detected conditions (= the given-geometry fit's).
ANGLE_TOL = GEOMETRY_ATOL
#: Largest distance of a joint axis point or the tip from the base origin (m) of a URDF or an axes
#: spec: beyond it the file is not a robot's geometry (a length in mm read as metres stays far below
#: it; 1e300 m overflowed the numbers with a message about a 4x4 matrix).
MAX_SIZE = 1e6
#: Length tolerance of the detected coincidences, as a fraction of the robot's size.
LENGTH_TOL = GEOMETRY_RTOL
#: The measured frame is the tool frame times this fixed transform (rotation vector in
#: radians, translation as a fraction of the size): generic, so that the MDH+β tool
#: transform is complete whatever the URDF's tool frame (see the module docstring).
TOOL_OFFSET = ((0.31, -0.47, 0.23), (0.07, 0.05, 0.09))
MAX_URDF_BYTES = 16 << 20

TWO_LINK = """<robot name="two_link">
  <link name="base"/><link name="l1"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="tip"/>
    <origin xyz="0.5 0 0.1"/><axis xyz="0 0 1"/></joint>
</robot>"""

_MOVING = {"revolute": "R", "continuous": "R", "prismatic": "P"}
_KNOWN = set(_MOVING) | {"fixed", "floating", "planar"}


class UrdfError(SpecError):
    """A URDF that cannot be read or does not give a serial chain (one line)."""


@dataclass(frozen=True)
class Detected:
    """One exact condition detected in the URDF's numbers.

    ``kind`` is ``"perpendicular"``, ``"parallel"``, ``"antiparallel"``,
    ``"intersecting"``, ``"coaxial"``, ``"quarter angle"`` or ``"zero offset"`` (the
    last two: a fitted constant MDH value at a special number, ``theta_j``/``d_j`` with
    axes ``j-1, j+1``, ``alpha_j``/``a_j`` with ``j, j+1``); ``deviation`` the measured
    deviation from exactness (radians for directions, metres for lengths); ``tolerance``
    the tolerance it passed; ``spec`` what the exact analysis is given (a condition or
    a fixed nominal value)."""

    i: int
    k: int
    kind: str
    deviation: float
    tolerance: float
    spec: str

    def to_json(self) -> dict:
        return {"axes": [self.i, self.k], "kind": self.kind, "deviation": self.deviation,
                "tolerance": self.tolerance, "assumed": self.spec}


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
        """The numeric serial instance (:func:`symcal.numeric.instance.serial_instance_from_axes`):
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


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------

def _read_bytes(path) -> tuple[bytes, str]:
    if not isinstance(path, (str, os.PathLike)):
        raise UrdfError(f"expected a URDF file path, got {type(path).__name__}")
    source = os.fspath(path)
    p = Path(path)
    try:
        if p.is_dir():
            raise UrdfError(f"{source}: is a directory, expected a .urdf file")
        with open(p, "rb") as fh:
            data = fh.read(MAX_URDF_BYTES + 1)
    except UrdfError:
        raise
    except FileNotFoundError:
        raise UrdfError(f"{source}: file not found") from None
    except (OSError, ValueError) as e:
        raise UrdfError(f"{source}: cannot read file: {getattr(e, 'strerror', None) or e}") from None
    if len(data) > MAX_URDF_BYTES:
        raise UrdfError(f"{source}: file is larger than {MAX_URDF_BYTES} bytes")
    return data, source


def load_urdf(path, tip: str, base: str | None = None, angle_tol: float = ANGLE_TOL,
              length_tol: float = LENGTH_TOL) -> SerialRobot:
    """Read a URDF file and extract the serial chain ``base`` → ``tip`` (:func:`parse_urdf`).

    Raises
    ------
    UrdfError
        Missing/unreadable file, malformed XML, xacro, or any problem of :func:`parse_urdf`.
    """
    data, source = _read_bytes(path)
    return parse_urdf(data, tip, base, source=source, angle_tol=angle_tol, length_tol=length_tol)


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _check_names(source, root) -> None:
    """Refuse a robot, link or joint name with a character that is not printable (XML allows
    ``&#10;``, ``&#9;``, ``&#13;``): names are printed in messages, reports, tables and code."""
    named = [("robot", root.get("name") or "")] + [(el.tag, el.get("name") or "") for tag in ("link", "joint")
                                                   for el in root.findall(tag)]
    for what, name in named:
        if not name.isprintable():
            raise UrdfError(f"{source}: {what} name '{escape_text(name)}' has a character that is not printable; "
                            f"rename the {what}")


def _vec(text, n, what, source, joint):
    try:
        v = np.array([float(x) for x in (text or "").split()], dtype=float)
    except ValueError:
        raise UrdfError(f"{source}: joint {joint!r}: {what} must be {n} numbers, got {_one_line(text)!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise UrdfError(f"{source}: joint {joint!r}: {what} must be {n} finite numbers, got {_one_line(text)!r}")
    return v


def _origin(el, source, joint) -> np.ndarray:
    """4×4 from ``<origin xyz rpy>`` (URDF: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    o = el.find("origin")
    if o is None:
        return T
    xyz = _vec(o.get("xyz", "0 0 0"), 3, "origin xyz", source, joint)
    rpy = _vec(o.get("rpy", "0 0 0"), 3, "origin rpy", source, joint)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z = Rz Ry Rx
    T[:3, 3] = xyz
    return T


def parse_urdf(text, tip: str, base: str | None = None, source: str = "<urdf>", angle_tol: float = ANGLE_TOL,
               length_tol: float = LENGTH_TOL) -> SerialRobot:
    """The serial chain ``base`` → ``tip`` of URDF text (str or bytes).

    The XML is parsed strictly (a malformed file is an error, not repaired), then
    checked with ``yourdfpy`` (no meshes).  Joint origins, axes and limits are
    read from the XML.  ``angle_tol`` (radians) and ``length_tol`` (× size) are the
    tolerances of the detected conditions (default :data:`ANGLE_TOL`, :data:`LENGTH_TOL`;
    at most :data:`MAX_TOL`); the fitted instance then uses the exact values.

    Raises
    ------
    UrdfError
        Malformed XML, not a ``<robot>``, xacro macros, an unknown joint type, a link
        with two parent joints or a kinematic loop, an unknown base or tip link, no
        path from base to tip, a mimic/floating/planar joint on the chain, a zero
        axis, no moving joint, or more than :data:`~symcal.model.limbs.MAX_SERIAL_JOINTS`.
    """
    tols = check_tolerances(angle_tol, length_tol)
    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise UrdfError(f"{source}: malformed XML: {_one_line(e)}") from None
    if "xacro" in data.decode("utf-8", "replace") and any("xacro" in (el.tag or "") for el in root.iter()):
        raise UrdfError(f"{source}: the file uses xacro macros; expand it first (xacro robot.urdf.xacro > robot.urdf)")
    if root.tag != "robot":
        raise UrdfError(f"{source}: the root element is <{root.tag}>, expected <robot>")
    _check_names(source, root)
    links = [el.get("name") for el in root.findall("link")]
    if any(not name for name in links):
        raise UrdfError(f"{source}: a <link> has no name")
    twice = next((name for name in links if links.count(name) > 1), None)
    if twice is not None:
        raise UrdfError(f"{source}: link {twice!r} is defined twice; a URDF's link names are unique")
    joints = {}
    parent_of = {}
    for el in root.findall("joint"):
        name, jtype = el.get("name"), el.get("type")
        if not name:
            raise UrdfError(f"{source}: a <joint> has no name")
        if name in joints:
            raise UrdfError(f"{source}: joint {name!r} is defined twice; a URDF's joint names are unique")
        if jtype not in _KNOWN:
            raise UrdfError(f"{source}: joint {name!r}: unknown type {jtype!r} (revolute, continuous, prismatic, fixed, floating, planar)")
        pe, ce = el.find("parent"), el.find("child")
        if pe is None or ce is None or not pe.get("link") or not ce.get("link"):
            raise UrdfError(f"{source}: joint {name!r} needs <parent link=...> and <child link=...>")
        parent, child = pe.get("link"), ce.get("link")
        for ln in (parent, child):
            if ln not in links:
                raise UrdfError(f"{source}: joint {name!r} refers to link {ln!r}, which is not defined")
        if child in parent_of:
            raise UrdfError(f"{source}: link {child!r} has two parent joints ({parent_of[child]!r} and {name!r}): "
                            "a kinematic loop or a second tree; a URDF must be a tree")
        parent_of[child] = name
        joints[name] = (el, jtype, parent, child)
    roots = [ln for ln in links if ln not in parent_of]
    if not roots:
        raise UrdfError(f"{source}: every link has a parent joint: the joints form a kinematic loop")
    if not isinstance(tip, str) or not tip:
        raise UrdfError(f"{source}: give the tip link (--tip LINK)")
    for what, ln in (("tip", tip), ("base", base)):
        if ln is not None and ln not in links:
            close = ", ".join(sorted(links)[:12])
            raise UrdfError(f"{source}: {what} link {ln!r} is not in the URDF (links: {close}{', ...' if len(links) > 12 else ''})")
    if base is None:
        if len(roots) != 1:
            raise UrdfError(f"{source}: the URDF has {len(roots)} root links ({', '.join(roots)}); give --base LINK")
        base = roots[0]
    # walk from the tip up to the base
    chain, ln, seen = [], tip, set()
    while ln != base:
        if ln in seen:
            raise UrdfError(f"{source}: the joints form a kinematic loop through link {ln!r}")
        seen.add(ln)
        if ln not in parent_of:
            raise UrdfError(f"{source}: no path from base link {base!r} to tip link {tip!r} (the tip hangs from "
                            f"root link {ln!r}, not from {base!r})")
        jn = parent_of[ln]
        chain.append(jn)
        ln = joints[jn][2]
    chain.reverse()
    # mimic joints off the chain are only reported
    mimic_all = [n for n, (el, *_rest) in joints.items() if el.find("mimic") is not None]
    names, kinds, placements, local_axes, limits, merged = [], [], [], [], [], []
    T_acc = np.eye(4)
    for jn in chain:
        el, jtype, _, _ = joints[jn]
        if jtype in ("floating", "planar"):
            raise UrdfError(f"{source}: joint {jn!r} on the chain is {jtype}; only revolute, continuous, prismatic "
                            "and fixed joints make a serial robot")
        if el.find("mimic") is not None:
            other = el.find("mimic").get("joint")
            raise UrdfError(f"{source}: joint {jn!r} on the chain mimics joint {other!r}: coupled joints have one reading "
                            "for two motions, which this serial model does not represent")
        T_acc = T_acc @ _origin(el, source, jn)
        if jtype == "fixed":
            merged.append(jn)
            continue
        ax = el.find("axis")
        u = _vec(ax.get("xyz", "1 0 0") if ax is not None else "1 0 0", 3, "axis xyz", source, jn)
        nu = float(np.linalg.norm(u))
        if nu < 1e-12:
            raise UrdfError(f"{source}: joint {jn!r}: zero axis")
        lim = el.find("limit")
        lo_hi = None
        if jtype != "continuous" and lim is not None and lim.get("lower") is not None and lim.get("upper") is not None:
            try:
                lo_hi = (float(lim.get("lower")), float(lim.get("upper")))
            except ValueError:
                raise UrdfError(f"{source}: joint {jn!r}: limit lower/upper must be numbers") from None
            if not all(math.isfinite(v) for v in lo_hi):
                raise UrdfError(f"{source}: joint {jn!r}: limit lower/upper must be finite, got "
                                f"{lim.get('lower')!r:.20} / {lim.get('upper')!r:.20}")
            if lo_hi[0] > lo_hi[1]:
                raise UrdfError(f"{source}: joint {jn!r}: limit lower {lo_hi[0]:g} is above upper {lo_hi[1]:g}")
        names.append(jn)
        kinds.append(_MOVING[jtype])
        placements.append(T_acc)
        local_axes.append(u / nu)
        limits.append(lo_hi)
        T_acc = np.eye(4)
    placements.append(T_acc)
    if not kinds:
        raise UrdfError(f"{source}: no moving joint between {base!r} and {tip!r}")
    if len(kinds) > MAX_SERIAL_JOINTS:
        raise UrdfError(f"{source}: {len(kinds)} moving joints from {base!r} to {tip!r}; at most {MAX_SERIAL_JOINTS} are supported")
    _check_with_yourdfpy(data, source)  # after symcal's own checks, whose messages name the joint
    # geometry at q = 0
    axes, T = [], np.eye(4)
    for Pj, u in zip(placements[:-1], local_axes):
        T = T @ Pj
        axes.append((T[:3, 3].copy(), T[:3, :3] @ u))
    tool = T @ placements[-1]
    return _robot(root.get("name") or "robot", source, base, tip, names, "".join(kinds), axes, tool, placements,
                  local_axes, limits, tuple(m for m in mimic_all if m not in chain), tuple(merged), tols)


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


def _coincident_values(limb, inst, size, tols) -> list:
    """The robot's constant MDH values that are exactly special: angles at a multiple of
    90 degrees, lengths 0 (within the tolerances), which the conditions do not fix yet.

    The certificate (:func:`symcal.derive.error_model.serial_check`) is proved at a random
    point of the nominal values left symbolic.  A value the robot has at a special
    number there (``theta_j`` of a prismatic joint at 0: axes ``j-1, j, j+1`` in one
    plane; ``d_j = 0`` on a revolute axis: its two common normals meet it at one point)
    can make certified columns dependent on the robot (an RPPR chain at ``theta_2 = 0``
    had 18 certified columns of rank 17 on its numbers), so it is fixed as well.  The
    base and tool values (index 0 and ``n + 1``) and the fit's free choices at joint 1
    are generic by construction and are not looked at.
    """
    from symcal.model.parameters import Parameter

    found = []
    for name, value in inst.limbs[0].nominal.items():
        p = Parameter.parse_nominal(name)
        choice = p.index == 1 and p.kind in ("theta", "d")  # the fit's free choices of K_1
        if p.kind == "beta" or name in limb.fixed or not 1 <= p.index <= limb.n or choice:
            continue
        axes = (p.index, p.index + 1) if p.kind in ("a", "alpha") else (p.index - 1, p.index + 1)
        if p.kind in ("theta", "alpha"):
            quarter = round(value / (math.pi / 2))
            dev = abs(value - quarter * math.pi / 2)
            if dev <= tols[0]:
                deg = 90 * quarter % 360
                found.append((name, deg, Detected(*axes, "quarter angle", dev, tols[0], f"{name} = {deg} deg")))
        elif abs(value) <= tols[1] * size:
            kind = "intersecting" if p.kind == "a" else "zero offset"
            found.append((name, 0, Detected(*axes, kind, abs(value), tols[1] * size, f"{name} = 0")))
    return found


def _check_with_yourdfpy(data: bytes, source: str) -> None:
    """The maintained parser's view of the file (no meshes); its complaints are errors."""
    try:
        import yourdfpy
    except ImportError:  # pragma: no cover - the urdf extra
        raise UrdfError("URDF import needs yourdfpy: pip install 'symcal[urdf]'") from None
    quiet = io.StringIO()
    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        with contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
            yourdfpy.URDF.load(io.BytesIO(data), build_scene_graph=False, build_collision_scene_graph=False,
                               load_meshes=False, load_collision_meshes=False)
    except Exception as e:  # yourdfpy raises bare KeyError/ValueError on bad elements
        raise UrdfError(f"{source}: not a valid URDF ({type(e).__name__}: {_one_line(e)})") from None
    finally:
        log.setLevel(level)


# --------------------------------------------------------------------------------------
# exact conditions from the numbers
# --------------------------------------------------------------------------------------

def _angle(u, v) -> float:
    """Angle between unit vectors, accurate near 0 and π (atan2, not acos)."""
    return math.atan2(float(np.linalg.norm(np.cross(u, v))), float(np.dot(u, v)))


def detect_conditions(joints: str, axes, size: float, angle_tol: float = ANGLE_TOL, length_tol: float = LENGTH_TOL):
    """Exact conditions between joint axes, within :data:`ANGLE_TOL` and :data:`LENGTH_TOL` × size.

    Parameters
    ----------
    joints : str
        ``R``/``P`` per joint.
    axes : sequence of (point, unit direction), base coordinates at home.
    size : float
        Metres; the length tolerance is ``length_tol * size``.
    angle_tol, length_tol : float
        Radians; relative to the size (default :data:`ANGLE_TOL`, :data:`LENGTH_TOL`).

    Returns
    -------
    detected : list of Detected
    conditions : list of str
        For :meth:`symcal.model.limbs.Limb.define` (``"w1 perp w2"``, ``"w2 = w3"``).
    nominal : dict
        Fixed nominal values (``alpha_j = 180`` for antiparallel axes, ``a_j = 0``
        where adjacent axes meet or are coaxial).
    notes : list of str
    """
    n = len(joints)
    tol_len = length_tol * size
    det, conds, nominal, notes = [], [], {}, []
    Z = [None] + [np.asarray(u, float) / np.linalg.norm(u) for _, u in axes]
    Pt = [None] + [np.asarray(p, float) for p, _ in axes]

    def direction(i, k):
        ang = _angle(Z[i], Z[k])
        if abs(ang - math.pi / 2) <= angle_tol:
            return "perpendicular", abs(ang - math.pi / 2), f"w{i} perp w{k}"
        if ang <= angle_tol:
            return "parallel", ang, f"w{i} = w{k}"
        if math.pi - ang <= angle_tol:
            return "antiparallel", math.pi - ang, None
        return None, ang, None

    for j in range(1, n):
        k = j + 1
        kind, dev, cond = direction(j, k)
        if kind == "perpendicular" or kind == "parallel":
            conds.append(cond)
            det.append(Detected(j, k, kind, dev, angle_tol, cond))
        elif kind == "antiparallel":
            nominal[f"alpha{j}"] = 180
            det.append(Detected(j, k, kind, dev, angle_tol, f"alpha{j} = 180 deg"))
        # do the axes meet (or coincide)?
        r = Pt[k] - Pt[j]
        w = np.cross(Z[j], Z[k])
        if kind in ("parallel", "antiparallel"):
            dist = float(np.linalg.norm(r - (r @ Z[j]) * Z[j]))
            what = "coaxial"
        else:
            dist = abs(float(r @ w)) / float(np.linalg.norm(w))
            what = "intersecting"
        if dist <= tol_len and not (joints[j - 1] == "P" or joints[k - 1] == "P"):
            nominal[f"a{j}"] = 0
            det.append(Detected(j, k, what, dist, tol_len, f"a{j} = 0"))
            if what == "coaxial":
                notes.append(f"revolute joints {j} and {k} are coaxial: they make the same motion at every configuration "
                             "(their offsets are one parameter; the MDH+beta certificate may fall short here)")
    # across a prismatic joint the directions of its neighbours are related by constants
    for j in range(2, n):
        if joints[j - 1] != "P":
            continue
        kind, dev, cond = direction(j - 1, j + 1)
        if cond is not None:
            conds.append(cond)
            det.append(Detected(j - 1, j + 1, kind, dev, angle_tol, cond))
        elif kind == "antiparallel":
            notes.append(f"axes {j - 1} and {j + 1} are antiparallel across prismatic joint {j}; treated as generic")
    return det, conds, nominal, notes


def example_robot_data_path(relative: str | None = None) -> Path:
    """Where the ``example-robot-data`` wheel (PyPI, a cmeel package) keeps its robots:
    ``<site-packages>/cmeel.prefix/share/example-robot-data/robots``.

    Raises
    ------
    UrdfError
        If the package is not installed.
    """
    import sysconfig

    for key in ("purelib", "platlib"):
        root = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if root.is_dir():
            return root / relative if relative else root
    raise UrdfError("example-robot-data is not installed (pip install example-robot-data)")
