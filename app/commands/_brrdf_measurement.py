"""``ltstudio brrdf plan`` and ``ltstudio brrdf reconstruct`` (the measurement side of the
``brrdf`` command; ``simulate brrdf`` is in `app.commands.simulate`)."""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

from app.commands import CommandError, emit
from app.commands._arguments import finish_command

DEFAULT_ANGLES = "0:150:5"
#: The reciprocity figure leaves the highlight out (half angle below this): a narrow lobe's
#: bin mean depends on where in the bin its samples fall.
RECIPROCITY_MIN_HALF_DEG = 10.0
DEFAULT_KEY_ANGLES = "0,70,150"


def add_plan_options(parser: argparse.ArgumentParser) -> None:
    """The measurement options ``brrdf plan`` and ``simulate brrdf`` share."""
    parser.add_argument("--angles", default=DEFAULT_ANGLES, metavar="START:STOP:STEP|DEG,…",
                        help=f"turntable angles (default {DEFAULT_ANGLES}: 5° steps; 10° for "
                             "materials without a sharp highlight)")
    parser.add_argument("--key-angles", default=DEFAULT_KEY_ANGLES, metavar="DEG,…",
                        help=f"angles measured at every pair (default {DEFAULT_KEY_ANGLES})")
    choice = parser.add_mutually_exclusive_group()
    choice.add_argument("--pairs", type=int, default=None, metavar="K",
                        help="wavelength pairs measured at the other angles (default 5)")
    choice.add_argument("--target-error", type=float, default=None, metavar="E",
                        help="choose the number of pairs for this relative error of the key "
                             "angles' reconstruction (e.g. 0.01)")
    parser.add_argument("--method", choices=("greedy", "qr"), default="greedy",
                        help="pair choice: greedy min cond(R) (the seed) or QR pivoting")
    parser.add_argument("--saturate", action="store_true",
                        help="saturate the values before the PCA (seed Fig. 4.10)")
    parser.add_argument("--mask-highlight-deg", type=float, default=0.0, metavar="DEG",
                        help="leave the highlight (half angle below DEG) out of the PCA")
    parser.add_argument("--oversample", type=int, default=0, metavar="N",
                        help="pairs beyond the PCA components")
    parser.add_argument("--precision", type=float, default=None, metavar="F",
                        help="noise of a radiance factor at which an exposure series stops "
                             "lengthening (default: the plan's)")


def plan_options(args: argparse.Namespace) -> dict[str, Any]:
    """The ``brrdf`` plan parameters of the shared options."""
    from processing.brrdf.errors import BrrdfError
    from processing.brrdf.timing import parse_angle_range

    try:
        angles = parse_angle_range(args.angles)
        keys = parse_angle_range(args.key_angles)
    except BrrdfError as exc:
        raise CommandError(str(exc)) from None
    options: dict[str, Any] = {"angles_deg": angles, "key_angles_deg": keys,
                               "method": args.method, "saturate": bool(args.saturate),
                               "mask_highlight_deg": float(args.mask_highlight_deg),
                               "oversample": int(args.oversample)}
    if args.precision is not None:
        options["precision"] = float(args.precision)
    if args.target_error is not None:
        options.update(target_error=float(args.target_error), pairs=None)
    else:
        options["pairs"] = int(args.pairs) if args.pairs is not None else 5
    return options


def add_plan(sub) -> None:
    plan = sub.add_parser("plan", help="plan a bispectral measurement: the pairs a PCA of the "
                                       "key angles chooses, captures and hours, before anything "
                                       "moves")
    source = plan.add_mutually_exclusive_group(required=True)
    source.add_argument("--material", metavar="FILE.BFC|NAME",
                        help="a reradiation matrix as the prior: the plan runs on a small "
                             "virtual goniometer holding it")
    source.add_argument("--key-session", type=Path, metavar="SESSION",
                        help="the key-angle captures of a recorded measurement session")
    add_plan_options(plan)
    finish_command(plan, brrdf_plan)


def add_reconstruct(sub) -> None:
    rec = sub.add_parser("reconstruct", help="the bispectral BRRDF table of a measurement "
                                             "session")
    rec.add_argument("session", type=Path, metavar="SESSION")
    rec.add_argument("--out", type=Path, required=True, metavar="BRRDF.zarr")
    rec.add_argument("--bins", type=int, choices=(32, 64), default=32,
                     help="bins per angle (64 for specular materials)")
    finish_command(rec, brrdf_reconstruct)


def brrdf_plan(args: argparse.Namespace) -> int:
    from devices.plans.library import PlanError
    from devices.plans.replay import PlanReplayError
    from devices.plans.steps import PlanAborted
    from devices.workflows.brrdf_measurement import plan_from_key_session, plan_with_prior
    from processing.brrdf.errors import BrrdfError
    from processing.io.session import SessionError, open_session

    options = plan_options(args)
    start = time.perf_counter()
    try:
        if args.key_session is not None:
            estimate = plan_from_key_session(open_session(args.key_session))
        else:
            check_material(args.material)
            estimate = plan_with_prior(args.material, options)
    except (BrrdfError, PlanError, PlanAborted, PlanReplayError, SessionError, ValueError) \
            as exc:
        raise CommandError(str(exc)) from None
    data = {**estimate.to_json(), "seconds": round(time.perf_counter() - start, 2)}
    emit(data, args.json, _plan_text)
    return 0


def check_material(material: str):
    """The material, or `BrrdfError` for a garbled or unknown matrix or one that does not
    cover the bispectral grid (``covers λ … nm, the grid needs …``), naming the file."""
    from processing.brrdf.errors import BrrdfError
    from processing.brrdf.grid import default_grid
    from processing.brrdf.materials import load_material

    loaded = load_material(material)
    try:
        loaded.pair_terms(default_grid())
    except BrrdfError as exc:
        reason = str(exc).rsplit(": ", 1)[-1] if "covers" not in str(exc) else \
            str(exc)[str(exc).index("covers"):]
        raise BrrdfError(f"{material}: {reason}") from None
    return loaded


def _plan_text(data: dict[str, Any]) -> str:
    pairs = ", ".join(f"({o:g}, {i:g})" for o, i in data["pairs"])
    return "\n".join([
        f"pairs        {pairs} nm (λ_o, λ_i), {data['components']} PCA components",
        f"predicted    relative error {data['predicted_error']:.4f} at the key angles",
        f"full         {data['captures_full']} captures, {data['hours_full']:.1f} h",
        f"planned      {data['captures_planned']} captures, {data['hours_planned']:.2f} h "
        f"({data['speedup']:.1f} : 1)"
        + ("  — counts estimated" if data.get("counts_estimated") else "")])


def brrdf_reconstruct(args: argparse.Namespace) -> int:
    from processing.brrdf.errors import BrrdfError
    from processing.brrdf.reciprocity import reciprocity_check
    from processing.brrdf.reconstruct import reconstruct_session
    from processing.brrdf.store import write_brrdf
    from processing.io.atomic import WriteError, check_writable
    from processing.io.session import SessionError, open_session

    if args.out.suffix.lower() != ".zarr":
        raise CommandError(f"--out must end in .zarr, got {args.out.name}")
    start = time.perf_counter()
    try:
        check_writable(args.out)
        reader = open_session(args.session)
        result = reconstruct_session(reader, bins=(args.bins,) * 3)
        write_brrdf(args.out, result.table)
    except (BrrdfError, SessionError, WriteError) as exc:
        raise CommandError(str(exc)) from None
    data: dict[str, Any] = {"bins": list(result.table.bins),
                            "pairs_measured": result.pairs_measured,
                            "captures": result.captures, "frames": result.frames,
                            "key_angles_deg": result.key_angles_deg,
                            "out": str(args.out),
                            "seconds": round(time.perf_counter() - start, 2)}
    try:   # Helmholtz reciprocity of the wavelength-preserving pairs (seed §4.4.2)
        report = reciprocity_check(result.table,
                                   min_half_angle_rad=math.radians(RECIPROCITY_MIN_HALF_DEG))
        data["reciprocity"] = {"relative_rms_asymmetry": round(report.relative_rms_asymmetry, 6),
                               "max_relative_asymmetry": round(report.max_relative_asymmetry, 6),
                               "bins_compared": report.bins_compared,
                               "outside_half_angle_deg": RECIPROCITY_MIN_HALF_DEG}
    except BrrdfError:
        data["reciprocity"] = None              # too few bins hold samples on both sides
    if result.ground_truth is not None:
        data["ground_truth"] = result.ground_truth.to_json()
    emit(data, args.json, _reconstruct_text)
    return 0


def _reconstruct_text(data: dict[str, Any]) -> str:
    lines = [f"{data['out']}: {'×'.join(map(str, data['bins']))} bins, "
             f"{len(data['pairs_measured'])} pairs measured at every angle, "
             f"{data['captures']} captures ({data['frames']} frames)"]
    if data.get("reciprocity"):
        lines.append(f"reciprocity: relative RMS asymmetry "
                     f"{data['reciprocity']['relative_rms_asymmetry']:.4f} over "
                     f"{data['reciprocity']['bins_compared']} bin pairs (meaningful for a "
                     "non-fluorescent sample)")
    truth = data.get("ground_truth")
    if truth:
        lines.append(f"ground truth: relative RMS error {truth['relative_rms_error']:.4f} "
                     f"(outside the highlight {truth['relative_rms_error_diffuse']:.4f}); PSNR "
                     f"highlight {truth['psnr_highlight_db']} dB, rest {truth['psnr_rest_db']} dB")
    return "\n".join(lines)
