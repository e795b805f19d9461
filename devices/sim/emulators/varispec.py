"""Emulated CRi / PerkinElmer VariSpec liquid-crystal tunable filter (LCTF).

Protocol (9600 8N1). Every byte the host sends is echoed at once; a command ends in ``\\r``.
Queries answer one line ending in ``\\r`` after the echo; other commands answer only the echo.
The exact bytes::

    host: b"V?\\r"         filter: b"V?\\r" b"V 1.33 400 720 51034\\r"
                           (prefix, firmware revision, shortest and longest wavelength in nm,
                            serial number — the order Micro-Manager's VarispecLCTF adapter reads)
    host: b"I1\\r"         filter: b"I1\\r"               (initialise; busy for init_time_s)
    host: b"W 550.000\\r"  filter: b"W 550.000\\r"        (tune; busy for settle_time_s)
    host: b"W?\\r"         filter: b"W?\\r" b"W 550.000\\r"
    host: b"!"             filter: b"!>" ready   or   b"!<" busy   (single byte, no terminator)

A tune outside the range (or before ``I1``, or with an unreadable number) is not executed: the
filter keeps no valid wavelength and ``W?`` answers ``W*`` until the next valid tune. Unknown
commands are echoed and ignored.
"""
from __future__ import annotations

import re

from devices.sim.emulators.pty import HOST, Firmware

BUSY_QUERY = 0x21  # "!"
_TUNE = re.compile(r"W ?([+-]?(?:\d+\.?\d*|\.\d+))")


class VariSpecFirmware(Firmware):
    """The VariSpec's serial protocol with liquid crystals that take time to settle.

    Parameters
    ----------
    range_nm
        Tuning range reported by ``V?``.
    accepted_range_nm
        Range the liquid crystals actually accept (default: ``range_nm``). Fault injection: a
        filter whose stored range is wrong answers ``W*`` to a tune the driver thought valid.
    settle_time_s, init_time_s
        How long ``!`` answers busy after a tune / after ``I1``.
    """

    name = "varispec"
    framing = b"\r"

    def __init__(self, *, range_nm: tuple[float, float] = (400.0, 720.0),
                 accepted_range_nm: tuple[float, float] | None = None,
                 serial_number: str = "51034", revision: str = "1.33",
                 settle_time_s: float = 0.05, init_time_s: float = 0.3):
        super().__init__()
        self.range_nm = (float(range_nm[0]), float(range_nm[1]))
        self.accepted_range_nm = accepted_range_nm or self.range_nm
        self.serial_number = serial_number
        self.revision = revision
        self.settle_time_s = settle_time_s
        self.init_time_s = init_time_s
        self.initialised = False
        self.wavelength_nm: float | None = None
        self._busy_until = 0.0
        self._line = bytearray()

    def power_on(self, now: float) -> bytes:
        with self._lock:
            self.initialised, self.wavelength_nm, self._busy_until = False, None, 0.0
            self._line.clear()
            return b""

    def busy(self, now: float) -> bool:
        return now < self._busy_until

    def receive(self, data: bytes, now: float) -> bytes:
        out = bytearray()
        for byte in data:
            if byte == BUSY_QUERY and not self._line:
                self.record(HOST, b"!")
                out += b"!<" if self.busy(now) else b"!>"
                continue
            out.append(byte)  # echo
            if byte == 0x0D:
                raw = bytes(self._line) + b"\r"
                self._line.clear()
                self.record(HOST, raw)
                out += self._execute(raw[:-1].decode("ascii", "replace"), now)
            else:
                self._line.append(byte)
        return bytes(out)

    def _execute(self, text: str, now: float) -> bytes:
        if text == "V?":
            low, high = self.range_nm
            return f"V {self.revision} {low:.0f} {high:.0f} {self.serial_number}\r".encode()
        if text == "W?":
            if self.wavelength_nm is None:
                return b"W*\r"
            return f"W {self.wavelength_nm:.3f}\r".encode()
        if text == "I1":
            self.initialised = True
            self.wavelength_nm = round(sum(self.range_nm) / 2)
            self._busy_until = now + self.init_time_s
            return b""
        if text.startswith("W"):
            match = _TUNE.fullmatch(text)
            self._tune(float(match.group(1)) if match else float("nan"), now)
        return b""

    def _tune(self, wavelength_nm: float, now: float) -> None:
        low, high = self.accepted_range_nm
        if not self.initialised or not low <= wavelength_nm <= high:
            self.wavelength_nm = None
            return
        self.wavelength_nm = round(wavelength_nm, 3)
        self._busy_until = now + self.settle_time_s
