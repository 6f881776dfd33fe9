"""Unit error twists (Eq. 2), redundancy elimination (§2.2), minimal model (Eq. 5).

The complete parameter set of an n-joint chain has ``5n + 7`` parameters
(:func:`~symcal.model.parameters.all_parameters`).  §2.2 removes the redundant ones
while keeping **every** encoder offset, prismatic ones included:

* β rule: ``β_k`` (between ``z_k`` and ``z_{k+1}``) is redundant unless the two
  axes are parallel (basic D-H convention, Cases 1 and 2 step 1).
* Parallel axes: translations ``d_k`` along parallel axes are the same free
  vector; along a run of parallel axes one is kept — the encoder offset of the
  prismatic joint in the run if there is one (Case 2 step 1), otherwise the
  last (forward algorithm) or first (backward algorithm) of the run (Case 1).
* Case 2 step 2: for a prismatic joint ``j``, ``a_{j-1}`` and ``a_j`` are redundant.

What remains is the minimal model of Eq. (5): encoder offsets ``T_a`` (one per
joint) and ``N = 4 n_r + 2 n_p + 6 − n`` structural errors ``T_s``.

>>> from symcal.model.catalog import catalog_limb
>>> m = minimal_model(catalog_limb("UP"))
>>> [p.name for p in m.structural]
['dtheta0', 'dd0', 'da0', 'dalpha0', 'dd1', 'da1', 'dalpha1', 'dd2', 'dalpha2', 'dtheta3', 'dalpha3', 'dtheta4', 'dd4']
>>> m.N, [p.name for p in m.encoder_offsets]
(13, ['dtheta1', 'dtheta2', 'dd3'])
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from symcal.errors import GeometryError, SpecError
from symcal.exact.modular import PRIME, modular_point, nullspace_mod, pivots_mod, rational_reconstruct
from symcal.exact.ring import TrigRing
from symcal.derive.frames import frame_variables, local_frames, modular_error_twists
from symcal.model.limbs import Limb
from symcal.model.parameters import Parameter, all_parameters
from symcal.resources import checkpoint, stage

ALGORITHMS = ("forward", "backward")


@dataclass(frozen=True)
class MinimalModel:
    """The minimal error model of Eq. (5) of one serial chain.

    Attributes
    ----------
    limb : Limb
    algorithm : str
        ``"forward"`` (Fig. 3) or ``"backward"``.
    encoder_offsets : tuple of Parameter
        One per joint ``1..n`` (``δθ_j`` or ``δd_j``), the columns of ``T_a``.
    structural : tuple of Parameter
        The ``N`` structural errors, base to end, the columns of ``T_s``.
    redundant : tuple of (Parameter, str)
        Each removed parameter with the rule that removed it.
    """

    limb: Limb
    algorithm: str
    encoder_offsets: tuple
    structural: tuple
    redundant: tuple

    @property
    def N(self) -> int:
        """Number of structural errors, ``4 n_r + 2 n_p + 6 − n`` (Eq. 8's N_i)."""
        l = self.limb
        return 4 * l.n_r + 2 * l.n_p + 6 - l.n

    @property
    def count_matches(self) -> bool:
        """Do the §2.2 rules leave exactly ``N`` structural errors?  (Not for
        adjacent prismatic joints, which the paper does not treat.)"""
        return len(self.structural) == self.N

    @property
    def serial_count(self) -> int:
        """``N_serial = 4 n_r + 2 n_p + 6`` (offsets plus structural errors)."""
        return len(self.structural) + len(self.encoder_offsets)  # 4n_r + 2n_p + 6 when count_matches

    @property
    def parameters(self) -> tuple:
        """All minimal-model parameters, base to end (offsets interleaved)."""
        return tuple(sorted(self.encoder_offsets + self.structural, key=lambda p: p.sort_key))

    @property
    def actuated_offset(self) -> Parameter | None:
        """The encoder offset of the actuated joint (None for a passive limb)."""
        a = self.limb.actuated
        return self.limb.joint_variable(a) if a else None

    def twist_columns(self, params=None) -> list[list]:
        """Exact unit twists (ring elements) about the origin of the reference
        frame ``K_m`` of :func:`~symcal.derive.frames.local_frames`."""
        L = local_frames(self.limb)
        return [L.error_twist(p) for p in (params or self.parameters)]

    def twists(self, params=None, about_tcp: bool = True) -> sp.Matrix:
        """Unit error twists of Eq. (2) as a sympy ``6 × len(params)`` matrix,
        ``(linear; angular)``, in the coordinates of the reference frame ``K_m``
        (``self.reference_frame``) and about the TCP ``A_{n+2}`` (or about the
        origin of ``K_m`` with ``about_tcp=False``)."""
        L = local_frames(self.limb)
        R = L.ring
        tcp = L.origin(self.limb.n + 2)
        cols = []
        for col in self.twist_columns(params):
            v, w = col[:3], col[3:]
            if about_tcp:  # Twist.about(tcp) (symcal.model.screws) in the ring's normal forms
                v = [R.reduce(a + b) for a, b in zip(v, R.cross(w, tcp))]
            cols.append([R.to_expr(e) for e in v + w])
        return sp.Matrix(cols).T if cols else sp.zeros(6, 0)

    @property
    def reference_frame(self) -> str:
        return f"K{local_frames(self.limb).m}"


def _runs(limb: Limb) -> list[tuple[int, int]]:
    """Maximal runs ``(i, j)``, ``j > i``, of consecutive parallel axes among ``z_0..z_{n+1}``."""
    runs, start = [], None
    for k in range(limb.n + 1):
        if limb.parallel(k):
            start = k if start is None else start
        elif start is not None:
            runs.append((start, k))
            start = None
    if start is not None:
        runs.append((start, limb.n + 1))
    return runs


@lru_cache(maxsize=256)
def minimal_model(limb: Limb, algorithm: str = "forward") -> MinimalModel:
    """Remove the redundant parameters of §2.2 from the ``5n + 7`` of Eq. (1).

    Parameters
    ----------
    limb : Limb
    algorithm : {"forward", "backward"}
        Direction of the pass (Fig. 3); they differ only in which ``d`` of a run
        of parallel revolute axes is kept.

    Raises
    ------
    GeometryError
        If two prismatic joints are parallel (their encoder offsets are the same
        translation and cannot both be kept).
    """
    if algorithm not in ALGORITHMS:
        raise SpecError(f"unknown algorithm {algorithm!r}; use 'forward' or 'backward'")
    n = limb.n
    dropped: dict[Parameter, str] = {}

    def drop(p: Parameter, why: str):
        dropped.setdefault(p, why)

    for k in range(n + 1):
        if not limb.parallel(k):
            drop(Parameter("beta", k), f"z{k} not parallel to z{k + 1} (basic D-H)")
    for i, j in _runs(limb):
        prismatic = [k for k in range(i, j + 1) if 1 <= k <= n and limb.kinds[k - 1] == "P"]
        if len(prismatic) > 1:
            raise GeometryError(
                f"{limb.name}: prismatic joints {' and '.join(map(str, prismatic))} are parallel; "
                f"their encoder offsets are the same translation"
            )
        keep = prismatic[0] if prismatic else (j if algorithm == "forward" else i)
        for k in range(i, j + 1):
            if k != keep:
                rule = "Case 2 step 1" if prismatic else "Case 1"
                drop(Parameter("d", k), f"z{i}..z{j} parallel: merged into d{keep} ({rule})")
    for j in range(1, n + 1):
        if limb.kinds[j - 1] == "P":
            for k in (j - 1, j):
                drop(Parameter("a", k), f"P joint {j}: constant unit twists (Case 2 step 2)")

    offsets = tuple(limb.joint_variable(j) for j in range(1, n + 1))
    structural = tuple(p for p in all_parameters(n) if p not in dropped and p not in offsets)
    redundant = tuple(sorted(dropped.items(), key=lambda kv: kv[0].sort_key))
    # Adjacent prismatic joints share an `a` in step 2, so §2.2 can leave more than
    # N = 4n_r + 2n_p + 6 - n; serial_check() certifies and repairs such models.
    return MinimalModel(limb, algorithm, offsets, structural, redundant)


# ---------------------------------------------------------------------------------------
# Certification of the serial model, and the repair symcal applies where §2.2 falls short.
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SerialCheck:
    """Exact check of a minimal model's completeness and minimality.

    ``rank`` is the rank of the §2.2 set's columns stacked over configurations at one
    random point of the nominal dimensions on the detected conditions, computed over
    GF(p): a minor nonzero there is not identically zero, so it is a proven *lower*
    bound of the generic rank.  ``full`` is ``4 n_r + 2 n_p + 6``, an upper
    bound for *any* error model of the chain (each revolute joint makes two, each
    prismatic joint four of the ``6(n+1)`` link errors redundant).  Only where the
    lower bound meets the upper bound is the count proven: :attr:`certified_rank`.
    Below it nothing bounds the count from above: MDH+β is not complete at every
    geometry (at coaxial revolute joints it has no error for one of the four
    displacements of the second axis), so the chain may have more (a RRRPRRR chain
    with coaxial joints 2, 3: 31 columns, the chain's count 32).

    Where the rules of §2.2 leave dependent columns (coaxial P and R axes, or
    parallel axes across a prismatic joint — geometries the paper does not treat),
    ``certified`` is the repaired set: paper columns kept in order while they add
    rank (encoder offsets first), then parameters that §2.2 removed, added back
    while they add rank.  ``dependencies`` lists each removed column's exact
    relation when it is a constant combination verified as an identity.
    """

    model: MinimalModel
    rank: int
    full: int
    certified: tuple
    removed: tuple
    added: tuple
    dependencies: tuple

    @property
    def complete(self) -> bool:
        return self.rank == self.full

    @property
    def certified_rank(self) -> int | None:
        """The proven count ``full`` when the certified set reaches it (a nonzero minor of
        ``full`` columns, and the upper bound), else None: a lower bound only is not a count.

        It is the count of a chain with these joint types at a generic point of the
        detected conditions.  A robot's own numbers are one point of those conditions and
        can only lose rank there (a coincidence the conditions do not express)."""
        return self.full if len(self.certified) == self.full else None

    @property
    def minimal(self) -> bool:
        return self.rank == self.model.serial_count

    @property
    def certified_structural(self) -> tuple:
        offs = set(self.model.encoder_offsets)
        return tuple(p for p in self.certified if p not in offs)


def _stacked_values(limb: Limb, params, rng, configs: int):
    """Columns of ``params`` evaluated over GF(p) and stacked over ``configs``
    configurations that share one random draw of the nominal dimensions.  The
    values come from the link transforms evaluated over GF(p)
    (:func:`~symcal.derive.frames.modular_error_twists`, about ``K_0``): the symbolic frames
    of a generic chain grow exponentially with its length, and a change of reference
    frame multiplies each configuration's six rows by one invertible matrix, which
    changes neither the pivots nor the null space."""
    R = TrigRing(*frame_variables(limb))
    base = modular_point(R, rng)
    dims = {x: (base[2 * i + 1], base[2 * i]) for i, x in enumerate(R.angles) if not x.startswith("q")}
    off = 2 * len(R.angles)
    dims.update({x: base[off + i] for i, x in enumerate(R.lengths) if not x.startswith("q")})
    rows = []
    for _ in range(configs):
        checkpoint()
        vals = modular_error_twists(limb, R, modular_point(R, rng, fixed=dims), params)
        rows += [[vals[c][r] for c in range(len(params))] for r in range(6)]
    return rows


@lru_cache(maxsize=256)
def serial_check(limb: Limb, algorithm: str = "forward", seed: int = 0) -> SerialCheck:
    """Certify (exactly) the minimal model of ``limb`` and repair it if needed.

    Up to two independent draws of the nominal dimensions are tried; each gives a
    certified lower bound of the generic rank, and the larger one is used.
    """
    import numpy as np

    model = minimal_model(limb, algorithm)
    stage(f"limb {limb.name}: serial certification")
    full = 4 * limb.n_r + 2 * limb.n_p + 6
    paper = list(model.encoder_offsets) + list(model.structural)
    step2 = [p for p, why in model.redundant if "step 2" in why]
    ordered = paper + step2 + [p for p, _ in model.redundant if p not in step2]
    rng = np.random.default_rng(seed)
    configs = (len(ordered) + 5) // 6 + 4
    best = None
    for _ in range(2):
        rows = _stacked_values(limb, ordered, rng, configs)
        piv = pivots_mod(rows)
        rank_paper = len(pivots_mod([r[: len(paper)] for r in rows]))
        if best is None or (len(piv), rank_paper) > (len(best[1]), best[2]):
            best = (rows, piv, rank_paper)
        if len(piv) == full and rank_paper == len(paper):
            break
    rows, piv, rank = best
    kept = [ordered[i] for i in piv]
    removed = tuple(p for p in paper if p not in kept)
    added = tuple(p for p in kept if p not in paper)
    col = {p: i for i, p in enumerate(ordered)}
    deps = []
    basis = [q for q in paper if q not in removed]
    for p in removed:
        ns = nullspace_mod([[row[col[q]] for q in basis + [p]] for row in rows])
        v = next((v for v in ns if v[-1] != 0), None)
        if v is None:
            continue
        inv = pow(v[-1], PRIME - 2, PRIME)
        coeffs = {q: rational_reconstruct(-c * inv) for q, c in zip(basis, v[:-1]) if c}
        if any(c is None for c in coeffs.values()):
            deps.append(f"{p.name} depends on the other columns (rank certificate over GF(p))")
            continue
        L = local_frames(limb)  # the exact identity (symbolic frames) only where a column was removed
        R = L.ring
        acc = list(L.error_twist(p))
        for q, c in coeffs.items():
            acc = [a - R.const(c) * b for a, b in zip(acc, L.error_twist(q))]
        if all(R.is_zero(e) for e in acc):
            rhs = " + ".join(q.name if c == 1 else f"{c}*{q.name}" for q, c in coeffs.items())
            same = len(coeffs) == 1 and next(iter(coeffs.values())) == 1
            deps.append(f"{p.name} = {rhs} ({'identical twists' if same else 'constant combination'}, exact identity)")
        else:
            deps.append(f"{p.name} depends on the other columns (rank certificate over GF(p))")
    certified = tuple(sorted(kept, key=lambda p: p.sort_key))
    return SerialCheck(model, rank, full, certified, removed, added, tuple(deps))
