"""A plan running on the studio's devices, for a workflow model to hand to its `Jobs`.

`PlanRun` gathers what a model needs of a run: the devices from the `DeviceManager` (every
connected one is made safe at the end, not only those the plan uses), the `PlanRunner` (pause,
resume, cancel from any thread), the acquisition it records into (or an in-memory sink), a
one-slot `LatestFrame` the display pulls at its own rate, and an ``on_frame`` hook that sees
every frame on the run's thread. Calling it (on a worker) runs the plan and reports progress
as "step k of n: what".
"""
from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterable
from typing import Any

from devices.acquisition import Acquisition
from devices.errors import DeviceError
from devices.manager import DeviceManager
from devices.plans.runner import (FrameCaptured, PlanProgress, PlanRunner, RunOutcome,
                                  StepStarted)
from devices.plans.steps import (Capture, Decision, MoveTurntable, SetFilter, SetLaser, SetLight,
                                 SetSheet, Step, Wait)
from devices.protocols import Frame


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


class PlanRun:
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
    """

    def __init__(self, manager: DeviceManager, acquisition: Acquisition | None = None, *,
                 plan: Iterable[Step] | None = None, sink: Any = None,
                 roles: Iterable[str] | None = None, total_steps: int | None = None,
                 on_frame: Callable[[int, Frame], None] | None = None):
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
        self.current_role: str | None = None
        self.current_step: str = ""
        self.outcome: RunOutcome | None = None

    # control from any thread
    def pause(self) -> None:
        self.runner.pause()

    def resume(self) -> None:
        self.runner.resume()

    def cancel(self) -> None:
        self.runner.cancel()

    @property
    def paused(self) -> bool:
        return self.runner.paused

    def __call__(self, control=None) -> RunOutcome:
        """Run the plan (on a worker thread); progress goes to ``control.progress``.

        A `DeviceError` carries the role of the failing step as ``role``.
        """
        done = [0, self.total_steps or 0]

        def report() -> None:
            if control is not None:
                done_, total = done
                fraction = min(done_ / total, 1.0) if total else None
                control.progress(fraction, f"step {done_ + 1} of {max(total, done_ + 1)}: "
                                           f"{self.current_step}" if done_ < total
                                 else f"step {done_} of {total}")

        def on_event(event) -> None:
            if isinstance(event, StepStarted):
                self.current_role = event.step.role
                self.current_step = describe_step(event.step)
                report()
            elif isinstance(event, PlanProgress):
                done[:] = [event.done, max(event.total, done[1])]
            elif isinstance(event, FrameCaptured):
                if self.on_frame is not None:
                    self.on_frame(event.index, event.frame)
                self.latest_frame.put(event.index, event.frame)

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
        return self.outcome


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
