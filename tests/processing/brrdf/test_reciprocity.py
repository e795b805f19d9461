"""The reciprocity figure: zero for reciprocal materials, clearly not for others."""
from __future__ import annotations

import math

import numpy as np
import pytest

from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import half_difference, sphere_angles
from processing.brrdf.grid import BispectralGrid
from processing.brrdf.reciprocity import reciprocity_check
from processing.brrdf.table import BrrdfTable

GRID = BispectralGrid([500, 600], [500, 600])          # (500,500), (600,500), (600,600)


def ward(theta_o, theta_i, phi_d, alpha=0.3):
    theta_h, _, _ = half_difference(theta_o, theta_i, phi_d)
    return np.exp(-np.tan(theta_h) ** 2 / alpha ** 2) / (4 * alpha ** 2 * np.sqrt(
        np.cos(theta_i) * np.cos(theta_o)))


def reciprocal(theta_o, theta_i, phi_d):
    lobe = ward(theta_o, theta_i, phi_d)
    return np.stack([0.4 + 0.05 * lobe, 0.02 + 0 * lobe, 0.7 + 0.05 * lobe], axis=-1)


def forgot_cosine(theta_o, theta_i, phi_d):
    """What a measurement that never divided by cos θ_i reports: not reciprocal."""
    return reciprocal(theta_o, theta_i, phi_d) * np.cos(theta_i)[..., None]


def test_a_reciprocal_material_scores_zero_and_a_non_reciprocal_one_does_not():
    symmetric = reciprocity_check(BrrdfTable.from_function(GRID, reciprocal, bins=(16, 16, 8)))
    assert symmetric.relative_rms_asymmetry < 1e-14
    assert symmetric.max_relative_asymmetry < 1e-13
    assert symmetric.pair_indices.tolist() == [0, 2]          # the diagonal pairs only
    assert symmetric.bins_compared == 16 * 15 // 2 * 8
    skewed = reciprocity_check(BrrdfTable.from_function(GRID, forgot_cosine, bins=(16, 16, 8)))
    assert skewed.relative_rms_asymmetry > 0.3
    assert np.all(skewed.per_pair > 0.3)


def goniometer(material, betas=np.arange(5.0, 151.0, 10.0)):
    table = BrrdfTable(GRID, (32, 32, 32))
    for beta in betas:
        # an orthographic camera and collimated light: swapping them is a mirror image
        angles = sphere_angles(math.radians(beta), 192, camera_distance_mm=None)
        table.accumulate(angles, material(*angles.samples()))
    return table


def test_as_measured_on_the_goniometer():
    # binning makes the two sides' samples differ a little (they come from other pixels),
    # so a reciprocal material measured correctly is close to zero, not exactly zero
    good = reciprocity_check(goniometer(reciprocal))
    bad = reciprocity_check(goniometer(forgot_cosine))
    assert good.bins_compared > 1000
    assert good.relative_rms_asymmetry < 0.01
    assert bad.relative_rms_asymmetry > 20 * good.relative_rms_asymmetry
    assert bad.relative_rms_asymmetry > 0.2
    # fluorescence is not reciprocal by nature: the off-diagonal pair is left out by default,
    # and can be asked for
    assert reciprocity_check(goniometer(reciprocal), pairs=[1]).relative_rms_asymmetry < 1e-12
    finished = goniometer(reciprocal).finish()
    everywhere = reciprocity_check(finished, measured_only=False)
    assert everywhere.bins_compared == 32 * 31 // 2 * 32


def test_bad_requests_are_refused():
    table = BrrdfTable.from_function(GRID, reciprocal, bins=(16, 8, 8))
    with pytest.raises(BrrdfError, match="as many θ_o as θ_i bins"):
        reciprocity_check(table)
    square = BrrdfTable.from_function(GRID, reciprocal, bins=(8, 8, 8))
    with pytest.raises(BrrdfError, match="`pairs` must be pair indices 0 … 2"):
        reciprocity_check(square, pairs=[3])
    with pytest.raises(BrrdfError, match="nothing to compare"):
        reciprocity_check(BrrdfTable(GRID, (8, 8, 8)))
    no_diagonal = BispectralGrid([400], [500, 600])
    with pytest.raises(BrrdfError, match="no wavelength-preserving pair"):
        reciprocity_check(BrrdfTable.from_function(
            no_diagonal, lambda to, ti, pd: np.ones(to.shape + (2,)), bins=(4, 4, 4)))
    report = reciprocity_check(square)
    assert set(report.to_dict()) == {"relative_rms_asymmetry", "max_relative_asymmetry",
                                     "per_pair", "pair_indices", "bins_compared"}
