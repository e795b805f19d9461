"""Triangle meshes from organized depth maps (seed §3.5.2: depth map → surface mesh)."""
from __future__ import annotations

import numpy as np


class MeshError(ValueError):
    """Bad mesh input or a mesh that cannot be written."""


def mesh_organized_points(points: np.ndarray, depth: np.ndarray, *,
                          max_jump: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate an organized point map: neighbouring pixels become triangles.

    Each 2 × 2 block of pixels gives up to two triangles; a triangle is made only when its
    three pixels have points and their depth values t differ pairwise by at most
    ``max_jump`` frames, so the mesh breaks at depth jumps (occlusion edges).

    Parameters
    ----------
    points
        ``(V, U, 3)`` world points, NaN where there is none.
    depth
        ``(V, U)`` depth map t(v, u) the points came from.
    max_jump
        Largest depth step (frames) bridged by a triangle.

    Returns
    -------
    vertices : numpy.ndarray
        ``(N, 3)`` float64, the valid points in row-major pixel order.
    faces : numpy.ndarray
        ``(M, 3)`` int64 vertex indices, counter-clockwise as seen from the camera.
    """
    points = np.asarray(points, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    if points.ndim != 3 or points.shape[2] != 3:
        raise MeshError(f"points must be (V, U, 3), got shape {points.shape}")
    if depth.shape != points.shape[:2]:
        raise MeshError(f"depth has shape {depth.shape}, points {points.shape[:2]}")
    if not max_jump > 0:
        raise MeshError(f"max_jump must be > 0, got {max_jump}")
    valid = np.isfinite(points).all(axis=2) & np.isfinite(depth)
    index = np.full(depth.shape, -1, np.int64)
    index[valid] = np.arange(int(valid.sum()))
    vertices = points[valid]
    a, b = index[:-1, :-1], index[:-1, 1:]        # (v, u), (v, u+1)
    c, d = index[1:, :-1], index[1:, 1:]          # (v+1, u), (v+1, u+1)
    ta, tb, tc, td = depth[:-1, :-1], depth[:-1, 1:], depth[1:, :-1], depth[1:, 1:]

    def close(x, y):
        with np.errstate(invalid="ignore"):
            return np.abs(x - y) <= max_jump

    first = (a >= 0) & (b >= 0) & (c >= 0) & close(ta, tb) & close(ta, tc) & close(tb, tc)
    second = (b >= 0) & (c >= 0) & (d >= 0) & close(tb, td) & close(tc, td) & close(tb, tc)
    faces = np.concatenate([np.stack([a[first], c[first], b[first]], axis=1),
                            np.stack([b[second], c[second], d[second]], axis=1)])
    return vertices, faces.astype(np.int64)
