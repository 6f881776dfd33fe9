"""Mechanism specs in TOML: read and validate them, and build the :class:`Mechanism` of their limbs.

This module parses; :func:`symcal.targets.load_spec` and :func:`~symcal.targets.parse_spec` (public as
``symcal.load_spec`` and ``symcal.parse_spec``) then check the limbs' varieties, fit the given
geometry (:mod:`symcal.numeric.spec_geometry`) or build a serial robot (:mod:`symcal.serial.spec`).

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
``home_reading`` (one per copy); see :func:`symcal.numeric.spec_geometry.attach_geometry`.

Every problem raises :class:`~symcal.errors.SpecError` (or its subclass
:class:`~symcal.errors.ContradictionError`) with a one-line message
``<source>: <location>: <problem>``, where the location is a key path such as
``limbs[2].actuated`` (limb tables are counted from 1).

>>> spec = read_spec_text('name = "3-RPS"\\n[[limbs]]\\ncatalog = "RPS"\\ncopies = 3\\n')
>>> m = spec.mechanism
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
from symcal.model.catalog import CATALOG, catalog_nominal_by
from symcal.model.limbs import (MAX_JOINTS, Condition, Limb, exact_number, expand_joints,
                                implied_conditions, spherical_joint_of)
from symcal.model.mechanisms import Mechanism, catalog_mechanism  # noqa: F401  (catalog_mechanism: the module docstring's example)

__all__ = ["ParsedSpec", "read_spec", "read_spec_text", "with_target", "TOP_KEYS", "LIMB_KEYS", "MAX_NAME", "MAX_COPIES"]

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

@dataclasses.dataclass(frozen=True)
class ParsedSpec:
    """A spec as read: its TOML ``data``, the ``source`` that names it in messages, the ``name``, the
    ``[[limbs]]`` ``tables``, and the :class:`Mechanism` of its limbs without geometry, or None for a
    serial robot (one table with ``actuated = "all"``).  :func:`symcal.targets.build_machine` adds the
    variety checks, the given geometry and the target point, or builds the serial robot."""

    data: dict
    source: str
    name: str
    tables: list
    mechanism: Mechanism | None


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


def read_spec(path) -> ParsedSpec:
    """Read and parse a TOML spec file (:func:`symcal.targets.load_spec` builds its machine).

    Raises
    ------
    SpecError
        File missing, a directory, unreadable, too large, not UTF-8, or any
        problem :func:`read_spec_text` reports.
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


def read_spec_text(text: str, source: str = "<string>") -> ParsedSpec:
    """Parse TOML spec text (``source`` names it in messages; :func:`symcal.targets.parse_spec` builds its machine)."""
    source = _clean_source(source)
    if not isinstance(text, str):
        raise _error(source, "", f"expected TOML text (str), got {type(text).__name__}")
    return _parse(text, source)


def _parse(text: str, source: str) -> ParsedSpec:
    try:
        data = tomllib.loads(text, parse_float=Decimal)  # every float exactly as written (limbs.exact_number)
    except tomllib.TOMLDecodeError as e:
        raise _error(source, "", f"TOML syntax error: {e}") from None
    except RecursionError:
        raise _error(source, "", "TOML syntax error: arrays or tables nested too deeply") from None
    except ValueError as e:  # e.g. an integer literal beyond Python's digit limit
        raise _error(source, "", f"TOML syntax error: {e}") from None
    return _build(data, source)


def _build(data: dict, source: str) -> ParsedSpec:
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
        return ParsedSpec(data, source, name, tables, None)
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
    return ParsedSpec(data, source, name, tables, mech)


# --- calibration: the nominal probe/target point (optional top-level key) -------------------------
def with_target(mech: Mechanism, data: dict, source: str) -> Mechanism:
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
    """One ``[[limbs]]`` table: the limb and its number of copies (checked key by key, in the
    order the steps below take them, so the first problem reported is the same)."""
    if not isinstance(table, dict):
        raise _error(source, where, f"expected a table ([[limbs]]), got {_describe(table)}")
    for key in table:
        if key not in LIMB_KEYS:
            raise _unknown_key(source, where, key, LIMB_KEYS)
    entry, entry_key = _limb_catalog_entry(table, source, where)
    joints = _limb_joints(table, source, where, entry, entry_key)
    try:
        kinds = expand_joints(joints)
    except SpecError as e:
        raise _error(source, f"{where}.joints", str(e), type(e)) from e
    if entry is None and joints in CATALOG:
        entry, entry_key = CATALOG[joints], joints
    actuated = _limb_actuated(table, source, where, joints, kinds, entry)
    conditions = _limb_conditions(table, source, where, joints, len(kinds), entry)
    # the catalog's conditions (written, or omitted) -> the catalog's coincidences too
    conditions_given = "conditions" in table
    matches_catalog = entry is not None and (
        not conditions_given or _same_conditions(joints, conditions, entry.conditions)
    )
    user_nominal = _limb_user_nominal(table, source, where, joints)
    nominal, nominal_by, notes = _limb_nominal(table, entry, entry_key, matches_catalog, user_nominal)
    copies = 1
    if "copies" in table:
        copies = _check_int(source, f"{where}.copies", table["copies"], "a positive integer")
        if not 1 <= copies <= MAX_COPIES:
            raise _error(source, f"{where}.copies", f"expected 1..{MAX_COPIES}, got {copies}")
    if "name" in table:
        name = _check_name(source, f"{where}.name", table["name"])
    else:
        name = entry_key if "catalog" in table else joints
    held = _limb_held(table, source, where)
    try:
        limb = Limb.define(joints, actuated, conditions, nominal, name=name, nominal_by=nominal_by,
                           origin=f"{source}: {where}", notes=notes, held=held)
    except SpecError as e:
        raise _error(source, where, str(e), type(e)) from e
    return limb, copies


def _limb_catalog_entry(table: dict, source: str, where: str):
    """``(entry, key)`` of the ``catalog`` reference, ``(None, None)`` without one."""
    if "catalog" not in table:
        return None, None
    ref = table["catalog"]
    if not isinstance(ref, str):
        raise _error(source, f"{where}.catalog", f"expected a catalog limb name, got {_describe(ref)}")
    if ref.upper() not in CATALOG:
        raise _error(source, f"{where}.catalog", f"unknown catalog limb {_quote(ref)}; catalog limbs: {', '.join(CATALOG)}")
    entry_key = ref.upper()
    return CATALOG[entry_key], entry_key


def _limb_joints(table: dict, source: str, where: str, entry, entry_key) -> str:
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
        return joints
    if entry is not None:
        return entry.joints
    raise _error(source, where, 'missing required key "joints" (e.g. joints = "UPS"), or give catalog = "UPS"')


def _limb_actuated(table: dict, source: str, where: str, joints: str, kinds: tuple, entry) -> int | None:
    if "actuated" not in table:
        return entry.actuated if "catalog" in table else None
    n = len(kinds)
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
    return actuated


def _limb_conditions(table: dict, source: str, where: str, joints: str, n: int, entry) -> list:
    """The written conditions, else the catalog entry's."""
    if "conditions" not in table:
        return list(entry.conditions) if entry is not None else []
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
    return conditions


def _limb_user_nominal(table: dict, source: str, where: str, joints: str) -> dict:
    """The ``nominal`` table, each key checked on its own first, for a precise location."""
    user_nominal: dict = {}
    if "nominal" not in table:
        return user_nominal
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
    return user_nominal


def _limb_nominal(table: dict, entry, entry_key, matches_catalog: bool, user_nominal: dict):
    """``(nominal, nominal_by, notes)``: the catalog's coincidences when the conditions are
    the catalog's, with the user's values merged on top, and the notes that say so."""
    conditions_given = "conditions" in table
    base_nominal: dict = {}
    notes: list[str] = []
    if matches_catalog and (not conditions_given or "nominal" not in table):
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
    return nominal, nominal_by, notes


def _limb_held(table: dict, source: str, where: str) -> list:
    held = []
    if "held" not in table:
        return held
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
    return held


def _same_conditions(joints: str, given, catalog) -> bool:
    """Do two condition lists say the same, counting what the joint types imply?"""
    implied = set(implied_conditions(joints))
    return set(given) | implied == {Condition.parse(c) for c in catalog} | implied


def _show_nominal(items) -> str:
    return "{" + ", ".join(f"{k}={v}" for k, v in items) + "}"
