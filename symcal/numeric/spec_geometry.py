"""The given geometry of a spec: ``[platform]`` and the geometry keys of ``[[limbs]]`` (the general
``axes`` form and the compact forms), read from the parsed TOML and fitted to the MDH+β nominal by
:mod:`symcal.numeric.given`.  Messages name the spec key, as the parser's do
(:mod:`symcal.model.specs` reads the rest of the file).
"""

from __future__ import annotations

import math

from symcal.errors import SingularError, SpecError
from symcal.model.limbs import Limb
from symcal.model.mechanisms import Mechanism
from symcal.model.specs import _check_number, _describe, _error, _quote, _unknown_key
from symcal.numeric.compact import COMPACT_FAMILIES, axes_from_joints
from symcal.numeric.given import GivenGeometry, GivenGeometryError, check_platform_frame, instance_from_axes

__all__ = ["attach_geometry", "PLATFORM_KEYS", "GENERAL_KEYS", "COMPACT_KEYS", "AXIS_KEYS", "MAX_COORDINATE"]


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


def platform_home(source: str, data: dict):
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


def general_axes(source: str, where: str, raw, limb: Limb, copies: int) -> list:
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
    (:func:`symcal.numeric.compact.axes_from_joints`); optional ``home_reading`` (one per
    copy).  The geometry is fitted and checked here
    (:func:`symcal.numeric.given.instance_from_axes`); a violation is one line naming the
    file, the key, the copy and the condition with its measured deviation.
    """
    from dataclasses import replace

    tables = data["limbs"]
    P = _given_platform(mech, data, source)
    if P is None:
        return mech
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
            axes += general_axes(source, f"{where}.axes", table["axes"], limb, copies)
            forms.append("axes")
        else:
            axes += _compact_axes(source, where, table, limb, copies, P)
            forms.append(limb.joints)
        readings += _home_readings(source, where, table, limb, copies)
        origin += [(t, c, general) for c in range(1, copies + 1)]
        k += copies
    _fit(mech, axes, P, readings, origin, source)
    geometry = GivenGeometry(
        platform=tuple(tuple(float(v) for v in row) for row in P),
        axes=tuple(tuple((tuple(p), tuple(u)) for p, u in ls) for ls in axes),
        home_reading=tuple(readings),
        form="+".join(dict.fromkeys(forms)),
    )
    return replace(mech, geometry=geometry)


def _given_platform(mech: Mechanism, data: dict, source: str):
    """The platform's home pose of a spec that gives the geometry, None for a spec that gives none;
    a geometry given for some limbs only, or without ``[platform]``, is refused."""
    tables = data["limbs"]
    geo_keys = GENERAL_KEYS + COMPACT_KEYS + ("home_reading",)
    has = [any(k in t for k in geo_keys) for t in tables]
    if not any(has) and "platform" not in data:
        return None
    if "platform" not in data:
        t = has.index(True) + 1
        raise _error(source, f"limbs[{t}]", "geometry keys need the platform's home pose: add [platform] home = [[4x4]]")
    P = platform_home(source, data)
    if not any(has):
        raise _error(source, "platform", "the platform's home pose is given but no limb's geometry: give axes "
                     "(or base_joints and platform_joints) in every [[limbs]] table, or remove [platform]")
    if not all(has):
        t = has.index(False) + 1
        raise _error(source, f"limbs[{t}]", "the machine's geometry is given for the other limbs: give axes "
                     "(or base_joints and platform_joints) for this limb too")
    return P


def _compact_axes(source: str, where: str, table: dict, limb: Limb, copies: int, P) -> list:
    """The joint axes of a limb table in the compact form (joint centres), per copy."""
    for key in ("base_joints", "platform_joints"):
        if key not in table:
            raise _error(source, where, f'missing "{key}" (the compact form needs base_joints and platform_joints), or give axes')
    if limb.joints not in COMPACT_FAMILIES:
        raise _error(source, where, f"no compact form for {_quote(limb.joints)} (compact forms: "
                     f"{', '.join(COMPACT_FAMILIES)}); give axes")
    B = _vectors(source, f"{where}.base_joints", table["base_joints"], copies, "base joint centres")
    S = _vectors(source, f"{where}.platform_joints", table["platform_joints"], copies, "platform joint centres")
    A = _vectors(source, f"{where}.base_axes", table["base_axes"], copies, "directions") if "base_axes" in table else None
    rods = _rod_lengths(source, where, table, limb, copies)
    Cj = None
    if limb.joints == "RUS":
        if "crank_joints" not in table:
            raise _error(source, where, 'missing "crank_joints" (the U centres at home; the compact form of RUS needs them)')
        Cj = _vectors(source, f"{where}.crank_joints", table["crank_joints"], copies, "U centres")
    elif "crank_joints" in table:
        raise _error(source, f"{where}.crank_joints", f"crank_joints is for RUS limbs, not {_quote(limb.joints)}")
    try:
        return axes_from_joints(limb.joints, B, S, P, A, rods, Cj)
    except GivenGeometryError as e:
        key = e.key or "platform_joints"
        key = f"{where}.{key}" + (f"[{e.limb + 1}]" if key != "rod_length" or isinstance(rods, list) else "")
        raise _error(source, f"{key} (copy {e.limb + 1})", e.problem) from None


def _rod_lengths(source: str, where: str, table: dict, limb: Limb, copies: int):
    """``rod_length`` of a compact PUS, PRS or RUS table: one number, one per copy, or None."""
    if "rod_length" not in table:
        return None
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
    return rods


def _home_readings(source: str, where: str, table: dict, limb: Limb, copies: int) -> list:
    """``home_reading`` of a limb table, one per copy (0 for an actuated limb without it, None for a passive one)."""
    if "home_reading" not in table:
        return [0.0 if limb.actuated else None] * copies
    raw = table["home_reading"]
    w = f"{where}.home_reading"
    if limb.actuated is None:
        raise _error(source, w, "a passive limb has no actuated reading")
    if not isinstance(raw, list) or len(raw) != copies:
        raise _error(source, w, f"expected {copies} numbers (one per copy), got {_describe(raw)}")
    return [float(_check_number(source, f"{w}[{c}]", v)) for c, v in enumerate(raw, 1)]


def _fit(mech: Mechanism, axes: list, P, readings: list, origin: list, source: str) -> None:
    """Fit and check the given axes (:func:`~symcal.numeric.given.instance_from_axes`); a violation names the spec key."""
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
