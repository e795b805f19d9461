"""Actuator profiles: band, gain table G(f), water depth, limits and default frequency sets.

A profile is a TOML file (``resources/actuators/*.toml`` ships two: ``small``, the HDD-arm
actuator of seed Setup 2, and ``tank``, the ripple tank of Setup 1). G(f) is the wave amplitude
per unit of drive (m per full-scale unit) at each frequency, linearly interpolated between table
rows; the characterisation plan measures it and `save_actuator` writes it back atomically.
Loading never executes anything and names the file and field of any bad value.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from processing.io.atomic import atomic_write_text
from processing.io.files import read_toml_file

ACTUATOR_FORMAT = 1


class ActuatorProfileError(ValueError):
    """A bad actuator profile: the message names the file and the field."""


@dataclass(frozen=True)
class ResonanceModel:
    """Driven damped oscillator: G(f) = peak·|H(f)|/max|H|, |H| = 1/√((1−r²)² + (r/Q)²)."""

    resonance_hz: float
    quality: float
    peak_gain_m_per_unit: float

    def gain(self, frequency_hz: ArrayLike) -> np.ndarray:
        f = np.asarray(frequency_hz, dtype=float)
        r = f / self.resonance_hz
        response = 1.0 / np.sqrt((1 - r ** 2) ** 2 + (r / self.quality) ** 2)
        q = self.quality
        peak = q / math.sqrt(1 - 1 / (4 * q * q)) if q > 1 / math.sqrt(2) else 1.0
        return self.peak_gain_m_per_unit * response / peak


@dataclass(frozen=True)
class ActuatorProfile:
    """One actuator coupled to its water surface."""

    key: str
    name: str
    band_hz: tuple[float, float]
    water_depth_mm: float
    gain_frequency_hz: np.ndarray
    gain_m_per_unit: np.ndarray
    default_x_hz: tuple[float, ...]
    default_y_hz: tuple[float, ...]
    averaging_time_s: float = 4.0
    max_drive: float = 1.0              # full scale of one channel (peak, digital units)
    max_rho: float = 0.2                # beyond this the actuator becomes unstable (§5.5.1)
    gain_source: str = ""
    simulation: ResonanceModel | None = None
    # geometry of the checkerboard preview: square size and its distance from the water
    checker_pitch_mm: float = 10.0
    checker_distance_mm: float = 200.0
    path: Path | None = field(default=None, compare=False)

    @property
    def water_depth_m(self) -> float:
        return self.water_depth_mm / 1000.0

    def gain(self, frequency_hz: ArrayLike) -> np.ndarray:
        """G(f) in m per unit drive, linear between table rows; `ValueError` outside the table."""
        f = np.asarray(frequency_hz, dtype=float)
        low, high = self.gain_frequency_hz[0], self.gain_frequency_hz[-1]
        if np.any(f < low - 1e-9) or np.any(f > high + 1e-9):
            raise ValueError(f"frequency {f.tolist()!r} Hz outside the gain table "
                             f"{low:g}–{high:g} Hz of actuator {self.key!r}")
        return np.interp(f, self.gain_frequency_hz, self.gain_m_per_unit)

    def with_gain_table(self, frequency_hz: ArrayLike, gain_m_per_unit: ArrayLike,
                        source: str) -> ActuatorProfile:
        f = np.asarray(frequency_hz, dtype=float)
        g = np.asarray(gain_m_per_unit, dtype=float)
        _check_table(f, g, "gain table", str(self.path or self.key))
        return replace(self, gain_frequency_hz=f, gain_m_per_unit=g, gain_source=source)

    def to_toml_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "format": ACTUATOR_FORMAT,
            "actuator": {"key": self.key, "name": self.name, "band_hz": list(self.band_hz),
                         "water_depth_mm": self.water_depth_mm,
                         "averaging_time_s": self.averaging_time_s,
                         "max_drive": self.max_drive, "max_rho": self.max_rho,
                         "frequencies_x_hz": list(self.default_x_hz),
                         "frequencies_y_hz": list(self.default_y_hz)},
            "gain": {"source": self.gain_source,
                     "frequency_hz": [float(v) for v in self.gain_frequency_hz],
                     "gain_m_per_unit": [float(v) for v in self.gain_m_per_unit]},
        }
        data["display"] = {"checker_pitch_mm": self.checker_pitch_mm,
                           "checker_distance_mm": self.checker_distance_mm}
        if self.simulation is not None:
            data["simulation"] = {"resonance_hz": self.simulation.resonance_hz,
                                  "quality": self.simulation.quality,
                                  "peak_gain_m_per_unit": self.simulation.peak_gain_m_per_unit}
        return data


def _check_table(f: np.ndarray, g: np.ndarray, what: str, source: str) -> None:
    if f.ndim != 1 or f.shape != g.shape or len(f) < 2:
        raise ActuatorProfileError(f"{source}: {what} needs equally long frequency_hz and "
                                   f"gain_m_per_unit lists of at least 2 rows, got "
                                   f"{f.shape} and {g.shape}")
    if not np.all(np.isfinite(f)) or not np.all(np.diff(f) > 0):
        raise ActuatorProfileError(f"{source}: {what} frequency_hz must increase strictly")
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise ActuatorProfileError(f"{source}: {what} gain_m_per_unit must be positive")


def shipped_actuator_dir() -> Path:
    from resources import resource_path  # resources is a data package, not a layer
    return resource_path("actuators")


def actuator_names(extra_dirs: tuple[Path, ...] = ()) -> list[str]:
    """Keys of the shipped profiles and of the ``*.toml`` files in ``extra_dirs``."""
    names = {p.stem for d in (shipped_actuator_dir(), *extra_dirs) if d.is_dir()
             for p in d.glob("*.toml")}
    return sorted(names)


def load_actuator(name_or_path: str | Path, *,
                  search_dirs: tuple[Path, ...] = ()) -> ActuatorProfile:
    """Load a profile by key (``small``, ``tank``: ``search_dirs`` first, then shipped) or path."""
    text = str(name_or_path)
    path = Path(text)
    # a name is a bare key; anything that looks like or is a path is read as a file
    if not (text.endswith(".toml") or path.is_file() or "/" in text or os.sep in text):
        for folder in (*search_dirs, shipped_actuator_dir()):
            candidate = Path(folder) / f"{text}.toml"
            if candidate.is_file():
                path = candidate
                break
        else:
            raise ActuatorProfileError(f"no actuator profile {text!r}; known: "
                                       f"{', '.join(actuator_names(search_dirs))} "
                                       "(or give a path to a .toml file)")
    data = read_toml_file(path, "actuator profile", ActuatorProfileError)
    return parse_actuator(data, source=path)


def parse_actuator(data: dict[str, Any], *, source: str | Path = "actuator profile") -> ActuatorProfile:
    """Validate a profile's TOML data; `ActuatorProfileError` names the field."""
    src = str(source)

    def need(table: dict, key: str, where: str) -> Any:
        if key not in table:
            raise ActuatorProfileError(f"{src}: [{where}] lacks field {key!r}")
        return table[key]

    def number(value: Any, where: str, positive: bool = True) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or (positive and value <= 0):
            raise ActuatorProfileError(f"{src}: field {where} must be a positive number, "
                                       f"got {value!r}")
        return float(value)

    if data.get("format", ACTUATOR_FORMAT) != ACTUATOR_FORMAT:
        raise ActuatorProfileError(f"{src}: field format must be {ACTUATOR_FORMAT}, "
                                   f"got {data.get('format')!r}")
    actuator = data.get("actuator")
    gain = data.get("gain")
    if not isinstance(actuator, dict) or not isinstance(gain, dict):
        raise ActuatorProfileError(f"{src}: needs the tables [actuator] and [gain]")
    band = need(actuator, "band_hz", "actuator")
    if not isinstance(band, list) or len(band) != 2:
        raise ActuatorProfileError(f"{src}: field actuator.band_hz must be [low, high], got {band!r}")
    low, high = (number(v, "actuator.band_hz") for v in band)
    if not low < high:
        raise ActuatorProfileError(f"{src}: actuator.band_hz low must be below high, got {band!r}")

    def numbers(table: dict, key: str, where: str) -> list[float]:
        values = need(table, key, where)
        if not isinstance(values, list) or not values:
            raise ActuatorProfileError(f"{src}: field {where}.{key} must be a non-empty list "
                                       f"of positive numbers, got {values!r}")
        return [number(v, f"{where}.{key}") for v in values]

    def frequencies(key: str) -> tuple[float, ...]:
        return tuple(numbers(actuator, key, "actuator"))

    f = np.asarray(numbers(gain, "frequency_hz", "gain"))
    g = np.asarray(numbers(gain, "gain_m_per_unit", "gain"))
    _check_table(f, g, "[gain]", src)
    if f[0] > low or f[-1] < high:
        raise ActuatorProfileError(f"{src}: the gain table ({f[0]:g}–{f[-1]:g} Hz) must cover "
                                   f"the band {low:g}–{high:g} Hz")
    simulation = None
    if isinstance(data.get("simulation"), dict):
        sim = data["simulation"]
        simulation = ResonanceModel(number(need(sim, "resonance_hz", "simulation"),
                                           "simulation.resonance_hz"),
                                    number(need(sim, "quality", "simulation"), "simulation.quality"),
                                    number(need(sim, "peak_gain_m_per_unit", "simulation"),
                                           "simulation.peak_gain_m_per_unit"))
    display = data.get("display", {})
    if not isinstance(display, dict):
        raise ActuatorProfileError(f"{src}: [display] must be a table")
    key = actuator.get("key", Path(src).stem)
    return ActuatorProfile(
        key=str(key), name=str(actuator.get("name", key)), band_hz=(low, high),
        water_depth_mm=number(need(actuator, "water_depth_mm", "actuator"),
                              "actuator.water_depth_mm"),
        gain_frequency_hz=f, gain_m_per_unit=g,
        default_x_hz=frequencies("frequencies_x_hz"), default_y_hz=frequencies("frequencies_y_hz"),
        averaging_time_s=number(actuator.get("averaging_time_s", 4.0), "actuator.averaging_time_s"),
        max_drive=number(actuator.get("max_drive", 1.0), "actuator.max_drive"),
        max_rho=number(actuator.get("max_rho", 0.2), "actuator.max_rho"),
        gain_source=str(gain.get("source", "")), simulation=simulation,
        checker_pitch_mm=number(display.get("checker_pitch_mm", 10.0), "display.checker_pitch_mm"),
        checker_distance_mm=number(display.get("checker_distance_mm", 200.0),
                                   "display.checker_distance_mm"),
        path=Path(source) if isinstance(source, Path) else None)


def save_actuator(profile: ActuatorProfile, path: str | Path) -> Path:
    """Write ``profile`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    import tomli_w

    target = Path(path)
    text = ("# Actuator profile of Light Transport Studio (seed §5.4–5.5.1).\n"
            "# gain: G(f), wave amplitude per unit drive, in m per full-scale unit.\n"
            + tomli_w.dumps(profile.to_toml_dict()))
    return atomic_write_text(target, text)
