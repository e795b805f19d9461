"""Synthetic volume-mode data with analytic truth: a pinhole calibration with straight rays and
analytic sheets, and sweeps of analytic clear objects (signed distance functions) with needle
shadows of inclusions. For the volume pipeline's tests and ``ltstudio bench volume``.

Geometry as in the FIRS volume mode: camera at z = −``distance_mm`` looking along +z, image u
along +x, v along −y; the laser comes from +x (image right), so shadows run towards u = 0.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from processing.calibration.calibration_file import ScannerCalibration
from processing.calibration.rays import RayField
from processing.calibration.sheets import SPATIAL_TERMS, SheetModel

Distance = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def synthetic_volume_calibration(width: int, height: int, sheets: int, *,
                                 pixel_mm: float = 0.2, sheet_step_mm: float = 0.5,
                                 distance_mm: float = 400.0, tilt: float = 0.0,
                                 bow: float = 0.0, curve: float = 0.0,
                                 mode: str = "volume") -> ScannerCalibration:
    """A calibration of straight pinhole rays (``pixel_mm`` at z = 0) and sheets
    z = z0 + step·t + curve·t² + tilt·x + bow·y² centred on z = 0 (model eq3.4, T = 2)."""
    vv, uu = np.mgrid[0:height, 0:width].astype(np.float64)
    focal = distance_mm / pixel_mm
    direction = np.stack([(uu - (width - 1) / 2) / focal, -(vv - (height - 1) / 2) / focal,
                          np.ones_like(uu)], axis=-1)
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    camera = np.array([0.0, 0.0, -distance_mm])
    origin = camera + direction * ((distance_mm - 30.0) / direction[..., 2:3])
    rays = RayField(origin, direction, np.zeros((height, width)), np.full((height, width), 2))
    exponents = np.array(SPATIAL_TERMS["eq3.4"], np.int64)
    z0 = -0.5 * sheet_step_mm * (sheets - 1) - curve * ((sheets - 1) / 2) ** 2
    coefficients = np.zeros((len(exponents), 3))
    term = {tuple(e): i for i, e in enumerate(exponents.tolist())}
    coefficients[term[(0, 0)]] = [curve, sheet_step_mm, z0]
    coefficients[term[(1, 0)]] = [0.0, 0.0, tilt]
    coefficients[term[(0, 2)]] = [0.0, 0.0, bow]
    model = SheetModel(exponents, coefficients, "eq3.4-t2", 0.0)
    half = np.array([width * pixel_mm, height * pixel_mm, sheets * sheet_step_mm]) * 0.75
    bounds = np.array([-half, half])
    return ScannerCalibration(rays, model, bounds, {"mode": mode, "synthetic": True})


def sphere(centre: Sequence[float], radius: float) -> Distance:
    cx, cy, cz = centre
    return lambda x, y, z: np.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) - radius


def torus(centre: Sequence[float], major: float, minor: float) -> Distance:
    """A torus around an axis along z through ``centre`` (the camera looks through its hole)."""
    cx, cy, cz = centre
    return lambda x, y, z: np.sqrt((np.sqrt((x - cx) ** 2 + (y - cy) ** 2) - major) ** 2
                                   + (z - cz) ** 2) - minor


def rounded_box(centre: Sequence[float], half_extents: Sequence[float],
                radius: float) -> Distance:
    """A box of ``half_extents`` (x, y, z, mm) with edges rounded by ``radius`` (exact signed
    distance; fills a frame box the way a sphere does not — the benchmark's object)."""
    cx, cy, cz = centre
    hx, hy, hz = (float(h) - radius for h in half_extents)
    if min(hx, hy, hz) < 0:
        raise ValueError(f"radius {radius} exceeds a half extent of {tuple(half_extents)}")

    def distance(x, y, z):
        qx, qy, qz = np.abs(x - cx) - hx, np.abs(y - cy) - hy, np.abs(z - cz) - hz
        outside = np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2
                          + np.maximum(qz, 0) ** 2)
        return outside + np.minimum(np.maximum(np.maximum(qx, qy), qz), 0.0) - radius

    return distance


def _planar_sheets(calibration: ScannerCalibration) -> np.ndarray | None:
    """The t-polynomial of z when every sheet is a plane z = const (only the constant
    spatial term is non-zero, as `synthetic_volume_calibration` makes them by default)."""
    model = calibration.sheets
    constant = [i for i, e in enumerate(np.asarray(model.exponents).tolist())
                if tuple(e) == (0, 0)]
    others = np.delete(np.asarray(model.coefficients), constant, axis=0)
    if len(constant) != 1 or np.any(others != 0):
        return None
    return np.asarray(model.coefficients)[constant[0]]


def sheet_points(calibration: ScannerCalibration, t: float) -> np.ndarray:
    """World points ``(V, U, 3)`` where each pixel's ray meets sheet t (straight rays).

    Sheets that are planes z = const are met in closed form (what the general cubic of
    `triangulate` finds too, ~100× faster: the benchmark renders 1.1 G voxel sweeps)."""
    from processing.calibration.triangulation import triangulate

    rays = calibration.rays
    planar = _planar_sheets(calibration)
    if planar is not None:
        z = float(np.polyval(planar, t))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (z - rays.origin[..., 2]) / rays.direction[..., 2]
        return rays.origin + s[..., None] * rays.direction
    height, width = rays.shape
    vv, uu = np.mgrid[0:height, 0:width]
    return triangulate(rays, calibration.sheets, uu, vv, np.full(uu.shape, t))


def render_sweep(calibration: ScannerCalibration, distance: Distance, *,
                 inclusions: Sequence[tuple[Sequence[float], float]] = (),
                 level: float = 2000.0, falloff: float = 0.002, noise: float = 0.0,
                 sheets: int | None = None, seed: int = 0,
                 dtype=np.uint16, first: int = 0) -> np.ndarray:
    """A sweep ``(T, V, U)`` of a clear object given by its signed distance (mm, < 0 inside).

    The fluorescent liquid in the sheet is ``level`` counts (falling by ``falloff`` per
    sheet); a pixel on the object's edge is dark in proportion to the part of its footprint
    inside (linear in the signed distance over one pixel). Each inclusion (centre, radius mm)
    is dark and shadows everything on the far side from the laser (−x) within its radius of
    its fan ray (along x). ``first``: render sheets first … first + sheets − 1 only (the
    same frames as those of the whole sweep, noise apart: a sweep written range by range).
    """
    height, width = calibration.rays.shape
    total = sheets if sheets is not None else _sheet_count(calibration)
    rng = np.random.default_rng(seed + first)
    frames = np.zeros((total, height, width), dtype)
    # a pixel's footprint (mm) on sheet 0, whichever range is rendered
    start = sheet_points(calibration, 0.0)
    focal_mm = float(np.nanmedian(np.linalg.norm(start[:, 1:] - start[:, :-1], axis=-1)))
    for index in range(total):
        t = first + index
        points = sheet_points(calibration, float(t))
        x, y, z = points[..., 0], points[..., 1], points[..., 2]
        cover = np.clip(0.5 - distance(x, y, z) / focal_mm, 0.0, 1.0)
        for (px, py, pz), radius in inclusions:
            off = np.hypot(y - py, z - pz)
            cover = np.maximum(cover, np.clip(0.5 - (off - radius) / focal_mm, 0, 1)
                               * (x <= px + radius))
        image = level * (1.0 - falloff * t) * (1.0 - cover)
        if noise:
            image = image + rng.normal(0.0, noise, image.shape)
        info = np.iinfo(dtype) if np.dtype(dtype).kind in "iu" else None
        if info is not None:
            image = np.clip(np.rint(image), info.min, info.max)
        frames[index] = np.nan_to_num(image).astype(dtype)
    return frames


def _sheet_count(calibration: ScannerCalibration) -> int:
    return int(calibration.metadata.get("sheets", 0)) or 64
