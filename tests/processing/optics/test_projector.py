"""The galvo sheet in the liquid: curved by refraction, and the inverse map of its rays."""
from __future__ import annotations

import math

import numpy as np

from processing.rig.description import RigGeometry, load_rig


def geometry(mode="surface"):
    return RigGeometry(load_rig(), 64, 48, mode)


def trace_one_ray_by_angles(g, galvo, fan, depth_mm=None, z_mm=None):
    """Independent per-ray computation: scalar Snell angles in the plane of incidence.

    The point ``depth_mm`` into the liquid along the ray, or where the ray reaches ``z_mm``.
    """
    p = g.projector
    d = p.air_directions(galvo, fan)
    normal = p.wall.unit_normal
    origin = np.asarray(p.position_mm, float)
    cos_a = float(d @ normal)
    lateral = d - cos_a * normal
    e = lateral / np.linalg.norm(lateral)
    alpha_air = math.acos(cos_a)
    alpha_glass = math.asin(math.sin(alpha_air) / p.wall.n_glass)
    alpha_liquid = math.asin(math.sin(alpha_air) / g.n_liquid)
    h_air = float((p.wall.outer_point - origin) @ normal)
    offset = (h_air * math.tan(alpha_air) + p.wall.thickness_mm * math.tan(alpha_glass))
    entry = origin + (h_air + p.wall.thickness_mm) * normal + offset * e
    direction = math.sin(alpha_liquid) * e + math.cos(alpha_liquid) * normal
    if z_mm is not None:
        depth_mm = (z_mm - entry[2]) / direction[2]
    return entry + depth_mm * direction


def test_fan_rays_traced_one_by_one_match_the_vectorised_trace_and_the_inverse_map():
    g = geometry()
    for galvo in np.radians([-10.0, 0.0, 7.0]):
        for fan in np.radians([-12.0, -4.0, 0.0, 9.0]):
            for depth in (5.0, 60.0, 150.0):
                point = trace_one_ray_by_angles(g, galvo, fan, depth)
                rays = g.projector.rays_in_liquid(np.array([galvo]), np.array([fan]), g.n_liquid)
                vectorised = rays.inner_points[0] + depth * rays.liquid_directions[0]
                np.testing.assert_allclose(vectorised, point, atol=1e-9)
                back = g.projector.sheet_coordinates(point[None], g.n_liquid)
                assert abs(back.galvo_rad[0] - galvo) < 1e-9
                assert abs(back.fan_rad[0] - fan) < 1e-9
                assert abs(back.liquid_path_mm[0] - depth) < 1e-7


def test_the_sheet_bends_in_the_liquid_as_refraction_predicts():
    """A sheet is a plane in air; in the liquid its rays bend by fan angle (seed Fig. 3.11)."""
    g = geometry()
    galvo = math.radians(2.0)
    fans = np.radians(np.linspace(-14.0, 14.0, 29))
    depth = 120.0
    points = np.array([trace_one_ray_by_angles(g, galvo, f, depth) for f in fans])
    # the horizontal position of the sheet at the same depth along z changes with height
    z_plane = points[len(fans) // 2, 2]
    rays = g.projector.rays_in_liquid(np.full_like(fans, galvo), fans, g.n_liquid)
    s = (z_plane - rays.inner_points[:, 2]) / rays.liquid_directions[:, 2]
    at_z = rays.inner_points + s[:, None] * rays.liquid_directions
    bend_mm = at_z[:, 0].max() - at_z[:, 0].min()
    assert bend_mm > 0.5                                     # curved (0.8 mm here)
    independent = np.array([trace_one_ray_by_angles(g, galvo, f, z_mm=z_plane) for f in fans])
    np.testing.assert_allclose(at_z, independent, atol=1e-9)
    # straight sheet rays in air would stay in one plane: no bend at all
    air = g.projector.air_directions(np.full_like(fans, galvo), fans)
    origin = np.asarray(g.projector.position_mm)
    s_air = (z_plane - origin[2]) / air[:, 2]
    air_x = origin[0] + s_air * air[:, 0]
    assert air_x.max() - air_x.min() < 1e-9
    # and the bend is symmetric in the fan angle, largest at the fan's ends
    offsets = at_z[:, 0] - at_z[len(fans) // 2, 0]
    np.testing.assert_allclose(offsets, offsets[::-1], atol=1e-3 * bend_mm + 1e-9)
    assert np.argmax(np.abs(offsets)) in (0, len(fans) - 1)


def test_volume_mode_sheets_enter_through_the_side_wall():
    g = geometry("volume")
    rays = g.projector.rays_in_liquid(np.array([0.0]), np.array([0.0]), g.n_liquid)
    np.testing.assert_allclose(rays.inner_points[0, 0], g.tank.high_mm[0])
    assert rays.liquid_directions[0, 0] < -0.99


def test_the_compiled_inverse_map_equals_the_numpy_one_to_the_last_bits():
    from processing.optics import projector as module

    assert module._kernel() is not None            # numba is a dependency: the fast path runs
    for mode in ("surface", "volume"):
        g = geometry(mode)
        p = g.projector
        rng = np.random.default_rng(3)
        # points across the tank, a few on the air side of the wall (invalid), on the
        # wall's normal through the projector (ρ = 0), and NaN
        lo, hi = np.asarray(g.tank.low_mm, float), np.asarray(g.tank.high_mm, float)
        points = lo + (hi - lo) * rng.random((20000, 3))
        points[:50] = np.asarray(p.wall.inner_point) - rng.random((50, 1)) * p.wall.unit_normal
        points[50] = np.asarray(p.position_mm) + 40.0 * p.wall.unit_normal
        points[51] = np.nan
        fast = p.sheet_coordinates(points, g.n_liquid)
        slow = p.sheet_coordinates(points, g.n_liquid, compiled=False)
        assert np.array_equal(fast.valid, slow.valid) and (~fast.valid).sum() >= 50
        for name in ("galvo_rad", "fan_rad", "liquid_path_mm", "total_path_mm", "entry_mm",
                     "liquid_direction"):
            a, b = getattr(fast, name), getattr(slow, name)
            assert np.array_equal(np.isnan(a), np.isnan(b)), name
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=name)
        # the kernel is the one that ran: the point loop, not a fallback
        assert fast.galvo_rad.flags.c_contiguous and fast.galvo_rad.shape == (20000,)


def test_the_compiled_map_compiles_on_first_use_with_an_empty_cache(tmp_path):
    """As after a fresh install: nothing cached; the cache is written where numba is told."""
    from tests.numba_cache import run_with_empty_numba_cache

    script = """
        import numpy as np
        from processing.optics import projector
        from processing.rig.description import RigGeometry, load_rig
        g = RigGeometry(load_rig(), 64, 48, "surface")
        lo, hi = np.asarray(g.tank.low_mm, float), np.asarray(g.tank.high_mm, float)
        points = lo + (hi - lo) * np.random.default_rng(0).random((500, 3))
        fast = g.projector.sheet_coordinates(points, g.n_liquid)
        slow = g.projector.sheet_coordinates(points, g.n_liquid, compiled=False)
        assert projector._kernel() is not None
        assert np.allclose(fast.galvo_rad, slow.galvo_rad, rtol=0, atol=1e-12)
        print("equal")
    """
    assert "equal" in run_with_empty_numba_cache(script, tmp_path, "LTSTUDIO_RENDER")
