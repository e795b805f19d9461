"""The virtual goniometer's image formation: mean electrons of a capture, pixel by pixel.

A capture at turntable angle β, camera filter λ_o, light filter λ_i and source S collects in
a pixel on the lit, visible sphere

    electrons = t · (K · Σ_c s_c · g_c(θ_o, θ_i, φ_d) · cos θ_i + dark),
    s_c = Σ_λ Σ_λ' w_cam(λ) · A_c(λ, λ') · w_light(λ')

with t the exposure, K the radiance scale (`RADIANCE_SCALE_E_PER_S`), g_c and A_c the
material's angular and spectral terms (`processing.brrdf.materials`: three of them, so a frame
costs three spectral scalars times three per-pixel maps cached per β), w_cam and w_light the
spectral chain (`processing.brrdf.optics.capture_weights`) and ``dark`` the dark current.
Pixels off the sphere, or on its unlit part, collect only the dark current (black velvet
behind the sample). The sensor (`processing.optics.sensor`) then adds shot and read noise and
quantises.

**K** is chosen so that a white Lambertian pixel (f̃ = 1) lit and seen head-on collects half
the full well (10 000 e⁻) in 0.3 s with both filters at 650 nm under the xenon lamp
(`ANCHOR_*`). The rest follows from the chain: the same pixel needs 0.31 s at 600 nm, 0.67 s
at 500 nm, 3.2 s at 440 nm (xenon), 2.1 s at 400 nm (400 nm LED); a fluorescence pair of a few
per cent needs seconds — what the 1 ms … 16 s exposure series of seed §4.4.1 is for.
"""
from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from processing.brrdf import optics
from processing.brrdf.errors import BrrdfError
from processing.brrdf.geometry import sphere_angles
from processing.brrdf.materials import GonioMaterial, angular_terms
from processing.optics.sensor import SensorModel, expose

#: The radiance scale's anchor (module docstring).
ANCHOR_ELECTRONS = 10000.0
ANCHOR_EXPOSURE_S = 0.3
ANCHOR_WAVELENGTH_NM = 650.0
RADIANCE_SCALE_E_PER_S = ANCHOR_ELECTRONS / (
    ANCHOR_EXPOSURE_S * optics.white_response(ANCHOR_WAVELENGTH_NM, ANCHOR_WAVELENGTH_NM,
                                              optics.XENON))
#: Dark current of a cooled CCD (e⁻/s per pixel; Peltier-cooled interline CCDs reach 0.1–1).
DARK_CURRENT_E_PER_S = 0.2


@dataclass(frozen=True)
class GoniometerSetup:
    """Geometry, light level and sensor of the virtual goniometer.

    Parameters
    ----------
    width, height
        Camera image size (pixels).
    sphere_radius_mm, camera_distance_mm, light_distance_mm, margin
        The sample sphere, the distances from its centre to the camera and the light (None: a
        distant light) and the black border around its silhouette (the image's shorter side
        spans the silhouette × (1 + margin)), as `processing.brrdf.geometry.sphere_angles`
        takes them.
    radiance_scale_e_per_s
        K of the module docstring.
    dark_current_e_per_s
        Dark signal per pixel.
    sensor
        Full well, read noise, bit depth (the FIRS camera's defaults: 20 000 e⁻, 3 e⁻, 12 bit).
    light_model, camera_model
        The two tunable filters.
    """

    width: int = 320
    height: int = 240
    sphere_radius_mm: float = 25.0
    camera_distance_mm: float = 1000.0
    light_distance_mm: float | None = 1500.0
    margin: float = 0.1
    radiance_scale_e_per_s: float = RADIANCE_SCALE_E_PER_S
    dark_current_e_per_s: float = DARK_CURRENT_E_PER_S
    sensor: SensorModel = field(default_factory=SensorModel)
    light_model: optics.LctfModel = optics.LIGHT_LCTF
    camera_model: optics.LctfModel = optics.CAMERA_LCTF

    def __post_init__(self) -> None:
        if int(self.width) < 8 or int(self.height) < 8:
            raise BrrdfError(f"goniometer image must be at least 8 × 8 pixels, got "
                             f"{self.width!r} × {self.height!r}")
        for name in ("sphere_radius_mm", "camera_distance_mm", "radiance_scale_e_per_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise BrrdfError(f"goniometer `{name}` must be a positive number, got {value!r}")
        if not (math.isfinite(self.dark_current_e_per_s) and self.dark_current_e_per_s >= 0):
            raise BrrdfError(f"goniometer `dark_current_e_per_s` must be ≥ 0, got "
                             f"{self.dark_current_e_per_s!r}")
        if not (math.isfinite(self.margin) and 0.0 <= self.margin <= 10.0):
            raise BrrdfError(f"goniometer `margin` must be within 0 … 10, got {self.margin!r}")
        light = self.light_distance_mm
        if light is not None and not (math.isfinite(light) and light > self.sphere_radius_mm):
            raise BrrdfError(f"goniometer `light_distance_mm` must be beyond the sphere "
                             f"(> {self.sphere_radius_mm:g} mm) or None, got {light!r}")
        if not self.camera_distance_mm > self.sphere_radius_mm:
            raise BrrdfError(f"goniometer `camera_distance_mm` must be beyond the sphere "
                             f"(> {self.sphere_radius_mm:g} mm), got {self.camera_distance_mm!r}")

    def geometry_dict(self) -> dict[str, Any]:
        """The geometry as `sphere_angles` takes it (JSON-able), with the image size."""
        return {"width": int(self.width), "height": int(self.height),
                "sphere_radius_mm": float(self.sphere_radius_mm),
                "camera_distance_mm": float(self.camera_distance_mm),
                "light_distance_mm": (None if self.light_distance_mm is None
                                      else float(self.light_distance_mm)),
                "margin": float(self.margin)}

    def to_dict(self) -> dict[str, Any]:
        """Everything that decides a frame's mean signal (JSON-able)."""
        return {**self.geometry_dict(),
                "radiance_scale_e_per_s": float(self.radiance_scale_e_per_s),
                "dark_current_e_per_s": float(self.dark_current_e_per_s),
                "full_well_e": float(self.sensor.full_well_e),
                "read_noise_e": float(self.sensor.read_noise_e),
                "bit_depth": int(self.sensor.bit_depth),
                "black_level_dn": int(self.sensor.black_dn),
                "gain_dn_per_e": float(self.sensor.gain_dn_per_e)}


def fold_beta(turntable_angle_rad: float) -> float:
    """The geometry's β ∈ [0, π] of a turntable angle: the arm at −β sees the mirror image."""
    wrapped = math.remainder(float(turntable_angle_rad), 2.0 * math.pi)
    return abs(wrapped)


@dataclass(frozen=True)
class AngularMaps:
    """Per-pixel angles and the material's angular terms at one β."""

    beta_rad: float
    theta_o: np.ndarray
    theta_i: np.ndarray
    phi_d: np.ndarray
    mask: np.ndarray            # (H, W) bool: on the lit, visible sphere
    weighted: np.ndarray        # (3, H, W) float64: g_c · cos θ_i, zero off the mask


class GoniometerRenderer:
    """Mean electrons of captures of one material on one setup (thread-safe caches).

    Parameters
    ----------
    setup
        The goniometer.
    material
        The sample on the turntable.
    cached_angles
        How many turntable angles keep their per-pixel maps.
    """

    def __init__(self, setup: GoniometerSetup, material: GonioMaterial, *,
                 cached_angles: int = 8):
        self.setup = setup
        self.material = material
        self._cached_angles = max(int(cached_angles), 1)
        self._maps: OrderedDict[float, AngularMaps] = OrderedDict()
        self._spectral: dict[tuple[Any, ...], np.ndarray] = {}
        self._lock = threading.Lock()

    # -- the two separable halves -------------------------------------------------------------
    def angular_maps(self, beta_rad: float) -> AngularMaps:
        """The per-pixel maps at geometry angle ``beta_rad`` (∈ [0, π]), cached."""
        key = round(float(beta_rad), 12)
        with self._lock:
            maps = self._maps.get(key)
            if maps is not None:
                self._maps.move_to_end(key)
                return maps
        setup = self.setup
        angles = sphere_angles(key, (setup.width, setup.height),
                               sphere_radius_mm=setup.sphere_radius_mm,
                               camera_distance_mm=setup.camera_distance_mm,
                               light_distance_mm=setup.light_distance_mm,
                               margin=setup.margin)
        mask = np.asarray(angles.mask, dtype=bool)
        theta_o = np.where(mask, angles.theta_o, 0.0)
        theta_i = np.where(mask, angles.theta_i, 0.0)
        phi_d = np.where(mask, angles.phi_d, 0.0)
        terms = angular_terms(self.material.angular, theta_o, theta_i, phi_d)
        weighted = np.where(mask, terms * np.cos(theta_i), 0.0)
        maps = AngularMaps(key, theta_o, theta_i, phi_d, mask, weighted)
        with self._lock:
            self._maps[key] = maps
            while len(self._maps) > self._cached_angles:
                self._maps.popitem(last=False)
        return maps

    def spectral_scalars(self, emission_nm: float | None, excitation_nm: float | None,
                         source: str | None) -> np.ndarray:
        """(3,) s_c = w_camᵀ A_c w_light of the capture (module docstring), cached."""
        key = (None if emission_nm is None else float(emission_nm),
               None if excitation_nm is None else float(excitation_nm), source)
        with self._lock:
            cached = self._spectral.get(key)
        if cached is not None:
            return cached
        w_cam, w_light = optics.capture_weights(
            emission_nm, excitation_nm, source, light_model=self.setup.light_model,
            camera_model=self.setup.camera_model)
        scalars = np.einsum("l,clm,m->c", w_cam, self.material.fine_terms, w_light)
        scalars.setflags(write=False)
        with self._lock:
            self._spectral[key] = scalars
        return scalars

    # -- frames -------------------------------------------------------------------------------
    def signal_rate(self, beta_rad: float, emission_nm: float | None,
                    excitation_nm: float | None, source: str | None) -> np.ndarray:
        """(H, W) mean electrons per second of the capture, without the dark current."""
        maps = self.angular_maps(beta_rad)
        scalars = self.spectral_scalars(emission_nm, excitation_nm, source)
        return self.setup.radiance_scale_e_per_s * np.tensordot(scalars, maps.weighted, axes=1)

    def mean_electrons(self, beta_rad: float, emission_nm: float | None,
                       excitation_nm: float | None, source: str | None, exposure_s: float
                       ) -> np.ndarray:
        """(H, W) mean electrons collected in ``exposure_s`` seconds (dark current included)."""
        if not (math.isfinite(exposure_s) and exposure_s > 0):
            raise BrrdfError(f"exposure_s must be positive, got {exposure_s!r}")
        rate = self.signal_rate(beta_rad, emission_nm, excitation_nm, source)
        return exposure_s * (rate + self.setup.dark_current_e_per_s)

    def frame(self, beta_rad: float, emission_nm: float | None, excitation_nm: float | None,
              source: str | None, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        """The noisy, quantised ``uint16`` image of the capture (one ``rng`` state, one image)."""
        electrons = self.mean_electrons(beta_rad, emission_nm, excitation_nm, source, exposure_s)
        return expose(electrons, self.setup.sensor, rng)
