"""The exact zero-virtual-work test (Eqs. 13–17) and the counts of Eq. 9 and Eq. 18.

A structural error ``η_j`` of limb ``i`` is unidentifiable by Eq. (13) when its
unit twist does no virtual work on every unit wrench of the limb,
``ξ̂_w,k · ξ̂_t,j ≡ 0`` for all ``k``.  symcal decides each product as an identity
in all joint variables and all nominal dimensions with the canonical normal form
of :mod:`symcal.exact.ring`, and records why a product vanishes (Eqs. 15, 17):

* both line vectors — the rotation axis and the force line are coplanar
  (they intersect, or are parallel);
* a free twist and a force — the translation is normal to the force;
* a line twist and a couple — the rotation axis is normal to the couple;
* a free twist and a couple — always zero.

Counts: ``N_i = 4 n_r + 2 n_p + 6 − n_i`` structural errors per limb, Eq. (9)
``f + Σ N_i``, and Eq. (18) ``Σ (4 n_r + 2 n_p + 6 − N_p − N_0)``.

Note: the test is necessary, not sufficient — parameters that pass it can still
be linearly dependent over the mechanism's motion (see :mod:`symcal.rank.true_rank`).

>>> from symcal.model.catalog import catalog_limb
>>> r = analyze_limb(catalog_limb("RPS"))
>>> [p.name for p in r.unidentifiable]
['dtheta2', 'dalpha2', 'dbeta2', 'dalpha3', 'dalpha4']
>>> r.eq18
15
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from symcal.derive.error_model import MinimalModel, SerialCheck, minimal_model, serial_check
from symcal.derive.variety import exact_frames
from symcal.model.limbs import Limb
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter, all_parameters
from symcal.resources import stage
from symcal.derive.wrenches import WrenchSystem, limb_wrenches


def zero_reason(param: Parameter, wrench_type: str, wrench, twist, ring) -> str:
    """Why a reciprocal product vanishes identically (Eqs. 15, 17)."""
    t = param.screw_type
    if wrench_type == "couple":
        return "couple on a translation (always zero)" if t == "free" else "rotation axis normal to the couple"
    if wrench_type == "force":
        if t == "free":
            return "translation normal to the force"
        f = [ring.to_flint(e) for e in wrench[:3]]
        s = [ring.to_flint(e) for e in twist[3:]]
        cross = ring.fcross(f, s)
        if all(e == 0 for e in cross):
            return "rotation axis parallel to the force line (coplanar)"
        return "rotation axis intersects the force line (coplanar)"
    return "twist reciprocal to the wrench"


@dataclass(frozen=True)
class LimbAnalysis:
    """Everything symcal decides exactly about one limb."""

    limb: Limb
    model: MinimalModel
    check: SerialCheck
    wrenches: WrenchSystem
    products: dict  # Parameter -> tuple of bool (non-zero?) per wrench in wrenches.all
    reasons: dict  # Parameter -> tuple of reason strings for the zero products
    offset_visible: bool | None  # W_a · ξ_ta ≠ 0 for the actuated joint

    @property
    def unidentifiable(self) -> tuple:
        """Structural errors of the §2.2 model that pass Eq. (13), base to end."""
        return tuple(p for p in self.model.structural if not any(self.products[p]))

    @property
    def unidentifiable_certified(self) -> tuple:
        """The same test on the certified (repaired) structural set."""
        return tuple(p for p in self.check.certified_structural if not any(self.products[p]))

    @property
    def N(self) -> int:
        return self.model.N

    @property
    def N_p(self) -> int:
        return len(self.limb.passive)

    @property
    def N_0(self) -> int:
        return len(self.unidentifiable)

    @property
    def eq18(self) -> int:
        """This limb's term of Eq. (18): ``4 n_r + 2 n_p + 6 − N_p − N_0``."""
        l = self.limb
        return 4 * l.n_r + 2 * l.n_p + 6 - self.N_p - self.N_0


@lru_cache(maxsize=256)
def analyze_limb(limb: Limb, algorithm: str = "forward") -> LimbAnalysis:
    """Minimal model, wrenches and the exact Eq. (13) test for one limb.

    Every one of the ``5n + 7`` parameters is tested (so repaired models can be
    judged too); cached per limb definition, so identical limbs cost once.

    Each product is first evaluated at a random point of the variety over
    GF(2^61 − 1): a non-zero value proves that it is not an identity (a
    polynomial that vanishes on the whole torus vanishes at every point of the
    variety over the prime field too).  Only the products that vanish there are
    multiplied out, and their normal form decides.  A ``zero`` verdict is
    therefore always an exact identity; the random point only saves work.
    """
    model = minimal_model(limb, algorithm)
    check = serial_check(limb, algorithm)
    ws = limb_wrenches(limb)
    L = exact_frames(limb)
    R = L.ring
    products, reasons = {}, {}
    wvecs = [w.flint_vector() for w in ws.all]
    wvals = [R.values(v) for v in wvecs]
    params = all_parameters(limb.n)
    for i, p in enumerate(params):
        stage(f"limb {limb.name}: Eq. 13 products, parameter {i + 1}/{len(params)}")
        tw = L.ferror_twist(p)
        tv = R.values(tw)
        nz, why = [], []
        for w, wv, wf in zip(ws.all, wvals, wvecs):
            zero = R.fdot_is_zero(wf, tw, (wv, tv))
            nz.append(not zero)
            if zero:
                why.append(zero_reason(p, w.screw_type, wf, tw, R))
        products[p] = tuple(nz)
        reasons[p] = tuple(why)
    offset_visible = None
    if limb.actuated:
        ta = L.ferror_twist(limb.joint_variable(limb.actuated))
        offset_visible = not R.fdot_is_zero(ws.actuation.flint_vector(), ta)
    return LimbAnalysis(limb, model, check, ws, products, reasons, offset_visible)


@dataclass(frozen=True)
class MechanismAnalysis:
    """The paper's analysis of a mechanism: per-limb results and the counts."""

    mechanism: Mechanism
    limbs: tuple  # LimbAnalysis per limb, in mechanism order (copies share objects)

    @property
    def non_redundant(self) -> int:
        """Eq. (9): ``f + Σ N_i``."""
        return self.mechanism.dof + sum(a.N for a in self.limbs)

    @property
    def eq18(self) -> int:
        """Eq. (18): ``Σ (4 n_r + 2 n_p + 6 − N_p − N_0)``."""
        return sum(a.eq18 for a in self.limbs)


def analyze_mechanism(mechanism: Mechanism, algorithm: str = "forward") -> MechanismAnalysis:
    """Run :func:`analyze_limb` once per distinct limb and assemble the counts."""
    cache = {l.key: analyze_limb(l, algorithm) for l in mechanism.distinct_limbs()}
    return MechanismAnalysis(mechanism, tuple(cache[l.key] for l in mechanism.limbs))
