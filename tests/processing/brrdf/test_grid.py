"""The bispectral grid: the seed's 170 pairs, any other grid, vectors ↔ matrices."""
from __future__ import annotations

import numpy as np
import pytest

from processing.brrdf.errors import BrrdfError
from processing.brrdf.grid import BispectralGrid, band_edges, default_grid


def test_the_default_grid_is_the_seeds_170_pairs():
    grid = default_grid()
    assert grid.n_pairs == len(grid) == 170
    assert grid.excitation_nm.tolist() == list(range(380, 721, 20))
    assert grid.emission_nm.tolist() == list(range(400, 721, 20))
    assert np.all(grid.pairs[:, 0] >= grid.pairs[:, 1])
    # ordered by λ_o, then λ_i: the first row has λ_i 380 and 400, the last all 18
    assert grid.pairs[:3].tolist() == [[400, 380], [400, 400], [420, 380]]
    assert grid.pairs[-1].tolist() == [720, 720]
    order = np.lexsort((grid.pairs[:, 1], grid.pairs[:, 0]))
    assert np.array_equal(order, np.arange(170))
    assert int(grid.diagonal.sum()) == 17
    assert np.array_equal(grid.pairs[grid.diagonal, 0], grid.pairs[grid.diagonal, 1])


def test_matrix_round_trip_and_nan_above_the_diagonal():
    grid = default_grid()
    values = np.arange(170.0)
    matrix = grid.to_matrix(values)
    assert matrix.shape == (17, 18)
    for k, (lo, li) in enumerate(grid.pairs):
        assert matrix[int((lo - 400) // 20), int((li - 380) // 20)] == k
    upper = grid.excitation_nm[None, :] > grid.emission_nm[:, None]
    assert np.all(np.isnan(matrix[upper])) and not np.any(np.isnan(matrix[~upper]))
    assert np.array_equal(grid.from_matrix(matrix), values)
    stacked = grid.to_matrix(np.stack([values, 2 * values]))        # leading axes are kept
    assert stacked.shape == (2, 17, 18)
    assert np.array_equal(grid.from_matrix(stacked)[1], 2 * values)


def test_index_finds_each_pair_and_refuses_others():
    grid = default_grid()
    assert grid.index(400, 380) == 0
    assert grid.index(720.0, 720.0) == 169
    for k in (5, 77, 123):
        assert grid.index(*grid.pairs[k]) == k
    with pytest.raises(BrrdfError, match="not a pair"):
        grid.index(400, 420)                                        # λ_o < λ_i
    with pytest.raises(BrrdfError, match="not a pair"):
        grid.index(410, 380)                                        # between grid wavelengths


def test_any_step_and_range_is_a_grid():
    grid = BispectralGrid.regular((300, 780), (380, 780), 10)
    # rows of 9 … 49 excitation wavelengths
    assert grid.n_pairs == sum(range(9, 50))
    small = BispectralGrid([450, 500], [500, 550, 600])
    assert small.pairs.tolist() == [[500, 450], [500, 500], [550, 450], [550, 500],
                                    [600, 450], [600, 500]]
    assert small.diagonal.tolist() == [False, True, False, False, False, False]
    assert small.excitation_edges_nm.tolist() == [425, 475, 525]
    assert BispectralGrid.from_dict(small.to_dict()) == small
    assert hash(BispectralGrid.from_dict(small.to_dict())) == hash(small)
    assert small != default_grid()


def test_band_edges_reach_half_way():
    assert band_edges([400, 420, 460]).tolist() == [390, 410, 440, 480]
    assert band_edges([500], width_nm=10).tolist() == [495, 505]
    with pytest.raises(BrrdfError, match="width_nm"):
        band_edges([500])


@pytest.mark.parametrize("excitation, emission, message", [
    ([], [400], "non-empty"),
    ([400, 380], [400], "increase strictly"),
    ([380, np.nan], [400], "finite positive"),
    ([380, 400], [-5, 400], "finite positive"),
    ([[380, 400]], [400], "1-D"),
    ("abc", [400], "list of wavelengths"),
    ([500, 600], [400, 450], "no wavelength pair"),
    ([400], [400], "no band width"),
])
def test_bad_axes_are_refused_by_name(excitation, emission, message):
    with pytest.raises(BrrdfError, match=message) as info:
        BispectralGrid(excitation, emission)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("document, message", [
    (None, "expected a table"),
    ({"excitation_nm": [380, 400]}, "grid.emission_nm"),
    ({"excitation_nm": [380, True], "emission_nm": [400]}, "grid.excitation_nm"),
    ({"excitation_nm": [400, 380], "emission_nm": [400]}, "grid: `excitation_nm` must increase"),
])
def test_bad_grid_documents_are_refused_by_field(document, message):
    with pytest.raises(BrrdfError, match=message):
        BispectralGrid.from_dict(document)


def test_vectors_of_the_wrong_length_are_refused():
    grid = default_grid()
    with pytest.raises(BrrdfError, match="170 pair values"):
        grid.to_matrix(np.zeros(169))
    with pytest.raises(BrrdfError, match=r"\(17, 18\)"):
        grid.from_matrix(np.zeros((18, 17)))
