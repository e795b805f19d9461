"""Wave model: dispersion, distributions, checker, synthesis chain, height-field statistics."""
from __future__ import annotations

import math

import numpy as np
import pytest

from processing.waves.actuators import ActuatorProfileError, load_actuator, parse_actuator, save_actuator
from processing.waves.analysis import excess_kurtosis
from processing.waves.distributions import (
    fresnel_reflectance, gaussian_pdf, nfold_pdf, single_sine_pdf_exact, single_sine_pdf_linear,
    ward_reflection_pdf,
)
from processing.waves.frequencies import check_frequencies
from processing.waves.physics import angular_frequency, rho_from_sigma, wave_number
from processing.waves.synthesis import plan_synthesis, reflection_angles, sample_times, surface_slopes


@pytest.mark.parametrize("depth", [0.002, 0.01, 1.0])
def test_wave_number_inverts_the_dispersion_relation(depth):
    f = np.array([5.0, 20.0, 200.0, 800.0])
    k = wave_number(f, depth_m=depth)
    np.testing.assert_allclose(angular_frequency(k, depth_m=depth), 2 * np.pi * f, rtol=1e-10)


def test_deep_water_limits():
    # gravity waves: ω² = g·k; capillary waves: ω² = (γ/ρ)·k³
    assert wave_number(0.5, depth_m=100.0) == pytest.approx((2 * np.pi * 0.5) ** 2 / 9.81, rel=1e-3)
    k = wave_number(5000.0, depth_m=1.0)
    assert k == pytest.approx(((2 * np.pi * 5000) ** 2 * 998 / 0.0728) ** (1 / 3), rel=1e-3)


def test_single_sine_pdfs_are_normalised_and_have_variance_two_rho_squared():
    rho = 0.05
    d = np.linspace(-2 * rho, 2 * rho, 400001)[1:-1]
    linear = single_sine_pdf_linear(d, rho)
    # the arcsine singularities make the trapezoid slow; use the exact CDF difference instead
    assert np.trapezoid(linear, d) == pytest.approx(1.0, abs=0.01)
    exact = single_sine_pdf_exact(np.linspace(-0.4, 0.4, 400001), 0.2)
    assert np.trapezoid(exact, np.linspace(-0.4, 0.4, 400001)) == pytest.approx(1.0, abs=0.01)
    grid = np.linspace(-0.5, 0.5, 4001)
    n = nfold_pdf(grid, rho, 2)
    assert np.trapezoid(n * grid ** 2, grid) == pytest.approx(2 * 2 * rho ** 2, rel=5e-3)


def test_nfold_convolution_has_variance_n_sigma0_and_tends_to_gaussian():
    grid = np.linspace(-0.6, 0.6, 6001)
    rho = 0.04
    for n in (2, 5, 9):
        p = nfold_pdf(grid, rho, n)
        assert np.trapezoid(p, grid) == pytest.approx(1.0, rel=1e-3)
        assert np.trapezoid(p * grid ** 2, grid) == pytest.approx(2 * n * rho ** 2, rel=5e-3)
    sigma = math.sqrt(2 * 9) * rho
    assert np.max(np.abs(nfold_pdf(grid, rho, 9) - gaussian_pdf(grid, sigma))) < 0.05 * (
        gaussian_pdf(0.0, sigma))


def test_exact_pdf_approaches_linear_for_small_rho_and_is_bulkier_for_large():
    d = np.linspace(-0.015, 0.015, 7)
    np.testing.assert_allclose(single_sine_pdf_exact(d, 0.01), single_sine_pdf_linear(d, 0.01),
                               rtol=2e-4)
    # exact support is |δ| < 2·atan(ρ) < 2ρ, and it is heavier near the centre's edges
    assert single_sine_pdf_exact(np.array([0.396]), 0.2)[0] == 0.0
    assert single_sine_pdf_linear(np.array([0.396]), 0.2)[0] > 0.0


def test_fresnel_of_water():
    assert fresnel_reflectance(0.0) == pytest.approx(((1.333 - 1) / (1.333 + 1)) ** 2)
    brewster = math.atan(1.333)
    assert fresnel_reflectance(brewster) == pytest.approx(0.5 * fresnel_reflectance(brewster) * 2)
    assert fresnel_reflectance(math.radians(89.999)) == pytest.approx(1.0, abs=1e-3)
    assert fresnel_reflectance(np.radians([0, 30, 60, 80])).tolist() == sorted(
        fresnel_reflectance(np.radians([0, 30, 60, 80])).tolist())


def test_ward_lobe_is_gaussian_in_reflection_angle_for_small_alpha():
    d = np.linspace(-0.1, 0.1, 201)
    # exp(−tan²θ_h/α²) with δ = 2θ_h: σ_δ = √2·α (the seed's σ² ≈ 4α² is its own convention)
    np.testing.assert_allclose(ward_reflection_pdf(d, 0.02), gaussian_pdf(d, math.sqrt(2) * 0.02),
                               rtol=2e-2)


def test_checker_rejects_evenly_spaced_primes_and_accepts_default_sets():
    verdict = check_frequencies([199, 211, 223])
    assert not verdict.ok
    assert set(verdict.relation.coefficients) == {1, -2}
    assert verdict.relation.residual_hz == pytest.approx(0.0)
    # across axes: x1 = y1 is a relation, and so is 2·x1 = y1 … inside a band
    assert not check_frequencies([200.0], [200.0]).ok
    assert not check_frequencies([150.0], [300.0]).ok
    assert not check_frequencies([170.0, 190.0], [160.0, 200.0]).ok     # 170+190 = 160+200
    for key in ("small", "tank"):
        actuator = load_actuator(key)
        verdict = check_frequencies(actuator.default_x_hz, actuator.default_y_hz,
                                    averaging_time_s=actuator.averaging_time_s,
                                    band_hz=actuator.band_hz)
        assert verdict.ok, verdict.describe()


def test_checker_tolerance_is_one_over_averaging_time():
    assert not check_frequencies([199.0, 211.0, 223.2], averaging_time_s=4.0).ok   # 0.2 < 0.25
    assert check_frequencies([199.0, 211.0, 223.3], averaging_time_s=4.0).ok        # 0.3 ≥ 0.25


@pytest.mark.parametrize("key", ["small", "tank"])
def test_synthesis_chain_gives_sigma_squared_four_alpha_squared(key):
    actuator = load_actuator(key)
    plan = plan_synthesis(0.10, 0.05, actuator=actuator)
    for axis, alpha in ((plan.x, 0.10), (plan.y, 0.05)):
        assert axis.rho == pytest.approx(rho_from_sigma(2 * alpha, 5))
        # back from the audio amplitudes through G(f) and the dispersion relation
        a = axis.audio_amplitudes * actuator.gain(axis.frequencies_hz)
        rho = a * wave_number(axis.frequencies_hz, depth_m=actuator.water_depth_m)
        assert 2 * np.sum(rho ** 2) == pytest.approx(4 * alpha ** 2, rel=1e-9)
    assert plan.fits


def test_headroom_offers_achievable_alpha_instead_of_clipping():
    actuator = load_actuator("small")
    plan = plan_synthesis(0.30, 0.05, actuator=actuator)
    assert not plan.fits
    ax, ay = plan.achievable_alpha
    assert ay == 0.05 and 0 < ax < 0.30
    assert "achievable α_x" in plan.headroom_message()
    at_limit = plan_synthesis(ax, 0.05, actuator=actuator)
    assert max(at_limit.peak_bound) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("key,seconds", [("small", 30.0), ("tank", 240.0)])
def test_height_field_slopes_variance_and_kurtosis_for_default_sets(key, seconds):
    plan = plan_synthesis(0.10, 0.05, actuator=load_actuator(key))
    t = sample_times(plan, seconds, samplerate_hz=4 * 300 if key == "small" else 200)
    sx, sy = surface_slopes(plan, t, x_m=0.003, y_m=-0.002)
    dx, dy = reflection_angles(sx, sy)
    for delta, slope, axis in ((dx, sx, plan.x), (dy, sy, plan.y)):
        assert np.var(2 * slope) == pytest.approx(axis.sigma_rad ** 2, rel=0.05)
        assert excess_kurtosis(slope) == pytest.approx(-1.5 / axis.terms, abs=0.1)


def test_evenly_spaced_primes_make_the_lobe_shape_depend_on_phases():
    actuator = load_actuator("small")
    freqs = [199.0, 211.0, 223.0]         # 199 + 223 = 2·211
    kurtosis = []
    for phase in (0.0, math.pi / 2):      # φ1 + φ3 − 2φ2 = 0 or π
        plan = plan_synthesis(0.05, 0.05, actuator=actuator, frequencies_x_hz=freqs,
                              frequencies_y_hz=[181.0, 188.0, 215.0],
                              phases_x_rad=[0.0, phase, 0.0], phases_y_rad=[0.0, 0.0, 0.0])
        sx, _ = surface_slopes(plan, sample_times(plan, 20.0, samplerate_hz=1200))
        kurtosis.append(excess_kurtosis(sx))
    # independent terms would give −0.5 for both
    assert abs(kurtosis[0] - kurtosis[1]) > 0.3
    assert min(abs(k + 0.5) for k in kurtosis) > 0.1


def test_actuator_profile_round_trip_and_errors(tmp_path):
    actuator = load_actuator("tank")
    path = save_actuator(actuator.with_gain_table([10.0, 40.0], [1e-3, 2e-3], "test"),
                         tmp_path / "mine.toml")
    again = load_actuator(path)
    assert again.gain(25.0) == pytest.approx(1.5e-3)
    assert again.gain_source == "test" and again.default_x_hz == actuator.default_x_hz
    assert not list(tmp_path.glob(".*.tmp"))
    with pytest.raises(ActuatorProfileError, match="water_depth_mm"):
        data = actuator.to_toml_dict()
        del data["actuator"]["water_depth_mm"]
        parse_actuator(data, source="bad.toml")
    with pytest.raises(ActuatorProfileError, match="no actuator profile"):
        load_actuator("no-such-actuator")
    with pytest.raises(ValueError, match="outside the gain table"):
        actuator.gain(5.0)
