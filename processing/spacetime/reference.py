"""A straightforward whole-volume implementation of the detector, for checks and benchmarks.

``scipy.ndimage.median_filter`` 3×3×3, ``numpy.gradient`` of the whole volume and the same
minimum search written with whole-volume numpy operations. It needs several float volumes of
memory and is many times slower than `processing.spacetime.detection.detect_surface`, which
must find exactly the same surface.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from processing.spacetime.detection import (DetectionResult, blur_gradient,
                                            check_laser_field, check_stack, finish_depth,
                                            passes_criteria, subframe_offset)
from processing.spacetime.params import DetectionParams


def detect_surface_reference(stack: np.ndarray, params: DetectionParams | None = None, *,
                             laser_field: np.ndarray | None = None) -> DetectionResult:
    """Reference detection of the first surface in ``stack`` ``(T, V, U)`` (see module doc)."""
    stack = check_stack(np.asarray(stack))
    laser_field = check_laser_field(laser_field, stack.shape[1:])
    params = params or DetectionParams()
    volume = ndimage.median_filter(stack, size=3, mode="reflect") if params.median else stack
    g_t, g_v, g_u = np.gradient(volume.astype(np.float32))
    if params.blur_sigma > 0:
        for volume_g in (g_t, g_v, g_u):
            for t in range(len(volume_g)):
                volume_g[t] = blur_gradient(volume_g[t], params.blur_sigma)
    mid = g_t[1:-1]
    candidate = np.zeros(stack.shape, bool)
    candidate[1:-1] = (mid < params.theta_t) & (mid < g_t[:-2]) & (mid <= g_t[2:])
    passing = np.zeros(stack.shape, bool)
    where = np.nonzero(candidate)
    laser = None if laser_field is None else laser_field[where[1], where[2]]
    passing[where] = passes_criteria(g_u[where], g_v[where], params, laser)
    near = passing.copy()
    near[:, :, 1:] |= passing[:, :, :-1]
    near[:, :, :-1] |= passing[:, :, 1:]
    around = near.copy()
    around[1:] |= near[:-1]
    around[:-1] |= near[1:]
    kept = candidate & around
    total = stack.shape[0]
    if params.relit_frames == 0:
        found = kept.any(axis=0)
        first = np.argmax(kept, axis=0)
        depth = np.full(stack.shape[1:], np.nan, np.float32)
        v, u = np.nonzero(found)
        t = first[v, u]
    else:
        t = _first_not_relit(volume, kept, params.relit_frames)
        v, u = np.nonzero(t >= 0)
        t = t[v, u]
        depth = np.full(stack.shape[1:], np.nan, np.float32)
    offset = subframe_offset(g_t[t - 1, v, u], g_t[t, v, u], g_t[t + 1, v, u])
    depth[v, u] = (t + offset).astype(np.float32)
    return finish_depth(depth, params, total)


def _first_not_relit(volume: np.ndarray, kept: np.ndarray, relit_frames: int) -> np.ndarray:
    """Per pixel the frame of the kept edge that survives the relight watch (−1: none).

    Plain sequential form of the detector's rule: the edge at frame j is taken when the
    pixel is free once frame j + 3 is known, with the halfway level between frames j − 2
    and j + 2; from frame j + 4 on, ``relit_frames`` consecutive frames above it free the
    pixel again.
    """
    total = volume.shape[0]
    shape = volume.shape[1:]
    edge = np.full(shape, -1, np.int64)
    mid = np.full(shape, np.inf, np.float32)
    run = np.zeros(shape, np.int64)

    def watch(k: int) -> None:
        nonlocal run
        bright = volume[k] > mid
        run = np.where(bright, run + 1, 0)
        relit = run >= relit_frames
        edge[relit] = -1
        mid[relit] = np.inf
        run[relit] = 0

    def take(j: int) -> None:
        new = kept[j] & (edge < 0)
        edge[new] = j
        before = volume[max(j - 2, 0)].astype(np.float32)
        after = volume[min(j + 2, total - 1)].astype(np.float32)
        mid[new] = np.where(before > after, 0.5 * (before + after), np.inf)[new]
        run[new] = 0

    taken = set()
    for k in range(total):
        watch(k)
        if k - 3 >= 1:
            take(k - 3)
            taken.add(k - 3)
    for j in (total - 3, total - 2):
        if j >= 1 and j not in taken:
            take(j)
    return edge
