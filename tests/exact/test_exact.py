"""The exact ring: normal forms, half-angle numerators, canonical directions,
null spaces and the modular screening (issue 12)."""

from __future__ import annotations

import random

import flint
import pytest
import sympy as sp

from symcal.exact.ring import PRIME, TrigRing, _variety_point
from symcal.exact.linalg import fnullspace, in_span, nullspace, rank
from symcal.exact.modular import _echelon_mod, _mod_value
from symcal.exact.relations import product_relations, ratio, readable, split_by_monomials, trigsimp_keeps


def _random_poly(R: TrigRing, rng: random.Random, terms: int = 12, deg: int = 3):
    d = {}
    for _ in range(terms):
        m = tuple(rng.randint(0, deg) for _ in R.names)
        d[m] = flint.fmpq(rng.randint(-9, 9), rng.randint(1, 4))
    return R.fctx.from_dict(d)


@pytest.fixture
def R():
    return TrigRing(angles=["q1", "alpha2"], lengths=["a", "d"])


def test_flint_normal_form_is_the_sympy_remainder(R):
    rng = random.Random(0)
    for _ in range(30):
        f = _random_poly(R, rng)
        assert R.from_flint(R.freduce(f)) == R.reduce(R.from_flint(f))
        # canonical: s² never survives, and the relation reduces to zero
        assert all(m[0] < 2 and m[2] < 2 for m in R.freduce(f).monoms())
    s, c = R.fsin("q1"), R.fcos("q1")
    assert R.freduce((s * s + c * c - 1) * _random_poly(R, rng)) == 0


def test_half_angle_round_trip(R):
    rng = random.Random(1)
    for _ in range(20):
        v = [R.freduce(_random_poly(R, rng)) for _ in range(3)]
        back = R.from_t(R.to_t(v))
        for x, y in zip(v, back):  # the same direction
            assert R.freduce(x * back[0] - y * v[0]) == 0


@pytest.mark.parametrize("multiplier", ["s_q1", "1 - c_q1", "1 + c_q1", "a + c_alpha2", "s_q1 * s_alpha2 * d"])
def test_primitive_is_canonical_under_hidden_factors(R, multiplier):
    """A direction multiplied by a ring element — even one whose factor the
    relations hide, like s·s = (1 − c)(1 + c) — has the same primitive part."""
    g = R.fctx.gens()
    env = dict(zip(R.names, g))
    m = eval(multiplier, {}, env)  # noqa: S307 - test-local expression of generators
    rng = random.Random(2)
    for _ in range(5):
        v = [R.freduce(_random_poly(R, rng, terms=6, deg=2)) for _ in range(4)]
        base = R.fprimitive(v)
        assert R.fprimitive([R.freduce(m * e) for e in v]) == base
        assert R.fprimitive([R.freduce(-3 * e) for e in v]) == base
    s, c = env["s_q1"], env["c_q1"]
    # (s, 1 - c) and (1 + c, s) are the same direction: s/(1 + c) = (1 - c)/s
    assert R.fprimitive([s, 1 - c]) == R.fprimitive([1 + c, s])


def test_null_space_is_exact_and_independent_of_row_order(R):
    rng = random.Random(3)
    for trial in range(8):
        base = [[R.freduce(_random_poly(R, rng, terms=4, deg=1)) for _ in range(5)] for _ in range(2)]
        # a third row in their span, with polynomial coefficients
        k1, k2 = _random_poly(R, rng, 3, 1), _random_poly(R, rng, 3, 1)
        rows = base + [[R.freduce(k1 * x + k2 * y) for x, y in zip(*base)]]
        basis, rk = fnullspace(R, rows)
        assert rk == 2 and len(basis) == 3
        for v in basis:
            for row in rows:
                assert R.fdot(row, v) == 0
        assert fnullspace(R, rows[::-1]) == (basis, rk)
        assert rank(R, rows) == 2
        assert in_span(R, base, rows[2])
        assert not in_span(R, base[:1], base[1])


def test_sympy_elements_in_sympy_elements_out():
    R = TrigRing(angles=["q1"], lengths=[])
    c, s = R.cos("q1"), R.sin("q1")
    basis, rk = nullspace(R, [[c, s, R.zero]])
    assert rk == 1 and all(isinstance(e, type(R.zero)) for v in basis for e in v)
    assert [[str(e) for e in v] for v in basis] == [["s_q1", "-c_q1", "0"], ["0", "0", "1"]]


def test_zero_screening_is_sound(R):
    """A non-zero value at a point of the variety over GF(p) proves non-zero;
    identities give zero there; denominators divisible by p are refused."""
    rng = random.Random(4)
    s, c = R.fsin("q1"), R.fcos("q1")
    ident = (s * s + c * c - 1) * _random_poly(R, rng)
    for k in range(5):
        pt = _variety_point(R, random.Random(k))
        assert _mod_value(ident, pt) == 0
    f = R.freduce(_random_poly(R, rng))
    assert any(_mod_value(f, _variety_point(R, random.Random(k))) for k in range(3))
    assert _mod_value(R.fctx.constant(flint.fmpq(1, PRIME)), _variety_point(R, random.Random(0))) is None
    u, v = [s, c, R.fgen("a")], [c, -s, R.fzero]
    assert R.fdot_is_zero(u, v)
    assert not R.fdot_is_zero(u, [s, c, R.fzero])


def test_ratio_cancels_exactly(R):
    s, c, a = R.fsin("alpha2"), R.fcos("alpha2"), R.fgen("a")
    # (a s c) / (a s) = c ; hidden: (1 - c²) / s = s
    assert str(ratio(R, a * s * c, a * s)) == "cos(alpha2)"
    assert str(ratio(R, R.freduce(1 - c * c), s)) == "sin(alpha2)"


def test_product_relations_fast_path_equals_the_full_split():
    """The modular-support method and the plain null space of the split matrix
    give the same reduced-row-echelon basis."""
    from symcal.derive.frames import local_frames
    from symcal.derive.identifiability import analyze_limb
    from symcal.model.catalog import catalog_limb
    from symcal.rank.dependencies import model_columns

    limb = catalog_limb("UPS")
    a = analyze_limb(limb)
    L = local_frames(limb)
    R = L.ring
    cols = model_columns(a)
    ws = [w.flint_vector() for w in a.wrenches.all]
    tw = [L.ferror_twist(p) for p in cols]
    joint = [i for i, nm in enumerate(R.names) if nm.removeprefix("s_").removeprefix("c_").startswith("q")]
    fast, rk = product_relations(R, ws, tw, joint)
    polys = [R.fdot(w, t) for w in ws for t in tw]
    rows = [r for r in split_by_monomials(R, polys, joint) if any(e != 0 for e in r)]
    full, rk2 = fnullspace(R, rows)
    assert rk == rk2 and fast == full and len(fast) == len(cols) - rk


# ---- readable: the products trigsimp keeps are not passed to it -----------------------

def _products(seed: int, count: int) -> list:
    """Seeded products c · Π s^k · (at most one sin or cos of a symbol), as readable meets them."""
    rng = random.Random(seed)
    syms = sp.symbols("a0 d1 alpha0 alpha6 theta2 l")
    out = []
    for _ in range(count):
        e = sp.Rational(rng.choice([-3, -2, -1, 1, 2, 5]), rng.choice([1, 2, 3, 7]))
        for s in rng.sample(syms, rng.randint(0, 3)):
            e *= s ** rng.choice([-2, -1, 1, 2, 3])
        if rng.random() < 0.8:
            e *= rng.choice([sp.sin, sp.cos])(rng.choice(syms))
        out.append(e)
    return out


@pytest.mark.parametrize("expr", _products(0, 60), ids=str)
def test_trigsimp_keeps_the_products_readable_does_not_simplify(expr):
    assert trigsimp_keeps(expr)
    kept = sp.trigsimp(expr)
    assert kept == expr and str(kept) == str(expr)  # the claim, checked against sympy itself
    assert readable(expr) == str(expr)


@pytest.mark.parametrize("text", [
    "sin(x)**2", "sin(x)*cos(x)", "sin(2*x)", "cos(x + y)", "tan(x)", "1 - cos(x)**2", "x + 1",
    "sin(x)/cos(x)", "d*sin(x)*sin(y)", "cos(x)**(-1)", "sqrt(x)*sin(x)", "sin(x + 1)", "sin(x)**2/x",
])
def test_trigsimp_keeps_refuses_what_trigsimp_may_change(text):
    expr = sp.sympify(text)
    assert not trigsimp_keeps(expr)
    assert readable(expr) == str(sp.trigsimp(expr))  # these still go through trigsimp


# ---- the echelon form over GF(PRIME): python-flint against Gauss-Jordan by hand --------

def _gauss_jordan_mod(rows):
    """Gauss-Jordan elimination over GF(PRIME) as symcal did it before python-flint (the oracle)."""
    M = [[e % PRIME for e in r] for r in rows]
    pivots, r = [], 0
    for c in range(len(M[0]) if M else 0):
        p = next((i for i in range(r, len(M)) if M[i][c]), None)
        if p is None:
            continue
        M[r], M[p] = M[p], M[r]
        inv = pow(M[r][c], PRIME - 2, PRIME)
        M[r] = [e * inv % PRIME for e in M[r]]
        for i in range(len(M)):
            if i != r and M[i][c]:
                f = M[i][c]
                M[i] = [(a - f * b) % PRIME for a, b in zip(M[i], M[r])]
        pivots.append(c)
        r += 1
        if r == len(M):
            break
    return M, pivots


def _mod_rows(rng, m, n, rank):
    """m x n rows of the given rank over GF(PRIME) (products of random factors; some entries negative
    or above PRIME, as the callers pass them before reduction), some columns zero."""
    A = [[rng.randrange(-PRIME, 2 * PRIME) for _ in range(rank)] for _ in range(m)]
    B = [[rng.randrange(PRIME) if rng.random() < 0.8 else 0 for _ in range(n)] for _ in range(rank)]
    return [[sum(a * b for a, b in zip(row, col)) for col in zip(*B)] for row in A]


@pytest.mark.parametrize("seed", range(12))
def test_echelon_mod_is_gauss_jordan(seed):
    rng = random.Random(seed)
    m, n = rng.randint(1, 40), rng.randint(1, 40)
    rows = _mod_rows(rng, m, n, rng.randint(0, min(m, n)))
    assert _echelon_mod(rows) == _gauss_jordan_mod(rows)


@pytest.mark.parametrize("rows", [[], [[]], [[0, 0], [0, 0]], [[PRIME, 2 * PRIME]], [[3]], [[0, 5, 1], [0, 10, 2]]])
def test_echelon_mod_edge_cases(rows):
    assert _echelon_mod(rows) == _gauss_jordan_mod(rows)
