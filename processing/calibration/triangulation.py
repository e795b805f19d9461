"""Triangulation (seed §3.4.3): intersect pixel rays with the curved sheet z = f(x, y, t).

Substituting the ray x = p + s·d (Eq. 3.5) into f(x, y, t) − z = 0 (Eq. 3.6) gives a
polynomial of degree ≤ 3 in s per pixel. Its real roots are found in closed form for all
pixels at once; the point inside the reconstruction volume is kept (the one nearest the
ray origin if several are), NaN where there is none.
"""
from __future__ import annotations

import functools
import os
import threading
from math import comb

import numpy as np

from processing.calibration.errors import CalibrationError
from processing.calibration.rays import RayField, sample_bilinear
from processing.calibration.sheets import SheetModel
from processing.compiled import LazyKernel

#: The compiled per-pixel fast path (`_triangulation_kernels`), or None without numba (or
#: with ``LTSTUDIO_TRIANGULATION=numpy``).
_newton_kernel = LazyKernel("processing.calibration._triangulation_kernels", "newton_frame",
                            "LTSTUDIO_TRIANGULATION", "triangulation")


@functools.cache
def _workers() -> int:
    """CPUs this process may run on (one part of a frame each)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def warm_up() -> float:
    """Compile (or load from numba's cache) the compiled fast path; seconds taken (0 without
    numba). The studio calls this on a background thread at start."""
    import time

    started = time.perf_counter()
    kernel = _newton_kernel()
    if kernel is None:
        return 0.0
    kernel(np.zeros((4, 1, 1)), np.zeros(1), np.zeros((1, 3)), np.ones((1, 3)), np.zeros(3),
           np.ones(3), True, 1.0, 1.0, 1.0, np.empty((1, 3)), np.empty(1, bool), 0, 1)
    return time.perf_counter() - started


def _binomial_powers(p: np.ndarray, d: np.ndarray, degree: int) -> list[np.ndarray]:
    """Coefficients (ascending in s) of (p + s d)^k for k = 0…degree, each ``(k + 1, N)``."""
    powers = [np.ones((1, len(p)))]
    for k in range(1, degree + 1):
        powers.append(np.stack([comb(k, j) * p ** (k - j) * d ** j for j in range(k + 1)]))
    return powers


def _spatial_expansion(model: SheetModel, origin: np.ndarray,
                       direction: np.ndarray) -> np.ndarray:
    """G ``(terms, 4, N)``: coefficient of s^j in x^ix · y^iy along each ray."""
    if model.ray_degree > 3:
        raise CalibrationError(f"sheet model {model.name} has degree {model.ray_degree} along "
                               "a ray; triangulation supports ≤ 3")
    px, py = origin[:, 0], origin[:, 1]
    dx, dy = direction[:, 0], direction[:, 1]
    xs = _binomial_powers(px, dx, int(model.exponents[:, 0].max()))
    ys = _binomial_powers(py, dy, int(model.exponents[:, 1].max()))
    expansion = np.zeros((len(model.exponents), 4, len(px)))
    for i, (ix, iy) in enumerate(model.exponents):
        for j, x_c in enumerate(xs[ix]):
            for k, y_c in enumerate(ys[iy]):
                expansion[i, j + k] += x_c * y_c
    return expansion


def ray_polynomial_table(model: SheetModel, origin: np.ndarray,
                         direction: np.ndarray) -> np.ndarray:
    """Per-ray coefficients ``(4, T + 1, N)`` of f(p + s d, t) − (p_z + s d_z).

    Entry ``[j, k]`` multiplies s^j · t^(T − k); with them a frame of sheet indices costs one
    Horner step in t per coefficient.
    """
    table = np.einsum("ik,ijn->jkn", model.coefficients,
                      _spatial_expansion(model, origin, direction))
    table[0, -1] -= origin[:, 2]
    table[1, -1] -= direction[:, 2]
    return table


def ray_polynomial(model: SheetModel, origin: np.ndarray, direction: np.ndarray,
                   t: np.ndarray) -> np.ndarray:
    """Coefficients ``(4, N)``, ascending in s, of f(p + s d, t) − (p_z + s d_z)."""
    return _horner_in_t(ray_polynomial_table(model, origin, direction), t)


def _horner_in_t(table: np.ndarray, t: np.ndarray) -> np.ndarray:
    poly = table[:, 0].copy()
    for k in range(1, table.shape[1]):
        poly *= t
        poly += table[:, k]
    return poly


def real_cubic_roots(c0, c1, c2, c3, *, scale: float = 1.0) -> np.ndarray:
    """Real roots ``(3, N)`` of c0 + c1 s + c2 s² + c3 s³ (NaN for missing/complex ones).

    ``scale`` is the size of the s of interest: where the cubic (quadratic) term is
    negligible over |s| ≤ scale the polynomial is solved as a quadratic (linear) one, so a
    vanishing leading coefficient gives no spurious huge roots. Roots are polished by two
    Newton steps on the full cubic.
    """
    c0, c1, c2, c3 = (np.asarray(c, dtype=np.float64) for c in (c0, c1, c2, c3))
    size = np.abs(c0) + np.abs(c1) * scale + np.abs(c2) * scale ** 2 + np.abs(c3) * scale ** 3
    size = np.where(size > 0, size, 1.0)
    # The roots do not change when the polynomial is divided by its size; the arithmetic below
    # then neither underflows for tiny coefficients nor overflows for large ones.
    c0, c1, c2, c3 = c0 / size, c1 / size, c2 / size, c3 / size
    size = np.ones_like(size)
    eps = 1e-12
    cubic = np.abs(c3) * scale ** 3 > eps * size
    quadratic = ~cubic & (np.abs(c2) * scale ** 2 > eps * size)
    linear = ~cubic & ~quadratic & (np.abs(c1) * scale > eps * size)
    roots = np.full((3, c0.size), np.nan)
    with np.errstate(all="ignore"):
        # Cubic: depressed form s = y − b/3, y³ + p y + q = 0.
        a3 = np.where(cubic, c3, 1.0)
        b, c, d = c2 / a3, c1 / a3, c0 / a3
        p = c - b * b / 3
        q = 2 * b ** 3 / 27 - b * c / 3 + d
        disc = (q / 2) ** 2 + (p / 3) ** 3
        shift = -b / 3
        one = disc > 0
        sq = np.sqrt(np.where(one, disc, 0.0))
        y1 = np.cbrt(-q / 2 + sq) + np.cbrt(-q / 2 - sq)
        r = np.sqrt(np.where(one, 1.0, -p / 3))
        arg = np.clip(np.where(one, 0.0, (3 * q) / (2 * p * r + (r == 0))) , -1, 1)
        theta = np.arccos(arg) / 3
        three = [2 * r * np.cos(theta - 2 * np.pi * k / 3) for k in range(3)]
        for k in range(3):
            value = np.where(one, y1 if k == 0 else np.nan, three[k]) + shift
            roots[k] = np.where(cubic, value, np.nan)
        # Where one root dominates, the others lose their digits to cancellation against the
        # shift: keep the largest real root (accurate) and take the other two from the
        # quadratic left by dividing it out. Dividing out a root is stable backwards (from c0)
        # when it is the largest root of all, forwards (from c3) when the smallest; with one
        # real root r and a complex pair of modulus m, |r| ≥ m exactly when |c3 r³| ≥ |c0|.
        size_k = np.where(np.isfinite(roots), np.abs(roots), -1.0)
        r = np.take_along_axis(roots, size_k.argmax(axis=0)[None], axis=0)[0]
        r = _newton_polish(r, c0, c1, c2, c3, scale=np.inf)
        backward = cubic & (r != 0) & (np.abs(c3 * r ** 3) >= np.abs(c0))
        r_safe = np.where(backward, r, 1.0)
        e1_forward = c2 + c3 * r
        e0 = np.where(backward, -c0 / r_safe, c1 + e1_forward * r)
        e1 = np.where(backward, (e0 - c1) / r_safe, e1_forward)
        rest = _stable_quadratic_roots(a3, e1, e0, cubic)
        roots = np.stack([np.where(cubic, r, np.nan), rest[0], rest[1]])
        # Quadratic and linear.
        quadratic_roots = _stable_quadratic_roots(np.where(quadratic, c2, 1.0), c1, c0,
                                                  quadratic)
        roots[0] = np.where(quadratic, quadratic_roots[0], roots[0])
        roots[1] = np.where(quadratic, quadratic_roots[1], roots[1])
        roots[0] = np.where(linear, -c0 / np.where(linear, c1, 1.0), roots[0])
        roots = _newton_polish(roots, c0, c1, c2, c3, scale=scale)
    return roots


def _stable_quadratic_roots(a, b, c, where) -> np.ndarray:
    """Real roots ``(2, N)`` of a s² + b s + c where ``where`` (NaN elsewhere and for complex
    ones), in the form without cancellation."""
    disc = b * b - 4 * a * c
    real = where & (disc >= 0)
    qq = -0.5 * (b + np.copysign(np.sqrt(np.where(real, disc, 0.0)), b))
    first = np.where(real, qq / a, np.nan)
    second = np.where(real & (qq != 0), c / np.where(qq != 0, qq, 1.0), np.nan)
    return np.stack([first, second])


def _newton_polish(roots, c0, c1, c2, c3, *, scale: float) -> np.ndarray:
    """Two Newton steps on the cubic, each no longer than ``scale`` and kept only where it
    lowers |p| (near a double root the slope vanishes and a step can jump far from any root)."""
    for _ in range(2):
        value = ((c3 * roots + c2) * roots + c1) * roots + c0
        slope = (3 * c3 * roots + 2 * c2) * roots + c1
        step = np.where(slope != 0, value / np.where(slope != 0, slope, 1.0), 0.0)
        polished = roots - np.where(np.abs(step) < scale, step, 0.0)
        lower = np.abs(((c3 * polished + c2) * polished + c1) * polished + c0) <= np.abs(value)
        roots = np.where(lower, polished, roots)
    return roots


def triangulate_rays(origin: np.ndarray, direction: np.ndarray, t: np.ndarray,
                     model: SheetModel, *, volume: np.ndarray | None = None,
                     chunk: int = 16384) -> np.ndarray:
    """Intersect rays ``(N, 3)`` with sheets t ``(N,)``: points ``(N, 3)``, NaN where none.

    ``volume`` ``(2, 3)`` (min, max corner, mm) bounds the accepted points; without it the
    root nearest each origin is kept.
    """
    origin = np.asarray(origin, dtype=np.float64).reshape(-1, 3)
    direction = np.asarray(direction, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(t, dtype=np.float64).ravel()
    if not (len(origin) == len(direction) == len(t)):
        raise CalibrationError(f"origin ({len(origin)}), direction ({len(direction)}) and t "
                               f"({len(t)}) differ in length")
    if volume is not None:
        volume = np.asarray(volume, dtype=np.float64)
        if volume.shape != (2, 3) or not (volume[1] > volume[0]).all():
            raise CalibrationError(f"volume must be (2, 3) min/max corners with max > min, "
                                   f"not {volume.tolist()}")
        scale = float(np.linalg.norm(volume[1] - volume[0]))
    else:
        scale = 1000.0
    result = np.full((len(t), 3), np.nan)
    for start in range(0, len(t), chunk):   # cache-sized chunks: several times faster
        part = slice(start, start + chunk)
        result[part] = _triangulate_chunk(origin[part], direction[part], t[part], model,
                                          volume, scale)
    return result


def _triangulate_chunk(origin, direction, t, model, volume, scale) -> np.ndarray:
    good = np.isfinite(origin).all(axis=1) & np.isfinite(direction).all(axis=1) & np.isfinite(t)
    result = np.full((len(t), 3), np.nan)
    if good.any():
        o, d = origin[good], direction[good]
        table = ray_polynomial_table(model, o, d)
        result[good] = solve_ray_polynomials(_horner_in_t(table, t[good]), o, d, volume, scale)
    return result


def solve_ray_polynomials(poly: np.ndarray, origin: np.ndarray, direction: np.ndarray,
                          volume: np.ndarray | None, scale: float) -> np.ndarray:
    """Points ``(N, 3)`` where each ray's polynomial ``poly`` ``(4, N)`` vanishes in ``volume``.

    Fast path: Newton from the linear term's root (the sheets are nearly planar, so this is
    the physical root) converges in two steps for almost every ray, in two more for most of
    the others; rays where it does not converge or leaves the volume get every real root in
    closed form (`real_cubic_roots`), and the one inside the volume nearest the origin.
    """
    c0, c1, c2, c3 = poly
    with np.errstate(all="ignore"):
        s = -c0 / c1
        for _ in range(2):
            value = ((c3 * s + c2) * s + c1) * s + c0
            s -= value / ((3 * c3 * s + 2 * c2) * s + c1)
        value = ((c3 * s + c2) * s + c1) * s + c0
        size = np.abs(c0) + np.abs(c1) * scale + np.abs(c2) * scale ** 2 \
            + np.abs(c3) * scale ** 3
        points = origin + s[:, None] * direction
        done = np.isfinite(s) & (np.abs(value) <= 1e-10 * size) & (np.abs(s) <= 2 * scale)
    if volume is not None:
        done &= ((points >= volume[0]) & (points <= volume[1])).all(axis=1)
    rest = np.flatnonzero(~done)
    if len(rest):   # two more Newton steps where two were not enough (stronger curvature)
        c0, c1, c2, c3 = poly[:, rest]
        s_more = s[rest]
        with np.errstate(all="ignore"):
            for _ in range(2):
                value = ((c3 * s_more + c2) * s_more + c1) * s_more + c0
                s_more -= value / ((3 * c3 * s_more + 2 * c2) * s_more + c1)
            value = ((c3 * s_more + c2) * s_more + c1) * s_more + c0
            more = origin[rest] + s_more[:, None] * direction[rest]
            good = np.isfinite(s_more) & (np.abs(value) <= 1e-10 * size[rest]) \
                & (np.abs(s_more) <= 2 * scale)
        if volume is not None:
            good &= ((more >= volume[0]) & (more <= volume[1])).all(axis=1)
        points[rest[good]] = more[good]
        rest = rest[~good]
    if len(rest):
        points[rest] = _closed_form_points(poly[:, rest], origin[rest], direction[rest],
                                           volume, scale)
    return points


def _closed_form_points(poly, origin, direction, volume, scale) -> np.ndarray:
    roots = real_cubic_roots(*poly, scale=scale)                   # (3, N)
    points = origin[None] + roots[..., None] * direction[None]     # (3, N, 3)
    accept = np.isfinite(roots)
    if volume is not None:
        accept &= ((points >= volume[0]) & (points <= volume[1])).all(axis=-1)
    distance = np.where(accept, np.abs(roots), np.inf)
    best = np.argmin(distance, axis=0)
    columns = np.arange(roots.shape[1])
    chosen = points[best, columns]
    chosen[~np.isfinite(distance[best, columns])] = np.nan
    return chosen


def triangulate(rays: RayField, model: SheetModel, u, v, t, *,
                volume: np.ndarray | None = None) -> np.ndarray:
    """World points ``(…, 3)`` of pixels (u, v) lit by sheet t (any matching shapes).

    Integer (u, v) use the pixel's ray; fractional ones interpolate origin and direction
    bilinearly. NaN outside the calibrated pixels, outside the frame or without a root in
    ``volume``.
    """
    u, v, t = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (u, v, t)))
    shape = u.shape
    u, v, t = u.ravel(), v.ravel(), t.ravel()
    height, width = rays.shape
    if np.all(u == np.round(u)) and np.all(v == np.round(v)):
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        iu = np.where(inside, u, 0).astype(np.int64)
        iv = np.where(inside, v, 0).astype(np.int64)
        origin = rays.origin[iv, iu]
        direction = rays.direction[iv, iu]
        origin[~inside] = np.nan
    else:
        origin = sample_bilinear(rays.origin, u, v)
        direction = sample_bilinear(rays.direction, u, v)
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return triangulate_rays(origin, direction, t, model, volume=volume).reshape(*shape, 3)


class FrameTriangulator:
    """Triangulates whole frames of sheet indices t(v, u) for one calibration.

    The per-pixel polynomial table (`ray_polynomial_table`) is computed once (4 · (T + 1)
    float64 per calibrated pixel: 118 MB at 1280 × 960 for the thesis model); each frame then
    costs a Horner step in t and a few Newton steps per pixel.

    Parameters
    ----------
    rays
        The calibration's rays.
    model
        The sheet model.
    volume
        ``(2, 3)`` min/max corners (mm) of the reconstruction volume.
    compiled
        Use the compiled per-pixel fast path when numba is installed (the same arithmetic
        as the numpy path, on all CPUs); False: numpy only.
    """

    def __init__(self, rays: RayField, model: SheetModel, volume: np.ndarray | None = None,
                 *, chunk: int = 16384, compiled: bool = True):
        self.shape = rays.shape
        self.volume = None if volume is None else np.asarray(volume, dtype=np.float64)
        if self.volume is not None and (self.volume.shape != (2, 3)
                                        or not (self.volume[1] > self.volume[0]).all()):
            raise CalibrationError(f"volume must be (2, 3) min/max corners with max > min, "
                                   f"not {self.volume.tolist()}")
        self.scale = (float(np.linalg.norm(self.volume[1] - self.volume[0]))
                      if self.volume is not None else 1000.0)
        self.chunk = chunk
        self.compiled = compiled
        calibrated = rays.calibrated.ravel()
        self.pixels = np.flatnonzero(calibrated)
        self.origin = np.ascontiguousarray(rays.origin.reshape(-1, 3)[self.pixels],
                                           dtype=np.float64)
        self.direction = np.ascontiguousarray(rays.direction.reshape(-1, 3)[self.pixels],
                                              dtype=np.float64)
        self.table = np.concatenate(
            [ray_polynomial_table(model, self.origin[i:i + chunk], self.direction[i:i + chunk])
             for i in range(0, len(self.pixels), chunk)], axis=2) if len(self.pixels) else \
            np.zeros((4, model.t_degree + 1, 0))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Points ``(V, U, 3)`` for sheet indices ``t`` ``(V, U)`` (NaN: no detection)."""
        t = np.asarray(t, dtype=np.float64)
        if t.shape != self.shape:
            raise CalibrationError(f"t has shape {t.shape}, the calibration is {self.shape}")
        every = len(self.pixels) == t.size           # every pixel calibrated: in order
        t_flat = np.ascontiguousarray(t.reshape(-1)) if every else t.reshape(-1)[self.pixels]
        if self.compiled and _newton_kernel() is not None:
            points = self._compiled_points(t_flat)
            if every:
                return points.reshape(*self.shape, 3)
            out = np.full((t.size, 3), np.nan)
            out[self.pixels] = points
            return out.reshape(*self.shape, 3)

        out = np.full((t.size, 3), np.nan)
        lit = np.flatnonzero(np.isfinite(t_flat))
        for start in range(0, len(lit), self.chunk):
            idx = lit[start:start + self.chunk]
            poly = _horner_in_t(self.table[:, :, idx], t_flat[idx])
            out[self.pixels[idx]] = solve_ray_polynomials(poly, self.origin[idx],
                                                          self.direction[idx], self.volume,
                                                          self.scale)
        return out.reshape(*self.shape, 3)

    def _compiled_points(self, t_flat: np.ndarray) -> np.ndarray:
        """Points of the calibrated pixels: the compiled Newton fast path on all threads,
        the numpy closed form for the pixels it does not accept (as `solve_ray_polynomials`)."""
        kernel = _newton_kernel()
        count = len(t_flat)
        points = np.empty((count, 3))
        accepted = np.empty(count, bool)
        has_volume = self.volume is not None
        lo, hi = (self.volume[0], self.volume[1]) if has_volume else (np.zeros(3), np.zeros(3))
        args = (self.table, t_flat, self.origin, self.direction, lo, hi, has_volume,
                self.scale, self.scale ** 2, self.scale ** 3, points, accepted)
        parts = _workers() if count >= 65536 else 1
        bounds = np.linspace(0, count, parts + 1).astype(np.int64)
        # The kernel releases the GIL: one part per CPU, the last on this thread (threads
        # live for one call, ~0.1 ms, so a triangulator owns nothing to close).
        helpers = [threading.Thread(target=kernel, args=(*args, int(a), int(b)),
                                    name="triangulate")
                   for a, b in zip(bounds[:-2], bounds[1:-1])]
        for helper in helpers:
            helper.start()
        kernel(*args, int(bounds[-2]), int(bounds[-1]))
        for helper in helpers:
            helper.join()
        rest = np.flatnonzero(~accepted)
        if len(rest):
            poly = _horner_in_t(self.table[:, :, rest], t_flat[rest])
            points[rest] = _closed_form_points(poly, self.origin[rest], self.direction[rest],
                                               self.volume, self.scale)
        return points
