"""Checking a scanner calibration on a known object: fit a sphere to a scanned sphere.

The validation step of the calibration workflow scans a sphere of known radius, triangulates
its surface through the calibration (`processing.mesh.surface.reconstruct_surface`) and fits
a sphere to the points: the radius error and the RMS distance of the points from the fitted
sphere say how well the calibration measures (a wrong ray or sheet model bends the surface
and changes its size).

`fit_sphere` is a least-squares sphere fit: the algebraic fit (linear in the centre and
c = r² − |centre|²) as the start, then Gauss–Newton on the geometric distances
|p − centre| − r, with a robust re-weighting that ignores stray points.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from processing.calibration.errors import CalibrationError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SphereFit:
    """A fitted sphere: ``centre`` (3,) mm, ``radius_mm``, ``rms_mm`` (geometric residual RMS
    over the inliers), ``points`` used, ``inliers`` kept by the robust weighting."""

    centre: np.ndarray
    radius_mm: float
    rms_mm: float
    points: int
    inliers: int
    iterations: int

    def to_json(self) -> dict[str, Any]:
        return {"centre_mm": [float(v) for v in self.centre], "radius_mm": self.radius_mm,
                "rms_mm": self.rms_mm, "points": self.points, "inliers": self.inliers}


def fit_sphere_algebraic(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Linear least-squares sphere: |p|² = 2 p·c + k, r² = k + |c|²; returns centre, radius."""
    points = _check(points)
    scale = float(np.ptp(points, axis=0).max()) or 1.0
    mean = points.mean(axis=0)
    p = (points - mean) / scale                      # conditioning
    design = np.column_stack([2 * p, np.ones(len(p))])
    rhs = np.sum(p ** 2, axis=1)
    solution, *_ = np.linalg.lstsq(design, rhs, rcond=None)
    centre = solution[:3]
    radius_sq = solution[3] + centre @ centre
    if not radius_sq > 0:
        raise CalibrationError("the points do not lie on a sphere (algebraic fit failed)")
    return centre * scale + mean, float(np.sqrt(radius_sq)) * scale


def _check(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise CalibrationError(f"points must be (N, 3), not shape {points.shape}")
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < 10:
        raise CalibrationError(f"a sphere fit needs at least 10 finite points, got {len(points)}")
    return points


def fit_sphere(points: np.ndarray, *, iterations: int = 50, tolerance_mm: float = 1e-9,
               outlier_k: float | None = 4.0) -> SphereFit:
    """Least-squares sphere through ``points`` ``(N, 3)`` mm (non-finite rows ignored).

    Parameters
    ----------
    points
        Surface points.
    iterations
        Gauss–Newton iterations at most.
    tolerance_mm
        Stop when the update of centre and radius is smaller.
    outlier_k
        Points farther than ``outlier_k`` × 1.4826 × MAD of the residuals from the sphere are
        left out of the next iteration (None: keep all).

    Raises
    ------
    CalibrationError
        Fewer than 10 points, or points that do not determine a sphere (e.g. coplanar).
    """
    points = _check(points)
    centre, radius = fit_sphere_algebraic(points)
    keep = np.ones(len(points), bool)
    done = 0
    for done in range(1, iterations + 1):
        offset = points[keep] - centre
        distance = np.linalg.norm(offset, axis=1)
        if np.any(distance == 0):
            raise CalibrationError("a point lies at the sphere centre: not a sphere")
        residual = distance - radius
        jacobian = np.column_stack([-offset / distance[:, None], -np.ones(len(distance))])
        step, *_ = np.linalg.lstsq(jacobian, -residual, rcond=None)
        centre, radius = centre + step[:3], radius + step[3]
        if outlier_k is not None:
            all_residual = np.linalg.norm(points - centre, axis=1) - radius
            mad = 1.4826 * np.median(np.abs(all_residual - np.median(all_residual)))
            if mad > 0:
                keep = np.abs(all_residual) <= outlier_k * mad + 1e-12
            if keep.sum() < 10:
                keep = np.ones(len(points), bool)
        if np.linalg.norm(step) < tolerance_mm:
            break
    residual = np.linalg.norm(points[keep] - centre, axis=1) - radius
    if not np.isfinite(radius) or radius <= 0:
        raise CalibrationError("the sphere fit did not converge")
    return SphereFit(centre, float(radius), float(np.sqrt(np.mean(residual ** 2))), len(points),
                     int(keep.sum()), done)


def validation_report(points: np.ndarray, true_radius_mm: float) -> dict[str, Any]:
    """The validation figures: ``radius_mm``, ``radius_error_mm`` (fitted − true),
    ``rms_mm`` (points to the fitted sphere), ``points``, ``inliers``, ``centre_mm``."""
    if not true_radius_mm > 0:
        raise CalibrationError(f"true radius must be > 0, got {true_radius_mm!r}")
    fit = fit_sphere(points)
    return {**fit.to_json(), "true_radius_mm": float(true_radius_mm),
            "radius_error_mm": fit.radius_mm - float(true_radius_mm)}


def sphere_residuals(points: np.ndarray, centre: np.ndarray, radius_mm: float) -> np.ndarray:
    """Signed distances ``(N,)`` mm of finite points from a sphere (for a histogram)."""
    points = np.asarray(points, float)
    points = points[np.isfinite(points).all(axis=1)]
    return np.linalg.norm(points - np.asarray(centre, float), axis=1) - float(radius_mm)


def scan_points(frames, frame_records: list[dict[str, Any]], calibration, params=None
                ) -> tuple[np.ndarray, dict[str, Any]]:
    """Surface points of a scan session in the object's frame (turntable angle 0), mm.

    ``frames`` is the session's frame array, ``frame_records`` its capture records: the
    sweeps are detected (`processing.spacetime`), triangulated through ``calibration`` and
    turned back by their turntable angles (`processing.mesh.surface.reconstruct_surface`).
    """
    from processing.mesh.merge import to_object_frame
    from processing.mesh.organized import MeshError
    from processing.mesh.surface import reconstruct_surface, session_orientations
    from processing.spacetime.params import DetectionError

    try:
        orientations = session_orientations(frame_records)
        result = reconstruct_surface(frames, orientations, calibration, params)
    except (DetectionError, MeshError) as exc:
        raise CalibrationError(f"scan: {exc}") from None
    clouds = []
    for orientation in result.orientations:
        points = orientation.points.reshape(-1, 3)
        points = points[np.isfinite(points).all(axis=1)]
        clouds.append(to_object_frame(points, orientation.angle_rad))
    points = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    return points, {"orientations": len(result.orientations), "coverage": result.coverage,
                    "detection_s": round(result.detection_seconds, 3)}


def validate_scan_session(session, calibration, *, true_radius_mm: float | None = None,
                          params=None, with_residuals: bool = False) -> dict[str, Any]:
    """Validate ``calibration`` on a recorded sphere scan (a session folder).

    The true radius is ``true_radius_mm``, else half the ``size_mm`` of a simulated session's
    ground truth. Returns `validation_report` plus the scan's figures (and, with
    ``with_residuals``, ``residuals_mm``: every point's signed distance from the sphere).

    Raises
    ------
    CalibrationError
        Unreadable session, resolution mismatch, no surface found, no true radius.
    """
    from processing.calibration.compatibility import (calibration_mismatch, session_mode,
                                                      session_sheet_count)
    from processing.io.session import FrameError, SessionError, open_session

    try:
        reader = open_session(session)
    except (SessionError, OSError, ValueError) as exc:
        raise CalibrationError(f"{session}: not a readable session: {exc}") from None
    if reader.frames_written == 0 or reader.frame_shape is None:
        raise CalibrationError(f"{session}: the session has no frames")
    height, width = reader.frame_shape[:2]
    problem = calibration_mismatch(calibration, resolution=(width, height),
                                   sheet_count=session_sheet_count(reader.attributes),
                                   mode=session_mode(reader.attributes),
                                   data_name=f"the frames of {session}")
    if problem:
        raise CalibrationError(problem)
    if true_radius_mm is None:
        setup = (reader.attributes.get("ground_truth") or {}).get("setup") or {}
        if setup.get("object") != "sphere" or not setup.get("size_mm"):
            raise CalibrationError(f"{session}: give the sphere's true size (--size-mm): the "
                                   "session does not record a simulated sphere")
        true_radius_mm = 0.5 * float(setup["size_mm"])
    try:
        points, scan = scan_points(reader.frame_source(), reader.frame_records, calibration,
                                   params)
    except FrameError as exc:
        raise CalibrationError(str(exc)) from None
    report = validation_report(points, true_radius_mm)
    report.update(scan=scan, session=str(session))
    if with_residuals:
        report["residuals_mm"] = sphere_residuals(points, report["centre_mm"],
                                                  report["radius_mm"])
    log.info("validation: radius %.4f mm (true %.4f), RMS %.4f mm over %d points",
             report["radius_mm"], true_radius_mm, report["rms_mm"], report["points"])
    return report
