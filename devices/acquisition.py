"""One way to start (and resume) an acquisition session, for the CLI, the simulator and every tab.

`start_session` turns a plan spec, a device profile and runner settings into a new session
folder — by default a new ``<kind>-<date>-<time>`` folder in the user's sessions folder — with
the normalised spec, its dry-run summary and fingerprint, the profile and the settings stored,
and returns an `Acquisition`: the plan, the open writer, the runner settings. `resume_session`
reopens an interrupted session the same way, with the replay of its step log. Running it is
`Acquisition.runner(devices).run(acquisition.plan(), replay=…)`, or `Acquisition.run`.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from devices.plans.library import (PlanError, PlanSpec, PlanSummary, dry_run, make_plan,
                                   normalize_spec, plan_fingerprint)
from devices.plans.replay import StepReplay
from devices.plans.runner import EventCallback, PlanRunner, RunOutcome
from devices.plans.steps import Plan
from devices.profile import DeviceProfile
from processing.io.session import SessionError, SessionReader, SessionWriter, open_session

SESSIONS_ENVIRONMENT_VARIABLE = "LTSTUDIO_SESSIONS_DIR"


class AcquisitionError(ValueError):
    """A session cannot be started or resumed (the message names the folder and why)."""


@dataclass(frozen=True)
class RunnerSettings:
    """How a plan runs: device timeouts and the writer's queue. Stored in every session, so a
    resumed run behaves the same."""

    move_timeout_s: float = 120.0
    filter_timeout_s: float = 30.0
    snap_timeout_s: float = 10.0
    writer_queue_size: int = 32

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: Mapping[str, Any] | None, source: str = "settings"
                  ) -> RunnerSettings:
        """Settings from a session's ``settings`` attribute (unknown keys are ignored)."""
        values: dict[str, Any] = {}
        for f in fields(cls):
            if data is None or f.name not in data:
                continue
            value = data[f.name]
            kind = int if f.name == "writer_queue_size" else float
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise AcquisitionError(f"{source}: setting {f.name!r} must be a positive "
                                       f"number, got {value!r}")
            values[f.name] = kind(value)
        return cls(**values)


def sessions_root(configured: str | os.PathLike | None = None) -> Path:
    """The user's sessions folder: $LTSTUDIO_SESSIONS_DIR, else ``configured`` (the studio's
    setting), else ``~/LightTransportStudio/sessions``."""
    override = os.environ.get(SESSIONS_ENVIRONMENT_VARIABLE)
    if override:
        return Path(override)
    if configured:
        return Path(configured)
    return Path.home() / "LightTransportStudio" / "sessions"


def new_session_folder(kind: str, root: str | os.PathLike | None = None) -> Path:
    """A new, not yet existing folder ``<root>/<kind>-YYYYmmdd-HHMMSS[-n]``."""
    root = sessions_root(root)
    root.mkdir(parents=True, exist_ok=True)
    stem = f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"
    candidate, n = root / stem, 1
    while candidate.exists():
        n += 1
        candidate = root / f"{stem}-{n}"
    return candidate


@dataclass
class Acquisition:
    """A session ready to run: the plan spec, its summary, the open writer, the settings."""

    path: Path
    spec: PlanSpec
    summary: PlanSummary
    writer: SessionWriter
    settings: RunnerSettings
    profile: dict[str, Any]
    replay: StepReplay | None = None
    attributes: dict[str, Any] = field(default_factory=dict)

    def plan(self) -> Plan:
        """A fresh generator of the session's plan."""
        return make_plan(self.spec)

    @property
    def resumed(self) -> bool:
        return self.replay is not None and len(self.replay) > 0

    def runner(self, devices: Mapping[str, Any]) -> PlanRunner:
        return PlanRunner(devices, self.writer, move_timeout_s=self.settings.move_timeout_s,
                          filter_timeout_s=self.settings.filter_timeout_s,
                          snap_timeout_s=self.settings.snap_timeout_s)

    def run(self, devices: Mapping[str, Any], *, runner: PlanRunner | None = None,
            on_event: EventCallback | None = None) -> RunOutcome:
        """Run (or continue) the plan on ``devices``; the writer is closed at the end."""
        runner = runner or self.runner(devices)
        return runner.run(self.plan(), replay=self.replay, total_steps=self.summary.steps,
                          on_event=on_event)

    def close(self) -> None:
        """Release the session without running (e.g. the devices did not connect)."""
        self.writer.close()


def plan_record(spec: PlanSpec, summary: PlanSummary, fingerprint: str,
                extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What a session stores as its ``plan`` attribute."""
    return {**spec.to_json(), "fingerprint": fingerprint, **summary.to_json(), **(extra or {})}


def start_session(spec: PlanSpec | Mapping[str, Any], profile: DeviceProfile | Mapping[str, Any],
                  *, folder: str | os.PathLike | None = None, kind: str = "session",
                  root: str | os.PathLike | None = None,
                  settings: RunnerSettings | None = None,
                  plan_extra: Mapping[str, Any] | None = None,
                  attributes: Mapping[str, Any] | None = None,
                  prepare: Callable[[Path], None] | None = None) -> Acquisition:
    """Create a new session for ``spec`` on ``profile``.

    Parameters
    ----------
    spec
        The plan (``{"name": …, "params": {…}}``); normalised, dry-run and fingerprinted.
    profile
        The device profile (stored, so ``session resume`` uses the same devices).
    folder
        The session folder (must not exist, or be empty); default a new
        ``<kind>-<date>-<time>`` folder under `sessions_root` (``root``).
    settings
        Runner settings stored with the session (default `RunnerSettings()`).
    plan_extra
        Stored with the plan record (e.g. the scene a sweep was recorded of).
    attributes
        More session attributes (e.g. a simulated session's ground truth).
    prepare
        Called with the folder after it was created and before the writer returns (e.g. to
        write the ground-truth mesh beside the store).

    Raises
    ------
    AcquisitionError
        Bad plan parameters, a folder that exists, a folder that cannot be created.
    """
    try:
        spec = normalize_spec(spec)
        summary = dry_run(make_plan(spec))
        fingerprint = plan_fingerprint(make_plan(spec))
    except PlanError as exc:
        raise AcquisitionError(str(exc)) from None
    settings = settings or RunnerSettings()
    mapping = (profile.session_mapping() if isinstance(profile, DeviceProfile)
               else dict(profile))
    path = Path(folder) if folder is not None else new_session_folder(kind, root)
    record = plan_record(spec, summary, fingerprint, plan_extra)
    try:
        writer = SessionWriter.create(path, profile=mapping, plan=record,
                                      settings=settings.to_json(),
                                      capacity=max(summary.captures, 1),
                                      queue_size=settings.writer_queue_size)
    except SessionError as exc:
        raise AcquisitionError(str(exc)) from None
    except OSError as exc:
        raise AcquisitionError(f"{path}: cannot create the session folder "
                               f"({exc.strerror or exc})") from None
    try:
        if prepare is not None:
            prepare(path)
        if attributes:
            writer.update_attributes(dict(attributes))
    except BaseException:
        writer.close()
        raise
    return Acquisition(path, spec, summary, writer, settings, mapping,
                       attributes=dict(attributes or {}))


def resume_session(path: str | os.PathLike, reader: SessionReader | None = None
                   ) -> Acquisition:
    """Reopen an interrupted session to continue its plan after its logged steps.

    The replay feeds the logged steps (frames from the store, results from the log) back into
    the plan, so an adaptive plan takes the same decisions again.

    Raises
    ------
    AcquisitionError
        Not a session, already complete, a plan this software builds differently, a log
        longer than the plan.
    """
    try:
        reader = reader or open_session(path)
    except SessionError as exc:
        raise AcquisitionError(str(exc)) from None
    if reader.complete:
        raise AcquisitionError(f"{reader.path}: session is already complete "
                               f"({reader.frames_written} frames)")
    try:
        spec = normalize_spec(PlanSpec.from_json(reader.plan,
                                                 f"{reader.path} attribute 'plan'"))
        summary = dry_run(make_plan(spec))
        fingerprint = plan_fingerprint(make_plan(spec))
    except PlanError as exc:
        raise AcquisitionError(f"{reader.path}: the stored plan cannot be rebuilt: {exc}") \
            from None
    stored = reader.plan.get("fingerprint")
    if stored is not None and stored != fingerprint:
        raise AcquisitionError(f"{reader.path}: plan {reader.plan.get('name')!r} now builds "
                               "other steps than when the session started (was the software "
                               "changed?); it cannot be resumed safely")
    if reader.missing_frames:
        raise AcquisitionError(f"{reader.path}: frame(s) {reader.missing_frames[:8]} are "
                               "missing from the store; the session cannot be resumed")
    settings = RunnerSettings.from_json(reader.settings, f"{reader.path} attribute 'settings'")
    try:
        writer = SessionWriter.reopen(reader.path, capacity=max(summary.captures, 1),
                                      queue_size=settings.writer_queue_size)
    except SessionError as exc:
        raise AcquisitionError(str(exc)) from None
    reader = open_session(reader.path)          # the log as the writer left it (torn tail cut)
    return Acquisition(reader.path, spec, summary, writer, settings, dict(reader.profile),
                       replay=StepReplay.from_session(reader))
