"""Viewing rays and triangulation against the independent refractive camera of conftest.py."""
from __future__ import annotations

import numpy as np
import pytest

from processing.calibration.baseline import fit_pinhole_camera, pinhole_ray_field
from processing.calibration.errors import CalibrationError
from processing.calibration.rays import calibrated_volume, fit_pixel_rays, target_map
from processing.calibration.sheets import fit_sheet_model, fit_sheet_planes, select_sheet_model
from processing.calibration.targets import grid_world_points, load_target, rotation_about_y
from processing.calibration.triangulation import FrameTriangulator, real_cubic_roots, triangulate


def _observe(camera, angles_deg, noise_px=0.0, seed=0):
    target = load_target("dots-10mm")
    rng = np.random.default_rng(seed)
    pixels, worlds, maps = [], [], []
    for angle in np.radians(angles_deg):
        world = grid_world_points(target, angle)
        normal = rotation_about_y(angle) @ np.array([0.0, 0.0, -1.0])
        uv = camera.project(world.reshape(-1, 3), normal).reshape(*world.shape[:2], 2)
        uv = uv + rng.normal(0, noise_px, uv.shape)
        pixels.append(uv)
        worlds.append(world)
        maps.append(target_map(uv, world, (camera.height, camera.width),
                               smoothing=0.0 if noise_px == 0 else 1e-4))
    return pixels, worlds, maps


def _ray_errors(camera, rays, z_values=(-20.0, 0.0, 20.0)):
    vv, uu = np.nonzero(rays.calibrated)
    p, d = camera.water_ray(uu.astype(float), vv.astype(float))
    o, e = rays.origin[vv, uu], rays.direction[vv, uu]
    errors = []
    for z in z_values:
        true = p + d * ((z - p[:, 2:3]) / d[:, 2:3])
        fit = o + e * ((z - o[:, 2:3]) / e[:, 2:3])
        errors.append(np.linalg.norm(true - fit, axis=1))
    return np.concatenate(errors)


def test_rays_match_refractive_truth(refractive_camera):
    _, _, maps = _observe(refractive_camera, (0, 180))
    rays = fit_pixel_rays(maps)
    assert rays.calibrated.sum() > 50_000
    errors = _ray_errors(refractive_camera, rays)
    assert np.sqrt(np.mean(errors ** 2)) < 0.005 and errors.max() < 0.05
    # Outside the detected region nothing is extrapolated.
    assert not rays.calibrated[0, 0] and np.isnan(rays.direction[0, 0]).all()
    assert np.allclose(np.linalg.norm(rays.direction[rays.calibrated], axis=1), 1)


def test_more_orientations_give_residuals(refractive_camera):
    _, _, maps = _observe(refractive_camera, (0, 180, 15, 195))
    rays = fit_pixel_rays(maps)
    assert np.nanmax(rays.residual_mm) > 0
    errors = _ray_errors(refractive_camera, rays)
    assert np.sqrt(np.mean(errors ** 2)) < 0.03


def test_one_orientation_refused(refractive_camera):
    _, _, maps = _observe(refractive_camera, (0,))
    with pytest.raises(CalibrationError, match="1 orientation"):
        fit_pixel_rays(maps)


def _true_sheet_points(camera, model, pixels_uv, t):
    """Ray/sheet intersections by bisection along the true water ray (independent of the
    cubic solver)."""
    p, d = camera.water_ray(pixels_uv[:, 0], pixels_uv[:, 1])
    lo, hi = np.full(len(t), 50.0), np.full(len(t), 200.0)   # s along the ray from the wall
    g = lambda s: model.evaluate(*(p + s[:, None] * d)[:, :2].T, t) - (p + s[:, None] * d)[:, 2]
    assert (np.sign(g(lo)) != np.sign(g(hi))).all()
    for _ in range(80):
        mid = (lo + hi) / 2
        same = np.sign(g(mid)) == np.sign(g(lo))
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    return p + ((lo + hi) / 2)[:, None] * d


def _sheet_truth_model():
    rng = np.random.default_rng(1)
    x, y, t = rng.uniform(-60, 60, 3000), rng.uniform(0, 100, 3000), rng.integers(0, 12, 3000)
    z = -25 + 4 * t + 0.05 * x + 4e-4 * (y - 50) ** 2 + 3e-6 * (y - 50) ** 2 * x + 0.01 * t ** 2
    return fit_sheet_model(np.column_stack([x, y, z]), t.astype(float))


def test_triangulation_recovers_true_points(refractive_camera):
    _, _, maps = _observe(refractive_camera, (0, 180))
    rays = fit_pixel_rays(maps)
    volume = calibrated_volume(maps)
    model = _sheet_truth_model()
    vv, uu = np.nonzero(rays.calibrated)
    pick = np.random.default_rng(2).choice(len(vv), 2000, replace=False)
    t = np.random.default_rng(3).uniform(0, 11, 2000)
    truth = _true_sheet_points(refractive_camera, model,
                               np.column_stack([uu[pick], vv[pick]]).astype(float), t)
    inside = ((truth >= volume[0]) & (truth <= volume[1])).all(axis=1)
    assert inside.sum() > 500
    got = triangulate(rays, model, uu[pick], vv[pick], t, volume=volume)
    error = np.linalg.norm(got[inside] - truth[inside], axis=1)
    assert np.isfinite(error).all()
    assert np.sqrt(np.mean(error ** 2)) < 0.01
    # The frame path gives the same points.
    t_frame = np.full(rays.shape, np.nan)
    t_frame[vv[pick], uu[pick]] = t
    frame = FrameTriangulator(rays, model, volume)(t_frame)
    np.testing.assert_allclose(frame[vv[pick], uu[pick]][inside], got[inside], atol=1e-9)
    assert np.isnan(frame[0, 0]).all()


def test_pinhole_baseline_is_worse(refractive_camera):
    pixels, worlds, maps = _observe(refractive_camera, (0, 180))
    rays = fit_pixel_rays(maps)
    camera = fit_pinhole_camera(pixels, worlds, (refractive_camera.width,
                                                 refractive_camera.height))
    pinhole = pinhole_ray_field(camera, rays.shape)
    mask = rays.calibrated
    pinhole_errors = _ray_errors(refractive_camera, type(rays)(
        np.where(mask[..., None], pinhole.origin, np.nan),
        np.where(mask[..., None], pinhole.direction, np.nan), rays.residual_mm, rays.count))
    ours = _ray_errors(refractive_camera, rays)
    # A distorted pinhole absorbs much of a near-normal flat wall (measured ≈ 3× worse here).
    assert np.sqrt(np.mean(pinhole_errors ** 2)) > 2 * np.sqrt(np.mean(ours ** 2))


def test_cubic_roots_against_numpy():
    rng = np.random.default_rng(5)
    coefficients = rng.normal(size=(4, 500))
    roots = real_cubic_roots(*coefficients, scale=10.0)
    for k in range(500):
        expected = np.roots(coefficients[::-1, k])
        expected = np.sort(expected[np.abs(expected.imag) < 1e-7].real)
        np.testing.assert_allclose(np.sort(roots[:, k][np.isfinite(roots[:, k])]), expected,
                                   atol=1e-6)


def test_sheet_fit_and_model_selection():
    rng = np.random.default_rng(7)
    x, y = rng.uniform(-50, 50, 6000), rng.uniform(0, 100, 6000)
    t = rng.integers(0, 12, 6000).astype(float)
    z = -20 + 3 * t + 0.02 * t * t + 0.1 * x + 1e-3 * y * y + 2e-6 * y * y * x
    fit = fit_sheet_model(np.column_stack([x, y, z]), t)
    assert fit.coefficients.shape == (6, 3) and fit.residual_rms_mm < 1e-9
    np.testing.assert_allclose(fit.evaluate(x, y, t), z, atol=1e-9)
    # Sheets steered by a galvo: position ∝ tan(angle), not quadratic in t.
    z_tan = -20 + 60 * np.tan(0.06 * t) + 0.1 * x + 1e-3 * y * y + rng.normal(0, 0.002, 6000)
    model, report = select_sheet_model(np.column_stack([x, y, z_tan]), t)
    assert report["chosen"] != "eq3.4-t2" and model.name == report["chosen"]
    assert "held-out" in report["reason"]
    # Data the thesis model explains keeps the thesis model.
    model, report = select_sheet_model(np.column_stack([x, y, z + rng.normal(0, 0.01, 6000)]), t)
    assert report["chosen"] == "eq3.4-t2"
    planes = fit_sheet_planes(np.column_stack([x, y, z]), t)
    assert planes.name == "plane-t1" and planes.residual_rms_mm > 10 * fit.residual_rms_mm
