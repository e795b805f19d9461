"""Sensor noise: mean and variance follow Poisson shot noise plus Gaussian read noise."""
from __future__ import annotations

import numpy as np
import pytest

from processing.optics.beer_lambert import absorbed_density, transmitted_fraction
from processing.optics.sensor import SensorModel, expected_dn_moments, expose


@pytest.mark.parametrize("electrons", [40.0, 900.0, 12000.0])
@pytest.mark.parametrize("bit_depth", [12, 14])
def test_noise_mean_and_variance_match_poisson_plus_read_noise(electrons, bit_depth):
    sensor = SensorModel(bit_depth=bit_depth, read_noise_e=5.0)
    image = expose(np.full((400, 500), electrons), sensor, np.random.default_rng(1))
    mean, variance = expected_dn_moments(electrons, sensor)
    quantisation = 1.0 / 12.0                     # rounding adds a uniform ±0.5 DN
    assert image.dtype == np.uint16
    assert image.mean() == pytest.approx(mean, rel=0.03)
    assert image.astype(float).var() == pytest.approx(variance + quantisation, rel=0.03)


def test_full_scale_clips_and_the_same_seed_gives_the_same_image():
    sensor = SensorModel()
    image = expose(np.full((8, 8), 1e6), sensor, np.random.default_rng(0))
    assert (image == 4095).all()
    a = expose(np.full((8, 8), 500.0), sensor, np.random.default_rng(3))
    b = expose(np.full((8, 8), 500.0), sensor, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


def test_beer_lambert():
    assert transmitted_fraction(100.0, 0.01) == pytest.approx(np.exp(-1.0))
    assert absorbed_density(0.0, 0.02) == pytest.approx(0.02)
    with pytest.raises(ValueError, match="attenuation_per_mm"):
        transmitted_fraction(1.0, -1.0)


def test_bad_bit_depth_is_rejected():
    with pytest.raises(ValueError, match="bit_depth"):
        SensorModel(bit_depth=10)


@pytest.mark.parametrize("bit_depth", [12, 14])
def test_the_compiled_quantisation_equals_numpy_bit_for_bit(bit_depth, monkeypatch):
    from processing.optics import sensor as module

    assert module._quantise() is not None
    model = SensorModel(bit_depth=bit_depth, read_noise_e=40.0, black_level_dn=0)
    rng = np.random.default_rng(2)
    # dark, mid-scale, past full well (clipped) and negative means (clipped to 0)
    electrons = np.concatenate([rng.uniform(-5, 30, 50_000), rng.uniform(0, 25_000, 50_000),
                                np.full(1000, 40_000.0)]).astype(np.float32).reshape(101, -1)
    fast = expose(electrons, model, np.random.default_rng([3, 1]))
    monkeypatch.setenv("LTSTUDIO_RENDER", "numpy")
    slow = expose(electrons, model, np.random.default_rng([3, 1]))
    assert fast.dtype == slow.dtype == np.uint16 and fast.shape == electrons.shape
    assert np.array_equal(fast, slow)
    assert fast.min() == 0 and fast.max() == model.max_dn                # both clips hit
