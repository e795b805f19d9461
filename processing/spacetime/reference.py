"""A straightforward whole-volume implementation of the detector, for checks and benchmarks.

``scipy.ndimage.median_filter`` 3×3×3, ``numpy.gradient`` of the whole volume and the same
minimum search written with whole-volume numpy operations. It needs several float volumes of
memory and is many times slower than `processing.spacetime.detection.detect_surface`, which
must find exactly the same surface.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from processing.spacetime.detection import (DetectionResult, blur_gradient, check_stack,
                                            finish_depth, passes_criteria, subframe_offset)
from processing.spacetime.params import DetectionParams


def detect_surface_reference(stack: np.ndarray,
                             params: DetectionParams | None = None) -> DetectionResult:
    """Reference detection of the first surface in ``stack`` ``(T, V, U)`` (see module doc)."""
    stack = check_stack(np.asarray(stack))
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
    passing[where] = passes_criteria(g_u[where], g_v[where], params)
    near = passing.copy()
    near[:, :, 1:] |= passing[:, :, :-1]
    near[:, :, :-1] |= passing[:, :, 1:]
    around = near.copy()
    around[1:] |= near[:-1]
    around[:-1] |= near[1:]
    kept = candidate & around
    found = kept.any(axis=0)
    first = np.argmax(kept, axis=0)
    depth = np.full(stack.shape[1:], np.nan, np.float32)
    v, u = np.nonzero(found)
    t = first[v, u]
    offset = subframe_offset(g_t[t - 1, v, u], g_t[t, v, u], g_t[t + 1, v, u])
    depth[v, u] = (t + offset).astype(np.float32)
    return finish_depth(depth, params, stack.shape[0])
