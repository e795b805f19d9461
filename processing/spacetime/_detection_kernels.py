"""Compiled candidate stage of `SurfaceDetector` (numba; used when installed, blur off).

One pass over the frame does what `SurfaceDetector._candidates` does with whole-frame numpy
operations, in the same arithmetic (float32 gradients as ``numpy.gradient``, the float64
parabola of `subframe_offset`, the test of `passes_criteria`), so both find the same
candidates in the same (row-major) order.
"""
import math

import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def frame_candidates(g_prev, g_mid, g_next, frame, theta_t, theta_u, cos_limit, lu, lv,
                     field, has_field, flat, offset, raw, passing, r0, r1):
    """Candidates of rows r0 … r1 − 1 of frame i: local minima of g_t below theta_t.

    Writes their flat pixel indices and sub-frame offsets into ``flat``/``offset`` from
    index r0 · U on (returns how many), and into rows r0 … r1 − 1 of ``passing`` (V, U) the
    passing candidates dilated by one pixel along u (``raw`` is scratch of the same shape).
    """
    height, width = g_mid.shape
    start = r0 * width
    count = start
    half = np.float32(0.5)
    for v in range(r0, r1):
        raw[v, :] = False
        for u in range(width):
            g = g_mid[v, u]
            if not g < theta_t:
                continue
            gp = g_prev[v, u]
            gn = g_next[v, u]
            if not (g < gp and g <= gn):
                continue
            p64, m64, n64 = np.float64(gp), np.float64(g), np.float64(gn)
            curvature = p64 - 2.0 * m64 + n64
            shift = 0.5 * (p64 - n64) / curvature if curvature > 0 else 0.0
            flat[count] = v * width + u
            offset[count] = min(max(shift, -0.5), 0.5)
            count += 1
            lo, hi = max(u - 1, 0), min(u + 1, width - 1)
            g_u = np.float32(frame[v, hi]) - np.float32(frame[v, lo])
            if 0 < u < width - 1:
                g_u = g_u * half
            lo, hi = max(v - 1, 0), min(v + 1, height - 1)
            g_v = np.float32(frame[hi, u]) - np.float32(frame[lo, u])
            if 0 < v < height - 1:
                g_v = g_v * half
            du, dv = np.float64(g_u), np.float64(g_v)
            eu, ev = lu, lv
            if has_field:
                fu, fv = np.float64(field[v, u, 0]), np.float64(field[v, u, 1])
                if np.isfinite(fu) and np.isfinite(fv):
                    eu, ev = fu, fv
            if du <= theta_u:                   # the angle only where it can matter
                norm = math.hypot(du, dv)
                along = abs(eu * du + ev * dv)
                raw[v, u] = norm > 0 and along >= cos_limit * norm - 1e-12 * norm
    for v in range(r0, r1):                     # dilation by one pixel along u
        passing[v, 0] = raw[v, 0]
        for u in range(1, width):
            passing[v, u] = raw[v, u] | raw[v, u - 1]
        for u in range(width - 1):
            passing[v, u] = passing[v, u] | raw[v, u + 1]
    return count - start


@numba.njit(nogil=True, cache=True)
def watch_relight(median, mid, run, relit_frames, never, depth, relit_flat):
    """`SurfaceDetector._watch_relight` in one pass: a pixel brighter than its level ``mid``
    counts up ``run`` (else 0); at ``relit_frames`` its depth is withdrawn (NaN), its level
    set to ``never`` and its count to 0. Returns how many, their flat indices in
    ``relit_flat`` in row-major order."""
    height, width = median.shape
    count = 0
    for v in range(height):
        for u in range(width):
            if median[v, u] > mid[v, u]:
                run[v, u] += 1
                if run[v, u] >= relit_frames:
                    depth[v, u] = np.nan
                    mid[v, u] = never
                    run[v, u] = 0
                    relit_flat[count] = v * width + u
                    count += 1
            else:
                run[v, u] = 0
    return count


@numba.njit(nogil=True, cache=True)
def time_gradient(later, earlier, half, out):
    """``out = float32(later) − float32(earlier)``, times float32 0.5 if ``half``: the g_t of
    `SurfaceDetector._on_median` in one pass."""
    height, width = later.shape
    factor = np.float32(0.5) if half else np.float32(1.0)
    for v in range(height):
        for u in range(width):
            out[v, u] = (np.float32(later[v, u]) - np.float32(earlier[v, u])) * factor
