"""Mechanisms: limbs sharing one platform, and the built-in catalog.

Three families are accepted (paper §3.1 plus the Gough–Stewart case):

1. ``f`` constrained active limbs (``n_i < 6``);
2. ``f`` unconstrained active limbs (``n_i = 6``) plus one constrained passive limb;
3. six unconstrained active limbs (6-UPS).

The degree of freedom follows the G–K criterion ``f = 6 − Σ (6 − n_i)`` and must
equal the number of actuated limbs.

>>> m = catalog_mechanism("3-UPS&UP")
>>> m.dof, [l.name for l in m.limbs]
(3, ['L1:UPS', 'L2:UPS', 'L3:UPS', 'L4:UP'])
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import SpecError
from .limbs import CATALOG, MAX_JOINTS, Limb, catalog_limb


@dataclass(frozen=True)
class Mechanism:
    """An immutable parallel mechanism: a name and its limbs in report order.

    ``geometry`` is the numeric nominal geometry of a real machine
    (:class:`symcal.geometry.GivenGeometry`, from a spec's ``axes`` or compact
    form), or None.  It is not part of the identity: equality and hashing, and
    so every cached exact analysis, depend only on the name and the limb
    definitions.  :func:`symcal.geometry.build_instance` uses it when present.
    ``origin`` names where the definition came from (a spec file) for messages;
    it is not part of equality either.
    """

    name: str
    limbs: tuple
    geometry: object = field(default=None, compare=False, repr=False)
    origin: str = field(default="", compare=False)
    #: Nominal probe/target point in platform coordinates (spec key ``target``), or None.
    target: tuple | None = field(default=None, compare=False)

    @classmethod
    def define(cls, name: str, limbs, *, source: str = "", origin: str = "") -> "Mechanism":
        """Build and validate a mechanism from limbs (copies already expanded).

        ``source`` prefixes the messages; ``origin`` is kept on the mechanism.

        Raises
        ------
        SpecError
            If the limbs do not make a mechanism of the accepted families.
        """
        limbs = tuple(limbs)
        where = f"{source}: " if source else ""
        if not limbs:
            raise SpecError(f"{where}a mechanism needs at least one limb")
        if len(limbs) > 12:
            raise SpecError(f"{where}{len(limbs)} limbs: at most 12 are supported")
        for l in limbs:
            if l.n > MAX_JOINTS:
                raise SpecError(f"{where}limb {l.name} has {l.n} one-DOF joints; a limb of a mechanism has at most {MAX_JOINTS}")
        f = sum(1 for l in limbs if l.actuated)
        constraints = sum(6 - l.n for l in limbs)
        gk = 6 - constraints
        if f == 0:
            raise SpecError(f"{where}no limb is actuated")
        if gk != f:
            raise SpecError(
                f"{where}DOF does not follow: {f} actuated limb(s) but the G-K count 6 - sum(6 - n_i) = {gk} "
                f"(limb joint counts {', '.join(str(l.n) for l in limbs)})"
            )
        passive = [l for l in limbs if not l.actuated]
        for l in passive:
            if l.n >= 6:
                raise SpecError(
                    f"{where}passive limb {l.name} has {l.n} one-DOF joints: a passive limb with 6 joints imposes no "
                    f"constraint wrench on the platform, so it contributes nothing to the motion or the identification "
                    f"(its errors are all invisible); remove it, or give it fewer joints (paper family 2)"
                )
        if len(passive) > 1:
            raise SpecError(f"{where}at most one passive limb is supported (paper family 2), got {len(passive)}")
        if passive and any(l.n < 6 for l in limbs if l.actuated):
            raise SpecError(f"{where}a passive limb goes with unconstrained (6-joint) active limbs only (paper family 2)")
        return cls(name, limbs, origin=origin)

    @property
    def dof(self) -> int:
        """``f``, the number of actuated limbs (= the G–K mobility)."""
        return sum(1 for l in self.limbs if l.actuated)

    def distinct_limbs(self) -> list[Limb]:
        """One representative per distinct limb definition (derive once, reuse)."""
        seen: dict = {}
        for l in self.limbs:
            seen.setdefault(l.key, l)
        return list(seen.values())


def _copies(limb: Limb, count: int, start: int) -> list[Limb]:
    return [limb.renamed(f"L{start + i}:{limb.name}") for i in range(count)]


def _build(name, parts):
    limbs, k = [], 1
    for limb_name, count, actuated in parts:
        base = catalog_limb(limb_name, actuated)
        limbs += _copies(base, count, k)
        k += count
    return Mechanism.define(name, limbs)


MECHANISMS = {
    "3-RPS": (("RPS", 3, "default"),),
    "3-UPS&UP": (("UPS", 3, "default"), ("UP", 1, None)),
    "6-UPS": (("UPS", 6, "default"),),
    "3-PRS": (("PRS", 3, "default"),),
    "3-UPU": (("UPU", 3, "default"),),
}
ALIASES = {"TRICEPT": "3-UPS&UP", "GOUGH-STEWART": "6-UPS", "HEXAPOD": "6-UPS"}


def catalog_names() -> list[str]:
    return list(MECHANISMS) + [a.lower() for a in ALIASES] + list(CATALOG)


def catalog_mechanism(name: str) -> Mechanism:
    """A built-in mechanism: ``3-RPS``, ``3-UPS&UP`` (alias ``tricept``), ``6-UPS``,
    ``3-PRS``, ``3-UPU``."""
    key = name.upper()
    key = ALIASES.get(key, key)
    if key not in MECHANISMS:
        raise SpecError(f"unknown mechanism {name!r}; built-in: {', '.join(catalog_names())}")
    return _build(key, MECHANISMS[key])
