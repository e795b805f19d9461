"""Dot-grid detection for the scanner target (seed §3.4.2, Fig. 3.11), with failure reasons.

`detect_dot_grid` checks the image (too dark, saturated, blurred), finds the grid with
OpenCV's blob detector and grid finder, orders it as the camera sees it (row 0 on top,
column 0 on the left) and refines every centre to sub-pixel precision by an
intensity-weighted centroid over the dot.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from processing.calibration.errors import CalibrationError
from processing.calibration.targets import TargetDefinition


@dataclass(frozen=True)
class DotGridDetection:
    """Dot centres ``(rows, cols, 2)`` px (u, v) in image order, or the reason for failure."""

    points: np.ndarray
    reason: str = ""
    blobs_found: int = 0

    @property
    def found(self) -> bool:
        return not self.reason


@dataclass(frozen=True)
class ImageQuality:
    """Exposure and sharpness figures of a frame, as fractions of full scale and pixels."""

    low: float                  # 1st percentile / full scale
    high: float                 # 99th percentile / full scale
    saturated_fraction: float   # pixels at ≥ 99.5 % of full scale
    edge_width_px: float        # contrast / steepest gradient: ≈ width of the sharpest edge

    def problem(self, *, min_contrast: float = 0.08, max_saturated: float = 0.02,
                max_edge_width_px: float = 6.0) -> str:
        """The first thing wrong with the frame ("" when fine)."""
        if self.high < min_contrast:
            return (f"image too dark: 99th percentile at {100 * self.high:.1f} % of full scale; "
                    "raise exposure or light")
        if self.saturated_fraction > max_saturated:
            return (f"image saturated: {100 * self.saturated_fraction:.1f} % of pixels at full "
                    "scale; lower exposure")
        if self.high - self.low < min_contrast:
            return (f"no contrast: 1st–99th percentile span {100 * (self.high - self.low):.1f} % "
                    "of full scale; is the target in view and lit?")
        if self.edge_width_px > max_edge_width_px:
            return (f"image blurred: edges ≈ {self.edge_width_px:.1f} px wide (≤ "
                    f"{max_edge_width_px:g} expected); focus the camera")
        return ""


def _full_scale(image: np.ndarray, full_scale: float | None) -> float:
    if full_scale is not None:
        if not full_scale > 0:
            raise CalibrationError(f"full_scale must be > 0, not {full_scale!r}")
        return float(full_scale)
    if np.issubdtype(image.dtype, np.integer):
        return float(np.iinfo(image.dtype).max)
    return max(float(np.nanmax(image)), 1e-12)


def image_quality(image: np.ndarray, *, full_scale: float | None = None) -> ImageQuality:
    """Exposure and sharpness of a grey frame (`ImageQuality`)."""
    image = np.asarray(image)
    if image.ndim != 2 or image.size == 0:
        raise CalibrationError(f"image must be a non-empty 2-D array, not shape {image.shape}")
    scale = _full_scale(image, full_scale)
    values = image.astype(np.float32) / np.float32(scale)
    sample = values[::2, ::2]
    low, high = (float(v) for v in np.percentile(sample, [1, 99]))
    saturated = float(np.mean(values >= 0.995))
    gx = cv2.Sobel(values, cv2.CV_32F, 1, 0, ksize=3) / 8
    gy = cv2.Sobel(values, cv2.CV_32F, 0, 1, ksize=3) / 8
    steepest = float(np.percentile(np.hypot(gx, gy), 99.9))
    width = (high - low) / steepest if steepest > 0 else float("inf")
    return ImageQuality(low, high, saturated, width)


def _to_u8(values: np.ndarray) -> np.ndarray:
    low, high = np.percentile(values[::2, ::2], [0.5, 99.5])
    span = max(high - low, 1e-12)
    return np.clip((values - low) * (255.0 / span), 0, 255).astype(np.uint8)


def _blob_detector(expected_area_px: tuple[float, float]) -> cv2.SimpleBlobDetector:
    params = cv2.SimpleBlobDetector_Params()
    params.filterByColor = True
    params.blobColor = 0
    params.minArea, params.maxArea = expected_area_px
    params.filterByCircularity = False
    params.filterByInertia = True
    params.minInertiaRatio = 0.2
    params.filterByConvexity = True
    params.minConvexity = 0.8
    return cv2.SimpleBlobDetector_create(params)


def _image_order(points: np.ndarray) -> np.ndarray:
    """Flip a (rows, cols, 2) grid so row 0 is on top and column 0 on the left."""
    if points[0, :, 1].mean() > points[-1, :, 1].mean():
        points = points[::-1]
    if points[:, 0, 0].mean() > points[:, -1, 0].mean():
        points = points[:, ::-1]
    return np.ascontiguousarray(points)


def refine_dot_centres(image: np.ndarray, centres: np.ndarray, radius_px: float, *,
                       dark_dots: bool = True, iterations: int = 3) -> np.ndarray:
    """Intensity-weighted centroids of the dots around ``centres`` (``(..., 2)`` px).

    The weight is the depth of the dot below (or height above) the brightest (darkest) value
    in a ring around it, over a disc of ``radius_px``; the window follows the centroid.
    """
    values = np.asarray(image, dtype=np.float64)
    if not dark_dots:
        values = -values
    flat = centres.reshape(-1, 2).astype(np.float64).copy()
    r_out = int(np.ceil(radius_px * 1.5)) + 1
    offsets = np.arange(-r_out, r_out + 1)
    dy, dx = np.meshgrid(offsets, offsets, indexing="ij")
    height, width = values.shape
    for _ in range(iterations):
        for k, (u, v) in enumerate(flat):
            iu, iv = int(round(u)), int(round(v))
            if not (r_out <= iu < width - r_out and r_out <= iv < height - r_out):
                continue
            patch = values[iv - r_out:iv + r_out + 1, iu - r_out:iu + r_out + 1]
            dist = np.hypot(dx + iu - u, dy + iv - v)
            ring = patch[(dist > radius_px * 1.15) & (dist <= radius_px * 1.5)]
            if ring.size == 0:
                continue
            weight = np.clip(np.median(ring) - patch, 0, None)
            weight *= np.clip(radius_px + 0.5 - dist, 0, 1)   # soft disc edge
            total = weight.sum()
            if total > 0:
                flat[k] = (u + (weight * (dx + iu - u)).sum() / total,
                           v + (weight * (dy + iv - v)).sum() / total)
    return flat.reshape(centres.shape)


def detect_dot_grid(image: np.ndarray, target: TargetDefinition, *,
                    full_scale: float | None = None, check_quality: bool = True,
                    refine: bool = True) -> DotGridDetection:
    """Find the ``target.rows × target.cols`` dot grid in a grey frame.

    Parameters
    ----------
    image
        2-D grey frame (any dtype).
    target
        A ``dots`` or ``circles`` target.
    full_scale
        The value of a saturated pixel (default: the integer dtype's maximum).
    check_quality
        Refuse too dark, saturated or blurred frames with that reason before detecting.
    refine
        Refine centres by `refine_dot_centres`.

    Returns
    -------
    DotGridDetection
        ``points`` ``(rows, cols, 2)`` in image order; on failure an empty array and the
        reason (too dark, saturated, blurred, too few points, grid not found).
    """
    if target.kind not in ("dots", "circles"):
        raise CalibrationError(f"detect_dot_grid needs a dots or circles target, not "
                               f"{target.kind!r}")
    image = np.asarray(image)
    quality = image_quality(image, full_scale=full_scale)
    empty = np.empty((0, 0, 2))
    if check_quality and (problem := quality.problem()):
        return DotGridDetection(empty, problem)
    gray = _to_u8(image.astype(np.float32))
    if not target.dark_dots:
        gray = 255 - gray
    height, width = gray.shape
    # Dots cover at least a few pixels and at most the frame split into the grid's cells.
    max_area = width * height / target.point_count
    detector = _blob_detector((6.0, max_area))
    blobs = detector.detect(gray)
    needed = target.point_count
    if len(blobs) < needed:
        reason = f"too few points: {len(blobs)} dots found, the {target.cols}×{target.rows} " \
                 "grid needs " + f"{needed}; is the whole target in view?"
        if quality.edge_width_px > 4.0:
            reason += f" (edges ≈ {quality.edge_width_px:.1f} px wide: focus?)"
        return DotGridDetection(empty, reason, len(blobs))
    found, centres = cv2.findCirclesGrid(gray, target.pattern_size,
                                         flags=cv2.CALIB_CB_SYMMETRIC_GRID,
                                         blobDetector=detector)
    if not found:
        return DotGridDetection(empty, f"{len(blobs)} dots found but no {target.cols}×"
                                f"{target.rows} grid among them (partly hidden or "
                                "clutter in view?)", len(blobs))
    points = centres.reshape(target.rows, target.cols, 2).astype(np.float64)
    rows_span = np.ptp(points[0, :, 0]) + np.ptp(points[:, 0, 1])
    if np.ptp(points[0, :, 1]) > np.ptp(points[0, :, 0]) and rows_span > 0:
        return DotGridDetection(empty, "the grid is seen rotated by about 90°: mount the "
                                "target upright", len(blobs))
    points = _image_order(points)
    if refine:
        spacing = min(np.median(np.linalg.norm(np.diff(points, axis=1), axis=-1)),
                      np.median(np.linalg.norm(np.diff(points, axis=0), axis=-1)))
        if target.dot_diameter_mm:
            radius = 0.5 * spacing * target.dot_diameter_mm / target.pitch_mm
        else:
            radius = 0.25 * spacing
        radius = min(radius * 1.15, 0.45 * spacing)
        points = refine_dot_centres(image, points, radius, dark_dots=target.dark_dots)
    return DotGridDetection(points, "", len(blobs))
