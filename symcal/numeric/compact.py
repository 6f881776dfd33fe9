"""The compact forms of a given geometry: the joint axes at home of a symmetric-design limb
family (``UPS``, ``PUS``, ``RPS``, ``PRS``, ``RUS``) derived from its joint centres
(:func:`axes_from_joints`), in the general form of
:func:`~symcal.numeric.given.instance_from_axes`.
"""

from __future__ import annotations

import math

import numpy as np

from symcal.errors import SpecError
from symcal.numeric.given import (
    GEOMETRY_ATOL,
    GEOMETRY_RTOL,
    MIN_DIRECTION,
    GivenGeometryError,
    _deg,
    _perp,
    _unit,
    check_platform_frame,
)


#: Joint strings with a compact form (:func:`axes_from_joints`).
COMPACT_FAMILIES = ("UPS", "PUS", "RPS", "PRS", "RUS")

#: The platform-fixed direction (platform coordinates) from which the compact form
#: derives each S joint's second axis: its component ⊥ the S's first axis (generic,
#: so that no S axis meets another joint's axis at home by accident).
S_REFERENCE = (0.48, 0.36, 0.80)


def _compact_inputs(joints: str, base_joints, platform_joints, platform, base_axes, rod_length, crank_joints) -> tuple:
    """The checked arrays of :func:`axes_from_joints`: ``(P, B, S, A, C, rods)``."""
    P = check_platform_frame(platform)
    B = np.asarray(base_joints, dtype=float)
    S = np.asarray(platform_joints, dtype=float)
    if B.ndim != 2 or B.shape[1] != 3 or S.shape != B.shape:
        raise SpecError(f"base_joints and platform_joints must both be lists of 3-vectors of one length, got {B.shape}, {S.shape}")
    copies = len(B)
    A = None if base_axes is None else np.asarray(base_axes, dtype=float)
    if A is not None and A.shape != B.shape:
        raise SpecError(f"base_axes must have one 3-vector per copy ({copies}), got shape {A.shape}")
    C = None
    if joints == "RUS":
        if crank_joints is None:
            raise SpecError("the compact form of RUS needs crank_joints (the U centres at home)")
        C = np.asarray(crank_joints, dtype=float)
        if C.shape != B.shape:
            raise SpecError(f"crank_joints must have one 3-vector per copy ({copies}), got shape {C.shape}")
    elif crank_joints is not None:
        raise SpecError(f"crank_joints is for RUS limbs, not {joints}")
    rods = None
    if rod_length is not None:
        if joints not in ("PUS", "PRS", "RUS"):
            raise SpecError(f"rod_length is for PUS, PRS and RUS limbs, not {joints}")
        rods = np.broadcast_to(np.asarray(rod_length, dtype=float), (copies,))
    return P, B, S, A, C, rods


def _copy_axes(joints: str, c: int, b, s, e, L: float, A, C, rods, tol: float, ez, ref) -> list:
    """The ``(point, direction)`` of every one-DOF joint of copy ``c`` of a compact form
    (:func:`axes_from_joints`): base joint ``b``, platform joint ``s`` at home, leg or rod
    ``e`` of length ``L``."""
    def axis_or(default, what):
        v = default if A is None else A[c]
        nv = float(np.linalg.norm(v))
        if not math.isfinite(nv) or nv < MIN_DIRECTION:
            raise GivenGeometryError(c, 1, f"{what}: zero direction; give base_axes", "base_axes")
        return v / nv

    def across(u, v, what):
        w = np.cross(u, v)
        nw = float(np.linalg.norm(w))
        if nw <= GEOMETRY_ATOL:
            raise GivenGeometryError(c, None, f"{what} (angle {_deg(math.acos(min(1.0, abs(float(u @ v)))))}); "
                                     "no axis can be derived; give base_axes or the general axes form", "base_axes")
        return w / nw

    def spherical(first):
        second = ref - (ref @ first) * first
        if np.linalg.norm(second) <= GEOMETRY_ATOL:
            second = _perp(first)
        second = _unit(second)
        return [(s, first), (s, second), (s, np.cross(first, second))]

    if joints == "UPS":
        tang = np.cross(ez, b)
        a1 = axis_or(tang if np.linalg.norm(tang) > tol else np.array([0.0, 0.0, 0.0]), "U first axis")
        a2 = across(a1, e, "the U first axis lies along the leg")
        axes = [(b, a1), (b, a2), (b, e)] + spherical(e)
    elif joints == "RPS":
        a1 = axis_or(np.cross(ez, e), "R axis")
        axes = [(b, a1), (b, e)] + spherical(e)
    elif joints == "RUS":
        tang = np.cross(ez, b)
        motor = axis_or(tang if np.linalg.norm(tang) > tol else np.array([0.0, 0.0, 0.0]), "motor axis")
        if rods is not None and abs(L - rods[c]) > tol:
            raise GivenGeometryError(
                c, None, f"the platform does not close at home: the platform joint is {L:.6g} m from the crank's "
                f"U centre, but rod_length = {rods[c]:.6g} m (deviation {abs(L - rods[c]):.3e} m)", "rod_length"
            )
        u2 = across(motor, e, "the rod lies along the motor axis")
        axes = [(b, motor), (C[c], motor), (C[c], u2)] + spherical(u2)
    else:
        rail = axis_or(ez, "rail")
        if rods is not None and abs(L - rods[c]) > tol:
            raise GivenGeometryError(
                c, None, f"the platform does not close at home: the platform joint is {L:.6g} m from the carriage "
                f"joint, but rod_length = {rods[c]:.6g} m (deviation {abs(L - rods[c]):.3e} m)", "rod_length"
            )
        u1 = across(rail, e, "the rod lies along the rail")
        if joints == "PRS":
            axes = [(b, rail), (b, u1)] + spherical(u1)
        else:
            u2 = _unit(np.cross(u1, e))
            axes = [(b, rail), (b, u1), (b, u2)] + spherical(u2)
    return axes


def axes_from_joints(joints: str, base_joints, platform_joints, platform, base_axes=None, rod_length=None,
                     crank_joints=None) -> list:
    """The joint axes at home of a symmetric-design limb family, from joint centres.

    The compact form of a spec (``base_joints``, ``platform_joints``) is expanded
    here to the general form of :func:`instance_from_axes`.  Copy ``c`` has its base
    joint centre ``B_c`` (base coordinates) and its platform joint centre ``S_c``
    (platform coordinates; ``P · S_c`` at home).  With ``e`` the unit vector from
    ``B_c`` to ``P · S_c`` (the leg or rod) and ``a`` the base axis
    (``base_axes[c]``), unstated directions are derived as follows:

    * ``UPS``: U first axis ``a`` (default: horizontal and tangential,
      ``ẑ × B_c``), second ``a × e``; leg ``e`` through ``B_c``; S first axis ``e``.
    * ``PUS``: rail ``a`` (default ``ẑ``) through the carriage's U centre ``B_c``;
      U first axis ``a × e`` (⊥ rail and rod), second axis ⊥ it and the rod; the S
      first axis parallel to the U's second axis through ``S_c``.
    * ``RPS``: R axis ``a`` through ``B_c`` (default: horizontal and ⊥ the leg,
      ``ẑ × e``); leg ``e``; S first axis ``e``.
    * ``PRS``: rail ``a`` (default ``ẑ``) through the carriage ``B_c``; R axis
      ``a × e`` (⊥ rail and rod) through ``B_c``; S first axis parallel to it
      through ``S_c``.
    * ``RUS``: motor axis ``a`` through ``B_c`` (default: horizontal and
      tangential, ``ẑ × B_c``); the U centre at the crank's end at home is
      ``crank_joints[c]`` (base coordinates) and ``e`` runs from it to ``P · S_c``;
      U first axis ``a`` (parallel to the motor axis), second ``a × e``; the S
      first axis parallel to the U's second axis through ``S_c``.

    Every S joint (centre ``S_c``) then gets its second axis along the component ⊥
    its first of the platform direction :data:`S_REFERENCE` and its third along
    first × second (the S's best-conditioned posture).  Axis senses follow these
    formulas (the given ``base_axes`` sense is kept).

    Parameters
    ----------
    joints : str
        One of :data:`COMPACT_FAMILIES`.
    base_joints : array_like, shape (copies, 3)
    platform_joints : array_like, shape (copies, 3)
    platform : array_like, shape (4, 4)
        The platform frame at home.
    base_axes : array_like, shape (copies, 3), optional
    rod_length : float or sequence of float, optional
        ``PUS``/``PRS``/``RUS``: the rod length(s); the home pose must place every
        platform joint at this distance from its carriage (crank) joint (closure at home).
    crank_joints : array_like, shape (copies, 3)
        ``RUS`` only (required): the U centres at home, base coordinates.

    Returns
    -------
    list
        Per copy: the list of ``(point, direction)`` of :func:`instance_from_axes`.

    Raises
    ------
    GivenGeometryError
        ``limb`` is the copy (0-based): a leg of zero length, a base axis along
        the leg or rod, a rod that does not reach its platform joint.
    """
    if joints not in COMPACT_FAMILIES:
        raise SpecError(f"no compact form for {joints!r}; compact forms: {', '.join(COMPACT_FAMILIES)} (give axes instead)")
    P, B, S, A, C, rods = _compact_inputs(joints, base_joints, platform_joints, platform, base_axes, rod_length,
                                          crank_joints)
    copies = len(B)
    size = max(float(np.max(np.linalg.norm(B, axis=1))), float(np.linalg.norm(P[:3, 3])), 1e-300)
    tol = GEOMETRY_RTOL * size
    ez = np.array([0.0, 0.0, 1.0])
    ref = P[:3, :3] @ _unit(np.array(S_REFERENCE))
    out = []
    for c in range(copies):
        b, s = B[c], P[:3, :3] @ S[c] + P[:3, 3]
        leg = s - (b if C is None else C[c])
        L = float(np.linalg.norm(leg))
        if L <= tol:
            raise GivenGeometryError(c, None, f"the platform joint coincides with the base joint at home (distance {L:.3e} m)",
                                     "platform_joints")
        e = leg / L
        axes = _copy_axes(joints, c, b, s, e, L, A, C, rods, tol, ez, ref)
        out.append([(tuple(float(v) for v in p), tuple(float(v) for v in u)) for p, u in axes])
    return out


__all__ = ["COMPACT_FAMILIES", "S_REFERENCE", "axes_from_joints"]
