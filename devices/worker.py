"""A stoppable device thread: the one shape of every stream and render loop in the device layer."""
from __future__ import annotations

import logging
import threading
import time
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


def stream_snaps(stop_event: threading.Event, snap: Callable[[], Any],
                 on_frame: Callable[[Any], None], fps: float, name: str) -> None:
    """Call ``on_frame(snap())`` at ``fps`` until ``stop_event`` (a simulated camera's stream loop).

    A failing consumer is logged, never kills the loop; a loop that falls behind carries on at
    the rate without a burst of catch-up frames.
    """
    log = logging.getLogger(__name__)
    period = 1.0 / fps
    deadline = time.monotonic()
    while not stop_event.is_set():
        try:
            on_frame(snap())
        except Exception:  # noqa: BLE001 - the camera thread must survive its consumer
            log.exception("%s: frame callback failed", name)
        deadline += period
        delay = deadline - time.monotonic()
        if delay > 0:
            stop_event.wait(delay)
        else:
            deadline = time.monotonic()


class PacedSnapStream:
    """Mixin for simulated cameras: ``start_stream`` calls ``on_frame(snap())`` at ``fps``.

    The class provides ``snap()``, ``fps``, ``plugin_name``, ``_require_connected`` and a
    ``WorkerThread`` in ``self._stream``.
    """

    @property
    def streaming(self) -> bool:
        return self._stream.running

    def start_stream(self, on_frame: Callable[[Any], None]) -> None:
        """Call ``on_frame`` from a camera thread at ``fps`` frames per second."""
        self._require_connected("start_stream")
        if self.streaming:
            raise RuntimeError(f"{self.plugin_name} is already streaming; "
                               "call stop_stream() first")
        self._stream.start(stream_snaps, self._stream.stop_event, self.snap, on_frame,
                           self.fps, self.plugin_name)

    def stop_stream(self) -> None:
        self._stream.stop()
