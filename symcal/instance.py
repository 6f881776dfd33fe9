"""Compatibility facade: the numeric side used to live in this one module.

It is now split by concept, and new code should import from there:

* :mod:`symcal.geometry` — :class:`Instance`, :func:`build_instance`, MDH+β frames;
* :mod:`symcal.kinematics` — limb and parallel forward kinematics, closure;
* :mod:`symcal.sampling` — configuration sampling.

Every public name that ``symcal.instance`` exported is still importable from here.
"""

from .geometry import HOME_COND_MAX, Configuration, Instance, LimbInstance, build_instance, mp_instance
from .kinematics import (
    closure_condition,
    closure_jacobian,
    closure_residual,
    limb_fk,
    parallel_fk,
    refine_configuration,
)
from .sampling import COND_MAX, configuration, sample_configurations

__all__ = [
    "Instance",
    "LimbInstance",
    "Configuration",
    "build_instance",
    "limb_fk",
    "parallel_fk",
    "closure_jacobian",
    "closure_condition",
    "closure_residual",
    "sample_configurations",
    "configuration",
    "mp_instance",
    "refine_configuration",
    "COND_MAX",
    "HOME_COND_MAX",
]
