"""Spectral calibration (Spectralon scaling with crosstalk, crosstalk correction) on captures
built from a known chain, and the HDR merge against a synthetic scene of known radiance."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from processing.brrdf import optics
from processing.brrdf.calibration import (SPECTRALON_REFLECTANCE, SpectralChain,
                                          calibrate_spectralon, correct_crosstalk,
                                          goniometer_chain, merge_exposures, row_sums)
from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import BispectralGrid, default_grid
from processing.brrdf.reradiation import read_bfc, resample
from processing.optics.sensor import SensorModel, expose

MATERIALS = Path(__file__).resolve().parents[3] / "resources" / "materials"
GRID = default_grid()
WAVELENGTHS = optics.WAVELENGTHS_NM
SERIES_S = [1e-3 * 2 ** k for k in range(15)]          # 1 ms … 16.384 s, doubling


@pytest.fixture(scope="module")
def chain():
    return goniometer_chain(GRID)


def fine_matrix(matrix):
    """A reradiation matrix on the chain's 2 nm wavelengths (emission below 380 nm: none)."""
    fine = BispectralGrid(np.arange(300.0, 781.0, 2.0), np.arange(380.0, 781.0, 2.0))
    block = np.nan_to_num(fine.to_matrix(resample(matrix, fine)))
    full = np.zeros((WAVELENGTHS.size, WAVELENGTHS.size))
    full[WAVELENGTHS >= 380] = block
    return full


def capture_target(signal_e_per_s, rng, pixels=400, sensor=SensorModel()):
    """The HDR-merged mean over a uniform target of ``pixels`` pixels, one value per pair."""
    values = []
    for rate in signal_e_per_s:
        frames = np.stack([expose(np.full(pixels, rate * t), sensor, rng) for t in SERIES_S])
        merged = merge_exposures(frames, SERIES_S, sensor)
        values.append(np.mean(merged.rate))
    return np.array(values)


def test_the_crosstalk_is_real_in_the_virtual_chain(chain):
    # the premise of seed §4.4.2: a white reflector leaks into neighbouring off-diagonal cells
    white = chain.signal(np.eye(WAVELENGTHS.size))
    response = chain.response(GRID)
    leak = white[~GRID.diagonal] / response[~GRID.diagonal]
    assert leak.max() > 0.02


def test_the_spectralon_rows_sum_to_099_on_an_independent_capture(chain):
    # The true bench: an unknown absolute scale and a camera branch 0–12 % off the nominal
    # curves (per emission wavelength); captured through the sensor model and the HDR merge.
    rng = np.random.default_rng(11)
    scale = 2.4e4
    row_error = 1.0 + 0.12 * rng.uniform(0, 1, GRID.n_emission)
    spectralon = SPECTRALON_REFLECTANCE * np.eye(WAVELENGTHS.size)
    true_signal = scale * row_error[GRID.emission_index] * chain.signal(spectralon)
    calibration = calibrate_spectralon(capture_target(true_signal, rng), GRID, chain)
    assert np.allclose(row_sums(calibration.spectralon, GRID), 0.99, rtol=1e-12)
    again = calibration.apply(capture_target(true_signal, np.random.default_rng(12)),
                              crosstalk=False)
    assert np.max(np.abs(row_sums(again, GRID) / 0.99 - 1)) < 0.005
    # the rows sum to 0.99 with the leak in them: the diagonal alone is less
    assert np.all(calibration.spectralon[GRID.diagonal] < 0.99)
    assert calibration.spectralon[GRID.diagonal].min() < 0.95


def test_crosstalk_correction_removes_a_reflectors_leak(chain):
    calibration = calibrate_spectralon(chain.signal(0.99 * np.eye(WAVELENGTHS.size)), GRID,
                                       chain)
    # the Spectralon itself becomes 0.99 on the diagonal, 0 elsewhere
    corrected = calibration.apply(chain.signal(0.99 * np.eye(WAVELENGTHS.size)))
    assert np.allclose(corrected[GRID.diagonal], 0.99, atol=1e-12)
    assert np.allclose(corrected[~GRID.diagonal], 0.0, atol=1e-12)
    # a non-fluorescent orange (the reflectance of HERPIORA, no fluorescence)
    orange = read_bfc(MATERIALS / "HERPIORA.BFC")
    reflectance = np.interp(WAVELENGTHS, orange.diagonal_nm, orange.reflectance)
    captured = chain.signal(np.diag(reflectance))
    raw = calibration.apply(captured, crosstalk=False)
    fixed = calibration.apply(captured)
    assert np.abs(raw[~GRID.diagonal]).max() > 0.03                  # leaked reflectance
    assert np.abs(fixed[~GRID.diagonal]).max() < 1.5e-3
    truth = np.interp(GRID.pairs[GRID.diagonal, 0], WAVELENGTHS, reflectance)
    # each row is divided by the Spectralon's diagonal share: with the leaks out, the
    # corrected diagonal is the reflectance the filters' pass bands see
    share = calibration.spectralon[GRID.diagonal] / 0.99
    assert np.allclose(fixed[GRID.diagonal], raw[GRID.diagonal] / share, rtol=1e-12)
    # on the plateau (not the steep edge at 560–600 nm, where the filters average the curve)
    plateau = truth > 0.8
    assert np.max(np.abs(fixed[GRID.diagonal][plateau] / truth[plateau] - 1)) < 0.025
    assert np.max(np.abs(raw[GRID.diagonal][plateau] / truth[plateau] - 1)) > 0.05


@pytest.mark.parametrize("name, bound", [("CIBA12", 0.015), ("HERPIORA", 0.035),
                                         ("POLGREE", 0.04), ("TEXTYELL", 0.025)])
def test_calibrated_captures_of_real_materials_approach_their_matrices(chain, name, bound):
    calibration = calibrate_spectralon(3.0 * chain.signal(0.99 * np.eye(WAVELENGTHS.size)),
                                       GRID, chain)
    matrix = read_bfc(MATERIALS / f"{name}.BFC")
    truth = resample(matrix, GRID)
    captured = 3.0 * chain.signal(fine_matrix(matrix))

    def error(values):
        return np.sqrt(np.mean((values - truth) ** 2) / np.mean(truth ** 2))

    corrected, raw = error(calibration.apply(captured)), error(calibration.apply(captured,
                                                                                  crosstalk=False))
    # what is left are the filters' shapes against the 20 nm bands, not the calibration
    assert corrected < bound and corrected < raw / 2


def test_calibration_refuses_dark_rows_and_dead_pairs(chain):
    captured = chain.signal(0.99 * np.eye(WAVELENGTHS.size))
    dark = captured.copy()
    dark[GRID.emission_index == 3] = 0.0
    with pytest.raises(BrrdfError, match="row λ_o = 460 nm is not positive"):
        calibrate_spectralon(dark, GRID, chain)
    with pytest.raises(BrrdfError, match="170 finite values"):
        calibrate_spectralon(np.full(170, np.nan), GRID, chain)
    with pytest.raises(BrrdfError, match="170 pair values"):
        calibrate_spectralon(captured[:10], GRID, chain)
    blind = SpectralChain(chain.wavelength_nm, chain.detection,
                          np.where(np.arange(170)[:, None] == 5, 0.0, chain.illumination))
    with pytest.raises(BrrdfError, match=r"pair \(λ_o, λ_i\) = \(440, 380\) nm no response"):
        calibrate_spectralon(captured, GRID, blind)
    with pytest.raises(BrrdfError, match="170 captures, the grid 2 pairs"):
        calibrate_spectralon(np.ones(2), BispectralGrid([400, 420], [420]), chain)


@pytest.mark.parametrize("kwargs, message", [
    (dict(wavelength_nm=[400, 402, 405]), "evenly spaced"),
    (dict(detection=np.ones((2, 3)), illumination=np.ones((3, 3))), "one shape"),
    (dict(detection=-np.ones((2, 3))), "non-negative"),
    (dict(illumination=np.ones((2, 4))), r"shape \(K, 3\)"),
])
def test_bad_chains_are_refused(kwargs, message):
    arguments = dict(wavelength_nm=[400, 402, 404], detection=np.ones((2, 3)),
                     illumination=np.ones((2, 3))) | kwargs
    with pytest.raises(BrrdfError, match=message):
        SpectralChain(**arguments)


# -- HDR merge -----------------------------------------------------------------------------------
def synthetic_scene(rates, exposures, sensor, rng, dark=0.0):
    return np.stack([expose(rates * t + dark * t, sensor, rng) for t in exposures])


@pytest.mark.parametrize("sensor", [SensorModel(), SensorModel(bit_depth=14, read_noise_e=8.0)])
def test_hdr_merge_recovers_a_known_scene_with_the_predicted_noise(sensor):
    rng = np.random.default_rng(7)
    rates = 10 ** rng.uniform(-1, 8, 60_000)                  # e⁻/s, nine decades
    merged = merge_exposures(synthetic_scene(rates, SERIES_S, sensor, rng), SERIES_S, sensor)
    full_well = (sensor.max_dn - sensor.black_dn) / sensor.gain_dn_per_e
    good = (rates * SERIES_S[0] < 0.8 * full_well) & (rates * SERIES_S[-1] > 2000)
    z = (merged.rate[good] - rates[good]) / merged.sigma[good]
    assert abs(np.mean(z)) < 0.03 and 0.9 < np.std(z) < 1.12      # unbiased, as noisy as said
    relative = np.abs(merged.rate[good] / rates[good] - 1)
    assert np.median(relative) < 0.01
    assert not merged.saturated[good].any() and not merged.dark[good].any()
    # beyond the shortest exposure's full well: saturated, no estimate
    over = rates * SERIES_S[0] > 1.1 * full_well
    assert merged.saturated[over].all() and np.isnan(merged.rate[over]).all()
    assert not merged.saturated[rates * SERIES_S[0] < 0.5 * full_well].any()
    # too faint even for 16 s: dark, the estimate only noise around the truth
    faint = rates * SERIES_S[-1] < 1.0
    assert merged.dark[faint].all()
    assert not merged.dark[rates * SERIES_S[-1] > 200].any()
    assert np.all(merged.used[good] >= 1)


def test_hdr_merge_removes_dark_current_and_works_with_fewer_exposures():
    sensor = SensorModel()
    rng = np.random.default_rng(8)
    rates = 10 ** rng.uniform(3, 5, 20_000)
    planned = [0.064, 0.256, 1.024]                           # what a plan predicts it needs
    frames = synthetic_scene(rates, planned, sensor, rng, dark=40.0)
    merged = merge_exposures(frames, planned, sensor, dark_current_e_per_s=40.0)
    z = (merged.rate - rates) / merged.sigma
    assert abs(np.mean(z)) < 0.05 and 0.9 < np.std(z) < 1.12
    biased = merge_exposures(frames, planned, sensor)          # dark current left in
    assert np.mean(biased.rate - rates) == pytest.approx(40.0, rel=0.1)


def test_hdr_merge_of_one_exposure_is_that_exposure():
    sensor = SensorModel()
    frame = np.array([[sensor.black_dn + 100, sensor.max_dn]], dtype=np.uint16)
    merged = merge_exposures(frame[None], [0.5], sensor)
    assert merged.rate[0, 0] == pytest.approx(100 / sensor.gain_dn_per_e / 0.5)
    assert merged.saturated.tolist() == [[False, True]]


@pytest.mark.parametrize("kwargs, message", [
    (dict(exposures_s=[0.1, -1.0]), "positive exposure times"),
    (dict(exposures_s=[0.1]), "2 exposures on its first axis"),
    (dict(saturation_fraction=1.5), "saturation_fraction"),
    (dict(min_snr=-1), "min_snr"),
    (dict(dark_current_e_per_s=float("nan")), "dark_current_e_per_s"),
])
def test_hdr_merge_refuses_bad_input(kwargs, message):
    arguments = dict(exposures_s=[0.1, 0.2]) | kwargs
    frames = np.zeros((2, 3), dtype=np.uint16)
    if message.startswith("2 exposures"):
        arguments["exposures_s"] = [0.1]
        message = "1 exposures on its first axis"
    with pytest.raises(BrrdfError, match=message):
        merge_exposures(frames, sensor=SensorModel(), **arguments)


def test_correct_crosstalk_needs_pairs_on_the_last_axis(chain):
    calibration = calibrate_spectralon(chain.signal(0.99 * np.eye(WAVELENGTHS.size)), GRID,
                                       chain)
    with pytest.raises(BrrdfError, match="170 pair values"):
        correct_crosstalk(np.zeros((170, 3)), calibration)
    batch = calibration.apply(np.tile(chain.signal(0.99 * np.eye(WAVELENGTHS.size)), (4, 1)))
    assert batch.shape == (4, 170) and np.allclose(batch[:, GRID.diagonal], 0.99)


@pytest.mark.parametrize("name", ["CIBA12", "HERPIORA", "POLGREE", "TEXTYELL"])
def test_a_calibrated_noise_free_capture_is_the_instruments_truth(chain, name):
    """Against the truth on the instrument's own pass bands (the ground truth of simulated
    sessions) the calibration and crosstalk correction leave < 0.2 % RMS; the box bands of
    the BFC file differ by the band shape alone (1–3 %)."""
    from processing.brrdf.ground_truth import instrument_pair_terms
    from processing.brrdf.materials import load_material

    calibration = calibrate_spectralon(2.0 * chain.signal(0.99 * np.eye(WAVELENGTHS.size)),
                                       GRID, chain)
    material = load_material(name)
    diffuse = material.fine_terms[0] + material.fine_terms[1]      # seen head-on, no lobe
    measured = calibration.apply(2.0 * chain.signal(diffuse))
    terms = instrument_pair_terms(material, GRID, chain)
    truth = terms[0] + terms[1]

    def error(values, reference):
        return np.sqrt(np.mean((values - reference) ** 2) / np.mean(reference ** 2))

    assert error(measured, truth) < 0.002
    assert 0.005 < error(truth, resample(material.matrix, GRID)) < 0.03
    # the Spectralon's corrected rows sum to 0.99
    spectralon = calibration.apply(2.0 * chain.signal(0.99 * np.eye(WAVELENGTHS.size)))
    np.testing.assert_allclose(row_sums(spectralon, GRID), 0.99, rtol=1e-9)
