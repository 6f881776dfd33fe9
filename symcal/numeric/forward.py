"""Forward kinematics of the parallel mechanism: actuated joint values to the closed
configuration and the platform pose, by continuation.

* :func:`parallel_fk` — the closure "all limbs' end frames equal one platform pose"
  solved for the passive joints and the platform pose by damped Newton, with
  continuation from a start configuration (least squares for an overconstrained
  mechanism);
* :func:`parallel_fk_many` — :func:`parallel_fk` of many targets together, in blocks
  (:data:`CLOSURE_BLOCK`), with :class:`~symcal.numeric.closure.FloatClosure`'s batched
  evaluations, bitwise the same configurations;
* :func:`forward_kinematics` — :func:`parallel_fk` over a batch of actuated
  *readings*, in blocks, each configuration warm-started from the nearest one
  already solved; a configuration that does not close gets ``ok = False`` and
  NaN rows instead of failing the batch.

The continuation is written once as a generator of requests (:func:`_fk_steps`)
that one runner (:func:`_run_one`) or a batched one (:func:`_run_many`) serves.
"""

from __future__ import annotations

import numpy as np

from symcal.errors import SingularError, SpecError
from symcal.numeric.closure import FloatClosure, float_closure
from symcal.numeric.instance import FLOAT, Configuration, Instance, check_configuration, errors_per_limb, limb_frames
from symcal.numeric.kinematics import MAX_STEP, _apply, _norm2, _solve, _solve_many, _tangent
from symcal.numeric.newton import is_overconstrained, least_squares_closure
from symcal.runtime.so3 import rotation_from_vector, rotations_from_vectors

#: Targets that :func:`parallel_fk_many` solves together (in flight at once): its memory is
#: bounded by this many continuations' states (about 0.1 MB each for 6-UPS), whatever the count.
CLOSURE_BLOCK = 256
#: Configurations per block of :func:`forward_kinematics`.
FK_BLOCK = 256


def _set_measured(inst: Instance, qs, values):
    out, k = [q.copy() for q in qs], 0
    for q, li in zip(out, inst.limbs):
        for j in li.measured:
            q[j - 1] = values[k]
            k += 1
    return out


def parallel_fk(
    instance: Instance,
    actuated,
    start=None,
    errors=None,
    max_step: float = MAX_STEP,
    tol: float = 1e-13,
) -> Configuration:
    """Forward kinematics of the parallel mechanism by closure (§3.1).

    Solves "every limb's end frame ``K_{n_i+2,i}`` equals one platform pose" for
    the passive joints of all limbs and the platform pose by damped Newton on the
    stacked residuals ``(p_i − p; vee(skew(R_i Rᵀ)))``, continuing from ``start``
    in steps of at most ``max_step`` in the measured joints (tangent predictor,
    Newton corrector; a failed step is halved, down to 1/32 of the first).
    For an overconstrained mechanism (:func:`is_overconstrained`) with errors the stacked
    residuals are more than the unknowns and the corrector is the Gauss–Newton
    of the *least-squares closure* (:func:`least_squares_closure`): with errors
    the pose is the one minimizing the limbs' summed squared residuals, and
    the corrector stops at the gradient ``‖Jᵀ r‖ ≤ max(tol,`` :data:`~symcal.numeric.newton.LS_GRADIENT_TOL` ``)``;
    the nominal machine closes exactly (Newton, residual ``≤ tol``).

    Parameters
    ----------
    instance : Instance
    actuated : array_like, shape (n_measured,)
        Measured joint values, in limb order (one per actuated limb; every joint
        of a serial instance).
    start : Configuration or sequence of arrays, optional
        Closed (nominal) start configuration; default the home configuration.
    errors : list of dict or dict, optional
        Parameter deviations per limb (``{Parameter.name: value}``, see
        :func:`~symcal.numeric.kinematics.limb_fk`): a list with one dict (or None) per limb, or a dict
        ``{limb index: dict}``; simulates an imperfect mechanism.
    max_step : float
        Continuation step in the measured joints.
    tol : float
        Residual norm at which Newton stops.

    Returns
    -------
    Configuration
        ``q`` (tuple of arrays ``(n_i,)``) and ``platform`` (4×4).

    Raises
    ------
    SingularError
        If Newton does not converge or the closure Jacobian is singular.
    """
    inst = instance
    target = np.asarray(actuated, dtype=float).reshape(-1)
    if target.shape != (inst.n_measured,) or not np.all(np.isfinite(target)):
        raise SpecError(f"{inst.name}: expected {inst.n_measured} finite measured joint values, got {np.shape(actuated)}")
    if not (isinstance(max_step, (int, float)) and max_step > 0):
        raise SpecError(f"max_step must be a positive number, got {max_step!r}")
    qs = check_configuration(inst, inst.home if start is None else start)
    errs = errors_per_limb(inst, errors)
    P = limb_frames(inst.limbs[0], qs[0], errs[0], FLOAT)[-1]
    a0 = inst.measured_values(qs)
    if is_overconstrained(inst) and any(errs):
        # with errors an overconstrained machine closes in the least-squares sense (the nominal one
        # closes exactly, by the Newton below, as every mechanism)
        return _least_squares_continuation(inst, qs, P, errs, target, a0, max_step, tol)
    fc = float_closure(inst)
    dev = fc.deviations(errs)
    return _run_one(fc, dev, _fk_steps(inst, fc, dev, fc.flat(qs), P, target, a0, max_step, tol))


def parallel_fk_many(instance: Instance, actuated, starts=None, errors=None, max_step: float = MAX_STEP,
                     tol: float = 1e-13) -> list:
    """:func:`parallel_fk` of many targets, solved together.

    Every target's closure runs the steps of :func:`parallel_fk` (the same
    continuation, Newton iterations and line search, in the same order); their
    evaluations, Jacobians and solves are served in batches over the targets
    (:meth:`~symcal.numeric.closure.FloatClosure.evaluate_many` and friends), bitwise the
    same numbers as one :func:`parallel_fk` call per target
    (``tests/numeric/test_fast_frames.py``).  An overconstrained machine with errors (the
    least-squares closure) is solved target by target.

    Parameters
    ----------
    instance : Instance
    actuated : array_like, shape (B, n_measured)
        Measured joint values per target, as :func:`parallel_fk`'s ``actuated``.
    starts : sequence, optional
        Per target a start configuration (or None: home), as :func:`parallel_fk`'s ``start``.
    errors : list of dict or dict, optional
        One set of parameter deviations for every target, as in :func:`parallel_fk`.
    max_step, tol : float
        As in :func:`parallel_fk`.

    Returns
    -------
    list
        Per target the :class:`Configuration` of :func:`parallel_fk`, or None where it
        raises :class:`SingularError`.
    """
    inst = instance
    targets = np.asarray(actuated, dtype=float)
    if targets.size == 0 and (starts is None or len(starts) == 0):
        return []
    if targets.ndim != 2 or targets.shape[1] != inst.n_measured or not np.all(np.isfinite(targets)):
        raise SpecError(f"{inst.name}: expected (B, {inst.n_measured}) finite measured joint values, "
                        f"got {np.shape(actuated)}")
    if starts is None:
        starts = [None] * targets.shape[0]
    elif len(starts) != targets.shape[0]:
        raise SpecError(f"{inst.name}: {len(starts)} starts for {targets.shape[0]} targets")
    errs = errors_per_limb(inst, errors)
    if is_overconstrained(inst) and any(errs) or targets.shape[0] < 2:
        out = []
        for a, st in zip(targets, starts):
            try:
                out.append(parallel_fk(inst, a, start=st, errors=errors, max_step=max_step, tol=tol))
            except SingularError:
                out.append(None)
        return out
    if not (isinstance(max_step, (int, float)) and max_step > 0):
        raise SpecError(f"max_step must be a positive number, got {max_step!r}")
    fc = float_closure(inst)
    dev = fc.deviations(errs)
    gens = []
    for a, st in zip(targets, starts):
        qs = check_configuration(inst, inst.home if st is None else st)
        P = limb_frames(inst.limbs[0], qs[0], errs[0], FLOAT)[-1]
        gens.append(_fk_steps(inst, fc, dev, fc.flat(qs), P, a, inst.measured_values(qs), max_step, tol))
    done = []
    for lo in range(0, len(gens), CLOSURE_BLOCK):  # blocks: memory bounded, the same numbers
        done += _run_many(fc, dev, gens[lo: lo + CLOSURE_BLOCK])
    return [None if isinstance(r, SingularError) else r for r in done]


def _fk_steps(inst: Instance, fc: FloatClosure, dev, q, P, target, a0, max_step, tol):
    """:func:`parallel_fk`'s closure from the flat start ``q`` (platform ``P``) to the
    measured ``target``, as a generator of requests (:func:`_newton_steps`) that
    :func:`_run_one` or :func:`_run_many` serve; returns the :class:`Configuration`."""
    q, P, _, ev = yield from _newton_steps(fc, q, P, tol)

    def advance(state, a, da):
        q, P, ev = state
        dx = yield ("tangent", ev, da)  # _solve(fc.jacobian(ev), fc.tangent_rhs(ev, da), FLOAT)
        moved = q.copy()
        moved[fc.measured] = a
        # from the predictor _fast_apply(fc, moved, P, dx, 1.0)
        new_q, new_P, _, new_ev = yield from _newton_steps(fc, moved, P, tol, max_iter=12, predictor=dx)
        return new_q, new_P, new_ev

    q, P, _ = yield from _continuation(inst, (q, P, ev), target, a0, max_step, advance)
    return Configuration(tuple(fc.split(q)), P)


def _execute(fc: FloatClosure, dev, request):
    """Serve one request of :func:`_newton_steps` / :func:`_fk_steps`: ``("eval", q, P)``
    the evaluation, ``("trial", q, P, dx, t)`` the point ``_fast_apply(fc, q, P, dx, t)``
    and its evaluation, ``("step", ev)`` the Newton step, ``("tangent", ev, da)`` the
    tangent predictor (either may raise :class:`SingularError`)."""
    kind, ev = request[0], request[1]
    if kind == "eval":
        return fc.evaluate(request[1], request[2], dev)
    if kind == "trial":
        q2, P2 = _fast_apply(fc, *request[1:])
        return q2, P2, fc.evaluate(q2, P2, dev)
    rhs = ev.r if kind == "step" else fc.tangent_rhs(ev, request[2])
    return _solve(fc.jacobian(ev), rhs, FLOAT)


def _run_one(fc: FloatClosure, dev, gen):
    """Drive one request generator to its return value (a :class:`SingularError` it does
    not catch propagates)."""
    try:
        request = next(gen)
        while True:
            try:
                result = _execute(fc, dev, request)
            except SingularError as exc:
                request = gen.throw(exc)
            else:
                request = gen.send(result)
    except StopIteration as stop:
        return stop.value


def _execute_many(fc: FloatClosure, dev, requests: dict) -> dict:
    """Serve the pending requests ``{key: request}`` of several generators at once (the
    same results as :func:`_execute` of each, bitwise: :meth:`FloatClosure.evaluate_many`,
    :meth:`~FloatClosure.jacobian_many`, :meth:`~FloatClosure.tangent_rhs_many`,
    :func:`_solve_many`).  Returns ``{key: (True, result) or (False, SingularError)}``."""
    out = {}
    evals = [(k, r) for k, r in requests.items() if r[0] == "eval"]
    if len(evals) == 1:
        k, r = evals[0]
        out[k] = (True, fc.evaluate(r[1], r[2], dev))
    elif evals:
        evs = fc.evaluate_many(np.array([r[1] for _, r in evals]), np.array([r[2] for _, r in evals]), dev)
        for (k, _), ev in zip(evals, evs):
            out[k] = (True, ev)
    trials = [(k, r) for k, r in requests.items() if r[0] == "trial"]
    if len(trials) == 1:
        k, r = trials[0]
        out[k] = (True, _execute(fc, dev, r))
    elif trials:
        Q2, P2 = _fast_apply_many(fc, np.array([r[1] for _, r in trials]), np.array([r[2] for _, r in trials]),
                                  np.array([r[3] for _, r in trials]), np.array([r[4] for _, r in trials]))
        for (k, _), q2, p2, ev in zip(trials, Q2, P2, fc.evaluate_many(Q2, P2, dev)):
            out[k] = (True, (q2.copy(), p2.copy(), ev))  # own arrays: a view would keep the batch alive
    steps = [(k, r) for k, r in requests.items() if r[0] == "step"]
    tangents = [(k, r) for k, r in requests.items() if r[0] == "tangent"]
    if not steps and not tangents:
        return out
    keys = [k for k, _ in steps] + [k for k, _ in tangents]
    Js = fc.jacobian_many([r[1] for _, r in steps] + [r[1] for _, r in tangents])
    rhs = [r[1].r for _, r in steps]
    if len(tangents) == 1:
        rhs.append(fc.tangent_rhs(tangents[0][1][1], tangents[0][1][2]))
    elif tangents:
        rhs.extend(fc.tangent_rhs_many([r[1] for _, r in tangents], np.array([r[2] for _, r in tangents])))
    for k, res in zip(keys, _solve_many(Js, rhs)):
        out[k] = res
    return out


def _run_many(fc: FloatClosure, dev, gens: list) -> list:
    """Drive request generators together, their requests served in batches
    (:func:`_execute_many`); per generator its return value, or the
    :class:`SingularError` it raised."""
    out = [None] * len(gens)
    pending = {}

    def resume(k, how, value=None):
        gen = gens[k]
        try:
            pending[k] = next(gen) if how == "start" else gen.send(value) if how == "send" else gen.throw(value)
        except StopIteration as stop:
            out[k] = stop.value
            pending.pop(k, None)
        except SingularError as exc:
            out[k] = exc
            pending.pop(k, None)

    for k in range(len(gens)):
        resume(k, "start")
    while pending:
        for k, (ok, value) in _execute_many(fc, dev, dict(pending)).items():
            resume(k, "send" if ok else "throw", value)
    return out


def _continuation(inst: Instance, state, target, a0, max_step, advance):
    """The adaptive continuation of :func:`parallel_fk` in the measured joints, from
    ``a0`` to ``target``: ``advance(state, a, da)`` (tangent predictor, corrector; a
    generator of requests, see :func:`_fk_steps`) moves a closed ``state`` to the
    measured values ``a`` (a step ``da``) or raises :class:`SingularError`; a failed
    step is halved, down to 1/32 of the first, a successful one doubled (at most
    ``max_step`` in any measured joint).  A generator: ``yield from`` it."""
    done, h, min_h = 0.0, None, None
    span = float(np.max(np.abs(target - a0), initial=0.0))
    if span > 0:
        h = min(1.0, max_step / span)
        min_h = h / 32
    while span > 0 and done < 1.0:
        step = min(h, 1.0 - done)
        a = a0 + (target - a0) * (done + step)
        da = (target - a0) * step
        try:
            new_state = yield from advance(state, a, da)
        except SingularError as exc:
            h = step / 2
            if h < min_h:
                raise SingularError(
                    f"{inst.name}: forward kinematics failed at {100 * done:.0f}% of the way to the target: {exc}"
                ) from None
            continue
        state, done = new_state, done + step
        h = min(2 * step, max_step / span)
    return state


def _least_squares_continuation(inst: Instance, qs, P, errs, target, a0, max_step, tol) -> Configuration:
    """:func:`parallel_fk` of an overconstrained machine with errors: the same adaptive
    continuation (:func:`_continuation`), with :func:`least_squares_closure` as the corrector."""
    jac_state = []
    qs, P, _ = least_squares_closure(inst, qs, P, errs, FLOAT, tol, state=jac_state)

    def advance(state, a, da):
        qs, P, jac_state = state
        dx = _tangent(inst, qs, P, errs, da, jac_state)
        guess_q, guess_P = _apply(inst, _set_measured(inst, qs, a), P, dx, 1.0, FLOAT)
        new_state = []
        new_q, new_P, _ = least_squares_closure(inst, guess_q, guess_P, errs, FLOAT, tol, max_iter=12,
                                                state=new_state)
        return new_q, new_P, new_state
        yield  # a generator (of no request) for _continuation

    gen = _continuation(inst, (qs, P, jac_state), target, a0, max_step, advance)
    try:
        next(gen)
    except StopIteration as stop:
        qs, P, _ = stop.value
    return Configuration(tuple(qs), P)


def _fast_apply(fc: FloatClosure, q, P, dx, t):
    """:func:`_apply` on a flat joint vector (the same operations)."""
    P2 = P.copy()
    dv, dw = dx[:3] * t, dx[3:6] * t
    P2[:3, 3] = P[:3, 3] + dv
    P2[:3, :3] = rotation_from_vector(dw) @ P[:3, :3]
    q2 = q.copy()
    q2[fc.passive] = q[fc.passive] + t * dx[6:]
    return q2, P2


def _fast_apply_many(fc: FloatClosure, Q, Ps, DX, ts):
    """:func:`_fast_apply` of several points (rows of ``Q``, ``Ps``, ``DX``, ``ts``), bitwise
    each (:func:`~symcal.runtime.so3.rotations_from_vectors`, the same elementwise operations)."""
    P2 = Ps.copy()
    t = ts[:, None]
    dv, dw = DX[:, :3] * t, DX[:, 3:6] * t
    P2[:, :3, 3] = Ps[:, :3, 3] + dv
    P2[:, :3, :3] = np.matmul(rotations_from_vectors(dw), Ps[:, :3, :3])
    Q2 = Q.copy()
    Q2[:, fc.passive] = Q[:, fc.passive] + t * DX[:, 6:]
    return Q2, P2


def _fast_newton(fc: FloatClosure, q, P, dev, tol, max_iter: int = 30):
    """:func:`~symcal.numeric.newton._newton` in float on a :class:`~symcal.numeric.closure.FloatClosure` (the same
    steps and line search, bitwise the same iterates); returns ``(q, P, residual norm,
    evaluation at the solution)``.  The Jacobian is formed only when a step needs it."""
    return _run_one(fc, dev, _newton_steps(fc, q, P, tol, max_iter))


def _newton_steps(fc: FloatClosure, q, P, tol, max_iter: int = 30, predictor=None):
    """:func:`_fast_newton` as a generator of requests (served by :func:`_execute`):
    ``("eval", q, P)`` receives the evaluation at ``(q, P)``, ``("trial", q, P, dx, t)``
    the point ``_fast_apply(fc, q, P, dx, t)`` and its evaluation, ``("step", ev)`` the
    Newton step ``_solve(fc.jacobian(ev), ev.r)`` (or a thrown :class:`SingularError`).
    ``predictor``: start from ``_fast_apply(fc, q, P, predictor, 1.0)`` instead of ``(q, P)``."""
    if predictor is None:
        ev = yield ("eval", q, P)
    else:
        q, P, ev = yield ("trial", q, P, predictor, 1.0)
    nr = _norm2(ev.r)
    for _ in range(max_iter):
        if nr <= tol:
            return q, P, nr, ev
        dx = yield ("step", ev)
        t = 1.0
        while t >= 1.0 / 64:
            q2, P2, ev2 = yield ("trial", q, P, dx, t)
            n2 = _norm2(ev2.r)
            if n2 < nr:
                break
            t /= 2
        else:
            raise SingularError(f"closure Newton stalled at residual {float(nr):.3g}")
        q, P, ev, nr = q2, P2, ev2, n2
    if nr <= tol:
        return q, P, nr, ev
    raise SingularError(f"closure did not converge in {max_iter} Newton steps (residual {float(nr):.3g})")


def forward_kinematics(instance: Instance, readings, errors=None, block: int = FK_BLOCK,
                       max_step: float = MAX_STEP, tol: float = 1e-13):
    """Forward kinematics of a batch of actuated readings, failures reported per row.

    Readings are converted to MDH joint values
    (:meth:`~symcal.numeric.instance.Instance.measured_from_readings`).  Configurations are
    processed in order of their distance from home (in the readings), in blocks
    of ``block``; each is solved by :func:`parallel_fk` warm-started from the
    nearest configuration solved in an earlier block (or home; a k-d tree over the
    measured values).  A configuration whose closure fails
    (:class:`~symcal.errors.SingularError`: a singularity or the workspace
    boundary between its start and the target) does not fail the batch: its
    ``ok`` is False and its rows are NaN.

    Parameters
    ----------
    instance : Instance
    readings : array_like, shape (B, n_measured) or (n_measured,)
    errors : list of dict or dict, optional
        Parameter deviations per limb, as in :func:`parallel_fk`.
    block : int
        Configurations per block (the warm-start pool is updated between blocks).
    max_step, tol : float
        As in :func:`parallel_fk`.

    Returns
    -------
    poses : ndarray, shape (B, 4, 4) (or (4, 4))
    joints : list of ndarray, shape (B, n_i) (or (n_i,))
    ok : ndarray of bool, shape (B,) (or bool)
    """
    inst = instance
    try:
        r = np.asarray(readings, dtype=float) if not isinstance(readings, str) else None
    except (TypeError, ValueError):
        r = None
    if r is None or r.ndim not in (1, 2) or r.shape[-1] != inst.n_measured or not np.all(np.isfinite(r)):
        raise SpecError(f"{inst.name}: readings must be finite, shape (B, {inst.n_measured}) or ({inst.n_measured},), "
                        f"got {np.shape(readings)}")
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise SpecError(f"block must be a positive integer, got {block!r}")
    single = r.ndim == 1
    targets = inst.measured_from_readings(np.atleast_2d(r))
    errors_per_limb(inst, errors)  # validated once, before the loop
    if isinstance(max_step, bool) or not (isinstance(max_step, (int, float)) and max_step > 0):
        raise SpecError(f"max_step must be a positive number, got {max_step!r}")
    batch = targets.shape[0]
    poses = np.full((batch, 4, 4), np.nan)
    joints = [np.full((batch, li.n), np.nan) for li in inst.limbs]
    ok = np.zeros(batch, dtype=bool)
    home = inst.home
    a_home = inst.measured_values(home)
    pool_a, pool_q = [a_home], [home]
    order = np.argsort(np.linalg.norm(targets - a_home, axis=1), kind="stable")
    from scipy.spatial import cKDTree  # imported here: scipy.spatial costs ~0.3 s of a cold CLI start

    for first in range(0, batch, block):
        tree = cKDTree(np.array(pool_a))
        rows = order[first:first + block]
        _, nearest = tree.query(targets[rows])
        solved = []
        for k, s in zip(rows, np.atleast_1d(nearest)):
            try:
                conf = parallel_fk(inst, targets[k], start=pool_q[int(s)], errors=errors, max_step=max_step, tol=tol)
            except SingularError:
                continue
            poses[k] = conf.platform
            for i, q in enumerate(conf.q):
                joints[i][k] = q
            ok[k] = True
            solved.append((targets[k], list(conf.q)))
        for a, q in solved:
            pool_a.append(a)
            pool_q.append(q)
    if single:
        return poses[0], [q[0] for q in joints], bool(ok[0])
    return poses, joints, ok


__all__ = ["CLOSURE_BLOCK", "FK_BLOCK", "forward_kinematics", "parallel_fk", "parallel_fk_many"]
