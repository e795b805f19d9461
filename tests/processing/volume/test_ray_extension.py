"""The ray field continued past the calibrated pixels (`resample.extend_rays`) and the refusal
of objects beyond it; a reference frame that shows the object is refused."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from processing.calibration.rays import RayField
from processing.volume.params import VolumeError, VolumeParams
from processing.volume.pipeline import reconstruct_volume
from processing.volume.resample import extend_rays
from processing.volume.synthetic import render_sweep, sphere, synthetic_volume_calibration


def _cut(calibration, rows: int):
    """The calibration with its lowest ``rows`` image rows uncalibrated (a target above the
    turntable)."""
    rays = calibration.rays
    origin, direction = rays.origin.copy(), rays.direction.copy()
    origin[-rows:] = np.nan
    direction[-rows:] = np.nan
    return replace(calibration, rays=RayField(origin, direction, rays.residual_mm, rays.count))


def test_continued_rays_match_the_true_ones():
    truth = synthetic_volume_calibration(160, 120, 64, bow=0.0)
    cut = _cut(truth, 20)
    extended, info = extend_rays(cut, 12)
    assert info["pixels"] == 12 * 160
    new = extended.rays
    rows = slice(120 - 20, 120 - 8)
    assert np.isfinite(new.direction[rows]).all() and np.isnan(new.direction[-8:]).all()
    # the same lines: the true ray's points at the volume's planes
    for z in (-10.0, 10.0):
        s_new = (z - new.origin[rows, :, 2]) / new.direction[rows, :, 2]
        s_true = (z - truth.rays.origin[rows, :, 2]) / truth.rays.direction[rows, :, 2]
        p_new = new.origin[rows] + s_new[..., None] * new.direction[rows]
        p_true = truth.rays.origin[rows] + s_true[..., None] * truth.rays.direction[rows]
        assert np.abs(p_new - p_true).max() < 1e-3
    assert np.array_equal(new.origin[:100], cut.rays.origin[:100], equal_nan=True)
    assert extended.volume_bounds_mm[0][1] <= cut.volume_bounds_mm[0][1]


def test_an_object_below_the_calibrated_rows_needs_the_extension():
    calibration = synthetic_volume_calibration(128, 96, 48)
    # the sphere reaches v ≈ 78, below the calibrated rows (v < 72), within the 9.6 px extension
    frames = render_sweep(calibration, sphere((0.0, -1.0, 0.0), 5.0), sheets=48)
    cut = _cut(calibration, 24)
    with pytest.raises(VolumeError, match="larger than the calibrated volume"):
        reconstruct_volume(frames, cut, VolumeParams(ray_extension=0.0))
    result = reconstruct_volume(frames, cut, VolumeParams(ray_extension=0.1), voxel_mm=0.2)
    assert result.ray_extension["pixels"] > 0
    expected = 4 / 3 * np.pi * 5.0 ** 3 / 0.2 ** 3
    assert result.object_voxels == pytest.approx(expected, rel=0.05)


def test_a_reference_frame_showing_the_object_is_refused():
    calibration = synthetic_volume_calibration(128, 96, 48)
    frames = render_sweep(calibration, sphere((0.0, 0.0, 0.0), 8.0), sheets=48)
    with pytest.raises(VolumeError, match="no reference frame"):
        reconstruct_volume(frames[12:36], calibration)
