"""Compiled per-point fast path of `GalvoProjector.sheet_coordinates` (numba; used when it is
installed).

The arithmetic is the numpy path's, step for step (the same start, safeguarded Newton
iteration and bracket, the same formulas for every output), with one difference: each point
stops iterating when its own step is below the tolerance, where the numpy path iterates all
points until the largest step is — so the two agree to a few units in the last place of a
double (a test bounds it), not bit for bit.
"""
import math

import numba
import numpy as np


@numba.njit(nogil=True, cache=True, error_model="numpy")
def sheet_coordinates_points(points, projector, normal, inner_point, h_air, thickness,
                             n_outside, n_glass, n_liquid, yaw, iterations, tolerance,
                             galvo, fan, liquid_path, total_path, entry, direction, valid):
    """Rows of ``points`` (N, 3) float64 into the output arrays (N,) and (N, 3)."""
    p_max = min(n_outside, n_glass, n_liquid) * (1.0 - 1e-12)
    for i in range(points.shape[0]):
        x0, x1, x2 = points[i, 0], points[i, 1], points[i, 2]
        h = ((x0 - inner_point[0]) * normal[0] + (x1 - inner_point[1]) * normal[1]
             + (x2 - inner_point[2]) * normal[2])
        valid[i] = h >= 0
        h_l = 0.0 if h < 0 else h
        o0, o1, o2 = x0 - projector[0], x1 - projector[1], x2 - projector[2]
        along = o0 * normal[0] + o1 * normal[1] + o2 * normal[2]
        l0, l1, l2 = o0 - along * normal[0], o1 - along * normal[1], o2 - along * normal[2]
        rho = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        if rho > 0:
            e0, e1, e2 = l0 / rho, l1 / rho, l2 / rho
        else:
            e0 = e1 = e2 = 0.0
        # Snell's invariant p of the ray that travels rho sideways (solve_sine_invariant)
        total = h_air + thickness + h_l
        p = n_outside * rho / math.sqrt(rho * rho + total * total)
        p = min(max(p, 0.0), p_max * 0.999)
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
