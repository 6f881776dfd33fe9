"""Exact rank certificates and screening at points of the variety over a prime field.

On every circle the point ``(c, s) = ((1 − t²)/(1 + t²), 2t/(1 + t²))`` satisfies
``c² + s² = 1`` exactly, here in GF(p) with ``p = 2^61 − 1`` (``PRIME``); lengths are
random field elements.  A minor that is non-zero modulo p is non-zero over Q, so the rank
of a stack of such evaluations is a certified *lower bound* of the generic rank over Q
(a full-rank witness is a proof); with an independent upper bound it certifies the rank
exactly.  Likewise a polynomial with a non-zero value at such a point is not an identity
(its coefficients' denominators being prime to p), while a zero value proves nothing: a
dependency or a zero seen modulo p is only a candidate until it is verified as an exact
identity in the ring (:mod:`symcal.exact.ring`, :mod:`symcal.exact.linalg`).

Points are given in the generator order of a :class:`~symcal.exact.ring.TrigRing`
(``s_x, c_x`` per angle, then the lengths); this module needs only its ``angles`` and
``lengths``.

>>> nullspace_mod([[1, 2, 3]]) == [[-2 % PRIME, 1, 0], [-3 % PRIME, 0, 1]]
True
>>> rational_reconstruct(3 * pow(7, PRIME - 2, PRIME) % PRIME)
3/7
"""

from __future__ import annotations

import flint
import sympy as sp

PRIME = (1 << 61) - 1


def _mod_value(f, point) -> int | None:
    """``f`` at a point of :func:`_variety_point`, reduced mod PRIME, or None
    when a coefficient's denominator is divisible by PRIME (then the value
    would prove nothing)."""
    for c in f.coeffs():
        q = int(c.q)
        if q != 1 and q % PRIME == 0:
            return None
    v = f(*point)
    return int(v.p) % PRIME * pow(int(v.q) % PRIME, PRIME - 2, PRIME) % PRIME


def _variety_point(R, rng) -> list:
    """A random point of the variety of the :class:`~symcal.exact.ring.TrigRing` ``R``
    over GF(PRIME) (``rng``: a ``random.Random``), as flint integers in
    generator order: on every circle ``(s, c) = (2t, 1 − t²)/(1 + t²)`` modulo
    PRIME (``1 + t²`` is never 0 there: PRIME ≡ 3 mod 4), lengths random.

    Soundness of a non-zero value (:func:`_mod_value`).  An identity ``P`` whose
    coefficients have denominators prime to PRIME is, by the division by the
    monic relations ``s² + c² − 1``, a combination of them with coefficients of
    the same kind, so it vanishes at every point of the variety over GF(PRIME).
    A non-zero value therefore proves that ``P`` is not an identity.  A zero
    value proves nothing: a non-zero normal form of total degree ``d`` vanishes
    at a random point with probability at most about ``2d / PRIME``
    (Schwartz–Zippel on the half-angle numerator), and symcal then only does the
    exact computation it would have done anyway."""
    vals = []
    for _ in R.angles:
        t = rng.randrange(2, PRIME - 2)
        inv = pow((1 + t * t) % PRIME, PRIME - 2, PRIME)
        vals += [2 * t * inv % PRIME, (1 - t * t) * inv % PRIME]
    vals += [rng.randrange(1, PRIME - 1) for _ in R.lengths]
    if not vals:
        vals = [1]
    return [flint.fmpq(v) for v in vals]


def _values(row, pt) -> list | None:
    """Values mod PRIME of the flint polynomials ``row`` at ``pt`` (None when a
    coefficient's denominator vanishes there)."""
    out = []
    for e in row:
        if e == 0:
            out.append(0)
            continue
        v = _mod_value(e, pt)
        if v is None:
            return None
        out.append(v)
    return out


class _ModRows:
    """Incremental row echelon form over GF(PRIME): which rows are independent."""

    def __init__(self):
        self.rows: list = []  # (pivot column, row normalised to 1 at the pivot)

    def add(self, vals: list) -> bool:
        v = list(vals)
        for c, r in self.rows:
            if v[c]:
                f = v[c]
                v = [(a - f * b) % PRIME for a, b in zip(v, r)]
        piv = next((c for c, a in enumerate(v) if a), None)
        if piv is None:
            return False
        inv = pow(v[piv], PRIME - 2, PRIME)
        self.rows.append((piv, [a * inv % PRIME for a in v]))
        return True



def modular_point(R, rng, fixed: dict | None = None) -> list[int]:
    """A random point of the variety of the :class:`~symcal.exact.ring.TrigRing` ``R``
    over GF(PRIME) (``rng``: a numpy ``Generator``), as field elements in
    generator order.  ``fixed`` maps angle names to ``(c, s)`` and length names to
    values to keep (e.g. the nominal dimensions while joint angles vary)."""
    fixed = fixed or {}
    vals: list[int] = []
    for x in R.angles:
        if x in fixed:
            c, s = fixed[x]
        else:
            while True:
                t = int(rng.integers(2, PRIME - 2))
                den = (1 + t * t) % PRIME
                if den:
                    break
            inv = pow(den, PRIME - 2, PRIME)
            c, s = (1 - t * t) * inv % PRIME, 2 * t * inv % PRIME
        vals += [s, c]
    for x in R.lengths:
        vals.append(fixed[x] if x in fixed else int(rng.integers(1, PRIME - 1)))
    return vals


def flint_point(point: list[int]) -> list:
    """A point of :func:`modular_point` as flint rationals, the argument :func:`evaluate_mod`
    takes as ``fpoint`` (convert once to evaluate many elements at one point)."""
    return [flint.fmpq(x) for x in point]


def evaluate_mod(p, point: list[int], fpoint: list | None = None) -> int:
    """Value of a ring element (sympy or flint) at a point of
    :func:`modular_point` (mod PRIME); ``fpoint``: the point's :func:`flint_point`
    (computed when not given)."""
    if isinstance(p, flint.fmpq_mpoly):
        if p == 0:
            return 0
        v = _mod_value(p, flint_point(point) if fpoint is None else fpoint)
        if v is not None:
            return v
        items = [(m, c) for m, c in p.to_dict().items()]  # a denominator divisible by PRIME: term by term
    else:
        items = p.terms()
    total = 0
    for monom, coeff in items:
        term = coeff.numerator % PRIME * pow(coeff.denominator % PRIME, PRIME - 2, PRIME) % PRIME
        for v, e in zip(point, monom):
            if e:
                term = term * pow(v, e, PRIME) % PRIME
        total += term
    return total % PRIME


def _echelon_mod(rows: list[list[int]]):
    """The reduced row echelon form over GF(PRIME) of ``rows`` and its pivot columns
    (python-flint's ``nmod_mat.rref``; the form is unique: the same as Gauss–Jordan
    elimination by hand, which ``tests/exact/test_exact.py`` keeps as the oracle).  Returns
    ``(M, pivots)``: ``M`` the rows of the form (lists of ints in ``[0, PRIME)``, the
    zero rows last) and ``pivots`` the column of each non-zero row's leading 1."""
    ncols = len(rows[0]) if rows else 0
    if not rows or not ncols:
        return [[e % PRIME for e in r] for r in rows], []
    form, rank = flint.nmod_mat([[e % PRIME for e in r] for r in rows], PRIME).rref()
    flat = [int(e) for e in form.entries()]
    M = [flat[i * ncols:(i + 1) * ncols] for i in range(len(rows))]
    pivots = [next(c for c, e in enumerate(M[i]) if e) for i in range(rank)]
    return M, pivots


def pivots_mod(rows: list[list[int]]) -> tuple[int, ...]:
    """Pivot columns (greedy choice of independent columns in column order)."""
    return tuple(_echelon_mod(rows)[1]) if rows else ()


def nullspace_mod(rows: list[list[int]]) -> list[list[int]]:
    """Right null space over GF(PRIME)."""
    M, piv = _echelon_mod(rows)
    ncols = len(rows[0])
    out = []
    for f in (c for c in range(ncols) if c not in piv):
        v = [0] * ncols
        v[f] = 1
        for i, c in enumerate(piv):
            v[c] = -M[i][f] % PRIME
        out.append(v)
    return out


def rational_reconstruct(a: int, bound: int = 1 << 28):
    """The small rational ``n/d`` congruent to ``a`` mod PRIME, or None."""
    r0, r1, s0, s1 = PRIME, a % PRIME, 0, 1
    while r1 > bound:
        q = r0 // r1
        r0, r1, s0, s1 = r1, r0 - q * r1, s1, s0 - q * s1
    if s1 == 0 or abs(s1) > bound:
        return None
    return sp.Rational(r1, s1)
