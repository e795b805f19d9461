"""A minimal signal for Qt-free models: ``connect`` callbacks, ``emit`` calls them in order.

Models emit on the thread that calls them (in the studio: the GUI thread, since `Jobs` deliver
their callbacks there), so a Qt view may update its widgets directly in a connected callback.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)


class Signal:
    """Callbacks called with the emitted values; a failing callback is logged, not raised."""

    def __init__(self, name: str = "signal"):
        self.name = name
        self._callbacks: list[Callable[..., Any]] = []
        self._lock = threading.Lock()

    def connect(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        with self._lock:
            self._callbacks.append(callback)
        return callback

    def disconnect(self, callback: Callable[..., Any] | None = None) -> None:
        """Remove ``callback`` (every callback when ``None``)."""
        with self._lock:
            if callback is None:
                self._callbacks.clear()
            elif callback in self._callbacks:
                self._callbacks.remove(callback)

    def emit(self, *args: Any) -> None:
        with self._lock:
            callbacks = list(self._callbacks)
        for callback in callbacks:
            try:
                callback(*args)
            except Exception:  # a broken view must not stop the model or the other views
                log.exception("%s: a connected callback failed", self.name)
