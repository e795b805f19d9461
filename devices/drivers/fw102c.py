"""Thorlabs FW102C / FW212C filter wheel as a `TunableFilter` over its filters' wavelengths.

Protocol (115200 8N1): commands end in ``\\r``; the wheel echoes the command and its ``\\r``,
then the value and ``\\r`` for a query, then the prompt ``>``; a rejected command answers
``Command error CMD_NOT_DEFINED`` or ``CMD_ARG_INVALID`` before the prompt. ``pos=n`` sends its
prompt only when the wheel has arrived, so a move is one long transaction, run on a worker.

The profile lists the centre wavelength of the filter in each position (``filters_nm``, one per
position); `FW102CWheel.set_wavelength` turns to the filter within ``tolerance_nm`` of the
request. `parse_fw102c_reply` is a pure function over one reply (the bytes before ``>``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from devices.drivers.port import Deadline, SerialDevice, SerialPort, decode_ascii, positive_setting
from devices.errors import DeviceProtocolError
from devices.status import Status

PROMPT = b">"

#: What the wheel's error codes mean.
FW102C_ERRORS: dict[str, str] = {
    "CMD_NOT_DEFINED": "the wheel does not know this command",
    "CMD_ARG_INVALID": "the argument is out of range or not a number",
}


def parse_fw102c_reply(command: str, raw: bytes) -> str | None:
    """Split one reply (the bytes before the ``>`` prompt) into echo and value.

    Returns
    -------
    The value line (queries), or ``None`` when the wheel answered only the echo.

    Raises
    ------
    DeviceProtocolError
        If the echo is not ``command``, the framing is wrong, the reply is not text, or the
        wheel reported ``Command error …`` (the message says what the code means).
    """
    text = decode_ascii(raw, what="filter wheel reply", command=command).replace("\n", "")
    echo, *values = text.split("\r")
    if echo != command:
        raise DeviceProtocolError("the filter wheel echoed something else than the command",
                                  command=command, reply=raw)
    if not values or values[-1] != "" or len(values) > 2:
        raise DeviceProtocolError("filter wheel reply is not framed as echo, value, prompt",
                                  command=command, reply=raw)
    if len(values) == 1:
        return None
    value = values[0]
    if value.startswith("Command error"):
        code = value[len("Command error"):].strip()
        meaning = FW102C_ERRORS.get(code, "unknown error")
        raise DeviceProtocolError(f"the filter wheel rejected the command: {code} ({meaning})",
                                  command=command, reply=raw)
    return value


def parse_fw102c_integer(command: str, value: str | None, low: int, high: int) -> int:
    """The integer ``value`` answered to ``command``, checked to lie in [low, high]."""
    if value is None or not value.isascii() or not value.isdigit() or \
            not low <= int(value) <= high:
        raise DeviceProtocolError(f"expected a whole number from {low} to {high}",
                                  command=command, reply=value)
    return int(value)


class FW102CWheel(SerialDevice):
    """`TunableFilter` on a Thorlabs FW102C / FW212C filter wheel.

    Settings: ``filters_nm`` (required: centre wavelength of the filter in each position,
    position 1 first), ``tolerance_nm`` (how close a requested wavelength must be, 1.0),
    ``baudrate`` (115200), ``timeout_s`` (reply timeout, 1.0), ``move_timeout_s`` (10).
    """

    plugin_name = "fw102c-wheel"
    kind = "tunable_filter"

    def __init__(self, url: str = "", *, filters_nm: Sequence[float] | None = None,
                 tolerance_nm: float = 1.0, baudrate: int = 115200, timeout_s: float = 1.0,
                 move_timeout_s: float = 10.0):
        super().__init__(url, baudrate=baudrate, timeout_s=timeout_s, filters_nm=filters_nm,
                         tolerance_nm=tolerance_nm, move_timeout_s=move_timeout_s)
        self.filters_nm = None if filters_nm is None else _wavelength_list(filters_nm)
        self.tolerance_nm = positive_setting("tolerance_nm", tolerance_nm)
        self.move_timeout_s = positive_setting("move_timeout_s", move_timeout_s)
        self.identity: str | None = None
        self.position_count = 0
        self._position = 0

    # -- connection ---------------------------------------------------------------------
    def _open(self) -> None:
        if self.filters_nm is None:
            raise ValueError(f"{self.plugin_name} on {self.url}: set filters_nm = [...] to the "
                             "centre wavelength (nm) of the filter in each wheel position")
        super()._open()

    def _handshake(self) -> None:
        self.identity = self.send_command("*idn?")
        self.position_count = parse_fw102c_integer("pcount?", self.send_command("pcount?"), 1, 12)
        if len(self.filters_nm) != self.position_count:
            raise ValueError(f"{self.plugin_name} on {self.url}: filters_nm lists "
                             f"{len(self.filters_nm)} filters, but the wheel has "
                             f"{self.position_count} positions")
        self._position = self._query_position()

    # -- raw protocol -------------------------------------------------------------------
    def send_command(self, command: str, *, timeout_s: float | None = None) -> str | None:
        """Send one command (without ``\\r``) and return its value line, if any."""
        if not command.isascii() or any(c in command for c in "\r\n>"):
            raise ValueError(f"a filter wheel command must be ASCII without \\r, \\n or >, "
                             f"got {command!r}")
        with self._transaction(command) as port:
            return self._exchange(port, command, Deadline.after(timeout_s or self.timeout_s))

    def _exchange(self, port: SerialPort, command: str, deadline: Deadline) -> str | None:
        port.write(command.encode("ascii") + b"\r", command=command)
        while True:
            raw = port.read_until(PROMPT, command=command, deadline=deadline)
            if raw:  # a lone prompt is the late end of an earlier move, not this reply
                return parse_fw102c_reply(command, raw)

    def _query_position(self) -> int:
        return parse_fw102c_integer("pos?", self.send_command("pos?"), 1, self.position_count)

    # -- positions ----------------------------------------------------------------------
    @property
    def position(self) -> int:
        """Wheel position (1-based) reported at connect or reached by the last move."""
        return self._position

    def set_position(self, position: int) -> Status:
        """Turn to ``position`` (1 … position_count); the status finishes on arrival.

        The wheel cannot be stopped mid-turn: cancelling only stops waiting for it.
        """
        self._require_connected("set_position")
        if isinstance(position, bool) or not isinstance(position, int) or \
                not 1 <= position <= self.position_count:
            raise ValueError(f"position must be a whole number from 1 to {self.position_count}, "
                             f"got {position!r}")
        command = f"pos={position}"

        def turn() -> None:
            with self._transaction(command, wait_s=self.move_timeout_s + self.timeout_s) as port:
                value = self._exchange(port, command, Deadline.after(self.move_timeout_s))
            if value is not None:
                raise DeviceProtocolError("the wheel answered a value to a move", port=self.url,
                                          command=command, reply=value)
            self._position = position

        return self._start_worker(Status(f"filter wheel to position {position}"), turn)

    def position_for(self, wavelength_nm: float) -> int:
        """The position whose filter is within ``tolerance_nm`` of ``wavelength_nm``."""
        distances = [abs(centre - wavelength_nm) for centre in self.filters_nm or ()]
        if distances and min(distances) <= self.tolerance_nm:
            return distances.index(min(distances)) + 1
        available = ", ".join(f"{centre:g}" for centre in self.filters_nm or ())
        raise ValueError(f"no filter within ±{self.tolerance_nm:g} nm of {wavelength_nm:g} nm; "
                         f"the wheel holds {available} nm")

    # -- TunableFilter ------------------------------------------------------------------
    @property
    def wavelength_nm(self) -> float:
        """Centre wavelength of the filter at the current `position`."""
        self._require_connected("wavelength_nm")
        return self.filters_nm[self._position - 1]

    @property
    def wavelength_range_nm(self) -> tuple[float, float]:
        if not self.filters_nm:
            raise ValueError(f"{self.plugin_name}: filters_nm is not set")
        return min(self.filters_nm), max(self.filters_nm)

    def set_wavelength(self, wavelength_nm: float) -> Status:
        """Turn to the filter centred on ``wavelength_nm`` (`ValueError` if there is none)."""
        self._require_connected("set_wavelength")
        return self.set_position(self.position_for(wavelength_nm))

    # -- state --------------------------------------------------------------------------
    def identify(self) -> str:
        self._require_connected("identify")
        return f"{self.identity} ({self.position_count} positions)"

    def state(self) -> dict[str, Any]:
        self._require_connected("state")
        self._position = self._query_position()
        return {"connected": True, "position": self._position,
                "position_count": self.position_count,
                "wavelength_nm": self.filters_nm[self._position - 1]}

    def self_test(self) -> dict[str, Any]:
        """Identify, query, turn to the next filter and back, checking ``pos?`` each time."""
        identity = self.identify()
        before = self.state()
        start = before["position"]
        other = start % self.position_count + 1
        timeout = self.move_timeout_s + self.timeout_s
        visited = []
        for position in (other, start):
            self.set_position(position).wait(timeout)
            reported = self._query_position()
            if reported != position:
                raise DeviceProtocolError(f"the wheel reports position {reported} after moving "
                                          f"to {position}", port=self.url, command="pos?")
            visited.append(self.filters_nm[position - 1])
        return {"identify": identity, "state": before, "test_wavelengths_nm": visited}


def _wavelength_list(values: Sequence[float]) -> list[float]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or not values:
        raise ValueError(f"filters_nm must be a non-empty list of wavelengths in nm, "
                         f"got {values!r}")
    try:
        wavelengths = [float(v) for v in values]
    except (TypeError, ValueError):
        raise ValueError(f"filters_nm must hold numbers (nm), got {values!r}") from None
    if not all(math.isfinite(v) and v > 0 for v in wavelengths):
        raise ValueError(f"filters_nm must hold positive wavelengths in nm, got {values!r}")
    return wavelengths
