"""Audio output through PortAudio (python-sounddevice), fed by a render callback.

``sounddevice`` is imported in `SoundDeviceAudioOut.connect`, not at module import, so that the
plugin stays listed (and explains itself) on a machine without the PortAudio library.
"""
from __future__ import annotations

import importlib
import logging
import threading
from typing import Any

import numpy as np

from devices.audio.base import AudioOutBase
from devices.base import BaseDevice
from devices.errors import DeviceError, DeviceNotConnected
from devices.protocols import RenderCallback

log = logging.getLogger(__name__)

PORTAUDIO_HINT = ("PortAudio library not found — install libportaudio2 "
                  "(Debian/Ubuntu: sudo apt install libportaudio2)")


def output_device(url: str) -> int | str | None:
    """sounddevice's ``device`` argument for ``url``: None for "default"/"", an index, or a name."""
    text = url.strip()
    if text in ("", "default"):
        return None
    return int(text) if text.isdigit() else text


def import_sounddevice(url: str):
    """Import sounddevice, turning a missing PortAudio or package into `DeviceNotConnected`."""
    try:
        return importlib.import_module("sounddevice")
    except OSError as exc:  # sounddevice raises OSError when libportaudio cannot be loaded
        raise DeviceNotConnected(f"sounddevice-audio: {PORTAUDIO_HINT}", port=url,
                                 reply=str(exc)) from None
    except ImportError as exc:
        raise DeviceNotConnected("sounddevice-audio: the python package sounddevice is not "
                                 "installed (pip install sounddevice)", port=url,
                                 reply=str(exc)) from None


def describe_devices(devices: Any) -> str:
    """One line per device sounddevice reports, or a note that it reports none."""
    lines = [f"#{d['index']} {d['name']!r} (out {d['max_output_channels']}, "
             f"in {d['max_input_channels']})" for d in devices]
    return "; ".join(lines) if lines else "sounddevice reports no audio devices at all"


def list_output_devices() -> tuple[list[tuple[int, str]], str | None]:
    """Output devices sounddevice reports as (index, name), and a one-line reason when none.

    Never raises: a missing PortAudio library, a missing package or an empty device list all
    become the reason (for the Wave-synthesis tab's status line).
    """
    try:
        sd = import_sounddevice("default")
        devices = sd.query_devices()
    except DeviceNotConnected as exc:
        return [], exc.message.removeprefix("sounddevice-audio: ")
    except Exception as exc:  # PortAudioError and friends: report, do not crash the GUI
        return [], f"PortAudio cannot list devices ({exc})"
    outputs = [(int(d["index"]), str(d["name"])) for d in devices
               if d["max_output_channels"] >= 2]
    if not outputs:
        return [], f"no stereo audio output device ({describe_devices(devices)})"
    return outputs, None


class SoundDeviceAudioOut(AudioOutBase, BaseDevice):
    """PortAudio output stream whose callback calls ``render(out)`` for each block.

    ``url`` names the output device: ``"default"``, an index or a (part of a) device name.
    Settings: ``samplerate`` (default 48000), ``channels`` (default 2), ``latency``
    (sounddevice's ``"low"``/``"high"`` or seconds; default ``"low"``), ``actuator`` (the
    actuator profile the card drives, a key or a .toml file, for the Wave-synthesis tab).
    """

    plugin_name = "sounddevice-audio"
    known_settings = frozenset({"samplerate", "channels", "latency", "actuator"})

    def __init__(self, url: str = "default", **settings: Any):
        super().__init__(url, **settings)
        self._latency = settings.get("latency", "low")
        self._sd: Any = None
        self._device: int | str | None = None
        self._stream: Any = None
        self._underflows = 0
        self._lock = threading.Lock()

    def _open(self) -> None:
        sd = import_sounddevice(self.url)
        try:
            devices = sd.query_devices()
        except sd.PortAudioError as exc:
            raise DeviceNotConnected(f"sounddevice-audio: PortAudio cannot list devices ({exc})",
                                     port=self.url) from None
        if not any(d["max_output_channels"] > 0 for d in devices):
            raise DeviceNotConnected(f"sounddevice-audio: no audio output device; "
                                     f"{describe_devices(devices)}", port=self.url)
        device = output_device(self.url)
        try:
            sd.check_output_settings(device=device, channels=self._channels,
                                     dtype="float32", samplerate=self._samplerate)
        except (ValueError, sd.PortAudioError) as exc:
            raise DeviceNotConnected(f"sounddevice-audio: output device {self.url!r} cannot play "
                                     f"{self._channels} ch at {self._samplerate} Hz ({exc}); "
                                     f"devices: {describe_devices(devices)}",
                                     port=self.url) from None
        self._sd, self._device = sd, device

    def _close(self) -> None:
        self.stop()
        self._sd = None

    @property
    def running(self) -> bool:
        return self._stream is not None and self._stream.active

    def start(self, render: RenderCallback, blocksize: int = 256) -> None:
        """Open and start the output stream; ``render(out)`` fills each block in place."""
        self._require_connected("start")
        if self._stream is not None:
            raise RuntimeError("sounddevice-audio is already running; call stop() first")
        sd = self._sd

        def callback(outdata: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
            if status.output_underflow:
                self._underflows += 1
            outdata.fill(0.0)
            try:
                render(outdata)
            except Exception:  # an exception in the PortAudio thread would be lost
                log.exception("sounddevice-audio: render callback failed; stream stopped")
                raise sd.CallbackAbort from None

        self._underflows = 0
        try:
            stream = sd.OutputStream(samplerate=self._samplerate, blocksize=int(blocksize),
                                     device=self._device, channels=self._channels,
                                     dtype="float32", latency=self._latency, callback=callback)
            stream.start()
        except sd.PortAudioError as exc:
            raise DeviceError(f"sounddevice-audio: cannot start the output stream ({exc})",
                              port=self.url) from None
        with self._lock:
            self._stream = stream

    def stop(self) -> None:
        with self._lock:
            stream, self._stream = self._stream, None
        if stream is not None:
            stream.stop()
            stream.close()

    def identify(self) -> str:
        if self._sd is None:
            return f"sounddevice output {self.url!r} (not connected)"
        info = self._sd.query_devices(self._device, kind="output")
        return f"sounddevice output {info['name']!r} ({self._channels} ch, {self._samplerate} Hz)"

    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, "running": self.running,
                "underflows": self._underflows}
