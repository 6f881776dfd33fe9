"""The TARGET of a command: a built-in mechanism, a catalog limb, a TOML spec (of a mechanism or of a
serial robot) or a URDF robot, resolved into the machine it names, and its kind.

:func:`resolve` (``symcal.resolve``) turns the text into a :class:`~symcal.model.mechanisms.Mechanism`,
a :class:`~symcal.model.limbs.Limb` or a :class:`~symcal.serial.urdf.SerialRobot`;
:func:`load_target` adds the URDF tolerances of the command line; :func:`kind` names what was
resolved (``"mechanism"``, ``"limb"`` or ``"serial"``), the key by which the commands choose their
per-kind work (dispatch tables, not ``isinstance`` chains).  Above :mod:`symcal.model` (parsing)
and :mod:`symcal.serial` (URDF), below the calibration and the command line.
"""

from __future__ import annotations

import difflib
import os
import re

from symcal.errors import SpecError, SymcalError
from symcal.model.catalog import CATALOG, catalog_limb
from symcal.model.limbs import MAX_JOINTS, Limb
from symcal.model.mechanisms import ALIASES, MECHANISMS, catalog_mechanism, catalog_names
from symcal.derive.variety import limb_variety
from symcal.model.mechanisms import Mechanism
from symcal.model.specs import ParsedSpec, _clean_source, _error, _escape, _quote, read_spec, read_spec_text, with_target
from symcal.numeric.spec_geometry import attach_geometry
from symcal.serial.spec import serial_spec
from symcal.serial.urdf import ANGLE_TOL, LENGTH_TOL, SerialRobot, load_urdf

__all__ = ["KINDS", "build_machine", "kind", "load_spec", "load_target", "parse_spec", "resolve"]

#: What a target can be: the keys of the commands' per-kind dispatch tables.
KINDS = ("mechanism", "limb", "serial")


def load_spec(path) -> Mechanism | SerialRobot:
    """Read a TOML spec file and build its :class:`Mechanism` (or, for ``actuated = "all"``, its
    :class:`~symcal.serial.urdf.SerialRobot`).

    Raises
    ------
    SpecError
        File missing, a directory, unreadable, too large, not UTF-8, or any
        problem :func:`parse_spec` reports.
    """
    return build_machine(read_spec(path))


def parse_spec(text: str, source: str = "<string>") -> Mechanism | SerialRobot:
    """Parse TOML spec text and build its :class:`Mechanism` (``source`` names it in messages)."""
    return build_machine(read_spec_text(text, source))


def build_machine(spec: ParsedSpec) -> Mechanism | SerialRobot:
    """The machine of a parsed spec: the serial robot, or the mechanism with its limbs' varieties
    checked, its given geometry fitted (:func:`~symcal.numeric.spec_geometry.attach_geometry`) and
    its target point."""
    if spec.mechanism is None:
        return serial_spec(spec.data, spec.tables, spec.name, spec.source)
    mech, data, source, tables = spec.mechanism, spec.data, spec.source, spec.tables
    motion = mech.motion
    if motion == "translational" or any(l.held for l in mech.limbs):
        for l in mech.limbs:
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
    return with_target(attach_geometry(mech, data, source), data, source)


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


def load_target(text, tip: str | None = None, base: str | None = None, angle_tol: float | None = None,
                length_tol: float | None = None):
    """:func:`resolve` with the URDF tolerances of the command line (``--angle-tol``, ``--length-tol``;
    default :data:`~symcal.serial.urdf.ANGLE_TOL`, :data:`~symcal.serial.urdf.LENGTH_TOL`), which are
    for URDF files only."""
    tol_given = angle_tol is not None or length_tol is not None
    is_urdf = str(text).lower().endswith(".urdf")
    if tol_given and not is_urdf:
        raise SymcalError("--angle-tol and --length-tol are for URDF files (*.urdf)")
    if tol_given and tip is not None:
        return load_urdf(text, tip, base, ANGLE_TOL if angle_tol is None else angle_tol,
                         LENGTH_TOL if length_tol is None else length_tol)
    return resolve(text, tip=tip, base=base)


def kind(target) -> str:
    """``"serial"`` for a :class:`~symcal.serial.urdf.SerialRobot`, ``"limb"`` for a
    :class:`~symcal.model.limbs.Limb`, ``"mechanism"`` for a mechanism (one of :data:`KINDS`)."""
    if isinstance(target, SerialRobot):
        return "serial"
    if isinstance(target, Limb):
        return "limb"
    return "mechanism"
