"""The measurement model of a calibration: the machine state, the predicted pose and its Jacobian.

Kinematic calibration of a parallel mechanism from tracker measurements.

The measurement model of one pose (readings ``r``, measured pose ``T_meas`` in the
tracker frame ``M``)::

    T_pred(r) = T_MB · T_P(q(r); η) · T_probe

* ``T_P`` — the platform frame ``P`` in the base frame, by the closure of the
  MDH+β model with the deviations ``η`` (:func:`~symcal.numeric.forward.parallel_fk`;
  for an overconstrained mechanism the least-squares closure, the model of
  :mod:`symcal.rank.overconstrained`);
  ``q(r)`` the measured joint values of the readings
  (:meth:`~symcal.numeric.instance.Instance.measured_from_readings`);
* ``T_MB`` — the measurement frame: the base frame in tracker coordinates
  (unknown: identified);
* ``T_probe`` — the probe (or target point) in platform coordinates (unknown:
  identified; its nominal position is the spec's ``target`` or the platform origin).

Residual of a pose: ``(p_pred − p_meas; log(R_pred R_measᵀ))`` in tracker
coordinates, weighted by ``1/σ`` of the stated noise (position rows only for
position-only data).

The measurement models (:class:`PoseMeasurement`, :class:`PositionMeasurement`) are the plug-in
that turns predicted poses and their Jacobian into residual rows; the machine (a parallel
mechanism: :mod:`symcal.calibration.machine`; a serial chain: :mod:`symcal.calibration.serial`) gives
the poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symcal.calibration.machine import machine_jacobians
from symcal.calibration.settings import FRAME_NAMES, PROBE_NAMES
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter
from symcal.numeric.closure import float_closure
from symcal.numeric.instance import Instance
from symcal.runtime.so3 import rotation_from_vector
from symcal.runtime.so3 import left_jacobian, left_jacobian_inverse, left_jacobians, rotation_vector, rotation_vectors


def _pose(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def label_name(label) -> str:
    """Public name of a column label: ``L1.dd2``, ``frame.rx``, ``probe.x``; a serial robot's parameter
    (a :class:`~symcal.model.parameters.Parameter`, its one chain): ``dd2``."""
    if isinstance(label, Parameter):
        return label.name
    a, b = label
    if a == "frame":
        return FRAME_NAMES[b]
    if a == "probe":
        return PROBE_NAMES[b]
    return f"L{a + 1}.{b.name}"


def label_unit(label) -> str:
    a, b = label
    if a in ("frame", "probe"):
        return "m" if b < 3 else "rad"
    return "m" if b.kind in ("d", "a") else "rad"


def nominal_target(mechanism: Mechanism) -> np.ndarray:
    """The nominal probe/target point in platform coordinates: the spec's ``target``, else the origin."""
    t = getattr(mechanism, "target", None)
    return np.zeros(3) if t is None else np.array(t, dtype=float)


@dataclass
class MachineState:
    """Machine deviations (per limb, by *nominal* name), measurement frame ``T_MB``
    (4×4, base in tracker coordinates) and probe ``T_probe`` (4×4, platform coordinates)."""

    errors: list
    frame: np.ndarray
    probe: np.ndarray

    def names(self) -> list:
        return [{Parameter.parse_nominal(k).name: v for k, v in e.items()} for e in self.errors]


def _apply(state: MachineState, labels, x) -> MachineState:
    """The state moved by increments ``x`` on ``labels`` (frame/probe rotations on the left)."""
    errs = [dict(e) for e in state.errors]
    frame, probe = state.frame.copy(), state.probe.copy()
    fx, px = np.zeros(6), np.zeros(6)
    for lab, v in zip(labels, x):
        a, b = lab
        if a == "frame":
            fx[b] += v
        elif a == "probe":
            px[b] += v
        else:
            errs[a][b.nominal_name] = errs[a].get(b.nominal_name, 0.0) + float(v)
    frame[:3, 3] += fx[:3]
    frame[:3, :3] = rotation_from_vector(fx[3:]) @ frame[:3, :3]
    probe[:3, 3] += px[:3]
    probe[:3, :3] = rotation_from_vector(px[3:]) @ probe[:3, :3]
    return MachineState(errs, frame, probe)


def pose_jacobians(inst: Instance, cfgs, state: MachineState, labels, frame_increment=None,
                   probe_increment=None) -> np.ndarray:
    """:func:`pose_jacobian` of many closed configurations ``cfgs`` at once: shape (len(cfgs), 6, len(labels))."""
    B = len(cfgs)
    D = np.zeros((B, 6, len(labels)))
    if B == 0:
        return D
    mach = [(k, lab) for k, lab in enumerate(labels) if lab[0] not in ("frame", "probe")]
    R_MB = state.frame[:3, :3]
    # matrix-vector products per column: one pose gives what the per-pose arithmetic gives
    T_P = np.array([cfg.platform for cfg in cfgs])
    p_b = np.matmul(T_P[:, :3, :3], state.probe[:3, 3]) + T_P[:, :3, 3]
    c = T_P[:, :3, 3]

    def rotate(V):  # R_MB @ V[b][:, col] for every pose b and column col: (B, 3, k)
        return np.swapaxes(np.matmul(R_MB, np.swapaxes(V, 1, 2)[..., None])[..., 0], 1, 2)

    if mach:
        fc = float_closure(inst)
        Q = np.array([fc.flat(cfg.q) for cfg in cfgs])
        G = machine_jacobians(inst, Q, [lab for _, lab in mach], state.errors)
        v = G[:, :3] - np.swapaxes(np.cross((p_b - c)[:, None, :], np.swapaxes(G[:, 3:], 1, 2)), 1, 2)
        cols = [k for k, _ in mach]
        D[:, :3, cols] = rotate(v)
        D[:, 3:, cols] = rotate(G[:, 3:])
    Rpm = np.matmul(R_MB, T_P[:, :3, :3])
    pm = np.matmul(R_MB, p_b[..., None])[..., 0]
    Jf = left_jacobian(frame_increment[3:]) if frame_increment is not None else np.eye(3)
    Jp = Rpm @ (left_jacobian(probe_increment[3:]) if probe_increment is not None else np.eye(3))
    for k, (a, b) in enumerate(labels):
        if a == "frame":
            if b < 3:
                D[:, b, k] = 1.0
            else:
                e = Jf[:, b - 3]
                D[:, :3, k] = np.cross(e, pm)
                D[:, 3:, k] = e
        elif a == "probe":
            if b < 3:
                D[:, :3, k] = Rpm[:, :, b]
            else:
                D[:, 3:, k] = Jp[:, :, b - 3]
    return D


def pose_jacobian(inst: Instance, cfg, state: MachineState, labels, frame_increment=None,
                  probe_increment=None) -> np.ndarray:
    """``d(p_pred; ω_pred)/d(increments on labels)`` in tracker coordinates, shape (6, len(labels)).

    ``cfg`` is the configuration closed under ``state.errors``; ``frame_increment``
    and ``probe_increment`` (6,) are the current increments from the anchor (their
    rotation parts enter through the left Jacobian of SO(3)).
    """
    return pose_jacobians(inst, [cfg], state, labels, frame_increment, probe_increment)[0]


def _rows(position_only: bool) -> slice:
    return slice(0, 3) if position_only else slice(0, 6)


def _weights(noise_position, noise_orientation, position_only) -> np.ndarray:
    wp = 1.0 / noise_position if noise_position > 0 else 1e5
    wo = 1.0 / noise_orientation if noise_orientation > 0 else 5e5
    return np.r_[[wp] * 3, [wo] * 3][_rows(position_only)]


def _predicted(cfg, state: MachineState) -> np.ndarray:
    return state.frame @ cfg.platform @ state.probe


def _pose_difference(T_pred, p_meas, R_meas) -> np.ndarray:
    d = np.zeros(6)
    d[:3] = T_pred[:3, 3] - p_meas
    if R_meas is not None:
        d[3:] = rotation_vector(T_pred[:3, :3] @ R_meas.T)
    return d


# --------------------------------------------------------------------------------------
# measurement models: what a pose's measurement says about its predicted probe pose
# --------------------------------------------------------------------------------------

class MeasurementModel:
    """The measurement model of a calibration: residual rows of measured poses and their Jacobian.

    The fit (:class:`~symcal.calibration.fit._Problem`) owns the machine: it predicts the probe pose
    ``T_pred`` (4×4, tracker coordinates) of every pose and its Jacobian ``D`` = ``d(p_pred; ω_pred)/dx``
    (6 × k per pose, :func:`pose_jacobians`); the model turns them into residual rows and their
    Jacobian rows (unweighted; the fit weights them).  A new model (several markers, a partial pose, a
    plane contact, a distance) implements :attr:`rows`, :attr:`probe_columns`, :meth:`residuals` and
    :meth:`jacobians` and fits without a change to the fit.
    """

    #: residual rows per pose
    rows: int = 6
    #: probe columns identified: 3 (a point) or 6 (a frame)
    probe_columns: int = 6

    @property
    def position_only(self) -> bool:
        return self.probe_columns == 3

    def residuals(self, T_pred, poses) -> np.ndarray:
        """Residual rows ``(len(poses), rows)`` of the poses ``poses`` (indices into the model's
        measurements) with predicted probe poses ``T_pred`` (one 4×4 each)."""
        raise NotImplementedError

    def jacobians(self, T_pred, poses, D) -> np.ndarray:
        """Jacobian rows ``(len(poses), rows, k)`` of :meth:`residuals` from ``D`` (len(poses), 6, k)."""
        raise NotImplementedError


class PositionMeasurement(MeasurementModel):
    """A measured point (position only): rows ``p_pred − p_meas``; the probe is a point (3 columns)."""

    rows = 3
    probe_columns = 3

    def __init__(self, positions):
        self.positions = positions

    def residuals(self, T_pred, poses) -> np.ndarray:
        out = np.zeros((len(poses), 3))
        for t, k in enumerate(poses):
            out[t] = T_pred[t][:3, 3] - self.positions[k]
        return out

    def jacobians(self, T_pred, poses, D) -> np.ndarray:
        return D[:, :3]


class PoseMeasurement(MeasurementModel):
    """A measured pose: rows ``(p_pred − p_meas; log(R_pred R_measᵀ))``; the probe is a frame (6 columns).

    ``batched`` (a mechanism's fit): the logarithms of all poses in one call and ``J_l⁻¹`` by a batched
    solve; else (a serial chain's) pose by pose with the closed-form ``J_l⁻¹``
    (:func:`~symcal.runtime.so3.left_jacobian_inverse`): each keeps the arithmetic of its calibration.json.
    """

    rows = 6
    probe_columns = 6

    def __init__(self, positions, rotations, batched: bool = True):
        self.positions, self.rotations, self.batched = positions, rotations, batched

    def residuals(self, T_pred, poses) -> np.ndarray:
        if not self.batched:
            return np.array([np.r_[T[:3, 3] - self.positions[k], rotation_vector(T[:3, :3] @ self.rotations[k].T)]
                             for T, k in zip(T_pred, poses)]).reshape(-1, 6)
        out = np.zeros((len(poses), 6))  # _pose_difference, the rotation vectors of all poses in one call
        for t, k in enumerate(poses):
            out[t, :3] = T_pred[t][:3, 3] - self.positions[k]
        if len(poses):
            out[:, 3:] = rotation_vectors([T_pred[t][:3, :3] @ self.rotations[k].T for t, k in enumerate(poses)])
        return out

    def jacobians(self, T_pred, poses, D) -> np.ndarray:
        # d log(R_pred R_measᵀ) = J_l⁻¹(residual) dω
        if not self.batched:
            for t, (T, k) in enumerate(zip(T_pred, poses)):
                D[t, 3:] = left_jacobian_inverse(rotation_vector(T[:3, :3] @ self.rotations[k].T)) @ D[t, 3:]
            return D
        Rp = np.array([T[:3, :3] for T in T_pred])
        es = rotation_vectors(Rp @ np.swapaxes(self.rotations[poses], 1, 2))
        D[:, 3:] = np.linalg.solve(left_jacobians(es), D[:, 3:])
        return D


def measurement_model(positions, rotations=None, batched: bool = True) -> MeasurementModel:
    """The measurement model of measured ``positions`` (N, 3) and, unless position only, ``rotations`` (N, 3, 3)
    (``batched``: see :class:`PoseMeasurement`)."""
    return PositionMeasurement(positions) if rotations is None else PoseMeasurement(positions, rotations, batched)


__all__ = ["MeasurementModel", "PoseMeasurement", "PositionMeasurement", "measurement_model", "MachineState", "label_name", "label_unit", "nominal_target", "pose_jacobian", "pose_jacobians"]
