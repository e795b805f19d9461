"""What the audio outputs share (`devices.audio.base`): the sample format, its check, the kind."""
from __future__ import annotations

import pytest

from devices.audio.sounddevice_out import SoundDeviceAudioOut
from devices.sim.audio import SimAudioOut


@pytest.mark.parametrize("cls", [SimAudioOut, SoundDeviceAudioOut])
def test_audio_outputs_share_the_sample_format_check(cls):
    out = cls(samplerate=44100, channels=1)
    assert (out.samplerate, out.channels, out.underflows, out.kind) == (44100, 1, 0, "audio_out")
    with pytest.raises(ValueError, match=f"{cls.plugin_name}: samplerate and channels"):
        cls(samplerate=0)
    with pytest.raises(ValueError, match="unknown setting"):
        cls(sample_rate=48000)
