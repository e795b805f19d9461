"""Measurements on rendered signals and simulated surfaces: spectra, moments, spot deflection.

These are the checks of the issue's "done means": FFT peaks and amplitudes of a render, the
ρ they imply through G(f) and the dispersion relation, and the variance and excess kurtosis of
slopes; plus the laser-spot deflection the actuator characterisation measures.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class SpectralPeak:
    frequency_hz: float
    amplitude: float


def spectral_peaks(signal: ArrayLike, samplerate_hz: float, *, count: int | None = None,
                   threshold: float = 0.02) -> list[SpectralPeak]:
    """Sinusoid peaks of a 1-D signal: frequency and amplitude (flat-top window, ≈0.01 % error).

    Peaks are local maxima above ``threshold`` × the largest; with ``count`` the largest
    ``count`` of them are returned, sorted by frequency.
    """
    x = np.asarray(signal, dtype=float)
    if x.ndim != 1 or len(x) < 16:
        raise ValueError("signal must be a 1-D array of at least 16 samples")
    from scipy.signal.windows import flattop

    window = flattop(len(x), sym=False)
    spectrum = np.abs(np.fft.rfft(x * window)) * 2 / window.sum()
    freqs = np.fft.rfftfreq(len(x), 1 / samplerate_hz)
    local = (spectrum[1:-1] > spectrum[:-2]) & (spectrum[1:-1] >= spectrum[2:])
    index = np.nonzero(local & (spectrum[1:-1] > threshold * spectrum.max()))[0] + 1
    if count is not None:
        index = index[np.argsort(spectrum[index])[::-1][:count]]
    peaks = []
    for i in sorted(index):
        # parabolic interpolation of the log spectrum for the frequency between bins
        a, b, c = np.log(spectrum[i - 1:i + 2] + 1e-300)
        offset = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
        peaks.append(SpectralPeak(float(freqs[i] + offset * (freqs[1] - freqs[0])),
                                  float(spectrum[i])))
    return peaks


def excess_kurtosis(values: ArrayLike) -> float:
    """Fourth standardised moment minus 3 (−1.5 for one sine, −1.5/n for n independent ones)."""
    x = np.asarray(values, dtype=float).ravel()
    x = x - x.mean()
    variance = np.mean(x ** 2)
    return float(np.mean(x ** 4) / variance ** 2 - 3.0)


def spot_profile_amplitude_px(image: ArrayLike, *, axis: int, spot_sigma_px: float,
                              background: float | None = None) -> tuple[float, float]:
    """Amplitude of a sinusoidal spot sweep along ``axis`` of a time-averaged spot image.

    A spot swept sinusoidally with amplitude A has the arcsine profile of variance A²/2; the
    spot's own Gaussian adds σ_spot². So A = √(2·(var − σ_spot²)). Returns (A, centre) in
    pixels; the background (default: the image median) is subtracted first.
    """
    img = np.asarray(image, dtype=float)
    if img.ndim != 2:
        raise ValueError(f"image must be 2-D, got shape {img.shape}")
    level = float(np.median(img)) if background is None else float(background)
    profile = (img - level).sum(axis=1 - axis)      # noise averages out in the sums
    noise = 1.4826 * float(np.median(np.abs(profile - np.median(profile)))) + 1e-12
    lit = np.nonzero(profile > 8 * noise)[0]
    if len(lit) == 0:
        raise ValueError("the image shows no spot above the background")
    margin = int(math.ceil(4 * spot_sigma_px)) + 1
    low, high = max(lit[0] - margin, 0), min(lit[-1] + margin + 1, len(profile))
    window = np.clip(profile[low:high], 0.0, None)
    position = np.arange(low, high)
    total = window.sum()
    centre = float((window * position).sum() / total)
    variance = float((window * (position - centre) ** 2).sum() / total)
    return math.sqrt(max(2 * (variance - spot_sigma_px ** 2), 0.0)), centre
