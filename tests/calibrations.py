"""Analytic scanner calibrations for tests: rays and sheets whose intersection is known exactly.

Shared by the command-line, workflow and GUI tests that need a calibration file but not a
calibration run.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from processing.calibration.calibration_file import ScannerCalibration, save_calibration
from processing.calibration.rays import RayField
from processing.calibration.sheets import SheetModel, fit_sheet_model


def write_orthographic_calibration(path: Path | str, width: int, height: int, *,
                                   metadata: Mapping[str, Any] | None = None) -> Path:
    """Orthographic rays from (0.1 u, 0.1 v, 0) mm along +z and planar sheets z = 0.5 t mm,
    for a ``width`` × ``height`` camera; ``metadata`` is added to ``{"target": "synthetic"}``.
    A pixel (u, v) that sees the laser at time t therefore sees the point (0.1 u, 0.1 v, 0.5 t).
    """
    v, u = np.mgrid[0:height, 0:width].astype(float)
    origin = np.stack([0.1 * u, 0.1 * v, np.zeros_like(u)], axis=-1)
    direction = np.zeros_like(origin)
    direction[..., 2] = 1.0
    rays = RayField(origin, direction, np.zeros((height, width)),
                    np.full((height, width), 2, np.int64))
    sheets = SheetModel(np.array([[0, 0]]), np.array([[0.5, 0.0]]), "plane-t1")
    bounds = np.array([[-1.0, -1.0, -1.0], [50.0, 50.0, 50.0]])
    return save_calibration(path, ScannerCalibration(
        rays, sheets, bounds, {"target": "synthetic", **(metadata or {})}))


def write_parallel_calibration(path: Path | str, width: int, height: int, *, sheets: int,
                               samples: int, bounds_mm) -> Path:
    """Rays along +z through (x, y) = (−u, −v) mm from z = −50 mm, and sheets
    z = 2 t + 0.1 x mm fitted (exactly) to ``samples`` points of ``sheets`` sheets over the
    field of view; ``bounds_mm`` is the volume ``[[x, y, z]_min, [x, y, z]_max]``."""
    vv, uu = np.mgrid[0:height, 0:width].astype(float)
    origin = np.stack([-uu, -vv, np.full_like(uu, -50.0)], axis=-1)
    direction = np.broadcast_to([0.0, 0.0, 1.0], origin.shape).copy()
    rays = RayField(origin, direction, np.zeros(uu.shape), np.full(uu.shape, 2))
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-width, 0, samples), rng.uniform(-height, 0, samples)
    t = rng.integers(0, sheets, samples)
    model = fit_sheet_model(np.column_stack([x, y, 2 * t + 0.1 * x]), t.astype(float))
    return save_calibration(path, ScannerCalibration(rays, model, np.asarray(bounds_mm, float)))


#: The sim projector's default sweep (`devices.sim.sheet_projector.SimSheetProjector`).
DEFAULT_GALVO_RANGE_DEG = (-10.0, 10.0)


def rig_sheet_galvo_rad(sheet_count: int, galvo_range_deg=DEFAULT_GALVO_RANGE_DEG):
    """Galvo angle (rad) of every sheet index 0 … ``sheet_count`` − 1: the sim projector's
    linear map from the first to the last angle of ``galvo_range_deg``."""
    first, last = np.radians(np.asarray(galvo_range_deg, float))
    return first + (last - first) * np.arange(sheet_count) / (sheet_count - 1)


def turntable_box_mm(rig: Mapping[str, Any] | None = None, *, radius_mm: float = 45.0,
                     height_mm: float = 80.0) -> np.ndarray:
    """A box around the turntable: |x|, |z| ≤ ``radius_mm``, y from the tank floor to
    ``height_mm`` above the table (inside the tank), ``[[x, y, z]_min, [x, y, z]_max]``."""
    from processing.rig.description import RigGeometry, load_rig

    tank = RigGeometry(dict(rig) if rig is not None else load_rig(), 2, 2, "surface").tank
    box = np.array([[-radius_mm, tank.low_mm[1], -radius_mm],
                    [radius_mm, height_mm, radius_mm]])
    return np.clip(box, tank.low_mm, tank.high_mm)


def write_rig_truth_calibration(path: Path | str, rig: Mapping[str, Any] | None, width: int,
                                height: int, mode: str, sheet_count: int, *,
                                galvo_range_deg=DEFAULT_GALVO_RANGE_DEG, volume_mm=None,
                                terms: str = "eq3.4", t_degree: int = 3,
                                fan_samples: int = 41, depth_samples: int = 41,
                                metadata: Mapping[str, Any] | None = None) -> Path:
    """The calibration of the virtual rig from its TRUE geometry (no captures, no fit of rays).

    Rays: every pixel's true viewing ray in the liquid, after the front wall
    (`processing.rig.description.RigGeometry`, as `processing.rig.render.RigRenderer` traces
    them); pixels whose ray does not enter the liquid are uncalibrated. Each origin is moved
    along its ray to the middle depth of the volume (the convention of fitted rays: a point
    inside the calibrated volume). Sheets: `fit_sheet_model` (``terms``, ``t_degree``) of points
    sampled on the true projector sheets (`GalvoProjector`, refracted through the mode's wall)
    inside the volume, sheet index k at the sim projector's galvo angle
    (`rig_sheet_galvo_rad`). Volume: ``volume_mm`` (default `turntable_box_mm`). Metadata:
    ``mode``, ``sheet_count``, ``camera_resolution``, ``sheets_used``, the sheet fit's
    residuals, ``target: "rig truth"``, and ``metadata``.
    """
    from processing.optics.refraction import cross_wall
    from processing.rig.description import RigGeometry, load_rig

    rig = dict(rig) if rig is not None else load_rig()
    geometry = RigGeometry(rig, width, height, mode)
    volume = np.asarray(volume_mm if volume_mm is not None else turntable_box_mm(rig), float)
    v, u = np.mgrid[0:height, 0:width].astype(float)
    origins, directions = geometry.camera.pixel_rays(u.ravel(), v.ravel())
    crossing = cross_wall(origins, directions, geometry.front_wall, 1.0, geometry.n_liquid)
    valid = crossing.valid & geometry.tank.contains(crossing.inner_points, 1e-3)
    direction = np.where(valid[:, None], crossing.liquid_directions, np.nan)
    middle = 0.5 * (volume[0, 2] + volume[1, 2])
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (middle - crossing.inner_points[:, 2]) / direction[:, 2]
    origin = crossing.inner_points + s[:, None] * direction
    rays = RayField(origin.reshape(height, width, 3), direction.reshape(height, width, 3),
                    np.where(valid, 0.0, np.nan).reshape(height, width),
                    np.where(valid, 2, 0).reshape(height, width).astype(np.int64))
    points, index = [], []
    for k, galvo in enumerate(rig_sheet_galvo_rad(sheet_count, galvo_range_deg)):
        fan = np.linspace(-geometry.projector.fan_half_angle_rad,
                          geometry.projector.fan_half_angle_rad, fan_samples)
        sheet = geometry.projector.rays_in_liquid(np.full_like(fan, galvo), fan,
                                                  geometry.n_liquid)
        length = geometry.tank.exit_distance(sheet.inner_points, sheet.liquid_directions)
        depth = np.linspace(0.0, 1.0, depth_samples)[None, :] * length[:, None]
        on_sheet = (sheet.inner_points[:, None, :]
                    + depth[..., None] * sheet.liquid_directions[:, None, :]).reshape(-1, 3)
        inside = ((on_sheet >= volume[0]) & (on_sheet <= volume[1])).all(axis=1)
        points.append(on_sheet[inside])
        index.append(np.full(int(inside.sum()), float(k)))
    model = fit_sheet_model(np.concatenate(points), np.concatenate(index), terms=terms,
                            t_degree=t_degree)
    meta = {"target": "rig truth", "mode": mode, "sheet_count": int(sheet_count),
            "camera_resolution": [int(width), int(height)],
            "galvo_range_deg": [float(a) for a in galvo_range_deg],
            "sheets_used": [k for k, p in enumerate(points) if len(p)],
            "sheet_model": model.name,
            "residuals": {"ray_rms_mm": 0.0, "sheet_rms_mm": model.residual_rms_mm},
            "pixels_calibrated": int(valid.sum()), **(metadata or {})}
    return save_calibration(path, ScannerCalibration(rays, model, volume, meta))
