"""The studio's compiled kernels, all at once: compile them into numba's cache (or load them
from it) — on a background thread when the studio starts, and once at set-up.

``python -m app.kernels`` is what ``scripts/setup-env`` runs after installing: numba caches a
kernel in the ``__pycache__`` folder beside its source the first time a process compiles it,
and on a fresh checkout every process of a first run — the studio, the test workers, the
command line's child processes started side by side — would otherwise compile the same
kernels at the same time (about 17 s of CPU each on this 2-core machine).
"""
from __future__ import annotations

import logging
import threading
import time

log = logging.getLogger(__name__)


def warm_up() -> dict[str, float]:
    """Compile or load the detector's median and candidate kernels, the triangulation's and
    the virtual rig's (sheet map, ray tracer, precomputation, frames, sensor); the seconds each
    took (0 for a part whose compiled path is off or unavailable)."""
    from processing.calibration import triangulation
    from processing.rig import render
    from processing.spacetime import median_jit

    seconds = {}
    for name, part in (("detection", median_jit.warm_up), ("triangulation", triangulation.warm_up),
                       ("virtual rig", render.warm_up)):
        started = time.perf_counter()
        part()
        seconds[name] = round(time.perf_counter() - started, 2)
    return seconds


def warm_up_in_background() -> threading.Thread:
    """`warm_up` on a daemon thread, so the studio starts at once and no detection (or first
    rendered frame) waits for a compile; a failed compile only costs speed and is logged."""
    def run():
        try:
            warm_up()
        except Exception:  # noqa: BLE001 - the numpy paths still work; say why
            log.exception("compiling the kernels failed; the numpy paths are used")

    thread = threading.Thread(target=run, name="kernel-warm-up", daemon=True)
    thread.start()
    return thread


if __name__ == "__main__":
    print("compiled kernels ready: " + ", ".join(f"{name} {s:.1f} s"
                                                 for name, s in warm_up().items()))
