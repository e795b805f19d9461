"""The virtual goniometer's camera (seed §4.4.1, Fig. 4.4): a sample sphere on the turntable.

The goniometer is a set of simulated devices sharing one scene URL (``sim://goniometer``, see
`devices.sim.scene`): `devices.sim.turntable.SimTurntable` carries the camera arm (turntable
angle β = the angle between the directions from the sphere to the light and to the camera),
two `devices.sim.filter.SimFilter` are the light filter (``sim://goniometer/light-filter``)
and the camera filter (``sim://goniometer/camera-filter``), and
`devices.sim.light_selector.SimLightSelector` switches the xenon lamp or one of the UV LEDs
(``xenon``, ``uv-led-370`` … ``uv-led-420``, `processing.brrdf.optics.SOURCES`).
`SimGonioCamera` renders, at the moment of exposure, what that scene holds: the sphere at β,
through the camera filter's λ_o, lit by the selected source through the light filter's λ_i —
`processing.brrdf.simulation.GoniometerRenderer` — with the studio's sensor model.

The sample is the camera's: the ``material`` setting (a built-in ``spectralon`` or
``glossy-red``, a shipped BFC name such as ``TEXTYELL``, or a BFC/CSV path) with optional
angular parameters (``specular``, ``roughness``, ``ior``, ``fluorescence_directionality``),
applied at `SimGonioCamera.connect`; `SimGonioCamera.mount_material` swaps the sample while
connected (the Spectralon target for the spectral calibration, then the sample) and
`SimGonioCamera.material_settings` gives the settings that mount it again (store them in a
session's profile so a resumed session renders the same sample).

Determinism: a frame's noise is drawn from ``numpy.random.default_rng([seed, frame_seed])``;
``frame_seed`` is the frame index since `connect` unless `SimGonioCamera.set_frame_seed` set
it (the plan runner sets it to the session's frame count before each capture, for every
camera declaring ``"seeded-frames"``). The same scene, settings and frame seed give a
bit-identical image.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from devices.cameras.base import crop_to_roi
from devices.errors import DeviceError, DeviceNotConnected
from devices.protocols import Frame, FrameMetadata
from devices.sim.scene import SceneSnapshot
from devices.sim.seeded_camera import SeededSceneCamera
from devices.validation import require_finite
from processing.brrdf.errors import BrrdfError
from processing.brrdf.materials import ANGULAR_KEYS, GonioMaterial, load_material
from processing.brrdf.simulation import (DARK_CURRENT_E_PER_S, RADIANCE_SCALE_E_PER_S,
                                         GoniometerRenderer, GoniometerSetup, fold_beta)
from processing.optics.sensor import SUPPORTED_BIT_DEPTHS, SensorModel

#: The capability a workflow asks for to know it drives the virtual goniometer.
VIRTUAL_GONIOMETER = "virtual-goniometer"
DEFAULT_MATERIAL = "TEXTYELL"
LIGHT_FILTER_PART = "light-filter"
CAMERA_FILTER_PART = "camera-filter"
#: The FIRS camera's sensor defaults (``resources/rigs/default.toml`` [camera]).
FULL_WELL_E = 20000.0
READ_NOISE_E = 3.0

GEOMETRY_SETTINGS = frozenset({"sphere_radius_mm", "camera_distance_mm", "light_distance_mm",
                               "margin"})
MATERIAL_SETTINGS = frozenset({"material", *ANGULAR_KEYS})


class SimGonioCamera(SeededSceneCamera):
    """Camera on the arm of the virtual goniometer.

    Settings: ``width``, ``height`` (default 320 × 240), ``bit_depth`` (12 or 14),
    ``exposure_s`` (default 0.1, at most 60 s), ``roi``, ``seed`` (noise, default 0), ``fps``
    (streaming, default 5); the sample: ``material`` (default ``TEXTYELL``), ``specular``,
    ``roughness``, ``ior``, ``fluorescence_directionality`` (default: the material's); the
    geometry: ``sphere_radius_mm`` (25), ``camera_distance_mm`` (1000), ``light_distance_mm``
    (1500, or ``"distant"`` for a light at infinity), ``margin`` (0.1: the image's shorter side
    spans the sphere's silhouette × 1.1); the signal: ``radiance_scale_e_per_s``
    (K, default `RADIANCE_SCALE_E_PER_S`), ``dark_current_e_per_s`` (0.2), ``full_well_e``
    (20 000), ``read_noise_e`` (3); and the scene part names of the two filters,
    ``light_filter`` (``light-filter``) and ``camera_filter`` (``camera-filter``). A filter
    missing from the scene is no filter: the light or the camera sees the whole spectrum.
    """

    plugin_name = "sim-gonio-camera"
    kind = "camera"
    #: the virtual goniometer's camera; its noise is seeded per frame
    capabilities = frozenset({VIRTUAL_GONIOMETER, "seeded-frames"})
    known_settings = frozenset({"width", "height", "bit_depth", "exposure_s", "roi", "seed",
                                "fps", "radiance_scale_e_per_s", "dark_current_e_per_s",
                                "full_well_e", "read_noise_e", "light_filter",
                                "camera_filter"}) | GEOMETRY_SETTINGS | MATERIAL_SETTINGS

    def __init__(self, url: str = "sim://goniometer", **settings: Any):
        super().__init__(url, **settings)
        try:
            self._setup = _setup_from_settings(settings)
        except BrrdfError as exc:
            raise ValueError(f"sim-gonio-camera: {exc}") from None
        self._shape = (self._setup.height, self._setup.width)
        self.bit_depth = self._setup.sensor.bit_depth
        self._configure_frames(settings, fps=5.0, exposure_s=0.1)
        self._material_spec = str(settings.get("material", DEFAULT_MATERIAL))
        self._angular = {key: require_finite(key, settings[key])
                         for key in ANGULAR_KEYS if key in settings}
        self._light_part = _part_name("light_filter", settings.get("light_filter",
                                                                   LIGHT_FILTER_PART))
        self._camera_part = _part_name("camera_filter", settings.get("camera_filter",
                                                                     CAMERA_FILTER_PART))
        self._renderer: GoniometerRenderer | None = None

    # -- settings ----------------------------------------------------------------------------
    @property
    def setup(self) -> GoniometerSetup:
        """Geometry, light level and sensor of this goniometer."""
        return self._setup

    @property
    def material(self) -> GonioMaterial:
        """The sample on the turntable (only while connected)."""
        return self.renderer.material

    @property
    def renderer(self) -> GoniometerRenderer:
        """The image formation of the mounted sample (only while connected)."""
        renderer = self._renderer
        if renderer is None:
            self._require_connected("the mounted sample")
        return renderer

    def mount_material(self, material: str, **angular: float) -> GonioMaterial:
        """Put the sample ``material`` (see the module docstring) on the turntable.

        Raises
        ------
        ValueError
            An unknown material, an unreadable file or a bad angular parameter (one line).
        """
        self._require_connected("mount_material")
        unknown = sorted(set(angular) - set(ANGULAR_KEYS))
        if unknown:
            raise ValueError(f"sim-gonio-camera: unknown material parameter(s) "
                             f"{', '.join(unknown)}; known: {', '.join(ANGULAR_KEYS)}")
        values = {key: require_finite(key, value) for key, value in angular.items()}
        loaded = self._load(str(material), values)
        with self._lock:
            self._material_spec, self._angular = str(material), values
            self._renderer = GoniometerRenderer(self._setup, loaded)
        return loaded

    def material_settings(self) -> dict[str, Any]:
        """The profile settings that mount the current sample again (``material`` and any
        angular parameters given)."""
        with self._lock:
            return {"material": self._material_spec, **self._angular}

    def _load(self, spec: str, angular: dict[str, float]) -> GonioMaterial:
        try:
            return load_material(spec, **angular)
        except BrrdfError as exc:
            raise ValueError(f"sim-gonio-camera: {exc}") from None

    # -- connection --------------------------------------------------------------------------
    def _open(self) -> None:
        self._attach_scene()
        try:
            material = self._load(self._material_spec, self._angular)
        except ValueError as exc:
            self._close()
            raise DeviceNotConnected(str(exc), port=self.url) from None
        with self._lock:
            self._renderer = GoniometerRenderer(self._setup, material)
            self._restart_frames()

    def _close(self) -> None:
        super()._close()
        self._renderer = None

    def identify(self) -> str:
        rows, cols = self._shape
        return (f"Simulated goniometer camera {cols}×{rows}, {self.bit_depth}-bit, sample "
                f"{self._material_spec} ({self.url})")

    def state(self) -> dict[str, Any]:
        return {**super().state(), "material": self._material_spec}

    # -- acquisition -------------------------------------------------------------------------
    def capture_conditions(self, snapshot: SceneSnapshot) -> dict[str, Any]:
        """β, λ_o, λ_i and the source the scene ``snapshot`` sets for a frame."""
        filters = snapshot.filter_wavelengths_nm
        return {"turntable_angle_rad": snapshot.turntable_angle_rad,
                "beta_rad": fold_beta(snapshot.turntable_angle_rad),
                "emission_nm": filters.get(self._camera_part),
                "excitation_nm": filters.get(self._light_part),
                "source": snapshot.light_source}

    def snap(self, timeout_s: float = 10.0) -> Frame:
        """Render one frame of the scene as it is now (rendering never waits for ``timeout_s``)."""
        self._require_connected("snap")
        index, frame_seed, exposure_s, roi = self._next_frame()
        renderer = self._renderer
        conditions = self.capture_conditions(self.scene.snapshot())
        rng = np.random.default_rng([self.seed, frame_seed])
        try:
            image = renderer.frame(conditions["beta_rad"], conditions["emission_nm"],
                                   conditions["excitation_nm"], conditions["source"],
                                   exposure_s, rng)
        except BrrdfError as exc:       # e.g. a filter tuned outside the optics' range
            raise DeviceError(f"sim-gonio-camera: cannot render the capture: {exc}",
                              port=self.url) from None
        image = crop_to_roi(image, roi)
        sensor = self._setup.sensor
        meta = FrameMetadata(
            frame_index=index, timestamp_s=time.time(), exposure_s=exposure_s, roi=roi,
            extra={**conditions, "frame_seed": frame_seed, "bit_depth": self.bit_depth,
                   "material": renderer.material.name, "black_level_dn": sensor.black_dn,
                   "saturation_dn": sensor.max_dn, "gain_dn_per_e": sensor.gain_dn_per_e})
        return Frame(image, meta)


def _part_name(name: str, value: Any) -> str:
    if not isinstance(value, str) or not value or "/" in value:
        raise ValueError(f"sim-gonio-camera: {name} must be the scene part name of a filter "
                         f"(e.g. 'light-filter'), got {value!r}")
    return value


def _setup_from_settings(settings: dict[str, Any]) -> GoniometerSetup:
    """The `GoniometerSetup` of a camera's profile settings (see `SimGonioCamera`)."""
    def number(key: str, default: float) -> float:
        try:
            return require_finite(key, settings.get(key, default))
        except ValueError as exc:
            raise BrrdfError(str(exc)) from None

    width, height = int(settings.get("width", 320)), int(settings.get("height", 240))
    bit_depth = int(settings.get("bit_depth", 12))
    if bit_depth not in SUPPORTED_BIT_DEPTHS:
        raise BrrdfError(f"bit_depth must be one of {SUPPORTED_BIT_DEPTHS}, got {bit_depth!r}")
    light = settings.get("light_distance_mm", 1500.0)
    light_mm = None if light in (None, "distant") else number("light_distance_mm", 1500.0)
    full_well, read_noise = number("full_well_e", FULL_WELL_E), number("read_noise_e",
                                                                        READ_NOISE_E)
    if not full_well > 0 or read_noise < 0:
        raise BrrdfError(f"full_well_e must be > 0 and read_noise_e ≥ 0, got {full_well!r}, "
                         f"{read_noise!r}")
    return GoniometerSetup(
        width=width, height=height,
        sphere_radius_mm=number("sphere_radius_mm", 25.0),
        camera_distance_mm=number("camera_distance_mm", 1000.0),
        light_distance_mm=light_mm, margin=number("margin", 0.1),
        radiance_scale_e_per_s=number("radiance_scale_e_per_s", RADIANCE_SCALE_E_PER_S),
        dark_current_e_per_s=number("dark_current_e_per_s", DARK_CURRENT_E_PER_S),
        sensor=SensorModel(bit_depth=bit_depth, full_well_e=full_well, read_noise_e=read_noise))
