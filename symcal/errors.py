"""One exception hierarchy for the whole package.

The CLI maps every :class:`SymcalError` to a one-line message on stderr and exit
code 2; API users catch the specific subclass.
"""

from __future__ import annotations

from contextlib import contextmanager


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


class SampleSizeError(SymcalError):
    """Too few sampled configurations: the sample size, not the mechanism, would
    cap the rank (:func:`symcal.rank.true_rank.true_rank`)."""


def escape_text(text: str) -> str:
    """Make text safe for a one-line message: every non-printable character
    (control characters, line breaks, ...) is written as an escape
    (``\\n``, ``\\t``, ``\\x1b``, ``\\u2028``)."""
    out = []
    for ch in str(text):
        if ch.isprintable():
            out.append(ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        else:
            code = ord(ch)
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
    return "".join(out)


@contextmanager
def located(where: str):
    """Prefix the message of a :class:`SymcalError` raised inside the block with
    ``where`` (e.g. ``"robot.toml: limbs[2]"``), keeping its class.

    >>> try:
    ...     with located("m.toml: limbs[1]"):
    ...         raise GeometryError("L1:P: redundant joints")
    ... except GeometryError as e:
    ...     print(e)
    m.toml: limbs[1]: L1:P: redundant joints
    """
    try:
        yield
    except SymcalError as exc:
        msg = str(exc)
        if not where or msg.startswith(where):
            raise
        try:
            located_exc = type(exc)(f"{where}: {msg}")
        except Exception:  # a subclass with another constructor: keep it as it is
            raise exc from None
        raise located_exc from exc


class DataError(SymcalError, ValueError):
    """Measurement data are malformed or insufficient (a CSV file's row and column
    are named in the message)."""


class BudgetError(SymcalError):
    """A run exceeded its time or memory budget (``symcal.resources.guard``)."""


class NotSupportedError(SymcalError):
    """A request symcal cannot answer yet (e.g. the high-precision rank of an
    overconstrained mechanism); refused rather than answered approximately."""
