"""Depth-map post-processing (seed §3.5.2): continuous segments, small-segment removal,
monotonic scanlines."""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from processing.spacetime.params import SEGMENT_MODES, DetectionError

def _check_depth(depth: np.ndarray) -> np.ndarray:
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.dtype.kind != "f":
        raise DetectionError(f"depth must be a 2-D float array (NaN: no surface), got "
                             f"{depth.dtype} shape {depth.shape}")
    return depth


def label_segments(depth: np.ndarray, *, max_jump: float = 2.0) -> tuple[np.ndarray, int]:
    """Continuous patches of a depth map t(v, u).

    Two 4-neighbouring pixels with surface values differing by at most ``max_jump`` frames
    belong to one segment. (Labelled on a grid twice as fine whose odd positions are the links
    between pixels, so one ``scipy.ndimage.label`` call does it.)

    Returns
    -------
    labels : numpy.ndarray
        ``(V, U)`` int64, −1 where there is no surface, else 0 … n − 1.
    n : int
        Number of segments.
    """
    depth = _check_depth(depth)
    if not max_jump > 0:
        raise DetectionError(f"max_jump must be > 0, got {max_jump}")
    height, width = depth.shape
    valid = np.isfinite(depth)
    fine = np.zeros((2 * height - 1, 2 * width - 1), bool)
    fine[::2, ::2] = valid
    with np.errstate(invalid="ignore"):
        fine[::2, 1::2] = np.abs(depth[:, 1:] - depth[:, :-1]) <= max_jump   # NaN → False
        fine[1::2, ::2] = np.abs(depth[1:, :] - depth[:-1, :]) <= max_jump
    fine_labels, n = ndimage.label(fine)        # 4-connectivity
    labels = fine_labels[::2, ::2].astype(np.int64) - 1
    return labels, int(n)


def remove_small_segments(depth: np.ndarray, n_min: int, *, mode: str = "discard",
                          max_jump: float = 2.0) -> np.ndarray:
    """Remove depth-map segments of fewer than ``n_min`` pixels (volume caustics).

    Parameters
    ----------
    depth
        ``(V, U)`` float t(v, u), NaN where no surface was found.
    n_min
        Minimum segment size in pixels (≤ 1 keeps everything).
    mode
        ``"discard"``: small segments become NaN. ``"fill"``: a small segment that touches a
        large one takes the values of the nearest large-segment pixels; others are discarded.
    max_jump
        Depth difference (frames) that separates segments.

    Returns
    -------
    numpy.ndarray
        A new depth map.
    """
    depth = _check_depth(depth)
    if isinstance(n_min, bool) or int(n_min) != n_min or n_min < 0:
        raise DetectionError(f"n_min must be an integer ≥ 0, got {n_min!r}")
    if mode not in SEGMENT_MODES:
        raise DetectionError(f"mode must be one of {SEGMENT_MODES}, got {mode!r}")
    out = depth.copy()
    if n_min <= 1:
        return out
    labels, n = label_segments(depth, max_jump=max_jump)
    if n == 0:
        return out
    sizes = np.bincount(labels[labels >= 0], minlength=n)
    small_label = sizes < n_min
    small = (labels >= 0) & small_label[np.maximum(labels, 0)]
    big = (labels >= 0) & ~small
    out[small] = np.nan
    if mode == "fill" and small.any() and big.any():
        near_big = ndimage.binary_dilation(big, structure=np.ones((3, 3), bool))
        seg_labels, _ = ndimage.label(small, structure=np.ones((3, 3), bool))
        touching = np.unique(seg_labels[small & near_big])
        fill = np.isin(seg_labels, touching[touching > 0])
        _, (iv, iu) = ndimage.distance_transform_edt(~big, return_indices=True)
        out[fill] = depth[iv[fill], iu[fill]]
    return out


def trim_edges(depth: np.ndarray, pixels: int, *, max_jump: float = 2.0) -> np.ndarray:
    """Remove the outer ``pixels`` rings of every segment: pixels next to a pixel without a
    surface point or across a depth jump larger than ``max_jump`` (then their neighbours,
    and so on).

    A pixel on a silhouette or an occlusion boundary sees two surfaces at once (and the 3×3×3
    median mixes them), so its edge time lies between theirs; the mesh breaks there anyway.
    """
    depth = _check_depth(depth)
    if isinstance(pixels, bool) or int(pixels) != pixels or pixels < 0:
        raise DetectionError(f"pixels must be an integer ≥ 0, got {pixels!r}")
    out = depth.copy()
    for _ in range(int(pixels)):
        valid = np.isfinite(out)
        edge = ~valid.copy()
        padded = np.pad(out, 1, mode="edge")        # the frame border is no silhouette
        centre = padded[1:-1, 1:-1]
        with np.errstate(invalid="ignore"):
            for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                other = padded[1 + dv:padded.shape[0] - 1 + dv, 1 + du:padded.shape[1] - 1 + du]
                edge |= ~(np.abs(centre - other) <= max_jump)     # NaN neighbour or a jump
        out[valid & edge] = np.nan
    return out


def enforce_monotonic(depth: np.ndarray, *, direction: float = 1.0) -> np.ndarray:
    """Keep, per scanline, only surface points whose t strictly increases along u.

    Traversing each row towards +u (``direction`` > 0) or −u (< 0), a point is kept when its
    t exceeds the last kept t of the same run of surface pixels; a gap (NaN) starts a new
    run. Removes the distorted features behind a transparent first surface.
    """
    depth = _check_depth(depth)
    if direction == 0 or not np.isfinite(direction):
        raise DetectionError(f"direction must be a non-zero number, got {direction}")
    out = depth.copy()
    view = out if direction > 0 else out[:, ::-1]
    last = np.full(view.shape[0], -np.inf)
    for u in range(view.shape[1]):
        column = view[:, u]
        present = np.isfinite(column)
        good = present & (column > last)
        column[present & ~good] = np.nan
        last = np.where(good, column, np.where(present, last, -np.inf))
    return out
