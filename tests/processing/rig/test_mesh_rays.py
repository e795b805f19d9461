"""The compiled grid walk gives the crossings VTK's cell locator gives (issue 14)."""
from __future__ import annotations

import numpy as np
import pytest

from processing.rig.mesh_rays import HIT_CAPACITY, MeshIntersector
from processing.rig.shapes import BUILTIN_SHAPES, mount_object
from processing.rig.target import CalibrationTarget


def random_segments(mesh, count: int, seed: int):
    """Segments from around the mesh through it, some starting inside, some missing it,
    some axis-parallel (a direction component exactly 0)."""
    rng = np.random.default_rng(seed)
    low, high = np.array(mesh.bounds[::2]), np.array(mesh.bounds[1::2])
    centre, size = (low + high) / 2, float(np.max(high - low))
    origins = centre + rng.normal(size=(count, 3)) * size * np.array([0.3, 0.3, 0.3])
    origins[: count // 2, 2] -= 2 * size                    # half start well before it
    targets = centre + rng.normal(size=(count, 3)) * size * 0.4
    directions = targets - origins
    directions[:40, 1] = 0.0                                 # horizontal
    directions[40:60, :2] = 0.0                              # along +z only
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    lengths = rng.uniform(0.2, 4.0, count) * size
    return origins, directions, lengths


@pytest.mark.parametrize("shape", BUILTIN_SHAPES + ("target",))
def test_compiled_crossings_equal_vtk_on_every_built_in_shape(shape):
    mesh = (CalibrationTarget(kind="dots").mesh() if shape == "target"
            else mount_object(shape, 40.0))
    fast, slow = MeshIntersector(mesh), MeshIntersector(mesh, compiled=False)
    assert fast.compiled and not slow.compiled
    origins, directions, lengths = random_segments(mesh, 2500, seed=len(shape))
    s, ids, count = fast.all_hits(origins, directions, lengths)
    crossings = 0
    for i in range(len(origins)):
        ref_s, ref_ids = slow.hits(origins[i], directions[i], float(lengths[i]))
        assert count[i] == min(len(ref_s), HIT_CAPACITY), i
        assert np.array_equal(ids[i, :count[i]], ref_ids[:HIT_CAPACITY]), i
        np.testing.assert_allclose(s[i, :count[i]], ref_s[:HIT_CAPACITY], rtol=0, atol=1e-9)
        assert np.all(np.isinf(s[i, count[i]:])) and np.all(ids[i, count[i]:] == -1)
        one_s, one_ids = fast.hits(origins[i], directions[i], float(lengths[i]))
        assert np.array_equal(one_ids, ref_ids)
        crossings += len(ref_s)
    assert crossings > 1000 and (count == 0).sum() > 50       # hits and misses were tested
    first, ref_first = (m.first_hits(origins, directions, lengths) for m in (fast, slow))
    assert np.array_equal(np.isinf(first), np.isinf(ref_first))
    finite = np.isfinite(first)
    np.testing.assert_allclose(first[finite], ref_first[finite], rtol=0, atol=1e-9)


def test_segments_that_end_before_or_start_after_the_mesh_cross_nothing():
    mesh = mount_object("sphere", 40.0)
    fast = MeshIntersector(mesh)
    centre = np.array(mesh.center)
    towards = np.array([[0.0, 0.0, 1.0]] * 2)
    origins = np.array([centre - [0, 0, 100.0], centre + [0, 0, 25.0]])
    s, _, count = fast.all_hits(origins, towards, np.array([70.0, 50.0]))   # 10 mm short; past
    assert list(count) == [0, 0]
    s, _, count = fast.all_hits(origins[:1], towards[:1], np.array([200.0]))
    assert count[0] == 2
    np.testing.assert_allclose(s[0, :2], [80.0, 120.0], atol=0.05)        # the 40 mm sphere


def test_more_crossings_than_the_buffer_keep_the_nearest_ones():
    """A ray along a row of 12 separate cubes crosses 24 faces: the first HIT_CAPACITY."""
    import pyvista as pv

    cubes = pv.merge([pv.Cube(center=(3.0 * k, 0.0, 0.0)) for k in range(12)]).triangulate()
    fast, slow = MeshIntersector(cubes), MeshIntersector(cubes, compiled=False)
    origin, direction = np.array([[-5.0, 0.1, 0.2]]), np.array([[1.0, 0.0, 0.0]])
    s, _, count = fast.all_hits(origin, direction, np.array([60.0]))
    ref_s, _ = slow.hits(origin[0], direction[0], 60.0)
    assert len(ref_s) == 24 and count[0] == HIT_CAPACITY
    np.testing.assert_allclose(s[0], ref_s[:HIT_CAPACITY], atol=1e-12)


def test_the_compiled_walk_compiles_on_first_use_with_an_empty_cache(tmp_path):
    """As after a fresh install: nothing cached; the cache is written where numba is told."""
    from tests.numba_cache import run_with_empty_numba_cache

    script = """
        import numpy as np
        from processing.rig.mesh_rays import MeshIntersector
        from processing.rig.shapes import mount_object
        mesh = mount_object("die", 40.0)
        fast, slow = MeshIntersector(mesh), MeshIntersector(mesh, compiled=False)
        assert fast.compiled
        o = np.array([[0.0, 20.0, -100.0]]); d = np.array([[0.0, 0.0, 1.0]])
        a = fast.all_hits(o, d, np.array([200.0]))
        b = slow.hits(o[0], d[0], 200.0)
        assert a[2][0] == len(b[0]) == 2 and np.allclose(a[0][0, :2], b[0], atol=1e-12)
        print("equal")
    """
    assert "equal" in run_with_empty_numba_cache(script, tmp_path, "LTSTUDIO_RENDER")
