"""Checks of the numbers a calibration or simulation is given: noise, error scale, counts.
"""

from __future__ import annotations

import math

import numpy as np

from symcal.calibration.measurements import Measurements
from symcal.calibration.settings import LOSSES, MAX_ERROR_SCALE
from symcal.errors import SpecError


def _check_number(name, v, positive=False):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise SpecError(f"{name} must be a finite number, got {v!r}")
    if v < 0 or (positive and v == 0):
        raise SpecError(f"{name} must be {'positive' if positive else 'non-negative'}, got {v!r}")
    return float(v)


#: Range of a per-axis noise σ, stated (the weights 1/σ) or simulated: 0 or MIN_NOISE <= σ <= MAX_NOISE,
#: metres for positions, radians for orientations.  Below 1 nm and 1 nrad the weighted residuals of
#: ordinary data overflow (1e-300 did) and no tracker measures so finely; above 1 m or 1 rad the noise
#: is the size of the machine.  0 (stated): the weights of the default noise; simulated: exact data.
MIN_NOISE, MAX_NOISE = 1e-9, 1.0


def check_noise(name, v, positive=False) -> float:
    """A per-axis noise ``v`` (``noise_position`` m, ``noise_orientation`` rad): a finite number,
    0 (unless ``positive``) or in [:data:`MIN_NOISE`, :data:`MAX_NOISE`]."""
    v = _check_number(name, v, positive=positive)
    if v != 0 and not MIN_NOISE <= v <= MAX_NOISE:
        raise SpecError(f"{name} must be {'' if positive else '0 or '}between {MIN_NOISE:g} and {MAX_NOISE:g} "
                        f"({'m' if 'position' in name else 'rad'} per axis), got {v!r}")
    return v


def check_error_scale(v) -> float:
    """The ``error_scale`` of a simulation: a finite number in (0, :data:`MAX_ERROR_SCALE`]."""
    v = _check_number("error_scale", v, positive=True)
    if v > MAX_ERROR_SCALE:
        raise SpecError(f"error_scale must be at most {MAX_ERROR_SCALE:g} (the simulated deviations times "
                        f"{MAX_ERROR_SCALE:g} are already centimetres), got {v!r}")
    return v


def _check_int(name, v, lo, hi=None):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo or (hi is not None and v > hi):
        rng = f"between {lo} and {hi}" if hi is not None else f">= {lo}"
        raise SpecError(f"{name} must be an integer {rng}, got {v!r}")
    return int(v)


def check_data_and_loss(data, loss: str) -> None:
    """A calibration's ``data`` must be :class:`~symcal.calibration.measurements.Measurements` and its ``loss``
    one of :data:`~symcal.calibration.settings.LOSSES` (SpecError)."""
    if not isinstance(data, Measurements):
        raise SpecError(f"data must be Measurements, got {type(data).__name__}")
    if loss not in LOSSES:
        raise SpecError(f"unknown loss {loss!r}; use one of {', '.join(LOSSES)}")


__all__ = ["check_data_and_loss", "MAX_NOISE", "MIN_NOISE", "check_error_scale", "check_noise"]
