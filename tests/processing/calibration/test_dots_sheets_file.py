"""Dot-grid detection, laser-line detection and the calibration file."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from processing.calibration.calibration_file import (ScannerCalibration, load_calibration,
                                                     save_calibration)
from processing.calibration.dots import detect_dot_grid
from processing.calibration.errors import CalibrationError
from processing.calibration.rays import RayField
from processing.calibration.sheets import detect_sheet_curve, fit_sheet_model
from processing.calibration.targets import load_target


def _dot_image(centres, radius=6.0, shape=(480, 640), supersample=8):
    """Dark dots at sub-pixel ``centres`` on a bright plate, anti-aliased by supersampling."""
    big = np.full((shape[0] * supersample, shape[1] * supersample), 220, np.uint8)
    for u, v in centres.reshape(-1, 2):
        cv2.circle(big, (int(round(((u + 0.5) * supersample - 0.5) * 16)),
                         int(round(((v + 0.5) * supersample - 0.5) * 16))),
                   int(radius * supersample * 16), 30, -1, shift=4)
    image = cv2.resize(big, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    return image.astype(np.uint16) * 16      # 12-bit-like values in uint16


def _grid_centres(target, seed=0):
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:target.rows, 0:target.cols].astype(float)
    u = 150 + cols * 31.3 + 0.4 * rows + rng.uniform(-0.5, 0.5, rows.shape)
    v = 100 + rows * 30.7 - 0.3 * cols + rng.uniform(-0.5, 0.5, rows.shape)
    return np.stack([u, v], axis=-1)


def test_dot_grid_sub_pixel():
    target = load_target("dots-10mm")
    truth = _grid_centres(target)
    detection = detect_dot_grid(_dot_image(truth), target, full_scale=4095)
    assert detection.found, detection.reason
    assert detection.points.shape == (target.rows, target.cols, 2)
    error = np.linalg.norm(detection.points - truth, axis=-1)
    assert error.max() < 0.08


@pytest.mark.parametrize("change, reason", [
    (lambda im: im // 40, "too dark"),
    (lambda im: np.full_like(im, 4095), "saturated"),
    (lambda im: cv2.GaussianBlur(im.astype(np.float32), (0, 0), 6).astype(np.uint16), "blurred"),
    (lambda im: np.where(np.arange(im.shape[1])[None] > 300, 220 * 16, im).astype(np.uint16),
     "too few points"),
])
def test_dot_grid_failure_reasons(change, reason):
    target = load_target("dots-10mm")
    detection = detect_dot_grid(change(_dot_image(_grid_centres(target))), target,
                                full_scale=4095)
    assert not detection.found and reason in detection.reason


def test_laser_curve_sub_pixel_over_dot_pattern():
    target = load_target("dots-10mm")
    background = _dot_image(_grid_centres(target)).astype(np.float64)
    v = np.arange(480, dtype=float)
    centre = 320 + 25 * np.sin(v / 150) + 0.0004 * (v - 240) ** 2
    u = np.arange(640, dtype=float)
    line = 1500 * np.exp(-0.5 * ((u[None] - centre[:, None]) / 1.2) ** 2)
    image = background * 0.6 + line + np.random.default_rng(0).normal(0, 8, background.shape)
    # With the laser-off frame of the same view the pattern cancels exactly.
    points = detect_sheet_curve(image, background=background * 0.6, line_width_px=3.0)
    assert len(points) > 450
    error = np.abs(points[:, 0] - np.interp(points[:, 1], v, centre))
    assert np.sqrt(np.mean(error ** 2)) < 0.05
    # Without it a row-wise top-hat removes the pattern; dot edges next to the line bias
    # some rows by up to ~1 px (a known limit: capture a laser-off frame).
    points = detect_sheet_curve(image, line_width_px=3.0)
    assert len(points) > 400
    error = np.abs(points[:, 0] - np.interp(points[:, 1], v, centre))
    assert np.median(error) < 0.1 and np.percentile(error, 95) < 1.5
    with pytest.raises(CalibrationError, match="laser line not visible"):
        detect_sheet_curve(background * 0.6)


def _calibration(shape=(6, 8)):
    rng = np.random.default_rng(0)
    direction = rng.normal(size=(*shape, 3)) + [0, 0, 5]
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    direction[0, 0] = np.nan
    rays = RayField(rng.normal(size=(*shape, 3)), direction, np.zeros(shape), np.full(shape, 2))
    x, y, t = rng.uniform(-5, 5, (3, 200))
    sheets = fit_sheet_model(np.column_stack([x, y, x + y + t]), np.round(t))
    return ScannerCalibration(rays, sheets, np.array([[-10.0, -10, -10], [10, 10, 10]]),
                              {"target": load_target("dots-10mm").to_json(),
                               "orientations_deg": [0, 180]})


def test_calibration_file_round_trip(tmp_path):
    path = save_calibration(tmp_path / "calib.npz", _calibration())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calib.npz"]   # no temp left
    loaded = load_calibration(path, expected_resolution=(8, 6))
    np.testing.assert_array_equal(loaded.rays.direction, _calibration().rays.direction)
    assert loaded.metadata["camera_resolution"] == [8, 6]
    assert loaded.metadata["orientations_deg"] == [0, 180]
    assert loaded.sheets.name == "eq3.4-t2"
    with np.load(path, allow_pickle=False) as data:
        assert json.loads(str(data["metadata_json"]))["software_version"]


def test_calibration_file_refusals(tmp_path):
    path = save_calibration(tmp_path / "calib.npz", _calibration())
    with pytest.raises(CalibrationError, match=r"calib.npz: field 'camera_resolution': "
                                               r"expected 640×480"):
        load_calibration(path, expected_resolution=(640, 480))
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    bad = dict(arrays, ray_origin=arrays["ray_origin"].astype(np.float32))
    np.savez(tmp_path / "dtype.npz", **bad)
    with pytest.raises(CalibrationError, match="field 'ray_origin': expected float64"):
        load_calibration(tmp_path / "dtype.npz")
    meta = json.loads(str(arrays["metadata_json"]))
    meta["software_version"] = "99.0"
    np.savez(tmp_path / "new.npz", **dict(arrays, metadata_json=np.str_(json.dumps(meta))))
    with pytest.raises(CalibrationError, match="software_version"):
        load_calibration(tmp_path / "new.npz")
    missing = {k: v for k, v in arrays.items() if k != "sheet_coefficients"}
    np.savez(tmp_path / "missing.npz", **missing)
    with pytest.raises(CalibrationError, match="missing field.*sheet_coefficients"):
        load_calibration(tmp_path / "missing.npz")
    with pytest.raises(CalibrationError, match="nothing.npz: calibration file not found"):
        load_calibration(tmp_path / "nothing.npz")
