"""Refraction at planar interfaces (Snell's law, seed Eq. 2.1), vectorised over rays.

Directions are unit 3-vectors in the last axis. A planar wall of thickness ``h`` is two
parallel faces; a ray crossing it refracts at both (air → glass → liquid).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _unit(vectors: np.ndarray, name: str) -> np.ndarray:
    vectors = np.asarray(vectors, dtype=float)
    if vectors.shape[-1] != 3:
        raise ValueError(f"`{name}` must have 3 components in its last axis, got shape "
                         f"{vectors.shape}")
    norm = np.linalg.norm(vectors, axis=-1, keepdims=True)
    if np.any(norm == 0):
        raise ValueError(f"`{name}` contains a zero vector")
    return vectors / norm


def refract(directions: np.ndarray, normal: np.ndarray, n_from: float,
            n_to: float) -> tuple[np.ndarray, np.ndarray]:
    """Refract unit ``directions`` at an interface with unit ``normal`` (vector Snell's law).

    Parameters
    ----------
    directions
        (..., 3) incident directions.
    normal
        (3,) or (..., 3) interface normal; its sign does not matter.
    n_from, n_to
        Refractive indices of the incident and the transmitting medium.

    Returns
    -------
    refracted, total_internal
        (..., 3) unit refracted directions (NaN where totally reflected) and the (...) mask
        of total internal reflection.
    """
    if not (n_from > 0 and n_to > 0):
        raise ValueError(f"refractive indices must be positive, got {n_from!r}, {n_to!r}")
    d = _unit(directions, "directions")
    n = _unit(normal, "normal")
    cos_i = np.sum(d * n, axis=-1, keepdims=True)
    n = np.where(cos_i < 0, -n, n)            # orient the normal along the ray
    cos_i = np.abs(cos_i)
    eta = n_from / n_to
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    tir = sin2_t[..., 0] > 1.0
    cos_t = np.sqrt(np.clip(1.0 - sin2_t, 0.0, None))
    out = eta * d + (cos_t - eta * cos_i) * n
    out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    out[tir] = np.nan
    return out, tir


def intersect_plane(origins: np.ndarray, directions: np.ndarray, point: np.ndarray,
                    normal: np.ndarray) -> np.ndarray:
    """Ray parameter ``s`` where ``origins + s * directions`` meets the plane (inf if parallel)."""
    origins = np.asarray(origins, dtype=float)
    directions = np.asarray(directions, dtype=float)
    normal = np.asarray(normal, dtype=float)
    denominator = directions @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ((np.asarray(point, dtype=float) - origins) @ normal) / denominator
    return np.where(denominator == 0, np.inf, s)


@dataclass(frozen=True)
class PlanarWall:
    """A flat glass wall: inner face through ``inner_point`` with unit ``normal`` into the liquid.

    The outer face lies ``thickness_mm`` behind the inner face (opposite to ``normal``).
    """

    inner_point: tuple[float, float, float]
    normal: tuple[float, float, float]
    thickness_mm: float
    n_glass: float

    def __post_init__(self) -> None:
        if not self.thickness_mm >= 0:
            raise ValueError(f"wall thickness_mm must be >= 0, got {self.thickness_mm!r}")
        if not self.n_glass > 0:
            raise ValueError(f"wall n_glass must be positive, got {self.n_glass!r}")

    @property
    def unit_normal(self) -> np.ndarray:
        n = np.asarray(self.normal, dtype=float)
        return n / np.linalg.norm(n)

    @property
    def outer_point(self) -> np.ndarray:
        return np.asarray(self.inner_point, dtype=float) - self.thickness_mm * self.unit_normal


@dataclass(frozen=True)
class WallCrossing:
    """Where rays enter the glass, where they enter the liquid, and their directions."""

    outer_points: np.ndarray       # (..., 3) on the outer face
    glass_directions: np.ndarray   # (..., 3) inside the glass
    inner_points: np.ndarray       # (..., 3) on the inner face (entry into the liquid)
    liquid_directions: np.ndarray  # (..., 3) in the liquid; NaN where totally reflected
    valid: np.ndarray              # (...) the ray reaches the liquid


def cross_wall(origins: np.ndarray, directions: np.ndarray, wall: PlanarWall, n_outside: float,
               n_liquid: float) -> WallCrossing:
    """Trace rays from outside through both faces of ``wall`` into the liquid.

    Rays that travel away from the wall, or are totally reflected, are marked invalid.
    """
    origins = np.asarray(origins, dtype=float)
    d = _unit(directions, "directions")
    normal = wall.unit_normal
    s_outer = intersect_plane(origins, d, wall.outer_point, normal)
    valid = np.isfinite(s_outer) & (s_outer > 0)
    outer = origins + s_outer[..., None] * d
    glass_dir, tir_glass = refract(d, normal, n_outside, wall.n_glass)
    s_inner = intersect_plane(outer, glass_dir, np.asarray(wall.inner_point, float), normal)
    inner = outer + s_inner[..., None] * glass_dir
    liquid_dir, tir_liquid = refract(glass_dir, normal, wall.n_glass, n_liquid)
    valid &= ~tir_glass & ~tir_liquid
    return WallCrossing(outer, glass_dir, inner, liquid_dir, valid)


def lateral_offset(sine_invariant: np.ndarray, heights: tuple[np.ndarray, ...],
                   indices: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Lateral travel ρ(p) = Σ hᵢ p / √(nᵢ² − p²) of a ray through layers, and dρ/dp.

    ``p = nᵢ sin αᵢ`` is Snell's invariant of the ray; ``heights`` the layer thicknesses along
    the normal; ``indices`` the layers' refractive indices.
    """
    rho = np.zeros_like(sine_invariant)
    slope = np.zeros_like(sine_invariant)
    for h, n in zip(heights, indices):
        root = np.sqrt(n * n - sine_invariant * sine_invariant)
        rho = rho + h * sine_invariant / root
        slope = slope + h * n * n / (root * root * root)
    return rho, slope


def solve_sine_invariant(rho: np.ndarray, heights: tuple[np.ndarray, ...],
                         indices: tuple[float, ...], *, iterations: int = 30,
                         tolerance: float = 1e-11) -> np.ndarray:
    """Snell invariant ``p`` of the ray that travels ``rho`` sideways through the layers.

    Solves ρ(p) = rho (monotonic in p on [0, min n)) by safeguarded Newton iteration; this is
    the inverse problem "which ray from a point outside reaches a given point in the liquid".
    """
    rho = np.asarray(rho, dtype=float)
    p_max = min(indices) * (1.0 - 1e-12)
    low = np.zeros_like(rho)
    high = np.full_like(rho, p_max)
    # start from the straight line (no refraction) in the first medium, clipped below p_max,
    # then Newton, keeping a bracket [low, high] for the rare step that leaves it
    total = sum(np.asarray(h, float) for h in heights)
    p = np.clip(indices[0] * rho / np.sqrt(rho * rho + total * total), 0.0, p_max * 0.999)
    for _ in range(iterations):
        value, slope = lateral_offset(p, heights, indices)
        f = value - rho
        low = np.where(f < 0, p, low)
        high = np.where(f > 0, p, high)
        step = f / slope
        candidate = p - step
        outside = (candidate < low) | (candidate > high) | ~np.isfinite(candidate)
        candidate = np.where(outside, 0.5 * (low + high), candidate)
        converged = np.max(np.abs(candidate - p), initial=0.0) <= tolerance
        p = candidate
        if converged:
            break
    return p
