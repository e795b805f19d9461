"""The port through which workflow models run long work in the background.

A model never starts a thread itself: it hands a function to its `Jobs` with callbacks for the
result, an error, a cancel and progress; the callbacks are delivered on the model's own thread.
In the studio `widgets.common.jobs.TaskJobs` runs them as tasks of the task manager (with a
progress bar and a Cancel button in the task panel, errors in the notification panel);
headless and in tests `ThreadJobs` runs them on threads and delivers the callbacks when the
owner calls `ThreadJobs.process` (or `wait_idle`), like an event loop would.
"""
from __future__ import annotations

import enum
import queue
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from processing.cancellation import Cancelled


class JobState(enum.Enum):
    PENDING = "pending"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


class JobCancelled(Cancelled):
    """Raised by `JobControl.raise_if_cancelled` once the job was asked to stop."""


class JobControl(Protocol):
    """What a job function gets with ``with_control=True``."""

    @property
    def cancelled(self) -> bool: ...

    def raise_if_cancelled(self) -> None: ...

    def progress(self, fraction: float | None, message: str = "") -> None: ...


class Job(Protocol):
    name: str

    @property
    def running(self) -> bool: ...

    def cancel(self) -> None: ...


@dataclass(frozen=True)
class JobCallbacks:
    """Where a job's outcome goes (each on the owner's thread)."""

    on_done: Callable[[Any], None] | None = None
    on_error: Callable[[BaseException], None] | None = None
    on_cancelled: Callable[[], None] | None = None
    on_progress: Callable[[float | None, str], None] | None = None


class Jobs(Protocol):
    def submit(self, fn: Callable[..., Any], *, name: str, with_control: bool = False,
               on_done: Callable[[Any], None] | None = None,
               on_error: Callable[[BaseException], None] | None = None,
               on_cancelled: Callable[[], None] | None = None,
               on_progress: Callable[[float | None, str], None] | None = None,
               cancel_hook: Callable[[], None] | None = None,
               pause_hooks: tuple[Callable[[], None], Callable[[], None]] | None = None,
               report_errors: bool = True) -> Job:
        """Run ``fn()`` (``fn(control)`` with ``with_control``) in the background.

        ``report_errors``: an error also reaches the studio's notification panel (a model
        that shows the error itself still lets the panel list it).
        """
        ...


class JobControl:
    """What a function submitted ``with_control`` gets: ``cancelled``, `raise_if_cancelled`
    and `progress`.

    ``cancel`` is set when the work is asked to stop; `raise_if_cancelled` then raises
    ``error(name)``.
    """

    def __init__(self, name: str, cancel: threading.Event,
                 error: type[Cancelled] = JobCancelled):
        self._name, self._cancel_event, self._error = name, cancel, error

    @property
    def cancelled(self) -> bool:
        return self._cancel_event.is_set()

    def raise_if_cancelled(self) -> None:
        if self.cancelled:
            raise self._error(self._name)

    def progress(self, fraction: float | None, message: str = "") -> None:
        """Report ``fraction`` done (0…1, ``None``: busy) and what is being done."""
        raise NotImplementedError


class _ThreadControl(JobControl):
    def __init__(self, job: "ThreadJob"):
        super().__init__(job.name, job._cancel)
        self._job = job

    def progress(self, fraction: float | None, message: str = "") -> None:
        self._job.fraction, self._job.message = fraction, message
        if self._job.callbacks.on_progress is not None:
            self._job.owner._post(self._job.callbacks.on_progress, fraction, message)


class ThreadJob:
    """A job of `ThreadJobs`: its state, progress and error, and cancel."""

    def __init__(self, owner: "ThreadJobs", fn, name: str, with_control: bool,
                 callbacks: JobCallbacks, cancel_hook):
        self.owner, self.fn, self.name = owner, fn, name
        self.with_control, self.callbacks, self.cancel_hook = with_control, callbacks, cancel_hook
        self.state = JobState.PENDING
        self.fraction: float | None = None
        self.message = ""
        self.result: Any = None
        self.error: BaseException | None = None
        self.traceback = ""
        self._cancel = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"job-{name}", daemon=True)

    @property
    def running(self) -> bool:
        return self.state in (JobState.PENDING, JobState.RUNNING)

    def cancel(self) -> None:
        if not self.running:
            return
        self._cancel.set()
        if self.cancel_hook is not None:
            self.cancel_hook()

    def join(self, timeout: float | None = None) -> bool:
        return self._done.wait(timeout)

    def _run(self) -> None:
        self.state = JobState.RUNNING
        try:
            result = self.fn(_ThreadControl(self)) if self.with_control else self.fn()
        except BaseException as exc:  # noqa: BLE001 - delivered to the owner
            if isinstance(exc, Cancelled) and self._cancel.is_set() or isinstance(
                    exc, JobCancelled):
                self.state = JobState.CANCELLED
                self.owner._finish(self, self.callbacks.on_cancelled)
            else:
                self.error, self.traceback = exc, traceback.format_exc()
                self.state = JobState.FAILED
                self.owner._finish(self, self.callbacks.on_error, exc)
            return
        if self._cancel.is_set():
            self.state = JobState.CANCELLED
            self.owner._finish(self, self.callbacks.on_cancelled)
        else:
            self.result, self.state = result, JobState.DONE
            self.owner._finish(self, self.callbacks.on_done, result)


class ThreadJobs:
    """`Jobs` on plain threads; callbacks wait in a queue until the owner calls `process`.

    For headless use and tests: ``jobs.wait_idle()`` delivers callbacks until no job runs.
    """

    def __init__(self) -> None:
        self.jobs: list[ThreadJob] = []
        self._queue: queue.Queue = queue.Queue()
        self._lock = threading.Lock()

    def submit(self, fn, *, name: str, with_control: bool = False, on_done=None, on_error=None,
               on_cancelled=None, on_progress=None, cancel_hook=None, pause_hooks=None,
               report_errors: bool = True) -> ThreadJob:
        job = ThreadJob(self, fn, name, with_control,
                        JobCallbacks(on_done, on_error, on_cancelled, on_progress), cancel_hook)
        with self._lock:
            self.jobs.append(job)
        job._thread.start()
        return job

    @property
    def active(self) -> list[ThreadJob]:
        with self._lock:
            return [j for j in self.jobs if j.running or not j._done.is_set()]

    def _post(self, callback, *args) -> None:
        self._queue.put((callback, args))

    def _finish(self, job: ThreadJob, callback, *args) -> None:
        self._queue.put((self._mark_done, (job, callback, args)))

    @staticmethod
    def _mark_done(job: ThreadJob, callback, args) -> None:
        job._done.set()
        if callback is not None:
            callback(*args)

    def process(self, timeout_s: float = 0.0) -> int:
        """Deliver the callbacks queued so far (waiting up to ``timeout_s`` for the first)."""
        delivered = 0
        try:
            item = self._queue.get(timeout=timeout_s) if timeout_s > 0 else self._queue.get_nowait()
        except queue.Empty:
            return 0
        while True:
            callback, args = item
            callback(*args)
            delivered += 1
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return delivered

    def wait_idle(self, timeout_s: float = 60.0) -> None:
        """Deliver callbacks until no job is running (callbacks may submit new jobs)."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.process(0.01)
            if not self.active and self._queue.empty():
                return
            if time.monotonic() > deadline:
                names = ", ".join(j.name for j in self.active)
                raise TimeoutError(f"jobs still running after {timeout_s} s: {names}")

    def wait_until(self, condition: Callable[[], bool], timeout_s: float = 60.0) -> None:
        """Deliver callbacks until ``condition()`` holds."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            self.process(0.01)
            if time.monotonic() > deadline:
                raise TimeoutError(f"condition not met within {timeout_s} s")

    def shutdown(self, timeout_s: float = 10.0) -> bool:
        for job in list(self.jobs):
            job.cancel()
        ok = all(job._thread.join(timeout_s) is None and not job._thread.is_alive()
                 for job in list(self.jobs))
        self.process()
        return ok
