"""Exact 3×3×3 median of a space-time stack, frame by frame (seed §3.5.2).

The median of a voxel's 27 neighbours is computed with comparator networks on integer frames:

1. per frame, the 3 values along u around each pixel are sorted (3 comparators);
2. three sorted triples (rows v−1, v, v+1) are merged into the sorted 3×3 neighbourhood S_t
   (18 comparators, shared by the three output frames that use frame t);
3. consecutive neighbourhoods are merged, M_t = merge(S_{t−1}, S_t), keeping only ranks 4–13
   (28 comparators, shared by two output frames);
4. the median of frame t is rank 13 of M_t ∪ S_{t+1}: min(M[13], min_k max(M[k], S[12 − k])).

Borders repeat the edge value (scipy.ndimage's ``mode="reflect"`` for a 3-wide window), so
the result equals ``scipy.ndimage.median_filter(stack, size=3)`` exactly. Work is done in
row blocks small enough for the CPU cache, on a thread pool (numpy releases the GIL).

This is the numpy path. When numba is installed the same networks run compiled
(`processing.spacetime.median_jit`, ``backend="compiled"``; the default ``"auto"`` picks it):
there the pixel's three t-values are sorted first and S is per row, so no state is carried
between frames but the raw frames t − 1, t, t + 1; both paths give identical results.
"""
from __future__ import annotations

import os
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from processing.spacetime.networks import (merge_network, prune, sort3_network,
                                           sorted9_network)

BLOCK_ROWS = 48
#: ``backend`` values of `MedianStream`: "auto" takes "compiled" when numba is available.
BACKENDS = ("auto", "numpy", "compiled")
_M_RANKS = tuple(range(4, 14))   # ranks of merge(S_{t-1}, S_t) the median needs


def _pair_network():
    comparators, order = merge_network((9, 9))
    outputs = [order[r] for r in _M_RANKS]
    return tuple(prune(comparators, outputs)), tuple(outputs)


_SORT3 = sort3_network()
_SORT9, _SORT9_ORDER = sorted9_network()
_PAIR, _PAIR_ORDER = _pair_network()


def default_workers() -> int:
    """Threads for the heavy per-frame work: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class _Pool:
    """Per-thread scratch buffers of one block shape, so the networks never allocate."""

    def __init__(self, shape: tuple[int, int], dtype: np.dtype):
        self.shape, self.dtype = shape, dtype
        self.free: list[np.ndarray] = []

    def take(self) -> np.ndarray:
        return self.free.pop() if self.free else np.empty(self.shape, self.dtype)

    def give(self, array: np.ndarray) -> None:
        self.free.append(array)


def _run(wires: list[np.ndarray], comparators, pool: _Pool) -> tuple[list, list[bool]]:
    """Apply comparators; input views are never written (outputs go to pool buffers)."""
    wires = list(wires)
    owned = [False] * len(wires)
    for i, j in comparators:
        a, b = wires[i], wires[j]
        low = pool.take()
        np.minimum(a, b, out=low)
        if owned[j]:
            np.maximum(a, b, out=b)
        else:
            high = pool.take()
            np.maximum(a, b, out=high)
            wires[j], owned[j] = high, True
        if owned[i]:
            pool.give(a)
        wires[i], owned[i] = low, True
    return wires, owned


def _release(wires, owned, pool: _Pool) -> None:
    for wire, mine in zip(wires, owned):
        if mine:
            pool.give(wire)


class _Block:
    """Rows r0:r1 of the frame: its scratch buffers and the state carried between frames."""

    def __init__(self, r0: int, r1: int, width: int, dtype: np.dtype):
        self.r0, self.r1 = r0, r1
        self.pool = _Pool((r1 - r0, width), dtype)
        self.pool_halo = _Pool((r1 - r0 + 2, width), dtype)
        self.s9_prev: list[np.ndarray] | None = None   # sorted 3×3 neighbourhood, rank order
        self.m_prev: list[np.ndarray] | None = None    # ranks 4–13 of merge(S_{t-2}, S_{t-1})


def _outputs(wires, owned, order, pool: _Pool) -> list[np.ndarray]:
    """The wires of ``order`` as owned buffers; every other owned wire goes back to the pool."""
    wanted = set(order)
    result = []
    for wire in order:
        if owned[wire]:
            result.append(wires[wire])
        else:
            copy = pool.take()
            np.copyto(copy, wires[wire])
            result.append(copy)
    for index, (wire, mine) in enumerate(zip(wires, owned)):
        if mine and index not in wanted:
            pool.give(wire)
    return result


class MedianStream:
    """Exact 3×3×3 median of frames pushed one at a time (output lags one frame).

    Parameters
    ----------
    shape
        (V, U) of every frame.
    dtype
        Integer dtype of the frames (uint8, uint16, int16, …).
    workers
        Threads; default: the CPUs available.
    backend
        "numpy" (the networks as numpy operations), "compiled" (the numba kernels of
        `processing.spacetime.median_jit`; ValueError without numba) or "auto" (default:
        compiled when available).

    Notes
    -----
    `push` returns the median frame t − 1 (none for the first frame); `finish` returns the
    last one. Frames are never modified. Numpy path: each thread works through a contiguous
    range of row blocks, carrying per block the sorted neighbourhoods S_{t−1} and the merge
    M_{t−1}. Compiled path: copies of the last two frames are kept; each thread computes a
    contiguous range of rows of the output frame from frames t − 1, t, t + 1.
    """

    def __init__(self, shape: tuple[int, int], dtype, *, workers: int | None = None,
                 backend: str = "auto"):
        if len(shape) != 2 or min(int(shape[0]), int(shape[1])) < 1:
            raise ValueError(f"shape must be (V, U) with V, U ≥ 1, got {shape}")
        self.shape = (int(shape[0]), int(shape[1]))
        self.dtype = np.dtype(dtype)
        if self.dtype.kind not in "ui":
            raise ValueError(f"dtype must be an integer type, got {self.dtype}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        from processing.spacetime import median_jit

        compiled = backend != "numpy" and median_jit.available()
        if backend == "compiled" and not compiled:
            raise ValueError("the compiled median needs numba (pip install numba), and "
                             "LTSTUDIO_MEDIAN=numpy must not be set")
        self.backend = "compiled" if compiled else "numpy"
        height, width = self.shape
        self.workers = max(1, min(default_workers() if workers is None else int(workers),
                                  -(-height // BLOCK_ROWS)))
        if compiled:
            self._kernel = median_jit.kernel()
            share = -(-height // self.workers)
            self._rows = [(r, min(r + share, height)) for r in range(0, height, share)]
            self._held = [np.empty(self.shape, self.dtype) for _ in range(3)]
            self._prev = self._cur = None
            self._executor = ThreadPoolExecutor(len(self._rows), "median") \
                if len(self._rows) > 1 else None
            self.frames_in = 0
            self._done = False
            return
        self._blocks = [_Block(r, min(r + BLOCK_ROWS, height), width, self.dtype)
                        for r in range(0, height, BLOCK_ROWS)]
        share = -(-len(self._blocks) // self.workers)
        self._ranges = [self._blocks[i:i + share] for i in range(0, len(self._blocks), share)]
        self._executor = ThreadPoolExecutor(len(self._ranges), "median") \
            if len(self._ranges) > 1 else None
        self.frames_in = 0
        self._done = False

    def _sorted9(self, block: _Block, padded: np.ndarray) -> list[np.ndarray]:
        width = self.shape[1]
        rows = padded[block.r0:block.r1 + 2]                    # padded rows r0-1 … r1
        triple, owned3 = _run([rows[:, 0:width], rows[:, 1:width + 1], rows[:, 2:width + 2]],
                              _SORT3, block.pool_halo)
        n = block.r1 - block.r0
        inputs = [triple[k][dv:dv + n] for dv in range(3) for k in range(3)]
        wires, owned = _run(inputs, _SORT9, block.pool)
        result = _outputs(wires, owned, _SORT9_ORDER, block.pool)
        _release(triple, owned3, block.pool_halo)
        return result

    @staticmethod
    def _pair(block: _Block, s_prev, s_cur) -> list[np.ndarray]:
        wires, owned = _run(list(s_prev) + list(s_cur), _PAIR, block.pool)
        return _outputs(wires, owned, _PAIR_ORDER, block.pool)

    @staticmethod
    def _select(block: _Block, m, s_next, out: np.ndarray) -> None:
        result = out[block.r0:block.r1]
        np.copyto(result, m[13 - 4])
        scratch = block.pool.take()
        for k in range(4, 13):
            np.maximum(m[k - 4], s_next[12 - k], out=scratch)
            np.minimum(result, scratch, out=result)
        block.pool.give(scratch)

    def _step(self, blocks: list[_Block], padded: np.ndarray | None, out: np.ndarray) -> None:
        for block in blocks:
            if padded is None:                   # finish: frame T−1's t+1 neighbour is itself
                self._select(block, block.m_prev, block.s9_prev, out)
                for array in block.m_prev + block.s9_prev:
                    block.pool.give(array)
                block.m_prev = block.s9_prev = None
                continue
            s_cur = self._sorted9(block, padded)
            if block.s9_prev is None:            # frame 0: its t−1 neighbour is itself
                block.s9_prev, block.m_prev = s_cur, self._pair(block, s_cur, s_cur)
                continue
            self._select(block, block.m_prev, s_cur, out)
            m_new = self._pair(block, block.s9_prev, s_cur)
            for array in block.m_prev + block.s9_prev:
                block.pool.give(array)
            block.s9_prev, block.m_prev = s_cur, m_new

    def _run_all(self, padded: np.ndarray | None, out: np.ndarray) -> None:
        if self._executor is None:
            self._step(self._blocks, padded, out)
            return
        futures = [self._executor.submit(self._step, blocks, padded, out)
                   for blocks in self._ranges]
        for future in futures:
            future.result()

    def push(self, frame: np.ndarray) -> np.ndarray | None:
        """Add frame t; returns the median of frame t − 1 (None after the first frame)."""
        if self._done:
            raise ValueError("the median stream is finished")
        frame = np.asarray(frame)
        if frame.shape != self.shape:
            raise ValueError(f"frame has shape {frame.shape}, expected {self.shape}")
        if frame.dtype != self.dtype:
            raise ValueError(f"frame has dtype {frame.dtype}, expected {self.dtype}")
        if self.backend == "compiled":
            return self._push_compiled(frame)
        out = np.empty(self.shape, self.dtype)
        self._run_all(np.pad(frame, 1, mode="edge"), out)
        self.frames_in += 1
        return out if self.frames_in > 1 else None

    def _push_compiled(self, frame: np.ndarray) -> np.ndarray | None:
        from processing.spacetime.median_jit import median_frame

        held = next(b for b in self._held if b is not self._prev and b is not self._cur)
        np.copyto(held, frame)
        self.frames_in += 1
        out = None
        if self._cur is not None:   # frame 0's t−1 neighbour is itself
            out = np.empty(self.shape, self.dtype)
            median_frame(self._cur if self._prev is None else self._prev, self._cur, held,
                         out, self._rows, self._executor, self._kernel)
        self._prev, self._cur = self._cur, held
        return out

    def finish(self) -> np.ndarray | None:
        """The median of the last frame; None if no frames were pushed."""
        if self._done:
            raise ValueError("the median stream is finished")
        self._done = True
        if self.frames_in == 0:
            return None
        out = np.empty(self.shape, self.dtype)
        if self.backend == "compiled":   # frame T−1's t+1 neighbour is itself
            from processing.spacetime.median_jit import median_frame

            median_frame(self._cur if self._prev is None else self._prev, self._cur, self._cur,
                         out, self._rows, self._executor, self._kernel)
            self._prev = self._cur = None
            return out
        self._run_all(None, out)
        return out

    def close(self) -> None:
        """Stop the thread pool."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    def __enter__(self) -> MedianStream:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def iter_median_frames(frames: Iterable[np.ndarray], shape, dtype, *,
                       workers: int | None = None, backend: str = "auto"):
    """Yield the 3×3×3 median of each frame of ``frames`` (any iterable of (V, U) frames)."""
    with MedianStream(shape, dtype, workers=workers, backend=backend) as stream:
        for frame in frames:
            median = stream.push(frame)
            if median is not None:
                yield median
        last = stream.finish()
        if last is not None:
            yield last


def median_filter_3x3x3(stack: np.ndarray, *, workers: int | None = None,
                        backend: str = "auto") -> np.ndarray:
    """Exact 3×3×3 median of an integer stack ``(t, v, u)`` with edge-repeating borders.

    Equals ``scipy.ndimage.median_filter(stack, size=3, mode="reflect")``, many times faster.

    Parameters
    ----------
    stack
        ``(T, V, U)`` integer array (uint8, uint16, …).
    workers
        Threads; default: the CPUs available.
    backend
        "auto", "numpy" or "compiled" (`MedianStream`).

    Returns
    -------
    numpy.ndarray
        The filtered stack, same shape and dtype.
    """
    stack = np.asarray(stack)
    if stack.ndim != 3 or min(stack.shape) < 1:
        raise ValueError(f"stack must be a non-empty (t, v, u) array, got shape {stack.shape}")
    if stack.dtype.kind not in "ui":
        raise ValueError(f"stack must be of an integer dtype, got {stack.dtype}")
    out = np.empty_like(stack)
    for index, median in enumerate(iter_median_frames(stack, stack.shape[1:], stack.dtype,
                                                      workers=workers, backend=backend)):
        out[index] = median
    return out
