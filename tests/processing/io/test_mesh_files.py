"""Mesh files from elsewhere: what VTK writes is read back exactly; a damaged file is refused
with `ShapeError` (never handed to VTK, whose readers crash on it)."""
from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from processing.io.mesh_files import read_mesh_arrays
from processing.rig.shapes import ShapeError, read_mesh
from tests.hostile import mutated

FORMATS = {"ply": (".ply", {"binary": True}), "ply-ascii": (".ply", {"binary": False}),
           "stl": (".stl", {"binary": True}), "stl-ascii": (".stl", {"binary": False}),
           "obj": (".obj", {})}


def _triangles(mesh: pv.PolyData) -> np.ndarray:
    return np.asarray(mesh.faces).reshape(-1, 4)[:, 1:]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("meshes")


@pytest.fixture(scope="module")
def written(folder) -> dict[str, bytes]:
    sphere = pv.Sphere(theta_resolution=7, phi_resolution=5)
    files = {}
    for name, (suffix, options) in FORMATS.items():
        sphere.save(folder / f"{name}{suffix}", **options)
        files[name] = (folder / f"{name}{suffix}").read_bytes()
    return files


@pytest.mark.parametrize("name", FORMATS)
def test_what_vtk_writes_is_read_as_vtk_reads_it(folder, written, name):
    path = folder / f"{name}{FORMATS[name][0]}"
    points, triangles = read_mesh_arrays(path, ShapeError)
    reference = pv.read(path)                  # a valid file: VTK's reader is safe on it
    # the same triangles, corner by corner (VTK's STL reader merges repeated corners)
    np.testing.assert_array_equal(points[triangles], np.asarray(reference.points, np.float64)[
        _triangles(reference.triangulate())])


def test_polygons_become_triangle_fans(folder):
    (folder / "quad.obj").write_text("v 0 0 0\nv 2 0 0\nv 2 1 0\nv 0 1 0\nf 1 2 3 4\n"
                                     "f -4 -2 -1\n")
    points, triangles = read_mesh_arrays(folder / "quad.obj", ShapeError)
    assert points.shape == (4, 3)
    assert sorted(map(tuple, triangles)) == [(0, 1, 2), (0, 2, 3), (0, 2, 3)]
    ply = (b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
           b"property float z\nelement face 2\nproperty list uchar int vertex_indices\n"
           b"end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n4 0 1 2 3\n3 0 1 4\n")
    (folder / "mixed.ply").write_bytes(ply)
    _, triangles = read_mesh_arrays(folder / "mixed.ply", ShapeError)
    assert sorted(map(tuple, triangles)) == [(0, 1, 2), (0, 1, 4), (0, 2, 3)]


@pytest.mark.parametrize(("name", "content", "reason"), [
    ("nan.obj", b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "must be finite"),
    ("huge.obj", b"v 0 0 0\nv 1e300 0 0\nv 0 1 0\nf 1 2 3\n", "beyond"),
    ("index.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "refers to vertex 3"),
    ("line.obj", b"v 0 0 0\nv 1 0 0\nf 1 2\n", "damaged OBJ line 3"),
    ("big.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n",
     "damaged OBJ line 4"),
    ("format.ply", b"ply\nformat binary_middle_endian 1.0\nend_header\n", "header line 2"),
    ("count.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y"
                  b"\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n5 5 5\n",
     "3 values after the last element"),
    ("solid.stl", b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n",
     "truncated ASCII STL (no endsolid line)"),
    ("mesh.vtk", b"# vtk DataFile Version 3.0\n", "unsupported mesh format '.vtk'"),
])
def test_damaged_meshes_are_refused_by_name(folder, name, content, reason):
    (folder / name).write_bytes(content)
    with pytest.raises(ShapeError) as refused:
        read_mesh(folder / name)
    assert str(refused.value).startswith(f"{folder / name}: ")
    assert reason in str(refused.value)


@given(st.data())
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_a_damaged_mesh_is_read_or_refused(folder, written, data):
    """Any edit of a valid file of any format: a mesh or `ShapeError`, never a crash."""
    name = data.draw(st.sampled_from(sorted(written)))
    path = folder / f"mutated{FORMATS[name][0]}"
    path.write_bytes(data.draw(mutated(written[name])))
    try:
        mesh = read_mesh(path)
    except ShapeError as exc:
        assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
    else:
        assert mesh.n_cells > 0 and np.isfinite(np.asarray(mesh.points)).all()


def _ply_bytes(points: np.ndarray, polygons: list[list[int]], fmt: str) -> bytes:
    """A PLY file written here, independently of VTK (float32 x y z, 'list uchar int')."""
    header = (f"ply\nformat {fmt} 1.0\nelement vertex {len(points)}\nproperty float x\n"
              f"property float y\nproperty float z\nelement face {len(polygons)}\n"
              "property list uchar int vertex_indices\nend_header\n").encode()
    if fmt == "ascii":
        rows = [" ".join(repr(float(c)) for c in p) for p in points]
        rows += [" ".join(map(str, [len(f), *f])) for f in polygons]
        return header + "\n".join(rows).encode() + b"\n"
    order = "<" if fmt == "binary_little_endian" else ">"
    body = points.astype(order + "f4").tobytes()
    for face in polygons:
        body += np.uint8(len(face)).tobytes() + np.asarray(face, order + "i4").tobytes()
    return header + body


@given(st.integers(3, 40).flatmap(lambda n: st.tuples(
    st.lists(st.tuples(*[st.floats(-1e3, 1e3, width=32)] * 3), min_size=n, max_size=n),
    st.lists(st.lists(st.integers(0, n - 1), min_size=3, max_size=6), min_size=1,
             max_size=30))),
    st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian"]))
@settings(max_examples=150, deadline=None)
def test_a_random_ply_is_read_exactly(folder, mesh, fmt):
    """Triangles, quads, pentagons, hexagons (equal or mixed lengths), in every PLY format."""
    points, polygons = np.asarray(mesh[0], np.float32), mesh[1]
    (folder / "random.ply").write_bytes(_ply_bytes(points, polygons, fmt))
    read_points, triangles = read_mesh_arrays(folder / "random.ply", ShapeError)
    np.testing.assert_array_equal(read_points, points.astype(np.float64))
    fans = sorted((f[0], f[k], f[k + 1]) for f in polygons for k in range(1, len(f) - 1))
    assert sorted(map(tuple, triangles.tolist())) == fans


_ASCII_HEADER = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                 b"property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                 b"end_header\n0 0 0\n1 0 0\n0 1 0\n")


@pytest.mark.parametrize(("face", "reason"), [
    (b"inf 0 1 2", "list length inf"), (b"nan 0 1 2", "list length nan"),
    (b"-3 0 1 2", "list length -3"), (b"3 0 1 1e30", "not a whole number"),
    (b"3 0 1 1.5", "not a whole number"), (b"3 0 1 2 7", "1 values after the last element"),
])
def test_damaged_ascii_ply_faces_are_refused(folder, face, reason):
    (folder / "face.ply").write_bytes(_ASCII_HEADER + face + b"\n")
    with pytest.raises(ShapeError, match=reason):
        read_mesh_arrays(folder / "face.ply", ShapeError)


def test_a_negative_binary_list_length_is_refused(folder):
    header = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
              b"property float y\nproperty float z\nelement face 1\n"
              b"property list char int vertex_indices\nend_header\n")
    body = (np.zeros(9, "<f4").tobytes() + np.int8(-3).tobytes()
            + np.arange(3, dtype="<i4").tobytes())
    (folder / "negative.ply").write_bytes(header + body)
    with pytest.raises(ShapeError, match="list length -3"):
        read_mesh_arrays(folder / "negative.ply", ShapeError)
