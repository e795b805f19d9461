"""The background-task mechanism: results, yields, progress, errors and cancel come back as signals."""
from __future__ import annotations

import threading
import time

import pytest

from widgets.common.tasks import TaskCancelled, TaskManager, TaskProgress


@pytest.fixture
def tasks(qtbot):
    manager = TaskManager()
    yield manager
    assert manager.shutdown(5.0)


def test_plain_function_returns_on_gui_thread(qtbot, tasks):
    seen = {}

    def work(a, b):
        seen["worker"] = threading.current_thread()
        return a + b

    def on_return(value):
        seen["value"] = value
        seen["receiver"] = threading.current_thread()

    task = tasks.submit(work, args=(2, 3), on_return=on_return, start=False)
    with qtbot.waitSignal(task.finished, timeout=5000):
        task.start()
    qtbot.waitUntil(lambda: "value" in seen)
    assert seen["value"] == 5 and task.state == "done" and task.result == 5
    assert seen["worker"] is not threading.main_thread()
    assert seen["receiver"] is threading.main_thread()


def test_generator_progress_and_yields(qtbot, tasks):
    progress, yielded = [], []

    def work():
        for i in range(4):
            yield TaskProgress((i + 1) / 4, f"step {i + 1}")
            yield i * 10
        return "finished"

    task = tasks.submit(work, on_progress=lambda f, m: progress.append((f, m)),
                        on_yield=yielded.append, start=False)
    with qtbot.waitSignal(task.returned, timeout=5000) as blocker:
        task.start()
    qtbot.waitUntil(lambda: len(yielded) == 4)
    assert blocker.args == ["finished"]
    assert yielded == [0, 10, 20, 30]
    assert progress[-1] == (1.0, "step 4") and len(progress) == 4
    assert task.fraction == 1.0 and task.message == "step 4"


def test_cancel_stops_a_generator_at_its_next_yield_and_runs_its_finally(qtbot, tasks):
    cleaned = threading.Event()
    steps = []

    def endless():
        try:
            while True:
                steps.append(1)
                time.sleep(0.01)                # a step of work
                yield TaskProgress(None, "working")
        finally:
            cleaned.set()

    task = tasks.submit(endless)
    qtbot.waitUntil(lambda: len(steps) >= 3, timeout=5000)
    with qtbot.waitSignal(task.cancelled, timeout=5000):
        task.cancel()
    assert cleaned.is_set()
    assert task.state == "cancelled"
    count = len(steps)
    time.sleep(0.05)                            # time passes: a cancelled task does no more steps
    assert len(steps) == count


def test_plain_function_with_control_sees_cancel(qtbot, tasks):
    started = threading.Event()

    def work(control):
        started.set()
        while True:
            control.raise_if_cancelled()
            time.sleep(0.005)                   # a step of work

    task = tasks.submit(work, with_control=True)
    assert started.wait(5)
    with qtbot.waitSignal(task.cancelled, timeout=5000):
        task.cancel()
    assert task.state == "cancelled"


def test_exception_reaches_errored_and_task_failed_with_traceback(qtbot, tasks):
    failures = []
    tasks.task_failed.connect(lambda task, exc, tb: failures.append((task, exc, tb)))

    def broken():
        raise ValueError("the parameter `exposure_s` must be positive, got -1")

    task = tasks.submit(broken, name="broken task", start=False)
    with qtbot.waitSignal(task.errored, timeout=5000) as blocker:
        task.start()
    exc, tb = blocker.args
    assert isinstance(exc, ValueError) and "exposure_s" in str(exc)
    assert "Traceback" in tb and "broken" in tb
    qtbot.waitUntil(lambda: len(failures) == 1)
    assert failures[0][0] is task and task.state == "failed"


def test_idle_signal_after_last_task(qtbot, tasks):
    gate = threading.Event()
    first = tasks.submit(gate.wait, args=(5,))
    second = tasks.submit(lambda: 1, start=False)
    with qtbot.waitSignal(second.finished, timeout=5000):
        second.start()
    assert tasks.active == [first]
    with qtbot.waitSignal(tasks.idle, timeout=5000):
        gate.set()
    assert tasks.active == []


def test_the_functions_own_arguments_never_clash_with_the_tasks_options(qtbot, tasks):
    """A function with parameters named like the options (name, start, control) is submitted
    with its own values; the control object only goes to a task that asks for it."""
    seen = {}

    def work(name, start, control="not a task control"):
        seen.update(name=name, start=start, control=control)
        return name

    task = tasks.submit(work, args=("sweep",), kwargs={"start": 7}, name="clash", start=False)
    with qtbot.waitSignal(task.finished, timeout=5000):
        task.start()
    assert seen == {"name": "sweep", "start": 7, "control": "not a task control"}
    assert task.name == "clash" and task.result == "sweep"


def test_tasks_run_on_a_bounded_pool(qtbot):
    manager = TaskManager(workers=2)
    gate = threading.Event()
    names = set()

    def work():
        names.add(threading.current_thread().name)
        gate.wait(5)

    blocked = [manager.submit(work) for _ in range(3)]
    qtbot.waitUntil(lambda: len(names) == 2, timeout=5000)
    time.sleep(0.05)                            # time passes: no third task may start meanwhile
    assert len(names) == 2, "a third worker started although the pool holds two"
    gate.set()
    qtbot.waitUntil(lambda: all(t.state == "done" for t in blocked), timeout=5000)
    assert all(name.startswith("task-worker") for name in names)
    assert manager.shutdown(5.0)


def test_any_cancellation_exception_ends_a_cancelled_task_as_cancelled(qtbot, tasks):
    """Cancellation is recognised by the Cancelled base class (devices, tasks, plans)."""
    from devices.errors import DeviceCancelled

    started, cancel_requested = threading.Event(), threading.Event()

    def work():
        started.set()
        assert cancel_requested.wait(5)         # the device sees the cancel, then raises
        raise DeviceCancelled("move cancelled", port="sim://rig")

    task = tasks.submit(work, start=False)
    with qtbot.waitSignal(task.finished, timeout=5000):
        task.start()
        assert started.wait(5)
        task.cancel()
        cancel_requested.set()
    assert task.state == "cancelled"

    def raises_task_cancelled():
        raise TaskCancelled("stopped")

    task = tasks.submit(raises_task_cancelled, start=False)
    with qtbot.waitSignal(task.finished, timeout=5000):
        task.start()
    assert task.state == "cancelled"
