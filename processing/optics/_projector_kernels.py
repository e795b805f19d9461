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
def _solve(rho, h_l, h_air, thickness, n_outside, n_glass, n_liquid, p_max, p, iterations,
           tolerance):
    """Snell's invariant of the ray that travels ``rho`` sideways, from the start ``p``."""
    low, high = 0.0, p_max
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
            table[i, j] = _solve(rho, h_l, h_air, thickness, n_outside, n_glass, n_liquid,
                                 p_max, p, iterations, tolerance)
    return table


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _invariant(x0, x1, x2, projector, normal, inner_point, h_air, thickness, n_outside,
               n_glass, n_liquid, p_max, iterations, tolerance, table, step):
    """(h, h_l, e0, e1, e2, p) of the point: its height over the inner wall face, the lateral
    unit vector and Snell's invariant of the ray through it."""
    h = ((x0 - inner_point[0]) * normal[0] + (x1 - inner_point[1]) * normal[1]
         + (x2 - inner_point[2]) * normal[2])
    h_l = 0.0 if h < 0 else h
    o0, o1, o2 = x0 - projector[0], x1 - projector[1], x2 - projector[2]
    along = o0 * normal[0] + o1 * normal[1] + o2 * normal[2]
    l0, l1, l2 = o0 - along * normal[0], o1 - along * normal[1], o2 - along * normal[2]
    rho = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
    if rho > 0:
        e0, e1, e2 = l0 / rho, l1 / rho, l2 / rho
    else:
        e0 = e1 = e2 = 0.0
    fi, fj = rho / step, h_l / step
    if fi < table.shape[0] - 1 and fj < table.shape[1] - 1:
        i, j = int(fi), int(fj)
        wi, wj = fi - i, fj - j
        p = ((table[i, j] * (1.0 - wj) + table[i, j + 1] * wj) * (1.0 - wi)
             + (table[i + 1, j] * (1.0 - wj) + table[i + 1, j + 1] * wj) * wi)
        p = min(max(p, 0.0), p_max * 0.999)
    else:                                   # outside the table (or NaN): the straight line
        p = _straight_start(rho, h_l, h_air, thickness, n_outside, p_max)
    p = _solve(rho, h_l, h_air, thickness, n_outside, n_glass, n_liquid, p_max, p, iterations,
               tolerance)
    return h, h_l, e0, e1, e2, p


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
    p_max = min(n_outside, n_glass, n_liquid) * (1.0 - 1e-12)
    for i in range(points.shape[0]):
        x0, x1, x2 = points[i, 0], points[i, 1], points[i, 2]
        h, h_l, e0, e1, e2, p = _invariant(x0, x1, x2, projector, normal, inner_point, h_air,
                                           thickness, n_outside, n_glass, n_liquid, p_max,
                                           iterations, tolerance, table, step)
        valid[i] = h >= 0
        sin_a = p / n_outside
        cos_a = math.sqrt(1.0 - sin_a * sin_a)
        a0 = sin_a * e0 + cos_a * normal[0]
        a1 = sin_a * e1 + cos_a * normal[1]
        a2 = sin_a * e2 + cos_a * normal[2]
        theta = math.atan2(a0, a2) - yaw
        galvo[i] = (theta + math.pi) % (2.0 * math.pi) - math.pi
        fan[i] = math.asin(min(max(a1, -1.0), 1.0))
        sin_l = p / n_liquid
        cos_l = math.sqrt(1.0 - sin_l * sin_l)
        sin_g = p / n_glass
        cos_g = math.sqrt(1.0 - sin_g * sin_g)
        path = h_l / cos_l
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
    p_max = min(n_outside, n_glass, n_liquid) * (1.0 - 1e-12)
    for i in range(points.shape[0]):
        x0, x1, x2 = points[i, 0], points[i, 1], points[i, 2]
        _, _, e0, _, e2, p = _invariant(x0, x1, x2, projector, normal, inner_point, h_air,
                                        thickness, n_outside, n_glass, n_liquid, p_max,
                                        iterations, tolerance, table, step)
        theta = _galvo(p, e0, e2, normal, n_outside, yaw)
        galvo[i] = theta
        if difference <= 0:
            continue
        total = 0.0
        for axis in range(3):
            y0 = x0 + difference if axis == 0 else x0 + 0.0
            y1 = x1 + difference if axis == 1 else x1 + 0.0
            y2 = x2 + difference if axis == 2 else x2 + 0.0
            _, _, f0, _, f2, q = _invariant(y0, y1, y2, projector, normal, inner_point, h_air,
                                            thickness, n_outside, n_glass, n_liquid, p_max,
                                            iterations, tolerance, table, step)
            diff = (_galvo(q, f0, f2, normal, n_outside, yaw) - theta) / difference
            total += diff * diff
        gradient[i] = math.sqrt(total)
