"""The identification matrix (Eq. 6-8): Householder complements of the passive joint twists,
W^{-T} and the public identification_matrix of a generated mechanism module.

Numpy only.  Every generated mechanism module embeds the code below the marker line verbatim
(after its data); the imports above it name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import (
    PARAMETERS, _GROUP_JOINTS, _GROUP_VALUES, _KERNEL_GROUPS, _LIMB_PARAMETERS, _MOUNTING, _S_FREE, _WRENCH_COUNT,
    _WRENCH_ROWS, _inverse_transpose,
)
from symcal.runtime.closure import _CHUNK, _LIMB_RCOND, _joint_batch

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

# --------------------------------------------------------------------------------------
# Identification matrix (Eq. 6-8)
# --------------------------------------------------------------------------------------

def _reflect(v, beta, rest):
    """Apply the Householder reflector ``I - beta v v^T`` (v: (r, B)) to the columns of
    ``rest`` (r, c, B), in place."""
    rest -= v[:, None, :] * (beta * np.einsum("rb,rcb->cb", v, rest))[None, :, :]


def _householder(a):
    """Householder QR of a batch of tall matrices ``a`` (m, k, B), batch axis last, in place.

    Returns the reflectors ``[(v_j, beta_j)]`` (v_j of shape (m - j, B), acting on rows
    j..m-1; ``Q = H_0 .. H_{k-1}``, ``Q^T A = R``) and the diagonal of R (k, B); the
    strict upper triangle of R is left in ``a``.  A zero column gives a zero reflector
    (and a zero diagonal entry)."""
    m, k, batch = a.shape
    reflectors, diagonal = [], np.empty((k, batch))
    for j in range(k):
        x = a[j:, j]
        norm = np.sqrt(np.einsum("rb,rb->b", x, x))
        diagonal[j] = -np.copysign(norm, x[0])
        v = x.copy()
        v[0] -= diagonal[j]
        size = norm * (norm + np.abs(x[0]))  # |v|^2 / 2
        beta = np.divide(1.0, size, out=np.zeros(batch), where=size > 0.0)
        if j + 1 < k:
            _reflect(v, beta, a[j:, j + 1:])
        reflectors.append((v, beta))
    return reflectors, diagonal


def _complement(passive):
    """An orthonormal basis (6, 6 - k, B) of the orthogonal complement of the passive
    joint twists (6, k, B) (the last 6 - k columns of Q of their QR) and |R_jj| (k, B)."""
    k, batch = passive.shape[1], passive.shape[2]
    reflectors, diagonal = _householder(passive.copy())
    basis = np.zeros((6, 6 - k, batch))
    for c in range(6 - k):
        basis[k + c, c] = 1.0
    for j in range(k - 1, -1, -1):
        v, beta = reflectors[j]
        _reflect(v, beta, basis[j:])
    return basis, np.abs(diagonal)


def _rows_cross(a, b):
    """Cross products of (3, N) column vectors, (3, N)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a[1] * b[2], a[2] * b[1], out=out[0])
    np.subtract(a[2] * b[0], a[0] * b[2], out=out[1])
    np.subtract(a[0] * b[1], a[1] * b[0], out=out[2])
    return out


def _rows_dot(a, b):
    """Dot products of (r, N) column vectors, (N,)."""
    out = a[0] * b[0]
    for k in range(1, a.shape[0]):
        out += a[k] * b[k]
    return out


def _s_complement(passive, free):
    """An orthonormal basis (6, 6 - k, N) of the complement of the passive joint twists
    (6, k, N) of a limb whose last three passive joints are an S and whose first
    ``free`` (1 or 2) passive joints place its centre, in closed form: the wrenches
    reciprocal to the S are the forces through its centre, ``(f; r x f)`` with ``r``
    the centre from the end point (the S twists are ``(r x w; w)``), and those
    reciprocal to the free joints too have ``f`` normal to their velocities ``u`` at
    the centre (``f = u_1 x u_2``, or two unit forces normal to ``u``); Gram-Schmidt
    makes the basis orthonormal, as the QR complement is (|det| of the wrench matrix
    is then the same).  Also the (N,) mask of singular limbs: the S axes or the
    velocities ``u`` dependent (below _LIMB_RCOND relative)."""
    with np.errstate(divide="ignore", invalid="ignore"):  # singular limbs: NaN columns, reported by the caller
        v, w = passive[:3], passive[3:]
        wa, va, wb, vb = w[:, free], v[:, free], w[:, free + 1], v[:, free + 1]
        waa = _rows_dot(wa, wa)
        perp = _rows_cross(wa, va) / waa
        ab = _rows_cross(wa, wb)
        abab = _rows_dot(ab, ab)
        r = perp + (_rows_dot(ab, vb - _rows_cross(perp, wb)) / abab) * wa
        singular = abab <= _LIMB_RCOND ** 2 * waa * _rows_dot(wb, wb)
        reach = 1.0 + np.sqrt(_rows_dot(r, r))
        u = [v[:, j] + _rows_cross(w[:, j], r) for j in range(free)]
        sizes = [np.sqrt(_rows_dot(x, x)) for x in u]
        for size in sizes:
            singular |= size <= _LIMB_RCOND * reach
        if free == 2:
            forces = [_rows_cross(u[0], u[1])]
            singular |= np.sqrt(_rows_dot(forces[0], forces[0])) <= _LIMB_RCOND * sizes[0] * sizes[1]
        else:
            unit = u[0] / sizes[0]
            helper = np.eye(3)[:, np.argmin(np.abs(unit), axis=0)]
            first = _rows_cross(unit, helper)
            first /= np.sqrt(_rows_dot(first, first))
            forces = [first, _rows_cross(unit, first)]
        basis = np.empty((6, len(forces)) + r.shape[1:])
        for c, force in enumerate(forces):
            column = basis[:, c]
            column[:3] = force
            column[3:] = _rows_cross(r, force)
            for previous in range(c):
                column -= _rows_dot(basis[:, previous], column) * basis[:, previous]
            column /= np.sqrt(_rows_dot(column, column))
    return basis, singular




def _identification_block(q, first, out):
    """G of a block of configurations ``q`` (n_joints, B) (rows ``first ..`` of the
    caller's batch) into ``out`` (B, 6, len(PARAMETERS)): ``G = W^{-T} diag(W_i^T E_i)``
    with ``W = [W_1 .. W_L]`` orthonormal bases of the complements of the passive
    joint twists (unit wrenches of actuation and constraint, Eq. 7) and ``E_i`` the
    error twists (Eq. 8).  Batch axis last throughout (every statement works on
    contiguous rows), the copies of a limb type evaluated together; W_i^T E_i needs
    no mounting rotation (it is invariant)."""
    batch = q.shape[1]
    wrenches = np.empty((6, _WRENCH_COUNT, batch))
    blocks, singular_at = [], {}
    for (kernel, limbs), columns, values, free in zip(_KERNEL_GROUPS, _GROUP_JOINTS, _GROUP_VALUES, _S_FREE):
        copies = len(limbs)
        passive, errors = kernel(q[columns], values)
        k, m = passive.shape[1], 6 - passive.shape[1]
        flat = (copies * batch,)
        if k:
            if free is not None:
                complement, singular = _s_complement(passive.reshape((6, k) + flat), free)
            else:
                complement, diagonal = _complement(passive.reshape((6, k) + flat))
                singular = diagonal.min(axis=0) <= _LIMB_RCOND * diagonal.max(axis=0)
            singular = singular.reshape(copies, batch)
            for copy, i in enumerate(limbs):
                if singular[copy].any():
                    singular_at[i] = int(np.flatnonzero(singular[copy])[0])
        else:
            complement = np.zeros((6, 6) + flat)
            for c in range(6):
                complement[c, c] = 1.0
        projection = np.einsum("rab,rcb->acb", complement, errors.reshape(errors.shape[:2] + flat))
        complement = complement.reshape(6, m, copies, batch)
        projection = projection.reshape(m, errors.shape[1], copies, batch)
        for copy, i in enumerate(limbs):
            # to base coordinates: blockdiag(R, R) of the mounting
            rotation = _MOUNTING[i][:3, :3]
            row = _WRENCH_ROWS[i]
            target = wrenches[:, row:row + m]
            target[:3] = np.einsum("rs,scb->rcb", rotation, complement[:3, :, copy])
            target[3:] = np.einsum("rs,scb->rcb", rotation, complement[3:, :, copy])
            blocks.append((row, row + m, *_LIMB_PARAMETERS[i], projection[:, :, copy]))
    if singular_at:
        i = min(singular_at)
        raise ValueError(
            f"identification_matrix: limb L{i + 1} is singular at configuration "
            f"{first + singular_at[i]} (its passive joint twists are dependent)"
        )
    inverse = _inverse_transpose(wrenches, first)
    g = np.empty((6, len(PARAMETERS), batch))
    for r0, r1, c0, c1, projection in blocks:
        target = g[:, c0:c1]
        np.multiply(inverse[:, r0, None], projection[0], out=target)
        for a in range(1, r1 - r0):
            target += inverse[:, r0 + a, None] * projection[a]
    out[...] = g.transpose(2, 0, 1)


def identification_matrix(joints, out=None):
    """The identification matrix ``G`` of ``xi = G eta`` per configuration.

    Parameters
    ----------
    joints : array_like, shape (B, len(JOINTS))
        Joint values of closed configurations (e.g. from forward_kinematics).
    out : ndarray, shape (B, 6, len(PARAMETERS)), float64, optional
        Where to write G (e.g. a reused buffer, so that large batches do not pay
        first-touch page faults again); returned.

    Returns
    -------
    ndarray, shape (B, 6, len(PARAMETERS))
        Platform pose error twist ``(dp; dphi)`` about the platform reference
        point, base coordinates, per unit error of each PARAMETERS entry, with the
        actuated joints fixed and the passive joints free.

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values or values beyond ``_MAX_JOINT`` (1e6), a
        wrong ``out``, or at a singular configuration.
    """
    q = _joint_batch(joints)
    shape = (q.shape[0], 6, len(PARAMETERS))
    if out is None:
        out = np.empty(shape)
    elif not isinstance(out, np.ndarray) or out.shape != shape or out.dtype != np.float64 or not out.flags.writeable:
        raise ValueError(f"out: expected a writeable float64 array of shape {shape}, got "
                         f"{getattr(out, 'shape', type(out).__name__)} {getattr(out, 'dtype', '')}".rstrip())
    for first in range(0, q.shape[0], _CHUNK):
        last = min(first + _CHUNK, q.shape[0])
        _identification_block(np.ascontiguousarray(q[first:last].T), first, out[first:last])
    return out
