"""The calibration file under hypothesis: any valid calibration round-trips exactly; any damage
to the file is read as a valid calibration or refused with `CalibrationError`, nothing else."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from processing.calibration.calibration_file import (MAX_SHEET_DEGREE, ScannerCalibration,
                                                     load_calibration, save_calibration)
from processing.calibration.errors import CalibrationError
from processing.calibration.rays import RayField
from processing.calibration.sheets import SheetModel
from tests.hostile import mutated, read_damaged

TERMS = [(ix, iy) for ix in range(MAX_SHEET_DEGREE + 1) for iy in range(MAX_SHEET_DEGREE + 1)
         if ix + iy <= MAX_SHEET_DEGREE]
finite = st.floats(-1e6, 1e6, allow_nan=False)
json_values = st.recursive(st.none() | st.booleans() | st.integers(-10 ** 9, 10 ** 9)
                           | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
                           lambda c: st.lists(c, max_size=3) | st.dictionaries(
                               st.text(max_size=5), c, max_size=3), max_leaves=8)


@st.composite
def calibrations(draw) -> ScannerCalibration:
    height, width = draw(st.integers(1, 4)), draw(st.integers(1, 5))
    origin = draw(hnp.arrays(np.float64, (height, width, 3), elements=finite))
    direction = draw(hnp.arrays(np.float64, (height, width, 3),
                                elements=st.floats(-1, 1, allow_nan=False)))
    direction[np.linalg.norm(direction, axis=-1) < 1e-3] = [0.0, 0.0, 1.0]
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    uncalibrated = draw(hnp.arrays(bool, (height, width)))
    origin[uncalibrated], direction[uncalibrated] = np.nan, np.nan
    residual = draw(hnp.arrays(np.float64, (height, width), elements=st.floats(0, 10)))
    exponents = np.array(draw(st.lists(st.sampled_from(TERMS), min_size=1, max_size=len(TERMS),
                                       unique=True)), dtype=np.int64)
    t_degree = draw(st.integers(0, 3))
    coefficients = draw(hnp.arrays(np.float64, (len(exponents), t_degree + 1), elements=finite))
    low = draw(hnp.arrays(np.float64, 3, elements=st.floats(-1e3, 0)))
    high = low + draw(hnp.arrays(np.float64, 3, elements=st.floats(1, 1e3)))
    laser = draw(st.none() | hnp.arrays(np.float32, (height, width, 2),
                                        elements=st.floats(-1, 1, width=32)))
    extra = draw(st.dictionaries(st.text(min_size=1, max_size=6).map("x_".__add__),
                                 json_values, max_size=4))
    return ScannerCalibration(RayField(origin, direction, residual,
                                       np.full((height, width), 2)),
                              SheetModel(exponents, coefficients, f"random-t{t_degree}"),
                              np.stack([low, high]), {"created": "2024-01-01", **extra}, laser)



@settings(max_examples=120, deadline=None)
@given(calibrations())
def test_a_valid_calibration_round_trips_exactly(module_tmp_path, calibration):
    path = save_calibration(module_tmp_path / "calib.npz", calibration)
    loaded = load_calibration(path, expected_resolution=calibration.resolution)
    for name in ("origin", "direction", "residual_mm"):
        np.testing.assert_array_equal(getattr(loaded.rays, name),
                                      getattr(calibration.rays, name))
    np.testing.assert_array_equal(loaded.sheets.exponents, calibration.sheets.exponents)
    np.testing.assert_array_equal(loaded.sheets.coefficients, calibration.sheets.coefficients)
    np.testing.assert_array_equal(loaded.volume_bounds_mm, calibration.volume_bounds_mm)
    if calibration.laser_direction is None:
        assert loaded.laser_direction is None
    else:
        np.testing.assert_array_equal(loaded.laser_direction, calibration.laser_direction)
    # the metadata as JSON writes it (tuples become lists), with what saving adds
    assert {k: v for k, v in loaded.metadata.items() if k.startswith("x_") or k == "created"} \
        == json.loads(json.dumps(calibration.metadata))
    assert loaded.metadata["camera_resolution"] == list(calibration.resolution)


@pytest.fixture(scope="module")
def valid_bytes(module_tmp_path) -> bytes:
    vv, uu = np.mgrid[0:3, 0:4].astype(float)
    origin = np.stack([uu, vv, np.zeros_like(uu)], axis=-1)
    direction = np.broadcast_to([0.0, 0.0, 1.0], origin.shape).copy()
    calibration = ScannerCalibration(RayField(origin, direction, np.zeros(uu.shape),
                                              np.full(uu.shape, 2)),
                                     SheetModel(np.array([[0, 0], [1, 0]]),
                                                np.array([[1.0, 2.0], [0.1, 0.0]]), "plane-t1"),
                                     np.array([[-5.0, -5, -5], [5, 5, 5]]),
                                     laser_direction=np.zeros((3, 4, 2), np.float32))
    return save_calibration(module_tmp_path / "valid.npz", calibration).read_bytes()


@settings(max_examples=400, deadline=None)
@given(st.data())
def test_a_damaged_calibration_is_read_or_refused(module_tmp_path, valid_bytes, data):
    loaded = read_damaged(load_calibration, module_tmp_path / "damaged.npz",
                          data.draw(mutated(valid_bytes)), CalibrationError)
    assert loaded is None or loaded.resolution == (4, 3)
