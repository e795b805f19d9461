"""Wave-synthesis presets: the reflectance to show and how to drive it, as a small JSON file.

::

    {"format": 1, "alpha_x": 0.08, "alpha_y": 0.03, "terms": 5, "level": 0.8,
     "actuator": "small", "frequencies_x_hz": [...], "frequencies_y_hz": [...]}

``alpha_x``, ``alpha_y`` (Ward α), ``level`` (output level, fraction of full scale) and
``terms`` (sines per axis) are required; ``actuator`` (a profile key) and the two frequency
lists (a custom set) are optional. Reading never executes anything and names the file and the
field of any bad value; writing is atomic.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from processing.io.atomic import atomic_write_text
from processing.io.files import read_json_file

PRESET_FORMAT = 1
MAX_TERMS = 16


class PresetError(ValueError):
    """A bad wave preset: the message names the file and the field."""


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def check_preset(data: Any, source: str = "preset") -> dict[str, Any]:
    """``data`` if it is a valid preset mapping; else `PresetError` naming ``source``."""
    if not isinstance(data, dict):
        raise PresetError(f"{source}: not a wave preset (a JSON {type(data).__name__}, "
                          "not an object)")
    if data.get("format") != PRESET_FORMAT:
        raise PresetError(f"{source}: field format must be {PRESET_FORMAT}, "
                          f"got {data.get('format')!r}")
    for key in ("alpha_x", "alpha_y", "level"):
        value = data.get(key)
        if not _is_number(value) or value < 0:
            raise PresetError(f"{source}: field {key} must be a number >= 0, got {value!r}")
    terms = data.get("terms")
    if isinstance(terms, bool) or not isinstance(terms, int) or not 1 <= terms <= MAX_TERMS:
        raise PresetError(f"{source}: field terms must be an integer 1 … {MAX_TERMS}, "
                          f"got {terms!r}")
    for key in ("frequencies_x_hz", "frequencies_y_hz"):
        values = data.get(key)
        if values is not None and (not isinstance(values, list) or not all(
                _is_number(v) and v > 0 for v in values)):
            raise PresetError(f"{source}: field {key} must be a list of positive frequencies")
    if not isinstance(data.get("actuator", ""), str):
        raise PresetError(f"{source}: field actuator must be a profile name")
    return data


def read_preset(path: str | Path) -> dict[str, Any]:
    """Read and check a preset file (with its ``format``); `PresetError` names the file and
    the field."""
    path = Path(path)
    return check_preset(read_json_file(path, "wave preset", PresetError), str(path))


def write_preset(path: str | Path, data: dict[str, Any]) -> Path:
    """Write a preset (JSON, ``format`` added) atomically; returns the path.

    Raises
    ------
    PresetError
        ``data`` is not a valid preset (nothing is written).
    """
    document = {**data, "format": PRESET_FORMAT}
    check_preset(document, str(path))
    return atomic_write_text(path, json.dumps(document, indent=2, allow_nan=False))
