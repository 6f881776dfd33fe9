"""Configuration sampling over the workspace of a numeric instance.

:func:`sample_configurations` draws measured-joint targets around home and
reaches them by :func:`~symcal.kinematics.parallel_fk`; ill-conditioned samples
are rejected (:data:`COND_MAX`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .errors import SingularError, SpecError
from .geometry import Instance, check_seed
from .kinematics import closure_condition, parallel_fk

#: A configuration is rejected by :func:`sample_configurations` when the condition
#: number of the linearized closure system (:func:`~symcal.kinematics.closure_condition`:
#: the closure Jacobian; for a serial instance the limb Jacobian) exceeds this.
COND_MAX = 1e3
#: Ranges of the random actuated targets of :func:`sample_configurations` around home
#: (radians for R, length units for P): mechanism, serial chain.
TARGET_RANGE = {"mechanism": {"R": 0.35, "P": 0.15}, "serial": {"R": 1.0, "P": 0.3}}

def sample_configurations(instance: Instance, count: int, seed: int = 0, max_tries: int | None = None) -> list:
    """Well-conditioned configurations over the workspace.

    Each sample draws measured joint targets uniformly in ``home ± range``
    (:data:`TARGET_RANGE`: mechanism R ±0.35 rad, P ±0.15; serial R ±1.0 rad, P
    ±0.3) and, for a mechanism, reaches them by :func:`parallel_fk` continuation
    from home.  A sample is rejected if the forward kinematics fails or
    :func:`closure_condition` exceeds :data:`COND_MAX` (= 1e3).

    Parameters
    ----------
    instance : Instance
    count : int
        Number of configurations.
    seed : int
        Seed of the target generator.
    max_tries : int, optional
        Give up after this many draws (default ``20 * count + 20``).

    Returns
    -------
    list of ndarray
        One array per limb, shape ``(count, n_i)``: the joint values of every
        sample (row ``k`` of all arrays together is configuration ``k``).

    Raises
    ------
    SpecError
        On a bad count or seed.
    SingularError
        If too few acceptable configurations were found.
    """
    seed = check_seed(seed)
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise SpecError(f"count must be a positive integer, got {count!r}")
    rng = np.random.default_rng(seed)
    mode = "serial" if instance.serial else "mechanism"
    ranges = np.array(
        [TARGET_RANGE[mode][li.limb.kinds[j - 1]] for li in instance.limbs for j in li.measured], dtype=float
    )
    home = instance.home
    a_home = instance.measured_values(home)
    tries = max_tries if max_tries is not None else 20 * count + 20
    out: list[list] = [[] for _ in instance.limbs]
    got = 0
    for _ in range(tries):
        if got == count:
            break
        target = a_home + rng.uniform(-1.0, 1.0, size=a_home.shape) * ranges
        if instance.serial:
            qs = [target.copy()]
        else:
            try:
                qs = list(parallel_fk(instance, target).q)
            except SingularError:
                continue
        try:
            if closure_condition(instance, qs) > COND_MAX:
                continue
        except SingularError:
            continue
        for k, q in enumerate(qs):
            out[k].append(q)
        got += 1
    if got < count:
        raise SingularError(f"{instance.name}: only {got} of {count} well-conditioned configurations in {tries} draws")
    return [np.array(rows) for rows in out]


def configuration(samples: Sequence, k: int) -> list:
    """Configuration ``k`` of :func:`sample_configurations` output: one joint array per limb."""
    return [np.asarray(s[k]) for s in samples]




__all__ = ["COND_MAX", "TARGET_RANGE", "configuration", "sample_configurations"]
