"""The studio's `devices.workflows.jobs.Jobs`: workflow models' background work as tasks.

Every job becomes a task of the task manager — with its progress bar, Cancel (and Pause for
plans) in the task panel and its errors in the notification panel — and its callbacks run on
the GUI thread. A device error that names its role marks that role as failed in the device
panel (a cable pulled mid-scan).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import shiboken6
from PySide6.QtCore import QObject, Signal

from devices.errors import DeviceError
from widgets.common.tasks import Task


class TaskJobs:
    """`Jobs` through a `widgets.common.context.StudioContext`'s task manager."""

    def __init__(self, context):
        self.context = context

    def submit(self, fn: Callable[..., Any], *, name: str, with_control: bool = False,
               on_done=None, on_error=None, on_cancelled=None, on_progress=None,
               cancel_hook=None, pause_hooks=None, report_errors: bool = True) -> Task:
        def errored(exc: BaseException, _traceback: str) -> None:
            role = getattr(exc, "role", None)
            if isinstance(exc, DeviceError) and role is not None:
                self.context.devices.report_failure(role, exc)
            if on_error is not None:
                on_error(exc)

        def progressed(fraction: float, message: str) -> None:
            if on_progress is not None:
                on_progress(None if fraction < 0 else fraction, message)

        return self.context.tasks.submit(
            fn, name=name, with_control=with_control, on_cancel=cancel_hook,
            pause_hooks=pause_hooks, on_return=on_done, on_error=errored,
            on_cancelled=on_cancelled, on_progress=progressed if on_progress else None,
            report_errors=report_errors)


class _Bridge(QObject):
    call = Signal(object, object)

    def __init__(self):
        super().__init__()
        self.call.connect(lambda fn, args: fn(*args))


_BRIDGE: _Bridge | None = None


def on_gui_thread(callback: Callable[..., Any], owner: QObject | None = None
                  ) -> Callable[..., None]:
    """A thread-safe wrapper that calls ``callback`` on the GUI thread (queued when called from
    another thread): for model signals emitted by worker threads. With ``owner`` (a widget) the
    call is dropped once the owner is deleted."""
    global _BRIDGE
    if _BRIDGE is None:
        _BRIDGE = _Bridge()         # created on the GUI thread, on first use by a view
    bridge = _BRIDGE

    def call(*args: Any) -> None:
        if owner is None or shiboken6.isValid(owner):
            callback(*args)

    def wrapper(*args: Any) -> None:
        bridge.call.emit(call, args)

    return wrapper
