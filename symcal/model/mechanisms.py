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

from symcal.errors import SpecError
from symcal.model.catalog import CATALOG, catalog_limb
from symcal.model.limbs import MAX_JOINTS, Limb


@dataclass(frozen=True)
class Mechanism:
    """An immutable parallel mechanism: a name and its limbs in report order.

    ``geometry`` is the numeric nominal geometry of a real machine
    (:class:`symcal.numeric.given.GivenGeometry`, from a spec's ``axes`` or compact
    form), or None.  It is not part of the identity: equality and hashing, and
    so every cached exact analysis, depend only on the name and the limb
    definitions.  :func:`symcal.numeric.build.build_instance` uses it when present.
    ``origin`` names where the definition came from (a spec file) for messages;
    it is not part of equality either.
    """

    name: str
    limbs: tuple
    geometry: object = field(default=None, compare=False, repr=False)
    origin: str = field(default="", compare=False)
    #: Nominal probe/target point in platform coordinates (spec key ``target``), or None.
    target: tuple | None = field(default=None, compare=False)
    #: The claimed platform motion (spec key ``motion``): ``""``, ``"translational"`` or
    #: ``"planar"``; checked on the numeric instance (:func:`symcal.numeric.motion.check_motion`).
    motion: str = ""
    #: Overconstrained (spec key ``overconstrained = true``): the G-K count is below the
    #: DOF; the mobility is checked on the instance by the Dai-Huang-Lipkin count
    #: (:mod:`symcal.rank.overconstrained`).
    overconstrained: bool = False

    @classmethod
    def define(cls, name: str, limbs, *, source: str = "", origin: str = "", motion: str = "",
               overconstrained: bool = False) -> "Mechanism":
        """Build and validate a mechanism from limbs (copies already expanded).

        ``source`` prefixes the messages; ``origin`` is kept on the mechanism.
        ``motion`` (``"translational"`` or ``"planar"``) is imposed on every limb
        (:meth:`Limb.with_motion`); ``overconstrained=True`` accepts a G-K count
        below the DOF (redundant constraints, counted on the instance).

        Raises
        ------
        SpecError
            If the limbs do not make a mechanism of the accepted families.
        """
        where = f"{source}: " if source else ""
        if motion not in ("", "translational", "planar"):
            raise SpecError(f"{where}motion must be 'translational' or 'planar', got {motion!r}")
        if not isinstance(overconstrained, bool):
            raise SpecError(f"{where}overconstrained must be true or false, got {overconstrained!r}")
        limbs = tuple(l.with_motion(motion) if motion and l.motion != motion else l for l in limbs)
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
        if overconstrained:
            if gk >= f:
                raise SpecError(
                    f"{where}overconstrained = true, but the G-K count 6 - sum(6 - n_i) = {gk} is not below the "
                    f"{f} actuated limb(s): no constraint is redundant"
                )
            if any(not l.actuated for l in limbs):
                raise SpecError(f"{where}an overconstrained mechanism with a passive limb is not supported yet")
            return cls(name, limbs, origin=origin, motion=motion, overconstrained=True)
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
        return cls(name, limbs, origin=origin, motion=motion)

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
    if isinstance(parts, dict):  # beyond the paper's family: limbs defined here
        limbs, k = [], 1
        for d in parts["limbs"]:
            base = Limb.define(d["joints"], d["actuated"], d["conditions"], d.get("nominal", {}), name=d["name"],
                               held=d.get("held", ()), nominal_by={kk: "catalog coincidence" for kk in d.get("nominal", {})})
            limbs += _copies(base, d["copies"], k)
            k += d["copies"]
        return Mechanism.define(name, limbs, motion=parts.get("motion", ""),
                                overconstrained=parts.get("overconstrained", False))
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
    # Beyond the paper's family (issue 15): conditions held by the closure, overconstrained.
    # Tsai's translational 3-UPU: the catalog UPU limb plus w1 = w5, held by the closure.
    "3-UPU-T": {
        "motion": "translational",
        "limbs": [dict(joints="UPU", actuated=3, copies=3, name="UPU-T",
                       conditions=CATALOG["UPU"].conditions, nominal=dict(CATALOG["UPU"].nominal),
                       held=("w1 = w5",))],
    },
    # Delta modelled as 3-R-UU: the motor axis parallel to the first U axis, the two
    # U's inner axes parallel (w3 = w4), and the parallelogram's condition w2 = w5 held
    # by the closure (the platform keeps its orientation).
    "DELTA": {
        "motion": "translational",
        "limbs": [dict(joints="RUU", actuated=1, copies=3, name="RUU",
                       conditions=("w1 = w2", "w2 perp w3", "w3 = w4", "w4 perp w5"), held=("w2 = w5",))],
    },
    # Planar 3-RRR in space (overconstrained): all axes and the platform's z axis parallel.
    "3-RRR": {
        "motion": "planar",
        "overconstrained": True,
        "limbs": [dict(joints="RRR", actuated=1, copies=3, name="RRR",
                       conditions=("w1 = w2", "w2 = w3", "w3 = w4"))],
    },
}
ALIASES = {"TRICEPT": "3-UPS&UP", "GOUGH-STEWART": "6-UPS", "HEXAPOD": "6-UPS", "TSAI": "3-UPU-T",
           "3-RUU": "DELTA", "PLANAR-3RRR": "3-RRR"}


def canonical_name(text) -> str | None:
    """The built-in mechanism a name denotes (case-insensitive, aliases mapped:
    ``hexapod`` and ``6-ups`` are ``6-UPS``), or None.

    >>> canonical_name("hexapod"), canonical_name(" 6-ups "), canonical_name("robot.toml")
    ('6-UPS', '6-UPS', None)
    """
    if not isinstance(text, str):
        return None
    key = text.strip().upper()
    key = ALIASES.get(key, key)
    return key if key in MECHANISMS else None


def catalog_names() -> list[str]:
    return list(MECHANISMS) + [a.lower() for a in ALIASES] + list(CATALOG)


def catalog_mechanism(name: str) -> Mechanism:
    """A built-in mechanism: ``3-RPS``, ``3-UPS&UP`` (alias ``tricept``), ``6-UPS``,
    ``3-PRS``, ``3-UPU``; beyond the paper's family ``3-UPU-T`` (Tsai, alias ``tsai``),
    ``DELTA`` (3-R-UU) and ``3-RRR`` (planar, overconstrained)."""
    key = name.upper()
    key = ALIASES.get(key, key)
    if key not in MECHANISMS:
        raise SpecError(f"unknown mechanism {name!r}; built-in: {', '.join(catalog_names())}")
    return _build(key, MECHANISMS[key])
