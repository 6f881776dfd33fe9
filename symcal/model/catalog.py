"""The built-in limbs of the paper and of common machines: ``RPS``, ``UPS``, ``UP``, ``SPR``,
``PRS``, ``PUS``, ``UPR``, ``RUS``, ``UPU`` (:class:`~symcal.model.limbs.Limb` definitions with
their conditions, nominal coincidences and sources).

>>> catalog_limb("RPS").actuated
2
>>> catalog_nominal_by("UP")
{'a2': 'catalog UP coincidence', 'd2': 'catalog UP coincidence'}
"""

from __future__ import annotations

from dataclasses import dataclass

from symcal.errors import SpecError
from symcal.model.limbs import Limb

# ---------------------------------------------------------------------------------------
# Catalog.  Conditions as written in the paper (UPS with its Eq. 24 typo corrected:
# the S's first axis lies along the leg, w3 = w4).  The nominal coincidences are the
# paper's as its twists show them (Eqs. 21, 26, 28): e.g. in RPS the P axis meets the
# R axis (a1 = 0) and is coaxial with the S's first axis through the S centre
# (a2 = 0, d3 = 0).
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CatalogEntry:
    joints: str
    actuated: int | None
    conditions: tuple
    nominal: tuple
    source: str
    notes: str


CATALOG: dict[str, CatalogEntry] = {
    "RPS": CatalogEntry(
        "RPS", 2, ("w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"),
        (("a1", 0), ("a2", 0), ("d3", 0)),
        "Eq. (19), twists Eq. (21), wrenches Eq. (22)",
        "P axis meets the R axis and is coaxial with the S's first axis through the S centre",
    ),
    "UPS": CatalogEntry(
        "UPS", 3, ("w1 perp w2", "w2 perp w3", "w3 = w4", "w4 perp w5", "w5 perp w6"),
        (("a2", 0), ("d2", 0), ("a3", 0), ("d4", 0)),
        "Eq. (24) (typo 'w2 = w3' read as w3 = w4), twists Eq. (26), wrench Eq. (27)",
        "leg passes through the U centre and is coaxial with the S's first axis through the S centre",
    ),
    "UP": CatalogEntry(
        "UP", None, ("w1 perp w2", "w2 perp w3"),
        (("a2", 0), ("d2", 0)),
        "Eq. (25), twists Eq. (28), wrenches Eq. (29)",
        "passive; leg passes through the U centre and is rigid with the platform",
    ),
    "SPR": CatalogEntry(
        "SPR", 4, ("w1 perp w2", "w2 perp w3", "w3 = w4", "w4 perp w5"),
        (("a3", 0), ("d3", 0), ("a4", 0)),
        "Table 1",
        "leg coaxial with the S's last axis through the S centre; the R axis meets the leg",
    ),
    "PRS": CatalogEntry(
        "PRS", 1, ("w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"),
        (("a1", 0), ("d2", 0), ("d3", 0)),
        "one-prismatic-joint limb of 3-PRS machines",
        "actuated slider; R axis normal to it; rod of length a2 normal to the R axis to the S centre",
    ),
    "PUS": CatalogEntry(
        "PUS", 1, ("w1 perp w2", "w2 perp w3", "w3 = w4", "w4 perp w5", "w5 perp w6"),
        (("a1", 0), ("d3", 0), ("d4", 0)),
        "one-prismatic-joint limb of linear-delta / hexaglide machines",
        "actuated slider; U; rod of length a3 normal to the U's second axis to the S centre",
    ),
    "UPR": CatalogEntry(
        "UPR", 3, ("w1 perp w2", "w2 perp w3", "w3 perp w4", "w4 = w2"),
        (("a2", 0), ("d2", 0), ("a3", 0)),
        "Table 1 style limb (3-UPR machines)",
        "leg through the U centre; R axis meets the leg and is parallel to the U's second axis",
    ),
    "RUS": CatalogEntry(
        "RUS", 1, ("w1 = w2", "w2 perp w3", "w3 = w4", "w4 perp w5", "w5 perp w6"),
        (("d2", 0), ("d3", 0), ("d4", 0)),
        "rotary-actuated limb of 6-RUS hexapods",
        "actuated crank (length a1) normal to the motor axis; U first axis parallel to the motor axis at the "
        "crank's end; rod of length a3 normal to the U's second axis to the S centre",
    ),
    "UPU": CatalogEntry(
        "UPU", 3, ("w1 perp w2", "w2 perp w3", "w3 perp w4", "w4 = w2", "w4 perp w5"),
        (("a2", 0), ("d2", 0), ("a3", 0), ("d4", 0)),
        "limb of 3-UPU machines",
        "leg through both U centres; the distal U's first axis parallel to the proximal U's second axis",
    ),
}


def catalog_limb(name: str, actuated: int | None | str = "default") -> Limb:
    """A limb from the built-in catalog (``RPS``, ``UPS``, ``UP``, ``SPR``, ``PRS``,
    ``PUS``, ``RUS``, ``UPR``, ``UPU``), optionally with another actuated joint."""
    key = name.upper()
    if key not in CATALOG:
        raise SpecError(f"unknown limb {name!r}; catalog limbs: {', '.join(CATALOG)}")
    e = CATALOG[key]
    act = e.actuated if actuated == "default" else actuated
    return Limb.define(e.joints, act, e.conditions, dict(e.nominal), name=key, nominal_by=catalog_nominal_by(key))


def catalog_nominal_by(key: str) -> dict:
    """``fixed_by`` of a catalog limb's nominal coincidences: ``{"a1": "catalog RPS coincidence", ...}``."""
    return {k: f"catalog {key} coincidence" for k, _ in CATALOG[key].nominal}
