"""Materials of the virtual goniometer: reradiation matrix × angular model."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from processing.brrdf import optics
from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import default_grid
from processing.brrdf.materials import (AngularModel, fresnel_dielectric, half_angles,
                                        load_material, material_names)
from processing.brrdf.reradiation import read_bfc, resample

DATA = Path(__file__).resolve().parents[4] / "shared" / "data" / "bispectral"
BFC_FILES = sorted(DATA.glob("*.BFC"))


def test_the_four_measured_materials_are_there():
    assert [p.stem for p in BFC_FILES] == ["CIBA12", "HERPIORA", "POLGREE", "TEXTYELL"]
    assert set(material_names()) >= {"spectralon", "glossy-red", "CIBA12", "HERPIORA",
                                     "POLGREE", "TEXTYELL"}


def band_weights(edges: np.ndarray) -> np.ndarray:
    """(n_bands, N): the share of each 2 nm fine band inside each band of ``edges``."""
    fine = optics.WAVELENGTHS_NM
    half = optics.STEP_NM / 2
    low = np.maximum(edges[:-1, None], fine[None, :] - half)
    high = np.minimum(edges[1:, None], fine[None, :] + half)
    return np.clip(high - low, 0.0, None) / optics.STEP_NM


@pytest.mark.parametrize("path", BFC_FILES, ids=lambda p: p.stem)
def test_fine_model_band_integrates_to_the_resampled_matrix(path):
    """The simulator's 2 nm model and the ground truth's `resample` agree on every band."""
    material = load_material(path)
    grid = default_grid()
    emission = band_weights(grid.emission_edges_nm)
    emission /= emission.sum(axis=1, keepdims=True)            # band average over λ_o
    excitation = band_weights(grid.excitation_edges_nm)        # band sum over λ_i
    pair_terms = material.pair_terms(grid)
    off = ~grid.diagonal
    for term, fine in zip(pair_terms, material.fine_terms):
        fluorescence = fine - np.diag(np.diag(fine))
        integrated = grid.from_matrix(emission @ fluorescence @ excitation.T)
        assert np.allclose(integrated[off], term[off], atol=1e-12)
    reflectance = np.diag(material.fine_terms[0])
    matrix = read_bfc(path)
    on_grid = np.interp(grid.pairs[grid.diagonal, 0], optics.WAVELENGTHS_NM, reflectance)
    assert np.allclose(on_grid, resample(matrix, grid)[grid.diagonal], atol=1e-12)


@pytest.mark.parametrize("path", BFC_FILES, ids=lambda p: p.stem)
def test_at_normal_view_away_from_the_highlight_the_material_is_its_matrix(path):
    material = load_material(path)
    grid = default_grid()
    value = material.evaluate(0.0, np.radians(45.0), 0.0, grid)
    assert np.allclose(value, resample(read_bfc(path), grid), atol=1e-9)


def test_fluorescence_is_weakly_directional_and_reflectance_diffuse():
    material = load_material(DATA / "TEXTYELL.BFC", specular=0.0)
    grid = default_grid()
    normal = material.evaluate(0.0, 0.3, 0.0, grid)
    grazing = material.evaluate(np.radians(70.0), 0.3, 0.0, grid)
    fluorescent = (~grid.diagonal) & (normal > 0.02)
    ratio = grazing[fluorescent] / normal[fluorescent]
    expected = 1 - 0.15 + 0.15 * np.cos(np.radians(70.0))
    assert np.allclose(ratio, expected)
    assert np.allclose(grazing[grid.diagonal], normal[grid.diagonal])


def test_spectralon_is_99_percent_lambertian_and_wavelength_preserving():
    material = load_material("spectralon")
    grid = default_grid()
    rng = np.random.default_rng(1)
    angles = rng.uniform([0, 0, 0], [np.pi / 2, np.pi / 2, np.pi], size=(50, 3)).T
    values = material.evaluate(*angles, grid)
    assert np.allclose(values[:, grid.diagonal], 0.99)
    assert np.allclose(values[:, ~grid.diagonal], 0.0)


def test_half_angles_match_a_vector_computation():
    rng = np.random.default_rng(2)
    theta_o, theta_i, phi_d = rng.uniform([0, 0, 0], [1.5, 1.5, np.pi], size=(200, 3)).T
    w_i = np.stack([np.sin(theta_i), 0 * theta_i, np.cos(theta_i)], axis=-1)
    w_o = np.stack([np.sin(theta_o) * np.cos(phi_d), np.sin(theta_o) * np.sin(phi_d),
                    np.cos(theta_o)], axis=-1)
    h = w_i + w_o
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    cos_h, cos_d = half_angles(theta_o, theta_i, phi_d)
    assert np.allclose(cos_h, h[:, 2])
    assert np.allclose(cos_d, np.sum(w_i * h, axis=-1))


def test_fresnel_of_glass():
    assert fresnel_dielectric(1.0, 1.5) == pytest.approx(0.04)
    assert fresnel_dielectric(0.0, 1.5) == pytest.approx(1.0)
    brewster = np.arctan(1.5)
    rs = (np.cos(brewster) - 1.5 * np.cos(np.pi / 2 - brewster)) / (
        np.cos(brewster) + 1.5 * np.cos(np.pi / 2 - brewster))
    assert fresnel_dielectric(np.cos(brewster), 1.5) == pytest.approx(rs ** 2 / 2)


def test_specular_lobe_peaks_in_the_mirror_direction():
    material = load_material("glossy-red")
    grid = default_grid()
    k = grid.index(700.0, 700.0)
    theta = np.radians(30.0)
    mirror = material.evaluate(theta, theta, np.pi, grid)[k]
    diffuse = material.evaluate(theta, theta, 0.0, grid)[k]
    alpha = material.angular.roughness
    lobe = fresnel_dielectric(1.0 * np.cos(theta), 1.5) / (4 * alpha ** 2 * np.cos(theta))
    assert mirror - diffuse == pytest.approx(lobe, rel=1e-9)
    off_peak = material.evaluate(theta, theta + 3 * alpha, np.pi, grid)[k]
    assert off_peak - diffuse < 0.2 * lobe


def test_non_fluorescent_material_is_reciprocal_a_fluorescent_one_is_not():
    grid = default_grid()
    rng = np.random.default_rng(3)
    theta_o, theta_i, phi_d = rng.uniform([0, 0, 0], [1.4, 1.4, np.pi], size=(100, 3)).T
    red = load_material("glossy-red")
    assert np.allclose(red.evaluate(theta_o, theta_i, phi_d, grid),
                       red.evaluate(theta_i, theta_o, phi_d, grid), rtol=1e-12)
    yellow = load_material(DATA / "TEXTYELL.BFC")
    forward = yellow.evaluate(theta_o, theta_i, phi_d, grid)
    backward = yellow.evaluate(theta_i, theta_o, phi_d, grid)
    assert np.allclose(forward[:, grid.diagonal], backward[:, grid.diagonal], rtol=1e-12)
    assert not np.allclose(forward[:, ~grid.diagonal], backward[:, ~grid.diagonal])


def test_material_is_of_low_rank_but_not_separable():
    """Seed Eqs. 4.6/4.7: three separable terms, not one."""
    material = load_material(DATA / "HERPIORA.BFC")
    grid = default_grid()
    rng = np.random.default_rng(4)
    theta_o, theta_i, phi_d = rng.uniform([0, 0, 0], [1.4, 1.4, np.pi], size=(400, 3)).T
    theta_o[:40] = theta_i[:40]                      # some samples in the highlight
    phi_d[:40] = np.pi
    samples = material.evaluate(theta_o, theta_i, phi_d, grid)
    sigma = np.linalg.svd(samples, compute_uv=False)
    assert sigma[1] / sigma[0] > 1e-2                # not separable (Eq. 4.6)
    assert sigma[3] / sigma[0] < 1e-12               # three terms (Eq. 4.7)


def test_bad_materials_are_refused_in_one_line():
    with pytest.raises(BrrdfError, match="no material 'NOSUCH'; known: spectralon, glossy-red"):
        load_material("NOSUCH")
    with pytest.raises(BrrdfError, match="`roughness` must be a number in"):
        load_material("glossy-red", roughness=0.0)
    with pytest.raises(BrrdfError, match="unknown material parameter"):
        load_material("glossy-red", gloss=1.0)
    with pytest.raises(BrrdfError):
        load_material("/no/such/file.BFC")
    with pytest.raises(BrrdfError, match="fluorescence_directionality"):
        AngularModel(fluorescence_directionality=1.5)


def test_shipped_material_by_name_equals_the_data_file():
    shipped = load_material("textyell")
    assert shipped.name == "TEXTYELL" and shipped.origin == "TEXTYELL"
    assert shipped.matrix == read_bfc(DATA / "TEXTYELL.BFC")
