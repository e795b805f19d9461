"""Simulated audio output: renders blocks at real-time pace into a ring buffer.

Nothing is played; the rendered signal stays available through `SimAudioOut.recent_samples`,
and connecting attaches the output to the virtual ripple tank of its scene
(`devices.sim.ripple_tank`), which is driven by exactly what a sound card would have played.
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from devices.audio.base import AudioOutBase
from devices.protocols import RenderCallback
from devices.worker import WorkerThread
from devices.sim.scene import SceneDevice
from devices.validation import require_finite

log = logging.getLogger(__name__)


class SimAudioOut(AudioOutBase, SceneDevice):
    """Audio output that calls ``render(out)`` once per block, paced by the wall clock.

    Settings: ``samplerate`` (default 48000), ``channels`` (default 2), ``history_s``
    (seconds kept for `recent_samples`, default 2), ``latency_s`` (the output buffer of the
    card it stands in for, default 0.05 s, at least one block), ``actuator`` (the actuator
    profile this output drives, for the Wave-synthesis tab; default: none named).

    Like a sound card's output buffer, the sink renders each block ``latency_s`` before it
    plays: block ``k`` is asked for at ``start + k · blocksize / samplerate`` and must be done
    by ``start + latency_s + k · blocksize / samplerate``; a later block counts as an underflow
    (a card would have played silence) and the sink renders the late blocks at once to catch
    up, so the stream stays on the wall clock: the ripple tank, which sees the last rendered
    samples as the last seconds of drive, never sees an earlier tone in place of the current
    one after the machine stalled (a stall longer than ``history_s`` starts the clock anew).
    Before, playback resumed from the late moment, every stall delayed the stream for good, and
    on a loaded machine the characterisation measured windows of the previous tone. With one block
    of buffering instead, every late wake-up of the sink's own thread — a GIL switch interval
    (5 ms) or a scheduler delay on a busy machine, longer than a 256-frame block at 48 kHz —
    was counted although the render callback kept up.
    """

    plugin_name = "sim-audio"
    known_settings = frozenset({"samplerate", "channels", "history_s", "latency_s",
                                "actuator"})

    def __init__(self, url: str = "sim://ripple-tank", **settings: Any):
        super().__init__(url, **settings)
        history_s = require_finite("history_s", settings.get("history_s", 2.0))
        self._latency_s = require_finite("latency_s", settings.get("latency_s", 0.05))
        if self._latency_s < 0:
            raise ValueError(f"sim-audio: latency_s must be >= 0 s, got {self._latency_s!r}")
        self._history_s = history_s
        self._history = np.zeros((max(int(history_s * self._samplerate), 1), self._channels),
                                 dtype=np.float32)
        self._history_lock = threading.Lock()
        self._written = 0          # frames rendered since start
        self._underflows = 0
        self._error: BaseException | None = None
        self._worker = WorkerThread("sim-audio")
        self._tank = None

    def _open(self) -> None:
        self._attach_scene()
        from devices.sim.ripple_tank import get_tank  # the tank this output drives
        self._tank = get_tank(self.url)
        self._tank.attach(self)

    def _close(self) -> None:
        self.stop()
        if self._tank is not None:
            self._tank.detach(self)
            self._tank = None
        super()._close()

    @property
    def history_frames(self) -> int:
        """How many frames `recent_samples` can return at most."""
        return len(self._history)

    @property
    def running(self) -> bool:
        return self._worker.running

    @property
    def frames_rendered(self) -> int:
        """Sample frames rendered since the last `start`."""
        return self._written

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the last stream, if its render callback raised."""
        return self._error

    def start(self, render: RenderCallback, blocksize: int = 256) -> None:
        """Call ``render(out)`` from an audio thread for every block until `stop`."""
        self._require_connected("start")
        if self.running:
            raise RuntimeError("sim-audio is already running; call stop() first")
        if int(blocksize) < 1:
            raise ValueError(f"blocksize must be a positive number of frames, got {blocksize!r}")
        with self._history_lock:
            self._history.fill(0.0)
            self._written = 0
        self._underflows, self._error = 0, None
        self._worker.start(self._run, render, int(blocksize))

    def stop(self) -> None:
        self._worker.stop()

    def _run(self, render: RenderCallback, blocksize: int) -> None:
        block = np.zeros((blocksize, self._channels), dtype=np.float32)
        period = blocksize / self._samplerate
        ahead = max(self._latency_s, period)     # how long a block waits in the buffer
        deadline = time.monotonic() + ahead      # when the card starts playing this block
        while not self._worker.stop_event.is_set():
            block.fill(0.0)
            try:
                render(block)
            except Exception as exc:  # like a sound card callback error: the stream ends
                log.exception("sim-audio: render callback failed; stream stopped")
                self._error = exc
                return
            self._store(block)
            now = time.monotonic()
            if now > deadline:
                self._underflows += 1
                if now - deadline > self._history_s:     # hopelessly late: start anew
                    deadline = now
            deadline += period
            if deadline - ahead > now:           # room in the buffer for the next block then
                self._worker.stop_event.wait(deadline - ahead - now)

    def _store(self, block: np.ndarray) -> None:
        size = len(self._history)
        kept = block[-size:]  # of a block longer than the history only its end survives
        with self._history_lock:
            start = (self._written + len(block) - len(kept)) % size
            first = min(len(kept), size - start)
            self._history[start:start + first] = kept[:first]
            self._history[:len(kept) - first] = kept[first:]
            self._written += len(block)

    def recent_samples(self, n: int) -> np.ndarray:
        """The last ``n`` rendered frames (fewer if fewer were rendered), oldest first.

        Returns
        -------
        numpy.ndarray
            float32 array of shape (min(n, available), channels); a copy.
        """
        size = len(self._history)
        if n < 0 or n > size:
            raise ValueError(f"n must be in 0 … {size} (history_s × samplerate), got {n!r}")
        with self._history_lock:
            count = min(n, self._written)
            end = self._written % size
            indices = np.arange(end - count, end) % size
            return self._history[indices].copy()

    def identify(self) -> str:
        return f"Simulated audio out, {self._channels} ch at {self._samplerate} Hz ({self.url})"

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, "running": self.running,
                "underflows": self._underflows, "frames_rendered": self._written,
                "error": None if self._error is None else repr(self._error)}
