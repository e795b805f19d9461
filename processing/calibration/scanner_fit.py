"""The fit of viewing rays and laser sheets from target captures (seed §3.4.2–3.4.3).

Input per turntable orientation α (`captures.OrientationCaptures`): the target image (laser
off, lit) and the images of the calibration sheets t on the target (laser on).
`calibrate_scanner` runs these stages in order; each is a function of its own:

1. `check_captures`: one resolution, grey frames, no orientation twice;
2. `locate_target`: the target's grid at one orientation (`detect_target_grid`), its world
   points and the target map T_α: pixel → world point (`rays.target_map`);
3. `fit_rays`: a viewing ray per pixel through the target maps, and the calibrated volume;
4. `detect_sheet_curves`: where each sheet ends on the target (`sheets.detect_sheet_edge`),
   mapped through T_α;
5. `fit_sheets`: the sheet model z = f(x, y, t), its order chosen on held-out sheets;
6. `calibration_metadata`: what the calibration file records of the fit;
7. `fit_baseline`: the baseline (pinhole camera, planar sheets) fitted to the same detections.

A problem that makes the calibration impossible raises `CalibrationError` with a one-line
reason; problems that only lose data (a sheet that misses the target at one orientation)
are listed in ``ScannerFit.warnings``.
"""
from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import cv2
import numpy as np

from processing.calibration.baseline import PinholeFit, fit_pinhole_camera, pinhole_ray_field
from processing.calibration.calibration_file import ScannerCalibration
from processing.calibration.captures import OrientationCaptures
from processing.calibration.dots import (DotGridDetection, _image_order, detect_dot_grid,
                                         image_quality)
from processing.calibration.errors import CalibrationError
from processing.calibration.rays import (RayField, calibrated_volume, fit_pixel_rays,
                                         sample_bilinear, target_map)
from processing.calibration.sheets import (SHEET_EDGES, SheetModel, detect_sheet_edge,
                                           fit_sheet_planes, select_sheet_model)
from processing.calibration.targets import TargetDefinition, grid_world_points, target_plane

log = logging.getLogger(__name__)

SUBPIX_WINDOW = (5, 5)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
MAX_SATURATED_SHEET_FRACTION = 0.02   # a sheet image with more pixels at full scale is unused
MIN_SHEETS = 4                        # the sheet model needs at least this many sheets
#: A pixel's ray is kept only where its target points span at least this fraction of the
#: calibrated volume's depth: a line through points close together in depth (a pixel that
#: sees only the front plates of a volume-mode calibration, 340° and 320°, 8–20 mm apart) is
#: extrapolated across the whole volume — measured on the virtual rig: 0.13–0.28 mm RMS off
#: the true ray against 0.02 mm where the points span the volume. At 0° and 180° every pixel
#: seeing both faces spans the whole depth, so surface-mode calibrations are unaffected.
MIN_RAY_EXTENT_FRACTION = 0.5


@dataclass
class OrientationDetections:
    """What was found at one orientation: the grid, the target map and the sheet curves."""

    angle_rad: float
    grid: DotGridDetection
    world: np.ndarray                     # (rows, cols, 3) mm
    target_map: np.ndarray                # (V, U, 3) mm, NaN outside the grid
    curves: dict[float, np.ndarray] = field(default_factory=dict)   # t → (N, 2) px
    curve_world: dict[float, np.ndarray] = field(default_factory=dict)  # t → (N, 3) mm
    sheet_problems: dict[float, str] = field(default_factory=dict)


class RayFit(NamedTuple):
    """The viewing rays, the calibrated volume ``(2, 3)`` mm and the warnings of the ray fit."""

    rays: RayField
    volume: np.ndarray
    warnings: list[str]


class SheetFit(NamedTuple):
    """The chosen sheet model, the selection report, the sheets used and their warnings."""

    model: SheetModel
    report: dict[str, Any]
    sheets_used: list[float]
    warnings: list[str]


@dataclass
class ScannerFit:
    """A calibration and everything needed to judge it."""

    calibration: ScannerCalibration
    orientations: list[OrientationDetections]
    sheet_report: dict[str, Any]
    baseline: ScannerCalibration | None
    baseline_camera: PinholeFit | None
    warnings: list[str]
    seconds: float

    def summary(self) -> dict[str, Any]:
        """JSON-able figures: ray/sheet residuals, pixels, sheets, model."""
        rays = self.calibration.rays
        residual = rays.residual_mm[rays.calibrated]
        sheets = self.calibration.sheets
        return {
            "ray_rms_mm": float(np.sqrt(np.mean(residual ** 2))) if residual.size else None,
            "sheet_rms_mm": sheets.residual_rms_mm,
            "pixels_calibrated": int(rays.calibrated.sum()),
            "sheets": len(sheets.per_sheet_rms_mm),
            "sheet_rms_per_sheet_mm": {f"{t:g}": v for t, v in sheets.per_sheet_rms_mm.items()},
            "model": sheets.name,
            "model_reason": self.sheet_report.get("reason", ""),
            "model_candidates": self.sheet_report.get("candidates", []),
            "orientations_deg": [math.degrees(o.angle_rad) for o in self.orientations],
            "grid_points": [int(o.grid.points.shape[0] * o.grid.points.shape[1])
                            for o in self.orientations],
            "volume_bounds_mm": np.asarray(self.calibration.volume_bounds_mm).tolist(),
            "warnings": list(self.warnings),
            "fit_s": round(self.seconds, 3),
        }


# --- 1. the captures ---------------------------------------------------------------------------

def check_captures(captures: Sequence[OrientationCaptures]) -> tuple[int, int]:
    """The (rows, cols) all frames share.

    Raises
    ------
    CalibrationError
        No captures, frames of different resolution or not 2-D, an orientation twice.
    """
    if len(captures) == 0:
        raise CalibrationError("no target captures")
    shapes = {np.asarray(c.target_image).shape for c in captures}
    shapes |= {np.asarray(im).shape for c in captures for im in c.sheets.values()}
    if len(shapes) != 1:
        raise CalibrationError(f"the captures differ in resolution: {sorted(shapes)}")
    shape = shapes.pop()
    if len(shape) != 2:
        raise CalibrationError(f"frames must be 2-D grey images, not shape {shape}")
    angles = [round(math.degrees(c.angle_rad), 6) for c in captures]
    if len(set(angles)) != len(angles):
        raise CalibrationError(f"orientations repeat: {angles} (one capture set per angle)")
    return shape


# --- 2. the target at each orientation ---------------------------------------------------------

def detect_target_grid(image: np.ndarray, target: TargetDefinition, *,
                       full_scale: float | None = None) -> DotGridDetection:
    """The target's grid ``(rows, cols, 2)`` px in image order, or the reason it was not found.

    Dots and circles: `dots.detect_dot_grid`. Chessboards: OpenCV's corner finder and
    ``cornerSubPix``, after the same exposure and focus checks.
    """
    if target.kind in ("dots", "circles"):
        return detect_dot_grid(image, target, full_scale=full_scale)
    if target.kind != "chessboard":
        raise CalibrationError(f"scanner targets are dots, circles or chessboard, not "
                               f"{target.kind!r}")
    image = np.asarray(image)
    empty = np.empty((0, 0, 2))
    quality = image_quality(image, full_scale=full_scale)
    if problem := quality.problem():
        return DotGridDetection(empty, problem)
    values = image.astype(np.float32)
    low, high = np.percentile(values[::2, ::2], [0.5, 99.5])
    gray = np.clip((values - low) * (255.0 / max(high - low, 1e-6)), 0, 255).astype(np.uint8)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, target.pattern_size, flags=flags)
    if not found:
        return DotGridDetection(empty, f"chessboard with {target.cols}×{target.rows} inner "
                                "corners not found; is the whole board in view and lit?")
    corners = cv2.cornerSubPix(gray, corners, SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA)
    points = corners.reshape(target.rows, target.cols, 2).astype(np.float64)
    if np.ptp(points[0, :, 1]) > np.ptp(points[0, :, 0]):
        return DotGridDetection(empty, "the board is seen rotated by about 90°: mount it "
                                "upright")
    return DotGridDetection(_image_order(points), "", target.point_count)


def locate_target(capture: OrientationCaptures, target: TargetDefinition,
                  shape: tuple[int, int], *, full_scale: float | None = None
                  ) -> OrientationDetections:
    """The grid in ``capture``'s target image, its world points at the capture's angle and the
    target map T_α ``(V, U, 3)`` of a ``shape`` (rows, cols) frame.

    Raises
    ------
    CalibrationError
        The target was not found (naming the orientation and why).
    """
    grid = detect_target_grid(capture.target_image, target, full_scale=full_scale)
    if not grid.found:
        raise CalibrationError(f"{capture.name}: target not found: {grid.reason}")
    world = grid_world_points(target, capture.angle_rad)
    return OrientationDetections(capture.angle_rad, grid, world,
                                 target_map(grid.points, world, shape))


# --- 3. viewing rays ---------------------------------------------------------------------------

def fit_rays(orientations: Sequence[OrientationDetections]) -> RayFit:
    """Per-pixel viewing rays through the target maps of ≥ 2 orientations (Eq. 3.5).

    Warns when every orientation shows the same face (a thin calibrated volume).

    Raises
    ------
    CalibrationError
        Fewer than two orientations, or no pixel sees the target at two of them.
    """
    if not orientations:
        raise CalibrationError("no target orientations: viewing rays need at least two, "
                               "e.g. 0° and 180°")
    if len(orientations) < 2:
        raise CalibrationError(f"the target was seen at only one orientation "
                               f"({math.degrees(orientations[0].angle_rad):g}°);"
                               " viewing rays need at least two, e.g. 0° and 180°")
    warnings = []
    cosines = [math.cos(o.angle_rad) for o in orientations]
    if max(cosines) <= 0 or min(cosines) >= 0:
        warnings.append("every orientation shows the same face: the calibrated volume is thin; "
                        "add 180°")
    maps = [o.target_map for o in orientations]
    volume = calibrated_volume(maps)
    depth = float(volume[1, 2] - volume[0, 2])
    rays = fit_pixel_rays(maps, min_extent_mm=max(5.0, MIN_RAY_EXTENT_FRACTION * depth))
    if not rays.calibrated.any():
        raise CalibrationError("no pixel sees the target at two orientations far enough apart "
                               f"in depth (≥ {100 * MIN_RAY_EXTENT_FRACTION:.0f} % of the "
                               f"calibrated {depth:.0f} mm): the grids do not overlap in the "
                               "image; centre the target on the turntable")
    return RayFit(rays, volume, warnings)


# --- 4. sheet curves ---------------------------------------------------------------------------

def detect_sheet_curves(capture: OrientationCaptures, orientation: OrientationDetections, *,
                        full_scale: float | None = None, sheet_edge: str = "falling"
                        ) -> OrientationDetections:
    """``orientation`` with the curves where ``capture``'s sheets end on the target.

    Each sheet's edge is searched inside the target map's region and mapped through it;
    a sheet image too saturated or whose edge is not visible goes into ``sheet_problems``
    with the reason instead. Returns a new `OrientationDetections`.
    """
    region = np.isfinite(orientation.target_map).all(axis=-1)
    curves, curve_world, problems = {}, {}, {}
    for t, image in sorted(capture.sheets.items()):
        quality = image_quality(np.asarray(image), full_scale=full_scale)
        if quality.saturated_fraction > MAX_SATURATED_SHEET_FRACTION:
            problems[t] = (f"saturated: {100 * quality.saturated_fraction:.1f} % of pixels at "
                           "full scale; lower the exposure or laser power")
            continue
        try:
            curve = detect_sheet_edge(image, region, edge=sheet_edge,
                                      background=capture.background)
        except CalibrationError as exc:
            problems[t] = str(exc)
            continue
        points = sample_bilinear(orientation.target_map, curve[:, 0], curve[:, 1])
        keep = np.isfinite(points).all(axis=1)
        curves[t] = curve[keep]
        curve_world[t] = points[keep]
    return replace(orientation, curves=curves, curve_world=curve_world, sheet_problems=problems)


def unused_sheet_warnings(captures: Sequence[OrientationCaptures],
                          orientations: Sequence[OrientationDetections]) -> list[str]:
    """One warning per orientation that lost sheets: which, and the first one's reason."""
    warnings = []
    for capture, orientation in zip(captures, orientations):
        if orientation.sheet_problems:
            names = ", ".join(f"{t:g}" for t in sorted(orientation.sheet_problems))
            warnings.append(f"{capture.name}: sheet(s) {names} not used "
                            f"({next(iter(orientation.sheet_problems.values()))})")
    return warnings


# --- 5. the sheet model ------------------------------------------------------------------------

def fit_sheets(orientations: Sequence[OrientationDetections],
               captures: Sequence[OrientationCaptures]) -> SheetFit:
    """The sheet model through every curve's world points (`sheets.select_sheet_model`).

    The order in x is limited by the number of distinct target planes any one sheet was seen
    on. A sheet seen at one orientation only is no problem: the model joins the sheets in t.

    Raises
    ------
    CalibrationError
        No sheet images at all, or fewer than `MIN_SHEETS` sheets seen on the target.
    """
    all_points = [(t, p) for o in orientations for t, p in o.curve_world.items() if len(p)]
    seen = sorted({t for t, _ in all_points})
    captured = sorted({t for c in captures for t in c.sheets})
    if not captured:
        raise CalibrationError("no sheet images: record the laser sheets on the target")
    if len(seen) < MIN_SHEETS:
        reasons = "; ".join(f"{math.degrees(o.angle_rad):g}°: " +
                            (next(iter(o.sheet_problems.values())) if o.sheet_problems else "ok")
                            for o in orientations)
        raise CalibrationError(f"only {len(seen)} of {len(captured)} sheets seen on the target "
                               f"(need ≥ {MIN_SHEETS}; {reasons})")
    points = np.concatenate([p for _, p in all_points])
    t_values = np.concatenate([np.full(len(p), t) for t, p in all_points])
    # A sheet's profile in x is determined to degree k − 1 by the k target planes it was seen
    # on: count them per sheet (in volume mode each plate meets a sheet in one vertical line,
    # and a sheet crosses two of the four plates, so x² and x³ terms would bend freely between
    # them — measured: cubic-t3 chosen by the held-out sheets, 0.39 mm off the true end sheets)
    planes_of: dict[float, set[float]] = {}
    for o in orientations:
        for t, p in o.curve_world.items():
            if len(p):
                planes_of.setdefault(t, set()).add(round(math.degrees(o.angle_rad) % 360.0, 3))
    planes = max(len(v) for v in planes_of.values())
    model, report = select_sheet_model(points, t_values, max_x_degree=max(planes - 1, 1))
    return SheetFit(model, report, seen, [])


# --- 6. what the calibration file records ------------------------------------------------------

def calibration_metadata(target: TargetDefinition,
                         orientations: Sequence[OrientationDetections], rays: RayField,
                         sheets: SheetFit, *, sheet_edge: str,
                         extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The calibration's metadata: target, orientations, sheets, residuals, and ``extra``."""
    model = sheets.model
    return {
        "target": target.to_json(),
        "orientations_deg": [math.degrees(o.angle_rad) for o in orientations],
        "sheets_used": sheets.sheets_used,
        "sheet_edge": sheet_edge,
        "sheet_selection": sheets.report,
        "residuals": {
            "ray_rms_mm": float(np.sqrt(np.nanmean(rays.residual_mm[rays.calibrated] ** 2))),
            "sheet_rms_mm": model.residual_rms_mm,
            "per_sheet_rms_mm": {f"{t:g}": v for t, v in model.per_sheet_rms_mm.items()},
        },
        "pixels_calibrated": int(rays.calibrated.sum()),
        **(extra or {}),
    }


# --- the whole fit -----------------------------------------------------------------------------

def calibrate_scanner(captures: Sequence[OrientationCaptures], target: TargetDefinition, *,
                      full_scale: float | None = None, sheet_edge: str = "falling",
                      baseline: bool = True, metadata: dict[str, Any] | None = None
                      ) -> ScannerFit:
    """Calibrate viewing rays and sheets from target captures at ≥ 2 orientations.

    Parameters
    ----------
    captures
        One `OrientationCaptures` per turntable angle (at least 0° and 180°).
    target
        The target's definition (grid, pitch, mount).
    full_scale
        The value of a saturated pixel (the camera's bit depth), default the dtype's maximum.
    sheet_edge
        Which way the glow of a sheet ends on the target (`sheets.detect_sheet_edge`).
    baseline
        Also fit the pinhole-camera / planar-sheet baseline.
    metadata
        Extra metadata for the calibration file.

    Raises
    ------
    CalibrationError
        One line: a target not found (and why) at an orientation, fewer than two
        orientations, frames of different resolution, too few sheets seen.
    """
    start = time.perf_counter()
    if sheet_edge not in SHEET_EDGES:
        raise CalibrationError(f"sheet_edge must be one of {', '.join(SHEET_EDGES)}, not "
                               f"{sheet_edge!r}")
    shape = check_captures(captures)
    located = [locate_target(c, target, shape, full_scale=full_scale) for c in captures]
    ray_fit = fit_rays(located)
    orientations = [detect_sheet_curves(c, o, full_scale=full_scale, sheet_edge=sheet_edge)
                    for c, o in zip(captures, located)]
    sheet_fit = fit_sheets(orientations, captures)
    meta = calibration_metadata(target, orientations, ray_fit.rays, sheet_fit,
                                sheet_edge=sheet_edge, extra=metadata)
    calibration = ScannerCalibration(ray_fit.rays, sheet_fit.model, ray_fit.volume, meta)
    warnings = [*ray_fit.warnings, *unused_sheet_warnings(captures, orientations),
                *sheet_fit.warnings]
    base, camera = (None, None)
    if baseline:
        height, width = shape
        try:
            base, camera = fit_baseline(orientations, target, (width, height), ray_fit.volume)
        except CalibrationError as exc:
            warnings.append(f"baseline not fitted: {exc}")
    seconds = time.perf_counter() - start
    log.info("scanner calibration: %d pixels, model %s, %.2f s", meta["pixels_calibrated"],
             sheet_fit.model.name, seconds)
    return ScannerFit(calibration, orientations, sheet_fit.report, base, camera, warnings,
                      seconds)


# --- 7. the baseline ---------------------------------------------------------------------------

def fit_baseline(orientations: Sequence[OrientationDetections], target: TargetDefinition,
                 image_size: tuple[int, int], volume: np.ndarray
                 ) -> tuple[ScannerCalibration, PinholeFit]:
    """The pinhole / planar-sheet model fitted to the same detections.

    A pinhole camera (OpenCV, with lens distortion) is fitted to every grid point of every
    orientation; each sheet curve pixel's pinhole ray meets that orientation's target plane
    in a point, and a plane per sheet (linear in t) is fitted to those points.
    """
    width, height = image_size
    camera = fit_pinhole_camera([o.grid.points for o in orientations],
                                [o.world for o in orientations], image_size)
    rays = pinhole_ray_field(camera, (height, width))
    points, t_values = [], []
    for orientation in orientations:
        point, normal = target_plane(target, orientation.angle_rad)
        for t, curve in orientation.curves.items():
            origin = sample_bilinear(rays.origin, curve[:, 0], curve[:, 1])
            direction = sample_bilinear(rays.direction, curve[:, 0], curve[:, 1])
            s = ((point - origin) @ normal) / (direction @ normal)
            points.append(origin + s[:, None] * direction)
            t_values.append(np.full(len(curve), t))
    if not points:
        raise CalibrationError("no sheet curves for the planar baseline")
    planes = fit_sheet_planes(np.concatenate(points), np.concatenate(t_values))
    calibration = ScannerCalibration(rays, planes, np.asarray(volume, np.float64),
                                     {"model": "pinhole camera + planar sheets",
                                      "pinhole_rms_px": camera.rms_px})
    return calibration, camera


def ray_residual_image(rays: RayField) -> np.ndarray:
    """The per-pixel ray residual ``(V, U)`` mm (NaN where uncalibrated), for display."""
    return np.where(rays.calibrated, rays.residual_mm, np.nan)
