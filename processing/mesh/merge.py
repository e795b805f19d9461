"""Scans from several turntable orientations in one frame (seed §3.7: superposition)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from processing.mesh.organized import MeshError
from processing.rig.shapes import turntable_rotation


def to_object_frame(points: np.ndarray, angle_rad: float) -> np.ndarray:
    """World points seen with the turntable at ``angle_rad`` → the object's frame (angle 0)."""
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1] != 3:
        raise MeshError(f"points must end in 3 coordinates, got shape {points.shape}")
    return points @ turntable_rotation(angle_rad)   # R^T applied to row vectors


@dataclass(frozen=True)
class ScanMesh:
    """One orientation's mesh: vertices (N, 3) mm, faces (M, 3), turntable angle."""

    vertices: np.ndarray
    faces: np.ndarray
    angle_rad: float = 0.0


def merge_scans(scans: Sequence[ScanMesh],
                transforms: Sequence[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of all scans in the object frame (angle 0), by the known turntable angles.

    ``transforms`` (4 × 4, optional, one per scan) are applied after the rotation, e.g. the
    corrections found by `processing.mesh.icp.refine_alignment`.
    """
    if not scans:
        raise MeshError("no scans to merge")
    if transforms is not None and len(transforms) != len(scans):
        raise MeshError(f"{len(transforms)} transforms for {len(scans)} scans")
    vertices, faces, offset = [], [], 0
    for k, scan in enumerate(scans):
        points = to_object_frame(scan.vertices, scan.angle_rad)
        if transforms is not None:
            matrix = np.asarray(transforms[k], dtype=np.float64)
            points = points @ matrix[:3, :3].T + matrix[:3, 3]
        vertices.append(points)
        faces.append(np.asarray(scan.faces, np.int64) + offset)
        offset += len(points)
    return np.concatenate(vertices), np.concatenate(faces)
