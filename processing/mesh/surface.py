"""Surface reconstruction of a scan session: detection → triangulation → mesh → merge.

A session from ``ltstudio simulate scan`` (or ``acquire sweep``) holds one sweep per turntable
orientation; each capture's log metadata carries ``sheet`` (the sheet index of the
calibration's sheet model) and ``angle_rad``. Per orientation the frames are ordered by sheet,
the first surface is detected (chunk-wise, so sweeps larger than memory work), fractional frame
indices are mapped to sheet indices, pixels + sheets are triangulated through the calibration
(seed §3.4.3), the organized point map is meshed, and the meshes are merged in the object's
frame (turntable angle 0).
"""
from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from processing.calibration.calibration_file import ScannerCalibration
from processing.calibration.triangulation import FrameTriangulator
from processing.mesh.merge import ScanMesh, merge_scans
from processing.mesh.organized import MeshError, mesh_organized_points
from processing.spacetime.detection import DetectionResult
from processing.spacetime.out_of_core import (IndexedFrames, detect_surface_chunked,
                                              detect_surface_dask, local_cluster)
from processing.spacetime.params import DetectionError, DetectionParams

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Orientation:
    """The frames of one sweep: session frame numbers ordered by sheet, and the angle."""

    angle_rad: float
    frames: np.ndarray
    sheets: np.ndarray


@dataclass
class OrientationSurface:
    """One orientation's surface: the detection, sheet index per pixel, points and mesh."""

    angle_rad: float
    detection: DetectionResult
    sheet_depth: np.ndarray          # (V, U) sheet index per pixel (NaN: none)
    points: np.ndarray               # (V, U, 3) world mm at this orientation
    mesh: ScanMesh


@dataclass
class SurfaceReconstruction:
    """Merged mesh (object frame, mm) and per-orientation results."""

    vertices: np.ndarray
    faces: np.ndarray
    orientations: list[OrientationSurface] = field(default_factory=list)
    seconds: float = 0.0
    voxels: int = 0
    detection_seconds: float = 0.0

    @property
    def coverage(self) -> float:
        """Fraction of camera pixels with a surface point, over all orientations."""
        if not self.orientations:
            return 0.0
        return float(np.mean([np.isfinite(o.points).all(axis=2).mean()
                              for o in self.orientations]))

    @property
    def mvoxel_per_s(self) -> float:
        return self.voxels / self.detection_seconds / 1e6 if self.detection_seconds else 0.0


def session_orientations(frame_records: list[dict]) -> list[Orientation]:
    """Group capture records by ``angle_rad``; each group ordered by ``sheet``."""
    groups: dict[float, list[tuple[float, int]]] = {}
    for record in frame_records:
        meta = record.get("metadata", {})
        if "sheet" not in meta:
            raise DetectionError(f"frame {record.get('frame')}: capture metadata has no "
                                 "'sheet' (not a laser sweep)")
        angle = round(float(meta.get("angle_rad", 0.0)), 9)
        groups.setdefault(angle, []).append((float(meta["sheet"]), int(record["frame"])))
    orientations = []
    for angle, items in groups.items():
        items.sort()
        sheets = np.array([s for s, _ in items])
        if len(np.unique(sheets)) != len(sheets):
            raise DetectionError(f"orientation {np.degrees(angle):.1f}°: a sheet was captured "
                                 "twice")
        orientations.append(Orientation(angle, np.array([f for _, f in items]), sheets))
    return orientations


def frames_to_sheets(depth: np.ndarray, sheets: np.ndarray) -> np.ndarray:
    """Fractional frame indices t → sheet indices (linear between captured sheets)."""
    sheets = np.asarray(sheets, np.float64)
    out = np.full(depth.shape, np.nan)
    good = np.isfinite(depth)
    out[good] = np.interp(depth[good], np.arange(len(sheets)), sheets)
    return out


def reconstruct_orientation(detection: DetectionResult, orientation: Orientation,
                            triangulator: FrameTriangulator, *,
                            max_jump: float) -> OrientationSurface:
    """Triangulate and mesh one orientation's depth map."""
    sheet_depth = frames_to_sheets(detection.depth, orientation.sheets)
    points = triangulator(sheet_depth)
    vertices, faces = mesh_organized_points(points, detection.depth, max_jump=max_jump)
    return OrientationSurface(orientation.angle_rad, detection, sheet_depth, points,
                             ScanMesh(vertices, faces, orientation.angle_rad))


def reconstruct_surface(frames, orientations: list[Orientation],
                        calibration: ScannerCalibration,
                        params: DetectionParams | None = None, *,
                        use_dask: bool = False, chunk_frames: int = 16,
                        workers: int | None = None,
                        progress: Callable[[str], None] | None = None) -> SurfaceReconstruction:
    """Reconstruct one merged surface mesh from the sweeps of a session.

    Parameters
    ----------
    frames
        The session's frame array (t, v, u), e.g. the Zarr ``frames`` array.
    orientations
        From `session_orientations`.
    calibration
        A scanner calibration of the camera's resolution.
    params
        Detection parameters.
    use_dask
        Detect with `detect_surface_dask` instead of one streaming pass.

    Raises
    ------
    DetectionError
        Wrong resolution, a sweep too short, or no surface found at all.
    """
    params = params or DetectionParams()
    shape = tuple(frames.shape[1:])
    if tuple(calibration.rays.shape) != shape:
        height, width = calibration.rays.shape
        raise DetectionError(f"the calibration is for {width}×{height} px but the session's "
                             f"frames are {shape[1]}×{shape[0]} px")
    if not orientations:
        raise DetectionError("the session has no captured frames")
    started = time.perf_counter()
    triangulator = FrameTriangulator(calibration.rays, calibration.sheets,
                                     calibration.volume_bounds_mm)
    result = SurfaceReconstruction(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    with local_cluster(workers) if use_dask else contextlib.nullcontext():
        _reconstruct_orientations(result, frames, orientations, calibration, params, triangulator,
                                  use_dask=use_dask, chunk_frames=chunk_frames, workers=workers,
                                  progress=progress)
    scans = [o.mesh for o in result.orientations if len(o.mesh.vertices)]
    if not scans:
        raise DetectionError("no surface found: the detection parameters find nothing in "
                             "this session (all-dark sweep, or θ_t / θ_u too strict?)")
    try:
        result.vertices, result.faces = merge_scans(scans)
    except MeshError as exc:
        raise DetectionError(str(exc)) from None
    result.seconds = time.perf_counter() - started
    return result


def _reconstruct_orientations(result: SurfaceReconstruction, frames, orientations, calibration,
                              params: DetectionParams, triangulator: FrameTriangulator, *,
                              use_dask: bool, chunk_frames: int, workers: int | None,
                              progress) -> None:
    """Detect, triangulate and mesh every orientation into ``result``."""
    for orientation in orientations:
        source = IndexedFrames(frames, orientation.frames)
        if source.shape[0] < 3:
            raise DetectionError(f"orientation {np.degrees(orientation.angle_rad):.1f}° has "
                                 f"{source.shape[0]} frames; a sweep needs at least 3")
        t0 = time.perf_counter()
        laser = calibration.laser_direction
        detection = (detect_surface_dask(source, params, workers=workers, laser_field=laser)
                     if use_dask else
                     detect_surface_chunked(source, params, chunk_frames=chunk_frames,
                                            workers=workers, laser_field=laser))
        result.detection_seconds += time.perf_counter() - t0
        result.voxels += int(np.prod(source.shape))
        if progress is not None:
            progress(f"orientation {np.degrees(orientation.angle_rad):.1f}°: "
                     f"{detection.points} surface pixels")
        result.orientations.append(reconstruct_orientation(detection, orientation, triangulator,
                                                           max_jump=params.max_jump))
