"""The renderer against analytic truth: occlusion, shadows, Beer–Lambert, modes, determinism."""
from __future__ import annotations

import math

import numpy as np

from processing.rig.render import SHADOW_TOLERANCE_MM
from processing.rig.shapes import turntable_rotation

from tests.processing.rig.conftest import ANGLE

RADIUS = 20.0
CENTRE = np.array([0.0, RADIUS, 0.0])       # a 40 mm sphere standing on the turntable


def test_pixels_whose_ray_hits_the_object_before_the_sheet_are_dark(sphere_renderer):
    r = sphere_renderer
    pre = r.precompute(ANGLE)
    on_object = np.isfinite(pre.first_hit_mm)
    assert on_object.sum() > 500
    # the sheet crossing behind the visible surface: at least 4 σ past the hit's θ
    galvo = float(np.nanmax(pre.hit_galvo) + 0.02)
    behind = on_object & (pre.hit_galvo < galvo - 4 * pre.sigma_galvo)
    image = r.electrons(ANGLE, galvo).ravel()
    dark = r.geometry.optics["dark_electrons"]
    assert behind.sum() > 500
    assert image[behind].max() < dark + 1.0
    # while the liquid beside the object, where the sheet is in view, glows
    beside = ~on_object & r.ray_valid & (pre.window_a[:, 0] < galvo) & (galvo < pre.window_b[:, 0])
    assert np.median(image[beside]) > 100 * dark


def test_the_sheet_is_cut_off_at_the_object(sphere_renderer):
    """Along a row through the sphere the frame shows lit liquid, then darkness (Fig. 3.12)."""
    r = sphere_renderer
    pre = r.precompute(ANGLE)
    galvo = float(np.nanmedian(pre.hit_galvo))
    image = r.electrons(ANGLE, galvo)
    row = np.argmax(np.isfinite(pre.first_hit_mm.reshape(r.height, r.width)).sum(axis=1))
    hit_row = np.isfinite(pre.first_hit_mm.reshape(r.height, r.width)[row])
    hit_theta = pre.hit_galvo.reshape(r.height, r.width)[row]
    sigma = pre.sigma_galvo.reshape(r.height, r.width)[row]
    lit_surface = hit_row & (hit_theta > galvo + 4 * sigma)
    dark_surface = hit_row & (hit_theta < galvo - 4 * sigma)
    assert lit_surface.any() and dark_surface.any()
    assert image[row][lit_surface].min() > 20 * image[row][dark_surface].max()


def analytic_shadow(points, flux):
    """Shadowed iff the straight sheet ray from its entry point to the point crosses the
    sphere before it: the analytic shadow cylinder behind the sphere along each ray."""
    l = flux["liquid_direction"]
    path = flux["liquid_path_mm"]
    entry = points - path[:, None] * l
    centre = CENTRE @ turntable_rotation(ANGLE).T
    oc = entry - centre
    b = np.sum(oc * l, axis=1)
    disc = b * b - (np.sum(oc * oc, axis=1) - RADIUS ** 2)
    first = -b - np.sqrt(np.clip(disc, 0, None))
    shadowed = (disc > 0) & (first > 0) & (first < path)
    distance_to_axis = np.sqrt(np.clip(np.sum(oc * oc, axis=1) - b * b, 0, None))
    return shadowed, np.abs(distance_to_axis - RADIUS)


def test_shadow_behind_an_opaque_sphere_is_the_analytic_shadow_cylinder(sphere_renderer):
    rng = np.random.default_rng(2)
    points = np.c_[rng.uniform(-60, 60, 40000), rng.uniform(2, 38, 40000),
                   rng.uniform(-60, 60, 40000)]
    outside = np.linalg.norm(points - CENTRE, axis=1) > RADIUS + 1.0
    points = points[outside]
    flux = sphere_renderer.sheet_flux(points, ANGLE)
    in_fan = flux["in_fan"]
    shadowed, edge_distance = analytic_shadow(points, flux)
    clear = in_fan & (edge_distance > 0.5)               # away from the (tessellated) edge
    assert shadowed[clear].sum() > 2000 and (~shadowed[clear]).sum() > 2000
    rendered_dark = flux["lit"] < 0.5
    agreement = np.mean(rendered_dark[clear] == shadowed[clear])
    assert agreement > 0.999


def test_intensity_along_an_unobstructed_sheet_ray_falls_as_exp_minus_mu_d(sphere_renderer):
    r = sphere_renderer
    g = r.geometry
    galvo, fan = math.radians(-9.0), math.radians(10.0)   # passes above and in front
    rays = g.projector.rays_in_liquid(np.array([galvo]), np.array([fan]), g.n_liquid)
    d = np.linspace(5.0, 150.0, 30)
    points = rays.inner_points[0] + d[:, None] * rays.liquid_directions[0]
    flux = r.sheet_flux(points, ANGLE)
    assert (flux["lit"] == 1.0).all()
    np.testing.assert_allclose(flux["liquid_path_mm"], d, atol=1e-6)
    ratio = flux["transmitted"] / flux["transmitted"][0]
    np.testing.assert_allclose(ratio, np.exp(-g.attenuation_per_mm * (d - d[0])), rtol=1e-9)


def test_volume_mode_the_object_is_a_dark_slice_in_glowing_liquid(volume_renderer):
    r = volume_renderer
    pre = r.precompute(0.0)
    image = r.electrons(0.0, 0.0).ravel()
    # pixels whose ray passes through the cylinder: where the sheet θ=0 cuts it inside → dark
    inside = np.zeros(len(image), bool)
    for j in range(pre.window_a.shape[1] - 1):
        gap_lo, gap_hi = pre.window_b[:, j], pre.window_a[:, j + 1]
        inside |= (gap_hi > gap_lo) & (gap_lo < -4 * pre.sigma_galvo) & \
                   (gap_hi > 4 * pre.sigma_galvo)
    liquid = r.ray_valid & ~np.isfinite(pre.first_hit_mm)
    assert inside.sum() > 50
    assert image[inside].max() < 0.05 * np.median(image[liquid])
    # the cylinder's slice is as wide as the cylinder: rays inside lie within its radius
    centre_row = inside.reshape(r.height, r.width)[r.height // 2]
    assert 0 < centre_row.sum() < r.width


def test_frames_are_deterministic_and_scale_with_exposure(sphere_renderer):
    r = sphere_renderer
    a = r.frame(ANGLE, 0.0, np.random.default_rng([1, 5]))
    b = r.frame(ANGLE, 0.0, np.random.default_rng([1, 5]))
    np.testing.assert_array_equal(a, b)
    e1 = r.electrons(ANGLE, 0.0, exposure_s=0.005)
    e2 = r.electrons(ANGLE, 0.0, exposure_s=0.01)
    np.testing.assert_allclose(e2, 2 * e1, rtol=1e-5)


def test_shadow_tolerance_is_small_against_the_sheet():
    assert SHADOW_TOLERANCE_MM < 1.0
