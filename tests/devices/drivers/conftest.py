"""Fixtures for driver tests: emulated firmware on a real pseudo-terminal, drivers that close."""
from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from devices.errors import DeviceDisconnected
from devices.sim.emulators import Firmware, PtyEmulator
from tests.waiting import wait_until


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



@pytest.fixture
def connected(closing) -> Callable:
    """Connect a driver to its emulator (closed at the end of the test) and clear the
    emulator's transcript, so that the test sees only its own commands."""

    def connect(device, emulator: PtyEmulator):
        closing(device).connect()
        emulator.firmware.clear_transcript()
        return device

    return connect


@pytest.fixture
def pull_cable() -> Callable:
    """``pull_cable(emulator, status, sent=…, polled=…)``: pull the emulator's cable while
    ``status`` is pending — once the device has received ``sent`` (and, if given, ``polled``
    after it: the driver is waiting for the operation to end) — and return the error the
    status then fails with. The test plugs the cable back in (``emulator.start()``)."""

    def pull(emulator: PtyEmulator, status, *, sent: bytes,
             polled: bytes | None = None) -> DeviceDisconnected:
        def waiting() -> bool:
            commands = emulator.firmware.commands()
            if sent not in commands:
                return False
            return polled is None or polled in commands[commands.index(sent) + 1:]

        wait_until(waiting, what=f"the device receiving {sent!r}")
        assert not status.done, "the operation ended before the cable was pulled"
        emulator.disconnect()
        with pytest.raises(DeviceDisconnected) as caught:
            status.wait(1.0)
        return caught.value

    return pull
