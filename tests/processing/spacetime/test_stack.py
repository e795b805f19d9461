"""The viewer's in-memory space-time stack: filled frame by frame, its live detector equal to
the batch detection, and the display's slice gradients."""
from __future__ import annotations

import numpy as np
import pytest

from processing.spacetime import DetectionError, DetectionParams, detect_surface
from processing.spacetime.stack import SpaceTimeStack, detect_in_stack, slice_gradients
from processing.spacetime.synthetic import synthetic_stack

SHAPE, FRAMES = (48, 64), 40


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return synthetic_stack(SHAPE, FRAMES, kind="sphere", seed=5)[0]


def test_the_live_detector_of_a_filled_stack_equals_the_batch_detection(frames):
    params = DetectionParams()
    stack = SpaceTimeStack(FRAMES, SHAPE, frames.dtype, params)
    try:
        for t, image in enumerate(frames):
            stack.add(t, image)
            if t == FRAMES // 2:
                half = stack.snapshot()
                assert half.frames == t + 1 and not half.finished
                assert 0 < half.frames_detected <= t + 1
        result = stack.finish()
    finally:
        stack.close()
    batch = detect_surface(frames, params)
    np.testing.assert_array_equal(result.depth, batch.depth)
    assert batch.points > 500 and stack.snapshot().points == batch.points
    np.testing.assert_array_equal(stack.slice_v(10), frames[:, 10, :])
    np.testing.assert_array_equal(stack.slice_u(7), frames[:, :, 7])
    assert stack.frame(FRAMES) is None


def test_detect_in_stack_equals_detect_surface_and_stops_when_asked(frames):
    params = DetectionParams().with_changes(n_min=10)
    np.testing.assert_array_equal(detect_in_stack(frames, params).depth,
                                  detect_surface(frames, params).depth)

    class Stop(Exception):
        pass

    calls = []

    def check():
        calls.append(1)
        if len(calls) == 5:
            raise Stop

    with pytest.raises(Stop):
        detect_in_stack(frames, params, check=check)


def test_frames_out_of_order_or_of_another_shape_are_refused(frames):
    stack = SpaceTimeStack(4, SHAPE, frames.dtype, None)
    stack.add(0, frames[0])
    with pytest.raises(DetectionError, match="frame 2 arrived, expected frame 1"):
        stack.add(2, frames[2])
    with pytest.raises(DetectionError, match=r"shape \(10, 10\)"):
        stack.add(1, np.zeros((10, 10), frames.dtype))
    with pytest.raises(DetectionError, match="capacity"):
        SpaceTimeStack(0, SHAPE)


def test_slice_gradients_of_a_ramp_are_its_slopes():
    t, u = np.mgrid[0:20, 0:30].astype(np.float32)
    g_t, g_u = slice_gradients(3.0 * t - 2.0 * u)
    np.testing.assert_allclose(g_t[2:-2, 2:-2], 3.0)
    np.testing.assert_allclose(g_u[2:-2, 2:-2], -2.0)
