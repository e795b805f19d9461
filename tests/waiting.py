"""Waiting for something to happen in tests without Qt (qtbot.waitUntil's counterpart).

Where the code under test offers a callback or an event, a test waits on that
(`threading.Event`); this is for state that can only be looked at, e.g. what an emulated
device has received, or where a worker thread is.
"""
from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable


def wait_until(condition: Callable[[], object], timeout_s: float = 10.0, *,
               what: str = "the condition") -> None:
    """Return as soon as ``condition()`` is true; fail the test naming ``what`` after
    ``timeout_s`` seconds."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen within {timeout_s:g} s")
        time.sleep(0.002)


def is_inside(thread: threading.Thread, function_name: str) -> bool:
    """Whether ``thread`` is executing ``function_name`` (anywhere on its stack) right now."""
    frame = sys._current_frames().get(thread.ident)
    while frame is not None:
        if frame.f_code.co_name == function_name:
            return True
        frame = frame.f_back
    return False
