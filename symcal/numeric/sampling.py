"""Configuration sampling over the workspace of a numeric instance.

:func:`sample_configurations` draws measured-joint targets around home and
reaches them by :func:`~symcal.numeric.forward.parallel_fk` (several targets at a time,
by :func:`~symcal.numeric.forward.parallel_fk_many`: the same configurations, bitwise);
ill-conditioned samples are rejected (:data:`COND_MAX`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from symcal.errors import SingularError, SpecError
from symcal.numeric.instance import Instance, check_seed
from symcal.numeric.forward import parallel_fk_many
from symcal.numeric.kinematics import closure_condition

#: A configuration is rejected by :func:`sample_configurations` when the condition
#: number of the linearized closure system (:func:`~symcal.numeric.kinematics.closure_condition`:
#: the closure Jacobian; for a serial instance the limb Jacobian) exceeds this.
COND_MAX = 1e3
#: Ranges of the random actuated targets of :func:`sample_configurations` around home
#: (radians for R, length units for P): mechanism, serial chain.
TARGET_RANGE = {"mechanism": {"R": 0.35, "P": 0.15}, "serial": {"R": 1.0, "P": 0.3}}
#: A machine larger than this (metres, :attr:`~symcal.numeric.instance.Instance.size`) whose sampling fails
#: is told that lengths are metres (a spec written in millimetres is 1000 times too large).
LARGE_SIZE = 10.0

def sample_configurations(instance: Instance, count: int, seed: int = 0, max_tries: int | None = None) -> list:
    """Well-conditioned configurations over the workspace.

    Each sample draws measured joint targets uniformly in ``home ± range``
    (:data:`TARGET_RANGE`: mechanism R ±0.35 rad, P ±0.15; serial R ±1.0 rad, P
    ±0.3) and, for a mechanism, reaches them by :func:`~symcal.numeric.forward.parallel_fk` continuation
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
    return ConfigurationSampler(instance, seed, max_tries).take(int(count))


class ConfigurationSampler:
    """The configurations of :func:`sample_configurations`, drawn on demand.

    ``take(k)`` returns the first ``k`` configurations of the seeded sequence;
    asking for more continues the same sequence, so ``take(k)`` is always a
    prefix of ``take(k')`` for ``k < k'`` and equals
    ``sample_configurations(instance, k, seed)``.

    Parameters
    ----------
    instance : Instance
    seed : int
    max_tries : int, optional
        Give up after this many draws in total (default ``20 * count + 20`` for
        the largest ``count`` asked).
    """

    def __init__(self, instance: Instance, seed: int = 0, max_tries: int | None = None):
        self.instance = instance
        self.seed = check_seed(seed)
        self.max_tries = max_tries
        self._rng = np.random.default_rng(self.seed)
        mode = "serial" if instance.serial else "mechanism"
        self._ranges = np.array(
            [TARGET_RANGE[mode][li.limb.kinds[j - 1]] for li in instance.limbs for j in li.measured], dtype=float
        )
        self._a_home = instance.measured_values(instance.home)
        self._out: list[list] = [[] for _ in instance.limbs]
        self._tries = 0
        self._ahead: list = []  # drawn targets not yet consumed, with their closures (None: failed)

    def _draw(self, k: int) -> None:
        """Draw the next ``k`` targets of the sequence and close them from home together
        (:func:`~symcal.numeric.forward.parallel_fk_many`: bitwise one
        :func:`~symcal.numeric.forward.parallel_fk` each); they are consumed in order."""
        targets = [self._a_home + self._rng.uniform(-1.0, 1.0, size=self._a_home.shape) * self._ranges
                   for _ in range(k)]
        cfgs = [None] * k if self.instance.serial else parallel_fk_many(self.instance, np.array(targets))
        self._ahead.extend(zip(targets, cfgs))

    def prepare(self, count: int) -> None:
        """Draw (and close together) the targets that the first ``count`` configurations
        will probably need, when none is drawn ahead yet: a later ``take(k)``, ``k <= count``,
        in steps (e.g. between progress messages) then closes them in one batch.  The
        sequence is unchanged."""
        tries = self.max_tries if self.max_tries is not None else 20 * count + 20
        if count > self.count and not self._ahead and self._tries < tries:
            self._draw(min(tries - self._tries, _batch(count - self.count)))

    @property
    def count(self) -> int:
        """Configurations drawn so far."""
        return len(self._out[0]) if self._out else 0

    def take(self, count: int) -> list:
        """The first ``count`` configurations: one array ``(count, n_i)`` per limb.

        Raises
        ------
        SingularError
            If too few acceptable configurations were found.
        """
        instance = self.instance
        tries = self.max_tries if self.max_tries is not None else 20 * count + 20
        while self.count < count and self._tries < tries:
            if not self._ahead:
                self._draw(min(tries - self._tries, _batch(count - self.count)))
            self._tries += 1
            target, cfg = self._ahead.pop(0)
            if instance.serial:
                qs = [target.copy()]
            elif cfg is None:
                continue
            else:
                qs = list(cfg.q)
            try:
                if closure_condition(instance, qs) > COND_MAX:
                    continue
            except SingularError:
                continue
            for k, q in enumerate(qs):
                self._out[k].append(q)
        if self.count < count:
            size = instance.size
            raise SingularError(
                f"{instance.name}: only {self.count} of {count} well-conditioned configurations in {self._tries} draws"
                + (f"; its joints lie up to {size:.4g} m from the base origin: lengths are metres (a geometry "
                   f"in millimetres is 1000 times too large: divide its lengths by 1000)" if size > LARGE_SIZE else "")
            )
        return [np.array(rows[:count]) for rows in self._out]


def _batch(needed: int) -> int:
    """Targets drawn (and closed together) when ``needed`` more configurations are
    wanted: half as many again (a share of draws fails), at least 4."""
    return max(needed + needed // 2, 4)


def configuration(samples: Sequence, k: int) -> list:
    """Configuration ``k`` of :func:`sample_configurations` output: one joint array per limb."""
    return [np.asarray(s[k]) for s in samples]




__all__ = ["COND_MAX", "TARGET_RANGE", "ConfigurationSampler", "configuration", "sample_configurations"]
