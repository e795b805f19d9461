"""Turntable on a GRBL 1.1 motion controller, the table's axis being GRBL's X axis.

Protocol as GRBL 1.1 documents it: G-code lines sent with ``\\n`` only (GRBL answers an empty
line with an extra ``ok``, so ``\\r\\n`` would desynchronise the replies), each answered
``ok`` or ``error:N``; ``ALARM:N`` may come at any time; real-time bytes ``?`` (status report
``<Idle|MPos:x,y,z|FS:f,s>``), ``!`` feed hold, ``~`` cycle start and Ctrl-X soft reset, which
prints the ``Grbl 1.1h ['$' for help]`` banner.

Connecting soft-resets the controller (stopping anything left running), waits for the banner,
and clears a power-up alarm by homing (``home_on_connect = true``) or unlocking (``$X``).
`GrblTurntable.move_to` sends ``G1 X… F…`` in absolute mode (angle × ``units_per_degree``);
the returned `Status` is finished by a worker polling ``?`` until GRBL is Idle at the target.
Cancelling or `GrblTurntable.stop` sends ``!`` and, once the hold completed, Ctrl-X, which GRBL
documents as the way to stop without losing the position. ``error:N`` and ``ALARM:N`` become
`DeviceProtocolError` with the code and its meaning.

The reply parsers (`parse_grbl_line`, `parse_grbl_status`) are pure functions.
"""
from __future__ import annotations

import logging
import math
import re
import threading
from dataclasses import dataclass, field
from typing import Any

from devices.drivers.port import (Deadline, SerialDevice, SerialPort, decode_ascii, in_context,
                                  located, positive_setting)
from devices.errors import (DeviceCancelled, DeviceError, DeviceNotConnected,
                            DeviceProtocolError, DeviceTimeout)
from devices.status import Status

logger = logging.getLogger(__name__)

SOFT_RESET = b"\x18"

#: GRBL 1.1 ``error:N`` codes.
GRBL_ERRORS: dict[int, str] = {
    1: "G-code words consist of a letter and a value; letter was not found",
    2: "numeric value format is not valid or missing an expected value",
    3: "GRBL '$' system command was not recognized or supported",
    4: "negative value received for an expected positive value",
    5: "homing cycle is not enabled via settings ($22)",
    6: "minimum step pulse time must be greater than 3 µs",
    7: "EEPROM read failed; reset and restored to default values",
    8: "GRBL '$' command cannot be used unless GRBL is Idle",
    9: "G-code locked out during alarm or jog state",
    10: "soft limits cannot be enabled without homing also enabled",
    11: "max characters per line exceeded; line was not executed",
    12: "'$' setting value exceeds the maximum step rate supported",
    13: "safety door detected as opened and door state initiated",
    14: "build info or startup line exceeded EEPROM line length limit",
    15: "jog target exceeds machine travel; command ignored",
    16: "jog command with no '=' or contains prohibited G-code",
    17: "laser mode requires PWM output",
    20: "unsupported or invalid G-code command found in block",
    21: "more than one G-code command from the same modal group found in block",
    22: "feed rate has not yet been set or is undefined",
    23: "G-code command in block requires an integer value",
    24: "two G-code commands that both require the XYZ axis words were detected",
    25: "a G-code word was repeated in the block",
    26: "a G-code command requires XYZ axis words in the block, but none were detected",
    27: "N line number value is not within the valid range of 1 - 9,999,999",
    28: "a G-code command is missing some required P or L value words",
    29: "GRBL supports six work coordinate systems G54-G59; G59.1-G59.3 are not supported",
    30: "G53 requires either a G0 seek or G1 feed motion mode to be active",
    31: "there are unused axis words in the block and G80 motion mode cancel is active",
    32: "a G2 or G3 arc was commanded but there are no XYZ axis words in the selected plane",
    33: "the motion command has an invalid target",
    34: "arc radius definition had a mathematical error when computing the geometry",
    35: "arc offset definition is missing the IJK offset word in the selected plane",
    36: "there are unused, leftover G-code words that aren't used by any command",
    37: "G43.1 dynamic tool length offset is not assigned to the configured tool length axis",
    38: "tool number greater than max supported value",
}

#: GRBL 1.1 ``ALARM:N`` codes.
GRBL_ALARMS: dict[int, str] = {
    1: "hard limit triggered; machine position is likely lost, re-homing is recommended",
    2: "motion target exceeds machine travel; position retained, alarm may be unlocked",
    3: "reset while in motion; position is likely lost, re-homing is recommended",
    4: "probe fail: the probe is not in the expected initial state",
    5: "probe fail: the probe did not contact the workpiece within the programmed travel",
    6: "homing fail: reset during active homing cycle",
    7: "homing fail: safety door was opened during active homing cycle",
    8: "homing fail: cycle failed to clear limit switch when pulling off",
    9: "homing fail: could not find limit switch within search distance",
}

GRBL_STATES = frozenset({"Idle", "Run", "Hold", "Jog", "Alarm", "Door", "Check", "Home", "Sleep"})

_CODE = re.compile(r"(error|ALARM):([0-9]{1,3})")
_BANNER = re.compile(r"Grbl (\S+) \[.*\]")
_SETTING = re.compile(r"\$[0-9]+=.*")
_NUMBER = re.compile(r"-?[0-9]+(?:\.[0-9]+)?")


@dataclass(frozen=True)
class GrblLine:
    """One line from GRBL, classified.

    ``kind`` is one of ``ok``, ``error``, ``alarm`` (with ``code``), ``status``, ``message``
    (``[...]`` feedback), ``setting`` (``$N=value``), ``banner`` (``text`` is the version) or
    ``empty``.
    """

    kind: str
    text: str
    code: int | None = None


@dataclass(frozen=True)
class GrblStatus:
    """A parsed ``<State|MPos:…|FS:…>`` report; positions in GRBL units."""

    state: str
    substate: int | None
    machine_position: tuple[float, ...]
    feed: float | None = None
    spindle: float | None = None
    fields: dict[str, str] = field(default_factory=dict)

    @property
    def x(self) -> float:
        return self.machine_position[0]


def parse_grbl_line(raw: bytes) -> GrblLine:
    """Classify one line GRBL sent (without its ``\\n``); `DeviceProtocolError` if unknown."""
    text = decode_ascii(raw, what="GRBL reply").rstrip("\r")
    if not text:
        return GrblLine("empty", text)
    if text == "ok":
        return GrblLine("ok", text)
    match = _CODE.fullmatch(text)
    if match is not None:
        return GrblLine(match.group(1).lower(), text, int(match.group(2)))
    if text.startswith("<"):
        return GrblLine("status", text)
    if text.startswith("[") and text.endswith("]"):
        return GrblLine("message", text)
    if _SETTING.fullmatch(text):
        return GrblLine("setting", text)
    match = _BANNER.fullmatch(text)
    if match is not None:
        return GrblLine("banner", match.group(1))
    raise DeviceProtocolError("unexpected line from GRBL", reply=raw)


def _numbers(text: str, name: str, reply: str) -> tuple[float, ...]:
    values = text.split(",")
    if not all(_NUMBER.fullmatch(v) for v in values):
        raise DeviceProtocolError(f"GRBL status field {name} is not a list of numbers",
                                  reply=reply)
    return tuple(float(v) for v in values)


def parse_grbl_status(line: bytes | str) -> GrblStatus:
    """Parse a GRBL 1.1 status report such as ``<Run|MPos:12.500,0.000,0.000|FS:1800,0>``.

    Raises
    ------
    DeviceProtocolError
        If the report is malformed, names an unknown state, or has no ``MPos`` field (GRBL
        must report machine positions: ``$10=1``).
    """
    text = decode_ascii(line, what="GRBL status") if isinstance(line, bytes) else line
    text = text.strip()
    if len(text) < 2 or text[0] != "<" or text[-1] != ">":
        raise DeviceProtocolError("GRBL status report is not enclosed in <>", reply=line)
    state_part, *parts = text[1:-1].split("|")
    state, has_substate, substate_text = state_part.partition(":")
    if state not in GRBL_STATES or (has_substate and not substate_text.isdigit()):
        raise DeviceProtocolError(f"GRBL reported an unknown state {state_part!r}", reply=line)
    fields: dict[str, str] = {}
    for part in parts:
        name, colon, value = part.partition(":")
        if not colon or not name.isalpha() or name in fields:
            raise DeviceProtocolError(f"malformed GRBL status field {part!r}", reply=line)
        fields[name] = value
    if "MPos" not in fields:
        raise DeviceProtocolError("GRBL status report has no MPos (set $10=1)", reply=line)
    position = _numbers(fields["MPos"], "MPos", text)
    rates = _numbers(fields["FS"], "FS", text) if "FS" in fields else \
        _numbers(fields["F"], "F", text) if "F" in fields else ()
    return GrblStatus(state=state, substate=int(substate_text) if has_substate else None,
                      machine_position=position, feed=rates[0] if rates else None,
                      spindle=rates[1] if len(rates) > 1 else None, fields=fields)


def grbl_reply_error(line: GrblLine, *, command: str, raw: bytes) -> DeviceProtocolError:
    """`DeviceProtocolError` for an ``error:N`` or ``ALARM:N`` line, with the code's meaning."""
    if line.kind == "alarm":
        meaning = GRBL_ALARMS.get(line.code, "unknown alarm code")
        return DeviceProtocolError(f"GRBL alarm {line.code}: {meaning}", command=command,
                                   reply=raw)
    meaning = GRBL_ERRORS.get(line.code, "unknown error code")
    return DeviceProtocolError(f"GRBL rejected the command with error {line.code}: {meaning}",
                               command=command, reply=raw)


@dataclass
class _Motion:
    """A move or homing cycle in progress, watched by a worker."""

    description: str
    command: str
    target: float                     # GRBL units
    deadline: Deadline
    awaiting_ok: bool = False         # $H is acknowledged only when homing ends
    error: DeviceError | None = None  # an error:N that acknowledged the command late
    status: Status | None = None
    cancelled: threading.Event = field(default_factory=threading.Event)
    halted: threading.Event = field(default_factory=threading.Event)


class GrblTurntable(SerialDevice):
    """`Turntable` on GRBL 1.1 (X axis).

    Settings (profile keys): ``baudrate`` (115200), ``units_per_degree`` (GRBL X units per
    degree of table rotation, 1.0), ``speed_deg_per_s`` (30), ``timeout_s`` (reply timeout, 2),
    ``startup_timeout_s`` (banner after reset, 3), ``homing_timeout_s`` (60),
    ``poll_interval_s`` (0.05), ``position_tolerance_deg`` (0.01), ``move_margin_s`` (time
    allowed beyond the expected move duration, 2), ``home_on_connect`` (false: unlock instead).
    """

    plugin_name = "grbl-turntable"
    kind = "turntable"

    def __init__(self, url: str = "", *, baudrate: int = 115200, units_per_degree: float = 1.0,
                 speed_deg_per_s: float = 30.0, timeout_s: float = 2.0,
                 startup_timeout_s: float = 3.0, homing_timeout_s: float = 60.0,
                 poll_interval_s: float = 0.05, position_tolerance_deg: float = 0.01,
                 move_margin_s: float = 2.0, home_on_connect: bool = False):
        super().__init__(url, baudrate=baudrate, timeout_s=timeout_s,
                         units_per_degree=units_per_degree, speed_deg_per_s=speed_deg_per_s,
                         startup_timeout_s=startup_timeout_s, homing_timeout_s=homing_timeout_s,
                         poll_interval_s=poll_interval_s,
                         position_tolerance_deg=position_tolerance_deg,
                         move_margin_s=move_margin_s, home_on_connect=home_on_connect)
        self.units_per_degree = positive_setting("units_per_degree", units_per_degree)
        self.speed_deg_per_s = positive_setting("speed_deg_per_s", speed_deg_per_s)
        self.startup_timeout_s = positive_setting("startup_timeout_s", startup_timeout_s)
        self.homing_timeout_s = positive_setting("homing_timeout_s", homing_timeout_s)
        self.poll_interval_s = positive_setting("poll_interval_s", poll_interval_s)
        self.position_tolerance_deg = positive_setting("position_tolerance_deg",
                                                       position_tolerance_deg)
        self.move_margin_s = positive_setting("move_margin_s", move_margin_s)
        self.home_on_connect = bool(home_on_connect)
        self.firmware_version: str | None = None
        self.homed = False
        self._last_status: GrblStatus | None = None
        self._motion: _Motion | None = None
        self._motion_lock = threading.Lock()

    # -- connection ---------------------------------------------------------------------
    def _handshake(self) -> None:
        with self._transaction("Ctrl-X") as port:
            banner = self._soft_reset(port, Deadline.after(self.startup_timeout_s))
            if not banner.startswith("1.1"):
                raise DeviceProtocolError(f"this driver needs GRBL 1.1, found GRBL {banner}",
                                          command="Ctrl-X", reply=banner)
            report = self._query_status(port)
        if report.state == "Alarm":
            if self.home_on_connect:
                try:
                    self._start_homing().wait(self.homing_timeout_s + self.timeout_s)
                except DeviceError as exc:
                    raise located(exc, self.url, "$H") from exc
            else:
                logger.warning("%s: GRBL in alarm after reset; unlocking with $X (position not "
                               "referenced: set home_on_connect = true to home)", self.url)
                self.send_line("$X")
        elif report.state != "Idle":
            raise DeviceProtocolError(f"GRBL is in state {report.state} after reset, not Idle",
                                      port=self.url, command="?")
        info = self.send_line("$I")
        versions = [line[5:-1].rstrip(":") for line in info if line.startswith("[VER:")]
        self.firmware_version = versions[0] if versions else banner
        self.send_line("G90")

    def _abort_operations(self) -> None:
        motion = self._motion
        if motion is not None and not motion.status.done:
            self._cancel_motion(motion)

    # -- raw protocol -------------------------------------------------------------------
    def send_line(self, line: str, *, timeout_s: float | None = None) -> list[str]:
        """Send one G-code or ``$`` line and wait for ``ok``; return the feedback lines.

        `DeviceProtocolError` for ``error:N`` / ``ALARM:N``, with the code's meaning.
        """
        if not line.isascii() or any(c in line for c in "\r\n?!~\x18"):
            raise ValueError(f"a GRBL line must be ASCII without line ends or real-time "
                             f"characters, got {line!r}")
        with self._transaction(line) as port:
            port.write(line.encode("ascii") + b"\n", command=line)
            return self._read_response(port, line, Deadline.after(timeout_s or self.timeout_s))

    def _read_line(self, port: SerialPort, command: str,
                   deadline: Deadline) -> tuple[GrblLine, bytes]:
        raw = port.read_until(b"\n", command=command, deadline=deadline)
        return parse_grbl_line(raw), raw

    def _read_response(self, port: SerialPort, command: str, deadline: Deadline) -> list[str]:
        feedback: list[str] = []
        while True:
            line, raw = self._read_line(port, command, deadline)
            if line.kind == "ok":
                return feedback
            if line.kind in ("error", "alarm"):
                raise grbl_reply_error(line, command=command, raw=raw)
            if line.kind == "banner":
                raise DeviceProtocolError("GRBL reset while executing the command",
                                          command=command, reply=raw)
            if line.kind in ("message", "setting"):
                feedback.append(line.text)

    def _query_status(self, port: SerialPort) -> GrblStatus:
        """Send ``?`` and return the report.

        The ``ok`` (or ``error:N``) that ends a homing cycle may arrive in any transaction; it
        is recorded on the homing `_Motion` whose worker reports it.
        """
        port.write(b"?", command="?")
        deadline = Deadline.after(self.timeout_s)
        motion = self._motion
        while True:
            line, raw = self._read_line(port, "?", deadline)
            if line.kind == "status":
                self._last_status = parse_grbl_status(line.text)
                return self._last_status
            if motion is not None and motion.awaiting_ok and line.kind in ("ok", "error"):
                motion.awaiting_ok = False
                if line.kind == "error":
                    motion.error = grbl_reply_error(line, command=motion.command, raw=raw)
            elif line.kind == "alarm":
                raise grbl_reply_error(line, command="?", raw=raw)
            elif line.kind not in ("message", "empty"):
                raise DeviceProtocolError("unexpected reply to a status query", command="?",
                                          reply=raw)

    def _soft_reset(self, port: SerialPort, deadline: Deadline) -> str:
        """Send Ctrl-X and read up to the banner; return the GRBL version it names."""
        port.write(SOFT_RESET, command="Ctrl-X")
        skipped: list[bytes] = []
        try:
            while True:
                raw = port.read_until(b"\n", command="Ctrl-X", deadline=deadline)
                try:
                    line = parse_grbl_line(raw)
                except DeviceProtocolError:
                    line = None  # noise from before the reset
                if line is not None and line.kind == "banner":
                    return line.text
                skipped.append(raw)
        except DeviceTimeout as exc:
            raise DeviceTimeout(f"no GRBL banner within {deadline.timeout_s:g} s after a soft "
                                "reset (wrong port or baud rate?)", port=self.url,
                                command="Ctrl-X",
                                reply=b"\n".join(skipped + [exc.reply or b""]) or None) from exc

    def _halt(self) -> None:
        """Feed hold, wait until the hold completed, then soft reset (keeps the position)."""
        with self._transaction("!") as port:
            port.write(b"!", command="!")
            deadline = Deadline.after(self.timeout_s)
            while True:
                report = self._query_status(port)
                if report.state in ("Idle", "Alarm", "Home") or \
                        (report.state == "Hold" and report.substate == 0):
                    break
                if deadline.expired:
                    raise DeviceTimeout("feed hold did not complete", port=self.url,
                                        command="!")
                self._closing.wait(0.01)
            self._soft_reset(port, Deadline.after(self.timeout_s))

    # -- Turntable ----------------------------------------------------------------------
    @property
    def angle_rad(self) -> float:
        """Table angle from GRBL's machine position (queried with ``?``)."""
        self._require_connected("angle_rad")
        return self._units_to_rad(self._poll().x)

    def move_to(self, angle_rad: float) -> Status:
        """Start an absolute move; the status finishes when GRBL is Idle at the target."""
        self._require_connected("move_to")
        if not math.isfinite(angle_rad):
            raise ValueError(f"angle_rad must be finite, got {angle_rad!r}")
        target = math.degrees(angle_rad) * self.units_per_degree
        feed = self.speed_deg_per_s * 60.0 * self.units_per_degree
        command = f"G1 X{target:.3f} F{feed:.1f}"
        with self._motion_lock:
            self._require_no_motion(command)
            with self._transaction(command) as port:
                start = self._query_status(port)
                port.write(command.encode("ascii") + b"\n", command=command)
                self._read_response(port, command, Deadline.after(self.timeout_s))
            duration = abs(target - start.x) / self.units_per_degree / self.speed_deg_per_s
            motion = _Motion(f"turntable move to {math.degrees(angle_rad):.3f}°", command,
                             target, Deadline.after(duration * 1.2 + self.move_margin_s))
            return self._watch(motion)

    def home(self) -> Status:
        """Run GRBL's homing cycle (``$H``); the table ends at angle 0."""
        self._require_connected("home")
        return self._start_homing()

    def stop(self) -> None:
        """Stop at once: feed hold then soft reset; a move in progress ends cancelled."""
        self._require_connected("stop")
        motion = self._motion
        if motion is not None and not motion.status.done:
            self._cancel_motion(motion)
            motion.status.cancel()
        else:
            self._halt()

    def _start_homing(self) -> Status:
        with self._motion_lock:
            self._require_no_motion("$H")
            motion = _Motion("turntable homing", "$H", 0.0,
                             Deadline.after(self.homing_timeout_s), awaiting_ok=True)
            self._register(motion)  # before sending: any transaction may read the late ok
            try:
                with self._transaction("$H") as port:
                    port.write(b"$H\n", command="$H")
            except DeviceError as exc:
                motion.status.set_exception(exc)
                raise
            return self._start_worker(motion.status, lambda: self._follow(motion))

    def _require_no_motion(self, command: str) -> None:
        if self._motion is not None and not self._motion.status.done:
            raise DeviceError(f"the turntable is busy ({self._motion.description}); wait for it "
                              "or cancel it first", port=self.url, command=command)

    def _register(self, motion: _Motion) -> None:
        motion.status = Status(motion.description, on_cancel=lambda: self._cancel_motion(motion))
        self._motion = motion

    def _watch(self, motion: _Motion) -> Status:
        self._register(motion)
        return self._start_worker(motion.status, lambda: self._follow(motion))

    def _follow(self, motion: _Motion) -> None:
        """Poll ``?`` until ``motion`` ends (worker thread)."""
        try:
            while not self._motion_finished(motion):
                self._closing.wait(self.poll_interval_s)
        except DeviceCancelled:
            raise
        except DeviceError as exc:
            self._raise_if_cancelled(motion)
            raise in_context(exc, f"during {motion.description}") from exc
        if motion.command == "$H":
            self.homed = True

    def _motion_finished(self, motion: _Motion) -> bool:
        self._raise_if_cancelled(motion)
        if self._closing.is_set():
            raise DeviceNotConnected("the port was closed", port=self.url, command=motion.command)
        with self._transaction("?") as port:
            report = self._query_status(port)
        self._raise_if_cancelled(motion)
        if motion.error is not None:
            raise motion.error
        if report.state == "Idle" and not motion.awaiting_ok:
            if abs(report.x - motion.target) > self.position_tolerance_deg * self.units_per_degree:
                raise DeviceProtocolError(
                    f"GRBL stopped at {report.x / self.units_per_degree:.3f}°, not at the target",
                    port=self.url, command=motion.command)
            return True
        if report.state == "Alarm":
            raise DeviceProtocolError("GRBL went into alarm", port=self.url,
                                      command=motion.command)
        if motion.deadline.expired:
            try:
                self._halt()
            except DeviceError as exc:
                logger.warning("%s: could not halt after a motion timeout: %s", self.url, exc)
            raise DeviceTimeout(f"not finished within {motion.deadline.timeout_s:.3g} s",
                                port=self.url, command=motion.command)
        return False

    def _raise_if_cancelled(self, motion: _Motion) -> None:
        if motion.cancelled.is_set():
            motion.halted.wait()  # the halt finishes before anyone hears of the cancel
            raise DeviceCancelled(f"{motion.description} cancelled", port=self.url,
                                  command=motion.command)

    def _cancel_motion(self, motion: _Motion) -> None:
        if motion.cancelled.is_set():
            motion.halted.wait()
            return
        motion.cancelled.set()
        try:
            self._halt()
        finally:
            motion.halted.set()

    # -- state --------------------------------------------------------------------------
    def _poll(self) -> GrblStatus:
        with self._transaction("?") as port:
            return self._query_status(port)

    def _units_to_rad(self, units: float) -> float:
        return math.radians(units / self.units_per_degree)

    @property
    def moving(self) -> bool:
        return self._motion is not None and not self._motion.status.done

    def identify(self) -> str:
        self._require_connected("identify")
        return (f"GRBL {self.firmware_version} turntable on the X axis "
                f"({self.units_per_degree:g} units/degree)")

    def state(self) -> dict[str, Any]:
        self._require_connected("state")
        report = self._poll()
        return {"connected": True, "machine_state": report.state,
                "angle_rad": self._units_to_rad(report.x), "moving": self.moving,
                "homed": self.homed}

    def self_test(self) -> dict[str, Any]:
        """Identify, query, then move by +1° and back; `DeviceError` if anything is off."""
        identity = self.identify()
        before = self.state()
        start = before["angle_rad"]
        step = math.radians(1.0)
        timeout = 1.0 / self.speed_deg_per_s + self.move_margin_s + self.timeout_s
        self.move_to(start + step).wait(timeout)
        reached = self.angle_rad
        self.move_to(start).wait(timeout)
        returned = self.angle_rad
        tolerance = math.radians(self.position_tolerance_deg)
        if abs(reached - start - step) > tolerance or abs(returned - start) > tolerance:
            raise DeviceProtocolError("test move did not reach its targets", port=self.url,
                                      reply=f"{reached} rad, {returned} rad")
        return {"identify": identity, "state": before,
                "test_move": {"by_rad": step, "reached_rad": reached, "returned_rad": returned}}
