"""``ltstudio detect SESSION --depth-map OUT.tif``: surface detection alone, no calibration.

For imported sequences and parameter tuning: one orientation's sweep of a session goes through
the detector of the chosen mode (edge: the space-time gradient of seed §3.5.2; peak: the time
of peak intensity of a laser stripe), read chunk by chunk; the depth map — per pixel the
sub-frame time t in frames of the sweep (its frames ordered by sheet), NaN where there is no
surface — is written as a 32-bit float TIFF, atomically.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from app.commands import CommandError, emit
from app.commands._arguments import finish_command


def register(subparsers) -> None:
    from processing.spacetime.params import DETECTION_MODES

    parser = subparsers.add_parser("detect", help="detect the surface in a session's sweep "
                                                  "(no calibration): a depth map of times")
    parser.add_argument("session", type=Path, metavar="SESSION")
    parser.add_argument("--mode", choices=DETECTION_MODES, default=None,
                        help="edge (sheet cut off at the surface, FIRS) or peak (bright "
                             "stripe, line scanners); default: the parameter file's, else edge")
    parser.add_argument("--params", type=Path, default=None, metavar="PARAMS.toml",
                        help="detection parameters (default: the mode's preset in "
                             "resources/presets/detection/)")
    parser.add_argument("--orientation", type=int, default=0, metavar="N",
                        help="which sweep (0-based, in recorded order; default 0)")
    parser.add_argument("--depth-map", type=Path, required=True, metavar="OUT.tif",
                        help="32-bit float TIFF of sub-frame surface times (NaN: none)")
    finish_command(parser, detect_command)


def detect_command(args: argparse.Namespace) -> int:
    import numpy as np

    from processing.io.atomic import WriteError, check_writable
    from processing.io.session import FrameError, SessionError, open_session
    from processing.mesh.export import write_depth_tiff
    from processing.mesh.organized import MeshError
    from processing.mesh.surface import session_orientations
    from processing.spacetime.out_of_core import IndexedFrames, detect_surface_chunked
    from processing.spacetime.params import DetectionError, default_params_path, load_params

    if args.depth_map.suffix.lower() not in (".tif", ".tiff"):
        raise CommandError(f"--depth-map must end in .tif or .tiff, got {args.depth_map.name}")
    try:
        params = load_params(args.params or default_params_path(args.mode or "edge"))
        if args.mode is not None and params.mode != args.mode:
            params = params.with_changes(mode=args.mode)
        check_writable(args.depth_map)
        reader = open_session(args.session)
    except (DetectionError, WriteError, SessionError) as exc:
        raise CommandError(str(exc)) from None
    if reader.frames_written == 0 or reader.frame_shape is None:
        raise CommandError(f"{args.session}: the session has no frames")
    if len(reader.frame_shape) != 2:
        raise CommandError(f"{args.session}: frames of shape {reader.frame_shape} are colour, "
                           "not monochrome (V, U) images (import them with --channel)")
    try:
        orientations = session_orientations(reader.frame_records)
    except DetectionError as exc:
        raise CommandError(f"{args.session}: {exc}") from None
    if not 0 <= args.orientation < len(orientations):
        raise CommandError(f"--orientation {args.orientation}: {args.session} has "
                           f"{len(orientations)} orientation(s), 0 … {len(orientations) - 1}")
    chosen = orientations[args.orientation]
    source = IndexedFrames(reader.frame_source(), chosen.frames)
    started = time.perf_counter()
    try:
        result = detect_surface_chunked(source, params)
        write_depth_tiff(args.depth_map, result.depth)
    except FrameError as exc:
        raise CommandError(str(exc)) from None
    except (DetectionError, MeshError, WriteError) as exc:
        raise CommandError(f"{args.session}: {exc}" if isinstance(exc, DetectionError)
                           else str(exc)) from None
    seconds = time.perf_counter() - started
    depth = result.depth
    data: dict[str, Any] = {
        "coverage": result.coverage, "pixels": result.points, "frames": result.frames,
        "seconds": seconds, "mode": params.mode, "orientation": args.orientation,
        "orientations": len(orientations),
        "angle_deg": round(float(np.degrees(chosen.angle_rad)), 6), "shape": list(depth.shape),
        "t_range": ([float(np.nanmin(depth)), float(np.nanmax(depth))] if result.points
                    else None),
        "depth_map": str(args.depth_map), "session": str(args.session)}
    emit(data, args.json, _text)
    return 0


def _text(data: dict[str, Any]) -> str:
    height, width = data["shape"]
    lines = [f"{data['depth_map']}: {data['pixels']} of {width * height} pixels have a surface "
             f"time (coverage {data['coverage']:.3f}), {data['mode']} mode",
             f"orientation {data['orientation']} of {data['orientations']} "
             f"({data['angle_deg']:g}°), {data['frames']} frames, {data['seconds']:.2f} s"]
    if data["t_range"]:
        lines.append(f"t from {data['t_range'][0]:.2f} to {data['t_range'][1]:.2f} frames")
    return "\n".join(lines)
