"""The float fast paths of the kinematics (issue 14) are bitwise the generic ones.

:func:`symcal.numeric.instance.limb_frames` for float64 builds all links of a limb in one
array and caches the nominal trigonometry; :func:`symcal.numeric.kinematics` fills the
platform-rotation columns of the closure Jacobian in closed form.  Both must give
exactly (``==``, not approximately) the numbers of the generic formulas
(:func:`~symcal.numeric.instance.mdh_matrix`, :func:`~symcal.numeric.instance.tool_matrix` and the
matrix products), with and without parameter deviations, so that sampling, the true
rank and calibration results are unchanged.
"""

from __future__ import annotations

import numpy as np
import pytest

from symcal.numeric.build import build_instance
from symcal.numeric.instance import FLOAT, limb_frames, mdh_matrix, tool_matrix
from symcal.numeric.kinematics import closure_jacobian
from symcal.model.mechanisms import catalog_mechanism
from symcal.model.parameters import all_parameters

MECHANISMS = ["3-RPS", "6-UPS", "3-UPS&UP", "3-PRS"]


def _generic_frames(li, q, errors):
    """Eq. (1) link by link with mdh_matrix / tool_matrix (the generic backend path)."""
    n, kinds = li.n, li.limb.kinds
    F = [li.base]
    for j in range(n + 2):
        vals = []
        for kind in ("theta", "d", "a", "alpha", "beta") if j <= n else ("theta", "d"):
            joint = 1 <= j <= n and ((kind == "theta" and kinds[j - 1] == "R") or (kind == "d" and kinds[j - 1] == "P"))
            v = q[j - 1] if joint else li.nominal[f"{kind}{j}"]
            if f"{kind}{j}" in errors:
                v = v + float(errors[f"{kind}{j}"])
            vals.append(v)
        F.append(F[-1] @ (mdh_matrix(FLOAT, *vals) if j <= n else tool_matrix(FLOAT, *vals)))
    return F


@pytest.mark.parametrize("name", MECHANISMS)
def test_float_frames_are_bitwise_the_generic_ones(name):
    inst = build_instance(catalog_mechanism(name), seed=2)
    rng = np.random.default_rng(5)
    for li in inst.limbs:
        for trial in range(4):
            q = li.home + rng.uniform(-0.4, 0.4, size=li.n)
            names = [p.nominal_name for p in all_parameters(li.n)]
            errors = {} if trial == 0 else {k: float(rng.normal(scale=1e-3)) for k in rng.choice(names, size=6)}
            fast = limb_frames(li, q, errors, FLOAT)
            slow = _generic_frames(li, q, errors)
            assert len(fast) == len(slow) == li.n + 3
            for a, b in zip(fast, slow):
                assert np.array_equal(a, b)


@pytest.mark.parametrize("name", ["3-RPS", "6-UPS"])
def test_closure_jacobian_rotation_columns(name):
    """The platform-rotation columns equal -vee(E [e_k]x) computed with the products."""
    inst = build_instance(catalog_mechanism(name), seed=0)
    J = closure_jacobian(inst, inst.home)
    P = limb_frames(inst.limbs[0], inst.home[0], {}, FLOAT)[-1]
    for i, (li, q) in enumerate(zip(inst.limbs, inst.home)):
        E = limb_frames(li, q, {}, FLOAT)[-1][:3, :3] @ P[:3, :3].T
        for k in range(3):
            S = np.zeros((3, 3))
            S[[2, 0, 1][k], [1, 2, 0][k]], S[[1, 2, 0][k], [2, 0, 1][k]] = 1.0, -1.0
            M = E @ S
            vee = np.array([(M[2, 1] - M[1, 2]) / 2, (M[0, 2] - M[2, 0]) / 2, (M[1, 0] - M[0, 1]) / 2])
            assert np.array_equal(J[6 * i + 3:6 * i + 6, 3 + k], -vee)


# --------------------------------------------------------------------------------------
# The closure system vectorised over limbs (symcal.numeric.closure) and parallel_fk on it
# --------------------------------------------------------------------------------------

def _same_bits(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def _deviations(inst, rng, count):
    names = [[p.nominal_name for p in all_parameters(li.n)] for li in inst.limbs]
    return [{k: float(rng.normal(scale=1e-3)) for k in rng.choice(nm, size=count)} for nm in names]


@pytest.mark.parametrize("name", MECHANISMS + ["3-UPU"])
def test_float_closure_is_bitwise_the_per_limb_system(name):
    """Residuals, Jacobian and tangent right-hand side of FloatClosure equal, bit for bit
    (signed zeros included), those of kinematics._system / _tangent at perturbed
    configurations, with and without deviations (limbs of different joint counts in 3-UPS&UP)."""
    from symcal.numeric.closure import float_closure
    from symcal.numeric.kinematics import _system, _tangent

    inst = build_instance(catalog_mechanism(name), seed=1)
    fc = float_closure(inst)
    assert float_closure(inst) is fc
    rng = np.random.default_rng(11)
    for trial in range(4):
        qs = [li.home + rng.uniform(-0.3, 0.3, size=li.n) for li in inst.limbs]
        errs = [{} for _ in inst.limbs] if trial == 0 else _deviations(inst, rng, 3 + 5 * trial)
        P = limb_frames(inst.limbs[0], qs[0], errs[0], FLOAT)[-1]
        P[:3, 3] += rng.normal(scale=1e-2, size=3)
        r, J, F = _system(inst, qs, P, errs, FLOAT)
        ev = fc.evaluate(fc.flat(qs), P, fc.deviations(errs))
        assert _same_bits(ev.r, r)
        assert _same_bits(fc.jacobian(ev), J)
        da = rng.uniform(-0.05, 0.05, size=inst.n_measured)
        rhs = fc.tangent_rhs(ev, da)
        J2 = fc.jacobian(ev)
        assert _same_bits(np.linalg.solve(J2, -rhs), _tangent(inst, qs, P, errs, da, [J, F]))


def _reference_parallel_fk(inst, target, errors=None, max_step=0.05, tol=1e-13):
    """The per-limb continuation of parallel_fk before the vectorised closure (issue 14)."""
    from symcal.errors import SingularError
    from symcal.numeric.instance import Configuration, errors_per_limb
    from symcal.numeric.forward import _set_measured
    from symcal.numeric.kinematics import _apply, _tangent
    from symcal.numeric.newton import _newton

    qs, errs = inst.home, errors_per_limb(inst, errors)
    P = limb_frames(inst.limbs[0], qs[0], errs[0], FLOAT)[-1]
    a0 = inst.measured_values(qs)
    state = []
    qs, P, _ = _newton(inst, qs, P, errs, FLOAT, tol, state=state)
    done, span = 0.0, float(np.max(np.abs(target - a0), initial=0.0))
    h = min(1.0, max_step / span)
    min_h = h / 32
    while done < 1.0:
        step = min(h, 1.0 - done)
        a, da = a0 + (target - a0) * (done + step), (target - a0) * step
        try:
            dx = _tangent(inst, qs, P, errs, da, state)
            gq, gP = _apply(inst, _set_measured(inst, qs, a), P, dx, 1.0, FLOAT)
            new_state = []
            nq, nP, _ = _newton(inst, gq, gP, errs, FLOAT, tol, max_iter=12, state=new_state)
        except SingularError:
            h = step / 2
            if h < min_h:
                raise
            continue
        qs, P, done, state = nq, nP, done + step, new_state
        h = min(2 * step, max_step / span)
    return Configuration(tuple(qs), P)


@pytest.mark.parametrize("name", ["3-RPS", "6-UPS", "3-UPS&UP"])
def test_parallel_fk_is_bitwise_the_per_limb_continuation(name):
    from symcal.errors import SingularError
    from symcal.numeric.forward import parallel_fk

    inst = build_instance(catalog_mechanism(name), seed=0)
    rng = np.random.default_rng(3)
    a_home = inst.measured_values(inst.home)
    solved = 0
    for trial in range(10):
        target = a_home + rng.uniform(-0.08, 0.08, size=a_home.shape)
        errs = None if trial % 2 == 0 else [{"d" + k: v for k, v in d.items()} for d in _deviations(inst, rng, 8)]
        try:
            want = _reference_parallel_fk(inst, target, errs)
        except SingularError:
            with pytest.raises(SingularError):
                parallel_fk(inst, target, errors=errs)
            continue
        got = parallel_fk(inst, target, errors=errs)
        solved += 1
        assert _same_bits(got.platform, want.platform)
        assert all(_same_bits(a, b) for a, b in zip(got.q, want.q))
    assert solved >= 3


def test_outlier_threshold_kernel_is_scipy_stats_chi2():
    """calibrate's outlier threshold uses scipy.special.chdtri (scipy.stats is slow to import):
    the same numbers as scipy.stats.chi2.isf for every block size."""
    from scipy.special import chdtri
    from scipy.stats import chi2

    from symcal.calibration.settings import OUTLIER_TAIL

    for rows in range(1, 13):
        assert float(chdtri(rows, OUTLIER_TAIL)) == float(chi2.isf(OUTLIER_TAIL, rows))


def test_surely_conditioned_never_accepts_what_the_svd_refuses():
    """The bound ‖J‖_F‖J⁻¹‖_F that lets kinematics._solve skip the SVD: whenever it accepts,
    numpy's SVD condition number is within SINGULAR_COND; singular and nearly singular
    matrices go to the SVD (and are refused there)."""
    from symcal.errors import SingularError
    from symcal.numeric.kinematics import SINGULAR_COND, _solve, _surely_conditioned

    rng = np.random.default_rng(0)
    accepted = 0
    for size in (6, 18, 36):
        for scale in (0.0, 1e-3, 1e-6, 1e-9, 1e-12, 1e-15):
            for _ in range(5):
                U, _ = np.linalg.qr(rng.normal(size=(size, size)))
                V, _ = np.linalg.qr(rng.normal(size=(size, size)))
                s = np.ones(size)
                s[-1] = scale
                J = (U * s) @ V.T
                if _surely_conditioned(J):
                    accepted += 1
                    assert np.linalg.cond(J) <= SINGULAR_COND
                if not np.linalg.cond(J) <= SINGULAR_COND:
                    assert not _surely_conditioned(J)
                    with pytest.raises(SingularError):
                        _solve(J, np.ones(size), FLOAT)
    assert accepted >= 30  # the well-conditioned ones (scale >= 1e-6) take the short way
    assert not _surely_conditioned(np.zeros((6, 6)))


@pytest.mark.parametrize("name", ["3-UPS&UP", "6-UPS"])
def test_float_closure_limb_frames_and_closure_jacobian(name):
    """FloatClosure.limb_frames (used by the calibration's machine Jacobian) is bitwise
    limb_frames of every limb, and closure_jacobian (on FloatClosure) is _system's."""
    from symcal.numeric.closure import float_closure
    from symcal.numeric.kinematics import _system

    inst = build_instance(catalog_mechanism(name), seed=3)
    fc = float_closure(inst)
    rng = np.random.default_rng(8)
    for trial in range(3):
        qs = [li.home + rng.uniform(-0.2, 0.2, size=li.n) for li in inst.limbs]
        errs = [{} for _ in inst.limbs] if trial == 0 else _deviations(inst, rng, 40)
        got = fc.limb_frames(qs, errs)
        for li, q, e, F in zip(inst.limbs, qs, errs, got):
            want = limb_frames(li, q, e, FLOAT)
            assert len(F) == len(want) and all(_same_bits(a, b) for a, b in zip(F, want))
    qs = inst.home
    P = limb_frames(inst.limbs[0], qs[0], {}, FLOAT)[-1]
    assert _same_bits(closure_jacobian(inst, qs), _system(inst, qs, P, [{} for _ in inst.limbs], FLOAT)[1])


def test_float_closure_cache_does_not_keep_instances_alive():
    import gc
    import weakref

    from symcal.numeric.closure import float_closure

    inst = build_instance(catalog_mechanism("3-RPS"), seed=4)
    float_closure(inst)
    ref = weakref.ref(inst)
    del inst
    gc.collect()
    assert ref() is None


def test_deviation_memo_is_keyed_by_the_exact_values():
    """FloatClosure.deviations reuses the fixed part of an equal deviation set (names and
    float64 bits), and never that of a different one: -0.0 is not 0.0, a changed value or
    an added name misses, and the frames stay bitwise limb_frames."""
    from symcal.numeric.closure import float_closure

    inst = build_instance(catalog_mechanism("3-RPS"), seed=0)
    fc = float_closure(inst)
    e1 = [{"alpha0": 1e-3, "d0": 0.0} for _ in inst.limbs]
    assert fc.deviations(e1) is fc.deviations([dict(d) for d in e1])
    for other in ([{"alpha0": 1e-3, "d0": -0.0} for _ in inst.limbs],
                  [{"alpha0": 1e-3 + 1e-18, "d0": 0.0} for _ in inst.limbs],
                  [{"alpha0": 1e-3, "d0": 0.0, "a1": 2e-4} for _ in inst.limbs]):
        assert fc.deviations(other) is not fc.deviations(e1)
        got = fc.limb_frames(inst.home, other)
        for li, q, e, F in zip(inst.limbs, inst.home, other, got):
            assert all(_same_bits(a, b) for a, b in zip(F, limb_frames(li, q, e, FLOAT)))


@pytest.mark.parametrize("name", ["3-RPS", "6-UPS", "3-UPS&UP", "3-UPU"])
def test_batched_closure_is_bitwise_one_by_one(name):
    """FloatClosure.evaluate_many / jacobian_many / tangent_rhs_many (the batched closure of
    parallel_fk_many) give bitwise evaluate / jacobian / tangent_rhs of each point, with and
    without deviations, at points off the closure (non-zero residuals)."""
    from symcal.numeric.closure import float_closure
    from symcal.numeric.kinematics import limb_fk
    from symcal.numeric.sampling import sample_configurations

    inst = build_instance(catalog_mechanism(name), seed=0)
    fc = float_closure(inst)
    rng = np.random.default_rng(5)
    S = sample_configurations(inst, 6, seed=3)
    Q = np.array([fc.flat([s[k] for s in S]) for k in range(6)])
    Q = Q + rng.normal(scale=1e-3, size=Q.shape)
    Ps = np.array([limb_fk(inst, 0, S[0][k]) for k in range(6)])
    for errs in ([{} for _ in inst.limbs], [{"d" + k: v for k, v in d.items()} for d in _deviations(inst, rng, 8)]):
        dev = fc.deviations(errs)
        evs = fc.evaluate_many(Q, Ps, dev)
        Js = fc.jacobian_many(evs)
        das = rng.normal(size=(6, len(fc.measured)))
        rhs = fc.tangent_rhs_many(evs, das)
        for b in range(6):
            one = fc.evaluate(Q[b], Ps[b], dev)
            assert _same_bits(one.r, evs[b].r)
            assert all(_same_bits(x, y) for x, y in zip(one.frames, evs[b].frames))
            assert _same_bits(fc.jacobian(one), Js[b])
            assert _same_bits(fc.tangent_rhs(one, das[b]), rhs[b])


@pytest.mark.parametrize("name", ["3-RPS", "6-UPS", "3-UPU"])
def test_parallel_fk_many_is_bitwise_parallel_fk(name):
    """parallel_fk_many: per target parallel_fk's configuration, bitwise, or None where
    parallel_fk raises SingularError; from home and from given starts, with and without errors.
    The targets reach ±0.15 around home, so that a share of them fails (the workspace
    boundary), in the middle of the batch."""
    from symcal.errors import SingularError
    from symcal.numeric.forward import parallel_fk, parallel_fk_many
    from symcal.numeric.sampling import sample_configurations

    inst = build_instance(catalog_mechanism(name), seed=0)
    rng = np.random.default_rng(1)
    a_home = inst.measured_values(inst.home)
    targets = a_home + rng.uniform(-0.15, 0.15, size=(16, len(a_home)))
    S = sample_configurations(inst, 4, seed=2)
    starts = [None] * 12 + [[s[k] for s in S] for k in range(4)]
    failed = solved = 0
    for errs in (None, [{"d" + k: v for k, v in d.items()} for d in _deviations(inst, rng, 8)]):
        got = parallel_fk_many(inst, targets, starts=starts, errors=errs)
        assert len(got) == len(targets)
        for a, st, g in zip(targets, starts, got):
            try:
                want = parallel_fk(inst, a, start=st, errors=errs)
            except SingularError:
                assert g is None
                failed += 1
                continue
            solved += 1
            assert _same_bits(g.platform, want.platform)
            assert all(_same_bits(x, y) for x, y in zip(g.q, want.q))
    assert failed >= 2 and solved >= 8


def test_sampler_draws_ahead_without_changing_the_sequence():
    """The sampler closes its targets in batches (drawn ahead): take(k) is still a prefix of
    take(k'), and equal to a fresh sampler's take(k), whatever the order of the calls."""
    from symcal.numeric.sampling import ConfigurationSampler

    inst = build_instance(catalog_mechanism("3-RPS"), seed=0)
    whole = ConfigurationSampler(inst, 4).take(25)
    stepwise = ConfigurationSampler(inst, 4)
    for k in (1, 2, 7, 25):
        part = stepwise.take(k)
        assert all(_same_bits(p, w[:k]) for p, w in zip(part, whole))
    assert all(_same_bits(p, w) for p, w in zip(ConfigurationSampler(inst, 4).take(25), whole))


def test_rotations_from_vectors_is_bitwise_rotation_from_vector():
    """The batched Rodrigues map of parallel_fk_many's line search: each row bitwise
    rotation_from_vector's (zero and tiny vectors included)."""
    from symcal.runtime.so3 import rotation_from_vector, rotations_from_vectors

    rng = np.random.default_rng(2)
    V = np.vstack([rng.normal(scale=s, size=(20, 3)) for s in (1e-12, 1e-6, 1e-2, 1.0, 3.0)] + [np.zeros((2, 3))])
    R = rotations_from_vectors(V)
    assert all(_same_bits(R[k], rotation_from_vector(V[k])) for k in range(len(V)))


def test_greedy_selection_batched_is_the_loop():
    """greedy_selection scores all candidates at once (stacked products and slogdet): the
    same scores, bitwise, as block by block, so the same choice."""
    rng = np.random.default_rng(1)
    for r, C in ((6, 60), (3, 40), (6, 7)):
        S = rng.normal(size=(30, r, C))
        M = rng.normal(size=(C, C))
        Minv = np.linalg.inv(M @ M.T + np.eye(C))
        batched = np.linalg.slogdet(np.eye(r) + np.matmul(np.matmul(S, Minv), np.swapaxes(S, 1, 2)))[1]
        one = np.array([np.linalg.slogdet(np.eye(r) + B @ Minv @ B.T)[1] for B in S])
        assert _same_bits(batched, one)
    # and the choice itself, against the block-by-block loop (main's greedy_selection)
    from symcal.calibration.selection import greedy_selection

    def loop(blocks, n, eps=1e-6):
        _, s, Vt = np.linalg.svd(np.vstack(blocks), full_matrices=False)
        keep = s > s[0] * 1e-12
        T = Vt[keep].T / s[keep]
        blocks = [b @ T for b in blocks]
        C = blocks[0].shape[1]
        M = eps * np.eye(C) * max(1.0, float(np.mean([np.sum(b * b) for b in blocks])) / C)
        chosen, left = [], list(range(len(blocks)))
        for _ in range(n):
            Minv = np.linalg.inv(M)
            best, bk = -np.inf, None
            for k in left:
                val = np.linalg.slogdet(np.eye(blocks[k].shape[0]) + blocks[k] @ Minv @ blocks[k].T)[1]
                if val > best:
                    best, bk = val, k
            chosen.append(bk)
            left.remove(bk)
            M = M + blocks[bk].T @ blocks[bk]
        return chosen

    blocks = [rng.normal(size=(6, 20)) * rng.uniform(0.1, 10, size=20) for _ in range(40)]
    assert greedy_selection(blocks, 12) == loop(blocks, 12)


def test_rotation_vectors_is_bitwise_rotation_vector():
    """The calibration's residuals take all poses' rotation vectors in one scipy call: bitwise
    the one-by-one vectors (near the identity, where the residuals are, and far from it)."""
    from symcal.runtime.so3 import rotation_vector, rotation_vectors, rotations_from_vectors

    rng = np.random.default_rng(4)
    R = rotations_from_vectors(np.vstack([rng.normal(scale=s, size=(30, 3)) for s in (1e-7, 1e-4, 0.3, 2.0)]))
    got = rotation_vectors(R)
    assert all(_same_bits(got[k], rotation_vector(R[k])) for k in range(len(R)))
    assert rotation_vectors(np.zeros((0, 3, 3))).shape == (0, 3)


def test_batched_results_do_not_keep_their_batch_alive():
    """What evaluate_many, jacobian_many, _solve_many and the batched trial points return
    per target owns its memory: one result kept (a continuation keeps its last closed
    point) holds one target's arrays, not the batch's (views did: the targets of
    parallel_fk_many progress at different rates, and 4500 sampling targets of 6-UPS held
    GBs).  Measured with tracemalloc: what one kept result holds after the rest is freed."""
    import gc
    import tracemalloc

    from symcal.numeric.closure import float_closure
    from symcal.numeric.forward import _execute_many
    from symcal.numeric.kinematics import limb_fk
    from symcal.numeric.sampling import sample_configurations

    inst = build_instance(catalog_mechanism("6-UPS"), seed=0)
    fc = float_closure(inst)
    dev = fc.deviations([{} for _ in inst.limbs])
    S = sample_configurations(inst, 1, seed=3)
    B = 400
    Q = np.repeat(fc.flat([s[0] for s in S])[None], B, axis=0)
    Ps = np.repeat(limb_fk(inst, 0, S[0][0])[None], B, axis=0)
    one_ev = fc.evaluate(Q[0], Ps[0], dev)
    fc.jacobian(one_ev)

    def held(make):
        gc.collect()
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        kept = make()
        gc.collect()
        size = tracemalloc.get_traced_memory()[0] - base
        tracemalloc.stop()
        del kept
        return size

    def evaluation():
        ev = fc.evaluate_many(Q, Ps, dev)[0]
        fc.jacobian_many([ev] + fc.evaluate_many(Q[1:], Ps[1:], dev))
        return ev

    def trial_and_step():
        dx = np.zeros(6 + fc.npas)
        reqs = {k: ("trial", Q[k], Ps[k], dx, 1.0) for k in range(B)}
        reqs.update({B + k: ("step", one_ev) for k in range(B)})
        out = _execute_many(fc, dev, reqs)
        return out[0], out[B]

    one = one_ev.r.nbytes + sum(F.nbytes for F in one_ev.frames) + sum(E.nbytes for E in one_ev.E) + one_ev.J.nbytes
    assert held(evaluation) < 3 * one + 4096
    assert held(trial_and_step) < 6 * one + 8192


def test_parallel_fk_many_solves_in_blocks_with_the_same_numbers(monkeypatch):
    """parallel_fk_many keeps at most CLOSURE_BLOCK targets in flight (its memory is
    bounded whatever the count: 6-UPS sampling of 4500 targets at once held 0.5 GB of
    continuation states), with bitwise parallel_fk's configurations across block ends."""
    import symcal.numeric.forward as kin

    inst = build_instance(catalog_mechanism("3-RPS"), seed=0)
    rng = np.random.default_rng(4)
    a_home = inst.measured_values(inst.home)
    targets = a_home + rng.uniform(-0.1, 0.1, size=(12, len(a_home)))
    sizes = []
    run_many = kin._run_many
    monkeypatch.setattr(kin, "CLOSURE_BLOCK", 5)
    monkeypatch.setattr(kin, "_run_many", lambda fc, dev, gens: sizes.append(len(gens)) or run_many(fc, dev, gens))
    got = kin.parallel_fk_many(inst, targets)
    assert sizes == [5, 5, 2]
    for a, g in zip(targets, got):
        try:
            want = kin.parallel_fk(inst, a)
        except kin.SingularError:
            assert g is None
            continue
        assert _same_bits(g.platform, want.platform)
        assert all(_same_bits(x, y) for x, y in zip(g.q, want.q))
