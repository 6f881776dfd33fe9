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
  the direction of the vector.

Exact linear algebra (:func:`nullspace`, :func:`product_relations`) picks rows
and supports at random points of the variety over GF(2^61 − 1), computes the
null vectors exactly (minors reduced to normal form, fraction-free elimination
of representatives, or elimination of half-angle numerators), and verifies
every row as an identity.  The random points decide how much work is done,
never what the answer is (:func:`_variety_point` states why a non-zero value
there is a proof and a zero value is not).

>>> R = TrigRing(angles=["q1"], lengths=["a"])
>>> c, s = R.cos("q1"), R.sin("q1")
>>> R.is_zero(R.gen("a") * (c**2 + s**2) - R.gen("a"))
True
>>> R.is_zero(c * s)
False
>>> basis, rank = nullspace(R, [[c, s, R.zero]])      # vectors (x, y, z) with c x + s y = 0
>>> rank, [[str(e) for e in v] for v in basis]
(1, [['s_q1', '-c_q1', '0'], ['0', '0', '1']])
"""

from __future__ import annotations

import math
import random
from functools import lru_cache
from typing import Sequence

import flint
import sympy as sp
from sympy import QQ
from sympy.polys.orderings import lex
from sympy.polys.rings import ring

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
# Exact linear algebra over the fraction field, on half-angle numerators.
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


def _variety_point(R: TrigRing, rng: random.Random) -> list:
    """A random point of the variety over GF(PRIME), as flint integers in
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
    from itertools import combinations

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


# ---------------------------------------------------------------------------------------
# Exact rank certificates at points of the variety over a prime field.
#
# On every circle the point (c, s) = ((1 - t²)/(1 + t²), 2t/(1 + t²)) satisfies
# c² + s² = 1 exactly, here in GF(p) with p = 2^61 - 1; lengths are random field
# elements.  A minor that is non-zero modulo p is non-zero over Q, so the rank of a
# stack of such evaluations is a certified *lower bound* of the generic rank over Q
# (a full-rank witness is a proof); with an independent upper bound it certifies the
# rank exactly.  Likewise a polynomial with a non-zero value at such a point is not
# an identity (its coefficients' denominators being prime to p), while a zero value
# proves nothing: a dependency or a zero seen modulo p is only a candidate until it
# is verified as an exact identity in the ring.
# ---------------------------------------------------------------------------------------

PRIME = (1 << 61) - 1
MINORS_MAX_COLUMNS = 8  # up to this many columns null spaces come from all maximal minors
MINOR_MAX_TERMS = 60000  # ... unless a minor grows past this size
CONTENT_MAX_TERMS = 2000  # coefficient rows: a null vector still this large after its gcd carries hidden content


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
    elimination by hand, which ``tests/test_exact.py`` keeps as the oracle).  Returns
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
    shortens a lone ``sin(x)`` or ``cos(x)`` of a symbol (``tests/test_exact.py``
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
    rng = random.Random(seed)
    jset = set(joint_vars)
    base = _variety_point(R, rng)

    def config_point():
        pt = _variety_point(R, rng)
        return [pt[i] if i in jset else base[i] for i in range(len(pt))]

    echelon = _ModRows()
    stale, npts = 0, 0
    need = -(-ncols // max(nw, 1)) + 2
    ok = True
    while len(echelon.rows) < ncols and npts < 4 * ncols + 8:
        checkpoint()
        pt = config_point()
        npts += 1
        wv = [_values(w, pt) for w in wrenches]
        tv = [_values(t, pt) for t in twists]
        if any(v is None for v in wv + tv):
            ok = False
            break
        grew = False
        for k in range(nw):
            row = [sum(a * b for a, b in zip(wv[k], tv[j])) % PRIME for j in range(ncols)]
            if echelon.add(row):
                grew = True
        stale = 0 if grew else stale + 1
        if npts >= need and stale >= 3:
            break
    products: dict = {}

    def product(k, j):
        if (k, j) not in products:
            products[(k, j)] = R.fdot(wrenches[k], twists[j])
        return products[(k, j)]

    if ok:
        modrows = [r for _, r in echelon.rows]
        rank_lb = len(modrows)
        if rank_lb == ncols:
            return [], ncols
        basis = []
        for u in nullspace_mod(modrows) if modrows else [[int(i == j) for i in range(ncols)] for j in range(ncols)]:
            S = [j for j in range(ncols) if u[j]]
            rows = split_by_monomials(R, [product(k, j) for k in range(nw) for j in S], joint_vars)
            # the split rows hold one block of |S| columns per wrench: stack them
            sub_rows = []
            for r in rows:
                for k in range(nw):
                    blk = r[k * len(S):(k + 1) * len(S)]
                    if any(e != 0 for e in blk):
                        sub_rows.append(blk)
            vs, _ = fnullspace(R, sub_rows, coefficients=True) if sub_rows else ([[R.fone if i == j else R.fzero for i in range(len(S))]
                                                                 for j in range(len(S))], 0)
            if len(vs) != 1:
                ok = False
                break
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
                    ok = False
                    break
            if not ok:
                break
            basis.append(v)
        if ok:
            return basis, ncols - len(basis)
    # fallback: the whole split matrix
    polys = [product(k, j) for k in range(nw) for j in range(ncols)]
    rows = split_by_monomials(R, polys, joint_vars)
    stacked = []
    for r in rows:
        for k in range(nw):
            blk = r[k * ncols:(k + 1) * ncols]
            if any(e != 0 for e in blk):
                stacked.append(blk)
    return fnullspace(R, stacked, coefficients=True) if stacked else ([[R.fone if i == j else R.fzero for i in range(ncols)]
                                                     for j in range(ncols)], 0)
