"""Argument parsers the sub-commands share (each refuses bad text with a `CommandError`)."""
from __future__ import annotations

import math

from app.commands import CommandError

MIN_SIDE_PX, MAX_SIDE_PX = 8, 8192


def parse_resolution(text: str, option: str = "--resolution") -> tuple[int, int]:
    """``"1280x960"`` → (1280, 960); each side within 8 … 8192 pixels."""
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise CommandError(f"{option} {text!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    if not (MIN_SIDE_PX <= width <= MAX_SIDE_PX and MIN_SIDE_PX <= height <= MAX_SIDE_PX):
        raise CommandError(f"{option} {text!r}: width and height must be "
                           f"{MIN_SIDE_PX} … {MAX_SIDE_PX}")
    return width, height


def parse_degrees(text: str, option: str) -> list[float]:
    """``"0,90,180"`` (degrees) → radians; at least one finite angle."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CommandError(f"{option} {text!r}: expected degrees separated by commas") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise CommandError(f"{option} {text!r}: expected at least one finite angle")
    return [math.radians(v) for v in values]


def add_subcommands(subparsers, name: str, help: str):
    """Add command ``name`` whose sub-commands are required; the parsers to add them to
    (the chosen one is ``args.<name>_command``)."""
    parser = subparsers.add_parser(name, help=help)
    return parser.add_subparsers(dest=f"{name}_command", metavar="SUBCOMMAND", required=True,
                                 parser_class=type(parser))


def add_skip_damaged(parser) -> None:
    """``--skip-damaged``: leave out a session's missing or damaged frames."""
    parser.add_argument("--skip-damaged", action="store_true",
                        help="leave out frames that are missing from the store or damaged "
                             "(listed in the output) instead of refusing the session")


def finish_command(parser, func) -> None:
    """The last of a sub-command's options, ``--json`` (print the result as JSON), and the
    function ``func(args)`` it runs."""
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(func=func)
