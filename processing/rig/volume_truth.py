"""What a reconstructed volume of the virtual rig is measured against: the true solid.

The true object of a `SceneSetup` is known exactly: the sphere and the `cylinders` analytically
(centre and radius; each cylinder's axis, radius and height, `shapes.CYLINDERS`), every other
shape (torus, goblet, die, mesh files) as its closed mounted mesh (signed distance by VTK's
`vtkImplicitPolyDataDistance`, exact to the triangles the renderer draws). The turntable turns
it by ``angle_rad`` (`shapes.turntable_rotation`).

`true_signed_distance` — mm to the true surface, negative inside; `true_occupancy` — the true
solid voxelised by inside tests at voxel centres (a mesh solid row by row from the signs of
its crossings with the compiled ray tracer, `mesh_rays.rows_inside`, when numba is there); `volume_ground_truth` — the scores of a
reconstructed occupancy volume and its isosurface (the ``ground_truth`` of ``ltstudio
reconstruct volume`` on simulated sessions). Grids are (z, y, x) arrays whose voxel [0, 0, 0]
has its centre at ``origin_mm`` = (x0, y0, z0) (world mm), spaced ``voxel_mm``. Pure numpy and
VTK, no Qt.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from processing.rig.scene import SceneSetup
from processing.rig.shapes import CYLINDERS, turntable_rotation

#: Isosurface vertices this close (mm) to a cylinder's cap planes are left out of its side-wall
#: RMS (the caps and the corners are not the wall the seed measured).
CAP_MARGIN_MM = 1.0
#: Object voxels farther than this many voxels outside the true solid count as left-over
#: artifacts (``outside_voxels``; a needle shadow not removed).
OUTSIDE_VOXELS = 2.0
#: Voxels per side of the coarse pass of `true_occupancy` (only voxels near the coarse surface
#: are evaluated at full resolution).
COARSE_FACTOR = 4


class VolumeTruthError(ValueError):
    """Arguments that cannot be scored (the message says which and why)."""


def _solid(setup: SceneSetup) -> str:
    if setup.target is not None:
        raise VolumeTruthError("the scene holds a calibration target, not an object to score")
    if setup.object == "cylinders":
        return "cylinders"
    if setup.object == "sphere":
        return "sphere"
    return "mesh"


def _to_object_frame(points: np.ndarray, angle_rad: float) -> np.ndarray:
    """World points at turntable angle ``angle_rad`` → the object's frame at angle 0."""
    return np.asarray(points, float) @ turntable_rotation(angle_rad)


def _sphere_distance(setup: SceneSetup, local: np.ndarray) -> np.ndarray:
    radius = float(setup.size_mm) / 2.0         # built-in sphere: extent = size, on the table
    return np.linalg.norm(local - np.array([0.0, radius, 0.0]), axis=-1) - radius


def _cylinder_distance(cylinder, local: np.ndarray) -> np.ndarray:
    """Exact signed distance to a capped cylinder."""
    radial = np.hypot(local[..., 0] - cylinder.x_mm, local[..., 2] - cylinder.z_mm) \
        - cylinder.radius_mm
    axial = np.maximum(cylinder.y_low_mm - local[..., 1], local[..., 1] - cylinder.y_high_mm)
    outside = np.hypot(np.maximum(radial, 0.0), np.maximum(axial, 0.0))
    return outside + np.minimum(np.maximum(radial, axial), 0.0)


def _mesh_distance(setup: SceneSetup) -> Callable[[np.ndarray], np.ndarray]:
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk, vtk_to_numpy

    mesh = setup.mounted_mesh().compute_normals(cell_normals=True, point_normals=True,
                                                 auto_orient_normals=True,
                                                 consistent_normals=True)
    implicit = vtk.vtkImplicitPolyDataDistance()
    implicit.SetInput(mesh)

    def distance(local: np.ndarray) -> np.ndarray:
        flat = np.ascontiguousarray(local.reshape(-1, 3), dtype=np.float64)
        out = vtk.vtkDoubleArray()
        implicit.FunctionValue(numpy_to_vtk(flat, deep=True), out)
        return vtk_to_numpy(out).reshape(local.shape[:-1]).copy()

    return distance


def true_signed_distance(setup: SceneSetup, points_mm: np.ndarray, angle_rad: float = 0.0
                         ) -> np.ndarray:
    """Signed distance (mm, < 0 inside) of world points to the true object at ``angle_rad``."""
    local = _to_object_frame(points_mm, angle_rad)
    kind = _solid(setup)
    if kind == "sphere":
        return _sphere_distance(setup, local)
    if kind == "cylinders":
        return np.min([_cylinder_distance(c, local) for c in CYLINDERS], axis=0)
    if not local.size:
        return np.empty(local.shape[:-1])
    return _mesh_distance(setup)(local)


def _grid_points(shape: tuple[int, ...], origin_mm, voxel_mm: float,
                 index_step: int = 1) -> np.ndarray:
    z, y, x = (np.arange(0, n, index_step) for n in shape)
    origin = np.asarray(origin_mm, float)
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    return np.stack([origin[0] + xx * voxel_mm, origin[1] + yy * voxel_mm,
                     origin[2] + zz * voxel_mm], axis=-1)


def _check_grid(shape, origin_mm, voxel_mm) -> None:
    if len(shape) != 3 or min(shape) < 1:
        raise VolumeTruthError(f"occupancy must be a non-empty (z, y, x) array, got shape "
                               f"{tuple(shape)}")
    if not (np.isfinite(voxel_mm) and voxel_mm > 0):
        raise VolumeTruthError(f"voxel_mm must be a positive number, got {voxel_mm!r}")
    if np.shape(origin_mm) != (3,) or not np.all(np.isfinite(origin_mm)):
        raise VolumeTruthError(f"origin_mm must be (x0, y0, z0) in mm, got {origin_mm!r}")


def true_occupancy(setup: SceneSetup, shape: tuple[int, int, int], origin_mm,
                   voxel_mm: float, angle_rad: float = 0.0) -> np.ndarray:
    """The true solid on a (z, y, x) grid: ``True`` where the voxel centre is inside.

    A coarse pass (every `COARSE_FACTOR`-th voxel) decides the voxels far from the surface;
    only those within reach of it are tested one by one.
    """
    _check_grid(shape, origin_mm, voxel_mm)
    if _solid(setup) == "mesh":
        occupancy = _mesh_occupancy(setup, shape, origin_mm, voxel_mm, angle_rad)
        if occupancy is not None:
            return occupancy
    f = COARSE_FACTOR
    coarse = true_signed_distance(setup, _grid_points(shape, origin_mm, voxel_mm, f), angle_rad)
    # a coarse sample decides its f³ block when the surface is farther than the block's reach
    reach = np.sqrt(3.0) * f * voxel_mm

    def blocks(decided: np.ndarray) -> np.ndarray:       # each coarse sample's f³ block
        return np.ascontiguousarray(np.repeat(np.repeat(np.repeat(decided, f, 0), f, 1), f, 2)[
            :shape[0], :shape[1], :shape[2]])

    occupancy = blocks(coarse < 0)
    undecided = blocks(np.abs(coarse) <= reach)
    if undecided.any():
        k, j, i = np.nonzero(undecided)
        origin = np.asarray(origin_mm, float)
        points = np.stack([origin[0] + i * voxel_mm, origin[1] + j * voxel_mm,
                           origin[2] + k * voxel_mm], axis=-1)
        occupancy[k, j, i] = true_signed_distance(setup, points, angle_rad) < 0
    return occupancy


def _mesh_occupancy(setup: SceneSetup, shape: tuple[int, int, int], origin_mm,
                    voxel_mm: float, angle_rad: float) -> np.ndarray | None:
    """A mesh solid voxelised row by row along x by the signed crossings of each row
    (`mesh_rays.rows_inside`, compiled); rows it cannot decide by the signed distance.
    None without the compiled kernels."""
    from processing.rig.mesh_rays import rows_inside

    nz, ny, nx = shape
    origin = np.asarray(origin_mm, float)
    k, j = np.meshgrid(np.arange(nz), np.arange(ny), indexing="ij")
    starts = np.stack([np.full(k.shape, origin[0]), origin[1] + j * voxel_mm,
                       origin[2] + k * voxel_mm], axis=-1).reshape(-1, 3)
    along = _to_object_frame(np.array([[1.0, 0.0, 0.0]]), angle_rad)[0]
    answer = rows_inside(setup.mounted_mesh(), _to_object_frame(starts, angle_rad), along,
                         voxel_mm, nx)
    if answer is None:
        return None
    inside, unknown = answer
    for row in np.flatnonzero(unknown):
        points = starts[row] + np.arange(nx)[:, None] * np.array([voxel_mm, 0.0, 0.0])
        inside[row] = true_signed_distance(setup, points, angle_rad) < 0
    return inside.reshape(nz, ny, nx)


def _object_box(setup: SceneSetup, angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(setup.mounted_mesh().points, float) @ turntable_rotation(angle_rad).T
    return points.min(axis=0), points.max(axis=0)


def volume_ground_truth(setup: SceneSetup, occupancy: np.ndarray, origin_mm, voxel_mm: float,
                        mesh_vertices: np.ndarray, angle_rad: float = 0.0) -> dict[str, Any]:
    """Scores of a reconstructed volume against the true object of ``setup``.

    Parameters
    ----------
    occupancy
        (z, y, x) floats in [0, 1]; voxels ≥ 0.5 are object.
    origin_mm, voxel_mm
        World position (x0, y0, z0) of voxel [0, 0, 0]'s centre; voxel edge.
    mesh_vertices
        (N, 3) world mm: the isosurface's vertices.
    angle_rad
        Turntable angle of the object in the volume.

    Returns
    -------
    dict
        ``surface_rms_mm`` — RMS distance of the vertices to the true surface (NaN without
        vertices); ``iou`` — voxel IoU of occupancy ≥ 0.5 with the true solid inside the
        true object's bounding box grown by max(2 mm, 5 voxels); ``outside_voxels`` — object
        voxels more than `OUTSIDE_VOXELS` voxels outside the true solid; for the ``cylinders``
        scene ``cylinders``: per cylinder (``position`` near/middle/far) the ``rms_mm`` of
        |distance to the axis − radius| over the ``samples`` vertices on its side wall (the
        vertices nearest to that axis, more than `CAP_MARGIN_MM` from its caps, within one
        radius of its wall).
    """
    occupancy = np.asarray(occupancy)
    _check_grid(occupancy.shape, origin_mm, voxel_mm)
    vertices = np.asarray(mesh_vertices, float).reshape(-1, 3)
    if not np.all(np.isfinite(vertices)):
        raise VolumeTruthError("mesh_vertices must be finite (N, 3) world millimetres")
    solid = occupancy >= 0.5
    origin = np.asarray(origin_mm, float)
    # IoU inside the object's grown bounding box
    low, high = _object_box(setup, angle_rad)
    margin = max(2.0, 5.0 * voxel_mm)
    start = np.clip(np.floor((low - margin - origin) / voxel_mm), 0, None).astype(int)
    stop = np.minimum(np.ceil((high + margin - origin) / voxel_mm).astype(int) + 1,
                      np.array(occupancy.shape[::-1]))
    box = (slice(start[2], max(start[2], stop[2])), slice(start[1], max(start[1], stop[1])),
           slice(start[0], max(start[0], stop[0])))
    box_shape = solid[box].shape
    # object voxels well outside the true solid: those outside the grown box are (the margin
    # is ≥ 5 voxels), inside it only object voxels outside the true solid can be — the
    # distance is evaluated for those alone (not for every object voxel: a mesh solid's
    # signed distance costs microseconds a point)
    candidates = solid.copy()
    if min(box_shape) == 0:
        iou = 0.0
    else:
        box_origin = origin + start * voxel_mm
        truth = true_occupancy(setup, box_shape, box_origin, voxel_mm, angle_rad)
        union = int(np.count_nonzero(truth | solid[box]))
        iou = float(np.count_nonzero(truth & solid[box]) / union) if union else 0.0
        candidates[box] &= ~truth
    outside_box = solid.copy()
    outside_box[box] = False
    candidates &= ~outside_box
    k, j, i = np.nonzero(candidates)
    outside = int(np.count_nonzero(outside_box))
    if k.size:
        centres = np.stack([origin[0] + i * voxel_mm, origin[1] + j * voxel_mm,
                            origin[2] + k * voxel_mm], axis=-1)
        outside += int(np.count_nonzero(true_signed_distance(setup, centres, angle_rad)
                                        > OUTSIDE_VOXELS * voxel_mm))
    distance = true_signed_distance(setup, vertices, angle_rad) if len(vertices) else np.empty(0)
    result: dict[str, Any] = {
        "surface_rms_mm": float(np.sqrt(np.mean(distance ** 2))) if distance.size else float("nan"),
        "iou": iou, "outside_voxels": outside}
    if _solid(setup) == "cylinders":
        result["cylinders"] = cylinder_wall_errors(vertices, angle_rad)
    return result


def cylinder_wall_errors(vertices: np.ndarray, angle_rad: float = 0.0) -> list[dict[str, Any]]:
    """Per cylinder of `CYLINDERS`: RMS of |distance to axis − radius| over its side-wall
    vertices (see `volume_ground_truth`)."""
    local = _to_object_frame(np.asarray(vertices, float).reshape(-1, 3), angle_rad)
    radial = np.stack([np.hypot(local[:, 0] - c.x_mm, local[:, 2] - c.z_mm) - c.radius_mm
                       for c in CYLINDERS]) if len(local) else np.empty((len(CYLINDERS), 0))
    nearest = np.argmin(np.abs(radial), axis=0) if len(local) else np.empty(0, int)
    out = []
    for n, cylinder in enumerate(CYLINDERS):
        on_wall = ((nearest == n) & (np.abs(radial[n]) < cylinder.radius_mm)
                   & (local[:, 1] > cylinder.y_low_mm + CAP_MARGIN_MM)
                   & (local[:, 1] < cylinder.y_high_mm - CAP_MARGIN_MM))
        errors = radial[n][on_wall]
        out.append({"position": cylinder.position,
                    "rms_mm": float(np.sqrt(np.mean(errors ** 2))) if errors.size else float("nan"),
                    "samples": int(errors.size)})
    return out
