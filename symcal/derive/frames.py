"""Modified D-H frames with Hayati's β (Eq. 1), symbolic and exact.

Two views of the same transforms:

* :func:`link_transforms` — sympy 4×4 matrices ``K_j -> K_{j+1}`` for display and
  for users who want the homogeneous transforms;
* :class:`LocalFrames` — the poses of every frame ``K_0 .. K_{n+2}`` expressed in
  one *reference frame* ``K_m`` of the limb, with entries in a
  :class:`~symcal.exact.ring.TrigRing`.  All exact decisions are made there:
  reciprocal products do not depend on the frame or reference point, and a
  frame in the middle of the chain keeps the polynomials small (no full forward
  kinematics from the base is ever formed).

>>> from symcal.model.catalog import catalog_limb
>>> T = link_transforms(catalog_limb("UP"))
>>> len(T)          # K0->K1, ..., K3->K4, K4->K5 (tool)
5
>>> T[-1][:3, 3].T
Matrix([[0, 0, d4]])
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp

from symcal.exact.modular import PRIME
from symcal.exact.ring import TrigRing
from symcal.model.limbs import Limb
from symcal.model.parameters import Parameter, unit_twist


def rot_z(t):
    c, s = sp.cos(t), sp.sin(t)
    return sp.Matrix([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


def rot_x(t):
    c, s = sp.cos(t), sp.sin(t)
    return sp.Matrix([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def rot_y(t):
    c, s = sp.cos(t), sp.sin(t)
    return sp.Matrix([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])


def trans(x=0, y=0, z=0):
    return sp.Matrix([[1, 0, 0, x], [0, 1, 0, y], [0, 0, 1, z], [0, 0, 0, 1]])


def mdh_transform(theta, d, a, alpha, beta=0):
    """``Rot(z, θ) Trans(z, d) Trans(x, a) Rot(x, α) Rot(y, β)`` of Eq. (1)."""
    return rot_z(theta) * trans(z=d) * trans(x=a) * rot_x(alpha) * rot_y(beta)


def joint_symbol(j: int) -> sp.Symbol:
    """The joint variable ``q_j`` (an angle for R, a length for P)."""
    return sp.Symbol(f"q{j}", real=True)


def nominal_symbol(limb: Limb, p: Parameter):
    """Nominal value of ``p`` as sympy: fixed value, ``q_j`` or a symbol."""
    v = limb.nominal_value(p)
    if v == "joint":
        return joint_symbol(p.index)
    if v is None:
        return sp.Symbol(p.nominal_name, real=True)
    return v


def link_transforms(limb: Limb, with_errors: bool = False) -> list[sp.Matrix]:
    """Homogeneous transforms ``K_j -> K_{j+1}`` (``j = 0..n+1``) of Eq. (1).

    With ``with_errors=True`` every parameter ``x`` is replaced by ``x + δx``
    (sympy symbols named after :class:`~symcal.model.parameters.Parameter.name`)."""
    n = limb.n
    out = []
    for j in range(n + 2):
        kinds = ("theta", "d", "a", "alpha", "beta") if j <= n else ("theta", "d")
        vals = []
        for k in kinds:
            p = Parameter(k, j)
            v = nominal_symbol(limb, p)
            if with_errors:
                v = v + sp.Symbol(p.name, real=True)
            vals.append(v)
        out.append(mdh_transform(*vals) if j <= n else rot_z(vals[0]) * trans(z=vals[1]))
    return out


class LocalFrames:
    """Poses of ``K_0 .. K_{n+2}`` in the reference frame ``K_m``, exactly.

    The poses are computed once with python-flint polynomials (``fposes``, the
    normal forms of :class:`~symcal.exact.ring.TrigRing`); the sympy view
    (``poses`` and the methods without the ``f`` prefix) is made from them on
    demand.

    Attributes
    ----------
    ring : TrigRing
        Generators: ``s_qj, c_qj`` per revolute joint angle, ``qj`` per prismatic
        joint variable, and sine/cosine or length generators for every symbolic
        nominal value.
    m : int
        Index of the reference frame.
    fposes : list
        ``fposes[k]`` is the 4×4 pose of ``K_k`` in ``K_m`` (nested lists of flint
        normal forms).
    """

    def __init__(self, limb: Limb, m: int | None = None, ring: TrigRing | None = None, relations=()):
        self.limb = limb
        #: ``{dependent joint: Relation}`` (:class:`symcal.derive.variety.Relation`): on a
        #: variety, ``q_b = κ + Σ c_a q_a`` replaces ``cos q_b, sin q_b``.
        self.relations = {r.dependent: r for r in relations}
        n = limb.n
        if ring is None:
            angles, lengths = frame_variables(limb, relations)
            ring = TrigRing(angles, lengths)
        self.ring = R = ring
        self.m = best_reference(limb) if m is None else m
        A = [self._link(j) for j in range(n + 2)]
        Ainv = [self._link_inverse(j, A[j]) for j in range(n + 2)]
        poses: list = [None] * (n + 3)
        poses[self.m] = _identity(R)
        for k in range(self.m + 1, n + 3):
            poses[k] = R.fmatmul(poses[k - 1], A[k - 1])
        for k in range(self.m - 1, -1, -1):
            poses[k] = R.fmatmul(poses[k + 1], Ainv[k])
        self.fposes = poses
        self._cache: dict = {}

    @property
    def poses(self) -> list:
        """``poses[k]``: the 4×4 pose of ``K_k`` in ``K_m`` (sympy ring elements)."""
        if "poses" not in self._cache:
            R = self.ring
            self._cache["poses"] = [[[R.from_flint(e) for e in row] for row in P] for P in self.fposes]
        return self._cache["poses"]

    # -- elementary transforms in the ring ----------------------------------------------
    def _cs(self, p: Parameter):
        R, v = self.ring, self.limb.nominal_value(p)
        if v == "joint" and p.index in self.relations:
            return self.relations[p.index].cos_sin(R)
        if v == "joint":
            return R.fcos(f"q{p.index}"), R.fsin(f"q{p.index}")
        if v is None:
            return R.fcos(p.nominal_name), R.fsin(p.nominal_name)
        return R.fconst(sp.cos(v)), R.fconst(sp.sin(v))

    def _len(self, p: Parameter):
        R, v = self.ring, self.limb.nominal_value(p)
        if v == "joint":
            return R.fgen(f"q{p.index}")
        if v is None:
            return R.fgen(p.nominal_name)
        return R.fconst(v)

    def _link(self, j: int):
        R = self.ring
        z, one = R.fzero, R.fone
        ct, st = self._cs(Parameter("theta", j))
        d = self._len(Parameter("d", j))
        if j == self.limb.n + 1:
            return [[ct, -st, z, z], [st, ct, z, z], [z, z, one, d], [z, z, z, one]]
        a = self._len(Parameter("a", j))
        ca, sa = self._cs(Parameter("alpha", j))
        # Rz(θ) Tz(d) Tx(a) Rx(α)   (β = 0 nominally)
        return [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [z, sa, ca, d],
            [z, z, z, one],
        ]

    def _link_inverse(self, j: int, A):
        R = self.ring
        Rt = [[A[c][r] for c in range(3)] for r in range(3)]
        p = [A[r][3] for r in range(3)]
        t = [R.freduce(-(Rt[r][0] * p[0] + Rt[r][1] * p[1] + Rt[r][2] * p[2])) for r in range(3)]
        return [Rt[0] + [t[0]], Rt[1] + [t[1]], Rt[2] + [t[2]], [R.fzero] * 3 + [R.fone]]

    # -- frame features (flint) -------------------------------------------------------
    def forigin(self, k: int) -> list:
        """``A_k`` in ``K_m`` (flint)."""
        return [self.fposes[k][r][3] for r in range(3)]

    def faxis(self, k: int, which: str) -> list:
        """Unit vector ``u_k`` (x), ``v_k`` (y) or ``w_k`` (z) of ``K_k`` in ``K_m`` (flint)."""
        c = {"u": 0, "v": 1, "w": 2}[which]
        return [self.fposes[k][r][c] for r in range(3)]

    def _fcolumn(self, k: int, c: int) -> list:
        """Column ``c`` of the rotation of ``K_k`` in ``K_m`` (0 = u, 1 = v, 2 = w; flint)."""
        return [self.fposes[k][r][c] for r in range(3)]

    def fline_twist(self, point: list, direction: list) -> list:
        """``(r × s; s)`` about the origin of ``K_m`` (flint): :meth:`~symcal.model.screws.Twist.line`
        in the ring's normal forms."""
        return self.ring.fcross(point, direction) + list(direction)

    def _ffree_twist(self, direction: list) -> list:
        """``(s; 0)`` (flint): :meth:`~symcal.model.screws.Twist.free` in the ring."""
        return list(direction) + [self.ring.fzero] * 3

    def _funit_twist(self, p: Parameter) -> list:
        return unit_twist(p, self.forigin, self._fcolumn, self.fline_twist, self._ffree_twist)

    def fjoint_twist(self, j: int) -> list:
        """Unit twist of joint ``j`` about the origin of ``K_m`` (flint): the twist of Eq. (2)
        of its joint variable ``θ_j`` (R) or ``d_j`` (P)."""
        key = ("joint", j)
        if key not in self._cache:
            self._cache[key] = self._funit_twist(self.limb.joint_variable(j))
        return list(self._cache[key])

    def ferror_twist(self, p: Parameter) -> list:
        """Unit error twist of Eq. (2) for parameter ``p``, about the origin of ``K_m`` (flint;
        the table of :func:`~symcal.model.parameters.twist_axis`)."""
        key = ("error", p)
        if key not in self._cache:
            self._cache[key] = self._funit_twist(p)
        return list(self._cache[key])

    # -- frame features (sympy) -------------------------------------------------------
    def _sym(self, vec: list) -> list:
        return [self.ring.from_flint(e) for e in vec]

    def origin(self, k: int) -> list:
        """``A_k`` in ``K_m``."""
        return self._sym(self.forigin(k))

    def axis(self, k: int, which: str) -> list:
        """Unit vector ``u_k`` (x), ``v_k`` (y) or ``w_k`` (z) of ``K_k`` in ``K_m``."""
        return self._sym(self.faxis(k, which))

    def line_twist(self, point: list, direction: list) -> list:
        """``(r × s; s)`` about the origin of ``K_m``: :meth:`~symcal.model.screws.Twist.line` in the
        ring's normal forms."""
        return self.ring.cross(point, direction) + list(direction)

    def joint_twist(self, j: int) -> list:
        """Unit twist of joint ``j`` about the origin of ``K_m``."""
        return self._sym(self.fjoint_twist(j))

    def error_twist(self, p: Parameter) -> list:
        """Unit error twist of Eq. (2) for parameter ``p``, about the origin of ``K_m``."""
        return self._sym(self.ferror_twist(p))


def _mod_rational(value) -> int:
    """An exact rational constant as an element of GF(PRIME) (what
    :meth:`~symcal.exact.ring.TrigRing.fconst` accepts: floats are not)."""
    v = sp.sympify(value)
    if not v.is_Rational:  # e.g. cos(pi/2)
        v = sp.nsimplify(v) if not v.has(sp.Float) else v
    if not v.is_Rational:
        raise ValueError(f"not a rational constant: {value!r}")
    return int(v.p) % PRIME * pow(int(v.q) % PRIME, PRIME - 2, PRIME) % PRIME


def _mod_matmul(A, B) -> list:
    return [[sum(A[r][k] * B[k][c] for k in range(4)) % PRIME for c in range(4)] for r in range(4)]


def _mod_cross(u, v) -> list:
    return [(u[1] * v[2] - u[2] * v[1]) % PRIME, (u[2] * v[0] - u[0] * v[2]) % PRIME,
            (u[0] * v[1] - u[1] * v[0]) % PRIME]


def modular_error_twists(limb: Limb, ring: TrigRing, point: list, params) -> list[list[int]]:
    """Unit error twists (Eq. 2) of ``params`` at a point of
    :func:`~symcal.exact.modular.modular_point` of ``ring`` (the ring of
    :func:`frame_variables`), about the origin of ``K_0`` in ``K_0``: the values of
    ``LocalFrames(limb, 0, ring).ferror_twist(p)`` there, element of GF(PRIME) each.

    The link transforms are evaluated over GF(PRIME) and multiplied as numbers, so
    the cost grows linearly with the number of joints; the polynomials of
    :class:`LocalFrames` grow exponentially (a generic 9R chain: 39 s and 0.7 GB,
    every reference frame tried, against milliseconds here).  Evaluation is a ring
    homomorphism, and ``s² + c² = 1`` holds at the point, so the values are exactly
    those of the normal forms (``tests/derive/test_error_model.py`` checks it)."""
    vals = dict(zip(ring.names, point))

    def cs(p: Parameter):
        v = limb.nominal_value(p)
        name = f"q{p.index}" if v == "joint" else p.nominal_name
        if v == "joint" or v is None:
            return vals[f"c_{name}"], vals[f"s_{name}"]
        return _mod_rational(sp.cos(v)), _mod_rational(sp.sin(v))

    def length(p: Parameter):
        v = limb.nominal_value(p)
        if v == "joint" or v is None:
            return vals[f"q{p.index}" if v == "joint" else p.nominal_name]
        return _mod_rational(v)

    n = limb.n
    poses = [[[int(r == c) for c in range(4)] for r in range(4)]]
    for j in range(n + 2):  # the same transforms as LocalFrames._link
        ct, st = cs(Parameter("theta", j))
        d = length(Parameter("d", j))
        if j == n + 1:
            A = [[ct, -st, 0, 0], [st, ct, 0, 0], [0, 0, 1, d], [0, 0, 0, 1]]
        else:
            a = length(Parameter("a", j))
            ca, sa = cs(Parameter("alpha", j))
            A = [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]]
        poses.append(_mod_matmul(poses[-1], A))

    def column(k, c):
        return [poses[k][r][c] for r in range(3)]

    def origin(k):
        return column(k, 3)

    def line(r, s):
        return _mod_cross(r, s) + s

    def free(s):
        return s + [0, 0, 0]

    return [unit_twist(p, origin, column, line, free) for p in params]  # as LocalFrames.ferror_twist


def frame_variables(limb: Limb, relations=()) -> tuple[list, list]:
    """``(angles, lengths)``: the variables of a limb's frames — joint variables
    and the symbolic nominal values, base to end.  On a variety (``relations``,
    :class:`symcal.derive.variety.Relation`) the dependent joint variables are left out
    and the symbolic offsets ``κ`` of the relations are added as angles."""
    dependent = {r.dependent for r in relations}
    angles, lengths = [], []
    for j in range(limb.n + 2):
        for kind in ("theta", "d", "a", "alpha") if j <= limb.n else ("theta", "d"):
            p = Parameter(kind, j)
            v = limb.nominal_value(p)
            if v == "joint":
                if j in dependent:
                    continue
                (angles if kind == "theta" else lengths).append(f"q{j}")
            elif v is None:
                (angles if kind in ("theta", "alpha") else lengths).append(p.nominal_name)
    angles += [r.offset_name for r in relations if r.offset_name]
    return angles, lengths


def _identity(R: TrigRing):
    return [[R.fone if r == c else R.fzero for c in range(4)] for r in range(4)]


def best_reference(limb: Limb) -> int:
    """Reference frame index ``m`` that keeps the fewest revolute joint angles in
    the frame poses (frames after ``m`` depend on joints ``m..k-1``, frames
    before it on joints ``k..m-1``)."""
    n = limb.n
    rev = {j for j in range(1, n + 1) if limb.kinds[j - 1] == "R"}

    def cost(m):
        total = 0
        for k in range(n + 3):
            js = range(m, k) if k > m else range(k, m)
            total += sum(1 for j in js if j in rev) ** 2
        return total

    return min(range(1, n + 2), key=lambda m: (cost(m), m))


@lru_cache(maxsize=256)
def local_frames(limb: Limb) -> LocalFrames:
    """Cached :class:`LocalFrames` in the reference frame where the joint twists
    are smallest (total number of polynomial terms; ties go to
    :func:`best_reference`'s cost).  A frame at an S or U centre, for instance,
    makes those joints' twists pure rotations.  Identical limb definitions share
    one derivation."""
    best = None
    angles, lengths = frame_variables(limb)
    R = TrigRing(angles, lengths)
    for m in range(1, limb.n + 2):
        L = LocalFrames(limb, m, ring=R)
        size = sum(len(e) for j in range(1, limb.n + 1) for e in L.fjoint_twist(j))
        key = (size, m != best_reference(limb), m)
        if best is None or key < best[0]:
            best = (key, L)
    return best[1]
