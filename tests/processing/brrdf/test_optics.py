"""The goniometer's spectral chain: filter pass bands, crosstalk, sources, camera QE."""
from __future__ import annotations

import numpy as np
import pytest

from processing.brrdf import optics
from processing.brrdf.errors import BrrdfError
from processing.brrdf.optics import (CAMERA_LCTF, LED_CENTRES_NM, LIGHT_LCTF, STEP_NM,
                                     WAVELENGTHS_NM, camera_filter, camera_qe, capture_weights,
                                     default_source, led_name, light_filter, source_spectrum,
                                     white_response)

CENTRES_NM = np.arange(400.0, 721.0, 20.0)
FINE_NM = np.arange(300.0, 780.0, 0.01)


def measured_fwhm(wavelengths: np.ndarray, values: np.ndarray) -> float:
    """Full width at half maximum of the peak of ``values``, edges linearly interpolated."""
    peak = int(np.argmax(values))
    half = values[peak] / 2.0
    left = peak
    while values[left - 1] >= half:
        left -= 1
    right = peak
    while values[right + 1] >= half:
        right += 1
    x_left = np.interp(half, [values[left - 1], values[left]],
                       [wavelengths[left - 1], wavelengths[left]])
    x_right = np.interp(half, [values[right + 1], values[right]],
                        [wavelengths[right + 1], wavelengths[right]])
    return float(x_right - x_left)


def expected_fwhm(centre_nm: float) -> float:
    """The documented VIS-10-like band: 10 nm up to 550 nm, ∝ λ² above."""
    return 10.0 if centre_nm <= 550.0 else 10.0 * (centre_nm / 550.0) ** 2


@pytest.mark.parametrize("centre", CENTRES_NM)
def test_pass_band_peaks_at_its_centre_with_the_documented_fwhm(centre):
    for model in (LIGHT_LCTF, CAMERA_LCTF):
        fine = model.transmission(centre, FINE_NM)
        assert FINE_NM[np.argmax(fine)] == pytest.approx(centre, abs=0.01)
        assert measured_fwhm(FINE_NM, fine) == pytest.approx(expected_fwhm(centre), abs=0.05)
    coarse = light_filter(centre)
    assert WAVELENGTHS_NM[np.argmax(coarse)] == centre
    assert np.array_equal(camera_filter(centre), CAMERA_LCTF.transmission(centre))


def test_fwhm_stays_within_10_to_20_nm_over_the_tuning_range():
    widths = [measured_fwhm(FINE_NM, LIGHT_LCTF.transmission(c, FINE_NM))
              for c in np.arange(400.0, 721.0, 10.0)]
    assert min(widths) >= 10.0 - 0.05 and max(widths) <= 20.0
    assert widths[-1] > 15.0                                  # the red bands are wider


def test_peak_transmission_is_10_to_40_percent_in_the_blue_and_rises_to_the_red():
    blue = np.array([light_filter(c).max() for c in np.arange(400.0, 501.0, 10.0)])
    assert np.all((blue >= 0.10) & (blue <= 0.40)), blue
    assert blue[0] == pytest.approx(0.11, abs=0.005)
    peaks = np.array([light_filter(c).max() for c in CENTRES_NM])
    assert np.all(np.diff(peaks) > 0)
    assert peaks[-1] > 0.5


@pytest.mark.parametrize("centre", [420.0, 500.0, 600.0, 700.0])
def test_crosstalk_to_the_neighbouring_band_and_out_of_band_leakage(centre):
    transmission = light_filter(centre)
    peak = transmission.max()
    neighbours = transmission[np.isin(WAVELENGTHS_NM, [centre - 20.0, centre + 20.0])] / peak
    assert np.all((neighbours > 0.003) & (neighbours < 0.02)), neighbours
    two_bands = transmission[np.isin(WAVELENGTHS_NM, [centre - 40.0, centre + 40.0])] / peak
    assert np.all(two_bands < 0.004), two_bands
    far = np.abs(WAVELENGTHS_NM - centre) >= 150.0
    floor = LIGHT_LCTF.leakage * LIGHT_LCTF.peak_transmission(WAVELENGTHS_NM[far])
    # far from the band: the leakage floor plus the last of the side-lobe wings
    assert np.all(transmission[far] >= floor)
    assert np.all(transmission[far] / peak < 2e-3)
    # most of the light is in the main lobe; the side lobes carry a few per cent
    in_band = np.abs(WAVELENGTHS_NM - centre) <= LIGHT_LCTF.fwhm_nm(centre)
    assert 0.02 < transmission[~in_band].sum() / transmission.sum() < 0.15


def test_white_crosstalk_between_neighbouring_pairs_is_slight_in_the_blue_and_green():
    for centre in (440.0, 500.0, 560.0, 600.0):
        ratio = white_response(centre, centre - 20.0, "xenon") / white_response(
            centre, centre, "xenon")
        assert 0.005 < ratio < 0.03, (centre, ratio)


def test_filter_outside_its_range_is_refused():
    with pytest.raises(BrrdfError, match="light filter: centre_nm 380"):
        light_filter(380.0)
    with pytest.raises(BrrdfError, match="camera filter"):
        camera_filter(730.0)
    with pytest.raises(BrrdfError, match="centre_nm"):
        light_filter(float("nan"))


@pytest.mark.parametrize("centre", LED_CENTRES_NM)
def test_led_spectra_are_normalised_gaussians(centre):
    spectrum = source_spectrum(led_name(centre))
    assert spectrum.sum() * STEP_NM == pytest.approx(optics.LED_INTEGRATED_IRRADIANCE, rel=1e-12)
    assert WAVELENGTHS_NM[np.argmax(spectrum)] == centre
    fine = np.interp(FINE_NM, WAVELENGTHS_NM, spectrum)
    assert measured_fwhm(FINE_NM, fine) == pytest.approx(10.0 + (centre - 370) / 10.0, abs=0.2)
    assert 10.0 - 0.2 <= measured_fwhm(FINE_NM, fine) <= 15.0 + 0.2


def test_xenon_is_weak_in_the_blue_and_uv():
    xenon = source_spectrum("xenon")
    at = dict(zip(WAVELENGTHS_NM.tolist(), xenon.tolist()))
    assert at[560.0] == pytest.approx(1.0)
    assert at[380.0] < 0.1 and at[400.0] < 0.35
    assert 0.7 < at[720.0] < 1.1 and 0.9 < at[500.0] < 1.1        # flat in the visible
    # through the light filter the UV LEDs beat the xenon by far (why the seed added them)
    filtered = (light_filter(400.0) * xenon).sum() * STEP_NM
    assert optics.LED_INTEGRATED_IRRADIANCE > 10 * filtered


def test_unknown_source_is_refused():
    with pytest.raises(BrrdfError, match="'uv-led-365' is not a light source"):
        source_spectrum("uv-led-365")


def test_sources_are_read_only():
    with pytest.raises(ValueError):
        source_spectrum("xenon")[0] = 5.0
    with pytest.raises(ValueError):
        camera_qe()[0] = 5.0


def test_camera_qe_is_a_typical_monochrome_ccd_curve():
    qe = camera_qe()
    assert np.all((qe > 0) & (qe < 1))
    assert WAVELENGTHS_NM[np.argmax(qe)] == pytest.approx(500.0, abs=6.0)
    assert qe.max() == pytest.approx(0.62, abs=0.01)
    at = dict(zip(WAVELENGTHS_NM.tolist(), qe.tolist()))
    assert at[400.0] == pytest.approx(0.42) and at[700.0] == pytest.approx(0.36)


def test_capture_weights_multiply_the_chain():
    w_cam, w_light = capture_weights(600.0, 580.0, "xenon")
    expected_cam = (camera_filter(600.0) * camera_qe() * WAVELENGTHS_NM / 560.0 * STEP_NM)
    assert np.allclose(w_cam, expected_cam, rtol=1e-12)
    assert np.allclose(w_light, light_filter(580.0) * source_spectrum("xenon"), rtol=1e-12)


def test_leds_bypass_the_light_filter_and_off_gives_no_light():
    w_cam, w_led = capture_weights(420.0, 600.0, "uv-led-400")
    assert np.array_equal(w_led, source_spectrum("uv-led-400"))
    assert np.array_equal(capture_weights(420.0, None, "uv-led-400")[1], w_led)
    off_cam, off = capture_weights(420.0, 420.0, None)
    assert np.array_equal(off_cam, w_cam) and not off.any()


def test_default_source_uses_the_leds_where_they_are():
    assert default_source(380.0) == "uv-led-380"
    assert default_source(420.0) == "uv-led-420"
    assert default_source(440.0) == "xenon"
    assert default_source(720.0) == "xenon"
    with pytest.raises(BrrdfError, match="no source of the goniometer excites at 385.0 nm"):
        default_source(385.0)
