"""Inverse kinematics of the parallel mechanism: platform poses to actuated readings
and all joint values, limb by limb — closed form (Paden–Kahan subproblems,
:mod:`symcal.runtime.subproblems`) for the limbs ending in an S joint whose
positioning joints are one of :data:`CLOSED_FORM_PATTERNS`, then Gauss–Newton with
a stated convergence test (:func:`inverse_kinematics`).
"""

from __future__ import annotations

import numpy as np

from symcal.errors import SpecError
from symcal.model.limbs import Limb
from symcal.numeric.instance import FLOAT, Configuration, Instance, errors_per_limb, limb_frames
from symcal.runtime.subproblems import limb_inverse_kinematics, poe_axes

#: Positioning joints before a final S joint for which :func:`inverse_kinematics`
#: has a closed form (joint letters of the limb without its final ``S``).
CLOSED_FORM_PATTERNS = ("UP", "PU", "RU", "RP", "PR")


#: Convergence test of the inverse kinematics: pose residual norm and Gauss–Newton
#: step norm both at most this.
IK_TOL = 1e-12


def ik_pattern(limb: Limb) -> str | None:
    """The closed-form pattern of a limb for :func:`inverse_kinematics`: its joint
    letters before a final ``S`` if they are one of :data:`CLOSED_FORM_PATTERNS`
    (UPS, PUS, RUS, RPS, PRS legs), else ``None`` (Gauss–Newton only)."""
    j = limb.joints
    return j[:-1] if j.endswith("S") and j[:-1] in CLOSED_FORM_PATTERNS else None


def check_poses(poses) -> tuple:
    """Validate platform poses: ``(B, 4, 4)`` or one ``4×4``, finite, last row
    ``(0, 0, 0, 1)``, rotation orthonormal with det +1 to 1e-9.

    Returns
    -------
    (ndarray (B, 4, 4), bool)
        The poses as a float batch and whether a single pose was given.
    """
    try:
        X = np.asarray(poses, dtype=float)
    except (TypeError, ValueError):
        raise SpecError("poses: expected a numeric array of shape (B, 4, 4) or (4, 4)") from None
    single = X.shape == (4, 4)
    if single:
        X = X[None]
    if X.ndim != 3 or X.shape[1:] != (4, 4):
        raise SpecError(f"poses: expected shape (B, 4, 4) or (4, 4), got {np.shape(poses)}")
    if not np.all(np.isfinite(X)):
        raise SpecError("poses: values must be finite")
    if X.shape[0]:
        bottom = np.max(np.abs(X[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])))
        R = X[:, :3, :3]
        orth = np.max(np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)))
        det = np.min(np.linalg.det(R))
        if bottom > 1e-12 or orth > 1e-9 or det < 0:
            k = int(np.argmax(np.max(np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)), axis=(1, 2))))
            raise SpecError(
                f"poses: not homogeneous rigid transforms (|R R^T - I| = {orth:.1e}, det R min {det:.3g}, "
                f"last row off by {bottom:.1e}; worst pose {k})"
            )
    return X, single


def _reference_joints(instance: Instance, reference, batch: int) -> list:
    """Reference configuration per limb as (B, n_i) arrays (None: one None per limb)."""
    if reference is None:
        return [None for _ in instance.limbs]
    if isinstance(reference, Configuration):
        reference = reference.q
    if not isinstance(reference, (list, tuple)) or len(reference) != len(instance.limbs):
        raise SpecError(f"reference: one joint array per limb ({len(instance.limbs)}), shape (n_i,) or (B, n_i)")
    out = []
    for li, r in zip(instance.limbs, reference):
        a = np.asarray(r, dtype=float)
        if a.shape == (li.n,):
            a = np.repeat(a[None], batch, axis=0)
        if a.shape != (batch, li.n) or not np.all(np.isfinite(a)):
            raise SpecError(f"reference of limb {li.limb.name}: expected shape ({li.n},) or ({batch}, {li.n}) "
                            f"of finite values, got {np.shape(r)}")
        out.append(a)
    return out


# over 80 lines by its docstring (the convergence test and the closed forms are stated there); the code is 30
def inverse_kinematics(instance: Instance, poses, errors=None, reference=None, tol: float = IK_TOL,
                       return_ok: bool = False):
    """Inverse kinematics: platform poses to actuated readings and all joint values.

    Limb by limb, solves "the limb's end frame ``K_{n_i+2,i}`` equals the platform
    pose" (§3.1) for its joint values, in the product-of-exponentials form of the
    limb at its home joint values (:func:`~symcal.runtime.subproblems.poe_axes`, exact for
    the nominal limb and for the limb with ``errors``):

    * closed form for limbs ending in an S joint (:func:`ik_pattern`: UPS, PUS,
      RUS, RPS, PRS): the positioning joints put the S centre, which is fixed in
      the platform, where the pose puts it (Paden–Kahan subproblems 1–3 and a
      quadratic for the prismatic joint), then the three S angles follow from the
      orientation.  Branch: without ``reference`` the *home branch* (the signs of
      the subproblems' square roots that the home configuration has; revolute
      values within π of home), with ``reference`` the branch nearest it
      (revolute differences wrapped to (−π, π]);
    * then Gauss–Newton with step halving on the full pose residual
      ``(p − p_X; vee(skew(R R_Xᵀ)))``, from the closed-form branch (or from the
      reference where there is none, or for other limbs), until the stated test:
      **residual norm ≤ tol and step norm ≤ tol** (at most 30 steps; near a
      limb singularity, where the least-squares step amplifies rounding, a
      residual ≤ tol that no fraction of the step decreases also passes), and
      the limb's end frame must equal X entrywise to tol (the rotation residual
      alone also vanishes at a half turn).  With
      a ``reference``, Newton also starts from the reference itself and the
      converged solution nearest it is kept (two branches can be close near a
      limb singularity).  With
      ``errors`` the S axes no longer meet exactly, and Newton corrects the
      closed-form start.

    A pose that fails the test for some limb — unreachable by a limb with fewer
    than six joints (3-RPS, 3-PRS: the pose violates the mechanism's
    constraints), outside the workspace, or singular — is reported with
    ``ok = False`` and NaN rows, never approximated.

    Parameters
    ----------
    instance : Instance
    poses : array_like, shape (B, 4, 4) or (4, 4)
        Platform frames ``P`` in the base frame.
    errors : list of dict or dict, optional
        Parameter deviations per limb, as in :func:`~symcal.numeric.forward.parallel_fk`.
    reference : Configuration or sequence of arrays, optional
        Per limb ``(n_i,)`` or ``(B, n_i)``: the branch nearest it is chosen,
        and Gauss–Newton starts there for limbs without a closed form; default
        the home branch (and home).
    tol : float
        Convergence tolerance (see above).
    return_ok : bool
        Also return the (B,) mask.

    Returns
    -------
    actuated : ndarray, shape (B, n_measured) (or (n_measured,) for one pose)
        Actuated *readings* in the instance's convention
        (:meth:`~symcal.numeric.instance.Instance.readings`: ``q − q(home) + home_reading``;
        the MDH joint values when ``home_reading`` is None).
    joints : list of ndarray, shape (B, n_i) (or (n_i,))
        All joint values per limb (MDH variables).
    ok : ndarray of bool, shape (B,) (or bool)
        Only with ``return_ok=True``.

    Raises
    ------
    SpecError
        On malformed poses, errors or reference.
    """
    inst = instance
    X, single = check_poses(poses)
    if not (isinstance(tol, (int, float)) and not isinstance(tol, bool) and tol > 0):
        raise SpecError(f"tol must be a positive number, got {tol!r}")
    errs = errors_per_limb(inst, errors)
    refs = _reference_joints(inst, reference, X.shape[0])
    batch = X.shape[0]
    ok = np.ones(batch, dtype=bool)
    joints = []
    for li, e, ref in zip(inst.limbs, errs, refs):
        if batch == 0:
            joints.append(np.zeros((0, li.n)))
            continue
        points, directions, end_home = poe_axes(limb_frames(li, li.home, e, FLOAT))
        q, ok_i = limb_inverse_kinematics(li.limb.kinds, points, directions, end_home, li.home, X, ref,
                                          pattern=ik_pattern(li.limb), tol=float(tol))
        joints.append(q)
        ok &= ok_i
    for q in joints:
        q[~ok] = np.nan
    measured = np.stack([q[:, j - 1] for q, li in zip(joints, inst.limbs) for j in li.measured], axis=1) \
        if batch else np.zeros((0, inst.n_measured))
    actuated = measured - inst.measured_values(inst.home) + inst.home_readings
    if single:
        actuated, joints, ok = actuated[0], [q[0] for q in joints], bool(ok[0])
    return (actuated, joints, ok) if return_ok else (actuated, joints)


__all__ = ["CLOSED_FORM_PATTERNS", "IK_TOL", "check_poses", "ik_pattern", "inverse_kinematics"]
