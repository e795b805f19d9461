"""``ltstudio simulate scan|calibration|bench``: sessions from the virtual FIRS rig.

``scan`` and ``calibration`` run a plan (``sweep`` / ``calibration_captures``, the latter with
its sheet probe, the same adaptive plan the calibration wizard runs) on the virtual rig through
the plan runner into a session, like ``ltstudio acquire``; the rig configuration goes into the
stored profile (sim-camera settings), so ``ltstudio session resume`` rebuilds the same scene,
and the ground truth into ``ground_truth.ply`` and the ``ground_truth`` attribute. ``bench``
measures the renderer's speed: the compiled kernels are loaded first (``kernel_warm_up_s``, as
the studio does at start), then per resolution a new renderer's first precomputation
(``precompute_s``, the viewing rays included) and a sweep of frames.
"""
from __future__ import annotations

import argparse
import copy
import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.commands import CommandError, emit
from app.commands._arguments import (add_subcommands, finish_command, parse_degrees,
                                     parse_resolution)
from app.commands.acquire import (_load_profile, build_spec, check_new_folder, open_acquisition,
                                  profile_mapping, result_text, run_acquisition)
from devices.errors import ProfileError
from devices.plans.calibration import calibration_defaults
from devices.plans.library import dry_run, make_plan
from devices.profile import parse_profile
from processing.rig.catalog import ARTIFACTS, BUILTIN_SHAPES, TARGET_KINDS

# The rig's geometry (pyvista, VTK, scipy) is imported by the commands that use it, not by
# every `ltstudio` start that registers them.
if TYPE_CHECKING:
    from processing.rig.scene import SceneSetup

GALVO_RANGE_DEG = (-10.0, 10.0)
TURNTABLE_SPEED_DEG_PER_S = 360.0


def register(subparsers) -> None:
    sub = add_subcommands(subparsers, "simulate", "record sessions on the virtual rig "
                                                  "(FIRS scanner, goniometer)")
    scan = sub.add_parser("scan", help="a laser sweep per turntable orientation into a session")
    source = scan.add_mutually_exclusive_group()
    source.add_argument("--mesh", type=Path, metavar="FILE", help="object mesh (PLY, STL, OBJ)")
    source.add_argument("--shape", choices=BUILTIN_SHAPES, help="built-in object (default sphere)")
    scan.add_argument("--size-mm", type=float, default=40.0, help="largest extent of the object")
    scan.add_argument("--mode", choices=("surface", "volume"), default="surface")
    scan.add_argument("--frames", type=int, default=256, help="sheets per sweep")
    scan.add_argument("--orientations", default="0", metavar="DEG,…",
                      help="turntable angles in degrees, e.g. 0,60,120")
    scan.add_argument("--artifacts", default="", metavar="NAME,…",
                      help=f"optional artifacts: {', '.join(ARTIFACTS)}")
    scan.add_argument("--inclusions", type=int, default=None, metavar="N",
                      help="N opaque inclusions inside the object casting needle shadows "
                           "(turns the needles artifact on)")
    scan.add_argument("--index-mismatch", action="store_true",
                      help="volume mode: the liquid matches the glass at the laser line only, "
                           "so the fluorescence refracts at the object (rig [liquid] table)")
    _common(scan)
    scan.set_defaults(func=simulate_scan)
    calib = sub.add_parser("calibration", help="target and target/sheet images per orientation")
    calib.add_argument("--target", choices=TARGET_KINDS, default="dots")
    calib.add_argument("--mode", choices=("surface", "volume"), default="surface",
                       help="scan geometry to calibrate: the projector and liquid index of "
                            "surface or volume scans (the target is opaque in both)")
    calib.add_argument("--orientations", default=None, metavar="DEG,…",
                       help="turntable angles of the target (default "
                            f"{calibration_defaults('surface').orientations_text}; volume mode "
                            f"{calibration_defaults('volume').orientations_text})")
    calib.add_argument("--sheets", type=int, default=12, help="sheets per orientation")
    calib.add_argument("--sheet-count", type=int, default=256,
                       help="sheets of a full sweep")
    calib.add_argument("--probe-sheets", type=int, default=16,
                       help="without --sheet-range: sheets of the coarse probe per orientation "
                            "that finds the range crossing the target")
    calib.add_argument("--sheet-range", default=None, metavar="FIRST,LAST",
                       help="spread the sheets over FIRST … LAST only (those crossing the "
                            "target; default the whole sweep)")
    _common(calib)
    calib.set_defaults(func=simulate_calibration)
    from app.commands._simulate_brrdf import add_simulate_brrdf
    add_simulate_brrdf(sub)
    bench = sub.add_parser("bench", help="renderer speed: sweep time and live frame rate")
    bench.add_argument("--resolution", action="append", metavar="WxH",
                       help="repeatable; default 640x480 and 1280x960")
    bench.add_argument("--frames", type=int, default=256)
    bench.add_argument("--live-seconds", type=float, default=4.0)
    finish_command(bench, simulate_bench)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--resolution", default="640x480", metavar="WxH")
    parser.add_argument("--seed", type=int, default=0, help="noise and particle seed")
    parser.add_argument("--rig", type=Path, default=None, metavar="FILE",
                        help="rig TOML (tank, camera, projector); default: the built-in rig")
    parser.add_argument("--out", required=True, type=Path, metavar="SESSION")
    parser.add_argument("--json", action="store_true", help="print JSON")


# --- argument checks -------------------------------------------------------------------------

def _load_rig(path: Path | None) -> dict[str, Any]:
    from processing.rig.description import RigError, load_rig

    try:
        return load_rig(path)
    except RigError as exc:
        raise CommandError(str(exc)) from None


# --- sessions --------------------------------------------------------------------------------

def rig_profile(camera_settings: dict[str, Any], sheet_count: int) -> dict[str, Any]:
    """The virtual profile with the rig configuration in the sim-camera's settings."""
    from devices.sim.camera import ROOM_LIGHT_SOURCE

    base = profile_mapping(_load_profile(None))
    mapping = copy.deepcopy(base)
    mapping["profile"] = {"name": "Virtual FIRS rig (simulate)", "source": "ltstudio simulate"}
    mapping["camera"].update(camera_settings)
    mapping["sheet_projector"].update({"sheet_count": int(sheet_count),
                                       "galvo_range_deg": list(GALVO_RANGE_DEG)})
    mapping["turntable"]["speed_deg_per_s"] = TURNTABLE_SPEED_DEG_PER_S
    sources = list(mapping["light_selector"].get("sources", []))
    if ROOM_LIGHT_SOURCE not in sources:                # the target images need room light
        mapping["light_selector"]["sources"] = [*sources, ROOM_LIGHT_SOURCE]
    return mapping


def run_simulation(out: Path, plan_name: str, params: dict[str, Any], setup: SceneSetup,
                   camera_settings: dict[str, Any], width: int, height: int, sheet_count: int,
                   angles: list[float]) -> dict[str, Any]:
    """Run ``plan_name`` on the virtual rig into a new session with the ground truth."""
    from processing.rig.ground_truth import ground_truth_attributes, write_ground_truth_mesh

    check_new_folder(out)
    spec = build_spec(plan_name, params)
    mapping = rig_profile(camera_settings, sheet_count)
    try:
        profile = parse_profile(mapping, "ltstudio simulate")
    except ProfileError as exc:
        raise CommandError(str(exc)) from None
    truth = ground_truth_attributes(setup, width, height, angles_rad=angles,
                                    sheet_count=sheet_count,
                                    galvo_range_rad=tuple(math.radians(v) for v in GALVO_RANGE_DEG))
    start = time.perf_counter()
    result = run_acquisition(profile, dry_run(make_plan(spec)).roles, lambda: open_acquisition(
        spec, mapping, folder=out, attributes={"ground_truth": truth},
        prepare=lambda folder: write_ground_truth_mesh(folder, setup)))
    result["seconds_total"] = round(time.perf_counter() - start, 3)
    result["mode"] = setup.mode
    return result


def _camera_settings(setup: SceneSetup, width: int, height: int, *, target: str | None = None
                     ) -> dict[str, Any]:
    settings: dict[str, Any] = {"width": width, "height": height, **setup.camera_settings()}
    if target:
        settings["target"] = target
    return settings


def simulate_scan(args: argparse.Namespace) -> int:
    from processing.rig.description import RigError
    from processing.rig.scene import SceneSetup
    from processing.rig.shapes import ShapeError, read_mesh

    width, height = parse_resolution(args.resolution)
    if args.frames < 2:
        raise CommandError(f"--frames must be at least 2, got {args.frames}")
    angles = parse_degrees(args.orientations, "--orientations")
    artifacts = tuple(a.strip() for a in args.artifacts.split(",") if a.strip())
    inclusions = 0
    if args.inclusions is not None:
        if args.inclusions < 1:
            raise CommandError(f"--inclusions must be at least 1, got {args.inclusions}")
        inclusions, artifacts = args.inclusions, (*artifacts, "needles")
    if args.index_mismatch and args.mode != "volume":
        raise CommandError("--index-mismatch needs --mode volume (a surface scan sees the "
                           "object's surface, not through it)")
    if args.mesh is not None:
        try:
            read_mesh(args.mesh)
        except ShapeError as exc:
            raise CommandError(str(exc)) from None
        object_spec = str(args.mesh.resolve())
    else:
        object_spec = args.shape or "sphere"
    try:
        setup = SceneSetup(rig=_load_rig(args.rig), object=object_spec, size_mm=args.size_mm,
                           mode=args.mode, artifacts=artifacts, seed=args.seed,
                           inclusions=inclusions, index_mismatch=bool(args.index_mismatch))
    except (RigError, ShapeError) as exc:
        raise CommandError(str(exc)) from None
    result = run_simulation(args.out, "sweep", {"sheets": args.frames, "angles_rad": angles},
                            setup, _camera_settings(setup, width, height), width, height,
                            args.frames, angles)
    emit(result, args.json, result_text)
    return 0 if result["complete"] else 1


def simulate_calibration(args: argparse.Namespace) -> int:
    from processing.calibration.targets import definition_from_rig_target
    from processing.io.session import open_session
    from processing.rig.scene import SceneSetup
    from processing.rig.target import CalibrationTarget

    width, height = parse_resolution(args.resolution)
    defaults = calibration_defaults(args.mode)     # the wizard's, too
    angles = parse_degrees(args.orientations or defaults.orientations_text, "--orientations")
    if not 1 <= args.sheets <= args.sheet_count:
        raise CommandError(f"--sheets must be within 1 … --sheet-count ({args.sheet_count}), "
                           f"got {args.sheets}")
    if args.probe_sheets < 2:
        raise CommandError(f"--probe-sheets must be at least 2, got {args.probe_sheets}")
    setup = SceneSetup(rig=_load_rig(args.rig), seed=args.seed, mode=args.mode,
                       target=CalibrationTarget(kind=args.target))
    params: dict[str, Any] = {"sheets": args.sheets, "sheet_count": args.sheet_count,
                              "angles_rad": angles, **defaults.plan_params()}
    if args.sheet_range:
        try:
            first, last = (int(v) for v in args.sheet_range.split(","))
        except ValueError:
            raise CommandError(f"--sheet-range {args.sheet_range!r}: expected FIRST,LAST") \
                from None
        params.update(first_sheet=first, last_sheet=last)
    else:       # the plan probes which sheets cross the target first, from its images
        target = definition_from_rig_target(CalibrationTarget(kind=args.target).to_json())
        params.update(probe_sheets=args.probe_sheets, target=target.to_json())
    camera = _camera_settings(setup, width, height, target=args.target)
    result = run_simulation(args.out, "calibration_captures", params, setup, camera,
                            width, height, args.sheet_count, angles)
    probe = open_session(args.out).plan.get("sheet_probe")
    if probe:
        result["sheet_probe"] = probe
    emit(result, args.json, lambda d: result_text(d) + (
        f"\nsheet range {d['sheet_probe']['first_sheet']} … {d['sheet_probe']['last_sheet']} "
        f"from a {len(d['sheet_probe']['probed'])}-sheet probe" if "sheet_probe" in d else ""))
    return 0 if result["complete"] else 1


# --- benchmark -------------------------------------------------------------------------------

def simulate_bench(args: argparse.Namespace) -> int:
    import numpy as np

    from processing.rig.render import RigRenderer, warm_up
    from processing.rig.scene import SceneSetup

    resolutions = [parse_resolution(r) for r in (args.resolution or ["640x480", "1280x960"])]
    galvo = np.radians(np.linspace(*GALVO_RANGE_DEG, args.frames))
    # the studio compiles the kernels at start (in the background): not part of a sweep
    data: dict[str, Any] = {"frames": args.frames, "object": "sphere 40 mm, surface mode",
                            "kernel_warm_up_s": round(warm_up(), 2), "sweeps": []}
    for width, height in resolutions:
        start = time.perf_counter()
        renderer = RigRenderer(SceneSetup(), width, height)
        renderer.precompute(0.0)
        precompute_s = time.perf_counter() - start
        for k, angle in enumerate(galvo):
            renderer.frame(0.0, float(angle), np.random.default_rng([0, k]))
        total = time.perf_counter() - start
        data["sweeps"].append({"resolution": f"{width}x{height}",
                               "precompute_s": round(precompute_s, 2),
                               "frames_s": round(total - precompute_s, 2),
                               "sweep_s": round(total, 2),
                               "frame_ms": round(1000 * (total - precompute_s) / args.frames, 1)})
    data["live"] = _live_rate(args.live_seconds)
    emit(data, args.json, _bench_text)
    return 0


def _live_rate(seconds: float) -> dict[str, Any]:
    """Frames per second the sim-camera streams at 640×480 while the sheet sweeps."""
    from devices.sim.camera import SimCamera
    from devices.sim.sheet_projector import SimSheetProjector

    url = "sim://bench-live"
    camera = SimCamera(url, width=640, height=480, fps=1000.0)
    projector = SimSheetProjector(url, sheet_count=256)
    count, stop = [0], threading.Event()
    with camera, projector:
        projector.set_laser(True)
        camera.snap()                                   # precompute the angle first

        def on_frame(frame) -> None:
            count[0] += 1
            projector.set_sheet(count[0] % 256)         # the sheet sweeps frame by frame

        camera.start_stream(on_frame)
        start = time.perf_counter()
        stop.wait(seconds)
        camera.stop_stream()
        elapsed = time.perf_counter() - start
    return {"resolution": "640x480", "frames": count[0], "seconds": round(elapsed, 2),
            "frames_per_s": round(count[0] / elapsed, 1)}


def _bench_text(data: dict[str, Any]) -> str:
    lines = [f"{data['frames']}-frame sweep of a {data['object']} (kernels loaded in "
             f"{data['kernel_warm_up_s']:.1f} s first):"]
    for sweep in data["sweeps"]:
        lines.append(f"  {sweep['resolution']:>9}: {sweep['sweep_s']:.1f} s (precompute "
                     f"{sweep['precompute_s']:.1f} s, {sweep['frame_ms']:.1f} ms/frame)")
    live = data["live"]
    lines.append(f"live streaming {live['resolution']}: {live['frames_per_s']:.1f} frames/s")
    return "\n".join(lines)
