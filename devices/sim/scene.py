"""Shared state of the virtual rig: one thread-safe `RigScene` per ``sim://`` URL.

Every simulated device whose URL names the same scene (``sim://rig``, ``sim://rig/light-filter``)
reads and writes one `RigScene`: the sheet projector sets the sheet index, the turntable moves
the object, the camera renders what the scene holds at the moment of exposure. Scenes are
looked up with `get_scene`; tests start from clean scenes with `reset_scenes`.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar
from urllib.parse import urlsplit

from devices.base import BaseDevice
from devices.errors import DeviceNotConnected
from devices.validation import reject_unknown_settings
from processing.rig.description import RigError, load_rig
from processing.rig.scene import SceneSetup
from processing.rig.target import TARGET_KINDS, CalibrationTarget

SIM_SCHEME = "sim"
DEFAULT_SHEET_COUNT = 256


def setup_from_settings(settings: Mapping[str, Any], *, seed: int = 0) -> SceneSetup:
    """The scene a simulated camera's profile settings describe (see `devices.sim.camera`).

    Raises
    ------
    ValueError
        A bad rig file or field, mode, artifact or target kind (the message names it).
    """
    rig_source = settings.get("rig")
    if rig_source is not None and not isinstance(rig_source, (str, dict)):
        raise ValueError(f"sim-camera: rig must be a rig file path or a table, got {rig_source!r}")
    artifacts = settings.get("artifacts", ())
    if isinstance(artifacts, str):
        artifacts = [a for a in artifacts.split(",") if a]
    target = settings.get("target")
    if target is not None and target not in TARGET_KINDS:
        raise ValueError(f"sim-camera: target must be one of {', '.join(TARGET_KINDS)}, "
                         f"got {target!r}")
    try:
        return SceneSetup(rig=load_rig(rig_source), object=str(settings.get("object", "sphere")),
                          size_mm=float(settings.get("size_mm", 40.0)),
                          mode=str(settings.get("mode", "surface")),
                          artifacts=tuple(artifacts), seed=int(seed),
                          target=CalibrationTarget(kind=target) if target else None,
                          inclusions=settings.get("inclusions", 0),
                          index_mismatch=settings.get("index_mismatch", False))
    except RigError as exc:
        raise ValueError(f"sim-camera: {exc}") from None


@dataclass(frozen=True)
class TurntableMotion:
    """A constant-speed move from ``start_angle_rad`` to ``target_angle_rad``."""

    start_angle_rad: float
    target_angle_rad: float
    start_time_s: float
    speed_rad_per_s: float

    @property
    def duration_s(self) -> float:
        return abs(self.target_angle_rad - self.start_angle_rad) / self.speed_rad_per_s

    @property
    def end_time_s(self) -> float:
        return self.start_time_s + self.duration_s

    def angle_at(self, time_s: float) -> float:
        """Angle (rad) at clock time ``time_s``: linear interpolation, clamped to the ends."""
        if self.duration_s == 0.0:
            return self.target_angle_rad
        fraction = min(max((time_s - self.start_time_s) / self.duration_s, 0.0), 1.0)
        return self.start_angle_rad + fraction * (self.target_angle_rad - self.start_angle_rad)


@dataclass(frozen=True)
class SceneSnapshot:
    """Everything a renderer needs, read at one instant."""

    sheet: float
    sheet_count: int
    galvo_angle_rad: float
    laser_on: bool
    turntable_angle_rad: float
    turntable_moving: bool
    light_source: str | None
    filter_wavelengths_nm: Mapping[str, float]
    object_name: str
    time_s: float
    setup: SceneSetup


class RigScene:
    """Thread-safe state of one virtual rig.

    Parameters
    ----------
    name
        The scene URL (``sim://rig``).
    clock
        Monotonic clock in seconds; the turntable motion model interpolates on it.
    """

    def __init__(self, name: str, clock: Callable[[], float] = time.monotonic):
        self.name = name
        self.clock = clock
        self._lock = threading.Lock()
        self._sheet = 0.0
        self._sheet_count = DEFAULT_SHEET_COUNT
        self._galvo_angle_rad = 0.0
        self._laser_on = False
        self._rest_angle_rad = 0.0
        self._motion: TurntableMotion | None = None
        self._light_source: str | None = None
        self._filters_nm: dict[str, float] = {}
        self._setup = SceneSetup()
        self._setup_version = 0

    # -- sheet projector ---------------------------------------------------------------------
    def set_sheet_count(self, count: int) -> None:
        """Set the number of sheets of a sweep; a sheet index beyond the new range goes to 0."""
        if count < 1:
            raise ValueError(f"sheet_count must be at least 1, got {count!r}")
        with self._lock:
            self._sheet_count = int(count)
            if self._sheet > count - 1:
                self._sheet = 0.0

    def set_sheet(self, index: float, galvo_angle_rad: float) -> None:
        with self._lock:
            self._sheet, self._galvo_angle_rad = float(index), float(galvo_angle_rad)

    def set_laser(self, on: bool) -> None:
        with self._lock:
            self._laser_on = bool(on)

    # -- turntable ---------------------------------------------------------------------------
    def turntable_angle_rad(self) -> float:
        """Current turntable angle (rad), interpolated along a move in progress."""
        with self._lock:
            return self._angle_now(self.clock())

    def turntable_moving(self) -> bool:
        with self._lock:
            return self._motion is not None and self.clock() < self._motion.end_time_s

    def start_turntable_move(self, target_rad: float, speed_rad_per_s: float) -> TurntableMotion:
        """Start a move from the current angle; a move already in progress is replaced."""
        if not speed_rad_per_s > 0.0:
            raise ValueError(f"turntable speed must be positive, got {speed_rad_per_s!r} rad/s")
        with self._lock:
            now = self.clock()
            motion = TurntableMotion(self._angle_now(now), float(target_rad), now,
                                     float(speed_rad_per_s))
            self._motion = motion
            return motion

    def stop_turntable(self) -> float:
        """Stop at the current interpolated angle and return it (rad)."""
        with self._lock:
            self._rest_angle_rad = self._angle_now(self.clock())
            self._motion = None
            return self._rest_angle_rad

    def finish_turntable_move(self, motion: TurntableMotion) -> None:
        """Settle ``motion`` at its target, unless another move or a stop replaced it."""
        with self._lock:
            if self._motion is motion:
                self._rest_angle_rad = motion.target_angle_rad
                self._motion = None

    def _angle_now(self, now: float) -> float:
        if self._motion is None:
            return self._rest_angle_rad
        return self._motion.angle_at(now)

    # -- light, filters, object --------------------------------------------------------------
    def set_light_source(self, source: str | None) -> None:
        with self._lock:
            self._light_source = source

    def set_filter_wavelength(self, filter_name: str, wavelength_nm: float) -> None:
        with self._lock:
            self._filters_nm[filter_name] = float(wavelength_nm)

    def filter_wavelength_nm(self, filter_name: str) -> float | None:
        with self._lock:
            return self._filters_nm.get(filter_name)

    def configure(self, setup: SceneSetup) -> None:
        """Set what is in the tank (rig, object or target, mode, artifacts, seed)."""
        if not isinstance(setup, SceneSetup):
            raise TypeError(f"configure needs a SceneSetup, got {type(setup).__name__}")
        with self._lock:
            self._setup = setup
            self._setup_version += 1

    def mount_object(self, object_spec: str, *, size_mm: float | None = None,
                     mode: str | None = None) -> SceneSetup:
        """Mount a built-in shape or mesh file (removing a calibration target); returns the setup."""
        with self._lock:
            current = self._setup
        changes: dict[str, Any] = {"object": object_spec, "target": None}
        if size_mm is not None:
            changes["size_mm"] = float(size_mm)
        if mode is not None:
            changes["mode"] = mode
        setup = current.with_changes(**changes)
        self.configure(setup)
        return setup

    def setup(self) -> SceneSetup:
        with self._lock:
            return self._setup

    def snapshot(self) -> SceneSnapshot:
        """A consistent, immutable copy of the whole scene at this instant."""
        with self._lock:
            now = self.clock()
            moving = self._motion is not None and now < self._motion.end_time_s
            return SceneSnapshot(
                sheet=self._sheet, sheet_count=self._sheet_count,
                galvo_angle_rad=self._galvo_angle_rad, laser_on=self._laser_on,
                turntable_angle_rad=self._angle_now(now), turntable_moving=moving,
                light_source=self._light_source,
                filter_wavelengths_nm=MappingProxyType(dict(self._filters_nm)),
                object_name=self._setup.label, time_s=now, setup=self._setup)


_scenes: dict[str, RigScene] = {}
_scenes_lock = threading.Lock()


def scene_key(url: str) -> str:
    """The scene a ``sim://`` URL belongs to: ``sim://rig/light-filter`` → ``sim://rig``.

    Raises
    ------
    ValueError
        If ``url`` is not a ``sim://<scene>[/<part>]`` URL.
    """
    parts = urlsplit(url)
    if parts.scheme != SIM_SCHEME or not parts.netloc:
        raise ValueError(f"simulated devices need a URL like 'sim://rig', got {url!r}")
    return f"{SIM_SCHEME}://{parts.netloc}"


def part_name(url: str) -> str:
    """The device's own name within its scene: the URL path, else the scene name.

    ``sim://rig/light-filter`` → ``light-filter``; ``sim://camera-filter`` → ``camera-filter``.
    """
    parts = urlsplit(url)
    return parts.path.strip("/") or parts.netloc


def get_scene(url: str) -> RigScene:
    """The scene of ``url``, created on first use and shared by every device that names it."""
    key = scene_key(url)
    with _scenes_lock:
        scene = _scenes.get(key)
        if scene is None:
            scene = _scenes[key] = RigScene(key)
        return scene


def reset_scenes() -> None:
    """Forget every scene (tests start from a fresh rig)."""
    with _scenes_lock:
        _scenes.clear()


class SceneDevice(BaseDevice):
    """Base of the simulated devices: connecting attaches the device to its URL's scene.

    Subclasses list their profile settings in ``known_settings``; any other setting is a
    `ValueError` at construction. The constructor touches no shared state.
    """

    known_settings: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, url: str = "sim://rig", **settings: Any):
        reject_unknown_settings(self.plugin_name, settings, self.known_settings)
        super().__init__(url, **settings)
        self._scene: RigScene | None = None

    @property
    def scene(self) -> RigScene:
        """The scene this device is attached to (only while connected)."""
        if self._scene is None:
            self._require_connected("the rig scene")
        return self._scene

    def _attach_scene(self) -> RigScene:
        try:
            self._scene = get_scene(self.url)
        except ValueError as exc:
            raise DeviceNotConnected(f"{self.plugin_name}: {exc}", port=self.url) from None
        return self._scene

    def _close(self) -> None:
        self._scene = None
