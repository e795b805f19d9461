"""Numba kernels imported on first use, with a numpy fallback.

Each compiled fast path of the studio (the detector's median, the triangulation, the virtual
rig's sheet map) lives in a module that imports numba; `LazyKernel` imports it once, under a
lock (threads that ask at the same time wait for the first), and answers None — the caller
takes its numpy path — when numba is missing or broken, or when the environment variable
``switch`` is ``numpy``.
"""
from __future__ import annotations

import importlib
import logging
import os
import threading

log = logging.getLogger(__name__)


class LazyKernel:
    """The function ``name`` of module ``module``, imported on the first call."""

    def __init__(self, module: str, name: str, switch: str, what: str):
        self.module, self.name, self.switch, self.what = module, name, switch, what
        self._lock = threading.Lock()
        self._loaded = False
        self._kernel = None
        self.error: str | None = None

    def disabled(self) -> bool:
        """True when ``{switch}=numpy`` asks for the numpy path."""
        return os.environ.get(self.switch, "").strip().lower() == "numpy"

    def __call__(self):
        """The compiled function, or None (disabled, or numba unavailable: said once)."""
        if self.disabled():
            return None
        with self._lock:
            if not self._loaded:
                self._loaded = True
                try:
                    self._kernel = getattr(importlib.import_module(self.module), self.name)
                except ImportError as exc:
                    self.error = f"{type(exc).__name__}: {exc}"
                    log.warning("compiled %s unavailable (%s); using numpy", self.what,
                                self.error)
            return self._kernel

    def fail(self, reason: str) -> None:
        """From now on None: the kernel could not be compiled (``reason``)."""
        with self._lock:
            self._loaded, self._kernel, self.error = True, None, reason


def lazy_kernels(module: str, switch: str, what: str, *names: str) -> tuple[LazyKernel, ...]:
    """One `LazyKernel` per function ``names`` of ``module`` (one switch, one description)."""
    return tuple(LazyKernel(module, name, switch, what) for name in names)
