"""Detection on sweeps larger than memory: frame ranges from a Zarr store, or dask blocks.

A *frame source* is anything with ``shape`` (T, V, U), ``dtype`` and ``source[a:b]`` returning
the frames a … b − 1 as an array: a numpy array, a ``zarr.Array`` (a session's ``frames``), or
`IndexedFrames` over selected frames of a session.

* `detect_surface_chunked` streams the frames through one `SurfaceDetector`, reading
  ``chunk_frames`` at a time, the next chunk on a thread while one is detected: memory is a
  few frames plus two chunks, whatever T is.
Both run the detector of ``params.mode`` (`make_detector`: the edge detector or the peak
detector of `processing.spacetime.peak`).

* `detect_surface_dask` median-filters blocks of ``block_frames`` in parallel (dask.array
  slices of the store, one frame of overlap) and feeds the filtered frames in order through
  one `SurfaceDetector`. Results equal the chunked ones exactly.
"""
from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from processing.spacetime.detection import (DetectionResult, SurfaceDetector, check_stack,
                                            make_detector)
from processing.spacetime.median import default_workers, median_filter_3x3x3
from processing.spacetime.params import DetectionError, DetectionParams

log = logging.getLogger(__name__)

#: `detect_surface_dask`'s default scheduler: a distributed LocalCluster (or the active Client).
LOCAL_CLUSTER = "local-cluster"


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
                           progress: Callable[[int, int], None] | None = None,
                           laser_field: np.ndarray | None = None) -> DetectionResult:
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
    laser_field
        Per-pixel laser directions (`SurfaceDetector`).
    """
    check_stack(source)
    if chunk_frames < 1:
        raise DetectionError(f"chunk_frames must be ≥ 1, got {chunk_frames}")
    params = params or DetectionParams()
    total = source.shape[0]
    detector = make_detector(source.shape[1:], source.dtype, params, workers=workers,
                             laser_field=laser_field)
    starts = list(range(0, total, chunk_frames))
    # The next chunk is read (and decompressed) on a thread while this one is detected.
    reader = ThreadPoolExecutor(1, "read-frames")
    try:
        read = _read_frames if _is_zarr(source) else _read
        pending = reader.submit(read, source, 0, min(chunk_frames, total))
        for index, start in enumerate(starts):
            frames = pending.result()
            if index + 1 < len(starts):
                following = starts[index + 1]
                pending = reader.submit(read, source, following,
                                        min(following + chunk_frames, total))
            for frame in frames:
                detector.push(frame)
            if progress is not None:
                progress(min(start + chunk_frames, total), total)
        _, result = detector.finish()
    finally:
        reader.shutdown(wait=True, cancel_futures=True)
        detector.close()
    return result


def _median_block(frames: np.ndarray, trim_front: int, trim_back: int,
                  median: bool) -> np.ndarray:
    """The 3×3×3 median of a block read with one frame of overlap, overlap trimmed."""
    frames = np.asarray(frames)
    if median:
        frames = median_filter_3x3x3(frames, workers=1)
    return frames[trim_front:len(frames) - trim_back]


def block_ranges(total: int, block_frames: int) -> list[tuple[int, int, int, int]]:
    """(read_start, read_stop, keep_start, keep_stop) of each block of a T-frame sweep.

    Each block is read with one frame of overlap on both sides (inside the sweep): the
    3×3×3 median of its kept frames then equals the whole sweep's.
    """
    if block_frames < 1:
        raise DetectionError(f"block_frames must be ≥ 1, got {block_frames}")
    blocks = []
    for start in range(0, total, block_frames):
        stop = min(start + block_frames, total)
        blocks.append((max(0, start - 1), min(total, stop + 1), start, stop))
    return blocks


def detect_surface_dask(source, params: DetectionParams | None = None, *,
                        block_frames: int = 64, workers: int | None = None,
                        scheduler: str = LOCAL_CLUSTER,
                        laser_field: np.ndarray | None = None) -> DetectionResult:
    """Detect the first surface with dask: the sweep's median filter in parallel blocks.

    The 3×3×3 median (the expensive stage) runs on blocks of ``block_frames`` frames in
    parallel, ``workers`` blocks at a time (bounded memory); the filtered frames then go, in
    sweep order, through one `SurfaceDetector` (`SurfaceDetector.push_filtered`), whose
    per-pixel state (kept edges, relight watch) spans the whole sweep. The result equals
    `detect_surface` exactly.

    Parameters
    ----------
    source
        A frame source; a ``zarr.Array`` becomes a ``dask.array`` directly.
    block_frames
        Frames per block (each block reads 2 more).
    workers
        Parallel blocks (default: the CPUs available); each block's median runs on one
        thread.
    scheduler
        ``"local-cluster"`` (default): the active ``distributed.Client`` if there is one, else
        a ``LocalCluster`` of ``workers`` processes with one thread each, started for this
        call (`local_cluster`); or a dask scheduler name ("threads", "synchronous",
        "processes").
    laser_field
        Per-pixel laser directions (`SurfaceDetector`).
    """
    import dask
    import dask.array as da

    check_stack(source)
    params = params or DetectionParams()
    total = source.shape[0]
    workers = default_workers() if workers is None else max(1, int(workers))
    try:
        array = da.from_zarr(source) if _is_zarr(source) else None
    except Exception:  # an exotic store dask cannot wrap: fall back to delayed reads
        array = None
    blocks = block_ranges(total, block_frames)
    detector = make_detector(source.shape[1:], source.dtype, params, workers=1,
                             laser_field=laser_field)
    try:
        with _compute_with(scheduler, workers) as compute:
            for first in range(0, len(blocks), workers):
                tasks = []
                for read_start, read_stop, keep_start, keep_stop in blocks[first:first + workers]:
                    if array is not None:
                        frames = array[read_start:read_stop]        # read by the worker
                    elif isinstance(source, np.ndarray):
                        frames = source[read_start:read_stop]       # only the block is sent
                    else:
                        frames = dask.delayed(_read, pure=False)(source, read_start, read_stop)
                    tasks.append(dask.delayed(_median_block)(frames, keep_start - read_start,
                                                             read_stop - keep_stop,
                                                             params.median))
                _feed(detector, compute(tasks), params.median)
        _, result = detector.finish()
    finally:
        detector.close()
    return result


def _feed(detector: SurfaceDetector, blocks, filtered: bool) -> None:
    for block in blocks:
        for frame in block:
            if filtered:
                detector.push_filtered(frame)
            else:
                detector.push(frame)


@contextlib.contextmanager
def local_cluster(workers: int | None = None):
    """A ``distributed`` LocalCluster of ``workers`` processes (one thread each) and its
    Client, active inside the block; the active Client instead if there already is one."""
    try:
        from distributed import Client, LocalCluster, get_client
    except ImportError:
        raise DetectionError("dask's local cluster needs the 'distributed' package "
                             "(pip install distributed)") from None
    try:
        existing = get_client()
    except ValueError:
        existing = None
    if existing is not None:
        yield existing
        return
    workers = default_workers() if workers is None else max(1, int(workers))
    # distributed logs a closed batched comm at INFO with its traceback: news to no user.
    logging.getLogger("distributed.batched").setLevel(logging.WARNING)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.WARNING)
    client = Client(cluster)
    log.info("dask local cluster: %d worker processes", workers)
    try:
        yield client
    finally:
        # Closing races the workers' last messages: on a busy machine distributed logs a
        # "comm closed" traceback for a send that no longer matters. Only the shutdown is
        # quieted; errors while computing still show.
        quiet = logging.getLogger("distributed")
        level = quiet.level
        quiet.setLevel(logging.CRITICAL)
        try:
            client.close()
            cluster.close()
        finally:
            quiet.setLevel(level)


@contextlib.contextmanager
def _compute_with(scheduler: str, workers: int):
    """``compute(tasks) -> results in order`` on the chosen dask scheduler."""
    import dask

    if scheduler == LOCAL_CLUSTER:
        with local_cluster(workers) as client:
            yield lambda tasks: client.gather(client.compute(tasks))
    else:
        yield lambda tasks: dask.compute(*tasks, scheduler=scheduler, num_workers=workers)


def _read(source, start: int, stop: int) -> np.ndarray:
    return np.asarray(source[start:stop])


def _read_frames(source, start: int, stop: int) -> np.ndarray:
    """Frames start … stop − 1 read one by one (a Zarr store of one chunk per frame decodes a
    frame at a time with less overhead than a multi-chunk slice)."""
    frames = np.empty((stop - start, *source.shape[1:]), source.dtype)
    for index in range(start, stop):
        frames[index - start] = source[index]
    return frames


def _is_zarr(source) -> bool:
    return type(source).__module__.startswith("zarr")
