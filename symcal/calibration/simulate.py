"""Simulated measurements of a parallel mechanism: a true machine (complete MDH+β errors; ball joints
stay spherical), an arbitrary measurement frame and probe, poses selected greedily (D-optimal)
and data written in exactly the input format.
"""

from __future__ import annotations

import numpy as np

from symcal.calibration.checks import _check_int, check_error_scale, check_noise
from symcal.calibration.closures import close_many_with_errors
from symcal.calibration.measurements import Measurements, quaternions_from_rotations
from symcal.calibration.model import _pose, _predicted, _rows, _weights, MachineState, nominal_target, pose_jacobians
from symcal.calibration.result import errors_by_limb, errors_from_json
from symcal.calibration.selection import combined_selection, greedy_selection, observability
from symcal.calibration.settings import (FRAME_DISTANCE, MAX_POSES, MAX_VALIDATION, OFFSET_ANGLE, OFFSET_LENGTH,
                                         PROBE_OFFSET, SELECTION_CONFIGS, SELECTIONS, STRUCT_ANGLE, STRUCT_LENGTH)
from symcal.errors import SingularError, SpecError
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import all_parameters
from symcal.numeric.instance import Configuration, FLOAT, Instance, limb_frames
from symcal.numeric.build import build_instance
from symcal.runtime.so3 import rotation_from_vector
from symcal.numeric.sampling import sample_configurations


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
    true_err, frame, probe = _true_machine(inst, mechanism, rng, error_scale, position_only)
    truth_state = MachineState(true_err, frame, probe)
    confs, true_T = _reachable_pool(inst, truth_state, 3 * n_poses + 10, seed, n_poses, say)
    say("pose selection")
    w = _weights(sp_, so_, position_only)
    nominal = MachineState([{} for _ in inst.limbs], frame, _pose(probe[:3, :3], nominal_target(mechanism)))
    chosen, obs = _select_poses(inst, confs, nominal, w, position_only, n_poses, rng, pose_selection)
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



def _true_machine(inst: Instance, mechanism, rng, error_scale: float, position_only: bool) -> tuple:
    """:func:`simulate_measurements`'s true machine: ``(errors, frame, probe)`` drawn from ``rng`` in this order."""
    true_err = draw_true_errors(inst, rng, error_scale)
    Rf = _random_rotation(rng)
    d = rng.normal(size=3)
    frame = _pose(Rf, d / np.linalg.norm(d) * rng.uniform(*FRAME_DISTANCE))
    off = rng.normal(size=3)
    probe = _pose(np.eye(3) if position_only else _random_rotation(rng),
                  nominal_target(mechanism) + off / np.linalg.norm(off) * rng.uniform(*PROBE_OFFSET))
    return true_err, frame, probe


def _reachable_pool(inst: Instance, truth_state: MachineState, pool_n: int, seed: int, n_poses: int, say) -> tuple:
    """``pool_n`` sampled nominal configurations that the true machine reaches at their readings, and its
    poses there: ``(configurations, true poses)``."""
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
    return confs, true_T


def _select_poses(inst: Instance, confs, nominal: MachineState, w, position_only: bool, n_poses: int, rng,
                  pose_selection: str) -> tuple:
    """The ``n_poses`` of ``confs`` measured, greedy (D-optimal on the combined model at ``nominal``) or
    random, and the observability of both choices: ``(chosen, observability)``."""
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
    return chosen, obs


def truth_state(truth: dict, inst: Instance) -> MachineState:
    """The true machine of a :func:`simulate_measurements` truth dict (or truth.json)."""
    return MachineState(errors_from_json(truth["errors"], inst), np.array(truth["measurement_frame"], dtype=float),
                        np.array(truth["probe"], dtype=float))


__all__ = ["ball_joint_offsets", "draw_true_errors", "simulate_measurements", "truth_state"]
