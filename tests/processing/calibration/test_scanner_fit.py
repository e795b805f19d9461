"""The stages of `calibrate_scanner`, one by one, against the analytic rig of conftest.py.

The images are traced through the refractive camera of conftest.py (dot plate, curved laser
sheets glowing in the liquid up to the plate), so every stage is checked against geometry
the code under test does not share: where the true rays meet the plate, the true sheets.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from processing.calibration.captures import OrientationCaptures
from processing.calibration.errors import CalibrationError
from processing.calibration.scanner_fit import (MIN_SHEETS, OrientationDetections,
                                                calibrate_scanner, calibration_metadata,
                                                check_captures, detect_sheet_curves,
                                                fit_baseline, fit_rays, fit_sheets,
                                                locate_target, unused_sheet_warnings)
from processing.calibration.targets import grid_world_points, load_target, rotation_about_y
from tests.processing.calibration.conftest import (CurvedSheets, RefractiveCamera, plate_plane,
                                                   render_plate, render_sheet)

SHEETS = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
FULL_SCALE = 4095.0


@pytest.fixture(scope="module")
def target():
    return load_target("dots-10mm")


@pytest.fixture(scope="module")
def captures(small_camera, curved_sheets):
    """The plate at 0° and 180° with six sheets each, traced through the wall."""
    return [OrientationCaptures(angle, render_plate(small_camera, angle, supersample=2),
                                {t: render_sheet(small_camera, angle, curved_sheets, t,
                                                 supersample=2) for t in SHEETS})
            for angle in (0.0, math.pi)]


@pytest.fixture(scope="module")
def located(captures, target):
    shape = check_captures(captures)
    return [locate_target(c, target, shape, full_scale=FULL_SCALE) for c in captures]


@pytest.fixture(scope="module")
def detected(captures, located):
    return [detect_sheet_curves(c, o, full_scale=FULL_SCALE) for c, o in zip(captures, located)]


def _ray_errors_mm(camera: RefractiveCamera, rays, z_values=(-20.0, 0.0, 20.0)) -> np.ndarray:
    """Distances between fitted and true rays where they cross planes z = const."""
    vv, uu = np.nonzero(rays.calibrated)
    p, d = camera.water_ray(uu.astype(float), vv.astype(float))
    o, e = rays.origin[vv, uu], rays.direction[vv, uu]
    return np.concatenate([np.linalg.norm((p + d * ((z - p[:, 2:3]) / d[:, 2:3]))
                                          - (o + e * ((z - o[:, 2:3]) / e[:, 2:3])), axis=1)
                           for z in z_values])


# --- 1. check_captures -------------------------------------------------------------------------

def test_check_captures_returns_the_shared_shape_and_refuses_mixed_frames():
    grey = np.zeros((24, 32), np.uint16)
    one = OrientationCaptures(0.0, grey, {1.0: grey})
    assert check_captures([one, replace(one, angle_rad=math.pi)]) == (24, 32)
    with pytest.raises(CalibrationError, match="no target captures"):
        check_captures([])
    with pytest.raises(CalibrationError, match="differ in resolution"):
        check_captures([one, OrientationCaptures(math.pi, grey, {2.0: grey[:, :30]})])
    with pytest.raises(CalibrationError, match="2-D grey"):
        check_captures([OrientationCaptures(0.0, np.zeros((24, 32, 3)), {})])
    with pytest.raises(CalibrationError, match=r"orientations repeat: \[0.0, 180.0, 0.0\]"):
        check_captures([one, replace(one, angle_rad=math.pi), replace(one, label="again")])


# --- 2. locate_target --------------------------------------------------------------------------

def test_the_located_grid_and_target_map_lie_where_the_true_rays_meet_the_plate(
        small_camera, captures, located, target):
    for capture, found in zip(captures, located):
        assert found.grid.points.shape == (target.rows, target.cols, 2)
        point, normal = plate_plane(capture.angle_rad)
        pixels = found.grid.points.reshape(-1, 2)
        seen = small_camera.hit_plane(pixels[:, 0], pixels[:, 1], point, normal)
        grid_error = np.linalg.norm(seen - found.world.reshape(-1, 3), axis=1)
        assert grid_error.max() < 0.1          # measured ≤ 0.04 mm (dot centroids, 320×240)
        vv, uu = np.nonzero(np.isfinite(found.target_map).all(axis=-1))
        assert len(vv) > 10_000
        truth = small_camera.hit_plane(uu.astype(float), vv.astype(float), point, normal)
        map_error = np.linalg.norm(truth - found.target_map[vv, uu], axis=1)
        assert np.sqrt(np.mean(map_error ** 2)) < 0.03 and map_error.max() < 0.1


def test_a_target_that_is_not_found_names_the_orientation_and_why(captures, target):
    dark = replace(captures[1], target_image=np.full_like(captures[1].target_image, 20))
    with pytest.raises(CalibrationError, match="orientation 180°: target not found: .*dark"):
        locate_target(dark, target, dark.target_image.shape, full_scale=FULL_SCALE)


# --- 3. fit_rays -------------------------------------------------------------------------------

def test_rays_through_two_located_orientations_are_the_true_refracted_rays(small_camera,
                                                                         located):
    fit = fit_rays(located)
    assert fit.warnings == []
    assert fit.rays.calibrated.sum() > 10_000
    errors = _ray_errors_mm(small_camera, fit.rays)
    assert np.sqrt(np.mean(errors ** 2)) < 0.05 and errors.max() < 0.2
    # the volume spans both plate faces (z = −20 and +20 mm)
    low, high = fit.volume
    assert low[2] <= -19.9 and high[2] >= 19.9


def test_rays_need_two_orientations_seeing_the_same_pixels_and_warn_of_one_face(
        small_camera, located, target):
    with pytest.raises(CalibrationError, match=r"only one orientation \(0°\)"):
        fit_rays(located[:1])
    left, right = (o.target_map.copy() for o in located)
    left[:, small_camera.width // 2:] = np.nan
    right[:, :small_camera.width // 2] = np.nan
    with pytest.raises(CalibrationError, match="no pixel sees the target at two"):
        fit_rays([replace(located[0], target_map=left), replace(located[1], target_map=right)])
    turned = OrientationCaptures(math.radians(25), render_plate(small_camera, math.radians(25),
                                                                supersample=2), {})
    same_face = [located[0], locate_target(turned, target, turned.target_image.shape,
                                           full_scale=FULL_SCALE)]
    fit = fit_rays(same_face)
    assert fit.warnings == ["every orientation shows the same face: the calibrated volume is "
                            "thin; add 180°"]
    assert fit.rays.calibrated.any()


# --- 4. detect_sheet_curves --------------------------------------------------------------------

def test_sheet_curves_lie_on_the_true_sheets(located, detected, curved_sheets):
    for before, after in zip(located, detected):
        assert before.curves == {} and after is not before      # a new object
        assert sorted(after.curves) == list(SHEETS) and after.sheet_problems == {}
        for t in SHEETS:
            assert len(after.curves[t]) == len(after.curve_world[t]) > 100
            miss = curved_sheets.miss_mm(after.curve_world[t], t)
            assert np.sqrt(np.mean(miss ** 2)) < 0.08 and np.abs(miss).max() < 0.25


def test_saturated_and_missing_sheets_become_problems_and_warnings(small_camera, captures,
                                                                  located):
    far = CurvedSheets(x0=(200.0, 0.0, 0.0))           # passes beside the plate
    capture = replace(captures[0], sheets={
        1.0: captures[0].sheets[1.0],
        7.0: np.full_like(captures[0].target_image, 4095),
        8.0: render_sheet(small_camera, 0.0, far, 8.0, supersample=2)})
    found = detect_sheet_curves(capture, located[0], full_scale=FULL_SCALE)
    assert sorted(found.curves) == [1.0]
    assert found.sheet_problems[7.0].startswith("saturated: 100.0 % of pixels at full scale")
    assert found.sheet_problems[8.0].startswith("sheet not visible")
    assert unused_sheet_warnings([capture, captures[1]], [found, located[1]]) == [
        f"orientation 0°: sheet(s) 7, 8 not used ({found.sheet_problems[7.0]})"]


# --- 5. fit_sheets -----------------------------------------------------------------------------

def _exact_curves(sheets: CurvedSheets, angle_rad: float, ts, *,
                  noise_mm: float = 0.0) -> OrientationDetections:
    """Curve world points on the plate face at α and on each sheet t (± ``noise_mm`` in x)."""
    point, _ = plate_plane(angle_rad)
    y = np.linspace(15.0, 85.0, 60)
    rng = np.random.default_rng(round(math.degrees(angle_rad)))
    curve_world = {}
    for t in ts:
        z = np.full_like(y, point[2])
        x = sheets.offset(t) - sheets.k * (z + 20.0) + sheets.c * (y - 50.0) ** 2
        curve_world[float(t)] = np.column_stack([x + rng.normal(0, noise_mm, x.shape), y, z])
    empty = np.empty((0, 0, 3))
    return OrientationDetections(angle_rad, None, empty, empty, {}, curve_world)


def test_the_sheet_model_is_the_true_sheet_family(curved_sheets):
    orientations = [_exact_curves(curved_sheets, a, SHEETS, noise_mm=0.01)
                    for a in (0.0, math.pi)]
    captures = [OrientationCaptures(a, np.zeros((2, 2)), dict.fromkeys(SHEETS))
                for a in (0.0, math.pi)]
    fit = fit_sheets(orientations, captures)
    # the family is quadratic in t: a higher order does not predict held-out sheets better
    assert fit.model.name == "eq3.4-t2" and fit.sheets_used == list(SHEETS)
    assert fit.warnings == [] and "eq3.4-t2" in fit.report["reason"]
    rng = np.random.default_rng(4)
    x, y, t = rng.uniform(-10, 30, 500), rng.uniform(20, 80, 500), rng.uniform(0, 5, 500)
    error = fit.model.evaluate(x, y, t) - curved_sheets.z(x, y, t)
    assert np.sqrt(np.mean(error ** 2)) < 0.01


def test_too_few_sheets_are_refused_and_one_sided_sheets_are_fitted(curved_sheets):
    captures = [OrientationCaptures(a, np.zeros((2, 2)), dict.fromkeys(SHEETS))
                for a in (0.0, math.pi)]
    few = [_exact_curves(curved_sheets, a, SHEETS[:MIN_SHEETS - 1]) for a in (0.0, math.pi)]
    with pytest.raises(CalibrationError, match=r"only 3 of 6 sheets seen on the target "
                                               r"\(need ≥ 4; 0°: ok; 180°: ok\)"):
        fit_sheets(few, captures)
    with pytest.raises(CalibrationError, match="no sheet images"):
        fit_sheets(few, [replace(c, sheets={}) for c in captures])
    # sheets seen at one orientation only are no problem (the model joins the sheets in t):
    # the calibration plan spreads each orientation's sheets over its own range
    lopsided = [_exact_curves(curved_sheets, 0.0, SHEETS),
                _exact_curves(curved_sheets, math.pi, SHEETS[:4])]
    fit = fit_sheets(lopsided, captures)
    assert fit.warnings == [] and fit.sheets_used == list(SHEETS)


# --- 6. calibration_metadata -------------------------------------------------------------------

def test_the_metadata_records_the_fit(located, detected, captures, target):
    rays = fit_rays(located).rays
    sheets = fit_sheets(detected, captures)
    meta = calibration_metadata(target, detected, rays, sheets, sheet_edge="falling",
                                extra={"source_session": "s", "sheet_count": 6})
    assert meta["target"] == target.to_json()
    assert meta["orientations_deg"] == [0.0, 180.0] and meta["sheets_used"] == list(SHEETS)
    assert meta["sheet_edge"] == "falling" and meta["sheet_selection"] is sheets.report
    # a line through the two points of each pixel fits them exactly
    assert meta["residuals"]["ray_rms_mm"] < 1e-6
    assert meta["residuals"]["sheet_rms_mm"] == sheets.model.residual_rms_mm < 0.1
    assert sorted(meta["residuals"]["per_sheet_rms_mm"]) == ["0", "1", "2", "3", "4", "5"]
    assert meta["pixels_calibrated"] == int(rays.calibrated.sum())
    assert (meta["source_session"], meta["sheet_count"]) == ("s", 6)


# --- 7. fit_baseline ---------------------------------------------------------------------------

def test_the_baseline_recovers_a_pinhole_camera_and_planar_sheets_without_a_wall(target):
    """Without refraction (all indices 1) the baseline's model is the truth."""
    camera = RefractiveCamera(width=320, height=240, focal_px=450.0, n_glass=1.0,
                              n_water=1.0)
    planar = CurvedSheets(x0=(0.0, 6.0, 0.0), c=0.0)
    orientations = []
    for angle in (0.0, math.pi):
        world = grid_world_points(target, angle)
        normal = rotation_about_y(angle) @ np.array([0.0, 0.0, -1.0])
        pixels = camera.project(world.reshape(-1, 3), normal).reshape(*world.shape[:2], 2)
        exact = _exact_curves(planar, angle, SHEETS)
        curves = {t: camera.project(w, normal) for t, w in exact.curve_world.items()}
        grid = type("Grid", (), {"points": pixels})()
        orientations.append(OrientationDetections(angle, grid, world, np.empty((0, 0, 3)),
                                                  curves, exact.curve_world))
    calibration, fitted = fit_baseline(orientations, target, (320, 240),
                                       np.array([[-60.0, 0.0, -25.0], [60.0, 100.0, 25.0]]))
    assert fitted.rms_px < 1e-3
    np.testing.assert_allclose(fitted.centre, camera.centre, atol=0.05)
    assert calibration.sheets.residual_rms_mm < 1e-3
    assert calibration.metadata["model"] == "pinhole camera + planar sheets"
    vv, uu = np.mgrid[0:240:17, 0:320:23]
    truth = camera.pixel_direction(uu.astype(float), vv.astype(float))
    got = calibration.rays.direction[vv, uu]
    assert np.degrees(np.arccos(np.clip(np.sum(truth * got, axis=-1), -1, 1))).max() < 1e-3
    bare = [replace(o, curves={}) for o in orientations]
    with pytest.raises(CalibrationError, match="no sheet curves for the planar baseline"):
        fit_baseline(bare, target, (320, 240), np.zeros((2, 3)))


# --- all stages --------------------------------------------------------------------------------

def test_calibrate_scanner_recovers_the_true_rays_and_sheets(small_camera, captures, target,
                                                            curved_sheets):
    fit = calibrate_scanner(captures, target, full_scale=FULL_SCALE)
    assert fit.warnings == [] and fit.calibration.sheets.name == "eq3.4-t2"
    assert [len(o.curves) for o in fit.orientations] == [len(SHEETS)] * 2
    errors = _ray_errors_mm(small_camera, fit.calibration.rays)
    assert np.sqrt(np.mean(errors ** 2)) < 0.05
    rng = np.random.default_rng(5)
    x, y, t = rng.uniform(-10, 30, 500), rng.uniform(20, 80, 500), rng.uniform(0, 5, 500)
    sheet_error = fit.calibration.sheets.evaluate(x, y, t) - curved_sheets.z(x, y, t)
    assert np.sqrt(np.mean(sheet_error ** 2)) < 0.1         # z along a 45° sheet
    assert fit.baseline is not None and fit.baseline_camera.rms_px > 0
    with pytest.raises(CalibrationError, match="sheet_edge must be one of falling, rising"):
        calibrate_scanner(captures, target, sheet_edge="up")
