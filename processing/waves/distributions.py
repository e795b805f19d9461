"""Distributions of reflection angles of sinusoidal height fields (seed §5.3, appendix A).

Angles in radians. δ is the reflection angle for light incident at β (both to the vertical);
ρ = a·k is the roughness of one sine term.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from processing.waves.physics import WATER_REFRACTIVE_INDEX


def _rho(rho: float) -> float:
    value = float(rho)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"rho must be a positive finite number, got {rho!r}")
    return value


def single_sine_pdf_linear(delta_rad: ArrayLike, rho: float, *,
                           beta_rad: float = 0.0) -> np.ndarray:
    """Arcsine PDF of one sine in the linear limit: 1/(π·√(4ρ² − (δ+β)²)) (Eq. 5.6 / A.10).

    Zero outside |δ + β| < 2ρ (the PDF is infinite, but integrable, at the edges).
    """
    rho = _rho(rho)
    x = np.asarray(delta_rad, dtype=float) + beta_rad
    inside = np.abs(x) < 2 * rho
    out = np.zeros_like(x)
    out[inside] = 1.0 / (np.pi * np.sqrt(4 * rho ** 2 - x[inside] ** 2))
    return out


def single_sine_pdf_exact(delta_rad: ArrayLike, rho: float, *,
                          beta_rad: float = 0.0) -> np.ndarray:
    """Exact PDF of one sine without linearisation (Eq. A.9).

    f(δ) = (1/2π)·(1 + tan²((δ+β)/2)) / √(ρ² − tan²((δ+β)/2)), zero where
    |tan((δ+β)/2)| ≥ ρ. With t = tan(δ/2), dδ = 2·dt/(1 + t²), so it integrates to 1.
    """
    rho = _rho(rho)
    t = np.tan((np.asarray(delta_rad, dtype=float) + beta_rad) / 2)
    inside = (np.abs(t) < rho) & (np.abs(np.asarray(delta_rad, dtype=float) + beta_rad) < np.pi)
    out = np.zeros_like(t)
    out[inside] = (1 + t[inside] ** 2) / (2 * np.pi * np.sqrt(rho ** 2 - t[inside] ** 2))
    return out


def gaussian_pdf(delta_rad: ArrayLike, sigma_rad: float, *, mean_rad: float = 0.0) -> np.ndarray:
    """Normal density of variance σ² (the limit of many terms, Eq. A.14)."""
    sigma = float(sigma_rad)
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma_rad must be a positive finite number, got {sigma_rad!r}")
    x = np.asarray(delta_rad, dtype=float) - mean_rad
    return np.exp(-0.5 * (x / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))


def nfold_pdf(delta_rad: ArrayLike, rho: float, terms: int) -> np.ndarray:
    """PDF of the sum of ``terms`` independent linear single-sine angles (Eq. A.13), on a grid.

    Computed as the n-th power of the characteristic function of the arcsine law,
    J₀(2ρω)ⁿ, inverted numerically; exact up to the grid's resolution. ``delta_rad`` must be
    an evenly spaced, increasing grid covering the support ±2nρ.
    """
    from scipy.special import j0

    rho = _rho(rho)
    if isinstance(terms, bool) or int(terms) != terms or terms < 1:
        raise ValueError(f"terms must be a positive integer, got {terms!r}")
    grid = np.asarray(delta_rad, dtype=float)
    if grid.ndim != 1 or len(grid) < 8 or not np.all(np.diff(grid) > 0):
        raise ValueError("delta_rad must be an increasing 1-D grid of at least 8 points")
    if int(terms) == 1:
        return single_sine_pdf_linear(grid, rho)
    step = float(np.median(np.diff(grid)))
    if not np.allclose(np.diff(grid), step, rtol=1e-6, atol=0):
        raise ValueError("delta_rad must be evenly spaced")
    # evaluate on a wide periodic grid (no wrap-around) and interpolate onto the request
    half = max(2 * terms * rho * 1.5, abs(grid[0]), abs(grid[-1])) + 4 * step
    size = 1 << int(math.ceil(math.log2(2 * half / step + 1)))
    fine = (np.arange(size) - size // 2) * step
    omega = 2 * np.pi * np.fft.fftfreq(size, d=step)
    characteristic = j0(2 * rho * omega) ** int(terms)
    density = np.fft.fftshift(np.fft.ifft(characteristic).real) / step
    density = np.clip(density, 0.0, None)
    return np.interp(grid, fine, density, left=0.0, right=0.0)


def fresnel_reflectance(theta_i_rad: ArrayLike, *, n_incident: float = 1.0,
                        n_transmitted: float = WATER_REFRACTIVE_INDEX) -> np.ndarray:
    """Fresnel reflectance F_r for unpolarised light (Eq. A.15–A.17); F_t = 1 − F_r (A.18).

    ``theta_i_rad`` is the angle to the surface normal (|θ| ≤ π/2). Total internal reflection
    (only possible from the denser side) gives F_r = 1.
    """
    theta = np.abs(np.asarray(theta_i_rad, dtype=float))
    if np.any(theta > np.pi / 2 + 1e-12):
        raise ValueError("theta_i_rad must lie within ±π/2 of the normal")
    cos_i = np.cos(theta)
    sin_t = n_incident / n_transmitted * np.sin(theta)
    tir = sin_t >= 1.0
    cos_t = np.sqrt(np.clip(1 - sin_t ** 2, 0.0, None))
    n1, n2 = n_incident, n_transmitted
    with np.errstate(invalid="ignore", divide="ignore"):
        r_s = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
        r_p = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t)
    reflectance = 0.5 * (r_s ** 2 + r_p ** 2)
    return np.where(tir, 1.0, reflectance)


def ward_lobe(theta_h_rad: ArrayLike, phi_h_rad: ArrayLike, alpha_x: float, alpha_y: float, *,
              theta_i_rad: float = 0.0, theta_o_rad: float = 0.0) -> np.ndarray:
    """Ward's anisotropic specular lobe (per unit ρ_s) at half-vector angles (θ_h, φ_h).

    exp(−tan²θ_h·(cos²φ_h/α_x² + sin²φ_h/α_y²)) / (4π·α_x·α_y·√(cos θ_i·cos θ_o)).
    """
    ax, ay = float(alpha_x), float(alpha_y)
    if not (ax > 0 and ay > 0):
        raise ValueError(f"alpha_x and alpha_y must be > 0, got {alpha_x!r}, {alpha_y!r}")
    th = np.asarray(theta_h_rad, dtype=float)
    ph = np.asarray(phi_h_rad, dtype=float)
    exponent = -np.tan(th) ** 2 * (np.cos(ph) ** 2 / ax ** 2 + np.sin(ph) ** 2 / ay ** 2)
    norm = 4 * np.pi * ax * ay * math.sqrt(math.cos(theta_i_rad) * math.cos(theta_o_rad))
    return np.exp(exponent) / norm


def ward_reflection_pdf(delta_rad: ArrayLike, alpha: float) -> np.ndarray:
    """Ward's lobe along one axis as a density of reflection angle δ (normal incidence).

    At normal incidence the half-vector tilt is δ/2, so the lobe is exp(−tan²(δ/2)/α²),
    normalised here over δ; for small α it is the Gaussian of σ = 2α (σ² ≈ 4α², §5.3.3).
    """
    a = float(alpha)
    if not a > 0:
        raise ValueError(f"alpha must be > 0, got {alpha!r}")
    d = np.asarray(delta_rad, dtype=float)
    lobe = np.exp(-np.tan(np.clip(d, -3.0, 3.0) / 2) ** 2 / a ** 2)
    # normalise on a fine grid covering the lobe
    grid = np.linspace(-min(12 * a, 3.0), min(12 * a, 3.0), 8193)
    total = np.trapezoid(np.exp(-np.tan(grid / 2) ** 2 / a ** 2), grid)
    return lobe / total
