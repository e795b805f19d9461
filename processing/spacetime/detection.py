"""Surface detection by the space-time gradient (seed §3.5.2), streaming and batch.

The sheet sweeps away from the camera (t increases); a pixel is bright while the sheet lights
the liquid in front of the surface and goes dark once the sheet passes behind it, so the
surface is where the intensity *drops* along t:

1. 3×3×3 median of the stack I(t, v, u) (`processing.spacetime.median`), gradients
   (g_t, g_v, g_u) by central differences (one-sided at the borders, as ``numpy.gradient``),
   optionally a Gaussian blur of each gradient image;
2. candidates: local minima of g_t along t below θ_t, at frames 1 … T − 2
   (g_t(t) < g_t(t − 1), g_t(t) ≤ g_t(t + 1)), refined to fractional t by a parabola through
   the three g_t values;
3. a candidate *passes* if g_u ≤ θ_u and the angle between the lines of (g_u, g_v) and of the
   laser direction l⃗ is ≤ θ_α; a candidate is *kept* if it passes or one of its
   8 neighbours in the space-time slice S_v(u, t) (u ± 1, t ± 1) is a passing candidate;
4. per pixel the first kept candidate in t (the first surface along the viewing ray);
5. optionally strictly monotonic scanlines, then removal of segments smaller than n_min.

`SurfaceDetector` does 1–4 on frames pushed one at a time with a lag of `LAG` frames and
bounded memory; `detect_surface` feeds it a whole stack, so streaming and batch results are
identical by construction.
"""
from __future__ import annotations

import math
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from processing.spacetime.median import MedianStream, default_workers
from processing.spacetime.params import DetectionError, DetectionParams
from processing.spacetime.segments import enforce_monotonic, remove_small_segments, trim_edges

#: Frames between pushing frame t and knowing the surface points at frame t − LAG.
LAG = 4


@dataclass(frozen=True)
class FrameDetections:
    """Surface points that became final with frame ``t``: pixels (v, u), fractional depth.

    A depth of NaN withdraws that pixel's earlier point (its pixel lit up again); apply the
    detections in the order they come.
    """

    t: int
    v: np.ndarray
    u: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class DetectionResult:
    """Result of a detection run.

    Attributes
    ----------
    depth
        ``(V, U)`` float32 t(v, u) after the monotonic and segment filters (NaN: none).
    depth_raw
        The first-surface depth map before them.
    frames
        Frames processed.
    """

    depth: np.ndarray
    depth_raw: np.ndarray
    frames: int

    @property
    def coverage(self) -> float:
        """Fraction of pixels with a surface point."""
        return float(np.isfinite(self.depth).mean()) if self.depth.size else 0.0

    @property
    def points(self) -> int:
        return int(np.isfinite(self.depth).sum())


def gradient_at(frame: np.ndarray, v: np.ndarray, u: np.ndarray, axis: int) -> np.ndarray:
    """``numpy.gradient(frame.astype(float32), axis=axis)`` sampled at pixels (v, u)."""
    size = frame.shape[axis]
    index = u if axis == 1 else v
    lo = np.clip(index - 1, 0, size - 1)
    hi = np.clip(index + 1, 0, size - 1)
    if axis == 1:
        a, b = frame[v, hi], frame[v, lo]
    else:
        a, b = frame[hi, u], frame[lo, u]
    difference = np.subtract(a, b, dtype=np.float32)
    interior = (index > 0) & (index < size - 1)
    return np.where(interior, difference * np.float32(0.5), difference)


def blur_gradient(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of one gradient image (borders replicated); ``sigma`` 0: a copy."""
    if sigma <= 0:
        return image.copy()
    size = 2 * int(math.ceil(3 * sigma)) + 1
    return cv2.GaussianBlur(image, (size, size), sigma, borderType=cv2.BORDER_REPLICATE)


def subframe_offset(g_prev: np.ndarray, g_mid: np.ndarray, g_next: np.ndarray) -> np.ndarray:
    """Vertex of the parabola through (−1, g_prev), (0, g_mid), (1, g_next), in [−0.5, 0.5]."""
    g_prev, g_mid, g_next = (np.asarray(g, np.float64) for g in (g_prev, g_mid, g_next))
    curvature = g_prev - 2.0 * g_mid + g_next
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(curvature > 0, 0.5 * (g_prev - g_next) / curvature, 0.0)
    return np.clip(offset, -0.5, 0.5)


def passes_criteria(g_u: np.ndarray, g_v: np.ndarray, params: DetectionParams,
                    laser: np.ndarray | None = None) -> np.ndarray:
    """g_u ≤ θ_u and angle(line of (g_u, g_v), line of l⃗) ≤ θ_α (element-wise).

    ``laser``: per-element unit directions ``(N, 2)`` (the calibration's per-pixel field);
    NaN rows, or None, use ``params.laser_direction``.
    """
    g_u = np.asarray(g_u, np.float64)
    g_v = np.asarray(g_v, np.float64)
    lu, lv = params.laser_unit
    if laser is not None:
        laser = np.asarray(laser, np.float64)
        known = np.isfinite(laser).all(axis=-1)
        lu = np.where(known, laser[..., 0], lu)
        lv = np.where(known, laser[..., 1], lv)
    norm = np.hypot(g_u, g_v)
    along = np.abs(lu * g_u + lv * g_v)
    cos_limit = math.cos(math.radians(params.theta_alpha_deg))
    return (g_u <= params.theta_u) & (norm > 0) & (along >= cos_limit * norm - 1e-12 * norm)


def _dilate_u(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


class SurfaceDetector:
    """Streaming space-time surface detection with a lag of `LAG` frames.

    Parameters
    ----------
    shape
        (V, U) of the frames (V, U ≥ 2).
    dtype
        Integer dtype of the frames.
    params
        Detection parameters.
    workers
        Threads of the median filter (default: the CPUs available).
    laser_field
        ``(V, U, 2)`` unit laser directions in the image per pixel (a calibration's
        ``laser_direction``; NaN where unknown); default: ``params.laser_direction``
        everywhere.

    Notes
    -----
    Memory is bounded: a few frames of intermediate results, whatever the sweep length.
    `push` returns the detections that became final (frame t − LAG), `finish` the rest and
    the `DetectionResult`. With ``params.relit_frames`` a kept point is withdrawn when its
    pixel lights up again later in the sweep (a shadow boundary or caustic seen past the
    object, not an opaque surface); the pixel is then free for later edges, and the
    withdrawal is reported as a detection with depth NaN. Streaming and batch results are
    the same by construction: batch detection is this class fed the whole sweep.
    """

    def __init__(self, shape: tuple[int, int], dtype, params: DetectionParams | None = None,
                 *, workers: int | None = None, laser_field: np.ndarray | None = None):
        shape = tuple(int(s) for s in shape)
        if len(shape) != 2 or min(shape) < 2:
            raise DetectionError(f"frames must be (V, U) with V, U ≥ 2, got shape {shape}")
        self.shape = shape
        self.laser_field = check_laser_field(laser_field, shape)
        self.dtype = np.dtype(dtype)
        if self.dtype.kind not in "ui":
            raise DetectionError(f"frames must be of an integer dtype, got {self.dtype}")
        self.params = params or DetectionParams()
        self._median = MedianStream(shape, self.dtype, workers=workers) \
            if self.params.median else None
        self._med: deque[tuple[int, np.ndarray]] = deque(maxlen=6)      # median frames
        self._gt: deque[tuple[int, np.ndarray]] = deque(maxlen=3)       # g_t images
        self._spatial: deque[tuple[int, tuple]] = deque(maxlen=3)       # dense (g_u, g_v)
        self._cand: deque[tuple] = deque(maxlen=3)     # (t, v, u, offset, passing)
        self._depth = np.full(shape, np.nan, np.float32)
        # relight watch: halfway level between before and after each kept edge (dtype max:
        # none; integer, since a frame value v exceeds a level m exactly when v > floor(m))
        self._never = np.iinfo(self.dtype).max
        self._mid = np.full(shape, self._never, self.dtype)
        self._run = np.zeros(shape, np.uint8)
        self._bright = np.zeros(shape, bool)
        self._revoked: list[tuple[np.ndarray, np.ndarray]] = []
        self.revoked_total = 0
        self.frames_in = 0
        self._finished = False
        self._prefiltered = False
        self._compiled = _compiled_candidates() if self.params.blur_sigma <= 0 else None
        self._scratch = None
        self._relit_buffer = None
        self._threads = default_workers() if workers is None else max(1, int(workers))
        self._pool = ThreadPoolExecutor(self._threads, "detect") \
            if self._compiled is not None and self._threads > 1 and shape[0] >= 64 else None

    # -- properties ------------------------------------------------------------------------
    @property
    def depth(self) -> np.ndarray:
        """A copy of the first-surface depth map so far (NaN: nothing yet)."""
        return self._depth.copy()

    @property
    def frames_done(self) -> int:
        """Frames whose detections are final."""
        return max(0, self.frames_in - LAG) if not self._finished else self.frames_in

    # -- stages ----------------------------------------------------------------------------
    def _on_median(self, k: int, median: np.ndarray) -> list[FrameDetections]:
        self._med.append((k, median))
        if self.params.relit_frames > 0 and k >= 4:
            self._watch_relight(median)
        if self.params.blur_sigma > 0:
            g_v, g_u = np.gradient(median.astype(np.float32))
            sigma = self.params.blur_sigma
            self._spatial.append((k, (blur_gradient(g_u, sigma), blur_gradient(g_v, sigma))))
        if k >= 1:
            f = dict(self._med)
            if self._compiled is not None:
                from processing.spacetime._detection_kernels import time_gradient

                g_t = np.empty(self.shape, np.float32)
                time_gradient(f[k], f[max(k - 2, 0)], k >= 2, g_t)
                return self._on_gt(k - 1, g_t)
            if k - 1 == 0:
                g_t = np.subtract(f[1], f[0], dtype=np.float32)
            else:   # as numpy.gradient: (f[k] − f[k−2]) / 2 in float32
                g_t = np.subtract(f[k], f[k - 2], dtype=np.float32)
                g_t *= np.float32(0.5)
            return self._on_gt(k - 1, g_t)
        return []

    def _watch_relight(self, median: np.ndarray) -> None:
        """Withdraw kept points whose pixel lights up again for ``relit_frames`` frames.

        Every kept edge is at least 4 frames old here (kept at frame j when median frame
        j + 3 arrived), so its own transition is over.
        """
        if self._compiled is not None:
            from processing.spacetime._detection_kernels import watch_relight

            if self._relit_buffer is None:
                self._relit_buffer = np.empty(median.size, np.int64)
            count = watch_relight(median, self._mid, self._run, self.params.relit_frames,
                                  self._never, self._depth, self._relit_buffer)
            if count:
                v, u = np.divmod(self._relit_buffer[:count], self.shape[1])
                self._revoked.append((v, u))
                self.revoked_total += count
            return
        bright = np.greater(median, self._mid, out=self._bright)
        np.add(self._run, 1, out=self._run, where=bright)
        np.multiply(self._run, bright, out=self._run)             # run = (run + 1) · bright
        relit = self._run >= self.params.relit_frames
        if relit.any():
            v, u = np.nonzero(relit)
            self._depth[v, u] = np.nan
            self._mid[v, u] = self._never
            self._run[v, u] = 0
            self._revoked.append((v, u))
            self.revoked_total += len(v)

    def _take_revoked(self) -> tuple[np.ndarray, np.ndarray]:
        if not self._revoked:
            empty = np.zeros(0, np.int64)
            return empty, empty
        v = np.concatenate([r[0] for r in self._revoked]).astype(np.int64)
        u = np.concatenate([r[1] for r in self._revoked]).astype(np.int64)
        self._revoked.clear()
        return v, u

    def _on_gt(self, j: int, g_t: np.ndarray) -> list[FrameDetections]:
        self._gt.append((j, blur_gradient(g_t, self.params.blur_sigma)
                         if self.params.blur_sigma > 0 else g_t))
        i = j - 1
        if i < 1:
            return []
        return self._on_candidates(i, self._candidates(i))

    def _candidates(self, i: int):
        g = dict(self._gt)
        width = self.shape[1]
        if self._compiled is not None:
            return self._candidates_compiled(g[i - 1], g[i], g[i + 1], dict(self._med)[i])
        flat = np.flatnonzero(g[i] < self.params.theta_t)
        g_mid, g_prev, g_next = (g[t].reshape(-1)[flat] for t in (i, i - 1, i + 1))
        local = (g_mid < g_prev) & (g_mid <= g_next)
        flat, g_mid, g_prev, g_next = flat[local], g_mid[local], g_prev[local], g_next[local]
        v, u = np.divmod(flat, width)
        offset = subframe_offset(g_prev, g_mid, g_next)
        if self.params.blur_sigma > 0:
            g_u_img, g_v_img = dict(self._spatial)[i]
            g_u, g_v = g_u_img[v, u], g_v_img[v, u]
        else:
            frame = dict(self._med)[i]
            g_u = gradient_at(frame, v, u, 1)
            g_v = gradient_at(frame, v, u, 0)
        laser = None if self.laser_field is None else self.laser_field[v, u]
        good = passes_criteria(g_u, g_v, self.params, laser)
        passing = np.zeros(self.shape, bool)
        passing[v[good], u[good]] = True
        return v, u, offset, _dilate_u(passing)

    def _candidates_compiled(self, g_prev, g_mid, g_next, frame):
        """`_candidates` in one compiled pass (`_detection_kernels.frame_candidates`)."""
        kernel = self._compiled
        if self._scratch is None:
            size = self.shape[0] * self.shape[1]
            self._scratch = (np.empty(size, np.int64), np.empty(size, np.float64),
                             np.empty(self.shape, bool))
        flat, offset, raw = self._scratch
        passing = np.empty(self.shape, bool)
        field_ = self.laser_field if self.laser_field is not None \
            else np.zeros((1, 1, 2), np.float32)
        lu, lv = self.params.laser_unit
        # theta_t compared in float32, as numpy compares a float32 image with a Python float
        args = (g_prev, g_mid, g_next, frame, np.float32(self.params.theta_t),
                float(self.params.theta_u), math.cos(math.radians(self.params.theta_alpha_deg)),
                float(lu), float(lv), field_, self.laser_field is not None, flat, offset, raw,
                passing)
        height, width = self.shape
        if self._pool is None:
            parts = [(0, height, kernel(*args, 0, height))]
        else:   # row ranges on the pool's threads (the kernel releases the GIL)
            share = -(-height // self._threads)
            ranges = [(r, min(r + share, height)) for r in range(0, height, share)]
            futures = [self._pool.submit(kernel, *args, r0, r1) for r0, r1 in ranges]
            parts = [(r0, r1, future.result()) for (r0, r1), future in zip(ranges, futures)]
        picked = [slice(r0 * width, r0 * width + count) for r0, _, count in parts]
        chosen = np.concatenate([flat[p] for p in picked]) if len(picked) > 1 else flat[picked[0]]
        v, u = np.divmod(chosen, width)
        shifts = np.concatenate([offset[p] for p in picked]) if len(picked) > 1 \
            else offset[picked[0]].copy()
        return v, u, shifts, passing

    def _on_candidates(self, i: int, cand) -> list[FrameDetections]:
        self._cand.append((i, *cand))
        if i - 1 < 1:
            return []
        return [self._keep(i - 1)]

    def _keep(self, i: int) -> FrameDetections:
        entries = {entry[0]: entry[1:] for entry in self._cand}
        v, u, offset, near_here = entries[i]
        t = i
        gone_v, gone_u = self._take_revoked()
        near = near_here[v, u]
        for neighbour in (i - 1, i + 1):
            if neighbour in entries:
                near |= entries[neighbour][3][v, u]
        kept = near & np.isnan(self._depth[v, u])
        v, u = v[kept], u[kept]
        depth = (t + offset[kept]).astype(np.float32)
        self._depth[v, u] = depth
        if self.params.relit_frames > 0 and len(v):
            frames = dict(self._med)
            before = frames[max(i - 2, min(frames))][v, u].astype(np.int64)
            after = frames[min(i + 2, max(frames))][v, u].astype(np.int64)
            self._mid[v, u] = np.where(before > after, (before + after) // 2, self._never)
            self._run[v, u] = 0
        if len(gone_v):     # withdrawn points first (depth NaN), then the new ones
            v = np.concatenate([gone_v, v])
            u = np.concatenate([gone_u, u])
            depth = np.concatenate([np.full(len(gone_v), np.nan, np.float32), depth])
        return FrameDetections(t, v, u, depth)

    # -- public ----------------------------------------------------------------------------
    def push(self, frame: np.ndarray) -> list[FrameDetections]:
        """Add the next frame; returns the surface points that became final."""
        if self._finished:
            raise DetectionError("the detector is finished; make a new one for another sweep")
        frame = np.asarray(frame)
        if frame.shape != self.shape:
            raise DetectionError(f"frame {self.frames_in} has shape {frame.shape}, "
                                 f"expected {self.shape}")
        if frame.dtype != self.dtype:
            raise DetectionError(f"frame {self.frames_in} has dtype {frame.dtype}, "
                                 f"expected {self.dtype}")
        k = self.frames_in
        self.frames_in += 1
        if self._median is None:
            return self._on_median(k, frame)
        median = self._median.push(frame)
        return [] if median is None else self._on_median(k - 1, median)

    def push_filtered(self, frame: np.ndarray) -> list[FrameDetections]:
        """Add the next frame already 3×3×3-median filtered (by the caller, e.g. dask blocks).

        Only for a detector whose parameters ask for the median; frames go through the same
        gradient and candidate stages as `push`, one frame earlier.
        """
        if self._finished:
            raise DetectionError("the detector is finished; make a new one for another sweep")
        if self._median is None:
            raise DetectionError("push_filtered needs params.median on; use push")
        frame = np.asarray(frame)
        if frame.shape != self.shape or frame.dtype != self.dtype:
            raise DetectionError(f"filtered frame {self.frames_in} is {frame.shape} "
                                 f"{frame.dtype}, expected {self.shape} {self.dtype}")
        if self._median.frames_in:
            raise DetectionError("a detector takes either raw frames (push) or filtered "
                                 "ones (push_filtered), not both")
        self._prefiltered = True
        k = self.frames_in
        self.frames_in += 1
        return self._on_median(k, frame)

    def finish(self) -> tuple[list[FrameDetections], DetectionResult]:
        """Flush the last frames and apply the depth-map filters."""
        out = self._flush()
        return out, finish_depth(self._depth, self.params, self.frames_in)

    def finish_raw(self) -> np.ndarray:
        """Flush the last frames; the first-surface depth map without the filters."""
        self._flush()
        return self._depth.copy()

    def _flush(self) -> list[FrameDetections]:
        if self._finished:
            raise DetectionError("the detector is already finished")
        out: list[FrameDetections] = []
        total = self.frames_in
        if self._median is not None:
            last = None if self._prefiltered else self._median.finish()
            self._median.close()
            if last is not None:
                out += self._on_median(total - 1, last)
        if total >= 2:
            f = dict(self._med)
            out += self._on_gt(total - 1, np.subtract(f[total - 1], f[total - 2],
                                                      dtype=np.float32))
            if total >= 3:   # frame T − 1 has no candidates: close frame T − 2
                empty = np.zeros(0, np.int64)
                self._cand.append((total - 1, empty, empty, np.zeros(0),
                                   np.zeros(self.shape, bool)))
                if total - 2 >= 1:
                    out.append(self._keep(total - 2))
        self._finished = True
        self.close()
        self._med.clear()
        self._gt.clear()
        self._spatial.clear()
        self._cand.clear()
        return out

    def close(self) -> None:
        """Release the thread pools of the median and the candidates (finish does it too)."""
        if self._median is not None:
            self._median.close()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _compiled_candidates():
    """The compiled candidate kernel when the compiled median is in use (numba installed,
    ``LTSTUDIO_MEDIAN`` not "numpy"), else None: the numpy stages."""
    from processing.spacetime import median_jit

    if median_jit.kernel() is None:
        return None
    try:
        from processing.spacetime._detection_kernels import frame_candidates
    except ImportError:   # pragma: no cover - numba imports but the module does not
        return None
    return frame_candidates


def finish_depth(depth_raw: np.ndarray, params: DetectionParams, frames: int) -> DetectionResult:
    """Apply the monotonic option and the segment filter to a first-surface depth map."""
    depth = depth_raw.astype(np.float32, copy=True)
    if params.monotonic:
        # An edge with g_u < 0 along l⃗ means t_s decreases along l⃗: traverse against it.
        depth = enforce_monotonic(depth, direction=-1.0 if params.laser_unit[0] >= 0 else 1.0)
    depth = remove_small_segments(depth, params.n_min, mode=params.segment_mode,
                                  max_jump=params.max_jump)
    depth = trim_edges(depth, params.edge_trim, max_jump=params.max_jump).astype(np.float32)
    return DetectionResult(depth=depth, depth_raw=depth_raw.astype(np.float32, copy=True),
                           frames=frames)


def make_detector(shape: tuple[int, int], dtype, params: DetectionParams | None = None, *,
                  workers: int | None = None, laser_field: np.ndarray | None = None):
    """The streaming detector of ``params.mode``: `SurfaceDetector` ("edge") or
    `processing.spacetime.peak.PeakDetector` ("peak"), with the same interface."""
    params = params or DetectionParams()
    if params.mode == "peak":
        from processing.spacetime.peak import PeakDetector

        return PeakDetector(shape, dtype, params, workers=workers, laser_field=laser_field)
    return SurfaceDetector(shape, dtype, params, workers=workers, laser_field=laser_field)


def check_laser_field(field_: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """Validate a per-pixel laser direction field ``(V, U, 2)`` for frames of ``shape``."""
    if field_ is None:
        return None
    field_ = np.asarray(field_, np.float32)
    if field_.shape != (*shape, 2):
        raise DetectionError(f"the laser direction field is {field_.shape[:2]} px, the frames "
                             f"are {tuple(shape)} px (a calibration of another resolution?)")
    return field_


def check_stack(stack: np.ndarray) -> np.ndarray:
    """Validate a space-time stack ``(t, v, u)`` of integer frames."""
    stack = np.asarray(stack) if not hasattr(stack, "shape") else stack
    if len(stack.shape) != 3:
        raise DetectionError(f"stack must be a (t, v, u) array, got shape {tuple(stack.shape)}")
    if stack.shape[0] < 3:
        raise DetectionError(f"stack has {stack.shape[0]} frames; detection needs at least 3")
    if np.dtype(stack.dtype).kind not in "ui":
        raise DetectionError(f"stack must hold integer frames, got dtype {stack.dtype}")
    return stack


def detect_surface(stack: np.ndarray, params: DetectionParams | None = None, *,
                   workers: int | None = None,
                   laser_field: np.ndarray | None = None) -> DetectionResult:
    """Detect the first surface in a space-time stack (seed §3.5.2; ``params.mode`` "peak":
    the time of peak intensity, `processing.spacetime.peak`).

    Parameters
    ----------
    stack
        ``(T, V, U)`` integer frames, T ≥ 3 (a numpy array, or anything whose ``[t]`` is a
        frame: a Zarr array is read one frame at a time).
    params
        Detection parameters (default `DetectionParams()`).
    workers
        Threads for the median.
    laser_field
        Per-pixel laser directions (`SurfaceDetector`).

    Returns
    -------
    DetectionResult
    """
    stack = check_stack(stack)
    params = params or DetectionParams()
    detector = make_detector(stack.shape[1:], stack.dtype, params, workers=workers,
                             laser_field=laser_field)
    try:
        for t in range(stack.shape[0]):
            detector.push(np.asarray(stack[t]))
        _, result = detector.finish()
    finally:
        detector.close()
    return result
