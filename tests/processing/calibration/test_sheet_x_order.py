"""The sheet model's order in x follows the target planes any one sheet was seen on
(`scanner_fit.fit_sheets`): volume-mode plates meet a sheet in one vertical line each, and
each sheet crosses two of the four plates."""
from __future__ import annotations

import math

import numpy as np

from processing.calibration.scanner_fit import OrientationDetections, fit_sheets


def _sheet_z(x, y, t):
    """Planes through a vertical axis at x = 437 mm, slightly curved in y (cf. the side wall)."""
    theta = math.radians(-6 + 12 * t / 255)
    return (437.0 - x) * math.tan(theta) * (1 + 2e-6 * (y - 25) ** 2)


def _orientation(angle_deg, sheets, x_of_t):
    y = np.linspace(5, 50, 40)
    curves = {}
    for t in sheets:
        x = np.full_like(y, x_of_t(t))
        curves[float(t)] = np.column_stack([x, y, _sheet_z(x, y, t)])
    return OrientationDetections(math.radians(angle_deg), None, None, np.zeros((1, 1, 3)),
                                 curve_world=curves)


class _Capture:
    def __init__(self, sheets):
        self.sheets = {float(t): None for t in sheets}


def test_sheets_seen_on_two_planes_keep_the_model_linear_in_x():
    front, back = range(30, 110, 8), range(140, 220, 8)
    orientations = [_orientation(340, front, lambda t: -20 + 0.5 * (t - 30)),
                    _orientation(320, front, lambda t: 5 + 0.4 * (t - 30)),
                    _orientation(160, back, lambda t: -30 + 0.5 * (t - 140)),
                    _orientation(140, back, lambda t: -5 + 0.4 * (t - 140))]
    fit = fit_sheets(orientations, [_Capture(front), _Capture(back)])
    excluded = {c["model"]: c.get("error", "") for c in fit.report["candidates"]}
    assert "2 target plane(s)" in excluded["cubic-t3"]      # four planes, two per sheet
    assert fit.model.name.startswith("eq3.4")
    # the chosen model predicts the true sheets between and beyond the crossings
    x, y = np.meshgrid(np.linspace(-30, 30, 7), np.linspace(5, 50, 5))
    for t in (40.0, 100.0, 125.0, 180.0):
        assert np.abs(fit.model.evaluate(x, y, t) - _sheet_z(x, y, t)).max() < 0.01


def test_sheets_seen_on_four_planes_may_use_the_cubic_model():
    sheets = range(30, 220, 12)
    orientations = [_orientation(a, sheets, lambda t, k=k: -30 + 20 * k + 0.01 * t)
                    for k, a in enumerate((340, 320, 160, 140))]
    fit = fit_sheets(orientations, [_Capture(sheets)] * 4)
    assert all("error" not in c for c in fit.report["candidates"])
