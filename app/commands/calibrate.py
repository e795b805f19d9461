"""``ltstudio calibrate intrinsics IMAGES…``, ``calibrate scanner SESSION``, ``calibrate validate``
and ``calibrate bench``."""
from __future__ import annotations

import argparse
import logging
import re
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.commands import CommandError, emit
from app.commands._arguments import add_skip_damaged, add_subcommands, finish_command
from processing.calibration.errors import CalibrationError

BOARDS = ("chessboard", "charuco", "circles", "acircles")
DEFAULT_SPHERE_MM = 40.0          # the virtual rig's built-in sphere (diameter)
DEFAULT_SHEET_COUNT = 256         # sheets of a sweep when the calibration does not say

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    sub = add_subcommands(subparsers, "calibrate", "camera and scanner calibration")
    intr = sub.add_parser("intrinsics", help="camera intrinsics from board images (OpenCV)")
    intr.add_argument("images", nargs="+", type=Path, metavar="IMAGES", help="image files")
    intr.add_argument("--board", choices=BOARDS, default="chessboard", help="board kind")
    intr.add_argument("--target", metavar="NAME|FILE", default=None,
                      help="a target definition (built-in name or TOML) instead of --board …")
    intr.add_argument("--corners", default="11x6", metavar="COLSxROWS",
                      help="inner corners (circles: circles) per row × per column")
    intr.add_argument("--square-mm", type=float, default=25.0,
                      help="square size / circle spacing, mm")
    intr.add_argument("--marker-mm", type=float, default=None, help="ChArUco marker size, mm")
    intr.add_argument("--dictionary", default="DICT_4X4_50", help="ChArUco ArUco dictionary")
    intr.add_argument("--drop-outliers", type=float, default=None, metavar="K",
                      help="drop views with RMS > K × median RMS and fit again")
    finish_command(intr, calibrate_intrinsics_command)
    scan = sub.add_parser("scanner", help="rays and sheets from a calibration session")
    scan.add_argument("session", type=Path, metavar="SESSION",
                      help="a session of the calibration_captures plan (e.g. from "
                           "`ltstudio simulate calibration`)")
    scan.add_argument("--out", type=Path, required=True, metavar="CALIB.npz")
    scan.add_argument("--target", metavar="NAME|FILE", default=None,
                      help="target definition (default: the one the session names)")
    scan.add_argument("--sheet-edge", choices=("falling", "rising"), default="falling",
                      help="which way a sheet's glow ends on the target in the image "
                           "(falling: towards image right, the virtual rig)")
    scan.add_argument("--no-baseline", action="store_true",
                      help="skip the pinhole-camera / planar-sheet baseline")
    add_skip_damaged(scan)
    finish_command(scan, calibrate_scanner_command)
    val = sub.add_parser("validate", help="scan the built-in sphere, fit a sphere to the points: "
                                          "radius error and RMS of a calibration")
    val.add_argument("--calibration", type=Path, required=True, metavar="CALIB.npz")
    val.add_argument("--session", type=Path, default=None, metavar="SCAN",
                     help="a recorded sphere scan instead of scanning on the virtual rig")
    val.add_argument("--size-mm", type=float, default=None,
                     help="the sphere's diameter, mm (default 40 on the virtual rig; a "
                          "simulated --session says its own)")
    val.add_argument("--orientations", default="0", metavar="DEG,…",
                     help="turntable angles of the virtual-rig scan")
    val.add_argument("--keep-scan", type=Path, default=None, metavar="DIR",
                     help="record the virtual-rig scan into DIR (default: a temporary folder)")
    finish_command(val, calibrate_validate_command)
    bench = sub.add_parser("bench", help="time triangulation of whole frames")
    bench.add_argument("--width", type=int, default=1280)
    bench.add_argument("--height", type=int, default=960)
    bench.add_argument("--repeat", type=int, default=5)
    finish_command(bench, bench_command)


def _board_target(args: argparse.Namespace):
    from processing.calibration.targets import TargetDefinition, load_target

    if args.target:
        return load_target(args.target)
    match = re.fullmatch(r"\s*(\d+)\s*[x×X]\s*(\d+)\s*", args.corners)
    if not match:
        raise CommandError(f"--corners must look like 11x6, not {args.corners!r}")
    cols, rows = int(match.group(1)), int(match.group(2))
    marker = args.marker_mm
    if args.board == "charuco" and marker is None:
        marker = 0.75 * args.square_mm
    return TargetDefinition(name=f"{args.board}-{cols}x{rows}", kind=args.board, rows=rows,
                            cols=cols, pitch_mm=args.square_mm, marker_mm=marker,
                            dictionary=args.dictionary if args.board == "charuco" else None)


def calibrate_intrinsics_command(args: argparse.Namespace) -> int:
    from processing.calibration.intrinsics import calibrate_intrinsics, read_views

    try:
        target = _board_target(args)
        result = calibrate_intrinsics(read_views(args.images), target,
                                      outlier_factor=args.drop_outliers)
    except CalibrationError as exc:
        raise CommandError(str(exc)) from None
    data = result.to_json()
    data["board"] = target.to_json()
    emit(data, args.json, _intrinsics_text)
    return 0


def _intrinsics_text(data: dict[str, Any]) -> str:
    width, height = data["image_size"]
    lines = [f"image size  {width} × {height}",
             f"views used  {len(data['views_used'])}",
             f"RMS         {data['rms_px']:.4f} px",
             f"fx, fy      {data['fx']:.2f}, {data['fy']:.2f} px",
             f"cx, cy      {data['cx']:.2f}, {data['cy']:.2f} px",
             "dist        " + " ".join(f"{v:.4f}" for v in data["dist"]) + "  (k1 k2 p1 p2 k3)"]
    for rejected in data["views_rejected"]:
        lines.append(f"rejected    {rejected['view']}: {rejected['reason']}")
    return "\n".join(lines)


def calibrate_scanner_command(args: argparse.Namespace) -> int:
    from processing.calibration.captures import DamagedCaptures
    from processing.io.atomic import WriteError, check_writable

    try:
        check_writable(args.out)            # before the fit, not after it
        from processing.calibration.session_fit import fit_session, report_lines

        result = fit_session(args.session, args.out, target=args.target,
                             sheet_edge=args.sheet_edge, baseline=not args.no_baseline,
                             skip_damaged=args.skip_damaged)
    except DamagedCaptures as exc:
        raise CommandError(f"{exc} — fit without it with --skip-damaged") from None
    except (CalibrationError, WriteError) as exc:
        raise CommandError(str(exc)) from None
    for index in result["skipped_frames"]:
        log.warning("%s: frame %d is missing or damaged: left out", args.session, index)
    emit(result, args.json, lambda data: "\n".join(report_lines(data)))
    return 0


def scan_sphere_on_rig(out: Path, calibration, size_mm: float, angles: list[float]) -> None:
    """``ltstudio simulate scan`` of the built-in sphere into ``out`` at the calibration's
    resolution, one sheet per calibrated sheet index (the sweep's sheet count)."""
    from app.commands.simulate import _camera_settings, run_simulation
    from processing.rig.scene import SceneSetup

    width, height = calibration.resolution
    sheet_count = int(calibration.metadata.get("sheet_count", DEFAULT_SHEET_COUNT))
    setup = SceneSetup(object="sphere", size_mm=size_mm)
    result = run_simulation(out, "sweep", {"sheets": sheet_count, "angles_rad": angles}, setup,
                            _camera_settings(setup, width, height), width, height, sheet_count,
                            angles)
    if not result["complete"]:
        raise CommandError(f"the validation scan did not complete ({result['outcome']})")


def calibrate_validate_command(args: argparse.Namespace) -> int:
    import tempfile

    from app.commands.simulate import parse_degrees
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.validation import validate_scan_session

    if args.size_mm is not None and not args.size_mm > 0:
        raise CommandError(f"--size-mm must be > 0, got {args.size_mm}")
    try:
        calibration = load_calibration(args.calibration)
    except CalibrationError as exc:
        raise CommandError(str(exc)) from None
    true_radius = None if args.size_mm is None else 0.5 * args.size_mm
    start = time.perf_counter()
    try:
        if args.session is not None:
            data = validate_scan_session(args.session, calibration, true_radius_mm=true_radius)
        else:
            size = args.size_mm or DEFAULT_SPHERE_MM
            angles = parse_degrees(args.orientations, "--orientations")
            with tempfile.TemporaryDirectory(prefix="ltstudio-validate-") as tmp:
                scan = args.keep_scan or Path(tmp) / "scan"
                scan_sphere_on_rig(scan, calibration, size, angles)
                data = validate_scan_session(scan, calibration, true_radius_mm=0.5 * size)
                data["session"] = str(scan) if args.keep_scan else None
    except CalibrationError as exc:
        raise CommandError(str(exc)) from None
    data.update(calibration=str(args.calibration), seconds=round(time.perf_counter() - start, 2))
    emit(data, args.json, _validate_text)
    return 0


def _validate_text(data: dict[str, Any]) -> str:
    return (f"sphere fit   radius {data['radius_mm']:.4f} mm (true {data['true_radius_mm']:.4f} "
            f"mm): error {data['radius_error_mm']:+.4f} mm\n"
            f"             RMS {data['rms_mm']:.4f} mm over {data['inliers']} of "
            f"{data['points']} points\n"
            f"calibration  {data['calibration']}"
            + (f"\nscan         {data['session']}" if data.get("session") else ""))


def bench_command(args: argparse.Namespace) -> int:
    from processing.calibration.rays import RayField
    from processing.calibration.sheets import fit_sheet_model
    from processing.calibration.triangulation import FrameTriangulator

    if args.width < 2 or args.height < 2 or args.repeat < 1:
        raise CommandError("--width and --height must be ≥ 2 and --repeat ≥ 1")
    width, height = args.width, args.height
    vv, uu = np.mgrid[0:height, 0:width].astype(np.float64)
    # A synthetic calibration: rays fanning from a camera 300 mm in front, thesis-model sheets.
    focal = 1.5 * width
    direction = np.stack([-(uu - width / 2) / focal, -(vv - height / 2) / focal,
                          np.ones_like(uu)], axis=-1)
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    origin = np.array([0.0, 50.0, -300.0]) + direction * (280.0 / direction[..., 2:3])
    # Every ray meets every sheet inside the volume: the figure is for fully lit frames.
    rays = RayField(origin, direction, np.zeros((height, width)), np.full((height, width), 2))
    rng = np.random.default_rng(0)
    x, y, t = rng.uniform(-60, 60, 4000), rng.uniform(-20, 120, 4000), rng.integers(0, 12, 4000)
    z = -30 + 5 * t + 0.1 * x + 2e-3 * y ** 2 + 2e-5 * y ** 2 * x + 0.02 * t ** 2 + 1e-3 * y * x
    model = fit_sheet_model(np.column_stack([x, y, z]), t.astype(np.float64))
    volume = np.array([[-300.0, -250.0, -100.0], [300.0, 350.0, 150.0]])
    start = time.perf_counter()
    triangulator = FrameTriangulator(rays, model, volume)
    prepare_s = time.perf_counter() - start
    times = []
    for _ in range(args.repeat):
        t_frame = rng.uniform(0, 11, (height, width))
        start = time.perf_counter()
        points = triangulator(t_frame)
        times.append(time.perf_counter() - start)
    data = {"width": width, "height": height, "pixels": width * height,
            "prepare_s": prepare_s, "frame_s_median": statistics.median(times),
            "frame_s_min": min(times), "frame_s": times,
            "valid_fraction": float(np.isfinite(points[..., 0]).mean()), "model": model.name}
    emit(data, args.json, lambda d: (
        f"triangulated {d['width']}×{d['height']} frames of (u, v, t): median "
        f"{d['frame_s_median']:.3f} s (min {d['frame_s_min']:.3f} s) per frame, "
        f"{100 * d['valid_fraction']:.1f} % valid; one-off table {d['prepare_s']:.3f} s"))
    return 0
