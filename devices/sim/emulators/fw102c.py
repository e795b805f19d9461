"""Emulated Thorlabs FW102C / FW212C motorised filter wheel.

Protocol (115200 8N1, as in the Thorlabs manual): a command ends in ``\\r``; the wheel echoes
the command with its ``\\r``, then the value and ``\\r`` if the command is a query, then the
prompt ``>``. Examples of the exact bytes::

    host: b"*idn?\\r"     wheel: b"*idn?\\rTHORLABS FW102C/FW212C Filter Wheel version 1.07\\r>"
    host: b"pos?\\r"      wheel: b"pos?\\r3\\r>"
    host: b"pos=5\\r"     wheel: b"pos=5\\r" ... (wheel turns) ... b">"
    host: b"pos=9\\r"     wheel: b"pos=9\\rCommand error CMD_ARG_INVALID\\r>"
    host: b"foo\\r"       wheel: b"foo\\rCommand error CMD_NOT_DEFINED\\r>"

``pos=n`` answers its prompt only when the wheel has arrived, after ``step_time_s`` per
position step along the shorter way round (twice as long in slow mode, ``speed=0``); commands
sent while it turns wait in the input buffer. Also ``pcount?``/``pcount=6|12`` and
``speed?``/``speed=0|1``.
"""
from __future__ import annotations

from devices.sim.emulators.pty import HOST, Firmware

IDENTITY = "THORLABS FW102C/FW212C Filter Wheel version 1.07"
NOT_DEFINED = "Command error CMD_NOT_DEFINED"
ARG_INVALID = "Command error CMD_ARG_INVALID"


class FW102CFirmware(Firmware):
    """The FW102C's serial protocol with a wheel that takes time to turn.

    Parameters
    ----------
    position_count
        6 or 12 filter positions.
    step_time_s
        Time to turn by one position in high-speed mode.
    """

    name = "fw102c"
    framing = b"\r>"

    def __init__(self, *, position_count: int = 6, step_time_s: float = 0.15):
        super().__init__()
        if position_count not in (6, 12):
            raise ValueError(f"position_count must be 6 or 12, got {position_count!r}")
        self.position_count = position_count
        self.step_time_s = step_time_s
        self.position = 1
        self.high_speed = True
        self._input = bytearray()
        self._arrival_at: float | None = None

    def power_on(self, now: float) -> bytes:
        with self._lock:
            self.position, self._arrival_at = 1, None
            self._input.clear()
            return b""

    @property
    def moving(self) -> bool:
        return self._arrival_at is not None

    def receive(self, data: bytes, now: float) -> bytes:
        self._input += data
        return self.tick(now)

    def tick(self, now: float) -> bytes:
        out = bytearray()
        if self._arrival_at is not None and now >= self._arrival_at:
            self._arrival_at = None
            out += b">"
        while self._arrival_at is None:
            end = self._input.find(b"\r")
            if end < 0:
                break
            raw = bytes(self._input[:end + 1])
            del self._input[:end + 1]
            self.record(HOST, raw)
            out += self._execute(raw, now)
        return bytes(out)

    def _execute(self, raw: bytes, now: float) -> bytes:
        text = raw[:-1].decode("ascii", "replace")
        name, is_set, argument = text.partition("=")
        if is_set:
            answer = self._set(name, argument, now)
        else:
            answer = self._query(text)
        if answer is None:  # a move: the prompt comes on arrival
            return raw
        return raw + (answer.encode("ascii") + b"\r" if answer else b"") + b">"

    def _query(self, text: str) -> str:
        values = {"*idn?": IDENTITY, "pos?": str(self.position),
                  "pcount?": str(self.position_count), "speed?": str(int(self.high_speed))}
        return values.get(text, NOT_DEFINED)

    def _set(self, name: str, argument: str, now: float) -> str | None:
        if name not in ("pos", "pcount", "speed"):
            return NOT_DEFINED
        if not argument.isascii() or not argument.isdigit():
            return ARG_INVALID
        value = int(argument)
        if name == "pcount":
            if value not in (6, 12):
                return ARG_INVALID
            self.position_count, self.position = value, min(self.position, value)
            return ""
        if name == "speed":
            if value not in (0, 1):
                return ARG_INVALID
            self.high_speed = value == 1
            return ""
        if not 1 <= value <= self.position_count:
            return ARG_INVALID
        return self._turn_to(value, now)

    def _turn_to(self, target: int, now: float) -> str | None:
        forward = (target - self.position) % self.position_count
        steps = min(forward, self.position_count - forward)
        self.position = target
        if steps == 0:
            return ""
        step_time = self.step_time_s * (1 if self.high_speed else 2)
        self._arrival_at = now + steps * step_time
        return None
