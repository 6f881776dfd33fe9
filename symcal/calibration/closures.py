"""Closures of a parallel mechanism under deviations: measured poses, continuation in the size of the
errors from a nominal closure, and the nominal closures of measured joint values.
"""

from __future__ import annotations

import numpy as np

from symcal.calibration.model import _predicted, MachineState
from symcal.errors import SingularError
from symcal.numeric.instance import Instance
from symcal.numeric.forward import parallel_fk, parallel_fk_many
from symcal.numeric.newton import is_overconstrained


def measured_poses(inst: Instance, measured, state: MachineState, starts=None) -> tuple:
    """Poses in the tracker frame of measured joint values (N, f) under ``state``.

    ``starts`` (optional): configurations closed at the same joint values without errors
    (:func:`close_with_errors`).  Returns ``(poses (N, 4, 4) with NaN for failed closures,
    configurations (None if failed))``.
    """
    names = state.names()
    T = np.full((len(measured), 4, 4), np.nan)
    measured = np.asarray(measured, dtype=float).reshape(len(measured), inst.n_measured)
    starts = [None] * len(measured) if starts is None else list(starts)
    if is_overconstrained(inst):
        # the least-squares closure of an errored overconstrained machine can be ill-conditioned
        # near home (e.g. the Exechon example): close nominally, then continue in the errors
        home = [k for k, st in enumerate(starts) if st is None]
        for k, c in zip(home, parallel_fk_many(inst, measured[home])):
            starts[k] = False if c is None else list(c.q)  # False: the nominal closure failed, so does the pose
    cfgs = [None] * len(measured)
    direct = [k for k, st in enumerate(starts) if st is None]  # from home, under the errors
    for k, c in zip(direct, parallel_fk_many(inst, measured[direct], errors=names)):
        cfgs[k] = c
    given = [k for k, st in enumerate(starts) if st is not None and st is not False]
    for k, c in zip(given, close_many_with_errors(inst, measured[given], [starts[k] for k in given], names)):
        cfgs[k] = c
    for k, c in enumerate(cfgs):
        if c is not None:
            T[k] = _predicted(c, state)
    return T, cfgs


def close_with_errors(inst: Instance, actuated, start, errors, max_halvings: int = 4):
    """The closure at ``actuated`` under ``errors`` (by Parameter name), from a configuration
    ``start`` closed at the same actuated values under *no* errors: directly, else by
    continuation in the size of the errors (``t errors``, t from 0 to 1, the step halved on failure).

    Raises
    ------
    SingularError
        If even the smallest step fails.
    """
    try:
        return parallel_fk(inst, actuated, start=start, errors=errors)
    except SingularError:
        pass
    return _continue_in_errors(inst, actuated, start, errors, max_halvings)


def close_many_with_errors(inst: Instance, actuated, starts, errors, max_halvings: int = 4) -> list:
    """:func:`close_with_errors` of many poses (``actuated`` (N, f), one start each), the
    direct closures solved together (:func:`~symcal.numeric.forward.parallel_fk_many`, bitwise
    :func:`~symcal.numeric.forward.parallel_fk`); per pose the configuration, or None where
    :func:`close_with_errors` raises :class:`SingularError`."""
    actuated = np.asarray(actuated, dtype=float).reshape(len(starts), inst.n_measured)
    out = parallel_fk_many(inst, actuated, starts=starts, errors=errors)
    for k, c in enumerate(out):
        if c is None:
            try:
                out[k] = _continue_in_errors(inst, actuated[k], starts[k], errors, max_halvings)
            except SingularError:
                pass
    return out


def _continue_in_errors(inst: Instance, actuated, start, errors, max_halvings: int):
    """:func:`close_with_errors` after its direct closure failed: continuation in the size of the errors."""
    t, h, q = 0.0, 0.25, start
    cfg = None
    while t < 1.0:
        step = min(h, 1.0 - t)
        scaled = [{k: (t + step) * v for k, v in e.items()} for e in errors]
        try:
            cfg = parallel_fk(inst, actuated, start=q, errors=scaled)
        except SingularError:
            h = step / 2
            if h < 0.25 / 2 ** max_halvings:
                # last resort: continue in the actuated values from home, under the full errors
                return parallel_fk(inst, actuated, errors=errors)
            continue
        q, t = list(cfg.q), t + step
    return cfg


def nominal_closures(inst: Instance, measured, errors=None, progress=None) -> list:
    """Closed configurations of measured joint values (N, f), None where the closure fails.

    Every pose continues from home (:func:`~symcal.numeric.forward.parallel_fk`), so that
    all are on the assembly branch of home (continuing from a neighbouring pose can
    switch branches).
    """
    measured = np.asarray(measured, dtype=float).reshape(len(measured), inst.n_measured)
    out = []
    for first in range(0, len(measured), 100):  # solved together, 100 at a time (progress between)
        if progress and first:
            progress(f"  {first} of {len(measured)} poses")
        out.extend(parallel_fk_many(inst, measured[first:first + 100], errors=errors))
    return out


__all__ = ["close_many_with_errors", "close_with_errors", "measured_poses", "nominal_closures"]
