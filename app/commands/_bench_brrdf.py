"""``ltstudio bench brrdf``: the PCA-steered measurement on the 4 shipped materials (issue's
table: material × method × error, hours of the planned against the full measurement)."""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from app.commands import emit
from app.commands._arguments import finish_command

MATERIALS = ("CIBA12", "HERPIORA", "POLGREE", "TEXTYELL")
VARIANTS = (("greedy", False), ("qr", False), ("greedy", True))


def add_bench_brrdf(sub) -> None:
    bench = sub.add_parser("brrdf", help="bispectral measurement error and time on the 4 "
                                         "shipped materials (simulate brrdf → brrdf reconstruct)")
    bench.add_argument("--materials", default=",".join(MATERIALS), metavar="NAME,…")
    bench.add_argument("--resolution", default="320x240", metavar="WxH")
    bench.add_argument("--seed", type=int, default=0)
    finish_command(bench, bench_brrdf)


def _cli(*args: Any) -> dict[str, Any]:
    done = subprocess.run([sys.executable, "-m", "app", *map(str, args), "--json"],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"ltstudio {' '.join(map(str, args[:2]))} failed: "
                         f"{done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout)


def bench_brrdf(args: argparse.Namespace) -> int:
    from processing.brrdf.timing import full_measurement_hours, parse_angle_range

    rows = []
    folder = Path(tempfile.mkdtemp(prefix="ltstudio-bench-brrdf-"))
    try:
        for material in [m.strip() for m in args.materials.split(",") if m.strip()]:
            for method, saturate in VARIANTS:
                session = folder / f"{material}-{method}{'-sat' if saturate else ''}"
                simulated = _cli("simulate", "brrdf", "--material", material, "--method", method,
                                 *(["--saturate"] if saturate else []), "--resolution",
                                 args.resolution, "--seed", args.seed, "--out", session)
                rebuilt = _cli("brrdf", "reconstruct", session, "--out",
                               session.with_suffix(".zarr"))
                truth = rebuilt["ground_truth"]
                rows.append({"material": material, "method": method, "saturate": saturate,
                             "pairs": simulated["pairs"], "hours": simulated["hours"],
                             "captures": simulated["captures"], **truth})
                shutil.rmtree(session, ignore_errors=True)
                shutil.rmtree(session.with_suffix(".zarr"), ignore_errors=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    full = full_measurement_hours(parse_angle_range("0:150:5"), 170)
    data = {"resolution": args.resolution, "hours_full": round(full, 2), "rows": rows}
    emit(data, args.json, _text)
    return 0


def _text(data: dict[str, Any]) -> str:
    lines = [f"{'material':9} {'method':7} {'sat':4} {'error':>7} {'diffuse':>8} "
             f"{'PSNR hl':>8} {'PSNR rest':>9} {'hours':>6} {'speed-up':>8}"]
    for row in data["rows"]:
        lines.append(f"{row['material']:9} {row['method']:7} {'yes' if row['saturate'] else 'no':4} "
                     f"{row['relative_rms_error']:7.4f} {row['relative_rms_error_diffuse']:8.4f} "
                     f"{row['psnr_highlight_db']:8.1f} {row['psnr_rest_db']:9.1f} "
                     f"{row['hours']:6.2f} {data['hours_full'] / row['hours']:7.1f}:1")
    lines.append(f"full measurement: {data['hours_full']:.1f} h (170 pairs × 31 angles, "
                 "1 ms … 16 s exposure series)")
    return "\n".join(lines)
