"""Emulated serial firmware served over a real pseudo-terminal.

A `Firmware` is the device's side of a serial protocol: it consumes the bytes a driver sends and
produces the reply bytes, driven by an explicit clock so that time-dependent behaviour (motion,
settling) can be unit-tested without sleeping. A `PtyEmulator` serves one firmware on a fresh
pseudo-terminal (``os.openpty``): the driver opens `PtyEmulator.port_path` with pyserial exactly
as it would open ``/dev/ttyUSB0``, and the emulator answers from a thread on the master side.

Fault injection for tests: ``mute`` (the firmware keeps working but nothing is sent back, so the
driver times out), ``garble`` (replies keep their framing bytes but everything else is line
noise), `PtyEmulator.disconnect` (the master is closed mid-operation: a pulled cable).

Example
-------
>>> from devices.sim.emulators.fw102c import FW102CFirmware
>>> with PtyEmulator(FW102CFirmware()) as emulator:          # doctest: +SKIP
...     serial.Serial(emulator.port_path, 115200)
"""
from __future__ import annotations

import logging
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar

logger = logging.getLogger(__name__)

HOST = "host"      # transcript direction: bytes the driver sent
DEVICE = "device"  # transcript direction: bytes the emulator sent back


def garble(data: bytes, framing: bytes) -> bytes:
    """Line noise that keeps the framing: every byte not in ``framing`` gets its top bit set.

    The driver still reads a complete reply (terminators and prompts survive) but cannot make
    sense of it, which is what a wrong baud rate or a noisy cable looks like once framed.
    """
    return bytes(byte if byte in framing else byte | 0x80 for byte in data)


class Firmware:
    """Base of emulated firmware: bytes in, bytes out, with a transcript of the exchange.

    Subclasses implement `receive` (and `tick` for delayed replies). The runner calls
    `exchange` from its thread; tests may call it directly with their own clock values.
    """

    name: ClassVar[str] = ""
    #: Bytes that `garble` leaves intact (terminators, prompts).
    framing: ClassVar[bytes] = b"\r\n"

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._transcript: list[tuple[str, bytes]] = []
        self._unsolicited = bytearray()

    # -- protocol, overridden by each firmware -------------------------------------------
    def power_on(self, now: float) -> bytes:
        """Reset to power-up state; return what the device prints when switched on."""
        return b""

    def replug(self, now: float) -> bytes:
        """The cable is plugged back in after a disconnect; return what the device prints.

        Devices with their own power supply keep their state (the default); a USB-powered
        controller overrides this with a power cycle.
        """
        return b""

    def receive(self, data: bytes, now: float) -> bytes:
        """Consume bytes from the host; return the replies due at once."""
        raise NotImplementedError

    def tick(self, now: float) -> bytes:
        """Return replies that became due by ``now`` (end of a move, of a settle time)."""
        return b""

    # -- used by the runner and the tests -------------------------------------------------
    def exchange(self, data: bytes, now: float) -> bytes:
        """Process ``data`` (may be empty) and everything due by ``now``; return the output."""
        with self._lock:
            out = bytes(self._unsolicited)
            self._unsolicited.clear()
            if data:
                out += self.receive(data, now)
            return out + self.tick(now)

    def emit(self, data: bytes) -> None:
        """Queue unsolicited output (an alarm), sent with the next exchange."""
        with self._lock:
            self._unsolicited += data

    def record(self, direction: str, data: bytes) -> None:
        """Add one entry to the transcript: a complete host command, or a chunk of output."""
        with self._lock:
            self._transcript.append((direction, bytes(data)))

    def transcript(self) -> list[tuple[str, bytes]]:
        """(direction, bytes) entries in the order they happened: `HOST` or `DEVICE`."""
        with self._lock:
            return list(self._transcript)

    def commands(self) -> list[bytes]:
        """The complete commands the host sent, each with its exact terminator."""
        return [data for direction, data in self.transcript() if direction == HOST]

    def replies(self) -> bytes:
        """Everything the emulator sent back, concatenated."""
        return b"".join(data for direction, data in self.transcript() if direction == DEVICE)

    def clear_transcript(self) -> None:
        with self._lock:
            self._transcript.clear()


class PtyEmulator:
    """Serve a `Firmware` on a fresh pseudo-terminal from a daemon thread.

    Parameters
    ----------
    firmware
        The emulated device.
    link_path
        Optional stable path kept pointing at the current slave (like socat's ``link=``) while
        the emulator runs, so a driver can reconnect to the same URL after `start` is called
        again following a `disconnect`. It is removed while the emulator is stopped.
    tick_s
        How often delayed replies are checked for (the emulator's time resolution).
    clock
        Monotonic clock in seconds handed to the firmware.
    """

    def __init__(self, firmware: Firmware, *, link_path: str | os.PathLike | None = None,
                 tick_s: float = 0.005, clock: Callable[[], float] = time.monotonic):
        self.firmware = firmware
        self.mute = False
        self.garble = False
        self._link_path = Path(link_path) if link_path is not None else None
        self._tick_s = tick_s
        self._clock = clock
        self._master: int | None = None
        self._slave: int | None = None
        self._wake: tuple[int, int] | None = None
        self._slave_path: str | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._powered = False

    @property
    def running(self) -> bool:
        return self._thread is not None

    @property
    def slave_path(self) -> str:
        """The ``/dev/pts/N`` path of the current pseudo-terminal."""
        if self._slave_path is None:
            raise RuntimeError(f"{self.firmware.name} emulator is not running")
        return self._slave_path

    @property
    def port_path(self) -> str:
        """The path a driver should open: the stable link if there is one, else the slave."""
        self.slave_path  # noqa: B018 - raises when not running
        return str(self._link_path) if self._link_path is not None else self.slave_path

    def start(self) -> "PtyEmulator":
        """Open a new pseudo-terminal and serve the firmware on it. Idempotent.

        The first start powers the firmware on; a start after `disconnect` or `stop` plugs
        the cable back in (`Firmware.replug`).
        """
        if self._thread is not None:
            return self
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing, 8-bit clean: a plain serial line
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._slave_path = os.ttyname(slave)
        self._wake = os.pipe()
        self._update_link()
        self._stop.clear()
        now = self._clock()
        self._send(self.firmware.replug(now) if self._powered else self.firmware.power_on(now))
        self._powered = True
        self._thread = threading.Thread(target=self._serve, daemon=True,
                                        name=f"pty-emulator-{self.firmware.name}")
        self._thread.start()
        logger.debug("%s emulator serving on %s", self.firmware.name, self.port_path)
        return self

    def stop(self) -> None:
        """Stop serving and close the pseudo-terminal. Idempotent."""
        self._shutdown("stopped")

    def disconnect(self) -> None:
        """Close the master side now, as if the cable were pulled; `start` plugs it back in."""
        self._shutdown("disconnected (cable pulled)")

    def __enter__(self) -> "PtyEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _update_link(self) -> None:
        if self._link_path is None:
            return
        temporary = self._link_path.with_name(self._link_path.name + ".new")
        temporary.unlink(missing_ok=True)
        os.symlink(self.slave_path, temporary)
        os.replace(temporary, self._link_path)

    def _shutdown(self, reason: str) -> None:
        if self._thread is None:
            return
        self._stop.set()
        os.write(self._wake[1], b"x")
        self._thread.join()
        self._thread = None
        for fd in (self._master, self._slave, *self._wake):
            os.close(fd)
        self._master = self._slave = self._wake = None
        if self._link_path is not None:  # like /dev/ttyUSB0 when the device is unplugged
            self._link_path.unlink(missing_ok=True)
        log = logger.info if reason.startswith("disconnected") else logger.debug
        log("%s emulator on %s %s", self.firmware.name, self._slave_path, reason)
        self._slave_path = None

    def _serve(self) -> None:
        master, wake = self._master, self._wake[0]
        while not self._stop.is_set():
            readable, _, _ = select.select([master, wake], [], [], self._tick_s)
            data = self._read_master() if master in readable else b""
            self._send(self.firmware.exchange(data, self._clock()))

    def _read_master(self) -> bytes:
        try:
            return os.read(self._master, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:  # EIO: no slave open; cannot happen while we hold the slave fd
            logger.debug("%s emulator: read failed: %s", self.firmware.name, exc)
            time.sleep(self._tick_s)
            return b""

    def _send(self, data: bytes) -> None:
        if not data or self.mute:
            return
        if self.garble:
            data = garble(data, self.firmware.framing)
        self.firmware.record(DEVICE, data)
        view = memoryview(data)
        while view:
            try:
                written = os.write(self._master, view)
            except BlockingIOError:  # nobody reads the slave and its buffer is full: drop
                logger.warning("%s emulator: output buffer full, dropped %d bytes",
                               self.firmware.name, len(view))
                return
            view = view[written:]
