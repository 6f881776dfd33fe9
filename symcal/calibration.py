"""Simulated kinematic calibration of a parallel mechanism.

:func:`calibrate` runs a complete closed-loop calibration study on a seeded
numeric instance (:func:`~symcal.geometry.build_instance`):

1. a "true" mechanism is drawn: the instance plus random deviations on the
   *complete* MDH+β parameter set of every limb (every ``θ, d, a, α, β`` incl.
   β and the passive joints' offsets) — encoder offsets up to
   :data:`OFFSET_LENGTH` / :data:`OFFSET_ANGLE`, structural errors of
   :data:`STRUCT_LENGTH` and :data:`STRUCT_ANGLE`;
2. candidate poses are sampled (:func:`~symcal.sampling.sample_configurations`,
   a pool of ``3 n_poses``) and ``n_poses`` measurement poses are chosen greedily
   (D-optimal: maximize ``log det`` of the weighted, column-scaled information
   matrix) or at random; the observability indices of both choices are reported;
3. measurement: the true platform pose (nonlinear model, :func:`parallel_fk`
   with the true deviations at the commanded actuated values) plus Gaussian
   noise of a laser tracker with a 6-DOF probe (per-axis standard deviations
   ``noise_position`` and ``noise_orientation``; ``position_only`` uses the
   position only);
4. coarse step: Gauss–Newton on the actuated encoder offsets only, until the
   update is below 1e-9;
5. fine step: Levenberg–Marquardt on the chosen parameter set — the truly
   minimal set of :func:`~symcal.rank.true_rank` (``model="minimal"``) or the
   paper's Eq. (18) set (``model="eq18"``: actuated offset + structural errors
   that pass Eq. 13) — predictions by :func:`parallel_fk` with the current
   estimates, Jacobian = the Eq. (8) identification matrix evaluated on the
   current estimated geometry at the predicted configuration;
6. validation on held-out poses.

Units: lengths are in the instance's units, treated as metres (noise defaults
1e-5 m = 10 µm and 2e-6 rad); angles in radians.

In a truly minimal model an identified value is the *regrouped* combination
(e.g. a kept parameter absorbs the dropped ones it regroups with), so compare
predicted poses, not individual values.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .errors import SingularError, SpecError
from .geometry import FLOAT, build_instance, limb_frames, rotation_from_vector
from .identification import W_COND_MAX, error_twist, joint_twist, minimal_selection, wrench_complement
from .kinematics import parallel_fk
from .sampling import sample_configurations
from .mechanisms import Mechanism
from .parameters import Parameter, all_parameters

#: Encoder (joint-variable) offsets: magnitude uniform up to these (lengths, radians).
OFFSET_LENGTH = 3e-3
OFFSET_ANGLE = math.radians(1.0)
#: Structural errors: lengths magnitude uniform in this range; angles up to this.
STRUCT_LENGTH = (1e-4, 5e-4)
STRUCT_ANGLE = math.radians(0.05)
#: Coarse-step stop: largest update below this.
COARSE_TOL = 1e-9
MODELS = ("minimal", "eq18")
SELECTIONS = ("greedy", "random")


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate` (lengths in metres, angles in radians).

    rms values are ``sqrt(mean ||δ||²)`` over the held-out poses against their
    (noisy) measurements; the ``*_true`` values compare with the noise-free true
    poses (available only in simulation).  ``orientation_*`` is None when only
    positions are measured.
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
    orientation_rms_after_true: float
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

    def to_json(self) -> dict:
        d = asdict(self)
        for k, v in list(d.items()):
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return d


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------

def _rotvec(R) -> np.ndarray:
    c = max(-1.0, min(1.0, (np.trace(R) - 1) / 2))
    t = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    if t < 1e-8:
        return v
    return v * (t / math.sin(t))


def _pose_error(T_meas, T_pred) -> np.ndarray:
    """``(p_meas − p_pred; log(R_meas R_predᵀ))``."""
    return np.r_[T_meas[:3, 3] - T_pred[:3, 3], _rotvec(T_meas[:3, :3] @ T_pred[:3, :3].T)]


def _jacobian(inst, qs, cols, errs) -> np.ndarray:
    """Eq. (8) identification matrix (6 × len(cols)) at a configuration closed under
    the deviations ``errs``, with the frames of the deviated geometry."""
    frames = [limb_frames(li, q, e, FLOAT) for li, q, e in zip(inst.limbs, qs, errs)]
    c = frames[0][-1][:3, 3]
    Ws = []
    for li, F in zip(inst.limbs, frames):
        Jp = np.array([joint_twist(F, li.limb.kinds[j - 1], j, c) for j in li.passive], dtype=float)
        Jp = Jp.T if Jp.size else np.zeros((6, 0))
        Ws.append(wrench_complement(Jp, li.limb.name, FLOAT))
    W = np.hstack(Ws)
    cw = np.linalg.cond(W)
    if not np.isfinite(cw) or cw > W_COND_MAX:
        raise SingularError(f"{inst.name}: wrenches of actuation and constraint are dependent (cond {cw:.3g})")
    off = np.cumsum([0] + [w.shape[1] for w in Ws])
    Lam = np.zeros((6, len(cols)))
    for k, (i, p) in enumerate(cols):
        Lam[off[i]: off[i + 1], k] = Ws[i].T @ error_twist(frames[i], p, c)
    return np.linalg.solve(W.T, Lam)


def _errors_from(n_limbs, cols, x, base=None) -> list:
    errs = [dict(b) for b in base] if base is not None else [{} for _ in range(n_limbs)]
    for (i, p), v in zip(cols, x):
        errs[i][p.nominal_name] = errs[i].get(p.nominal_name, 0.0) + float(v)
    return errs


def _as_names(errs) -> list:
    return [{Parameter.parse_nominal(k).name: v for k, v in e.items()} for e in errs]


def _draw_true_errors(inst, rng) -> list:
    out = []
    for li in inst.limbs:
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
            e[p.nominal_name] = float(sign * v)
        out.append(e)
    return out


def _check_number(name, v, positive=False):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise SpecError(f"{name} must be a finite number, got {v!r}")
    if v < 0 or (positive and v == 0):
        raise SpecError(f"{name} must be {'positive' if positive else 'non-negative'}, got {v!r}")
    return float(v)


def _check_int(name, v, lo):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise SpecError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def model_parameters(mechanism: Mechanism, model: str = "minimal", seed: int = 0, analysis=None) -> list:
    """The parameter columns ``[(limb index, Parameter), ...]`` of a calibration model.

    ``"minimal"``: the truly minimal set per limb (:func:`~symcal.rank.true_rank`
    on the instance of ``seed``); ``"eq18"``: the paper's Eq. (18) set — the
    actuated encoder offset plus the structural errors that pass Eq. (13).
    """
    from .identifiability import analyze_mechanism
    from .rank import true_rank

    if model not in MODELS:
        raise SpecError(f"unknown model {model!r}; use 'minimal' or 'eq18'")
    analysis = analysis or analyze_mechanism(mechanism)
    cols = []
    if model == "minimal":
        tr = true_rank(mechanism, seed=seed, configs=20, analysis=analysis, exact_dependencies=False)
        for i, lr in enumerate(tr.limbs):
            cols += [(i, Parameter.parse(n)) for n in lr.minimal]
    else:
        for i, a in enumerate(analysis.limbs):
            ps = [a.model.actuated_offset] if a.limb.actuated else []
            ps += [p for p in a.model.structural if p not in a.unidentifiable]
            cols += [(i, p) for p in sorted(ps, key=lambda p: p.sort_key)]
    return cols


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


def _greedy(blocks, n, eps=1e-6) -> list:
    """Greedy D-optimal choice of ``n`` of the blocks (each rows × C)."""
    C = blocks[0].shape[1]
    M = eps * np.eye(C) * max(1.0, float(np.mean([np.sum(b * b) for b in blocks])) / C)
    chosen, left = [], list(range(len(blocks)))
    for _ in range(n):
        Minv = np.linalg.inv(M)
        best, bk = -np.inf, None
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
# calibration
# --------------------------------------------------------------------------------------

def calibrate(
    mechanism: Mechanism,
    seed: int = 0,
    n_poses: int = 40,
    n_validation: int = 20,
    noise_position: float = 1e-5,
    noise_orientation: float = 2e-6,
    position_only: bool = False,
    model: str = "minimal",
    coarse_iterations: int = 5,
    fine_iterations: int = 10,
    pose_selection: str = "greedy",
    progress=None,
) -> CalibrationResult:
    """Simulate the calibration of ``mechanism`` (see the module docstring).

    Parameters
    ----------
    mechanism : Mechanism
    seed : int
        Picks the instance, the true errors, the poses and the noise.
    n_poses, n_validation : int
        Measurement and held-out poses.  ``n_poses`` must give at least as many
        measurement rows as parameters (6 per pose, 3 with ``position_only``).
    noise_position, noise_orientation : float
        Per-axis standard deviations of the measurement noise (m, rad).
    position_only : bool
        Measure the platform point only.
    model : {"minimal", "eq18"}
    coarse_iterations, fine_iterations : int
        Iteration caps of the coarse (encoder offsets) and fine (LM) steps.
    pose_selection : {"greedy", "random"}
        Which choice is used for identification (both are evaluated).
    progress : callable, optional
        Called with short stage messages.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    SpecError
        On bad input.
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"calibrate needs a mechanism, got {type(mechanism).__name__}")
    if model not in MODELS:
        raise SpecError(f"unknown model {model!r}; use 'minimal' or 'eq18'")
    if pose_selection not in SELECTIONS:
        raise SpecError(f"unknown pose_selection {pose_selection!r}; use 'greedy' or 'random'")
    seed = _check_int("seed", seed, 0)
    n_poses = _check_int("n_poses", n_poses, 1)
    n_validation = _check_int("n_validation", n_validation, 1)
    coarse_iterations = _check_int("coarse_iterations", coarse_iterations, 0)
    fine_iterations = _check_int("fine_iterations", fine_iterations, 0)
    sp_ = _check_number("noise_position", noise_position)
    so_ = _check_number("noise_orientation", noise_orientation)
    rows_per = 3 if position_only else 6

    say("analysis and model columns")
    cols = model_parameters(mechanism, model, seed)
    if n_poses * rows_per < len(cols):
        raise SpecError(
            f"n_poses = {n_poses} gives {n_poses * rows_per} measurement rows for {len(cols)} parameters; "
            f"use n_poses >= {math.ceil(len(cols) / rows_per)}"
        )
    inst = build_instance(mechanism, seed=seed)
    rng = np.random.default_rng([seed, 7])
    true_err = _draw_true_errors(inst, rng)
    nominal = [{} for _ in inst.limbs]
    sel_rows = slice(0, 3) if position_only else slice(0, 6)
    # weights: 1/σ per row (σ = 0: use the other's scale or 1)
    wp = 1.0 / sp_ if sp_ > 0 else 1e5
    wo = 1.0 / so_ if so_ > 0 else 5e5
    wrow = np.r_[[wp] * 3, [wo] * 3][sel_rows]

    need = 3 * n_poses + n_validation
    spare = max(2, need // 10)
    say(f"sampling {need + spare} candidate and held-out poses")
    S = sample_configurations(inst, need + spare, seed=seed + 1)
    truth = {}
    confs = []
    for k in range(S[0].shape[0]):
        q = [s[k] for s in S]
        try:  # the true mechanism must reach the commanded pose (near-singular ones are dropped)
            truth[len(confs)] = parallel_fk(inst, inst.measured_values(q), start=q, errors=_as_names(true_err)).platform
        except SingularError:
            continue
        confs.append(q)
    if len(confs) < need:
        raise SingularError(f"{inst.name}: only {len(confs)} of {need} poses are reachable by the true mechanism")
    pool, held = confs[: 3 * n_poses], confs[3 * n_poses: need]
    held_truth = [truth[3 * n_poses + k] for k in range(n_validation)]

    say("observability of the candidate poses")
    blocks = [(_jacobian(inst, q, cols, nominal)[sel_rows] * wrow[:, None]) for q in pool]
    colscale = np.sqrt(np.sum([np.sum(b * b, axis=0) for b in blocks], axis=0))
    colscale[colscale == 0] = 1.0
    blocks = [b / colscale for b in blocks]
    dropped = []
    if position_only:  # the platform point alone does not see every parameter: keep an independent subset
        C = len(cols)
        order = sorted(range(C), key=lambda k: (0 if inst.limbs[cols[k][0]].limb.is_joint_variable(cols[k][1]) else 1, k))
        sel = minimal_selection(np.vstack(blocks), list(range(C)), order, rtol=1e-8)
        keep = sorted(sel.kept)
        dropped = [f"L{cols[k][0] + 1}:{cols[k][1].name}" for k in range(C) if k not in set(keep)]
        cols = [cols[k] for k in keep]
        blocks = [b[:, keep] for b in blocks]
        colscale = colscale[keep]
        if dropped:
            say(f"position only: {len(dropped)} parameters are not seen by the platform point; {len(cols)} kept")
    greedy = _greedy(blocks, n_poses)
    rand = list(rng.choice(len(pool), size=n_poses, replace=False))
    obs = {
        "greedy": observability(np.vstack([blocks[k] for k in greedy])),
        "random": observability(np.vstack([blocks[k] for k in rand])),
    }
    chosen = greedy if pose_selection == "greedy" else rand
    poses = [pool[k] for k in chosen]

    def act(q):
        return inst.measured_values(q)

    def measure(Ts):
        out = []
        for T in Ts:
            Tm = T.copy()
            Tm[:3, 3] = T[:3, 3] + rng.normal(scale=sp_, size=3)
            Tm[:3, :3] = rotation_from_vector(rng.normal(scale=so_, size=3)) @ T[:3, :3]
            out.append(Tm)
        return out

    say(f"measuring {n_poses} + {n_validation} poses")
    meas = measure([truth[k] for k in chosen])
    vtrue = held_truth
    vmeas = measure(vtrue)

    def predict(qs_list, errs, starts):
        names = _as_names(errs)
        outs = []
        for q, st in zip(qs_list, starts):
            outs.append(parallel_fk(inst, act(q), start=st, errors=names))
        return outs

    def residuals(confs_pred, meas_list):
        return np.concatenate([_pose_error(Tm, c.platform)[sel_rows] * wrow for c, Tm in zip(confs_pred, meas_list)])

    def stack(confs_pred, errs, cc):
        return np.vstack([_jacobian(inst, list(c.q), cc, errs)[sel_rows] * wrow[:, None] for c in confs_pred])

    # -- coarse: actuated encoder offsets only
    offs = [(i, li.limb.joint_variable(j)) for i, li in enumerate(inst.limbs) for j in li.measured]
    est = [{} for _ in inst.limbs]
    starts = poses
    conv = []
    it_c = 0
    say("coarse step: encoder offsets (Gauss-Newton)")
    for it_c in range(1, coarse_iterations + 1):
        pred = predict(poses, est, starts)
        starts = [list(c.q) for c in pred]
        r = residuals(pred, meas)
        conv.append({"step": "coarse", "iteration": it_c, "rms_weighted": float(np.sqrt(np.mean(r ** 2)))})
        J = stack(pred, est, offs)
        dx = np.linalg.lstsq(J, r, rcond=None)[0]
        est = _errors_from(len(inst.limbs), offs, dx, est)
        conv[-1]["update"] = float(np.max(np.abs(dx), initial=0.0))
        if conv[-1]["update"] < COARSE_TOL:
            break
    else:
        it_c = coarse_iterations

    # -- fine: Levenberg-Marquardt on the chosen columns
    say(f"fine step: Levenberg-Marquardt on {len(cols)} parameters ({model})")
    pred = predict(poses, est, starts)
    r = residuals(pred, meas)
    cost = float(r @ r)
    lam = 1e-6
    it_f = 0
    for it_f in range(1, fine_iterations + 1):
        conv.append({"step": "fine", "iteration": it_f, "rms_weighted": float(np.sqrt(np.mean(r ** 2)))})
        J = stack(pred, est, cols) / colscale
        A, g = J.T @ J, J.T @ r
        D = np.diag(np.diag(A)) + 1e-12 * np.eye(len(cols))
        accepted = False
        for _ in range(10):
            dz = np.linalg.solve(A + lam * D, g)
            trial = _errors_from(len(inst.limbs), cols, dz / colscale, est)
            try:
                tpred = predict(poses, trial, [list(c.q) for c in pred])
            except SingularError:
                lam *= 10
                continue
            tr = residuals(tpred, meas)
            tcost = float(tr @ tr)
            if tcost <= cost:
                accepted = True
                done = (cost - tcost) <= 1e-10 * cost or np.max(np.abs(dz)) < 1e-12
                est, pred, r, cost = trial, tpred, tr, tcost
                lam = max(lam / 10, 1e-12)
                break
            lam *= 10
        if not accepted or done:
            break
    conv.append({"step": "final", "iteration": it_f, "rms_weighted": float(np.sqrt(np.mean(r ** 2)))})

    # -- condition number of the scaled identification matrix at the chosen poses
    A0 = np.vstack([blocks[k] for k in chosen])
    s = np.linalg.svd(A0, compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf

    # -- validation
    say(f"validating on {n_validation} held-out poses")
    nom = predict(held, nominal, held)
    cal = predict(held, est, held)
    eb = [_pose_error(Tm, c.platform) for c, Tm in zip(nom, vmeas)]
    ea = [_pose_error(Tm, c.platform) for c, Tm in zip(cal, vmeas)]
    et = [_pose_error(Tt, c.platform) for c, Tt in zip(cal, vtrue)]

    def rms(es, sl):
        return float(np.sqrt(np.mean([np.sum(e[sl] ** 2) for e in es])))

    P, O = slice(0, 3), slice(3, 6)
    params = []
    for k, (i, p) in enumerate(cols):
        params.append({"limb": i, "name": p.name, "identified": float(est[i].get(p.nominal_name, 0.0)),
                       "true": true_err[i][p.nominal_name]})
    return CalibrationResult(
        mechanism=mechanism.name, model=model, seed=seed, n_poses=n_poses, n_validation=n_validation,
        n_parameters=len(cols), position_only=bool(position_only), pose_selection=pose_selection,
        position_noise=sp_, orientation_noise=so_,
        position_rms_before=rms(eb, P), position_rms_after=rms(ea, P),
        orientation_rms_before=None if position_only else rms(eb, O),
        orientation_rms_after=None if position_only else rms(ea, O),
        position_rms_after_true=rms(et, P), orientation_rms_after_true=rms(et, O),
        iterations={"coarse": it_c, "fine": it_f}, condition_number=cond,
        singular_values=[float(x) for x in s], observability=obs, convergence=conv, parameters=params, dropped=dropped,
        validation_errors_before=[[float(x) for x in e] for e in eb],
        validation_errors_after=[[float(x) for x in e] for e in ea],
        seconds=time.perf_counter() - t0,
    )


def format_result(res: CalibrationResult) -> str:
    """A readable summary of a :class:`CalibrationResult`."""
    def um(x):
        return "n/a" if x is None else f"{x * 1e6:.2f} µm"

    def urad(x):
        return "n/a" if x is None else f"{x * 1e6:.2f} µrad"

    o = res.observability
    lines = [
        f"calibration of {res.mechanism} (simulated, seed {res.seed}; lengths in m)",
        f"  model: {res.model}, {res.n_parameters} parameters; {res.n_poses} poses ({res.pose_selection}), "
        f"{res.n_validation} held out; {'position only' if res.position_only else '6-DOF'} measurement",
        *([f"  not seen by positions only (dropped): {len(res.dropped)}"] if res.dropped else []),
        f"  noise (per axis): {um(res.position_noise)}, {urad(res.orientation_noise)}",
        f"  held-out position rms:    before {um(res.position_rms_before)}  after {um(res.position_rms_after)}"
        f"  (vs true {um(res.position_rms_after_true)})",
        f"  held-out orientation rms: before {urad(res.orientation_rms_before)}  after {urad(res.orientation_rms_after)}"
        f"  (vs true {urad(res.orientation_rms_after_true)})",
        f"  iterations: coarse {res.iterations['coarse']}, fine {res.iterations['fine']}",
        f"  condition number (scaled identification matrix): {res.condition_number:.3g}",
        f"  observability O1 / sigma_min: greedy {o['greedy']['O1']:.3g} / {o['greedy']['sigma_min']:.3g}, "
        f"random {o['random']['O1']:.3g} / {o['random']['sigma_min']:.3g}",
        f"  time: {res.seconds:.1f} s",
    ]
    return "\n".join(lines)


__all__ = ["calibrate", "CalibrationResult", "format_result", "model_parameters", "observability"]
