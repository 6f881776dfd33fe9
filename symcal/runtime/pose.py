"""Forward kinematics on the platform pose for mechanisms whose limbs all end in an S joint
(_pose_solve and its helpers).

Numpy only.  Every generated mechanism module embeds the code below the marker line verbatim
(after its data); the imports above it name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import (
    HOME_JOINTS, NOMINAL, _ACTUATED_COLUMNS, _IK_PATTERNS, _INPUT, _LIMB_JOINTS, _LIMB_KEYS, _newton,
)
from symcal.runtime.closure import (
    _FK_POOL, _FK_RETRIES, _HALVINGS, _NEWTON_STEPS, _POSE_SPLITS, _POSE_STEPS, _apply, _closure, _closure_norm,
    _limb_frames, _nearest, _rotation, _solve, _solve_block,
)
from symcal.runtime.subproblems import _ik_meet, poe_axes as _poe_axes

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

# --------------------------------------------------------------------------------------
# Forward kinematics on the platform pose (every limb ends in an S joint)
#
# Unknowns: the platform pose and the free positioning joints (the joints before the
# S that are not actuated); equations: per limb, the S centre placed by its
# positioning joints equals the S centre carried by the platform.  Eliminating the
# free joints leaves one 6 x 6 system per configuration whose rows are unit forces
# through the S centres normal to the free joints' velocities there (the wrenches of
# actuation and constraint of Eq. 7, as wrenches (n; (c - p) x n)); the S angles
# follow in closed form from the platform orientation.  Arrays are batch-first,
# limbs of one structure stacked on the second axis: (B, L, ...).
# --------------------------------------------------------------------------------------

def _cross3(a, b):
    """Cross products over the last axis (broadcasting)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _dot3(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _unit3(v):
    return v / np.sqrt(_dot3(v, v))[..., None]


def _mv(matrix, vector):
    """``matrix @ vector`` over the last two / last axes (broadcasting; column by column,
    faster than matmul for 3 x 3 blocks)."""
    return (matrix[..., 0] * vector[..., 0, None] + matrix[..., 1] * vector[..., 1, None]
            + matrix[..., 2] * vector[..., 2, None])


def _skews(w):
    """Cross-product matrices (L, 3, 3) of unit directions ``w`` (L, 3) and their squares."""
    k = np.zeros(w.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return k, k @ k


def _rodrigues(skew, angle):
    """``Rot(w, angle) = I + sin [w]x + (1 - cos) [w]x^2`` for the skews ``(K, K^2)`` of
    unit directions (L, 3, 3) and angles (B, L): (B, L, 3, 3)."""
    k, k2 = skew
    out = np.sin(angle)[..., None, None] * k + (1.0 - np.cos(angle))[..., None, None] * k2
    out[..., 0, 0] += 1.0
    out[..., 1, 1] += 1.0
    out[..., 2, 2] += 1.0
    return out


class _PoseGroup:
    """Limbs of one structure (joint kinds, actuated and free positioning joints) for
    the pose formulation: their positioning joints in product-of-exponentials form at
    home with the errors applied (points, directions (L, n, 3)), the S centres at home
    (L, 3) and in platform coordinates (``local``), home joint values (L, n)."""

    def __init__(self, limbs, offsets):
        start = _LIMB_JOINTS[limbs[0]][0]
        self.limbs, self.kinds = limbs, NOMINAL[_LIMB_KEYS[limbs[0]]]["kinds"]
        self.m = len(self.kinds) - 3
        self.actuated = [j for j in range(self.m) if start + j in _INPUT]
        self.free = [j for j in range(self.m) if start + j not in _INPUT]
        points, directions, centres, local, rot_home_t, xc = [], [], [], [], [], []
        for i in limbs:
            home = HOME_JOINTS[_LIMB_JOINTS[i][0]:_LIMB_JOINTS[i][1]]
            p, w, end_home = _poe_axes([frame[0] for frame in _limb_frames(i, home[None, :], offsets[i])])
            centre = _ik_meet(p[self.m:], w[self.m:])
            wc = w[self.m + 2]
            helper = np.cross(wc, np.eye(3)[int(np.argmin(np.abs(wc)))])
            points.append(p)
            directions.append(w)
            centres.append(centre)
            local.append(end_home[:3, :3].T @ (centre - end_home[:3, 3]))
            rot_home_t.append(end_home[:3, :3].T)
            xc.append(helper / np.linalg.norm(helper))
        self.points, self.directions, self.centre_home = np.array(points), np.array(directions), np.array(centres)
        self.skews = [_skews(self.directions[:, j]) for j in range(len(self.kinds))]
        self.local, self.rot_home_t, self.xc = np.array(local), np.array(rot_home_t), np.array(xc)
        self.home = np.array([HOME_JOINTS[_LIMB_JOINTS[i][0]:_LIMB_JOINTS[i][1]] for i in limbs])
        #: joint columns (L, n) of the group's limbs, and the input columns (L, #actuated) of their actuated joints
        self.columns = np.array([np.arange(*_LIMB_JOINTS[i]) for i in limbs])
        self.inputs = np.array([[_INPUT[int(self.columns[k, j])] for j in self.actuated] for k in range(len(limbs))],
                               dtype=int).reshape(len(limbs), len(self.actuated))


def _pose_model(offsets):
    """The limb groups of the pose formulation, or None when the mechanism does not fit
    it (every limb ends in an S joint with a closed-form pattern and has its actuated
    joints among its positioning joints, one or two of those free, six equations)."""
    if any(pattern is None for pattern in _IK_PATTERNS):
        return None
    groups = {}
    for i, (start, stop) in enumerate(_LIMB_JOINTS):
        m = stop - start - 3
        if any(start + j in _INPUT for j in range(m, stop - start)):
            return None
        free = tuple(j for j in range(m) if start + j not in _INPUT)
        if len(free) not in (1, 2):
            return None
        groups.setdefault((tuple(NOMINAL[_LIMB_KEYS[i]]["kinds"]), free), []).append(i)
    if sum(len(limbs) * (3 - len(key[1])) for key, limbs in groups.items()) != 6:
        return None
    return [_PoseGroup(limbs, offsets) for limbs in groups.values()]


def _positioning(group, delta):
    """S centres (B, L, 3) placed by the positioning joints at displacements ``delta``
    (B, L, m) from home, the velocities there (B, L, 3) per free joint, and the
    rotation of the positioning joints (B, L, 3, 3) (None if they are all P)."""
    rot, shift, axes = None, np.zeros(delta.shape[:2] + (3,)), []
    for j in range(group.m):
        w, p = group.directions[:, j], group.points[:, j]
        w_now = np.broadcast_to(w, shift.shape) if rot is None else _mv(rot, w)
        axes.append((w_now, (p + shift) if rot is None else _mv(rot, p) + shift))
        if group.kinds[j] == "R":
            turn = _rodrigues(group.skews[j], delta[..., j])
            moved = p - _mv(turn, p)
            shift = shift + (moved if rot is None else _mv(rot, moved))
            rot = turn if rot is None else rot @ turn
        else:
            shift = shift + w_now * delta[..., j, None]
    centre = (group.centre_home if rot is None else _mv(rot, group.centre_home)) + shift
    velocities = [_cross3(axes[j][0], centre - axes[j][1]) if group.kinds[j] == "R" else axes[j][0]
                  for j in group.free]
    return centre, velocities, rot


def _pose_system(model, position, rotation, deltas):
    """The reduced Newton system at platform poses (position (B, 3), rotation (B, 3, 3))
    and positioning displacements ``deltas`` (per group (B, L, m)): the residual norms
    (B,) of ``r = centre(joints) - centre(pose)``, the matrix M (B, 6, 6) of unit forces
    ``n`` through the S centres normal to the free joints' velocities, as wrenches
    ``(n; (c - p) x n)``, the right side ``n . r`` (B, 6), and per group
    (r, c - p, free velocities)."""
    batch = position.shape[0]
    matrix, rhs = np.empty((batch, 6, 6)), np.empty((batch, 6))
    square, data, row = np.zeros(batch), [], 0
    for group, delta in zip(model, deltas):
        centre, velocities, _ = _positioning(group, delta)
        arm = _mv(rotation[:, None], group.local)
        r = centre - position[:, None] - arm
        if len(velocities) == 2:
            normals = [_unit3(_cross3(velocities[0], velocities[1]))]
        else:
            u = _unit3(velocities[0])
            first = _unit3(_cross3(u, np.eye(3)[np.argmin(np.abs(u), axis=-1)]))
            normals = [first, _cross3(u, first)]
        for n in normals:
            count = n.shape[1]
            matrix[:, row:row + count, :3] = n
            matrix[:, row:row + count, 3:] = _cross3(arm, n)
            rhs[:, row:row + count] = _dot3(n, r)
            row += count
        square += np.sum(r * r, axis=(1, 2))
        data.append((r, arm, velocities))
    return np.sqrt(square), matrix, rhs, data


def _pose_step(model, matrix, rhs, data):
    """Newton step: platform twist (B, 6) and per group the free joints' steps (B, L, #free);
    NaN where M is singular."""
    try:
        twist = np.linalg.solve(matrix, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        determinant = np.linalg.det(matrix)
        regular = np.isfinite(determinant) & (determinant != 0.0)
        twist = np.full(rhs.shape, np.nan)
        if regular.any():
            twist[regular] = np.linalg.solve(matrix[regular], rhs[regular][..., None])[..., 0]
    steps = []
    for r, arm, velocities in data:
        right = twist[:, None, :3] + _cross3(twist[:, None, 3:], arm) - r
        if len(velocities) == 1:
            u = velocities[0]
            steps.append((_dot3(u, right) / _dot3(u, u))[..., None])
        else:
            u, v = velocities
            uu, uv, vv, ur, vr = _dot3(u, u), _dot3(u, v), _dot3(v, v), _dot3(u, right), _dot3(v, right)
            det = uu * vv - uv * uv
            steps.append(np.stack([(vv * ur - uv * vr) / det, (uu * vr - uv * ur) / det], axis=-1))
    return twist, steps


def _take(data, idx):
    return [(r[idx], arm[idx], [u[idx] for u in velocities]) for r, arm, velocities in data]


def _pose_newton(model, position, rotation, deltas, tol, max_iter):
    """Damped Newton on the S centre residuals from the given state, one evaluation of
    the system per iteration for all rows: a row whose trial step does not decrease its
    residual norm halves the step (keeping its direction) and gives up after
    _HALVINGS halvings.  Returns the state (position, rotation, deltas), the residual
    norms (B,) and the sign of det M (B,) at the end."""
    position, rotation, deltas = position.copy(), rotation.copy(), [d.copy() for d in deltas]
    norm, matrix, rhs, data = _pose_system(model, position, rotation, deltas)
    twist, steps = _pose_step(model, matrix, rhs, data)
    scale = np.ones(norm.size)
    active = np.isfinite(norm) & (norm > tol) & np.all(np.isfinite(twist), axis=1)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        s = scale[idx, None]
        t_position = position[idx] + s * twist[idx, :3]
        t_rotation = _rotation(s * twist[idx, 3:]) @ rotation[idx]
        t_deltas = []
        for group, d, step in zip(model, deltas, steps):
            moved = d[idx]
            moved[..., group.free] += s[:, :, None] * step[idx]
            t_deltas.append(moved)
        t_norm, t_matrix, t_rhs, t_data = _pose_system(model, t_position, t_rotation, t_deltas)
        better = t_norm < norm[idx]
        keep = idx[better]
        position[keep], rotation[keep], norm[keep], matrix[keep] = (
            t_position[better], t_rotation[better], t_norm[better], t_matrix[better])
        for d, moved in zip(deltas, t_deltas):
            d[keep] = moved[better]
        scale[keep] = 1.0
        more = better & (t_norm > tol)
        if more.any():
            new_twist, new_steps = _pose_step(model, t_matrix[more], t_rhs[more], _take(t_data, more))
            again = idx[more]
            twist[again] = new_twist
            for step, new in zip(steps, new_steps):
                step[again] = new
            active[again[~np.all(np.isfinite(new_twist), axis=1)]] = False
        active[idx[better & (t_norm <= tol)]] = False
        rejected = idx[~better]
        scale[rejected] *= 0.5
        active[rejected[scale[rejected] < 0.5 ** _HALVINGS]] = False
    return position, rotation, deltas, norm, np.sign(np.linalg.det(matrix))


def _angles(w, x, y):
    """Subproblem 1 over the last axis: the angles rotating x to y about unit w
    (components along w ignored)."""
    xp = x - _dot3(x, w)[..., None] * w
    yp = y - _dot3(y, w)[..., None] * w
    return np.arctan2(_dot3(w, _cross3(xp, yp)), _dot3(xp, yp))


def _turn(w, angle, x):
    """``Rot(w, angle) x`` over the last axis (unit w)."""
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    return c * x + s * _cross3(w, x) + (1.0 - c) * _dot3(x, w)[..., None] * w


def _s_angles(group, delta, rotation, reference):
    """The S joint values (B, L, 3) of a group's limbs with positioning joints at
    ``delta`` (B, L, m) for platform rotations (B, 3, 3): ``Rot(wa, ta) Rot(wb, tb)
    Rot(wc, tc) = R_pos^T R R_home^T`` in closed form (Paden-Kahan subproblem 2 for
    ta, tb, then 1 for tc; the formulas of symcal.runtime.subproblems, over the limbs at
    once; two branches), per row the one nearest ``reference`` (B, L, 3) (differences
    wrapped to (-pi, pi])."""
    _, _, rot = _positioning(group, delta)
    rs = rotation[:, None] @ group.rot_home_t
    if rot is not None:
        rs = np.swapaxes(rot, -1, -2) @ rs
    m = group.m
    wa, wb, wc = group.directions[:, m], group.directions[:, m + 1], group.directions[:, m + 2]
    y = _mv(rs, wc)
    c12 = _dot3(wa, wb)
    cr = _cross3(wa, wb)
    den = c12 * c12 - 1.0
    alpha = (c12 * _dot3(wc, wb) - _dot3(y, wa)) / den
    beta = (c12 * _dot3(y, wa) - _dot3(wc, wb)) / den
    gamma = np.sqrt(np.maximum((_dot3(wc, wc) - alpha ** 2 - beta ** 2 - 2.0 * alpha * beta * c12) / _dot3(cr, cr), 0.0))
    x = _mv(rs, group.xc)
    home = group.home[:, m:]
    best, cost = None, None
    for sign in (1.0, -1.0):
        z = alpha[..., None] * wa + beta[..., None] * wb + (sign * gamma)[..., None] * cr
        ta, tb = _angles(wa, z, y), _angles(wb, wc, z)
        tc = _angles(wc, np.broadcast_to(group.xc, x.shape), _turn(wb, -tb, _turn(wa, -ta, x)))
        diff = home + np.stack([ta, tb, tc], axis=-1) - reference
        diff = np.remainder(diff + np.pi, 2.0 * np.pi) - np.pi
        c = np.sum(diff * diff, axis=-1)
        c = np.where(np.isfinite(c), c, np.inf)
        if best is None:
            best, cost = reference + diff, c
        else:
            better = c < cost
            best[better] = (reference + diff)[better]
    return best


def _pose_continue(model, state, sign, start, target, max_step, tol):
    """Continue pose-formulation states (position (B, 3), rotation (B, 3, 3), deltas) at
    the actuated values ``start`` along the straight line to ``target`` (B, #actuated),
    each step corrected by _pose_newton.  Adaptive per row: a step of at most
    ``max_step`` (in any actuated joint) that fails (Newton does not converge, or det M
    changes from ``sign``: a singularity between, or a jump to another assembly mode)
    is halved and retried from the last converged state, a step that succeeds doubles
    the next one (up to ``max_step``) as long as the row has not failed a step; a row
    fails when its step falls below
    ``max_step / 2**_POSE_SPLITS``.
    Returns the state and the (B,) mask of rows that reached the target."""
    position, rotation, deltas = state
    position, rotation, deltas = position.copy(), rotation.copy(), [d.copy() for d in deltas]
    span = np.max(np.abs(target - start), axis=1, initial=0.0)
    largest = np.where(span > 0.0, max_step / np.where(span > 0.0, span, 1.0), 1.0)
    done = np.where(span > 0.0, 0.0, 1.0)  # fraction of the line reached
    size = np.minimum(largest, 1.0)
    failed = np.zeros(span.size, dtype=bool)
    active = (sign != 0.0) & (done < 1.0)
    ok = (sign != 0.0) & (done >= 1.0)
    while active.any():
        rows = np.flatnonzero(active)
        fraction = np.minimum(done[rows] + size[rows], 1.0)
        goal = start[rows] + fraction[:, None] * (target[rows] - start[rows])
        moved = [d[rows] for d in deltas]
        for group, d in zip(model, moved):
            if group.actuated:
                d[..., group.actuated] = goal[:, group.inputs] - group.home[:, group.actuated]
        p, r, moved, norm, new_sign = _pose_newton(model, position[rows], rotation[rows], moved, tol, _POSE_STEPS)
        good = (norm <= tol) & (new_sign == sign[rows])
        keep = rows[good]
        position[keep], rotation[keep], done[keep] = p[good], r[good], fraction[good]
        for d, m in zip(deltas, moved):
            d[keep] = m[good]
        grow = keep[~failed[keep]]
        size[grow] = np.minimum(2.0 * size[grow], largest[grow])
        bad = rows[~good]
        size[bad] *= 0.5
        failed[bad] = True
        finished = keep[done[keep] >= 1.0]
        ok[finished] = True
        active[finished] = False
        active[bad[size[bad] < largest[bad] * 0.5 ** _POSE_SPLITS]] = False
    return (position, rotation, deltas), ok


def _pose_refine(model, position, rotation, deltas):
    """One more Newton step on the S centre residuals of converged states (residual
    at most tol), taken where it decreases the residual norm: the state is then the
    root to rounding (quadratic convergence), not some point within tol, so that two
    implementations of the solver (this one and a compiled one) give the same
    answer to rounding.  Returns the state (position (B, 3), rotation (B, 3, 3),
    deltas)."""
    norm, matrix, rhs, data = _pose_system(model, position, rotation, deltas)
    twist, steps = _pose_step(model, matrix, rhs, data)
    t_position = position + twist[:, :3]
    t_rotation = _rotation(twist[:, 3:]) @ rotation
    t_deltas = []
    for group, d, step in zip(model, deltas, steps):
        moved = d.copy()
        moved[..., group.free] += step
        t_deltas.append(moved)
    t_norm, _, _, _ = _pose_system(model, t_position, t_rotation, t_deltas)
    better = t_norm < norm  # False where NaN (a singular M)
    position, rotation = np.where(better[:, None], t_position, position), np.where(better[:, None, None],
                                                                                 t_rotation, rotation)
    return position, rotation, [np.where(better[:, None, None], t, d) for t, d in zip(t_deltas, deltas)]


def _closure_refine(joints, platform, offsets):
    """One more Newton step on the full closure of converged configurations (residual
    at most tol), taken where it decreases the residual norm (the root to rounding, as
    _pose_refine).  Returns the joints and platform poses."""
    residual, jac, _ = _closure(joints, platform, offsets)
    norm = np.linalg.norm(residual, axis=1)
    trial_joints, trial_platform = _apply(joints, platform, _solve(jac, -residual))
    better = _closure_norm(trial_joints, trial_platform, offsets) < norm  # False where NaN
    return (np.where(better[:, None], trial_joints, joints),
            np.where(better[:, None, None], trial_platform, platform))


def _pose_solve(model, joints, platform, offsets, target, max_step, tol):
    """Forward kinematics in the pose formulation from closed start configurations
    (joints (B, n), platform (B, 4, 4)) to the actuated values ``target`` (B, #actuated):
    _pose_continue with steps of at most ``max_step``, and one more Newton step at the
    end (_pose_refine: the root to rounding).  The S
    joints then follow in closed form (branch nearest the start), and the closure of
    the full model (_closure; Newton on it where the S axes do not meet exactly under
    errors, then one more step, _closure_refine) is the test.  Returns joints,
    platform poses and the (B,) mask."""
    position, rotation = platform[:, :3, 3].copy(), platform[:, :3, :3].copy()
    deltas = [joints[:, group.columns[:, :group.m]] - group.home[:, :group.m] for group in model]
    _, matrix, _, _ = _pose_system(model, position, rotation, deltas)
    sign = np.sign(np.linalg.det(matrix))
    start = joints[:, _ACTUATED_COLUMNS]
    (position, rotation, deltas), ok = _pose_continue(model, (position, rotation, deltas), sign, start, target,
                                                      max_step, tol)
    out, poses = np.full(joints.shape, np.nan), np.full(platform.shape, np.nan)
    idx = np.flatnonzero(ok)
    if idx.size:
        position, rotation = position[idx], rotation[idx]
        deltas = [d[idx] for d in deltas]
        position, rotation, deltas = _pose_refine(model, position, rotation, deltas)
        got = np.empty((idx.size, joints.shape[1]))
        for group, d in zip(model, deltas):
            got[:, group.columns[:, :group.m]] = group.home[:, :group.m] + d
            got[:, group.columns[:, group.m:]] = _s_angles(group, d, rotation,
                                                           joints[idx][:, group.columns[:, group.m:]])
        frame = np.zeros((idx.size, 4, 4))
        frame[:, :3, :3], frame[:, :3, 3], frame[:, 3, 3] = rotation, position, 1.0
        closed = _closure_norm(got, frame, offsets) <= tol
        if not closed.all():
            again = np.flatnonzero(~closed)
            got[again], frame[again], closed[again] = _newton(got[again], frame[again], offsets, tol, _NEWTON_STEPS)
            again = again[closed[again]]
            if again.size:
                got[again], frame[again] = _closure_refine(got[again], frame[again], offsets)
        out[idx], poses[idx] = got, frame
        ok[idx[~closed]] = False
    out[~ok], poses[~ok] = np.nan, np.nan
    return out, poses, ok


def _fk_block(model, joints, platform, offsets, target, max_step, tol):
    """_pose_solve where the mechanism fits the pose formulation, else _solve_block.

    In the pose formulation a configuration that fails is retried from the nearest
    configuration of the block that closed (of up to _FK_POOL of them, spread over the
    block), when that is nearer than its start (the
    straight path from a far start may leave the workspace on the way to a target
    inside it; near a fold of the actuated map Newton needs short steps: steps of at
    most ``max_step / 16``), up to _FK_RETRIES times."""
    if model is None:
        return _solve_block(joints, platform, offsets, target, max_step, tol)
    got, got_platform, ok = _pose_solve(model, joints, platform, offsets, target, max_step, tol)
    start = joints[:, _ACTUATED_COLUMNS].copy()
    for _ in range(_FK_RETRIES):
        bad, good = np.flatnonzero(~ok), np.flatnonzero(ok)
        if bad.size == 0 or good.size == 0:
            break
        if good.size > _FK_POOL:  # bounds the nearest-neighbour search (rows in order of distance from home)
            good = good[np.unique(np.linspace(0, good.size - 1, _FK_POOL).astype(int))]
        near = good[_nearest(target[good], target[bad])]
        closer = np.sum((target[near] - target[bad]) ** 2, axis=1) < np.sum((start[bad] - target[bad]) ** 2, axis=1)
        retry, near = bad[closer], near[closer]
        if retry.size == 0:
            break
        start[retry] = target[near]
        got[retry], got_platform[retry], ok[retry] = _pose_solve(model, got[near], got_platform[near], offsets,
                                                                 target[retry], max_step / 16.0, tol)
    return got, got_platform, ok


#: forward_kinematics' start for the last deviations and tol it was called with: (key, value) (see _fk_start).
