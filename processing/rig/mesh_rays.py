"""Crossings of rays with the rig's triangle meshes and inclusion spheres.

`MeshIntersector` answers, for line segments, where they cross a mesh: with the compiled
grid walk of `_raytrace_kernels` (numba, many segments per call, both cores) when it is
installed, else — and with ``LTSTUDIO_RENDER=numpy`` — segment by segment through VTK's
`vtkStaticCellLocator`. Both give the same crossings (a test compares them on every built-in
shape); the VTK path is the reference.
"""
from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from vtkmodules.vtkCommonCore import vtkIdList, vtkPoints
from vtkmodules.vtkCommonDataModel import vtkGenericCell, vtkStaticCellLocator

from processing.compiled import lazy_kernels

PROGRESS_RAYS = 512         # rays between two progress reports of a ray-by-ray loop
TRACE_CHUNK = 4096          # rays per call of the compiled walk (progress, both cores)
WORKERS = max(1, min(4, os.cpu_count() or 1))   # threads of the rig's parallel stages
HIT_CAPACITY = 16           # crossings kept per segment by `all_hits` (more: VTK answers)
#: Grid cells per triangle of the compiled walk's grid, and its largest side in cells.
CELLS_PER_TRIANGLE = 8
MAX_GRID_SIDE = 128

_segment_hits, _build_grid, _row_occupancy = lazy_kernels(
    "processing.rig._raytrace_kernels", "LTSTUDIO_RENDER", "ray tracer",
    "segment_hits", "build_grid", "row_occupancy")
#: Crossings of one sign this close along a row are one (a shared edge or vertex).
SAME_CROSSING_MM = 1e-7


class _Grid:
    """The mesh's triangles (first vertex and two edges) binned into a uniform grid."""

    def __init__(self, triangles: np.ndarray):
        v0, v1, v2 = (np.ascontiguousarray(triangles[:, k]) for k in range(3))
        self.v0 = v0
        self.e1 = np.ascontiguousarray(v1 - v0)
        self.e2 = np.ascontiguousarray(v2 - v0)
        points = triangles.reshape(-1, 3)
        low, high = points.min(axis=0), points.max(axis=0)
        extent = high - low
        largest = float(extent.max()) if extent.size else 1.0
        pad = 1e-3 * max(largest, 1e-3)
        low, extent = low - pad, extent + 2 * pad
        cell = (float(np.prod(extent)) / (CELLS_PER_TRIANGLE * max(len(triangles), 1))) ** (1 / 3)
        cell = max(cell, float(extent.max()) / MAX_GRID_SIDE)
        self.dims = np.maximum(np.ceil(extent / cell), 1).astype(np.int64)
        self.origin = low.astype(float)
        self.cell = float(cell)
        self.offsets, self.items = _build_grid()(self.v0, v1, v2, self.origin, self.cell,
                                                 self.dims)

    def trace(self, origins, directions, lengths, first_only: bool, capacity: int):
        n = len(origins)
        out_s = np.full((n, capacity), np.inf)
        out_ids = np.full((n, capacity), -1, np.int64)
        count = np.zeros(n, np.int64)
        _segment_hits()(np.ascontiguousarray(origins, dtype=float),
                        np.ascontiguousarray(directions, dtype=float),
                        np.ascontiguousarray(lengths, dtype=float), self.v0, self.e1, self.e2,
                        self.origin, self.cell, self.dims, self.offsets, self.items,
                        first_only, out_s, out_ids, count)
        return out_s, out_ids, count


def rows_inside(mesh, starts: np.ndarray, direction: np.ndarray, step: float, count: int
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """Which of the points ``starts[r] + i·step·direction`` (i < ``count``) lie inside the
    closed triangle ``mesh``: ``(inside (rows, count), undecided rows)``, by the signed
    crossings of each row with the mesh (compiled; None without numba — the caller then asks
    a signed distance). A row whose crossings overflow the kernel's buffer is undecided."""
    if _row_occupancy() is None or not mesh.n_cells:
        return None
    oriented = mesh.triangulate().compute_normals(cell_normals=True, point_normals=False,
                                                  auto_orient_normals=True,
                                                  consistent_normals=True)
    grid = _Grid(np.asarray(oriented.points, float)[oriented.regular_faces])
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    starts = np.ascontiguousarray(starts, dtype=float).reshape(-1, 3)
    # start every row outside the mesh's box: back off by the farthest start's reach
    low, high = grid.origin, grid.origin + grid.dims * grid.cell
    centre, radius = (low + high) / 2, float(np.linalg.norm(high - low)) / 2
    back = float(np.max(np.linalg.norm(starts - centre, axis=1), initial=0.0)) + radius + 1.0
    inside = np.empty((len(starts), count), bool)
    unknown = np.empty(len(starts), bool)
    _row_occupancy()(starts - back * direction, direction, back, float(step), int(count),
                     grid.v0, grid.e1, grid.e2, grid.origin, grid.cell, grid.dims,
                     grid.offsets, grid.items, SAME_CROSSING_MM, inside, unknown)
    return inside, unknown


class MeshIntersector:
    """All intersections of line segments with a triangle mesh."""

    def __init__(self, mesh, *, compiled: bool = True):
        normals = mesh.compute_normals(cell_normals=True, point_normals=False,
                                       auto_orient_normals=False, consistent_normals=True)
        self.cell_normals = np.asarray(normals.cell_data["Normals"], dtype=float)
        self._locator = vtkStaticCellLocator()
        self._locator.SetDataSet(normals)
        self._locator.BuildLocator()
        points = np.asarray(mesh.points, dtype=float)
        self.centre = (points.min(axis=0) + points.max(axis=0)) / 2
        self.radius = float(np.max(np.linalg.norm(points - self.centre, axis=1))) * 1.001
        self._points, self._ids = vtkPoints(), vtkIdList()
        self._cell = vtkGenericCell()
        self._lock = threading.Lock()
        self._grid: _Grid | None = None
        if compiled and _segment_hits() is not None and normals.n_cells:
            faces = normals.regular_faces if normals.is_all_triangles else None
            if faces is not None:
                self._grid = _Grid(np.asarray(normals.points, float)[faces])

    @property
    def compiled(self) -> bool:
        """True when the compiled grid walk answers (else VTK, segment by segment)."""
        return self._grid is not None

    def candidates(self, origins: np.ndarray, directions: np.ndarray,
                   lengths: np.ndarray) -> np.ndarray:
        """Rays whose segment passes through the mesh's bounding sphere."""
        to_centre = self.centre - origins
        along = np.clip(np.sum(to_centre * directions, axis=-1), 0.0, lengths)
        closest = origins + along[..., None] * directions
        return np.linalg.norm(closest - self.centre, axis=-1) <= self.radius

    def hits(self, origin: np.ndarray, direction: np.ndarray, length: float
             ) -> tuple[np.ndarray, np.ndarray]:
        """Sorted distances and cell ids of all crossings of one segment (duplicates merged)."""
        if self._grid is not None:
            s, ids, count = self._grid.trace(np.asarray(origin, float)[None],
                                             np.asarray(direction, float)[None],
                                             np.array([float(length)]), False, HIT_CAPACITY)
            if count[0] >= 0:
                return s[0, :count[0]].copy(), ids[0, :count[0]].copy()
        return self._vtk_hits(origin, direction, length)

    def _vtk_hits(self, origin: np.ndarray, direction: np.ndarray, length: float
                  ) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            end = origin + length * direction
            self._locator.IntersectWithLine(origin.tolist(), end.tolist(), 1e-9, self._points,
                                            self._ids, self._cell)
            n = self._points.GetNumberOfPoints()
            if n == 0:
                return np.empty(0), np.empty(0, dtype=np.int64)
            pts = np.array([self._points.GetPoint(i) for i in range(n)])
            ids = np.array([self._ids.GetId(i) for i in range(n)], dtype=np.int64)
        s = (pts - origin) @ direction
        order = np.argsort(s)
        s, ids = s[order], ids[order]
        keep = np.concatenate([[True], np.diff(s) > 1e-6])
        return s[keep], ids[keep]

    def all_hits(self, origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray, *,
                 capacity: int = HIT_CAPACITY,
                 on_progress: Callable[[float], None] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The crossings of many segments: distances ``(n, capacity)`` (sorted, ``inf``
        beyond the count), cell ids (−1 there) and the count per segment.

        A segment with more than ``capacity`` crossings keeps its first ``capacity``.
        ``on_progress(fraction)`` is called as the segments are traced.
        """
        return self._crossings(origins, directions, lengths, capacity, False, on_progress)

    def first_hits(self, origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
                   *, on_progress: Callable[[float], None] | None = None) -> np.ndarray:
        """Distance to the first crossing of each segment (inf where none).

        ``on_progress(fraction)`` is called as the segments are traced.
        """
        out = np.full(len(origins), np.inf)
        candidates = np.flatnonzero(self.candidates(origins, directions, lengths))
        if len(candidates):
            s, _, _ = self._crossings(origins[candidates], directions[candidates],
                                      lengths[candidates], 1, True, on_progress)
            out[candidates] = s[:, 0]
        return out

    def _crossings(self, origins, directions, lengths, capacity: int, first_only: bool,
                   on_progress) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`all_hits`' arrays, by the compiled walk (``first_only``: it stops at the first
        crossing) with VTK for the segments that overflow its buffer, or all by VTK."""
        if self._grid is not None:
            out_s, out_ids, count = self._traced(origins, directions, lengths, first_only,
                                                 capacity, on_progress)
            redo = np.flatnonzero(count < 0)             # more crossings than the buffer
        else:
            n = len(origins)
            out_s = np.full((n, capacity), np.inf)
            out_ids = np.full((n, capacity), -1, np.int64)
            count = np.zeros(n, np.int64)
            redo = np.arange(n)
        for start in range(0, len(redo), PROGRESS_RAYS):
            for i in redo[start:start + PROGRESS_RAYS]:
                s, ids = self._vtk_hits(origins[i], directions[i], float(lengths[i]))
                k = min(len(s), capacity)
                out_s[i], out_ids[i] = np.inf, -1
                out_s[i, :k], out_ids[i, :k], count[i] = s[:k], ids[:k], k
            if on_progress is not None and self._grid is None:
                on_progress(min(start + PROGRESS_RAYS, len(redo)) / len(redo))
        return out_s, out_ids, count

    def _traced(self, origins, directions, lengths, first_only: bool, capacity: int,
                on_progress):
        """The compiled walk over chunks of segments, on `WORKERS` threads."""
        n = len(origins)
        out_s = np.empty((n, capacity))
        out_ids = np.empty((n, capacity), np.int64)
        count = np.empty(n, np.int64)
        chunks = [slice(start, min(start + TRACE_CHUNK, n)) for start in range(0, n, TRACE_CHUNK)]
        done = [0]
        lock = threading.Lock()

        def trace(chunk: slice) -> None:
            out_s[chunk], out_ids[chunk], count[chunk] = self._grid.trace(
                origins[chunk], directions[chunk], lengths[chunk], first_only, capacity)
            if on_progress is not None:
                with lock:
                    done[0] += chunk.stop - chunk.start
                    on_progress(done[0] / n)

        if len(chunks) == 1:
            trace(chunks[0])
        else:
            with ThreadPoolExecutor(max_workers=WORKERS) as pool:
                list(pool.map(trace, chunks))
        return out_s, out_ids, count


def sphere_first_hits(origins: np.ndarray, directions: np.ndarray, centres: np.ndarray,
                      radii: np.ndarray) -> np.ndarray:
    """Distance along unit rays to the first of several spheres (inf where none)."""
    best = np.full(origins.shape[:-1], np.inf)
    for centre, radius in zip(centres, radii):
        oc = origins - centre
        b = np.sum(oc * directions, axis=-1)
        disc = b * b - (np.sum(oc * oc, axis=-1) - radius * radius)
        root = np.sqrt(np.clip(disc, 0.0, None))
        s = np.where(-b - root > 0, -b - root, -b + root)
        best = np.where((disc >= 0) & (s > 0) & (s < best), s, best)
    return best
