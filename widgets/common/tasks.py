"""One mechanism for background work in the whole studio.

A plain function or a generator runs on a worker of a bounded pool; its return value, its
yields, its progress and its exceptions come back as Qt signals, delivered on the GUI thread. A
generator's every ``yield`` is a point where cancel takes effect; yield a `TaskProgress` to move
the task's progress bar. Connect to a task's signals before calling `Task.start` (the manager's
`TaskManager.submit` does both for you: it connects the callbacks you pass, then starts).

The submitted function's own arguments travel in ``args`` and ``kwargs``, apart from the task's
options (as superqt's ``create_worker`` keeps them apart), so a function with a ``name`` or
``start`` parameter can be submitted. A function gets a `TaskControl` (progress, cancel) only
when submitted with ``with_control=True``.
"""
from __future__ import annotations

import inspect
import itertools
import logging
import os
import threading
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from PySide6.QtCore import QObject, Signal

from devices.workflows.jobs import JobControl
from processing.cancellation import Cancelled

log = logging.getLogger(__name__)

#: Workers of the pool: plans, live streams and computations run side by side; more would
#: only compete for the machine's cores.
POOL_WORKERS = max(6, 2 * (os.cpu_count() or 2))


@dataclass(frozen=True)
class TaskProgress:
    """Yield this from a task generator: ``fraction`` in 0…1 (or ``None`` for busy) and a message."""

    fraction: float | None
    message: str = ""


class TaskCancelled(Cancelled):
    """Raised inside a plain-function task that checks `TaskControl.raise_if_cancelled`."""


class TaskControl(JobControl):
    """Handed to task functions submitted with ``with_control=True``: progress and cancel."""

    def __init__(self, task: "Task"):
        super().__init__(task.name, task._cancel_event, TaskCancelled)
        self._task = task

    def progress(self, fraction: float | None, message: str = "") -> None:
        self._task.progress.emit(-1.0 if fraction is None else float(fraction), message)

    def emit(self, value: Any) -> None:
        """Send an intermediate result to the GUI (the task's ``yielded`` signal)."""
        self._task.yielded.emit(value)


class Task(QObject):
    """A unit of background work and its signals.

    States: ``pending`` → ``running`` → ``done`` | ``failed`` | ``cancelled``.
    """

    started = Signal()
    progress = Signal(float, str)        # fraction (−1: busy), message
    yielded = Signal(object)
    returned = Signal(object)
    errored = Signal(object, str)        # exception, formatted traceback
    cancelled = Signal()
    finished = Signal()                  # always last, whatever the outcome

    _ids = itertools.count(1)

    def __init__(self, fn: Callable[..., Any], args: tuple = (), kwargs: dict | None = None, *,
                 name: str = "", with_control: bool = False, cancellable: bool = True,
                 on_cancel: Callable[[], None] | None = None,
                 pause_hooks: tuple[Callable[[], None], Callable[[], None]] | None = None,
                 pool: ThreadPoolExecutor | None = None, parent: QObject | None = None):
        super().__init__(parent)
        #: (pause, resume) callables for work that can pause (plans); ``None`` otherwise
        self.pause_hooks = pause_hooks
        self.id = next(Task._ids)
        self.fn, self.args, self.kwargs = fn, tuple(args), dict(kwargs or {})
        self.name = name or getattr(fn, "__name__", "task")
        self.with_control = with_control
        self.cancellable = cancellable
        self.state = "pending"
        self.result: Any = None
        self.error: BaseException | None = None
        self.message = ""
        self.fraction: float | None = None
        self._on_cancel = on_cancel
        self._cancel_event = threading.Event()
        self._done = threading.Event()
        self._started = False
        self._pool = pool
        self.progress.connect(self._remember_progress)

    def _remember_progress(self, fraction: float, message: str) -> None:
        self.fraction = None if fraction < 0 else fraction
        self.message = message

    @property
    def running(self) -> bool:
        return self.state in ("pending", "running") and self._started

    def start(self) -> None:
        if self._started:
            raise RuntimeError(f"task {self.name!r} was already started")
        self._started = True
        self.state = "running"
        if self._pool is None:
            threading.Thread(target=self._run, name=f"task-{self.id}-{self.name}",
                             daemon=True).start()
            return
        try:
            self._pool.submit(self._run)
        except RuntimeError:            # the studio is shutting down: the work never starts
            log.info("task %s not started: the task manager has shut down", self.name)
            self.state = "cancelled"
            self._done.set()
            self.cancelled.emit()
            self.finished.emit()

    def cancel(self) -> None:
        """Ask the task to stop at its next yield (or through its ``on_cancel`` hook)."""
        if not self.cancellable or self.state not in ("pending", "running"):
            return
        self._cancel_event.set()
        if self._on_cancel is not None:
            try:
                self._on_cancel()
            except Exception:  # the hook is best effort; the task still sees the flag
                log.exception("cancel hook of task %s failed", self.name)

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the work to end (for shutdown and tests, never from a slot)."""
        if not self._started:
            return True
        return self._done.wait(timeout)

    def _run(self) -> None:
        self.started.emit()
        try:
            kwargs = dict(self.kwargs)
            if self.with_control:
                kwargs["control"] = TaskControl(self)
            outcome = self.fn(*self.args, **kwargs)
            if inspect.isgenerator(outcome):
                outcome = self._drive(outcome)
            if self._cancel_event.is_set():
                self.state = "cancelled"
                self.cancelled.emit()
            else:
                self.result, self.state = outcome, "done"
                self.returned.emit(outcome)
        except BaseException as exc:  # noqa: BLE001 - every failure must reach the user
            if isinstance(exc, Cancelled) and (self._cancel_event.is_set()
                                               or isinstance(exc, TaskCancelled)):
                self.state = "cancelled"
                self.cancelled.emit()
            else:
                self.error, self.state = exc, "failed"
                self.errored.emit(exc, traceback.format_exc())
        finally:
            self._done.set()
            self.finished.emit()

    def _drive(self, generator) -> Any:
        try:
            while True:
                if self._cancel_event.is_set():
                    generator.close()
                    return None
                value = next(generator)
                if isinstance(value, TaskProgress):
                    self.progress.emit(-1.0 if value.fraction is None else value.fraction,
                                       value.message)
                else:
                    self.yielded.emit(value)
        except StopIteration as stop:
            return stop.value


class TaskManager(QObject):
    """Starts tasks on a bounded pool, keeps the list the task panel shows, reports failures.

    ``task_failed`` carries (task, exception, traceback) for the notification channel.
    """

    task_added = Signal(object)
    task_finished = Signal(object)
    task_failed = Signal(object, object, str)
    idle = Signal()                      # no task is running any more

    def __init__(self, parent: QObject | None = None, *, workers: int = POOL_WORKERS):
        super().__init__(parent)
        self.tasks: list[Task] = []
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="task-worker")

    @property
    def active(self) -> list[Task]:
        return [t for t in self.tasks if t.state in ("pending", "running")]

    def submit(self, fn: Callable[..., Any], *, args: tuple = (), kwargs: dict | None = None,
               name: str = "", with_control: bool = False, cancellable: bool = True,
               on_cancel: Callable[[], None] | None = None,
               pause_hooks: tuple[Callable[[], None], Callable[[], None]] | None = None,
               on_return: Callable[[Any], None] | None = None,
               on_yield: Callable[[Any], None] | None = None,
               on_error: Callable[[BaseException, str], None] | None = None,
               on_progress: Callable[[float, str], None] | None = None,
               on_cancelled: Callable[[], None] | None = None,
               report_errors: bool = True, start: bool = True) -> Task:
        """Run ``fn(*args, **kwargs)`` in the background; callbacks run on the GUI thread.

        ``with_control=True`` adds ``control=TaskControl`` to the call. With ``start=False`` the
        task is registered but not started: connect to its signals, then call ``task.start()``
        (signals emitted before a connection are not replayed). Errors also go to
        ``task_failed`` (the notification panel) unless ``report_errors`` is false.
        """
        task = Task(fn, args, kwargs, name=name, with_control=with_control,
                    cancellable=cancellable, on_cancel=on_cancel, pause_hooks=pause_hooks,
                    pool=self._pool, parent=self)
        if on_return is not None:
            task.returned.connect(on_return)
        if on_yield is not None:
            task.yielded.connect(on_yield)
        if on_progress is not None:
            task.progress.connect(on_progress)
        if on_error is not None:
            task.errored.connect(on_error)
        if on_cancelled is not None:
            task.cancelled.connect(on_cancelled)
        if report_errors:
            task.errored.connect(lambda exc, tb, t=task: self.task_failed.emit(t, exc, tb))
        task.finished.connect(lambda t=task: self._on_finished(t))
        self.tasks.append(task)
        self.task_added.emit(task)
        if start:
            task.start()
        return task

    def _on_finished(self, task: Task) -> None:
        self.task_finished.emit(task)
        if not self.active:
            self.idle.emit()

    def forget_finished(self, keep: int = 20) -> None:
        """Drop old finished tasks from the list, keeping the last ``keep``."""
        finished = [t for t in self.tasks if t.state not in ("pending", "running")]
        for task in finished[:-keep] if keep else finished:
            self.tasks.remove(task)
            task.deleteLater()

    def shutdown(self, timeout_s: float = 10.0) -> bool:
        """Cancel every running task, wait for them and stop the pool; True when all ended."""
        for task in self.active:
            task.cancel()
        ok = True
        for task in list(self.tasks):
            ok &= task.join(timeout_s)
        if ok:
            self._pool.shutdown(wait=True)
        else:
            self._pool.shutdown(wait=False, cancel_futures=True)
        return ok
