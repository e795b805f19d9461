"""``ltstudio acquire PLAN --out SESSION``: run a plan on the devices and record a session.

Also holds what ``ltstudio session resume`` and ``ltstudio simulate`` share with it: connecting
the devices a plan needs and running the plan into a session (`devices.acquisition`) with
progress on stderr.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from app.commands import CommandError, emit
from app.commands._arguments import finish_command
from devices.acquisition import Acquisition, AcquisitionError, start_session
from devices.errors import DeviceError, ProfileError
from devices.manager import DeviceManager
from devices.plans.library import PlanError, PlanSpec, dry_run, make_plan, normalize_spec, plan_names
from devices.plans.replay import PlanReplayError
from devices.plans.runner import FrameCaptured, PlanProgress, PlanRunner, RunEvent
from devices.plans.steps import PlanAborted
from devices.profile import DeviceProfile, load_profile
from processing.io.session import SessionWriteError, open_session

PROGRESS_INTERVAL_S = 0.5


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "acquire", help="run a plan on the devices and record it as a session",
        description="Run a plan on the devices of a profile (default: the virtual rig) and "
                    "record frames and finished steps in a new session folder.")
    parser.add_argument("plan", metavar="PLAN", help=f"plan name: {', '.join(plan_names())}")
    parser.add_argument("--out", required=True, type=Path, metavar="SESSION",
                        help="session folder to create (must not exist, or be empty)")
    parser.add_argument("--param", "-p", action="append", default=[], metavar="KEY=VALUE",
                        help="plan parameter, repeatable; values are JSON or comma lists "
                             "(sheets=200, angles_deg=0,90), or @FILE for a JSON file; a KEY "
                             "ending in _deg is given in degrees and stored as _rad (unless "
                             "the plan takes it in degrees, as brrdf's angles_deg)")
    parser.add_argument("--profile", type=Path, default=None, metavar="FILE",
                        help="device profile (TOML); default: the virtual rig")
    finish_command(parser, acquire)


def acquire(args: argparse.Namespace) -> int:
    spec = build_spec(args.plan, parse_params(args.param, args.plan))
    profile = _load_profile(args.profile)
    summary = dry_run(make_plan(spec))
    check_new_folder(args.out)
    result = run_acquisition(profile, summary.roles,
                             lambda: open_acquisition(spec, profile, folder=args.out))
    emit(result, args.json, result_text)
    return 0 if result["complete"] else 1


# --- shared with `session resume` ---------------------------------------------------------------

def parse_params(items: list[str], plan: str | None = None) -> dict[str, Any]:
    """``["sheets=200", "angles_deg=0,90"]`` → ``{"sheets": 200, "angles_rad": [0, π/2]}``.

    A KEY ending in ``_deg`` becomes ``_rad`` (radians) unless ``plan`` takes that very
    parameter in degrees. A VALUE ``@FILE`` is the JSON document in FILE (e.g. a spectral
    calibration).
    """
    taken: set[str] = set()
    if plan is not None:
        import inspect

        from devices.plans.library import plan_factory
        try:
            taken = set(inspect.signature(plan_factory(plan)).parameters)
        except PlanError:
            taken = set()
    params: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise CommandError(f"--param {item!r}: expected KEY=VALUE")
        value = _read_json_file(text, item) if text.startswith("@") else _parse_value(text)
        if key.endswith("_deg") and key not in taken:
            key, value = key[: -len("_deg")] + "_rad", _degrees_to_radians(value, item)
        if key in params:
            raise CommandError(f"--param {item!r}: parameter {key!r} given twice")
        params[key] = value
    return params


def _read_json_file(text: str, item: str) -> Any:
    path = Path(text[1:])
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CommandError(f"--param {item!r}: {path} is not a readable JSON file "
                           f"({type(exc).__name__})") from None


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    if "," in text:
        return [_parse_value(part.strip()) for part in text.split(",")]
    return text


def _degrees_to_radians(value: Any, item: str) -> Any:
    def convert(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise CommandError(f"--param {item!r}: degrees must be numbers, got {v!r}")
        return math.radians(v)
    return [convert(v) for v in value] if isinstance(value, list) else convert(value)


def build_spec(name: str, params: dict[str, Any]) -> PlanSpec:
    """The normalised spec, checked by a dry run, or `CommandError` naming the bad parameter."""
    try:
        spec = normalize_spec({"name": name, "params": params})
        dry_run(make_plan(spec))
    except PlanError as exc:
        raise CommandError(str(exc)) from None
    return spec


def check_new_folder(out: Path) -> None:
    """Refuse an ``--out`` that exists and is not an empty folder (before devices connect)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CommandError(f"{out}: already exists and is not an empty folder")


def open_acquisition(spec: PlanSpec, profile: DeviceProfile | dict[str, Any], **options: Any
                     ) -> Acquisition:
    """`devices.acquisition.start_session`, with its refusals as `CommandError`."""
    try:
        return start_session(spec, profile, **options)
    except AcquisitionError as exc:
        raise CommandError(str(exc)) from None


def _load_profile(path: Path | None) -> DeviceProfile:
    from resources import VIRTUAL_PROFILE

    try:
        return load_profile(path or VIRTUAL_PROFILE)
    except ProfileError as exc:
        raise CommandError(str(exc)) from None


def profile_mapping(profile: DeviceProfile) -> dict[str, Any]:
    """The profile as the TOML-shaped mapping `devices.profile.parse_profile` reads back."""
    return profile.session_mapping()


def connect_roles(manager: DeviceManager, roles: set[str]) -> dict[str, Any]:
    """Connect the roles a plan needs; `CommandError` names a role that is missing or failed."""
    for role in sorted(roles):
        slot = manager.connect(role)
        if slot.config is None:
            raise CommandError(f"the plan needs a {role}, but profile {manager.profile.source} "
                               "has none")
        if slot.state != "connected":
            raise CommandError(f"{role} ({slot.config.plugin} at {slot.config.url}) did not "
                               f"connect: {slot.error}")
    return {role: manager.device(role) for role in roles}


def run_acquisition(profile: DeviceProfile, roles: Any,
                    open_session_: Callable[[], Acquisition]) -> dict[str, Any]:
    """Connect the plan's devices, then open the session and run (or continue) its plan.

    The session is opened only once the devices are connected, so a bench that is not there
    leaves no empty session behind. Returns the result dict of `result_text`.
    """
    manager = DeviceManager(profile)
    path: Path | None = None
    try:
        devices = connect_roles(manager, set(roles))
        acquisition = open_session_()
        path = acquisition.path
        runner = acquisition.runner(devices)
        printer = _ProgressPrinter(acquisition.writer.frames_written)
        with _cancel_on_sigterm(runner):
            outcome = acquisition.run(devices, runner=runner, on_event=printer)
        printer.finish()
    except (DeviceError, SessionWriteError, PlanAborted, PlanReplayError) as exc:
        if path is None:
            raise CommandError(str(exc)) from None
        raise CommandError(f"acquisition stopped: {exc} — the frames so far are kept in {path}; "
                           f"continue with `ltstudio session resume {path}`") from None
    finally:
        manager.close_all()
    reader = open_session(path)
    return {"session": str(path), "outcome": outcome.status, "complete": reader.complete,
            "frames": reader.frames_written, "frames_this_run": outcome.frames,
            "steps_done": outcome.steps_done, "total_steps": outcome.total_steps,
            "seconds": round(outcome.elapsed_s, 3)}


def result_text(data: dict[str, Any]) -> str:
    state = "complete" if data["complete"] else f"{data['outcome']}, incomplete"
    return (f"session {data['session']}: {data['frames']} frames, step {data['steps_done']} of "
            f"{data['total_steps']} ({state}); this run {data['frames_this_run']} frames in "
            f"{data['seconds']:.1f} s")


class _ProgressPrinter:
    """Progress lines on stderr, at most every `PROGRESS_INTERVAL_S` (and at the end)."""

    def __init__(self, frames_before: int):
        self.frames = frames_before
        self.done = self.total = 0
        self._last_print = -math.inf

    def __call__(self, event: RunEvent) -> None:
        if isinstance(event, FrameCaptured):
            self.frames = event.index + 1
        elif isinstance(event, PlanProgress):
            self.done, self.total = event.done, event.total
            if time.monotonic() - self._last_print >= PROGRESS_INTERVAL_S:
                self._print()

    def finish(self) -> None:
        self._print()

    def _print(self) -> None:
        self._last_print = time.monotonic()
        sys.stderr.write(f"ltstudio: step {self.done}/{self.total}, {self.frames} frames\n")
        sys.stderr.flush()


@contextlib.contextmanager
def _cancel_on_sigterm(runner: PlanRunner) -> Iterator[None]:
    """Turn SIGTERM into a clean cancel (devices safe, session resumable)."""
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: runner.cancel())
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
