"""Synthetic space-time stacks with a known first-surface depth map (tests and benchmarks).

A pixel stays bright while the sheet crosses its viewing ray in front of the surface and goes
dark once the sheet is behind it: I(t) = dark + (bright − dark) · ½ erfc((t − t_s) / (√2 σ)),
plus Gaussian noise. The laser enters from −u (l⃗ = (1, 0)), so t_s decreases along +u.
"""
from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from scipy.special import erfc

from processing.spacetime.params import DetectionError

SHAPES = ("plane", "sphere")


def true_depth(shape: tuple[int, int], frames: int, *, kind: str = "sphere") -> np.ndarray:
    """The first-surface sheet index t_s(v, u) (NaN: no surface) of a synthetic scene.

    ``plane``: a tilted plane over the whole frame; ``sphere``: a sphere cap in front of a
    tilted plane, both with t_s decreasing along u.
    """
    if kind not in SHAPES:
        raise DetectionError(f"kind must be one of {SHAPES}, got {kind!r}")
    height, width = shape
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    x, y = u / max(width - 1, 1), v / max(height - 1, 1)       # 0 … 1
    plane = frames * (0.75 - 0.45 * x - 0.1 * y)
    if kind == "plane":
        return plane
    r2 = ((x - 0.5) / 0.3) ** 2 + ((y - 0.5) / 0.4) ** 2
    cap = np.sqrt(np.clip(1.0 - r2, 0.0, None)) * frames * 0.12
    depth = np.where(r2 < 1.0, np.minimum(plane, plane - cap), plane)
    depth[:, : max(1, width // 20)] = np.nan       # a strip with no surface within the sweep
    return depth


def render_frame(depth: np.ndarray, t: int, *, bright: float = 1800.0, dark: float = 200.0,
                 sigma: float = 0.8, noise: float = 6.0,
                 rng: np.random.Generator | None = None) -> np.ndarray:
    """Frame ``t`` (uint16) of the sweep over a depth map (NaN: never occluded)."""
    with np.errstate(invalid="ignore"):
        lit = 0.5 * erfc((t - np.nan_to_num(depth, nan=np.inf)) / (np.sqrt(2.0) * sigma))
    image = dark + (bright - dark) * lit
    if noise > 0:
        image = image + (rng or np.random.default_rng(t)).normal(0.0, noise, depth.shape)
    return np.clip(np.rint(image), 0, 65535).astype(np.uint16)


def iter_frames(depth: np.ndarray, frames: int, *, seed: int = 0, **options) -> Iterator[np.ndarray]:
    """Frames 0 … frames − 1 of the sweep (each with its own reproducible noise)."""
    for t in range(frames):
        yield render_frame(depth, t, rng=np.random.default_rng((seed, t)), **options)


def synthetic_stack(shape: tuple[int, int], frames: int, *, kind: str = "sphere",
                    seed: int = 0, **options) -> tuple[np.ndarray, np.ndarray]:
    """A ``(frames, V, U)`` uint16 stack and its true depth map."""
    if frames < 3:
        raise DetectionError(f"frames must be ≥ 3, got {frames}")
    depth = true_depth(shape, frames, kind=kind)
    stack = np.empty((frames, *shape), np.uint16)
    for t, frame in enumerate(iter_frames(depth, frames, seed=seed, **options)):
        stack[t] = frame
    return stack, depth
