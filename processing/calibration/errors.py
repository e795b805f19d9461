"""The one error type of the calibration numerics."""
from __future__ import annotations


class CalibrationError(ValueError):
    """Bad input or a failed calibration step; the message is one line saying what and why."""
