"""From goniometer frames to bispectral samples: exposures, HDR merge, calibrated values.

A *capture* is one wavelength pair at one turntable angle, recorded as an exposure series of
frames. `MeasurementSetup` holds what turns its frames into the radiance factors f̃ of the
sphere's pixels: the bispectral grid, the spectral calibration (`calibration.
SpectralCalibration`, from a Spectralon capture), the sphere's geometry in the image and the
camera's sensor. The plan (`devices.plans.brrdf`) and the reconstruction (`reconstruct`) both
use it, so what the plan decided from and what the reconstruction computes are the same.

Values here are *scaled* (s_k × signal, geometry corrected); the crosstalk correction needs a
pixel's whole bispectral vector and is applied to full vectors only (`corrected`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from processing.brrdf.calibration import SpectralCalibration, merge_exposures
from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import SphereAngles, sphere_angles
from processing.brrdf.grid import BispectralGrid, default_grid
from processing.brrdf.timing import exposure_ladder
from processing.optics.sensor import SensorModel

#: A pixel counts as saturated at this share of the range above black (`merge_exposures`).
SATURATION_FRACTION = 0.95
#: Pixels nearer the sphere's terminator than this (cos θ_i) are not used: their signal is
#: weak and their geometry least certain.
MIN_COS_INCIDENCE = 0.15
MIN_COS_EXITANCE = 0.15


@dataclass(frozen=True)
class SphereGeometry:
    """The sample sphere in the camera image (the goniometer camera's geometry settings)."""

    width: int = 320
    height: int = 240
    sphere_radius_mm: float = 25.0
    camera_distance_mm: float | None = 1000.0
    light_distance_mm: float | None = 1500.0
    margin: float = 0.1

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SphereGeometry:
        known = {f for f in cls.__dataclass_fields__}
        values = {k: v for k, v in dict(data).items() if k in known}
        try:
            return cls(**values)
        except TypeError as exc:
            raise BrrdfError(f"geometry: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        return {"width": int(self.width), "height": int(self.height),
                "sphere_radius_mm": float(self.sphere_radius_mm),
                "camera_distance_mm": self.camera_distance_mm,
                "light_distance_mm": self.light_distance_mm, "margin": float(self.margin)}

    def angles(self, beta_deg: float) -> SphereAngles:
        return _angles(self, round(float(beta_deg), 9))

    def usable(self, beta_deg: float) -> np.ndarray:
        """(H, W) pixels whose samples are used: on the lit, seen sphere, not at grazing angles."""
        return _usable(self, round(float(beta_deg), 9))


@lru_cache(maxsize=64)
def _angles(geometry: SphereGeometry, beta_deg: float) -> SphereAngles:
    return sphere_angles(math.radians(min(abs(beta_deg), 180.0)),
                         (geometry.width, geometry.height),
                         sphere_radius_mm=geometry.sphere_radius_mm,
                         camera_distance_mm=geometry.camera_distance_mm,
                         light_distance_mm=geometry.light_distance_mm, margin=geometry.margin)


@lru_cache(maxsize=64)
def _usable(geometry: SphereGeometry, beta_deg: float) -> np.ndarray:
    angles = _angles(geometry, beta_deg)
    with np.errstate(invalid="ignore"):
        mask = (np.asarray(angles.mask, bool) & (np.cos(angles.theta_i) >= MIN_COS_INCIDENCE)
                & (np.cos(angles.theta_o) >= MIN_COS_EXITANCE))
    mask.setflags(write=False)
    return mask


@dataclass(frozen=True)
class MeasurementSetup:
    """Everything that turns a capture's frames into scaled radiance factors per pixel."""

    grid: BispectralGrid
    calibration: SpectralCalibration | None
    geometry: SphereGeometry = field(default_factory=SphereGeometry)
    sensor: SensorModel = field(default_factory=SensorModel)
    dark_current_e_per_s: float = 0.0

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> MeasurementSetup:
        """From a plan's parameters (``grid``, ``calibration``, ``geometry``, ``sensor``,
        ``dark_current_e_per_s``; `to_params` writes them)."""
        grid = (BispectralGrid.from_dict(params["grid"]) if params.get("grid")
                else default_grid())
        calibration = (calibration_from_dict(params["calibration"], grid)
                       if params.get("calibration") is not None else None)
        sensor = params.get("sensor") or {}
        try:
            sensor_model = SensorModel(bit_depth=int(sensor.get("bit_depth", 12)),
                                       full_well_e=float(sensor.get("full_well_e", 20000.0)),
                                       read_noise_e=float(sensor.get("read_noise_e", 3.0)))
        except (TypeError, ValueError) as exc:
            raise BrrdfError(f"sensor: {exc}") from None
        return cls(grid, calibration, SphereGeometry.from_dict(params.get("geometry") or {}),
                   sensor_model, float(params.get("dark_current_e_per_s", 0.0)))

    def to_params(self) -> dict[str, Any]:
        return {"grid": self.grid.to_dict(),
                "calibration": None if self.calibration is None else self.calibration.to_dict(),
                "geometry": self.geometry.to_dict(),
                "sensor": {"bit_depth": self.sensor.bit_depth,
                           "full_well_e": self.sensor.full_well_e,
                           "read_noise_e": self.sensor.read_noise_e},
                "dark_current_e_per_s": self.dark_current_e_per_s}

    # exposures -------------------------------------------------------------------------------
    def electrons(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Electrons of the masked pixels of one frame (black level removed)."""
        dn = np.asarray(frame, dtype=np.float64)[mask]
        return (dn - self.sensor.black_dn) / self.sensor.gain_dn_per_e

    def saturated_share(self, frame: np.ndarray, mask: np.ndarray) -> float:
        black = self.sensor.black_dn
        limit = black + SATURATION_FRACTION * (self.sensor.max_dn - black)
        values = np.asarray(frame)[mask]
        return float(np.mean(values >= limit)) if values.size else 0.0

    def merge(self, frames: Sequence[np.ndarray], exposures_s: Sequence[float],
              mask: np.ndarray) -> np.ndarray:
        """Electrons per second of the masked pixels from an exposure series (NaN: saturated
        in every exposure)."""
        stack = np.stack([np.asarray(f)[mask] for f in frames])
        merged = merge_exposures(stack, list(exposures_s), self.sensor,
                                 dark_current_e_per_s=self.dark_current_e_per_s,
                                 saturation_fraction=SATURATION_FRACTION)
        return merged.rate

    def _calibrated(self) -> SpectralCalibration:
        if self.calibration is None:
            raise BrrdfError("no spectral calibration: record the Spectralon first")
        return self.calibration

    def scaled(self, rates: np.ndarray, pair_indices: Sequence[int], beta_deg: float
               ) -> np.ndarray:
        """Scaled radiance factors (n_pixels, len(pairs)): s_k · rate / cos θ_i."""
        self._calibrated()
        mask = self.geometry.usable(beta_deg)
        cos_i = np.cos(self.geometry.angles(beta_deg).theta_i[mask])
        scaling = self.calibration.scaling[list(pair_indices)]
        return np.asarray(rates, float) / cos_i[:, None] * scaling[None, :]

    def corrected(self, scaled_full: np.ndarray) -> np.ndarray:
        """Full scaled vectors (…, K) with the crosstalk corrected (`correct_crosstalk`)."""
        from processing.brrdf.calibration import correct_crosstalk
        return correct_crosstalk(scaled_full, self._calibrated())

    def rate_per_unit(self, pair: int) -> float:
        """Electrons per second of a head-on pixel of radiance factor 1 at ``pair``."""
        return 1.0 / float(self._calibrated().scaling[pair])


def calibration_from_dict(data: Any, grid: BispectralGrid) -> SpectralCalibration:
    """A `SpectralCalibration` from `SpectralCalibration.to_dict` (a plan parameter)."""
    if not isinstance(data, Mapping):
        raise BrrdfError("calibration: the spectral calibration (from a Spectralon capture) "
                         "is needed — record one with the spectral calibration plan first")
    try:
        cal_grid = BispectralGrid.from_dict(data["grid"]) if data.get("grid") else grid
        arrays = {k: np.asarray(data[k], dtype=np.float64)
                  for k in ("scaling", "spectralon", "leak_wavelength_nm")}
    except (KeyError, TypeError, ValueError) as exc:
        raise BrrdfError(f"calibration: not a spectral calibration ({exc})") from None
    if cal_grid != grid or any(a.shape != (grid.n_pairs,) for a in arrays.values()):
        raise BrrdfError(f"calibration: made for {cal_grid.describe()}, the plan measures "
                         f"{grid.describe()}")
    if not all(np.all(np.isfinite(a)) for a in arrays.values()) or arrays["scaling"].min() <= 0:
        raise BrrdfError("calibration: scaling values must be finite and positive")
    for array in arrays.values():
        array.setflags(write=False)
    return SpectralCalibration(grid, arrays["scaling"], arrays["spectralon"],
                               arrays["leak_wavelength_nm"],
                               float(data.get("reflectance", 0.99)))


# -- choosing the next exposure (the plan's decision, from the last frame) --------------------------
LADDER = tuple(exposure_ladder())


@dataclass(frozen=True)
class ExposurePolicy:
    """When an exposure series is complete (per capture).

    The series starts at the predicted exposure; while pixels saturate it goes ``step``×
    shorter, then it goes ``step``× longer while the dimmest tenth of the lit pixels stays
    under ``dim_fraction`` of full well *and* the noise of a radiance factor is above
    ``precision`` (a dark capture — a pair without fluorescence — needs no 16 s exposure to
    show it is dark), until the ladder ends.
    """

    step: int = 16
    dim_fraction: float = 0.05
    precision: float = 0.002
    max_saturated: float = 5e-4


def ladder_index(exposure_s: float) -> int:
    return int(np.argmin(np.abs(np.log(np.asarray(LADDER) / exposure_s))))


def next_exposure(frames: Sequence[np.ndarray], exposures_s: Sequence[float], pair: int,
                  beta_deg: float, setup: MeasurementSetup,
                  policy: ExposurePolicy = ExposurePolicy()) -> float | None:
    """The next exposure of a series given the frames so far, or None when it is complete."""
    mask = setup.geometry.usable(beta_deg)
    taken = sorted(exposures_s)
    shortest, longest = taken[0], taken[-1]
    short_frame = frames[list(exposures_s).index(shortest)]
    index_short, index_long = ladder_index(shortest), ladder_index(longest)
    if setup.saturated_share(short_frame, mask) > policy.max_saturated and index_short > 0:
        return LADDER[max(0, index_short - int(round(math.log2(policy.step))))]
    long_frame = frames[list(exposures_s).index(longest)]
    electrons = setup.electrons(long_frame, mask)
    if not electrons.size:
        return None
    dim = float(np.percentile(electrons, 10))
    noise_e = math.sqrt(setup.sensor.read_noise_e ** 2 + max(dim, 0.0))
    precision = (noise_e / longest * float(setup.calibration.scaling[pair])
                 if setup.calibration is not None else math.inf)
    full = setup.sensor.full_well_e
    if dim < policy.dim_fraction * full and precision > policy.precision \
            and index_long < len(LADDER) - 1:
        return LADDER[min(len(LADDER) - 1, index_long + int(round(math.log2(policy.step))))]
    return None


def first_exposure(rate_max: float | None, full_well_e: float) -> float:
    """The first exposure of a series: the brightest predicted pixel at half the full well
    (`LADDER` middle when nothing is predicted)."""
    if rate_max is None or not rate_max > 0:
        return LADDER[len(LADDER) // 2]
    return max([t for t in LADDER if rate_max * t <= 0.5 * full_well_e] or [LADDER[0]])
