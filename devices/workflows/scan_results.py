"""What the guided scan computes from a session, Qt-free: the check, the reconstruction, export.

- `scan_calibration_problem` is the one check that a calibration fits a scan (camera
  resolution, sheet count, scan mode), before the scan and again on the recorded session;
- `reconstruct_scan` turns a finished scan session into a `ScanResult`: surface mode through
  `processing.mesh.session_surface.reconstruct_session_surface` (the code of ``ltstudio
  reconstruct surface``), volume mode through `processing.volume.pipeline.reconstruct_volume`
  (the code of ``ltstudio reconstruct volume``); the result's files are written last, each
  atomically, so a cancelled or failed reconstruction leaves no output;
- `export_result` writes a result again in the format a file name asks for.
"""
from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from processing.calibration.compatibility import (calibration_mismatch, session_mode,
                                                  session_sheet_count)
from processing.io.session import SessionError, SessionReader

MODES = ("surface", "volume")
MESH_SUFFIXES = (".ply", ".stl", ".obj")
VOLUME_SUFFIXES = (".ome.zarr", ".tif", ".tiff", ".vti")


class ScanError(ValueError):
    """A scan setting, session or result that the guided scan cannot use (one-line reason)."""


def calibration_mode(calibration) -> str:
    """The scan mode a calibration was captured for (``metadata["mode"]``; older files:
    surface)."""
    mode = calibration.metadata.get("mode", "surface")
    return mode if mode in MODES else "surface"


def scan_calibration_problem(calibration, *, resolution: tuple[int, int] | None,
                             sheet_count: int | None, mode: str,
                             calibration_name: str = "the calibration",
                             data_name: str = "the camera's frames") -> str | None:
    """Why ``calibration`` cannot reconstruct a ``mode`` scan of frames of ``resolution``
    (width, height) with ``sheet_count`` sheets per sweep, or None (unknowns are not checked).

    The resolution and sheet count are `calibration_mismatch`'s check; the mode is checked
    by it too when it takes ``mode``, else here from the calibration's metadata.
    """
    options: dict[str, Any] = dict(resolution=resolution, sheet_count=sheet_count,
                                   calibration_name=calibration_name, data_name=data_name)
    if "mode" in inspect.signature(calibration_mismatch).parameters:
        return calibration_mismatch(calibration, mode=mode, **options)
    problem = calibration_mismatch(calibration, **options)
    if problem is None and calibration_mode(calibration) != mode:
        problem = (f"{calibration_name} was captured for {calibration_mode(calibration)} "
                   f"scans, not {mode} scans: calibrate the scanner in {mode} mode (or scan "
                   f"in {calibration_mode(calibration)} mode)")
    return problem


def session_scan_mode(reader: SessionReader) -> str | None:
    """The mode a scan session was recorded in (stored profile, ground truth or scene), or
    None when it does not say (e.g. a session imported from another bench)."""
    mode = session_mode(reader.attributes)
    scene = reader.plan.get("scene")
    if mode is None and isinstance(scene, dict):
        mode = scene.get("mode")
    return mode if mode in MODES else None


def session_problem(reader: SessionReader, calibration, mode: str,
                    calibration_name: str) -> str | None:
    """Why ``calibration`` cannot reconstruct the session ``reader`` in ``mode``, or None."""
    if reader.frames_written == 0 or reader.frame_shape is None:
        return f"{reader.path}: the session has no frames"
    height, width = reader.frame_shape[:2]
    return scan_calibration_problem(calibration, resolution=(width, height),
                                    sheet_count=session_sheet_count(reader.attributes),
                                    mode=mode, calibration_name=calibration_name,
                                    data_name=f"the frames of {reader.path}")


@dataclass
class ScanResult:
    """A reconstructed scan: the merged mesh (object frame, mm) and, for volume scans, the
    volume (`processing.volume.pipeline.VolumeResult`)."""

    mode: str
    session: Path
    vertices: np.ndarray
    faces: np.ndarray
    seconds: float
    coverage: float | None = None             # surface: fraction of pixels with a surface
    boundary_edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    hole_loops: int = 0                       # loops of the open boundary
    orientations: int = 0
    volume: Any = None                        # VolumeResult (volume mode)
    written: tuple[Path, ...] = ()            # the files the reconstruction wrote

    def summary(self) -> str:
        """One line on the result (the result page's caption)."""
        mesh = f"{len(self.vertices)} points, {len(self.faces)} triangles"
        if self.mode == "surface":
            return (f"merged mesh of {self.orientations} orientation(s): {mesh}; coverage "
                    f"{100 * (self.coverage or 0):.1f} % of the pixels, "
                    f"{len(self.boundary_edges)} boundary edges in {self.hole_loops} "
                    f"loop(s); {self.seconds:.1f} s")
        z, y, x = self.volume.shape
        return (f"volume {z}×{y}×{x} voxels of {self.volume.voxel_mm:g} mm, "
                f"{self.volume.object_voxels} object voxels; isosurface {mesh}; "
                f"{self.seconds:.1f} s")


def result_files(session: Path, mode: str, folder: Path | None) -> tuple[Path, ...]:
    """Where the reconstruction of ``session`` writes its result (beside the session unless
    a ``folder`` is given): the mesh, and for volume scans the OME-Zarr volume first."""
    folder = Path(folder) if folder else Path(session).parent
    stem = Path(session).name
    if mode == "surface":
        return (folder / f"{stem}.surface.ply",)
    return (folder / f"{stem}.volume.ome.zarr", folder / f"{stem}.volume.ply")


def reconstruct_scan(reader: SessionReader, calibration, *, mode: str, params,
                     volume_params: Any = None, voxel_mm: float = 0.1, icp: bool = False,
                     use_dask: bool = False, out_folder: Path | None = None, calibration_name: str = "the calibration",
                     progress: Callable[[float | None, str], None] | None = None,
                     check: Callable[[], None] = lambda: None) -> ScanResult:
    """Reconstruct a scan session and write its result files (see `result_files`).

    ``use_dask``: the surface detection or the volume segmentation runs on dask (a local
    cluster of worker processes, as the commands' ``--dask``); ``check`` is then only
    called between the stages.

    Raises
    ------
    ScanError
        The calibration does not fit the session (resolution, sheets, mode).
    DetectionError, DamagedSession, SessionError, FrameError, MeshError, VolumeError,
    WriteError
        What the reconstruction or the writing refused.
    """
    problem = session_problem(reader, calibration, mode, calibration_name)
    if problem:
        raise ScanError(problem)
    say = progress or (lambda fraction, text: None)
    started = time.perf_counter()
    outputs = result_files(reader.path, mode, out_folder)
    if mode == "surface":
        result = _surface(reader, calibration, params, icp, calibration_name, say, check,
                          use_dask)
    else:
        result = _volume(reader, calibration, volume_params, voxel_mm, say, check, use_dask)
    result.seconds = time.perf_counter() - started
    check()                                  # cancelled: nothing is written
    say(None, "writing the result …")
    write_result(result, outputs)
    result.written = outputs
    return result


def _surface(reader, calibration, params, icp, calibration_name, say, check,
             use_dask=False) -> ScanResult:
    from processing.mesh.session_surface import mesh_holes, reconstruct_session_surface
    from processing.mesh.surface import session_orientations

    total = max(len(session_orientations(reader.frame_records)), 1)
    done = [0]

    def orientation_done(text: str) -> None:
        done[0] += 1
        say(done[0] / total, text)

    say(0.0, f"detecting the surface in {total} orientation(s) …")
    surface = reconstruct_session_surface(reader, calibration, params, icp=icp,
                                          use_dask=use_dask,
                                          progress=orientation_done, check=check,
                                          calibration_name=calibration_name)
    holes = mesh_holes(surface.faces)
    return ScanResult("surface", reader.path, surface.vertices, surface.faces, 0.0,
                      coverage=surface.coverage, boundary_edges=holes.boundary_edges,
                      hole_loops=holes.loops,
                      orientations=len(surface.reconstruction.orientations))


def _volume(reader, calibration, volume_params, voxel_mm, say, check,
            use_dask=False) -> ScanResult:
    from processing.volume.pipeline import reconstruct_volume

    volume = reconstruct_volume(reader.frame_source(), calibration, volume_params,
                                voxel_mm=voxel_mm, use_dask=use_dask, progress=say,
                                check=check)
    if not volume.object_voxels:
        raise ScanError(f"{reader.path}: the volume holds no object voxel (is the object in "
                        "the calibrated volume, and the laser on?)")
    return ScanResult("volume", reader.path, np.asarray(volume.mesh_vertices),
                      np.asarray(volume.mesh_faces), 0.0, orientations=1, volume=volume)


def write_result(result: ScanResult, paths: tuple[Path, ...]) -> None:
    """Write ``result`` to every path, by its extension (each file atomically)."""
    for path in paths:
        export_result(result, path)


def export_result(result: ScanResult, path: str | Path) -> Path:
    """Write ``result`` as ``path`` says: a mesh (.ply/.stl/.obj) — the merged mesh or the
    volume's isosurface —, or the volume (.ome.zarr, .tif/.tiff, .vti; volume scans only).

    Raises
    ------
    ScanError
        An extension that names no format, or a volume format for a surface scan.
    """
    from processing.mesh.export import write_mesh

    path = Path(path)
    name = path.name.lower()
    if name.endswith(MESH_SUFFIXES):
        return write_mesh(path, result.vertices, result.faces)
    if not name.endswith(VOLUME_SUFFIXES):
        raise ScanError(f"{path.name}: export as one of "
                        f"{', '.join(MESH_SUFFIXES + (VOLUME_SUFFIXES if result.volume is not None else ()))}")
    if result.volume is None:
        raise ScanError(f"{path.name}: a surface scan has no volume; export its mesh "
                        f"({', '.join(MESH_SUFFIXES)})")
    from processing.volume import formats

    volume = result.volume
    grid = (volume.occupancy, volume.origin_mm, volume.voxel_mm)
    if name.endswith(".ome.zarr"):
        return formats.write_ome_zarr(path, *grid, name=Path(result.session).name)
    if name.endswith(".vti"):
        return formats.write_vti(path, *grid)
    return formats.write_tiff_stack(path, *grid)


def check_session(path: str | Path) -> tuple[SessionReader, dict[str, Any]]:
    """Open a scan session to reconstruct or resume: the reader and what the scan was
    (``sheets``, ``orientations_deg``, ``mode`` — None when the session does not say —,
    ``complete``, ``steps``).

    Raises
    ------
    ScanError
        Not a session of the ``sweep`` plan.
    """
    from processing.io.session import open_session

    try:
        reader = open_session(path)
    except SessionError as exc:
        raise ScanError(str(exc)) from None
    if reader.plan.get("name") != "sweep":
        raise ScanError(f"{reader.path}: not a scan (plan {reader.plan.get('name')!r}, a scan "
                        "records the 'sweep' plan)")
    params = reader.plan.get("params") or {}
    angles = params.get("angles_rad", [0.0])
    angles = [angles] if isinstance(angles, (int, float)) else list(angles)
    return reader, {"sheets": params.get("sheets"), "mode": session_scan_mode(reader),
                    "orientations_deg": [round(float(np.degrees(a)), 6) for a in angles],
                    "complete": reader.complete, "steps": len(reader.records)}
