"""Exact conditions from a serial robot's numbers.

The exact analysis (:mod:`symcal.derive.error_model`) needs the coincidences the numbers
only approximate.  :func:`detect_conditions` finds them within the stated
tolerances :data:`ANGLE_TOL` (radians) and :data:`LENGTH_TOL` × size (metres; size
is the largest distance of a joint-axis point or the tool origin from the base
origin) — the tolerances of the given-geometry fit
(:data:`symcal.numeric.given.GEOMETRY_ATOL`, :data:`~symcal.numeric.given.GEOMETRY_RTOL`), so
that the fit accepts exactly what was detected:

* adjacent axes ``j``, ``j+1`` perpendicular (``wj perp wj+1``), parallel in the same
  sense (``wj = wj+1``) or antiparallel (``alpha_j = 180`` degrees);
* adjacent axes that meet, or are coaxial (``a_j = 0``);
* axes ``j-1`` and ``j+1`` across a prismatic joint ``j``: perpendicular or parallel
  (the directions are then related by constants only);
* after the fit, the chain's constant MDH values at a special number: an angle at a
  multiple of 90 degrees (``theta_j`` of a prismatic joint), a length 0 (``d_j`` of a
  revolute joint), so that the certificate is proved where the robot is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from symcal.numeric.given import GEOMETRY_ATOL, GEOMETRY_RTOL

__all__ = ["ANGLE_TOL", "LENGTH_TOL", "Detected", "detect_conditions"]

#: Angle tolerance (radians) of the detected conditions (= the given-geometry fit's).
ANGLE_TOL = GEOMETRY_ATOL
#: Length tolerance of the detected coincidences, as a fraction of the robot's size.
LENGTH_TOL = GEOMETRY_RTOL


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
