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
import tomllib
import unicodedata
from pathlib import Path

from .errors import SpecError
from .limbs import CATALOG, MAX_JOINTS, Condition, Limb, catalog_limb, expand_joints
from .mechanisms import ALIASES, MECHANISMS, Mechanism, catalog_mechanism, catalog_names

__all__ = ["load_spec", "parse_spec", "resolve", "TOP_KEYS", "LIMB_KEYS", "MAX_NAME", "MAX_COPIES"]

TOP_KEYS = ("name", "limbs", "target")
LIMB_KEYS = ("joints", "catalog", "actuated", "conditions", "copies", "nominal", "name")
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
    """Make text safe for a one-line message: escape every non-printable character."""
    out = []
    for ch in text:
        if ch.isprintable():
            out.append(ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        else:
            code = ord(ch)
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
    return "".join(out)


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


def _check_number(source: str, where: str, value) -> int | float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _error(source, where, f"expected a number, got {_describe(value)}")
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
        if p.is_dir():
            raise _error(source, "", "is a directory, expected a .toml spec file")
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


def parse_spec(text: str, source: str = "<string>") -> Mechanism:
    """Parse TOML spec text and build its :class:`Mechanism` (``source`` names it in messages)."""
    source = _clean_source(source)
    if not isinstance(text, str):
        raise _error(source, "", f"expected TOML text (str), got {type(text).__name__}")
    return _parse(text, source)


def _parse(text: str, source: str) -> Mechanism:
    try:
        data = tomllib.loads(text)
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
    try:
        mech = Mechanism.define(name, limbs)
    except SpecError as e:
        raise _error(source, "limbs", str(e), type(e)) from e
    return _with_target(mech, data, source)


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
    else:
        actuated = entry.actuated if "catalog" in table else None

    # conditions; catalog defaults
    base_nominal: dict = {}
    if "conditions" in table:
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
        base_nominal = dict(entry.nominal)
    else:
        conditions = []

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
    nominal = {**base_nominal, **user_nominal}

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

    try:
        limb = Limb.define(joints, actuated, conditions, nominal, name=name)
    except SpecError as e:
        raise _error(source, where, str(e), type(e)) from e
    return limb, copies


# ---------------------------------------------------------------------------------------
# resolve a command-line target
# ---------------------------------------------------------------------------------------

def resolve(target) -> Mechanism | Limb:
    """A built-in mechanism (case-insensitive, aliases such as ``tricept``), a
    catalog limb (``RPS`` -> the :class:`Limb`), or a path to a TOML spec.

    Built-in names win over files of the same name (write ``./RPS`` for the file).

    Raises
    ------
    SpecError
        If nothing matches, or the spec file is invalid.
    """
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
    if re.fullmatch(r"[A-Z]{1,10}", target) and not target.startswith("L"):
        # an ad-hoc joint string such as "RRPR": a generic passive limb (no conditions)
        return Limb.define(target, name=target)
    raise SpecError(
        _escape(
            f"{_quote(target, 80)}: not a built-in mechanism or limb (built-in: {', '.join(catalog_names())}), "
            f"and the spec file does not exist"
        )
    )
