"""What every audio output plugin shares: its sample format, its counters and its self-test.

`AudioOutBase` is a mixin for a `BaseDevice` audio output (the `AudioOut` role of
`devices.protocols`): it reads and checks the ``samplerate`` and ``channels`` settings, offers
``samplerate``, ``channels`` and ``underflows``, and a self-test that plays a few blocks of
silence through the device's own render path (`play_silence_test`).
"""
from __future__ import annotations

import threading
from collections.abc import Mapping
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


class AudioOutBase:
    """Mixin (before `BaseDevice`): the ``samplerate`` / ``channels`` settings (defaults 48000
    and 2), ``underflows`` and `self_test`; the device counts underflows in ``_underflows``."""

    plugin_name: str
    kind = "audio_out"
    _underflows: int = 0

    def __init__(self, url: str, **settings: Any):
        super().__init__(url, **settings)
        self._read_format(settings)

    def _read_format(self, settings: Mapping[str, Any]) -> None:
        self._samplerate = int(settings.get("samplerate", 48000))
        self._channels = int(settings.get("channels", 2))
        if self._samplerate < 1 or self._channels < 1:
            raise ValueError(f"{self.plugin_name}: samplerate and channels must be positive, "
                             f"got {self._samplerate!r} Hz, {self._channels!r} channels")

    @property
    def samplerate(self) -> int:
        return self._samplerate

    @property
    def channels(self) -> int:
        return self._channels

    @property
    def underflows(self) -> int:
        """Blocks the output needed before they were rendered, since the last start."""
        return self._underflows

    def self_test(self) -> dict[str, Any]:
        """Play a few blocks of silence and check the render callback was called."""
        return {"identify": self.identify(), **play_silence_test(self), "state": self.state()}
