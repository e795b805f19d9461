"""Ground truth of the virtual goniometer: the material's f̃ at the bin centres."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from processing.brrdf.grid import default_grid
from processing.brrdf.ground_truth import (GROUND_TRUTH_TABLE, ground_truth_attributes,
                                           ground_truth_table, material_from_attributes,
                                           write_ground_truth)
from processing.brrdf.materials import fresnel_dielectric, load_material
from processing.brrdf.reradiation import read_bfc, resample
from processing.brrdf.simulation import GoniometerSetup
from processing.brrdf.store import read_brrdf
from processing.brrdf.table import bin_centres

DATA = Path(__file__).resolve().parents[4] / "shared" / "data" / "bispectral"
BINS = (8, 8, 8)


def test_ground_truth_is_the_instruments_bands_times_the_angular_model():
    """An independent evaluation of the angular model: the material's spectral terms on the
    instrument's pass bands × (1 − a + a cos θ_o) off the diagonal, reflectance +
    Fresnel·Ward on it; and those bands against the box-band resample of the file."""
    from processing.brrdf.ground_truth import instrument_pair_terms

    material = load_material("TEXTYELL")
    grid = default_grid()
    table = ground_truth_table(material, grid, BINS)
    assert table.values.shape == BINS + (170,)
    terms = instrument_pair_terms(material, grid)
    box = resample(read_bfc(DATA / "TEXTYELL.BFC"), grid)
    inst = terms[0] + terms[1]
    assert 0.005 < np.sqrt(np.mean((inst - box) ** 2) / np.mean(box ** 2)) < 0.03
    assert np.allclose(terms[2][grid.diagonal], 1.0) and np.allclose(terms[2][~grid.diagonal], 0)
    matrix = np.where(grid.diagonal, terms[0], inst)
    theta_o, theta_i, phi_d = np.meshgrid(*bin_centres(BINS), indexing="ij")
    a, alpha = 0.15, 0.05
    fluorescence = matrix[None, None, None, ~grid.diagonal] * (
        1 - a + a * np.cos(theta_o))[..., None]
    assert np.allclose(table.values[..., ~grid.diagonal], fluorescence, rtol=1e-9, atol=1e-15)
    w_i = np.stack([np.sin(theta_i), 0 * theta_i, np.cos(theta_i)], -1)
    w_o = np.stack([np.sin(theta_o) * np.cos(phi_d), np.sin(theta_o) * np.sin(phi_d),
                    np.cos(theta_o)], -1)
    h = (w_i + w_o) / np.linalg.norm(w_i + w_o, axis=-1, keepdims=True)
    cos_h, cos_d = h[..., 2], np.sum(w_i * h, -1)
    ward = np.exp(-(1 - cos_h ** 2) / cos_h ** 2 / alpha ** 2) / (
        4 * alpha ** 2 * np.sqrt(np.cos(theta_i) * np.cos(theta_o)))
    specular = fresnel_dielectric(cos_d, 1.5) * ward
    expected = (terms[0][grid.diagonal] + terms[1][grid.diagonal] * np.cos(theta_o)[..., None]
                + specular[..., None])
    assert np.allclose(table.values[..., grid.diagonal], expected, rtol=1e-9)
    assert table.metadata["material"]["name"] == "TEXTYELL"
    assert table.metadata["kind"] == "ground truth"


def test_spectralon_ground_truth_is_flat():
    table = ground_truth_table(load_material("spectralon"), bins=BINS)
    grid = table.grid
    assert np.allclose(table.values[..., grid.diagonal], 0.99)
    assert np.allclose(table.values[..., ~grid.diagonal], 0.0)


def test_attributes_are_json_and_give_the_material_back():
    material = load_material("HERPIORA", roughness=0.1)
    attributes = ground_truth_attributes(material, GoniometerSetup(), bins=BINS,
                                         angles_deg=[0.0, 70.0, 150.0])
    text = json.dumps(attributes)
    again = material_from_attributes(json.loads(text))
    assert again.matrix == material.matrix and again.angular == material.angular
    assert attributes["table_file"] == GROUND_TRUTH_TABLE == "ground_truth.brrdf.zarr"
    assert attributes["bins"] == list(BINS) and attributes["setup"]["bit_depth"] == 12
    assert attributes["optics"]["light_filter"]["fwhm_min_nm"] == 10.0


def test_attributes_without_material_settings_are_refused():
    from processing.brrdf.errors import BrrdfError
    with pytest.raises(BrrdfError, match="material_settings"):
        material_from_attributes({"material": "x"})


def test_ground_truth_goes_beside_the_session_store(tmp_path):
    material = load_material("glossy-red")
    path = write_ground_truth(tmp_path, material, bins=BINS)
    assert path == tmp_path / "ground_truth.brrdf.zarr"
    stored = read_brrdf(path)
    expected = ground_truth_table(material, bins=BINS)
    assert stored.bins == BINS and stored.grid == expected.grid
    assert np.array_equal(stored.values, expected.values.astype(np.float32))
    assert stored.metadata["material"]["name"] == "glossy-red"
    again = material_from_attributes(stored.metadata["provenance"])
    assert again.angular == material.angular
