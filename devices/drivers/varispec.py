"""VariSpec liquid-crystal tunable filter (CRi / PerkinElmer) as a `TunableFilter`.

Protocol (9600 8N1): every byte is echoed; commands end in ``\\r``; a query answers one line
ending in ``\\r`` after the echo. ``V?`` answers ``V <revision> <min_nm> <max_nm> <serial>``,
``I1`` initialises, ``W 550.000`` tunes, ``W?`` answers ``W 550.000`` — or ``W*`` when the last
tune was refused (out of range or not initialised). The single byte ``!`` answers ``!>`` when
the filter is ready and ``!<`` while it settles. (`devices.sim.emulators.varispec` emulates
exactly this.)

Connecting reads the version and range, initialises with ``I1`` and waits until ready.
`VariSpecFilter.set_wavelength` returns a `Status` finished when ``!`` reports ready and
``W?`` confirms the wavelength. The parsers are pure functions.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from devices.drivers.port import Deadline, SerialDevice, SerialPort, decode_ascii, positive_setting
from devices.errors import DeviceProtocolError, DeviceTimeout
from devices.status import Status

BUSY_QUERY = b"!"
_NUMBER = re.compile(r"[0-9]+(?:\.[0-9]+)?")


@dataclass(frozen=True)
class VariSpecVersion:
    """What ``V?`` tells: firmware revision, tuning range, serial number."""

    revision: str
    min_nm: float
    max_nm: float
    serial_number: str


def _fields(line: bytes | str, command: str) -> list[str]:
    text = decode_ascii(line, what="VariSpec reply", command=command) \
        if isinstance(line, bytes) else line
    return text.strip().split()


def _number(text: str) -> float | None:
    return float(text) if _NUMBER.fullmatch(text) else None


def parse_varispec_version(line: bytes | str) -> VariSpecVersion:
    """Parse the answer to ``V?``, e.g. ``V 1.33 400 720 51034``."""
    fields = _fields(line, "V?")
    if len(fields) != 5 or fields[0] != "V":
        raise DeviceProtocolError("expected 'V <revision> <min_nm> <max_nm> <serial>'",
                                  command="V?", reply=line)
    low, high = _number(fields[2]), _number(fields[3])
    if low is None or high is None or not 0 < low < high:
        raise DeviceProtocolError("VariSpec reported an invalid wavelength range",
                                  command="V?", reply=line)
    return VariSpecVersion(fields[1], low, high, fields[4])


def parse_varispec_wavelength(line: bytes | str) -> float | None:
    """Parse the answer to ``W?``: the wavelength in nm, or ``None`` for ``W*`` (refused)."""
    fields = _fields(line, "W?")
    if fields == ["W*"]:
        return None
    value = _number(fields[1]) if len(fields) == 2 and fields[0] == "W" else None
    if value is None:
        raise DeviceProtocolError("expected 'W <nm>' or 'W*'", command="W?", reply=line)
    return value


def parse_varispec_ready(reply: bytes) -> bool:
    """Parse the two bytes answering ``!``: ``!>`` ready (True), ``!<`` busy (False)."""
    if reply == b"!>":
        return True
    if reply == b"!<":
        return False
    raise DeviceProtocolError("expected '!>' (ready) or '!<' (busy)", command="!", reply=reply)


class VariSpecFilter(SerialDevice):
    """`TunableFilter` on a VariSpec LCTF.

    Settings: ``baudrate`` (9600), ``timeout_s`` (reply timeout, 1.0), ``init_timeout_s``
    (``I1`` until ready, 10), ``settle_timeout_s`` (tune until ready, 2),
    ``poll_interval_s`` (between ``!`` queries, 0.01).
    """

    plugin_name = "varispec-lctf"
    kind = "tunable_filter"

    def __init__(self, url: str = "", *, baudrate: int = 9600, timeout_s: float = 1.0,
                 init_timeout_s: float = 10.0, settle_timeout_s: float = 2.0,
                 poll_interval_s: float = 0.01):
        super().__init__(url, baudrate=baudrate, timeout_s=timeout_s,
                         init_timeout_s=init_timeout_s, settle_timeout_s=settle_timeout_s,
                         poll_interval_s=poll_interval_s)
        self.init_timeout_s = positive_setting("init_timeout_s", init_timeout_s)
        self.settle_timeout_s = positive_setting("settle_timeout_s", settle_timeout_s)
        self.poll_interval_s = positive_setting("poll_interval_s", poll_interval_s)
        self.version: VariSpecVersion | None = None
        self._wavelength_nm: float | None = None

    # -- connection ---------------------------------------------------------------------
    def _handshake(self) -> None:
        with self._transaction("V?") as port:
            self.version = parse_varispec_version(self._command(port, "V?", answer=True))
            self._command(port, "I1")
            self._wait_ready(port, "I1", Deadline.after(self.init_timeout_s))
            self._wavelength_nm = parse_varispec_wavelength(self._command(port, "W?", answer=True))

    # -- raw protocol -------------------------------------------------------------------
    def send_command(self, command: str, *, answer: bool = False) -> str | None:
        """Send one command (without ``\\r``); return its answer line if ``answer``."""
        if not command.isascii() or "\r" in command or "\n" in command:
            raise ValueError(f"a VariSpec command must be ASCII without line ends, got {command!r}")
        with self._transaction(command) as port:
            return self._command(port, command, answer=answer)

    def _command(self, port: SerialPort, command: str, *, answer: bool = False) -> str | None:
        deadline = Deadline.after(self.timeout_s)
        port.write(command.encode("ascii") + b"\r", command=command)
        echo = port.read_until(b"\r", command=command, deadline=deadline)
        if echo != command.encode("ascii"):
            raise DeviceProtocolError("the filter echoed something else than the command",
                                      command=command, reply=echo)
        if not answer:
            return None
        line = port.read_until(b"\r", command=command, deadline=deadline)
        return decode_ascii(line, what="VariSpec reply", command=command)

    def _is_ready(self, port: SerialPort) -> bool:
        port.write(BUSY_QUERY, command="!")
        return parse_varispec_ready(port.read_exactly(2, command="!"))

    def _wait_ready(self, port: SerialPort, command: str, deadline: Deadline) -> None:
        while not self._is_ready(port):
            if deadline.expired:
                raise DeviceTimeout(f"still busy {deadline.timeout_s:g} s after the command",
                                    command=command)
            self._closing.wait(self.poll_interval_s)

    # -- TunableFilter ------------------------------------------------------------------
    @property
    def wavelength_nm(self) -> float:
        """Wavelength confirmed by ``W?`` at connect or after the last tune (NaN if refused)."""
        self._require_connected("wavelength_nm")
        return math.nan if self._wavelength_nm is None else self._wavelength_nm

    @property
    def wavelength_range_nm(self) -> tuple[float, float]:
        self._require_connected("wavelength_range_nm")
        return self.version.min_nm, self.version.max_nm

    def set_wavelength(self, wavelength_nm: float) -> Status:
        """Tune; the status finishes when the filter is ready and ``W?`` confirms the value."""
        self._require_connected("set_wavelength")
        low, high = self.wavelength_range_nm
        if not (math.isfinite(wavelength_nm) and low <= wavelength_nm <= high):
            raise ValueError(f"wavelength_nm must lie in {low:g}–{high:g} nm, "
                             f"got {wavelength_nm!r}")
        command = f"W {wavelength_nm:.3f}"

        def tune() -> None:
            wait_s = self.settle_timeout_s + 3 * self.timeout_s
            with self._transaction(command, wait_s=wait_s) as port:
                self._command(port, command)
                self._wait_ready(port, command, Deadline.after(self.settle_timeout_s))
                reply = self._command(port, "W?", answer=True)
            self._wavelength_nm = parse_varispec_wavelength(reply)
            if self._wavelength_nm is None:
                raise DeviceProtocolError("the filter refused the wavelength (W? answers W*: "
                                          "out of its range or not initialised)",
                                          port=self.url, command=command, reply=reply)
            if abs(self._wavelength_nm - round(wavelength_nm, 3)) > 0.0015:
                raise DeviceProtocolError("the filter tuned to another wavelength",
                                          port=self.url, command=command, reply=reply)

        return self._start_worker(Status(f"tune to {wavelength_nm:.3f} nm"), tune)

    # -- state --------------------------------------------------------------------------
    def identify(self) -> str:
        self._require_connected("identify")
        v = self.version
        return (f"VariSpec LCTF s/n {v.serial_number}, firmware {v.revision}, "
                f"{v.min_nm:g}–{v.max_nm:g} nm")

    def state(self) -> dict[str, Any]:
        self._require_connected("state")
        with self._transaction("W?") as port:
            self._wavelength_nm = parse_varispec_wavelength(self._command(port, "W?", answer=True))
            ready = self._is_ready(port)
        return {"connected": True, "wavelength_nm": self._wavelength_nm, "ready": ready,
                "range_nm": list(self.wavelength_range_nm)}

    def self_test(self) -> dict[str, Any]:
        """Identify, query, tune 10 nm away (inside the range) and back."""
        identity = self.identify()
        before = self.state()
        low, high = self.wavelength_range_nm
        start = before["wavelength_nm"]
        start = (low + high) / 2 if start is None else start
        other = start + 10.0 if start + 10.0 <= high else start - 10.0
        timeout = self.settle_timeout_s + 4 * self.timeout_s
        for wavelength in (other, start):
            self.set_wavelength(wavelength).wait(timeout)
        return {"identify": identity, "state": before, "test_wavelengths_nm": [other, start]}
