"""Run a plan on the studio's devices as a background task (pause, resume, cancel, progress).

The GUI never touches the devices during a run: the Qt-free `PlanRun` (its `PlanRunner`) does,
on the task's worker thread. The newest frame waits in `PlanTask.latest_frame` for a display
timer to pull; storage gets every frame through the session writer whatever the display does.
While the plan runs it owns the camera (`StudioState.streams`): a live view in any tab is
stopped first and cannot start until the plan ends.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from devices.acquisition import Acquisition
from devices.plans.runner import PlanRunner
from devices.plans.steps import Step
from devices.protocols import Frame
from devices.workflows.plan_run import LatestFrame, PausesARun, PlanRun, plan_job
from widgets.common.context import StudioContext
from widgets.common.tasks import Task

__all__ = ["LatestFrame", "PlanTask", "plan_job", "submit_plan"]


@dataclass
class PlanTask(PausesARun):
    task: Task
    run: PlanRun

    @property
    def runner(self) -> PlanRunner:
        return self.run.runner

    @property
    def latest_frame(self) -> LatestFrame:
        return self.run.latest_frame

    def _paused_run(self) -> PlanRun:
        return self.run


def submit_plan(context: StudioContext, plan: Acquisition | Iterable[Step], *,
                name: str = "Run plan", writer: Any = None, start: bool = True,
                on_frame: Callable[[int, Frame], None] | None = None) -> PlanTask:
    """Run an acquisition (or a list of steps into ``writer``) on the connected devices.

    ``on_frame(index, frame)`` is called on the worker thread for every captured frame, after
    the writer stored it and before the next step; an exception in it fails the run. A device
    failure marks that device's role as failed in the device panel (with the typed error) and
    reaches the notification panel; acquired frames stay in the session.
    """
    manager = context.devices.manager
    if isinstance(plan, Acquisition):
        run = PlanRun(manager, plan, on_frame=on_frame)
    else:
        steps = list(plan)
        from devices.plans.steps import step_roles
        run = PlanRun(manager, plan=steps, sink=writer, roles=step_roles(steps),
                      total_steps=len(steps), on_frame=on_frame)

    def on_error(exc: BaseException, _traceback: str) -> None:
        from devices.errors import DeviceError

        role = getattr(exc, "role", None)
        if isinstance(exc, DeviceError) and role is not None:
            context.devices.report_failure(role, exc)

    task = context.tasks.submit(plan_job(context.studio, run, name), name=name, with_control=True,
                                on_cancel=run.cancel, on_error=on_error,
                                pause_hooks=(run.pause, run.resume), start=start)
    return PlanTask(task, run)
