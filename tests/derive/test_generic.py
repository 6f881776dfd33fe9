"""Issue 12: fully generic limbs (every nominal dimension symbolic) are analysed
exactly, and the exact results agree with an independent numeric oracle.

The oracle rebuilds the frames with numpy from the MDH+β definition (Eq. 1) at
random joint values and random dimensions — it shares no code with
``symcal.derive.frames`` / ``symcal.exact.ring`` — and decides with SVD ranks:

* the wrenches (Eq. 7) are reciprocal to the joint twists they must be
  reciprocal to, and span the numeric null space;
* a parameter is unidentifiable by Eq. (13) exactly when its error twist is
  reciprocal to the whole null space of the passive joint twists (the span of
  ``W_a, W_c``) at every sampled point;
* the certified serial rank equals the numeric rank of the error twists over
  configurations;
* the exact limb-level rank of :func:`symcal.rank.true_rank.limb_dependencies` equals the
  numeric rank of the wrench-projected error twists, and every exact dependency
  vector does no work numerically.

No test here asserts a time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from symcal.derive.error_model import serial_check
from symcal.derive.frames import local_frames
from symcal.derive.identifiability import analyze_limb
from symcal.model.limbs import Limb
from symcal.model.parameters import Parameter, all_parameters
from symcal.rank.dependencies import limb_dependencies
from symcal.derive.wrenches import limb_wrenches

GENERIC = [
    ("RRRRR", None),
    ("RRRRRR", 1),
    ("PRRRRR", 1),
    ("RPRPRR", 2),
    ("RRPRRR", 3),
    ("RRRPR", 4),
    ("UPS", 3),
    ("RPS", 2),
    ("UPU", 3),
    ("PUS", 1),
    ("RRPPRR", 1),
]


# ---------------------------------------------------------------------------------
# the independent numeric oracle
# ---------------------------------------------------------------------------------

def _mdh(theta, d, a, alpha):
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1.0]])


def _tool(theta, d):
    ct, st = math.cos(theta), math.sin(theta)
    return np.array([[ct, -st, 0, 0], [st, ct, 0, 0], [0, 0, 1, d], [0, 0, 0, 1.0]])


def _value(limb, p, draw):
    v = limb.nominal_value(p)
    if v == "joint":
        return draw[f"q{p.index}"]
    if v is None:
        return draw[p.nominal_name]
    return float(v)


def _draw(limb, rng, dims=None):
    """Random values for every joint variable and (unless given) every dimension."""
    out = dict(dims or {})
    for j in range(limb.n + 2):
        for kind in ("theta", "d", "a", "alpha"):
            if j > limb.n and kind in ("a", "alpha"):
                continue
            p = Parameter(kind, j)
            v = limb.nominal_value(p)
            key = f"q{j}" if v == "joint" else p.nominal_name
            if key in out or (v is not None and v != "joint"):
                continue
            out[key] = rng.uniform(-math.pi, math.pi) if kind in ("theta", "alpha") else rng.uniform(-1.5, 1.5)
    return out


def _poses(limb, draw, m):
    """Numeric 4×4 poses of K_0 .. K_{n+2} in K_m."""
    P = [np.eye(4)]
    for j in range(limb.n + 2):
        vals = [_value(limb, Parameter(k, j), draw) for k in (("theta", "d", "a", "alpha") if j <= limb.n else ("theta", "d"))]
        P.append(P[-1] @ (_mdh(*vals) if j <= limb.n else _tool(*vals)))
    inv = np.linalg.inv(P[m])
    return [inv @ T for T in P]


def _line(r, s):
    return np.concatenate([np.cross(r, s), s])


def _free(s):
    return np.concatenate([s, np.zeros(3)])


def _joint_twist(limb, poses, j):
    T = poses[j]
    return _line(T[:3, 3], T[:3, 2]) if limb.kinds[j - 1] == "R" else _free(T[:3, 2])


def _error_twist(poses, p):
    """Eq. (2) from the numeric frames."""
    j = p.index
    if p.kind == "theta":
        return _line(poses[j][:3, 3], poses[j][:3, 2])
    if p.kind == "d":
        return _free(poses[j][:3, 2])
    if p.kind == "a":
        return _free(poses[j + 1][:3, 0])
    col = 0 if p.kind == "alpha" else 1
    return _line(poses[j + 1][:3, 3], poses[j + 1][:3, col])


def _null(rows, tol=1e-9):
    """Orthonormal basis (rows) of the null space of the plain dot product."""
    A = np.array(rows, dtype=float)
    _, s, vt = np.linalg.svd(A)
    rank = int((s > tol * max(1.0, s[0])).sum())
    return vt[rank:]


def _rank(M, tol=1e-8):
    s = np.linalg.svd(np.asarray(M, dtype=float), compute_uv=False)
    return int((s > tol * s[0]).sum()) if s.size and s[0] > 0 else 0


def _eval(R, f, draw):
    """Float value of a ring element (flint or sympy) at the drawn values."""
    point = []
    for x in R.angles:
        point += [math.sin(draw[x]), math.cos(draw[x])]
    point += [draw[x] for x in R.lengths]
    total = 0.0
    for monom, coeff in R.to_flint(f).to_dict().items():
        term = float(coeff.p) / float(coeff.q)
        for v, e in zip(point, monom):
            if e:
                term *= v ** int(e)
        total += term
    return total


@pytest.fixture(scope="module", params=GENERIC, ids=lambda p: f"{p[0]}-a{p[1]}")
def generic(request):
    joints, act = request.param
    limb = Limb.define(joints, act, name=joints)
    return limb, analyze_limb(limb)


# ---------------------------------------------------------------------------------
# tests
# ---------------------------------------------------------------------------------

def test_generic_limbs_keep_every_dimension_symbolic(generic):
    """Only what U and S joints imply is fixed (their intersections and right
    angles); every other dimension stays a symbol."""
    import sympy as sp

    limb, _ = generic
    for key, value in limb.fixed.items():
        why = limb.fixed_by[key]
        assert "U joint" in why or "S joint" in why or "⊥" in why, (key, why)
        assert value in (0, sp.pi / 2), (key, value)
    if set(limb.joints) <= {"R", "P"}:
        assert not limb.fixed
    assert len(limb.free_nominal) >= 2 * limb.n


def test_wrenches_are_reciprocal_to_the_joint_twists_numerically(generic):
    limb, a = generic
    L = local_frames(limb)
    R = L.ring
    import random

    r = random.Random(2)
    ws = a.wrenches
    for _ in range(4):
        draw = _draw(limb, r)
        poses = _poses(limb, draw, L.m)
        J = {j: _joint_twist(limb, poses, j) for j in range(1, limb.n + 1)}
        W = [np.array([_eval(R, e, draw) for e in w.vector]) for w in ws.all]
        scale = [max(1e-300, np.abs(w).max()) for w in W]
        for w, sc, wr in zip(W, scale, ws.all):
            for j, t in J.items():
                work = abs(w @ t) / (sc * max(1.0, np.abs(t).max()))
                if wr.kind == "constraint" or j != limb.actuated:
                    assert work < 1e-9, (wr.kind, j, work)
            if wr.kind == "actuation":
                assert abs(w @ J[limb.actuated]) / sc > 1e-9
        # the constraint wrenches span the numeric null space of all joint twists
        Nall = _null(list(J.values()))
        C = [w for w, wr in zip(W, ws.all) if wr.kind == "constraint"]
        assert len(C) == len(Nall) == 6 - limb.n
        if C:
            assert _rank(np.vstack([np.array(C), Nall])) == len(C)


def test_unidentifiable_verdicts_agree_with_numeric_evaluation(generic):
    limb, a = generic
    L = local_frames(limb)
    import random

    r = random.Random(3)
    samples = []
    for _ in range(5):
        draw = _draw(limb, r)
        poses = _poses(limb, draw, L.m)
        passive = [_joint_twist(limb, poses, j) for j in limb.passive]
        samples.append((poses, _null(passive)))  # span of W_a, W_c at this point
    for p in all_parameters(limb.n):
        exact_zero = not any(a.products[p])
        work = max(np.abs(N @ _error_twist(poses, p)).max() / max(1.0, np.abs(_error_twist(poses, p)).max())
                   for poses, N in samples)
        assert (work < 1e-8) == exact_zero, (p.name, work, exact_zero)


def test_certified_serial_rank_equals_the_numeric_rank(generic):
    limb, a = generic
    import random

    r = random.Random(4)
    dims = _draw(limb, r)
    dims = {k: v for k, v in dims.items() if not k.startswith("q")}
    check = serial_check(limb)
    rows_cert, rows_all = [], []
    for _ in range(check.full // 6 + 6):
        draw = _draw(limb, r, dims)
        poses = _poses(limb, draw, 0)
        rows_cert.append(np.array([_error_twist(poses, p) for p in check.certified]).T)
        rows_all.append(np.array([_error_twist(poses, p) for p in all_parameters(limb.n)]).T)
    assert _rank(np.vstack(rows_cert)) == check.rank == len(check.certified)
    assert _rank(np.vstack(rows_all)) == check.full


def test_exact_limb_dependencies_agree_with_the_numeric_rank(generic):
    limb, a = generic
    cols, basis, rank = limb_dependencies(limb)
    L = local_frames(limb)
    R = L.ring
    import random

    r = random.Random(5)
    dims = _draw(limb, r)
    dims = {k: v for k, v in dims.items() if not k.startswith("q")}
    rows = []
    for _ in range(len(cols) + 6):
        draw = _draw(limb, r, dims)
        poses = _poses(limb, draw, L.m)
        N = _null([_joint_twist(limb, poses, j) for j in limb.passive])
        X = np.array([_error_twist(poses, p) for p in cols]).T  # 6 × columns
        rows.append(N @ X)
        for b in basis:  # every exact dependency does no work on the wrench span
            c = np.array([_eval(R, e, draw) for e in b])
            c = c / max(1e-300, np.abs(c).max())
            assert np.abs(N @ (X @ c)).max() < 1e-8
    assert _rank(np.vstack(rows)) == rank == len(cols) - len(basis)


def test_generic_results_do_not_depend_on_the_order_of_rows():
    """The null spaces are reduced-row-echelon bases of the row space: shuffling
    the joint twists gives the same wrench vectors."""
    from symcal.exact.linalg import fnullspace

    limb = Limb.define("RRRRR")
    L = local_frames(limb)
    R = L.ring
    tw = [L.fjoint_twist(j) for j in range(1, 6)]
    a, ra = fnullspace(R, tw)
    b, rb = fnullspace(R, tw[::-1])
    assert ra == rb == 5 and a == b
    assert limb_wrenches(limb).constraints[0].fvector == tuple(
        limb_wrenches(Limb.define("RRRRR", name="again")).constraints[0].fvector)


@pytest.mark.parametrize("text,dof,eq9,eq18", [
    # six generic 6R legs: N = 24 each, no parameter passes Eq. 13 (the oracle above: RRRRRR a1)
    ('name = "6-RRRRRR"\n[[limbs]]\njoints = "RRRRRR"\nactuated = 1\ncopies = 6\n', 6, 6 + 6 * 24, 6 * (30 - 5 - 0)),
    # conditions = []: only the U/S implications hold; N0 = 3 per generic UPS (oracle: UPS a3)
    ('name = "g6-UPS"\n[[limbs]]\njoints = "UPS"\nactuated = 3\nconditions = []\ncopies = 6\n', 6, 6 + 6 * 22,
     6 * (4 * 5 + 2 + 6 - 5 - 3)),
    ('name = "g3-RPS"\n[[limbs]]\njoints = "RPS"\nactuated = 2\nconditions = []\ncopies = 3\n', 3, 3 + 3 * 19,
     3 * (4 * 4 + 2 + 6 - 4 - 2)),
])
def test_generic_mechanism_specs_are_accepted_and_analysed(text, dof, eq9, eq18):
    from symcal.derive.identifiability import analyze_mechanism
    from symcal.targets import parse_spec

    mech = parse_spec(text)
    assert mech.dof == dof and len(mech.distinct_limbs()) == 1
    ma = analyze_mechanism(mech)
    assert (ma.non_redundant, ma.eq18) == (eq9, eq18)
