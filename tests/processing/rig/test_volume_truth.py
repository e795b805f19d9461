"""The volume ground truth scores analytic volumes as the geometry says they must score."""
from __future__ import annotations

import math

import numpy as np
import pytest
import pyvista as pv

from processing.rig.scene import SceneSetup
from processing.rig.shapes import CYLINDERS
from processing.rig.volume_truth import (VolumeTruthError, true_occupancy, true_signed_distance,
                                         volume_ground_truth)

VOXEL = 0.25


def _grid(origin, shape):
    """pyvista image data of a (z, y, x) grid and its point coordinates (x fastest)."""
    image = pv.ImageData(dimensions=shape[::-1], spacing=(VOXEL,) * 3, origin=origin)
    return image, np.asarray(image.points)


def _soft(distance):
    """Occupancy 0…1 that crosses 0.5 on the surface (a blurred edge of one voxel)."""
    return np.clip(0.5 - distance / VOXEL, 0.0, 1.0)


def _isosurface(image, occupancy):
    image.point_data["occupancy"] = occupancy.ravel()
    return np.asarray(image.contour([0.5], scalars="occupancy", method="flying_edges").points)


@pytest.fixture(scope="module")
def sphere_volume():
    setup = SceneSetup(object="sphere", size_mm=20.0, mode="volume")
    origin, shape = (-12.0, -2.0, -12.0), (97, 97, 97)
    image, points = _grid(origin, shape)
    occupancy = _soft(true_signed_distance(setup, points)).reshape(shape)
    return setup, origin, occupancy, _isosurface(image, occupancy)


def test_a_sphere_isosurface_on_a_known_grid_scores_almost_perfect(sphere_volume):
    setup, origin, occupancy, vertices = sphere_volume
    truth = volume_ground_truth(setup, occupancy, origin, VOXEL, vertices)
    assert set(truth) == {"surface_rms_mm", "iou", "outside_voxels"}
    assert truth["surface_rms_mm"] < 0.02 * VOXEL * 4        # linear interpolation of a ramp
    assert truth["iou"] > 0.999 and truth["outside_voxels"] == 0
    radius = np.linalg.norm(vertices - [0.0, 10.0, 0.0], axis=1)
    assert radius.mean() == pytest.approx(10.0, abs=0.01)


def test_a_grown_or_shifted_sphere_scores_the_known_distance(sphere_volume):
    setup, origin, occupancy, vertices = sphere_volume
    centre = np.array([0.0, 10.0, 0.0])
    grown = centre + (vertices - centre) * (10.1 / np.linalg.norm(vertices - centre, axis=1))[:, None]
    assert volume_ground_truth(setup, occupancy, origin, VOXEL, grown)["surface_rms_mm"] == \
        pytest.approx(0.1, abs=0.005)
    shifted = vertices + [0.1, 0.0, 0.0]          # |cos| averaged over the sphere: 0.1 / √3
    assert volume_ground_truth(setup, occupancy, origin, VOXEL, shifted)["surface_rms_mm"] == \
        pytest.approx(0.1 / math.sqrt(3), rel=0.03)


def test_iou_and_left_over_needles_are_counted(sphere_volume):
    setup, origin, occupancy, vertices = sphere_volume
    needle = occupancy.copy()
    needle[40:44, 40:44, 0:4] = 1.0               # x ≈ −12…−11 mm: 2 mm outside the sphere
    truth = volume_ground_truth(setup, needle, origin, VOXEL, vertices)
    # every needle voxel is more than two voxels outside
    assert truth["outside_voxels"] == 4 * 4 * 4
    half = occupancy.copy()
    half[:, :, 48:] = 0.0                         # x ≥ 0 removed: half the sphere
    assert volume_ground_truth(setup, half, origin, VOXEL, vertices)["iou"] == \
        pytest.approx(0.5, abs=0.02)


def test_true_occupancy_is_the_analytic_volume():
    setup = SceneSetup(object="sphere", size_mm=20.0)
    occupancy = true_occupancy(setup, (101, 101, 101), (-12.5, -2.5, -12.5), VOXEL)
    assert occupancy.sum() * VOXEL ** 3 == pytest.approx(4 / 3 * math.pi * 1000, rel=0.005)
    cylinders = SceneSetup(object="cylinders")
    grid = true_occupancy(cylinders, (180, 130, 120), (-14.87, -1.87, -22.37), VOXEL)
    assert grid.sum() * VOXEL ** 3 == pytest.approx(3 * math.pi * 25 * 30, rel=0.01)
    turned = true_occupancy(setup, (101, 101, 101), (-12.5, -2.5, -12.5), VOXEL, angle_rad=1.0)
    assert np.array_equal(turned, occupancy)      # the sphere sits on the axis


def test_cylinder_walls_are_scored_each_from_the_analytic_axes():
    setup = SceneSetup(object="cylinders", mode="volume")
    origin, shape = (-16.0, -1.93, -24.0), (193, 137, 129)
    image, points = _grid(origin, shape)
    distance = true_signed_distance(setup, points)
    occupancy = _soft(distance).reshape(shape)
    vertices = _isosurface(image, occupancy)
    truth = volume_ground_truth(setup, occupancy, origin, VOXEL, vertices)
    assert [c["position"] for c in truth["cylinders"]] == ["near", "middle", "far"]
    for cylinder in truth["cylinders"]:
        assert cylinder["rms_mm"] < 0.01 and cylinder["samples"] > 1000
    # the far cylinder 0.1 mm too wide: only its wall error moves, by 0.1 mm
    far = CYLINDERS[2]
    d = vertices[:, [0, 2]] - [far.x_mm, far.z_mm]
    r = np.linalg.norm(d, axis=1)
    on_far = np.abs(r - far.radius_mm) < 0.5
    wide = vertices.copy()
    wide[np.flatnonzero(on_far)[:, None], [0, 2]] = (
        [far.x_mm, far.z_mm] + d[on_far] * ((r[on_far] + 0.1) / r[on_far])[:, None])
    walls = {c["position"]: c for c in volume_ground_truth(setup, occupancy, origin, VOXEL,
                                                           wide)["cylinders"]}
    assert walls["far"]["rms_mm"] == pytest.approx(0.1, abs=0.01)
    assert walls["near"]["rms_mm"] < 0.01


def test_turned_objects_and_bad_grids():
    setup = SceneSetup(object="cylinders")
    near = CYLINDERS[0]
    angle = 0.5
    c, s = math.cos(angle), math.sin(angle)
    axis = np.array([c * near.x_mm + s * near.z_mm, 15.0, -s * near.x_mm + c * near.z_mm])
    assert true_signed_distance(setup, axis[None, :], angle)[0] == pytest.approx(-near.radius_mm)
    with pytest.raises(VolumeTruthError, match="voxel_mm"):
        volume_ground_truth(setup, np.zeros((4, 4, 4)), (0, 0, 0), 0.0, np.zeros((0, 3)))
    with pytest.raises(VolumeTruthError, match="shape"):
        volume_ground_truth(setup, np.zeros((4, 4)), (0, 0, 0), 0.1, np.zeros((0, 3)))
    with pytest.raises(VolumeTruthError, match="target"):
        from processing.rig.target import CalibrationTarget
        volume_ground_truth(SceneSetup(target=CalibrationTarget()), np.zeros((4, 4, 4)),
                            (0, 0, 0), 0.1, np.zeros((0, 3)))


def test_a_mesh_object_uses_its_mesh_signed_distance():
    setup = SceneSetup(object="torus", size_mm=28.0)       # ring 10 mm, tube 4 mm
    points = np.array([[0.0, 14.0, 0.0], [10.0, 14.0, 0.0], [10.0, 14.0, 4.0]])
    assert true_signed_distance(setup, points) == pytest.approx([6.0, -4.0, 0.0], abs=0.02)


@pytest.mark.parametrize("shape, size, angle", [("torus", 40.0, 0.3), ("goblet", 30.0, 1.0),
                                                 ("die", 20.0, 0.0), ("die", 20.0, 0.7),
                                                 ("cylinder", 20.0, 0.0)])
def test_a_mesh_solid_voxelised_by_crossings_equals_the_signed_distance_test(
        shape, size, angle, monkeypatch):
    """The compiled row-by-row voxelisation (signs of each row's crossings) against the
    signed-distance test of every voxel (VTK), including grids whose rows run in faces of the
    die and of the goblet's foot (points on the surface: the signed distance decides)."""
    from processing.rig import volume_truth

    setup = SceneSetup(object=shape, size_mm=size, mode="volume")
    grid = (int((size + 2) / 0.25),) * 3
    origin = (-size / 2 - 1, -1.0, -size / 2 - 1)            # y = 0 (the foot) on the grid
    fast = true_occupancy(setup, grid, origin, 0.25, angle)
    monkeypatch.setattr(volume_truth, "_mesh_occupancy", lambda *args: None)
    slow = true_occupancy(setup, grid, origin, 0.25, angle)
    assert np.array_equal(fast, slow)
    assert 0.05 * fast.size < fast.sum() < 0.9 * fast.size


def test_rows_that_cannot_be_decided_are_said_so():
    from processing.rig.mesh_rays import rows_inside

    cube = pv.Cube(center=(0.0, 0.0, 0.0), x_length=2.0, y_length=2.0, z_length=2.0)
    starts = np.array([[-3.05, 0.1, 0.2],         # through the middle: decided
                       [-3.05, 1.0, 0.3],         # in the top face's plane: on the surface
                       [-3.05, 0.5, 0.5],         # decided
                       [-3.0, 0.5, 0.5]])         # points on the faces x = ±1
    inside, unknown = rows_inside(cube, starts, np.array([1.0, 0.0, 0.0]), 0.5, 13)
    assert list(unknown) == [False, True, False, True]
    expected = (np.abs(-3.05 + 0.5 * np.arange(13)) < 1.0)
    assert np.array_equal(inside[0], expected) and np.array_equal(inside[2], expected)
