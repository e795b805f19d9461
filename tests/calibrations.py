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
