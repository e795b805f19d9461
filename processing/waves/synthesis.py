"""From the reflectance to show to the audio that drives the actuators (seed §5.3, A.3, A.6).

Target Ward roughness α (per axis) → reflection-angle spread σ = 2α (σ² ≈ 4α²) → roughness of
each of n equal terms ρ = σ/√(2n) → wave number k of each frequency (dispersion relation) →
wave amplitude a = ρ/k → audio amplitude a/G(f) through the actuator's gain table. The left
channel drives the x waves, the right channel the y waves.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from processing.waves.actuators import ActuatorProfile
from processing.waves.frequencies import check_frequencies, search_frequency_set
from processing.waves.physics import (
    LINEAR_REGIME_LIMIT_RAD, rho_from_sigma, sigma_from_alpha, wave_number,
)


@dataclass(frozen=True)
class AxisSynthesis:
    """The terms of one axis (one audio channel)."""

    alpha: float
    sigma_rad: float
    rho: float
    frequencies_hz: np.ndarray
    wave_numbers_per_m: np.ndarray
    wave_amplitudes_m: np.ndarray
    gains_m_per_unit: np.ndarray
    audio_amplitudes: np.ndarray       # at level 1
    phases_rad: np.ndarray

    @property
    def terms(self) -> int:
        return len(self.frequencies_hz)

    @property
    def angular_frequencies(self) -> np.ndarray:
        return 2 * np.pi * self.frequencies_hz


@dataclass(frozen=True)
class SynthesisPlan:
    """Both axes, the output level and the headroom verdict."""

    x: AxisSynthesis
    y: AxisSynthesis
    level: float
    full_scale: float
    water_depth_m: float
    warnings: tuple[str, ...] = field(default=())

    @property
    def axes(self) -> tuple[AxisSynthesis, AxisSynthesis]:
        return (self.x, self.y)

    @property
    def peak_bound(self) -> tuple[float, float]:
        """Largest possible peak per channel: level·Σ amplitudes (all terms in phase)."""
        return tuple(float(self.level * np.sum(a.audio_amplitudes)) for a in self.axes)

    @property
    def fits(self) -> bool:
        return max(self.peak_bound) <= self.full_scale * (1 + 1e-12)

    @property
    def achievable_alpha(self) -> tuple[float, float]:
        """The α per axis reachable at full scale (the requested α where it already fits)."""
        return tuple(a.alpha * min(1.0, self.full_scale / bound) if bound > 0 else a.alpha
                     for a, bound in zip(self.axes, self.peak_bound))

    def headroom_message(self) -> str:
        """One line: fits, or what is needed and the achievable α instead of clipping."""
        if self.fits:
            return (f"headroom ok: peak ≤ {max(self.peak_bound):.3f} of full scale "
                    f"{self.full_scale:g}")
        parts = []
        for name, axis, bound, reachable in zip("xy", self.axes, self.peak_bound,
                                                self.achievable_alpha):
            if bound > self.full_scale:
                parts.append(f"α_{name} = {axis.alpha:.4g} needs {bound / self.full_scale:.2f}× "
                             f"full scale; achievable α_{name} = {reachable:.4g}")
        return "; ".join(parts)

    def channel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(frequencies_hz, amplitudes, phases_rad), each of shape (2, terms), for the engine."""
        n = max(self.x.terms, self.y.terms)
        out = [np.zeros((2, n)) for _ in range(3)]
        for ch, axis in enumerate(self.axes):
            out[0][ch, :axis.terms] = axis.frequencies_hz
            out[1][ch, :axis.terms] = axis.audio_amplitudes * self.level
            out[2][ch, :axis.terms] = axis.phases_rad
        return tuple(out)


@lru_cache(maxsize=64)
def _searched_set(band_hz: tuple[float, float], terms: int, tolerance_hz: float,
                  step_hz: float) -> tuple[float, ...]:
    return tuple(sorted(search_frequency_set(band_hz, 2 * terms, step_hz=step_hz,
                                             tolerance_hz=tolerance_hz * 1.5, seed=1)))


def default_frequencies(actuator: ActuatorProfile, terms: int) -> tuple[list[float], list[float]]:
    """The profile's default sets for its own term count, else a searched set that passes."""
    if terms == len(actuator.default_x_hz) == len(actuator.default_y_hz):
        return list(actuator.default_x_hz), list(actuator.default_y_hz)
    width = actuator.band_hz[1] - actuator.band_hz[0]
    step = 1.0 if width >= 60 else 0.1
    found = _searched_set(actuator.band_hz, int(terms), 1.0 / actuator.averaging_time_s, step)
    return list(found[0::2]), list(found[1::2])


def plan_synthesis(alpha_x: float, alpha_y: float, *, actuator: ActuatorProfile, terms: int = 5,
                   frequencies_x_hz: ArrayLike | None = None,
                   frequencies_y_hz: ArrayLike | None = None, level: float = 1.0,
                   seed: int = 1, phases_x_rad: ArrayLike | None = None,
                   phases_y_rad: ArrayLike | None = None) -> SynthesisPlan:
    """The synthesis for target Ward roughness ``alpha_x``, ``alpha_y``.

    Parameters
    ----------
    alpha_x, alpha_y
        Ward α per axis (≥ 0); σ = 2α is the reflection-angle spread.
    actuator
        Gain table, band, water depth and limits.
    terms
        Sines per axis (ignored where explicit frequencies are given).
    level
        Master output gain (0 … 1); the amplitudes sent to the engine are level × a/G(f).
    seed
        Start phases are uniform in [0, 2π) from this seed (unless given).

    Returns
    -------
    SynthesisPlan
        With ``fits`` and `SynthesisPlan.headroom_message` for the headroom verdict.
    """
    for name, value in (("alpha_x", alpha_x), ("alpha_y", alpha_y)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    if not (0 <= level <= 1):
        raise ValueError(f"level must be within 0 … 1, got {level!r}")
    default_x, default_y = default_frequencies(actuator, terms) \
        if frequencies_x_hz is None or frequencies_y_hz is None else ([], [])
    fx = np.asarray(default_x if frequencies_x_hz is None else frequencies_x_hz, dtype=float)
    fy = np.asarray(default_y if frequencies_y_hz is None else frequencies_y_hz, dtype=float)
    rng = np.random.default_rng(seed)
    phases = [np.asarray(p, dtype=float) if p is not None else rng.uniform(0, 2 * np.pi, len(f))
              for p, f in ((phases_x_rad, fx), (phases_y_rad, fy))]
    warnings: list[str] = []
    axes = []
    for name, alpha, f, phase in (("x", alpha_x, fx, phases[0]), ("y", alpha_y, fy, phases[1])):
        if f.ndim != 1 or len(f) < 1:
            raise ValueError(f"frequencies_{name}_hz must be a non-empty list, got {f.tolist()!r}")
        if phase.shape != f.shape:
            raise ValueError(f"phases_{name}_rad must have one phase per frequency")
        sigma = sigma_from_alpha(alpha)
        rho = rho_from_sigma(sigma, len(f))
        k = wave_number(f, depth_m=actuator.water_depth_m)
        a = rho / k
        gains = actuator.gain(f)
        axes.append(AxisSynthesis(alpha, sigma, rho, f, k, a, gains, a / gains, phase))
        if math.atan(rho) > LINEAR_REGIME_LIMIT_RAD:
            warnings.append(f"ρ_{name} = {rho:.3f}: the surface tilt atan(ρ) = "
                            f"{math.degrees(math.atan(rho)):.1f}° exceeds 5° (Eq. 5.1); the "
                            "linear model underestimates the spread — see the exact curve")
        if rho > actuator.max_rho:
            warnings.append(f"ρ_{name} = {rho:.3f} exceeds the actuator limit "
                            f"ρ ≤ {actuator.max_rho:g}")
    plan = SynthesisPlan(axes[0], axes[1], float(level), actuator.max_drive,
                         actuator.water_depth_m)
    if not plan.fits:
        warnings.append(plan.headroom_message())
    return replace(plan, warnings=tuple(warnings))


def frequency_verdict(plan: SynthesisPlan, actuator: ActuatorProfile):
    """The checker's verdict on the plan's frequency sets, with the actuator's tolerance."""
    return check_frequencies(plan.x.frequencies_hz, plan.y.frequencies_hz,
                             averaging_time_s=actuator.averaging_time_s, band_hz=actuator.band_hz)


# --- the height field (Eq. A.19) and what it reflects ---------------------------------------

def height_field(plan: SynthesisPlan, x_m: ArrayLike, y_m: ArrayLike, t_s: ArrayLike) -> np.ndarray:
    """h = Σ a_j sin(k_j·x − ω_j·t + φ_j) + Σ b_j sin(k_j·y − ω_j·t + φ_j) (Eq. A.19), metres.

    ``x_m``, ``y_m``, ``t_s`` broadcast against each other.
    """
    x, y, t = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x_m, y_m, t_s)))
    h = np.zeros(x.shape)
    for axis, coord in ((plan.x, x), (plan.y, y)):
        for a, k, w, p in zip(axis.wave_amplitudes_m, axis.wave_numbers_per_m,
                              axis.angular_frequencies, axis.phases_rad):
            h += a * np.sin(k * coord - w * t + p)
    return h


def surface_slopes(plan: SynthesisPlan, t_s: ArrayLike, *, x_m: ArrayLike = 0.0,
                   y_m: ArrayLike = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(∂h/∂x, ∂h/∂y) of the height field at (x, y) and times ``t_s`` (dimensionless)."""
    x, y, t = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x_m, y_m, t_s)))
    slopes = []
    for axis, coord in ((plan.x, x), (plan.y, y)):
        s = np.zeros(coord.shape)
        for a, k, w, p in zip(axis.wave_amplitudes_m, axis.wave_numbers_per_m,
                              axis.angular_frequencies, axis.phases_rad):
            s += a * k * np.cos(k * coord - w * t + p)
        slopes.append(s)
    return slopes[0], slopes[1]


def reflection_angles(slope_x: ArrayLike, slope_y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Reflection directions of a vertical ray off normals (−s_x, −s_y, 1) (Eq. A.20–A.21).

    Returns the angles (rad) of the reflected ray to the vertical, projected on the x–z and
    y–z planes; in the linear limit they are 2·s_x and 2·s_y.
    """
    sx, sy = np.asarray(slope_x, dtype=float), np.asarray(slope_y, dtype=float)
    norm2 = sx ** 2 + sy ** 2 + 1
    # incident l = (0, 0, −1); r = l − 2(l·n)n with n = (−s_x, −s_y, 1)/|n|; signs as in
    # Eq. A.1 (δ = 2·atan h' in one dimension)
    rx, ry, rz = -2 * sx / norm2, -2 * sy / norm2, -1 + 2 / norm2
    return np.arctan2(-rx, rz), np.arctan2(-ry, rz)


def sample_times(plan: SynthesisPlan, seconds: float, *, samplerate_hz: float | None = None) -> np.ndarray:
    """Evenly spaced times covering ``seconds`` at ≥ 8 samples per period of the fastest term."""
    fastest = max(float(np.max(plan.x.frequencies_hz)), float(np.max(plan.y.frequencies_hz)))
    rate = samplerate_hz or 8.0 * fastest
    return np.arange(int(seconds * rate)) / rate


def trajectory_image(delta_x_rad: ArrayLike, delta_y_rad: ArrayLike, *, half_range_rad: float,
                     bins: int = 96) -> np.ndarray:
    """Time-averaged reflected-beam trajectory (Fig. 5.12): 2-D histogram, rows = δ_y, cols = δ_x."""
    edges = np.linspace(-half_range_rad, half_range_rad, bins + 1)
    hist, _, _ = np.histogram2d(np.asarray(delta_y_rad).ravel(), np.asarray(delta_x_rad).ravel(),
                                bins=(edges, edges))
    total = hist.sum()
    return hist / total if total else hist


def elliptical_gaussian_image(sigma_x_rad: float, sigma_y_rad: float, *, half_range_rad: float,
                              bins: int = 96) -> np.ndarray:
    """The predicted highlight: product of the two axes' Gaussians on the same grid, sums to 1."""
    centres = (np.arange(bins) + 0.5) / bins * 2 * half_range_rad - half_range_rad
    gx = np.exp(-0.5 * (centres / max(sigma_x_rad, 1e-9)) ** 2)
    gy = np.exp(-0.5 * (centres / max(sigma_y_rad, 1e-9)) ** 2)
    image = np.outer(gy, gx)
    return image / image.sum()


def checkerboard_reflection(delta_x_rad: ArrayLike, delta_y_rad: ArrayLike, *, size_px: int = 160,
                            squares: int = 8, target_distance_mm: float = 200.0,
                            pitch_mm: float = 10.0, fresnel: float = 1.0) -> np.ndarray:
    """A checkerboard seen in the time-averaged surface (Fig. 5.14/5.15).

    Every reflection direction shifts the mirrored board by D·tan δ on the target plane; the
    long exposure averages those shifted boards: the board convolved with the histogram of
    shifts. ``fresnel`` scales the brightness (Eq. A.17 at the viewing angle).
    """
    mm_per_px = squares * pitch_mm / size_px
    yy, xx = np.mgrid[0:size_px, 0:size_px]
    board = (((xx * mm_per_px) // pitch_mm + (yy * mm_per_px) // pitch_mm) % 2).astype(float)
    dx = target_distance_mm * np.tan(np.asarray(delta_x_rad, dtype=float).ravel()) / mm_per_px
    dy = target_distance_mm * np.tan(np.asarray(delta_y_rad, dtype=float).ravel()) / mm_per_px
    edges = np.arange(-size_px // 2, size_px // 2 + 1) - 0.5
    kernel, _, _ = np.histogram2d(dy, dx, bins=(edges, edges))
    if kernel.sum() == 0:
        return board * fresnel
    kernel /= kernel.sum()
    blurred = np.fft.irfft2(np.fft.rfft2(board) * np.fft.rfft2(np.fft.ifftshift(kernel)),
                            s=board.shape)
    return np.clip(blurred, 0.0, 1.0) * fresnel
