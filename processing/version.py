"""The studio's package name and installed version (written into every file it makes)."""
from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

SOFTWARE = "light-transport-studio"


def software_version() -> str:
    """Installed version of the studio (``0+unknown`` in a source tree never installed)."""
    try:
        return version(SOFTWARE)
    except PackageNotFoundError:
        return "0+unknown"
