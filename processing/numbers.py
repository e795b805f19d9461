"""Checks of numbers given from outside (settings, files, arguments); errors name the value."""
from __future__ import annotations

import math


def finite_number(name: str, value: object, error: type[Exception] = ValueError) -> float:
    """``float(value)``, or ``error`` naming ``name`` when it is not a finite number."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise error(f"{name} must be finite, got {value!r}")
    return number
