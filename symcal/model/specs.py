"""Mechanism specs in TOML: parse, validate, build a :class:`Mechanism`.

A spec names the mechanism and lists its limbs as ``[[limbs]]`` tables::

    name = "3-PRS"

    [[limbs]]
    joints = "PRS"
    actuated = 1                  # 1-based index in the expanded chain; omit for a passive limb
    conditions = ["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"]
    copies = 3                    # optional, 1..12 (default 1)
    nominal = { a1 = 0 }          # optional fixed nominal MDH+beta values
    name = "leg"                  # optional (default: the joint string / catalog name)

Limb keys:

``joints``
    Joint string of R, P, U, S (required unless ``catalog`` is given).
``catalog``
    A catalog limb (``RPS``, ``UPS``, ... case-insensitive): joints, actuated
    joint, conditions and nominal coincidences default to the catalog's.
``actuated``
    1-based index of the actuated joint.  Omitted: passive, or the catalog's
    actuated joint when ``catalog`` is given.
``conditions``
    Array of conditions (``"w1 perp w2"``, ``"w2 = w3"``).  Omitted and the
    joint string is a catalog key (or ``catalog`` is given): the catalog's
    conditions *and* nominal coincidences are used, with ``nominal`` merged on
    top.  Given explicitly: only these conditions and the user's ``nominal``.
``nominal``
    Table of fixed nominal values: lengths ``a_j``, ``d_j``; angles
    ``alpha_j``, ``theta_j`` in degrees (multiples of 90).
``copies``, ``name``
    Repetitions of the limb (1..12) and its name.  Limbs of the mechanism are
    named ``L{k}:{name}``, numbered across the whole mechanism.

The nominal geometry of a real machine (optional) is a ``[platform]`` table
(``home``: the platform frame at home, or ``position`` + ``rpy_deg``) plus, per
limb table, either ``axes`` (general form: per copy one ``{point, direction}`` per
one-DOF joint, base coordinates at home) or ``base_joints`` + ``platform_joints``
(compact form, with optional ``base_axes`` and ``rod_length``), and optionally
``home_reading`` (one per copy); see :func:`attach_geometry`.

Every problem raises :class:`~symcal.errors.SpecError` (or its subclass
:class:`~symcal.errors.ContradictionError`) with a one-line message
``<source>: <location>: <problem>``, where the location is a key path such as
``limbs[2].actuated`` (limb tables are counted from 1).

>>> m = parse_spec('name = "3-RPS"\\n[[limbs]]\\ncatalog = "RPS"\\ncopies = 3\\n')
>>> m.dof, [l.name for l in m.limbs]
(3, ['L1:RPS', 'L2:RPS', 'L3:RPS'])
>>> m == catalog_mechanism("3-RPS")
True
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import stat
import tomllib
import unicodedata
from decimal import Decimal
from pathlib import Path

from symcal.errors import SpecError
from symcal.errors import escape_text
from symcal.model.limbs import (CATALOG, MAX_JOINTS, MAX_SERIAL_JOINTS, Condition, Limb, catalog_limb, catalog_nominal_by,
                    exact_number, expand_joints, implied_conditions, spherical_joint_of)
from symcal.model.mechanisms import ALIASES, MECHANISMS, Mechanism, catalog_mechanism, catalog_names

__all__ = ["load_spec", "parse_spec", "resolve", "attach_geometry", "TOP_KEYS", "LIMB_KEYS", "MAX_NAME", "MAX_COPIES"]

TOP_KEYS = ("name", "limbs", "platform", "target", "motion", "overconstrained")
LIMB_KEYS = ("joints", "catalog", "actuated", "conditions", "copies", "nominal", "name", "held",
             "axes", "home_reading", "base_joints", "platform_joints", "base_axes", "rod_length", "crank_joints")
MAX_NAME = 64
MAX_COPIES = 12
MAX_LIMBS = 12
MAX_FILE_BYTES = 1 << 20

_NOMINAL_KEY_RE = re.compile(r"(theta|d|a|alpha|beta)(0|[1-9][0-9]*)")
_BARE_KEY_RE = re.compile(r"[A-Za-z0-9_-]+")


# ---------------------------------------------------------------------------------------
# messages
# ---------------------------------------------------------------------------------------

def _escape(text: str) -> str:
    """Make text safe for a one-line message (:func:`symcal.errors.escape_text`)."""
    return escape_text(text)


def _quote(text: str, limit: int = 40) -> str:
    short = text if len(text) <= limit else text[:limit] + "..."
    return '"' + _escape(short.replace("\\", "\\\\").replace('"', '\\"')) + '"'


def _describe(value) -> str:
    """A short, one-line description of a TOML value for 'got ...'."""
    if isinstance(value, str):
        return _quote(value)
    if isinstance(value, bool):
        return f"{'true' if value else 'false'} (a boolean)"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, Decimal):  # TOML floats are read as Decimal: exactly as written
        return str(value)
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return f"a date/time ({value})"


def _key(key: str) -> str:
    return key if _BARE_KEY_RE.fullmatch(key) else _quote(key)


def _error(source: str, where: str, problem: str, cls: type = SpecError) -> SpecError:
    text = f"{source}: {where}: {problem}" if where else f"{source}: {problem}"
    return cls(_escape(text))


def _unknown_key(source: str, where: str, key: str, allowed: tuple) -> SpecError:
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return _error(source, where, f"unknown key {_quote(key)} (allowed: {', '.join(allowed)}){hint}")


# ---------------------------------------------------------------------------------------
# value checks
# ---------------------------------------------------------------------------------------

def _check_name(source: str, where: str, value) -> str:
    if not isinstance(value, str):
        raise _error(source, where, f"expected a string, got {_describe(value)}")
    if not value.strip():
        raise _error(source, where, "expected a non-empty name")
    if len(value) > MAX_NAME:
        raise _error(source, where, f"name is {len(value)} characters long; at most {MAX_NAME} are allowed")
    for pos, ch in enumerate(value, 1):
        cat = unicodedata.category(ch)
        if cat[0] == "C" or cat in ("Zl", "Zp"):
            raise _error(
                source, where, f"name contains a control character U+{ord(ch):04X} at position {pos}; use plain text"
            )
    return value


def _check_int(source: str, where: str, value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _error(source, where, f"expected {what}, got {_describe(value)}")
    return value


def _check_number(source: str, where: str, value) -> int | float | Decimal:
    if isinstance(value, bool) or not isinstance(value, (int, float, Decimal)):
        raise _error(source, where, f"expected a number, got {_describe(value)}")
    if isinstance(value, Decimal) and not value.is_finite():
        raise _error(source, where, f"expected a finite number, got {_describe(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise _error(source, where, f"expected a finite number, got {_describe(value)}")
    return value


# ---------------------------------------------------------------------------------------
# parsing
# ---------------------------------------------------------------------------------------

def _clean_source(source) -> str:
    return _escape(str(source))


def load_spec(path) -> Mechanism:
    """Read a TOML spec file and build its :class:`Mechanism`.

    Raises
    ------
    SpecError
        File missing, a directory, unreadable, too large, not UTF-8, or any
        problem :func:`parse_spec` reports.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise SpecError(f"expected a file path, got {type(path).__name__}")
    source = _clean_source(os.fspath(path))
    p = Path(path)
    try:
        # stat first: opening a FIFO or a device could block or never end
        st = os.stat(p)
        if stat.S_ISDIR(st.st_mode):
            raise _error(source, "", "is a directory, expected a .toml spec file")
        if not stat.S_ISREG(st.st_mode):
            raise _error(source, "", f"is not a regular file ({_file_kind(st.st_mode)}), expected a .toml spec file")
        with open(p, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except SpecError:
        raise
    except FileNotFoundError:
        raise _error(source, "", "file not found") from None
    except IsADirectoryError:
        raise _error(source, "", "is a directory, expected a .toml spec file") from None
    except PermissionError:
        raise _error(source, "", "permission denied") from None
    except (OSError, ValueError) as e:  # ValueError: e.g. an embedded NUL in the path
        raise _error(source, "", f"cannot read file: {e.strerror if isinstance(e, OSError) and e.strerror else e}") from None
    if len(data) > MAX_FILE_BYTES:
        raise _error(source, "", f"file is larger than {MAX_FILE_BYTES} bytes; a spec is a short text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise _error(
            source, "", f"not valid UTF-8 text (byte 0x{data[e.start]:02x} at line {line}, offset {e.start}); save the file as UTF-8"
        ) from None
    if text.startswith("\ufeff"):
        text = text[1:]
    return _parse(text, source)


def _file_kind(mode: int) -> str:
    for test, what in ((stat.S_ISFIFO, "a named pipe"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return "not a plain file"


def parse_spec(text: str, source: str = "<string>") -> Mechanism:
    """Parse TOML spec text and build its :class:`Mechanism` (``source`` names it in messages)."""
    source = _clean_source(source)
    if not isinstance(text, str):
        raise _error(source, "", f"expected TOML text (str), got {type(text).__name__}")
    return _parse(text, source)


def _parse(text: str, source: str) -> Mechanism:
    try:
        data = tomllib.loads(text, parse_float=Decimal)  # every float exactly as written (limbs.exact_number)
    except tomllib.TOMLDecodeError as e:
        raise _error(source, "", f"TOML syntax error: {e}") from None
    except RecursionError:
        raise _error(source, "", "TOML syntax error: arrays or tables nested too deeply") from None
    except ValueError as e:  # e.g. an integer literal beyond Python's digit limit
        raise _error(source, "", f"TOML syntax error: {e}") from None
    return _build(data, source)


def _build(data: dict, source: str) -> Mechanism:
    for key in data:
        if key not in TOP_KEYS:
            raise _unknown_key(source, "", key, TOP_KEYS)
    if "name" not in data:
        raise _error(source, "", 'missing required key "name" (the mechanism name, e.g. name = "3-PRS")')
    name = _check_name(source, "name", data["name"])
    if "limbs" not in data:
        raise _error(source, "", 'missing required key "limbs" (add [[limbs]] tables)')
    tables = data["limbs"]
    if not isinstance(tables, list):
        raise _error(source, "limbs", f"expected an array of tables ([[limbs]]), got {_describe(tables)}")
    if not tables:
        raise _error(source, "limbs", "empty; a mechanism needs at least one [[limbs]] table")
    if len(tables) > MAX_LIMBS:
        raise _error(source, "limbs", f"{len(tables)} limb tables; at most {MAX_LIMBS} limbs are supported")

    if any(isinstance(t, dict) and t.get("actuated") == "all" for t in tables):
        return _serial_spec(data, tables, name, source)
    limbs: list[Limb] = []
    for i, table in enumerate(tables, 1):
        limb, copies = _limb(table, source, f"limbs[{i}]")
        if len(limbs) + copies > MAX_LIMBS:
            raise _error(
                source, f"limbs[{i}].copies" if copies > 1 else "limbs",
                f"{len(limbs) + copies} limbs in total (counting copies); at most {MAX_LIMBS} are supported",
            )
        k = len(limbs) + 1
        limbs += [limb.renamed(f"L{k + c}:{limb.name}") for c in range(copies)]
    motion = data.get("motion", "")
    if not isinstance(motion, str) or motion not in ("", "translational", "planar"):
        raise _error(source, "motion", f"expected \"translational\" or \"planar\", got {_describe(motion)}")
    over = data.get("overconstrained", False)
    if not isinstance(over, bool):
        raise _error(source, "overconstrained", f"expected true or false, got {_describe(over)}")
    try:
        mech = Mechanism.define(name, limbs, origin=source, motion=motion, overconstrained=over)
    except SpecError as e:
        raise _error(source, "limbs", str(e), type(e)) from e
    if motion == "translational" or any(l.held for l in mech.limbs):
        from symcal.derive.variety import limb_variety

        for i, l in enumerate(mech.limbs):
            if l.has_variety:
                try:
                    limb_variety(l)
                except SpecError as e:
                    key = "motion" if motion == "translational" and not l.held else f"limbs.held ({l.name})"
                    raise _error(source, key, str(e), type(e)) from e
        if any(k in t for t in tables if isinstance(t, dict) for k in ("base_joints", "platform_joints")):
            raise _error(source, "motion" if motion else "limbs.held",
                         "the compact geometry forms do not take held conditions or a translational motion yet "
                         "(give the axes in the general form)")
    return _with_target(attach_geometry(mech, data, source), data, source)


# --- calibration: the nominal probe/target point (optional top-level key) -------------------------
def _with_target(mech: Mechanism, data: dict, source: str) -> Mechanism:
    """``target = [x, y, z]``: the nominal probe/target point in platform coordinates (metres)."""
    if "target" not in data:
        return mech
    t = data["target"]
    if not isinstance(t, list) or len(t) != 3:
        raise _error(source, "target", f"expected [x, y, z] (the probe point in platform coordinates), got {_describe(t)}")
    vals = [_check_number(source, f"target[{k + 1}]", v) for k, v in enumerate(t)]
    if any(not math.isfinite(float(v)) or abs(float(v)) > 1e3 for v in vals):
        raise _error(source, "target", "coordinates must be finite and at most 1000 m in magnitude")
    return dataclasses.replace(mech, target=tuple(float(v) for v in vals))


def _limb(table, source: str, where: str) -> tuple[Limb, int]:
    if not isinstance(table, dict):
        raise _error(source, where, f"expected a table ([[limbs]]), got {_describe(table)}")
    for key in table:
        if key not in LIMB_KEYS:
            raise _unknown_key(source, where, key, LIMB_KEYS)

    # catalog reference
    entry = None
    if "catalog" in table:
        ref = table["catalog"]
        if not isinstance(ref, str):
            raise _error(source, f"{where}.catalog", f"expected a catalog limb name, got {_describe(ref)}")
        if ref.upper() not in CATALOG:
            raise _error(source, f"{where}.catalog", f"unknown catalog limb {_quote(ref)}; catalog limbs: {', '.join(CATALOG)}")
        entry_key = ref.upper()
        entry = CATALOG[entry_key]

    # joints
    if "joints" in table:
        joints = table["joints"]
        if not isinstance(joints, str):
            raise _error(source, f"{where}.joints", f"expected a joint string such as \"UPS\", got {_describe(joints)}")
        if len(joints) > MAX_JOINTS:
            raise _error(
                source, f"{where}.joints",
                f"{_quote(joints)} has {len(joints)} letters; a limb has at most {MAX_JOINTS} one-DOF joints",
            )
        if entry is not None and joints != entry.joints:
            raise _error(
                source, f"{where}.joints",
                f"{_quote(joints)} differs from catalog limb {entry_key} ({entry.joints}); give one of joints or catalog",
            )
    elif entry is not None:
        joints = entry.joints
    else:
        raise _error(source, where, 'missing required key "joints" (e.g. joints = "UPS"), or give catalog = "UPS"')
    try:
        kinds = expand_joints(joints)
    except SpecError as e:
        raise _error(source, f"{where}.joints", str(e), type(e)) from e
    n = len(kinds)
    if entry is None and joints in CATALOG:
        entry, entry_key = CATALOG[joints], joints

    # actuated joint
    if "actuated" in table:
        actuated = _check_int(source, f"{where}.actuated", table["actuated"], "an integer joint index")
        if not 1 <= actuated <= n:
            raise _error(
                source, f"{where}.actuated",
                f"joint {actuated} is out of range 1..{n} for {_quote(joints)} ({' '.join(kinds)})",
            )
        inside = spherical_joint_of(joints, actuated)
        if inside is not None:
            raise _error(
                source, f"{where}.actuated",
                f"joint {actuated} is one of the axes {inside[0]}-{inside[1]} of the S joint of {_quote(joints)}; "
                f"a spherical joint is passive: actuate an R, P or U axis",
            )
    else:
        actuated = entry.actuated if "catalog" in table else None

    # conditions; catalog defaults
    base_nominal: dict = {}
    conditions_given = "conditions" in table
    if conditions_given:
        raw = table["conditions"]
        if not isinstance(raw, list):
            raise _error(source, f"{where}.conditions", f"expected an array of strings such as [\"w1 perp w2\"], got {_describe(raw)}")
        conditions = []
        for j, text in enumerate(raw, 1):
            w = f"{where}.conditions[{j}]"
            if not isinstance(text, str):
                raise _error(source, w, f"expected a string such as \"w1 perp w2\", got {_describe(text)}")
            if len(text) > 100:
                raise _error(source, w, f"condition {_quote(text)} is too long; expected 'wI perp wK' or 'wI = wK'")
            try:
                cond = Condition.parse(text)
            except SpecError as e:
                raise _error(source, w, str(e), type(e)) from e
            if cond.k > n + 1:
                raise _error(source, w, f"'{cond.ascii}' refers to w{cond.k}, but {_quote(joints)} has axes w0..w{n + 1} only")
            conditions.append(cond)
    elif entry is not None:
        conditions = list(entry.conditions)
    else:
        conditions = []
    # the catalog's conditions (written, or omitted) -> the catalog's coincidences too
    matches_catalog = entry is not None and (
        not conditions_given or _same_conditions(joints, conditions, entry.conditions)
    )

    # nominal values: each key checked on its own first, for a precise location
    user_nominal: dict = {}
    if "nominal" in table:
        raw = table["nominal"]
        if not isinstance(raw, dict):
            raise _error(source, f"{where}.nominal", f"expected a table of numbers such as {{ a1 = 0 }}, got {_describe(raw)}")
        for key, value in raw.items():
            if not _NOMINAL_KEY_RE.fullmatch(key):
                raise _error(
                    source, f"{where}.nominal",
                    f"unknown nominal parameter {_quote(key)} (expected a_j, d_j, alpha_j, theta_j or beta_j, e.g. a1)",
                )
            w = f"{where}.nominal.{key}"
            _check_number(source, w, value)
            try:
                Limb.define(joints, None, (), {key: value})
            except SpecError as e:
                raise _error(source, w, str(e), type(e)) from e
            user_nominal[key] = value
    notes: list[str] = []
    if matches_catalog and (not conditions_given or "nominal" not in table):
        # the catalog's coincidences, with the user's values merged on top
        base_nominal = dict(entry.nominal)
        if conditions_given:
            notes.append(
                f"the conditions are catalog limb {entry_key}'s, so its nominal coincidences "
                f"{_show_nominal(entry.nominal)} are used (give nominal = {{ ... }} to choose them yourself)"
            )
    elif matches_catalog:
        theirs = {k: exact_number(v, k) for k, v in entry.nominal}
        mine = {k: exact_number(v, k) for k, v in user_nominal.items()}
        missing = [(k, v) for k, v in theirs.items() if mine.get(k) != v]
        if missing:
            notes.append(
                f"the conditions are catalog limb {entry_key}'s, but its nominal coincidences "
                f"{_show_nominal(entry.nominal)} are not all fixed here ({_show_nominal(missing)} are not): "
                f"the limb is analysed without them"
            )
    nominal = {**base_nominal, **user_nominal}
    nominal_by = {**(catalog_nominal_by(entry_key) if base_nominal else {}), **{k: "given" for k in user_nominal}}

    # copies and name
    copies = 1
    if "copies" in table:
        copies = _check_int(source, f"{where}.copies", table["copies"], "a positive integer")
        if not 1 <= copies <= MAX_COPIES:
            raise _error(source, f"{where}.copies", f"expected 1..{MAX_COPIES}, got {copies}")
    if "name" in table:
        name = _check_name(source, f"{where}.name", table["name"])
    else:
        name = entry_key if "catalog" in table else joints

    held = []
    if "held" in table:
        raw = table["held"]
        if not isinstance(raw, list):
            raise _error(source, f"{where}.held", f"expected an array of strings such as [\"w1 = w5\"], got {_describe(raw)}")
        for j, text in enumerate(raw, 1):
            w = f"{where}.held[{j}]"
            if not isinstance(text, str) or len(text) > 100:
                raise _error(source, w, f"expected a condition string such as \"w1 = w5\", got {_describe(text)}")
            try:
                held.append(Condition.parse(text))
            except SpecError as e:
                raise _error(source, w, str(e), type(e)) from e
    try:
        limb = Limb.define(joints, actuated, conditions, nominal, name=name, nominal_by=nominal_by,
                           origin=f"{source}: {where}", notes=notes, held=held)
    except SpecError as e:
        raise _error(source, where, str(e), type(e)) from e
    return limb, copies


def _same_conditions(joints: str, given, catalog) -> bool:
    """Do two condition lists say the same, counting what the joint types imply?"""
    implied = set(implied_conditions(joints))
    return set(given) | implied == {Condition.parse(c) for c in catalog} | implied


def _show_nominal(items) -> str:
    return "{" + ", ".join(f"{k}={v}" for k, v in items) + "}"


# ---------------------------------------------------------------------------------------
# the machine's nominal geometry: [platform] and the geometry keys of [[limbs]]
# (kept in this block; the numbers are fitted and checked by symcal.numeric.instance)
# ---------------------------------------------------------------------------------------

PLATFORM_KEYS = ("home", "position", "rpy_deg")
GENERAL_KEYS = ("axes",)
COMPACT_KEYS = ("base_joints", "platform_joints", "base_axes", "rod_length", "crank_joints")
AXIS_KEYS = ("point", "direction")


#: Largest magnitude of a coordinate of a given geometry (positions and points in metres, directions,
#: angles in degrees): beyond it the spec is not a machine's (1e300 m overflowed into "the platform
#: joint coincides with the base joint (distance inf m)").
MAX_COORDINATE = 1e6


def _vector(source: str, where: str, value, length: int = 3) -> list:
    if not isinstance(value, list) or len(value) != length:
        raise _error(source, where, f"expected an array of {length} numbers, got {_describe(value)}"
                     + (f" of length {len(value)}" if isinstance(value, list) else ""))
    out = [float(_check_number(source, f"{where}[{i}]", v)) for i, v in enumerate(value, 1)]
    for i, v in enumerate(out, 1):
        if not abs(v) <= MAX_COORDINATE:
            raise _error(source, f"{where}[{i}]", f"{v:.3g} is not a machine's coordinate (at most {MAX_COORDINATE:g} "
                                                  "in magnitude; lengths are metres)")
    return out


def _vectors(source: str, where: str, value, count: int, what: str) -> list:
    if not isinstance(value, list):
        raise _error(source, where, f"expected an array of {count} {what} (one per copy), got {_describe(value)}")
    if len(value) != count:
        raise _error(source, where, f"expected {count} {what} (one per copy), got {len(value)}")
    return [_vector(source, f"{where}[{c}]", v) for c, v in enumerate(value, 1)]


def _rpy(roll: float, pitch: float, yaw: float) -> list:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (fixed axes x, y, z; degrees) as rows."""
    cr, sr = math.cos(math.radians(roll)), math.sin(math.radians(roll))
    cp, sp_ = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
    cy, sy = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    return [
        [cy * cp, cy * sp_ * sr - sy * cr, cy * sp_ * cr + sy * sr],
        [sy * cp, sy * sp_ * sr + cy * cr, sy * sp_ * cr - cy * sr],
        [-sp_, cp * sr, cp * cr],
    ]


def _platform_home(source: str, data: dict):
    from symcal.numeric.instance import check_platform_frame

    table = data["platform"]
    if not isinstance(table, dict):
        raise _error(source, "platform", f"expected a table ([platform]), got {_describe(table)}")
    for key in table:
        if key not in PLATFORM_KEYS:
            raise _unknown_key(source, "platform", key, PLATFORM_KEYS)
    if "home" in table:
        if "position" in table or "rpy_deg" in table:
            raise _error(source, "platform", "give either home (a 4x4 matrix) or position and rpy_deg, not both")
        rows = table["home"]
        if not isinstance(rows, list) or len(rows) != 4:
            raise _error(source, "platform.home", f"expected a 4x4 matrix (4 rows of 4 numbers), got {_describe(rows)}")
        T = [_vector(source, f"platform.home[{r}]", row, 4) for r, row in enumerate(rows, 1)]
    elif "position" in table:
        pos = _vector(source, "platform.position", table["position"])
        rpy = _vector(source, "platform.rpy_deg", table["rpy_deg"]) if "rpy_deg" in table else [0.0, 0.0, 0.0]
        R = _rpy(*rpy)
        T = [R[0] + [pos[0]], R[1] + [pos[1]], R[2] + [pos[2]], [0.0, 0.0, 0.0, 1.0]]
    else:
        raise _error(source, "platform", 'missing the home pose: home = [[4x4]] or position = [x, y, z] (with rpy_deg)')
    try:
        return check_platform_frame(T)
    except SpecError as e:
        raise _error(source, "platform.home" if "home" in table else "platform.rpy_deg", str(e), type(e)) from e


def _general_axes(source: str, where: str, raw, limb: Limb, copies: int) -> list:
    if not isinstance(raw, list):
        raise _error(source, where, f"expected an array with one list of axes per copy ({copies}), got {_describe(raw)}")
    if len(raw) != copies:
        raise _error(source, where, f"expected {copies} lists of axes (one per copy), got {len(raw)}")
    out = []
    for c, axes in enumerate(raw, 1):
        w = f"{where}[{c}]"
        if not isinstance(axes, list):
            raise _error(source, w, f"expected an array of {limb.n} axes {{point = [...], direction = [...]}}, got {_describe(axes)}")
        if len(axes) != limb.n:
            raise _error(source, f"{w} (copy {c})", f"{limb.joints} has {limb.n} one-DOF joints ({' '.join(limb.kinds)}), "
                         f"so {limb.n} axes are needed; got {len(axes)}")
        lines = []
        for j, ax in enumerate(axes, 1):
            wj = f"{w}[{j}]"
            if not isinstance(ax, dict):
                raise _error(source, wj, f"expected a table {{point = [x, y, z], direction = [x, y, z]}}, got {_describe(ax)}")
            for key in ax:
                if key not in AXIS_KEYS:
                    raise _unknown_key(source, wj, key, AXIS_KEYS)
            for key in AXIS_KEYS:
                if key not in ax:
                    raise _error(source, wj, f'missing required key "{key}"')
            p = _vector(source, f"{wj}.point", ax["point"])
            u = _vector(source, f"{wj}.direction", ax["direction"])
            if math.sqrt(sum(x * x for x in u)) < 1e-12:
                raise _error(source, f"{wj}.direction (copy {c}, joint {j})", f"zero direction {u}; give the axis direction")
            lines.append((tuple(p), tuple(u)))
        out.append(lines)
    return out


def attach_geometry(mech: Mechanism, data: dict, source: str) -> Mechanism:
    """The mechanism with the spec's nominal geometry attached (``mech.geometry``), or
    ``mech`` unchanged when the spec gives none.

    Keys: ``[platform]`` ``home`` (4×4, base coordinates) or ``position`` +
    ``rpy_deg`` (``Rz(yaw) Ry(pitch) Rx(roll)``, degrees); per ``[[limbs]]`` table
    either the general form ``axes`` (per copy, one ``{point, direction}`` per
    one-DOF joint) or the compact form ``base_joints``, ``platform_joints``
    (platform coordinates), optional ``base_axes`` and ``rod_length``, and for RUS
    ``crank_joints``
    (:func:`symcal.numeric.instance.axes_from_joints`); optional ``home_reading`` (one per
    copy).  The geometry is fitted and checked here
    (:func:`symcal.numeric.instance.instance_from_axes`); a violation is one line naming the
    file, the key, the copy and the condition with its measured deviation.
    """
    from dataclasses import replace

    from symcal.errors import SingularError
    from symcal.numeric.instance import COMPACT_FAMILIES, GivenGeometry, GivenGeometryError, axes_from_joints, instance_from_axes

    tables = data["limbs"]
    geo_keys = GENERAL_KEYS + COMPACT_KEYS + ("home_reading",)
    has = [any(k in t for k in geo_keys) for t in tables]
    if not any(has) and "platform" not in data:
        return mech
    if "platform" not in data:
        t = has.index(True) + 1
        raise _error(source, f"limbs[{t}]", "geometry keys need the platform's home pose: add [platform] home = [[4x4]]")
    P = _platform_home(source, data)
    if not any(has):
        raise _error(source, "platform", "the platform's home pose is given but no limb's geometry: give axes "
                     "(or base_joints and platform_joints) in every [[limbs]] table, or remove [platform]")
    if not all(has):
        t = has.index(False) + 1
        raise _error(source, f"limbs[{t}]", "the machine's geometry is given for the other limbs: give axes "
                     "(or base_joints and platform_joints) for this limb too")
    axes, readings, origin, forms = [], [], [], []
    k = 0
    for t, table in enumerate(tables, 1):
        where = f"limbs[{t}]"
        limb = mech.limbs[k]
        copies = table.get("copies", 1)
        general = "axes" in table
        compact = [key for key in COMPACT_KEYS if key in table]
        if general and compact:
            raise _error(source, where, f"give either axes (general form) or {', '.join(compact)} (compact form), not both")
        if general:
            axes += _general_axes(source, f"{where}.axes", table["axes"], limb, copies)
            forms.append("axes")
        else:
            for key in ("base_joints", "platform_joints"):
                if key not in table:
                    raise _error(source, where, f'missing "{key}" (the compact form needs base_joints and platform_joints), or give axes')
            if limb.joints not in COMPACT_FAMILIES:
                raise _error(source, where, f"no compact form for {_quote(limb.joints)} (compact forms: "
                             f"{', '.join(COMPACT_FAMILIES)}); give axes")
            B = _vectors(source, f"{where}.base_joints", table["base_joints"], copies, "base joint centres")
            S = _vectors(source, f"{where}.platform_joints", table["platform_joints"], copies, "platform joint centres")
            A = _vectors(source, f"{where}.base_axes", table["base_axes"], copies, "directions") if "base_axes" in table else None
            rods = None
            if "rod_length" in table:
                raw = table["rod_length"]
                if isinstance(raw, list):
                    if len(raw) != copies:
                        raise _error(source, f"{where}.rod_length", f"expected {copies} lengths (one per copy), got {len(raw)}")
                    rods = [float(_check_number(source, f"{where}.rod_length[{c}]", v)) for c, v in enumerate(raw, 1)]
                else:
                    rods = float(_check_number(source, f"{where}.rod_length", raw))
                if limb.joints not in ("PUS", "PRS", "RUS"):
                    raise _error(source, f"{where}.rod_length",
                                 f"rod_length is for PUS, PRS and RUS limbs, not {_quote(limb.joints)}")
            Cj = None
            if limb.joints == "RUS":
                if "crank_joints" not in table:
                    raise _error(source, where, 'missing "crank_joints" (the U centres at home; the compact form of RUS needs them)')
                Cj = _vectors(source, f"{where}.crank_joints", table["crank_joints"], copies, "U centres")
            elif "crank_joints" in table:
                raise _error(source, f"{where}.crank_joints", f"crank_joints is for RUS limbs, not {_quote(limb.joints)}")
            try:
                axes += axes_from_joints(limb.joints, B, S, P, A, rods, Cj)
            except GivenGeometryError as e:
                key = e.key or "platform_joints"
                key = f"{where}.{key}" + (f"[{e.limb + 1}]" if key != "rod_length" or isinstance(rods, list) else "")
                raise _error(source, f"{key} (copy {e.limb + 1})", e.problem) from None
            forms.append(limb.joints)
        if "home_reading" in table:
            raw = table["home_reading"]
            w = f"{where}.home_reading"
            if limb.actuated is None:
                raise _error(source, w, "a passive limb has no actuated reading")
            if not isinstance(raw, list) or len(raw) != copies:
                raise _error(source, w, f"expected {copies} numbers (one per copy), got {_describe(raw)}")
            readings += [float(_check_number(source, f"{w}[{c}]", v)) for c, v in enumerate(raw, 1)]
        else:
            readings += [0.0 if limb.actuated else None] * copies
        origin += [(t, c, general) for c in range(1, copies + 1)]
        k += copies
    try:
        instance_from_axes(mech, axes, P, readings)
    except GivenGeometryError as e:
        t, c, general = origin[e.limb]
        n = mech.limbs[e.limb].n
        if e.joint is not None and e.joint > n:
            key, what = "platform.home", f"copy {c} of limbs[{t}]"
        elif general:
            key = f"limbs[{t}].axes[{c}]" + (f"[{e.joint}]" if e.joint is not None else "")
            what = f"copy {c}" + (f", joint {e.joint}" if e.joint is not None else "")
        else:
            key, what = f"limbs[{t}]", f"copy {c}" + (f", derived axis {e.joint}" if e.joint is not None else "")
        raise _error(source, f"{key} ({what})", e.problem) from None
    except SingularError as e:
        raise _error(source, "platform.home", str(e), type(e)) from None
    geometry = GivenGeometry(
        platform=tuple(tuple(float(v) for v in row) for row in P),
        axes=tuple(tuple((tuple(p), tuple(u)) for p, u in ls) for ls in axes),
        home_reading=tuple(readings),
        form="+".join(dict.fromkeys(forms)),
    )
    return replace(mech, geometry=geometry)


# ---------------------------------------------------------------------------------------
# a serial robot: one limb, every joint measured (actuated = "all")
# ---------------------------------------------------------------------------------------

SERIAL_LIMB_KEYS = ("joints", "actuated", "axes", "copies", "name")


def _serial_spec(data: dict, tables: list, name: str, source: str):
    """A serial robot spec: one ``[[limbs]]`` table with ``actuated = "all"``, ``joints``
    (R and P), ``axes`` (one list of ``{point, direction}``, as in the general form) and
    ``[platform]`` = the tool frame at home.  Conditions are detected from the axes
    (:func:`symcal.serial.urdf.detect_conditions`); returns a :class:`symcal.serial.urdf.SerialRobot`."""
    from symcal.serial.robot import UrdfError, serial_robot_from_axes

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
    axes = _general_axes(source, "limbs[1].axes", table["axes"], stand_in, 1)[0]
    tool = _platform_home(source, data)
    try:
        return serial_robot_from_axes(_check_name(source, "limbs[1].name", table["name"]) if "name" in table else name,
                                      joints, axes, tool, source=source)
    except UrdfError as e:
        raise _error(source, "limbs[1].axes", str(e).split(": ", 1)[-1], type(e)) from None


# ---------------------------------------------------------------------------------------
# resolve a command-line target
# ---------------------------------------------------------------------------------------

def resolve(target, tip: str | None = None, base: str | None = None):
    """A built-in mechanism (case-insensitive, aliases such as ``tricept``), a
    catalog limb (``RPS`` -> the :class:`Limb`), a path to a TOML spec, or a path
    ending in ``.urdf`` with its ``tip`` (and optional ``base``) link: the
    :class:`symcal.serial.urdf.SerialRobot` of :func:`symcal.serial.urdf.load_urdf`.

    Built-in names win over files of the same name (write ``./RPS`` for the file).

    Raises
    ------
    SpecError
        If nothing matches, or the spec file is invalid.
    """
    if str(target).lower().endswith(".urdf") or tip is not None or base is not None:
        if not str(target).lower().endswith(".urdf"):
            raise SpecError(f"--tip and --base are for URDF files (*.urdf), not {_quote(str(target), 80)}")
        from symcal.serial.urdf import load_urdf

        if tip is None:
            raise SpecError(f"{_clean_source(target)}: a URDF needs the tip link of the chain (--tip LINK)")
        return load_urdf(target, tip, base)
    if isinstance(target, os.PathLike):
        return load_spec(target)
    if not isinstance(target, str):
        raise SpecError(f"expected a mechanism name, limb name or spec path, got {type(target).__name__}")
    key = target.strip().upper()
    key = ALIASES.get(key, key)
    if key in MECHANISMS:
        return catalog_mechanism(key)
    if key in CATALOG:
        return catalog_limb(key)
    try:
        exists = bool(target) and os.path.exists(target)
    except (OSError, ValueError):
        exists = False
    if exists:
        return load_spec(target)
    if re.fullmatch(r"[A-Z]+", target) and not target.startswith("L"):
        # an ad-hoc joint string such as "RRPR": a generic passive limb (no conditions)
        try:
            return Limb.define(target, name=target)
        except SpecError as e:
            raise SpecError(
                _escape(
                    f"{_quote(target, 80)}: not a built-in mechanism or limb, no such spec file, and not a joint "
                    f"string: {e} (an ad-hoc limb is a string of R, P, U, S of at most {MAX_JOINTS} one-DOF joints; "
                    f"U counts 2, S counts 3)"
                )
            ) from None
    names = catalog_names()
    close = difflib.get_close_matches(target.strip().upper(), [n.upper() for n in names], n=3, cutoff=0.6)
    close = [next(n for n in names if n.upper() == c) for c in close]
    raise SpecError(
        _escape(
            f"{_quote(target, 80)}: not a built-in mechanism or limb"
            + (f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else "")
            + f" (built-in: {', '.join(names)}), and the spec file does not exist"
        )
    )
