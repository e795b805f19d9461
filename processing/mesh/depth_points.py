"""A depth map of one sweep turned into surface points through a scanner calibration.

The viewer's 3D page shows these points: each finite depth t(u, v) (a fractional frame index)
is mapped to the sheet index of the calibration's sheet model, triangulated with the pixel's
ray (seed §3.4.3, Eq. 3.5/3.6) and turned into the object's frame (turntable angle 0).
"""
from __future__ import annotations

import numpy as np

from processing.calibration.calibration_file import ScannerCalibration
from processing.calibration.compatibility import check_calibration_fits
from processing.calibration.triangulation import FrameTriangulator
from processing.mesh.merge import to_object_frame
from processing.mesh.surface import frames_to_sheets


def triangulate_depth(calibration: ScannerCalibration, depth: np.ndarray, sheets: np.ndarray,
                      angle_rad: float, *, sheet_count: int | None = None) -> np.ndarray:
    """(N, 3) object-frame points (mm) of the finite values of ``depth`` (V, U).

    Parameters
    ----------
    sheets
        The sheet index of each frame of the sweep (depth t is interpolated between them).
    angle_rad
        The turntable angle of the sweep.
    sheet_count
        Sheets per full sweep of the recording projector, checked against the calibration's.

    Raises
    ------
    CalibrationMismatch
        The calibration is for another resolution or another sheet count.
    """
    depth = np.asarray(depth)
    check_calibration_fits(calibration, resolution=(depth.shape[1], depth.shape[0]),
                           sheet_count=sheet_count, data_name="the depth map's frames")
    triangulator = FrameTriangulator(calibration.rays, calibration.sheets,
                                     calibration.volume_bounds_mm)
    points = triangulator(frames_to_sheets(depth, sheets))
    good = np.isfinite(points).all(axis=2)
    return to_object_frame(points[good], angle_rad)
