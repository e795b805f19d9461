"""Camera intrinsics from views of a chessboard, ChArUco board or circle grid (OpenCV).

`detect_board` finds the pattern in one image (sub-pixel corners); `calibrate_intrinsics` runs
it on every view, calibrates on the views where the pattern was found, lists the others with
the reason, reports per-view and overall RMS reprojection errors and can drop outlier views
and fit again.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from processing.calibration.errors import CalibrationError
from processing.calibration.targets import TargetDefinition, board_points

log = logging.getLogger(__name__)

#: ``cornerSubPix`` settings: half window 11 px (a 23 × 23 window), EPS + COUNT 30 / 0.001.
SUBPIX_WINDOW = (11, 11)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)


@dataclass(frozen=True)
class BoardDetection:
    """The pattern found in one view: image points ``(N, 2)`` px and board points ``(N, 3)`` mm.

    ``reason`` is empty on success and says why the pattern was not found otherwise.
    """

    image_points: np.ndarray
    object_points: np.ndarray
    reason: str = ""

    @property
    def found(self) -> bool:
        return not self.reason


@dataclass(frozen=True)
class View:
    """One calibration image with a name (its file) for the report."""

    name: str
    image: np.ndarray | None
    error: str = ""


def _matrix_entry(row: int, col: int, doc: str) -> property:
    """A read-only float property for entry (row, col) of ``camera_matrix``."""
    return property(lambda self: float(self.camera_matrix[row, col]), doc=doc)


@dataclass
class IntrinsicsResult:
    """Result of `calibrate_intrinsics`.

    Attributes
    ----------
    camera_matrix
        3 × 3 K.
    dist
        Distortion (k1, k2, p1, p2, k3).
    rms_px
        Overall RMS reprojection error over every point of the views used.
    per_view_rms_px
        View name → RMS reprojection error of that view.
    views_used
        Names of the views in the final fit.
    views_rejected
        ``{"view": name, "reason": …}`` for views not detected, unreadable, of the wrong size
        or dropped as outliers.
    image_size
        (width, height) px.
    """

    camera_matrix: np.ndarray
    dist: np.ndarray
    rms_px: float
    per_view_rms_px: dict[str, float]
    views_used: list[str]
    views_rejected: list[dict[str, str]] = field(default_factory=list)
    image_size: tuple[int, int] = (0, 0)
    rvecs: list[np.ndarray] = field(default_factory=list)
    tvecs: list[np.ndarray] = field(default_factory=list)

    fx = _matrix_entry(0, 0, "Focal length along image columns (px).")
    fy = _matrix_entry(1, 1, "Focal length along image rows (px).")
    cx = _matrix_entry(0, 2, "Principal point column (px).")
    cy = _matrix_entry(1, 2, "Principal point row (px).")

    def to_json(self) -> dict[str, Any]:
        return {"rms_px": self.rms_px, "fx": self.fx, "fy": self.fy, "cx": self.cx,
                "cy": self.cy, "dist": [float(v) for v in self.dist],
                "views_used": list(self.views_used), "views_rejected": list(self.views_rejected),
                "per_view_rms_px": dict(self.per_view_rms_px),
                "image_size": list(self.image_size)}


def read_views(paths: Sequence[str | Path]) -> list[View]:
    """Read images as 8-bit grey views; an unreadable file becomes a view with its error."""
    views = []
    for path in paths:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) if Path(path).is_file() else None
        if image is None:
            reason = ("no such file" if not Path(path).exists() else
                      "unreadable file (not an image OpenCV can decode)")
            views.append(View(str(path), None, reason))
        else:
            views.append(View(str(path), image))
    return views


def _as_gray_u8(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3
                             else cv2.COLOR_BGRA2GRAY)
    if image.ndim != 2:
        raise CalibrationError(f"image must be 2-D (grey) or H×W×3, not shape {image.shape}")
    if image.dtype == np.uint8:
        return image
    finite = np.nan_to_num(image.astype(np.float64))
    top = float(finite.max()) or 1.0
    return np.clip(finite * (255.0 / top), 0, 255).astype(np.uint8)


def _aruco_dictionary(name: str):
    code = getattr(cv2.aruco, name, None)
    if not isinstance(code, int):
        raise CalibrationError(f"unknown ArUco dictionary {name!r} (e.g. DICT_4X4_50)")
    return cv2.aruco.getPredefinedDictionary(code)


def charuco_board(target: TargetDefinition):
    """The OpenCV ``CharucoBoard`` of a ChArUco target (squares = inner corners + 1)."""
    return cv2.aruco.CharucoBoard((target.cols + 1, target.rows + 1), target.pitch_mm / 1000,
                                  target.marker_mm / 1000, _aruco_dictionary(target.dictionary))


def _pattern_name(target: TargetDefinition) -> str:
    return f"{target.kind} {target.cols}×{target.rows}"


def detect_board(image: np.ndarray, target: TargetDefinition, *,
                 min_charuco_corners: int = 6) -> BoardDetection:
    """Find ``target`` in ``image`` with sub-pixel precision.

    Chessboards: ``findChessboardCorners`` then ``cornerSubPix`` (`SUBPIX_WINDOW`,
    `SUBPIX_CRITERIA`). ChArUco: ``CharucoDetector`` (interpolated, sub-pixel refined corners;
    partial views allowed, at least ``min_charuco_corners``). Circle grids: ``findCirclesGrid``
    (blob centroids).
    """
    gray = _as_gray_u8(image)
    empty = BoardDetection(np.empty((0, 2)), np.empty((0, 3)))
    if target.kind == "chessboard":
        found, corners = cv2.findChessboardCorners(gray, target.pattern_size)
        if not found:
            return BoardDetection(empty.image_points, empty.object_points,
                                  f"{_pattern_name(target)} not found")
        corners = cv2.cornerSubPix(gray, corners, SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA)
        return BoardDetection(corners.reshape(-1, 2).astype(np.float64), board_points(target))
    if target.kind in ("circles", "acircles", "dots"):
        flags = (cv2.CALIB_CB_ASYMMETRIC_GRID if target.kind == "acircles"
                 else cv2.CALIB_CB_SYMMETRIC_GRID)
        source = gray if target.dark_dots else 255 - gray
        found, centres = cv2.findCirclesGrid(source, target.pattern_size, flags=flags)
        if not found:
            return BoardDetection(empty.image_points, empty.object_points,
                                  f"{_pattern_name(target)} circle grid not found")
        return BoardDetection(centres.reshape(-1, 2).astype(np.float64), board_points(target))
    if target.kind == "charuco":
        detector = cv2.aruco.CharucoDetector(charuco_board(target))
        corners, ids, _markers, _marker_ids = detector.detectBoard(gray)
        count = 0 if ids is None else len(ids)
        if count < min_charuco_corners:
            return BoardDetection(empty.image_points, empty.object_points,
                                  f"{_pattern_name(target)}: {count} ChArUco corners found, "
                                  f"need ≥ {min_charuco_corners}")
        ids = ids.ravel()
        # The detector's corners come from marker homographies; refine them on the image.
        corners = cv2.cornerSubPix(gray, corners.astype(np.float32), (5, 5), (-1, -1),
                                   SUBPIX_CRITERIA)
        return BoardDetection(corners.reshape(-1, 2).astype(np.float64),
                              board_points(target)[ids])
    raise CalibrationError(f"detect_board: unsupported target kind {target.kind!r}")


def _per_view_rms(object_points, image_points, rvecs, tvecs, camera_matrix, dist) -> np.ndarray:
    values = []
    for obj, img, rvec, tvec in zip(object_points, image_points, rvecs, tvecs):
        projected, _ = cv2.projectPoints(obj, rvec, tvec, camera_matrix, dist)
        values.append(float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - img) ** 2,
                                                   axis=1)))))
    return np.asarray(values)


def calibrate_intrinsics(views: Sequence[View], target: TargetDefinition, *,
                         outlier_factor: float | None = None, min_views: int = 3,
                         flags: int = 0) -> IntrinsicsResult:
    """Calibrate a pinhole camera with radial/tangential distortion from board views.

    Parameters
    ----------
    views
        The images (`read_views`, or `View(name, array)`); all must share one size — the size
        of the first readable view.
    target
        The board (chessboard, charuco, circles, acircles).
    outlier_factor
        If given (> 1), views whose RMS exceeds ``outlier_factor × median RMS`` are dropped
        and the fit is redone (once).
    min_views
        Fewer usable views than this is an error.
    flags
        ``cv2.calibrateCamera`` flags.

    Raises
    ------
    CalibrationError
        No readable view, fewer than ``min_views`` detections (the message lists why).
    """
    if target.kind == "dots":
        target = TargetDefinition(**{**target.__dict__, "kind": "circles"})
    if outlier_factor is not None and not outlier_factor > 1:
        raise CalibrationError(f"outlier_factor must be > 1, not {outlier_factor!r}")
    if min_views < 1:
        raise CalibrationError(f"min_views must be ≥ 1, not {min_views!r}")
    rejected: list[dict[str, str]] = []
    names, object_points, image_points = [], [], []
    size: tuple[int, int] | None = None
    for view in views:
        if view.image is None:
            rejected.append({"view": view.name, "reason": view.error or "no image"})
            continue
        height, width = np.asarray(view.image).shape[:2]
        if size is None:
            size = (width, height)
        elif (width, height) != size:
            rejected.append({"view": view.name, "reason": f"wrong size {width}×{height}, the "
                             f"first view is {size[0]}×{size[1]}"})
            continue
        detection = detect_board(view.image, target)
        if not detection.found:
            rejected.append({"view": view.name, "reason": detection.reason})
            continue
        names.append(view.name)
        object_points.append(detection.object_points.astype(np.float32))
        image_points.append(detection.image_points.astype(np.float32))
    if size is None:
        raise CalibrationError("no readable image among the views"
                               + (f" ({rejected[0]['view']}: {rejected[0]['reason']})"
                                  if rejected else ""))
    if len(names) < min_views:
        reasons = "; ".join(f"{Path(r['view']).name}: {r['reason']}" for r in rejected[:3])
        raise CalibrationError(f"the {_pattern_name(target)} was found in {len(names)} of "
                               f"{len(views)} views, need ≥ {min_views} ({reasons})")
    result = _fit(names, object_points, image_points, size, flags)
    if outlier_factor is not None:
        rms = np.array([result.per_view_rms_px[n] for n in names])
        limit = outlier_factor * float(np.median(rms))
        keep = rms <= limit
        if not keep.all() and keep.sum() >= min_views:
            for name, value in zip(names, rms):
                if value > limit:
                    rejected.append({"view": name, "reason": f"outlier: RMS {value:.3f} px > "
                                     f"{outlier_factor:g} × median ({limit:.3f} px)"})
            names = [n for n, k in zip(names, keep) if k]
            object_points = [o for o, k in zip(object_points, keep) if k]
            image_points = [i for i, k in zip(image_points, keep) if k]
            result = _fit(names, object_points, image_points, size, flags)
    result.views_rejected = rejected
    return result


def _fit(names, object_points, image_points, size, flags) -> IntrinsicsResult:
    try:
        rms, camera_matrix, dist, rvecs, tvecs = cv2.calibrateCamera(
            object_points, image_points, size, None, None, flags=flags)
    except cv2.error as exc:
        raise CalibrationError(f"calibrateCamera failed: {str(exc).strip().splitlines()[-1]}") \
            from None
    dist = np.asarray(dist, dtype=np.float64).ravel()
    dist = np.concatenate([dist, np.zeros(max(0, 5 - dist.size))])[:5]
    per_view = _per_view_rms(object_points, image_points, rvecs, tvecs, camera_matrix, dist)
    log.info("intrinsics from %d views: RMS %.4f px", len(names), rms)
    return IntrinsicsResult(np.asarray(camera_matrix, dtype=np.float64), dist, float(rms),
                            dict(zip(names, map(float, per_view))), list(names), [], size,
                            [np.asarray(r).ravel() for r in rvecs],
                            [np.asarray(t).ravel() for t in tvecs])
