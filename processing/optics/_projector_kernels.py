"""Compiled per-point fast path of `GalvoProjector.sheet_coordinates` (numba; used when it is
installed).

The arithmetic is the numpy path's, step for step (the same safeguarded Newton iteration and
bracket, the same formulas for every output), with two differences: each point stops
iterating when its own step is below the tolerance, where the numpy path iterates all points
until the largest step is; and a point inside the projector's start table (`start_table`:
Snell's invariant on a 1 mm grid of (ρ, h), bilinear) starts from the table's value, about
1e-6 from the root, instead of from the straight line — two Newton steps instead of four or
five. Both converge to the root to the last bits, so the paths agree to a few units in the
last place of a double (a test bounds it), not bit for bit.
"""
import math

import numba
import numpy as np

#: Grid step (mm) of the start table in ρ and in h.
TABLE_STEP_MM = 1.0


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _solve_from(rho, h_l, h_air, thickness, n_outside, n_glass, n_liquid, p, low, high,
                iterations, tolerance):
    """Safeguarded Newton from ``p`` with the bracket [``low``, ``high``]."""
    for _ in range(iterations):
        value = 0.0
        slope = 0.0
        for k in range(3):
            if k == 0:
                height, n = h_air, n_outside
            elif k == 1:
                height, n = thickness, n_glass
            else:
                height, n = h_l, n_liquid
            root = math.sqrt(n * n - p * p)
            value += height * p / root
            slope += height * n * n / (root * root * root)
        f = value - rho
        if f < 0:
            low = p
        if f > 0:
            high = p
        candidate = p - f / slope
        if candidate < low or candidate > high or not np.isfinite(candidate):
            candidate = 0.5 * (low + high)
        step = abs(candidate - p)
        p = candidate
        if step <= tolerance:
            break
    return p


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _straight_start(rho, h_l, h_air, thickness, n_outside, p_max):
    total = h_air + thickness + h_l
    p = n_outside * rho / math.sqrt(rho * rho + total * total)
    return min(max(p, 0.0), p_max * 0.999)


@numba.njit(nogil=True, cache=True, error_model="numpy")
def start_table(rho_count, h_count, step, h_air, thickness, n_outside, n_glass, n_liquid,
                iterations, tolerance):
    """Snell's invariant at ρ = i·step, h = j·step ((rho_count, h_count))."""
    p_max = min(n_outside, n_glass, n_liquid) * (1.0 - 1e-12)
    table = np.empty((rho_count, h_count))
    for i in range(rho_count):
        for j in range(h_count):
            rho, h_l = i * step, j * step
            p = _straight_start(rho, h_l, h_air, thickness, n_outside, p_max)
            table[i, j] = _solve_from(rho, h_l, h_air, thickness, n_outside, n_glass,
                                      n_liquid, p, 0.0, p_max, iterations, tolerance)
    return table


#: Points solved together: their first Newton steps run as one loop the compiler vectorises.
BATCH = 64
#: Newton steps every point of a batch takes together (most need exactly these two).
BATCH_STEPS = 2


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _prepare(points, start, stop, projector, normal, inner_point, h_air, thickness,
             n_outside, p_max, table, step, h, h_l, e, rho, p):
    """Per point of rows start…stop: heights, lateral unit vector, ρ and the start p."""
    for b in range(stop - start):
        x0, x1, x2 = points[start + b, 0], points[start + b, 1], points[start + b, 2]
        height = ((x0 - inner_point[0]) * normal[0] + (x1 - inner_point[1]) * normal[1]
                  + (x2 - inner_point[2]) * normal[2])
        liquid = 0.0 if height < 0 else height
        o0, o1, o2 = x0 - projector[0], x1 - projector[1], x2 - projector[2]
        along = o0 * normal[0] + o1 * normal[1] + o2 * normal[2]
        l0, l1, l2 = o0 - along * normal[0], o1 - along * normal[1], o2 - along * normal[2]
        r = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        if r > 0:
            e[b, 0], e[b, 1], e[b, 2] = l0 / r, l1 / r, l2 / r
        else:
            e[b, 0] = e[b, 1] = e[b, 2] = 0.0
        h[b], h_l[b], rho[b] = height, liquid, r
        fi, fj = r / step, liquid / step
        if fi < table.shape[0] - 1 and fj < table.shape[1] - 1:
            i, j = int(fi), int(fj)
            wi, wj = fi - i, fj - j
            q = ((table[i, j] * (1.0 - wj) + table[i, j + 1] * wj) * (1.0 - wi)
                 + (table[i + 1, j] * (1.0 - wj) + table[i + 1, j + 1] * wj) * wi)
            p[b] = min(max(q, 0.0), p_max * 0.999)
        else:                               # outside the table (or NaN): the straight line
            p[b] = _straight_start(r, liquid, h_air, thickness, n_outside, p_max)


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _solve_batch(count, rho, h_l, h_air, thickness, n_outside, n_glass, n_liquid, p_max,
                 p, low, high, done, iterations, tolerance):
    """`_solve_from` (bracket [0, p_max]) for ``count`` points at once: the first
    `BATCH_STEPS` steps of all of them in one branch-free loop (a point that converged keeps
    its p, as `_solve_from` stops), then the rest point by point — the same steps, so the same
    p bit for bit."""
    for b in range(count):
        low[b], high[b], done[b] = 0.0, p_max, False
    a0, a1 = h_air * n_outside * n_outside, thickness * n_glass * n_glass
    nn0, nn1, nn2 = n_outside * n_outside, n_glass * n_glass, n_liquid * n_liquid
    for _ in range(min(BATCH_STEPS, iterations)):
        for b in range(count):
            q = p[b]
            root0 = math.sqrt(nn0 - q * q)
            root1 = math.sqrt(nn1 - q * q)
            root2 = math.sqrt(nn2 - q * q)
            value = 0.0
            value += h_air * q / root0
            value += thickness * q / root1
            value += h_l[b] * q / root2
            slope = 0.0
            slope += a0 / (root0 * root0 * root0)
            slope += a1 / (root1 * root1 * root1)
            slope += h_l[b] * n_liquid * n_liquid / (root2 * root2 * root2)
            f = value - rho[b]
            lo = q if f < 0 else low[b]
            hi = q if f > 0 else high[b]
            candidate = q - f / slope
            bad = (candidate < lo) | (candidate > hi) | ~(abs(candidate) < math.inf)
            candidate = 0.5 * (lo + hi) if bad else candidate
            finished = done[b]
            p[b] = q if finished else candidate
            low[b] = low[b] if finished else lo
            high[b] = high[b] if finished else hi
            done[b] = finished | (abs(candidate - q) <= tolerance)
    for b in range(count):
        if not done[b] and iterations > BATCH_STEPS:
            p[b] = _solve_from(rho[b], h_l[b], h_air, thickness, n_outside, n_glass, n_liquid,
                               p[b], low[b], high[b], iterations - BATCH_STEPS, tolerance)


@numba.njit(nogil=True, cache=True)
def _batch_buffers():
    """Scratch of one batch: h, h_l, lateral unit vectors e, ρ, p, bracket, done."""
    return (np.empty(BATCH), np.empty(BATCH), np.empty((BATCH, 3)), np.empty(BATCH),
            np.empty(BATCH), np.empty(BATCH), np.empty(BATCH), np.empty(BATCH, np.bool_))


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _invariants(points, start, stop, projector, normal, inner_point, h_air, thickness,
                n_outside, n_glass, n_liquid, iterations, tolerance, table, step, buffers):
    """Rows start…stop of ``points`` into ``buffers``: h, h_l, e, ρ and Snell's invariant p
    of the ray through each (`_prepare`, then `_solve_batch`)."""
    h, h_l, e, rho, p, low, high, done = buffers
    p_max = min(n_outside, n_glass, n_liquid) * (1.0 - 1e-12)
    _prepare(points, start, stop, projector, normal, inner_point, h_air, thickness,
             n_outside, p_max, table, step, h, h_l, e, rho, p)
    _solve_batch(stop - start, rho, h_l, h_air, thickness, n_outside, n_glass, n_liquid,
                 p_max, p, low, high, done, iterations, tolerance)


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _galvo(p, e0, e2, normal, n_outside, yaw):
    sin_a = p / n_outside
    cos_a = math.sqrt(1.0 - sin_a * sin_a)
    theta = math.atan2(sin_a * e0 + cos_a * normal[0], sin_a * e2 + cos_a * normal[2]) - yaw
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(nogil=True, cache=True, error_model="numpy")
def sheet_coordinates_points(points, projector, normal, inner_point, h_air, thickness,
                             n_outside, n_glass, n_liquid, yaw, iterations, tolerance, table,
                             step, galvo, fan, liquid_path, total_path, entry, direction,
                             valid):
    """Rows of ``points`` (N, 3) float64 into the output arrays (N,) and (N, 3)."""
    buffers = _batch_buffers()
    h, h_l, e, _, p = buffers[:5]
    for start in range(0, points.shape[0], BATCH):
        stop = min(start + BATCH, points.shape[0])
        _invariants(points, start, stop, projector, normal, inner_point, h_air, thickness,
                    n_outside, n_glass, n_liquid, iterations, tolerance, table, step, buffers)
        for b in range(stop - start):
            i = start + b
            x0, x1, x2 = points[i, 0], points[i, 1], points[i, 2]
            e0, e1, e2, q = e[b, 0], e[b, 1], e[b, 2], p[b]
            valid[i] = h[b] >= 0
            galvo[i] = _galvo(q, e0, e2, normal, n_outside, yaw)
            sin_a = q / n_outside
            cos_a = math.sqrt(1.0 - sin_a * sin_a)
            fan[i] = math.asin(min(max(sin_a * e1 + cos_a * normal[1], -1.0), 1.0))
            sin_l = q / n_liquid
            cos_l = math.sqrt(1.0 - sin_l * sin_l)
            sin_g = q / n_glass
            cos_g = math.sqrt(1.0 - sin_g * sin_g)
            path = h_l[b] / cos_l
            liquid_path[i] = path
            d0 = sin_l * e0 + cos_l * normal[0]
            d1 = sin_l * e1 + cos_l * normal[1]
            d2 = sin_l * e2 + cos_l * normal[2]
            direction[i, 0], direction[i, 1], direction[i, 2] = d0, d1, d2
            total_path[i] = h_air / cos_a + thickness / cos_g + path
            entry[i, 0] = x0 - path * d0
            entry[i, 1] = x1 - path * d1
            entry[i, 2] = x2 - path * d2


@numba.njit(nogil=True, cache=True, error_model="numpy")
def galvo_points(points, projector, normal, inner_point, h_air, thickness, n_outside,
                 n_glass, n_liquid, yaw, iterations, tolerance, table, step, difference,
                 galvo, gradient):
    """The galvo angle θ of each row of ``points`` into ``galvo``; with ``difference`` > 0
    also |∇θ| by forward differences of that step along x, y and z into ``gradient``."""
    buffers = _batch_buffers()
    e, p = buffers[2], buffers[4]
    moved = np.empty((BATCH, 3))
    total = np.empty(BATCH)
    for start in range(0, points.shape[0], BATCH):
        stop = min(start + BATCH, points.shape[0])
        count = stop - start
        _invariants(points, start, stop, projector, normal, inner_point, h_air, thickness,
                    n_outside, n_glass, n_liquid, iterations, tolerance, table, step, buffers)
        for b in range(count):
            galvo[start + b] = _galvo(p[b], e[b, 0], e[b, 2], normal, n_outside, yaw)
            total[b] = 0.0
        if difference <= 0:
            continue
        for axis in range(3):
            for b in range(count):
                for a in range(3):
                    x = points[start + b, a]
                    moved[b, a] = x + difference if a == axis else x + 0.0
            _invariants(moved, 0, count, projector, normal, inner_point, h_air, thickness,
                        n_outside, n_glass, n_liquid, iterations, tolerance, table, step,
                        buffers)
            for b in range(count):
                diff = (_galvo(p[b], e[b, 0], e[b, 2], normal, n_outside, yaw)
                        - galvo[start + b]) / difference
                total[b] += diff * diff
        for b in range(count):
            gradient[start + b] = math.sqrt(total[b])
