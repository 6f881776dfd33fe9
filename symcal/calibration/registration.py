"""Registration of the measurement frame: the closed-form rigid fit (Kabsch/Horn) of model points
to measured points, with the checks that refuse data it cannot register.
"""

from __future__ import annotations

import numpy as np

from symcal.calibration.model import _pose
from symcal.errors import DataError


def _spans_plane(X) -> bool:
    """Do the centred points ``X`` (rows) span a plane: finite singular values, the second above
    1e-6 of the first?"""
    s = np.linalg.svd(X, compute_uv=False)
    return bool(np.all(np.isfinite(s)) and s[1] > 1e-6 * max(s[0], 1e-300))


#: :func:`register` refuses measured points spread this many times wider than the model's
#: points, or narrower by this factor: no rigid motion maps one onto the other (a unit
#: mistake, millimetres read as metres, rather than a machine).
SCALE_RATIO_MAX = 100.0


def _spread(X) -> float:
    """Median distance of the points ``X`` (rows) from their coordinate-wise median (one far
    blunder does not move it)."""
    return float(np.median(np.linalg.norm(X - np.median(X, axis=0), axis=1)))


def _check_scale(P, Q) -> None:
    ratio = _spread(Q) / max(_spread(P), 1e-300)
    if 1 / SCALE_RATIO_MAX < ratio < SCALE_RATIO_MAX:
        return
    if 300 < ratio < 3000:
        hint = "the positions look like millimetres: pass --length-unit mm (length_unit='mm')"
    elif 1 / 3000 < ratio < 1 / 300:
        hint = "the positions look like metres read as millimetres: drop --length-unit mm"
    else:
        hint = "check the unit of x, y, z (metres, or --length-unit mm)"
    raise DataError(f"the measured points spread {ratio:.3g} times as wide as the model's (median distance from "
                    f"their centre {_spread(Q):.3g} against {_spread(P):.3g} m): {hint}")


def register(points_base, positions) -> np.ndarray:
    """Closed-form rigid registration (Kabsch/Horn): ``T_MB`` (4×4) minimizing
    ``Σ ||T_MB p_base − p_meas||²`` (``Rotation.align_vectors``).

    Raises
    ------
    DataError
        If the points are (nearly) collinear: the rotation is not determined; if the
        measured points are :data:`SCALE_RATIO_MAX` times as wide as the model's or more
        (or as narrow): no rigid motion registers them (millimetres read as metres).
    """
    from scipy.spatial.transform import Rotation

    P = np.asarray(points_base, dtype=float)
    Q = np.asarray(positions, dtype=float)
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    if len(P) < 3 or not _spans_plane(P - pc):
        raise DataError("the measured points are collinear: the measurement frame cannot be registered")
    if not _spans_plane(Q - qc):
        raise DataError("the measured points span no plane (nearly collinear, or one far off all the others: "
                        f"largest |x, y, z| {float(np.max(np.abs(Q))):.3g} m): the measurement frame cannot be "
                        "registered")
    _check_scale(P, Q)
    R, _ = Rotation.align_vectors(Q - qc, P - pc)
    R = R.as_matrix()
    return _pose(R, qc - R @ pc)


__all__ = ["SCALE_RATIO_MAX", "register"]
