"""Objects to mount on the turntable: built-in shapes and mesh files, scaled and placed.

A mounted object stands on the turntable (lowest point at y = 0), centred on its axis (the
bounding box centre in x and z on the axis), scaled so that its largest bounding-box extent is
``size_mm``. Turning the table by α rotates it about +y (counter-clockwise seen from above).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyvista as pv

from processing.io.mesh_files import MESH_FILE_SUFFIXES, read_mesh_arrays

BUILTIN_SHAPES = ("sphere", "cylinder", "goblet", "die")
MESH_SUFFIXES = MESH_FILE_SUFFIXES


class ShapeError(ValueError):
    """An unknown shape name or an unreadable mesh file."""


def _goblet() -> pv.PolyData:
    """A faceted solid of revolution like the crystal goblet of seed Fig. 3.18 (12 facets)."""
    # profile (radius, height) from the foot's centre around to the bowl's inner centre
    profile = [(0.0, 0.0), (0.42, 0.0), (0.42, 0.04), (0.10, 0.08), (0.07, 0.30), (0.09, 0.42),
               (0.30, 0.50), (0.42, 0.66), (0.46, 0.86), (0.47, 1.0), (0.43, 1.0),
               (0.41, 0.86), (0.37, 0.70), (0.25, 0.58), (0.0, 0.54)]
    return revolve_profile(profile, facets=12)


def revolve_profile(profile: list[tuple[float, float]], facets: int) -> pv.PolyData:
    """Closed triangle mesh of a (radius, height) profile turned about +y in ``facets`` flat
    facets; the profile starts and ends on the axis (radius 0)."""
    angles = np.arange(facets) * 2 * math.pi / facets
    rings = len(profile)
    points = np.array([[r * math.cos(a), h, r * math.sin(a)] for r, h in profile for a in angles])
    faces = []
    for i in range(rings - 1):
        for k in range(facets):
            a, b = i * facets + k, i * facets + (k + 1) % facets
            c, d = a + facets, b + facets
            faces += [[3, a, c, b], [3, b, c, d]]
    mesh = pv.PolyData(points, np.array(faces).ravel()).clean(tolerance=1e-9)
    mesh = mesh.extract_cells(np.flatnonzero(mesh.compute_cell_sizes(length=False, volume=False)
                                             .cell_data["Area"] > 1e-12))
    return mesh.extract_surface(algorithm=None).triangulate().clean()


def _die() -> pv.PolyData:
    """A die-like cube: bevelled edges (a truncated cube), faces subdivided."""
    cube = pv.Cube(x_length=1.0, y_length=1.0, z_length=1.0).triangulate()
    cube = cube.subdivide(3, subfilter="linear")
    points = np.asarray(cube.points)
    # pull the points towards a rounded cube: superellipsoid-like bevel of the edges
    norm = np.linalg.norm(points, ord=8, axis=1, keepdims=True)
    cube.points = 0.5 * points / norm
    return cube.clean()


def builtin_shape(name: str) -> pv.PolyData:
    """The unit-scale triangle mesh of a built-in shape (see `BUILTIN_SHAPES`)."""
    if name == "sphere":
        return pv.Sphere(radius=0.5, theta_resolution=96, phi_resolution=64).triangulate()
    if name == "cylinder":
        return pv.Cylinder(radius=0.35, height=1.0, direction=(0, 1, 0), resolution=96,
                           capping=True).triangulate().subdivide(1, subfilter="linear").clean()
    if name == "goblet":
        return _goblet()
    if name == "die":
        return _die()
    raise ShapeError(f"unknown shape {name!r}; built-in shapes: {', '.join(BUILTIN_SHAPES)}")


def read_mesh(path: str | Path) -> pv.PolyData:
    """Read a triangle mesh file (PLY, STL, OBJ), checked before VTK sees any of it.

    The file is parsed by `processing.io.mesh_files` (counts against the bytes present, face
    indices against the vertices, finite coordinates): a truncated or bit-flipped file is
    refused with a `ShapeError` naming it, instead of crashing inside VTK's readers.
    """
    path = Path(path)
    points, triangles = read_mesh_arrays(path, ShapeError)
    cells = np.column_stack([np.full(len(triangles), 3, np.int64), triangles]).ravel()
    mesh = pv.PolyData(points, faces=cells).clean()
    if mesh.n_cells == 0 or mesh.n_points < 3:
        raise ShapeError(f"{path}: the mesh has no faces of non-zero size")
    extent = np.asarray(mesh.bounds[1::2]) - np.asarray(mesh.bounds[0::2])
    if not extent.max() > 0:
        raise ShapeError(f"{path}: the mesh is degenerate (zero size)")
    return mesh


def object_mesh(object_spec: str) -> pv.PolyData:
    """A built-in shape by name, or a mesh file by path."""
    if object_spec in BUILTIN_SHAPES:
        return builtin_shape(object_spec)
    return read_mesh(object_spec)


def place_on_turntable(mesh: pv.PolyData, size_mm: float) -> pv.PolyData:
    """Scale ``mesh`` to a largest extent of ``size_mm`` and stand it on the turntable centre."""
    if not (isinstance(size_mm, (int, float)) and math.isfinite(size_mm) and size_mm > 0):
        raise ShapeError(f"size_mm must be a positive number, got {size_mm!r}")
    points = np.asarray(mesh.points, dtype=float)
    low, high = points.min(axis=0), points.max(axis=0)
    extent = float(np.max(high - low))
    if extent <= 0:
        raise ShapeError("the mesh is degenerate (zero size)")
    centre = (low + high) / 2.0
    scaled = (points - np.array([centre[0], low[1], centre[2]])) * (size_mm / extent)
    placed = mesh.copy()
    placed.points = scaled
    return placed


def turntable_rotation(angle_rad: float) -> np.ndarray:
    """The turntable's rotation: about +y by ``angle_rad`` (object at angle 0 → world at the
    angle; counter-clockwise seen from above). The one definition the rig, its ground truth and
    the merge of scans (`processing.mesh.merge`) share."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotate_on_turntable(mesh: pv.PolyData, angle_rad: float) -> pv.PolyData:
    """The mesh turned with the table to ``angle_rad`` (world coordinates)."""
    turned = mesh.copy()
    turned.points = np.asarray(mesh.points, float) @ turntable_rotation(angle_rad).T
    return turned
