"""Camera intrinsics: the real ciclop captures against their README reference; synthetic
ChArUco and circle-grid views rendered through a known pinhole camera; failure reasons."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from processing.calibration.errors import CalibrationError
from processing.calibration.intrinsics import View, calibrate_intrinsics, read_views
from processing.calibration.targets import TargetDefinition, load_target

# README of shared/data/calibration/ciclop-chessboard (as stored, 960 wide).
REFERENCE = {"rms_px": 0.2415, "fx": 1429.67, "fy": 1430.39, "cx": 478.03, "cy": 642.60}


def test_ciclop_chessboard_reproduces_reference(shared_dir):
    files = sorted((shared_dir / "data/calibration/ciclop-chessboard").glob("frame*.jpg"))
    assert len(files) == 16
    result = calibrate_intrinsics(read_views(files),
                                  TargetDefinition("ciclop", "chessboard", 6, 11, 1.0))
    assert len(result.views_used) == 16 and result.views_rejected == []
    assert result.image_size == (960, 1280)
    assert result.fx == pytest.approx(REFERENCE["fx"], rel=1e-3)
    assert result.fy == pytest.approx(REFERENCE["fy"], rel=1e-3)
    assert abs(result.cx - REFERENCE["cx"]) < 1 and abs(result.cy - REFERENCE["cy"]) < 1
    assert abs(result.rms_px - REFERENCE["rms_px"]) < 0.01
    assert np.sqrt(np.mean(np.square(list(result.per_view_rms_px.values())))) == \
        pytest.approx(result.rms_px, rel=0.02)


def test_outliers_dropped_and_refit(shared_dir):
    files = sorted((shared_dir / "data/calibration/ciclop-chessboard").glob("frame*.jpg"))
    result = calibrate_intrinsics(read_views(files),
                                  TargetDefinition("c", "chessboard", 6, 11, 1.0),
                                  outlier_factor=1.5)
    dropped = [r for r in result.views_rejected if r["reason"].startswith("outlier")]
    assert dropped and len(result.views_used) == 16 - len(dropped)
    assert result.rms_px < REFERENCE["rms_px"]


K_TRUE = np.array([[700.0, 0, 322.0], [0, 705.0, 238.0], [0, 0, 1]])


def _render_views(board_image: np.ndarray, board_size_mm: tuple[float, float], n: int = 8):
    """Warp a flat board image into views of a distortion-free pinhole camera K_TRUE."""
    height_px, width_px = board_image.shape
    mm_per_px = board_size_mm[0] / width_px
    rng = np.random.default_rng(3)
    views = []
    for k in range(n):
        rvec = np.array([rng.uniform(-0.35, 0.35), rng.uniform(-0.35, 0.35), rng.uniform(-0.2, 0.2)])
        rotation, _ = cv2.Rodrigues(rvec)
        centre = np.array([board_size_mm[0] / 2, board_size_mm[1] / 2, 0])
        tvec = np.array([rng.uniform(-15, 15), rng.uniform(-10, 10), rng.uniform(330, 420)]) \
            - rotation @ centre
        # pixel of board image → board mm (origin at the image corner) → camera
        board_px_to_mm = np.array([[mm_per_px, 0, 0], [0, mm_per_px, 0], [0, 0, 1]])
        homography = K_TRUE @ np.column_stack([rotation[:, 0], rotation[:, 1], tvec]) \
            @ board_px_to_mm
        image = cv2.warpPerspective(board_image, homography, (640, 480), flags=cv2.INTER_LINEAR,
                                    borderValue=255)
        views.append(View(f"view{k}", image))
    return views


def _check_k(result):
    assert result.fx == pytest.approx(700.0, rel=0.01)
    assert result.fy == pytest.approx(705.0, rel=0.01)
    assert abs(result.cx - 322.0) < 3 and abs(result.cy - 238.0) < 3
    assert result.rms_px < 0.3


def test_charuco_synthetic_views():
    target = load_target("charuco-7x5-30mm")
    from processing.calibration.intrinsics import charuco_board

    board = charuco_board(target)
    image = board.generateImage((1400, 1000), marginSize=0)
    # The rendered camera has no distortion; fixing it keeps f from trading off against k1–k3
    # over eight views.
    no_distortion = (cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3
                     | cv2.CALIB_ZERO_TANGENT_DIST)
    result = calibrate_intrinsics(_render_views(image, (210.0, 150.0)), target,
                                  flags=no_distortion)
    assert len(result.views_used) == 8
    _check_k(result)


def test_circle_grid_synthetic_views():
    target = load_target("circles-7x6-20mm")
    px_per_mm = 8
    width_mm, height_mm = 160.0, 140.0
    image = np.full((int(height_mm * px_per_mm), int(width_mm * px_per_mm)), 255, np.uint8)
    for r in range(target.rows):
        for c in range(target.cols):
            # board point (c·20, r·20) mm sits at 20 mm + that from the image corner
            centre = ((20 + c * 20) * px_per_mm * 16, (20 + r * 20) * px_per_mm * 16)
            cv2.circle(image, centre, 5 * px_per_mm * 16, 0, -1, cv2.LINE_AA, shift=4)
    views = _render_views(image, (width_mm, height_mm))
    result = calibrate_intrinsics(views, target)
    _check_k(result)


def test_failure_reasons(tmp_path):
    target = TargetDefinition("c", "chessboard", 6, 11, 25.0)
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"not a png")
    blank = View("blank", np.full((480, 640), 128, np.uint8))
    small = View("small", np.zeros((10, 10), np.uint8))
    with pytest.raises(CalibrationError, match=r"found in 0 of 4 views"):
        calibrate_intrinsics([blank, small, *read_views([broken, tmp_path / "gone.png"])],
                             target)
    views = read_views([broken, tmp_path / "gone.png"])
    assert views[0].error.startswith("unreadable file") and views[1].error == "no such file"
    with pytest.raises(CalibrationError, match="no readable image"):
        calibrate_intrinsics(views, target)


def test_rejections_listed(shared_dir):
    files = sorted((shared_dir / "data/calibration/ciclop-chessboard").glob("frame*.jpg"))[:4]
    extra = [View("blank.png", np.full((1280, 960), 200, np.uint8)),
             View("wrong.png", np.zeros((480, 640), np.uint8))]
    result = calibrate_intrinsics([*read_views(files), *extra],
                                  TargetDefinition("c", "chessboard", 6, 11, 1.0))
    reasons = {r["view"]: r["reason"] for r in result.views_rejected}
    assert reasons == {"blank.png": "chessboard 11×6 not found",
                       "wrong.png": "wrong size 640×480, the first view is 960×1280"}
