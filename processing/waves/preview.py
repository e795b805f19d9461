"""Everything the Wave-synthesis tab previews, computed in one pure function (off the GUI thread)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from processing.waves.distributions import (
    fresnel_reflectance, gaussian_pdf, nfold_pdf, single_sine_pdf_exact, single_sine_pdf_linear,
    ward_reflection_pdf,
)
from processing.waves.synthesis import (
    SynthesisPlan, checkerboard_reflection, elliptical_gaussian_image, reflection_angles,
    surface_slopes,
)


@dataclass(frozen=True)
class AxisPreview:
    delta_rad: np.ndarray
    single_linear: np.ndarray
    single_exact: np.ndarray
    nfold: np.ndarray
    gaussian: np.ndarray
    ward: np.ndarray
    histogram: np.ndarray            # density of the synthesized field's reflection angles
    measured_variance: float


@dataclass(frozen=True)
class Preview:
    x: AxisPreview
    y: AxisPreview
    highlight_predicted: np.ndarray
    highlight_trajectory: np.ndarray
    half_range_rad: float
    checkerboard: np.ndarray
    fresnel: float


def compute_preview(plan: SynthesisPlan, *, seconds: float = 4.0, points: int = 40000,
                    bins: int = 120, view_angle_rad: float = math.radians(30.0),
                    checker_pitch_mm: float = 10.0,
                    checker_distance_mm: float = 200.0) -> Preview:
    """Predicted PDFs per axis, slopes of the synthesized height field, highlight, checkerboard.

    The height field of Eq. A.19 is sampled at the origin over ``seconds`` (``points``
    instants); its reflection angles give the histograms (Fig. 5.8), the trajectory image
    (Fig. 5.12) and the blur of a checkerboard of ``checker_pitch_mm`` squares
    ``checker_distance_mm`` from the water (Fig. 5.14/5.15).
    """
    t = np.linspace(0.0, seconds, points, endpoint=False)
    sx, sy = surface_slopes(plan, t)
    dx, dy = reflection_angles(sx, sy)
    spread = max(plan.x.sigma_rad, plan.y.sigma_rad, 1e-3)
    half = min(max(4.0 * spread, 2.2 * max(plan.x.rho, plan.y.rho) * 2), 1.5)
    axes = []
    for axis, delta in ((plan.x, dx), (plan.y, dy)):
        grid = np.linspace(-half, half, 801)
        rho = max(axis.rho, 1e-6)
        sigma = max(axis.sigma_rad, 1e-6)
        edges = np.linspace(-half, half, bins + 1)
        hist, _ = np.histogram(delta, bins=edges, density=True)
        axes.append(AxisPreview(
            grid, single_sine_pdf_linear(grid, rho), single_sine_pdf_exact(grid, rho),
            nfold_pdf(grid, rho, axis.terms), gaussian_pdf(grid, sigma),
            ward_reflection_pdf(grid, max(axis.alpha, 1e-6)),
            np.repeat(hist, 1), float(np.var(delta))))
    highlight_half = min(4.0 * spread, 1.5)
    fresnel = float(fresnel_reflectance(view_angle_rad))
    return Preview(
        axes[0], axes[1],
        elliptical_gaussian_image(plan.x.sigma_rad, plan.y.sigma_rad,
                                  half_range_rad=highlight_half),
        _trajectory(dx, dy, highlight_half), highlight_half,
        checkerboard_reflection(dx, dy, fresnel=1.0, pitch_mm=checker_pitch_mm,
                                target_distance_mm=checker_distance_mm), fresnel)


def _trajectory(dx: np.ndarray, dy: np.ndarray, half: float, bins: int = 96) -> np.ndarray:
    edges = np.linspace(-half, half, bins + 1)
    hist, _, _ = np.histogram2d(dy, dx, bins=(edges, edges))
    return hist / hist.sum() if hist.sum() else hist
