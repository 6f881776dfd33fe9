"""SO(3): the skew matrix, rotation vectors (the logarithm) and the Jacobians of the exponential.

The one home of these helpers: the calibration of parallel mechanisms and of serial robots
(:mod:`symcal.calibration`) uses them.  numpy only, no symcal import (the logarithm asks scipy's
``Rotation`` inside the function, as the calibration always did), so that the file can be embedded
in emitted modules.

Conventions: ``skew(v) @ u = v × u``; a rotation vector ``φ`` is ``log(R)`` (axis times angle);
``left_jacobian(φ)`` is ``J_l`` of ``d exp(φ) = [J_l(φ) dφ]× exp(φ)``, ``right_jacobian(φ)`` is ``J_r``
of ``exp((φ + δ)^) ≈ exp(φ^) exp((J_r δ)^)`` and ``left_jacobian_inverse(φ)`` is ``J_l(φ)⁻¹``.
"""

from __future__ import annotations

import math

import numpy as np

# --------------------------------------------------------------------------------------
# calibration (symcal.calibration): skew, log, the Jacobians of exp
# --------------------------------------------------------------------------------------


def skew(v) -> np.ndarray:
    """The cross-product matrix of ``v`` (3,): ``skew(v) @ u == v × u``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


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


def left_jacobian(phi) -> np.ndarray:
    """Left Jacobian of SO(3): ``d exp(φ) = [J_l(φ) dφ]× exp(φ)``."""
    t = float(np.linalg.norm(phi))
    K = skew(phi)
    if t < 1e-8:
        return np.eye(3) + 0.5 * K
    return np.eye(3) + (1 - math.cos(t)) / t ** 2 * K + (t - math.sin(t)) / t ** 3 * (K @ K)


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


__all__ = ["left_jacobian", "left_jacobian_inverse", "left_jacobians", "right_jacobian", "rotation_vector",
           "rotation_vectors", "skew"]
