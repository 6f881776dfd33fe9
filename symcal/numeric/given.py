"""Given geometry: the nominal numbers of a real machine from its joint axes at home.

A real machine's geometry — its joint axes at home (:class:`GivenGeometry`, from a
spec) — is fitted to the MDH+β values of Eq. (1) limb by limb and checked against
every condition the limb states (:func:`instance_from_axes`; one limb of a serial
robot: :func:`serial_instance_from_axes`); a violation is a :class:`GivenGeometryError`
naming the limb, the joint and the measured deviation.  :func:`symcal.numeric.compact.axes_from_joints`
expands the compact forms of a spec (joint centres of a symmetric design) to the
axes; :func:`axes_from_json` reads them back from an instance's JSON;
:func:`check_platform_frame` checks a platform frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from symcal.errors import SingularError, SpecError
from symcal.model.limbs import Limb, show_value
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter
from symcal.numeric.instance import FLOAT, Instance, LimbInstance, check_seed, inverse_transform, limb_frames
from symcal.numeric.kinematics import SINGULAR_COND, actuation_sensitivity, closure_condition


#: A given geometry is refused by :func:`instance_from_axes` when its home is this close to a
#: singularity: :func:`~symcal.numeric.kinematics.actuation_sensitivity` (platform motion per unit
#: actuation) above this.  The examples/ specs have 0.2–19 (the Exechon 19, the 3-RPS 4.5); the
#: 6-UPS example's platform turned 85° about z has 51, 88° 150, 90° 530.
MAX_HOME_SENSITIVITY = 100.0
#: Given geometry must satisfy the limb's exact conditions and coincidences to within
#: ``GEOMETRY_RTOL × size`` for lengths, where ``size`` is the largest distance from
#: the base origin of any given point (joint-axis points, the platform origin), and
#: to within :data:`GEOMETRY_ATOL` radians for angles.
GEOMETRY_RTOL = 1e-7
#: Angle tolerance (radians) of the given-geometry checks (see :data:`GEOMETRY_RTOL`).
GEOMETRY_ATOL = 1e-7
#: A joint-axis direction shorter than this is a zero direction.
MIN_DIRECTION = 1e-12
#: Free choices of :func:`instance_from_axes` (the axes at home do not fix them): the
#: home value of ``θ_1`` of a revolute first joint (the constant ``θ_1`` of a prismatic
#: one, unless fixed) and of ``θ_j`` where axes ``j`` and ``j+1`` are coaxial (radians);
FIT_ANGLE = 0.7
#: ``d_1`` of a revolute first joint unless fixed, as a fraction of the machine size;
FIT_OFFSET = 0.11
#: and the four MDH values of ``K_0 → K_1`` unless fixed (angles in radians, lengths as
#: fractions of the size) — generic, so that the mounting frame adds no coincidence.
FIT_BASE = (("theta0", 0.61), ("d0", 0.13), ("a0", 0.17), ("alpha0", 0.83))


class GivenGeometryError(SpecError):
    """Given geometry violates a condition of its limb, or cannot be read.

    Attributes
    ----------
    limb : int
        0-based limb index in the mechanism (copies expanded).
    joint : int or None
        1-based joint of the expanded chain the problem is attached to (``n + 1``:
        the platform frame), or None for the whole limb.
    problem : str
        The violated condition with the measured deviation (one line).
    key : str or None
        For the compact form: the input the problem comes from (``"base_axes"``,
        ``"platform_joints"``, ``"rod_length"``).
    """

    def __init__(self, limb: int, joint: int | None, problem: str, key: str | None = None):
        self.limb, self.joint, self.problem, self.key = limb, joint, problem, key
        where = f"limb {limb + 1}" + (f", joint {joint}" if joint is not None else "")
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class GivenGeometry:
    """The nominal numeric geometry of a real machine, as given (spec or API).

    Attributes
    ----------
    platform : tuple, 4 rows of 4 floats
        The platform frame ``P`` at home, in base coordinates.
    axes : tuple
        Per limb of the mechanism (copies expanded, mechanism order): one
        ``((px, py, pz), (ux, uy, uz))`` per one-DOF joint of the expanded chain,
        base to platform — a point on the joint axis at home and its direction
        (any length; the sense is the joint's positive sense), base coordinates.
    home_reading : tuple
        Per limb: the actuated reading at home (float), or None for a passive limb.
    form : str
        How it was given: ``"axes"`` (general form) or a compact family
        (``"UPS"``, ``"PUS"``, ``"RPS"``, ``"PRS"``).
    """

    platform: tuple
    axes: tuple
    home_reading: tuple
    form: str = "axes"


def _unit(v) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perp(z) -> np.ndarray:
    """A deterministic unit vector ⊥ ``z``: the base axis least aligned with it, made ⊥."""
    e = np.eye(3)[int(np.argmin(np.abs(z)))]
    return _unit(e - (e @ z) * z)


def _turn(x, z, t) -> np.ndarray:
    """``x`` (⊥ unit ``z``) turned about ``z`` by ``t``."""
    return math.cos(t) * x + math.sin(t) * np.cross(z, x)


def _angle_about(a, b, axis) -> float:
    """Angle from ``a`` to ``b`` about ``axis`` (all ⊥ axis, or measured in its plane), radians."""
    return math.atan2(float(np.cross(a, b) @ axis), float(a @ b))


def _wrap(t) -> float:
    return (t + math.pi) % (2 * math.pi) - math.pi


def _deg(t) -> str:
    return f"{math.degrees(t):.6f} deg"


def _check_lines(k: int, limb: Limb, lines) -> list:
    """Validate one limb's ``[(point, direction), ...]``: count, finite, non-zero."""
    if not isinstance(lines, (list, tuple)) or len(lines) != limb.n:
        got = len(lines) if isinstance(lines, (list, tuple)) else type(lines).__name__
        raise GivenGeometryError(
            k, None, f"{limb.joints} has {limb.n} one-DOF joints ({' '.join(limb.kinds)}): expected {limb.n} axes, got {got}"
        )
    out = []
    for j, line in enumerate(lines, 1):
        try:
            p, u = (np.asarray(v, dtype=float).reshape(-1) for v in line)
        except (TypeError, ValueError):
            raise GivenGeometryError(k, j, "an axis is (point, direction), two 3-vectors of numbers") from None
        if p.shape != (3,) or u.shape != (3,):
            raise GivenGeometryError(k, j, "an axis is (point, direction), two 3-vectors of numbers")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(u))):
            raise GivenGeometryError(k, j, "point and direction must be finite numbers")
        nu = float(np.linalg.norm(u))
        if nu < MIN_DIRECTION:
            raise GivenGeometryError(k, j, f"zero direction (length {nu:.3e}); give the axis direction")
        out.append((p, u / nu))
    return out


def check_platform_frame(platform, tol: float = GEOMETRY_ATOL) -> np.ndarray:
    """The platform home frame as a 4×4 rigid transform (rotation re-orthonormalised).

    Raises
    ------
    SpecError
        Not 4×4 finite numbers, last row not ``0 0 0 1``, or the rotation is not
        orthonormal with determinant +1 to within ``tol``.
    """
    try:
        T = np.asarray(platform, dtype=float)
    except (TypeError, ValueError):
        raise SpecError("the platform home frame must be a 4x4 matrix of numbers") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise SpecError(f"the platform home frame must be a 4x4 matrix of finite numbers, got shape {T.shape}")
    if np.max(np.abs(T[3] - [0, 0, 0, 1])) > tol:
        raise SpecError(f"the platform home frame's last row must be [0, 0, 0, 1], got {[float(x) for x in T[3]]}")
    R = T[:3, :3]
    dev = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if dev > tol or np.linalg.det(R) <= 0:
        raise SpecError(
            f"the platform home frame's rotation must be orthonormal with determinant +1 "
            f"(|R^T R - I| = {dev:.3e}, det = {np.linalg.det(R):.6g}; tolerance {tol:.0e})"
        )
    U, _, Vt = np.linalg.svd(R)
    out = np.eye(4)
    out[:3, :3] = U @ Vt
    out[:3, 3] = T[:3, 3]
    return out


def _why(limb: Limb, name: str) -> str:
    why = limb.fixed_by[name]
    return "fixed nominal value" if why == "given" else why


def _check_directions(k: int, limb: Limb, Z, tol_ang: float) -> None:
    """The limb's direction conditions, checked on the given lines (``Z[j]`` joint ``j``'s
    direction, ``Z[n+1]`` the platform z axis; w0 is K_0's z axis, chosen by the fit)."""
    n = limb.n
    for c in limb.conditions:
        if c.i == 0:
            continue
        ang = math.atan2(float(np.linalg.norm(np.cross(Z[c.i], Z[c.k]))), float(Z[c.i] @ Z[c.k]))  # accurate near 0 and pi
        dev = abs(ang - math.pi / 2) if c.kind == "perp" else ang
        if dev > tol_ang:
            what = "perpendicular" if c.kind == "perp" else "parallel in the same sense"
            ax = f"axes {c.i} and {c.k}" if c.k <= n else f"axis {c.i} and the platform z axis"
            hint = "; reverse one of the two directions" if c.kind == "parallel" and math.pi - ang <= tol_ang else ""
            raise GivenGeometryError(
                k, c.k, f"'{c}': {ax} must be {what}; they are at {_deg(ang)} (deviation {dev:.3e} rad){hint}"
            )


def _fixed_check(k: int, limb: Limb, fixed: dict, tol_len: float, tol_ang: float):
    """``check(name, value, j_axis, describe)``: refuses a fitted value that differs from the
    value the limb fixes (:class:`GivenGeometryError`, ``describe(value, dev)`` says how)."""
    def check(name, value, j_axis, describe):
        if name not in fixed:
            return
        want = fixed[name]
        kind = Parameter.parse_nominal(name).kind
        dev = abs(_wrap(value - want)) if kind in ("theta", "alpha") else abs(value - want)
        tol = tol_ang if kind in ("theta", "alpha") else tol_len
        if dev > tol:
            shown = show_value(limb.fixed[name])
            raise GivenGeometryError(k, j_axis, f"{_why(limb, name)} ({name} = {shown}): {describe(value, dev)}")

    return check


def _common_normal(j: int, Z, Pt, o, x, fixed: dict, is_var, next_foot, tol_len: float, tol_ang: float):
    """The common normal of axes ``j`` and ``j+1``: its foot on axis ``j``, its foot ``onext``
    on axis ``j+1`` (the origin of ``K_{j+1}``) and the candidates for ``x_{j+1}``."""
    zj, zk = Z[j], Z[j + 1]
    w = np.cross(zj, zk)
    if np.linalg.norm(w) > tol_ang:  # skew or intersecting: the common normal is unique
        r = Pt[j + 1] - o[j]
        tj = float(np.cross(r, zk) @ w) / float(w @ w)
        tk = float(np.cross(r, zj) @ w) / float(w @ w)
        foot, onext = o[j] + tj * zj, Pt[j + 1] + tk * zk
        gap = onext - foot
        dist = float(np.linalg.norm(gap))
        # x ∥ z_j × z_{j+1} (better conditioned than the gap when the axes nearly meet),
        # pointing towards axis j+1 when they do not meet
        xs = _unit(w) * (-1.0 if dist > tol_len and float(gap @ w) < 0 else 1.0)
        cands = [xs, -xs]
    else:  # parallel: the common normal's position along the axes is a choice
        r = Pt[j + 1] - o[j]
        rp = r - (r @ zj) * zj
        dist = float(np.linalg.norm(rp))
        cands = [rp / dist, -rp / dist] if dist > tol_len else [_turn(x[j], zj, fixed.get(f"theta{j}", FIT_ANGLE))]
        nf = next_foot(j + 1)
        if f"d{j}" in fixed:
            foot = o[j] + fixed[f"d{j}"] * zj
        elif f"d{j + 1}" in fixed and nf is not None:
            foot = o[j] + float((nf - fixed[f"d{j + 1}"] * zk - o[j]) @ zj) * zj
        elif not is_var("d", j):
            foot = o[j]
        elif not is_var("d", j + 1) and nf is not None:
            foot = o[j] + float((nf - o[j]) @ zj) * zj
        else:
            foot = o[j] + float((Pt[j + 1] - o[j]) @ zj) * zj
        onext = Pt[j + 1] + float((foot - Pt[j + 1]) @ zk) * zk
    return foot, onext, cands


def _choose_normal(j: int, x, o, Z, foot, onext, cands, fixed: dict, tol_len: float, tol_ang: float):
    """The candidate ``x_{j+1}`` that best honours the fixed ``α_j``, ``a_j`` (then ``a_j ≥ 0``,
    ``α_j`` in [0, π]) and the MDH values ``θ_j, d_j, a_j, α_j`` it gives."""
    zj, zk = Z[j], Z[j + 1]

    def values(xc):
        return {
            "theta": _angle_about(x[j], xc, zj),
            "d": float((foot - o[j]) @ zj),
            "a": float((onext - foot) @ xc),
            "alpha": _angle_about(zj, zk, xc),
        }

    def score(xc):
        v = values(xc)
        pa = abs(_wrap(v["alpha"] - fixed[f"alpha{j}"])) if f"alpha{j}" in fixed else 0.0
        pl = abs(v["a"] - fixed[f"a{j}"]) if f"a{j}" in fixed else 0.0
        return (pa if pa > tol_ang else 0.0, pl if pl > tol_len else 0.0,
                0 if v["a"] >= -tol_len else 1, 0 if -tol_ang <= v["alpha"] <= math.pi + tol_ang else 1)

    xc = min(cands, key=score)
    v = values(xc)
    return xc, v


def _nominal_values(limb: Limb, vals: dict) -> tuple:
    """``(nominal, exact)``: every fixed value exactly (β = 0), the fitted ones from ``vals``
    (they differ from the fixed ones within tolerance)."""
    n = limb.n
    nominal, exact = {}, {}
    for j in range(n + 2):
        for kind in ("theta", "d", "a", "alpha", "beta") if j <= n else ("theta", "d"):
            p = Parameter(kind, j)
            val = limb.nominal_value(p)
            if val == "joint":
                continue
            if val is not None:
                exact[p.nominal_name] = val
                nominal[p.nominal_name] = float(val)
            else:
                nominal[p.nominal_name] = vals[p.nominal_name]
    return nominal, exact


def _fit_limb(k: int, limb: Limb, lines, P: np.ndarray, size: float, tol_len: float, tol_ang: float):
    """MDH+β values, home and mounting of one limb from its axis lines (see :func:`instance_from_axes`)."""
    n, kinds = limb.n, limb.kinds
    fixed = {name: float(v) for name, v in limb.fixed.items()}

    def is_var(kind, j):
        return 1 <= j <= n and ((kind == "theta" and kinds[j - 1] == "R") or (kind == "d" and kinds[j - 1] == "P"))

    # direction conditions, checked on the given lines (w0 is K_0's z axis, chosen here)
    Z = [None] + [u for _, u in lines] + [P[:3, 2]]
    Pt = [None] + [p for p, _ in lines] + [P[:3, 3]]
    _check_directions(k, limb, Z, tol_ang)

    check = _fixed_check(k, limb, fixed, tol_len, tol_ang)

    def next_foot(m):
        """Foot on line m of its common normal with line m+1 (the platform origin for m = n+1)."""
        if m == n + 1:
            return P[:3, 3]
        w = np.cross(Z[m], Z[m + 1])
        if np.linalg.norm(w) <= tol_ang:
            return None
        t = float(np.cross(Pt[m + 1] - Pt[m], Z[m + 1]) @ w) / float(w @ w)
        return Pt[m] + t * Z[m]

    o = [None] * (n + 2)
    x = [None] * (n + 2)
    o[1], x[1] = Pt[1], _perp(Z[1])
    vals: dict = {}
    home = np.zeros(n)
    for j in range(1, n + 1):
        foot, onext, cands = _common_normal(j, Z, Pt, o, x, fixed, is_var, next_foot, tol_len, tol_ang)
        xc, v = _choose_normal(j, x, o, Z, foot, onext, cands, fixed, tol_len, tol_ang)
        x[j + 1], o[j + 1] = xc, onext
        for kind in ("theta", "d", "a", "alpha"):
            if is_var(kind, j):
                home[j - 1] = v[kind]
            else:
                vals[f"{kind}{j}"] = v[kind]
        nxt = f"axes {j} and {j + 1}" if j < n else f"axis {j} and the platform z axis"
        check(f"alpha{j}", v["alpha"], j + 1, lambda val, dev: f"{nxt} are at {_deg(val)} (deviation {dev:.3e} rad)")
        check(f"a{j}", v["a"], j + 1,
              lambda val, dev: f"{nxt} miss each other by {abs(val):.3e} m" if fixed[f"a{j}"] == 0
              else f"{nxt} are {abs(val):.6g} m apart (deviation {dev:.3e} m)")
        if j > 1:
            check(f"d{j}", v["d"], j, lambda val, dev: f"along axis {j} the common normals to axes {j - 1} and "
                  f"{j + 1} are {val:.6g} m apart (deviation {dev:.3e} m)")
            check(f"theta{j}", v["theta"], j, lambda val, dev: f"about axis {j} the common normals to axes {j - 1} "
                  f"and {j + 1} are at {_deg(val)} (deviation {dev:.3e} rad)")
    # tool transform K_{n+1} -> K_{n+2} = P: Rot(z, θ_{n+1}) Trans(z, d_{n+1})
    vals[f"theta{n + 1}"] = _angle_about(x[n + 1], P[:3, 0], P[:3, 2])
    vals[f"d{n + 1}"] = float((P[:3, 3] - o[n + 1]) @ P[:3, 2])
    check(f"theta{n + 1}", vals[f"theta{n + 1}"], n + 1, lambda val, dev: f"the platform x axis is at {_deg(val)} "
          f"about the platform z axis from the common normal to axis {n} (deviation {dev:.3e} rad)")
    check(f"d{n + 1}", vals[f"d{n + 1}"], n + 1, lambda val, dev: f"the platform origin is {val:.6g} m along the "
          f"platform z axis from the common normal to axis {n} (deviation {dev:.3e} m)")

    # K_1: its x axis and its origin along axis 1 are free choices (K_0 is ours)
    t1 = fixed.get("theta1", FIT_ANGLE)
    x[1] = _turn(x[2], Z[1], -t1)
    if kinds[0] == "R":
        home[0] = t1
        d_old = vals["d1"]
        d1 = fixed.get("d1", FIT_OFFSET * size)
        o[1] = o[1] + (d_old - d1) * Z[1]
        vals["d1"] = d1
    else:
        vals["theta1"] = t1
    # K_0 = K_1 · A_0^{-1} with generic index-0 values; the mounting is re-solved from P in the caller
    vals.update({name: fixed.get(name, v * size if name in ("d0", "a0") else v) for name, v in FIT_BASE})
    nominal, exact = _nominal_values(limb, vals)
    return nominal, exact, home


def instance_from_axes(mechanism: Mechanism, axes, platform, home_reading=None, seed: int = 0) -> Instance:
    """The instance of a real machine from its joint axes at home (no random draw).

    For every limb the MDH+β values of Eq. (1) are fitted to the given axis lines:
    ``z_j`` along joint ``j``'s axis (its given sense), ``x_{j+1}`` along the common
    normal of axes ``j`` and ``j+1`` (sense: towards axis ``j+1``; for intersecting
    axes ``z_j × z_{j+1}``; the sense matching a fixed ``α_j`` wins), the origin of
    ``K_{j+1}`` at its foot on axis ``j+1``; ``K_{n+1}`` on the platform z axis and
    ``K_{n+2} = P``; β = 0.  Where the axes do not decide, the choice is deterministic:
    for parallel axes ``j``, ``j+1`` the common normal is placed to honour a fixed
    ``d_j``, else a fixed ``d_{j+1}``, else ``d_j = 0`` (a constant ``d_j``), else
    ``d_{j+1} = 0``; for coaxial axes ``x_{j+1}`` is ``x_j`` turned by a fixed
    ``θ_j`` or :data:`FIT_ANGLE`.  ``K_1``'s x axis makes ``θ_1 =`` :data:`FIT_ANGLE`
    (or the fixed value), a revolute joint 1 gets ``d_1 =`` :data:`FIT_OFFSET` × size,
    and the mounting ``K_0`` follows from the generic values :data:`FIT_BASE` (or
    fixed index-0 values).  Every condition of the limb is checked on the given
    directions, and every fitted value the limb fixes (``limb.fixed``: U/S
    concurrency, a leg through a joint centre, ...) is compared with the exact value
    to within :data:`GEOMETRY_RTOL` × size (lengths) and :data:`GEOMETRY_ATOL`
    (angles); the instance then uses the **exact** fixed values, and its mounting is
    re-solved as ``M_i = P · T_i(q_home)^{-1}`` so that every limb closes at home.

    Parameters
    ----------
    mechanism : Mechanism
    axes : sequence
        Per limb (mechanism order, copies expanded): one ``(point, direction)``
        per one-DOF joint, base coordinates at home (:class:`GivenGeometry`).
    platform : array_like, shape (4, 4)
        The platform frame ``P`` at home, base coordinates.
    home_reading : sequence, optional
        Per limb: the actuated reading at home, or None (passive limb); default
        0 for every actuated limb (a reading is the displacement from home).
    seed : int
        Recorded on the instance (it seeds configuration sampling, not the geometry).

    Returns
    -------
    Instance
        ``geometry == "given"``; :meth:`Instance.to_json` reproduces the given lines.

    Raises
    ------
    GivenGeometryError
        Wrong axis count, a zero or non-finite direction, a violated condition or
        fixed value (one line with the measured deviation).
    SpecError
        A bad platform frame or home reading.
    SingularError
        If the machine is singular at home (condition number of the closure
        Jacobian above :data:`symcal.numeric.kinematics.SINGULAR_COND`) or close to a
        singularity (:func:`~symcal.numeric.kinematics.actuation_sensitivity` above
        :data:`MAX_HOME_SENSITIVITY`).
    """
    seed = check_seed(seed)
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"instance_from_axes needs a Mechanism, got {type(mechanism).__name__}")
    limbs = tuple(mechanism.limbs)
    P = check_platform_frame(platform)
    if not isinstance(axes, (list, tuple)) or len(axes) != len(limbs):
        got = len(axes) if isinstance(axes, (list, tuple)) else type(axes).__name__
        raise SpecError(f"{mechanism.name}: expected the axes of {len(limbs)} limbs, got {got}")
    lines = [_check_lines(k, limb, a) for k, (limb, a) in enumerate(zip(limbs, axes))]
    size = max([float(np.linalg.norm(P[:3, 3]))] + [float(np.linalg.norm(p)) for ls in lines for p, _ in ls])
    if not size > 0:
        raise SpecError(f"{mechanism.name}: every given point is at the base origin; the machine has no size")
    tol_len, tol_ang = GEOMETRY_RTOL * size, GEOMETRY_ATOL
    readings = _home_readings(mechanism, limbs, home_reading)
    lis = []
    for k, (limb, ls) in enumerate(zip(limbs, lines)):
        nominal, exact, h = _fit_limb(k, limb, ls, P, size, tol_len, tol_ang)
        measured = (limb.actuated,) if limb.actuated else ()
        li = LimbInstance(limb, nominal, exact, np.eye(4), h, measured)
        T = limb_frames(li, h, {}, FLOAT)[-1]  # K_0 -> K_{n+2}
        lis.append(LimbInstance(limb, nominal, exact, P @ inverse_transform(T), h, measured))
    inst = Instance(mechanism.name, tuple(lis), P, seed, mechanism, np.array(readings, dtype=float), "given")
    _check_home_conditioning(mechanism, inst)
    return inst


def _home_readings(mechanism: Mechanism, limbs: tuple, home_reading) -> list:
    """The actuated readings at home of :func:`instance_from_axes` (one per actuated limb), checked."""
    if home_reading is None:
        home_reading = [0.0 if limb.actuated else None for limb in limbs]
    if not isinstance(home_reading, (list, tuple)) or len(home_reading) != len(limbs):
        raise SpecError(f"{mechanism.name}: home_reading needs one entry per limb ({len(limbs)})")
    readings = []
    for k, (limb, r) in enumerate(zip(limbs, home_reading)):
        if limb.actuated is None:
            if r is not None:
                raise GivenGeometryError(k, None, "a passive limb has no home reading")
            continue
        if isinstance(r, bool) or not isinstance(r, (int, float, np.integer, np.floating)) or not math.isfinite(r):
            raise GivenGeometryError(k, None, f"the home reading must be a finite number, got {r!r}")
        readings.append(float(r))
    return readings


def _check_home_conditioning(mechanism: Mechanism, inst: Instance) -> None:
    """A given home must be neither singular nor close to a singularity of the actuation
    (:func:`instance_from_axes`, :class:`SingularError`)."""
    cond = closure_condition(inst, inst.home)
    if not cond <= SINGULAR_COND:
        raise SingularError(
            f"{mechanism.name}: the given geometry is singular at home (closure Jacobian condition number {cond:.1e} "
            f"> {SINGULAR_COND:.0e}): the platform could move with every actuator locked"
        )
    sensitivity = actuation_sensitivity(inst, inst.home)
    if not sensitivity <= MAX_HOME_SENSITIVITY:
        raise SingularError(
            f"{mechanism.name}: the given home is close to a singularity of the actuation (platform motion "
            f"{sensitivity:.3g} per unit actuation > {MAX_HOME_SENSITIVITY:g}; the examples have at most 19): a small "
            f"actuator error moves the platform far; choose a home farther from the singularity"
        )


def serial_instance_from_axes(limb: Limb, axes, platform, home_reading=None, seed: int = 0, name: str | None = None,
                              size: float | None = None, tolerances: tuple | None = None) -> Instance:
    """The serial instance (one limb, every joint measured, no closure) of a real robot
    from its joint axes at home.

    The MDH+β values are fitted exactly as in :func:`instance_from_axes` (same
    conditions, fixed values, tolerances and free choices); the base frame is the
    robot's base frame and ``platform`` is the frame whose pose is measured, both
    at home.  A serial robot may be singular at home (a stretched arm), so no
    conditioning check is made here; configuration sampling rejects singular poses.

    Parameters
    ----------
    limb : Limb
        The chain, ``n`` one-DOF joints.
    axes : sequence, length n
        One ``(point, direction)`` per joint, base coordinates at home.
    platform : array_like, shape (4, 4)
        The measured (end-effector) frame at home, base coordinates.
    home_reading : sequence of float, shape (n,), optional
        The joint readings at home (default 0: a reading is the displacement from home).
    seed : int
        Recorded on the instance.
    name : str, optional
        Instance name (default the limb's).
    size : float, optional
        The robot's size for the length tolerance (default: the largest distance of a
        given point or the platform origin from the base origin).
    tolerances : (float, float), optional
        ``(angle in radians, length relative to the size)`` of the checks (default
        :data:`GEOMETRY_ATOL`, :data:`GEOMETRY_RTOL`).

    Returns
    -------
    Instance
        ``serial`` and ``geometry == "given"``.

    Raises
    ------
    GivenGeometryError
        As :func:`instance_from_axes` (``limb`` is 0).
    SpecError
        A bad platform frame or home reading.
    """
    seed = check_seed(seed)
    if not isinstance(limb, Limb):
        raise SpecError(f"serial_instance_from_axes needs a Limb, got {type(limb).__name__}")
    P = check_platform_frame(platform)
    lines = _check_lines(0, limb, axes)
    if size is None:
        size = max([float(np.linalg.norm(P[:3, 3]))] + [float(np.linalg.norm(p)) for p, _ in lines])
    if not size > 0:
        raise SpecError(f"{limb.name}: every given point is at the base origin; the robot has no size")
    readings = np.zeros(limb.n) if home_reading is None else np.asarray(home_reading, dtype=float).reshape(-1)
    if readings.shape != (limb.n,) or not np.all(np.isfinite(readings)):
        raise SpecError(f"{limb.name}: home_reading needs {limb.n} finite numbers (one per joint)")
    atol, rtol = (GEOMETRY_ATOL, GEOMETRY_RTOL) if tolerances is None else tolerances
    nominal, exact, h = _fit_limb(0, limb, lines, P, size, rtol * size, atol)
    measured = tuple(range(1, limb.n + 1))
    li = LimbInstance(limb, nominal, exact, np.eye(4), h, measured)
    T = limb_frames(li, h, {}, FLOAT)[-1]
    li = LimbInstance(limb, nominal, exact, P @ inverse_transform(T), h, measured)
    return Instance(name or limb.name, (li,), P, seed, None, readings, "given")


def instance_from_geometry(mechanism: Mechanism, geometry: GivenGeometry, seed: int = 0) -> Instance:
    """:func:`instance_from_axes` of a :class:`GivenGeometry`."""
    return instance_from_axes(mechanism, geometry.axes, geometry.platform, geometry.home_reading, seed)


def axes_from_json(block: Mapping) -> tuple:
    """``(axes, platform, home_reading)`` from an ``instance`` JSON block
    (:meth:`Instance.to_json`), ready for :func:`instance_from_axes`.

    Without ``home_reading`` in the block, every actuated limb reads 0 at home."""
    if "instance" in block:
        block = block["instance"]
    axes = [[(j["point"], j["direction"]) for j in limb["joints"]] for limb in block["limbs"]]
    acts = [any(j["actuated"] for j in limb["joints"]) for limb in block["limbs"]]
    if "home_reading" in block:
        it = iter(block["home_reading"])
        readings = [next(it) if a else None for a in acts]
    else:
        readings = [0.0 if a else None for a in acts]
    return axes, block["platform"], readings


__all__ = ["FIT_ANGLE", "FIT_BASE", "FIT_OFFSET", "GEOMETRY_ATOL", "GEOMETRY_RTOL", "GivenGeometry", "GivenGeometryError",
           "MAX_HOME_SENSITIVITY", "MIN_DIRECTION", "axes_from_json", "check_platform_frame", "instance_from_axes",
           "instance_from_geometry", "serial_instance_from_axes"]
