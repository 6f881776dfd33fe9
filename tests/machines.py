"""Test instances shared by test_kinematics.py and test_module.py.

:func:`per_copy_instance` makes a machine whose copies of a limb differ: every
free nominal dimension of every copy is moved (lengths by up to ±5 cm, angles by
up to ±6°) and each copy is re-mounted so that all limbs still meet the platform
frame at home; the actuated readings at home are set to arbitrary values (not
the MDH joint values), so the reading convention is exercised.
"""

from __future__ import annotations

import numpy as np

from symcal.numeric.build import build_instance
from symcal.numeric.instance import FLOAT, Instance, LimbInstance, inverse_transform, limb_frames
from symcal.numeric.kinematics import closure_condition
from symcal.model.catalog import catalog_limb
from symcal.model.limbs import Limb
from symcal.model.mechanisms import Mechanism, catalog_mechanism
from symcal.model.parameters import Parameter


def mechanism(name: str) -> Mechanism:
    """A catalog mechanism, ``6-PUS`` (six actuated PUS legs, actuated slider) or
    ``6-RUS`` (six RUS legs, actuated crank, no condition beyond the U and the S)."""
    if name == "6-PUS":
        limb = catalog_limb("PUS")
        return Mechanism.define("6-PUS", [limb.renamed(f"L{k + 1}:PUS") for k in range(6)])
    if name == "6-RUS":
        limb = Limb.define("RUS", actuated=1)
        return Mechanism.define("6-RUS", [limb.renamed(f"L{k + 1}:RUS") for k in range(6)])
    return catalog_mechanism(name)


def per_copy_instance(mech: Mechanism, seed: int = 0) -> Instance:
    base = build_instance(mech, seed=seed)
    rng = np.random.default_rng(1000 + seed)
    for _ in range(50):
        limbs = []
        for li in base.limbs:
            nominal = dict(li.nominal)
            for name in li.limb.free_nominal:
                kind = Parameter.parse_nominal(name).kind
                nominal[name] += rng.uniform(-1.0, 1.0) * (np.deg2rad(6.0) if kind in ("theta", "alpha") else 0.05)
            bare = LimbInstance(li.limb, nominal, li.exact, np.eye(4), li.home, li.measured)
            T = limb_frames(bare, li.home, {}, FLOAT)[-1]
            limbs.append(LimbInstance(li.limb, nominal, li.exact, base.platform @ inverse_transform(T), li.home,
                                      li.measured))
        home_reading = rng.uniform(0.3, 0.8, size=base.n_measured)
        inst = Instance(base.name, tuple(limbs), base.platform, base.seed, base.mechanism, home_reading)
        if closure_condition(inst, inst.home) < 1e2:
            return inst
    raise AssertionError("no well-conditioned per-copy instance")


def all_errors(inst: Instance, scale: float, seed: int) -> list:
    """Deviations of every parameter of Eq. (1) of every limb (uniform in ±scale)."""
    rng = np.random.default_rng(seed)
    out = []
    for li in inst.limbs:
        e = {}
        for j in range(li.n + 2):
            for kind in ("theta", "d", "a", "alpha", "beta") if j <= li.n else ("theta", "d"):
                e[Parameter(kind, j).name] = float(rng.uniform(-scale, scale))
        out.append(e)
    return out
