"""Peak detection (laser-stripe scanners, Curless & Levoy 1995) against analytic peak times."""
from __future__ import annotations

import numpy as np
import pytest

from processing.spacetime.detection import SurfaceDetector, detect_surface, make_detector
from processing.spacetime.out_of_core import detect_surface_chunked, detect_surface_dask
from processing.spacetime.params import (DetectionError, DetectionParams, default_params_path,
                                         load_params)
from processing.spacetime.peak import PeakDetector, refine_peak
from processing.spacetime.stack import SpaceTimeStack, detect_in_stack

T, V, U = 40, 16, 160


def true_peak_times() -> np.ndarray:
    """t0(v, u) = 17.3 + 0.01 u + 0.02 v: every sub-frame phase occurs."""
    v, u = np.mgrid[0:V, 0:U]
    return 17.3 + 0.01 * u + 0.02 * v


def stripe_stack(sigma: float = 1.5, amplitude: float = 1500.0, background: float = 200.0,
                 noise: float = 5.0, seed: int = 7) -> np.ndarray:
    """A Gaussian stripe in time at every pixel, camera noise, rounded to uint16."""
    t = np.arange(T, dtype=np.float64)[:, None, None]
    intensity = background + amplitude * np.exp(-0.5 * ((t - true_peak_times()) / sigma) ** 2)
    intensity += np.random.default_rng(seed).normal(0.0, noise, intensity.shape)
    return np.clip(np.round(intensity), 0, 65535).astype(np.uint16)


def peak_params(**changes) -> DetectionParams:
    return load_params(default_params_path("peak")).with_changes(n_min=0, **changes)


def test_the_shipped_peak_preset_is_peak_mode_and_the_default_stays_edge():
    assert load_params(default_params_path("peak")).mode == "peak"
    assert load_params(default_params_path()).mode == "edge"
    assert DetectionParams().mode == "edge"


@pytest.mark.parametrize("sigma", [0.8, 1.5, 2.5])
def test_peak_times_are_recovered_to_a_twentieth_of_a_frame_with_noise(sigma):
    result = detect_surface(stripe_stack(sigma), peak_params())
    error = result.depth - true_peak_times()
    assert np.isfinite(result.depth).all()
    assert np.abs(error).max() < 0.05
    assert abs(error.mean()) < 0.005          # no bias across the sub-frame phases


def test_the_three_point_gaussian_is_exact_on_a_noiseless_gaussian():
    t = np.arange(-1, 2, dtype=np.float64)[:, None]
    true_offset = np.linspace(-0.45, 0.45, 19)[None]
    window = 50 + 900 * np.exp(-0.5 * ((t - true_offset) / 1.1) ** 2)
    offset = refine_peak(window, np.full(19, 50.0), contrast=10)
    np.testing.assert_allclose(offset, true_offset[0], atol=1e-9)


def test_chunked_streaming_and_batch_give_the_same_peak_times():
    stack, params = stripe_stack(), peak_params()
    batch = detect_surface(stack, params)
    for chunk in (1, 7, 64):
        chunked = detect_surface_chunked(stack, params, chunk_frames=chunk)
        np.testing.assert_array_equal(chunked.depth, batch.depth)
    in_stack = detect_in_stack(stack, params)
    np.testing.assert_array_equal(in_stack.depth, batch.depth)


def test_dask_blocks_give_the_chunked_result_with_and_without_the_median():
    stack = stripe_stack()
    for median in (False, True):
        params = peak_params(median=median)
        chunked = detect_surface_chunked(stack, params, chunk_frames=5)
        dask = detect_surface_dask(stack, params, block_frames=9, workers=2,
                                   scheduler="threads")
        np.testing.assert_array_equal(dask.depth, chunked.depth)


def test_no_peak_below_the_contrast_or_at_the_sweep_ends_is_nan():
    stack = stripe_stack(amplitude=1500.0).astype(np.int64)
    stack[:, :, :40] = 200 + (stack[:, :, :40] - 200) // 100        # contrast ~15 counts
    flat = np.random.default_rng(3).normal(200, 5, (T, V, 20))
    stack[:, :, 40:60] = np.round(flat)                              # noise only
    ramp = np.arange(T)[:, None, None] * 30 + 200                     # maximum at the last frame
    stack[:, :, 60:80] = ramp
    result = detect_surface(stack.astype(np.uint16), peak_params(peak_contrast=60.0))
    assert np.isnan(result.depth[:, :80]).all()
    error = result.depth[:, 80:] - true_peak_times()[:, 80:]
    assert np.abs(error).max() < 0.05


def test_the_viewer_stack_streams_peak_detections_and_ends_with_the_batch_result():
    stack, params = stripe_stack(), peak_params()
    live = SpaceTimeStack(T, (V, U), np.uint16, params)
    for t in range(T):
        live.add(t, stack[t])
        if t == T // 2 + 8:                      # peaks near t0 ≈ 18 … 20 already reported
            assert live.snapshot().points > 0.9 * V * U
    result = live.finish()
    np.testing.assert_array_equal(result.depth, detect_surface(stack, params).depth)
    np.testing.assert_array_equal(live.snapshot().depth, result.depth)


def test_make_detector_chooses_by_mode_and_edge_results_are_unchanged():
    assert isinstance(make_detector((4, 4), np.uint16, peak_params()), PeakDetector)
    edge = make_detector((4, 4), np.uint16, DetectionParams())
    assert isinstance(edge, SurfaceDetector)
    edge.close()


@pytest.mark.parametrize("changes, name", [({"mode": "stripe"}, "mode"),
                                           ({"peak_contrast": -1.0}, "peak_contrast"),
                                           ({"peak_half_width": 0}, "peak_half_width")])
def test_bad_peak_parameters_are_refused_naming_them(changes, name):
    with pytest.raises(DetectionError, match=f"parameter {name} must be"):
        DetectionParams(**changes)
