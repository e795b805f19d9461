"""Colorimetry of the previews: illuminants on bands against analytic integrals, CIE 1931 white
points, sRGB and ΔE2000 against published values."""
from __future__ import annotations

import math

import colour as colour_science
import numpy as np
import pytest
from scipy.integrate import quad

from processing.brrdf import colour, optics
from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import band_edges, default_grid

GRID = default_grid()


# -- illuminants by name ---------------------------------------------------------------------------
@pytest.mark.parametrize("name, expected", [("D65", "D65"), ("d65", "D65"), ("A", "A"),
                                            ("F11", "F11"), ("blackbody:5600", "blackbody:5600"),
                                            ("BlackBody:2856K", "blackbody:2856"),
                                            ("led:400", "led:400"), ("led:385nm", "led:385")])
def test_illuminants_by_name(name, expected):
    source = colour.illuminant(name)
    assert source.name == expected
    assert source.power.shape == source.wavelengths_nm.shape and np.all(source.power >= 0)


@pytest.mark.parametrize("name", ["D66", "", "blackbody", "blackbody:", "blackbody:abc",
                                  "blackbody:10", "blackbody:nan", "led:100", "led:-400",
                                  "led:inf", "sodium:589", "led:400k",
                                  "blackbody:5600nm"])
def test_unknown_or_out_of_range_illuminants_are_refused_in_one_line(name):
    with pytest.raises(BrrdfError) as info:
        colour.illuminant(name)
    assert "\n" not in str(info.value) and "illuminant" in str(info.value)


def test_tabulated_illuminants_are_colour_sciences():
    for name, key in (("D65", "D65"), ("A", "A"), ("F11", "FL11")):
        table = colour_science.SDS_ILLUMINANTS[key]
        source = colour.illuminant(name)
        np.testing.assert_array_equal(source.power, table.values)
        np.testing.assert_array_equal(source.wavelengths_nm, table.wavelengths)


# -- band integration ------------------------------------------------------------------------------
def test_band_energy_of_a_flat_spectrum_is_the_band_width():
    flat = colour.Illuminant("flat", np.array([300.0, 800.0]), np.array([2.0, 2.0]))
    energy = flat.band_energy(GRID.excitation_nm)
    np.testing.assert_allclose(energy, 2.0 * np.diff(band_edges(GRID.excitation_nm)),
                               rtol=1e-12)
    # a source that stops inside a band only counts its part, nothing outside its table
    half = colour.Illuminant("half", np.array([300.0, 500.0]), np.array([1.0, 1.0]))
    energy = half.band_energy(np.array([480.0, 500.0, 520.0]))
    np.testing.assert_allclose(energy, [20.0, 10.0, 0.0], atol=1e-3)


def test_led_matches_the_goniometer_and_integrates_to_the_gaussian():
    assert colour.led_fwhm_nm(400.0) == pytest.approx(optics.led_fwhm_nm(400.0)) == 13.0
    assert colour.led_fwhm_nm(300.0) == 10.0 and colour.led_fwhm_nm(600.0) == 15.0
    led = colour.illuminant("led:400")
    # half the peak at ±FWHM/2 = ±6.5 nm
    np.testing.assert_allclose(np.interp([393.5, 400.0, 406.5], led.wavelengths_nm, led.power),
                               [0.5, 1.0, 0.5], rtol=1e-9)
    # ∫ Gaussian = peak · FWHM · √(π / (4 ln 2)); on the 20 nm bands it all lands in 380–420
    total = 13.0 * math.sqrt(math.pi / (4.0 * math.log(2.0)))
    energy = led.band_energy(GRID.excitation_nm)
    assert energy.sum() == pytest.approx(total, rel=1e-4)
    sigma = 13.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))
    inside = math.erf(10.0 / (sigma * math.sqrt(2.0)))             # the share within ±10 nm
    assert energy[GRID.excitation_nm == 400.0][0] == pytest.approx(total * inside, rel=1e-3)


def test_blackbody_bands_follow_plancks_law():
    source = colour.illuminant("blackbody:5600")
    energy = source.band_energy(GRID.excitation_nm)

    def planck(wavelength_nm: float) -> float:          # relative spectral radiance
        lam = wavelength_nm * 1e-9
        return lam ** -5 / math.expm1(1.438776877e-2 / (lam * 5600.0))

    edges = band_edges(GRID.excitation_nm)
    truth = np.array([quad(planck, a, b)[0] for a, b in zip(edges[:-1], edges[1:])])
    np.testing.assert_allclose(energy / energy.sum(), truth / truth.sum(), rtol=2e-4)


# -- CIE 1931, sRGB, CIELAB -----------------------------------------------------------------------
def test_cmf_band_means_on_narrow_bands_are_the_cie_table():
    """On 1 nm bands around the table's own wavelengths the band mean of the linear
    interpolant is ¾ v(λ) + ⅛ (v(λ − 1) + v(λ + 1))."""
    table = colour_science.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    centres = np.arange(400.0, 701.0, 1.0)
    truth = 0.75 * table[centres] + 0.125 * (table[centres - 1] + table[centres + 1])
    np.testing.assert_allclose(colour.xyz_cmfs(centres), truth, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name, key, tolerance", [("D65", "D65", 5e-3), ("A", "A", 5e-3),
                                                  ("F11", "FL11", 3e-2)])
def test_white_points_on_the_20nm_bands_are_the_cie_ones(name, key, tolerance):
    """The 20 nm bands of the default grid keep the CIE white points within 0.5 % for smooth
    spectra, within 3 % for F11's narrow emission lines."""
    source = colour.illuminant(name)
    white = source.band_energy(GRID.emission_nm) @ colour.xyz_cmfs(GRID.emission_nm)
    cie = colour_science.xy_to_XYZ(
        colour_science.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"][key])
    np.testing.assert_allclose(white / white[1], cie, rtol=tolerance)


def test_srgb_of_the_d65_white_and_the_transfer_function():
    d65 = colour_science.xy_to_XYZ(
        colour_science.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])
    np.testing.assert_allclose(colour.xyz_to_linear_srgb(d65), [1.0, 1.0, 1.0], atol=2e-4)
    np.testing.assert_allclose(colour.linear_srgb_to_xyz(colour.xyz_to_linear_srgb(d65)), d65,
                               rtol=1e-12)
    # IEC 61966-2-1: 12.92 x below 0.0031308, 1.055 x^(1/2.4) − 0.055 above; clipped to [0, 1]
    np.testing.assert_allclose(colour.encode_srgb([0.002, 0.5, 1.0, 2.0, -1.0]),
                               [0.02584, 1.055 * 0.5 ** (1 / 2.4) - 0.055, 1.0, 1.0, 0.0],
                               rtol=1e-6)
    # the sRGB CMFs are the XYZ ones through the sRGB matrix
    np.testing.assert_allclose(colour.srgb_cmfs(GRID.emission_nm),
                               colour.xyz_to_linear_srgb(colour.xyz_cmfs(GRID.emission_nm)),
                               atol=1e-12)


def test_delta_e2000_from_xyz_reproduces_sharmas_test_pair():
    """Sharma, Wu and Dalal (2005), pair 1: ΔE00 = 2.0425 between two CIELAB colours."""
    white = colour.illuminant("A").band_energy(GRID.emission_nm) @ colour.xyz_cmfs(
        GRID.emission_nm)                  # any white: the Lab values are relative to it
    xy = colour_science.XYZ_to_xy(white)
    lab = np.array([[50.0, 2.6772, -79.7751], [50.0, 0.0, -82.7485]])
    xyz = colour_science.Lab_to_XYZ(lab, illuminant=xy) * white[1]
    assert colour.delta_e2000(xyz[0], xyz[1], white) == pytest.approx(2.0425, abs=1e-4)
    assert colour.delta_e2000(xyz[0], xyz[0], white) == 0.0
    np.testing.assert_allclose(colour.xyz_to_lab(white, white), [100.0, 0.0, 0.0], atol=1e-9)
    with pytest.raises(BrrdfError):
        colour.xyz_to_lab(xyz[0], [0.0, 0.0, 0.0])


def test_uv_band_lives_below_its_cutoff():
    u = colour.uv_band(GRID.excitation_nm)
    assert np.all(u[GRID.excitation_nm >= 560] == 0.0)
    below = u[GRID.excitation_nm <= 520]
    assert np.all(below > 0) and np.all(np.diff(below) < 0)
    # band means of ((550 − λ)/250)²: exact for a quadratic with the band centred
    assert u[GRID.excitation_nm == 400][0] == pytest.approx((150 / 250) ** 2 + 100 / 3 / 250 ** 2)
