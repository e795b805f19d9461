"""The in-memory space-time stack I_t(v, u) of the viewer, filled frame by frame.

A `SpaceTimeStack` is preallocated for a whole sweep. During a sweep the plan's worker thread
calls `add` for *every* frame (a hook after the session writer, never the display mailbox):
the frame is copied into the stack and pushed into a streaming `SurfaceDetector`, whose
detections (lag `LAG` frames) are collected. The display timer reads `snapshot()` — counts and
copies under a lock — at GUI rate; nothing here knows about Qt.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from processing.spacetime import DetectionError, DetectionParams
from processing.spacetime.detection import (DetectionResult, check_stack, finish_depth,
                                            make_detector)


@dataclass(frozen=True)
class StackSnapshot:
    """What the display needs, copied under the stack's lock."""

    frames: int                 # frames in the stack
    depth: np.ndarray           # (V, U) live first-surface depth map (NaN: none yet)
    points: int                 # finite depth values
    frames_detected: int        # frames whose detections are final
    finished: bool


class SpaceTimeStack:
    """A preallocated (T, V, U) stack plus the live detector that follows it.

    Parameters
    ----------
    capacity
        Frames of the sweep (T).
    shape
        (V, U) of the frames.
    dtype
        Integer dtype of the frames.
    params
        Detection parameters of the live detector (None: no live detection).
    laser_field
        Per-pixel laser directions of the calibration (None: ``params.laser_direction``).
    """

    def __init__(self, capacity: int, shape: tuple[int, int], dtype=np.uint16,
                 params: DetectionParams | None = None, laser_field: np.ndarray | None = None):
        if capacity < 1:
            raise DetectionError(f"capacity must be ≥ 1 frame, got {capacity}")
        self.data = np.zeros((int(capacity), *shape), dtype=np.dtype(dtype))
        self._lock = threading.Lock()
        self._count = 0
        self._detector = (make_detector(shape, dtype, params, workers=1,
                                        laser_field=laser_field)
                          if params is not None else None)
        self._depth = np.full(shape, np.nan, np.float32)
        self._result: DetectionResult | None = None
        self.params = params

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.data.shape[1:])

    @property
    def capacity(self) -> int:
        return self.data.shape[0]

    @property
    def count(self) -> int:
        with self._lock:
            return self._count

    @property
    def result(self) -> DetectionResult | None:
        """The filtered detection result once `finish` ran."""
        return self._result

    def add(self, index: int, image: np.ndarray) -> None:
        """Store frame ``index`` (must be the next one) and push it into the detector."""
        image = np.asarray(image)
        if image.shape != self.shape:
            raise DetectionError(f"frame {index} has shape {image.shape}, the stack holds "
                                 f"{self.shape} frames")
        with self._lock:
            if index != self._count:
                raise DetectionError(f"frame {index} arrived, expected frame {self._count}")
            if index >= self.capacity:
                raise DetectionError(f"frame {index} exceeds the stack's {self.capacity} frames")
            self.data[index] = image
            self._count = index + 1
        if self._detector is not None:
            found = self._detector.push(image.astype(self.data.dtype, copy=False))
            with self._lock:
                for detection in found:
                    self._depth[detection.v, detection.u] = detection.depth

    def finish(self) -> DetectionResult | None:
        """Flush the detector (after the last frame) and apply the depth-map filters."""
        if self._detector is None or self._result is not None:
            return self._result
        with self._lock:
            frames = self._count
        if frames < 3:
            self._detector.close()
            return None
        found, result = self._detector.finish()
        with self._lock:
            for detection in found:
                self._depth[detection.v, detection.u] = detection.depth
            self._result = result
        return result

    def close(self) -> None:
        if self._detector is not None:
            self._detector.close()

    def snapshot(self) -> StackSnapshot:
        with self._lock:
            depth = (self._result.depth if self._result is not None else self._depth).copy()
            detected = (self._detector.frames_done if self._detector is not None else 0)
            return StackSnapshot(self._count, depth, int(np.isfinite(depth).sum()), detected,
                                 self._result is not None)

    def progress(self) -> tuple[int, int]:
        """(frames in the stack, frames whose detections are final), without copying."""
        with self._lock:
            return self._count, (self._detector.frames_done if self._detector is not None else 0)

    def slice_v(self, v: int) -> np.ndarray:
        """S_v(u, t) of the frames so far: (t, u)."""
        with self._lock:
            return self.data[:self._count, int(v), :].copy()

    def slice_u(self, u: int) -> np.ndarray:
        """S_u(v, t) of the frames so far: (t, v)."""
        with self._lock:
            return self.data[:self._count, :, int(u)].copy()

    def frame(self, t: int) -> np.ndarray | None:
        with self._lock:
            if not 0 <= t < self._count:
                return None
            return self.data[int(t)].copy()


def detect_in_stack(stack: np.ndarray, params: DetectionParams, *, check=lambda: None,
                    progress=None, laser_field: np.ndarray | None = None) -> DetectionResult:
    """`detect_surface` on frames already in memory; ``check()`` runs between frames and
    may raise to stop (a task's ``raise_if_cancelled``).

    Raises
    ------
    DetectionError
        Fewer than 3 frames.
    """
    stack = check_stack(stack)
    detector = make_detector(stack.shape[1:], stack.dtype, params, laser_field=laser_field)
    try:
        for t in range(stack.shape[0]):
            check()
            detector.push(stack[t])
            if progress is not None and t % 16 == 0:
                progress(t / stack.shape[0])
        raw = detector.finish_raw()
    finally:
        detector.close()
    return finish_depth(raw, params, stack.shape[0])


def slice_gradients(slice_tu: np.ndarray, *, median: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """g_t and g_u of a space-time slice S_v(u, t) (display: 2D median 3×3, central differences).

    The detector works on the 3×3×3 median of the volume; for the display a slice's 3×3
    median in (t, u) shows the same structures without touching neighbouring scanlines.
    """
    image = np.asarray(slice_tu, np.float32)
    if image.shape[0] < 2 or image.shape[1] < 2:
        zeros = np.zeros_like(image)
        return zeros, zeros
    if median and min(image.shape) >= 3:
        import cv2
        image = cv2.medianBlur(image, 3)
    g_t, g_u = np.gradient(image)
    return g_t, g_u
