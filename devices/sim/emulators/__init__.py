"""Emulated firmware of the studio's serial devices, served over real pseudo-terminals.

Each emulator is the device side of a driver in `devices.drivers`: GRBL 1.1 (turntable),
Thorlabs FW102C (filter wheel), VariSpec (liquid-crystal tunable filter). Tests run the drivers
against them; the URL ``pty-emulator://NAME`` makes a driver start one in-process, and
``python -m devices.sim.emulators NAME`` serves one standalone for any serial program.
"""
from __future__ import annotations

from typing import Any

from devices.sim.emulators.fw102c import FW102CFirmware
from devices.sim.emulators.grbl import GrblFirmware
from devices.sim.emulators.pty import DEVICE, HOST, Firmware, PtyEmulator, garble
from devices.sim.emulators.varispec import VariSpecFirmware

#: Emulator name (as in ``pty-emulator://NAME``) → firmware class.
FIRMWARE: dict[str, type[Firmware]] = {
    "grbl": GrblFirmware,
    "fw102c": FW102CFirmware,
    "varispec": VariSpecFirmware,
}


def create_firmware(name: str, **options: Any) -> Firmware:
    """A new firmware of emulator ``name``; `ValueError` names the known emulators."""
    try:
        cls = FIRMWARE[name]
    except KeyError:
        raise ValueError(f"unknown emulator {name!r}; expected one of "
                         f"{', '.join(sorted(FIRMWARE))}") from None
    return cls(**options)


__all__ = ["DEVICE", "FIRMWARE", "HOST", "FW102CFirmware", "Firmware", "GrblFirmware",
           "PtyEmulator", "VariSpecFirmware", "create_firmware", "garble"]
