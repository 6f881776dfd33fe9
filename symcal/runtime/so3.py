"""SO(3): skew matrices and their vee, the exponential map of a rotation vector, the logarithm
(rotation vectors) and the Jacobians of the exponential — the one home of these conventions for
symcal's numeric code (kinematics, closure, calibration of mechanisms and serial robots).

numpy only, and nothing of symcal is imported (as every module of :mod:`symcal.runtime`); the
logarithm asks scipy's ``Rotation`` inside the function, as the calibration always did.

Conventions: ``skew(v) @ u = v × u``; a rotation vector ``φ`` is ``log(R)`` (axis times angle);
``left_jacobian(φ)`` is ``J_l`` of ``d exp(φ) = [J_l(φ) dφ]× exp(φ)``, ``right_jacobian(φ)`` is ``J_r``
of ``exp((φ + δ)^) ≈ exp(φ^) exp((J_r δ)^)`` and ``left_jacobian_inverse(φ)`` is ``J_l(φ)⁻¹``.

* :func:`skew` — ``[w]×`` (keeps an object dtype: it serves the mpmath backend too);
  :func:`skew_stacked` — the same of stacked rows;
* :func:`vee_skew_part` — ``vee((M − Mᵀ)/2)``; :func:`vee_skew_part_stacked` — of stacked blocks;
* :func:`rotation_from_vector` — Rodrigues' formula ``exp([φ]×)``;
  :func:`rotations_from_vectors` — of stacked rows, bitwise the same;
* :func:`rotation_vector`, :func:`rotation_vectors` — ``log(R)``;
* :func:`left_jacobian`, :func:`left_jacobians`, :func:`right_jacobian`, :func:`left_jacobian_inverse`.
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


def rotation_vector(R) -> np.ndarray:
    """``log(R)`` as a rotation vector, shape (3,) (scipy)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def rotation_vectors(Rs) -> np.ndarray:
    """:func:`rotation_vector` of a stack ``(N, 3, 3)``: ``(N, 3)``, one scipy call (bitwise
    the one-by-one vectors; ``tests/numeric/test_fast_frames.py`` checks it for the installed scipy)."""
    from scipy.spatial.transform import Rotation

    Rs = np.asarray(Rs, dtype=float).reshape(-1, 3, 3)
    return Rotation.from_matrix(Rs).as_rotvec().reshape(-1, 3) if len(Rs) else np.zeros((0, 3))


def left_jacobians(phi) -> np.ndarray:
    """:func:`left_jacobian` of a stack ``(B, 3)``: ``(B, 3, 3)``."""
    phi = np.asarray(phi, dtype=float).reshape(-1, 3)
    t = np.linalg.norm(phi, axis=1)
    K = np.zeros((len(phi), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    small = t < 1e-8
    ts = np.where(small, 1.0, t)
    a = np.where(small, 0.5, (1 - np.cos(ts)) / ts ** 2)
    b = np.where(small, 0.0, (ts - np.sin(ts)) / ts ** 3)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def right_jacobian(phi) -> np.ndarray:
    """``J_r(φ)`` of SO(3): ``exp((φ + δ)^) ≈ exp(φ^) exp((J_r δ)^)``."""
    t = float(np.linalg.norm(phi))
    K = skew(phi)
    if t < 1e-8:
        return np.eye(3) - 0.5 * K
    return np.eye(3) - (1 - math.cos(t)) / t ** 2 * K + (t - math.sin(t)) / t ** 3 * (K @ K)


def left_jacobian_inverse(phi) -> np.ndarray:
    """``J_l(φ)⁻¹``: ``d log(R) = J_l⁻¹(log R) dω`` for ``dR = [dω]× R``."""
    t = float(np.linalg.norm(phi))
    K = skew(phi)
    if t < 1e-8:
        return np.eye(3) - 0.5 * K + K @ K / 12.0
    s = math.sin(t)
    c = 0.0 if abs(s) < 1e-12 else (1 + math.cos(t)) / (2 * t * s)
    return np.eye(3) - 0.5 * K + (1 / t ** 2 - c) * (K @ K)


__all__ = ["left_jacobian", "left_jacobian_inverse", "left_jacobians", "right_jacobian", "rotation_from_vector",
           "rotation_vector", "rotation_vectors", "rotations_from_vectors", "skew", "skew_stacked", "vee_skew_part",
           "vee_skew_part_stacked"]
