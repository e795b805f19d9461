"""Serve one emulator standalone: ``python -m devices.sim.emulators grbl [--link PATH]``.

Prints the pseudo-terminal path to open (with pyserial, a terminal program or the studio) and
serves until Ctrl-C.
"""
from __future__ import annotations

import argparse
import logging
import signal
import threading

from devices.sim.emulators import FIRMWARE, PtyEmulator, create_firmware


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m devices.sim.emulators",
                                     description="Serve emulated device firmware on a pty.")
    parser.add_argument("name", choices=sorted(FIRMWARE), help="which device to emulate")
    parser.add_argument("--link", help="also make this path a symlink to the pseudo-terminal")
    parser.add_argument("-v", "--verbose", action="store_true", help="log the traffic")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING)
    # Ctrl-C (SIGINT) stops it even when started from a shell or program that ignores SIGINT
    # for its children (a background job): Python installs no handler for an ignored signal
    signal.signal(signal.SIGINT, signal.default_int_handler)
    with PtyEmulator(create_firmware(args.name), link_path=args.link) as emulator:
        try:                              # Ctrl-C from the moment the path is out
            print(emulator.port_path, flush=True)
            threading.Event().wait()
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
