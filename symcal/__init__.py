"""symcal — closed-form geometric error models and exact identifiability for
calibrating parallel manipulators (screw theory, modified D-H + Hayati β).

The pipeline, one module per step::

    limbs / mechanisms / specs  ->  frames (Eq. 1)  ->  error_model (Eq. 2, §2.2, Eq. 5)
    ->  wrenches (Eq. 7)  ->  identifiability (Eqs. 13-18)  ->  rank (true rank)
    ->  emit (LaTeX tables, numeric modules)

>>> import symcal
>>> a = symcal.analyze_mechanism(symcal.catalog_mechanism("3-RPS"))
>>> a.non_redundant, a.eq18
(60, 45)
"""

import gc as _gc

# Importing sympy creates tens of thousands of objects (58,683 tracked after the import)
# and no garbage (gc.collect() then finds none): the cyclic collector is paused while
# symcal's modules are imported and restored as it was.  The command line then freezes
# them (cli.main: gc.freeze), so that no later collection traverses them; for a library
# import the collections they would have cost are only deferred.
_gc_was_enabled = _gc.isenabled()
_gc.disable()
try:
    from symcal.errors import (BudgetError, ContradictionError, GeometryError, NotSupportedError, SingularError, SpecError,
                         SymcalError)
    from symcal.derive.error_model import MinimalModel, minimal_model, serial_check
    from symcal.derive.identifiability import analyze_limb, analyze_mechanism
    from symcal.model.catalog import catalog_limb
    from symcal.model.limbs import Condition, Limb
    from symcal.model.mechanisms import Mechanism, catalog_mechanism
    from symcal.model.parameters import Parameter, all_parameters
    from symcal.model.screws import Twist, Wrench
    from symcal.derive.wrenches import limb_wrenches
finally:
    if _gc_was_enabled:
        _gc.enable()
    del _gc, _gc_was_enabled


def __getattr__(name):
    # symcal.resolve, load_spec and parse_spec are symcal.targets', imported on first use: a spec's machine
    # needs the given-geometry fit and the URDF reader (numpy), which a plain import symcal does not load
    if name in ("resolve", "load_spec", "parse_spec"):
        import symcal.targets

        return getattr(symcal.targets, name)
    raise AttributeError(f"module 'symcal' has no attribute {name!r}")


def true_rank(*args, **kwargs):
    """See :func:`symcal.rank.true_rank.true_rank` (imported lazily: it pulls in numpy work)."""
    from symcal.rank.true_rank import true_rank as _tr

    return _tr(*args, **kwargs)


def build_report(*args, **kwargs):
    """See :func:`symcal.rank.report.build_report`."""
    from symcal.rank.report import build_report as _br

    return _br(*args, **kwargs)


def load_urdf(*args, **kwargs):
    """See :func:`symcal.serial.urdf.load_urdf` (imported lazily: it needs the ``urdf`` extra)."""
    from symcal.serial.urdf import load_urdf as _lu

    return _lu(*args, **kwargs)


def analyze_robot(*args, **kwargs):
    """See :func:`symcal.serial.analysis.analyze_robot`."""
    from symcal.serial.analysis import analyze_robot as _ar

    return _ar(*args, **kwargs)


__all__ = [
    "analyze_robot", "load_urdf",
    "BudgetError", "Condition", "ContradictionError", "GeometryError", "Limb", "Mechanism", "MinimalModel",
    "NotSupportedError", "Parameter",
    "SingularError", "SpecError", "SymcalError", "Twist", "Wrench", "all_parameters", "analyze_limb",
    "analyze_mechanism", "build_report", "catalog_limb", "catalog_mechanism", "limb_wrenches", "load_spec",
    "minimal_model", "parse_spec", "resolve", "serial_check", "true_rank",
]
