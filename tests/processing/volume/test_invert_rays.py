"""`processing.volume.resample.invert_rays` against the analytic orthographic calibration
(`tests.calibrations.write_orthographic_calibration`: pixel (u, v) sees (0.1 u, 0.1 v, z)):
points in the field come back at their pixel, points outside it are NaN — and no
floating-point warning escapes (a singular Newton step is masked, not divided)."""
from __future__ import annotations

import warnings

import numpy as np

from processing.calibration.calibration_file import load_calibration
from processing.volume.resample import invert_rays
from tests.calibrations import write_orthographic_calibration


def test_points_in_and_outside_the_field_without_a_floating_point_warning(tmp_path):
    calibration = load_calibration(write_orthographic_calibration(tmp_path / "c.npz", 32, 24))
    inside = np.array([[0.5, 0.7, 3.0], [2.95, 0.05, 10.0], [1.234, 1.8, 0.0]])
    outside = np.array([[5.0, 1.0, 2.0],       # u = 50 > 31: clipped, the Jacobian singular
                        [-1.0, 1.0, 2.0],      # u = −10
                        [1.0, 4.0, 2.0],       # v = 40 > 23
                        [9.0, 9.0, 2.0]])      # both
    points = np.vstack([inside, outside])
    start = np.column_stack([points[:, 0] / 0.1 + 0.7, points[:, 1] / 0.1 - 0.4])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            uv = invert_rays(calibration, points, start)
    assert np.allclose(uv[:3], inside[:, :2] / 0.1, atol=1e-6)
    assert np.isnan(uv[3:]).all()
