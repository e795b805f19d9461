"""Garbage collection on the GUI thread only, while a studio window is open.

Python's cyclic collector runs in whichever thread happens to allocate when a threshold is
crossed — in the studio often a worker (a task, zarr's I/O thread, a device loop). Collecting
a cycle that holds a Qt object from such a thread runs its C++ destructor there, and that can
deadlock against the GUI thread (seen as a test hanging in `gc` while zarr wrote a chunk). So
while a window is open the automatic collector is off and pyqtgraph's `GarbageCollector`
collects on a timer of the GUI thread instead; the last window to close switches the automatic
collector back on (tests run pure code in the same process afterwards).
"""
from __future__ import annotations

import gc
import threading

from pyqtgraph.util.garbage_collector import GarbageCollector

_lock = threading.Lock()
_users = 0
_was_enabled = True


class GuiThreadCollection:
    """Collect on the GUI thread every ``interval_s`` until `stop` (create on the GUI thread)."""

    def __init__(self, interval_s: float = 1.0):
        global _users, _was_enabled
        with _lock:
            if _users == 0:
                _was_enabled = gc.isenabled()
            _users += 1
        self._collector = GarbageCollector(interval=interval_s)   # disables automatic gc
        self._stopped = False

    def stop(self) -> None:
        """Stop collecting on the timer; the last one stopped restores automatic collection."""
        global _users
        if self._stopped:
            return
        self._stopped = True
        self._collector.timer.stop()
        with _lock:
            _users -= 1
            if _users == 0 and _was_enabled:
                gc.enable()
