"""Exact arithmetic for identities in joint variables and nominal dimensions.

Every quantity symcal decides exactly (a reciprocal product, a wrench entry, a
condition between two axes) is a polynomial in the cosines and sines of the
angles involved and in the lengths.  :class:`TrigRing` works in
``Q[s_x, c_x, ..., lengths]`` modulo the relations ``s_x² + c_x² − 1``.

Decision procedure.  With lexicographic order and ``s_x > c_x`` the relations
have pairwise coprime leading monomials ``s_x²``, so they form a Gröbner basis
and the remainder (:meth:`TrigRing.reduce`) is a *canonical normal form*.  The
ideal is prime and the real points of the torus are Zariski-dense in it, so a
polynomial vanishes at **every** real configuration and every value of the
dimensions if and only if its normal form is the zero polynomial.  No float and
no sample point is involved.

>>> R = TrigRing(angles=["q1"], lengths=["a"])
>>> c, s = R.cos("q1"), R.sin("q1")
>>> R.is_zero(R.gen("a") * (c**2 + s**2) - R.gen("a"))
True
>>> R.is_zero(c * s)
False
"""

from __future__ import annotations

from typing import Sequence

import flint
import sympy as sp
from sympy import QQ
from sympy.polys.orderings import lex
from sympy.polys.rings import ring


class TrigRing:
    """``Q[s_x, c_x, lengths] / (s_x² + c_x² − 1)`` with canonical normal forms.

    Parameters
    ----------
    angles
        Names of angle variables (joint angles ``q1``, symbolic nominal angles
        ``alpha2`` ...).  Each gets a sine and a cosine generator.
    lengths
        Names of length variables (prismatic joint variables, symbolic lengths).
    """

    def __init__(self, angles: Sequence[str], lengths: Sequence[str]):
        self.angles = tuple(angles)
        self.lengths = tuple(lengths)
        names = [f"{p}_{x}" for x in self.angles for p in ("s", "c")] + list(self.lengths)
        if not names:
            names = ["_unused"]
        self.ring, *gens = ring(",".join(names), QQ, lex)
        self._gens = dict(zip(names, gens))
        self.relations = [self._gens[f"s_{x}"] ** 2 + self._gens[f"c_{x}"] ** 2 - 1 for x in self.angles]
        self._fctx = flint.fmpq_mpoly_ctx.get(tuple(names), "lex")
        self._pairs = [(names.index(f"s_{x}"), names.index(f"c_{x}")) for x in self.angles]
        self._powers: dict = {}
        self.zero = self.ring.zero
        self.one = self.ring.one

    # -- generators -----------------------------------------------------------------
    def cos(self, name: str):
        return self._gens[f"c_{name}"]

    def sin(self, name: str):
        return self._gens[f"s_{name}"]

    def gen(self, name: str):
        return self._gens[name]

    def const(self, value):
        """An exact constant (sympy Rational/Integer, int), never rounded."""
        v = sp.sympify(value)
        if not v.is_Rational:  # e.g. an unevaluated exact constant; floats are not accepted
            v = sp.nsimplify(v) if not v.has(sp.Float) else v
        if not v.is_Rational:
            raise ValueError(f"not a rational constant: {value!r}")
        return self.ring(QQ(int(v.p), int(v.q)))

    # -- normal forms -------------------------------------------------------------------
    def reduce(self, p):
        """Canonical normal form of ``p``: every ``s_x^e`` with ``e >= 2`` becomes
        ``s_x^(e mod 2) (1 - c_x²)^(e div 2)``.  This is the remainder modulo the
        Gröbner basis ``{s_x² + c_x² - 1}`` in one pass (the factors contain no
        sine, so no new reducible term appears)."""
        if not self._pairs or not p:
            return p
        pairs = self._pairs
        if all(m[si] < 2 for m in p for si, _ in pairs):
            return p
        out: dict = {}
        for monom, coeff in p.items():
            m = list(monom)
            factors = []
            for k, (si, _) in enumerate(pairs):
                e = m[si]
                if e >= 2:
                    m[si] = e & 1
                    factors.append(self._power(k, e >> 1))
            terms = {tuple(m): coeff}
            for f in factors:
                nxt: dict = {}
                for tm, tc in terms.items():
                    for fm, fc in f.items():
                        key = tuple(a + b for a, b in zip(tm, fm))
                        nxt[key] = nxt.get(key, 0) + tc * fc
                terms = nxt
            for tm, tc in terms.items():
                out[tm] = out.get(tm, 0) + tc
        return self.ring({m: c for m, c in out.items() if c})

    def _power(self, k: int, e: int):
        """``(1 - c_k²)^e``, cached."""
        key = (k, e)
        if key not in self._powers:
            c = self.ring.gens[self._pairs[k][1]]
            self._powers[key] = (1 - c * c) ** e
        return self._powers[key]

    def is_zero(self, p) -> bool:
        """Exact test: is ``p`` zero at every real configuration and dimension?"""
        return self.reduce(p) == 0

    def dot(self, u: Sequence, v: Sequence):
        return self.reduce(sum((a * b for a, b in zip(u, v)), self.zero))

    def cross(self, u: Sequence, v: Sequence) -> list:
        return [
            self.reduce(u[1] * v[2] - u[2] * v[1]),
            self.reduce(u[2] * v[0] - u[0] * v[2]),
            self.reduce(u[0] * v[1] - u[1] * v[0]),
        ]

    def matmul(self, A, B):
        n, m, k = len(A), len(B), len(B[0])
        return [[self.reduce(sum((A[i][t] * B[t][j] for t in range(m)), self.zero)) for j in range(k)] for i in range(n)]

    # -- vectors ------------------------------------------------------------------------
    def primitive(self, vec: Sequence) -> list:
        """Divide a vector by the gcd of its entries and fix its sign (first
        non-zero entry has a positive leading coefficient).  Exact: the gcd is a
        polynomial factor common to all entries (computed with python-flint)."""
        nz = [e for e in vec if e != 0]
        if not nz:
            return list(vec)
        fl = [self._to_flint(e) if e != 0 else None for e in vec]
        g = None
        for f in fl:
            if f is not None:
                g = f if g is None else g.gcd(f)
                if g.is_one():
                    break
        if not g.is_one():
            fl = [f / g if f is not None else None for f in fl]
        out = [self._from_flint(f) if f is not None else self.zero for f in fl]
        first = next(e for e in out if e != 0)
        if first.LC < 0:
            out = [-e for e in out]
        return out

    def lcm(self, polys: Sequence):
        """Least common multiple (python-flint)."""
        acc = None
        for p in polys:
            f = self._to_flint(p)
            acc = f if acc is None else (acc * f) / acc.gcd(f)
        return self._from_flint(acc) if acc is not None else self.one

    def exquo(self, p, q):
        """Exact polynomial division ``p / q`` (python-flint)."""
        return self._from_flint(self._to_flint(p) / self._to_flint(q))

    # -- python-flint bridge (fast multivariate gcd and exact division) -------------------
    def _to_flint(self, p):
        return self._fctx.from_dict({m: int(c.numerator) if c.denominator == 1 else flint.fmpq(int(c.numerator), int(c.denominator))
                                     for m, c in p.items()}) if p else self._fctx.from_dict({})

    def _from_flint(self, f):
        QQd = self.ring.domain
        return self.ring({tuple(int(e) for e in m): QQd(int(c.p), int(c.q)) for m, c in f.to_dict().items()})

    # -- conversion -------------------------------------------------------------------------
    def symbols(self) -> list:
        """sympy expressions standing for each generator (``sin(q1)``, ``a0`` ...)."""
        out = []
        for x in self.angles:
            sym = _angle_symbol(x)
            out += [sp.sin(sym), sp.cos(sym)]
        out += [_length_symbol(x) for x in self.lengths]
        return out or [sp.Symbol("_unused")]

    def to_expr(self, p) -> sp.Expr:
        return p.as_expr(*self.symbols())

    def evaluate(self, p, values: dict) -> "sp.Rational | float":
        """Evaluate at a point: ``values`` maps angle names to angles and length
        names to lengths (numbers or mpmath values)."""
        import mpmath

        point = []
        for x in self.angles:
            point += [mpmath.sin(values[x]), mpmath.cos(values[x])]
        point += [values[x] for x in self.lengths]
        total = mpmath.mpf(0)
        for monom, coeff in p.terms():
            term = mpmath.mpf(int(coeff.numerator)) / int(coeff.denominator)
            for v, e in zip(point, monom):
                if e:
                    term *= v ** e
            total += term
        return total


def _angle_symbol(name: str) -> sp.Symbol:
    return sp.Symbol(_pretty(name), real=True)


def _length_symbol(name: str) -> sp.Symbol:
    return sp.Symbol(_pretty(name), real=True)


def _pretty(name: str) -> str:
    # q1 -> q1, alpha2 -> alpha2 (sympy prints greek names nicely in LaTeX)
    return name


def nullspace(R: TrigRing, rows: list[list]) -> tuple[list[list], int]:
    """Exact right null space of a polynomial matrix over the fraction field of
    the (integral) quotient ring, by fraction-free Gauss–Jordan elimination.

    Returns ``(basis, rank)``; each basis vector has polynomial entries (common
    factors removed).  Pivots are tested for zero with the canonical normal form,
    so the rank is the rank at a generic configuration, decided exactly.
    """
    M = [[R.reduce(e) for e in row] for row in rows]
    ncols = len(M[0]) if M else 0
    pivots: list[tuple[int, int]] = []
    used: set = set()
    r = 0
    while r < len(M):
        # full pivoting on the smallest non-zero entry keeps the polynomials small
        cand = [(len(M[i][c].terms()), M[i][c].degree(), i, c)
                for i in range(r, len(M)) for c in range(ncols) if c not in used and M[i][c] != 0]
        if not cand:
            break
        _, _, p, col = min(cand)
        M[r], M[p] = M[p], M[r]
        piv = M[r][col]
        for i in range(len(M)):
            if i == r or M[i][col] == 0:
                continue
            e = M[i][col]
            M[i] = R.primitive([R.reduce(piv * M[i][j] - e * M[r][j]) for j in range(ncols)])
        M[r] = R.primitive(M[r])
        pivots.append((r, col))
        used.add(col)
        r += 1
    pivot_cols = {c for _, c in pivots}
    free = [c for c in range(ncols) if c not in pivot_cols]
    basis = []
    for f in free:
        rows_f = [(i, c) for i, c in pivots if M[i][f] != 0]
        L = R.lcm([M[i][c] for i, c in rows_f]) if rows_f else R.one
        v = [R.zero] * ncols
        v[f] = L
        for i, c in rows_f:
            v[c] = R.reduce(-M[i][f] * R.exquo(L, M[i][c]))
        basis.append(R.primitive(v))
    return basis, len(pivots)


def in_span(R: TrigRing, basis: list[list], vec: list) -> bool:
    """Exact test: does ``vec`` lie in the span of ``basis`` (generically)?"""
    if not basis:
        return all(R.is_zero(e) for e in vec)
    _, r0 = nullspace(R, [list(b) for b in basis])
    _, r1 = nullspace(R, [list(b) for b in basis] + [list(vec)])
    return r0 == r1


# ---------------------------------------------------------------------------------------
# Exact rank certificates at points of the variety over a prime field.
#
# On every circle the point (c, s) = ((1 - t²)/(1 + t²), 2t/(1 + t²)) satisfies
# c² + s² = 1 exactly, here in GF(p) with p = 2^61 - 1; lengths are random field
# elements.  A minor that is non-zero modulo p is non-zero over Q, so the rank of a
# stack of such evaluations is a certified *lower bound* of the generic rank over Q
# (a full-rank witness is a proof); with an independent upper bound it certifies the
# rank exactly.  A dependency seen modulo p is only a candidate until it is verified
# as an exact identity in the ring.
# ---------------------------------------------------------------------------------------

PRIME = (1 << 61) - 1


def modular_point(R: TrigRing, rng, fixed: dict | None = None) -> list[int]:
    """A random point of the ring's variety over GF(PRIME), as field elements in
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


def evaluate_mod(p, point: list[int]) -> int:
    """Value of a ring element at a point of :func:`modular_point` (mod PRIME)."""
    total = 0
    for monom, coeff in p.terms():
        term = coeff.numerator % PRIME * pow(coeff.denominator % PRIME, PRIME - 2, PRIME) % PRIME
        for v, e in zip(point, monom):
            if e:
                term = term * pow(v, e, PRIME) % PRIME
        total += term
    return total % PRIME


def _echelon_mod(rows: list[list[int]]):
    M = [[e % PRIME for e in r] for r in rows]
    pivots, r = [], 0
    ncols = len(M[0]) if M else 0
    for c in range(ncols):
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
    import sympy as sp

    r0, r1, s0, s1 = PRIME, a % PRIME, 0, 1
    while r1 > bound:
        q = r0 // r1
        r0, r1, s0, s1 = r1, r0 - q * r1, s1, s0 - q * s1
    if s1 == 0 or abs(s1) > bound:
        return None
    return sp.Rational(r1, s1)
