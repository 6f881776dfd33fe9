"""The numba backend of forward_kinematics, part 2: the compiled loop over configurations
(_pose_rows), the full-closure polish (_nb_polish) and the nearest-start search (_nb_nearest); the
replacements _numba_pose_solve and _numba_nearest of the numpy _pose_solve and _nearest.

Embedded verbatim, below the marker line, into every generated mechanism module that needs it;
the imports above the marker name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import _ACTUATED_COLUMNS, _PASSIVE_COLUMNS, _UNKNOWN_INDEX
from symcal.runtime.closure import _HALVINGS, _NEWTON_STEPS, _POSE_SPLITS, _POSE_STEPS
from symcal.runtime.numba_pose import (
    _NB_SIGN_TABLE, _PK_ACT, _PK_INPUT, _PK_M, _PK_N, _PK_NACT, _nb_axis_rotation, _nb_closure_norm, _nb_link_into,
    _nb_newton, _nb_refine, _nb_s_angles, _nb_sign, _nb_solve, _nb_system, _pose_packed,
)
from symcal.runtime.numba_backend import _jit, _jit_plain, _nb_call

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

# Longer than 80 lines: one compiled loop over the configurations (split, its per-row state would
# cross numba calls); the steps it calls are the functions above.
@_jit
def _pose_rows(pk, actuated_columns, joints, platform, target, max_step, tol, newton_steps, splits, halvings,
               out_joints, out_frames, joint_bits, platform_bits):
    """_pose_solve per configuration: from the closed start (joints (B, n_joints),
    platform (B, 4, 4)) the continuation to ``target`` (B, #actuated) in the pose
    formulation (as _pose_continue), then the S angles and the full closure.  Writes
    out_joints / out_frames (NaN rows where not reached); returns per row 0 (failed),
    1 (closed) or 2 (reached, but the full closure is above tol: to be finished by
    _newton).  ``joint_bits``, ``platform_bits``: joints and platform viewed as int64:
    the sign of det M at a start is computed once for the rows with bitwise the same
    start (rows started from the same solved configuration; a small table by a hash
    of the start position)."""
    meta, columns = pk[1], pk[2]
    home = pk[10]
    batch = joints.shape[0]
    limbs, widest = meta.shape[0], columns.shape[1]
    status = np.zeros(batch, dtype=np.int8)
    ws = (np.empty((6, 6)), np.empty(6), np.empty((limbs, 3)), np.empty((limbs, 3)), np.empty((limbs, 2, 3)),
          np.empty(6), np.empty((limbs, 2)), np.empty((6, 6)), np.empty(6), np.empty((limbs, 3)), np.empty((limbs, 3)),
          np.empty((limbs, 2, 3)), np.empty(3), np.empty((3, 3)), np.empty((limbs, widest)), np.empty((3, 3)),
          np.empty((6, 7)), np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((widest, 3)),
          np.empty((widest, 3)), np.empty(3))
    ws_s = (np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((widest, 3)),
            np.empty((widest, 3)), np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3))
    matrix, work, zero, x6 = np.empty((6, 6)), np.empty((6, 7)), np.zeros(6), np.empty(6)
    scratch = (np.empty(6), np.empty((limbs, 3)), np.empty((limbs, 3)), np.empty((limbs, 2, 3)))
    position, rotation, delta = np.empty(3), np.empty((3, 3)), np.empty((limbs, widest))
    pos, rot, moved = np.empty(3), np.empty((3, 3)), np.empty((limbs, widest))
    start, reference, angles = np.empty(target.shape[1]), np.empty(3), np.empty(3)
    frame, tmp = np.empty((4, 4)), np.empty((3, 4))
    seen_row, seen_sign = np.full(_NB_SIGN_TABLE, -1, dtype=np.int64), np.zeros(_NB_SIGN_TABLE)
    for b in range(batch):
        for i in range(joints.shape[1]):
            out_joints[b, i] = np.nan
        for i in range(4):
            for k in range(4):
                out_frames[b, i, k] = np.nan
        for i in range(3):
            position[i] = platform[b, i, 3]
            for k in range(3):
                rotation[i, k] = platform[b, i, k]
        for l in range(limbs):
            for j in range(meta[l, _PK_M]):
                delta[l, j] = joints[b, columns[l, j]] - home[l, j]
        for k in range(target.shape[1]):
            start[k] = joints[b, actuated_columns[k]]
        key = platform_bits[b, 0, 3] ^ (platform_bits[b, 1, 3] >> 7) ^ (platform_bits[b, 2, 3] >> 13)
        slot = (key ^ (key >> 29)) & (_NB_SIGN_TABLE - 1)
        r = seen_row[slot]
        same = r >= 0
        if same:
            for i in range(joints.shape[1]):
                if joint_bits[r, i] != joint_bits[b, i]:
                    same = False
                    break
        if same:
            for i in range(4):
                for k in range(4):
                    if platform_bits[r, i, k] != platform_bits[b, i, k]:
                        same = False
        if same:
            sign = seen_sign[slot]
        else:
            _nb_system(pk, position, rotation, delta, matrix, scratch[0], scratch[1], scratch[2], scratch[3], ws[17],
                       ws[18], ws[19], ws[20], ws[21], ws[22], np.inf)
            sign = _nb_sign(matrix, zero, x6, work)
            seen_row[slot], seen_sign[slot] = b, sign
        if sign == 0.0:
            continue
        span = 0.0
        for k in range(target.shape[1]):
            span = max(span, abs(target[b, k] - start[k]))
        reached = span == 0.0
        fresh, final = True, 0.0  # fresh: no step at the final state in ws (for _nb_refine); its norm
        if not reached:
            largest = max_step / span
            done, size, failed = 0.0, min(largest, 1.0), False
            while True:
                fraction = min(done + size, 1.0)
                pos[:] = position
                rot[:, :] = rotation
                moved[:, :] = delta
                for l in range(limbs):
                    for k in range(meta[l, _PK_NACT]):
                        j, c = meta[l, _PK_ACT + k], meta[l, _PK_INPUT + k]
                        moved[l, j] = start[c] + fraction * (target[b, c] - start[c]) - home[l, j]
                norm, new_sign, finite = _nb_newton(pk, pos, rot, moved, tol, newton_steps, halvings, ws)
                if norm <= tol and new_sign == sign:
                    position[:] = pos
                    rotation[:, :] = rot
                    delta[:, :] = moved
                    done = fraction
                    fresh, final = not finite, norm
                    if not failed:
                        size = min(2.0 * size, largest)
                    if done >= 1.0:
                        reached = True
                        break
                else:
                    size *= 0.5
                    failed = True
                    if size < largest * 0.5 ** splits:
                        break
        if not reached:
            continue
        _nb_refine(pk, position, rotation, delta, final, fresh, ws)
        for l in range(limbs):
            m = meta[l, _PK_M]
            for j in range(m):
                out_joints[b, columns[l, j]] = home[l, j] + delta[l, j]
            for k in range(3):
                reference[k] = joints[b, columns[l, m + k]]
            _nb_s_angles(pk, l, delta, rotation, reference, angles, ws_s)
            for k in range(3):
                out_joints[b, columns[l, m + k]] = angles[k]
        for i in range(3):
            for k in range(3):
                out_frames[b, i, k] = rotation[i, k]
            out_frames[b, i, 3] = position[i]
            out_frames[b, 3, i] = 0.0
        out_frames[b, 3, 3] = 1.0
        closure = _nb_closure_norm(pk, out_joints[b], position, rotation, frame, tmp)
        status[b] = 1 if closure <= tol else 2
    return status


def _numba_pose_solve(model, joints, platform, offsets, target, max_step, tol):
    """_pose_solve on the numba backend (same arguments and result): _pose_rows per
    configuration; rows whose full closure is above tol are finished by _nb_polish
    (_newton per configuration), as _pose_solve finishes them by _newton."""
    out, poses = np.empty(joints.shape), np.empty(platform.shape)  # _pose_rows writes every row
    packed = _pose_packed(model, offsets)
    joints, platform = np.ascontiguousarray(joints, dtype=float), np.ascontiguousarray(platform, dtype=float)
    target = np.ascontiguousarray(target, dtype=float)
    arguments = (packed, _ACTUATED_COLUMNS.astype(np.int64), joints, platform, target, float(max_step), float(tol),
                 _POSE_STEPS, _POSE_SPLITS, _HALVINGS, out, poses, joints.view(np.int64), platform.view(np.int64))
    status = _nb_call("_pose_rows", *arguments)
    ok = status == 1
    again = np.flatnonzero(status == 2)
    if again.size:
        got, frame = out[again], poses[again]
        ok[again] = _nb_call("_nb_polish", packed, _UNKNOWN_INDEX, _PASSIVE_COLUMNS.astype(np.int64), got, frame,
                             float(tol), _NEWTON_STEPS, _HALVINGS)
        out[again], poses[again] = got, frame
    out[~ok], poses[~ok] = np.nan, np.nan
    return out, poses, ok


@_jit_plain
def _nb_nearest(pool, order, goal, out):
    """_nearest: per row of goal the index of the nearest row of pool (the first of
    equals).  The pool is scanned in the order of its first coordinate (``order``, a
    stable argsort), outwards from the goal's, and a side stops where the first
    coordinate's square difference alone exceeds the best distance: every distance is
    the sum of squares in the same order (a rounded sum of non-negative terms is at
    least each term), so the answer is that of comparing all rows, the first index of
    equal distances included."""
    count, width = pool.shape[0], goal.shape[1]
    for b in range(goal.shape[0]):
        best, index = np.inf, count
        g0 = goal[b, 0]
        low, high = 0, count  # the first position whose key is >= g0
        while low < high:
            middle = (low + high) // 2
            if pool[order[middle], 0] < g0:
                low = middle + 1
            else:
                high = middle
        left, right = low - 1, low
        while left >= 0 or right < count:
            for side in range(2):
                i = left if side == 0 else right
                if i < 0 or i >= count:
                    continue
                p = order[i]
                e = g0 - pool[p, 0]
                if e * e > best:
                    if side == 0:
                        left = -1
                    else:
                        right = count
                    continue
                d = 0.0
                for k in range(width):
                    e = goal[b, k] - pool[p, k]
                    d += e * e
                if d < best or (d == best and p < index):
                    best, index = d, p
                if side == 0:
                    left -= 1
                else:
                    right += 1
        out[b] = 0 if index == count else index


def _numba_nearest(pool, goal):
    """_nearest on the numba backend: per row of ``goal`` (B, #actuated) the index of the
    nearest row of ``pool`` (the first of equal distances)."""
    pool = np.ascontiguousarray(pool, dtype=float)
    out = np.empty(goal.shape[0], dtype=np.int64)
    order = np.argsort(pool[:, 0], kind="stable").astype(np.int64)
    _nb_call("_nb_nearest", pool, order, np.ascontiguousarray(goal, dtype=float), out)
    return out


@_jit_plain
def _nb_closure(pk, unknown, joints, position, rotation, residual, jac, frames, tmp):
    """_closure of one configuration: the residuals ``(p_i - p; vee_skew(R_i R^T))`` of
    every limb (in the order of the pose model) and their derivatives (rows, 6 +
    #passive) by the platform twist and the passive joints; returns the norm."""
    meta, columns, slots, tables, mounting, trig = pk[1], pk[2], pk[3], pk[11], pk[12], pk[13]
    for i in range(jac.shape[0]):
        for k in range(jac.shape[1]):
            jac[i, k] = 0.0
    square = 0.0
    for l in range(meta.shape[0]):
        n = meta[l, _PK_N]
        for i in range(4):
            for k in range(4):
                frames[0, i, k] = mounting[l, i, k]
        for j in range(n + 2):
            for i in range(4):
                for k in range(4):
                    frames[j + 1, i, k] = frames[j, i, k]
            if 1 <= j <= n:
                _nb_link_into(tables[l, j], trig[l, j], joints[columns[l, j - 1]], slots[l, j - 1], frames[j + 1], tmp)
            else:
                _nb_link_into(tables[l, j], trig[l, j], 0.0, -1, frames[j + 1], tmp)
        end = frames[n + 2]
        r0 = 6 * l
        for i in range(3):
            residual[r0 + i] = end[i, 3] - position[i]
            jac[r0 + i, i] = -1.0
        # E = R_end R^T
        e00 = end[0, 0] * rotation[0, 0] + end[0, 1] * rotation[0, 1] + end[0, 2] * rotation[0, 2]
        e01 = end[0, 0] * rotation[1, 0] + end[0, 1] * rotation[1, 1] + end[0, 2] * rotation[1, 2]
        e02 = end[0, 0] * rotation[2, 0] + end[0, 1] * rotation[2, 1] + end[0, 2] * rotation[2, 2]
        e10 = end[1, 0] * rotation[0, 0] + end[1, 1] * rotation[0, 1] + end[1, 2] * rotation[0, 2]
        e11 = end[1, 0] * rotation[1, 0] + end[1, 1] * rotation[1, 1] + end[1, 2] * rotation[1, 2]
        e12 = end[1, 0] * rotation[2, 0] + end[1, 1] * rotation[2, 1] + end[1, 2] * rotation[2, 2]
        e20 = end[2, 0] * rotation[0, 0] + end[2, 1] * rotation[0, 1] + end[2, 2] * rotation[0, 2]
        e21 = end[2, 0] * rotation[1, 0] + end[2, 1] * rotation[1, 1] + end[2, 2] * rotation[1, 2]
        e22 = end[2, 0] * rotation[2, 0] + end[2, 1] * rotation[2, 1] + end[2, 2] * rotation[2, 2]
        residual[r0 + 3] = 0.5 * (e21 - e12)
        residual[r0 + 4] = 0.5 * (e02 - e20)
        residual[r0 + 5] = 0.5 * (e10 - e01)
        # -vee_skew(E [e_k]x), as _closure
        jac[r0 + 3, 3], jac[r0 + 4, 3], jac[r0 + 5, 3] = -(0.5 * (e22 + e11)), -(0.5 * -e01), -(0.5 * -e02)
        jac[r0 + 3, 4], jac[r0 + 4, 4], jac[r0 + 5, 4] = -(0.5 * -e10), -(0.5 * (e00 + e22)), -(0.5 * -e12)
        jac[r0 + 3, 5], jac[r0 + 4, 5], jac[r0 + 5, 5] = -(0.5 * -e20), -(0.5 * -e21), -(0.5 * (e11 + e00))
        for j in range(1, n + 1):
            column = unknown[columns[l, j - 1]]
            if column < 0:
                continue
            f = frames[j]
            a0, a1, a2 = f[0, 2], f[1, 2], f[2, 2]
            if slots[l, j - 1] == 0:
                b0, b1, b2 = end[0, 3] - f[0, 3], end[1, 3] - f[1, 3], end[2, 3] - f[2, 3]
                jac[r0, column] = a1 * b2 - a2 * b1
                jac[r0 + 1, column] = a2 * b0 - a0 * b2
                jac[r0 + 2, column] = a0 * b1 - a1 * b0
                # vee_skew([a]x E)
                m01 = -a2 * e11 + a1 * e21
                m02 = -a2 * e12 + a1 * e22
                m10 = a2 * e00 - a0 * e20
                m12 = a2 * e02 - a0 * e22
                m20 = -a1 * e00 + a0 * e10
                m21 = -a1 * e01 + a0 * e11
                jac[r0 + 3, column] = 0.5 * (m21 - m12)
                jac[r0 + 4, column] = 0.5 * (m02 - m20)
                jac[r0 + 5, column] = 0.5 * (m10 - m01)
            else:
                jac[r0, column], jac[r0 + 1, column], jac[r0 + 2, column] = a0, a1, a2
        for i in range(6):
            square += residual[r0 + i] * residual[r0 + i]
    return np.sqrt(square)


# Longer than 80 lines: one compiled loop over the rows (as _pose_rows).
@_jit
def _nb_polish(pk, unknown, passive_columns, joints, frames_out, tol, max_iter, halvings):
    """_newton on the full closure, per configuration, in place on joints (B, n_joints)
    and frames_out (B, 4, 4); returns the (B,) mask of rows whose closure reached tol."""
    meta = pk[1]
    rows = 6 * meta.shape[0]
    size = 6 + passive_columns.shape[0]
    widest = pk[2].shape[1]
    residual, jac, step = np.empty(rows), np.empty((rows, size)), np.empty(size)
    t_residual, t_jac = np.empty(rows), np.empty((rows, size))
    work = np.empty((size, size + 1))
    frames, tmp, frame = np.empty((widest + 3, 4, 4)), np.empty((3, 4)), np.empty((4, 4))
    position, rotation = np.empty(3), np.empty((3, 3))
    t_position, t_rotation, turn, w = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    t_joints = np.empty(joints.shape[1])
    ok = np.zeros(joints.shape[0], dtype=np.bool_)
    for b in range(joints.shape[0]):
        for i in range(3):
            position[i] = frames_out[b, i, 3]
            for k in range(3):
                rotation[i, k] = frames_out[b, i, k]
        norm = _nb_closure(pk, unknown, joints[b], position, rotation, residual, jac, frames, tmp)
        if rows != size:
            ok[b] = norm <= tol
            continue
        stalled = not np.isfinite(norm)
        for _ in range(max_iter):
            if norm <= tol or stalled:
                break
            for i in range(rows):
                residual[i] = -residual[i]
            if _nb_solve(jac, residual, step, work) == 0.0:
                stalled = True
                break
            scale, accepted = 1.0, False
            for _ in range(halvings):
                for i in range(3):
                    t_position[i] = position[i] + scale * step[i]
                    w[i] = scale * step[3 + i]
                angle = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
                if angle > 0.0:
                    for i in range(3):
                        w[i] /= angle
                _nb_axis_rotation(w[0], w[1], w[2], angle, turn)
                for i in range(3):
                    for k in range(3):
                        t_rotation[i, k] = (turn[i, 0] * rotation[0, k] + turn[i, 1] * rotation[1, k]
                                            + turn[i, 2] * rotation[2, k])
                for i in range(joints.shape[1]):
                    t_joints[i] = joints[b, i]
                for k in range(passive_columns.shape[0]):
                    t_joints[passive_columns[k]] += scale * step[6 + k]
                t_norm = _nb_closure(pk, unknown, t_joints, t_position, t_rotation, t_residual, t_jac, frames, tmp)
                if t_norm < norm:
                    for i in range(joints.shape[1]):
                        joints[b, i] = t_joints[i]
                    for i in range(3):
                        position[i] = t_position[i]
                        for k in range(3):
                            rotation[i, k] = t_rotation[i, k]
                    for i in range(rows):
                        residual[i] = t_residual[i]
                        for k in range(size):
                            jac[i, k] = t_jac[i, k]
                    norm, accepted = t_norm, True
                    break
                scale *= 0.5
            if not accepted:
                stalled = True
        if norm <= tol:  # one more step, kept where it decreases the norm (as _closure_refine)
            for i in range(rows):
                residual[i] = -residual[i]
            if _nb_solve(jac, residual, step, work) != 0.0:
                for i in range(3):
                    t_position[i] = position[i] + step[i]
                    w[i] = step[3 + i]
                angle = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
                if angle > 0.0:
                    for i in range(3):
                        w[i] /= angle
                _nb_axis_rotation(w[0], w[1], w[2], angle, turn)
                for i in range(3):
                    for k in range(3):
                        t_rotation[i, k] = (turn[i, 0] * rotation[0, k] + turn[i, 1] * rotation[1, k]
                                            + turn[i, 2] * rotation[2, k])
                for i in range(joints.shape[1]):
                    t_joints[i] = joints[b, i]
                for k in range(passive_columns.shape[0]):
                    t_joints[passive_columns[k]] += step[6 + k]
                if _nb_closure_norm(pk, t_joints, t_position, t_rotation, frame, tmp) < norm:
                    for i in range(joints.shape[1]):
                        joints[b, i] = t_joints[i]
                    for i in range(3):
                        position[i] = t_position[i]
                        for k in range(3):
                            rotation[i, k] = t_rotation[i, k]
        for i in range(3):
            frames_out[b, i, 3] = position[i]
            for k in range(3):
                frames_out[b, i, k] = rotation[i, k]
        ok[b] = norm <= tol
    return ok
