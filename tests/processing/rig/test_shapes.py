"""Objects: built-in shapes and mesh files are scaled to size_mm and stood on the turntable."""
from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

from processing.rig.description import RigError, load_rig
from processing.rig.scene import SceneSetup
from processing.rig.shapes import (BUILTIN_SHAPES, ShapeError, builtin_shape, place_on_turntable,
                                   read_mesh, rotate_on_turntable)


@pytest.mark.parametrize("name", BUILTIN_SHAPES)
def test_builtin_shapes_are_closed_and_placed(name):
    mesh = place_on_turntable(builtin_shape(name), 40.0)
    open_edges = mesh.extract_feature_edges(boundary_edges=True, feature_edges=False,
                                            manifold_edges=False, non_manifold_edges=True)
    assert open_edges.n_cells == 0
    low, high = np.asarray(mesh.bounds[0::2]), np.asarray(mesh.bounds[1::2])
    assert np.max(high - low) == pytest.approx(40.0)
    assert low[1] == pytest.approx(0.0)
    assert (low + high)[[0, 2]] == pytest.approx([0.0, 0.0], abs=1e-6)


def test_a_mesh_file_is_read_scaled_and_turned(tmp_path):
    path = tmp_path / "box.stl"
    pv.Box(bounds=(5, 15, 2, 4, -1, 1)).triangulate().save(path)
    mesh = place_on_turntable(read_mesh(path), 25.0)
    assert np.asarray(mesh.bounds[1::2]) - np.asarray(mesh.bounds[0::2]) == pytest.approx(
        [25.0, 5.0, 5.0])
    turned = rotate_on_turntable(mesh, np.pi / 2)
    assert turned.bounds[1] - turned.bounds[0] == pytest.approx(5.0)


def test_bad_objects_and_rigs_are_refused(tmp_path):
    with pytest.raises(ShapeError, match="unknown shape"):
        builtin_shape("teapot")
    with pytest.raises(ShapeError, match="not found"):
        read_mesh(tmp_path / "missing.ply")
    with pytest.raises(RigError, match="unknown field"):
        load_rig({"tank": {"colour": "blue"}})
    with pytest.raises(RigError, match="mode"):
        SceneSetup(mode="sideways")
    with pytest.raises(RigError, match="artifact"):
        SceneSetup(artifacts=("smoke",))
