"""The per-pixel laser direction in the image, against analytic projections."""
import math

import numpy as np
import pytest

from processing.calibration.errors import CalibrationError
from processing.calibration.laser import (laser_image_directions, projector_from_rig,
                                          rig_from_profile)
from processing.calibration.rays import RayField
from processing.optics.projector import GalvoProjector
from processing.optics.refraction import PlanarWall
from processing.rig.description import RigGeometry, load_rig
from processing.rig.ground_truth import true_viewing_rays

WIDTH, HEIGHT, FOCAL = 160, 120, 500.0
CAMERA = np.array([0.0, 0.0, -400.0])


def pinhole_rays() -> RayField:
    """Rays of an ideal pinhole at CAMERA looking along +z, ray points on the plane z = 0."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(float)
    d = np.stack([(u - WIDTH / 2) / FOCAL, (v - HEIGHT / 2) / FOCAL, np.ones_like(u)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    origin = CAMERA + (400.0 / d[..., 2:3]) * d
    return RayField(origin, d, np.zeros((HEIGHT, WIDTH)), np.full((HEIGHT, WIDTH), 2))


def project(points: np.ndarray) -> np.ndarray:
    p = points - CAMERA
    return np.stack([FOCAL * p[..., 0] / p[..., 2] + WIDTH / 2,
                     FOCAL * p[..., 1] / p[..., 2] + HEIGHT / 2], -1)


def test_directions_are_the_projected_laser_rays():
    # no refraction (index 1 everywhere): the laser ray at X is the line from the projector
    wall = PlanarWall((0.0, 0.0, -150.0), (0.0, 0.0, 1.0), 5.0, 1.0)
    position = (260.0, 40.0, -320.0)
    projector = GalvoProjector(position, math.radians(-35.0), math.radians(14.0), wall)
    rays = pinhole_rays()
    field = laser_image_directions(rays, projector, 1.0)
    assert field.shape == (HEIGHT, WIDTH, 2) and np.isfinite(field).all()
    x = rays.origin
    r = x - np.asarray(position)
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    expected = project(x + 1e-3 * r) - project(x)
    expected /= np.linalg.norm(expected, axis=-1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip((field * expected).sum(-1), -1, 1)))
    assert angle.max() < 0.05
    # the fan radiates from the projector: directions differ across the image by degrees
    spread = np.degrees(np.arctan2(field[..., 1], field[..., 0]))
    assert np.ptp(spread) > 3.0


def test_virtual_rig_directions_are_insensitive_to_a_centimetre_of_projector_error():
    rig = load_rig()
    geometry = RigGeometry(rig, WIDTH, HEIGHT, "surface")
    origin, direction = true_viewing_rays(geometry)
    rays = RayField(origin + 100.0 * direction, direction, np.zeros((HEIGHT, WIDTH)),
                    np.full((HEIGHT, WIDTH), 2))
    projector, n_liquid = projector_from_rig(rig, WIDTH, HEIGHT)
    field = laser_image_directions(rays, projector, n_liquid)
    assert np.isfinite(field).mean() > 0.99
    for shift in ([10.0, 0, 0], [0, 10.0, 0], [0, 0, 10.0]):
        moved = GalvoProjector(tuple(np.add(projector.position_mm, shift)), projector.yaw_rad,
                               projector.fan_half_angle_rad, projector.wall)
        other = laser_image_directions(rays, moved, n_liquid)
        angle = np.degrees(np.arccos(np.clip((field * other).sum(-1), -1, 1)))
        assert np.nanmax(angle) < 3.0


def test_rig_from_profile_and_bad_input(tmp_path):
    rig = load_rig()
    assert rig_from_profile({"camera": {"rig": rig}}) == rig
    assert rig_from_profile({"camera": {"plugin": "opencv-camera"}}) is None
    assert rig_from_profile(None) is None
    with pytest.raises(CalibrationError, match="missing.toml"):
        rig_from_profile({"profile": {"rig": str(tmp_path / "missing.toml")}})
    with pytest.raises(CalibrationError, match="n_liquid"):
        laser_image_directions(pinhole_rays(), projector_from_rig(rig, WIDTH, HEIGHT)[0], 0.5)


def test_a_bench_profile_names_its_rig_and_the_calibration_uses_it(tmp_path):
    from devices.errors import ProfileError
    from devices.profile import load_profile, parse_profile

    (tmp_path / "bench-rig.toml").write_text("[projector.surface]\n"
                                             "position_mm = [240.0, 25.0, -330.0]\n")
    (tmp_path / "bench.toml").write_text('[profile]\nname = "bench"\nrig = "bench-rig.toml"\n'
                                         '[camera]\nplugin = "sim-camera"\nurl = "sim://rig"\n')
    profile = load_profile(tmp_path / "bench.toml")
    assert profile.rig == str(tmp_path / "bench-rig.toml")        # relative to the profile
    stored = profile.session_mapping()                            # what a session keeps
    assert parse_profile(stored).rig == profile.rig
    rig = rig_from_profile(stored)
    assert rig["projector"]["surface"]["position_mm"] == [240.0, 25.0, -330.0]
    assert rig["tank"] == load_rig()["tank"]                      # the rest from the defaults
    with pytest.raises(ProfileError, match="rig"):
        parse_profile({"profile": {"rig": 3}})
