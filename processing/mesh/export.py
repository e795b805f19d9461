"""Mesh and depth-map files: PLY, STL, OBJ (VTK writers via pyvista), 32-bit float TIFF.

Writing is atomic (a temporary file in the same folder, then a rename), so a failed export
never leaves a file that looks like a result.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyvista as pv

from processing.io.atomic import atomic_path
from processing.mesh.organized import MeshError

MESH_FORMATS = (".ply", ".stl", ".obj")


def to_polydata(vertices: np.ndarray, faces: np.ndarray) -> pv.PolyData:
    """A pyvista triangle mesh."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"vertices must be (N, 3), got shape {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise MeshError(f"faces must be (M, 3), got shape {faces.shape}")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError("faces refer to vertices that do not exist")
    cells = np.hstack([np.full((len(faces), 1), 3, np.int64), faces]).ravel()
    return pv.PolyData(vertices, faces=cells) if len(faces) else pv.PolyData(vertices)


def _atomic(path: Path, write) -> Path:
    with atomic_path(path) as temporary:
        write(str(temporary))
    return path


def write_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Write a triangle mesh as PLY (binary), STL (binary) or OBJ, by the file extension."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise MeshError(f"{path}: mesh format must be one of {', '.join(MESH_FORMATS)}")
    if len(vertices) == 0:
        raise MeshError(f"{path}: refusing to write an empty mesh")
    if suffix == ".stl" and len(faces) == 0:
        raise MeshError(f"{path}: STL holds triangles only and the mesh has none")
    mesh = to_polydata(vertices, faces)
    return _atomic(path, lambda name: mesh.save(name, binary=True) if suffix != ".obj"
                   else mesh.save(name))


def read_mesh_file(path: str | Path) -> pv.PolyData:
    """Read a mesh file (PLY, STL, OBJ)."""
    try:
        return pv.read(str(path))
    except Exception as exc:  # VTK readers raise assorted errors
        raise MeshError(f"{path}: not a readable mesh ({exc})") from None


def write_depth_tiff(path: str | Path, depth: np.ndarray) -> Path:
    """Write depth maps as 32-bit float TIFF (NaN: no surface).

    ``depth`` is one map (V, U) or one per orientation (n, V, U), written as n pages.
    """
    import tifffile

    depth = np.asarray(depth)
    if depth.ndim not in (2, 3) or depth.size == 0:
        raise MeshError(f"depth must be (V, U) or (n, V, U), got shape {depth.shape}")
    data = depth.astype(np.float32)
    axes = "YX" if data.ndim == 2 else "QYX"
    return _atomic(Path(path), lambda name: tifffile.imwrite(
        name, data, photometric="minisblack", metadata={"axes": axes}))
