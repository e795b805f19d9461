"""Named plans built from JSON-able specs, and the dry run that counts and times a plan.

A session stores its plan as a spec (``{"name": "sweep", "params": {...}}``); `make_plan`
rebuilds the very same steps from it, which is how ``ltstudio session resume`` continues a plan.

>>> steps = list(make_plan({"name": "count", "params": {"n": 3}}))
>>> dry_run(steps).captures
3
"""
from __future__ import annotations

import hashlib
import inspect
import json
import math
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from devices.plans.steps import (
    Capture, CaptureResult, Checkpoint, Decision, DriveTone, FilterResult, Home, MoveResult,
    MoveTurntable, Plan, SetExposure, SetFilter, SetLaser, SetLight, SetSheet, Step, StepResult,
    Wait, as_plan, step_to_json,
)

PlanFactory = Callable[..., Plan]
_PLANS: dict[str, PlanFactory] = {}


class PlanError(ValueError):
    """A plan spec names an unknown plan or gives bad parameters."""


@dataclass(frozen=True)
class PlanSpec:
    """The JSON-able recipe of a plan: a registered plan name and its keyword parameters."""

    name: str
    params: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "params": dict(self.params)}

    @classmethod
    def from_json(cls, data: Any, source: str = "plan spec") -> PlanSpec:
        """Validate ``{"name": str, "params": {...}}``; `PlanError` names the bad field."""
        if isinstance(data, PlanSpec):
            return data
        if not isinstance(data, Mapping):
            raise PlanError(f"{source}: expected a mapping with name and params, "
                            f"got {type(data).__name__}")
        name = data.get("name")
        if not isinstance(name, str) or not name:
            raise PlanError(f"{source}: field 'name' must be a plan name, got {name!r}")
        params = data.get("params", {})
        if not isinstance(params, Mapping):
            raise PlanError(f"{source}: field 'params' must be a mapping, got {params!r}")
        return cls(name, dict(params))


def register_plan(name: str) -> Callable[[PlanFactory], PlanFactory]:
    """Decorator: make a plan generator function available to `make_plan` under ``name``."""
    def decorate(factory: PlanFactory) -> PlanFactory:
        _PLANS[name] = factory
        return factory
    return decorate


def plan_names() -> list[str]:
    return sorted(_PLANS)


def plan_factory(name: str) -> PlanFactory:
    if name not in _PLANS:
        raise PlanError(f"unknown plan {name!r}; known plans: {', '.join(plan_names())}")
    return _PLANS[name]


def normalize_spec(spec: PlanSpec | Mapping[str, Any]) -> PlanSpec:
    """The spec with every default filled in, so a stored spec does not depend on later defaults.

    Raises `PlanError` for an unknown plan, an unknown or missing parameter, or a parameter
    value that is not JSON-able.
    """
    spec = PlanSpec.from_json(spec)
    signature = inspect.signature(plan_factory(spec.name))
    allowed = [p for p in signature.parameters.values() if p.kind is p.KEYWORD_ONLY]
    names = {p.name for p in allowed}
    unknown = sorted(set(spec.params) - names)
    if unknown:
        raise PlanError(f"plan {spec.name!r} has no parameter {unknown[0]!r}; "
                        f"parameters: {', '.join(sorted(names))}")
    params: dict[str, Any] = {}
    for p in allowed:
        if p.name in spec.params:
            params[p.name] = spec.params[p.name]
        elif p.default is inspect.Parameter.empty:
            raise PlanError(f"plan {spec.name!r} needs parameter {p.name!r}")
        else:
            params[p.name] = p.default
    try:
        params = json.loads(json.dumps(params))  # tuples → lists; refuses what JSON cannot hold
    except (TypeError, ValueError) as exc:
        raise PlanError(f"plan {spec.name!r}: parameters must be JSON values ({exc})") from None
    return PlanSpec(spec.name, params)


def make_plan(spec: PlanSpec | Mapping[str, Any]) -> Plan:
    """Build the plan a spec describes (a fresh generator each call).

    Bad values raise `PlanError` when the plan is first iterated, before any step is yielded.
    """
    spec = normalize_spec(spec)
    return plan_factory(spec.name)(**spec.params)


def plan_fingerprint(plan: Iterable[Step]) -> str:
    """SHA-256 of the dry-run steps' canonical JSON: equal fingerprints mean the same plan
    (for an adaptive plan: the same plan given the same stand-in readings)."""
    steps = list_plan(plan)
    text = json.dumps([step_to_json(s) for s in steps], sort_keys=True, separators=(",", ":"),
                      default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --- built-in plans ----------------------------------------------------------------------------

def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise PlanError(f"parameter {name!r} must be a positive integer, got {value!r}")
    return value


def _non_negative(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
        raise PlanError(f"parameter {name!r} must be a number >= 0, got {value!r}")
    return float(value)


def _optional_exposure(value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise PlanError(f"parameter 'exposure_s' must be a number > 0 or null, got {value!r}")
    return float(value)


def _angles(value: Any) -> list[float]:
    values = [value] if isinstance(value, (int, float)) and not isinstance(value, bool) else value
    if (not isinstance(values, (list, tuple)) or not values
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in values)):
        raise PlanError(f"parameter 'angles_rad' must be a non-empty list of angles in radians, "
                        f"got {value!r}")
    return [float(v) for v in values]


@register_plan("sweep")
def sweep(*, sheets: int, angles_rad: list[float] | float = (0.0,),
          exposure_s: float | None = None) -> Plan:
    """Laser sweep: sheets 0 … ``sheets`` − 1 with one capture each, at every turntable angle.

    The laser is switched on before the first angle and off at the end.
    """
    sheets = _positive_int("sheets", sheets)
    angles = _angles(angles_rad)
    exposure = _optional_exposure(exposure_s)
    if exposure is not None:
        yield SetExposure(exposure)
    yield SetLaser(True)
    for angle_index, angle in enumerate(angles):
        yield MoveTurntable(angle)
        for sheet in range(sheets):
            yield SetSheet(sheet)
            yield Capture(label=f"sheet {sheet}", metadata={"angle_index": angle_index})
        yield Checkpoint(f"angle {angle_index} done")
    yield SetLaser(False)


@register_plan("count")
def count(*, n: int, exposure_s: float | None = None, interval_s: float = 0.0) -> Plan:
    """``n`` captures in the current device state, ``interval_s`` apart."""
    n = _positive_int("n", n)
    interval = _non_negative("interval_s", interval_s)
    exposure = _optional_exposure(exposure_s)
    if exposure is not None:
        yield SetExposure(exposure)
    for index in range(n):
        if index and interval:
            yield Wait(interval)
        yield Capture(label=f"frame {index}")


# --- dry run ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class DeviceTiming:
    """Rough device timings for estimating how long a plan takes.

    The defaults describe the virtual rig; pass measured values for a real bench.
    """

    turntable_speed_rad_per_s: float = math.pi / 2
    turntable_settle_s: float = 0.0
    home_s: float = 1.0
    sheet_settle_s: float = 0.001
    laser_switch_s: float = 0.0
    filter_settle_s: float = 0.05
    light_switch_s: float = 0.1
    exposure_s: float = 0.01        # used until the plan sets an exposure
    readout_s: float = 0.005
    audio_ramp_s: float = 0.05


@dataclass(frozen=True)
class PlanSummary:
    """What a plan will do: its steps, captures and estimated duration.

    For a plan that adapts to its measurements the dry run feeds it stand-in readings;
    ``estimate_notes`` then says which decisions were assumed (``counts_estimated``).
    """

    steps: int
    captures: int
    estimated_s: float
    kinds: dict[str, int]
    roles: tuple[str, ...] = ()
    estimate_notes: tuple[str, ...] = ()

    @property
    def counts_estimated(self) -> bool:
        return bool(self.estimate_notes)

    def to_json(self) -> dict[str, Any]:
        return {"steps": self.steps, "captures": self.captures,
                "estimated_s": round(self.estimated_s, 3), "kinds": dict(self.kinds),
                "counts_estimated": self.counts_estimated,
                "estimate_notes": list(self.estimate_notes)}


def dry_result(step: Step, captures_so_far: int) -> StepResult:
    """The stand-in reading a dry run sends back for ``step`` (no image, commanded values)."""
    if isinstance(step, Capture):
        return CaptureResult(captures_so_far, {"label": step.label, **step.metadata}, dry=True)
    if isinstance(step, MoveTurntable):
        return MoveResult(step.angle_rad, step.angle_rad)
    if isinstance(step, Home):
        return MoveResult(0.0, 0.0)
    if isinstance(step, SetFilter):
        return FilterResult(step.role, step.wavelength_nm, step.wavelength_nm)
    return None


def walk_plan(plan: Iterable[Step], result_of: Callable[[int, Step, int], StepResult]
              ) -> Iterator[Step]:
    """The steps of ``plan`` without devices: step ``index`` is sent back the result
    ``result_of(index, step, captures_so_far)`` (computed before the step is yielded). The plan
    is closed when the walk is (close it, e.g. with `contextlib.closing`, to stop early)."""
    generator = as_plan(plan)
    result: StepResult = None
    index = captures = 0
    try:
        while True:
            try:
                step = generator.send(result)
            except StopIteration:
                return
            result = result_of(index, step, captures)
            captures += isinstance(step, Capture)
            index += 1
            yield step
    finally:
        generator.close()


def list_plan(plan: Iterable[Step]) -> list[Step]:
    """The steps of a plan as a dry run sees them (stand-in readings for adaptive plans)."""
    return list(walk_plan(plan, lambda _index, step, captures: dry_result(step, captures)))


def dry_run(plan: Iterable[Step], timing: DeviceTiming = DeviceTiming()) -> PlanSummary:
    """Count and time a plan without devices (the turntable is assumed to start at angle 0).

    An adaptive plan gets stand-in readings (`dry_result`) and decides from them as from a
    model; the decisions it marks ``estimated`` are listed in ``estimate_notes``.
    """
    kinds: Counter[str] = Counter()
    roles: set[str] = set()
    notes: list[str] = []
    angle, exposure, seconds = 0.0, timing.exposure_s, 0.0
    for step in list_plan(plan):
        kinds[step.kind] += 1
        if step.role is not None:
            roles.add(step.role)
        if isinstance(step, MoveTurntable):
            seconds += abs(step.angle_rad - angle) / timing.turntable_speed_rad_per_s
            seconds += timing.turntable_settle_s
            angle = step.angle_rad
        elif isinstance(step, Home):
            seconds += abs(angle) / timing.turntable_speed_rad_per_s + timing.home_s
            angle = 0.0
        elif isinstance(step, SetSheet):
            seconds += timing.sheet_settle_s
        elif isinstance(step, SetLaser):
            seconds += timing.laser_switch_s
        elif isinstance(step, SetFilter):
            roles.add(step.role)
            seconds += timing.filter_settle_s
        elif isinstance(step, SetLight):
            seconds += timing.light_switch_s
        elif isinstance(step, SetExposure):
            exposure = step.exposure_s
        elif isinstance(step, Capture):
            seconds += exposure + timing.readout_s
        elif isinstance(step, Wait):
            seconds += step.seconds
        elif isinstance(step, DriveTone):
            seconds += timing.audio_ramp_s
        elif isinstance(step, Decision) and step.estimated:
            notes.append(f"{step.name}: assumed {json.dumps(step.value, sort_keys=True)} "
                         "until measured")
    return PlanSummary(steps=sum(kinds.values()), captures=kinds["capture"],
                       estimated_s=seconds, kinds=dict(kinds), roles=tuple(sorted(roles)),
                       estimate_notes=tuple(notes))


@register_plan("actuator-characterisation")
def actuator_characterisation(*, start_hz: float, stop_hz: float, step_hz: float = 1.0,
                              channel: int = 0, drive: float = 0.05, settle_s: float = 0.8,
                              exposure_s: float = 0.2) -> Plan:
    """Resonance profile of an actuator (seed Fig. 5.10): one tone per ``step_hz`` over a band.

    At each frequency the audio output plays a sine of amplitude ``drive`` on ``channel``
    (0: the x actuator, 1: the y actuator), waits ``settle_s`` for the waves to settle and the
    camera captures the laser spot's time-averaged trajectory over ``exposure_s``; each frame's
    metadata carries its frequency, drive and channel for the gain analysis
    (`processing.waves.characterisation`).
    """
    for name, value in (("start_hz", start_hz), ("stop_hz", stop_hz), ("step_hz", step_hz),
                        ("drive", drive), ("exposure_s", exposure_s)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise PlanError(f"parameter {name!r} must be a number > 0, got {value!r}")
    if not stop_hz >= start_hz:
        raise PlanError(f"parameter 'stop_hz' ({stop_hz!r}) must be >= start_hz ({start_hz!r})")
    if channel not in (0, 1):
        raise PlanError(f"parameter 'channel' must be 0 (x) or 1 (y), got {channel!r}")
    if drive > 1:
        raise PlanError(f"parameter 'drive' must be <= 1 (full scale), got {drive!r}")
    settle = _non_negative("settle_s", settle_s)
    count = int(math.floor((stop_hz - start_hz) / step_hz + 1e-9)) + 1
    yield SetExposure(float(exposure_s))
    for i in range(count):
        frequency = round(float(start_hz) + i * float(step_hz), 9)
        yield DriveTone(channel, frequency, float(drive))
        yield Wait(settle)
        yield Capture(label=f"{frequency:g} Hz", metadata={
            "frequency_hz": frequency, "drive": float(drive), "channel": channel})
    yield DriveTone(channel, 0.0, 0.0)


# Plans of their own modules register themselves on import.
from devices.plans import brrdf as _brrdf_plans  # noqa: E402,F401
from devices.plans import calibration as _calibration_plans  # noqa: E402,F401
