"""Self-test shared by the audio outputs: play a few blocks of silence through the callback."""
from __future__ import annotations

import threading
from typing import Any

import numpy as np

from devices.errors import DeviceTimeout


def play_silence_test(device: Any, blocks: int = 4, blocksize: int = 256,
                      timeout_s: float = 2.0) -> dict[str, Any]:
    """Run ``device`` (an `AudioOut`) on silence for ``blocks`` blocks; report calls and underflows.

    Raises
    ------
    DeviceTimeout
        If the render callback was not called ``blocks`` times within ``timeout_s``.
    """
    called = threading.Event()
    calls = 0

    def render_silence(out: np.ndarray) -> None:
        nonlocal calls
        out.fill(0.0)
        calls += 1
        if calls >= blocks:
            called.set()

    device.start(render_silence, blocksize)
    try:
        if not called.wait(timeout_s):
            raise DeviceTimeout(f"{device.plugin_name}: render callback called {calls} times "
                                f"in {timeout_s} s, expected {blocks}", port=device.url)
    finally:
        device.stop()
    return {"render_calls": calls, "underflows": device.underflows}
