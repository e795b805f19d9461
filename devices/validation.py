"""Checks every plugin applies to its profile settings and arguments (errors name the value)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from processing.numbers import finite_number


def require_finite(name: str, value: float) -> float:
    """``float(value)``, or `ValueError` naming ``name`` when it is not a finite number."""
    return finite_number(name, value)


def reject_unknown_settings(plugin_name: str, settings: Mapping[str, Any],
                            known: frozenset[str]) -> None:
    """Raise `ValueError` naming any profile setting the plugin does not understand (a typo)."""
    unknown = sorted(set(settings) - known)
    if unknown:
        raise ValueError(f"{plugin_name}: unknown setting(s) {', '.join(map(repr, unknown))}; "
                         f"known settings: {', '.join(sorted(known)) or 'none'}")


def validate_roi(roi: Any, sensor_shape: tuple[int, int]) -> tuple[int, int, int, int] | None:
    """Check an (x, y, width, height) ROI against ``sensor_shape`` (rows, cols).

    Raises
    ------
    ValueError
        Naming the ROI and the sensor size when it is malformed or leaves the sensor.
    """
    if roi is None:
        return None
    try:
        x, y, width, height = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(f"roi must be (x, y, width, height) or None, got {roi!r}") from None
    rows, cols = sensor_shape
    if x < 0 or y < 0 or width < 1 or height < 1 or x + width > cols or y + height > rows:
        raise ValueError(f"roi {tuple(roi)!r} does not fit the {cols}×{rows} sensor (x, y ≥ 0, "
                         "width, height ≥ 1, x + width ≤ columns, y + height ≤ rows)")
    return (x, y, width, height)
