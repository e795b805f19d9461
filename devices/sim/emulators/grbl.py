"""Emulated GRBL 1.1h motion controller with a turntable on its X axis.

What is emulated (the subset of GRBL 1.1 a turntable sender uses, with GRBL's replies):

- Lines end in ``\\n`` or ``\\r`` and are answered ``ok`` or ``error:N``; an empty line is also
  answered ``ok`` — which is why a sender must end lines in ``\\n`` only (``\\r\\n`` gives two).
- G-code words G0, G1 (feed ``F`` in units/min, G0 at the ``$110`` max rate), G20/G21, G90/G91,
  G94, axis words X, Y, Z, line numbers ``N``; comments ``(...)`` and ``;``. Anything else is
  ``error:20``; the usual parser errors (1, 2, 4, 11, 21, 22, 25, 27) are reported as GRBL does.
- Moves are queued and executed in real time at their feed rate, so ``?`` shows the position
  ramping (no acceleration). ``ok`` comes when a line is queued, not when the move ends.
- Real-time bytes, acted on at once wherever they appear: ``?`` status report
  ``<Idle|MPos:x,y,z|FS:f,s>`` (``Run``, ``Hold:0``, ``Home``, ``Alarm``; a ``WCO`` or ``Ov``
  field every tenth report, as GRBL does), ``!`` feed hold, ``~`` cycle start, Ctrl-X (0x18)
  soft reset, which prints the ``Grbl 1.1h ['$' for help]`` banner.
- ``$H`` homing (takes ``homing_time_s``, ends at MPos 0, ``ok`` only when done; lines sent
  meanwhile wait), ``$X`` unlock, ``$$`` settings, ``$N=value``, ``$I`` build info, ``$G``
  parser state; ``$`` commands outside Idle/Alarm are ``error:8``.
- Alarm state as GRBL: at power-up when homing is enabled (``$22=1``), after a reset during
  motion (``ALARM:3``) or homing (``ALARM:6``), or a hard limit (`GrblFirmware.trigger_alarm`).
  In alarm, G-code is ``error:9`` until ``$X`` or ``$H``. A reset during a completed feed hold
  keeps the position and raises no alarm.
"""
from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass

from devices.sim.emulators.pty import HOST, Firmware

BANNER = b"\r\nGrbl 1.1h ['$' for help]\r\n"
UNLOCK_HINT = b"[MSG:'$H'|'$X' to unlock]\r\n"
HELP = b"[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]\r\n"
OK = b"ok\r\n"
STATUS_QUERY, FEED_HOLD, CYCLE_START, SOFT_RESET = 0x3F, 0x21, 0x7E, 0x18
LINE_LIMIT = 80

#: GRBL defaults, with the X axis set up as a turntable in degrees (units/min rates).
DEFAULT_SETTINGS: dict[int, float] = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
    20: 0, 21: 0, 22: 1, 23: 0, 24: 25.0, 25: 500.0, 26: 250, 27: 1.0, 30: 1000, 31: 0, 32: 0,
    100: 88.889, 101: 250.0, 102: 250.0, 110: 7200.0, 111: 500.0, 112: 500.0,
    120: 720.0, 121: 10.0, 122: 10.0, 130: 360.0, 131: 200.0, 132: 200.0,
}
_INTEGER_SETTINGS = {0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 30, 31, 32}
_NUMBER = re.compile(rb"[+-]?(?:\d+\.?\d*|\.\d+)")
_SETTING = re.compile(r"\$(\d+)=(.*)")
_MODAL_GROUPS = {0: "motion", 1: "motion", 20: "units", 21: "units", 90: "distance",
                 91: "distance", 94: "feed"}


class GrblError(Exception):
    """A line GRBL rejects with ``error:code``."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


@dataclass
class _Move:
    target: tuple[float, float, float]
    rate_per_s: float


def parse_words(text: str) -> list[tuple[str, float]]:
    """Split a G-code line (upper case, no spaces) into (letter, value) words, as GRBL does."""
    words, data, index = [], text.encode("ascii", "replace"), 0
    while index < len(data):
        letter = chr(data[index])
        if not "A" <= letter <= "Z":
            raise GrblError(1)
        match = _NUMBER.match(data, index + 1)
        if match is None:
            raise GrblError(2)
        words.append((letter, float(match.group())))
        index = match.end()
    return words


class GrblFirmware(Firmware):
    """GRBL 1.1h as seen over its serial port (see the module docstring for the subset).

    Parameters
    ----------
    homing_enabled
        ``$22``: with homing enabled GRBL starts in alarm until ``$H`` or ``$X``.
    homing_time_s
        Duration of a ``$H`` cycle.
    max_rate
        ``$110``: X max rate in units/min (G0 rate and the limit of G1 feeds).
    """

    name = "grbl"
    framing = b"\r\n"

    def __init__(self, *, homing_enabled: bool = True, homing_time_s: float = 0.5,
                 max_rate: float = 7200.0):
        super().__init__()
        self.settings = dict(DEFAULT_SETTINGS)
        self.settings[22] = 1 if homing_enabled else 0
        self.settings[110] = max_rate
        self.homing_time_s = homing_time_s
        self.position = (0.0, 0.0, 0.0)
        self.state = "Idle"
        self._moves: deque[_Move] = deque()
        self._segment = (0.0, self.position)   # (start time, start position) of moves[0]
        self._line = bytearray()
        self._held_lines: deque[bytes] = deque()
        self._homing_ends_at: float | None = None
        self._reports = 0
        self._reset_parser()

    # -- power, reset, alarms -----------------------------------------------------------
    def power_on(self, now: float) -> bytes:
        with self._lock:
            self.state = "Alarm" if self.settings[22] else "Idle"
            self._clear_motion()
            return BANNER + (UNLOCK_HINT if self.state == "Alarm" else b"")

    def replug(self, now: float) -> bytes:
        """An Arduino running GRBL is powered over USB: plugging it in is a power cycle."""
        return self.power_on(now)

    def trigger_alarm(self, code: int = 1) -> None:
        """Fault injection: a hard limit (``ALARM:1``) or other alarm stops everything now."""
        with self._lock:
            self.state = "Alarm"
            self._clear_motion()
            self.emit(f"ALARM:{code}\r\n".encode())

    def _reset_parser(self) -> None:
        self.absolute = True
        self.motion_mode = 0
        self.inches = False
        self.feed_rate: float | None = None

    def _clear_motion(self) -> None:
        self._moves.clear()
        self._line.clear()
        self._held_lines.clear()
        self._homing_ends_at = None

    def _soft_reset(self) -> bytes:
        out = b""
        if self.state == "Run":
            out, self.state = b"ALARM:3\r\n", "Alarm"
        elif self.state == "Home":
            out, self.state = b"ALARM:6\r\n", "Alarm"
        elif self.state == "Hold":  # stopped cleanly: position kept, no alarm
            self.state = "Idle"
        self._clear_motion()
        self._reset_parser()
        return out + BANNER + (UNLOCK_HINT if self.state == "Alarm" else b"")

    # -- byte stream --------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> bytes:
        out = bytearray(self._advance(now))
        for byte in data:
            if byte in (STATUS_QUERY, FEED_HOLD, CYCLE_START, SOFT_RESET):
                self.record(HOST, bytes([byte]))
                out += self._realtime(byte, now)
            elif byte in (0x0A, 0x0D):
                line = bytes(self._line) + bytes([byte])
                self._line.clear()
                self.record(HOST, line)
                if self.state == "Home" or self._held_lines:
                    self._held_lines.append(line)
                else:
                    out += self._execute_line(line, now)
            elif len(self._line) <= LINE_LIMIT:  # longer lines are refused whole (error:11)
                self._line.append(byte)
        return bytes(out)

    def tick(self, now: float) -> bytes:
        return self._advance(now)

    def _realtime(self, byte: int, now: float) -> bytes:
        if byte == STATUS_QUERY:
            return self._status_report()
        if byte == SOFT_RESET:
            return self._soft_reset()
        if byte == FEED_HOLD and self.state == "Run":
            self.state = "Hold"
        elif byte == CYCLE_START and self.state == "Hold":
            self.state = "Run" if self._moves else "Idle"
            self._segment = (now, self.position)
        return b""

    def _status_report(self) -> bytes:
        state = "Hold:0" if self.state == "Hold" else self.state
        feed = self._moves[0].rate_per_s * 60 if self.state == "Run" and self._moves else 0
        fields = [state, "MPos:" + ",".join(f"{v:.3f}" for v in self.position),
                  f"FS:{feed:.0f},0"]
        if self._reports % 10 == 0:
            fields.append("WCO:0.000,0.000,0.000")
        elif self._reports % 10 == 1:
            fields.append("Ov:100,100,100")
        self._reports += 1
        return ("<" + "|".join(fields) + ">\r\n").encode("ascii")

    # -- time ---------------------------------------------------------------------------
    def _advance(self, now: float) -> bytes:
        if self.state == "Run":
            self._advance_motion(now)
        if self.state == "Home" and now >= self._homing_ends_at:
            self.position, self.state, self._homing_ends_at = (0.0, 0.0, 0.0), "Idle", None
            return OK + self._run_held_lines(now)
        return b""

    def _advance_motion(self, now: float) -> None:
        while self._moves:
            move = self._moves[0]
            start_time, start = self._segment
            duration = math.dist(start, move.target) / move.rate_per_s
            if now - start_time < duration:
                fraction = (now - start_time) / duration
                self.position = tuple(a + (b - a) * fraction for a, b in zip(start, move.target))
                return
            self.position = move.target
            self._moves.popleft()
            self._segment = (start_time + duration, move.target)
        self.state = "Idle"

    def _run_held_lines(self, now: float) -> bytes:
        out = bytearray()
        while self._held_lines and self.state != "Home":
            out += self._execute_line(self._held_lines.popleft(), now)
        return bytes(out)

    # -- lines --------------------------------------------------------------------------
    def _execute_line(self, raw: bytes, now: float) -> bytes:
        try:
            return self._dispatch(raw, now)
        except GrblError as exc:
            return f"error:{exc.code}\r\n".encode()

    def _dispatch(self, raw: bytes, now: float) -> bytes:
        if len(raw) - 1 > LINE_LIMIT:
            raise GrblError(11)
        text = re.sub(r"\(.*?\)", "", raw[:-1].decode("ascii", "replace")).split(";")[0]
        text = "".join(text.split()).upper()
        if not text:
            return OK
        if text.startswith("$"):
            return self._system_command(text, now)
        if self.state == "Alarm":
            raise GrblError(9)
        return self._gcode(text, now)

    def _system_command(self, text: str, now: float) -> bytes:
        if text == "$":
            return HELP + OK
        if self.state not in ("Idle", "Alarm"):
            raise GrblError(8)
        if text == "$$":
            return b"".join(self._setting_line(n) for n in self.settings) + OK
        if text == "$I":
            return b"[VER:1.1h.20190830:]\r\n[OPT:V,15,128]\r\n" + OK
        if text == "$G":
            return self._parser_state() + OK
        if text == "$X":
            unlocked = self.state == "Alarm"
            self.state = "Idle"
            return (b"[MSG:Caution: Unlocked]\r\n" if unlocked else b"") + OK
        if text == "$H":
            if not self.settings[22]:
                raise GrblError(5)
            self.state, self._homing_ends_at = "Home", now + self.homing_time_s
            return b""
        match = _SETTING.fullmatch(text)
        if match is None:
            raise GrblError(3)
        return self._change_setting(int(match.group(1)), match.group(2))

    def _setting_line(self, number: int) -> bytes:
        value = self.settings[number]
        shown = f"{int(value)}" if number in _INTEGER_SETTINGS else f"{value:.3f}"
        return f"${number}={shown}\r\n".encode()

    def _change_setting(self, number: int, value_text: str) -> bytes:
        if number not in self.settings:
            raise GrblError(3)
        if _NUMBER.fullmatch(value_text.encode()) is None:
            raise GrblError(2)
        value = float(value_text)
        if value < 0:
            raise GrblError(4)
        self.settings[number] = value
        return OK

    def _parser_state(self) -> bytes:
        modes = [f"G{self.motion_mode}", "G54", "G17", "G20" if self.inches else "G21",
                 "G90" if self.absolute else "G91", "G94", "M5", "M9", "T0",
                 f"F{self.feed_rate or 0:g}", "S0"]
        return f"[GC:{' '.join(modes)}]\r\n".encode()

    def _gcode(self, text: str, now: float) -> bytes:
        words = parse_words(text)
        modal, values = self._check_words(words)
        for code in modal.values():
            self._apply_modal(code)
        if "F" in values:
            self.feed_rate = values["F"] * (25.4 if self.inches else 1.0)
        axes = {a: values[a] for a in "XYZ" if a in values}
        if axes:
            self._queue_move(axes, now)
        return OK

    def _check_words(self, words: list[tuple[str, float]]) -> tuple[dict, dict]:
        modal: dict[str, int] = {}
        values: dict[str, float] = {}
        for letter, value in words:
            if letter == "G":
                code = int(value)
                if code != value or code not in _MODAL_GROUPS:
                    raise GrblError(20)
                if _MODAL_GROUPS[code] in modal:
                    raise GrblError(21)
                modal[_MODAL_GROUPS[code]] = code
            elif letter in "XYZFN":
                if letter in values:
                    raise GrblError(25)
                values[letter] = value
            else:
                raise GrblError(20)
        if "N" in values and not 1 <= values["N"] <= 9_999_999:
            raise GrblError(27)
        if values.get("F", 0.0) < 0:
            raise GrblError(4)
        motion = modal.get("motion", self.motion_mode)
        if motion == 1 and any(a in values for a in "XYZ") \
                and self.feed_rate is None and "F" not in values:
            raise GrblError(22)
        return modal, values

    def _apply_modal(self, code: int) -> None:
        if code in (0, 1):
            self.motion_mode = code
        elif code in (20, 21):
            self.inches = code == 20
        elif code in (90, 91):
            self.absolute = code == 90

    def _queue_move(self, axes: dict[str, float], now: float) -> None:
        scale = 25.4 if self.inches else 1.0
        start = self._moves[-1].target if self._moves else self.position
        target = tuple(
            (axes[a] * scale if self.absolute else start[i] + axes[a] * scale) if a in axes
            else start[i] for i, a in enumerate("XYZ"))
        rate = self.settings[110] if self.motion_mode == 0 \
            else min(self.feed_rate, self.settings[110])
        if rate <= 0 or target == start:
            return
        if self.state == "Idle":
            self.state, self._segment = "Run", (now, self.position)
        self._moves.append(_Move(target, rate / 60.0))
