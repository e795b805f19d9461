"""Fixtures for driver tests: emulated firmware on a real pseudo-terminal, drivers that close."""
from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from devices.sim.emulators import Firmware, PtyEmulator


@pytest.fixture
def serve(tmp_path) -> Iterator[Callable[[Firmware], PtyEmulator]]:
    """Start a `PtyEmulator` for a firmware; its ``port_path`` is a stable symlink in tmp_path."""
    emulators: list[PtyEmulator] = []

    def start(firmware: Firmware) -> PtyEmulator:
        emulator = PtyEmulator(firmware, link_path=tmp_path / f"tty{firmware.name}{len(emulators)}")
        emulators.append(emulator.start())
        return emulator

    yield start
    for emulator in emulators:
        emulator.stop()


@pytest.fixture
def closing() -> Iterator[Callable]:
    """Register devices to close at the end of the test (joins their worker threads)."""
    devices = []

    def register(device):
        devices.append(device)
        return device

    yield register
    for device in reversed(devices):
        device.close()

