"""Composition root: QApplication, main window, tab registry, command line."""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("light-transport-studio")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.1.0+source"
