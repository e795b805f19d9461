"""Serial transport shared by the drivers, and the plumbing every serial device needs.

`SerialPort` opens any pyserial URL (``/dev/ttyUSB0``, ``socket://host:port``, ``loop://``,
``rfc2217://…``) with ``serial.serial_for_url``, writes commands and reads replies up to a
terminator or a byte count before a `Deadline`. Failures become typed errors naming the port,
the command and what was received: pyserial errors, OS errors and end of file become
`DeviceDisconnected` (cable pulled), no complete reply by the deadline `DeviceTimeout`; parsers
raise `DeviceProtocolError` for garbled replies.

The pseudo URL ``pty-emulator://NAME`` (``grbl``, ``fw102c``, ``varispec``) starts that
emulator (`devices.sim.emulators`) on a fresh pseudo-terminal in this process and opens its
slave with pyserial; closing the port stops the emulator. A profile pointing at these URLs
runs the studio's real drivers against emulated firmware.

`SerialDevice` is the base of the serial drivers: it owns the port, runs one transaction at a
time, and finishes slow operations on worker threads that `close` joins.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import serial

from devices.base import BaseDevice
from devices.errors import (DeviceDisconnected, DeviceError, DeviceNotConnected,
                            DeviceProtocolError, DeviceTimeout)
from devices.status import Status

logger = logging.getLogger(__name__)

EMULATOR_SCHEME = "pty-emulator://"


@dataclass(frozen=True)
class Deadline:
    """A point in (monotonic) time by which a reply must have arrived."""

    timeout_s: float
    at: float

    @classmethod
    def after(cls, timeout_s: float) -> "Deadline":
        return cls(timeout_s, time.monotonic() + timeout_s)

    @property
    def expired(self) -> bool:
        return time.monotonic() >= self.at


class ReplyBuffer:
    """Bytes received but not consumed yet, taken out reply by reply (pure, no I/O).

    Chunks may split a reply anywhere; `pop_until` and `pop_exactly` return ``None`` until the
    reply is complete.
    """

    def __init__(self) -> None:
        self._data = bytearray()

    def __len__(self) -> int:
        return len(self._data)

    def feed(self, chunk: bytes) -> None:
        self._data += chunk

    def pop_until(self, terminator: bytes) -> bytes | None:
        """The bytes before the first ``terminator`` (which is consumed too), or ``None``."""
        end = self._data.find(terminator)
        if end < 0:
            return None
        reply = bytes(self._data[:end])
        del self._data[:end + len(terminator)]
        return reply

    def pop_exactly(self, count: int) -> bytes | None:
        if len(self._data) < count:
            return None
        reply = bytes(self._data[:count])
        del self._data[:count]
        return reply

    def peek(self) -> bytes:
        return bytes(self._data)

    def clear(self) -> bytes:
        data = bytes(self._data)
        self._data.clear()
        return data


def decode_ascii(raw: bytes, *, what: str, command: str | None = None) -> str:
    """``raw`` as text, or `DeviceProtocolError` if it is not printable 7-bit ASCII.

    Tabs, carriage returns and line feeds are allowed; any other control or 8-bit byte means
    line noise or a wrong baud rate.
    """
    if any(byte > 0x7E or (byte < 0x20 and byte not in b"\t\r\n") for byte in raw):
        raise DeviceProtocolError(f"{what} is not readable text (wrong baud rate or line noise?)",
                                  command=command, reply=raw)
    return raw.decode("ascii")


def located(error: DeviceError, port: str, command: str | None = None) -> DeviceError:
    """The same error with its port (and command, if it had none) filled in."""
    if error.port is not None and (error.command is not None or command is None):
        return error
    located_error = type(error)(error.message, port=error.port or port,
                                command=error.command if error.command is not None else command,
                                reply=error.reply)
    located_error.__cause__ = error.__cause__
    return located_error


def in_context(error: DeviceError, context: str) -> DeviceError:
    """The same error with ``context`` (e.g. "while moving to 30°") added to its message."""
    return type(error)(f"{error.message} {context}", port=error.port, command=error.command,
                       reply=error.reply)


def positive_setting(name: str, value: Any) -> float:
    """``value`` as a float > 0, or `ValueError` naming the setting."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"setting {name} must be a number, got {value!r}") from None
    if not math.isfinite(number) or number <= 0:
        raise ValueError(f"setting {name} must be > 0, got {value!r}")
    return number


def start_emulator(url: str):
    """Start the emulator a ``pty-emulator://NAME`` URL names; return the running `PtyEmulator`."""
    from devices.sim.emulators import PtyEmulator, create_firmware

    name = url[len(EMULATOR_SCHEME):].strip("/")
    return PtyEmulator(create_firmware(name)).start()


class SerialPort:
    """A pyserial port with reply framing, deadlines and typed errors.

    Parameters
    ----------
    url
        Any pyserial URL, or ``pty-emulator://NAME``.
    baudrate, bytesize, parity, stopbits
        Line settings (ignored by pseudo-terminals and sockets).
    timeout_s
        Default time allowed for a reply, and for a write to go out.
    read_slice_s
        Granularity of reads: how soon a read notices `close` or its deadline.
    """

    def __init__(self, url: str, *, baudrate: int = 9600, bytesize: int = 8, parity: str = "N",
                 stopbits: float = 1, timeout_s: float = 1.0, read_slice_s: float = 0.02):
        self.url = url
        self.baudrate, self.bytesize = baudrate, bytesize
        self.parity, self.stopbits = parity, stopbits
        self.timeout_s = timeout_s
        self.read_slice_s = read_slice_s
        self.emulator = None
        self._serial: serial.SerialBase | None = None
        self._buffer = ReplyBuffer()
        self._read_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._closing = False
        self._lost = False
        self._stale = False

    @property
    def is_open(self) -> bool:
        return self._serial is not None

    @property
    def device_path(self) -> str:
        """What was opened: the pseudo-terminal of an emulator URL, else the URL itself."""
        return self.emulator.port_path if self.emulator is not None else self.url

    def open(self) -> None:
        """Open the port (starting its emulator first for a ``pty-emulator://`` URL)."""
        if self._serial is not None:
            return
        if self.url.startswith(EMULATOR_SCHEME):
            self.emulator = start_emulator(self.url)
        try:
            self._serial = serial.serial_for_url(
                self.device_path, baudrate=self.baudrate, bytesize=self.bytesize,
                parity=self.parity, stopbits=self.stopbits, timeout=self.read_slice_s,
                write_timeout=self.timeout_s)
        except (serial.SerialException, OSError) as exc:
            self._stop_emulator()
            raise DeviceDisconnected(f"cannot open the serial port ({exc})", port=self.url) from exc
        except ValueError as exc:
            self._stop_emulator()
            raise ValueError(f"{self.url}: {exc}") from exc
        self._closing = self._lost = self._stale = False
        self._buffer.clear()
        logger.debug("%s: opened %s", self.url, self.device_path)

    def close(self) -> None:
        """Close the port; a read in progress on another thread ends within one read slice."""
        port = self._serial
        if port is None:
            return
        self._closing = True
        try:
            port.cancel_read()
        except (AttributeError, serial.SerialException, OSError):
            pass
        with self._read_lock, self._write_lock:
            self._serial = None
            try:
                port.close()
            except (serial.SerialException, OSError) as exc:
                logger.debug("%s: error while closing: %s", self.url, exc)
        self._stop_emulator()

    def _stop_emulator(self) -> None:
        if self.emulator is not None:
            self.emulator.stop()
            self.emulator = None

    # -- writing ------------------------------------------------------------------------
    def write(self, data: bytes, *, command: str) -> None:
        with self._write_lock:
            port = self._require_serial(command)
            logger.debug("%s ← %r", self.url, data)
            try:
                port.write(data)
            except serial.SerialTimeoutException as exc:
                self._stale = True
                raise DeviceTimeout(f"could not send within {self.timeout_s:g} s",
                                    port=self.url, command=command) from exc
            except (serial.SerialException, OSError) as exc:
                raise self._lose(exc, command) from exc

    # -- reading ------------------------------------------------------------------------
    def read_until(self, terminator: bytes, *, command: str,
                   deadline: Deadline | None = None) -> bytes:
        """The reply up to ``terminator`` (consumed, not returned)."""
        return self._await(lambda: self._buffer.pop_until(terminator), command, deadline)

    def read_exactly(self, count: int, *, command: str, deadline: Deadline | None = None) -> bytes:
        return self._await(lambda: self._buffer.pop_exactly(count), command, deadline)

    def drain(self, quiet_s: float = 0.0) -> bytes:
        """Discard pending input, waiting until the line has been quiet for ``quiet_s``."""
        discarded = bytearray(self._buffer.clear())
        while True:
            with self._read_lock:
                port = self._require_serial("drain")
                try:
                    port.reset_input_buffer()
                    time.sleep(quiet_s)
                    waiting = port.in_waiting
                    chunk = port.read(waiting) if waiting else b""
                except (serial.SerialException, OSError) as exc:
                    raise self._lose(exc, "drain") from exc
            discarded += chunk
            if not chunk or quiet_s <= 0:
                break
        self._stale = False
        if discarded:
            logger.debug("%s: discarded %r", self.url, bytes(discarded))
        return bytes(discarded)

    def mark_stale(self) -> None:
        """Input may hold late or garbled replies: `discard_stale_input` will drain it."""
        self._stale = True

    def discard_stale_input(self) -> None:
        if self._stale:
            self.drain(quiet_s=2 * self.read_slice_s)

    def _await(self, pop: Callable[[], bytes | None], command: str,
               deadline: Deadline | None) -> bytes:
        deadline = deadline or Deadline.after(self.timeout_s)
        while True:
            reply = pop()
            if reply is not None:
                return reply
            if deadline.expired:
                self._stale = True
                raise DeviceTimeout(f"no reply within {deadline.timeout_s:g} s", port=self.url,
                                    command=command, reply=self._buffer.peek() or None)
            self._read_some(command)

    def _read_some(self, command: str) -> None:
        with self._read_lock:
            port = self._require_serial(command)
            try:
                chunk = port.read(1)
                if chunk and port.in_waiting:
                    chunk += port.read(port.in_waiting)
            except (serial.SerialException, OSError) as exc:
                if self._closing:
                    raise DeviceNotConnected("the port was closed while waiting for a reply",
                                             port=self.url, command=command) from exc
                raise self._lose(exc, command) from exc
        if chunk:
            logger.debug("%s → %r", self.url, chunk)
            self._buffer.feed(chunk)

    def _require_serial(self, command: str) -> serial.SerialBase:
        if self._closing or self._serial is None:
            raise DeviceNotConnected("the port is closed", port=self.url, command=command)
        if self._lost:
            raise DeviceDisconnected("the connection was lost earlier; reconnect the device",
                                     port=self.url, command=command)
        return self._serial

    def _lose(self, exc: BaseException, command: str) -> DeviceDisconnected:
        self._lost = True
        return DeviceDisconnected(f"connection lost ({exc})", port=self.url, command=command,
                                  reply=self._buffer.peek() or None)


class SerialDevice(BaseDevice):
    """Base of the serial drivers: a `SerialPort`, one transaction at a time, worker threads.

    Subclasses implement `_handshake` (identify and initialise after the port opened) and may
    implement `_abort_operations` (bring the device to a safe state before the port closes).
    """

    def __init__(self, url: str = "", *, baudrate: int, timeout_s: float, **settings: Any):
        super().__init__(url, baudrate=baudrate, timeout_s=timeout_s, **settings)
        self.baudrate = int(baudrate)
        self.timeout_s = positive_setting("timeout_s", timeout_s)
        self._port: SerialPort | None = None
        self._io_lock = threading.Lock()
        self._workers: list[threading.Thread] = []
        self._closing = threading.Event()

    @property
    def port(self) -> SerialPort | None:
        """The open port (``None`` when closed)."""
        return self._port

    def _open(self) -> None:
        self._closing.clear()
        port = SerialPort(self.url, baudrate=self.baudrate, timeout_s=self.timeout_s)
        port.open()
        self._port = port
        try:
            with self._transaction("drain") as opened:
                opened.drain()
            self._handshake()
        except BaseException:
            self._shutdown()
            raise

    def _close(self) -> None:
        self._closing.set()
        try:
            self._abort_operations()
        except DeviceError as exc:
            logger.warning("%s: could not stop cleanly before closing: %s", self.url, exc)
        self._shutdown()

    def _handshake(self) -> None:  # pragma: no cover - overridden
        pass

    def _abort_operations(self) -> None:
        pass

    def _shutdown(self) -> None:
        self._closing.set()
        port, self._port = self._port, None
        if port is not None:
            port.close()
        current = threading.current_thread()
        for worker in self._workers:
            if worker is not current:
                worker.join(timeout=5.0)
                if worker.is_alive():
                    logger.error("%s: worker %s did not stop", self.url, worker.name)
        self._workers = [w for w in self._workers if w.is_alive()]

    @contextmanager
    def _transaction(self, command: str, *, wait_s: float | None = None) -> Iterator[SerialPort]:
        """Exclusive use of the port for one command and its reply.

        Errors leave with this device's port filled in; a protocol error marks the input stale
        so the next transaction starts from a clean line.
        """
        port = self._port
        if port is None:
            raise DeviceNotConnected(f"{self.plugin_name} is not connected", port=self.url,
                                     command=command)
        wait_s = self.timeout_s if wait_s is None else wait_s
        if not self._io_lock.acquire(timeout=wait_s):
            raise DeviceTimeout(f"port busy with another operation for {wait_s:g} s",
                                port=self.url, command=command)
        try:
            port.discard_stale_input()
            yield port
        except DeviceProtocolError as exc:
            port.mark_stale()
            raise located(exc, self.url, command) from exc.__cause__
        except DeviceError as exc:
            raise located(exc, self.url, command) from exc.__cause__
        finally:
            self._io_lock.release()

    def _start_worker(self, status: Status, work: Callable[[], None]) -> Status:
        """Run ``work`` on a worker thread; its return finishes ``status``, its error fails it."""
        def run() -> None:
            try:
                work()
            except DeviceError as exc:
                status.set_exception(exc)
            except Exception as exc:  # a bug must still reach whoever waits on the status
                logger.exception("%s: %s failed", self.url, status.description)
                status.set_exception(exc)
            else:
                status.set_finished()

        worker = threading.Thread(target=run, daemon=True,
                                  name=f"{self.plugin_name}: {status.description}")
        self._workers = [w for w in self._workers if w.is_alive()] + [worker]
        worker.start()
        return status
