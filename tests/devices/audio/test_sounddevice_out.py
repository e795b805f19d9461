"""sounddevice audio output: the error paths of a machine without PortAudio or without a device."""
from __future__ import annotations

import ctypes.util
import subprocess
import sys

import pytest

from devices.audio.sounddevice_out import SoundDeviceAudioOut, describe_devices, output_device
from devices.errors import DeviceNotConnected


def output_devices() -> list[dict]:
    import sounddevice
    return [d for d in sounddevice.query_devices() if d["max_output_channels"] > 0]


def test_output_device_maps_default_indices_and_names():
    assert output_device("default") is None and output_device("") is None
    assert output_device("3") == 3
    assert output_device("USB Audio") == "USB Audio"


def test_importing_the_plugin_does_not_load_portaudio():
    code = ("import sys, devices.audio.sounddevice_out as m; m.SoundDeviceAudioOut('default'); "
            "print('sounddevice' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True, timeout=60)
    assert result.stdout.strip() == "False"


def test_without_an_output_device_connect_says_what_sounddevice_reports():
    import sounddevice
    devices = sounddevice.query_devices()
    outputs = output_devices()
    device = SoundDeviceAudioOut("default", samplerate=48000)
    if outputs:     # a machine with a sound card: the real stream must run instead
        with device:
            assert device.self_test()["render_calls"] >= 4
        return
    with pytest.raises(DeviceNotConnected, match="no audio output device") as caught:
        device.connect()
    assert describe_devices(devices) in str(caught.value)
    assert "port default" in str(caught.value)
    assert not device.connected


def test_a_missing_portaudio_library_becomes_device_not_connected(monkeypatch):
    # What a machine without libportaudio2 looks like to sounddevice: find_library finds
    # nothing, and sounddevice's own import raises OSError('PortAudio library not found').
    monkeypatch.delitem(sys.modules, "sounddevice", raising=False)
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    device = SoundDeviceAudioOut("default")
    with pytest.raises(DeviceNotConnected, match="install libportaudio2") as caught:
        device.connect()
    assert caught.value.reply == "PortAudio library not found"
    assert "sounddevice" not in sys.modules


def test_a_missing_sounddevice_package_becomes_device_not_connected(monkeypatch):
    monkeypatch.setitem(sys.modules, "sounddevice", None)   # import raises ImportError
    with pytest.raises(DeviceNotConnected, match="pip install sounddevice"):
        SoundDeviceAudioOut("default").connect()


def test_bad_settings_are_rejected():
    with pytest.raises(ValueError, match="unknown setting"):
        SoundDeviceAudioOut("default", rate=44100)
    with pytest.raises(ValueError, match="samplerate"):
        SoundDeviceAudioOut("default", samplerate=0)
