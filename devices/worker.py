"""A stoppable device thread: the one shape of every stream and render loop in the device layer."""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class WorkerThread:
    """Runs ``target(*args)`` on a daemon thread until `stop`; the loop polls `stop_event`.

    ``stop()`` may be called from the loop itself (it then does not join itself).
    """

    def __init__(self, name: str):
        self.name = name
        self.stop_event = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, target: Callable[..., Any], *args: Any) -> None:
        if self.running:
            raise RuntimeError(f"{self.name} is already running; stop it first")
        self.stop_event.clear()
        self._thread = threading.Thread(target=target, args=args, name=self.name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        thread = self._thread
        if thread is None:
            return
        self.stop_event.set()
        if thread is not threading.current_thread():
            thread.join()
        self._thread = None
