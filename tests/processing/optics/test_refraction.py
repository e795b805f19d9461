"""Refraction through the tank wall against Snell's law, and the inverse sheet-ray problem."""
from __future__ import annotations

import math

import numpy as np
import pytest

from processing.optics.refraction import (PlanarWall, cross_wall, lateral_offset, refract,
                                          solve_sine_invariant)

WALL = PlanarWall((0.0, 0.0, -100.0), (0.0, 0.0, 1.0), 6.0, 1.52)


def sines(directions: np.ndarray, normal: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.cross(directions, normal), axis=-1)


def test_viewing_rays_obey_snell_at_both_faces_to_1e_9():
    rng = np.random.default_rng(4)
    origins = np.tile([3.0, 20.0, -380.0], (500, 1))
    directions = np.c_[rng.uniform(-0.3, 0.3, (500, 2)), np.ones(500)]
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    crossing = cross_wall(origins, directions, WALL, 1.0, 1.333)
    normal = WALL.unit_normal
    assert crossing.valid.all()
    np.testing.assert_allclose(1.0 * sines(directions, normal),
                               1.52 * sines(crossing.glass_directions, normal), atol=1e-9)
    np.testing.assert_allclose(1.52 * sines(crossing.glass_directions, normal),
                               1.333 * sines(crossing.liquid_directions, normal), atol=1e-9)
    # points lie on the faces, and each ray stays in its plane of incidence
    np.testing.assert_allclose(crossing.outer_points[:, 2], -106.0, atol=1e-9)
    np.testing.assert_allclose(crossing.inner_points[:, 2], -100.0, atol=1e-9)
    plane_normal = np.cross(directions, normal)
    assert np.abs(np.sum(plane_normal * crossing.liquid_directions, axis=1)).max() < 1e-9
    # the refracted ray bends towards the normal in the denser media
    assert (sines(crossing.liquid_directions, normal) <= sines(directions, normal) + 1e-15).all()


def test_total_internal_reflection_is_flagged():
    out, tir = refract(np.array([[math.sin(1.2), 0.0, math.cos(1.2)]]), np.array([0, 0, 1.0]),
                       1.52, 1.0)
    assert tir[0] and np.isnan(out).all()


def test_the_inverse_solver_finds_the_ray_that_travels_rho_sideways():
    heights = (np.full(50, 230.0), np.full(50, 6.0), np.linspace(0.0, 200.0, 50))
    indices = (1.0, 1.52, 1.333)
    truth = np.linspace(0.0, 0.95, 50)
    rho, _ = lateral_offset(truth, heights, indices)
    np.testing.assert_allclose(solve_sine_invariant(rho, heights, indices), truth, atol=1e-10)


@pytest.mark.parametrize("bad", [{"thickness_mm": -1.0}, {"n_glass": 0.0}])
def test_bad_walls_are_rejected(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        PlanarWall(**{"inner_point": (0, 0, 0), "normal": (0, 0, 1), "thickness_mm": 1.0,
                      "n_glass": 1.5, **bad})
