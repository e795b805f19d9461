"""The 3×3×3 median: networks proved on all 0-1 inputs, the filter equal to scipy's."""
import itertools

import numpy as np
import pytest
from scipy import ndimage

from processing.spacetime.median import MedianStream, median_filter_3x3x3
from processing.spacetime.networks import (apply_network, median27_network, merge_network,
                                           sorted9_network)


def _runs(sizes, ones):
    values = []
    for size, k in zip(sizes, ones):
        values += [0] * (size - k) + [1] * k
    return values


def test_sorted9_network_sorts_every_01_input_of_sorted_triples():
    comparators, order = sorted9_network()
    for ones in itertools.product(range(4), repeat=3):
        values = _runs((3, 3, 3), ones)
        out = apply_network(values, comparators, min, max)
        assert [out[w] for w in order] == sorted(values)


def test_median27_network_selects_rank_13_on_every_01_input():
    comparators, wire = median27_network()
    full, _ = merge_network((9, 9, 9))
    assert len(comparators) < len(full)          # pruning removed work
    for ones in itertools.product(range(10), repeat=3):
        values = _runs((9, 9, 9), ones)
        assert apply_network(values, comparators, min, max)[wire] == sorted(values)[13]


@pytest.mark.parametrize("shape", [(1, 1, 1), (2, 3, 4), (3, 1, 7), (5, 9, 8), (6, 61, 37),
                                   (4, 130, 5)])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16])
def test_equals_scipy_median_filter_including_borders(shape, dtype):
    info = np.iinfo(dtype)
    stack = np.random.default_rng(sum(shape)).integers(info.min, info.max, shape,
                                                       endpoint=True).astype(dtype)
    before = stack.copy()
    expected = ndimage.median_filter(stack, size=3, mode="reflect")
    assert np.array_equal(median_filter_3x3x3(stack, workers=1), expected)
    assert np.array_equal(median_filter_3x3x3(stack, workers=2), expected)
    assert np.array_equal(stack, before)         # input untouched


def test_many_ties_equal_scipy():
    stack = np.random.default_rng(3).integers(0, 3, (7, 50, 40)).astype(np.uint16)
    assert np.array_equal(median_filter_3x3x3(stack),
                          ndimage.median_filter(stack, size=3, mode="reflect"))


def test_stream_lags_one_frame_and_matches_batch():
    stack = np.random.default_rng(5).integers(0, 4096, (6, 20, 30)).astype(np.uint16)
    expected = ndimage.median_filter(stack, size=3, mode="reflect")
    with MedianStream(stack.shape[1:], stack.dtype, workers=2) as stream:
        assert stream.push(stack[0]) is None
        for t in range(1, len(stack)):
            assert np.array_equal(stream.push(stack[t]), expected[t - 1])
        assert np.array_equal(stream.finish(), expected[-1])


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="integer"):
        median_filter_3x3x3(np.zeros((3, 4, 4), np.float32))
    with pytest.raises(ValueError, match="shape"):
        median_filter_3x3x3(np.zeros((4, 4), np.uint16))
    with MedianStream((4, 4), np.uint16, workers=1) as stream:
        with pytest.raises(ValueError, match="expected"):
            stream.push(np.zeros((4, 5), np.uint16))
