"""Wave-synthesis tab: sliders drive the preview and the running simulated stream; no-PortAudio path."""
from __future__ import annotations

import numpy as np
import pytest

from app.tabs import TABS

WAVES = [i for i, spec in enumerate(TABS) if spec.key == "waves"][0]


def waves_tab(window):
    from widgets.waves.tab import WavesTab
    return window.findChild(WavesTab)


def test_alpha_sliders_move_preview_and_running_stream(make_studio, qtbot):
    window = make_studio(tab=WAVES)
    tab = waves_tab(window)
    qtbot.waitUntil(lambda: tab.preview is not None, timeout=20000)
    before = tab.preview.x.measured_variance
    with qtbot.waitSignal(tab.stream_changed, timeout=10000,
                          check_params_cb=lambda s: s == "playing"):
        tab.start_stream()
    audio = tab.stream_device
    qtbot.waitUntil(lambda: audio.frames_rendered > 48000 * 0.6, timeout=10000)
    rms_low = float(np.std(audio.recent_samples(24000)[:, 0]))
    with qtbot.waitSignal(tab.preview_ready, timeout=20000):
        tab.alpha_x.slider.setValue(tab.alpha_x.slider.value() + 500)    # α_x 0.10 → 0.15
    assert tab.alpha_x.value() == pytest.approx(0.15)
    qtbot.waitUntil(lambda: tab.preview.x.measured_variance > 2.0 * before, timeout=20000)
    assert tab.preview.x.measured_variance == pytest.approx(0.3 ** 2, rel=0.05)
    start = audio.frames_rendered
    qtbot.waitUntil(lambda: audio.frames_rendered - start > 36000, timeout=10000)
    rms_high = float(np.std(audio.recent_samples(24000)[:, 0]))
    assert rms_high == pytest.approx(1.5 * rms_low, rel=0.05)
    assert "underflows" in tab.stream_label.text()
    with qtbot.waitSignal(tab.stream_changed, timeout=10000,
                          check_params_cb=lambda s: s == "stopped"):
        tab.stop_stream()
    assert not audio.running


def test_missing_portaudio_says_so_in_one_line(make_studio, qtbot, monkeypatch):
    import devices.audio.sounddevice_out as sd_out
    from devices.errors import DeviceNotConnected

    def no_portaudio(url):
        raise DeviceNotConnected(f"sounddevice-audio: {sd_out.PORTAUDIO_HINT}", port=url)

    monkeypatch.setattr(sd_out, "import_sounddevice", no_portaudio)
    window = make_studio(tab=WAVES)
    tab = waves_tab(window)
    qtbot.waitUntil(lambda: tab.outputs_message is not None, timeout=10000)
    text = tab.output_message.text()
    assert "PortAudio library not found" in text and "simulated sink or WAV export" in text
    assert "\n" not in text
    assert [tab.output_combo.itemData(i) for i in range(tab.output_combo.count())] == ["sim"]


def test_wav_export_and_presets(make_studio, qtbot, tmp_path):
    window = make_studio(tab=WAVES)
    tab = waves_tab(window)
    tab.alpha_y.spin.setValue(0.07)
    tab.save_preset(tmp_path / "p.json")
    tab.alpha_y.spin.setValue(0.02)
    tab.load_preset(tmp_path / "p.json")
    assert tab.alpha_y.value() == pytest.approx(0.07)
    task = tab.export_wav(tmp_path / "out.wav", 0.5)
    qtbot.waitUntil(lambda: task.state == "done", timeout=10000)
    from scipy.io import wavfile
    rate, audio = wavfile.read(tmp_path / "out.wav")
    assert rate == 48000 and audio.shape == (24000, 2)
    (tmp_path / "bad.json").write_text('{"format": 1, "alpha_x": -1}')
    with pytest.raises(ValueError, match="alpha_x"):
        tab.load_preset(tmp_path / "bad.json")


def test_characterisation_writes_the_gain_table(make_studio, qtbot, tmp_path):
    from resources import resource_path
    from processing.waves.actuators import load_actuator

    window = make_studio(profile=resource_path("profiles", "ripple-tank.toml"), tab=WAVES)
    tab = waves_tab(window)
    tab.actuator_combo.setCurrentText("tank")
    tab.char_start.setValue(18.0)
    tab.char_stop.setValue(22.0)
    target = tmp_path / "tank.toml"
    plan_task = tab.start_characterisation(output=target, step_hz=2.0, settle_s=0.6)
    qtbot.waitUntil(lambda: target.exists(), timeout=30000)
    written = load_actuator(target)
    truth = written.simulation
    for f in (18.0, 20.0, 22.0):
        assert written.gain(f) == pytest.approx(float(truth.gain(f)), rel=0.04)
    assert written.gain_source.startswith("characterised")
    assert plan_task.task.state == "done"
