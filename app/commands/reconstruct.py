"""``ltstudio reconstruct surface SESSION --calibration CALIB.npz --out MESH.ply``.

Detects the first surface in every sweep of a scan session (seed §3.5.2), triangulates it
through the calibration (§3.4.3), meshes each orientation's organized depth map and merges the
orientations by their turntable angles into one mesh (PLY, STL or OBJ by the extension);
optionally writes the depth maps (one TIFF page per orientation, 32-bit float sheet indices).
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


def reconstruct_surface_command(args: argparse.Namespace) -> int:
    import numpy as np

    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.errors import CalibrationError
    from processing.io.atomic import WriteError, atomic_path, check_writable
    from processing.calibration.compatibility import calibration_mismatch, session_sheet_count
    from processing.io.session import FrameError, SessionError, open_session
    from processing.mesh.export import MESH_FORMATS, write_depth_tiff, write_mesh
    from processing.mesh.merge import merge_scans, to_object_frame
    from processing.mesh.organized import MeshError
    from processing.mesh.surface import reconstruct_surface, session_orientations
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
    if reader.frames_written == 0 or reader.frame_shape is None:
        raise CommandError(f"{args.session}: the session has no frames")
    height, width = reader.frame_shape[:2]
    problem = calibration_mismatch(calibration, resolution=(width, height),
                                   sheet_count=session_sheet_count(reader.attributes),
                                   calibration_name=str(args.calibration),
                                   data_name=f"the frames of {args.session}")
    if problem:
        raise CommandError(problem)
    if len(reader.frame_shape) != 2:
        raise CommandError(f"{args.session}: frames of shape {reader.frame_shape} are not "
                           "monochrome (V, U) images")
    frames = reader.frame_source()             # read range by range, every frame checked
    if args.skip_damaged:
        skipped = reader.bad_frames()
    else:
        # The stored chunks' sizes and CRC-32s (no decompression) name every bad frame at
        # once, before the long work; and dask's workers never start on a session they
        # would fail on (each would log its own failed task).
        check = reader.check_chunks()
        if not check.ok:
            raise CommandError(f"{args.session}: {check.describe()} — reconstruct without "
                               "them with --skip-damaged")
        skipped = []
    for index in skipped:
        log.warning("%s: frame %d is missing or damaged: left out", args.session, index)
    try:
        records = [r for r in reader.frame_records if r["frame"] not in set(skipped)]
        orientations = session_orientations(records)
        if not reader.complete:
            log.warning("%s: the session is incomplete; reconstructing the frames recorded",
                        args.session)
        dark = max(float(np.asarray(frames[int(o.frames[len(o.frames) // 2])]).max())
                   for o in orientations)
        if dark == 0:
            raise DetectionError(f"{args.session}: the sweep is all dark (laser off?)")
        result = reconstruct_surface(frames, orientations, calibration, params,
                                     use_dask=args.dask,
                                     progress=lambda text: log.info("%s", text))
        vertices, faces = result.vertices, result.faces
        if args.icp and len(result.orientations) > 1:
            from processing.mesh.icp import refine_alignment

            scans = [o.mesh for o in result.orientations if len(o.mesh.vertices)]
            transforms = refine_alignment([to_object_frame(s.vertices, s.angle_rad)
                                           for s in scans], reference_faces=scans[0].faces)
            vertices, faces = merge_scans(scans, transforms)
        # both outputs or neither: each is renamed into place only when both are written
        with ExitStack() as outputs:
            write_mesh(outputs.enter_context(atomic_path(args.out)), vertices, faces)
            if args.depth_map is not None:
                depths = np.stack([o.sheet_depth for o in result.orientations])
                write_depth_tiff(outputs.enter_context(atomic_path(args.depth_map)),
                                 depths[0] if len(depths) == 1 else depths)
    except FrameError as exc:
        raise CommandError(f"{exc} — reconstruct without it with --skip-damaged") from None
    except (DetectionError, MeshError, CalibrationError, WriteError, SessionError) as exc:
        raise CommandError(str(exc)) from None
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
