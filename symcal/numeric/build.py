"""Building the numeric instance of a mechanism: its given geometry, or a random draw
from a seed (:func:`build_instance`).

The draw is reproducible: every free nominal dimension, the home joint values and
the platform frame come from ``np.random.default_rng(seed)``, and a draw whose home
is badly conditioned (:data:`HOME_COND_MAX`) is redrawn from the same generator.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from symcal.errors import SingularError, SpecError
from symcal.model.limbs import Limb
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter
from symcal.derive.variety import limb_variety
from symcal.numeric.instance import FLOAT, Instance, LimbInstance, check_seed, inverse_transform, limb_frames
from symcal.numeric.kinematics import closure_condition
from symcal.numeric.given import instance_from_geometry
from symcal.numeric.motion import check_home_on_variety
from symcal.runtime.so3 import rotation_from_vector


#: Free lengths (a_j, d_j) are drawn with magnitude uniform in this range and a random sign.
LENGTH_RANGE = (0.2, 0.8)
#: Free constant angles (α_j, θ_j) and revolute home values: magnitude uniform in one of
#: these bands (degrees), random sign — away from 0°, ±90° and 180°.
ANGLE_BANDS_DEG = ((15.0, 75.0), (105.0, 165.0))
#: Prismatic home values are uniform in this range.
PRISMATIC_HOME = (0.5, 1.0)
#: A drawn home is redrawn by :func:`build_instance` above this condition number, so
#: that home lies well inside the workspace (away from folds of the forward kinematics).
HOME_COND_MAX = 1e2
_HOME_TRIES = 200


def _draw_angle(rng) -> float:
    lo, hi = ANGLE_BANDS_DEG[rng.integers(len(ANGLE_BANDS_DEG))]
    return float(np.deg2rad(rng.uniform(lo, hi)) * rng.choice((-1.0, 1.0)))


def _draw_length(rng) -> float:
    return float(rng.uniform(*LENGTH_RANGE) * rng.choice((-1.0, 1.0)))


def _draw_limb(limb: Limb, rng):
    nominal, exact = {}, {}
    for name in limb.free_nominal:
        kind = Parameter.parse_nominal(name).kind
        nominal[name] = _draw_angle(rng) if kind in ("theta", "alpha") else _draw_length(rng)
    for j in range(limb.n + 2):
        for kind in ("theta", "d", "a", "alpha", "beta") if j <= limb.n else ("theta", "d"):
            p = Parameter(kind, j)
            v = limb.nominal_value(p)
            if v == "joint" or v is None:
                continue
            exact[p.nominal_name] = v
            nominal[p.nominal_name] = float(v)
    home = np.array(
        [_draw_angle(rng) if k == "R" else float(rng.uniform(*PRISMATIC_HOME)) for k in limb.kinds], dtype=float
    )
    if limb.has_variety:  # conditions held by the closure: put home on the limb's variety
        home = limb_variety(limb).home(home)
    return nominal, exact, home


def _parse_home(home, limbs) -> list:
    if len(home) != len(limbs):
        raise SpecError(f"home: expected {len(limbs)} joint arrays (one per limb), got {len(home)}")
    out = []
    for limb, h in zip(limbs, home):
        a = np.asarray(h, dtype=float).reshape(-1)
        if a.shape != (limb.n,) or not np.all(np.isfinite(a)):
            raise SpecError(f"home of limb {limb.name}: expected {limb.n} finite joint values, got {h!r}")
        out.append(a)
    return out


def _draw_instance(name: str, limbs: tuple, mech, seed: int, given, rng) -> Instance:
    """One draw of :func:`build_instance`: every limb's values and home (or the ``given``
    homes), a platform frame, and each limb mounted so that it meets the platform at home."""
    drawn = [_draw_limb(limb, rng) for limb in limbs]
    axis = rng.normal(size=3)
    R = rotation_from_vector(axis / np.linalg.norm(axis) * rng.uniform(0.3, 1.2))
    P = np.eye(4)
    P[:3, :3] = R
    P[:3, 3] = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.6, 1.0)]
    lis = []
    for k, (limb, (nominal, exact, h)) in enumerate(zip(limbs, drawn)):
        if given is not None:
            h = given[k]
        measured = tuple(range(1, limb.n + 1)) if mech is None else ((limb.actuated,) if limb.actuated else ())
        li = LimbInstance(limb, nominal, exact, np.eye(4), h, measured)
        T = limb_frames(li, h, {}, FLOAT)[-1]
        lis.append(LimbInstance(limb, nominal, exact, P @ inverse_transform(T), h, measured))
    return Instance(name, tuple(lis), P, seed, mech)


def build_instance(mechanism: Mechanism | Limb, seed: int = 0, home: Sequence | None = None) -> Instance:
    """The numeric instance of a mechanism: its given geometry, or a random draw.

    A mechanism with a given geometry (``mechanism.geometry``, e.g. from a spec's
    ``axes`` or compact form) gets exactly that machine
    (:func:`instance_from_geometry`; ``seed`` is only recorded).  Otherwise:

    Every free nominal dimension (``Limb.free_nominal``) of every limb is drawn
    with ``np.random.default_rng(seed)``: lengths with magnitude uniform in
    :data:`LENGTH_RANGE` and a random sign, angles in :data:`ANGLE_BANDS_DEG`
    (away from 0°, ±90°, 180°).  Fixed values (``limb.fixed``, β = 0) are kept
    exactly.  Home joint values: revolute in :data:`ANGLE_BANDS_DEG`, prismatic in
    :data:`PRISMATIC_HOME`.  A random platform frame ``P`` is drawn and limb ``i``
    is mounted at ``K_{0,i} = M_i = P · T_i(q_home)^{-1}`` (``T_i`` the product of
    the Eq. (1) transforms from ``K_0`` to ``K_{n+2}``), so all limbs meet ``P``
    exactly at home.  Draws whose home has a closure condition number above
    :data:`HOME_COND_MAX` are redrawn (same generator, so the result is reproducible).

    Parameters
    ----------
    mechanism : Mechanism or Limb
        A :class:`~symcal.model.mechanisms.Mechanism`; or a single :class:`Limb` for a
        serial instance (every joint measured, no closure).
    seed : int
        Seed of the random generator.
    home : sequence of array_like, optional
        Home joint values per limb, overriding the drawn ones.  They are used
        as given (no conditioning check), e.g. to build a singular home on purpose.

    Returns
    -------
    Instance

    Raises
    ------
    SpecError
        On a bad seed, mechanism or home.
    SingularError
        If no well-conditioned home was found.
    """
    seed = check_seed(seed)
    if isinstance(mechanism, Mechanism) and mechanism.geometry is not None:
        if home is not None:
            raise SpecError(f"{mechanism.name}: the machine's geometry is given (its home too); home cannot be overridden")
        inst = instance_from_geometry(mechanism, mechanism.geometry, seed)
        if any(l.has_variety for l in mechanism.limbs):  # held conditions: home on the analysed variety
            check_home_on_variety(inst, "" if mechanism.origin else mechanism.name)  # a spec: located() names it
        return inst
    if isinstance(mechanism, Limb):
        limbs, mech, name = (mechanism,), None, mechanism.name
    elif isinstance(mechanism, Mechanism):
        limbs, mech, name = tuple(mechanism.limbs), mechanism, mechanism.name
    else:
        raise SpecError(f"build_instance needs a Mechanism or a Limb, got {type(mechanism).__name__}")
    given = _parse_home(home, limbs) if home is not None else None
    rng = np.random.default_rng(seed)
    for _ in range(_HOME_TRIES):
        inst = _draw_instance(name, limbs, mech, seed, given, rng)
        if given is not None:
            return inst
        try:
            c = closure_condition(inst, inst.home)
        except SingularError:
            continue
        if c <= HOME_COND_MAX:
            return inst
    raise SingularError(f"{name}: no well-conditioned home found in {_HOME_TRIES} draws (seed {seed})")


__all__ = ["ANGLE_BANDS_DEG", "HOME_COND_MAX", "LENGTH_RANGE", "PRISMATIC_HOME", "build_instance"]
