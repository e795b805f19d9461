"""Water-wave physics: capillary–gravity dispersion, roughness ↔ reflection-angle spread.

SI units inside this module (metres, seconds, radians): wave numbers are rad/m, depths m.
Seed §5.3 and appendix A: a sine h(x) = a·sin(k·x) has roughness ρ = a·k; in the linear
regime its reflection angles have variance σ₀² = 2ρ²; n independent terms give σ² = 2nρ²
(Eq. A.14); Ward's α relates through σ² ≈ 4α² (§5.3.3).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

GRAVITY_M_PER_S2 = 9.81
WATER_SURFACE_TENSION_N_PER_M = 0.0728
WATER_DENSITY_KG_PER_M3 = 998.0
WATER_REFRACTIVE_INDEX = 1.333

#: Eq. 5.1: angles below 5° keep sin φ ≈ tan φ ≈ φ within 0.4 %.
LINEAR_REGIME_LIMIT_RAD = math.radians(5.0)


def _positive(name: str, value: float) -> float:
    number = float(value)
    if not (math.isfinite(number) and number > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return number


def angular_frequency(wave_number_per_m: ArrayLike, *, depth_m: float,
                      surface_tension_n_per_m: float = WATER_SURFACE_TENSION_N_PER_M,
                      density_kg_per_m3: float = WATER_DENSITY_KG_PER_M3,
                      gravity_m_per_s2: float = GRAVITY_M_PER_S2) -> np.ndarray:
    """ω(k) of capillary–gravity waves: ω² = (g·k + (γ/ρ_w)·k³)·tanh(k·h).

    Parameters
    ----------
    wave_number_per_m
        Wave numbers k (rad/m), positive.
    depth_m
        Water depth h (m).

    Returns
    -------
    numpy.ndarray
        ω in rad/s, same shape as ``wave_number_per_m``.
    """
    k = np.asarray(wave_number_per_m, dtype=float)
    if np.any(~np.isfinite(k)) or np.any(k <= 0):
        raise ValueError(f"wave_number_per_m must be positive and finite, got {k!r}")
    h = _positive("depth_m", depth_m)
    tension = surface_tension_n_per_m / density_kg_per_m3
    return np.sqrt((gravity_m_per_s2 * k + tension * k ** 3) * np.tanh(k * h))


def wave_number(frequency_hz: ArrayLike, *, depth_m: float,
                surface_tension_n_per_m: float = WATER_SURFACE_TENSION_N_PER_M,
                density_kg_per_m3: float = WATER_DENSITY_KG_PER_M3,
                gravity_m_per_s2: float = GRAVITY_M_PER_S2) -> np.ndarray:
    """Invert the dispersion relation: the wave number k (rad/m) of each frequency (Hz).

    ω(k) is strictly increasing, so Newton's method from the deep-water capillary/gravity
    estimate converges in a few steps; the result satisfies ω(k) = 2πf to 1e-12 relative.

    Examples
    --------
    >>> float(wave_number(20.0, depth_m=0.01).round(1))
    526.2
    """
    f = np.asarray(frequency_hz, dtype=float)
    if np.any(~np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f"frequency_hz must be positive and finite, got {frequency_hz!r}")
    h = _positive("depth_m", depth_m)
    g, tension = gravity_m_per_s2, surface_tension_n_per_m / density_kg_per_m3
    omega = 2 * np.pi * f
    # start above the root: max of the pure-gravity and pure-capillary deep-water solutions
    k = np.maximum(omega ** 2 / g, np.cbrt(omega ** 2 / tension)) * 1.5
    k = np.maximum(k, omega / math.sqrt(g * h))   # shallow water: ω ≈ k·sqrt(g·h)
    for _ in range(100):
        th = np.tanh(k * h)
        f_k = (g * k + tension * k ** 3) * th - omega ** 2
        df = (g + 3 * tension * k ** 2) * th + (g * k + tension * k ** 3) * h * (1 - th ** 2)
        step = f_k / df
        k = np.maximum(k - step, k * 0.1)
        if np.all(np.abs(step) <= 1e-14 * k):
            break
    return k


def sigma_from_alpha(alpha: float) -> float:
    """Reflection-angle spread σ (rad) matching Ward's α: σ² ≈ 4α² (§5.3.3)."""
    return 2.0 * _non_negative("alpha", alpha)


def alpha_from_sigma(sigma_rad: float) -> float:
    """Ward's α of a reflection-angle spread σ (rad): α = σ/2."""
    return _non_negative("sigma_rad", sigma_rad) / 2.0


def rho_from_sigma(sigma_rad: float, terms: int) -> float:
    """Roughness ρ = a·k of each of ``terms`` equal sines giving spread σ: ρ = σ/√(2n) (Eq. A.14)."""
    return _non_negative("sigma_rad", sigma_rad) / math.sqrt(2 * _terms(terms))


def sigma_from_rho(rho: float, terms: int) -> float:
    """Spread σ (rad) of ``terms`` equal sines of roughness ρ: σ = ρ·√(2n)."""
    return _non_negative("rho", rho) * math.sqrt(2 * _terms(terms))


def max_normal_angle_rad(rho: float) -> float:
    """Largest surface-normal tilt of a sine of roughness ρ: atan(ρ) (Eq. 5.4)."""
    return math.atan(_non_negative("rho", rho))


def in_linear_regime(rho: float, terms: int = 1) -> bool:
    """Whether the steepest possible tilt (all ``terms`` in phase) stays below 5° (Eq. 5.1)."""
    return math.atan(_non_negative("rho", rho) * _terms(terms)) <= LINEAR_REGIME_LIMIT_RAD


def _non_negative(name: str, value: float) -> float:
    number = float(value)
    if not (math.isfinite(number) and number >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return number


def _terms(terms: int) -> int:
    if isinstance(terms, bool) or int(terms) != terms or terms < 1:
        raise ValueError(f"terms must be a positive integer, got {terms!r}")
    return int(terms)
