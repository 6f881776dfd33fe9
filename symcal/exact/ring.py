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
no sample point decides anything.

Two representations of the same ring:

* **(s, c) normal forms** — the public one.  Elements are sympy ``PolyElement``
  objects (``ring``); the heavy arithmetic runs on python-flint ``fmpq_mpoly``
  copies (``fctx``; :meth:`TrigRing.to_flint`, :meth:`TrigRing.freduce`), which
  are the same polynomials.
* **half-angle numerators** (``tctx``) — with ``t_x = tan(x/2)``,
  ``c_x = (1 − t_x²)/(1 + t_x²)`` and ``s_x = 2 t_x/(1 + t_x²)``, a normal form of
  degree ``≤ D_x`` in ``(s_x, c_x)`` is ``N(t)/Π(1 + t_x²)^{D_x}`` with a plain
  polynomial ``N`` of degree ``≤ 2 D_x`` in ``t_x``, and the map is a bijection
  between the two spaces (both have dimension ``2 D_x + 1``).  ``Q[t, lengths]``
  is a unique factorisation domain without relations: there gcds and primitive
  parts are true ones.  In the quotient ring common factors hide
  (``s·s = (1 − c)(1 + c)``), so :meth:`TrigRing.primitive` takes the gcd of a
  vector's half-angle numerators and maps it back: the result depends only on

The exact linear algebra over this ring is :mod:`symcal.exact.linalg`, the screening at
random points of its variety over GF(2^61 − 1) :mod:`symcal.exact.modular`, and the
relations between columns :mod:`symcal.exact.relations`.

>>> R = TrigRing(angles=["q1"], lengths=["a"])
>>> c, s = R.cos("q1"), R.sin("q1")
>>> R.is_zero(R.gen("a") * (c**2 + s**2) - R.gen("a"))
True
>>> R.is_zero(c * s)
False
"""

from __future__ import annotations

import math
import random
from typing import Sequence

import flint
import sympy as sp
from sympy import QQ
from sympy.polys.orderings import lex
from sympy.polys.rings import ring

from symcal.exact.modular import PRIME, _values, _variety_point
from symcal.resources import checkpoint



class TrigRing:
    """``Q[s_x, c_x, lengths] / (s_x² + c_x² − 1)`` with canonical normal forms.

    Parameters
    ----------
    angles
        Names of angle variables (joint angles ``q1``, symbolic nominal angles
        ``alpha2`` ...).  Each gets a sine and a cosine generator.
    lengths
        Names of length variables (prismatic joint variables, symbolic lengths).

    Attributes
    ----------
    ring
        The sympy polynomial ring, generators ``s_x, c_x`` per angle then the
        lengths, lexicographic order.
    fctx
        python-flint context with the same generators and order.
    tctx
        python-flint context of the half-angle numerators: ``t_x`` per angle,
        then the lengths.
    """

    def __init__(self, angles: Sequence[str], lengths: Sequence[str]):
        self.angles = tuple(angles)
        self.lengths = tuple(lengths)
        names = [f"{p}_{x}" for x in self.angles for p in ("s", "c")] + list(self.lengths)
        if not names:
            names = ["_unused"]
        self.names = tuple(names)
        self.ring, *gens = ring(",".join(names), QQ, lex)
        self._gens = dict(zip(names, gens))
        self.relations = [self._gens[f"s_{x}"] ** 2 + self._gens[f"c_{x}"] ** 2 - 1 for x in self.angles]
        self.fctx = flint.fmpq_mpoly_ctx.get(self.names, "lex")
        self._fgens = dict(zip(names, self.fctx.gens()))
        self._pairs = [(names.index(f"s_{x}"), names.index(f"c_{x}")) for x in self.angles]
        self._frel = [self._fgens[f"s_{x}"] ** 2 + self._fgens[f"c_{x}"] ** 2 - 1 for x in self.angles]
        tnames = [f"t_{x}" for x in self.angles] + list(self.lengths)
        self.tctx = flint.fmpq_mpoly_ctx.get(tuple(tnames) if tnames else ("_unused",), "lex")
        self._tgens = self.tctx.gens()
        self._powers: dict = {}
        self.zero = self.ring.zero
        self.one = self.ring.one
        self.fzero = self.fctx.from_dict({})
        self.fone = self.fctx.constant(1)

    # -- generators -----------------------------------------------------------------
    def cos(self, name: str):
        return self._gens[f"c_{name}"]

    def sin(self, name: str):
        return self._gens[f"s_{name}"]

    def gen(self, name: str):
        return self._gens[name]

    def fcos(self, name: str):
        return self._fgens[f"c_{name}"]

    def fsin(self, name: str):
        return self._fgens[f"s_{name}"]

    def fgen(self, name: str):
        return self._fgens[name]

    def const(self, value):
        """An exact constant (sympy Rational/Integer, int), never rounded."""
        v = sp.sympify(value)
        if not v.is_Rational:  # e.g. an unevaluated exact constant; floats are not accepted
            v = sp.nsimplify(v) if not v.has(sp.Float) else v
        if not v.is_Rational:
            raise ValueError(f"not a rational constant: {value!r}")
        return self.ring(QQ(int(v.p), int(v.q)))

    def fconst(self, value):
        """:meth:`const` in the flint context (exact: a Rational is taken as it is;
        ``nsimplify`` would round a tiny one such as 10**-35 to 0)."""
        v = sp.sympify(value)
        if not v.is_Rational:  # e.g. cos(pi/2); floats are not accepted
            v = sp.nsimplify(v) if not v.has(sp.Float) else v
        if not v.is_Rational:
            raise ValueError(f"not a rational constant: {value!r}")
        return self.fctx.constant(flint.fmpq(int(v.p), int(v.q)))

    # -- normal forms -------------------------------------------------------------------
    def reduce(self, p):
        """Canonical normal form of ``p``: every ``s_x^e`` with ``e >= 2`` becomes
        ``s_x^(e mod 2) (1 - c_x²)^(e div 2)``.  This is the remainder modulo the
        Gröbner basis ``{s_x² + c_x² - 1}`` in one pass (the factors contain no
        sine, so no new reducible term appears)."""
        if not isinstance(p, type(self.zero)):
            return self.from_flint(self.freduce(p))
        if not self._pairs or not p:
            return p
        pairs = self._pairs
        if all(m[si] < 2 for m in p for si, _ in pairs):
            return p
        if len(p) > 64:  # large: the same remainder, computed by flint
            return self.from_flint(self.freduce(self.to_flint(p)))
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

    def freduce(self, f):
        """Normal form of a flint polynomial: the remainder of the division by
        each relation ``s_x² + c_x² − 1`` in turn (its leading monomial is
        ``s_x²``; dividing by one relation creates no ``s_y²`` of another)."""
        if not self._pairs:
            return f
        degs = f.degrees()
        for (si, _), rel in zip(self._pairs, self._frel):
            if degs[si] >= 2:
                f = divmod(f, rel)[1]
        return f

    def is_zero(self, p) -> bool:
        """Exact test: is ``p`` zero at every real configuration and dimension?"""
        if isinstance(p, type(self.zero)):
            return self.reduce(p) == 0
        return self.freduce(p) == 0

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

    # the same operations on flint polynomials
    def fdot(self, u: Sequence, v: Sequence):
        acc = self.fzero
        for a, b in zip(u, v):
            if a != 0 and b != 0:
                acc += a * b
        return self.freduce(acc)

    def fcross(self, u: Sequence, v: Sequence) -> list:
        return [
            self.freduce(u[1] * v[2] - u[2] * v[1]),
            self.freduce(u[2] * v[0] - u[0] * v[2]),
            self.freduce(u[0] * v[1] - u[1] * v[0]),
        ]

    def fmatmul(self, A, B):
        n, m, k = len(A), len(B), len(B[0])
        out = []
        for i in range(n):
            row = []
            for j in range(k):
                acc = self.fzero
                for t in range(m):
                    if A[i][t] != 0 and B[t][j] != 0:
                        acc += A[i][t] * B[t][j]
                row.append(self.freduce(acc))
            out.append(row)
        return out

    # -- screening at random points of the variety over GF(PRIME) ------------------------
    def point(self, k: int = 0) -> list:
        """The ``k``-th random point of the variety over GF(PRIME) (fixed seeds:
        deterministic), as flint integers in generator order."""
        pts = self.__dict__.setdefault("_points", {})
        if k not in pts:
            pts[k] = _variety_point(self, random.Random(0x5EED + k))
        return pts[k]

    def values(self, vec: Sequence, k: int = 0) -> list | None:
        """Values mod PRIME of flint polynomials at :meth:`point` ``k`` (None when a
        coefficient's denominator vanishes there)."""
        return _values(vec, self.point(k))

    def fdot_is_zero(self, u: Sequence, v: Sequence, values=None) -> bool:
        """Exact test ``u · v ≡ 0``.  A non-zero value at a random point of the
        variety proves non-zero (no polynomial product needed); otherwise the
        normal form decides.  ``values`` may hold precomputed
        ``(values(u), values(v))``."""
        uv, vv = values if values is not None else (self.values(u), self.values(v))
        if uv is not None and vv is not None and sum(a * b for a, b in zip(uv, vv)) % PRIME:
            return False
        return self.fdot(u, v) == 0

    # -- vectors ------------------------------------------------------------------------
    def primitive(self, vec: Sequence) -> list:
        """A canonical representative of the direction of ``vec`` (sympy elements).

        The vector is mapped to half-angle numerators, divided by the gcd of its
        entries there (a true gcd: ``Q[t, lengths]`` is a UFD), mapped back with
        the smallest degrees, scaled to coprime integer coefficients and signed so
        that the first non-zero entry has a positive leading coefficient.  Two
        vectors with the same direction over the fraction field give the same
        result (up to the rare half-angle multiplier discussed in
        :meth:`from_t`, which is never introduced)."""
        return [self.from_flint(e) for e in self.fprimitive([self.to_flint(e) for e in vec])]

    def fprimitive(self, vec: Sequence) -> list:
        """:meth:`primitive` on flint polynomials."""
        vec = [self.freduce(e) for e in vec]
        if all(e == 0 for e in vec):
            return list(vec)
        # a common factor of the normal forms as polynomials is cheap to find and
        # remove (the quotients are normal forms again); the half-angle gcd below
        # then only looks for what the relations hide
        vec = t_primitive(vec)
        N, D = self._to_t(vec)
        P = t_primitive(N)
        if P is N and self._t_degrees(N) == D:
            # no common factor and already of the smallest degrees: from_t(N) == vec
            return self.canonical(vec)
        return self.canonical(self.from_t(P))

    def canonical(self, vec: Sequence) -> list:
        """Scale a flint vector to coprime integer coefficients and make the
        leading coefficient (lexicographic) of its first non-zero entry positive."""
        coeffs = [c for e in vec for c in e.coeffs()]
        if not coeffs:
            return list(vec)
        num, den = 0, 1
        for c in coeffs:
            num = math.gcd(num, int(c.p))
            den = den * int(c.q) // math.gcd(den, int(c.q))
        first = next(e for e in vec if e != 0)
        sign = -1 if first.leading_coefficient() < 0 else 1
        scale = flint.fmpq(sign * den, num)
        if scale == 1:
            return list(vec)
        return [e * scale for e in vec]

    def lcm(self, polys: Sequence):
        """Least common multiple of representatives (python-flint)."""
        acc = None
        for p in polys:
            f = self.to_flint(p)
            acc = f if acc is None else (acc * f) / acc.gcd(f)
        return self.from_flint(acc) if acc is not None else self.one

    def exquo(self, p, q):
        """Exact polynomial division ``p / q`` of representatives (python-flint)."""
        return self.from_flint(self.to_flint(p) / self.to_flint(q))

    # -- python-flint bridge -----------------------------------------------------------------
    def to_flint(self, p):
        """The same polynomial in ``fctx`` (flint polynomials pass through)."""
        if isinstance(p, flint.fmpq_mpoly):
            return p
        if isinstance(p, int):
            return self.fctx.constant(p)
        return self.fctx.from_dict({m: flint.fmpq(int(c.numerator), int(c.denominator)) for m, c in p.items()}) \
            if p else self.fctx.from_dict({})

    def from_flint(self, f):
        """The same polynomial as a sympy element of ``ring``."""
        if not isinstance(f, flint.fmpq_mpoly):
            return f
        QQd = self.ring.domain
        return self.ring({tuple(int(e) for e in m): QQd(int(c.p), int(c.q)) for m, c in f.to_dict().items()})

    # kept for callers of the former private names
    _to_flint = to_flint
    _from_flint = from_flint

    # -- half-angle numerators ----------------------------------------------------------------
    # Both maps are a monomial map into an auxiliary context (a pass over the terms
    # in Python, no arithmetic) followed by one python-flint composition:
    #   to_t:   s^a c^b -> T^a X^b Y^(D-a-b),  T = 2t, X = 1 - t², Y = 1 + t²;
    #   from_t: t^k -> S^k W^(D-k) (k <= D) or S^(2D-k) V^(k-D) (k > D),
    #           S = s, W = 1 + c, V = 1 - c, times 2^-D
    # (t = s/(1 + c) = (1 - c)/s and 1 + t² = 2/(1 + c)).
    def _aux(self):
        if not hasattr(self, "_auxdata"):
            nang = len(self.angles)
            lens = list(self.lengths)
            a1 = [f"{p}_{x}" for x in self.angles for p in ("T", "X", "Y")] + lens or ["_unused"]
            a2 = [f"{p}_{x}" for x in self.angles for p in ("S", "W", "V")] + lens or ["_unused"]
            ctx1 = flint.fmpq_mpoly_ctx.get(tuple(a1), "lex")
            ctx2 = flint.fmpq_mpoly_ctx.get(tuple(a2), "lex")
            tg = self._tgens
            sub1 = []
            for k in range(nang):
                t = tg[k]
                sub1 += [2 * t, 1 - t * t, 1 + t * t]
            sub1 += list(tg[nang:]) if lens else ([tg[0]] if not nang else [])
            sub2 = []
            for x in self.angles:
                sx, cx = self._fgens[f"s_{x}"], self._fgens[f"c_{x}"]
                sub2 += [sx, 1 + cx, 1 - cx]
            fg = self.fctx.gens()
            sub2 += list(fg[2 * nang:]) if lens else ([fg[0]] if not nang else [])
            self._auxdata = (ctx1, sub1, ctx2, sub2)
        return self._auxdata

    def to_t(self, vec: Sequence) -> list:
        """Half-angle numerators of a vector of flint polynomials, with one common
        denominator ``Π (1 + t_x²)^{D_x}``, ``D_x`` the largest degree in
        ``(s_x, c_x)`` of any entry.  Entries need not be reduced."""
        return self._to_t(vec)[0]

    def _t_degrees(self, vec: Sequence) -> list:
        """``⌈deg_{t_x} / 2⌉`` per angle over the entries: the degrees :meth:`from_t` uses."""
        nang = len(self.angles)
        D = [0] * nang
        for e in vec:
            if e == 0:
                continue
            for k, d in enumerate(e.degrees()[:nang]):
                if (d + 1) // 2 > D[k]:
                    D[k] = (d + 1) // 2
        return D

    def _to_t(self, vec: Sequence):
        nang = len(self.angles)
        ctx1, sub1, _, _ = self._aux()
        dicts = [e.to_dict() for e in vec]
        D = [0] * nang
        pairs = self._pairs
        for d in dicts:
            for m in d:
                for k, (si, ci) in enumerate(pairs):
                    e = m[si] + m[ci]
                    if e > D[k]:
                        D[k] = e
        off = 2 * nang
        out = []
        for d in dicts:
            if not d:
                out.append(self.tctx.from_dict({}))
                continue
            aux = {}
            for m, c in d.items():
                key = []
                for k, (si, ci) in enumerate(pairs):
                    a, b = m[si], m[ci]
                    key += [a, b, D[k] - a - b]
                aux[tuple(key) + tuple(m[off:])] = c
            out.append(ctx1.from_dict(aux).compose(*sub1, ctx=self.tctx))
        return out, D

    def from_t(self, vec: Sequence) -> list:
        """Normal forms of a vector given by half-angle numerators with a common
        denominator.  The degrees are the smallest possible,
        ``D_x = ⌈deg_{t_x} / 2⌉`` over the entries.  (When the largest degree is
        odd, ``(a + b t) N`` would be a representative of the same degree too;
        symcal never multiplies by such a factor.)"""
        nang = len(self.angles)
        _, _, ctx2, sub2 = self._aux()
        dicts = [e.to_dict() for e in vec]
        D = self._t_degrees(vec)
        scale = flint.fmpq(1, 2 ** sum(D))
        out = []
        for d in dicts:
            if not d:
                out.append(self.fctx.from_dict({}))
                continue
            aux = {}
            for m, c in d.items():
                key = []
                for k in range(nang):
                    e, Dk = m[k], D[k]
                    key += [e, Dk - e, 0] if e <= Dk else [2 * Dk - e, 0, e - Dk]
                aux[tuple(key) + tuple(m[nang:])] = c
            f = ctx2.from_dict(aux).compose(*sub2, ctx=self.fctx)
            out.append(self.freduce(f) * scale)
        return out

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
        return self.from_flint(p).as_expr(*self.symbols())

    def evaluate(self, p, values: dict) -> "sp.Rational | float":
        """Evaluate at a point: ``values`` maps angle names to angles and length
        names to lengths (numbers or mpmath values)."""
        import mpmath

        p = self.from_flint(p)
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



# ---------------------------------------------------------------------------------------
# Primitive parts of vectors of polynomials (one flint context: normal forms or
# half-angle numerators).
# ---------------------------------------------------------------------------------------

FACTOR_MAX_TERMS = 4000  # factor the smallest entry when it is at most this big


def t_primitive(vec: Sequence) -> list:
    """Divide a vector of polynomials (one flint context) by the gcd of its entries.
    Returns ``vec`` itself when the gcd is a constant.

    The gcd divides the smallest entry.  When that entry is small it is
    factored (python-flint) and each irreducible factor is divided out of every
    entry as often as it divides all of them — far cheaper than a gcd of large
    entries that share a large factor.  Otherwise gcds are taken smallest
    entries first."""
    nz = sorted((e for e in vec if e != 0), key=len)
    if not nz:
        return vec
    if len(nz[0]) <= FACTOR_MAX_TERMS:
        checkpoint()
        _, factors = nz[0].factor()
        g = None
        out = list(vec)
        for f, mult in factors:
            if f.is_constant():
                continue
            for _ in range(mult):
                checkpoint()
                quo = []
                for e in out:
                    if e == 0:
                        quo.append(e)
                        continue
                    q, r = divmod(e, f)
                    if r != 0:
                        quo = None
                        break
                    quo.append(q)
                if quo is None:
                    break
                out = quo
                g = f if g is None else g * f
        return vec if g is None else out
    g = None
    for e in nz:
        checkpoint()
        g = e if g is None else g.gcd(e)
        if g.is_constant():
            return vec
    return [e / g if e != 0 else e for e in vec]
