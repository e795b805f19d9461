"""How good a scanner calibration is, against a simulated session's ground truth.

The truth comes from the stored rig (``ground_truth`` attributes of a ``simulate
calibration`` session): the true viewing ray of every pixel in the liquid
(`processing.rig.ground_truth.true_viewing_rays`) and the true curved sheets, inverted per
point by the projector model (``GalvoProjector.sheet_coordinates``). Nothing here uses the
calibration's own fit.

- ``ray_error_mm``: RMS distance of points on the calibrated rays from the true rays,
  sampled at evenly spaced depths across the calibrated volume;
- ``triangulation_error_mm``: RMS distance between the true intersection of a pixel's true
  ray with a true sheet t (t spanning the calibrated sheets, fractional ones included) and
  what the calibration triangulates for (u, v, t), over intersections inside the volume.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from processing.calibration.calibration_file import ScannerCalibration
from processing.calibration.errors import CalibrationError
from processing.calibration.triangulation import triangulate
from processing.rig.description import RigGeometry
from processing.rig.ground_truth import true_viewing_rays
from processing.rig.scene import SceneSetup


class GroundTruth:
    """The true rays and sheets of a simulated session (its ``ground_truth`` attribute)."""

    def __init__(self, truth: dict[str, Any], width: int, height: int):
        try:
            setup = SceneSetup.from_json(truth["setup"])
            sheets = truth["sheets"]
            self.sheet_count = int(sheets["sheet_count"])
            self.galvo_range = tuple(float(v) for v in sheets["galvo_range_rad"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"ground truth incomplete: {exc}") from None
        self.geometry = RigGeometry(setup.rig, width, height, setup.mode)
        self.origin, self.direction = true_viewing_rays(self.geometry)

    def galvo(self, t: np.ndarray) -> np.ndarray:
        first, last = self.galvo_range
        return first + (last - first) * np.asarray(t, float) / max(self.sheet_count - 1, 1)

    def sheet_galvo_at(self, points: np.ndarray) -> np.ndarray:
        """Galvo angle of the sheet through each point (NaN outside the liquid)."""
        coords = self.geometry.projector.sheet_coordinates(points, self.geometry.n_liquid)
        return np.where(coords.valid, coords.galvo_rad, np.nan)

    def intersections(self, pixels: np.ndarray, t: np.ndarray, s_range: tuple[float, float],
                      iterations: int = 60) -> np.ndarray:
        """True points ``(N, 3)`` where pixel (u, v)'s true ray meets true sheet t (bisection).

        ``s_range`` bounds the distance along the ray from its wall entry point; NaN where
        the sheet does not cross the ray in that range.
        """
        u, v = pixels[:, 0].astype(int), pixels[:, 1].astype(int)
        o, d = self.origin[v, u], self.direction[v, u]
        target = self.galvo(t)
        lo = np.full(len(o), s_range[0])
        hi = np.full(len(o), s_range[1])
        f_lo = self.sheet_galvo_at(o + lo[:, None] * d) - target
        f_hi = self.sheet_galvo_at(o + hi[:, None] * d) - target
        ok = np.isfinite(f_lo) & np.isfinite(f_hi) & (np.sign(f_lo) != np.sign(f_hi))
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            f_mid = self.sheet_galvo_at(o + mid[:, None] * d) - target
            left = np.sign(f_mid) == np.sign(f_lo)
            lo = np.where(left, mid, lo)
            f_lo = np.where(left, f_mid, f_lo)
            hi = np.where(left, hi, mid)
        s = 0.5 * (lo + hi)
        points = o + s[:, None] * d
        points[~ok] = np.nan
        return points


def _pixel_sample(mask: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    vv, uu = np.nonzero(mask)
    if len(vv) == 0:
        raise CalibrationError("no calibrated pixel to evaluate")
    pick = rng.choice(len(vv), size=min(count, len(vv)), replace=False)
    return np.column_stack([uu[pick], vv[pick]])


def evaluate_calibration(calibration: ScannerCalibration, truth: GroundTruth, *,
                         pixels: np.ndarray, sheets: np.ndarray, depths: int = 9,
                         ) -> dict[str, Any]:
    """Ray and triangulation errors (mm) of ``calibration`` at ``pixels`` ``(N, 2)`` and
    sheet indices ``sheets``, over the calibration's volume (see the module notes)."""
    volume = np.asarray(calibration.volume_bounds_mm, float)
    u, v = pixels[:, 0], pixels[:, 1]
    rays = calibration.rays
    o_cal, d_cal = rays.origin[v, u], rays.direction[v, u]
    o_true, d_true = truth.origin[v, u], truth.direction[v, u]
    z = np.linspace(volume[0, 2], volume[1, 2], depths)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (z[None, :] - o_cal[:, 2:3]) / d_cal[:, 2:3]
        points = o_cal[:, None, :] + s[..., None] * d_cal[:, None, :]          # (N, Z, 3)
        rel = points - o_true[:, None, :]
        distance = np.linalg.norm(np.cross(rel, d_true[:, None, :]), axis=-1)
    distance = distance[np.isfinite(distance)]
    # triangulation: each pixel against every sheet
    pu = np.repeat(pixels, len(sheets), axis=0)
    pt = np.tile(np.asarray(sheets, float), len(pixels))
    span = float(np.linalg.norm(volume[1] - volume[0]))
    entry = truth.origin[pu[:, 1], pu[:, 0], 2]
    start = max(0.0, float(np.nanmin(volume[0, 2] - entry)) - 5.0)
    true_points = truth.intersections(pu, pt, (start, start + span + 300.0))
    inside = np.isfinite(true_points).all(axis=1)
    inside &= ((true_points >= volume[0]) & (true_points <= volume[1])).all(axis=1)
    found = triangulate(rays, calibration.sheets, pu[inside, 0], pu[inside, 1], pt[inside],
                        volume=volume)
    error = np.linalg.norm(found - true_points[inside], axis=1)
    valid = np.isfinite(error)
    return {
        "ray_error_mm": float(np.sqrt(np.mean(distance ** 2))) if distance.size else None,
        "ray_error_max_mm": float(distance.max()) if distance.size else None,
        "triangulation_error_mm": (float(np.sqrt(np.mean(error[valid] ** 2)))
                                   if valid.any() else None),
        "triangulation_error_p95_mm": (float(np.percentile(error[valid], 95))
                                       if valid.any() else None),
        "triangulated_fraction": float(valid.mean()) if len(valid) else 0.0,
        "intersections": int(inside.sum()),
    }


def ground_truth_report(calibration: ScannerCalibration, truth_attributes: dict[str, Any], *,
                        baseline: ScannerCalibration | None = None, pixels: int = 4000,
                        sheet_samples: int = 15, seed: int = 0) -> dict[str, Any]:
    """``ground_truth`` figures of a calibration (and its baseline) on the same samples.

    Pixels: a random sample of the calibrated ones; sheets: ``sheet_samples`` evenly spaced
    (fractional) indices between the first and the last sheet the calibration used.
    """
    width, height = calibration.resolution
    truth = GroundTruth(truth_attributes, width, height)
    rng = np.random.default_rng(seed)
    sample = _pixel_sample(calibration.rays.calibrated, pixels, rng)
    used = calibration.metadata.get("sheets_used") or sorted(calibration.sheets.per_sheet_rms_mm)
    if not used:
        raise CalibrationError("the calibration names no sheets to evaluate")
    sheets = np.linspace(min(used), max(used), sheet_samples)
    report = evaluate_calibration(calibration, truth, pixels=sample, sheets=sheets)
    report.update(pixels_sampled=len(sample), sheets_sampled=[float(round(t, 3)) for t in sheets])
    if baseline is not None:
        base = evaluate_calibration(baseline, truth, pixels=sample, sheets=sheets)
        report["baseline"] = {"model": "pinhole camera + planar sheets", **base}
        for key in ("ray_error_mm", "triangulation_error_mm"):
            if report[key] and base[key]:
                report["baseline"][key.replace("_mm", "_ratio")] = base[key] / report[key]
    return report
