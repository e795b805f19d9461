"""Detection on sweeps larger than memory: frame ranges from a Zarr store, or dask blocks.

A *frame source* is anything with ``shape`` (T, V, U), ``dtype`` and ``source[a:b]`` returning
the frames a … b − 1 as an array: a numpy array, a ``zarr.Array`` (a session's ``frames``), or
`IndexedFrames` over selected frames of a session.

* `detect_surface_chunked` streams the frames through one `SurfaceDetector`, reading
  ``chunk_frames`` at a time: memory is a few frames plus one chunk, whatever T is.
* `detect_surface_dask` splits the sweep into blocks of ``block_frames``; each block is read
  with `LAG` frames of overlap on both sides (dask.array slices of the store) and detected on
  its own; the first surface per pixel is the first block's hit. Results equal the chunked
  ones exactly (see `SurfaceDetector`'s ``keep_range``).
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np

from processing.spacetime.detection import (LAG, DetectionResult, SurfaceDetector,
                                            check_stack, finish_depth)
from processing.spacetime.params import DetectionError, DetectionParams

log = logging.getLogger(__name__)


class IndexedFrames:
    """Frames ``indices`` of an array (e.g. one turntable orientation of a session)."""

    def __init__(self, array, indices: Sequence[int]):
        self.array = array
        self.indices = np.asarray(indices, dtype=np.int64)
        if self.indices.ndim != 1:
            raise DetectionError("indices must be a 1-D sequence of frame numbers")
        self.shape = (len(self.indices), *tuple(array.shape[1:]))
        self.dtype = np.dtype(array.dtype)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, item: slice) -> np.ndarray:
        if not isinstance(item, slice):
            raise TypeError("IndexedFrames supports slices only")
        chosen = self.indices[item]
        if len(chosen) and np.all(np.diff(chosen) == 1):      # contiguous: one range read
            return np.asarray(self.array[int(chosen[0]):int(chosen[-1]) + 1])
        return np.stack([np.asarray(self.array[int(i)]) for i in chosen]) if len(chosen) \
            else np.zeros((0, *self.shape[1:]), self.dtype)


def detect_surface_chunked(source, params: DetectionParams | None = None, *,
                           chunk_frames: int = 16, workers: int | None = None,
                           progress: Callable[[int, int], None] | None = None
                           ) -> DetectionResult:
    """Detect the first surface, reading ``chunk_frames`` frames of ``source`` at a time.

    Parameters
    ----------
    source
        A frame source (see module docstring), T ≥ 3.
    params
        Detection parameters.
    chunk_frames
        Frames read per access.
    workers
        Threads of the median filter.
    progress
        Called with (frames done, total) after each chunk.
    """
    check_stack(source)
    if chunk_frames < 1:
        raise DetectionError(f"chunk_frames must be ≥ 1, got {chunk_frames}")
    params = params or DetectionParams()
    total = source.shape[0]
    detector = SurfaceDetector(source.shape[1:], source.dtype, params, workers=workers)
    try:
        for start in range(0, total, chunk_frames):
            for frame in np.asarray(source[start:min(start + chunk_frames, total)]):
                detector.push(frame)
            if progress is not None:
                progress(min(start + chunk_frames, total), total)
        _, result = detector.finish()
    finally:
        detector.close()
    return result


def _detect_block(frames: np.ndarray, first: int, keep: tuple[int, int],
                  params: DetectionParams, workers: int) -> np.ndarray:
    detector = SurfaceDetector(frames.shape[1:], frames.dtype, params, workers=workers,
                               first_frame=first, keep_range=keep)
    try:
        for frame in frames:
            detector.push(frame)
        return detector.finish_raw()
    finally:
        detector.close()


def block_ranges(total: int, block_frames: int) -> list[tuple[int, int, int, int]]:
    """(read_start, read_stop, keep_start, keep_stop) of each block of a T-frame sweep."""
    if block_frames < 1:
        raise DetectionError(f"block_frames must be ≥ 1, got {block_frames}")
    blocks = []
    for start in range(0, total, block_frames):
        stop = min(start + block_frames, total)
        blocks.append((max(0, start - LAG), min(total, stop + LAG), start, stop))
    return blocks


def combine_first_hits(depths: Sequence[np.ndarray]) -> np.ndarray:
    """Per pixel the first non-NaN value of ``depths`` (blocks in sweep order)."""
    out = np.array(depths[0], dtype=np.float32, copy=True)
    for depth in depths[1:]:
        missing = np.isnan(out)
        out[missing] = depth[missing]
    return out


def detect_surface_dask(source, params: DetectionParams | None = None, *,
                        block_frames: int = 64, workers: int | None = None,
                        scheduler: str = "threads") -> DetectionResult:
    """Detect the first surface with dask: blocks of the sweep in parallel.

    Parameters
    ----------
    source
        A frame source; a ``zarr.Array`` becomes a ``dask.array`` directly.
    block_frames
        Frames per block (each block reads 2 · `LAG` more).
    workers
        Parallel blocks (default: the CPUs available); each block's median runs on one
        thread.
    scheduler
        A dask scheduler name ("threads", "synchronous", "processes") — or, with
        ``distributed`` installed and a ``Client`` active, that client is used.
    """
    import dask
    import dask.array as da

    from processing.spacetime.median import default_workers

    check_stack(source)
    params = params or DetectionParams()
    total = source.shape[0]
    workers = default_workers() if workers is None else int(workers)
    try:
        array = da.from_zarr(source) if _is_zarr(source) else None
    except Exception:  # an exotic store dask cannot wrap: fall back to delayed reads
        array = None
    tasks = []
    for read_start, read_stop, keep_start, keep_stop in block_ranges(total, block_frames):
        frames = (array[read_start:read_stop] if array is not None
                  else dask.delayed(_read, pure=False)(source, read_start, read_stop))
        tasks.append(dask.delayed(_detect_block)(frames, read_start, (keep_start, keep_stop),
                                                 params, 1))
    depths = dask.compute(*tasks, scheduler=scheduler, num_workers=workers)
    return finish_depth(combine_first_hits(depths), params, total)


def _read(source, start: int, stop: int) -> np.ndarray:
    return np.asarray(source[start:stop])


def _is_zarr(source) -> bool:
    return type(source).__module__.startswith("zarr")
