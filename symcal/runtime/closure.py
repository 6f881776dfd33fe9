"""Input checks, the nonlinear MDH+beta kinematics (Eq. 1) of a mechanism's limbs and the Newton
closure of a batch of configurations, with the tuning constants of the numeric code.

Numpy only.  Every generated mechanism module embeds the code below the marker line verbatim
(after its data); the imports above it name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import (
    HOME_JOINTS, JOINTS, PARAMETERS, _ACTUATED_COLUMNS, _CALIBRATED_OFFSETS, _ERROR_SLOTS, _IK_PATTERNS, _INPUT,
    _JOINT_SLOTS, _KERNELS, _KINDS, _LIMB_JOINTS, _LINK_TABLES, _MOUNTING, _PASSIVE_COLUMNS, _UNKNOWN, _continue,
)

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

# Tuning constants of the numeric code (the same in every generated module).

#: Configurations per block in identification_matrix (bounds the temporaries).
_CHUNK = 512
#: A limb is singular when its passive joint twists have |R_kk| below this fraction
#: of the largest (QR of the twists).
_LIMB_RCOND = 1e-8
#: The six unit wrenches are dependent when |det| of their matrix is below this
#: (orthonormal per limb, so |det| <= 1).
_WRENCH_DET_MIN = 1e-10
#: Configurations per block of forward_kinematics (the first block has _FK_FIRST_BLOCK,
#: each next one twice as many up to _FK_BLOCK), and the most solved configurations
#: kept as warm starts.
_FK_FIRST_BLOCK = 64
_FK_BLOCK = 1024
_FK_POOL = 4096
#: The pose formulation (see _pose_solve) keeps fewer (its steps may be longer; the
#: nearest-neighbour search is then cheap), and its blocks grow four-fold, unbounded.
_FK_SEEDS = 256
#: Retries of a failed configuration from a nearer closed one of its block (pose formulation).
_FK_RETRIES = 2
_NEWTON_HOME_STEPS = 30
_NEWTON_STEPS = 6
#: Newton iterations (trial evaluations) per continuation step of the pose formulation.
_POSE_STEPS = 6
#: Halvings of the continuation step (from max_step) below which a configuration fails.
_POSE_SPLITS = 5
_HALVINGS = 4
#: Times a failed continuation step is split in two (then the configuration is
#: retried once with a quarter of the step; see _solve_block).
_MAX_SPLITS = 2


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
        hint = f" (a single configuration x is x[None] or x.reshape(1, {width}))" if array.ndim == 1 else ""
        raise ValueError(f"{what}: expected shape (B, {width}), got {array.shape}{hint}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what}: values must be finite")
    return array


#: Largest |joint value| identification_matrix accepts (metres or radians): far beyond any
#: machine, below where its products overflow (1e300 gave NaN entries).
_MAX_JOINT = 1e6


def _joint_batch(joints):
    """``joints`` as :func:`_batch` (B, len(JOINTS)), every value within ``_MAX_JOINT``, else ValueError."""
    q = _batch(joints, len(JOINTS), "joints")
    far = np.abs(q) > _MAX_JOINT
    if far.any():
        b, j = (int(k) for k in np.argwhere(far)[0])
        raise ValueError(f"joints: {q[b, j]:.6g} at configuration {b}, joint {JOINTS[j]} is out of range "
                         f"(|value| <= {_MAX_JOINT:g}, metres or radians)")
    return q


def _offsets(errors):
    """Per limb the parameter deviations as (n + 2, 5) tables like _LINK_TABLES."""
    tables = [np.zeros_like(table) for table in _LINK_TABLES]
    if errors is None:
        return tables
    if isinstance(errors, str) and _CALIBRATED_OFFSETS is not None:  # emitted with --calibration
        if errors != "calibrated":
            raise ValueError(f"errors: expected an array, None or 'calibrated', got {errors!r}")
        return [table.copy() for table in _CALIBRATED_OFFSETS]
    try:
        values = np.asarray(errors, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"errors: expected a numeric array of shape ({len(PARAMETERS)},)") from None
    if values.shape != (len(PARAMETERS),):
        raise ValueError(f"errors: expected shape ({len(PARAMETERS)},) (one value per PARAMETERS entry), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("errors: values must be finite")
    for value, (limb, link, kind) in zip(values, _ERROR_SLOTS):
        tables[limb][link, kind] += value
    return tables



def _link_table(limb):
    """Nominal (theta, d, a, alpha, beta) of links 0..n+1, shape (n + 2, 5); joint
    slots and the tool's a, alpha, beta are 0."""
    parameters = limb["parameters"]
    n = len(limb["kinds"])
    table = np.zeros((n + 2, 5))
    for j in range(n + 2):
        for k, kind in enumerate(_KINDS):
            table[j, k] = parameters.get(kind + str(j), 0.0)
    return table


def _s_free(group):
    """For a kernel group (kernel, limbs): the number of free positioning joints (1 or
    2) when its limbs end in a passive S with a closed-form pattern, else None."""
    i = group[1][0]
    start, stop = _LIMB_JOINTS[i]
    n = stop - start
    if _IK_PATTERNS[i] is None or any(start + j in _INPUT for j in range(n - 3, n)):
        return None
    free = sum(1 for j in range(n - 3) if start + j not in _INPUT)
    return free if free in (1, 2) else None


# --------------------------------------------------------------------------------------
# Nonlinear kinematics (Eq. 1) and closure
# --------------------------------------------------------------------------------------

def _skew(v):
    """Cross-product matrices of (B, 3) vectors, (B, 3, 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _vee_skew(m):
    """``vee((M - M^T) / 2)`` of (B, 3, 3) matrices, (B, 3)."""
    out = np.empty(m.shape[:-2] + (3,))
    np.subtract(m[..., 2, 1], m[..., 1, 2], out=out[..., 0])
    np.subtract(m[..., 0, 2], m[..., 2, 0], out=out[..., 1])
    np.subtract(m[..., 1, 0], m[..., 0, 1], out=out[..., 2])
    out *= 0.5
    return out


def _cross(a, b):
    """Row-wise cross products of (B, 3) arrays (the operations of np.cross)."""
    out = np.empty(a.shape)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _rotation(w):
    """``exp([w]x)`` of (B, 3) rotation vectors (Rodrigues), (B, 3, 3)."""
    angle = np.linalg.norm(w, axis=-1)
    unit = _skew(w / np.where(angle > 0.0, angle, 1.0)[:, None])
    return np.eye(3) + np.sin(angle)[:, None, None] * unit + (1.0 - np.cos(angle))[:, None, None] * (unit @ unit)


def _link(values):
    """Eq. (1) ``Rot(z, theta) Trans(z, d) Trans(x, a) Rot(x, alpha) Rot(y, beta)`` per
    row of (B, 5) values, (B, 4, 4)."""
    theta, d, a, alpha, beta = values.T
    ct, st, ca, sa, cb, sb = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    out = np.zeros((values.shape[0], 4, 4))
    # columns: x' = cb x - sb z, y, z' = sb x + cb z of Rz Tz Tx Rx, then the origin
    out[:, 0, 0], out[:, 1, 0], out[:, 2, 0] = cb * ct - sb * st * sa, cb * st + sb * ct * sa, -sb * ca
    out[:, 0, 1], out[:, 1, 1], out[:, 2, 1] = -st * ca, ct * ca, sa
    out[:, 0, 2], out[:, 1, 2], out[:, 2, 2] = sb * ct + cb * st * sa, sb * st - cb * ct * sa, cb * ca
    out[:, 0, 3], out[:, 1, 3], out[:, 2, 3] = a * ct, a * st, d
    out[:, 3, 3] = 1.0
    return out


def _limb_frames(i, q, offsets):
    """Poses of K_0 .. K_{n+2} of limb ``i`` in the base frame at joint values
    ``q`` (B, n), with parameter deviations ``offsets`` (n + 2, 5)."""
    table = _LINK_TABLES[i] + offsets
    batch, n = q.shape
    frames = [np.broadcast_to(_MOUNTING[i], (batch, 4, 4))]
    for j in range(n + 2):
        if 1 <= j <= n:
            values = np.repeat(table[j][None, :], batch, axis=0)
            values[:, _JOINT_SLOTS[i][j - 1]] += q[:, j - 1]
            frames.append(frames[-1] @ _link(values))
        else:
            frames.append(frames[-1] @ _link(table[j][None, :])[0])
    return frames


def _home_pose():
    """The platform frame at home: limb 1's end frame at HOME_JOINTS (Eq. 1 from
    NOMINAL); every limb must meet it (else NOMINAL does not describe a closed home)."""
    ends = [
        _limb_frames(i, HOME_JOINTS[None, start:stop], np.zeros_like(_LINK_TABLES[i]))[-1][0]
        for i, (start, stop) in enumerate(_LIMB_JOINTS)
    ]
    size = 1.0 + max(float(np.max(np.abs(end[:3, 3]))) for end in ends)
    for number, end in enumerate(ends[1:], 2):
        gap = float(np.max(np.abs(end - ends[0]) / np.array([1.0, 1.0, 1.0, size])))
        if gap > 1e-9:
            raise ValueError(f"NOMINAL: limb L{number} does not meet limb L1 at home (relative gap {gap:.1e})")
    return ends[0]




def _closure(joints, platform, offsets):
    """Closure residuals ``(p_i - p; vee_skew(R_i R^T))`` of every limb end frame
    against the platform pose, (B, 6L), and their derivatives by the platform twist
    ``(dp; dphi)`` and the passive joints (B, 6L, 6 + #passive) and by the actuated
    joints (B, 6L, #actuated)."""
    batch = joints.shape[0]
    rows = 6 * len(_KERNELS)
    residual = np.empty((batch, rows))
    jac = np.zeros((batch, rows, 6 + len(_PASSIVE_COLUMNS)))
    jac_actuated = np.zeros((batch, rows, len(_ACTUATED_COLUMNS)))
    rot_t = np.swapaxes(platform[:, :3, :3], 1, 2)
    for i, (start, stop) in enumerate(_LIMB_JOINTS):
        frames = _limb_frames(i, joints[:, start:stop], offsets[i])
        end = frames[-1][:, :3, 3]
        e = frames[-1][:, :3, :3] @ rot_t
        r0 = 6 * i
        residual[:, r0:r0 + 3] = end - platform[:, :3, 3]
        residual[:, r0 + 3:r0 + 6] = _vee_skew(e)
        jac[:, r0:r0 + 3, :3] = -np.eye(3)
        # -vee_skew(e [e_k]x): [e_k]x has entries 0 and +-1, so e [e_k]x is e's columns,
        # signed and permuted, exactly (the same numbers as the products)
        rotation = jac[:, r0 + 3:r0 + 6, 3:6]
        rotation[:, 0, 0], rotation[:, 1, 0], rotation[:, 2, 0] = (
            -(0.5 * (e[:, 2, 2] - -e[:, 1, 1])), -(0.5 * (-e[:, 0, 1] - 0.0)), -(0.5 * (0.0 - e[:, 0, 2])))
        rotation[:, 0, 1], rotation[:, 1, 1], rotation[:, 2, 1] = (
            -(0.5 * (0.0 - e[:, 1, 0])), -(0.5 * (e[:, 0, 0] - -e[:, 2, 2])), -(0.5 * (-e[:, 1, 2] - 0.0)))
        rotation[:, 0, 2], rotation[:, 1, 2], rotation[:, 2, 2] = (
            -(0.5 * (-e[:, 2, 0] - 0.0)), -(0.5 * (0.0 - e[:, 2, 1])), -(0.5 * (e[:, 1, 1] - -e[:, 0, 0])))
        for j in range(1, stop - start + 1):
            axis = frames[j][:, :3, 2]
            column = start + j - 1
            if column in _UNKNOWN:
                twist = jac[:, r0:r0 + 6, _UNKNOWN[column]]
            else:
                twist = jac_actuated[:, r0:r0 + 6, _INPUT[column]]
            if _JOINT_SLOTS[i][j - 1] == 0:
                twist[:, :3] = _cross(axis, end - frames[j][:, :3, 3])
                twist[:, 3:] = _vee_skew(_skew(axis) @ e)
            else:
                twist[:, :3] = axis
    return residual, jac, jac_actuated


def _closure_norm(joints, platform, offsets):
    """Norms (B,) of the closure residuals of _closure (without derivatives)."""
    square = np.zeros(joints.shape[0])
    rot_t = np.swapaxes(platform[:, :3, :3], 1, 2)
    for i, (start, stop) in enumerate(_LIMB_JOINTS):
        end = _limb_frames(i, joints[:, start:stop], offsets[i])[-1]
        gap = end[:, :3, 3] - platform[:, :3, 3]
        turn = _vee_skew(end[:, :3, :3] @ rot_t)
        square += np.sum(gap * gap, axis=1) + np.sum(turn * turn, axis=1)
    return np.sqrt(square)


def _solve(a, b):
    """Batched ``a x = b`` for (B, m, m) and (B, m); least squares where singular."""
    try:
        return np.linalg.solve(a, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return (np.linalg.pinv(a) @ b[..., None])[..., 0]


def _apply(joints, platform, step):
    """Platform ``p += dp``, ``R = exp([dphi]x) R``; passive joints ``+= dq``."""
    joints = joints.copy()
    joints[:, _PASSIVE_COLUMNS] += step[:, 6:]
    moved = platform.copy()
    moved[:, :3, 3] += step[:, :3]
    moved[:, :3, :3] = _rotation(step[:, 3:6]) @ platform[:, :3, :3]
    return joints, moved



def _nearest(pool, goal):
    """Per row of ``goal`` (B, #actuated) the index of the nearest row of ``pool`` (in
    blocks of _FK_BLOCK rows, which bounds the distance matrix)."""
    out = np.empty(goal.shape[0], dtype=int)
    squares = np.sum(pool * pool, axis=1)[None, :]
    for first in range(0, goal.shape[0], _FK_BLOCK):
        part = goal[first:first + _FK_BLOCK]
        distance = np.sum(part * part, axis=1)[:, None] + squares - 2.0 * part @ pool.T
        out[first:first + _FK_BLOCK] = np.argmin(distance, axis=1)
    return out


def _solve_block(joints, platform, offsets, target, max_step, tol, retry=True):
    """Continue closed start configurations to their targets in equal steps of at
    most ``max_step`` (in any actuated joint); returns joints, poses and the mask.
    Configurations that fail keep their last closed state and are retried together
    once, from there, with steps of ``max_step / 4``."""
    joints, platform = joints.copy(), platform.copy()
    start = joints[:, _ACTUATED_COLUMNS]
    span = float(np.max(np.abs(target - start), initial=0.0))
    steps = int(np.ceil(span / max_step)) if span > 0 else 0
    ok = np.ones(joints.shape[0], dtype=bool)
    for s in range(1, steps + 1):
        goal = target if s == steps else start + (s / steps) * (target - start)
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            break
        moved, moved_platform, closed = _continue(joints[idx], platform[idx], offsets, goal[idx], tol)
        joints[idx[closed]], platform[idx[closed]] = moved[closed], moved_platform[closed]
        ok[idx[~closed]] = False
    if retry and not ok.all():
        bad = np.flatnonzero(~ok)
        joints[bad], platform[bad], ok[bad] = _solve_block(joints[bad], platform[bad], offsets, target[bad],
                                                           max_step / 4.0, tol, retry=False)
    joints[~ok], platform[~ok] = np.nan, np.nan
    return joints, platform, ok
