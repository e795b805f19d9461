"""What the simulated scene cameras share (`SimCamera`, `SimGonioCamera`): seeded frames.

Both render what their scene holds at the moment of exposure, with noise drawn from
``numpy.random.default_rng([seed, frame_seed])``: ``frame_seed`` is the frame index since
``connect`` unless `SeededSceneCamera.set_frame_seed` set it. They stream at ``fps`` and take
exposures in (0, 60] s.
"""
from __future__ import annotations

import threading
from typing import Any

from devices.cameras.base import CameraSettings
from devices.sim.scene import SceneDevice
from devices.validation import require_finite
from devices.worker import PacedSnapStream, WorkerThread


class SeededSceneCamera(CameraSettings, PacedSnapStream, SceneDevice):
    """A simulated camera of a scene whose frames' noise is seeded (module docstring).

    A subclass calls `_configure_frames` in its ``__init__`` and `_restart_frames` when it
    connects, and takes each frame's numbers with `_next_frame`.
    """

    def _configure_frames(self, settings: dict[str, Any], *, fps: float,
                          exposure_s: float) -> None:
        """Read ``seed``, ``fps``, ``exposure_s`` and ``roi`` from ``settings`` (defaults: seed
        0, ``fps``, ``exposure_s``, the whole sensor)."""
        name = self.plugin_name
        self.seed = int(settings.get("seed", 0))
        if self.seed < 0:
            raise ValueError(f"{name}: seed must be non-negative, got {self.seed!r}")
        self.fps = require_finite(f"{name} fps", settings.get("fps", fps))
        if self.fps <= 0:
            raise ValueError(f"{name}: fps must be positive, got {self.fps!r}")
        self._lock = threading.Lock()
        self.set_exposure(settings.get("exposure_s", exposure_s))
        self.set_roi(settings.get("roi"))
        self._frame_index = 0
        self._next_frame_seed = 0
        self._stream = WorkerThread(f"{name}-stream")

    # -- settings ----------------------------------------------------------------------------
    def _accept_exposure(self, exposure_s: float) -> float:
        exposure = require_finite("exposure_s", exposure_s)
        if not 0.0 < exposure <= 60.0:
            raise ValueError(f"exposure_s must be in (0, 60] s, got {exposure_s!r}")
        return exposure

    def set_frame_seed(self, frame_seed: int) -> None:
        """Seed the noise of the next frame with ``frame_seed`` (the following get +1, +2, …)."""
        if int(frame_seed) < 0:
            raise ValueError(f"frame_seed must be non-negative, got {frame_seed!r}")
        with self._lock:
            self._next_frame_seed = int(frame_seed)

    # -- frames ------------------------------------------------------------------------------
    def _restart_frames(self) -> None:
        """Number the frames from 0 again (on connect); call with ``_lock`` held."""
        self._frame_index = 0
        self._next_frame_seed = 0

    def _next_frame(self) -> tuple[int, int, float, Any]:
        """The next frame's index, noise seed, exposure and ROI (counting it taken)."""
        with self._lock:
            index, frame_seed = self._frame_index, self._next_frame_seed
            self._frame_index += 1
            self._next_frame_seed += 1
            return index, frame_seed, self._exposure_s, self._roi

    # -- connection --------------------------------------------------------------------------
    def _close(self) -> None:
        self.stop_stream()
        super()._close()

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, **self._settings_state(),
                "frames": self._frame_index, "streaming": self.streaming}

    def self_test(self) -> dict[str, Any]:
        frame = self.snap()
        return {"identify": self.identify(), "state": self.state(),
                "frame_shape": list(frame.image.shape), "frame_mean": float(frame.image.mean())}
