"""Numeric checks of a mechanism's motion on an instance: the claims that the exact
variety (:mod:`symcal.derive.variety`) builds on, confirmed on the numbers.

* :func:`check_home_on_variety` — a given geometry's home lies on the component of the
  variety that the exact analysis uses;
* :func:`check_motion` — a claimed translational or planar platform motion holds over
  sampled closed configurations (:func:`platform_poses`);
* :func:`check_held` — every limb's held conditions hold over sampled configurations;
* :func:`in_plane_rows`, :func:`in_plane_rank` — the in-plane rank of a planar mechanism's
  stacked identification matrices.
"""

from __future__ import annotations

import numpy as np

from symcal.errors import GeometryError, SpecError
from symcal.figures import resolved_gap
from symcal.derive.variety import limb_variety
from symcal.numeric.instance import FLOAT, limb_frames
from symcal.numeric.kinematics import limb_fk

#: A translational platform keeps its orientation to this (max |R − R_home|) on the instance.
ORIENTATION_TOL = 1e-9
#: A planar platform stays in its plane to this (metres, radians).
PLANAR_TOL = 1e-9
#: A given machine's home must satisfy a held relation's fixed offset to this (radians).
HOME_ANGLE_TOL = 1e-7


def check_home_on_variety(instance, where: str = "") -> None:
    """A given geometry's home must lie on the component of the variety that the
    exact analysis uses: every relation whose offset a held condition fixes,
    ``q_b − Σ c_a q_a = κ`` (mod 360°), within :data:`HOME_ANGLE_TOL` at home.

    Raises
    ------
    GeometryError
        One line naming the limb, the relation and the measured value.
    """
    where = f"{where}: " if where else ""
    for li in instance.limbs:
        if not li.limb.has_variety:
            continue
        for r in limb_variety(li.limb).relations:
            if r.offset_name is not None:
                continue
            v = li.home[r.dependent - 1] - sum(c * li.home[a - 1] for a, c in r.terms)
            dev = abs(float(np.arctan2(np.sin(v - np.deg2rad(r.offset_deg)), np.cos(v - np.deg2rad(r.offset_deg)))))
            if not dev <= HOME_ANGLE_TOL:
                raise GeometryError(
                    f"{where}limb {li.limb.name}: the home does not satisfy {r.why} ({r}): it is off by "
                    f"{np.rad2deg(dev):.3g} deg (tolerance {HOME_ANGLE_TOL:g} rad)"
                )


def platform_poses(instance, samples) -> np.ndarray:
    """Platform poses ``(K, 4, 4)`` of sampled configurations (through limb 1)."""
    K = samples[0].shape[0]
    return np.array([limb_fk(instance, 0, samples[0][k]) for k in range(K)])


def check_motion(instance, motion: str, samples, where: str = "") -> dict:
    """Check a claimed platform motion on the numeric instance.

    Parameters
    ----------
    instance : Instance
    motion : {"translational", "planar"}
    samples : list of ndarray, shape (K, n_i) each
        Closed configurations (:class:`~symcal.numeric.sampling.ConfigurationSampler`).

    Returns
    -------
    dict
        ``motion``, ``configurations``, ``deviation`` (the largest measured
        deviation: ``max |R_k − R_home|`` for translational; for planar the
        largest of the rotation axes' deviation from the plane normal and the
        displacements' distance from the plane) and ``tolerance``.

    Raises
    ------
    GeometryError
        One line naming the claim when it fails on the instance.
    """
    where = f"{where}: " if where else ""
    P0 = instance.platform
    T = platform_poses(instance, samples)
    if motion == "translational":
        dev = float(np.max(np.abs(T[:, :3, :3] - P0[:3, :3]))) if len(T) else 0.0
        if not dev <= ORIENTATION_TOL:
            raise GeometryError(
                f"{where}motion 'translational' does not hold on the instance: the platform orientation changes by "
                f"{dev:.3e} over {len(T)} sampled configurations (tolerance {ORIENTATION_TOL:g})"
            )
        return {"motion": motion, "configurations": len(T), "deviation": dev, "tolerance": ORIENTATION_TOL}
    if motion == "planar":
        from scipy.spatial.transform import Rotation  # deferred: scipy is heavy to import

        rel = [P0[:3, :3].T @ t[:3, :3] for t in T]
        vecs = [Rotation.from_matrix(r).as_rotvec() for r in rel]
        big = max(vecs, key=np.linalg.norm) if vecs else None
        if big is None or np.linalg.norm(big) < 1e-6:
            raise GeometryError(f"{where}motion 'planar': the platform does not rotate over the sampled configurations")
        n_local = big / np.linalg.norm(big)
        n = P0[:3, :3] @ n_local
        dev = 0.0
        for v, t in zip(vecs, T):
            th = np.linalg.norm(v)
            if th > 1e-6:
                dev = max(dev, float(np.linalg.norm(np.cross(v / th, n_local))))
            dev = max(dev, abs(float(np.dot(t[:3, 3] - P0[:3, 3], n))))
        if not dev <= PLANAR_TOL:
            raise GeometryError(
                f"{where}motion 'planar' does not hold on the instance: the platform leaves its plane (or turns about "
                f"another axis) by {dev:.3e} over {len(T)} sampled configurations (tolerance {PLANAR_TOL:g})"
            )
        return {"motion": motion, "configurations": len(T), "deviation": dev, "tolerance": PLANAR_TOL,
                "normal": [float(x) for x in n]}
    raise SpecError(f"motion must be 'translational' or 'planar', got {motion!r}")


def in_plane_rows(A, normal) -> np.ndarray:
    """The in-plane components of stacked identification matrices.

    Parameters
    ----------
    A : ndarray, shape (6K, C)
        Blocks of 6 rows per configuration: the platform error twist ``(δp; δω)``
        about the platform point, base coordinates (:func:`~symcal.rank.stacked.stacked_matrix`).
    normal : array_like, shape (3,)
        The plane's unit normal in the base frame.

    Returns
    -------
    ndarray, shape (3K, C)
        Per configuration ``(δp · e1, δp · e2, δω · n)`` with ``e1, e2, n`` a right-handed
        orthonormal frame (3-component planar twists).
    """
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    K = A.shape[0] // 6
    out = np.empty((3 * K, A.shape[1]))
    for k in range(K):
        blk = A[6 * k: 6 * k + 6]
        out[3 * k] = e1 @ blk[:3]
        out[3 * k + 1] = e2 @ blk[:3]
        out[3 * k + 2] = n @ blk[3:]
    return out


def in_plane_rank(A, B, normal, compare: int, rtol: float) -> dict:
    """Rank of the in-plane part of both stacked matrices (symcal's model ``A`` and
    the referee's ``B``), on all their configurations and on the first ``compare``
    (the rank must not grow between the two: then it is saturated).

    Returns
    -------
    dict
        ``rank``, ``referee_rank``, ``gap`` (σ_r/σ_{r+1} of the model as double precision
        resolves it, :func:`~symcal.figures.resolved_gap`; None at full column rank),
        ``configurations``, ``configurations_compared``, ``saturated``.
    """
    out = {}
    for key, M in (("rank", A), ("referee_rank", B)):
        X = in_plane_rows(M, normal)
        ranks = []
        for rows in (X, X[: 3 * compare]):
            s = np.linalg.svd(rows, compute_uv=False)
            r = int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0
            ranks.append((r, s))
        out[key] = ranks[0][0]
        out[key + "_compared"] = ranks[1][0]
        if key == "rank":
            r, s = ranks[0]
            out["gap"] = float(resolved_gap(s, r, X.shape)) if 0 < r < len(s) else None
    K = A.shape[0] // 6
    sat = out["rank"] == out["rank_compared"] and out["referee_rank"] == out["referee_rank_compared"] \
        and 3 * compare >= out["rank"] + 3
    return {"rank": out["rank"], "referee_rank": out["referee_rank"], "gap": out["gap"], "configurations": K,
            "configurations_compared": compare, "saturated": bool(sat)}


def check_held(instance, samples, where: str = "") -> dict | None:
    """Check every limb's held conditions on the numeric instance, over sampled
    configurations: ``|w_i · w_k − 1|`` (parallel, same sense) or ``|w_i · w_k|``
    (perpendicular) at most :data:`ORIENTATION_TOL`.

    Returns
    -------
    dict or None
        ``conditions`` (how many were checked), ``configurations``, ``deviation``
        (the largest), ``tolerance``; None when no limb has held conditions.

    Raises
    ------
    GeometryError
        One line naming the limb and the condition that the closure does not hold.
    """
    where = f"{where}: " if where else ""
    K = samples[0].shape[0] if samples else 0
    worst, count = 0.0, 0
    for i, li in enumerate(instance.limbs):
        if not li.limb.held:
            continue
        for k in range(K):
            F = limb_frames(li, samples[i][k], {}, FLOAT)
            for c in li.limb.held:
                d = float(np.dot(F[c.i][:3, 2], F[c.k][:3, 2]))
                dev = abs(d) if c.kind == "perp" else abs(d - 1.0)
                if not dev <= ORIENTATION_TOL:
                    raise GeometryError(
                        f"{where}limb {li.limb.name}: held condition '{c.ascii}' does not hold on the instance: "
                        f"deviation {dev:.3e} at sampled configuration {k + 1} (tolerance {ORIENTATION_TOL:g})"
                    )
                worst = max(worst, dev)
        count += len(li.limb.held)
    if count == 0:
        return None
    return {"conditions": count, "configurations": K, "deviation": worst, "tolerance": ORIENTATION_TOL}


__all__ = ["check_motion", "check_held", "platform_poses", "in_plane_rows", "in_plane_rank", "check_home_on_variety",
           "HOME_ANGLE_TOL", "ORIENTATION_TOL", "PLANAR_TOL"]
