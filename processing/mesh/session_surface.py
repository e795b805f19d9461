"""A scan session's merged surface mesh: the one body of ``reconstruct surface`` and the scan tab.

`reconstruct_session_surface` takes an open session, a calibration and detection parameters and
runs the checks (calibration fits the frames, monochrome frames, damaged frames, an all-dark
sweep), the detection, triangulation, meshing and merge of every orientation (optionally
refined by ICP). The command line and `devices.workflows.scan.ScanWorkflow` both call it, so
what the command line computes from a session the studio computes the same way. `mesh_holes`
counts the merged mesh's open boundary (boundary edges and the loops they form).
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from processing.calibration.compatibility import (calibration_mismatch, session_mode,
                                                  session_sheet_count)
from processing.io.session import SessionError, SessionReader
from processing.mesh.merge import merge_scans, to_object_frame
from processing.mesh.surface import (SurfaceReconstruction, reconstruct_surface,
                                     session_orientations)
from processing.spacetime.params import DetectionError, DetectionParams

log = logging.getLogger(__name__)


class DamagedSession(SessionError):
    """Frames of the session are missing or damaged (and were not to be skipped)."""


@dataclass
class SessionSurface:
    """The merged mesh of a session (object frame, mm) and how it was made."""

    vertices: np.ndarray
    faces: np.ndarray
    reconstruction: SurfaceReconstruction
    skipped_frames: list[int]

    @property
    def coverage(self) -> float:
        return self.reconstruction.coverage


@dataclass(frozen=True)
class MeshHoles:
    """The open boundary of a triangle mesh: edges used by one triangle, and their loops."""

    boundary_edges: np.ndarray       # (E, 2) vertex indices
    loops: int


class _CheckedFrames:
    """A frame array whose every read first calls ``check`` (a cancel point per read)."""

    def __init__(self, frames, check: Callable[[], None]):
        self._frames, self._check = frames, check
        self.shape, self.dtype, self.ndim = frames.shape, frames.dtype, len(frames.shape)

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, item):
        self._check()
        return self._frames[item]


def reconstruct_session_surface(reader: SessionReader, calibration,
                                params: DetectionParams, *, skip_damaged: bool = False,
                                icp: bool = False, use_dask: bool = False,
                                progress: Callable[[str], None] | None = None,
                                check: Callable[[], None] | None = None,
                                calibration_name: str = "the calibration",
                                logger: logging.Logger | None = None) -> SessionSurface:
    """Detect, triangulate, mesh and merge every orientation of a scan session.

    Parameters
    ----------
    reader
        The open session (`processing.io.session.open_session`).
    calibration
        The scanner calibration (`ScannerCalibration`) of the session's camera and sweep.
    params
        Detection parameters.
    skip_damaged
        Leave missing or damaged frames out (logged) instead of refusing the session.
    icp
        Refine the turntable alignment of the orientations by ICP.
    use_dask
        Detect with dask (a local cluster of worker processes, or the active Client).
    progress
        Called with a line of text after each orientation.
    check
        Called before every frame read and after each orientation; raising there (e.g. a
        job's ``raise_if_cancelled``) stops the reconstruction. Not used with ``use_dask``.
    calibration_name
        How the calibration is named in a mismatch message (its file).
    logger
        Where the warnings about left-out frames and an incomplete session go (the caller's
        logger: the command line names itself; default this module's).

    Raises
    ------
    DetectionError
        The calibration does not fit the frames, the sweep is all dark, nothing is found.
    DamagedSession
        Frames are missing or damaged and ``skip_damaged`` is off.
    SessionError, FrameError, MeshError, CalibrationError
        An unreadable session or frame, meshing failed.
    """
    logger = logger or log
    if reader.frames_written == 0 or reader.frame_shape is None:
        raise SessionError(f"{reader.path}: the session has no frames")
    height, width = reader.frame_shape[:2]
    problem = calibration_mismatch(calibration, resolution=(width, height),
                                   sheet_count=session_sheet_count(reader.attributes),
                                   calibration_name=calibration_name,
                                   data_name=f"the frames of {reader.path}",
                                   mode=session_mode(reader.attributes))
    if problem:
        raise DetectionError(problem)
    if len(reader.frame_shape) != 2:
        raise SessionError(f"{reader.path}: frames of shape {reader.frame_shape} are not "
                           "monochrome (V, U) images")
    frames = reader.frame_source()             # read range by range, every frame checked
    if skip_damaged:
        skipped = reader.bad_frames()
    else:
        # The stored chunks' sizes and CRC-32s (no decompression) name every bad frame at
        # once, before the long work; and dask's workers never start on a session they
        # would fail on (each would log its own failed task).
        chunks = reader.check_chunks()
        if not chunks.ok:
            raise DamagedSession(f"{reader.path}: {chunks.describe()}")
        skipped = []
    for index in skipped:
        logger.warning("%s: frame %d is missing or damaged: left out", reader.path, index)
    left_out = set(skipped)
    records = [r for r in reader.frame_records if r["frame"] not in left_out]
    orientations = session_orientations(records)
    if not reader.complete:
        logger.warning("%s: the session is incomplete; reconstructing the frames recorded",
                    reader.path)
    if check is not None and not use_dask:
        frames = _CheckedFrames(frames, check)
    dark = max(float(np.asarray(frames[int(o.frames[len(o.frames) // 2])]).max())
               for o in orientations)
    if dark == 0:
        raise DetectionError(f"{reader.path}: the sweep is all dark (laser off?)")

    def report(text: str) -> None:
        if progress is not None:
            progress(text)
        if check is not None:
            check()

    result = reconstruct_surface(frames, orientations, calibration, params,
                                 use_dask=use_dask, progress=report)
    vertices, faces = result.vertices, result.faces
    if icp and len(result.orientations) > 1:
        from processing.mesh.icp import refine_alignment

        scans = [o.mesh for o in result.orientations if len(o.mesh.vertices)]
        transforms = refine_alignment([to_object_frame(s.vertices, s.angle_rad)
                                       for s in scans], reference_faces=scans[0].faces)
        vertices, faces = merge_scans(scans, transforms)
    return SessionSurface(vertices, faces, result, skipped)


def mesh_holes(faces: np.ndarray) -> MeshHoles:
    """The boundary edges of a triangle mesh (edges of exactly one triangle) and the number of
    loops (connected chains) they form — an open sheet has one, each hole adds one."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if not len(faces):
        return MeshHoles(np.zeros((0, 2), np.int64), 0)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]),
                    axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    boundary = unique[counts == 1]
    if not len(boundary):
        return MeshHoles(boundary, 0)
    nodes, inverse = np.unique(boundary.ravel(), return_inverse=True)
    pairs = inverse.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(nodes), len(nodes)))
    loops, _labels = connected_components(graph, directed=False)
    return MeshHoles(boundary, int(loops))
