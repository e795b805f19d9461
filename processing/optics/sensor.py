"""Camera sensor model: shot noise, read noise, gain, quantisation to 12 or 14 bits.

Signal in electrons; digital numbers ``DN = clip(round(gain · (Poisson(e) + N(0, σ_read)) +
black), 0, 2^bits − 1)`` stored as ``uint16``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from processing.compiled import LazyKernel

SUPPORTED_BIT_DEPTHS = (12, 14)
#: The compiled quantisation (None without numba or with ``LTSTUDIO_RENDER=numpy``).
_quantise = LazyKernel("processing.optics._sensor_kernels", "quantise", "LTSTUDIO_RENDER",
                       "sensor quantisation")


@dataclass(frozen=True)
class SensorModel:
    """Full well, read noise (electrons), bit depth and black level of a camera sensor."""

    bit_depth: int = 12
    full_well_e: float = 20000.0
    read_noise_e: float = 3.0
    black_level_dn: int | None = None     # default 2**(bit_depth − 6)

    def __post_init__(self) -> None:
        if self.bit_depth not in SUPPORTED_BIT_DEPTHS:
            raise ValueError(f"`bit_depth` must be one of {SUPPORTED_BIT_DEPTHS}, "
                             f"got {self.bit_depth!r}")
        if not self.full_well_e > 0 or not self.read_noise_e >= 0:
            raise ValueError(f"full_well_e must be > 0 and read_noise_e >= 0, got "
                             f"{self.full_well_e!r}, {self.read_noise_e!r}")

    @property
    def max_dn(self) -> int:
        return 2 ** self.bit_depth - 1

    @property
    def black_dn(self) -> int:
        return 2 ** (self.bit_depth - 6) if self.black_level_dn is None else self.black_level_dn

    @property
    def gain_dn_per_e(self) -> float:
        """Digital numbers per electron (full well maps to full scale)."""
        return self.max_dn / self.full_well_e


def expose(electrons: np.ndarray, sensor: SensorModel, rng: np.random.Generator) -> np.ndarray:
    """Noisy, quantised ``uint16`` image of the mean signal ``electrons`` (never modified).

    Shot noise is Poisson in the electrons, read noise Gaussian; the same ``rng`` state gives
    the same image.
    """
    mean = np.clip(np.asarray(electrons, dtype=np.float64), 0.0, None)
    shot = rng.poisson(mean)
    read = rng.standard_normal(mean.shape, dtype=np.float32)
    kernel = _quantise()
    if kernel is not None:
        out = np.empty(mean.shape, np.uint16)
        kernel(shot.reshape(-1), read.reshape(-1), np.float32(sensor.read_noise_e),
               np.float32(sensor.gain_dn_per_e), np.float32(sensor.black_dn),
               np.float32(sensor.max_dn), out.reshape(-1))
        return out
    shot = shot.astype(np.float32)
    read = read * np.float32(sensor.read_noise_e)
    counts = (shot + read) * np.float32(sensor.gain_dn_per_e) + np.float32(sensor.black_dn)
    return np.clip(np.rint(counts), 0, sensor.max_dn).astype(np.uint16)


def expected_dn_moments(electrons: float, sensor: SensorModel) -> tuple[float, float]:
    """Mean and variance (DN, before quantisation and clipping) of a pixel's value."""
    gain = sensor.gain_dn_per_e
    return (gain * electrons + sensor.black_dn,
            gain * gain * (electrons + sensor.read_noise_e ** 2))
