"""SO(3): skew matrices, their vee, the exponential map of a rotation vector and its
left Jacobian — the one home of these conventions for symcal's numeric code.

numpy only, and nothing of symcal is imported (as every module of :mod:`symcal.runtime`).

* :func:`skew` — ``[w]×`` (keeps an object dtype: it serves the mpmath backend too);
  :func:`skew_stacked` — the same of stacked rows;
* :func:`vee_skew_part` — ``vee((M − Mᵀ)/2)``; :func:`vee_skew_part_stacked` — of stacked blocks;
* :func:`rotation_from_vector` — Rodrigues' formula ``exp([φ]×)``;
  :func:`rotations_from_vectors` — of stacked rows, bitwise the same;
* :func:`left_jacobian` — ``d exp([φ]) = [J_l(φ) dφ] exp([φ])``.
"""

from __future__ import annotations

import math

import numpy as np


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], dtype=v.dtype if hasattr(v, "dtype") else float)


def skew_stacked(W) -> np.ndarray:
    """Stacked ``[w]×`` of rows ``W`` (m, 3), as :func:`skew`."""
    K = np.zeros((W.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -W[:, 2], W[:, 1]
    K[:, 1, 0], K[:, 1, 2] = W[:, 2], -W[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -W[:, 1], W[:, 0]
    return K


def vee_skew_part(M):
    """``vee((M - Mᵀ)/2)``."""
    return np.array([(M[2, 1] - M[1, 2]) / 2, (M[0, 2] - M[2, 0]) / 2, (M[1, 0] - M[0, 1]) / 2], dtype=M.dtype)


def vee_skew_part_stacked(X) -> tuple:
    """``vee((X − Xᵀ)/2)`` of stacked 3×3 blocks, as :func:`vee_skew_part` (three arrays)."""
    return (X[..., 2, 1] - X[..., 1, 2]) / 2, (X[..., 0, 2] - X[..., 2, 0]) / 2, (X[..., 1, 0] - X[..., 0, 1]) / 2


def rotation_from_vector(axis_angle) -> np.ndarray:
    v = np.asarray(axis_angle, dtype=float)
    t = np.linalg.norm(v)
    if t < 1e-300:
        return np.eye(3)
    k = v / t
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * (K @ K)


def rotations_from_vectors(axis_angles) -> np.ndarray:
    """:func:`rotation_from_vector` of every row of ``axis_angles`` (B, 3): (B, 3, 3),
    bitwise the same numbers (each row's norm by the same dot product, ``math``
    sine and cosine, the same elementwise sums and stacked 3×3 products)."""
    V = np.asarray(axis_angles, dtype=float).reshape(-1, 3)
    B = V.shape[0]
    t = np.sqrt(np.array([v.dot(v) for v in V]))  # np.linalg.norm of a vector: sqrt(x.dot(x))
    out = np.empty((B, 3, 3))
    out[:] = np.eye(3)
    live = np.flatnonzero(~(t < 1e-300))
    if live.size:
        tl = t[live]
        k = V[live] / tl[:, None]
        K = np.zeros((live.size, 3, 3))
        K[:, 0, 1], K[:, 0, 2] = -k[:, 2], k[:, 1]
        K[:, 1, 0], K[:, 1, 2] = k[:, 2], -k[:, 0]
        K[:, 2, 0], K[:, 2, 1] = -k[:, 1], k[:, 0]
        s = np.array([math.sin(x) for x in tl.tolist()])[:, None, None]
        c = np.array([1 - math.cos(x) for x in tl.tolist()])[:, None, None]
        out[live] = np.eye(3) + s * K + c * np.matmul(K, K)
    return out


def left_jacobian(phi):
    """Left Jacobian of SO(3): ``d exp([φ]) = [J_l(φ) dφ] exp([φ])``."""
    t = float(np.linalg.norm(phi))
    K = skew(np.asarray(phi, dtype=float))
    if t < 1e-8:
        return np.eye(3) + K / 2
    return np.eye(3) + (1 - math.cos(t)) / t ** 2 * K + (t - math.sin(t)) / t ** 3 * (K @ K)


__all__ = ["left_jacobian", "rotation_from_vector", "rotations_from_vectors", "skew", "skew_stacked", "vee_skew_part",
           "vee_skew_part_stacked"]
