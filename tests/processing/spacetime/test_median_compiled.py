"""The compiled 3×3×3 median equals the numpy path and scipy: dtypes, edges, ties, streaming,
the committed generated kernels, and a first call with an empty cache."""
import numpy as np
import pytest
from scipy import ndimage

from processing.spacetime import median_codegen, median_jit
from processing.spacetime.median import MedianStream, median_filter_3x3x3
from tests.numba_cache import run_with_empty_numba_cache

pytestmark = pytest.mark.skipif(not median_jit.available(), reason="numba not installed")

SHAPES = [(1, 1, 1), (1, 4, 5), (2, 3, 4), (3, 1, 7), (3, 6, 1), (2, 1, 1), (5, 9, 8),
          (6, 61, 37), (4, 130, 5)]


def _random(shape, dtype, seed):
    info = np.iinfo(dtype)
    return np.random.default_rng(seed).integers(info.min, info.max, shape,
                                                endpoint=True).astype(dtype)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16])
@pytest.mark.parametrize("shape", SHAPES)
def test_compiled_equals_numpy_and_scipy_on_random_stacks(shape, dtype):
    stack = _random(shape, dtype, sum(shape))
    before = stack.copy()
    expected = ndimage.median_filter(stack, size=3, mode="reflect")
    numpy_path = median_filter_3x3x3(stack, workers=1, backend="numpy")
    assert np.array_equal(numpy_path, expected)
    for workers in (1, 2):
        compiled = median_filter_3x3x3(stack, workers=workers, backend="compiled")
        assert compiled.dtype == stack.dtype
        assert np.array_equal(compiled, numpy_path)
    assert np.array_equal(stack, before)


@pytest.mark.parametrize("levels", [1, 2, 3])
def test_ties_and_extremes(levels):
    rng = np.random.default_rng(levels)
    stack = rng.integers(0, levels, (7, 50, 40)).astype(np.uint16)
    stack[:, ::7] = 65535                                  # dtype maximum in whole rows
    expected = ndimage.median_filter(stack, size=3, mode="reflect")
    assert np.array_equal(median_filter_3x3x3(stack, backend="compiled"), expected)
    assert np.array_equal(median_filter_3x3x3(stack, backend="numpy"), expected)


def test_non_contiguous_frames_and_stream_lag():
    base = _random((6, 40, 60), np.uint16, 9)
    stack = base[:, ::2, 1::2]                             # strided views
    expected = ndimage.median_filter(stack, size=3, mode="reflect")
    with MedianStream(stack.shape[1:], stack.dtype, workers=2, backend="compiled") as stream:
        assert stream.backend == "compiled"
        assert stream.push(stack[0]) is None
        for t in range(1, len(stack)):
            assert np.array_equal(stream.push(stack[t]), expected[t - 1])
        assert np.array_equal(stream.finish(), expected[-1])


def test_backend_is_checked_and_numpy_can_be_forced(monkeypatch):
    with pytest.raises(ValueError, match="backend"):
        MedianStream((4, 4), np.uint16, backend="fast")
    assert MedianStream((4, 4), np.uint16).backend == "compiled"
    monkeypatch.setenv("LTSTUDIO_MEDIAN", "numpy")
    assert MedianStream((4, 4), np.uint16).backend == "numpy"
    with pytest.raises(ValueError, match="numba"):
        MedianStream((4, 4), np.uint16, backend="compiled")


def test_committed_kernels_are_the_generated_ones():
    assert median_codegen.TARGET.read_text() == median_codegen.kernel_source(), \
        "run python -m processing.spacetime.median_codegen"


def test_first_call_with_an_empty_cache_compiles_and_is_right(tmp_path):
    """As after a fresh install: nothing cached; the cache is written where numba is told."""
    script = """
        import numpy as np
        from scipy import ndimage
        from processing.spacetime.median import median_filter_3x3x3
        stack = np.random.default_rng(0).integers(0, 9, (4, 17, 23)).astype(np.uint16)
        out = median_filter_3x3x3(stack, backend="compiled")
        assert np.array_equal(out, ndimage.median_filter(stack, size=3, mode="reflect"))
        print("equal")
    """
    assert "equal" in run_with_empty_numba_cache(script, tmp_path, "LTSTUDIO_MEDIAN")


def test_warm_up_in_background_returns_at_once_and_compiles():
    thread = median_jit.warm_up_in_background((np.uint16,))
    assert thread.daemon
    thread.join(timeout=120)
    assert not thread.is_alive()
    assert median_jit.warm_up((np.uint16,)) < 5.0           # now cached in this process
