"""Status objects returned by slow device operations (moves, tuning)."""
from __future__ import annotations

import threading
from collections.abc import Callable

from devices.errors import DeviceCancelled, DeviceError, DeviceTimeout


class Status:
    """Completion of a slow operation, finished from any thread.

    ``done`` tells whether it finished (successfully or not); ``wait(timeout)`` blocks until
    then and raises the operation's error; ``cancel()`` asks the device to stop.
    """

    def __init__(self, description: str = "", on_cancel: Callable[[], None] | None = None):
        self.description = description
        self._event = threading.Event()
        self._error: BaseException | None = None
        self._on_cancel = on_cancel
        self._callbacks: list[Callable[[Status], None]] = []
        self._lock = threading.Lock()

    @classmethod
    def finished(cls, description: str = "") -> "Status":
        """A status that is already done (for instantaneous operations)."""
        status = cls(description)
        status.set_finished()
        return status

    @property
    def done(self) -> bool:
        return self._event.is_set()

    @property
    def success(self) -> bool:
        return self._event.is_set() and self._error is None

    @property
    def error(self) -> BaseException | None:
        return self._error

    def set_finished(self) -> None:
        self._complete(None)

    def set_exception(self, error: BaseException) -> None:
        self._complete(error)

    def _complete(self, error: BaseException | None) -> None:
        with self._lock:
            if self._event.is_set():
                return
            self._error = error
            self._event.set()
            callbacks = list(self._callbacks)
        for callback in callbacks:
            callback(self)

    def add_callback(self, callback: Callable[["Status"], None]) -> None:
        """Call ``callback(status)`` when done (at once if already done)."""
        with self._lock:
            if not self._event.is_set():
                self._callbacks.append(callback)
                return
        callback(self)

    def wait(self, timeout: float | None = None) -> None:
        """Block until done; raise the operation's error, or `DeviceTimeout` after ``timeout`` s."""
        if not self._event.wait(timeout):
            raise DeviceTimeout(f"{self.description or 'operation'} did not finish within {timeout} s")
        if self._error is not None:
            raise self._error

    def cancel(self) -> None:
        """Ask the device to stop; the status then finishes with `DeviceCancelled`."""
        if self._event.is_set():
            return
        if self._on_cancel is not None:
            try:
                self._on_cancel()
            except DeviceError as exc:
                self.set_exception(exc)
                return
        self.set_exception(DeviceCancelled(f"{self.description or 'operation'} cancelled"))
