"""Per-pixel angles of the goniometer's sphere against independent computations."""
from __future__ import annotations

import math

import numpy as np
import pytest

from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import (angles_from_directions, camera_direction, directions,
                                       from_half_difference, half_difference, sphere_angles)

BETAS = np.radians([0.0, 5.0, 35.0, 70.0, 90.0, 120.0, 150.0, 170.0])


@pytest.mark.parametrize("camera, light", [(None, None), (600.0, None), (400.0, 900.0)])
@pytest.mark.parametrize("beta", BETAS)
def test_the_spherical_law_of_cosines_holds_at_every_pixel(beta, camera, light):
    # cos β' = cos θ_i cos θ_o + sin θ_i sin θ_o cos φ_d, with β' the angle between ω_i and ω_o
    # from the 3-D positions of the camera, the light and the surface point
    angles = sphere_angles(beta, 96, sphere_radius_mm=30.0, camera_distance_mm=camera,
                           light_distance_mm=light)
    m = angles.mask
    assert m.sum() > 0                      # a thin crescent at 170°
    points = angles.points_mm[m]
    to_camera = (np.broadcast_to(camera_direction(beta), points.shape) if camera is None
                 else angles.camera_mm - points)
    to_light = (np.broadcast_to([0.0, 0.0, -1.0], points.shape) if light is None
                else angles.light_mm - points)
    cos_direct = np.sum(to_camera * to_light, axis=1) / (np.linalg.norm(to_camera, axis=1)
                                                         * np.linalg.norm(to_light, axis=1))
    to, ti, pd = angles.theta_o[m], angles.theta_i[m], angles.phi_d[m]
    law = np.cos(ti) * np.cos(to) + np.sin(ti) * np.sin(to) * np.cos(pd)
    assert np.max(np.abs(law - cos_direct)) < 1e-10
    # the points lie on the sphere and the normals are radial
    assert np.allclose(np.linalg.norm(points, axis=1), 30.0, rtol=0, atol=1e-9)
    assert np.allclose(angles.normals[m] * 30.0, points, atol=1e-9)
    # the normals' angles to the directions from the positions
    assert np.allclose(np.cos(to), np.sum(angles.normals[m] * to_camera, axis=1)
                       / np.linalg.norm(to_camera, axis=1), atol=1e-12)
    assert np.all((to >= 0) & (to <= np.pi / 2) & (ti >= 0) & (ti <= np.pi / 2))
    assert np.all((pd >= 0) & (pd <= np.pi))
    assert np.all(np.isnan(angles.theta_o[~m]))
    if camera is None and light is None:
        assert np.allclose(cos_direct, math.cos(beta), atol=1e-12)


def test_a_perspective_pixel_projects_back_onto_itself():
    # each surface point, projected through the pinhole, lands on its own pixel's centre
    beta, size, radius, distance = math.radians(40), 64, 25.0, 500.0
    angles = sphere_angles(beta, size, sphere_radius_mm=radius, camera_distance_mm=distance)
    c = camera_direction(beta)
    forward, up = -c, np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, up)
    focal = (size / 2) / math.tan(math.asin(radius / distance))
    rel = angles.points_mm[angles.mask] - distance * c
    depth = rel @ forward
    u = (rel @ right) / depth * focal + (size - 1) / 2
    v = (size - 1) / 2 - (rel @ up) / depth * focal
    vv, uu = np.nonzero(angles.mask)
    assert np.allclose(u, uu, atol=1e-9) and np.allclose(v, vv, atol=1e-9)


def test_hand_computed_pixels_orthographic_collimated():
    beta = math.radians(60.0)
    # 101 pixels: the centre pixel is at (50, 50); with this margin the pixel 25 columns left of
    # the centre sits at x = −R sin(β/2), where the normal bisects light and camera
    margin = 101 * math.sin(beta / 2) / 50 - 1
    angles = sphere_angles(beta, 101, camera_distance_mm=None, margin=margin)
    assert angles.theta_o[50, 50] == pytest.approx(0.0, abs=1e-7)
    assert angles.theta_i[50, 50] == pytest.approx(beta, abs=1e-12)
    # the mirror configuration: θ_o = θ_i = β/2, the directions on opposite sides, φ_d = π
    assert angles.theta_o[50, 25] == pytest.approx(beta / 2, abs=1e-12)
    assert angles.theta_i[50, 25] == pytest.approx(beta / 2, abs=1e-12)
    assert angles.phi_d[50, 25] == pytest.approx(math.pi, abs=1e-9)
    # on the far side, 24 columns right: x = 0.48 R, n = 0.48 r̂ + √(1 − 0.48²) ĉ with the
    # camera's right r̂ at angle 90° + β from the light: cos θ_i = −0.48 sin β + √… cos β; the
    # terminator (θ_i = 90°) lies at x = R/2, column 75
    assert angles.theta_o[50, 74] == pytest.approx(math.asin(0.48), abs=1e-12)
    assert math.cos(angles.theta_i[50, 74]) == pytest.approx(
        -0.48 * math.sin(beta) + math.sqrt(1 - 0.48 ** 2) * math.cos(beta), abs=1e-12)
    assert angles.mask[50, 74] and not angles.mask[50, 76]
    # straight up from the centre, y = R sin 30°: n = (sin30 ŷ + cos30 ĉ); cos θ_i = cos30 cos β
    row = 50 - 25
    assert angles.theta_o[row, 50] == pytest.approx(math.radians(30), abs=1e-12)
    assert math.cos(angles.theta_i[row, 50]) == pytest.approx(math.cos(math.radians(30))
                                                              * math.cos(beta), abs=1e-12)


def test_at_beta_zero_every_pixel_is_retro_reflection():
    angles = sphere_angles(0.0, 80, camera_distance_mm=None)
    m = angles.mask
    assert np.array_equal(angles.theta_o[m], angles.theta_i[m])
    assert np.all(angles.phi_d[m] == 0.0)


@pytest.mark.parametrize("beta", np.radians([10, 60, 100, 150]))
def test_the_lit_visible_area_is_the_analytic_fraction(beta):
    # orthographic view, collimated light: the lit part of the disk is a half disk plus (or
    # minus) a half ellipse of semi-axes R and R|cos β| — a fraction (1 + cos β)/2 of the disk
    size = 400
    angles = sphere_angles(beta, size, camera_distance_mm=None)
    disk = math.pi * (size / 2) ** 2
    assert angles.mask.sum() / disk == pytest.approx((1 + math.cos(beta)) / 2, abs=4e-3)


def test_perspective_tends_to_orthographic_far_away():
    beta = math.radians(70)
    ortho = sphere_angles(beta, 48, camera_distance_mm=None)
    far = sphere_angles(beta, 48, camera_distance_mm=1e7)
    both = ortho.mask & far.mask
    assert both.sum() > 0.95 * ortho.mask.sum()
    for name in ("theta_o", "theta_i", "phi_d"):
        assert np.allclose(getattr(far, name)[both], getattr(ortho, name)[both], atol=1e-4)


def test_rectangular_images_frame_the_sphere_on_the_shorter_side():
    angles = sphere_angles(math.radians(30), (120, 60), camera_distance_mm=None)
    assert angles.shape == (60, 120)
    columns = np.nonzero(angles.mask.any(axis=0))[0]
    assert columns.min() >= 29 and columns.max() <= 90          # 60 pixels wide, centred


def test_half_difference_round_trip_and_known_values():
    rng = np.random.default_rng(1)
    theta_o = rng.uniform(0, np.pi / 2, 500)
    theta_i = rng.uniform(0, np.pi / 2, 500)
    phi_d = rng.uniform(0, np.pi, 500)
    theta_h, theta_d, phi_diff = half_difference(theta_o, theta_i, phi_d)
    back = from_half_difference(theta_h, theta_d, phi_diff)
    assert np.allclose(back[0], theta_o, atol=1e-9)
    assert np.allclose(back[1], theta_i, atol=1e-9)
    assert np.allclose(back[2], phi_d, atol=1e-7)
    # cos θ_h = h·n and cos θ_d = h·ω_i, from the vectors directly
    omega_o, omega_i = directions(theta_o, theta_i, phi_d)
    half = (omega_o + omega_i) / np.linalg.norm(omega_o + omega_i, axis=1, keepdims=True)
    assert np.allclose(np.cos(theta_h), half[:, 2], atol=1e-12)
    assert np.allclose(np.cos(theta_d), np.sum(half * omega_i, axis=1), atol=1e-12)
    # mirror configuration: the half vector is the normal, θ_d = θ_i
    th, td, _ = half_difference(0.4, 0.4, np.pi)
    assert th == pytest.approx(0.0, abs=1e-8) and td == pytest.approx(0.4, abs=1e-12)


def test_angles_from_directions_matches_directions():
    omega_o, omega_i = directions(0.3, 0.7, 2.0)
    theta_o, theta_i, phi_d = angles_from_directions([0, 0, 1], omega_o, omega_i)
    assert (theta_o, theta_i, phi_d) == pytest.approx((0.3, 0.7, 2.0), abs=1e-12)


@pytest.mark.parametrize("kwargs, message", [
    (dict(beta_rad=-0.1), "beta_rad"),
    (dict(beta_rad=4.0), "beta_rad"),
    (dict(beta_rad="x"), "beta_rad"),
    (dict(resolution=0), "resolution"),
    (dict(resolution=(10,)), "resolution"),
    (dict(sphere_radius_mm=0), "sphere_radius_mm"),
    (dict(camera_distance_mm=20.0), "must exceed the sphere radius"),
    (dict(light_distance_mm=-1.0), "light_distance_mm"),
    (dict(margin=-1.0), "margin"),
])
def test_bad_parameters_are_named(kwargs, message):
    arguments = dict(beta_rad=0.5, resolution=16) | kwargs
    with pytest.raises(BrrdfError, match=message):
        sphere_angles(arguments.pop("beta_rad"), arguments.pop("resolution"), **arguments)
