"""``ltstudio`` command line: the GUI by default, headless sub-commands otherwise."""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from pathlib import Path

from app import __version__
from app.commands import COMMAND_MODULES, CommandError
from processing.io.files import one_line


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, like every other bad-input path
        self.exit(2, f"{self.prog}: error: {message}\n")


def file_errors() -> tuple[type[Exception], ...]:
    """The typed errors of the studio's file readers and of the atomic writer.

    Each message is one line naming the file and what is wrong; a command that does not turn
    one into a `CommandError` itself still exits 2 with it. (Imported on first use: the error
    path need not slow down every start.)
    """
    from devices.errors import ProfileError
    from processing.calibration.errors import CalibrationError
    from processing.io.atomic import WriteError
    from processing.rig.description import RigError
    from processing.rig.shapes import ShapeError
    from processing.spacetime.params import DetectionError
    from processing.waves.actuators import ActuatorProfileError
    from processing.waves.presets import PresetError

    return (CalibrationError, ShapeError, DetectionError, ActuatorProfileError, PresetError,
            ProfileError, RigError, WriteError)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ltstudio", description="Light Transport Studio")
    parser.add_argument("--version", action="version", version=f"ltstudio {__version__}")
    parser.add_argument("--profile", dest="gui_profile", metavar="FILE", type=Path,
                        help="device profile (TOML); default: the virtual rig")
    parser.add_argument("--screenshot", metavar="FILE.png", type=Path,
                        help="open the studio, wait until idle, save a PNG of the window, exit")
    parser.add_argument("--tab", type=int, default=None, metavar="N",
                        help="tab to show first (0-based)")
    parser.add_argument("--log-level", default="INFO",
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.command is None:
            from app.gui import run_gui  # Qt is imported only for the GUI
            return run_gui(profile_path=args.gui_profile, screenshot=args.screenshot,
                           tab=args.tab)
        return int(args.func(args) or 0)
    except CommandError as exc:
        sys.stderr.write(f"ltstudio: error: {one_line(exc)}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("ltstudio: interrupted\n")
        return 130
    except BrokenPipeError:  # output piped into `head` and the like: not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Exception as exc:     # a file refused by its reader: exit 2, never a traceback
        if not isinstance(exc, file_errors()):
            raise
        sys.stderr.write(f"ltstudio: error: {one_line(exc)}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
