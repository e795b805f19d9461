"""Actuator gain G(f) from laser-spot images (seed §5.5.1, Fig. 5.10).

A sine of drive amplitude d at frequency f makes a wave of amplitude a = G(f)·d; its slope
amplitude ρ = a·k(f) tilts the reflected beam by up to δ_max = 2·atan ρ, so the spot on a screen
at distance D sweeps ±D·tan δ_max. From the swept amplitude in a time-averaged image:
ρ = tan(atan(A·pixel/D)/2), a = ρ/k, G = a/d.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from processing.waves.analysis import spot_profile_amplitude_px
from processing.waves.physics import wave_number


@dataclass(frozen=True)
class GainMeasurement:
    frequency_hz: float
    drive: float
    sweep_amplitude_px: float
    rho: float
    gain_m_per_unit: float


def measure_gain(image: np.ndarray, *, frequency_hz: float, drive: float, channel: int,
                 depth_m: float, screen_distance_mm: float, pixel_mm: float,
                 spot_sigma_px: float) -> GainMeasurement:
    """G(f) from one time-averaged spot image (channel 0 sweeps columns, channel 1 rows)."""
    if not (drive > 0 and frequency_hz > 0):
        raise ValueError(f"drive and frequency_hz must be > 0, got {drive!r}, {frequency_hz!r}")
    amplitude_px, _ = spot_profile_amplitude_px(image, axis=1 if channel == 0 else 0,
                                                spot_sigma_px=spot_sigma_px)
    delta_max = math.atan(amplitude_px * pixel_mm / screen_distance_mm)
    rho = math.tan(delta_max / 2)
    k = float(wave_number(frequency_hz, depth_m=depth_m))
    return GainMeasurement(frequency_hz, drive, amplitude_px, rho, rho / k / drive)


def gain_table(images: Sequence[np.ndarray], metadata: Sequence[dict], *,
               depth_m: float) -> list[GainMeasurement]:
    """One `GainMeasurement` per captured frame of the characterisation plan.

    ``metadata`` are the frames' records: ``frequency_hz``, ``drive``, ``channel`` and the
    camera geometry in ``camera_extra`` (``screen_distance_mm``, ``pixel_mm``,
    ``spot_sigma_px``).
    """
    out = []
    for image, meta in zip(images, metadata):
        extra = meta.get("camera_extra", {})
        try:
            geometry = {k: float(extra[k]) for k in ("screen_distance_mm", "pixel_mm",
                                                     "spot_sigma_px")}
        except KeyError as exc:
            raise ValueError(f"frame metadata lacks the camera geometry {exc}: the camera must "
                             "report screen_distance_mm, pixel_mm and spot_sigma_px") from None
        out.append(measure_gain(image, frequency_hz=float(meta["frequency_hz"]),
                                drive=float(meta["drive"]), channel=int(meta["channel"]),
                                depth_m=depth_m, **geometry))
    return out
