"""Depth-map segments: labelling across depth jumps, small-segment removal, monotonicity."""
import numpy as np
import pytest

from processing.spacetime.params import DetectionError
from processing.spacetime.segments import (enforce_monotonic, label_segments,
                                           remove_small_segments, trim_edges)


def test_depth_jumps_separate_segments():
    depth = np.full((10, 10), np.nan)
    depth[:, :5] = 10.0
    depth[:, 5:] = 20.0                        # touching, but 10 frames apart
    labels, n = label_segments(depth, max_jump=2)
    assert n == 2 and len(np.unique(labels[:, :5])) == 1 and labels[0, 0] != labels[0, 9]
    assert label_segments(depth, max_jump=11)[1] == 1


def test_segments_are_four_connected():
    depth = np.full((4, 4), np.nan)
    depth[0, 0] = depth[1, 1] = depth[2, 2] = 5.0
    assert label_segments(depth)[1] == 3
    depth[0, 1] = depth[1, 2] = 5.5
    labels, n = label_segments(depth)
    assert n == 1 and (labels[np.isfinite(depth)] == 0).all() and (labels[np.isnan(depth)] == -1).all()


def test_discard_and_fill():
    depth = np.full((20, 20), np.nan)
    depth[:, :] = np.linspace(0, 5, 20)[None, :]      # a large smooth surface
    depth[5:7, 5:7] = 40.0                              # small patch inside it (a caustic)
    depth[15, 18] = np.nan
    depth[0:2, 18:20] = np.nan
    lone = depth.copy()
    discarded = remove_small_segments(depth, 10, mode="discard")
    assert np.isnan(discarded[5:7, 5:7]).all()
    assert np.isfinite(discarded).sum() == np.isfinite(depth).sum() - 4
    filled = remove_small_segments(depth, 10, mode="fill")
    assert np.allclose(filled[5:7, 5:7], depth[5:7, 4:5].mean(), atol=0.6)
    assert np.array_equal(depth, lone, equal_nan=True)      # input untouched
    isolated = np.full((10, 10), np.nan)
    isolated[2, 2] = 3.0
    assert np.isnan(remove_small_segments(isolated, 5, mode="fill")).all()


def test_monotonic_keeps_strictly_increasing_runs():
    depth = np.array([[5.0, 4.0, 6.0, 3.0, np.nan, 9.0, 8.0]])
    # traversing towards −u: 8, 9 | 3, 6 (4 < 6 dropped), 5 < 6 dropped
    out = enforce_monotonic(depth, direction=-1.0)
    assert np.array_equal(out, [[np.nan, np.nan, 6.0, 3.0, np.nan, 9.0, 8.0]], equal_nan=True)


def test_bad_inputs():
    with pytest.raises(DetectionError, match="2-D float"):
        label_segments(np.zeros((3, 3), int))
    with pytest.raises(DetectionError, match="mode"):
        remove_small_segments(np.zeros((3, 3)), 4, mode="x")


def test_edge_trim_removes_rings_at_silhouettes_and_jumps_not_at_the_frame_border():
    depth = np.full((12, 16), 10.0, np.float32)
    depth[:, 12:] = np.nan                          # no surface right of column 12
    depth[3:7, 2:6] = 30.0                          # a patch 20 frames behind: a jump
    once = trim_edges(depth, 1, max_jump=2.0)
    assert np.isnan(once[:, 11]).all()              # the ring next to the empty region
    assert np.isfinite(once[:, 0]).all() and np.isfinite(once[0, 7:11]).all()   # frame border
    assert np.isnan(once[3, 2:6]).all() and np.isnan(once[2, 2:6]).all()   # both jump sides
    assert np.isfinite(once[4:6, 3:5]).all()        # the patch's inside stays
    twice = trim_edges(depth, 2, max_jump=2.0)
    assert np.isnan(twice[:, 10]).all() and np.isnan(twice[4:6, 3:5]).all()
    assert np.array_equal(trim_edges(depth, 0), depth, equal_nan=True)
    with pytest.raises(DetectionError, match="pixels"):
        trim_edges(depth, -1)
