"""While a studio window is open, cycles are collected on the GUI thread only (gui_gc.py)."""
from __future__ import annotations

import gc
import threading


class Cycle:
    def __init__(self):
        self.me = self


def test_collection_runs_on_the_gui_thread_only_and_is_restored_after_the_window(qtbot,
                                                                                 make_studio):
    assert gc.isenabled()
    window = make_studio(connect=False)
    assert not gc.isenabled()
    threads: list[str] = []

    def record(phase, info):
        if phase == "start":
            threads.append(threading.current_thread().name)

    stop = threading.Event()

    def allocate_cycles():                 # what a worker does: would trigger automatic gc
        while not stop.is_set():
            for _ in range(5000):
                Cycle()
            stop.wait(0.005)

    worker = threading.Thread(target=allocate_cycles, name="allocating-worker")
    gc.callbacks.append(record)
    try:
        worker.start()
        qtbot.waitUntil(lambda: len(threads) >= 2, timeout=10000)   # the 1 s timer collects
    finally:
        stop.set()
        worker.join()
        gc.callbacks.remove(record)
    assert set(threads) == {threading.main_thread().name}, threads
    window.close()
    assert gc.isenabled()
