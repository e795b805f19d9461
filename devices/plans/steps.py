"""The typed steps a plan yields.

A plan is a generator function that yields these frozen dataclasses; the plan runner executes
them on devices, `devices.plans.library.dry_run` counts and times them without devices. Angles
are radians, wavelengths nanometres, times seconds.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

FilterRole = Literal["light_filter", "camera_filter"]
FILTER_ROLES: tuple[str, ...] = ("light_filter", "camera_filter")


@dataclass(frozen=True)
class MoveTurntable:
    """Rotate the turntable to ``angle_rad`` and wait until it arrived."""

    angle_rad: float
    kind: ClassVar[str] = "move_turntable"
    role: ClassVar[str | None] = "turntable"


@dataclass(frozen=True)
class Home:
    """Home the turntable (its angle becomes 0)."""

    kind: ClassVar[str] = "home"
    role: ClassVar[str | None] = "turntable"


@dataclass(frozen=True)
class SetSheet:
    """Point the laser sheet at (fractional) sheet index ``index``."""

    index: float
    kind: ClassVar[str] = "set_sheet"
    role: ClassVar[str | None] = "sheet_projector"


@dataclass(frozen=True)
class SetLaser:
    """Switch the laser on or off."""

    on: bool
    kind: ClassVar[str] = "set_laser"
    role: ClassVar[str | None] = "sheet_projector"


@dataclass(frozen=True)
class SetFilter:
    """Tune the light or camera filter (``role``) to ``wavelength_nm`` and wait until it settled."""

    role: FilterRole
    wavelength_nm: float
    kind: ClassVar[str] = "set_filter"

    def __post_init__(self) -> None:
        if self.role not in FILTER_ROLES:
            raise ValueError(f"SetFilter role must be one of {FILTER_ROLES}, got {self.role!r}")


@dataclass(frozen=True)
class SetLight:
    """Select a light source by name (``None``: all off)."""

    source: str | None
    kind: ClassVar[str] = "set_light"
    role: ClassVar[str | None] = "light_selector"


@dataclass(frozen=True)
class SetExposure:
    """Set the camera exposure time."""

    exposure_s: float
    kind: ClassVar[str] = "set_exposure"
    role: ClassVar[str | None] = "camera"

    def __post_init__(self) -> None:
        if not self.exposure_s > 0:
            raise ValueError(f"SetExposure exposure_s must be > 0, got {self.exposure_s!r}")


@dataclass(frozen=True)
class Capture:
    """Snap one frame and store it with ``metadata`` (JSON-able) added to the frame's record."""

    label: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)
    kind: ClassVar[str] = "capture"
    role: ClassVar[str | None] = "camera"


@dataclass(frozen=True)
class DriveTone:
    """Play one sine of ``frequency_hz`` at ``amplitude`` (of full scale) on audio ``channel``.

    The other channel is silent; amplitude 0 silences the output (the stream keeps running,
    changes ramp without clicks). The runner's audio engine starts the stream on first use.
    """

    channel: int
    frequency_hz: float
    amplitude: float
    kind: ClassVar[str] = "drive_tone"
    role: ClassVar[str | None] = "audio_out"

    def __post_init__(self) -> None:
        if self.channel not in (0, 1):
            raise ValueError(f"DriveTone channel must be 0 (left, x) or 1 (right, y), "
                             f"got {self.channel!r}")
        if not self.frequency_hz >= 0:
            raise ValueError(f"DriveTone frequency_hz must be >= 0, got {self.frequency_hz!r}")
        if not 0 <= self.amplitude <= 1:
            raise ValueError(f"DriveTone amplitude must be within 0 … 1, got {self.amplitude!r}")


@dataclass(frozen=True)
class Wait:
    """Wait ``seconds`` (settling, dye recovery …); cancel ends the wait at once."""

    seconds: float
    kind: ClassVar[str] = "wait"
    role: ClassVar[str | None] = None

    def __post_init__(self) -> None:
        if not self.seconds >= 0:
            raise ValueError(f"Wait seconds must be >= 0, got {self.seconds!r}")


@dataclass(frozen=True)
class Checkpoint:
    """A named point of the plan; the runner makes everything stored so far durable here."""

    name: str
    kind: ClassVar[str] = "checkpoint"
    role: ClassVar[str | None] = None


Step = (MoveTurntable | Home | SetSheet | SetLaser | SetFilter | SetLight | SetExposure
        | DriveTone | Capture | Wait | Checkpoint)
Plan = Iterator[Step]

STEP_TYPES: tuple[type, ...] = (MoveTurntable, Home, SetSheet, SetLaser, SetFilter, SetLight,
                                SetExposure, DriveTone, Capture, Wait, Checkpoint)

#: Steps whose effect lasts (the device state a resumed plan must re-establish).
STATE_STEP_TYPES: tuple[type, ...] = (MoveTurntable, Home, SetSheet, SetLaser, SetFilter,
                                      SetLight, SetExposure, DriveTone)


def step_params(step: Step) -> dict[str, Any]:
    """The step's fields as a JSON-able dict (``kind`` not included)."""
    return {f.name: getattr(step, f.name) for f in dataclasses.fields(step)}


def step_to_json(step: Step) -> dict[str, Any]:
    """``{"kind": ..., **fields}`` — the step as it appears in logs and fingerprints."""
    return {"kind": step.kind, **step_params(step)}


def step_roles(steps: list[Step]) -> set[str]:
    """Device roles a list of steps needs."""
    return {step.role for step in steps if step.role is not None}
