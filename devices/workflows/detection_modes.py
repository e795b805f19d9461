"""Detection parameters per detection mode (edge / peak), as a parameter panel switches them.

The two detectors read different parameters (θ_t, θ_u, θ_α, blur, relit edges for the edge
detector of seed §3.5.2; peak contrast and half width for the peak detector) and want different
shared ones (the edge preset runs the 3×3×3 median, which flattens a stripe a few frames wide;
the peak preset keeps smaller segments and no edge trim). So each mode keeps a whole parameter
set: switching the mode remembers what the user set in the mode left and brings back the other
mode's parameters as last set, or its shipped preset (`default_params_path`) the first time.

`ParamsByMode` is that decision, Qt-free; `widgets.spacetime.params_panel` shows the current
set, saves `to_settings()` with the tab's settings and loads parameter files (in the file's
mode, `use`).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import fields
from typing import Any

from processing.spacetime.params import (DETECTION_MODES, DetectionError, DetectionParams,
                                         default_params_path, load_params)

#: Settings key of the mode left, under which its remembered parameters are stored.
REMEMBERED = "remembered"

def shipped_preset(mode: str) -> DetectionParams:
    """The shipped preset of ``mode``; the built-in defaults in that mode if it is unreadable."""
    try:
        params = load_params(default_params_path(mode))
    except DetectionError:
        params = DetectionParams()
    return params.with_changes(mode=mode)


class ParamsByMode:
    """The parameters of the mode in use and those remembered for the other mode.

    Parameters
    ----------
    current
        The parameters in use (their ``mode`` is the current mode).
    preset
        ``mode → parameters`` for a mode never used yet (default: `shipped_preset`).
    """

    def __init__(self, current: DetectionParams,
                 preset: Callable[[str], DetectionParams] = shipped_preset):
        self.current = current
        self._preset = preset
        self._remembered: dict[str, DetectionParams] = {}

    @property
    def mode(self) -> str:
        return self.current.mode

    def remembered(self, mode: str) -> DetectionParams | None:
        """What ``mode`` was left with, if it was used and is not the current mode."""
        return None if mode == self.mode else self._remembered.get(mode)

    def switch(self, mode: str, edited: DetectionParams | None = None) -> DetectionParams:
        """Use ``mode`` from now on and return its parameters (its last ones, else its preset).

        ``edited`` is what the panel shows for the mode left (default: `current`); it is
        remembered for switching back.
        """
        if mode not in DETECTION_MODES:
            raise DetectionError(f"detection mode must be one of {DETECTION_MODES}, "
                                 f"got {mode!r}")
        left = edited if edited is not None else self.current
        if mode == left.mode:
            self.current = left
            return left
        self._remembered[left.mode] = left
        self.current = self._remembered.pop(mode, None) or self._preset(mode)
        return self.current

    def use(self, params: DetectionParams, edited: DetectionParams | None = None) -> None:
        """Use ``params`` (a loaded file's, in its own mode) from now on; ``edited`` (default:
        `current`) is remembered when the mode changes, as a switch would."""
        left = edited if edited is not None else self.current
        if left.mode != params.mode:
            self._remembered[left.mode] = left
        self._remembered.pop(params.mode, None)
        self.current = params

    # settings ----------------------------------------------------------------------------------
    def to_settings(self) -> dict[str, Any]:
        """Flat ``key → value`` for QSettings: the current parameters as ``field`` (so older
        settings without a mode read as edge parameters) and the other mode's remembered ones
        as ``remembered/MODE/field``; ``laser_direction`` is not a field the panel edits."""
        values = _flat(self.current)
        for mode, params in self._remembered.items():
            if mode != self.mode:
                values.update({f"{REMEMBERED}/{mode}/{key}": value
                               for key, value in _flat(params).items()})
        return values

    @classmethod
    def from_settings(cls, values: Mapping[str, Any],
                      preset: Callable[[str], DetectionParams] = shipped_preset) -> ParamsByMode:
        """The parameters `to_settings` stored; a missing or unusable value (a hand-edited or
        older settings file) keeps the mode's preset value, an unknown mode means edge."""
        mode = values.get("mode", "edge")
        mode = mode if mode in DETECTION_MODES else "edge"
        chosen = cls(params_from_values(values, preset(mode)), preset)
        for other in DETECTION_MODES:
            prefix = f"{REMEMBERED}/{other}/"
            stored = {key[len(prefix):]: value for key, value in values.items()
                      if key.startswith(prefix)}
            if other != mode and stored:
                chosen._remembered[other] = params_from_values(stored, preset(other))
        return chosen


def _flat(params: DetectionParams) -> dict[str, Any]:
    values = params.to_dict()
    del values["laser_direction"]
    return values


def params_from_values(values: Mapping[str, Any], base: DetectionParams) -> DetectionParams:
    """``base`` with the fields of ``values`` that parse as the field's type and are valid
    (settings come back as strings from an INI file); the rest — and ``mode`` — stay."""
    params = base
    for field in fields(DetectionParams):
        if field.name in ("mode", "laser_direction") or field.name not in values:
            continue
        value = _parse(values[field.name], getattr(base, field.name))
        if value is None:
            continue
        try:
            params = params.with_changes(**{field.name: value})
        except DetectionError:
            continue
    return params


def _parse(value: Any, like: Any) -> Any:
    """``value`` as the type of ``like`` (bool, int, float, str), or None when it is not one."""
    try:
        if isinstance(like, bool):
            text = str(value).strip().lower()
            return {"true": True, "1": True, "false": False, "0": False}.get(text)
        if isinstance(like, int):
            number = float(value)
            return int(number) if number.is_integer() else None
        if isinstance(like, float):
            return float(value)
        return str(value)
    except (TypeError, ValueError):
        return None
