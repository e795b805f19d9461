"""Compiled loops of the rig renderer's per-angle precomputation (numba; used when it is
installed).

Each function does what a numpy passage of `processing.rig.render` does, with the same
floating-point operations in the same order, so the results are equal bit for bit (tests
compare them); they only skip the temporaries and the Python loops.
"""
import math

import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def shadow_lit(galvo, fan, path, galvo0, galvo_step, fan0, fan_step, table, tolerance, out):
    """`ShadowTable.lit` for flat arrays: the bilinear share of the four neighbouring fan
    rays whose first hit lies beyond ``path − tolerance``."""
    n_g, n_f = table.shape
    g_max, f_max = n_g - 1.000001, n_f - 1.000001
    for i in range(galvo.shape[0]):
        gi = min(max((galvo[i] - galvo0) / galvo_step, 0.0), g_max)
        fj = min(max((fan[i] - fan0) / fan_step, 0.0), f_max)
        i0, j0 = int(gi), int(fj)
        wi, wj = gi - i0, fj - j0
        reach = path[i] - tolerance
        total = 0.0
        total += (1 - wi) * (1 - wj) * (1.0 if reach < table[i0, j0] else 0.0)
        total += wi * (1 - wj) * (1.0 if reach < table[i0 + 1, j0] else 0.0)
        total += (1 - wi) * wj * (1.0 if reach < table[i0, j0 + 1] else 0.0)
        total += wi * wj * (1.0 if reach < table[i0 + 1, j0 + 1] else 0.0)
        out[i] = total


@numba.njit(nogil=True, cache=True)
def place_nodes(theta, s_coarse, grad_coarse, targets, s_nodes, slope, grad_nodes):
    """Per ray, the distance of each θ target along the coarse samples' piecewise-linear
    θ(s), the slope dθ/ds there and |∇θ| interpolated (the last segment containing a target
    wins, as in the numpy passage)."""
    m, coarse = theta.shape
    for r in range(m):
        for n in range(targets.shape[1]):
            target = targets[r, n]
            s_value, slope_value, grad_value = 0.0, 1e-9, 0.0
            for k in range(coarse - 1):
                t0, t1 = theta[r, k], theta[r, k + 1]
                if not (target >= t0 and target <= t1):
                    continue
                dt = t1 - t0 if t1 - t0 > 1e-15 else 1e-15
                frac = (target - t0) / dt
                ds = s_coarse[r, k + 1] - s_coarse[r, k]
                s_value = s_coarse[r, k] + frac * ds
                slope_value = dt / (ds if ds > 0 else 1.0)
                grad_value = grad_coarse[r, k] * (1 - frac) + grad_coarse[r, k + 1] * frac
            s_nodes[r, n], slope[r, n], grad_nodes[r, n] = s_value, slope_value, grad_value


@numba.njit(nogil=True, cache=True)
def cut_windows(rows, edge_row, edge_theta, rising, lit_first, first_target, last_target,
                window_a, window_b):
    """Intersect the visible θ-windows of each row in ``rows`` with its lit runs.

    The runs come from the row's shadow edges (``edge_row`` sorted, ``edge_theta`` in order
    along the ray, ``rising``: the ray leaves a shadow there), starting lit at
    ``first_target`` when ``lit_first``; the windows are rewritten in place, at most
    ``window_a.shape[1]`` of them."""
    count = window_a.shape[1]
    runs_a = np.empty(edge_row.shape[0] + 1)
    runs_b = np.empty(edge_row.shape[0] + 1)
    out_a = np.empty(count)
    out_b = np.empty(count)
    e = 0
    while e < edge_row.shape[0]:
        r = edge_row[e]
        p = rows[r]
        n_runs = 0
        started = lit_first[r]
        start = first_target[r]
        while e < edge_row.shape[0] and edge_row[e] == r:
            if rising[e]:
                start, started = edge_theta[e], True
            elif started:
                runs_a[n_runs], runs_b[n_runs] = start, edge_theta[e]
                n_runs += 1
                started = False
            e += 1
        if started:
            runs_a[n_runs], runs_b[n_runs] = start, last_target[r] + 1.0
            n_runs += 1
        kept = 0
        for j in range(count):
            a, b = window_a[p, j], window_b[p, j]
            if b <= a:
                continue
            for k in range(n_runs):
                lo = a if a >= runs_a[k] else runs_a[k]
                hi = b if b <= runs_b[k] else runs_b[k]
                if hi > lo and kept < count:
                    out_a[kept], out_b[kept] = lo, hi
                    kept += 1
        for j in range(count):
            window_a[p, j] = out_a[j] if j < kept else 0.0
            window_b[p, j] = out_b[j] if j < kept else 0.0


@numba.njit(nogil=True, cache=True)
def sheet_signal(galvo, galvo_lo, galvo_span, nodes, window_a, window_b, sigma_galvo,
                 erf_saturates, out):
    """`RigRenderer._sheet_signal`'s bulk in float32, as numpy computes it: the nodes
    interpolated at the sheet's θ (``galvo``, float32; ``nodes`` (NODES, N)) times
    `sheet_window`."""
    last = nodes.shape[0] - 1
    top = np.float32(last - 0.0001)
    one, half, zero = np.float32(1.0), np.float32(0.5), np.float32(0.0)
    inv_sqrt2 = np.float32(1.0 / np.sqrt(2.0))
    for i in range(galvo_lo.shape[0]):
        f = (galvo - galvo_lo[i]) / galvo_span[i] * np.float32(last)
        f = min(max(f, zero), top)
        k = int(f)
        w = np.float32(f - k)
        value = nodes[k, i] * (one - w) + nodes[k + 1, i] * w
        scale = inv_sqrt2 / sigma_galvo[i]
        window = zero
        for j in range(window_a.shape[1]):
            a, b = window_a[i, j], window_b[i, j]
            if not b > a:
                continue
            xa, xb = (a - galvo) * scale, (b - galvo) * scale
            if abs(xa) >= erf_saturates and abs(xb) >= erf_saturates:
                if xa < 0 and xb > 0:
                    window += one
            else:                   # erf in double, as scipy's float32 erf (math.erf of a
                #                     float32 is erff here: a different rounding)
                window += half * (np.float32(math.erf(np.float64(xb)))
                                 - np.float32(math.erf(np.float64(xa))))
        out[i] = value * window
