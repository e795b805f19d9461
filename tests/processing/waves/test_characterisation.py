"""The gain-table merge of the actuator characterisation: measured rows replace the old table
over the measured band, the rest of the table stays."""
from __future__ import annotations

import numpy as np
import pytest

from processing.waves.actuators import load_actuator
from processing.waves.characterisation import GainMeasurement, merge_gain_table


def measurement(frequency_hz: float, gain: float) -> GainMeasurement:
    return GainMeasurement(frequency_hz, 0.05, 12.0, 0.01, gain)


def test_measured_rows_replace_the_table_inside_the_band_and_the_rest_stays():
    tank = load_actuator("tank")
    measured = [measurement(22.0, 3e-4), measurement(18.0, 1e-4), measurement(20.0, 2e-4)]
    merged = merge_gain_table(tank, measured)
    f, g = merged.gain_frequency_hz, merged.gain_m_per_unit
    inside = (f >= 18.0) & (f <= 22.0)
    assert f[inside].tolist() == [18.0, 20.0, 22.0]          # sorted, old rows inside gone
    assert g[inside].tolist() == [1e-4, 2e-4, 3e-4]
    old_f, old_g = tank.gain_frequency_hz, tank.gain_m_per_unit
    outside = (old_f < 18.0) | (old_f > 22.0)
    np.testing.assert_array_equal(f[~inside], old_f[outside])
    np.testing.assert_array_equal(g[~inside], old_g[outside])
    assert np.all(np.diff(f) > 0)
    assert merged.gain_source == "characterised 18–22 Hz"
    assert merged.gain(19.0) == pytest.approx(1.5e-4)        # interpolated between the rows
    assert merged.gain(15.0) == pytest.approx(float(tank.gain(15.0)))
    # the input profile is unchanged
    np.testing.assert_array_equal(tank.gain_frequency_hz, old_f)
    assert tank.gain_source != merged.gain_source


def test_a_measurement_beyond_the_old_table_extends_it():
    small = load_actuator("small")
    top = float(small.gain_frequency_hz[-1])
    merged = merge_gain_table(small, [measurement(top + 10.0, 1e-5)])
    assert merged.gain_frequency_hz[-1] == top + 10.0
    np.testing.assert_array_equal(merged.gain_frequency_hz[:-1], small.gain_frequency_hz)


@pytest.mark.parametrize("measured, match", [
    ([], "at least one"),
    ([measurement(20.0, 1e-4), measurement(20.0, 2e-4)], "20 Hz was measured more than once"),
    ([measurement(20.0, 0.0)], "gain at 20 Hz must be a positive"),
    ([measurement(20.0, float("nan"))], "gain at 20 Hz"),
])
def test_bad_measurements_are_refused(measured, match):
    with pytest.raises(ValueError, match=match):
        merge_gain_table(load_actuator("tank"), measured)
