"""The ray fit keeps a pixel only where its target points span half the calibrated depth
(`scanner_fit.MIN_RAY_EXTENT_FRACTION`): a line through two plates a few mm apart would be
extrapolated across the volume (volume-mode calibrations: two front plates at 340° and 320°)."""
from __future__ import annotations

import numpy as np
import pytest

from processing.calibration.errors import CalibrationError
from processing.calibration.rays import fit_pixel_rays
from processing.calibration.scanner_fit import (MIN_RAY_EXTENT_FRACTION, OrientationDetections,
                                                fit_rays)

SHAPE = (20, 30)


def _true_rays():
    v, u = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    origin = np.stack([0.5 * (u - 15), 0.5 * (v - 10), np.zeros_like(u)], axis=-1)
    direction = np.stack([0.01 * (u - 15), 0.005 * (v - 10), np.ones_like(u)], axis=-1)
    return origin, direction / np.linalg.norm(direction, axis=-1, keepdims=True)


def _plane_map(z: float, columns: slice = slice(None)) -> np.ndarray:
    """Where each pixel's true ray meets the plane at depth z (NaN outside ``columns``)."""
    origin, direction = _true_rays()
    points = origin + ((z - origin[..., 2]) / direction[..., 2])[..., None] * direction
    out = np.full_like(points, np.nan)
    out[:, columns] = points[:, columns]
    return out


def _orientation(target_map: np.ndarray, angle_deg: float) -> OrientationDetections:
    return OrientationDetections(np.radians(angle_deg), None, None, target_map)


def test_pixels_seeing_only_two_close_plates_stay_uncalibrated():
    # two front plates 8 mm apart over the whole image, a back plate over its left half
    maps = [_plane_map(-30.0), _plane_map(-22.0), _plane_map(27.0, slice(0, 15))]
    fit = fit_rays([_orientation(m, a) for m, a in zip(maps, (340, 320, 160))])
    assert np.allclose(fit.volume[:, 2], [-30.0, 27.0])
    assert MIN_RAY_EXTENT_FRACTION * 57.0 > 8.0          # the rule separates the two cases
    calibrated = fit.rays.calibrated
    assert calibrated[:, :15].all() and not calibrated[:, 15:].any()
    # where kept, the rays are the true ones (noise-free points on them)
    origin, direction = _true_rays()
    assert np.allclose(fit.rays.direction[:, :15], direction[:, :15], atol=1e-9)
    offset = fit.rays.origin[:, :15] - origin[:, :15]
    assert np.allclose(np.cross(offset, direction[:, :15]), 0.0, atol=1e-9)
    # without the rule the right half would be calibrated from the two close plates alone
    assert fit_pixel_rays(maps).calibrated[:, 15:].all()


def test_front_and_back_plates_calibrate_every_pixel_seeing_both():
    maps = [_plane_map(-30.0), _plane_map(27.0)]
    fit = fit_rays([_orientation(m, a) for m, a in zip(maps, (0, 180))])
    assert fit.rays.calibrated.all()


def test_no_pixel_spanning_the_depth_is_refused_with_the_reason():
    # the front plates on the left of the image, the back plate on the right only
    maps = [_plane_map(-30.0, slice(0, 15)), _plane_map(-22.0, slice(0, 15)),
            _plane_map(27.0, slice(15, 30))]
    with pytest.raises(CalibrationError, match="no pixel sees the target at two orientations "
                                               "far enough apart in depth .*57 mm"):
        fit_rays([_orientation(m, a) for m, a in zip(maps, (340, 320, 160))])
