"""Grouping capture records into the captures of each orientation (`captures.group_captures`)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from processing.calibration.captures import group_captures
from processing.calibration.errors import CalibrationError


def _records(*metas):
    return [{"frame": i, "metadata": m} for i, m in enumerate(metas)]


def _frames(count):
    return [np.full((4, 6), 10 * i, np.uint16) for i in range(count)]


def test_records_are_grouped_by_orientation_with_sheets_background_and_bit_depth():
    metas = [{"role": "target", "angle_index": 1, "angle_rad": math.pi},
             {"role": "sheet", "angle_index": 1, "sheet": 40},
             {"role": "target", "angle_index": 0, "angle_rad": 0.0,
              "camera_extra": {"bit_depth": 12}},
             {"role": "sheet", "angle_index": 0, "camera_extra": {"sheet": 7.5}},
             {"role": "background", "angle_index": 0},
             {"role": "probe"},                                    # not a calibration capture
             {"role": "sheet", "angle_index": 0, "sheet": 9}]
    frames = _frames(len(metas))
    captures, used, bit_depth = group_captures(_records(*metas), frames.__getitem__, "run")
    assert [c.name for c in captures] == ["orientation 0°", "orientation 180°"]
    first, second = captures
    assert first.angle_rad == 0.0 and second.angle_rad == math.pi
    np.testing.assert_array_equal(first.target_image, frames[2])
    assert sorted(first.sheets) == [7.5, 9.0] and isinstance(next(iter(second.sheets)), float)
    np.testing.assert_array_equal(first.sheets[9.0], frames[6])
    np.testing.assert_array_equal(first.background, frames[4])
    assert second.background is None and list(second.sheets) == [40.0]
    assert used == {"orientation 0°": [2, 3, 4, 6], "orientation 180°": [0, 1]}
    assert bit_depth == 12


@pytest.mark.parametrize("metas, reason", [
    ([{"role": "probe"}], "run: no calibration captures"),
    ([{"role": "target", "angle_index": 0}], "run: orientation 0 has no turntable angle"),
    ([{"role": "sheet", "angle_index": 0, "angle_rad": 0.0, "sheet": 1}],
     "run: orientation 0° has no target frame"),
    ([{"role": "target", "angle_index": 0, "angle_rad": 0.0},
      {"role": "sheet", "angle_index": 0}], "run: frame 1 is a sheet capture without a sheet"),
])
def test_incomplete_records_are_refused_naming_the_source(metas, reason):
    with pytest.raises(CalibrationError, match=reason):
        group_captures(_records(*metas), _frames(len(metas)).__getitem__, "run")
