"""Compiled per-pixel fast path of `FrameTriangulator` (numba; used when it is installed).

The arithmetic is the numpy path's, operation for operation (Horner in t, Newton from the
linear root, the same acceptance test after two and after four steps), so both give the same
points; pixels the fast path does not accept are left to the numpy closed form, as in
`solve_ray_polynomials`.
"""
import numba
import numpy as np


@numba.njit(nogil=True, cache=True, error_model="numpy")
def newton_frame(table, t_flat, origin, direction, lo, hi, has_volume, scale, scale2, scale3,
                 points, accepted, start, stop):
    """Pixels start … stop − 1 of ``t_flat``: ``points[p]`` and ``accepted[p]`` (False: lit
    but not accepted, left for the closed form; unlit pixels are accepted with NaN)."""
    terms = table.shape[1]
    for p in range(start, stop):
        t = t_flat[p]
        if not np.isfinite(t):
            points[p, 0] = points[p, 1] = points[p, 2] = np.nan
            accepted[p] = True
            continue
        c0 = table[0, 0, p]
        c1 = table[1, 0, p]
        c2 = table[2, 0, p]
        c3 = table[3, 0, p]
        for k in range(1, terms):
            c0 = c0 * t + table[0, k, p]
            c1 = c1 * t + table[1, k, p]
            c2 = c2 * t + table[2, k, p]
            c3 = c3 * t + table[3, k, p]
        s = -c0 / c1
        for _ in range(2):
            value = ((c3 * s + c2) * s + c1) * s + c0
            s -= value / ((3 * c3 * s + 2 * c2) * s + c1)
        value = ((c3 * s + c2) * s + c1) * s + c0
        size = abs(c0) + abs(c1) * scale + abs(c2) * scale2 + abs(c3) * scale3
        for attempt in range(2):        # two more steps where two were not enough
            if attempt:
                for _ in range(2):
                    value = ((c3 * s + c2) * s + c1) * s + c0
                    s -= value / ((3 * c3 * s + 2 * c2) * s + c1)
                value = ((c3 * s + c2) * s + c1) * s + c0
            ok = np.isfinite(s) and abs(value) <= 1e-10 * size and abs(s) <= 2 * scale
            for axis in range(3):
                x = origin[p, axis] + s * direction[p, axis]
                points[p, axis] = x
                if has_volume and not (x >= lo[axis] and x <= hi[axis]):
                    ok = False
            if ok:
                break
        accepted[p] = ok
