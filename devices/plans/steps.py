"""The typed steps a plan yields, and the results it receives back.

A plan is a generator function that yields these frozen dataclasses; the plan runner executes
them on devices, `devices.plans.library.dry_run` counts and times them without devices. Each
``yield`` evaluates to the step's result (bluesky's ``reading = yield from read(det)``): a
`CaptureResult` for a capture (its frame and metadata), a `MoveResult` for a turntable move
(where the turntable reports it arrived), a `FilterResult` for a filter change, ``None`` for the
others — so a plan can decide its next steps from what it measured::

    probe = yield Capture("probe")
    if probe.dry:                       # a dry run: no image, decide from a model or bounds
        ...
    elif probe.image.mean() > 1000:
        yield SetExposure(0.005)

A plan records what it decided with a `Decision` step: the runner logs it and stores it in the
session, and a resumed run is checked to decide the same. Angles are radians, wavelengths
nanometres, times seconds.
"""
from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Generator, Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

FilterRole = Literal["light_filter", "camera_filter"]
FILTER_ROLES: tuple[str, ...] = ("light_filter", "camera_filter")


class PlanStep:
    """What every step has: its ``kind`` (its name in logs) and the device ``role`` that carries
    it out (``None``: no device), given as class keywords::

        @dataclass(frozen=True)
        class SetLaser(PlanStep, kind="set_laser", role="sheet_projector"):
            on: bool

    A step whose role is one of its fields (`SetFilter`) declares the field instead.
    """

    kind: ClassVar[str]
    role: ClassVar[str | None]

    def __init_subclass__(cls, *, kind: str, role: str | None = None, **options: Any) -> None:
        super().__init_subclass__(**options)
        cls.kind = kind
        if "role" not in inspect.get_annotations(cls):
            cls.role = role

    def _require(self, name: str, ok: bool, requirement: str) -> None:
        """Refuse field ``name`` unless ``ok``: the error names the step, the field, what it
        must be and the value it got."""
        if not ok:
            raise ValueError(f"{type(self).__name__} {name} must be {requirement}, "
                             f"got {getattr(self, name)!r}")


@dataclass(frozen=True)
class MoveTurntable(PlanStep, kind="move_turntable", role="turntable"):
    """Rotate the turntable to ``angle_rad`` and wait until it arrived."""

    angle_rad: float


@dataclass(frozen=True)
class Home(PlanStep, kind="home", role="turntable"):
    """Home the turntable (its angle becomes 0)."""


@dataclass(frozen=True)
class SetSheet(PlanStep, kind="set_sheet", role="sheet_projector"):
    """Point the laser sheet at (fractional) sheet index ``index``."""

    index: float


@dataclass(frozen=True)
class SetLaser(PlanStep, kind="set_laser", role="sheet_projector"):
    """Switch the laser on or off."""

    on: bool


@dataclass(frozen=True)
class SetFilter(PlanStep, kind="set_filter"):
    """Tune the light or camera filter (``role``) to ``wavelength_nm`` and wait until it settled."""

    role: FilterRole
    wavelength_nm: float

    def __post_init__(self) -> None:
        self._require("role", self.role in FILTER_ROLES, f"one of {FILTER_ROLES}")


@dataclass(frozen=True)
class SetLight(PlanStep, kind="set_light", role="light_selector"):
    """Select a light source by name (``None``: all off)."""

    source: str | None


@dataclass(frozen=True)
class SetExposure(PlanStep, kind="set_exposure", role="camera"):
    """Set the camera exposure time."""

    exposure_s: float

    def __post_init__(self) -> None:
        self._require("exposure_s", self.exposure_s > 0, "> 0")


@dataclass(frozen=True)
class Capture(PlanStep, kind="capture", role="camera"):
    """Snap one frame and store it with ``metadata`` (JSON-able) added to the frame's record."""

    label: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DriveTone(PlanStep, kind="drive_tone", role="audio_out"):
    """Play one sine of ``frequency_hz`` at ``amplitude`` (of full scale) on audio ``channel``.

    The other channel is silent; amplitude 0 silences the output (the stream keeps running,
    changes ramp without clicks). The runner's audio engine starts the stream on first use.
    """

    channel: int
    frequency_hz: float
    amplitude: float

    def __post_init__(self) -> None:
        self._require("channel", self.channel in (0, 1), "0 (left, x) or 1 (right, y)")
        self._require("frequency_hz", self.frequency_hz >= 0, ">= 0")
        self._require("amplitude", 0 <= self.amplitude <= 1, "within 0 … 1")


@dataclass(frozen=True)
class Wait(PlanStep, kind="wait"):
    """Wait ``seconds`` (settling, dye recovery …); cancel ends the wait at once."""

    seconds: float

    def __post_init__(self) -> None:
        self._require("seconds", self.seconds >= 0, ">= 0")


@dataclass(frozen=True)
class Checkpoint(PlanStep, kind="checkpoint"):
    """A named point of the plan; the runner makes everything stored so far durable here."""

    name: str


@dataclass(frozen=True)
class Decision(PlanStep, kind="decision"):
    """What the plan decided from its measurements (e.g. the sheet range a probe found).

    No device acts on it. The runner logs it, stores ``value`` (JSON) in the session's plan
    record under ``name``, and on resume checks that the replayed plan decides the same.
    ``estimated`` marks a decision taken in a dry run from stand-in readings: the steps after
    it (their count, their time) are then an estimate.
    """

    name: str
    value: Any = None
    estimated: bool = False

    def __post_init__(self) -> None:
        self._require("name", isinstance(self.name, str) and self.name != "",
                      "a non-empty string")


class PlanAborted(Exception):
    """A plan stopped itself: what it measured does not allow it to go on (the message says
    what and what to do). The frames so far stay in the session."""


Step = (MoveTurntable | Home | SetSheet | SetLaser | SetFilter | SetLight | SetExposure
        | DriveTone | Capture | Wait | Checkpoint | Decision)
#: A plan: a generator of steps that receives each step's result (`StepResult`) back.
Plan = Generator[Step, Any, None]

STEP_TYPES: tuple[type, ...] = (MoveTurntable, Home, SetSheet, SetLaser, SetFilter, SetLight,
                                SetExposure, DriveTone, Capture, Wait, Checkpoint, Decision)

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


# --- results sent back into the plan ------------------------------------------------------------

class CaptureResult:
    """What a `Capture` gives back: the frame's session index, its metadata and its image.

    In a dry run ``dry`` is true and ``image`` is ``None``. When a resumed run replays a logged
    capture, the image is read from the session store only if the plan looks at it.
    """

    __slots__ = ("frame_index", "metadata", "dry", "replayed", "_image", "_load")

    def __init__(self, frame_index: int, metadata: dict[str, Any],
                 image: np.ndarray | None = None, *, load: Callable[[], np.ndarray] | None = None,
                 dry: bool = False, replayed: bool = False):
        self.frame_index = int(frame_index)
        self.metadata = dict(metadata)
        self.dry = dry
        self.replayed = replayed
        self._image = image
        self._load = load

    @property
    def image(self) -> np.ndarray | None:
        if self._image is None and self._load is not None:
            self._image = self._load()
        return self._image

    def __repr__(self) -> str:
        how = " dry" if self.dry else " replayed" if self.replayed else ""
        return f"CaptureResult(frame {self.frame_index}{how})"


@dataclass(frozen=True)
class MoveResult:
    """Where the turntable reports it is after a `MoveTurntable` or `Home` (radians)."""

    angle_rad: float
    commanded_rad: float


@dataclass(frozen=True)
class FilterResult:
    """The wavelength a filter reports after a `SetFilter` (a wheel may pick its nearest filter)."""

    role: str
    wavelength_nm: float
    commanded_nm: float


StepResult = CaptureResult | MoveResult | FilterResult | None


def result_to_json(result: StepResult) -> dict[str, Any] | None:
    """What the step log keeps of a move's or filter's result (captures log their own line)."""
    if isinstance(result, MoveResult):
        return {"angle_rad": result.angle_rad}
    if isinstance(result, FilterResult):
        return {"wavelength_nm": result.wavelength_nm}
    return None


def as_plan(plan: Iterable[Step]) -> Plan:
    """A generator plan from any iterable of steps (a list of steps ignores the results)."""
    if isinstance(plan, Generator):
        return plan
    return (step for step in plan)
