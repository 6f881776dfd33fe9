"""One exception hierarchy for the whole package.

The CLI maps every :class:`SymcalError` to a one-line message on stderr and exit
code 2; API users catch the specific subclass.
"""

from __future__ import annotations


class SymcalError(Exception):
    """Base class of every error symcal raises on purpose."""


class SpecError(SymcalError, ValueError):
    """A limb or mechanism definition is malformed (syntax, names, types, ranges)."""


class ContradictionError(SpecError):
    """Geometric conditions or nominal values contradict each other."""


class GeometryError(SymcalError):
    """The geometry is degenerate: it cannot be analysed as asked (e.g. two
    parallel prismatic joints, a mechanism that cannot assemble)."""


class SingularError(GeometryError):
    """A limb or mechanism is singular at every configuration, or a numeric
    configuration is singular."""


class BudgetError(SymcalError):
    """A run exceeded its time or memory budget (``symcal.resources.guard``)."""
