"""The numba backend of forward_kinematics, part 1: the pose formulation (_pose_solve) of one
configuration at a time, packed model, linear solves, Newton on the S centres, S angles, closure norm.

Embedded verbatim, below the marker line, into every generated mechanism module that needs it;
the imports above the marker name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import _JOINT_SLOTS, _LIMB_JOINTS, _LINK_TABLES, _MOUNTING
from symcal.runtime.numba_backend import _jit_inline, _jit_plain
from symcal.runtime.closure import _link

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

# --------------------------------------------------------------------------------------
# Compiled backend (numba): forward_kinematics in the pose formulation per configuration
# --------------------------------------------------------------------------------------
# The numba functions below do for one configuration at a time what _pose_solve does
# for a block: the same adaptive continuation along the straight line of the actuated
# joints (_pose_continue), the same damped Newton on the S centres with the same
# halvings and det-sign test (_pose_newton), the S angles in closed form (_s_angles)
# and the full closure as the test (_closure_norm); rows whose full closure is above
# tol (errors: the S axes need not meet) are finished by Newton on the full closure
# (_newton), also per configuration.  Linear systems by Gaussian elimination with
# partial pivoting (no LAPACK).  Every closed row ends with one more Newton step after
# ``tol`` (_nb_refine as _pose_refine; in _nb_polish as _closure_refine), so the answers
# are the numpy code's to rounding (the root, not some point within tol).  The
# nearest-start search (_nearest) is compiled too (an exact pruned scan).  Mechanisms
# whose legs do not all end in an S keep the numpy forward kinematics (with the
# compiled _nearest).


#: Entries of _pose_rows' table of start signs (a power of two).
_NB_SIGN_TABLE = 1024
#: Integer columns of _pose_pack's per-limb table.
_PK_M, _PK_N, _PK_NFREE, _PK_FREE, _PK_NACT, _PK_ACT, _PK_INPUT = 0, 1, 2, 3, 5, 6, 8


#: _pose_pack's last result: (model, offsets as bytes, packed) (see _pose_packed).
_POSE_PACKED = None


def _pose_packed(model, offsets):
    """_pose_pack(model, offsets), computed once for the model and deviations of the last
    call (forward_kinematics packs the same model for every block and every retry); the
    same arrays as packing them every call (only read: writeable, as the compiled
    functions' one signature takes them)."""
    global _POSE_PACKED
    key = b"".join(table.tobytes() for table in offsets)
    cached = _POSE_PACKED  # one read: another thread may replace it
    if cached is not None and cached[0] is model and cached[1] == key:
        return cached[2]
    packed = _pose_pack(model, offsets)
    _POSE_PACKED = (model, key, packed)
    return packed


def _pose_pack(model, offsets):
    """The pose model (limbs in the order of its groups) as flat arrays for _pose_rows."""
    order = [i for group in model for i in group.limbs]
    count, widest = len(order), max(_LIMB_JOINTS[i][1] - _LIMB_JOINTS[i][0] for i in order)
    bounds = np.zeros((len(model), 2), dtype=np.int64)
    meta = np.zeros((count, 10), dtype=np.int64)
    columns = np.zeros((count, widest), dtype=np.int64)
    slots = np.zeros((count, widest), dtype=np.int64)
    points, directions = np.zeros((count, widest, 3)), np.zeros((count, widest, 3))
    centre, local, xc = np.zeros((count, 3)), np.zeros((count, 3)), np.zeros((count, 3))
    rot_home_t, home = np.zeros((count, 3, 3)), np.zeros((count, widest))
    tables, mounting = np.zeros((count, widest + 2, 5)), np.zeros((count, 4, 4))
    trig = np.zeros((count, widest + 2, 6))
    head = np.zeros((count, 4, 4))  # the mounting times the first (constant) link
    k = 0
    for g, group in enumerate(model):
        bounds[g] = (k, k + len(group.limbs))
        for li, i in enumerate(group.limbs):
            n = _LIMB_JOINTS[i][1] - _LIMB_JOINTS[i][0]
            meta[k, _PK_M], meta[k, _PK_N] = group.m, n
            meta[k, _PK_NFREE], meta[k, _PK_NACT] = len(group.free), len(group.actuated)
            meta[k, _PK_FREE:_PK_FREE + len(group.free)] = group.free
            meta[k, _PK_ACT:_PK_ACT + len(group.actuated)] = group.actuated
            meta[k, _PK_INPUT:_PK_INPUT + len(group.actuated)] = group.inputs[li]
            columns[k, :n], slots[k, :n] = group.columns[li], _JOINT_SLOTS[i]
            points[k, :n], directions[k, :n] = group.points[li], group.directions[li]
            centre[k], local[k], xc[k] = group.centre_home[li], group.local[li], group.xc[li]
            rot_home_t[k] = group.rot_home_t[li]
            home[k, :n] = group.home[li]
            tables[k, :n + 2] = _LINK_TABLES[i] + offsets[i]
            theta, alpha, beta = tables[k, :n + 2, 0], tables[k, :n + 2, 3], tables[k, :n + 2, 4]
            trig[k, :n + 2] = np.stack([np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha), np.cos(beta),
                                        np.sin(beta)], axis=1)
            mounting[k] = _MOUNTING[i]
            head[k] = _MOUNTING[i] @ _link(tables[k, :1])[0]
            k += 1
    return (bounds, meta, columns, slots, points, directions, centre, local, xc, rot_home_t, home, tables, mounting,
            trig, head)


@_jit_inline
def _nb_axis_rotation(w0, w1, w2, angle, out):
    """``out = I + sin(angle) [w]x + (1 - cos(angle)) [w]x^2`` (as _rodrigues)."""
    s, c = np.sin(angle), 1.0 - np.cos(angle)
    k01, k02, k12, k10, k20, k21 = -w2, w1, -w0, w2, -w1, w0
    out[0, 0] = 1.0 + c * (k01 * k10 + k02 * k20)
    out[0, 1] = s * k01 + c * (k02 * k21)
    out[0, 2] = s * k02 + c * (k01 * k12)
    out[1, 0] = s * k10 + c * (k12 * k20)
    out[1, 1] = 1.0 + c * (k10 * k01 + k12 * k21)
    out[1, 2] = s * k12 + c * (k10 * k02)
    out[2, 0] = s * k20 + c * (k21 * k10)
    out[2, 1] = s * k21 + c * (k20 * k01)
    out[2, 2] = 1.0 + c * (k20 * k02 + k21 * k12)


@_jit_inline
def _nb_positioning(meta, slots, points, directions, centre_home, l, delta, rot, centre, axes_w, axes_p, turn, tmp):
    """S centre (centre) of limb l at displacements delta[l] (as _positioning), the
    positioning joints' axes there (axes_w, axes_p) and their rotation (rot; False
    returned when they are all P)."""
    has_rot = False
    sx, sy, sz = 0.0, 0.0, 0.0
    for j in range(meta[l, _PK_M]):
        w0, w1, w2 = directions[l, j, 0], directions[l, j, 1], directions[l, j, 2]
        p0, p1, p2 = points[l, j, 0], points[l, j, 1], points[l, j, 2]
        if has_rot:
            for i in range(3):
                axes_w[j, i] = rot[i, 0] * w0 + rot[i, 1] * w1 + rot[i, 2] * w2
            axes_p[j, 0] = rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2 + sx
            axes_p[j, 1] = rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2 + sy
            axes_p[j, 2] = rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2 + sz
        else:
            axes_w[j, 0], axes_w[j, 1], axes_w[j, 2] = w0, w1, w2
            axes_p[j, 0], axes_p[j, 1], axes_p[j, 2] = p0 + sx, p1 + sy, p2 + sz
        if slots[l, j] == 0:
            _nb_axis_rotation(w0, w1, w2, delta[l, j], turn)
            m0 = p0 - (turn[0, 0] * p0 + turn[0, 1] * p1 + turn[0, 2] * p2)
            m1 = p1 - (turn[1, 0] * p0 + turn[1, 1] * p1 + turn[1, 2] * p2)
            m2 = p2 - (turn[2, 0] * p0 + turn[2, 1] * p1 + turn[2, 2] * p2)
            if has_rot:
                sx += rot[0, 0] * m0 + rot[0, 1] * m1 + rot[0, 2] * m2
                sy += rot[1, 0] * m0 + rot[1, 1] * m1 + rot[1, 2] * m2
                sz += rot[2, 0] * m0 + rot[2, 1] * m1 + rot[2, 2] * m2
                for i in range(3):
                    for k in range(3):
                        tmp[i, k] = rot[i, 0] * turn[0, k] + rot[i, 1] * turn[1, k] + rot[i, 2] * turn[2, k]
                for i in range(3):
                    for k in range(3):
                        rot[i, k] = tmp[i, k]
            else:
                sx, sy, sz = sx + m0, sy + m1, sz + m2
                for i in range(3):
                    for k in range(3):
                        rot[i, k] = turn[i, k]
                has_rot = True
        else:
            sx += axes_w[j, 0] * delta[l, j]
            sy += axes_w[j, 1] * delta[l, j]
            sz += axes_w[j, 2] * delta[l, j]
    c0, c1, c2 = centre_home[l, 0], centre_home[l, 1], centre_home[l, 2]
    if has_rot:
        centre[0] = rot[0, 0] * c0 + rot[0, 1] * c1 + rot[0, 2] * c2 + sx
        centre[1] = rot[1, 0] * c0 + rot[1, 1] * c1 + rot[1, 2] * c2 + sy
        centre[2] = rot[2, 0] * c0 + rot[2, 1] * c1 + rot[2, 2] * c2 + sz
    else:
        centre[0], centre[1], centre[2] = c0 + sx, c1 + sy, c2 + sz
    return has_rot


@_jit_plain
def _nb_system(pk, position, rotation, delta, matrix, rhs, arms, res, vel, ws3, ws33a, ws33b, ws33c, axes_w, axes_p,
               limit):
    """_pose_system for one configuration: fills M (6, 6), the right side (6,), per limb
    the arm c - p, the residual r and the free joints' velocities; returns |r|.  M and
    the right side only where |r| < ``limit`` (a trial that does not decrease the norm
    is rejected: its M is not used)."""
    bounds, meta, slots, points, directions, centre_home, local = pk[0], pk[1], pk[3], pk[4], pk[5], pk[6], pk[7]
    square = 0.0
    centre = ws3
    for l in range(meta.shape[0]):
        _nb_positioning(meta, slots, points, directions, centre_home, l, delta, ws33a, centre, axes_w, axes_p, ws33b,
                        ws33c)
        q0, q1, q2 = local[l, 0], local[l, 1], local[l, 2]
        for i in range(3):
            arms[l, i] = rotation[i, 0] * q0 + rotation[i, 1] * q1 + rotation[i, 2] * q2
            res[l, i] = centre[i] - position[i] - arms[l, i]
            square += res[l, i] * res[l, i]
        for f in range(meta[l, _PK_NFREE]):
            j = meta[l, _PK_FREE + f]
            if slots[l, j] == 0:
                a0, a1, a2 = axes_w[j, 0], axes_w[j, 1], axes_w[j, 2]
                b0, b1, b2 = centre[0] - axes_p[j, 0], centre[1] - axes_p[j, 1], centre[2] - axes_p[j, 2]
                vel[l, f, 0], vel[l, f, 1], vel[l, f, 2] = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
            else:
                vel[l, f, 0], vel[l, f, 1], vel[l, f, 2] = axes_w[j, 0], axes_w[j, 1], axes_w[j, 2]
    if not np.sqrt(square) < limit:
        return np.sqrt(square)
    row = 0  # rows in the order of _pose_system: group, normal, limb
    for g in range(bounds.shape[0]):
        first, stop = bounds[g, 0], bounds[g, 1]
        for c in range(1 if meta[first, _PK_NFREE] == 2 else 2):
            for l in range(first, stop):
                if meta[l, _PK_NFREE] == 2:
                    a0, a1, a2 = vel[l, 0, 0], vel[l, 0, 1], vel[l, 0, 2]
                    b0, b1, b2 = vel[l, 1, 0], vel[l, 1, 1], vel[l, 1, 2]
                    n0, n1, n2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
                    size = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
                    n0, n1, n2 = n0 / size, n1 / size, n2 / size
                else:
                    v0, v1, v2 = vel[l, 0, 0], vel[l, 0, 1], vel[l, 0, 2]
                    size = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
                    u0, u1, u2 = v0 / size, v1 / size, v2 / size
                    # first = unit(u x e_k), k the first index of the smallest |u_k|
                    if abs(u1) < abs(u0) and abs(u1) <= abs(u2):
                        f0, f1, f2 = -u2, 0.0, u0
                    elif abs(u2) < abs(u0) and abs(u2) < abs(u1):
                        f0, f1, f2 = u1, -u0, 0.0
                    else:
                        f0, f1, f2 = 0.0, u2, -u1
                    size = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
                    f0, f1, f2 = f0 / size, f1 / size, f2 / size
                    if c == 0:
                        n0, n1, n2 = f0, f1, f2
                    else:
                        n0, n1, n2 = u1 * f2 - u2 * f1, u2 * f0 - u0 * f2, u0 * f1 - u1 * f0
                a0, a1, a2 = arms[l, 0], arms[l, 1], arms[l, 2]
                matrix[row, 0], matrix[row, 1], matrix[row, 2] = n0, n1, n2
                matrix[row, 3] = a1 * n2 - a2 * n1
                matrix[row, 4] = a2 * n0 - a0 * n2
                matrix[row, 5] = a0 * n1 - a1 * n0
                rhs[row] = n0 * res[l, 0] + n1 * res[l, 1] + n2 * res[l, 2]
                row += 1
    return np.sqrt(square)


@_jit_inline
def _nb_solve(matrix, rhs, x, work):
    """``matrix x = rhs`` (n x n; ``work`` (n, n + 1)) by Gaussian elimination with
    partial pivoting (matrix kept); returns det (0.0 and x NaN where singular: a zero
    or NaN pivot)."""
    n = matrix.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = matrix[i, j]
        work[i, n] = rhs[i]
    det = 1.0
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(work[i, k]) > abs(work[p, k]):
                p = i
        if not work[p, k] != 0.0:  # zero or NaN pivot
            for i in range(n):
                x[i] = np.nan
            return 0.0
        if p != k:
            for j in range(k, n + 1):
                work[k, j], work[p, j] = work[p, j], work[k, j]
            det = -det
        det *= work[k, k]
        for i in range(k + 1, n):
            f = work[i, k] / work[k, k]
            for j in range(k + 1, n + 1):
                work[i, j] -= f * work[k, j]
    for i in range(n - 1, -1, -1):
        s = work[i, n]
        for j in range(i + 1, n):
            s -= work[i, j] * x[j]
        x[i] = s / work[i, i]
    return det


@_jit_inline
def _nb_step(meta, matrix, rhs, arms, res, vel, twist, steps, work):
    """_pose_step for one configuration: the platform twist and the free joints' steps;
    returns (False where M is singular or the step is not finite, det M)."""
    det = _nb_solve(matrix, rhs, twist, work)
    if det == 0.0:
        return False, det
    for i in range(6):
        if not np.isfinite(twist[i]):
            return False, det
    for l in range(arms.shape[0]):
        a0, a1, a2 = arms[l, 0], arms[l, 1], arms[l, 2]
        r0 = twist[0] + (twist[4] * a2 - twist[5] * a1) - res[l, 0]
        r1 = twist[1] + (twist[5] * a0 - twist[3] * a2) - res[l, 1]
        r2 = twist[2] + (twist[3] * a1 - twist[4] * a0) - res[l, 2]
        u0, u1, u2 = vel[l, 0, 0], vel[l, 0, 1], vel[l, 0, 2]
        uu = u0 * u0 + u1 * u1 + u2 * u2
        ur = u0 * r0 + u1 * r1 + u2 * r2
        if meta[l, _PK_NFREE] == 1:
            steps[l, 0] = ur / uu
        else:
            v0, v1, v2 = vel[l, 1, 0], vel[l, 1, 1], vel[l, 1, 2]
            uv = u0 * v0 + u1 * v1 + u2 * v2
            vv = v0 * v0 + v1 * v1 + v2 * v2
            vr = v0 * r0 + v1 * r1 + v2 * r2
            det2 = uu * vv - uv * uv
            steps[l, 0] = (vv * ur - uv * vr) / det2
            steps[l, 1] = (uu * vr - uv * ur) / det2
    return True, det


@_jit_plain
def _nb_sign(matrix, zero, x, work):
    """The sign of det M (6, 6) (``zero`` (6,) zeros, ``x`` (6,) and ``work`` scratch)."""
    det = _nb_solve(matrix, zero, x, work)
    return 1.0 if det > 0.0 else (-1.0 if det < 0.0 else 0.0)


@_jit_inline
def _nb_trial(pk, position, rotation, delta, scale, ws):
    """The trial state ``(t_pos, t_rot, t_delta)`` of ws: the state moved by ``scale``
    times the step (twist, steps) of ws (as _pose_newton's trial)."""
    meta = pk[1]
    twist, steps, t_pos, t_rot, t_delta, turn, w = ws[5], ws[6], ws[12], ws[13], ws[14], ws[15], ws[23]
    for i in range(3):
        t_pos[i] = position[i] + scale * twist[i]
        w[i] = scale * twist[3 + i]
    angle = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if angle > 0.0:
        for i in range(3):
            w[i] /= angle
    _nb_axis_rotation(w[0], w[1], w[2], angle, turn)
    for i in range(3):
        for k in range(3):
            t_rot[i, k] = turn[i, 0] * rotation[0, k] + turn[i, 1] * rotation[1, k] + turn[i, 2] * rotation[2, k]
    for l in range(meta.shape[0]):
        for j in range(delta.shape[1]):
            t_delta[l, j] = delta[l, j]
    for l in range(meta.shape[0]):
        for f in range(meta[l, _PK_NFREE]):
            t_delta[l, meta[l, _PK_FREE + f]] += scale * steps[l, f]


@_jit_plain
def _nb_newton(pk, position, rotation, delta, tol, max_iter, halvings, ws):
    """_pose_newton for one configuration, in place on (position, rotation, delta);
    returns (|r|, sign of det M, whether ws holds the step at the state: twist and
    steps, for _nb_refine).  The step is computed at every accepted state, the last
    too (its elimination gives det M)."""
    meta = pk[1]
    (matrix, rhs, arms, res, vel, twist, steps, t_matrix, t_rhs, t_arms, t_res, t_vel, t_pos, t_rot, t_delta, turn,
     work, ws3, ws33a, ws33b, ws33c, axes_w, axes_p, w) = ws
    norm = _nb_system(pk, position, rotation, delta, matrix, rhs, arms, res, vel, ws3, ws33a, ws33b, ws33c, axes_w,
                      axes_p, np.inf)
    finite, det = _nb_step(meta, matrix, rhs, arms, res, vel, twist, steps, work)
    scale = 1.0
    active = np.isfinite(norm) and norm > tol and finite
    for iteration in range(max_iter):
        if not active:
            break
        _nb_trial(pk, position, rotation, delta, scale, ws)
        t_norm = _nb_system(pk, t_pos, t_rot, t_delta, t_matrix, t_rhs, t_arms, t_res, t_vel, ws3, ws33a, ws33b,
                            ws33c, axes_w, axes_p, norm)
        if t_norm < norm:
            for i in range(3):
                position[i] = t_pos[i]
                for k in range(3):
                    rotation[i, k] = t_rot[i, k]
            for l in range(meta.shape[0]):
                for j in range(delta.shape[1]):
                    delta[l, j] = t_delta[l, j]
            norm, scale = t_norm, 1.0
            if t_norm > tol and iteration == max_iter - 1:
                break  # failed: the sign and the step are not used
            finite, det = _nb_step(meta, t_matrix, t_rhs, t_arms, t_res, t_vel, twist, steps, work)
            active = finite and t_norm > tol
        else:
            scale *= 0.5
            if scale < 0.5 ** halvings:
                active = False
    return norm, 1.0 if det > 0.0 else (-1.0 if det < 0.0 else 0.0), finite


@_jit_plain
def _nb_refine(pk, position, rotation, delta, norm, fresh, ws):
    """_pose_refine for one converged configuration, in place on (position, rotation,
    delta) of residual norm ``norm``: one more full step, kept where it decreases the
    norm; the step is the one in ws (from _nb_newton), or computed at the state where
    ``fresh``."""
    meta = pk[1]
    (matrix, rhs, arms, res, vel, twist, steps, t_matrix, t_rhs, t_arms, t_res, t_vel, t_pos, t_rot, t_delta, turn,
     work, ws3, ws33a, ws33b, ws33c, axes_w, axes_p, w) = ws
    if fresh:
        norm = _nb_system(pk, position, rotation, delta, matrix, rhs, arms, res, vel, ws3, ws33a, ws33b, ws33c, axes_w,
                          axes_p, np.inf)
        finite, _ = _nb_step(meta, matrix, rhs, arms, res, vel, twist, steps, work)
        if not finite:
            return
    _nb_trial(pk, position, rotation, delta, 1.0, ws)
    t_norm = _nb_system(pk, t_pos, t_rot, t_delta, t_matrix, t_rhs, t_arms, t_res, t_vel, ws3, ws33a, ws33b, ws33c,
                        axes_w, axes_p, 0.0)
    if t_norm < norm:
        for i in range(3):
            position[i] = t_pos[i]
            for k in range(3):
                rotation[i, k] = t_rot[i, k]
        for l in range(meta.shape[0]):
            for j in range(delta.shape[1]):
                delta[l, j] = t_delta[l, j]


@_jit_plain
def _nb_angle(w, x, y):
    """Subproblem 1 (as _angles): the angle rotating x to y about unit w."""
    xw = x[0] * w[0] + x[1] * w[1] + x[2] * w[2]
    yw = y[0] * w[0] + y[1] * w[1] + y[2] * w[2]
    a0, a1, a2 = x[0] - xw * w[0], x[1] - xw * w[1], x[2] - xw * w[2]
    b0, b1, b2 = y[0] - yw * w[0], y[1] - yw * w[1], y[2] - yw * w[2]
    c0, c1, c2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    return np.arctan2(w[0] * c0 + w[1] * c1 + w[2] * c2, a0 * b0 + a1 * b1 + a2 * b2)


@_jit_plain
def _nb_turn(w, angle, x, out):
    """``out = Rot(w, angle) x`` (as _turn)."""
    c, s = np.cos(angle), np.sin(angle)
    xw = x[0] * w[0] + x[1] * w[1] + x[2] * w[2]
    c0, c1, c2 = w[1] * x[2] - w[2] * x[1], w[2] * x[0] - w[0] * x[2], w[0] * x[1] - w[1] * x[0]
    out[0] = c * x[0] + s * c0 + (1.0 - c) * xw * w[0]
    out[1] = c * x[1] + s * c1 + (1.0 - c) * xw * w[1]
    out[2] = c * x[2] + s * c2 + (1.0 - c) * xw * w[2]


@_jit_plain
def _nb_s_angles(pk, l, delta, rotation, reference, out, ws):
    """_s_angles for limb l of one configuration: the S joint values (out, 3) nearest
    ``reference`` (3,)."""
    meta, slots, points, directions, centre_home = pk[1], pk[3], pk[4], pk[5], pk[6]
    xc, rot_home_t, home = pk[8], pk[9], pk[10]
    ws3, rot, turn, tmp, axes_w, axes_p, rs, y, x, z, v1, v2 = ws
    has_rot = _nb_positioning(meta, slots, points, directions, centre_home, l, delta, rot, ws3, axes_w, axes_p, turn,
                              tmp)
    h = rot_home_t[l]
    for i in range(3):
        for k in range(3):
            tmp[i, k] = rotation[i, 0] * h[0, k] + rotation[i, 1] * h[1, k] + rotation[i, 2] * h[2, k]
    if has_rot:
        for i in range(3):
            for k in range(3):
                rs[i, k] = rot[0, i] * tmp[0, k] + rot[1, i] * tmp[1, k] + rot[2, i] * tmp[2, k]
    else:
        for i in range(3):
            for k in range(3):
                rs[i, k] = tmp[i, k]
    m = meta[l, _PK_M]
    wa, wb, wc, e = directions[l, m], directions[l, m + 1], directions[l, m + 2], xc[l]
    for i in range(3):
        y[i] = rs[i, 0] * wc[0] + rs[i, 1] * wc[1] + rs[i, 2] * wc[2]
        x[i] = rs[i, 0] * e[0] + rs[i, 1] * e[1] + rs[i, 2] * e[2]
    c12 = wa[0] * wb[0] + wa[1] * wb[1] + wa[2] * wb[2]
    cr0, cr1, cr2 = wa[1] * wb[2] - wa[2] * wb[1], wa[2] * wb[0] - wa[0] * wb[2], wa[0] * wb[1] - wa[1] * wb[0]
    den = c12 * c12 - 1.0
    ya = y[0] * wa[0] + y[1] * wa[1] + y[2] * wa[2]
    cb = wc[0] * wb[0] + wc[1] * wb[1] + wc[2] * wb[2]
    alpha = (c12 * cb - ya) / den
    beta = (c12 * ya - cb) / den
    cc = wc[0] * wc[0] + wc[1] * wc[1] + wc[2] * wc[2]
    gamma = np.sqrt(max((cc - alpha ** 2 - beta ** 2 - 2.0 * alpha * beta * c12) / (cr0 * cr0 + cr1 * cr1 + cr2 * cr2),
                        0.0))
    cost = np.inf
    for branch in range(2):
        sign = 1.0 if branch == 0 else -1.0
        z[0] = alpha * wa[0] + beta * wb[0] + sign * gamma * cr0
        z[1] = alpha * wa[1] + beta * wb[1] + sign * gamma * cr1
        z[2] = alpha * wa[2] + beta * wb[2] + sign * gamma * cr2
        ta = _nb_angle(wa, z, y)
        tb = _nb_angle(wb, wc, z)
        _nb_turn(wa, -ta, x, v1)
        _nb_turn(wb, -tb, v1, v2)
        tc = _nb_angle(wc, e, v2)
        d0 = np.remainder(home[l, m] + ta - reference[0] + np.pi, 2.0 * np.pi) - np.pi
        d1 = np.remainder(home[l, m + 1] + tb - reference[1] + np.pi, 2.0 * np.pi) - np.pi
        d2 = np.remainder(home[l, m + 2] + tc - reference[2] + np.pi, 2.0 * np.pi) - np.pi
        c = d0 * d0 + d1 * d1 + d2 * d2
        if not np.isfinite(c):
            c = np.inf
        if branch == 0 or c < cost:
            out[0], out[1], out[2] = reference[0] + d0, reference[1] + d1, reference[2] + d2
            if branch == 0:
                cost = c


@_jit_inline
def _nb_link_into(values, trig, q, slot, frame, tmp):
    """``frame = frame @ link(values + q e_slot)`` (Eq. 1, as _link), in place; ``trig``
    holds cos and sin of the table's theta, alpha and beta."""
    d, a = values[1], values[2]
    ct, st, ca, sa, cb, sb = trig[0], trig[1], trig[2], trig[3], trig[4], trig[5]
    if slot == 0:
        ct, st = np.cos(values[0] + q), np.sin(values[0] + q)
    elif slot == 1:
        d += q
    l00, l10, l20 = cb * ct - sb * st * sa, cb * st + sb * ct * sa, -sb * ca
    l01, l11, l21 = -st * ca, ct * ca, sa
    l02, l12, l22 = sb * ct + cb * st * sa, sb * st - cb * ct * sa, cb * ca
    l03, l13, l23 = a * ct, a * st, d
    for i in range(3):
        f0, f1, f2, f3 = frame[i, 0], frame[i, 1], frame[i, 2], frame[i, 3]
        tmp[i, 0] = f0 * l00 + f1 * l10 + f2 * l20
        tmp[i, 1] = f0 * l01 + f1 * l11 + f2 * l21
        tmp[i, 2] = f0 * l02 + f1 * l12 + f2 * l22
        tmp[i, 3] = f0 * l03 + f1 * l13 + f2 * l23 + f3
    for i in range(3):
        for k in range(4):
            frame[i, k] = tmp[i, k]


@_jit_plain
def _nb_closure_norm(pk, joints, position, rotation, frame, tmp):
    """_closure_norm of one configuration (joints (n_joints,), platform position and
    rotation)."""
    meta, columns, slots, tables, trig, head = pk[1], pk[2], pk[3], pk[11], pk[13], pk[14]
    square = 0.0
    for l in range(meta.shape[0]):
        n = meta[l, _PK_N]
        for i in range(4):
            for k in range(4):
                frame[i, k] = head[l, i, k]
        for j in range(1, n + 1):
            _nb_link_into(tables[l, j], trig[l, j], joints[columns[l, j - 1]], slots[l, j - 1], frame, tmp)
        _nb_link_into(tables[l, n + 1], trig[l, n + 1], 0.0, -1, frame, tmp)
        for i in range(3):
            g = frame[i, 3] - position[i]
            square += g * g
        # vee((E - E^T) / 2) of E = R_end R^T
        e01 = frame[0, 0] * rotation[1, 0] + frame[0, 1] * rotation[1, 1] + frame[0, 2] * rotation[1, 2]
        e10 = frame[1, 0] * rotation[0, 0] + frame[1, 1] * rotation[0, 1] + frame[1, 2] * rotation[0, 2]
        e02 = frame[0, 0] * rotation[2, 0] + frame[0, 1] * rotation[2, 1] + frame[0, 2] * rotation[2, 2]
        e20 = frame[2, 0] * rotation[0, 0] + frame[2, 1] * rotation[0, 1] + frame[2, 2] * rotation[0, 2]
        e12 = frame[1, 0] * rotation[2, 0] + frame[1, 1] * rotation[2, 1] + frame[1, 2] * rotation[2, 2]
        e21 = frame[2, 0] * rotation[1, 0] + frame[2, 1] * rotation[1, 1] + frame[2, 2] * rotation[1, 2]
        t0, t1, t2 = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
        square += t0 * t0 + t1 * t1 + t2 * t2
    return np.sqrt(square)
