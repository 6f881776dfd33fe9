"""A serial robot written as a TOML spec: one ``[[limbs]]`` table with ``actuated = "all"``, its
joint axes at home and the tool frame, read into a :class:`~symcal.serial.urdf.SerialRobot`.
"""

from __future__ import annotations

import re

from symcal.model.limbs import MAX_SERIAL_JOINTS, Limb
from symcal.model.specs import _check_name, _describe, _error, _unknown_key
from symcal.numeric.spec_geometry import general_axes, platform_home
from symcal.serial.urdf import UrdfError
from symcal.serial.robot import serial_robot_from_axes

__all__ = ["SERIAL_LIMB_KEYS", "serial_spec"]


SERIAL_LIMB_KEYS = ("joints", "actuated", "axes", "copies", "name")


def serial_spec(data: dict, tables: list, name: str, source: str):
    """A serial robot spec: one ``[[limbs]]`` table with ``actuated = "all"``, ``joints``
    (R and P), ``axes`` (one list of ``{point, direction}``, as in the general form) and
    ``[platform]`` = the tool frame at home.  Conditions are detected from the axes
    (:func:`symcal.serial.conditions.detect_conditions`); returns a :class:`symcal.serial.urdf.SerialRobot`."""
    if len(tables) != 1:
        raise _error(source, "limbs", f'a serial robot (actuated = "all") is one [[limbs]] table, got {len(tables)}')
    table = tables[0]
    for key in table:
        if key not in SERIAL_LIMB_KEYS:
            raise _unknown_key(source, "limbs[1]", key, SERIAL_LIMB_KEYS)
    if table.get("copies", 1) != 1:
        raise _error(source, "limbs[1].copies", "a serial robot has one copy")
    joints = table.get("joints")
    if not isinstance(joints, str) or not re.fullmatch(r"[RP]{1,32}", joints):
        raise _error(source, "limbs[1].joints", f"a serial robot's joints are a string of R and P, got {_describe(joints)}")
    if len(joints) > MAX_SERIAL_JOINTS:
        raise _error(source, "limbs[1].joints", f"{len(joints)} joints; at most {MAX_SERIAL_JOINTS} are supported")
    if "axes" not in table:
        raise _error(source, "limbs[1]", 'missing "axes" (one {point, direction} per joint, base coordinates at home)')
    if "platform" not in data:
        raise _error(source, "", "missing [platform]: the tool frame at home (home = [[4x4]] or position + rpy_deg)")
    stand_in = Limb.define(joints, serial=True)
    axes = general_axes(source, "limbs[1].axes", table["axes"], stand_in, 1)[0]
    tool = platform_home(source, data)
    try:
        return serial_robot_from_axes(_check_name(source, "limbs[1].name", table["name"]) if "name" in table else name,
                                      joints, axes, tool, source=source)
    except UrdfError as e:
        raise _error(source, "limbs[1].axes", str(e).split(": ", 1)[-1], type(e)) from None
