"""Per-pixel viewing rays through the refractive tank wall (seed §3.4.2, Eq. 3.5).

For each target orientation α, the detected grid points (pixel ↔ known world point) give a
dense map T_α: pixel → world point, interpolated by a thin-plate spline (smooth, exact at
the grid points, reproduces any affine map; it follows refraction-distorted grids where a
homography cannot) inside the detected region only. A 3D line fitted per pixel through its
points T_α(u, v) of every orientation is the pixel's ray inside the tank: origin p(u, v) and
unit direction d(u, v), pointing away from the camera (+z).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import RBFInterpolator

from processing.calibration.errors import CalibrationError


@dataclass(frozen=True)
class RayField:
    """Per-pixel rays, arrays ``(V, U, 3)`` mm (NaN where uncalibrated).

    ``origin`` is the centroid of the pixel's target points (a point inside the calibrated
    volume), ``direction`` the unit direction (z component ≥ 0), ``residual_mm`` the RMS
    distance of those points from the fitted line (0 with two orientations), ``count`` how
    many orientations saw the pixel.
    """

    origin: np.ndarray
    direction: np.ndarray
    residual_mm: np.ndarray
    count: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.origin.shape[:2]

    @property
    def calibrated(self) -> np.ndarray:
        return np.isfinite(self.direction).all(axis=-1)


def region_mask(pixels: np.ndarray, shape: tuple[int, int], *,
                grid_shape: tuple[int, int] | None = None) -> np.ndarray:
    """Pixels inside the detected region, ``(V, U)`` bool.

    With ``grid_shape`` (rows, cols) and ``pixels`` in grid order, the region is the polygon
    through the grid's outer ring of points (follows concave, pincushion-distorted borders);
    otherwise the convex hull of the points.
    """
    pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    height, width = shape
    if grid_shape is not None:
        rows, cols = grid_shape
        if rows * cols != len(pixels):
            raise CalibrationError(f"grid_shape {grid_shape} does not match {len(pixels)} points")
        grid = pixels.reshape(rows, cols, 2)
        polygon = np.concatenate([grid[0, :], grid[1:, -1], grid[-1, -2::-1], grid[-2:0:-1, 0]])
    else:
        polygon = cv2.convexHull(pixels.astype(np.float32)).reshape(-1, 2)
    mask = np.zeros((height, width), np.uint8)
    shift = 4   # sub-pixel polygon vertices, 1/16 px
    cv2.fillPoly(mask, [np.round(polygon * (1 << shift)).astype(np.int32)], 1,
                 lineType=cv2.LINE_8, shift=shift)
    # fillPoly includes boundary pixels; keep only pixels whose centre is inside.
    inside = mask.astype(bool)
    candidates = np.argwhere(inside)
    if len(candidates):
        contour = polygon.astype(np.float32).reshape(-1, 1, 2)
        edge = cv2.erode(mask, np.ones((3, 3), np.uint8)) == 0
        for v, u in candidates[edge[inside]]:
            if cv2.pointPolygonTest(contour, (float(u), float(v)), False) < 0:
                inside[v, u] = False
    return inside


def target_map(pixels: np.ndarray, world: np.ndarray, shape: tuple[int, int], *,
               grid_shape: tuple[int, int] | None = None, smoothing: float = 0.0,
               chunk: int = 65536) -> np.ndarray:
    """Dense map T_α: pixel → world point ``(V, U, 3)`` mm, NaN outside the detected region.

    Parameters
    ----------
    pixels
        Detected grid points ``(N, 2)`` (u, v) px (or ``(rows, cols, 2)``).
    world
        Their world positions ``(N, 3)`` mm (same layout).
    shape
        Frame shape ``(V, U)``.
    grid_shape
        (rows, cols) when the points are an ordered grid: the region then follows its border.
    smoothing
        Thin-plate smoothing (0: interpolate exactly; > 0 for noisy detections).
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    world = np.asarray(world, dtype=np.float64)
    if pixels.ndim == 3 and grid_shape is None:
        grid_shape = pixels.shape[:2]
    pixels, world = pixels.reshape(-1, 2), world.reshape(-1, 3)
    if len(pixels) != len(world):
        raise CalibrationError(f"pixels ({len(pixels)}) and world ({len(world)}) points differ "
                               "in number")
    if len(pixels) < 6:
        raise CalibrationError(f"too few grid points for a target map: {len(pixels)}, need ≥ 6")
    if not (np.isfinite(pixels).all() and np.isfinite(world).all()):
        raise CalibrationError("pixels and world points must be finite")
    if len(shape) != 2 or min(shape) < 1:
        raise CalibrationError(f"shape must be (V, U), not {shape!r}")
    if smoothing < 0:
        raise CalibrationError(f"smoothing must be ≥ 0, not {smoothing!r}")
    mask = region_mask(pixels, shape, grid_shape=grid_shape)
    result = np.full((*shape, 3), np.nan)
    vv, uu = np.nonzero(mask)
    if len(vv) == 0:
        return result
    # Pixel coordinates scaled to ~unit size keep the spline system well conditioned.
    centre = pixels.mean(axis=0)
    scale = float(np.ptp(pixels, axis=0).max()) or 1.0
    spline = RBFInterpolator((pixels - centre) / scale, world, kernel="thin_plate_spline",
                             smoothing=smoothing, degree=1)
    query = (np.column_stack([uu, vv]).astype(np.float64) - centre) / scale
    values = np.empty((len(query), 3))
    for start in range(0, len(query), chunk):
        values[start:start + chunk] = spline(query[start:start + chunk])
    result[vv, uu] = values
    return result


def fit_pixel_rays(maps: Sequence[np.ndarray], *, min_orientations: int = 2,
                   min_extent_mm: float = 5.0) -> RayField:
    """Fit a 3D line per pixel through its world points of every orientation (Eq. 3.5).

    Parameters
    ----------
    maps
        Target maps T_α ``(V, U, 3)`` of each orientation (`target_map`), NaN outside.
    min_orientations
        Pixels seen in fewer orientations stay uncalibrated (NaN).
    min_extent_mm
        Pixels whose points span less than this along the line (e.g. where two target planes
        cross) stay uncalibrated: their direction would be undetermined.

    Notes
    -----
    Total least squares: the direction is the principal axis of the points' covariance
    (batched 3 × 3 eigen-decomposition), the origin their centroid.
    """
    if len(maps) < 2:
        raise CalibrationError(f"the target was seen at {len(maps)} orientation(s); viewing "
                               "rays need at least two (e.g. 0° and 180°)")
    if not min_extent_mm > 0:
        raise CalibrationError(f"min_extent_mm must be > 0, not {min_extent_mm!r}")
    if min_orientations < 2:
        raise CalibrationError(f"min_orientations must be ≥ 2, not {min_orientations!r}")
    stack = np.stack([np.asarray(m, dtype=np.float64) for m in maps])
    if stack.ndim != 4 or stack.shape[-1] != 3:
        raise CalibrationError(f"maps must be (V, U, 3) arrays of one shape, got {stack.shape}")
    valid = np.isfinite(stack).all(axis=-1)
    count = valid.sum(axis=0)
    ok = count >= min_orientations
    shape = stack.shape[1:3]
    origin = np.full((*shape, 3), np.nan)
    direction = np.full((*shape, 3), np.nan)
    residual = np.full(shape, np.nan)
    points = stack[:, ok]                              # (A, P, 3)
    weights = valid[:, ok].astype(np.float64)          # (A, P)
    points = np.where(weights[..., None] > 0, points, 0.0)
    n = weights.sum(axis=0)
    centroid = (weights[..., None] * points).sum(axis=0) / n[:, None]
    centred = (points - centroid) * weights[..., None]
    covariance = np.einsum("api,apj->pij", centred, centred) / n[:, None, None]
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)
    axis = eigenvectors[:, :, -1]
    axis *= np.where(axis[:, 2:3] < 0, -1.0, 1.0)
    perpendicular = np.clip(eigenvalues[:, 0] + eigenvalues[:, 1], 0, None)
    # Points spread along the line: the standard deviation along the axis is λ_max^½; two
    # points d apart have λ_max = d²/4, so the extent is ≈ 2·λ_max^½.
    short = 2 * np.sqrt(np.clip(eigenvalues[:, -1], 0, None)) < min_extent_mm
    axis[short] = np.nan
    centroid[short] = np.nan
    fit_residual = np.sqrt(perpendicular)
    fit_residual[short] = np.nan
    origin[ok] = centroid
    direction[ok] = axis
    residual[ok] = fit_residual
    count = np.where(np.isfinite(direction).all(axis=-1), count, 0)
    return RayField(origin, direction, residual, count)


def sample_bilinear(field_: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of a ``(V, U, C)`` field at sub-pixel (u, v); NaN outside or near NaN."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    height, width = field_.shape[:2]
    out = np.full((*u.shape, field_.shape[2]), np.nan)
    inside = (u >= 0) & (v >= 0) & (u <= width - 1) & (v <= height - 1)
    uu, vv = u[inside], v[inside]
    u0 = np.minimum(np.floor(uu).astype(np.int64), width - 2 if width > 1 else 0)
    v0 = np.minimum(np.floor(vv).astype(np.int64), height - 2 if height > 1 else 0)
    fu, fv = (uu - u0)[:, None], (vv - v0)[:, None]
    u1, v1 = np.minimum(u0 + 1, width - 1), np.minimum(v0 + 1, height - 1)
    out[inside] = ((1 - fv) * ((1 - fu) * field_[v0, u0] + fu * field_[v0, u1])
                   + fv * ((1 - fu) * field_[v1, u0] + fu * field_[v1, u1]))
    return out


def calibrated_volume(maps: Sequence[np.ndarray]) -> np.ndarray:
    """Bounding box ``(2, 3)`` (min, max corner, mm) of every target point of the maps T_α."""
    points = np.concatenate([np.asarray(m, dtype=np.float64).reshape(-1, 3) for m in maps])
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) == 0:
        raise CalibrationError("no calibrated pixel: the target was not detected in any view")
    return np.stack([points.min(axis=0), points.max(axis=0)])
