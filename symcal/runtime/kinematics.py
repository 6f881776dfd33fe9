"""The public forward_kinematics, inverse_kinematics and pose_error of a generated mechanism module.

Numpy only.  Every generated mechanism module embeds the code below the marker line verbatim
(after its data); the imports above it name what the generated module binds elsewhere.
"""

import numpy as np

from symcal.runtime.generated import (
    ACTUATED, HOME_ACTUATED, HOME_JOINTS, HOME_READING, JOINTS, NOMINAL, _ACTUATED_COLUMNS, _IK_PATTERNS,
    _LIMB_JOINTS, _LIMB_KEYS, _close_home,
)
from symcal.runtime.closure import (
    _FK_BLOCK, _FK_FIRST_BLOCK, _FK_POOL, _FK_SEEDS, _NEWTON_HOME_STEPS, _batch, _limb_frames, _nearest, _offsets,
    _vee_skew,
)
from symcal.runtime.pose import _fk_block, _pose_model
from symcal.runtime.subproblems import limb_inverse_kinematics as _limb_inverse_kinematics, poe_axes as _poe_axes

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

_FK_START = None


def _fk_start(offsets, tol):
    """The closed home configuration (joints (1, n), platform (1, 4, 4)) for these
    parameter deviations and the pose model (_pose_model), computed once for the
    deviations and ``tol`` of the last call (calibration software calls
    forward_kinematics again and again with the same errors: the nominal machine, or
    the calibrated one); the same numbers as computing them every call.  ValueError
    where the closure does not converge at home."""
    global _FK_START
    key = (float(tol), b"".join(table.tobytes() for table in offsets))
    cached = _FK_START  # one read: another thread may replace it
    if cached is not None and cached[0] == key:
        return cached[1]
    joints, platform, converged = _close_home(offsets, tol)
    if not converged.all():
        raise ValueError(
            f"forward_kinematics: the closure does not converge at home for these errors "
            f"(residual above {tol:g} after {_NEWTON_HOME_STEPS} Newton steps); are the errors small?"
        )
    joints.flags.writeable = platform.flags.writeable = False
    value = (joints, platform, _pose_model(offsets))
    _FK_START = (key, value)
    return value

# Longer than 80 lines: about half is the docstring, the public contract of forward_kinematics.
def forward_kinematics(actuated, errors=None, *, max_step=0.05, tol=1e-12, return_ok=False):
    """Forward kinematics of the mechanism in the nonlinear MDH+beta model.

    Solves "every limb's end frame equals the platform pose" for the platform
    pose and the passive joints by damped Newton with continuation along the
    straight line of the actuated joints, in steps of at most ``max_step``.

    * When every limb ends in an S joint with a closed-form inverse kinematics
      (UPS, PUS, RUS, RPS, PRS legs): the pose formulation (_pose_solve).  The
      unknowns are the platform pose and the free joints before each S; per
      limb the S centre placed by its joints must equal the S centre carried by
      the platform, and eliminating the free joints leaves one 6 x 6 system per
      configuration (unit forces through the S centres, Eq. 7).  A step whose
      Newton fails, or across which det of that system changes sign (a
      singularity, or a jump to another assembly mode), is halved and retried,
      down to ``max_step / 32``.  The S angles then follow in closed form and
      the closure of the full model is the test.  Blocks of 64, 256, 1024, ...
      configurations in order of their distance from home, each configuration
      started from the nearest one already solved (of up to ``_FK_SEEDS``
      kept) or from home.
    * Otherwise: Newton on all passive joints (tangent predictor, Newton
      corrector; a step whose corrector fails is halved for the configurations
      concerned, up to twice, and configurations that still fail are retried
      together from their last closed state with steps of ``max_step / 4``).
      Blocks of 64, 128, ... up to ``_FK_BLOCK`` configurations in order of
      their distance from home, each started from the nearest configuration
      already solved (of up to ``_FK_POOL`` kept) or from home.

    Readings past a fold of the actuated map (the workspace boundary of the
    assembly mode reached from home, where the continuation meets a
    singularity) give NaN rows.

    Parameters
    ----------
    actuated : array_like, shape (B, len(ACTUATED))
        Actuated readings (``HOME_READING`` at home; see the module docstring).
    errors : array_like, shape (len(PARAMETERS),), optional
        Deviations of the PARAMETERS, applied in the nonlinear model of Eq. (1);
        all other parameters keep their nominal values.
    max_step : float
        Largest continuation step of any actuated joint.
    tol : float
        Closure residual norm at which Newton stops.
    return_ok : bool
        Also return the mask of configurations that closed.

    Returns
    -------
    poses : ndarray, shape (B, 4, 4)
        Platform frames in the base frame; NaN where the closure failed.
    joints : ndarray, shape (B, len(JOINTS))
        All joint values (MDH variables; actuated ones from the readings); NaN
        rows where the closure failed.
    ok : ndarray of bool, shape (B,)
        Only with ``return_ok=True``: the configurations that closed.  (Without
        it, failures show only as NaN rows.)

    Raises
    ------
    ValueError
        On wrong shapes or non-finite values, or when the closure does not
        converge at home for these errors.
    """
    target = _batch(actuated, len(ACTUATED), "actuated") - HOME_READING + HOME_ACTUATED
    offsets = _offsets(errors)
    if isinstance(max_step, bool) or not (isinstance(max_step, (int, float)) and max_step > 0):
        raise ValueError(f"max_step must be a positive number, got {max_step!r}")
    batch = target.shape[0]
    poses = np.full((batch, 4, 4), np.nan)
    joints = np.full((batch, len(JOINTS)), np.nan)
    ok = np.zeros(batch, dtype=bool)
    if batch:
        pool_joints, pool_platform, model = _fk_start(offsets, tol)
        order = np.argsort(np.linalg.norm(target - HOME_ACTUATED, axis=1), kind="stable")
        first, size = 0, _FK_FIRST_BLOCK
        while first < batch:
            rows = order[first:first + size]
            first, size = first + size, min(2 * size, _FK_BLOCK) if model is None else 4 * size
            near = _nearest(pool_joints[:, _ACTUATED_COLUMNS], target[rows])
            got, got_platform, closed = _fk_block(model, pool_joints[near], pool_platform[near], offsets, target[rows],
                                                  max_step, tol)
            joints[rows[closed]], poses[rows[closed]], ok[rows[closed]] = got[closed], got_platform[closed], True
            # the pool and the block's closed rows, thinned to `limit` rows spread over them (gathered directly)
            closed, kept = np.flatnonzero(closed), pool_joints.shape[0]
            limit = _FK_POOL if model is None else _FK_SEEDS
            keep = np.arange(kept + closed.size)
            if keep.size > limit:
                keep = np.unique(np.linspace(0, keep.size - 1, limit).astype(int))
            old, new = keep[keep < kept], closed[keep[keep >= kept] - kept]
            pool_joints = np.concatenate([pool_joints[old], got[new]])
            pool_platform = np.concatenate([pool_platform[old], got_platform[new]])
    return (poses, joints, ok) if return_ok else (poses, joints)


def _poses(values):
    """``values`` as finite rigid transforms of shape (B, 4, 4), else ValueError."""
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("poses: expected a numeric array of shape (B, 4, 4)") from None
    if array.ndim != 3 or array.shape[1:] != (4, 4):
        hint = " (a single pose X is X[None])" if array.shape == (4, 4) else ""
        raise ValueError(f"poses: expected shape (B, 4, 4), got {array.shape}{hint}")
    if not np.all(np.isfinite(array)):
        raise ValueError("poses: values must be finite")
    if array.shape[0]:
        rot = array[:, :3, :3]
        orthogonal = float(np.max(np.abs(rot @ np.swapaxes(rot, 1, 2) - np.eye(3))))
        bottom = float(np.max(np.abs(array[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0]))))
        if orthogonal > 1e-9 or bottom > 1e-12 or float(np.min(np.linalg.det(rot))) < 0.0:
            raise ValueError(f"poses: not rigid transforms (|R R^T - I| = {orthogonal:.1e}, last row off by {bottom:.1e})")
    return array


def inverse_kinematics(poses, errors=None, *, reference=None, tol=1e-12, return_ok=False):
    """Inverse kinematics: platform poses to actuated readings and all joint values.

    Limb by limb, in product-of-exponentials form of the limb at home (with the
    errors applied): closed form for limbs that end in an S joint (the S centre,
    fixed in the platform, is placed by the joints before the S, then the S
    angles follow from the orientation), then Gauss-Newton on the pose residual
    ``(p - p_X; vee_skew(R R_X^T))`` until residual norm <= tol AND step norm
    <= tol (at most 30 steps; from home or ``reference`` for limbs without a
    closed form).

    Parameters
    ----------
    poses : array_like, shape (B, 4, 4)
        Platform frames in the base frame.
    errors : array_like, shape (len(PARAMETERS),), optional
        Deviations of the PARAMETERS (as in forward_kinematics).
    reference : array_like, shape (len(JOINTS),) or (B, len(JOINTS)), optional
        Choose per row the branch nearest this configuration (revolute
        differences wrapped to (-pi, pi]); default: the branch of home.
    tol : float
        Convergence tolerance (see above).
    return_ok : bool
        Also return the (B,) mask of poses every limb reached.

    Returns
    -------
    actuated : ndarray, shape (B, len(ACTUATED))
        Actuated readings; NaN rows where the pose was not reached.
    joints : ndarray, shape (B, len(JOINTS))
        All joint values; NaN rows where the pose was not reached.
    ok : ndarray of bool, shape (B,)
        Only with ``return_ok=True``.

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values or poses that are not rigid transforms.
    """
    targets = _poses(poses)
    offsets = _offsets(errors)
    if isinstance(tol, bool) or not (isinstance(tol, (int, float)) and tol > 0):
        raise ValueError(f"tol must be a positive number, got {tol!r}")
    batch = targets.shape[0]
    if reference is not None:
        reference = np.asarray(reference, dtype=float) if not isinstance(reference, str) else reference
        if getattr(reference, "shape", None) == (len(JOINTS),):
            reference = np.broadcast_to(reference, (batch, len(JOINTS)))
        reference = _batch(reference, len(JOINTS), "reference")
        if reference.shape[0] != batch:
            raise ValueError(f"reference: expected {batch} rows (one per pose), got {reference.shape[0]}")
    joints = np.full((batch, len(JOINTS)), np.nan)
    ok = np.ones(batch, dtype=bool)
    for i, (start, stop) in enumerate(_LIMB_JOINTS):
        if batch == 0:
            break
        home = HOME_JOINTS[start:stop]
        points, directions, end_home = _poe_axes([frame[0] for frame in _limb_frames(i, home[None, :], offsets[i])])
        q, reached = _limb_inverse_kinematics(
            NOMINAL[_LIMB_KEYS[i]]["kinds"], points, directions, end_home, home, targets,
            None if reference is None else reference[:, start:stop], pattern=_IK_PATTERNS[i], tol=float(tol),
        )
        joints[:, start:stop] = q
        ok &= reached
    joints[~ok] = np.nan
    actuated = joints[:, _ACTUATED_COLUMNS] - HOME_ACTUATED + HOME_READING
    return (actuated, joints, ok) if return_ok else (actuated, joints)


def pose_error(poses, reference):
    """Pose error twists ``(dp; dphi)`` of ``poses`` against ``reference``, both
    (B, 4, 4): ``dp`` the difference of the origins, ``dphi = vee_skew(R R_ref^T)``
    (first order in the rotation error), base coordinates; shape (B, 6)."""
    try:
        a, b = np.asarray(poses, dtype=float), np.asarray(reference, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("pose_error: expected numeric arrays of shape (B, 4, 4)") from None
    if a.ndim != 3 or a.shape[1:] != (4, 4) or b.shape != a.shape:
        raise ValueError(f"pose_error: expected two arrays of shape (B, 4, 4), got {a.shape} and {b.shape}")
    return np.concatenate([a[:, :3, 3] - b[:, :3, 3], _vee_skew(a[:, :3, :3] @ np.swapaxes(b[:, :3, :3], 1, 2))], axis=1)
