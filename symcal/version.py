"""The one version constant: what reports, calibration.json and emitted files print as ``symcal_version``."""

from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version

__all__ = ["symcal_version"]

SOURCE_TREE_VERSION = "0.1.0"  # pyproject's version, printed when symcal runs from a source tree


@lru_cache(maxsize=None)
def symcal_version() -> str:
    """The installed symcal version, or :data:`SOURCE_TREE_VERSION` when running from a source tree."""
    try:
        return version("symcal")
    except PackageNotFoundError:
        return SOURCE_TREE_VERSION
