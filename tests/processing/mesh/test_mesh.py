"""Organized meshing, merging by turntable angle, ICP, exports."""
import numpy as np
import pytest
import tifffile

from processing.mesh.export import read_mesh_file, write_depth_tiff, write_mesh
from processing.mesh.icp import icp_transform
from processing.mesh.merge import ScanMesh, merge_scans, to_object_frame
from processing.mesh.organized import MeshError, mesh_organized_points
from processing.rig.shapes import turntable_rotation


def _grid(v, u, z):
    vv, uu = np.mgrid[0:v, 0:u].astype(float)
    return np.stack([uu, vv, np.broadcast_to(z, (v, u))], axis=-1)


def test_plane_grid_gives_two_triangles_per_quad_facing_the_camera():
    depth = np.full((5, 7), 3.0)
    vertices, faces = mesh_organized_points(_grid(5, 7, 10.0), depth)
    assert len(vertices) == 35 and len(faces) == 2 * 4 * 6
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    assert np.allclose(normals[:, :2], 0) and np.all(normals[:, 2] != 0)
    assert len(np.unique(np.sign(normals[:, 2]))) == 1       # consistent orientation


def test_mesh_breaks_at_depth_jumps_and_holes():
    depth = np.full((4, 6), 1.0)
    depth[:, 3:] = 9.0                                        # a step of 8 frames
    points = _grid(4, 6, depth)
    _, faces = mesh_organized_points(points, depth, max_jump=2.0)
    assert len(faces) == 2 * 3 * 2 + 2 * 3 * 2                # both sides, no bridge
    assert len(mesh_organized_points(points, depth, max_jump=10.0)[1]) == 2 * 3 * 5
    depth[1, 1] = np.nan
    vertices, faces = mesh_organized_points(points, depth, max_jump=2.0)
    assert len(vertices) == 23 and len(faces) == 12 - 6 + 12


def test_merge_undoes_the_turntable_rotation():
    rng = np.random.default_rng(0)
    obj = rng.normal(size=(50, 3))
    scans = []
    for angle in (0.0, 1.0, 2.5):
        world = obj @ turntable_rotation(angle).T              # object turned with the table
        scans.append(ScanMesh(world, np.array([[0, 1, 2]]), angle))
    vertices, faces = merge_scans(scans)
    assert np.allclose(vertices, np.concatenate([obj] * 3))
    assert faces.tolist() == [[0, 1, 2], [50, 51, 52], [100, 101, 102]]
    assert np.allclose(to_object_frame(obj @ turntable_rotation(0.3).T, 0.3), obj)
    # +y is the axis: y is unchanged, and a point on +x moves to −z for a positive angle
    assert np.allclose(turntable_rotation(np.pi / 2) @ [1, 0, 0], [0, 0, -1])


def test_icp_recovers_a_small_misalignment():
    v, u = np.mgrid[0:30, 0:30] / 14.5 - 1.0
    grid = np.stack([u * 20, v * 20, 3 * np.sin(u * 2) + 2 * np.cos(v * 3)], axis=-1)
    target, target_faces = mesh_organized_points(grid, np.zeros((30, 30)))
    angle = np.radians(2.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                         [0, 0, 1]])
    source = target @ rotation.T + [0.5, -0.3, 0.2]
    matrix = icp_transform(source, target, target_faces=target_faces, iterations=100)
    moved = source @ matrix[:3, :3].T + matrix[:3, 3]
    assert np.sqrt(np.mean(np.sum((moved - target) ** 2, axis=1))) < 0.05


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".obj"])
def test_mesh_round_trip(tmp_path, suffix):
    vertices, faces = mesh_organized_points(_grid(4, 5, 2.0), np.zeros((4, 5)))
    path = write_mesh(tmp_path / f"m{suffix}", vertices, faces)
    mesh = read_mesh_file(path)
    assert mesh.n_cells == len(faces)
    assert np.allclose(np.sort(np.unique(np.asarray(mesh.points), axis=0), axis=0),
                       np.sort(vertices, axis=0))
    assert [p.name for p in tmp_path.iterdir()] == [f"m{suffix}"]   # no temporary left


def test_empty_mesh_and_bad_format_are_refused(tmp_path):
    with pytest.raises(MeshError, match="empty"):
        write_mesh(tmp_path / "e.ply", np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(MeshError, match="format"):
        write_mesh(tmp_path / "e.xyz", np.zeros((3, 3)), np.array([[0, 1, 2]]))
    assert not list(tmp_path.iterdir())


def test_depth_tiff_is_float32_with_nan(tmp_path):
    depth = np.arange(12, dtype=np.float64).reshape(3, 4) + 0.25
    depth[1, 2] = np.nan
    back = tifffile.imread(write_depth_tiff(tmp_path / "d.tif", depth))
    assert back.dtype == np.float32 and np.array_equal(back, depth.astype(np.float32),
                                                       equal_nan=True)
    pages = tifffile.imread(write_depth_tiff(tmp_path / "p.tif", np.stack([depth, depth + 1])))
    assert pages.shape == (2, 3, 4)
