"""OpenCV ``VideoCapture`` camera: UVC webcams (and, for tests and demos, video files).

Frames are grayscale by default: OpenCV's 8-bit BGR image converted with ``COLOR_BGR2GRAY``
and returned as ``uint16`` (rows, cols) holding the 8-bit values unscaled (``extra["bit_depth"]``
is 8), so every camera of the studio yields uint16 counts that the session writer and the
space-time processing take alike. With the setting ``color = true`` frames are RGB
``uint8`` (rows, cols, 3) instead.
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from devices.base import BaseDevice
from devices.cameras.base import (CameraSettings, LoopStream, Roi, crop_to_roi,
                                  positive_exposure)
from devices.errors import DeviceDisconnected, DeviceError, DeviceNotConnected, DeviceProtocolError
from devices.worker import WorkerThread
from devices.protocols import Frame, FrameMetadata
from devices.validation import require_finite

log = logging.getLogger(__name__)

V4L2_EXPOSURE_UNIT_S = 100e-6   # V4L2 exposure_time_absolute counts 100 µs steps
V4L2_MANUAL_EXPOSURE = 1        # V4L2_EXPOSURE_MANUAL


def capture_source(url: str) -> int | str:
    """What to hand ``cv2.VideoCapture``: a device index for ``"0"``, ``"1"``, … (or ``""``),
    otherwise the path or stream URL itself."""
    text = url.strip()
    if text == "":
        return 0
    return int(text) if text.isdigit() else text


class OpenCVCamera(CameraSettings, LoopStream, BaseDevice):
    """Camera read through ``cv2.VideoCapture``.

    Settings: ``width``, ``height`` (capture size to request), ``exposure_s`` (set at connect,
    V4L2 devices only), ``fps`` (cap the streaming rate; default: as fast as the device
    delivers), ``color`` (RGB frames instead of grayscale, default false).
    """

    plugin_name = "opencv-camera"
    kind = "camera"
    known_settings = frozenset({"width", "height", "exposure_s", "fps", "color"})

    def __init__(self, url: str = "0", **settings: Any):
        super().__init__(url, **settings)
        self._requested_size = (settings.get("width"), settings.get("height"))
        self._requested_exposure = settings.get("exposure_s")
        fps = settings.get("fps")
        self._fps = None if fps is None else require_finite("fps", fps)
        if self._fps is not None and self._fps <= 0:
            raise ValueError(f"opencv-camera: fps must be positive, got {fps!r}")
        self._color = bool(settings.get("color", False))
        self._capture: cv2.VideoCapture | None = None
        self._lock = threading.Lock()
        self._frame_index = 0
        self._stream = WorkerThread("opencv-camera-stream")

    # -- connection --------------------------------------------------------------------------
    def _open(self) -> None:
        capture = cv2.VideoCapture(capture_source(self.url))
        if not capture.isOpened():
            capture.release()
            raise DeviceNotConnected(f"opencv-camera: cannot open video source {self.url!r} "
                                     "(no such camera or file, or another program uses it)",
                                     port=self.url)
        width, height = self._requested_size
        if width is not None and height is not None:
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, int(width))
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, int(height))
        rows = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        cols = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        if rows <= 0 or cols <= 0:
            capture.release()
            raise DeviceProtocolError(f"opencv-camera: {self.url!r} reports no frame size",
                                      port=self.url, command="CAP_PROP_FRAME_WIDTH/HEIGHT")
        self._capture, self._shape, self._frame_index = capture, (rows, cols), 0
        self._exposure_s = self._read_exposure_s()
        if self._requested_exposure is not None:
            try:
                self._exposure_s = self._apply_exposure(self._requested_exposure)
            except (DeviceError, ValueError):
                self._release()
                raise
        log.info("opencv-camera %s opened with %s backend, %d×%d", self.url,
                 capture.getBackendName(), cols, rows)

    def _close(self) -> None:
        self.stop_stream()
        self._release()

    def _release(self) -> None:
        with self._lock:
            if self._capture is not None:
                self._capture.release()
                self._capture = None

    def _is_v4l2(self) -> bool:
        return self._capture is not None and self._capture.getBackendName() == "V4L2"

    def _read_exposure_s(self) -> float:
        """The device's exposure (s) where OpenCV reports it in known units, else 0 (unknown)."""
        if not self._is_v4l2():
            return 0.0
        value = self._capture.get(cv2.CAP_PROP_EXPOSURE)
        return value * V4L2_EXPOSURE_UNIT_S if value > 0 else 0.0

    def identify(self) -> str:
        backend = self._capture.getBackendName() if self._capture is not None else "not open"
        rows, cols = self._shape
        return f"OpenCV camera {self.url!r} ({backend}, {cols}×{rows})"

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, "sensor_shape": list(self._shape),
                **self._settings_state(), "frames": self._frame_index,
                "streaming": self.streaming}

    def self_test(self) -> dict[str, Any]:
        frame = self.snap()
        return {"identify": self.identify(), "state": self.state(),
                "frame_shape": list(frame.image.shape)}

    # -- settings ----------------------------------------------------------------------------
    # exposure_s: the exposure last set (s); 0.0 when the device does not report it (auto).
    def _accept_exposure(self, exposure_s: float) -> float:
        """Switch to manual exposure of ``exposure_s`` seconds (V4L2 devices).

        Raises
        ------
        DeviceProtocolError
            When the video source does not accept an exposure (video files, most non-V4L2
            backends).
        """
        self._require_connected("set_exposure")
        return self._apply_exposure(exposure_s)

    def _apply_exposure(self, exposure_s: float) -> float:
        exposure = positive_exposure(self.plugin_name, exposure_s)
        units = exposure / V4L2_EXPOSURE_UNIT_S
        with self._lock:
            backend = self._capture.getBackendName() if self._capture is not None else "closed"
            accepted = (backend == "V4L2"
                        and self._capture.set(cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_MANUAL_EXPOSURE)
                        and self._capture.set(cv2.CAP_PROP_EXPOSURE, units))
        if not accepted:
            raise DeviceProtocolError(
                f"opencv-camera: {self.url!r} does not accept a manual exposure "
                f"({backend} backend)", port=self.url, command=f"CAP_PROP_EXPOSURE={units:g}")
        return exposure

    def _accept_roi(self, roi: Roi | None) -> Roi | None:
        """A crop (x, y, width, height) checked against the capture size (needs the device)."""
        self._require_connected("set_roi")
        return super()._accept_roi(roi)

    # -- acquisition -------------------------------------------------------------------------
    def snap(self, timeout_s: float = 10.0) -> Frame:
        """Read the next frame (OpenCV's read blocks; the driver's own timeout applies)."""
        self._require_connected("snap")
        with self._lock:
            ok, image = self._capture.read() if self._capture is not None else (False, None)
            index = self._frame_index
            self._frame_index += 1 if ok else 0
        if not ok or image is None:
            raise DeviceDisconnected(f"opencv-camera: {self.url!r} delivered no frame "
                                     "(device unplugged, or end of the video)",
                                     port=self.url, command="read")
        roi = self._roi
        image = crop_to_roi(self._convert(image), roi)
        meta = FrameMetadata(frame_index=index, timestamp_s=time.time(),
                             exposure_s=self._exposure_s, roi=roi,
                             extra={"bit_depth": 8, "color": self._color})
        return Frame(image, meta)

    def _convert(self, image: np.ndarray) -> np.ndarray:
        if self._color:
            return cv2.cvtColor(image, cv2.COLOR_BGR2RGB) if image.ndim == 3 else \
                cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        return gray.astype(np.uint16)

    def _stream_loop(self, on_frame: Callable[[Frame], None],
                     on_error: Callable[[DeviceError], None] | None) -> None:
        """Read frames at most at ``fps``; a failed read ends the stream (it is logged and
        passed to ``on_error``)."""
        period = 0.0 if self._fps is None else 1.0 / self._fps
        deadline = time.monotonic()
        while not self._stream.stop_event.is_set():
            try:
                frame = self.snap()
            except DeviceError as exc:
                self._frame_failed(exc, on_error, "stream stopped")
                return
            self._deliver(on_frame, frame)
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                self._stream.stop_event.wait(delay)
            else:
                deadline = time.monotonic()
