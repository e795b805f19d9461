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
