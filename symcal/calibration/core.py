"""Kinematic calibration of a parallel mechanism from tracker measurements.

The measurement model of one pose (readings ``r``, measured pose ``T_meas`` in the
tracker frame ``M``)::

    T_pred(r) = T_MB · T_P(q(r); η) · T_probe

* ``T_P`` — the platform frame ``P`` in the base frame, by the closure of the
  MDH+β model with the deviations ``η`` (:func:`~symcal.numeric.kinematics.parallel_fk`;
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

Identification (:func:`calibrate_measurements`):

1. nominal forward kinematics of every pose; a pose whose closure fails is
   flagged (``skipped``) and left out — never fatal;
2. registration: closed-form Kabsch fit of the nominal probe points to the
   measured points (``scipy.spatial.transform.Rotation.align_vectors``), the probe
   orientation as the mean rotation, then ``least_squares`` on frame + probe only
   (the machine nominal: the "before" model);
3. the combined model's truly minimal set: the identification columns of every
   MDH+β parameter of every limb (Eq. 8, :func:`machine_jacobian`) plus 6
   measurement-frame and 3 (position only) or 6 probe columns, stacked over the
   measured poses (at most :data:`SELECTION_POSES` of them, evenly spaced; topped up to
   :data:`SELECTION_CONFIGS` with sampled configurations when there are fewer), column-scaled; :func:`~symcal.rank.identification.minimal_selection`
   keeps a full-rank set: encoder offsets, frame, probe first, then the other
   parameters in the order of QR with column pivoting (:func:`pivoted_order`), so
   that the kept basis is well conditioned and the dropped parameters regroup with
   small coefficients (a plain base-to-end walk regrouped the 6-UPS example's
   platform errors with coefficients of ~300, and the nonlinear fit then stalled
   on a 12 µm model error at zero noise).  The gauge between the limbs' base errors and the
   frame (and between the platform-side errors and the probe) is removed by the
   selection, not by damping;
4. coarse step: encoder offsets + frame + probe; fine step: the minimal set —
   both with ``scipy.optimize.least_squares``, Jacobian from Eq. (8) at the current
   estimate (all poses at once, :func:`pose_jacobians`); an optional robust loss
   continues from the least-squares fine fit; a stage that ends at its
   :func:`evaluation_limit` is a warning;
5. standard deviations from ``(JᵀJ)⁻¹ s²`` (``s²`` the reduced χ²), the
   condition number, strongly correlated pairs, outlier poses (χ² test per pose;
   excluded only with ``reject_outliers``), held-out rms before/after.

A truly minimal model identifies *regrouped* values: a kept parameter absorbs the
dropped ones it is dependent with (:data:`REGROUPING_NOTE`), so compare predicted
poses, not individual values, with another calibration.

:func:`simulate_measurements` draws a true machine (complete MDH+β errors; ball joints stay spherical),
an arbitrary measurement frame and probe, selects poses (greedy D-optimal) and
writes data in exactly the input format; :func:`calibrate` runs that simulation
through the same code path.  :func:`compensate` returns the readings to command
so that the calibrated machine reaches target poses in the measurement frame.

Units: metres and radians.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field, fields

import numpy as np

from symcal.numeric.closure import float_closure
from symcal.errors import DataError, SingularError, SpecError, SymcalError
from symcal.numeric.instance import FLOAT, Instance, build_instance, check_seed, limb_frames, rotation_from_vector
from symcal.rank.identification import LIMB_RCOND, W_COND_MAX
from symcal.rank.selection import minimal_selection
from symcal.numeric.kinematics import is_overconstrained, parallel_fk, parallel_fk_many
from symcal.model.mechanisms import ALIASES, Mechanism, canonical_name
from symcal.calibration.measurements import Measurements, check_readings, quaternions_from_rotations
from symcal.model.parameters import Parameter, all_parameters
from symcal.numeric.sampling import sample_configurations

from symcal.calibration.settings import (  # noqa: F401 (re-exported: symcal.calibration.core.X keeps working)
    SINGULAR_W_OVERCONSTRAINED, OFFSET_LENGTH, OFFSET_ANGLE, STRUCT_LENGTH, STRUCT_ANGLE, FRAME_DISTANCE,
    PROBE_OFFSET, MAX_POSES, MAX_VALIDATION, MAX_VALIDATION_FRACTION, SELECTION_CONFIGS, SELECTION_POSES,
    ZERO_COLUMN, SELECTION_RTOL, PIVOT_TIE, OUTLIER_TAIL, STRONG_CORRELATION, MAX_ERROR_SCALE, REFINE_PASSES,
    REFINE_TAIL, LOSSES, ROBUST_SCALE, MODELS, SELECTIONS, PARAMETER_SCALE, FIT_TOL, COARSE_TOL, COARSE_EVALUATIONS,
    CLOSURE_TOL, MAX_EVALUATIONS, EVALUATIONS_PER_PARAMETER, COMPENSATION_RANGE, COMPENSATION_EVALUATIONS,
    COMPENSATION_TOL, COMPENSATION_STATIONARY, FAILED_RESIDUAL, FRAME_NAMES, PROBE_NAMES, REGROUPING_NOTE,
    CALIBRATION_FORMAT, VALIDATION_SEED, VALIDATION_SPLIT
)


# --------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------

def _skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation_vector(R) -> np.ndarray:
    """``log(R)`` as a rotation vector, shape (3,) (scipy)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def rotation_vectors(Rs) -> np.ndarray:
    """:func:`rotation_vector` of a stack ``(N, 3, 3)``: ``(N, 3)``, one scipy call (bitwise
    the one-by-one vectors; ``tests/test_fast_frames.py`` checks it for the installed scipy)."""
    from scipy.spatial.transform import Rotation

    Rs = np.asarray(Rs, dtype=float).reshape(-1, 3, 3)
    return Rotation.from_matrix(Rs).as_rotvec().reshape(-1, 3) if len(Rs) else np.zeros((0, 3))


def _left_jacobian(phi) -> np.ndarray:
    """Left Jacobian of SO(3): ``d exp(φ) = [J_l(φ) dφ]× exp(φ)``."""
    t = float(np.linalg.norm(phi))
    K = _skew(phi)
    if t < 1e-8:
        return np.eye(3) + 0.5 * K
    return np.eye(3) + (1 - math.cos(t)) / t ** 2 * K + (t - math.sin(t)) / t ** 3 * (K @ K)


def _pose(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def label_name(label) -> str:
    """Public name of a column label: ``L1.dd2``, ``frame.rx``, ``probe.x``."""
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


def spec_fingerprint(target) -> str:
    """``sha256:…`` of a spec file's bytes, or of ``catalog:NAME`` for a built-in mechanism.

    A built-in's name is canonical (:func:`~symcal.model.mechanisms.canonical_name`: ``hexapod``,
    ``6-ups`` and ``6-UPS`` are one machine) and wins over a file of the same name, as in
    :func:`~symcal.model.specs.resolve`."""
    name = canonical_name(target)
    if name is None and isinstance(target, (str, os.PathLike)) and os.path.isfile(target):
        with open(target, "rb") as fh:
            return "sha256:" + hashlib.sha256(fh.read()).hexdigest()
    if name is None:
        name = target.name if isinstance(target, Mechanism) else str(target)
    return "sha256:" + hashlib.sha256(f"catalog:{name}".encode()).hexdigest()


def legacy_fingerprints(target) -> set:
    """The ``spec.hash`` values that calibration.json files written before built-in names were
    canonical recorded for ``target``'s built-in: ``catalog:`` the name as typed, which may have
    been ``target`` or any usual spelling of its built-in (the name or an alias, upper or lower
    case).  Empty for a spec file."""
    name = canonical_name(target)
    if name is None:
        return set()
    spellings = {str(target), name, name.lower()} | {a for alias, v in ALIASES.items() if v == name
                                                   for a in (alias, alias.lower())}
    return {"sha256:" + hashlib.sha256(f"catalog:{v}".encode()).hexdigest() for v in spellings}


def nominal_target(mechanism: Mechanism) -> np.ndarray:
    """The nominal probe/target point in platform coordinates: the spec's ``target``, else the origin."""
    t = getattr(mechanism, "target", None)
    return np.zeros(3) if t is None else np.array(t, dtype=float)


# --------------------------------------------------------------------------------------
# the measurement model
# --------------------------------------------------------------------------------------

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


def machine_jacobian(inst: Instance, qs, params, errors) -> np.ndarray:
    """Eq. (8) identification matrix ``G`` (6 × len(params)) at a configuration closed
    under ``errors`` (per limb, by nominal name), frames of the deviated geometry.

    Columns: platform pose error twist ``(δp; δω)`` about ``P`` in base coordinates per
    unit deviation of ``params`` (``[(limb index, Parameter), …]``).  For an
    overconstrained mechanism (more than 6 unit wrenches) the least-squares closure's
    ``(Wᵀ)⁺ Λ`` (:func:`least_squares_closure_model`, :mod:`symcal.rank.overconstrained`).
    """
    return machine_jacobians(inst, float_closure(inst).flat(qs)[None], params, errors)[0]


def _lines(r, s, c) -> np.ndarray:
    """:func:`~symcal.rank.identification.error_twist`'s unit line twists ``((r−c)×s; s)`` of a stack: r, s, c (B, 3)."""
    d = r - c
    return np.concatenate([np.stack([d[:, 1] * s[:, 2] - d[:, 2] * s[:, 1], d[:, 2] * s[:, 0] - d[:, 0] * s[:, 2],
                                     d[:, 0] * s[:, 1] - d[:, 1] * s[:, 0]], axis=1), s], axis=1)


def _frees(s) -> np.ndarray:
    return np.concatenate([s, s * 0], axis=1)


def _deviated_error_twists(F, p: Parameter, c, errors) -> np.ndarray:
    """Unit error twists of Eq. (2) at ``B`` configurations of a geometry with β deviations: frames
    ``F`` (n+3, B, 4, 4), ``c`` (B, 3); shape (B, 6).  ``a_j`` translates and ``α_j`` rotates along
    ``x'`` — the x axis *before* ``Rot(y, β_j)`` — ``x' = cos β x_{j+1} + sin β z_{j+1}`` (the
    twists of :func:`~symcal.rank.identification.error_twist` at β = 0)."""
    j = p.index
    b = errors.get(f"beta{p.index}", 0.0) if p.kind in ("a", "alpha") else 0.0
    if p.kind == "theta":
        return _lines(F[j][:, :3, 3], F[j][:, :3, 2], c)
    if p.kind == "d":
        return _frees(F[j][:, :3, 2])
    T = F[j + 1]
    if p.kind == "beta":
        return _lines(T[:, :3, 3], T[:, :3, 1], c)
    x = T[:, :3, 0] if b == 0.0 else math.cos(b) * T[:, :3, 0] + math.sin(b) * T[:, :3, 2]
    return _frees(x) if p.kind == "a" else _lines(T[:, :3, 3], x, c)


def machine_jacobians(inst: Instance, Q, params, errors) -> np.ndarray:
    """:func:`machine_jacobian` at ``B`` configurations at once: ``Q`` (B, N) their flat joint vectors
    (all closed under ``errors``); shape (B, 6, len(params)).  The same quantities, batched over the poses
    (one numpy call per limb and per parameter instead of per pose): a fit's Jacobian costs a small
    constant per pose.

    Raises
    ------
    SingularError
        If a limb or the wrench system is singular at one of the configurations.
    """
    fc = float_closure(inst)
    Q = np.asarray(Q, dtype=float).reshape(-1, fc.offsets[-1])
    B = Q.shape[0]
    frames = [None] * len(inst.limbs)
    for g, dev in zip(fc.groups, fc.deviations(errors)):
        F = g.frames_many(Q, dev)  # (n+3, B, L, 4, 4)
        for gi, i in enumerate(g.limbs):
            frames[i] = F[:, :, gi]
    c = frames[0][-1][:, :3, 3]
    Ws = []
    for li, F in zip(inst.limbs, frames):
        k = len(li.passive)
        if k == 0:
            Ws.append(np.broadcast_to(np.eye(6), (B, 6, 6)))
            continue
        Jp = np.stack([_lines(F[j][:, :3, 3], F[j][:, :3, 2], c) if li.limb.kinds[j - 1] == "R"
                       else _frees(F[j][:, :3, 2]) for j in li.passive], axis=2)
        U, sv, _ = np.linalg.svd(Jp, full_matrices=True)
        bad = sv[:, -1] <= LIMB_RCOND * sv[:, 0]
        if np.any(bad):
            t = int(np.argmax(bad))
            raise SingularError(f"limb {li.limb.name} is singular here: its passive joint twists are dependent "
                                f"(σ_min/σ_max = {sv[t, -1] / sv[t, 0]:.2e})")
        Ws.append(U[:, :, k:])
    W = np.concatenate(Ws, axis=2)
    cw = np.linalg.cond(W) if W.shape[2] == 6 else np.array([np.linalg.cond(x) for x in W])
    limit = SINGULAR_W_OVERCONSTRAINED if W.shape[2] > 6 else W_COND_MAX
    if not np.all(np.isfinite(cw)) or np.any(cw > limit):
        worst = float(np.max(np.where(np.isfinite(cw), cw, np.inf)))
        raise SingularError(f"{inst.name}: wrenches of actuation and constraint are dependent (cond {worst:.3g})")
    off = np.cumsum([0] + [w.shape[2] for w in Ws])
    Lam = np.zeros((B, W.shape[2], len(params)))
    for col, (i, p) in enumerate(params):
        E = _deviated_error_twists(frames[i], p, c, errors[i])
        Lam[:, off[i]: off[i + 1], col] = np.matmul(np.swapaxes(Ws[i], 1, 2), E[..., None])[..., 0]
    if W.shape[2] > 6:
        return np.array([least_squares_closure_model(Wb, Lb) for Wb, Lb in zip(W, Lam)])
    return np.linalg.solve(np.swapaxes(W, 1, 2), Lam)


def _left_jacobians(phi) -> np.ndarray:
    """:func:`_left_jacobian` of a stack ``(B, 3)``: ``(B, 3, 3)``."""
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
    Jf = _left_jacobian(frame_increment[3:]) if frame_increment is not None else np.eye(3)
    Jp = Rpm @ (_left_jacobian(probe_increment[3:]) if probe_increment is not None else np.eye(3))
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


def least_squares_closure_model(W, Lam) -> np.ndarray:
    """The pose error of the least-squares closure, ``(Wᵀ)⁺ Λ`` (:mod:`symcal.rank.overconstrained`).

    Parameters
    ----------
    W : ndarray, shape (6, m), m > 6
        The stacked orthonormal per-limb wrench bases (Eq. 7), of rank 6.
    Lam : ndarray, shape (m, k)
        Their projections ``W_iᵀ E_i`` of the error twists (Eq. 8).

    Returns
    -------
    ndarray, shape (6, k)
        The Moore–Penrose solution of ``Wᵀ ξ = Λ`` (``lstsq``).  Used as the
        Gauss–Newton Jacobian of the fits at an errored configuration (its frames
        closed in the least-squares sense), where it is exact to first order.
    """
    return np.linalg.lstsq(W.T, Lam, rcond=None)[0]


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


class _Problem:
    """Residuals and Jacobian of a fit of ``labels`` from ``anchor`` over poses, with
    warm-started closures (the last accepted configuration of every pose)."""

    def __init__(self, inst, measured, positions, rotations, anchor, labels, w, position_only):
        self.inst, self.measured, self.positions, self.rotations = inst, measured, positions, rotations
        self.anchor, self.labels, self.w, self.rows = anchor, list(labels), w, _rows(position_only)
        self.starts = [None] * len(measured)
        self.cache_x, self.cache_cfg = None, None
        self.evaluations = 0

    def configs(self, x):
        if self.cache_x is not None and np.array_equal(x, self.cache_x):
            return self.cache_cfg
        state = _apply(self.anchor, self.labels, x)
        xm = np.array([v for lab, v in zip(self.labels, x) if lab[0] not in ("frame", "probe")])
        if self.cache_x is not None and np.array_equal(xm, self.cache_xm):
            out = self.cache_cfg  # the machine did not change: the closures stand
        else:
            out = parallel_fk_many(self.inst, self.measured, starts=self.starts, errors=state.names(),
                                   tol=CLOSURE_TOL)
            self.evaluations += 1
        self.cache_x, self.cache_xm, self.cache_cfg, self.cache_state = np.array(x, copy=True), xm, out, state
        return out

    def residuals(self, x) -> np.ndarray:
        cfgs = self.configs(x)
        state = self.cache_state
        n = self.rows.stop
        r = np.empty(len(cfgs) * n)
        good, diffs, rel = [], [], []
        for k, cfg in enumerate(cfgs):
            if cfg is None:
                r[k * n: (k + 1) * n] = FAILED_RESIDUAL
                continue
            T_pred = _predicted(cfg, state)
            if not np.all(np.isfinite(T_pred)):
                r[k * n: (k + 1) * n] = FAILED_RESIDUAL
                continue
            d = np.zeros(6)  # _pose_difference, the rotation vectors of all poses in one call
            d[:3] = T_pred[:3, 3] - self.positions[k]
            if self.rotations is not None:
                rel.append(T_pred[:3, :3] @ self.rotations[k].T)
            good.append(k)
            diffs.append(d)
        if rel:
            for d, v in zip(diffs, rotation_vectors(rel)):
                d[3:] = v
        for k, d in zip(good, diffs):
            r[k * n: (k + 1) * n] = d[self.rows] * self.w
        return r

    def jacobian(self, x) -> np.ndarray:
        cfgs = self.configs(x)
        state = self.cache_state
        n = self.rows.stop
        J = np.zeros((len(cfgs) * n, len(self.labels)))
        fi, pi = np.zeros(6), np.zeros(6)
        for lab, v in zip(self.labels, x):
            if lab[0] == "frame":
                fi[lab[1]] += v
            elif lab[0] == "probe":
                pi[lab[1]] += v
        ok = [k for k, cfg in enumerate(cfgs) if cfg is not None]
        for k in ok:
            self.starts[k] = list(cfgs[k].q)  # warm start from the last point the Jacobian was taken at
        D = pose_jacobians(self.inst, [cfgs[k] for k in ok], state, self.labels, fi, pi)  # all poses at once
        if self.rotations is not None and ok:  # d log(R_pred R_measᵀ) = J_l⁻¹(residual) dω
            Rp = np.array([_predicted(cfgs[k], state)[:3, :3] for k in ok])
            es = rotation_vectors(Rp @ np.swapaxes(self.rotations[ok], 1, 2))
            D[:, 3:] = np.linalg.solve(_left_jacobians(es), D[:, 3:])
        J3 = J.reshape(len(cfgs), n, len(self.labels))
        J3[ok] = D[:, self.rows] * self.w[:, None]
        return J


def studentized_outliers(J, r, rows_per: int, need: int, threshold: float) -> tuple:
    """Outlier poses of a fit by the studentized χ² per pose, worst first.

    On the linearized problem (Jacobian ``J`` and weighted residuals ``r`` of the fit,
    ``rows_per`` consecutive rows per pose) the pose whose studentized χ²,
    ``e_i^T (I - H_ii)^{-1} e_i`` with ``H`` the hat matrix of the poses still in, is the
    largest is removed while it exceeds ``threshold``, at most a tenth of the poses and
    only while ``need`` poses stay after the removal; then the test is repeated on the
    rest (a removed blunder no longer inflates its neighbours).

    Parameters
    ----------
    J : ndarray, shape (P * rows_per, n)
    r : ndarray, shape (P * rows_per,)
    rows_per : int
        Residual rows per pose (3: position only, 6: full pose).
    need : int
        The fewest poses the fit needs.
    threshold : float
        The χ² quantile (``rows_per`` degrees of freedom) above which a pose is an outlier.

    Returns
    -------
    found : list of int
        The outlier poses (indices into the P poses), in the order they were removed.
    stats : dict
        Per pose index its studentized χ² (for a removed pose the value at its removal;
        for the others at the first pass).
    """
    P = len(r) // rows_per
    live, found, stats = list(range(P)), [], {}
    for _ in range(max(1, P // 10)):
        rows_live = np.concatenate([np.arange(i * rows_per, (i + 1) * rows_per) for i in live])
        Jl, rl = J[rows_live], r[rows_live]
        dx = np.linalg.lstsq(Jl, rl, rcond=None)[0]
        e = (rl - Jl @ dx).reshape(-1, rows_per)
        Q = np.linalg.qr(Jl)[0]
        best, bj = -1.0, None
        for t, i in enumerate(live):
            Qi = Q[t * rows_per: (t + 1) * rows_per]
            c2 = float(e[t] @ np.linalg.solve(np.eye(rows_per) - Qi @ Qi.T, e[t]))
            stats.setdefault(i, c2)
            if c2 > best:
                best, bj = c2, i
        if best <= threshold or len(live) - 1 < need:
            break
        found.append(bj)
        stats[bj] = best
        live.remove(bj)
    return found, stats


def prediction_chi2(J, Jo, ro, rows_per: int) -> list:
    """Per pose left out of a fit, the χ² of its prediction residual.

    ``J``: the weighted Jacobian of the fit (its poses); ``Jo``, ``ro``: the weighted
    Jacobian and residuals of the left-out poses at the fitted state, ``rows_per`` rows
    each.  The residual of a pose the fit did not see has covariance
    ``I + J_o (JᵀJ)⁻¹ J_oᵀ`` (noise plus the fit's uncertainty, in units of the stated
    noise), and ``e_oᵀ (I + J_o (JᵀJ)⁻¹ J_oᵀ)⁻¹ e_o`` is the pose's studentized χ² had it
    been fitted (``rows_per`` degrees of freedom): below the outlier threshold the pose is
    consistent with the fit.
    """
    # (JᵀJ)⁺ = R⁺ R⁺ᵀ with J = QR (n × n; a dense pinv(J) made the held-out test quadratic in the poses)
    Ri = np.linalg.pinv(np.linalg.qr(J, mode="r"))
    P = len(ro) // rows_per
    Ji = np.asarray(Jo, dtype=float).reshape(P, rows_per, -1)
    ei = np.asarray(ro, dtype=float).reshape(P, rows_per)
    S = np.eye(rows_per) + np.matmul(Ji @ (Ri @ Ri.T), Ji.transpose(0, 2, 1))
    return [float(x) for x in np.einsum("pi,pi->p", ei, np.linalg.solve(S, ei[..., None])[..., 0])]


def prediction_scores(evaluate, idx, J, rows_per: int) -> dict:
    """:func:`prediction_chi2` of the poses ``idx`` against a fit: ``{position in idx: χ²}``
    for those that close under the fitted machine.

    ``evaluate(idx)``: the weighted residuals and Jacobian of the poses ``idx`` at the
    fitted state and per pose whether it closed, ``(r, J_o, closed)``; ``J``: the weighted
    Jacobian of the fit.
    """
    if not idx:
        return {}
    r, Jo, closed = evaluate(idx)
    keep = [t for t, c in enumerate(closed) if c]
    if not keep:
        return {}
    sel = np.concatenate([np.arange(t * rows_per, (t + 1) * rows_per) for t in keep])
    return dict(zip(keep, prediction_chi2(J, Jo[sel], r[sel], rows_per)))


def held_out_outliers(evaluate, held, J, rows_per: int, threshold: float, rows) -> list:
    """The held-out poses that a fit does not predict: ``[{"row", "chi2"}]`` where the
    :func:`prediction_chi2` of the pose exceeds ``threshold`` (the outlier quantile).

    A blunder among the held-out poses inflates the held-out rms before and after alike,
    and the outlier test of the fit never sees it.  ``evaluate``, ``J``: as for
    :func:`prediction_scores`; ``rows``: the data-file row of every held-out pose.  A pose
    that does not close under the fitted machine is not tested (it is in ``held_out_failed``).
    """
    return [{"row": rows[t], "chi2": c} for t, c in prediction_scores(evaluate, held, J, rows_per).items()
            if c > threshold]


def restore_consistent(evaluate, flagged_fit, fit, outliers, J, rows_per: int, threshold: float, row_of) -> tuple:
    """After the refit without the flagged outliers: the excluded poses that it predicts within
    ``threshold`` come back.

    A gross error inflates its neighbours in the fit that followed it, so the flagged set can
    hold good poses.  ``flagged_fit``: the poses of that fit, ``fit``: those of the refit,
    ``outliers``: the flagged ``{"row", "chi2"}``; ``evaluate``, ``J``: as for
    :func:`prediction_scores` at the refit.  Returns ``(fit, excluded, outliers, back)``: the
    poses to fit (in the order of ``flagged_fit``), the rows still excluded, their outlier
    records and the restored poses (none: the first three unchanged).
    """
    excluded = sorted(o["row"] for o in outliers)
    out_idx = [k for k in flagged_fit if row_of[k] in set(excluded)]
    back = {out_idx[t] for t, c in prediction_scores(evaluate, out_idx, J, rows_per).items() if c <= threshold}
    if not back:
        return fit, excluded, outliers, back
    rows_back = {row_of[k] for k in back}
    kept = set(fit) | back
    return ([k for k in flagged_fit if k in kept], [r for r in excluded if r not in rows_back],
            [o for o in outliers if o["row"] not in rows_back], back)


def flag_outliers(J, r, rows_per: int, need: int, rows) -> tuple:
    """The outlier poses of a fit (:func:`studentized_outliers` at the χ² quantile of
    tail :data:`OUTLIER_TAIL`, ``rows_per`` degrees of freedom).

    ``rows``: the data-file row of every fitted pose (in the order of the fit).  Returns
    ``(found, outliers, threshold)``: the indices of the outlier poses, per outlier
    ``{"row", "chi2"}`` in row order (the report's ``metrics.outliers``), and the
    quantile.  The quantile is scipy.stats.chi2.isf's own kernel (scipy.special's
    ``chdtri``, the same number), which imports in a fraction of the time of
    scipy.stats (~0.5 s of a cold CLI run).
    """
    from scipy.special import chdtri

    threshold = float(chdtri(rows_per, OUTLIER_TAIL))
    found, stats = studentized_outliers(J, r, rows_per, need, threshold)
    return found, [{"row": rows[j], "chi2": stats[j]} for j in sorted(found)], threshold


#: :func:`fit_warnings` warns when the reduced χ² of a fit exceeds this: residuals about
#: 100 times the stated noise, beyond what unmodelled effects or an optimistic noise figure give.
CHI2_WARNING = 1e4


def fit_warnings(metrics: dict, excluded=(), unit: float = 1e-6, unit_name: str = "µm", seed: int | None = None,
                 not_converged=()) -> list:
    """What a calibration's metrics say against using it (``metrics.warnings`` of calibration.json).

    * A least-squares stage stopped at its evaluation limit (``not_converged``: per stage
      ``{"step", "evaluations"}``, scipy's status 0): the fit is not a least-squares solution, so its
      residuals, outlier flags and χ² are those of an unfinished fit; the other warnings name it first
      among the causes.
    * The calibrated model predicts the held-out poses worse than the nominal one (rms
      ``after > before``, position or orientation): it is not a calibration.
    * The reduced χ² exceeds :data:`CHI2_WARNING`: the residuals are about 100 times the
      stated noise or more.

    A least-squares fit follows gross errors in the data (a point measured metres off, a
    swapped row), and then every identified value is wrong; the warning names the flagged
    outlier rows and, unless they were excluded (``excluded``: the rows left out), how to
    exclude them.  ``unit``, ``unit_name``: how positions are printed (metres times
    1/``unit``); orientations in the matching angle unit (µrad for µm, mrad for mm).  ``seed``:
    the seed that drew the machine's geometry (None for a given geometry), named as a cause:
    data of another seed are another machine.
    """
    angle = {"µm": "µrad", "mm": "mrad"}.get(unit_name, "rad")
    flagged = [o["row"] for o in metrics.get("outliers", [])]
    hint = ""
    if flagged and not excluded:
        hint = (f"; outlier poses flagged at row{'s' if len(flagged) > 1 else ''} {', '.join(map(str, flagged))}: "
                + ("flagged by a fit that did not converge, they need not be outliers; if they hold gross errors, "
                   if not_converged else "")
                + "exclude them (--reject-outliers, reject_outliers=True) or correct the data")
    elif flagged:
        hint = "; the flagged outliers are excluded and it is still so: check the data and the spec"
    if seed is not None:
        hint = (f"; or the data are of another seed (the geometry is drawn from the seed, this is seed {seed}: "
                "give the seed the data were made with)") + hint
    unfinished = "the fit did not converge (above), or " if not_converged else ""
    out = [f"the {c['step']} stage did not converge: it stopped at its evaluation limit ({c['evaluations']} "
           "evaluations), so the calibration is not a least-squares solution and its residuals, chi-square and "
           f"outlier flags are those of an unfinished fit; do not use it as it is{hint}" for c in not_converged]
    worse = []
    for key, un in (("position", unit_name), ("orientation", angle)):
        before, after = metrics.get(f"{key}_rms_before"), metrics.get(f"{key}_rms_after")
        if before is not None and after is not None and after > before:
            worse.append(f"{key} rms {before / unit:.4g} -> {after / unit:.4g} {un}")
    if worse:
        inflated = [o["row"] for o in metrics.get("held_out_outliers", [])]
        held_hint = (f"; held-out row{'s' if len(inflated) > 1 else ''} {', '.join(map(str, inflated))} "
                     f"{'are' if len(inflated) > 1 else 'is'} not predicted by the fit either: a blunder among the "
                     "held-out poses inflates their rms before and after alike" if inflated else "")
        out.append(f"the calibrated model predicts the held-out poses worse than the nominal one "
                   f"({', '.join(worse)}): do not use it; {unfinished}gross errors in the data spoil a least-squares "
                   f"fit{hint}{held_hint}")
    chi2 = metrics.get("chi2_reduced")
    if chi2 is not None and chi2 > CHI2_WARNING:
        out.append(f"the fit's residuals are about {math.sqrt(chi2):.3g} times the stated noise (reduced chi-square "
                   f"{chi2:.3g}): {unfinished}gross errors in the data, a spec that is not this machine, or a stated "
                   f"noise far too small; do not use it before you know which{hint}")
    return out


def evaluation_limit(n_parameters: int) -> int:
    """The evaluation limit of a least-squares stage on ``n_parameters`` unknowns:
    :data:`EVALUATIONS_PER_PARAMETER` per unknown, at least :data:`MAX_EVALUATIONS` (a fixed 60 stopped the
    fine stage of the 6-UPS example before it converged).  A converging stage takes a handful."""
    return max(MAX_EVALUATIONS, EVALUATIONS_PER_PARAMETER * int(n_parameters))


def _fit(inst, measured, positions, rotations, anchor, labels, w, position_only, loss="linear", starts=None,
         max_nfev=None, tol=None, rows=None, name="fit"):
    """``least_squares`` of increments on ``labels`` from ``anchor``; returns (state, result, problem).
    ``rows``: the data-file row of every pose, ``name``: the stage, for the messages."""
    from scipy.optimize import least_squares

    prob = _Problem(inst, measured, positions, rotations, anchor, labels, w, position_only)
    if starts is not None:
        prob.starts = list(starts)
    x0 = np.zeros(len(labels))
    r0 = prob.residuals(x0)
    rows = list(rows) if rows is not None else list(range(1, len(measured) + 1))

    def where(poses):
        shown = ", ".join(str(rows[k]) for k in poses[:8])
        return f"row{'s' if len(poses) > 1 else ''} {shown}{', …' if len(poses) > 8 else ''}"

    bad = [k for k, c in enumerate(prob.cache_cfg) if c is None]
    if bad:
        raise SingularError(
            f"{len(bad)} poses do not close under the start model of the {name} stage ({where(bad)})"
            + ("" if name == "registration" else
               ": the previous stage moved the machine far from its nominal geometry, which gross errors in "
               "the data do (a measured point metres off); check the data"))
    if not np.all(np.isfinite(r0)):
        per = r0.size // len(measured)
        inf = [k for k in range(len(measured)) if not np.all(np.isfinite(r0[k * per:(k + 1) * per]))]
        big = int(np.argmax(np.max(np.abs(positions), axis=1)))
        raise DataError(f"the residuals of {len(inf)} poses overflow ({where(inf)}): a measured value is absurd "
                        f"(row {rows[big]}: |x, y, z| up to {float(np.max(np.abs(positions[big]))):.3g} m)")
    method = "lm" if loss == "linear" else "trf"
    scale = np.array([PARAMETER_SCALE[lab[0] if lab[0] in ("frame", "probe") else "machine"] for lab in labels])
    res = least_squares(prob.residuals, x0, jac=prob.jacobian, x_scale=scale, loss=loss,
                        f_scale=1.0 if loss == "linear" else ROBUST_SCALE, method=method, xtol=tol or FIT_TOL,
                        ftol=tol or FIT_TOL, gtol=tol or FIT_TOL, max_nfev=max_nfev or evaluation_limit(len(labels)))
    state = _apply(anchor, labels, res.x)
    prob.jacobian(res.x)  # refresh warm starts at the solution
    res.initial_cost = float(0.5 * r0 @ r0)
    return state, res, prob


# --------------------------------------------------------------------------------------
# registration and the combined minimal set
# --------------------------------------------------------------------------------------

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


def _labels(inst: Instance, position_only: bool, machine=None) -> list:
    """Candidate columns: the machine's (default: every MDH+β parameter of every limb), frame, probe."""
    if machine is None:
        machine = [(i, p) for i, li in enumerate(inst.limbs) for p in all_parameters(li.n)]
    return list(machine) + [("frame", k) for k in range(6)] + [("probe", k) for k in range(3 if position_only else 6)]


def _order(inst: Instance, labels) -> list:
    """Encoder offsets, then frame, probe, then the other parameters (limb order, base to end)."""
    def key(k):
        a, b = labels[k]
        if a == "frame":
            return (1, 0, k)
        if a == "probe":
            return (2, 0, k)
        li = inst.limbs[a]
        if li.limb.is_joint_variable(b) and b.index in li.measured:
            return (0, a, k)
        return (3, a) + tuple(b.sort_key)

    return sorted(range(len(labels)), key=key)


def _is_offset(inst: Instance, label) -> bool:
    a, b = label
    if a in ("frame", "probe"):
        return False
    li = inst.limbs[a]
    return li.limb.is_joint_variable(b) and b.index in li.measured


def pivoted_order(A, order, forced) -> tuple:
    """Column order for the minimal selection of the column-scaled stack ``A`` (m × C):
    the ``forced`` columns first (in ``order``), then the others by QR with column pivoting
    of their components orthogonal to the forced ones (near ties, within :data:`PIVOT_TIE`, in ``order``).

    Returns the column indices in that order (deterministic).  A greedy walk in the plain preference order keeps the first
    column that is independent *at all*; a nearly dependent one kept early makes the dropped
    parameters regroup into it with coefficients of hundreds, and the nonlinear fit then needs
    kept values far from zero, where the model is no longer the linearized one.  Pivoting
    keeps a well-conditioned basis of the same span.
    """
    A = np.asarray(A, dtype=float)
    forced = [k for k in order if k in set(forced)]
    others = [k for k in order if k not in set(forced)]
    Q = np.zeros((A.shape[0], 0))
    tol = SELECTION_RTOL * (np.linalg.norm(A, 2) if A.size else 0.0)
    for k in forced:
        r = A[:, k] - Q @ (Q.T @ A[:, k])
        r = r - Q @ (Q.T @ r)
        if np.linalg.norm(r) > tol:
            Q = np.column_stack([Q, r / np.linalg.norm(r)])
    if not others:
        return forced
    # greedy pivoting (Businger-Golub): take the column of largest residual norm; among columns within
    # PIVOT_TIE of the largest, the first in the preference order, so that round-off (symmetric
    # geometries have exact ties) cannot change the choice
    R = A[:, others] - Q @ (Q.T @ A[:, others])
    R = R - Q @ (Q.T @ R)
    left = list(range(len(others)))
    picked = []
    while left:
        norms = np.linalg.norm(R[:, left], axis=0)
        top = float(np.max(norms))
        if top <= tol:
            break
        t = next(i for i, v in zip(left, norms) if v >= (1.0 - PIVOT_TIE) * top)
        q = R[:, t] / np.linalg.norm(R[:, t])
        left.remove(t)
        picked.append(t)
        R[:, left] -= np.outer(q, q @ R[:, left])
    picked += left  # dependent on the picked ones: dropped by the selection
    return forced + [others[t] for t in picked]


@dataclass
class ModelSelection:
    """The combined model's columns: ``labels`` (kept), ``candidates``, the regrouping."""

    labels: list
    candidates: list
    dropped: list
    unobservable: list
    regrouping: dict
    rank: int


def selection_sample(configs) -> list:
    """The configurations that decide the minimal set: all of them up to :data:`SELECTION_POSES`, else
    that many evenly spaced (the set is a property of the model, and the selection's stack and column
    pivoting would otherwise grow with the data)."""
    configs = list(configs)
    if len(configs) <= SELECTION_POSES:
        return configs
    return [configs[int(k)] for k in np.linspace(0, len(configs) - 1, SELECTION_POSES).round()]


def combined_selection(inst: Instance, configs, state: MachineState, position_only: bool, w,
                       machine=None, select: bool = True) -> ModelSelection:
    """The truly minimal set of machine + frame + probe over ``configs`` (closed
    configurations of the machine in ``state``), by :func:`minimal_selection` on the
    weighted, column-scaled stack."""
    cand = _labels(inst, position_only, machine)
    rows = _rows(position_only)
    A = (pose_jacobians(inst, list(configs), state, cand)[:, rows] * w[:, None]).reshape(-1, len(cand))
    scale = np.linalg.norm(A, axis=0)
    # a column below ZERO_COLUMN of the largest one is unobservable (e.g. a passive joint's offset):
    # zero it rather than scale round-off up to unit norm
    typical = float(np.max(scale)) if np.any(scale > 0) else 1.0
    A[:, scale <= ZERO_COLUMN * typical] = 0.0
    scale[scale <= ZERO_COLUMN * typical] = 1.0
    if not select:
        return ModelSelection(cand, cand, [], [], {}, int(np.linalg.matrix_rank(A / scale)))
    As = A / scale
    order = _order(inst, cand)
    # encoder offsets, frame and probe first, then the others by column pivoting (:func:`pivoted_order`)
    forced = [k for k in order if cand[k][0] in ("frame", "probe") or _is_offset(inst, cand[k])]
    sel = minimal_selection(As, cand, pivoted_order(As, order, forced), rtol=SELECTION_RTOL)
    kept = [lab for lab in cand if lab in set(sel.kept)]
    regroup = {label_name(d): {label_name(k): c * scale[cand.index(d)] / scale[cand.index(k)] for k, c in co.items()}
               for d, co in sel.coefficients.items() if co}
    return ModelSelection(kept, cand, [label_name(d) for d in sel.dropped], [label_name(d) for d in sel.unobservable],
                          regroup, sel.rank)


def on_variety(inst: Instance) -> bool:
    """Whether the nominal machine lies on a variety that geometric errors leave: a limb
    with conditions held by the closure or a translational platform
    (:func:`symcal.derive.variety.limb_variety`).  Its minimal set is minimal *on the variety*;
    the machine with errors is off it, where more parameters act (see :func:`refine_selection`)."""
    return any(li.limb.has_variety for li in inst.limbs)


def nominal_is_special(inst: Instance) -> bool:
    """Whether :func:`calibrate_measurements` refines the minimal set at the fitted machine
    (:func:`refine_selection`): the machine is on a variety (:func:`on_variety`), or it is
    overconstrained (:func:`~symcal.numeric.kinematics.is_overconstrained`: its nominal machine
    assembles without stress, a machine with errors has finite assembly errors; the planar
    3-RRR's axes are parallel only at nominal).  A mechanism of the paper's family is not."""
    return on_variety(inst) or is_overconstrained(inst)


def refine_selection(inst: Instance, state: MachineState, res, prob, sel: ModelSelection, position_only: bool, w,
                     fit_stage) -> tuple:
    """Re-select the combined minimal set at the fitted machine and fit again while it grows.

    On a variety (:func:`on_variety`) the nominal machine is a special point: parameters
    whose error twists do no work on the variety's wrenches (Eq. 13 there) act on a machine
    with errors, which has left the variety (its held parallelism is broken).  So is the
    nominal machine of an overconstrained mechanism (:func:`nominal_is_special`).  After the fit
    of the nominal minimal set, the set is selected again at the fitted machine (its closed
    configurations); if it is larger, the larger set is fitted from there.  The refit is
    accepted when the weighted residual's χ² falls by more than the ``1 - REFINE_TAIL``
    quantile of χ² with as many degrees of freedom as parameters were added (a likelihood
    ratio test of nested models); at most :data:`REFINE_PASSES` passes.

    Parameters
    ----------
    fit_stage : callable
        ``fit_stage(labels, anchor_state, starts) -> (state, result, problem)``.

    Returns
    -------
    state, result, problem, selection, record
        The accepted fit and ``record`` (``rank_at_nominal``, ``rank_at_estimate``,
        ``passes``: per pass ``rank``, ``parameters``, ``chi2_drop``, ``chi2_needed``,
        ``accepted``), the ``metrics.refinement`` of calibration.json.
    """
    from scipy.special import chdtri  # scipy.stats.chi2.isf's kernel, the same number (scipy.stats imports slowly)

    record = {"rank_at_nominal": sel.rank, "rank_at_estimate": sel.rank, "passes": []}
    for _ in range(REFINE_PASSES):
        closed = prob.configs(res.x)
        if any(c is None for c in closed):
            break
        new = combined_selection(inst, selection_sample(closed), state, position_only, w)
        added = len(new.labels) - len(sel.labels)
        if added <= 0:
            break
        st2, res2, pr2 = fit_stage(new.labels, state, prob.starts)
        drop = float(2.0 * (res.cost - res2.cost))
        need = float(chdtri(added, REFINE_TAIL))
        accepted = drop > need
        record["passes"].append({"rank": int(new.rank), "parameters": len(new.labels), "chi2_drop": drop,
                                 "chi2_needed": need, "accepted": bool(accepted)})
        if not accepted:
            break
        state, res, prob, sel = st2, res2, pr2, new
        record["rank_at_estimate"] = int(new.rank)
    return state, res, prob, sel, record


# --------------------------------------------------------------------------------------
# pose selection
# --------------------------------------------------------------------------------------

def observability(A) -> dict:
    """Observability indices of a (weighted, column-scaled) stacked matrix:
    ``O1 = (Π σ)^(1/C) / sqrt(m)`` (Borm & Menq) and ``σ_min``."""
    s = np.linalg.svd(A, compute_uv=False)
    m, c = A.shape
    if c == 0 or s[-1] <= 0:
        return {"O1": 0.0, "sigma_min": float(s[-1]) if s.size else 0.0}
    return {"O1": float(np.exp(np.mean(np.log(s))) / math.sqrt(m)), "sigma_min": float(s[-1])}


def greedy_selection(blocks, n, eps=1e-6) -> list:
    """Greedy D-optimal choice of ``n`` of the blocks (each rows × C): each step adds the
    block that maximizes ``log det`` of the information matrix.

    The blocks are first expressed in an orthonormal basis of their column span over all
    candidates (SVD of the stacked blocks), so the small regularization ``eps`` and with it
    the choice do not depend on which parameters represent that span."""
    A = np.vstack(blocks)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > s[0] * 1e-12 if s.size and s[0] > 0 else np.zeros(0, dtype=bool)
    T = Vt[keep].T / s[keep]
    blocks = [b @ T for b in blocks]
    C = blocks[0].shape[1]
    M = eps * np.eye(C) * max(1.0, float(np.mean([np.sum(b * b) for b in blocks])) / C)
    chosen, left = [], list(range(len(blocks)))
    same = len({b.shape for b in blocks}) == 1
    S = np.stack(blocks) if same and blocks else None
    for _ in range(n):
        Minv = np.linalg.inv(M)
        best, bk = -np.inf, None
        if S is not None and left:
            # all candidates at once: the same products and LU per block as one by one (stacked
            # matmul and slogdet run the same BLAS/LAPACK calls per matrix); the first largest wins
            B = S[left]
            vals = np.linalg.slogdet(np.eye(B.shape[1]) + np.matmul(np.matmul(B, Minv), np.swapaxes(B, 1, 2)))[1]
            for k, val in zip(left, vals.tolist()):
                if val > best:
                    best, bk = val, k
        else:
            for k in left:
                B = blocks[k]
                val = np.linalg.slogdet(np.eye(B.shape[0]) + B @ Minv @ B.T)[1]
                if val > best:
                    best, bk = val, k
        chosen.append(bk)
        left.remove(bk)
        M = M + blocks[bk].T @ blocks[bk]
    return chosen


# --------------------------------------------------------------------------------------
# simulation
# --------------------------------------------------------------------------------------

def ball_joint_offsets(li) -> set:
    """Nominal names of the translations *inside* the S joints of limb instance ``li``:
    for an S on axes ``j, j+1, j+2`` the common normals ``a_j``, ``a_{j+1}`` and the
    offset ``d_{j+1}`` along the middle axis, which make the three axes miss each other.

    A ball joint has no axes: its centre is one point.  These values are nominally zero
    (the S fixes its intersections) and a real ball joint keeps them zero."""
    from symcal.model.limbs import spherical_joint_of

    out, seen = set(), set()
    joints = li.limb.joints
    for j in range(1, li.n + 1):
        g = spherical_joint_of(joints, j)
        if g is None or g in seen:
            continue
        seen.add(g)
        first, last = g
        for k in range(first, last):
            out.add(f"a{k}")
            if k > first:
                out.add(f"d{k}")
    return out


def draw_true_errors(inst: Instance, rng, scale: float = 1.0) -> list:
    """Complete MDH+β deviations of a simulated true machine, per limb by nominal name
    (encoder offsets up to :data:`OFFSET_LENGTH`/:data:`OFFSET_ANGLE`, structural
    :data:`STRUCT_LENGTH`/:data:`STRUCT_ANGLE`).

    The translations inside a ball joint (:func:`ball_joint_offsets`) stay zero: an S is
    spherical on the real machine too.  (Drawn non-zero, they make the S's inner axis
    angles — absorbed exactly by a spherical S, hence dropped from the minimal set —
    visible at second order: a model error of 1–2 µm and µrad at zero noise on the
    example 3-RPS/3-PRS tripods, which no identification of the first-order minimal set
    can remove.)  The random stream is the same as if they were drawn.  ``scale`` multiplies every
    deviation (the same draws: ``scale = 0.1`` is the same machine built ten times more precisely).
    """
    out = []
    for li in inst.limbs:
        ball = ball_joint_offsets(li)
        e = {}
        for p in all_parameters(li.n):
            sign = rng.choice((-1.0, 1.0))
            if li.limb.is_joint_variable(p):
                top = OFFSET_LENGTH if p.kind == "d" else OFFSET_ANGLE
                v = rng.uniform(0.3, 1.0) * top
            elif p.kind in ("d", "a"):
                v = rng.uniform(*STRUCT_LENGTH)
            else:
                v = rng.uniform(0.2, 1.0) * STRUCT_ANGLE
            e[p.nominal_name] = 0.0 if p.nominal_name in ball else float(scale * sign * v)
        out.append(e)
    return out


def errors_by_limb(errors) -> dict:
    """``{"L1": {"dtheta1": v, …}, …}`` from per-limb dicts by nominal name."""
    return {f"L{i + 1}": {Parameter.parse_nominal(k).name: float(v) for k, v in sorted(
        e.items(), key=lambda kv: Parameter.parse_nominal(kv[0]).sort_key)} for i, e in enumerate(errors)}


def errors_from_json(d: dict, inst: Instance) -> list:
    """Per-limb dicts by nominal name from ``{"L1": {"dtheta1": v}}``."""
    out = [{} for _ in inst.limbs]
    for key, vals in d.items():
        if not (isinstance(key, str) and key.startswith("L") and key[1:].isdigit()) or not 1 <= int(key[1:]) <= len(out):
            raise SpecError(f"errors: limb key must be L1..L{len(out)}, got {key!r}")
        for name, v in vals.items():
            out[int(key[1:]) - 1][Parameter.parse(name).nominal_name] = float(v)
    return out


def measured_poses(inst: Instance, measured, state: MachineState, starts=None) -> tuple:
    """Poses in the tracker frame of measured joint values (N, f) under ``state``.

    ``starts`` (optional): configurations closed at the same joint values without errors
    (:func:`close_with_errors`).  Returns ``(poses (N, 4, 4) with NaN for failed closures,
    configurations (None if failed))``.
    """
    names = state.names()
    T = np.full((len(measured), 4, 4), np.nan)
    measured = np.asarray(measured, dtype=float).reshape(len(measured), inst.n_measured)
    starts = [None] * len(measured) if starts is None else list(starts)
    if is_overconstrained(inst):
        # the least-squares closure of an errored overconstrained machine can be ill-conditioned
        # near home (e.g. the Exechon example): close nominally, then continue in the errors
        home = [k for k, st in enumerate(starts) if st is None]
        for k, c in zip(home, parallel_fk_many(inst, measured[home])):
            starts[k] = False if c is None else list(c.q)  # False: the nominal closure failed, so does the pose
    cfgs = [None] * len(measured)
    direct = [k for k, st in enumerate(starts) if st is None]  # from home, under the errors
    for k, c in zip(direct, parallel_fk_many(inst, measured[direct], errors=names)):
        cfgs[k] = c
    given = [k for k, st in enumerate(starts) if st is not None and st is not False]
    for k, c in zip(given, close_many_with_errors(inst, measured[given], [starts[k] for k in given], names)):
        cfgs[k] = c
    for k, c in enumerate(cfgs):
        if c is not None:
            T[k] = _predicted(c, state)
    return T, cfgs


def close_with_errors(inst: Instance, actuated, start, errors, max_halvings: int = 4):
    """The closure at ``actuated`` under ``errors`` (by Parameter name), from a configuration
    ``start`` closed at the same actuated values under *no* errors: directly, else by
    continuation in the size of the errors (``t errors``, t from 0 to 1, the step halved on failure).

    Raises
    ------
    SingularError
        If even the smallest step fails.
    """
    try:
        return parallel_fk(inst, actuated, start=start, errors=errors)
    except SingularError:
        pass
    return _continue_in_errors(inst, actuated, start, errors, max_halvings)


def close_many_with_errors(inst: Instance, actuated, starts, errors, max_halvings: int = 4) -> list:
    """:func:`close_with_errors` of many poses (``actuated`` (N, f), one start each), the
    direct closures solved together (:func:`~symcal.numeric.kinematics.parallel_fk_many`, bitwise
    :func:`~symcal.numeric.kinematics.parallel_fk`); per pose the configuration, or None where
    :func:`close_with_errors` raises :class:`SingularError`."""
    actuated = np.asarray(actuated, dtype=float).reshape(len(starts), inst.n_measured)
    out = parallel_fk_many(inst, actuated, starts=starts, errors=errors)
    for k, c in enumerate(out):
        if c is None:
            try:
                out[k] = _continue_in_errors(inst, actuated[k], starts[k], errors, max_halvings)
            except SingularError:
                pass
    return out


def _continue_in_errors(inst: Instance, actuated, start, errors, max_halvings: int):
    """:func:`close_with_errors` after its direct closure failed: continuation in the size of the errors."""
    t, h, q = 0.0, 0.25, start
    cfg = None
    while t < 1.0:
        step = min(h, 1.0 - t)
        scaled = [{k: (t + step) * v for k, v in e.items()} for e in errors]
        try:
            cfg = parallel_fk(inst, actuated, start=q, errors=scaled)
        except SingularError:
            h = step / 2
            if h < 0.25 / 2 ** max_halvings:
                # last resort: continue in the actuated values from home, under the full errors
                return parallel_fk(inst, actuated, errors=errors)
            continue
        q, t = list(cfg.q), t + step
    return cfg


def nominal_closures(inst: Instance, measured, errors=None, progress=None) -> list:
    """Closed configurations of measured joint values (N, f), None where the closure fails.

    Every pose continues from home (:func:`~symcal.numeric.kinematics.parallel_fk`), so that
    all are on the assembly branch of home (continuing from a neighbouring pose can
    switch branches).
    """
    measured = np.asarray(measured, dtype=float).reshape(len(measured), inst.n_measured)
    out = []
    for first in range(0, len(measured), 100):  # solved together, 100 at a time (progress between)
        if progress and first:
            progress(f"  {first} of {len(measured)} poses")
        out.extend(parallel_fk_many(inst, measured[first:first + 100], errors=errors))
    return out


def _random_rotation(rng) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.random(random_state=rng).as_matrix()


def simulate_measurements(
    mechanism: Mechanism,
    n_poses: int = 60,
    seed: int = 0,
    noise_position: float = 1e-5,
    noise_orientation: float = 2e-6,
    position_only: bool = False,
    pose_selection: str = "greedy",
    instance: Instance | None = None,
    progress=None,
    error_scale: float = 1.0,
):
    """A rehearsal data set: a true machine, measured by a tracker.

    The true machine is ``build_instance(mechanism, seed)`` (given geometry when the
    spec has it) with complete MDH+β deviations (:func:`draw_true_errors`; the S joints stay spherical), a random
    measurement frame (any rotation, :data:`FRAME_DISTANCE` metres away) and a probe
    :data:`PROBE_OFFSET` from the nominal target with a random orientation.  Poses:
    ``3 n_poses`` nominal configurations sampled over the workspace, ``n_poses``
    chosen greedily (D-optimal on the combined model) or at random; the readings are
    the commanded (nominal) ones, the measurements the true machine's poses plus
    Gaussian noise (per-axis σ).

    Returns
    -------
    data : Measurements
    truth : dict
        JSON-ready: ``spec``, ``seed``, ``errors`` (``{"L1": {"dtheta1": …}}``),
        ``measurement_frame`` (4×4), ``probe`` (4×4), ``noise``, ``observability``.
    """
    say = progress or (lambda msg: None)
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"simulate needs a mechanism, got {type(mechanism).__name__}")
    if pose_selection not in SELECTIONS:
        raise SpecError(f"unknown pose_selection {pose_selection!r}; use 'greedy' or 'random'")
    n_poses = _check_int("n_poses", n_poses, 1, MAX_POSES + MAX_VALIDATION)
    seed = _check_int("seed", seed, 0)
    sp_ = check_noise("noise_position", noise_position)
    so_ = check_noise("noise_orientation", noise_orientation)
    error_scale = check_error_scale(error_scale)
    inst = instance or build_instance(mechanism, seed=seed)
    rng = np.random.default_rng([seed, 7])
    true_err = draw_true_errors(inst, rng, error_scale)
    Rf = _random_rotation(rng)
    d = rng.normal(size=3)
    frame = _pose(Rf, d / np.linalg.norm(d) * rng.uniform(*FRAME_DISTANCE))
    off = rng.normal(size=3)
    probe = _pose(np.eye(3) if position_only else _random_rotation(rng),
                  nominal_target(mechanism) + off / np.linalg.norm(off) * rng.uniform(*PROBE_OFFSET))
    truth_state = MachineState(true_err, frame, probe)
    pool_n = 3 * n_poses + 10
    say(f"sampling {pool_n} candidate poses")
    S = sample_configurations(inst, pool_n, seed=seed + 1)
    confs, true_T = [], []
    pool = [[s[k] for s in S] for k in range(S[0].shape[0])]
    # the true machine must reach the commanded readings (near-singular ones are dropped)
    closed = close_many_with_errors(inst, [inst.measured_values(q) for q in pool], pool, truth_state.names())
    for q, c in zip(pool, closed):
        if c is None:
            continue
        confs.append(q)
        true_T.append(_predicted(c, truth_state))
    if len(confs) < n_poses:
        raise SingularError(f"{inst.name}: only {len(confs)} of {n_poses} poses are reachable by the true machine")
    say("pose selection")
    w = _weights(sp_, so_, position_only)
    nominal = MachineState([{} for _ in inst.limbs], frame, _pose(probe[:3, :3], nominal_target(mechanism)))
    from symcal.numeric.instance import Configuration

    pool_cfgs = [Configuration(tuple(q), limb_frames(inst.limbs[0], q[0], {}, FLOAT)[-1]) for q in confs]
    sel = combined_selection(inst, pool_cfgs[: SELECTION_CONFIGS], nominal, position_only, w)
    rows = _rows(position_only)
    blocks = list(pose_jacobians(inst, pool_cfgs, nominal, sel.labels)[:, rows] * w[:, None])
    scale = np.sqrt(np.sum([np.sum(b * b, axis=0) for b in blocks], axis=0))
    scale[scale == 0] = 1.0
    blocks = [b / scale for b in blocks]
    greedy = greedy_selection(blocks, n_poses)
    rand = [int(k) for k in rng.choice(len(blocks), size=n_poses, replace=False)]
    chosen = greedy if pose_selection == "greedy" else rand
    obs = {"greedy": observability(np.vstack([blocks[k] for k in greedy])),
           "random": observability(np.vstack([blocks[k] for k in rand]))}
    readings = np.array([inst.readings(confs[k]) for k in chosen])
    P = np.array([true_T[k][:3, 3] + rng.normal(scale=sp_, size=3) for k in chosen])
    quats = None
    if not position_only:
        R = np.array([rotation_from_vector(rng.normal(scale=so_, size=3)) @ true_T[k][:3, :3] for k in chosen])
        quats = quaternions_from_rotations(R)
    data = Measurements(readings, P, quats, "<simulated>", tuple(range(1, n_poses + 1)))
    truth = {
        "spec": mechanism.name,
        "seed": seed,
        "errors": errors_by_limb(true_err),
        "measurement_frame": frame.tolist(),
        "probe": probe.tolist(),
        "noise": {"position": sp_, "orientation": so_},
        "position_only": bool(position_only),
        "pose_selection": pose_selection,
        "observability": obs,
        "error_scale": error_scale,
    }
    return data, truth


def truth_state(truth: dict, inst: Instance) -> MachineState:
    """The true machine of a :func:`simulate_measurements` truth dict (or truth.json)."""
    return MachineState(errors_from_json(truth["errors"], inst), np.array(truth["measurement_frame"], dtype=float),
                        np.array(truth["probe"], dtype=float))


# --------------------------------------------------------------------------------------
# calibration from data
# --------------------------------------------------------------------------------------

@dataclass
class Calibration:
    """Outcome of :func:`calibrate_measurements`; :meth:`to_json` is ``calibration.json``."""

    spec: str
    spec_hash: str
    source: str
    position_only: bool
    noise: dict
    parameters: list
    errors: list  # per limb by nominal name (the identified model)
    frame: np.ndarray
    frame_std: list
    probe: np.ndarray
    probe_std: list
    metrics: dict
    regrouping: dict
    dropped: list
    poses: dict
    singular_values: list
    residuals: dict = field(repr=False, default_factory=dict)
    convergence: list = field(default_factory=list)
    seconds: float = 0.0
    settings: dict = field(default_factory=dict)
    simulation: dict | None = None
    #: covariance of the identified machine values, in the order of ``parameters`` (not in the JSON)
    covariance: np.ndarray | None = field(repr=False, default=None)

    def state(self) -> MachineState:
        return MachineState([dict(e) for e in self.errors], self.frame.copy(), self.probe.copy())

    def to_json(self) -> dict:
        """JSON-ready dict (keys documented in the README, "calibration.json")."""
        from symcal.version import symcal_version

        return {
            "format": CALIBRATION_FORMAT,
            "symcal_version": symcal_version(),
            "spec": {"name": self.spec, "hash": self.spec_hash},
            "data": {"source": self.source, **self.poses},
            "units": {"length": "m", "angle": "rad"},
            "position_only": self.position_only,
            "noise": self.noise,
            "parameters": self.parameters,
            "errors": errors_by_limb(self.errors),
            "measurement_frame": {"matrix": _clean(self.frame.tolist()), "std": self.frame_std,
                                  "meaning": "pose of the base frame in tracker coordinates (4x4, p_tracker = T p_base)"},
            "probe": {"matrix": _clean(self.probe.tolist()), "position": _clean(self.probe[:3, 3].tolist()),
                      "std": self.probe_std,
                      "meaning": "pose of the probe in platform coordinates (4x4); position_only: the rotation is not identified"},
            "metrics": self.metrics,
            "regrouping_note": REGROUPING_NOTE,
            "regrouping": self.regrouping,
            "dropped": self.dropped,
            "singular_values": self.singular_values,
            "convergence": self.convergence,
            "seed": self.settings.get("seed"),
            "settings": self.settings,
            **({"simulation": self.simulation} if self.simulation is not None else {}),
        }


def _clean(x):
    if isinstance(x, list):
        return [_clean(v) for v in x]
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def _rms(d, sl):
    d = np.asarray(d)
    if d.size == 0:
        return None
    return float(np.sqrt(np.mean(np.sum(d[:, sl] ** 2, axis=1))))


def calibrate_measurements(
    mechanism: Mechanism,
    data: Measurements,
    noise_position: float = 1e-5,
    noise_orientation: float = 2e-6,
    validation_fraction: float = 0.2,
    reject_outliers: bool = False,
    loss: str = "linear",
    model: str = "minimal",
    seed: int | None = None,
    instance: Instance | None = None,
    spec_hash: str | None = None,
    n_validation: int | None = None,
    progress=None,
) -> Calibration:
    """Identify machine, measurement frame and probe from measured poses (module docstring).

    Parameters
    ----------
    mechanism : Mechanism
    data : Measurements
        Readings and measured poses (position-only when ``data.quaternions`` is None).
    noise_position, noise_orientation : float
        Stated per-axis standard deviations (m, rad): the weights.
    validation_fraction : float
        Share of the poses held out (0 ≤ F ≤ 0.5), chosen by a fixed permutation.
    reject_outliers : bool
        Exclude the flagged outlier poses and fit again.
    loss : {"linear", "soft_l1", "huber", "cauchy"}
        ``least_squares`` loss (robust ones with ``f_scale = 3``, weighted units).
    model : {"minimal", "eq18"}
        The combined truly minimal set, or the paper's Eq. (18) machine set plus
        frame and probe without selection (to show why it is worse).
    seed : int, optional
        The instance when ``instance`` is not given (``build_instance``) and the sampled
        configurations of the minimal set.  Default: the instance's, else the seed that
        ``symcal simulate`` recorded in the data file's header, else 0 (:func:`data_seed`;
        a drawn geometry at another seed than the data's is refused).
    instance : Instance, optional
    spec_hash : str, optional
        Recorded in the result (see :func:`spec_fingerprint`).
    n_validation : int, optional
        Number of held-out poses (overrides ``validation_fraction``).

    Returns
    -------
    Calibration

    Raises
    ------
    DataError
        Too few poses for the minimal set (the message says how many are needed),
        poses that do not determine it, or collinear points.
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"calibrate needs a mechanism, got {type(mechanism).__name__}")
    if not isinstance(data, Measurements):
        raise SpecError(f"data must be Measurements, got {type(data).__name__}")
    if loss not in LOSSES:
        raise SpecError(f"unknown loss {loss!r}; use one of {', '.join(LOSSES)}")
    if model not in MODELS:
        raise SpecError(f"unknown model {model!r}; use 'minimal' or 'eq18'")
    _check_eq18_defined(mechanism, model)
    sp_ = check_noise("noise_position", noise_position)
    so_ = check_noise("noise_orientation", noise_orientation)
    F = _check_number("validation_fraction", validation_fraction)
    if F > MAX_VALIDATION_FRACTION:
        raise SpecError(f"validation_fraction must be at most {MAX_VALIDATION_FRACTION}, got {F}")
    seed = data_seed(mechanism, data, seed, instance)
    inst = instance or build_instance(mechanism, seed=seed)
    src = data.source
    if data.readings.shape[1] != inst.n_measured:
        raise DataError(f"{src}: {data.readings.shape[1]} readings per pose, {mechanism.name} has {inst.n_measured}")
    check_readings(data, inst.home_readings, inst.measured_values(inst.home),  # millimetres, absolute lengths
                   [li.limb.kinds[j - 1] == "P" for li in inst.limbs for j in li.measured], inst.size)
    position_only = data.position_only
    rows_per = 3 if position_only else 6
    w = _weights(sp_, so_, position_only)
    rows = _rows(position_only)
    measured = inst.measured_from_readings(data.readings)
    rotations = None if position_only else data.rotations()
    N = data.n_poses
    row_of = list(data.rows) if data.rows else list(range(1, N + 1))

    # -- 1. nominal closure of every pose
    say(f"nominal forward kinematics of {N} poses")
    nominal = MachineState([{} for _ in inst.limbs], np.eye(4), _pose(np.eye(3), nominal_target(mechanism)))
    cfgs = nominal_closures(inst, measured, progress=say)
    skipped = [row_of[k] for k, c in enumerate(cfgs) if c is None]
    good = [k for k, c in enumerate(cfgs) if c is not None]
    if skipped:
        say(f"{len(skipped)} poses do not close in the nominal model: skipped (rows {skipped[:10]}{'…' if len(skipped) > 10 else ''})")

    # -- validation split (fixed permutation)
    perm = list(np.random.default_rng(VALIDATION_SEED).permutation(len(good)))
    if n_validation is not None:
        n_val = min(n_validation, len(good))
        F = n_val / max(len(good), 1)
    else:
        n_val = int(round(F * len(good)))
        if F > 0 and n_val == 0 and len(good) > 1:
            n_val = 1
    held = sorted(good[k] for k in perm[:n_val])
    fit = sorted(good[k] for k in perm[n_val:])

    def minimal_set(state):
        """The combined model's columns at ``state`` (and whether sampled configurations topped the poses up)."""
        if model != "minimal":
            mach = _eq18_columns(mechanism)
            if len(fit) < 3:  # no selection: the count is that of the candidates
                return ModelSelection(_labels(inst, position_only, mach), [], [], [], {}, 0), False
            return combined_selection(inst, [cfgs[k] for k in fit], state, position_only, w, machine=mach,
                                      select=False), False
        samp = selection_sample(cfgs[k] for k in good)
        topped_up = len(samp) < SELECTION_CONFIGS
        if topped_up:  # top up with sampled configurations: the rank of the model, not of few poses
            try:
                S = sample_configurations(inst, SELECTION_CONFIGS - len(samp), seed=seed + 11)
            except SingularError as exc:
                raise SingularError(f"{inst.name}: cannot sample configurations for the rank: {exc}") from None
            from symcal.numeric.instance import Configuration

            for k in range(S[0].shape[0]):
                q = [s[k] for s in S]
                samp.append(Configuration(tuple(q), limb_frames(inst.limbs[0], q[0], {}, FLOAT)[-1]))
        return combined_selection(inst, samp, state, position_only, w), topped_up

    def check_count(C):
        need = math.ceil(C / rows_per) + 1
        if len(fit) < max(need, 3):
            extra = f" plus {n_val} held out" if n_val else ""
            drawn = (f"; and the seed: {mechanism.name}'s geometry is drawn from it, this is seed {seed}, give the "
                     "seed the data were made with") if inst.geometry == "random" else ""
            lost = (f"; {len(skipped)} of the {N} poses were skipped: their closure fails in the nominal model "
                    f"(check the readings' convention, README{drawn})") if skipped else ""
            raise DataError(
                f"{src}: {len(fit)} usable poses{extra} for {C} parameters ({rows_per} rows per pose): "
                f"at least {max(need, 3)} poses are needed for the fit"
                + (f" ({math.ceil(max(need, 3) / (1 - F))} with validation fraction {F:g})" if F > 0 else "") + lost
            )
        return need

    if len(fit) < 3:  # too few even to register the frame: say how many the minimal set needs (its size does
        check_count(len(minimal_set(nominal)[0].labels))  # not depend on the frame)

    # -- 2. registration
    def registered(fit):
        """The nominal machine with the frame and probe registered on the poses ``fit`` (Kabsch)."""
        say("registration (Kabsch)")
        pts = np.array([cfgs[k].platform[:3, :3] @ nominal.probe[:3, 3] + cfgs[k].platform[:3, 3] for k in fit])
        try:
            frame0 = register(pts, data.positions[fit])
        except DataError as exc:
            raise DataError(f"{src}: {exc}") from None
        probe0 = nominal.probe.copy()
        if not position_only:
            from scipy.spatial.transform import Rotation

            Rp = [(frame0[:3, :3] @ cfgs[k].platform[:3, :3]).T @ rotations[k] for k in fit]
            probe0[:3, :3] = Rotation.from_matrix(np.array(Rp)).mean().as_matrix()
        return MachineState(nominal.errors, frame0, probe0)

    start = registered(fit)

    # -- 3. the combined minimal set (from sampled configurations: a property of the model)
    say("truly minimal set of machine + measurement frame + probe")
    sel, topped_up = minimal_set(start)
    C = len(sel.labels)
    need = check_count(C)
    A = (pose_jacobians(inst, [cfgs[k] for k in fit], start, sel.labels)[:, rows] * w[:, None]).reshape(-1, C)
    cs = np.linalg.norm(A, axis=0)
    cs[cs == 0] = 1.0
    s_data = np.linalg.svd(A / cs, compute_uv=False)
    if model == "minimal" and s_data[-1] <= SELECTION_RTOL * s_data[0]:
        rank = int(np.sum(s_data > SELECTION_RTOL * s_data[0]))
        raise DataError(f"{src}: the {len(fit)} poses determine only {rank} of the {C} parameters of the minimal set; "
                        f"add poses that move every actuated joint")

    conv, unconverged = [], []

    def stage(name, anchor, labels, idx, starts=None, tol=None, max_nfev=None, robust=True, start=False):
        """One least-squares stage; ``robust``: with the calibration's loss (else linear), ``start``: its
        result only starts the next stage (stopped early by design; not a convergence failure)."""
        say(f"{name}: least squares on {len(labels)} parameters, {len(idx)} poses")
        st, res, prob = _fit(inst, measured[idx], data.positions[idx], None if rotations is None else rotations[idx],
                             anchor, labels, w, position_only, loss=loss if robust else "linear", starts=starts,
                             tol=tol, max_nfev=max_nfev, rows=[row_of[k] for k in idx], name=name)
        # the weighted rms of the residuals (a robust loss's cost is not their sum of squares)
        after = float(np.sqrt(float(np.dot(res.fun, res.fun)) / res.fun.size))
        conv.append({"step": name, "iteration": len(conv) + 1, "rms_weighted": after,
                     "parameters": len(labels), "evaluations": int(res.nfev),
                     "rms_weighted_before": float(np.sqrt(2 * res.initial_cost / res.fun.size)),
                     "rms_weighted_after": after, "status": int(res.status)})
        if res.status == 0 and not start:
            unconverged.append({"step": name, "evaluations": int(res.nfev)})
        return st, res, prob

    starts = [list(cfgs[k].q) for k in fit]
    # only the frame and probe parameters that the data determine (a translational platform confounds the
    # probe position with the frame translation: fitted, it drifts along the null direction and turns the
    # true machine's small parasitic rotations into position error)
    frame_probe = [lab for lab in sel.labels if lab[0] in ("frame", "probe")]
    offsets = [(i, li.limb.joint_variable(j)) for i, li in enumerate(inst.limbs) for j in li.measured]

    def stages(start, sel, fit, starts, tag=""):
        """Registration, coarse and fine least squares (and the refinement on a variety) from ``start``
        on the poses ``fit``: (registered state, fitted state, result, problem, selection, refinement)."""
        unconverged.clear()  # a fit again from the start replaces the previous one (it followed the outliers)
        # registration, coarse and (before a robust loss) the first fine fit are linear: they start far
        # from the solution, where every residual is many times the noise and a robust loss would treat
        # them all as outliers (soft_l1 from the registration took the 60 evaluations of every stage and
        # ended 0.7 mm off on clean 3-RPS data); the robust loss continues from the least-squares fit
        reg, _, pr = stage("registration" + tag, start, frame_probe, fit, starts, robust=False)
        coarse, _, pr = stage("coarse" + tag, reg, offsets + frame_probe, fit, pr.starts, tol=COARSE_TOL,
                              max_nfev=COARSE_EVALUATIONS, robust=False, start=True)
        fine, res, pr = stage("fine" + tag, coarse, sel.labels, fit, pr.starts, robust=False,
                              start=loss != "linear")
        if loss != "linear":
            fine, res, pr = stage(f"fine ({loss})" + tag, fine, sel.labels, fit, pr.starts)
        refined = None
        if nominal_is_special(inst):
            fine, res, pr, sel, refined = refine_selection(
                inst, fine, res, pr, sel, position_only, w,
                lambda labels, anchor, starts: stage("refine" + tag, anchor, labels, fit, starts))
        return reg, fine, res, pr, sel, refined

    selected = sel
    reg, fine, res, pr, sel, refined = stages(start, selected, fit, starts)

    warm = {}  # the closures of at_fit, per pose: warm starts

    def at_fit(idx):
        """Weighted residuals, Jacobian and closure of the poses ``idx`` at the fitted state."""
        ph = _Problem(inst, measured[idx], data.positions[idx], None if rotations is None else rotations[idx], fine,
                      sel.labels, w, position_only)
        ph.starts = [list(cfgs[k].q) for k in idx]
        x0 = np.zeros(len(sel.labels))
        r, J = ph.residuals(x0), ph.jacobian(x0)
        warm.update(zip(idx, ph.starts))
        return r, J, [c is not None for c in ph.cache_cfg]

    # -- outliers: studentized per-pose χ² against the stated noise, worst first on the linearized problem
    out_j, outliers, threshold = flag_outliers(res.jac, res.fun, rows_per, need, [row_of[k] for k in fit])
    excluded = []
    if reject_outliers and out_j:
        excluded = sorted(o["row"] for o in outliers)
        say(f"{len(excluded)} outlier poses excluded (rows {excluded}); fitting again from the registration")
        flagged_fit = list(fit)
        fit = [k for i, k in enumerate(fit) if i not in set(out_j)]
        # again from the start: the fit with the outliers followed them (a gross error moves its frame and
        # machine far off, and a fit started there can stay in that basin); "before" is then registered
        # on the kept poses too
        reg, fine, res, pr, sel, refined = stages(registered(fit), selected, fit, [list(cfgs[k].q) for k in fit],
                                                   " (outliers excluded)")
        start_of = {k: pr.starts[i] for i, k in enumerate(fit)}
        fit, excluded, outliers, back = restore_consistent(at_fit, flagged_fit, fit, outliers, res.jac, rows_per,
                                                           threshold, row_of)
        if back:
            say(f"{len(back)} of them agree with the fit without the outliers (rows "
                f"{sorted(row_of[k] for k in back)}): restored; fitting again")
            start_of.update({k: warm[k] for k in back})
            fine, res, pr = stage("fine (consistent poses restored)", fine, sel.labels, fit, [start_of[k] for k in fit])

    # -- uncertainty
    J = res.jac
    m, n = J.shape
    dof = max(m - n, 1)
    chi2_red = float(2 * res.cost / dof) if loss == "linear" else float(np.sum(res.fun ** 2) / dof)
    js = np.linalg.norm(J, axis=0)
    js[js == 0] = 1.0
    U, s, Vt = np.linalg.svd(J / js, full_matrices=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    with np.errstate(divide="ignore"):
        covs = (Vt.T / s ** 2) @ Vt
    cov = covs / np.outer(js, js) * chi2_red
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = covs / np.sqrt(np.outer(np.diag(covs), np.diag(covs)))
    pairs = []
    for a in range(n):
        for b in range(a + 1, n):
            if abs(corr[a, b]) >= STRONG_CORRELATION:
                pairs.append({"a": label_name(sel.labels[a]), "b": label_name(sel.labels[b]), "correlation": float(corr[a, b])})
    pairs.sort(key=lambda d: -abs(d["correlation"]))

    # identified values: machine deviation; frame/probe: increment from the registration
    xt = np.zeros(n)
    for k, lab in enumerate(sel.labels):
        a, b = lab
        if a not in ("frame", "probe"):
            xt[k] = fine.errors[a].get(b.nominal_name, 0.0)
    params = []
    for k, lab in enumerate(sel.labels):
        if lab[0] in ("frame", "probe"):
            continue
        params.append({"name": label_name(lab), "limb": f"L{lab[0] + 1}", "parameter": lab[1].name,
                       "value": float(xt[k]), "std": float(std[k]), "unit": label_unit(lab)})
    machine_idx = [k for k, lab in enumerate(sel.labels) if lab[0] not in ("frame", "probe")]
    machine_cov = cov[np.ix_(machine_idx, machine_idx)]
    fstd = [None] * 6
    pstd = [None] * 6
    for k, lab in enumerate(sel.labels):
        if lab[0] == "frame":
            fstd[lab[1]] = float(std[k])
        elif lab[0] == "probe":
            pstd[lab[1]] = float(std[k])

    # -- held-out rms, before (registration only) and after
    say(f"validation on {len(held)} held-out poses")

    def diffs(state, idx, closed=None):
        if closed is not None:  # configurations already closed under this state's machine
            cc = closed
            T = np.array([_predicted(c, state) for c in cc]).reshape(-1, 4, 4)
        else:
            T, cc = measured_poses(inst, measured[idx], state, starts=[list(cfgs[k].q) for k in idx])
        out, failed = [], []
        for j, k in enumerate(idx):
            if cc[j] is None:
                failed.append(row_of[k])
                continue
            out.append(_pose_difference(T[j], data.positions[k], None if rotations is None else rotations[k]))
        return np.array(out).reshape(-1, 6), failed

    # "before" is the nominal machine: its closures are the nominal ones; "after" on the fitted poses: the
    # closures of the final fit
    hb, fb = diffs(reg, held, [cfgs[k] for k in held])
    ha, fa = diffs(fine, held)
    fb_, _ = diffs(reg, fit, [cfgs[k] for k in fit])
    final_cfgs = pr.configs(res.x)
    fa_, _ = diffs(fine, fit, final_cfgs) if all(c is not None for c in final_cfgs) else diffs(fine, fit)
    held_outliers = held_out_outliers(at_fit, held, res.jac, rows_per, threshold, [row_of[k] for k in held])
    P, O = slice(0, 3), slice(3, 6)
    metrics = {
        "held_out_poses": len(held),
        "fit_poses": len(fit),
        "position_rms_before": _rms(hb, P),
        "position_rms_after": _rms(ha, P),
        "orientation_rms_before": None if position_only else _rms(hb, O),
        "orientation_rms_after": None if position_only else _rms(ha, O),
        "fit_position_rms_before": _rms(fb_, P),
        "fit_position_rms_after": _rms(fa_, P),
        "fit_orientation_rms_before": None if position_only else _rms(fb_, O),
        "fit_orientation_rms_after": None if position_only else _rms(fa_, O),
        "chi2_reduced": chi2_red,
        "condition_number": cond,
        "parameters": n,
        "candidates": len(sel.candidates),
        "strongly_correlated": pairs,
        "strong_correlation_threshold": STRONG_CORRELATION,
        "outliers": outliers,
        "outlier_threshold_chi2": threshold,
        "held_out_failed": sorted(set(fb) | set(fa)),
        "held_out_outliers": held_outliers,
        "loss": loss,
        "model": model,
        "refinement": refined,
    }
    metrics["warnings"] = fit_warnings(metrics, excluded, seed=seed if inst.geometry == "random" else None,
                                       not_converged=unconverged)
    poses = {"poses": N, "skipped": skipped, "held_out": [row_of[k] for k in held], "excluded": excluded}
    # everything that, with the spec and the data, reproduces this calibration
    settings = {
        "seed": seed, "validation_fraction": F, "n_validation": n_validation, "validation_split": VALIDATION_SPLIT,
        "reject_outliers": bool(reject_outliers), "loss": loss, "model": model,
        "selection_configs": SELECTION_CONFIGS, "selection_sampling_seed": seed + 11 if topped_up else None,
    }
    resid = {"held_out_before": hb.tolist(), "held_out_after": ha.tolist(), "fit_before": fb_.tolist(),
             "fit_after": fa_.tolist()}
    return Calibration(
        spec=mechanism.name, spec_hash=spec_hash or spec_fingerprint(mechanism), source=src,
        position_only=position_only, noise={"position": sp_, "orientation": so_}, parameters=params,
        errors=[{k: v for k, v in e.items() if v != 0.0} for e in fine.errors], frame=fine.frame, frame_std=fstd,
        probe=fine.probe, probe_std=pstd, metrics=metrics, regrouping=sel.regrouping, dropped=sel.dropped,
        poses=poses, singular_values=[float(x) for x in s], residuals=resid, convergence=conv,
        seconds=time.perf_counter() - t0, settings=settings, covariance=machine_cov,
    )


def _check_eq18_defined(mechanism, model: str) -> None:
    """Refuse ``model="eq18"`` for an overconstrained mechanism: Eq. (18) assumes the G–K
    count and is not defined with redundant constraints (:mod:`symcal.rank.overconstrained`)."""
    if model == "eq18" and getattr(mechanism, "overconstrained", False):
        raise SpecError(f"{mechanism.name}: --model eq18: Eq. (18) is not defined for an overconstrained mechanism "
                        f"(it assumes the G-K count); use --model minimal")


def _eq18_columns(mechanism) -> list:
    from symcal.derive.identifiability import analyze_mechanism

    cols = []
    for i, a in enumerate(analyze_mechanism(mechanism).limbs):
        ps = [a.model.actuated_offset] if a.limb.actuated else []
        ps += [p for p in a.model.structural if p not in a.unidentifiable]
        cols += [(i, p) for p in sorted(ps, key=lambda p: p.sort_key)]
    return cols


def data_seed(mechanism: Mechanism, data: Measurements, seed: int | None = None,
              instance: Instance | None = None) -> int:
    """The seed of a calibration of ``mechanism`` from ``data``.

    ``seed`` when given, else ``instance.seed``, else 0.  When the mechanism's geometry is
    drawn from the seed (no given geometry) the default is the seed that ``symcal simulate``
    recorded in the data file's header for this mechanism (``data.seed``), and another seed is
    another machine: a ``seed`` other than the instance's is a :class:`SpecError`, one other
    than the data's a :class:`DataError`, naming both seeds.  (A given geometry does not depend
    on the seed, which then only seeds the sampled configurations.)
    """
    if mechanism.geometry is not None:  # the seed only seeds the sampled configurations
        return check_seed(seed if seed is not None else instance.seed if instance is not None else 0)
    recorded = data.seed[1] if data.seed is not None and data.seed[0] == mechanism.name else None
    chosen = seed if seed is not None else instance.seed if instance is not None else recorded
    chosen = 0 if chosen is None else check_seed(chosen)
    if instance is not None and instance.seed != chosen:
        raise SpecError(f"seed {chosen} given with an instance at seed {instance.seed}: {mechanism.name}'s geometry is "
                        "drawn from the seed; give one of them")
    if recorded is not None and recorded != chosen:
        raise DataError(f"{data.source}: the data were simulated for {mechanism.name} at seed {recorded} (the file's "
                        f"header), not at seed {chosen}: {mechanism.name}'s geometry is drawn from the seed, so seed "
                        f"{chosen} is another machine; calibrate with seed {recorded} (--seed {recorded}) or give no seed")
    return chosen


def recorded_seed(calibration, where: str = "") -> int | None:
    """The ``seed`` a calibration was made at (calibration.json's ``seed``, a :class:`Calibration`'s
    settings); None when it is not recorded (a file from before symcal recorded it)."""
    seed = calibration.settings.get("seed") if isinstance(calibration, Calibration) else calibration.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise SpecError(f"{where}seed: expected a non-negative integer (the seed of the calibration), got {seed!r:.40}")
    return seed


def calibration_seed(calibration, seed: int | None, drawn: bool, name: str, where: str = "") -> int:
    """The seed to use a ``calibration`` at: ``seed``, or when it is None the calibration's (0 if it
    recorded none).  ``drawn``: the geometry of mechanism ``name`` is drawn from the seed (no given
    geometry), so another seed than the calibration's is another machine: refused
    (:class:`SpecError`, naming both seeds)."""
    recorded = recorded_seed(calibration, where)
    if seed is None:
        return 0 if recorded is None else recorded
    if drawn and recorded is not None and seed != recorded:
        raise SpecError(f"{where}seed: the calibration was made at seed {recorded}, not at seed {seed}: {name}'s "
                        f"geometry is drawn from the seed, so seed {seed} is another machine; use seed {recorded} "
                        f"(--seed {recorded}) or give no seed")
    return seed


def load_calibration(d: dict, inst: Instance) -> MachineState:
    """The calibrated state of a ``calibration.json`` dict (or a :class:`Calibration`) on the
    instance ``inst``; refused (:func:`calibration_seed`) when ``inst`` is a drawn geometry at
    another seed than the calibration's."""
    if not isinstance(d, (dict, Calibration)) or (isinstance(d, dict) and d.get("format") != CALIBRATION_FORMAT):
        raise SpecError(f"not a symcal calibration (expected format {CALIBRATION_FORMAT!r})")
    calibration_seed(d, inst.seed, inst.geometry == "random", inst.name)
    if isinstance(d, Calibration):
        return d.state()
    return MachineState(errors_from_json(d["errors"], inst), np.array(d["measurement_frame"]["matrix"], dtype=float),
                        np.array(d["probe"]["matrix"], dtype=float))


# --------------------------------------------------------------------------------------
# compensation
# --------------------------------------------------------------------------------------

def _closed_from_home(inst: Instance, actuated, state: MachineState):
    """The configuration closed at ``actuated`` under ``state``'s errors, continued from home (never
    from an earlier closure, so a function of ``actuated`` alone): :func:`measured_poses`, else the
    nominal closure from home continued in the errors (:func:`close_with_errors`).

    Raises
    ------
    SingularError
        If neither closes.
    """
    c = measured_poses(inst, actuated[None, :], state)[1][0]
    if c is None:
        if not any(state.errors):
            raise SingularError("the closure from home failed")
        c = close_with_errors(inst, actuated, list(parallel_fk(inst, actuated).q), state.names())
    return c


def compensate(instance: Instance, calibration, target_poses, weights=None, return_info: bool = False):
    """Readings to command so that the calibrated machine reaches target poses.

    Parameters
    ----------
    instance : Instance
        The nominal instance the calibration was made on.
    calibration : Calibration or dict
        A :class:`Calibration` or the ``calibration.json`` dict.
    target_poses : array_like, shape (N, 4, 4) or (N, 3)
        Probe poses (or points, position only) in the measurement frame.
    weights : array_like, shape (6,), optional
        Row weights of a pose difference; default ``1/σ`` of the calibration's noise.

    Returns
    -------
    readings : ndarray, shape (N, f)
        NaN rows where ``ok`` is False.
    info : dict (with ``return_info``)
        ``residual`` (N, 6) predicted − target in the calibrated model (NaN rows where
        ``ok`` is False), ``ok`` (N,), ``exact`` (bool: at least as many actuated
        joints as target coordinates, see Notes).

    Notes
    -----
    Per target, on its own: Gauss–Newton (``scipy.optimize.least_squares``, at most
    :data:`COMPENSATION_EVALUATIONS` evaluations per stage) on the actuated joint
    values within :data:`COMPENSATION_RANGE` of home, first in the nominal model
    (frame and probe from the calibration), then in the calibrated model from
    there; forward kinematics by :func:`measured_poses` (the closure continued
    from home, never from a previous evaluation, so the function minimized is the
    machine's), the Jacobian from the encoder-offset columns of Eq. (8).

    ``ok`` is decided on the closure from home at the returned readings.  With at
    least as many actuated joints as target coordinates (*exact*: a point on a
    machine with three or more, a pose with six) the target must be reached to
    :data:`COMPENSATION_TOL` (m, and rad for poses).  With fewer, a full-pose target
    is met in the weighted least-squares sense: it must be reached so, or the readings
    must be a stationary point (every column ``J_j`` of the weighted Jacobian has
    ``|J_jᵀ r| ≤`` :data:`COMPENSATION_STATIONARY` ``|J_j| |r|``), and ``residual``
    is the remaining difference.
    """
    from scipy.optimize import least_squares

    inst = instance
    state = load_calibration(calibration, inst)
    noise = calibration.noise if isinstance(calibration, Calibration) else calibration["noise"]
    T = np.asarray(target_poses, dtype=float)
    position = T.ndim == 2
    if (position and T.shape[1:] != (3,)) or (not position and T.shape[1:] != (4, 4)):
        raise SpecError(f"target_poses must have shape (N, 4, 4) or (N, 3), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise SpecError("target_poses must be finite")
    po = bool(position)
    w = _weights(noise["position"], noise["orientation"], po) if weights is None else np.asarray(weights, float)[_rows(po)]
    offsets = [(i, li.limb.joint_variable(j)) for i, li in enumerate(inst.limbs) for j in li.measured]
    nominal = MachineState([{} for _ in inst.limbs], state.frame, state.probe)
    a_home = inst.measured_values(inst.home)
    out = np.full((len(T), inst.n_measured), np.nan)
    resid = np.full((len(T), 6), np.nan)
    ok = np.zeros(len(T), dtype=bool)
    rows = _rows(po)
    exact = inst.n_measured >= rows.stop
    for k in range(len(T)):
        p_t = T[k] if position else T[k][:3, 3]
        R_t = None if position else T[k][:3, :3]
        a = a_home.copy()
        try:
            for st in (nominal, state):
                cache = {}

                def cfg_at(x, st=st, cache=cache):
                    key = x.tobytes()
                    if key not in cache:
                        if not np.all(np.isfinite(x)) or np.max(np.abs(x - a_home)) > COMPENSATION_RANGE:
                            raise SingularError("the solver left the workspace")
                        c = _closed_from_home(inst, x, st)
                        cache.clear()
                        cache[key] = c
                    return cache[key]

                def fun(x, st=st):
                    try:
                        c = cfg_at(x)
                    except SymcalError:
                        return np.full(rows.stop, FAILED_RESIDUAL)
                    T_pred = _predicted(c, st)
                    if not np.all(np.isfinite(T_pred)):
                        return np.full(rows.stop, FAILED_RESIDUAL)
                    return _pose_difference(T_pred, p_t, R_t)[rows] * w

                def jac(x, st=st):
                    c = cfg_at(x)
                    return pose_jacobian(inst, c, st, offsets)[rows] * w[:, None]

                res = least_squares(fun, a, jac=jac, method="trf", xtol=1e-14, ftol=1e-14, gtol=1e-14,
                                    max_nfev=COMPENSATION_EVALUATIONS)
                a = res.x
            c = cfg_at(a)
        except SymcalError:
            continue
        d = _pose_difference(_predicted(c, state), p_t, R_t)
        ok[k] = np.linalg.norm(d[:3]) <= COMPENSATION_TOL and np.linalg.norm(d[3:]) <= COMPENSATION_TOL
        if not (exact or ok[k]):  # reached is the optimum (the gradient test is rounding there)
            J, r = pose_jacobian(inst, c, state, offsets)[rows] * w[:, None], d[rows] * w
            ok[k] = bool(np.all(np.abs(J.T @ r) <= COMPENSATION_STATIONARY * np.linalg.norm(J, axis=0)
                                * np.linalg.norm(r)))
        if ok[k]:
            resid[k] = d
            out[k] = a - a_home + inst.home_readings
    if return_info:
        return out, {"residual": resid, "ok": ok, "exact": exact}
    return out


# --------------------------------------------------------------------------------------
# simulated calibration study (the --simulate path)
# --------------------------------------------------------------------------------------

@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate` (lengths in metres, angles in radians).

    rms values are ``sqrt(mean ||δ||²)`` over the held-out poses against their
    (noisy) measurements; the ``*_true`` values compare the calibrated model with
    the noise-free true poses (available only in simulation).  ``orientation_*``
    is None when only positions are measured.  ``parameters`` lists every
    identified machine value (``limb`` is ``"L1"``…) with the true deviation of
    the same name (not comparable one by one for regrouped values).
    """

    mechanism: str
    model: str
    seed: int
    n_poses: int
    n_validation: int
    n_parameters: int
    position_only: bool
    pose_selection: str
    position_noise: float
    orientation_noise: float
    position_rms_before: float
    position_rms_after: float
    orientation_rms_before: float | None
    orientation_rms_after: float | None
    position_rms_after_true: float
    orientation_rms_after_true: float | None
    iterations: dict
    condition_number: float
    singular_values: list
    observability: dict
    convergence: list
    parameters: list
    dropped: list = field(default_factory=list)
    validation_errors_before: list = field(repr=False, default_factory=list)
    validation_errors_after: list = field(repr=False, default_factory=list)
    seconds: float = 0.0
    skipped: list = field(default_factory=list)
    calibration: dict = field(repr=False, default_factory=dict)

    #: The :class:`Calibration` itself (for the HTML report and ``emit --calibration``); not in the JSON,
    #: whose ``calibration`` key holds its :meth:`Calibration.to_json`.
    fit: object = field(repr=False, compare=False, default=None)

    def to_json(self) -> dict:
        return _clean({f.name: getattr(self, f.name) for f in fields(self) if f.name != "fit"})


def calibrate(
    mechanism: Mechanism,
    seed: int = 0,
    n_poses: int = 40,
    n_validation: int = 20,
    noise_position: float = 1e-5,
    noise_orientation: float = 2e-6,
    position_only: bool = False,
    model: str = "minimal",
    pose_selection: str = "greedy",
    loss: str = "linear",
    progress=None,
    error_scale: float = 1.0,
    reject_outliers: bool = False,
) -> CalibrationResult:
    """Simulated calibration study: :func:`simulate_measurements` then
    :func:`calibrate_measurements` (the same code path as real data), with the
    truth for comparison.

    Parameters
    ----------
    mechanism : Mechanism
    seed : int
        Picks the instance, the true machine, the poses and the noise.
    n_poses, n_validation : int
        Measurement and held-out poses (at most :data:`MAX_POSES` / :data:`MAX_VALIDATION`).
    noise_position, noise_orientation : float
        Per-axis standard deviations of the measurement noise (m, rad).
    position_only : bool
    model : {"minimal", "eq18"}
    pose_selection : {"greedy", "random"}
    loss : str
    progress : callable, optional
    error_scale : float
        Multiplies the simulated machine's deviations (:func:`draw_true_errors`; default 1).
    reject_outliers : bool
        As in :func:`calibrate_measurements`.

    Raises
    ------
    SpecError
        On bad input (counts out of range, unknown model, negative noise).
    """
    t0 = time.perf_counter()
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"calibrate needs a mechanism, got {type(mechanism).__name__}")
    if model not in MODELS:
        raise SpecError(f"unknown model {model!r}; use 'minimal' or 'eq18'")
    _check_eq18_defined(mechanism, model)
    if pose_selection not in SELECTIONS:
        raise SpecError(f"unknown pose_selection {pose_selection!r}; use 'greedy' or 'random'")
    seed = _check_int("seed", seed, 0)
    n_poses = _check_int("n_poses", n_poses, 1, MAX_POSES)
    n_validation = _check_int("n_validation", n_validation, 1, MAX_VALIDATION)
    sp_ = check_noise("noise_position", noise_position)
    so_ = check_noise("noise_orientation", noise_orientation)
    inst = build_instance(mechanism, seed=seed)
    total = n_poses + n_validation
    data, truth = simulate_measurements(mechanism, total, seed=seed, noise_position=sp_, noise_orientation=so_,
                                        position_only=position_only, pose_selection=pose_selection, instance=inst,
                                        progress=progress, error_scale=error_scale)
    try:
        cal = calibrate_measurements(mechanism, data, sp_, so_, n_validation=n_validation, loss=loss,
                                     model=model, seed=seed, instance=inst, progress=progress,
                                     reject_outliers=reject_outliers)
    except DataError as exc:
        raise SpecError(f"n_poses = {n_poses}: {str(exc).split(': ', 1)[-1]}") from None
    cal.simulation = {"seed": seed, "n_poses": n_poses, "n_validation": n_validation, "noise_position": sp_,
                      "noise_orientation": so_, "position_only": bool(position_only), "pose_selection": pose_selection,
                      "instance_seed": seed, "error_scale": truth["error_scale"]}
    # against the noise-free truth on the held-out poses
    ts = truth_state(truth, inst)
    idx = [r - 1 for r in cal.poses["held_out"]]
    measured = inst.measured_from_readings(data.readings[idx])
    Tt, ct = measured_poses(inst, measured, ts)
    Tc, cc = measured_poses(inst, measured, cal.state(), starts=[None if c is None else list(c.q) for c in ct])
    et = np.array([_pose_difference(Tc[j], Tt[j][:3, 3], Tt[j][:3, :3]) for j in range(len(idx))
                   if ct[j] is not None and cc[j] is not None]).reshape(-1, 6)
    true_err = errors_from_json(truth["errors"], inst)
    params = [dict(p, identified=p["value"], true=float(true_err[int(p["limb"][1:]) - 1].get(
        Parameter.parse(p["parameter"]).nominal_name, 0.0))) for p in cal.parameters]
    m = cal.metrics
    it = {c["step"].split(" ")[0]: c["evaluations"] for c in cal.convergence}
    if any(c["step"] == "refine" for c in cal.convergence):
        it["refine"] = sum(c["evaluations"] for c in cal.convergence if c["step"] == "refine")
    return CalibrationResult(
        mechanism=mechanism.name, model=model, seed=seed, n_poses=m["fit_poses"], n_validation=m["held_out_poses"],
        n_parameters=m["parameters"], position_only=bool(position_only), pose_selection=pose_selection,
        position_noise=sp_, orientation_noise=so_,
        position_rms_before=m["position_rms_before"], position_rms_after=m["position_rms_after"],
        orientation_rms_before=m["orientation_rms_before"], orientation_rms_after=m["orientation_rms_after"],
        position_rms_after_true=_rms(et, slice(0, 3)),
        orientation_rms_after_true=None if position_only else _rms(et, slice(3, 6)),
        iterations={"coarse": it.get("coarse", 0), "fine": it.get("fine", 0),
                    **({"refine": it["refine"]} if "refine" in it else {})}, condition_number=m["condition_number"],
        singular_values=cal.singular_values, observability=truth["observability"], convergence=cal.convergence,
        parameters=params, dropped=cal.dropped,
        validation_errors_before=cal.residuals["held_out_before"], validation_errors_after=cal.residuals["held_out_after"],
        seconds=time.perf_counter() - t0, skipped=cal.poses["skipped"], calibration=cal.to_json(), fit=cal,
    )


def format_calibration(cal: Calibration, limit: int | None = None) -> str:
    """A readable summary of a :class:`Calibration` (identified values with their std)."""
    m = cal.metrics
    po = cal.position_only

    def um(x):
        return f"{x * 1e6:.2f} µm"

    def urad(x):
        return f"{x * 1e6:.2f} µrad"

    lines = [
        f"calibration of {cal.spec} from {cal.source} ({'position only' if po else 'full pose'}; lengths in m, angles in rad)",
        f"  poses: {cal.poses['poses']} read, {m['fit_poses']} fitted, {m['held_out_poses']} held out"
        + (f", {len(cal.poses['skipped'])} skipped (closure failed: rows {cal.poses['skipped']})" if cal.poses["skipped"] else "")
        + (f", {len(cal.poses['excluded'])} excluded as outliers" if cal.poses["excluded"] else ""),
        f"  model: {m['parameters']} parameters (truly minimal set of machine + measurement frame + probe, "
        f"from {m['candidates']} candidates)" if m["model"] == "minimal" else f"  model: {m['parameters']} parameters (Eq. 18 set + frame + probe, no selection)",
        f"  stated noise (per axis): {um(cal.noise['position'])}" + ("" if po else f", {urad(cal.noise['orientation'])}"),
        f"  held-out position rms:    before {um(m['position_rms_before'])}  after {um(m['position_rms_after'])}"
        if m["position_rms_before"] is not None else "  held-out: none",
    ]
    if not po and m["orientation_rms_before"] is not None:
        lines.append(f"  held-out orientation rms: before {urad(m['orientation_rms_before'])}  after {urad(m['orientation_rms_after'])}")
    lines += [
        f"  reduced chi-square: {m['chi2_reduced']:.3g}; condition number (scaled): {m['condition_number']:.3g}",
        *([line] if (line := refinement_line(m.get("refinement"))) else []),
        *(f"  WARNING: {w}" for w in m.get("warnings", [])),
        f"  outlier poses (flagged{'' if cal.poses['excluded'] else ', not excluded'}): "
        + (", ".join(f"row {o['row']}" for o in m["outliers"]) or "none"),
        *(["  held-out poses the fit does not predict (blunders in the validation data?): "
           + ", ".join(f"row {o['row']}" for o in m["held_out_outliers"])] if m.get("held_out_outliers") else []),
        f"  strongly correlated pairs (|r| >= {STRONG_CORRELATION}): {len(m['strongly_correlated'])}"
        + "".join(f"\n    {p['a']} ~ {p['b']}: {p['correlation']:+.3f}" for p in m["strongly_correlated"][:5]),
        "  measurement frame (base in tracker): translation " + " ".join(f"{v:+.6f}" for v in cal.frame[:3, 3])
        + ", rotation vector " + " ".join(f"{v:+.6f}" for v in rotation_vector(cal.frame[:3, :3])),
        "  probe (platform coordinates): position " + " ".join(f"{v:+.6f}" for v in cal.probe[:3, 3])
        + ("" if po else ", rotation vector " + " ".join(f"{v:+.6f}" for v in rotation_vector(cal.probe[:3, :3]))),
        "  identified values (regrouped; value ± std):",
    ]
    ps = cal.parameters if limit is None else cal.parameters[:limit]
    for p in ps:
        lines.append(f"    {p['name']:<14} {p['value']:+.4e} ± {p['std']:.1e} {p['unit']}")
    if limit is not None and len(cal.parameters) > limit:
        lines.append(f"    … {len(cal.parameters) - limit} more in the JSON")
    lines.append(f"  time: {cal.seconds:.1f} s")
    return "\n".join(lines)


def refinement_line(refinement) -> str | None:
    """One line on :func:`refine_selection`'s record (``metrics.refinement``), or None."""
    if not refinement or not refinement.get("passes"):
        return None
    ps = refinement["passes"]
    done = sum(1 for q in ps if q["accepted"])
    last = ps[-1]
    why = (f"last pass: {last['parameters']} parameters, chi-square drop {last['chi2_drop']:.3g} "
           f"{'>' if last['accepted'] else '<='} {last['chi2_needed']:.3g}")
    return (f"  minimal set re-selected at the fitted machine, rank {refinement['rank_at_nominal']} at "
            f"nominal -> {refinement['rank_at_estimate']} ({done} of {len(ps)} refits accepted; {why})")


def format_result(res: CalibrationResult) -> str:
    """A readable summary of a :class:`CalibrationResult` (simulated study)."""
    def um(x):
        return f"{x * 1e6:.2f} µm"

    def urad(x):
        return f"{x * 1e6:.2f} µrad"

    o = res.observability
    po = res.position_only
    lines = [
        f"calibration of {res.mechanism} (simulated, seed {res.seed}; lengths in m, angles in rad)",
        f"  model: {res.model}, {res.n_parameters} parameters (machine + measurement frame + probe); {res.n_poses} poses "
        f"({res.pose_selection}), {res.n_validation} held out; {'position only' if po else '6-DOF'} measurement",
        *([f"  poses skipped (closure failed): {len(res.skipped)}"] if res.skipped else []),
        f"  noise (per axis): {um(res.position_noise)}" + ("" if po else f", {urad(res.orientation_noise)}"),
        f"  held-out position rms, against the noisy measurements: before {um(res.position_rms_before)}, "
        f"after {um(res.position_rms_after)}; against the noise-free true poses: {um(res.position_rms_after_true)}",
    ]
    if not po:
        lines.append(
            f"  held-out orientation rms, against the noisy measurements: before {urad(res.orientation_rms_before)}, "
            f"after {urad(res.orientation_rms_after)}; against the noise-free true poses: {urad(res.orientation_rms_after_true)}")
    lines += [
        f"  function evaluations: coarse {res.iterations['coarse']}, fine {res.iterations['fine']}"
        + (f", refine {res.iterations['refine']}" if "refine" in res.iterations else ""),
        *([line] if (line := refinement_line(res.calibration.get("metrics", {}).get("refinement"))) else []),
        f"  condition number (scaled identification matrix): {res.condition_number:.3g}",
        f"  observability O1 / sigma_min: greedy {o['greedy']['O1']:.3g} / {o['greedy']['sigma_min']:.3g}, "
        f"random {o['random']['O1']:.3g} / {o['random']['sigma_min']:.3g}",
        "  identified values (regrouped, ± std) and the true deviation of the same name:",
    ]
    for p in res.parameters:
        lines.append(f"    {p['name']:<14} {p['identified']:+.4e} ± {p['std']:.1e} {p['unit']}   true {p['true']:+.4e}")
    lines.append(f"  time: {res.seconds:.1f} s")
    return "\n".join(lines)


def write_json(path, obj) -> None:
    """Write JSON deterministically (sorted keys off: insertion order; 2-space indent) atomically."""
    text = json.dumps(_clean(obj), indent=2, ensure_ascii=False) + "\n"
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise SymcalError(f"cannot write {path}: {exc.strerror}") from None


__all__ = [
    "Calibration", "CalibrationResult", "MachineState", "calibrate", "calibrate_measurements", "compensate",
    "ball_joint_offsets", "close_many_with_errors", "close_with_errors", "least_squares_closure_model", "draw_true_errors", "format_calibration", "format_result", "greedy_selection", "load_calibration",
    "calibration_seed", "check_noise", "data_seed", "recorded_seed",
    "machine_jacobian", "measured_poses", "observability", "pose_jacobian", "register", "rotation_vector", "rotation_vectors", "simulate_measurements",
    "spec_fingerprint", "truth_state", "combined_selection", "model_parameters", "on_variety", "nominal_is_special", "refine_selection",
    "refinement_line", "check_error_scale",
]


def model_parameters(mechanism: Mechanism, model: str = "minimal", seed: int = 0, analysis=None) -> list:
    """The *machine* parameter columns ``[(limb index, Parameter), ...]`` of a model
    measured in the base frame: ``"minimal"`` the truly minimal set per limb
    (:func:`~symcal.rank.true_rank.true_rank`), ``"eq18"`` the paper's Eq. (18) set."""
    from symcal.derive.identifiability import analyze_mechanism
    from symcal.rank.true_rank import true_rank

    if model not in MODELS:
        raise SpecError(f"unknown model {model!r}; use 'minimal' or 'eq18'")
    if model == "eq18":
        return _eq18_columns(mechanism)
    analysis = analysis or analyze_mechanism(mechanism)
    tr = true_rank(mechanism, seed=seed, configs=20, analysis=analysis, exact_dependencies=False)
    return [(i, Parameter.parse(n)) for i, lr in enumerate(tr.limbs) for n in lr.minimal]
