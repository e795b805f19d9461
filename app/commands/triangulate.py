"""``ltstudio triangulate --calibration CALIB.npz --points FILE.csv``: u, v, t → x, y, z."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from app.commands import CommandError, emit
from app.commands._arguments import finish_command
from processing.calibration.errors import CalibrationError


def register(subparsers) -> None:
    parser = subparsers.add_parser("triangulate", help="3D points of pixels (u, v) on sheets t")
    parser.add_argument("--calibration", type=Path, required=True, metavar="CALIB.npz")
    parser.add_argument("--points", type=Path, required=True, metavar="FILE.csv",
                        help="CSV rows u, v, t (a header line is allowed)")
    finish_command(parser, triangulate_command)


def read_points_csv(path: Path) -> np.ndarray:
    """``(N, 3)`` u, v, t from a CSV file (comma or whitespace separated, optional header)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise CommandError(f"{path}: cannot read: {exc}") from None
    rows = []
    for number, line in enumerate(lines, 1):
        text = line.split("#")[0].strip()
        if not text:
            continue
        fields = [f for f in text.replace(",", " ").split()]
        try:
            values = [float(f) for f in fields]
        except ValueError:
            if not rows and number == 1:
                continue   # header
            raise CommandError(f"{path}:{number}: expected numbers u, v, t, got {line!r}") \
                from None
        if len(values) != 3:
            raise CommandError(f"{path}:{number}: expected 3 values u, v, t, got {len(values)}")
        rows.append(values)
    if not rows:
        raise CommandError(f"{path}: no u, v, t rows")
    return np.asarray(rows, dtype=np.float64)


def triangulate_command(args: argparse.Namespace) -> int:
    from processing.calibration.calibration_file import load_calibration
    from processing.calibration.triangulation import triangulate

    points_in = read_points_csv(args.points)
    try:
        calibration = load_calibration(args.calibration)
        xyz = triangulate(calibration.rays, calibration.sheets, points_in[:, 0],
                          points_in[:, 1], points_in[:, 2],
                          volume=calibration.volume_bounds_mm)
    except CalibrationError as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        rows = [[None if not math.isfinite(c) else float(c) for c in row] for row in xyz]
        emit({"columns": ["x", "y", "z"], "units": "mm", "points": rows,
              "valid": int(np.isfinite(xyz).all(axis=1).sum()), "count": len(xyz)}, True, str)
    else:
        out = sys.stdout
        out.write("x,y,z\n")
        for row in xyz:
            out.write(",".join("nan" if not math.isfinite(c) else f"{c:.6f}" for c in row) + "\n")
        out.flush()
    return 0
