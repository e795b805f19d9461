"""``ltstudio simulate brrdf``: a whole bispectral measurement on the virtual goniometer.

The Spectralon is captured first (plan ``brrdf_spectralon``, in memory: its decision, the
spectral calibration, becomes a parameter of the measurement), then the measurement plan
``brrdf`` (``--plan pca``: key angles, PCA, the chosen pairs elsewhere; ``full``: every pair at
every angle) runs into a session with the material's ground truth beside it
(``ground_truth.brrdf.zarr``, the ``ground_truth`` attribute). The profile stored in the
session mounts the same sample, so ``ltstudio session resume`` continues it.
"""
from __future__ import annotations

import argparse
import time
import tomllib
from pathlib import Path
from typing import Any

from app.commands import CommandError, emit
from app.commands._arguments import finish_command, parse_resolution


def add_simulate_brrdf(sub) -> None:
    from app.commands._brrdf_measurement import add_plan_options

    brrdf = sub.add_parser("brrdf", help="a bispectral BRRDF measurement on the virtual "
                                         "goniometer into a session")
    brrdf.add_argument("--material", required=True, metavar="FILE.BFC|NAME",
                       help="the sample: a shipped BFC name (CIBA12, HERPIORA, POLGREE, "
                            "TEXTYELL), glossy-red, or a BFC/CSV file")
    brrdf.add_argument("--plan", choices=("pca", "full"), default="pca",
                       help="pca: key angles, PCA, the chosen pairs elsewhere; full: every "
                            "pair at every angle")
    add_plan_options(brrdf)
    brrdf.add_argument("--resolution", default="320x240", metavar="WxH",
                       help="camera image (default 320x240, the goniometer profile's)")
    brrdf.add_argument("--seed", type=int, default=0, help="noise seed")
    brrdf.add_argument("--out", required=True, type=Path, metavar="SESSION")
    finish_command(brrdf, simulate_brrdf)


def goniometer_profile(material: str, width: int, height: int, seed: int) -> dict[str, Any]:
    """The virtual goniometer's profile with the sample and the image size (its filters and
    turntable do not wait in real time: the time model counts their seconds)."""
    from resources import resource_path

    data = tomllib.loads(resource_path("profiles", "goniometer.toml").read_text("utf-8"))
    data["profile"] = {"name": "Virtual goniometer (simulate)", "source": "ltstudio simulate"}
    data["camera"].update(width=width, height=height, material=material, seed=seed)
    for role in ("light_filter", "camera_filter"):
        data[role]["settle_s"] = 0.0
    data["turntable"]["speed_deg_per_s"] = 36000.0
    return data


def simulate_brrdf(args: argparse.Namespace) -> int:
    from app.commands._brrdf_measurement import plan_options
    from app.commands.acquire import (build_spec, check_new_folder, connect_roles,
                                      open_acquisition, run_acquisition)
    from devices.errors import DeviceError, ProfileError
    from devices.manager import DeviceManager
    from devices.profile import parse_profile
    from devices.workflows.brrdf_measurement import (goniometer_params, run_spectral_calibration,
                                                     schedule_hours)
    from processing.brrdf.errors import BrrdfError
    from processing.brrdf.ground_truth import ground_truth_attributes, write_ground_truth
    from processing.io.session import open_session

    width, height = parse_resolution(args.resolution)
    options = plan_options(args)
    options["mode"] = args.plan
    check_new_folder(args.out)
    from app.commands._brrdf_measurement import check_material

    try:
        material = check_material(args.material)
        mapping = goniometer_profile(args.material, width, height, args.seed)
        profile = parse_profile(mapping, "ltstudio simulate brrdf")
    except (BrrdfError, ProfileError) as exc:
        raise CommandError(str(exc)) from None
    start = time.perf_counter()
    manager = DeviceManager(profile)
    roles = {"camera", "turntable", "light_filter", "camera_filter", "light_selector"}
    try:
        devices = connect_roles(manager, roles)
        base = goniometer_params(devices["camera"])
        setup = devices["camera"].setup
        calibration = run_spectral_calibration(devices, base)
    except (DeviceError, BrrdfError, RuntimeError) as exc:
        raise CommandError(f"spectral calibration: {exc}") from None
    finally:
        manager.close_all()
    spec = build_spec("brrdf", {**options, **base, "calibration": calibration})
    truth = ground_truth_attributes(material, setup, angles_deg=options["angles_deg"],
                                    material_settings=devices["camera"].material_settings())
    result = run_acquisition(profile, roles, lambda: open_acquisition(
        spec, mapping, folder=args.out, attributes={"ground_truth": truth},
        prepare=lambda folder: write_ground_truth(folder, material)))
    reader = open_session(args.out)
    from devices.plans.replay import StepReplay  # noqa: F401 (documents where steps come from)
    result.update(seconds_total=round(time.perf_counter() - start, 3),
                  hours=round(schedule_hours(logged_steps(reader)), 3),
                  captures=len({r["metadata"].get("capture") for r in reader.frame_records}),
                  pairs=(reader.plan.get("pca") or {}).get("wavelength_pairs_nm"))
    emit(result, args.json, _text)
    return 0 if result["complete"] else 1


def logged_steps(reader) -> list:
    """The steps a session's log records (for its time), rebuilt from their params."""
    from devices.plans.steps import STEP_TYPES, Capture

    kinds = {cls.kind: cls for cls in STEP_TYPES}
    steps = []
    for record in reader.records:
        kind = record.get("kind")
        if kind == "capture":
            steps.append(Capture(metadata={"capture": record["metadata"].get("capture")}))
        elif kind in kinds:
            try:
                steps.append(kinds[kind](**record.get("params", {})))
            except TypeError:
                continue
    return steps


def _text(data: dict[str, Any]) -> str:
    from app.commands.acquire import result_text

    pairs = data.get("pairs")
    return (result_text(data) + f"\n{data['captures']} captures, {data['hours']:.2f} h on the "
            "goniometer's time model"
            + (f"; pairs {', '.join(f'({o:g}, {i:g})' for o, i in pairs)} nm" if pairs else ""))
