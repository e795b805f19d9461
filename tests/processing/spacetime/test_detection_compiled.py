"""The detector with its compiled stages (median, candidates) finds exactly the surface of the
numpy stages and of the whole-volume reference: parameters, laser fields, dtypes, tiny frames."""
import numpy as np
import pytest

from processing.spacetime import median_jit
from processing.spacetime.detection import SurfaceDetector, detect_surface
from processing.spacetime.params import DetectionParams
from processing.spacetime.reference import detect_surface_reference
from processing.spacetime.synthetic import synthetic_stack

pytestmark = pytest.mark.skipif(not median_jit.available(), reason="numba not installed")


def _both(stack, params, monkeypatch, field=None, workers=None):
    compiled = detect_surface(stack, params, laser_field=field, workers=workers)
    with monkeypatch.context() as patch:
        patch.setenv("LTSTUDIO_MEDIAN", "numpy")
        numpy_only = detect_surface(stack, params, laser_field=field, workers=workers)
    return compiled, numpy_only


def _field(shape, seed):
    field = np.random.default_rng(seed).normal(size=(*shape, 2)).astype(np.float32)
    field /= np.linalg.norm(field, axis=-1, keepdims=True)
    field[: shape[0] // 8] = np.nan                      # unknown rows: params' direction
    return field


@pytest.mark.parametrize("params", [
    DetectionParams(),
    DetectionParams(theta_alpha_deg=30.0, laser_direction=(1.0, 0.3), theta_t=-40.3),
    DetectionParams(median=False, relit_frames=0),
    DetectionParams(theta_u=-10.0, theta_alpha_deg=60.0, n_min=0, edge_trim=0),
])
@pytest.mark.parametrize("with_field", [False, True])
def test_compiled_stages_equal_numpy_stages_and_reference(params, with_field, monkeypatch):
    stack, _ = synthetic_stack((72, 96), 30)
    field = _field(stack.shape[1:], 1) if with_field else None
    compiled, numpy_only = _both(stack, params, monkeypatch, field)
    reference = detect_surface_reference(stack, params, laser_field=field)
    for result in (numpy_only, reference):
        assert np.array_equal(compiled.depth_raw, result.depth_raw, equal_nan=True)
        assert np.array_equal(compiled.depth, result.depth, equal_nan=True)
    assert compiled.points > 0


@pytest.mark.parametrize("shape", [(2, 2), (3, 2), (2, 7), (70, 3)])
def test_tiny_frames_and_uint8(shape, monkeypatch):
    rng = np.random.default_rng(sum(shape))
    stack = rng.integers(0, 256, (9, *shape)).astype(np.uint8)
    params = DetectionParams(theta_t=-5.1, theta_u=0.0, theta_alpha_deg=90.0, n_min=0,
                             edge_trim=0)
    for workers in (1, 2):
        compiled, numpy_only = _both(stack, params, monkeypatch, workers=workers)
        assert np.array_equal(compiled.depth_raw, numpy_only.depth_raw, equal_nan=True)
        assert np.array_equal(compiled.depth_raw,
                              detect_surface_reference(stack, params).depth_raw, equal_nan=True)


def test_streaming_detector_releases_its_threads():
    stack, _ = synthetic_stack((80, 64), 8)
    detector = SurfaceDetector(stack.shape[1:], stack.dtype, workers=2)
    for frame in stack:
        detector.push(frame)
    detector.finish()
    assert detector._pool is None


def test_relit_pixels_are_withdrawn_alike(monkeypatch):
    """Pixels that light up again after their edge (a shadow boundary): withdrawn points."""
    stack, _ = synthetic_stack((64, 80), 40, kind="plane")
    stack[28:, 20:50, 30:60] = stack[0, 20:50, 30:60]          # bright again from frame 28
    params = DetectionParams(relit_frames=3)
    detector = SurfaceDetector(stack.shape[1:], stack.dtype, params)
    for frame in stack:
        detector.push(frame)
    _, streamed = detector.finish()
    assert detector.revoked_total > 0
    compiled, numpy_only = _both(stack, params, monkeypatch)
    reference = detect_surface_reference(stack, params)
    for result in (compiled, numpy_only, reference):
        assert np.array_equal(streamed.depth_raw, result.depth_raw, equal_nan=True)
