"""``ltstudio reconstruct surface SESSION --calibration CALIB.npz --out MESH.ply``.

Detects the first surface in every sweep of a scan session (seed §3.5.2), triangulates it
through the calibration (§3.4.3), meshes each orientation's organized depth map and merges the
orientations by their turntable angles into one mesh (PLY, STL or OBJ by the extension);
optionally writes the depth maps (one TIFF page per orientation, 32-bit float sheet indices).

``ltstudio reconstruct volume SESSION --calibration CALIB.npz --out VOLUME.ome.zarr``
reconstructs a clear object's volume from an index-matched sweep (seed §3.6.2,
`processing.volume.pipeline`): OME-Zarr, optionally the isosurface mesh, a TIFF stack and
VTK image data, all or none.
"""
from __future__ import annotations

import argparse
import logging
from contextlib import ExitStack
from pathlib import Path

from app.commands import CommandError, emit
from app.commands._arguments import add_skip_damaged, add_subcommands, finish_command

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    sub = add_subcommands(subparsers, "reconstruct", "meshes from scan sessions")
    surface = sub.add_parser("surface", help="surface mesh of a laser-sweep session")
    surface.add_argument("session", type=Path, metavar="SESSION")
    surface.add_argument("--calibration", type=Path, required=True, metavar="CALIB.npz")
    surface.add_argument("--out", type=Path, required=True, metavar="MESH.ply",
                         help="mesh file: .ply, .stl or .obj")
    surface.add_argument("--depth-map", type=Path, default=None, metavar="OUT.tif",
                         help="also write the depth maps (32-bit float TIFF, a page per "
                              "orientation)")
    surface.add_argument("--params", type=Path, default=None, metavar="PARAMS.toml",
                         help="detection parameters (default: resources/presets/detection/"
                              "default.toml)")
    surface.add_argument("--dask", action="store_true",
                         help="detect with dask: a local cluster of worker processes "
                              "(or the active Client)")
    surface.add_argument("--icp", action="store_true",
                         help="refine the turntable alignment of the orientations by ICP")
    add_skip_damaged(surface)
    finish_command(surface, reconstruct_surface_command)
    volume = sub.add_parser("volume", help="occupancy volume and isosurface of a volume-mode "
                            "(index-matched) sweep")
    volume.add_argument("session", type=Path, metavar="SESSION")
    volume.add_argument("--calibration", type=Path, required=True, metavar="CALIB.npz",
                        help="a volume-mode calibration")
    volume.add_argument("--out", type=Path, required=True, metavar="VOLUME.ome.zarr",
                        help="OME-Zarr (NGFF 0.5) volume folder")
    volume.add_argument("--mesh", type=Path, default=None, metavar="MESH.ply",
                        help="also write the 0.5 isosurface (.ply, .stl or .obj)")
    volume.add_argument("--tiff", type=Path, default=None, metavar="STACK.tif",
                        help="also write the volume as an ImageJ TIFF stack")
    volume.add_argument("--vti", type=Path, default=None, metavar="VOLUME.vti",
                        help="also write the volume as VTK image data")
    volume.add_argument("--voxel-mm", type=float, default=0.1, help="voxel edge (mm) before "
                        "the parameters' downsampling (default 0.1)")
    volume.add_argument("--params", type=Path, default=None, metavar="PARAMS.toml",
                        help="volume parameters (default: resources/presets/volume/"
                             "default.toml)")
    volume.add_argument("--dask", action="store_true",
                        help="segment with dask: a local cluster of worker processes "
                             "(or the active Client)")
    finish_command(volume, reconstruct_volume_command)


def reconstruct_surface_command(args: argparse.Namespace) -> int:
    import numpy as np

    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.errors import CalibrationError
    from processing.io.atomic import WriteError, atomic_path, check_writable
    from processing.io.session import FrameError, SessionError, open_session
    from processing.mesh.export import MESH_FORMATS, write_depth_tiff, write_mesh
    from processing.mesh.organized import MeshError
    from processing.mesh.session_surface import DamagedSession, reconstruct_session_surface
    from processing.spacetime.params import (DetectionError, default_params_path,
                                             load_params)

    if args.out.suffix.lower() not in MESH_FORMATS:
        raise CommandError(f"--out must end in one of {', '.join(MESH_FORMATS)}, "
                           f"got {args.out.name}")
    if args.depth_map is not None and args.depth_map.suffix.lower() not in (".tif", ".tiff"):
        raise CommandError(f"--depth-map must end in .tif or .tiff, got {args.depth_map.name}")
    # the files the user named and the outputs first: refuse them before any long work
    try:
        params = load_params(args.params or default_params_path())
        calibration = load_calibration(args.calibration)
        for out in (args.out, args.depth_map):
            if out is not None:
                check_writable(out)
        reader = open_session(args.session)
    except (DetectionError, CalibrationError, WriteError, SessionError) as exc:
        raise CommandError(str(exc)) from None
    try:
        surface = reconstruct_session_surface(
            reader, calibration, params, skip_damaged=args.skip_damaged, icp=args.icp,
            use_dask=args.dask, progress=lambda text: log.info("%s", text),
            calibration_name=str(args.calibration), logger=log)
        result, vertices, faces = surface.reconstruction, surface.vertices, surface.faces
        # both outputs or neither: each is renamed into place only when both are written
        with ExitStack() as outputs:
            write_mesh(outputs.enter_context(atomic_path(args.out)), vertices, faces)
            if args.depth_map is not None:
                depths = np.stack([o.sheet_depth for o in result.orientations])
                write_depth_tiff(outputs.enter_context(atomic_path(args.depth_map)),
                                 depths[0] if len(depths) == 1 else depths)
    except DamagedSession as exc:
        raise CommandError(f"{exc} — reconstruct without them with --skip-damaged") from None
    except FrameError as exc:
        raise CommandError(f"{exc} — reconstruct without it with --skip-damaged") from None
    except (DetectionError, MeshError, CalibrationError, WriteError, SessionError) as exc:
        raise CommandError(str(exc)) from None
    skipped = surface.skipped_frames
    data = {"skipped_frames": skipped, "points": int(len(vertices)), "triangles": int(len(faces)),
            "coverage": result.coverage, "seconds": result.seconds,
            "mvoxel_per_s": result.mvoxel_per_s, "orientations": len(result.orientations),
            "out": str(args.out),
            "depth_map": None if args.depth_map is None else str(args.depth_map)}
    emit(data, args.json, _text)
    return 0


def _text(data: dict) -> str:
    lines = [f"{data['out']}: {data['points']} points, {data['triangles']} triangles from "
             f"{data['orientations']} orientation(s)",
             f"coverage {data['coverage']:.3f}, {data['seconds']:.1f} s, detection "
             f"{data['mvoxel_per_s']:.1f} Mvoxel/s"]
    if data["depth_map"]:
        lines.append(f"depth maps: {data['depth_map']}")
    if data["skipped_frames"]:
        lines.append(f"left out {len(data['skipped_frames'])} missing or damaged frame(s): "
                     f"{data['skipped_frames']}")
    return "\n".join(lines)


def reconstruct_volume_command(args: argparse.Namespace) -> int:
    """``reconstruct volume``: seed §3.6.2 on a session's sweep; every output or none."""
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.errors import CalibrationError
    from processing.io.atomic import WriteError, atomic_path, check_writable
    from processing.io.session import FrameError, SessionError, open_session
    from processing.mesh.export import MESH_FORMATS, write_mesh
    from processing.mesh.organized import MeshError
    from processing.volume.formats import write_ome_zarr, write_tiff_stack, write_vti
    from processing.volume.params import (VolumeError, default_volume_params_path,
                                          load_volume_params)
    from processing.volume.pipeline import reconstruct_volume

    if not args.out.name.lower().endswith(".zarr"):
        raise CommandError(f"--out must be an OME-Zarr folder ending in .zarr, got {args.out.name}")
    if args.mesh is not None and args.mesh.suffix.lower() not in MESH_FORMATS:
        raise CommandError(f"--mesh must end in one of {', '.join(MESH_FORMATS)}, "
                           f"got {args.mesh.name}")
    if args.tiff is not None and args.tiff.suffix.lower() not in (".tif", ".tiff"):
        raise CommandError(f"--tiff must end in .tif or .tiff, got {args.tiff.name}")
    if args.vti is not None and args.vti.suffix.lower() != ".vti":
        raise CommandError(f"--vti must end in .vti, got {args.vti.name}")
    if not args.voxel_mm > 0:
        raise CommandError(f"--voxel-mm must be > 0, got {args.voxel_mm}")
    try:
        params = load_volume_params(args.params or default_volume_params_path())
        calibration = load_calibration(args.calibration)
        for out in (args.mesh, args.tiff, args.vti):
            if out is not None:
                check_writable(out)
        check_writable(args.out.with_name(args.out.name + ".check"))
        reader = open_session(args.session)
    except (VolumeError, CalibrationError, WriteError, SessionError) as exc:
        raise CommandError(str(exc)) from None
    if reader.frames_written == 0 or reader.frame_shape is None:
        raise CommandError(f"{args.session}: the session has no frames")
    if len(reader.frame_shape) != 2:
        raise CommandError(f"{args.session}: frames of shape {reader.frame_shape} are not "
                           "monochrome (V, U) images")
    chunks = reader.check_chunks()
    if not chunks.ok:
        raise CommandError(f"{args.session}: {chunks.describe()}")
    from processing.calibration.compatibility import (calibration_mismatch, session_mode,
                                                      session_sheet_count)
    height, width = reader.frame_shape
    problem = calibration_mismatch(calibration, resolution=(width, height),
                                   sheet_count=session_sheet_count(reader.attributes),
                                   calibration_name=str(args.calibration),
                                   data_name=f"the frames of {args.session}",
                                   mode=session_mode(reader.attributes))
    if problem is not None:
        raise CommandError(problem)
    try:
        result = reconstruct_volume(reader.frame_source(), calibration, params,
                                    voxel_mm=args.voxel_mm, use_dask=args.dask,
                                    progress=lambda f, text: log.info("%3.0f %% %s", 100 * f,
                                                                      text),
                                    name=str(args.session))
        with ExitStack() as outputs:
            # the side files first, renamed into place together with the volume
            if args.mesh is not None:
                write_mesh(outputs.enter_context(atomic_path(args.mesh)), result.mesh_vertices,
                           result.mesh_faces)
            if args.tiff is not None:
                write_tiff_stack(outputs.enter_context(atomic_path(args.tiff)),
                                 result.occupancy, result.origin_mm, result.voxel_mm)
            if args.vti is not None:
                write_vti(outputs.enter_context(atomic_path(args.vti)), result.occupancy,
                          result.origin_mm, result.voxel_mm)
            write_ome_zarr(args.out, result.occupancy, result.origin_mm, result.voxel_mm)
    except FrameError as exc:
        raise CommandError(str(exc)) from None
    except (VolumeError, MeshError, CalibrationError, WriteError, SessionError) as exc:
        raise CommandError(str(exc)) from None
    data = {"shape": list(result.shape), "voxel_mm": result.voxel_mm,
            "origin_mm": list(result.origin_mm), "object_voxels": result.object_voxels,
            "mesh_triangles": int(len(result.mesh_faces)), "seconds": result.seconds,
            "stage_seconds": result.stage_seconds, "shadows": result.shadows,
            "out": str(args.out), "mesh": None if args.mesh is None else str(args.mesh),
            "tiff": None if args.tiff is None else str(args.tiff),
            "vti": None if args.vti is None else str(args.vti),
            "ground_truth": _volume_ground_truth(reader.attributes, result)}
    emit(data, args.json, _volume_text)
    return 0


def _volume_ground_truth(attributes, result) -> dict | None:
    """For a simulated session: the reconstruction against the scene's true volume."""
    truth = attributes.get("ground_truth") if isinstance(attributes, dict) else None
    if not isinstance(truth, dict) or "setup" not in truth:
        return None
    try:
        from processing.rig.volume_truth import volume_ground_truth
    except ImportError:
        log.warning("processing.rig.volume_truth is not available: no ground-truth comparison")
        return None
    from processing.rig.scene import SceneSetup

    setup = SceneSetup.from_json(truth["setup"])
    angles = truth.get("turntable", {}).get("angles_rad") or [0.0]
    return volume_ground_truth(setup, result.occupancy, result.origin_mm, result.voxel_mm,
                               result.mesh_vertices, angle_rad=float(angles[0]))


def _volume_text(data: dict) -> str:
    z, y, x = data["shape"]
    lines = [f"{data['out']}: {z}×{y}×{x} voxels (z, y, x) of {data['voxel_mm']:g} mm, "
             f"{data['object_voxels']} object voxels, {data['mesh_triangles']} triangles, "
             f"{data['seconds']:.1f} s"]
    for key in ("mesh", "tiff", "vti"):
        if data[key]:
            lines.append(f"{key}: {data[key]}")
    truth = data.get("ground_truth")
    if truth:
        lines.append(f"ground truth: surface RMS {truth.get('surface_rms_mm', float('nan')):.4f}"
                     f" mm, IoU {truth.get('iou', float('nan')):.4f}")
    return "\n".join(lines)
