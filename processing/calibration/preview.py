"""What the wizard's 3D view shows of a calibration, computed off the GUI thread.

`volume_preview` returns the calibrated volume's box, a sample of viewing rays clipped to it
(the segments between the volume's front and back planes) and a few sheets as surfaces
z = f(x, y, t) over the volume's x–y extent, as pyvista meshes ready to add to a plotter.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class VolumePreview:
    """The meshes of the 3D view (pyvista objects; no plotter here)."""

    box: object
    rays: object | None                 # line segments (pyvista PolyData) or None
    sheets: list = field(default_factory=list)    # (t, StructuredGrid clipped to the volume)
    ray_count: int = 0


def ray_segments(origin: np.ndarray, direction: np.ndarray, z_range: tuple[float, float]
                 ) -> np.ndarray:
    """(2N, 3) start/end points of rays ``origin + s·direction`` between two z planes."""
    origin, direction = np.asarray(origin, float), np.asarray(direction, float)
    s0 = (z_range[0] - origin[:, 2]) / direction[:, 2]
    s1 = (z_range[1] - origin[:, 2]) / direction[:, 2]
    lines = np.empty((2 * len(origin), 3))
    lines[0::2] = origin + s0[:, None] * direction
    lines[1::2] = origin + s1[:, None] * direction
    return lines


def volume_preview(calibration, *, rays: int = 60, sheets: int = 6) -> VolumePreview:
    """The calibrated volume, ``rays`` sample rays and about ``sheets`` sheets of ``calibration``."""
    import pyvista as pv

    low, high = np.asarray(calibration.volume_bounds_mm, float)
    bounds = (low[0], high[0], low[1], high[1], low[2], high[2])
    box = pv.Box(bounds=bounds)
    field_ = calibration.rays
    vv, uu = np.nonzero(field_.calibrated)
    lines = None
    pick = np.linspace(0, len(vv) - 1, min(rays, len(vv))).astype(int) if len(vv) else []
    if len(pick):
        points = ray_segments(field_.origin[vv[pick], uu[pick]],
                              field_.direction[vv[pick], uu[pick]], (low[2], high[2]))
        cells = np.column_stack([np.full(len(pick), 2), np.arange(0, 2 * len(pick), 2),
                                 np.arange(1, 2 * len(pick), 2)]).ravel()
        lines = pv.PolyData(points, lines=cells)
    model = calibration.sheets
    used = sorted(model.per_sheet_rms_mm)
    surfaces = []
    x, y = np.meshgrid(np.linspace(low[0], high[0], 20), np.linspace(low[1], high[1], 12))
    for t in used[::max(1, len(used) // max(sheets, 1))]:
        z = model.evaluate(x, y, np.full_like(x, t))
        surface = pv.StructuredGrid(x, y, z).clip_box(bounds=bounds, invert=False)
        surfaces.append((float(t), surface))
    return VolumePreview(box, lines, surfaces, len(pick))
