"""Run a plan on the studio's devices as a background task (pause, resume, cancel, progress).

The GUI never touches the devices during a run: the Qt-free `PlanRunner` does, on the task's
worker thread. The newest frame waits in `PlanTask.latest_frame` for a display timer to pull;
storage gets every frame through the session writer whatever the display does.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from devices.errors import DeviceError
from devices.plans.runner import FrameCaptured, PlanRunner, Progress, RunOutcome, StepStarted
from devices.plans.steps import Step, step_roles
from devices.protocols import Frame
from widgets.common.context import StudioContext
from widgets.common.tasks import Task, TaskControl


class LatestFrame:
    """A one-slot mailbox: the device thread puts, the display timer takes the newest."""

    def __init__(self):
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self._index = -1

    def put(self, index: int, frame: Frame) -> None:
        with self._lock:
            self._frame, self._index = frame, index

    def get(self) -> tuple[int, Frame | None]:
        with self._lock:
            return self._index, self._frame


@dataclass
class PlanTask:
    task: Task
    runner: PlanRunner
    latest_frame: LatestFrame
    steps: list[Step]
    current_role: list[str | None] = field(default_factory=lambda: [None])

    def pause(self) -> None:
        self.runner.pause()

    def resume(self) -> None:
        self.runner.resume()

    @property
    def paused(self) -> bool:
        return self.runner.paused


def submit_plan(context: StudioContext, steps: list[Step], *, name: str = "Run plan",
                writer: Any = None, skip_steps: int = 0, start: bool = True,
                on_frame: Callable[[int, Frame], None] | None = None,
                **runner_options: Any) -> PlanTask:
    """Run ``steps`` on the connected devices of ``context``; returns the task and its runner.

    ``on_frame(index, frame)`` is called on the worker thread for every captured frame, after
    the writer stored it and before the next step (a hook that must see every frame, unlike
    the display mailbox `PlanTask.latest_frame`); an exception in it fails the run.

    A device failure marks that device's role as failed in the device panel (with the typed
    error) and reaches the notification panel; acquired frames stay in the session.
    """
    roles = step_roles(steps)
    devices = {role: context.devices.manager.device(role) for role in roles}
    # every connected device is made safe at the end, not only those the plan touches
    devices.update({r: d for r, d in context.devices.manager.devices().items() if r not in devices})
    runner = PlanRunner(devices, writer, **runner_options)
    latest = LatestFrame()
    current_role: list[str | None] = [None]

    def run(control: TaskControl) -> RunOutcome:
        def on_event(event) -> None:
            if isinstance(event, StepStarted):
                current_role[0] = event.step.role
            elif isinstance(event, Progress):
                fraction = event.done / event.total if event.total else 1.0
                control.progress(fraction, f"step {event.done} of {event.total}")
            elif isinstance(event, FrameCaptured):
                if on_frame is not None:
                    on_frame(event.index, event.frame)
                latest.put(event.index, event.frame)

        try:
            return runner.run(steps, skip_steps=skip_steps, on_event=on_event)
        except DeviceError as exc:
            exc.role = current_role[0]
            raise

    def on_error(exc: BaseException, _traceback: str) -> None:
        role = getattr(exc, "role", None)
        if isinstance(exc, DeviceError) and role is not None:
            context.devices.report_failure(role, exc)

    task = context.tasks.submit(run, name=name, on_cancel=runner.cancel, on_error=on_error,
                                pause_hooks=(runner.pause, runner.resume), start=start)
    return PlanTask(task, runner, latest, steps, current_role)
