"""What a bispectral measurement costs: exposures per capture and hours (seed §4.4.3, §4.5).

A *capture* is one wavelength pair at one turntable angle: the filters settle, then an HDR
exposure series is recorded. The seed's full series doubles from 1 ms to 16 s (15 exposures,
≈ 33 s of light per capture), which for 170 pairs × 31 angles comes to about 45 hours. When the
signal of a capture can be predicted — from the key angles' measurements — only the exposures
that bracket it are needed (`planned_exposures`), which is where a planned measurement saves
most of its time besides measuring fewer pairs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from processing.brrdf.errors import BrrdfError

FULL_SERIES_MIN_S = 1e-3
FULL_SERIES_MAX_S = 16.0


def exposure_ladder(min_s: float = FULL_SERIES_MIN_S, max_s: float = FULL_SERIES_MAX_S
                    ) -> list[float]:
    """The doubling exposure series ``min_s``, 2·min_s, … while within ``max_s`` (+5 %):
    1 ms … 16 s gives 15 exposures, the last 16.384 s."""
    if not 0 < min_s <= max_s:
        raise BrrdfError(f"exposures need 0 < min ≤ max, got {min_s!r} … {max_s!r}")
    ladder = [float(min_s)]
    while ladder[-1] * 2 <= max_s * 1.05:
        ladder.append(ladder[-1] * 2)
    return ladder


@dataclass(frozen=True)
class GoniometerTiming:
    """Device timings of the bispectral goniometer (defaults: the virtual one; the seed's
    VariSpec filters settle in 50–150 ms, a cooled still camera reads out in ~0.1 s)."""

    filter_settle_s: float = 0.15         # both filters tune at once
    readout_s: float = 0.1
    turntable_speed_deg_per_s: float = 10.0
    source_switch_s: float = 0.5          # xenon shutter or LED wheel

    def capture_s(self, exposures) -> float:
        """One capture: the filters settle, then each exposure and its readout."""
        exposures = list(exposures)
        return self.filter_settle_s + sum(exposures) + self.readout_s * len(exposures)


def planned_exposures(rate_min: float, rate_max: float, *, full_well: float,
                      noise_floor: float, ladder: list[float] | None = None,
                      top_fraction: float = 0.8, bottom_fraction: float = 0.05,
                      max_ratio: float = 16.0) -> list[float]:
    """The exposures of the ladder that bracket a capture whose pixels collect between
    ``rate_min`` and ``rate_max`` (signal units per second, the same as ``full_well``).

    The shortest keeps the brightest pixel below ``top_fraction`` of full well, the longest
    lifts the dimmest to ``bottom_fraction`` of full well (or at least ten times the
    ``noise_floor``) unless the ladder ends first; consecutive exposures differ by at most
    ``max_ratio`` so every pixel is well exposed in one of them.
    """
    ladder = sorted(ladder or exposure_ladder())
    if not (rate_max >= rate_min >= 0 and rate_max > 0):
        raise BrrdfError(f"signal rates must satisfy 0 ≤ min ≤ max, max > 0, got "
                         f"{rate_min!r} … {rate_max!r}")
    short_limit = top_fraction * full_well / rate_max
    shortest = max([t for t in ladder if t <= short_limit] or [ladder[0]])
    wanted = max(bottom_fraction * full_well, 10.0 * noise_floor)
    long_needed = wanted / rate_min if rate_min > 0 else ladder[-1]
    longest = min([t for t in ladder if t >= long_needed] or [ladder[-1]])
    longest = max(longest, shortest)
    chosen = [shortest]
    while chosen[-1] < longest:
        options = [t for t in ladder if chosen[-1] < t <= min(longest, chosen[-1] * max_ratio)]
        chosen.append(max(options) if options else min(t for t in ladder if t > chosen[-1]))
    return chosen


def measurement_hours(captures_per_angle: list[int], angles_deg: list[float],
                      exposures_per_capture: list[list[float]] | float,
                      timing: GoniometerTiming = GoniometerTiming()) -> float:
    """Hours of a measurement: each angle's captures plus the turntable moves between angles.

    ``exposures_per_capture`` is one exposure list per capture (in order), or the seconds of
    one capture for all.
    """
    moves = sum(abs(b - a) for a, b in zip([0.0, *angles_deg], angles_deg))
    seconds = moves / timing.turntable_speed_deg_per_s
    total_captures = int(sum(captures_per_angle))
    if isinstance(exposures_per_capture, (int, float)):
        seconds += total_captures * float(exposures_per_capture)
    else:
        if len(exposures_per_capture) != total_captures:
            raise BrrdfError(f"{len(exposures_per_capture)} exposure lists for "
                             f"{total_captures} captures")
        seconds += sum(timing.capture_s(e) for e in exposures_per_capture)
    return seconds / 3600.0


def full_measurement_hours(angles_deg: list[float], pairs: int,
                           timing: GoniometerTiming = GoniometerTiming()) -> float:
    """Hours of the full measurement: every pair at every angle with the full 1 ms … 16 s series."""
    per_capture = timing.capture_s(exposure_ladder())
    return measurement_hours([pairs] * len(angles_deg), list(angles_deg), per_capture, timing)


def parse_angle_range(text: str) -> list[float]:
    """``"0:150:5"`` (start:stop:step, stop included) or ``"0,70,150"`` → degrees."""
    text = str(text).strip()
    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            return [round(start + k * step, 9) for k in range(count)]
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise BrrdfError(f"angles {text!r}: expected START:STOP:STEP or degrees separated by "
                         "commas") from None
    if not values or not all(np.isfinite(values)):
        raise BrrdfError(f"angles {text!r}: no angle given")
    return values
