"""The ``symcal`` command line."""

from symcal.cli.app import main

__all__ = ["main"]
