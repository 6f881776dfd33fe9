"""An independent, complete and redundant referee for serial robots.

Written from scratch on the URDF's own numbers (:class:`symcal.serial.robot.SerialRobot`:
fixed placements, joint axes in their joint frames), without MDH, without the
given-geometry fit and without any code of :mod:`symcal.rank.identification`.  The
forward kinematics is the URDF product

    ``T(q) = E_0 · Π_j (A_j · E_j · exp(ŝ_j q_j)) · A_tool · E_tool``

where ``A_j`` are the fixed placements (fixed joints merged), ``ŝ_j`` the unit joint
twist in its joint frame and every ``E = exp(ε̂)`` is a complete 6-parameter error
twist ``ε = (v; ω)`` in the local frame: one at the base, one before every joint
(it includes the joint's offset) and one at the tool, ``6 (n + 2)`` columns, far
more than are identifiable.  The pose error of the tool frame is linear in ``ε``:
the error at a prefix frame ``G`` is the spatial twist ``Ad(G) ε``; about the tool
origin (or a target point ``t``) its linear part is the velocity of that point.

The rank of the columns stacked over sampled joint values (uniform within the URDF
limits, ±π where there are none; a fixed seed) is counted by a numeric SVD with the
relative threshold :data:`RTOL` (rotations scaled by the robot's size, so that every
entry is a length of order one); the gap ``σ_r / σ_{r+1}`` is reported so that the
decision can be judged.  Full pose: 6 rows per configuration; position only: the 3
rows of the target point's velocity.

>>> from symcal.serial.urdf import parse_urdf, TWO_LINK
>>> referee_rank(parse_urdf(TWO_LINK, tip="tip")).rank   # 2 R joints, parallel: 4*2 + 6
14
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from symcal.figures import resolved_gap  # a reporting convention, not the referee's count

__all__ = ["RTOL", "RefereeRank", "referee_rank", "referee_samples"]

#: Relative singular-value threshold of the referee's rank.
RTOL = 1e-9


@dataclass(frozen=True)
class RefereeRank:
    """The referee's count: ``rank`` of ``columns`` error parameters over ``configs``
    configurations (``rows`` per configuration); ``gap`` = σ_r / σ_{r+1} as double precision
    resolves it (:func:`~symcal.figures.resolved_gap`); ``smallest``
    the last kept singular value relative to the first."""

    rank: int
    columns: int
    configs: int
    rows: int
    gap: float
    smallest: float
    seconds: float = 0.0


# The referee's own hat, exp and adjoint, deliberately not symcal.runtime.so3 nor
# symcal.model.screws: an independent oracle must not share code with what it checks.
def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _exp_joint(kind: str, s: np.ndarray, q: float) -> np.ndarray:
    """exp of a unit joint twist in its own frame: rotation about / translation along ``s`` through the origin."""
    T = np.eye(4)
    if kind == "R":
        K = _hat(s)
        T[:3, :3] = np.eye(3) + math.sin(q) * K + (1 - math.cos(q)) * (K @ K)
    else:
        T[:3, 3] = q * s
    return T


def _spatial(G: np.ndarray) -> np.ndarray:
    """Ad(G): a local twist (v; ω) in frame G -> the spatial twist about the base origin, (6, 6)."""
    R, p = G[:3, :3], G[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[:3, 3:] = _hat(p) @ R
    A[3:, 3:] = R
    return A


def referee_samples(robot, count: int, seed: int = 0) -> np.ndarray:
    """Joint values ``(count, n)``: uniform within the URDF limits, ±π (R) / ±0.5 m (P) without limits."""
    rng = np.random.default_rng(seed)
    out = np.empty((count, robot.n))
    for j, (kind, lim) in enumerate(zip(robot.joints, robot.limits)):
        lo, hi = lim if lim is not None else ((-math.pi, math.pi) if kind == "R" else (-0.5, 0.5))
        out[:, j] = rng.uniform(lo, hi, size=count)
    return out


def _columns(robot, q, target, tool=True):
    """Rows of one configuration: (6 or 3) × 6(n+2) (6(n+1) without the tool errors)."""
    blocks = []
    G = np.eye(4)
    blocks.append(_spatial(G))  # E_0 at the base
    for j in range(robot.n):
        G = G @ robot.placements[j]
        blocks.append(_spatial(G))  # E_j before joint j's motion
        G = G @ _exp_joint(robot.joints[j], robot.local_axes[j], q[j])
    G = G @ robot.placements[-1]
    if tool:
        blocks.append(_spatial(G))  # E_tool
    S = np.hstack(blocks)  # spatial twists about the base origin, (linear; angular)
    point = G[:3, 3] if target is None else G[:3, :3] @ np.asarray(target, float) + G[:3, 3]
    v = S[:3] - _hat(point) @ S[3:]  # velocity of the point: v0 + ω × p = v0 - p × ω
    return v if target is not None else np.vstack([v, S[3:]])


def referee_rank(robot, configs: int = 40, seed: int = 0, position_only: bool = False, target=None,
                 tool_errors: bool = True) -> RefereeRank:
    """The referee's identifiable count of ``robot``.

    Parameters
    ----------
    robot : SerialRobot
    configs : int
        Sampled configurations (:func:`referee_samples`).
    seed : int
    position_only : bool
        Measure the position of ``target`` only (default: the tool origin).
    target : array_like (3,), optional
        The measured point in tool-frame coordinates (position only).
    tool_errors : bool
        Include the 6 tool errors (default).  Without them the model has only the
        joint placements' errors, like a kinematic regressor of joint placements
        (e.g. pinocchio's ``computeFrameKinematicRegressor``, which FIGAROH uses).

    Returns
    -------
    RefereeRank
    """
    import time

    t0 = time.perf_counter()
    if position_only and target is None:
        target = (0.0, 0.0, 0.0)
    if not position_only:
        target = None
    Q = referee_samples(robot, configs, seed)
    A = np.vstack([_columns(robot, q, target, tool_errors) for q in Q])
    # units: rotations (columns 3..5 of every block) per robot size, angular rows times the size
    L = robot.size
    A[:, np.arange(A.shape[1]) % 6 >= 3] /= L
    if target is None:
        A[np.arange(A.shape[0]) % 6 >= 3] *= L
    s = np.linalg.svd(A, compute_uv=False)
    r = int(np.sum(s > RTOL * s[0]))
    gap = float(resolved_gap(s, r, A.shape))
    return RefereeRank(r, A.shape[1], configs, 3 if position_only else 6, gap, float(s[r - 1] / s[0]),
                       time.perf_counter() - t0)
