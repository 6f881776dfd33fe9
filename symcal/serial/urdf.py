"""Serial robots from URDF: reading the file, the chain from base to tip and its joint axes at home.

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

The chain becomes a :class:`~symcal.serial.robot.SerialRobot` with the exact conditions
its numbers show (:mod:`symcal.serial.conditions`).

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
from pathlib import Path

import numpy as np

from symcal.errors import escape_text
from symcal.model.limbs import MAX_SERIAL_JOINTS
from symcal.serial.conditions import ANGLE_TOL, LENGTH_TOL
from symcal.serial.robot import SerialRobot, UrdfError, _one_line, _robot, check_tolerances

__all__ = ["load_urdf", "parse_urdf", "example_robot_data_path", "MAX_URDF_BYTES", "TWO_LINK"]

MAX_URDF_BYTES = 16 << 20

TWO_LINK = """<robot name="two_link">
  <link name="base"/><link name="l1"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="tip"/>
    <origin xyz="0.5 0 0.1"/><axis xyz="0 0 1"/></joint>
</robot>"""

_MOVING = {"revolute": "R", "continuous": "R", "prismatic": "P"}
_KNOWN = set(_MOVING) | {"fixed", "floating", "planar"}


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
    at most :data:`~symcal.serial.robot.MAX_TOL`); the fitted instance then uses the exact values.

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
    root = _parse_xml(data, source)
    links, joints, parent_of = _tree(root, source)
    base, chain = _chain(source, links, joints, parent_of, tip, base)
    # mimic joints off the chain are only reported
    mimic_all = [n for n, (el, *_rest) in joints.items() if el.find("mimic") is not None]
    names, kinds, placements, local_axes, limits, merged = _moving_joints(source, joints, chain)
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


def _parse_xml(data: bytes, source: str):
    """The ``<robot>`` element of strictly parsed XML, its names checked."""
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise UrdfError(f"{source}: malformed XML: {_one_line(e)}") from None
    if "xacro" in data.decode("utf-8", "replace") and any("xacro" in (el.tag or "") for el in root.iter()):
        raise UrdfError(f"{source}: the file uses xacro macros; expand it first (xacro robot.urdf.xacro > robot.urdf)")
    if root.tag != "robot":
        raise UrdfError(f"{source}: the root element is <{root.tag}>, expected <robot>")
    _check_names(source, root)
    return root


def _tree(root, source: str) -> tuple:
    """``(links, joints, parent_of)``: the link names, ``joint name -> (element, type, parent, child)``
    and ``child link -> joint name``, checked to be a tree."""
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
    return links, joints, parent_of


def _chain(source: str, links, joints, parent_of, tip, base) -> tuple:
    """``(base, chain)``: the base link (default the one root) and the joint names from it to ``tip``."""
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
    return base, chain


def _moving_joints(source: str, joints, chain) -> tuple:
    """``(names, kinds, placements, local_axes, limits, merged)`` of the chain's moving joints,
    fixed joints merged into the next placement (``n + 1`` placements)."""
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
        lo_hi = _limits(el, jtype, source, jn)
        names.append(jn)
        kinds.append(_MOVING[jtype])
        placements.append(T_acc)
        local_axes.append(u / nu)
        limits.append(lo_hi)
        T_acc = np.eye(4)
    placements.append(T_acc)
    return names, kinds, placements, local_axes, limits, merged


def _limits(el, jtype: str, source: str, jn: str):
    """A moving joint's ``(lower, upper)``, or None (continuous, or not given)."""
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
    return lo_hi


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
