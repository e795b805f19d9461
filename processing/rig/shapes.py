"""Objects to mount on the turntable: built-in shapes and mesh files, scaled and placed.

A mounted object stands on the turntable (lowest point at y = 0), centred on its axis (the
bounding box centre in x and z on the axis), scaled so that its largest bounding-box extent is
``size_mm``. Turning the table by α rotates it about +y (counter-clockwise seen from above).

Exception: ``cylinders``, the seed's quantitative volume test (Fig. 3.19), is a fixed layout in
absolute millimetres (`CYLINDERS`: 10 mm glass cylinders near, in the middle of and far from
the camera) and ignores ``size_mm`` (`FIXED_SIZE_SHAPES`), so that its ground truth is the
analytic axes and radii of `CYLINDERS` whatever the scan's size option says.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyvista as pv

from processing.io.mesh_files import MESH_FILE_SUFFIXES, read_mesh_arrays
from processing.rig.catalog import BUILTIN_SHAPES

MESH_SUFFIXES = MESH_FILE_SUFFIXES
#: Shapes built in world millimetres, already standing on the turntable: never rescaled.
FIXED_SIZE_SHAPES = ("cylinders",)
#: Facets of each glass cylinder of `cylinders`: the polygon's vertices lie on the radius,
#: its flat sides at most r·(1 − cos(π/512)) = 0.0001 mm inside it.
CYLINDER_FACETS = 512


@dataclass(frozen=True)
class GlassCylinder:
    """A vertical glass cylinder of `cylinders` at turntable angle 0 (world mm): axis through
    (``x_mm``, ·, ``z_mm``) parallel to +y, from ``y_low_mm`` to ``y_high_mm``."""

    position: str            # "near", "middle" or "far" (from the camera, which looks along +z)
    x_mm: float
    z_mm: float
    radius_mm: float
    y_low_mm: float
    y_high_mm: float

    def axis_at(self, angle_rad: float) -> np.ndarray:
        """(x, z) of the axis with the table turned to ``angle_rad``."""
        x, _, z = turntable_rotation(angle_rad) @ np.array([self.x_mm, 0.0, self.z_mm])
        return np.array([x, z])

    def to_json(self) -> dict:
        return {"position": self.position, "axis_x_mm": self.x_mm, "axis_z_mm": self.z_mm,
                "axis_direction": [0.0, 1.0, 0.0], "radius_mm": self.radius_mm,
                "y_low_mm": self.y_low_mm, "y_high_mm": self.y_high_mm}


#: The layout of `cylinders` (seed Fig. 3.19: 10 mm cylinders near and far from the camera,
#: the far one seen partly through other glass). The far cylinder stands behind the middle one,
#: overlapping it by half its width in x, so the viewing rays to its right half cross the middle
#: cylinder first: an index mismatch bends them there and the far boundary moves most (§3.7);
#: the near one is seen through nothing but its own glass. The layout is centred on the axis.
CYLINDERS = (
    GlassCylinder("near", -9.0, -17.0, 5.0, 0.0, 30.0),
    GlassCylinder("middle", 9.0, 0.0, 5.0, 0.0, 30.0),
    GlassCylinder("far", 4.0, 17.0, 5.0, 0.0, 30.0),
)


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


def _cylinders() -> pv.PolyData:
    """The closed meshes of the `CYLINDERS` (separate components), world mm at angle 0."""
    parts = [pv.Cylinder(center=(c.x_mm, (c.y_low_mm + c.y_high_mm) / 2, c.z_mm),
                         direction=(0.0, 1.0, 0.0), radius=c.radius_mm,
                         height=c.y_high_mm - c.y_low_mm, resolution=CYLINDER_FACETS,
                         capping=True).triangulate() for c in CYLINDERS]
    merged = parts[0].merge(parts[1:])
    merged.points = np.asarray(merged.points, dtype=np.float64)
    return merged.clean(tolerance=1e-9)


def _torus() -> pv.PolyData:
    """A clear non-convex ring: ring radius 1, tube radius 0.4, in the x–y plane (facing the
    camera at angle 0), the geometry the surface end-to-end test writes to a mesh file."""
    return pv.ParametricTorus(ringradius=1.0, crosssectionradius=0.4).triangulate().clean()


def builtin_shape(name: str) -> pv.PolyData:
    """The triangle mesh of a built-in shape (see `BUILTIN_SHAPES`): unit scale, except the
    `FIXED_SIZE_SHAPES`, which are in world millimetres."""
    if name == "sphere":
        return pv.Sphere(radius=0.5, theta_resolution=96, phi_resolution=64).triangulate()
    if name == "cylinder":
        return pv.Cylinder(radius=0.35, height=1.0, direction=(0, 1, 0), resolution=96,
                           capping=True).triangulate().subdivide(1, subfilter="linear").clean()
    if name == "goblet":
        return _goblet()
    if name == "die":
        return _die()
    if name == "cylinders":
        return _cylinders()
    if name == "torus":
        return _torus()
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


def mount_object(object_spec: str, size_mm: float) -> pv.PolyData:
    """The object ``object_spec`` standing on the turntable at angle 0 (world mm): scaled to
    ``size_mm`` by `place_on_turntable`, except the `FIXED_SIZE_SHAPES` (built in place)."""
    if object_spec in FIXED_SIZE_SHAPES:
        return builtin_shape(object_spec)
    return place_on_turntable(object_mesh(object_spec), size_mm)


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
