"""``ltstudio session import FILES…|FOLDER --out SESSION``: a session from an image sequence.

The images (16-bit TIFF, PNG, JPEG, camera RAW) become the frames of an ordinary, complete
session (`processing.io.image_import`): the viewer, ``detect`` and ``reconstruct`` open it like
a recorded one. Everything is checked before anything is written; a failed import leaves no
session folder.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.commands import CommandError, emit
from app.commands._arguments import finish_command


def add_import_parser(sub) -> None:
    """The ``session import`` sub-command."""
    from processing.io.image_import import CHANNELS

    parser = sub.add_parser("import", help="make a session from an image sequence (TIFF, PNG, "
                                           "JPEG, RAW) recorded on another bench")
    parser.add_argument("inputs", type=Path, nargs="+", metavar="FILES…|FOLDER",
                        help="image files, or one folder of them (natural name order)")
    parser.add_argument("--out", type=Path, required=True, metavar="SESSION",
                        help="the new session folder (must not exist)")
    counts = parser.add_argument_group("sweeps (when the sidecar does not give them)")
    counts.add_argument("--sheets", type=int, default=None, metavar="N",
                        help="frames per sweep: frame i is sheet i mod N of sweep i // N")
    counts.add_argument("--angles", default=None, metavar="DEG,…",
                        help="turntable angle of each sweep (degrees); the frames are split "
                             "evenly")
    parser.add_argument("--sidecar", type=Path, default=None, metavar="FILE.csv",
                        help="CSV with a header row and the columns file, and optionally "
                             "sheet, angle_deg, exposure_s; sets the frame order")
    parser.add_argument("--channel", choices=CHANNELS, default="gray",
                        help="channel of colour images (gray: luminance; default)")
    finish_command(parser, session_import)


def _angles(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CommandError(f"--angles {text!r}: expected degrees separated by commas") from None


def session_import(args: argparse.Namespace) -> int:
    from processing.io.image_import import ImageImportError, import_images

    try:
        result = import_images(args.inputs, args.out, sheets=args.sheets,
                               angles_deg=_angles(args.angles), sidecar=args.sidecar,
                               channel=args.channel)
    except ImageImportError as exc:
        raise CommandError(str(exc)) from None
    data: dict[str, Any] = {
        "session": str(result.session), "frames": result.frames, "shape": list(result.shape),
        "dtype": result.dtype, "sweeps": result.sweeps, "sheets": result.sheet_count,
        "angles_deg": result.angles_deg, "source": result.source, "channel": args.channel,
        "seconds": result.seconds}
    emit(data, args.json, _text)
    return 0


def _text(data: dict[str, Any]) -> str:
    height, width = data["shape"]
    angles = ", ".join(f"{a:g}°" for a in data["angles_deg"])
    return (f"{data['session']}: {data['frames']} frames of {width}×{height} {data['dtype']} "
            f"from {data['source']}\n"
            f"{data['sweeps']} sweep(s) of up to {data['sheets']} sheets at {angles}")
