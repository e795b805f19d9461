"""Device roles as small `typing.Protocol` classes.

A plugin class is constructed as ``Plugin(url, **settings)`` without touching hardware;
``connect()`` opens the connection. Angles are radians and wavelengths nanometres, as everywhere
inside the studio; slow operations return a `devices.status.Status`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from devices.status import Status

#: Capability of a device that can say what it is busy with: it implements
#: ``activity() -> tuple[str, float | None] | None`` (see `Camera`).
REPORTS_ACTIVITY = "reports-activity"

#: Profile role name → device kind (the protocol a plugin for that role implements).
ROLE_KINDS: dict[str, str] = {
    "camera": "camera",
    "sheet_projector": "sheet_projector",
    "turntable": "turntable",
    "light_filter": "tunable_filter",
    "camera_filter": "tunable_filter",
    "light_selector": "light_selector",
    "audio_out": "audio_out",
}

ROLE_LABELS: dict[str, str] = {
    "camera": "Camera",
    "sheet_projector": "Sheet projector",
    "turntable": "Turntable",
    "light_filter": "Light filter",
    "camera_filter": "Camera filter",
    "light_selector": "Light selector",
    "audio_out": "Audio out",
}


@dataclass(frozen=True)
class FrameMetadata:
    """What is known about one captured frame."""

    frame_index: int
    timestamp_s: float
    exposure_s: float
    roi: tuple[int, int, int, int] | None = None  # (x, y, width, height) on the sensor
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"frame_index": self.frame_index, "timestamp_s": self.timestamp_s,
                "exposure_s": self.exposure_s, "roi": list(self.roi) if self.roi else None,
                **({"extra": self.extra} if self.extra else {})}


@dataclass(frozen=True)
class Frame:
    """An image (rows × columns, or rows × columns × channels) with its metadata."""

    image: np.ndarray
    meta: FrameMetadata


@runtime_checkable
class Device(Protocol):
    """What every device offers, whatever its role."""

    plugin_name: ClassVar[str]
    kind: ClassVar[str]
    url: str

    @property
    def connected(self) -> bool: ...

    def connect(self) -> None: ...

    def close(self) -> None: ...

    def identify(self) -> str:
        """Model, serial number, firmware — one line."""
        ...

    def state(self) -> dict[str, Any]:
        """Current readings, JSON-serialisable."""
        ...

    def self_test(self) -> dict[str, Any]:
        """Identify, query state and make a small safe change; raise a `DeviceError` on failure."""
        ...


@runtime_checkable
class Camera(Device, Protocol):
    """A camera.

    Optional part of the role: a camera whose next frame may wait for long (the virtual rig
    preparing a new turntable angle) declares `REPORTS_ACTIVITY` in its ``capabilities`` class
    attribute and implements ``activity() -> tuple[str, float | None] | None``: what a frame
    waits for now, as (a clause a user can read, e.g. "the virtual rig is preparing the 180°
    view"; the fraction done 0…1, or None when unknown), or ``None`` when nothing holds a frame
    up. It is called from any thread, also a GUI thread, so it answers at once and never
    raises (a closed camera answers ``None``). Plan runs and live views poll it to say what
    the studio waits for (`devices.workflows.plan_run.device_activity`).
    """

    @property
    def sensor_shape(self) -> tuple[int, int]:
        """(rows, columns) of the full sensor."""
        ...

    @property
    def exposure_s(self) -> float: ...

    def set_exposure(self, exposure_s: float) -> None: ...

    @property
    def roi(self) -> tuple[int, int, int, int] | None: ...

    def set_roi(self, roi: tuple[int, int, int, int] | None) -> None:
        """(x, y, width, height) in sensor pixels, or ``None`` for the full sensor."""
        ...

    def snap(self, timeout_s: float = 10.0) -> Frame: ...

    def start_stream(self, on_frame: Callable[[Frame], None]) -> None:
        """Call ``on_frame`` from a device thread for every new frame until `stop_stream`."""
        ...

    def stop_stream(self) -> None: ...

    @property
    def streaming(self) -> bool: ...


@runtime_checkable
class SheetProjector(Device, Protocol):
    @property
    def sheet_count(self) -> int:
        """Number of sheet positions of a full sweep (sheet index t runs 0 … count − 1)."""
        ...

    @property
    def sheet(self) -> float: ...

    def set_sheet(self, index: float) -> None:
        """Point the sweep mirror at (fractional) sheet index ``index``."""
        ...

    @property
    def galvo_angle_rad(self) -> float: ...

    def set_galvo_angle(self, angle_rad: float) -> None: ...

    @property
    def laser_on(self) -> bool: ...

    def set_laser(self, on: bool) -> None: ...


@runtime_checkable
class Turntable(Device, Protocol):
    @property
    def angle_rad(self) -> float: ...

    def move_to(self, angle_rad: float) -> Status: ...

    def home(self) -> Status: ...

    def stop(self) -> None:
        """Stop any motion at once (safe state)."""
        ...


@runtime_checkable
class TunableFilter(Device, Protocol):
    @property
    def wavelength_nm(self) -> float: ...

    @property
    def wavelength_range_nm(self) -> tuple[float, float]: ...

    def set_wavelength(self, wavelength_nm: float) -> Status: ...


@runtime_checkable
class LightSelector(Device, Protocol):
    @property
    def sources(self) -> tuple[str, ...]: ...

    @property
    def selected(self) -> str | None: ...

    def select(self, source: str | None) -> None:
        """Switch to ``source`` (``None``: all off)."""
        ...


#: ``render(out)`` fills ``out`` (frames × channels, float32, −1 … 1) in place.
RenderCallback = Callable[[np.ndarray], None]


@runtime_checkable
class AudioOut(Device, Protocol):
    @property
    def samplerate(self) -> int: ...

    @property
    def channels(self) -> int: ...

    @property
    def running(self) -> bool: ...

    @property
    def underflows(self) -> int: ...

    def start(self, render: RenderCallback, blocksize: int = 256) -> None: ...

    def stop(self) -> None: ...


KIND_PROTOCOLS: dict[str, type] = {
    "camera": Camera,
    "sheet_projector": SheetProjector,
    "turntable": Turntable,
    "tunable_filter": TunableFilter,
    "light_selector": LightSelector,
    "audio_out": AudioOut,
}
