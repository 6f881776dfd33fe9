"""A generated serial-robot module's numeric code: the MDH+beta chain (Eq. 1), forward_kinematics,
identification_matrix (Eq. 2, about the tool origin), inverse_kinematics (damped Newton within the
joint limits) and pose_error.

Embedded verbatim, below the marker line, into every generated serial-robot module that needs it;
the imports above the marker name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import (
    HOME_READING, NOMINAL, PARAMETERS, _CALIBRATED_OFFSETS, _ERROR_SLOTS, _HOME, _JOINT_SLOTS, _KINDS, _LINK_TABLE,
    _LOWER, _MOUNTING, _N, _REVOLUTE, _SIZE, _TOOL_OFFSET_INVERSE, _UPPER,
)

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

#: Levenberg-Marquardt of inverse_kinematics / compensate: iterations per start, extra starts,
#: the first damping and the step (in the readings) below which it stops.
_LM_STEPS = 100
_LM_RESTARTS = 16
_LM_DAMPING = 1e-3
_LM_STEP_TOL = 1e-14


def _link_table():
    """Nominal (theta, d, a, alpha, beta) of links 0..n+1, shape (n + 2, 5); joint slots 0."""
    table = np.zeros((_N + 2, 5))
    for j in range(_N + 2):
        for k, kind in enumerate(_KINDS):
            table[j, k] = NOMINAL["parameters"].get(kind + str(j), 0.0)
    return table




def _rigid_inverse(matrix):
    out = np.eye(4)
    out[:3, :3] = matrix[:3, :3].T
    out[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return out



# --------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------

def _batch(values, width, what):
    """``values`` as a finite float array of shape (B, width), else ValueError."""
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a numeric array of shape (B, {width})") from None
    if array.ndim != 2 or array.shape[1] != width:
        hint = f" (a single row x is x[None] or x.reshape(1, {width}))" if array.ndim == 1 else ""
        raise ValueError(f"{what}: expected shape (B, {width}), got {array.shape}{hint}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what}: values must be finite")
    return array


def _poses(values, what="poses"):
    """``values`` as finite rigid transforms of shape (B, 4, 4), else ValueError."""
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a numeric array of shape (B, 4, 4)") from None
    if array.ndim != 3 or array.shape[1:] != (4, 4):
        hint = " (a single pose X is X[None])" if array.shape == (4, 4) else ""
        raise ValueError(f"{what}: expected shape (B, 4, 4), got {array.shape}{hint}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what}: values must be finite")
    if array.shape[0]:
        rot = array[:, :3, :3]
        orthogonal = float(np.max(np.abs(rot @ np.swapaxes(rot, 1, 2) - np.eye(3))))
        bottom = float(np.max(np.abs(array[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0]))))
        if orthogonal > 1e-9 or bottom > 1e-12 or float(np.min(np.linalg.det(rot))) < 0.0:
            raise ValueError(f"{what}: not rigid transforms (|R R^T - I| = {orthogonal:.1e}, last row off by {bottom:.1e})")
    return array


def _targets(values, what):
    """Poses (B, 4, 4) or points (B, 3)."""
    shape = np.shape(values) if not isinstance(values, str) else ()
    if len(shape) == 2:
        return _batch(values, 3, what)
    return _poses(values, what)


def _offsets(errors):
    """The parameter deviations as an (n + 2, 5) table like _LINK_TABLE."""
    table = np.zeros_like(_LINK_TABLE)
    if errors is None:
        return table
    if isinstance(errors, str) and _CALIBRATED_OFFSETS is not None:  # emitted with --calibration
        if errors != "calibrated":
            raise ValueError(f"errors: expected an array, None or 'calibrated', got {errors!r}")
        return _CALIBRATED_OFFSETS.copy()
    try:
        values = np.asarray(errors, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"errors: expected a numeric array of shape ({len(PARAMETERS)},)") from None
    if values.shape != (len(PARAMETERS),):
        raise ValueError(f"errors: expected shape ({len(PARAMETERS)},) (one value per PARAMETERS entry), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("errors: values must be finite")
    for value, (link, kind) in zip(values, _ERROR_SLOTS):
        table[link, kind] += value
    return table


# --------------------------------------------------------------------------------------
# Kinematics (Eq. 1)
# --------------------------------------------------------------------------------------

def _skew(v):
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _vee_skew(m):
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], axis=-1)


def _rotation_vector(m):
    """Rotation vectors (B, 3) of rotation matrices (B, 3, 3) (log map)."""
    v = _vee_skew(m)
    sine = np.linalg.norm(v, axis=1)
    cosine = 0.5 * (np.trace(m, axis1=1, axis2=2) - 1.0)
    angle = np.arctan2(sine, cosine)
    scale = np.where(sine > 1e-300, angle / np.where(sine > 1e-300, sine, 1.0), 1.0)
    out = v * scale[:, None]
    # near pi the skew part vanishes: the axis from the symmetric part
    near = cosine < -0.99
    if np.any(near):
        for k in np.flatnonzero(near):
            sym = 0.5 * (m[k] + np.eye(3))
            axis = sym[int(np.argmax(np.diag(sym)))]
            axis = axis / np.linalg.norm(axis)
            if np.dot(axis, v[k]) < 0.0:
                axis = -axis
            out[k] = axis * angle[k]
    return out


def _link(values):
    """``Rot(z, theta) Trans(z, d) Trans(x, a) Rot(x, alpha) Rot(y, beta)`` per row of (B, 5), (B, 4, 4)."""
    theta, d, a, alpha, beta = values.T
    ct, st, ca, sa, cb, sb = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    out = np.zeros((values.shape[0], 4, 4))
    out[:, 0, 0], out[:, 1, 0], out[:, 2, 0] = cb * ct - sb * st * sa, cb * st + sb * ct * sa, -sb * ca
    out[:, 0, 1], out[:, 1, 1], out[:, 2, 1] = -st * ca, ct * ca, sa
    out[:, 0, 2], out[:, 1, 2], out[:, 2, 2] = sb * ct + cb * st * sa, sb * st - cb * ct * sa, cb * ca
    out[:, 0, 3], out[:, 1, 3], out[:, 2, 3] = a * ct, a * st, d
    out[:, 3, 3] = 1.0
    return out


def _frames(readings, offsets):
    """Poses of K_0 .. K_{n+2} in the base link at ``readings`` (B, n), list of (B, 4, 4)."""
    table = _LINK_TABLE + offsets
    batch = readings.shape[0]
    frames = [np.broadcast_to(_MOUNTING, (batch, 4, 4))]
    for j in range(_N + 2):
        values = np.repeat(table[j][None, :], batch, axis=0)
        if 1 <= j <= _N:
            values[:, _JOINT_SLOTS[j - 1]] += readings[:, j - 1] + _HOME[j - 1]
        frames.append(frames[-1] @ _link(values))
    return frames


def forward_kinematics(readings, errors=None):
    """The tool frame (tip link) in the base link.

    Parameters
    ----------
    readings : array_like, shape (B, len(JOINTS))
    errors : array_like, shape (len(PARAMETERS),), optional
        Deviations of the PARAMETERS, or "calibrated" (a module emitted with --calibration).

    Returns
    -------
    ndarray, shape (B, 4, 4)
    """
    q = _batch(readings, _N, "readings")
    return _frames(q, _offsets(errors))[-1] @ _TOOL_OFFSET_INVERSE





def _line(origin, axis, point):
    return np.concatenate([np.cross(origin - point, axis), axis], axis=-1)


def _free(axis):
    return np.concatenate([axis, np.zeros_like(axis)], axis=-1)


def identification_matrix(readings, errors=None):
    """Unit pose-error twists of the tool frame per PARAMETERS entry (Eq. 2).

    Parameters
    ----------
    readings : array_like, shape (B, len(JOINTS))
    errors : array_like, optional
        The model at which the twists are taken (default nominal).

    Returns
    -------
    ndarray, shape (B, 6, len(PARAMETERS))
        ``(dp; dphi)`` about the tool origin, base coordinates: the first-order
        change of the tool frame per unit deviation of each parameter.
    """
    q = _batch(readings, _N, "readings")
    frames = _frames(q, _offsets(errors))
    point = (frames[-1] @ _TOOL_OFFSET_INVERSE)[:, :3, 3]
    out = np.empty((q.shape[0], 6, len(PARAMETERS)))
    for column, (j, kind) in enumerate(_ERROR_SLOTS):
        if kind == 0:
            twist = _line(frames[j][:, :3, 3], frames[j][:, :3, 2], point)
        elif kind == 1:
            twist = _free(frames[j][:, :3, 2])
        elif kind == 2:
            twist = _free(frames[j + 1][:, :3, 0])
        else:
            twist = _line(frames[j + 1][:, :3, 3], frames[j + 1][:, :3, 0 if kind == 3 else 1], point)
        out[:, :, column] = twist
    return out


def pose_error(poses, reference):
    """Pose error twists ``(dp; dphi)`` of ``poses`` against ``reference``, both (B, 4, 4):
    ``dp`` the difference of the origins, ``dphi`` the rotation vector of ``R R_ref^T``; (B, 6)."""
    a, b = _poses(poses), _poses(reference, "reference")
    if a.shape != b.shape:
        raise ValueError(f"pose_error: expected two arrays of the same shape, got {a.shape} and {b.shape}")
    return np.concatenate([a[:, :3, 3] - b[:, :3, 3], _rotation_vector(a[:, :3, :3] @ np.swapaxes(b[:, :3, :3], 1, 2))],
                          axis=1)


# --------------------------------------------------------------------------------------
# Inverse kinematics: damped Newton within the limits
# --------------------------------------------------------------------------------------

def _residual(q, offsets, targets, point, weights):
    """Weighted (tool pose or point) minus target, and the weighted joint Jacobian of it."""
    frames = _frames(q, offsets)
    tool = frames[-1] @ _TOOL_OFFSET_INVERSE
    if targets.ndim == 2:
        here = tool[:, :3, :3] @ point + tool[:, :3, 3]
        r = here - targets
    else:
        here = tool[:, :3, 3]
        r = np.concatenate([here - targets[:, :3, 3],
                            _rotation_vector(tool[:, :3, :3] @ np.swapaxes(targets[:, :3, :3], 1, 2))], axis=1)
    jac = np.empty((q.shape[0], 6, _N))
    for j in range(1, _N + 1):
        axis = frames[j][:, :3, 2]
        jac[:, :, j - 1] = _line(frames[j][:, :3, 3], axis, here) if _REVOLUTE[j - 1] else _free(axis)
    # a line twist ((o - c) x z; z) is the motion of c: z x (c - o) and the rotation z
    if targets.ndim == 3:  # the rotation rows: d log(exp(w) M) = J_l^-1(phi) w (exact Gauss-Newton)
        jac[:, 3:] = _left_jacobian_inverse(r[:, 3:]) @ jac[:, 3:]
    rows = r.shape[1]
    return r * weights[:rows], jac[:, :rows] * weights[:rows, None]


def _left_jacobian_inverse(phi):
    """``J_l^-1(phi)`` of SO(3) for (B, 3) rotation vectors, (B, 3, 3)."""
    angle = np.linalg.norm(phi, axis=1)
    sine = np.sin(angle)
    small = angle < 1e-6
    flat = small | (np.abs(sine) < 1e-12)  # at pi: (1 + cos) / sin -> 0
    safe = np.where(small, 1.0, angle)
    coefficient = np.where(small, 1.0 / 12.0,
                           1.0 / safe ** 2 - np.where(flat, 0.0, (1.0 + np.cos(safe)) / (2.0 * safe * np.where(flat, 1.0, sine))))
    k = _skew(phi)
    return np.eye(3) - 0.5 * k + coefficient[:, None, None] * (k @ k)


def _clip(q):
    return np.minimum(np.maximum(q, _LOWER), _UPPER)


def _levenberg_marquardt(q, offsets, targets, point, weights, tol_rows, steps):
    """Damped Newton from ``q`` (B, n); returns readings, reached (residual within tol_rows) and converged."""
    q = _clip(q.copy())
    r, jac = _residual(q, offsets, targets, point, weights)
    cost = np.sum(r * r, axis=1)
    damping = np.full(q.shape[0], _LM_DAMPING)
    active = np.ones(q.shape[0], dtype=bool)
    converged = np.zeros(q.shape[0], dtype=bool)
    for _ in range(steps):
        reached = np.all(np.abs(r) <= tol_rows[: r.shape[1]], axis=1)
        converged |= reached
        active &= ~reached
        rows = np.flatnonzero(active)
        if rows.size == 0:
            break
        a, g = jac[rows], r[rows]
        gradient = np.einsum("bmn,bm->bn", a, g)
        # joints at a limit that the descent direction pushes beyond it stay there (active set)
        held = ((q[rows] <= _LOWER) & (gradient > 0.0)) | ((q[rows] >= _UPPER) & (gradient < 0.0))
        a = np.where(held[:, None, :], 0.0, a)
        gradient = np.where(held, 0.0, gradient)
        normal = np.swapaxes(a, 1, 2) @ a
        scale = np.maximum(np.einsum("bii->bi", normal), 1e-12)
        step = -np.linalg.solve(normal + damping[rows, None, None] * np.eye(_N) * scale[:, None, :],
                                gradient[..., None])[..., 0]
        trial = _clip(q[rows] + step)
        tr, tj = _residual(trial, offsets, targets[rows], point, weights)
        tc = np.sum(tr * tr, axis=1)
        better = tc < cost[rows]
        good = rows[better]
        moved = np.max(np.abs(trial[better] - q[good]), axis=1) if good.size else np.zeros(0)
        q[good], r[good], jac[good], cost[good] = trial[better], tr[better], tj[better], tc[better]
        damping[good] = np.maximum(damping[good] / 3.0, 1e-12)
        damping[rows[~better]] *= 4.0
        stalled = good[moved <= _LM_STEP_TOL * np.maximum(1.0, np.max(np.abs(q[good]), axis=1))]
        stuck = rows[~better][damping[rows[~better]] > 1e12]
        converged[stalled] = True
        converged[stuck] = True
        active[stalled] = False
        active[stuck] = False
    reached = np.all(np.abs(r) <= tol_rows[: r.shape[1]], axis=1)
    return q, reached, converged | reached


def _starts(count):
    """Fixed pseudo-random readings within the limits (+-pi, +-size where there are none)."""
    rng = np.random.default_rng(20240611)
    low = np.where(np.isfinite(_LOWER), _LOWER, np.where(_REVOLUTE, -np.pi, -_SIZE))
    high = np.where(np.isfinite(_UPPER), _UPPER, np.where(_REVOLUTE, np.pi, _SIZE))
    return rng.uniform(low, high, size=(count, _N))


def _wrap(q):
    """Revolute readings without limits wrapped to (-pi, pi]."""
    free = _REVOLUTE & ~np.isfinite(_LOWER) & ~np.isfinite(_UPPER)
    q = q.copy()
    q[:, free] = np.pi - np.mod(np.pi - q[:, free], 2.0 * np.pi)
    return q


def _solve(targets, offsets, point, weights, tol_rows, reference, exact):
    batch = targets.shape[0]
    if reference is None:
        start = np.repeat(HOME_READING[None, :], batch, axis=0)
    else:
        ref = np.asarray(reference, dtype=float)
        if ref.shape == (_N,):
            ref = np.broadcast_to(ref, (batch, _N))
        start = _batch(ref, _N, "reference")
        if start.shape[0] != batch:
            raise ValueError(f"reference: expected {batch} rows (one per target), got {start.shape[0]}")
    q, reached, converged = _levenberg_marquardt(start, offsets, targets, point, weights, tol_rows, _LM_STEPS)
    done = reached if exact else converged
    for start in _starts(_LM_RESTARTS):
        rows = np.flatnonzero(~done)
        if rows.size == 0:
            break
        q2, r2, c2 = _levenberg_marquardt(np.repeat(start[None, :], rows.size, axis=0), offsets, targets[rows],
                                          point, weights, tol_rows, _LM_STEPS)
        take = r2 if exact else c2
        q[rows[take]] = q2[take]
        reached[rows[take]] |= r2[take]
        done[rows[take]] = True
    ok = reached if exact else done
    out = _wrap(q)
    out[~ok] = np.nan
    return out, ok


def _check_tol(tol):
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not tol > 0:
        raise ValueError(f"tol must be a positive number, got {tol!r}")
    return float(tol)


def inverse_kinematics(poses, errors=None, *, reference=None, point=None, tol=1e-12, return_ok=False):
    """Readings that bring the tool frame to ``poses`` (or a tip-link point to points).

    Parameters
    ----------
    poses : array_like, shape (B, 4, 4) or (B, 3)
        Tool frames in the base link, or points (position only).
    errors : array_like, optional
        Deviations of the PARAMETERS, or "calibrated" (a module emitted with --calibration).
    reference : array_like, shape (n,) or (B, n), optional
        The first start (default HOME_READING): the solution nearest it is found first.
    point : array_like, shape (3,), optional
        For point targets: the point in tool coordinates (default the tool origin).
    tol : float
        Position (m) and orientation (rad) tolerance of a reached target.
    return_ok : bool
        Also return the (B,) mask of targets reached.

    Returns
    -------
    readings : ndarray, shape (B, n)
        Within LIMITS; NaN rows where the target was not reached.
    ok : ndarray of bool, shape (B,)
        Only with ``return_ok=True``.
    """
    targets = _targets(poses, "poses")
    offsets = _offsets(errors)
    tol = _check_tol(tol)
    tip = np.zeros(3) if point is None else _batch(np.asarray(point, dtype=float)[None, :], 3, "point")[0]
    readings, ok = _solve(targets, offsets, tip, np.ones(6), np.full(6, tol), reference, exact=True)
    return (readings, ok) if return_ok else readings
