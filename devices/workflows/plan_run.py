"""A plan running on the studio's devices, for a workflow model to hand to its `Jobs`.

`PlanRun` gathers what a model needs of a run: the devices from the `DeviceManager` (every
connected one is made safe at the end, not only those the plan uses), the `PlanRunner` (pause,
resume, cancel from any thread), the acquisition it records into (or an in-memory sink), a
one-slot `LatestFrame` the display pulls at its own rate, and an ``on_frame`` hook that sees
every frame on the run's thread. Calling it (on a worker) runs the plan and reports progress
as "step k of n: what"; while a step runs, a watcher asks the devices that report what they
are busy with (`devices.protocols.REPORTS_ACTIVITY`) every `ACTIVITY_POLL_S` and adds it —
"step 44 of 145: capture probe target — the virtual rig is preparing the 180° view (45 %)" —
to the progress and to `PlanRun.activity`, which views show over a frame that does not come.
"""
from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Iterable
from typing import Any

from devices.acquisition import Acquisition
from devices.errors import DeviceError
from devices.manager import DeviceManager
from devices.plans.runner import (FrameCaptured, PlanProgress, PlanRunner, RunOutcome,
                                  StepFinished, StepStarted)
from devices.plans.steps import (Capture, Decision, MoveTurntable, SetFilter, SetLaser, SetLight,
                                 SetSheet, Step, Wait)
from devices.protocols import REPORTS_ACTIVITY, Frame
from devices.workflows.studio import capabilities

log = logging.getLogger(__name__)

#: How often a running step's devices are asked what they are busy with (seconds).
ACTIVITY_POLL_S = 0.3


class LatestFrame:
    """A one-slot mailbox: the device thread puts, the display timer takes the newest."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self._index = -1

    def put(self, index: int, frame: Frame) -> None:
        with self._lock:
            self._frame, self._index = frame, index

    def get(self) -> tuple[int, Frame | None]:
        with self._lock:
            return self._index, self._frame


def describe_step(step: Step) -> str:
    """A few words on what a step does, for progress messages."""
    if isinstance(step, MoveTurntable):
        return f"turntable to {math.degrees(step.angle_rad):.0f}°"
    if isinstance(step, Capture):
        return f"capture {step.label}".rstrip()
    if isinstance(step, SetSheet):
        return f"sheet {step.index:g}"
    if isinstance(step, SetLaser):
        return "laser on" if step.on else "laser off"
    if isinstance(step, SetFilter):
        return f"{step.role.replace('_', ' ')} to {step.wavelength_nm:g} nm"
    if isinstance(step, SetLight):
        return f"light {step.source or 'off'}"
    if isinstance(step, Wait):
        return f"wait {step.seconds:g} s"
    if isinstance(step, Decision):
        return f"deciding {step.name.replace('_', ' ')}"
    return step.kind.replace("_", " ")


def device_activity(device: Any) -> tuple[str, float | None] | None:
    """What ``device`` says it is busy with — (description, fraction done or None) — when it
    declares `REPORTS_ACTIVITY`; ``None`` otherwise, or when asking fails (logged)."""
    if device is None or REPORTS_ACTIVITY not in capabilities(device):
        return None
    try:
        return device.activity()
    except Exception:  # noqa: BLE001 - a status line must never fail the caller
        log.debug("%s: activity() failed", getattr(device, "plugin_name", device),
                  exc_info=True)
        return None


def activity_text(activity: tuple[str, float | None]) -> str:
    """``("the virtual rig is preparing the 0° view", 0.45)`` → "… the 0° view (45 %)"."""
    description, fraction = activity
    return description if fraction is None else f"{description} ({100 * fraction:.0f} %)"


class PausesARun:
    """``pause``, ``resume`` and ``paused`` passed on to the run that `_paused_run` gives (a
    `PlanRunner` or a `PlanRun`); any thread."""

    def _paused_run(self) -> PlanRunner | PlanRun:
        raise NotImplementedError

    def pause(self) -> None:
        self._paused_run().pause()

    def resume(self) -> None:
        self._paused_run().resume()

    @property
    def paused(self) -> bool:
        return self._paused_run().paused


class PlanRun(PausesARun):
    """One run of a plan on the devices of ``manager``.

    Parameters
    ----------
    manager
        The studio's devices; the plan's roles must be connected.
    acquisition
        The session to record into (`devices.acquisition.start_session` / `resume_session`).
    plan, sink
        Instead of an acquisition: a plan (generator or steps) and an in-memory sink
        (`processing.io.memory.MemorySink`) or ``None``.
    roles
        The roles the plan uses (default: the acquisition's dry-run roles).
    on_frame
        Called as ``on_frame(index, frame)`` on the run's thread for every frame, after the
        writer stored it (a hook that must see every frame, unlike `latest_frame`); an
        exception in it fails the run.
    on_step
        Called as ``on_step(index, step)`` on the run's thread after each step it ran finished
        (steps replayed on resume are not run again, so not reported); e.g. to follow an
        adaptive plan's captures and decisions. An exception in it fails the run.

    While a step runs, the devices that report activity are polled on a watcher thread (it
    lives as long as the call); `activity` is then the progress text with what they said.
    """

    def __init__(self, manager: DeviceManager, acquisition: Acquisition | None = None, *,
                 plan: Iterable[Step] | None = None, sink: Any = None,
                 roles: Iterable[str] | None = None, total_steps: int | None = None,
                 on_frame: Callable[[int, Frame], None] | None = None,
                 on_step: Callable[[int, Step], None] | None = None):
        if (acquisition is None) == (plan is None):
            raise ValueError("give either an acquisition or a plan")
        self.acquisition = acquisition
        self._plan = plan
        roles = set(roles if roles is not None else
                    (acquisition.summary.roles if acquisition is not None else ()))
        devices = {role: manager.device(role) for role in sorted(roles)}
        # every connected device is made safe at the end, not only those the plan touches
        devices.update({r: d for r, d in manager.devices().items() if r not in devices})
        self.devices = devices
        self.runner = (acquisition.runner(devices) if acquisition is not None
                       else PlanRunner(devices, sink))
        self.total_steps = (acquisition.summary.steps if acquisition is not None
                            else total_steps)
        self.latest_frame = LatestFrame()
        self.on_frame = on_frame
        self.on_step = on_step
        self.current_role: str | None = None
        self.current_step: str = ""
        self.outcome: RunOutcome | None = None
        self._reporters = [d for d in devices.values() if REPORTS_ACTIVITY in capabilities(d)]
        self._report_lock = threading.Lock()     # orders the run's and the watcher's reports
        self._step_serial = 0                    # changes at every step's start and end
        self._step_report: tuple[float | None, str] | None = None   # while a step runs
        self._activity: str | None = None

    @property
    def activity(self) -> str | None:
        """While a step waits on a device that says why: the progress text with it ("step 44
        of 145: capture probe target — the virtual rig is preparing the 180° view (45 %)");
        otherwise ``None``. Any thread."""
        return self._activity

    # control from any thread (pause, resume, paused: `PausesARun`)
    def _paused_run(self) -> PlanRunner:
        return self.runner

    def cancel(self) -> None:
        self.runner.cancel()

    def __call__(self, control=None) -> RunOutcome:
        """Run the plan (on a worker thread); progress goes to ``control.progress``.

        A `DeviceError` carries the role of the failing step as ``role``.
        """
        done = [0, self.total_steps or 0]

        def report() -> None:
            done_, total = done
            fraction = min(done_ / total, 1.0) if total else None
            text = (f"step {done_ + 1} of {max(total, done_ + 1)}: {self.current_step}"
                    if done_ < total else f"step {done_} of {total}")
            with self._report_lock:
                self._step_serial += 1
                self._step_report, self._activity = (fraction, text), None
                if control is not None:
                    control.progress(fraction, text)

        def on_event(event) -> None:
            if isinstance(event, StepStarted):
                self.current_role = event.step.role
                self.current_step = describe_step(event.step)
                report()
            elif isinstance(event, StepFinished):
                with self._report_lock:
                    self._step_serial += 1
                    if self._activity is not None and control is not None:
                        control.progress(*self._step_report)     # the wait is over
                    self._step_report, self._activity = None, None
                if self.on_step is not None:
                    self.on_step(event.index, event.step)
            elif isinstance(event, PlanProgress):
                done[:] = [event.done, max(event.total, done[1])]
            elif isinstance(event, FrameCaptured):
                if self.on_frame is not None:
                    self.on_frame(event.index, event.frame)
                self.latest_frame.put(event.index, event.frame)

        stop = threading.Event()
        watcher = None
        if self._reporters:
            watcher = threading.Thread(target=self._watch_activity, args=(stop, control),
                                       name="plan-activity-watcher", daemon=True)
            watcher.start()
        try:
            if self.acquisition is not None:
                self.outcome = self.acquisition.run(self.devices, runner=self.runner,
                                                    on_event=on_event)
            else:
                self.outcome = self.runner.run(self._plan, total_steps=self.total_steps,
                                               on_event=on_event)
        except DeviceError as exc:
            exc.role = self.current_role
            raise
        finally:
            stop.set()
            if watcher is not None:
                watcher.join()
            with self._report_lock:
                self._step_report, self._activity = None, None
        return self.outcome

    def _watch_activity(self, stop: threading.Event, control) -> None:
        """The watcher thread: while a step runs, add what the devices are busy with to its
        progress (a report only when the text changes; never after the step ended)."""
        while not stop.wait(ACTIVITY_POLL_S):
            with self._report_lock:
                serial, step = self._step_serial, self._step_report
            if step is None:
                continue
            busy = next((a for a in map(device_activity, self._reporters) if a is not None),
                        None)
            fraction, text = step
            with self._report_lock:
                if serial != self._step_serial:        # the step ended meanwhile
                    continue
                activity = None if busy is None else f"{text} — {activity_text(busy)}"
                if activity == self._activity:
                    continue
                self._activity = activity
                if control is not None:
                    control.progress(fraction, activity or text)


def plan_job(studio, run: PlanRun, name: str) -> Callable[..., RunOutcome]:
    """The function a job runs for ``run``: the plan, owning the camera meanwhile (a live view
    in any tab is stopped first and cannot start until the plan ends; ``studio`` is the
    `devices.workflows.studio.StudioState`)."""
    uses_camera = "camera" in run.devices and (
        run.acquisition is None or "camera" in run.acquisition.summary.roles)

    def execute(control=None) -> RunOutcome:
        if not uses_camera:
            return run(control)
        with studio.streams.claimed(name):
            return run(control)

    return execute


def submit_plan_run(jobs, studio, run: PlanRun, name: str, *, on_done=None, on_error=None,
                    on_cancelled=None, on_progress=None, report_errors: bool = True):
    """Hand ``run`` to ``jobs`` (pausable and cancellable from the task panel); returns the job."""
    return jobs.submit(plan_job(studio, run, name), name=name, with_control=True,
                       on_done=on_done, on_error=on_error, on_cancelled=on_cancelled,
                       on_progress=on_progress, cancel_hook=run.cancel,
                       pause_hooks=(run.pause, run.resume), report_errors=report_errors)
