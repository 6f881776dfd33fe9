"""Exact linear algebra over the fraction field of a :class:`~symcal.exact.ring.TrigRing`.

:func:`nullspace` (and :func:`fnullspace` on flint polynomials), :func:`rank` and
:func:`in_span` pick rows and supports at random points of the variety over
GF(2^61 − 1) (:mod:`symcal.exact.modular`), compute the null vectors exactly (minors
reduced to normal form, fraction-free elimination of representatives, or elimination of
half-angle numerators), and verify every row as an identity.  The random points decide
how much work is done, never what the answer is (:func:`~symcal.exact.modular._variety_point`
states why a non-zero value there is a proof and a zero value is not).

>>> from symcal.exact.ring import TrigRing
>>> R = TrigRing(angles=["q1"], lengths=["a"])
>>> c, s = R.cos("q1"), R.sin("q1")
>>> basis, rank = nullspace(R, [[c, s, R.zero]])      # vectors (x, y, z) with c x + s y = 0
>>> rank, [[str(e) for e in v] for v in basis]
(1, [['s_q1', '-c_q1', '0'], ['0', '0', '1']])
"""

from __future__ import annotations

import random
from itertools import combinations

from symcal.exact.modular import PRIME, _ModRows, _values, _variety_point, nullspace_mod, pivots_mod
from symcal.exact.ring import TrigRing, t_primitive
from symcal.resources import checkpoint

MINORS_MAX_COLUMNS = 8  # up to this many columns null spaces come from all maximal minors
MINOR_MAX_TERMS = 60000  # ... unless a minor grows past this size
CONTENT_MAX_TERMS = 2000  # coefficient rows: a null vector still this large after its gcd carries hidden content


def _fraction_free_rref(R: TrigRing, rows: list, ncols: int):
    """Fraction-free Gauss–Jordan elimination (Bareiss) of representatives in
    ``Q[s, c, lengths]``, pivot columns taken greedily from left to right.

    The arithmetic runs in the polynomial ring *without* the relations — an
    integral domain where Sylvester's identity makes every division exact and
    keeps every entry a minor of the input (no swell); only the choice of a pivot
    asks the quotient ring (a pivot must have a non-zero normal form).  All
    pivots end equal to the determinant ``D`` of the pivot block.

    Returns ``(M, pivots, D)`` with ``pivots`` a list of ``(row, column)``."""
    M = [list(r) for r in rows]
    prev = None
    r = 0
    pivots = []
    zero = R.fzero
    for c in range(ncols):
        if r == len(M):
            break
        # a candidate pivot must be non-zero in the quotient ring (a representative
        # of zero stays as it is: Sylvester's identity needs the lifted entries)
        cand = [i for i in range(r, len(M)) if M[i][c] != 0 and R.freduce(M[i][c]) != 0]
        if not cand:
            continue
        checkpoint()
        p = min(cand, key=lambda i: (len(M[i][c]), i))
        M[r], M[p] = M[p], M[r]
        piv = M[r][c]
        row_r = M[r]
        for i in range(len(M)):
            if i == r:
                continue
            e = M[i][c]
            row_i = M[i]
            new = []
            for j in range(ncols):
                if j == c:
                    new.append(zero)
                    continue
                x = piv * row_i[j] if row_i[j] != 0 else zero
                if e != 0 and row_r[j] != 0:
                    x -= e * row_r[j]
                if prev is not None and x != 0:
                    x = x / prev  # exact (Sylvester's identity)
                new.append(x)
            M[i] = new
        prev = piv
        pivots.append((r, c))
        r += 1
    return M, pivots, prev


def _perm_sign(seq) -> int:
    """Sign of the permutation that sorts ``seq`` (distinct integers)."""
    sign, seq = 1, list(seq)
    for i in range(len(seq)):
        for j in range(i + 1, len(seq)):
            if seq[i] > seq[j]:
                sign = -sign
    return sign


def _minors_nullspace(R: TrigRing, rows: list, ncols: int):
    """Reduced-row-echelon null space of ``r`` independent rows from all their
    ``r × r`` minors (Laplace expansion shared over column subsets; every
    product is reduced to normal form, no division), for few columns.

    Returns ``(basis, pivot_columns)``; the pivot columns are the
    lexicographically first column set with a non-zero minor (= greedy from
    the left)."""
    r = len(rows)
    minors = {(): R.fone}
    for depth in range(1, r + 1):
        row = rows[r - depth]
        nxt = {}
        for S in combinations(range(ncols), depth):
            checkpoint()
            acc = R.fzero
            for k, col in enumerate(S):
                a = row[col]
                if a == 0:
                    continue
                sub = minors[S[:k] + S[k + 1:]]
                if sub == 0:
                    continue
                acc = acc + a * sub if k % 2 == 0 else acc - a * sub
            acc = R.freduce(acc)
            if len(acc) > MINOR_MAX_TERMS:
                raise _TooLarge
            nxt[S] = acc
        minors = nxt
    P = next((S for S in combinations(range(ncols), r) if minors[S] != 0), None)
    if P is None:
        return None
    basis = []
    for f in range(ncols):
        if f in P:
            continue
        v = [R.fzero] * ncols
        v[f] = minors[P]
        for i, p in enumerate(P):
            cols = list(P)
            cols[i] = f
            m = minors[tuple(sorted(cols))]
            if m != 0:
                v[p] = -m if _perm_sign(cols) > 0 else m
        basis.append(v)
    return basis, list(P)


def fnullspace(R: TrigRing, rows: list[list], seed: int = 0, coefficients: bool = False) -> tuple[list[list], int]:
    """:func:`nullspace` with flint polynomials in and out.

    Method.  Random points of the variety over GF(PRIME) pick rows that are
    independent there (hence independent over the fraction field: a non-zero
    minor modulo a prime is a non-zero minor) and, for many columns, the support
    of each reduced-row-echelon null vector.  Exact null vectors are computed from
    those rows alone — from all maximal minors for few columns
    (:func:`_minors_nullspace`), by fraction-free elimination otherwise
    (:func:`_fraction_free_rref`) — and every row of the matrix is then
    *verified* to annihilate them exactly: first at a second random point, where
    a non-zero value proves a row independent and it joins the elimination, then
    as a normal form.  The verified vectors bound the rank from above, the
    independent rows from below, so the rank and the basis are exact whatever the
    random points: they only decide how fast the answer is found.
    """
    rows = [[R.freduce(R.to_flint(e)) for e in r] for r in rows]
    if not rows:
        return [], 0
    ncols = len(rows[0])
    rows = [r for r in rows if any(e != 0 for e in r)]
    if not rows:
        return [[R.fone if i == j else R.fzero for i in range(ncols)] for j in range(ncols)], 0
    # sparse, small rows first: the rows picked for the exact elimination then give
    # small minors with little extraneous content (the result does not depend on it)
    rows.sort(key=lambda r: (sum(1 for e in r if e != 0), sum(len(e) for e in r)))
    rng = random.Random(seed)
    pt1, pt2 = _variety_point(R, rng), _variety_point(R, rng)
    V1 = [_values(row, pt1) for row in rows]
    V2 = [_values(row, pt2) for row in rows]
    result = None
    if ncols > MINORS_MAX_COLUMNS and all(v is not None for v in V1):
        result = _support_nullspace(R, rows, V1, V2, pt2, ncols, coefficients)
    if result is None:
        result = _dense_nullspace(R, rows, V1, V2, pt2, ncols, coefficients)
    basis, rk = result
    return [R.fprimitive(v) for v in basis], rk


def _first_failing_row(R: TrigRing, rows, V2, pt2, basis, skip=()) -> int | None:
    """Index of a row that does not annihilate every vector of ``basis``
    exactly, or None.  A non-zero value at the second point proves failure at
    once; otherwise the normal form of the product decides."""
    vb2 = [_values(v, pt2) for v in basis]
    skip = set(skip)
    for i, row in enumerate(rows):
        if i in skip:
            continue
        checkpoint()
        rv = V2[i]
        for v, vv in zip(basis, vb2):
            if rv is not None and vv is not None and sum(a * b for a, b in zip(rv, vv)) % PRIME:
                return i
            if R.fdot(row, v) != 0:
                return i
    return None


def _t_nullspace(R: TrigRing, rows: list, ncols: int):
    """Reduced-row-echelon null space by incremental Gauss–Jordan elimination on
    half-angle numerators (a UFD: every row is kept primitive, which removes the
    content that minors would carry along), rows taken smallest first.

    Returns ``(basis, pivot_columns)`` with flint normal forms."""
    T = [t_primitive(R.to_t(r)) for r in rows]
    T.sort(key=lambda r: (sum(1 for e in r if e != 0), sum(len(e) for e in r)))
    basis: list = []  # (pivot column, row)

    def eliminate(row, b, c):
        a, e = b[c], row[c]
        g = a.gcd(e)
        if not g.is_constant():
            a, e = a / g, e / g
        return t_primitive([a * x - e * y if (x != 0 or y != 0) else x for x, y in zip(row, b)])

    for row in T:
        checkpoint()
        for c, b in basis:
            if row[c] != 0:
                row = eliminate(row, b, c)
        piv = next((c for c in range(ncols) if row[c] != 0), None)
        if piv is None:
            continue
        basis = [(c, eliminate(b, row, piv) if b[piv] != 0 else b) for c, b in basis] + [(piv, row)]
    pcols = sorted(c for c, _ in basis)
    by_col = dict(basis)
    zero = R.tctx.from_dict({})
    out = []
    for f in range(ncols):
        if f in by_col:
            continue
        rows_f = [(c, b) for c, b in basis if b[f] != 0]
        L = R.tctx.constant(1)
        for c, b in rows_f:
            L = L * b[c] / L.gcd(b[c])
        v = [zero] * ncols
        v[f] = L
        for c, b in rows_f:
            v[c] = -b[f] * (L / b[c])
        out.append(R.canonical(R.from_t(t_primitive(v))))
    return out, pcols


class _TooLarge(Exception):
    """A minor grew past ``MINOR_MAX_TERMS``: it carries a large content."""


def _exact_null_vectors(R: TrigRing, rows: list, ncols: int, coefficients: bool = False):
    """Reduced-row-echelon null vectors of ``rows`` (exact) and the pivot columns.

    All methods give the same vectors up to scale (the basis depends only on
    the row space); they differ in speed.  Few columns: the maximal minors,
    unless one grows past ``MINOR_MAX_TERMS`` terms.  For coefficient rows
    (``coefficients``) a minor vector whose content does not cancel as plain
    polynomials (still more than ``CONTENT_MAX_TERMS`` terms an entry) is
    replaced by elimination on half-angle numerators with primitive rows, which
    then removes the content as it goes.  Otherwise fraction-free elimination."""
    if ncols <= MINORS_MAX_COLUMNS:
        try:
            small = _minors_nullspace(R, rows, ncols)
        except _TooLarge:
            small = None
            if coefficients:
                return _t_nullspace(R, rows, ncols)
        if small and coefficients:
            basis, pcols = small
            basis = [t_primitive(v) for v in basis]
            if any(len(e) > CONTENT_MAX_TERMS for v in basis for e in v):
                return _t_nullspace(R, rows, ncols)
            return basis, pcols
        if small:
            return small
    M, pivots, D = _fraction_free_rref(R, rows, ncols)
    pcols = [c for _, c in pivots]
    basis = []
    for f in range(ncols):
        if f in pcols:
            continue
        v = [R.fzero] * ncols
        v[f] = D if D is not None else R.fone
        for i, c in pivots:
            v[c] = -M[i][f]
        basis.append([R.freduce(e) for e in v])
    return basis, pcols


def _dense_nullspace(R: TrigRing, rows, V1, V2, pt2, ncols, coefficients=False):
    echelon = _ModRows()
    chosen: list[int] = []
    for i, vals in enumerate(V1):
        checkpoint()
        if vals is None or echelon.add(vals):
            chosen.append(i)  # a row we cannot evaluate is simply kept
        if len(echelon.rows) == ncols:
            break
    while True:
        basis, pcols = _exact_null_vectors(R, [rows[i] for i in chosen], ncols, coefficients)
        failed = _first_failing_row(R, rows, V2, pt2, basis, skip=chosen)
        if failed is None:
            return basis, len(pcols)
        chosen = sorted(chosen + [failed])  # an independent row: the rank grows


def _support_nullspace(R: TrigRing, rows, V1, V2, pt2, ncols, coefficients=False):
    """Null space of a matrix with many columns, one sparse vector at a time.

    The reduced-row-echelon basis modulo PRIME gives, for each free column
    ``f``, the support ``S_f`` of its null vector (``f`` and pivot columns only).
    The exact vector is the null vector of the columns ``S_f`` alone (their
    null space is one-dimensional: a null vector supported there vanishes at the
    other free columns), computed from ``|S_f| − 1`` rows independent at the
    point, then verified on every row.  Verified vectors certify the rank
    (``ncols − #free`` is also the rank at the point, a lower bound) and the pivot
    columns: a free column is exactly a combination of earlier pivot columns.
    Returns None when a vector fails verification (the dense method then runs)."""
    indep = _ModRows()
    for vals in V1:
        indep.add(vals)
        if len(indep.rows) == ncols:
            break
    modrows = [r for _, r in indep.rows]
    pcols = list(pivots_mod(modrows))
    basis = []
    for u in nullspace_mod(modrows):
        S = [j for j in range(ncols) if u[j]]
        checkpoint()
        sub = _ModRows()
        pick = []
        for i, vals in enumerate(V1):
            if sub.add([vals[j] for j in S]):
                pick.append(i)
                if len(pick) == len(S) - 1:
                    break
        if len(pick) != len(S) - 1:
            return None
        vs, _ = _exact_null_vectors(R, [[rows[i][j] for j in S] for i in pick], len(S), coefficients)
        if len(vs) != 1:
            return None
        v = [R.fzero] * ncols
        for j, e in zip(S, vs[0]):
            v[j] = e
        if _first_failing_row(R, rows, V2, pt2, [v]) is not None:
            return None
        basis.append(v)
    return basis, len(pcols)


def nullspace(R: TrigRing, rows: list[list]) -> tuple[list[list], int]:
    """Exact right null space of a matrix over the fraction field of the
    (integral) quotient ring.

    Returns ``(basis, rank)``: the reduced-row-echelon basis (pivot columns
    chosen from left to right; it depends only on the row space), each vector
    made canonical by :meth:`TrigRing.primitive`.  Entries are sympy elements
    when the input holds sympy elements, flint polynomials otherwise.  The rank
    is the rank at a generic configuration, decided exactly
    (:func:`fnullspace`)."""
    sympy_out = any(isinstance(e, type(R.zero)) for r in rows for e in r)
    basis, rk = fnullspace(R, rows)
    if sympy_out:
        basis = [[R.from_flint(e) for e in v] for v in basis]
    return basis, rk


def rank(R: TrigRing, rows: list[list]) -> int:
    """Exact generic rank of a matrix of ring elements: the number of pivots of
    the fraction-free elimination of all rows (every pivot has a non-zero normal
    form; every entry stays a minor of the input)."""
    rows = [[R.freduce(R.to_flint(e)) for e in r] for r in rows]
    rows = [r for r in rows if any(e != 0 for e in r)]
    if not rows:
        return 0
    return len(_fraction_free_rref(R, rows, len(rows[0]))[1])


def in_span(R: TrigRing, basis: list[list], vec: list) -> bool:
    """Exact test: does ``vec`` lie in the span of ``basis`` (generically)?"""
    if not basis:
        return all(R.is_zero(e) for e in vec)
    return rank(R, [list(b) for b in basis]) == rank(R, [list(b) for b in basis] + [list(vec)])


