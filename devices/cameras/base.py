"""What every camera plugin shares: the sensor size, the exposure and the region of interest.

`CameraSettings` is a mixin for a `BaseDevice` camera (the `Camera` role of
`devices.protocols`). It keeps ``sensor_shape``, ``exposure_s`` / ``set_exposure`` and
``roi`` / ``set_roi`` in one place; a camera states its own rules in two hooks:

- `CameraSettings._accept_exposure` checks a requested exposure (limits differ: the virtual
  rig takes up to 60 s, the ripple-tank camera 1 ms … 1 s, a DSLR none at all) and, for a
  real device, applies it; it returns the exposure to report.
- `CameraSettings._accept_roi` checks a requested ROI against the sensor (by default
  `validation.validate_roi`; a camera that must be connected, or that learns its size from
  the first frame, adds its own condition first).

`crop_to_roi` crops a frame the same way in every camera. `LoopStream` is the streaming of a
camera whose frames come as fast as the device delivers them (the simulated cameras pace
theirs with `devices.worker.PacedSnapStream`).
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from devices.errors import DeviceError
from devices.protocols import Frame
from devices.validation import require_finite, validate_roi

log = logging.getLogger(__name__)

Roi = tuple[int, int, int, int]


def crop_to_roi(image: np.ndarray, roi: Roi | None) -> np.ndarray:
    """``image`` cropped to ``roi`` = (x, y, width, height), contiguous; unchanged for None."""
    if roi is None:
        return image
    x, y, width, height = roi
    return np.ascontiguousarray(image[y:y + height, x:x + width])


def positive_exposure(plugin_name: str, exposure_s: Any) -> float:
    """``exposure_s`` as a float, or `ValueError` naming the plugin unless finite and > 0."""
    value = require_finite("exposure_s", exposure_s)
    if value <= 0:
        raise ValueError(f"{plugin_name}: exposure_s must be positive, got {exposure_s!r}")
    return value


class CameraSettings:
    """Mixin: ``sensor_shape``, ``exposure_s``/``set_exposure``, ``roi``/``set_roi``.

    The camera keeps its sensor size in ``_shape`` (rows, cols), the exposure in
    ``_exposure_s`` (s) and the ROI in ``_roi``; the defaults below hold until it sets them.
    """

    plugin_name: str
    _shape: tuple[int, int] = (0, 0)
    _exposure_s: float = 0.0
    _roi: Roi | None = None

    @property
    def sensor_shape(self) -> tuple[int, int]:
        """(rows, cols) of the full sensor image."""
        return self._shape

    @property
    def exposure_s(self) -> float:
        """The exposure frames are taken with (s); 0.0 where the camera does not know it."""
        return self._exposure_s

    def set_exposure(self, exposure_s: float) -> None:
        """Take the next frames with ``exposure_s`` seconds (the camera's limits apply)."""
        self._exposure_s = self._accept_exposure(exposure_s)

    def _accept_exposure(self, exposure_s: Any) -> float:
        """Check (and on a real device apply) ``exposure_s``; the exposure to report."""
        return positive_exposure(self.plugin_name, exposure_s)

    @property
    def roi(self) -> Roi | None:
        """The crop (x, y, width, height) applied to every frame, or None (the full sensor)."""
        return self._roi

    def set_roi(self, roi: Roi | None) -> None:
        """Crop the next frames to ``roi`` = (x, y, width, height); None: the full sensor."""
        self._roi = self._accept_roi(roi)

    def _accept_roi(self, roi: Any) -> Roi | None:
        """The checked ROI (`validation.validate_roi` against ``sensor_shape``)."""
        return validate_roi(roi, self._shape)

    def _settings_state(self) -> dict[str, Any]:
        """The exposure and ROI as `state()` reports them (JSON-able)."""
        return {"exposure_s": self._exposure_s, "roi": list(self._roi) if self._roi else None}


class LoopStream:
    """Mixin: streaming runs the camera's ``_stream_loop(on_frame, on_error)`` on a thread.

    The camera keeps a `devices.worker.WorkerThread` in ``_stream``; its loop polls
    ``_stream.stop_event`` and says in its docstring what a failed frame does to the stream.
    """

    plugin_name: str

    @property
    def streaming(self) -> bool:
        return self._stream.running

    def start_stream(self, on_frame: Callable[[Frame], None],
                     on_error: Callable[[DeviceError], None] | None = None) -> None:
        """Call ``on_frame`` from a camera thread for every frame until `stop_stream`.

        A frame that fails is logged and passed to ``on_error`` (see the camera's
        ``_stream_loop`` for whether the stream goes on).
        """
        self._require_connected("start_stream")
        if self.streaming:
            raise RuntimeError(f"{self.plugin_name} is already streaming; "
                               "call stop_stream() first")
        self._stream.start(self._stream_loop, on_frame, on_error)

    def stop_stream(self) -> None:
        self._stream.stop()

    def _frame_failed(self, exc: DeviceError, on_error: Callable[[DeviceError], None] | None,
                      outcome: str) -> None:
        """Log a frame the stream could not get (``outcome``: what the stream does now) and
        pass the error to ``on_error``."""
        log.error("%s; %s", exc, outcome)
        if on_error is not None:
            on_error(exc)

    def _deliver(self, on_frame: Callable[[Frame], None], frame: Frame) -> None:
        """``on_frame(frame)``; a failing consumer is logged, never kills the camera thread."""
        try:
            on_frame(frame)
        except Exception:  # noqa: BLE001 - the camera thread must survive its consumer
            log.exception("%s: frame callback failed", self.plugin_name)
