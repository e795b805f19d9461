"""Peak detection for laser-stripe scanners: the time of peak intensity per pixel, sub-frame.

A conventional turntable line scanner projects a thin stripe that the surface *reflects*: a
pixel lights up briefly when the stripe crosses the point it sees, so the surface is where the
intensity peaks along t (Curless & Levoy 1995, "Better optical triangulation through
spacetime analysis"), not where it drops as in the FIRS tank (`processing.spacetime.detection`).

Per pixel, streaming frame by frame (memory: a few (V, U) arrays, whatever the sweep length):

1. optionally the exact 3×3×3 median (the same as the edge detector's);
2. the running maximum over t, its frame (the first one on ties), the values of the frames
   argmax − w … argmax + w around it (w = ``peak_half_width``; the w frames before come from a
   ring buffer, the w after are filled in as they arrive) and the sum of all frames;
3. at the end, the background: the mean of the pixel's frames outside that window;
4. a peak when the maximum exceeds the background by ``peak_contrast`` counts and has a
   neighbour on both sides inside the sweep; refined to a fraction of a frame by a Gaussian:
   a parabola fitted to ln(I − background) over the window, weighted by (I − background)²
   (for w = 1 the exact three-point Gaussian interpolation); where the log fit is impossible
   (fewer than three frames above the background, or no maximum) the three-point parabola of
   the intensities; the vertex offset is clipped to ±1 frame;
5. the depth-map filters of `finish_depth` (monotonic, small segments, edge trim).

`PeakDetector` has the streaming interface of `SurfaceDetector` (``push``, ``push_filtered``,
``finish``, ``finish_raw``, ``frames_done``, ``close``), so the in-memory, chunked, dask and
viewer paths all run it through `processing.spacetime.detection.make_detector`.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from processing.spacetime.detection import (DetectionResult, FrameDetections, check_laser_field,
                                            finish_depth)
from processing.spacetime.median import MedianStream
from processing.spacetime.params import DetectionError, DetectionParams

#: Largest offset (frames) of the refined peak from the frame of the maximum.
MAX_OFFSET = 1.0


def peak_background(window: np.ndarray, total: np.ndarray, frames: int) -> np.ndarray:
    """Per pixel the mean of the frames outside the fit window.

    ``window`` is (2w + 1, N) with NaN for frames outside the sweep, ``total`` (N,) the sum of
    all ``frames`` frames. Where the window covers the whole sweep, the window's minimum.
    """
    inside = np.isfinite(window)
    outside = frames - inside.sum(axis=0)
    rest = total - np.where(inside, window, 0.0).sum(axis=0, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = rest / outside
    lowest = np.nanmin(np.where(inside, window, np.inf), axis=0)
    return np.where(outside > 0, mean, lowest)


def refine_peak(window: np.ndarray, background: np.ndarray,
                contrast: float) -> np.ndarray:
    """Sub-frame offset of each pixel's peak from its maximum's frame (NaN: no peak).

    Parameters
    ----------
    window
        ``(2w + 1, N)`` intensities of frames argmax − w … argmax + w (NaN: outside the sweep).
    background
        ``(N,)`` background level of each pixel.
    contrast
        Minimum of maximum − background for a peak.

    Returns
    -------
    ``(N,)`` float64 offsets within ±`MAX_OFFSET` frames, NaN where there is no peak.
    """
    window = np.asarray(window, np.float64)
    half = (window.shape[0] - 1) // 2
    if window.ndim != 2 or window.shape[0] != 2 * half + 1 or half < 1:
        raise DetectionError(f"peak window must be (2w + 1, N) with w ≥ 1, got {window.shape}")
    y = window - np.asarray(background, np.float64)[None]
    centre, before, after = y[half], y[half - 1], y[half + 1]
    valid = np.isfinite(before) & np.isfinite(after) & (centre > 0) & (centre >= contrast)
    x = np.arange(-half, half + 1, dtype=np.float64)[:, None]
    usable = np.isfinite(y) & (y > 0)
    weight = np.where(usable, y * y, 0.0) / np.maximum(centre * centre, 1e-300)[None]
    logs = np.where(usable, np.log(np.where(usable, y, 1.0)), 0.0)
    s0, s1, s2, s3, s4 = ((weight * x ** k).sum(axis=0) for k in range(5))
    t0, t1, t2 = ((weight * x ** k * logs).sum(axis=0) for k in range(3))
    # Cramer's rule for [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]] (a, b, c) = (t0, t1, t2)
    det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
    det_b = s0 * (t1 * s4 - s3 * t2) - t0 * (s1 * s4 - s3 * s2) + s2 * (s1 * t2 - t1 * s2)
    det_c = s0 * (s2 * t2 - t1 * s3) - s1 * (s1 * t2 - t1 * s2) + t0 * (s1 * s3 - s2 * s2)
    points = usable.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = det_c / det
        gaussian = -(det_b / det) / (2.0 * c)
        curvature = before - 2.0 * centre + after
        parabola = 0.5 * (before - after) / curvature
    log_fit = (points >= 3) & (np.abs(det) > 1e-12) & (c < 0) & np.isfinite(gaussian)
    offset = np.where(log_fit, gaussian, np.where(curvature < 0, parabola, 0.0))
    offset = np.clip(np.nan_to_num(offset, nan=0.0), -MAX_OFFSET, MAX_OFFSET)
    return np.where(valid, offset, np.nan)


class PeakDetector:
    """Streaming peak detection (see the module docstring).

    Parameters
    ----------
    shape
        (V, U) of the frames (V, U ≥ 2).
    dtype
        Integer dtype of the frames.
    params
        Detection parameters (``mode`` "peak"; the peak and filter parameters are used).
    workers
        Threads of the median filter.
    laser_field
        Accepted for the detectors' common interface and checked; a peak needs no laser
        direction.

    Notes
    -----
    `push` returns provisional detections: a pixel's peak once the w frames after its
    current maximum have arrived, against the background seen so far; a later, brighter peak
    replaces it (apply the detections in order). `finish` returns every pixel's final value
    (NaN: no peak) and the filtered `DetectionResult`.
    """

    def __init__(self, shape: tuple[int, int], dtype, params: DetectionParams | None = None,
                 *, workers: int | None = None, laser_field: np.ndarray | None = None):
        shape = tuple(int(s) for s in shape)
        if len(shape) != 2 or min(shape) < 2:
            raise DetectionError(f"frames must be (V, U) with V, U ≥ 2, got shape {shape}")
        self.shape = shape
        self.dtype = np.dtype(dtype)
        if self.dtype.kind not in "ui":
            raise DetectionError(f"frames must be of an integer dtype, got {self.dtype}")
        self.laser_field = check_laser_field(laser_field, shape)
        self.params = params or DetectionParams(mode="peak")
        self.half = self.params.peak_half_width
        self._median = MedianStream(shape, self.dtype, workers=workers) \
            if self.params.median else None
        pixels = shape[0] * shape[1]
        self._best = np.full(pixels, -np.inf, np.float32)
        self._arg = np.full(pixels, -1, np.int64)
        self._window = np.full((2 * self.half + 1, pixels), np.nan, np.float32)
        self._total = np.zeros(pixels, np.float64)
        self._recent: deque[np.ndarray] = deque(maxlen=self.half)
        self._frames = 0          # frames through the peak stage (after the median)
        self.frames_in = 0
        self._finished = False
        self._prefiltered = False

    @property
    def frames_done(self) -> int:
        """Frames whose provisional detections have been reported."""
        lag = self.half + (1 if self._median is not None else 0)
        return self.frames_in if self._finished else max(0, self.frames_in - lag)

    @property
    def depth(self) -> np.ndarray:
        """The raw peak-time map of the frames so far (NaN: no peak yet)."""
        return self._depth_raw().reshape(self.shape).astype(np.float32)

    def _depth_raw(self) -> np.ndarray:
        if self._frames == 0:
            return np.full(self._best.shape, np.nan)
        background = peak_background(self._window, self._total, self._frames)
        offset = refine_peak(self._window, background, self.params.peak_contrast)
        return self._arg + offset

    def _on_frame(self, k: int, frame: np.ndarray) -> list[FrameDetections]:
        values = np.asarray(frame, np.float32).reshape(-1)
        half = self.half
        after = k - self._arg                        # fill the frames after each maximum
        filling = np.flatnonzero((after >= 1) & (after <= half) & (self._arg >= 0))
        self._window[half + after[filling], filling] = values[filling]
        new = np.flatnonzero(values > self._best)
        if len(new):
            self._best[new] = values[new]
            self._arg[new] = k
            self._window[:, new] = np.nan
            self._window[half, new] = values[new]
            for back, previous in enumerate(reversed(self._recent), start=1):
                self._window[half - back, new] = previous[new]
        self._total += values
        self._recent.append(values)
        self._frames = k + 1
        ready = np.flatnonzero(self._arg == k - half)
        if not len(ready):
            return []
        window = self._window[:, ready]
        background = peak_background(window, self._total[ready], self._frames)
        depth = self._arg[ready] + refine_peak(window, background, self.params.peak_contrast)
        v, u = np.divmod(ready, self.shape[1])
        return [FrameDetections(k - half, v, u, depth.astype(np.float32))]

    def _check_frame(self, frame: np.ndarray, what: str) -> np.ndarray:
        if self._finished:
            raise DetectionError("the detector is finished; make a new one for another sweep")
        frame = np.asarray(frame)
        if frame.shape != self.shape:
            raise DetectionError(f"{what} {self.frames_in} has shape {frame.shape}, "
                                 f"expected {self.shape}")
        if frame.dtype != self.dtype:
            raise DetectionError(f"{what} {self.frames_in} has dtype {frame.dtype}, "
                                 f"expected {self.dtype}")
        return frame

    def push(self, frame: np.ndarray) -> list[FrameDetections]:
        """Add the next frame; returns the provisional peaks that became known."""
        frame = self._check_frame(frame, "frame")
        if self._prefiltered:
            raise DetectionError("a detector takes either raw frames (push) or filtered "
                                 "ones (push_filtered), not both")
        k = self.frames_in
        self.frames_in += 1
        if self._median is None:
            return self._on_frame(k, frame)
        median = self._median.push(frame)
        return [] if median is None else self._on_frame(k - 1, median)

    def push_filtered(self, frame: np.ndarray) -> list[FrameDetections]:
        """Add the next frame already 3×3×3-median filtered (params.median on)."""
        frame = self._check_frame(frame, "filtered frame")
        if self._median is None:
            raise DetectionError("push_filtered needs params.median on; use push")
        if self._median.frames_in:
            raise DetectionError("a detector takes either raw frames (push) or filtered "
                                 "ones (push_filtered), not both")
        self._prefiltered = True
        k = self.frames_in
        self.frames_in += 1
        return self._on_frame(k, frame)

    def _flush(self) -> np.ndarray:
        if self._finished:
            raise DetectionError("the detector is already finished")
        if self._median is not None:
            last = None if self._prefiltered else self._median.finish()
            self._median.close()
            if last is not None:
                self._on_frame(self.frames_in - 1, last)
        self._finished = True
        return self._depth_raw().reshape(self.shape).astype(np.float32)

    def finish(self) -> tuple[list[FrameDetections], DetectionResult]:
        """Flush the last frames; every pixel's final peak time and the filtered result."""
        raw = self._flush()
        v, u = np.indices(self.shape).reshape(2, -1)
        final = FrameDetections(max(0, self.frames_in - 1), v, u, raw.reshape(-1))
        return [final], finish_depth(raw, self.params, self.frames_in)

    def finish_raw(self) -> np.ndarray:
        """Flush the last frames; the peak-time map without the depth-map filters."""
        return self._flush()

    def close(self) -> None:
        """Release the median thread pool (finish does it too)."""
        if self._median is not None:
            self._median.close()
