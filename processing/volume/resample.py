"""Step 5 of the volume pipeline: space-time ``(t, v, u)`` → world voxels ``(z, y, x)``.

For each voxel centre X the pixel (u, v) whose ray passes through X and the sheet t with
f(x, y, t) = z. The ray field is inverted as a fitted projection (DLT, 3×4) plus a smooth
correction computed exactly (Newton on the interpolated rays) on a coarse lattice of the grid
and interpolated between lattice points; t is interpolated from the lattice too and refined
by one Newton step on the sheet polynomial per voxel.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from processing.calibration.calibration_file import ScannerCalibration
from processing.calibration.rays import RayField, sample_bilinear
from processing.calibration.triangulation import triangulate
from processing.volume.params import VolumeError


@dataclass(frozen=True)
class WorldGrid:
    """A voxel grid: ``origin_mm`` (x, y, z) of voxel [0, 0, 0]'s centre, ``shape`` (z, y, x)."""

    origin_mm: tuple[float, float, float]
    voxel_mm: float
    shape: tuple[int, int, int]

    def axis(self, index: int) -> np.ndarray:
        """World coordinates of the voxel centres along x (0), y (1) or z (2)."""
        count = self.shape[2 - index]
        return self.origin_mm[index] + self.voxel_mm * np.arange(count)


def grid_for_box(calibration: ScannerCalibration, t: tuple[float, float],
                 v: tuple[float, float], u: tuple[float, float], voxel_mm: float,
                 margin_voxels: int, name: str = "the object") -> WorldGrid:
    """The grid covering the space-time box (t, v, u ranges, inclusive) plus a margin, inside
    the calibrated volume; `VolumeError` when the object's box leaves that volume."""
    us = np.linspace(u[0], u[1], 9)
    vs = np.linspace(v[0], v[1], 9)
    ts = np.linspace(t[0], t[1], 9)
    uu, vv, tt = np.meshgrid(us, vs, ts, indexing="ij")
    points = triangulate(calibration.rays, calibration.sheets, uu, vv, tt).reshape(-1, 3)
    if not np.isfinite(points).all():
        raise VolumeError(f"{name}: part of it is outside the calibrated pixels or sheets "
                          "(larger than the calibrated volume)")
    low, high = points.min(axis=0), points.max(axis=0)
    bounds = np.asarray(calibration.volume_bounds_mm, np.float64)
    if (low < bounds[0]).any() or (high > bounds[1]).any():
        raise VolumeError(f"{name}: its box {np.round(low, 2).tolist()} … "
                          f"{np.round(high, 2).tolist()} mm leaves the calibrated volume "
                          f"{np.round(bounds[0], 2).tolist()} … {np.round(bounds[1], 2).tolist()}"
                          " mm (object larger than the calibrated volume)")
    low = np.maximum(low - margin_voxels * voxel_mm, bounds[0])
    high = np.minimum(high + margin_voxels * voxel_mm, bounds[1])
    counts = np.floor((high - low) / voxel_mm).astype(int) + 1
    return WorldGrid(tuple(float(c) for c in low), float(voxel_mm),
                     (int(counts[2]), int(counts[1]), int(counts[0])))


def fit_projection(calibration: ScannerCalibration, z_range: tuple[float, float],
                   stride: int = 8) -> np.ndarray:
    """A 3×4 projection (DLT) approximating the ray field between the planes ``z_range``."""
    rays = calibration.rays
    height, width = rays.shape
    vv, uu = np.mgrid[0:height:stride, 0:width:stride]
    origin, direction = rays.origin[vv, uu], rays.direction[vv, uu]
    good = np.isfinite(origin).all(-1) & np.isfinite(direction).all(-1) \
        & (np.abs(direction[..., 2]) > 1e-9)
    if good.sum() < 6:
        raise VolumeError("calibration: too few calibrated rays to invert the ray field")
    rows, pixels = [], []
    for z in z_range:
        s = (z - origin[good][:, 2]) / direction[good][:, 2]
        rows.append(origin[good] + s[:, None] * direction[good])
        pixels.append(np.column_stack([uu[good], vv[good]]).astype(np.float64))
    world, pixel = np.concatenate(rows), np.concatenate(pixels)
    mean, scale = world.mean(axis=0), world.std() or 1.0
    xn = (world - mean) / scale
    pmean, pscale = pixel.mean(axis=0), pixel.std() or 1.0
    pn = (pixel - pmean) / pscale
    ones, zeros = np.ones((len(xn), 1)), np.zeros((len(xn), 4))
    homogeneous = np.hstack([xn, ones])
    a = np.vstack([np.hstack([homogeneous, zeros, -pn[:, :1] * homogeneous]),
                   np.hstack([zeros, homogeneous, -pn[:, 1:] * homogeneous])])
    _, _, vt = np.linalg.svd(a, full_matrices=False)
    p = vt[-1].reshape(3, 4)
    t_world = np.eye(4)
    t_world[:3, :3] /= scale
    t_world[:3, 3] = -mean / scale
    t_pixel = np.array([[pscale, 0, pmean[0]], [0, pscale, pmean[1]], [0, 0, 1.0]])
    return t_pixel @ p @ t_world


def project(p: np.ndarray, x, y, z) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of world points under projection ``p``."""
    w = p[2, 0] * x + p[2, 1] * y + p[2, 2] * z + p[2, 3]
    return ((p[0, 0] * x + p[0, 1] * y + p[0, 2] * z + p[0, 3]) / w,
            (p[1, 0] * x + p[1, 1] * y + p[1, 2] * z + p[1, 3]) / w)


def invert_rays(calibration: ScannerCalibration, points: np.ndarray, start: np.ndarray,
                iterations: int = 8) -> np.ndarray:
    """(u, v) ``(N, 2)`` whose interpolated ray passes through ``points`` (N, 3), by Newton
    from ``start``; NaN where the ray field does not reach (uncalibrated, outside)."""
    rays = calibration.rays
    height, width = rays.shape
    uv = np.array(start, np.float64)
    z = points[:, 2]

    def at(uv):
        u = np.clip(uv[:, 0], 0, width - 1)
        v = np.clip(uv[:, 1], 0, height - 1)
        o = sample_bilinear(rays.origin, u, v)
        d = sample_bilinear(rays.direction, u, v)
        # a ray parallel to the plane z (or an uncalibrated one, NaN) reaches no point there
        dz = d[:, 2]
        crosses = np.isfinite(dz) & (dz != 0)
        s = np.full(len(dz), np.nan)
        np.divide(z - o[:, 2], dz, out=s, where=crosses)
        return o[:, :2] + s[:, None] * d[:, :2]

    step = 0.25
    for _ in range(iterations):
        q = at(uv)
        qu = (at(uv + [step, 0]) - at(uv - [step, 0])) / (2 * step)
        qv = (at(uv + [0, step]) - at(uv - [0, step])) / (2 * step)
        r = points[:, :2] - q
        det = qu[:, 0] * qv[:, 1] - qv[:, 0] * qu[:, 1]
        # a singular Jacobian (uv clipped at the image edge: the ray field stops changing
        # along that axis, or NaN rays) leaves no Newton step: that point fails (NaN)
        solvable = np.isfinite(det) & (det != 0) & np.isfinite(r).all(axis=1)
        du = np.full(len(det), np.nan)
        dv = np.full(len(det), np.nan)
        np.divide(r[:, 0] * qv[:, 1] - qv[:, 0] * r[:, 1], det, out=du, where=solvable)
        np.divide(qu[:, 0] * r[:, 1] - r[:, 0] * qu[:, 1], det, out=dv, where=solvable)
        uv[:, 0] += du
        uv[:, 1] += dv
    outside = (uv[:, 0] < 0) | (uv[:, 0] > width - 1) | (uv[:, 1] < 0) | (uv[:, 1] > height - 1)
    uv[outside | ~np.isfinite(uv).all(axis=1)] = np.nan
    return uv


def _column_coefficients(calibration: ScannerCalibration, x: np.ndarray,
                         y: np.ndarray) -> np.ndarray:
    """c_k(x, y) of z = Σ_k c_k t^(T−k) for each column (broadcast x, y), ``(T+1, …)``."""
    model = calibration.sheets
    x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
    columns = np.zeros((model.coefficients.shape[1], *x.shape))
    for (ix, iy), b in zip(model.exponents, model.coefficients):
        monomial = x ** ix * y ** iy
        columns += b.reshape(-1, *([1] * x.ndim)) * monomial
    return columns


def _newton_t(columns: np.ndarray, z, t, iterations: int) -> np.ndarray:
    for _ in range(iterations):
        f = np.zeros_like(t)
        df = np.zeros_like(t)
        for c in columns:
            df = df * t + f
            f = f * t + c
        with np.errstate(divide="ignore", invalid="ignore"):
            t = t - (f - z) / df
    return t


def solve_sheet_t(calibration: ScannerCalibration, points: np.ndarray, t_range: tuple[float, float],
                  iterations: int = 30) -> np.ndarray:
    """Sheet index t with f(x, y, t) = z for each point (N, 3) (Newton from the sweep's
    middle, NaN where it does not converge)."""
    columns = _column_coefficients(calibration, points[:, 0], points[:, 1])
    t = np.full(len(points), 0.5 * (t_range[0] + t_range[1]))
    t = _newton_t(columns, points[:, 2], t, iterations)
    check = _newton_t(columns, points[:, 2], t, 1)
    t[~(np.abs(check - t) < 1e-6)] = np.nan
    return t


class GridMapping:
    """Per-voxel (t, v, u) of a `WorldGrid`, slab by slab in z (see module docstring)."""

    def __init__(self, calibration: ScannerCalibration, grid: WorldGrid, lattice_voxels: int,
                 t_range: tuple[float, float]):
        self.calibration, self.grid = calibration, grid
        nz, ny, nx = grid.shape
        self.x, self.y, self.z = grid.axis(0), grid.axis(1), grid.axis(2)
        self.projection = fit_projection(calibration, (self.z[0], self.z[-1]))
        self.lattice = [np.unique(np.linspace(0, n - 1, max(2, -(-(n - 1) // lattice_voxels) + 1)))
                        for n in (nz, ny, nx)]
        lz, ly, lx = (grid.axis(2 - i)[0] + grid.voxel_mm * self.lattice[i] for i in range(3))
        zz, yy, xx = np.meshgrid(lz, ly, lx, indexing="ij")
        points = np.column_stack([xx.ravel(), yy.ravel(), zz.ravel()])
        pu, pv = project(self.projection, points[:, 0], points[:, 1], points[:, 2])
        exact = invert_rays(calibration, points, np.column_stack([pu, pv]))
        t = solve_sheet_t(calibration, points, t_range)
        shape = zz.shape
        # corrections where the inversion failed: the nearest good lattice value (those
        # voxels fall outside the calibrated pixels anyway and sample nothing)
        fields = [exact[:, 0] - pu, exact[:, 1] - pv, t]
        self.fields = []
        for values in fields:
            values = values.reshape(shape)
            bad = ~np.isfinite(values)
            if bad.all():
                raise VolumeError("calibration: the grid lies outside the calibrated rays")
            if bad.any():
                index = ndimage.distance_transform_edt(bad, return_distances=False,
                                                       return_indices=True)
                values = values[tuple(index)]
            self.fields.append(values)
        self.max_correction_px = float(np.nanmax(np.abs(np.concatenate(fields[:2]))))
        self._wy = _weights(ny, self.lattice[1])
        self._wx = _weights(nx, self.lattice[2])
        self._planes: dict[int, list[np.ndarray]] = {}
        self.columns = _column_coefficients(calibration, self.x[None, :], self.y[:, None])
        xy_u = self.projection
        self._num_u = xy_u[0, 0] * self.x[None] + xy_u[0, 1] * self.y[:, None] + xy_u[0, 3]
        self._num_v = xy_u[1, 0] * self.x[None] + xy_u[1, 1] * self.y[:, None] + xy_u[1, 3]
        self._den = xy_u[2, 0] * self.x[None] + xy_u[2, 1] * self.y[:, None] + xy_u[2, 3]

    def _plane(self, index: int) -> list[np.ndarray]:
        if index not in self._planes:
            if len(self._planes) > 4:
                self._planes.pop(min(self._planes))
            self._planes[index] = [(self._wy @ f[index] @ self._wx.T).astype(np.float32)
                                   for f in self.fields]
        return self._planes[index]

    def coordinates(self, k: int) -> np.ndarray:
        """(t, v, u) of the voxels of z-slice ``k``, ``(3, ny, nx)`` float32."""
        lattice = self.lattice[0]
        j = int(np.clip(np.searchsorted(lattice, k, side="right") - 1, 0, len(lattice) - 2))
        w = (k - lattice[j]) / (lattice[j + 1] - lattice[j])
        a, b = self._plane(j), self._plane(j + 1)
        du, dv, t = ((1 - w) * a[i] + w * b[i] for i in range(3))
        z = self.z[k]
        p = self.projection
        den = self._den + p[2, 2] * z
        u = (self._num_u + p[0, 2] * z) / den + du
        v = (self._num_v + p[1, 2] * z) / den + dv
        t = _newton_t(self.columns, z, t.astype(np.float64), 1)
        return np.stack([t, v, u]).astype(np.float32)


def _weights(count: int, lattice: np.ndarray) -> np.ndarray:
    """Linear-interpolation matrix ``(count, len(lattice))`` from lattice to all indices."""
    index = np.arange(count, dtype=np.float64)
    j = np.clip(np.searchsorted(lattice, index, side="right") - 1, 0, len(lattice) - 2)
    w = (index - lattice[j]) / (lattice[j + 1] - lattice[j])
    matrix = np.zeros((count, len(lattice)))
    matrix[np.arange(count), j] = 1 - w
    matrix[np.arange(count), j + 1] += w
    return matrix


def _monomials(u: np.ndarray, v: np.ndarray, degree: int) -> np.ndarray:
    return np.stack([u ** i * v ** j for i in range(degree + 1) for j in range(degree + 1 - i)],
                    axis=-1)


def extend_rays(calibration: ScannerCalibration, reach_px: float, *, degree: int = 4,
                band_px: float = 40.0) -> tuple[ScannerCalibration, dict]:
    """The calibration with its ray field continued ``reach_px`` pixels beyond the calibrated
    region (an object standing on the turntable reaches below the target's lowest row).

    Each ray is represented by its points on the two planes bounding the calibrated volume in
    z; their (x, y) are fitted as polynomials of ``degree`` in (u, v) over the calibrated
    pixels within ``band_px`` of the region's edge, and evaluated at the uncalibrated pixels
    within ``reach_px`` of it. The calibrated rays are unchanged; the volume bounds grow in x
    and y to hold the continued rays. Returns the calibration and ``{"pixels": added,
    "fit_rms_mm": the fit's RMS on the pixels it was fitted to}``.
    """
    rays = calibration.rays
    calibrated = rays.calibrated
    missing = ~calibrated
    if reach_px <= 0 or not missing.any() or calibrated.sum() < 50:
        return calibration, {"pixels": 0, "fit_rms_mm": 0.0}
    outside = ndimage.distance_transform_edt(missing)
    inside = ndimage.distance_transform_edt(calibrated)
    fill = missing & (outside <= reach_px)
    if not fill.any():
        return calibration, {"pixels": 0, "fit_rms_mm": 0.0}
    band = calibrated & (inside <= band_px)
    height, width = rays.shape
    vv, uu = np.nonzero(band)
    scale = float(max(width, height))
    bounds = np.asarray(calibration.volume_bounds_mm, np.float64)
    planes = bounds[:, 2]
    origin, direction = rays.origin[vv, uu], rays.direction[vv, uu]
    basis = _monomials(uu / scale, vv / scale, degree)
    fv, fu = np.nonzero(fill)
    target_basis = _monomials(fu / scale, fv / scale, degree)
    continued, residuals = [], []
    for z in planes:
        s = (z - origin[:, 2]) / direction[:, 2]
        xy = origin[:, :2] + s[:, None] * direction[:, :2]
        coefficients, *_ = np.linalg.lstsq(basis, xy, rcond=None)
        residuals.append(basis @ coefficients - xy)
        continued.append(np.column_stack([target_basis @ coefficients, np.full(len(fu), z)]))
    near, far = continued
    new_direction = far - near
    new_direction /= np.linalg.norm(new_direction, axis=1, keepdims=True)
    new_origin = rays.origin.copy()
    new_dir = rays.direction.copy()
    new_origin[fv, fu] = near
    new_dir[fv, fu] = new_direction
    residual = rays.residual_mm.copy()
    residual[fv, fu] = 0.0
    count = rays.count.copy()
    extended = RayField(new_origin, new_dir, residual, count)
    points = np.concatenate(continued)
    low = np.minimum(bounds[0], np.r_[points[:, :2].min(axis=0), bounds[0, 2]])
    high = np.maximum(bounds[1], np.r_[points[:, :2].max(axis=0), bounds[1, 2]])
    fit_rms = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    return (ScannerCalibration(extended, calibration.sheets, np.array([low, high]),
                               calibration.metadata, calibration.laser_direction),
            {"pixels": int(fill.sum()), "fit_rms_mm": fit_rms})
