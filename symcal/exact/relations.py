"""Relations between columns, decided exactly, and how they are printed.

:func:`product_relations` finds the combinations of twists whose reciprocal products
with every wrench vanish at every joint configuration (the dependent error columns);
:func:`split_by_monomials` states such an identity as linear equations over the ring of
the other generators; :func:`ratio` and :func:`readable` print a coefficient (cosmetic
only: the value was decided exactly).

>>> from symcal.exact.ring import TrigRing
>>> R = TrigRing(angles=["q1"], lengths=["a"])
>>> ratio(R, R.gen("a") * R.cos("q1"), R.cos("q1") * 2)
a/2
"""

from __future__ import annotations

import random
from functools import lru_cache
from typing import Sequence

import sympy as sp

from symcal.exact.linalg import fnullspace
from symcal.exact.modular import PRIME, _ModRows, _values, _variety_point, nullspace_mod
from symcal.exact.ring import TrigRing
from symcal.resources import checkpoint

READABLE_MAX_OPS = 12


@lru_cache(maxsize=4096)
def readable(expr) -> str:
    """A short expression as people read it: ``sympy.trigsimp`` when it is small
    (at most ``READABLE_MAX_OPS`` operations; cosmetic only — the value was
    decided exactly, and trigsimp of longer expressions costs seconds), else the
    normal form as it is.  A product that trigsimp returns as it is
    (:func:`trigsimp_keeps`) is not passed to it.  Cached: identical limbs print
    identical coefficients."""
    if not trigsimp_keeps(expr) and sp.count_ops(expr) <= READABLE_MAX_OPS:
        expr = sp.trigsimp(expr)
    return str(expr)


def trigsimp_keeps(expr) -> bool:
    """Is ``expr`` a product ``c · Π sᵢ^kᵢ · f(x)``: ``c`` rational, ``sᵢ`` and ``x``
    symbols, ``kᵢ`` integers, ``f`` a sine or cosine, at most one such factor and to
    the first power?  ``sympy.trigsimp`` returns such a product unchanged: its
    ``futrig`` splits off the factor free of trigonometric functions and no rule
    shortens a lone ``sin(x)`` or ``cos(x)`` of a symbol (``tests/exact/test_exact.py``
    compares with trigsimp).  Most printed dependency coefficients are of this form;
    trigsimp costs milliseconds on each."""
    trig = 0
    for factor in expr.args if expr.is_Mul else (expr,):
        if factor.is_Rational or factor.is_Symbol:
            continue
        if factor.is_Pow and factor.base.is_Symbol and factor.exp.is_Integer:
            continue
        if isinstance(factor, (sp.sin, sp.cos)) and factor.args[0].is_Symbol:
            trig += 1
            continue
        return False
    return trig <= 1


def ratio(R: TrigRing, num, den) -> sp.Expr:
    """``num / den`` as a sympy expression with the common factors cancelled
    exactly (gcd of half-angle numerators) and numerator and denominator in
    normal form."""
    n, d = R.to_t([R.freduce(R.to_flint(num)), R.freduce(R.to_flint(den))])
    g = n.gcd(d)
    if not g.is_constant():
        n, d = n / g, d / g
    fn, fd = R.from_t([n, d])
    lc = fd.leading_coefficient()
    fn, fd = fn / lc, fd / lc
    return R.to_expr(fn) / R.to_expr(fd)


# ---------------------------------------------------------------------------------------

# Relations between reciprocal products that hold at every joint configuration.
# ---------------------------------------------------------------------------------------

def split_by_monomials(R: TrigRing, polys: Sequence, variables: Sequence[int]) -> list[list]:
    """Rows of coefficients: ``Σ_j c_j polys[j] ≡ 0`` in the generators
    ``variables`` exactly when ``Σ_j c_j row[j] = 0`` for every returned row
    (one row per monomial of those generators; the entries are normal forms in
    the other generators).  Valid because normal-form monomials are a basis of
    the quotient ring over the ring of the other generators."""
    var = list(variables)
    other = [i for i in range(len(R.names)) if i not in set(var)]
    rows: dict = {}
    n = len(polys)
    for j, p in enumerate(polys):
        checkpoint()
        for monom, coeff in p.to_dict().items():
            key = tuple(monom[i] for i in var)
            dm = [0] * len(monom)
            for i in other:
                dm[i] = monom[i]
            row = rows.get(key)
            if row is None:
                row = rows[key] = [dict() for _ in range(n)]
            row[j][tuple(dm)] = coeff
    return [[R.fctx.from_dict(d) for d in r] for r in rows.values()]


def product_relations(R: TrigRing, wrenches: Sequence, twists: Sequence, joint_vars: Sequence[int],
                      seed: int = 0) -> tuple[list[list], int]:
    """Exact null space of the reciprocal products over the joint variables.

    Finds the combinations ``c`` (coefficients in the other generators, the
    nominal dimensions) with ``Σ_j c_j (W_k · ξ_j) ≡ 0`` for every wrench ``W_k``
    and every value of the generators ``joint_vars``.  Returns ``(basis, rank)``
    with the reduced-row-echelon basis (pivot columns from the left) of
    :func:`nullspace` for the matrix of :func:`split_by_monomials`.

    Method.  Fix the dimensions at a random point ``d`` of the variety over
    GF(PRIME) and evaluate the products at random joint configurations: each
    configuration gives a row ``(W_k · ξ_j)_j``, a combination of the rows of the
    split matrix at ``d``, so the rank of these rows is a certified lower bound
    of the rank (Cauchy–Binet and the soundness of :func:`_variety_point`).
    Configurations are added until the rank stops growing.  At full rank the
    answer is the empty basis and no polynomial product is ever formed.  Else
    the reduced-row-echelon null vectors modulo PRIME give each null vector's
    support; the exact vector comes from the split rows of those columns alone and
    is verified as an identity ``Σ_j c_j (W_k · ξ_j) ≡ 0`` in all variables.
    Verified vectors bound the rank from above, so rank, pivot columns and basis
    are exact.  If a vector fails verification (an unlucky point) the whole split
    matrix is solved by :func:`fnullspace`.
    """
    ncols = len(twists)
    if not ncols:
        return [], 0
    wrenches = [list(w) for w in wrenches]
    nw = len(wrenches)
    products: dict = {}

    def product(k, j):
        if (k, j) not in products:
            products[(k, j)] = R.fdot(wrenches[k], twists[j])
        return products[(k, j)]

    modrows = _screened_rows(R, wrenches, twists, joint_vars, random.Random(seed))
    if modrows is not None:
        if len(modrows) == ncols:
            return [], ncols
        basis = _support_basis(R, modrows, ncols, nw, joint_vars, product)
        if basis is not None:
            return basis, ncols - len(basis)
    # fallback: the whole split matrix
    polys = [product(k, j) for k in range(nw) for j in range(ncols)]
    stacked = _stacked_blocks(split_by_monomials(R, polys, joint_vars), nw, ncols)
    return fnullspace(R, stacked, coefficients=True) if stacked else (_unit_basis(R, ncols), 0)


def _unit_basis(R: TrigRing, n: int) -> list[list]:
    return [[R.fone if i == j else R.fzero for i in range(n)] for j in range(n)]


def _stacked_blocks(rows: list[list], nw: int, width: int) -> list[list]:
    """The split rows of :func:`split_by_monomials` hold one block of ``width`` columns per
    wrench: the non-zero blocks stacked as rows."""
    stacked = []
    for r in rows:
        for k in range(nw):
            blk = r[k * width:(k + 1) * width]
            if any(e != 0 for e in blk):
                stacked.append(blk)
    return stacked


def _screened_rows(R: TrigRing, wrenches: list, twists: Sequence, joint_vars: Sequence[int], rng) -> list | None:
    """The independent rows modulo PRIME of the products at random joint configurations, the
    dimensions fixed at one random point (:func:`product_relations`, Method), or None when a
    value cannot be taken at a point (a denominator divisible by PRIME)."""
    ncols, nw = len(twists), len(wrenches)
    jset = set(joint_vars)
    base = _variety_point(R, rng)

    def config_point():
        pt = _variety_point(R, rng)
        return [pt[i] if i in jset else base[i] for i in range(len(pt))]

    echelon = _ModRows()
    stale, npts = 0, 0
    need = -(-ncols // max(nw, 1)) + 2
    while len(echelon.rows) < ncols and npts < 4 * ncols + 8:
        checkpoint()
        pt = config_point()
        npts += 1
        wv = [_values(w, pt) for w in wrenches]
        tv = [_values(t, pt) for t in twists]
        if any(v is None for v in wv + tv):
            return None
        grew = False
        for k in range(nw):
            row = [sum(a * b for a, b in zip(wv[k], tv[j])) % PRIME for j in range(ncols)]
            if echelon.add(row):
                grew = True
        stale = 0 if grew else stale + 1
        if npts >= need and stale >= 3:
            break
    return [r for _, r in echelon.rows]


def _support_basis(R: TrigRing, modrows: list, ncols: int, nw: int, joint_vars: Sequence[int], product) -> list | None:
    """The exact null vectors, one per null vector of ``modrows`` modulo PRIME, each from the
    split rows of its support alone and verified as an identity in all variables; None when
    one fails (an unlucky point: the caller solves the whole split matrix)."""
    basis = []
    for u in nullspace_mod(modrows) if modrows else [[int(i == j) for i in range(ncols)] for j in range(ncols)]:
        S = [j for j in range(ncols) if u[j]]
        rows = split_by_monomials(R, [product(k, j) for k in range(nw) for j in S], joint_vars)
        sub_rows = _stacked_blocks(rows, nw, len(S))
        vs, _ = fnullspace(R, sub_rows, coefficients=True) if sub_rows else (_unit_basis(R, len(S)), 0)
        if len(vs) != 1:
            return None
        v = [R.fzero] * ncols
        for j, e in zip(S, vs[0]):
            v[j] = e
        for k in range(nw):  # the identity itself, in all variables
            checkpoint()
            acc = R.fzero
            for j in S:
                if v[j] != 0:
                    acc += v[j] * product(k, j)
            if R.freduce(acc) != 0:
                return None
        basis.append(v)
    return basis
