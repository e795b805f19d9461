"""The planar calibration target (seed §3.4.2, Fig. 3.11): a dot grid or a chessboard.

A thin plate standing on the turntable, its pattern printed on both faces; in its own frame
the plate's front face is the plane z = −``offset_mm`` (towards the camera at α = 0), so that
T_0 and T_180 bound the reconstruction volume in front and behind the axis. Pattern
coordinates: x across (centred on the axis), y up from the turntable. Diffuse red by default
(seed §3.7.2): high albedo in the camera's band, absorbing at the laser wavelength.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyvista as pv

from processing.rig.catalog import TARGET_KINDS



@dataclass(frozen=True)
class CalibrationTarget:
    kind: str = "dots"
    pitch_mm: float = 10.0
    columns: int = 7              # dots (or squares) across
    rows: int = 6                 # dots (or squares) up
    dot_diameter_mm: float = 4.0
    margin_mm: float = 3.0        # plate rim around the outer features: calibrates low
    offset_mm: float = 30.0       # front face distance from the turntable axis
    thickness_mm: float = 3.0
    albedo: float = 0.8           # red plate in the fluorescence band
    ink_albedo: float = 0.05      # black dots / squares

    def __post_init__(self) -> None:
        if self.kind not in TARGET_KINDS:
            raise ValueError(f"target kind must be one of {', '.join(TARGET_KINDS)}, "
                             f"got {self.kind!r}")
        if not self.pitch_mm > 0 or self.columns < 2 or self.rows < 2:
            raise ValueError(f"target needs pitch_mm > 0 and at least 2 × 2 features, got "
                             f"{self.pitch_mm!r}, {self.columns}×{self.rows}")

    @property
    def size_mm(self) -> tuple[float, float]:
        """Plate width and height."""
        return ((self.columns - 1) * self.pitch_mm + 2 * self.margin_mm,
                (self.rows - 1) * self.pitch_mm + 2 * self.margin_mm)

    def feature_points(self, face: str = "front") -> np.ndarray:
        """(rows·columns, 3) dot centres (or inner chessboard corners) in the target frame.

        Row-major from bottom-left as seen from the camera at α = 0; ``face`` "front" (plane
        z = −offset, seen at α = 0) or "back" (z = −offset + thickness, seen at α = 180°).
        """
        width, _ = self.size_mm
        # a chessboard has (columns − 1) × (rows − 1) squares (see `albedo_at`), so
        # (columns − 2) × (rows − 2) inner corners
        cols = self.columns if self.kind == "dots" else self.columns - 2
        rows = self.rows if self.kind == "dots" else self.rows - 2
        shift = 0.0 if self.kind == "dots" else self.pitch_mm
        x = width / 2 - self.margin_mm - shift - np.arange(cols) * self.pitch_mm
        y = self.margin_mm + shift + np.arange(rows) * self.pitch_mm
        xx, yy = np.meshgrid(x, y)
        z = -self.offset_mm + (self.thickness_mm if face == "back" else 0.0)
        return np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)], axis=-1)

    def mesh(self) -> pv.PolyData:
        """The plate as a closed triangle mesh in the target frame."""
        width, height = self.size_mm
        box = pv.Box(bounds=(-width / 2, width / 2, 0.0, height,
                             -self.offset_mm, -self.offset_mm + self.thickness_mm))
        return box.triangulate().subdivide(2, subfilter="linear").clean()

    def albedo_at(self, points_local: np.ndarray) -> np.ndarray:
        """Albedo at points on the plate (target frame): the printed pattern."""
        width, _ = self.size_mm
        x = width / 2 - self.margin_mm - np.asarray(points_local)[..., 0]
        y = np.asarray(points_local)[..., 1] - self.margin_mm
        gx, gy = x / self.pitch_mm, y / self.pitch_mm
        if self.kind == "dots":
            dx, dy = gx - np.round(gx), gy - np.round(gy)
            inside = ((np.round(gx) >= 0) & (np.round(gx) <= self.columns - 1)
                      & (np.round(gy) >= 0) & (np.round(gy) <= self.rows - 1))
            ink = inside & (np.hypot(dx, dy) * self.pitch_mm <= self.dot_diameter_mm / 2)
        else:
            inside = (gx >= 0) & (gx <= self.columns - 1) & (gy >= 0) & (gy <= self.rows - 1)
            ink = inside & ((np.floor(gx) + np.floor(gy)) % 2 == 0)
        return np.where(ink, self.ink_albedo, self.albedo)

    def to_json(self) -> dict:
        return {"kind": self.kind, "pitch_mm": self.pitch_mm, "columns": self.columns,
                "rows": self.rows, "dot_diameter_mm": self.dot_diameter_mm,
                "margin_mm": self.margin_mm, "offset_mm": self.offset_mm,
                "thickness_mm": self.thickness_mm, "albedo": self.albedo,
                "ink_albedo": self.ink_albedo}
