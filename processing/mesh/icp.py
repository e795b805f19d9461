"""Optional ICP refinement of scan alignment with VTK's vtkIterativeClosestPointTransform."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyvista as pv
from vtkmodules.vtkCommonDataModel import vtkIterativeClosestPointTransform

from processing.mesh.organized import MeshError


def icp_transform(source: np.ndarray, target: np.ndarray, *,
                  target_faces: np.ndarray | None = None, iterations: int = 50,
                  max_landmarks: int = 2000) -> np.ndarray:
    """Rigid 4 × 4 transform moving point set ``source`` (N, 3) onto ``target`` (M, 3).

    With ``target_faces`` (K, 3) the target is a triangle mesh and source points are matched
    to the closest point on its surface (much better than point-to-point on a regular grid).
    """
    source = np.asarray(source, np.float64)
    target = np.asarray(target, np.float64)
    if len(source) < 3 or len(target) < 3:
        raise MeshError(f"ICP needs ≥ 3 points in each set, got {len(source)} and {len(target)}")
    if iterations < 1:
        raise MeshError(f"iterations must be ≥ 1, got {iterations}")
    icp = vtkIterativeClosestPointTransform()
    icp.SetSource(pv.PolyData(source))
    if target_faces is not None and len(target_faces):
        from processing.mesh.export import to_polydata
        icp.SetTarget(to_polydata(target, target_faces))
    else:
        icp.SetTarget(pv.PolyData(target))
    icp.GetLandmarkTransform().SetModeToRigidBody()
    icp.SetMaximumNumberOfIterations(int(iterations))
    icp.SetMaximumNumberOfLandmarks(int(max_landmarks))
    icp.StartByMatchingCentroidsOff()
    icp.CheckMeanDistanceOn()
    icp.SetMaximumMeanDistance(1e-6)
    icp.Modified()
    icp.Update()
    matrix = icp.GetMatrix()
    return np.array([[matrix.GetElement(i, j) for j in range(4)] for i in range(4)])


def refine_alignment(point_sets: Sequence[np.ndarray], *,
                     reference_faces: np.ndarray | None = None,
                     iterations: int = 50) -> list[np.ndarray]:
    """Transforms (4 × 4) aligning each set to the first (already roughly aligned sets).

    ``reference_faces`` are the triangles of the first set, if it is a mesh.
    """
    if not point_sets:
        raise MeshError("no point sets to align")
    transforms = [np.eye(4)]
    reference = np.asarray(point_sets[0], np.float64)
    for points in point_sets[1:]:
        transforms.append(icp_transform(points, reference, target_faces=reference_faces,
                                        iterations=iterations))
    return transforms
