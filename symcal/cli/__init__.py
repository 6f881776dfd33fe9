"""The ``symcal`` command line: :mod:`~symcal.cli.parser` builds the options, :mod:`~symcal.cli.app`
dispatches each command to its module (analyze, table, emit, calibrate, simulate, listing) through
one table and owns the exit codes; :mod:`~symcal.cli.common` is what the commands share."""

from symcal.cli.app import main

__all__ = ["main"]
