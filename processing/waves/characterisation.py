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

from processing.waves.actuators import ActuatorProfile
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


def merge_gain_table(actuator: ActuatorProfile,
                     measured: Sequence[GainMeasurement]) -> ActuatorProfile:
    """``actuator`` with its gain table G(f) replaced by ``measured`` over the measured band.

    Rows of the old table outside the measured frequencies are kept (so the table still covers
    the actuator's band when only part of it was characterised), rows inside are replaced by
    the measurements; the source says which band was characterised.

    Parameters
    ----------
    actuator
        The profile whose table is updated (not modified: a new profile is returned).
    measured
        One `GainMeasurement` per frequency, in any order (`gain_table`).

    Raises
    ------
    ValueError
        No measurement, a frequency measured twice, or a gain that is not positive.

    Examples
    --------
    >>> from processing.waves.actuators import load_actuator
    >>> tank = load_actuator("tank")
    >>> m = GainMeasurement(20.0, 0.05, 10.0, 0.02, 1e-3)
    >>> merged = merge_gain_table(tank, [m])
    >>> float(merged.gain(20.0)), merged.gain_source
    (0.001, 'characterised 20–20 Hz')
    """
    if not measured:
        raise ValueError("measured must hold at least one gain measurement")
    rows = sorted(measured, key=lambda m: m.frequency_hz)
    f = np.array([m.frequency_hz for m in rows], dtype=float)
    g = np.array([m.gain_m_per_unit for m in rows], dtype=float)
    repeated = f[1:][np.diff(f) == 0]
    if len(repeated):
        raise ValueError(f"measured: frequency {repeated[0]:g} Hz was measured more than once")
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        bad = rows[int(np.flatnonzero(~(np.isfinite(g) & (g > 0)))[0])]
        raise ValueError(f"measured: the gain at {bad.frequency_hz:g} Hz must be a positive "
                         f"number, got {bad.gain_m_per_unit!r} (was the spot seen?)")
    old_f, old_g = actuator.gain_frequency_hz, actuator.gain_m_per_unit
    keep = (old_f < f[0]) | (old_f > f[-1])
    freqs = np.concatenate([old_f[keep], f])
    gains = np.concatenate([old_g[keep], g])
    order = np.argsort(freqs)
    return actuator.with_gain_table(freqs[order], gains[order],
                                    f"characterised {f[0]:g}–{f[-1]:g} Hz")
