"""Wave-synthesis tab: a view of its model — fields drive the preview and the running stream,
α/σ/ρ fields, the profile's actuator, presets, export, characterisation, errors in the
notification panel, and every control in view at the default window sizes."""
from __future__ import annotations

import re

import numpy as np
import pytest
from PySide6.QtWidgets import (QAbstractButton, QAbstractSpinBox, QComboBox, QLabel, QSlider,
                               QWidget)

from app.tabs import TABS
from devices.workflows.waves import CharacterisationState, RequestUnit, StreamState

WAVES = [i for i, spec in enumerate(TABS) if spec.key == "waves"][0]


def waves_tab(window):
    from widgets.waves.tab import WavesTab
    return window.findChild(WavesTab)


def errors(window):
    context = waves_tab(window).context
    return [n.message for n in context.notifier.history if n.level == "error"]


def test_fields_move_the_preview_and_the_running_stream(make_studio, qtbot):
    window = make_studio(tab=WAVES)
    tab = waves_tab(window)
    qtbot.waitUntil(lambda: tab.preview is not None, timeout=20000)
    before = tab.preview.x.measured_variance
    with qtbot.waitSignal(tab.stream_changed, timeout=10000,
                          check_params_cb=lambda s: s == "playing"):
        tab.start_button.click()
    assert tab.start_button.text() == "Stop"
    audio = tab.context.devices.manager.device("audio_out")
    qtbot.waitUntil(lambda: audio.frames_rendered > 48000 * 0.6, timeout=10000)
    rms_low = float(np.std(audio.recent_samples(24000)[:, 0]))
    with qtbot.waitSignal(tab.preview_ready, timeout=20000):
        tab.request_x.slider.setValue(tab.request_x.slider.value() + 500)    # α_x 0.10 → 0.15
    assert tab.model.request.alpha_x == pytest.approx(0.15)
    assert tab.request_x.value() == pytest.approx(0.15)
    qtbot.waitUntil(lambda: tab.preview.x.measured_variance > 2.0 * before, timeout=20000)
    assert tab.preview.x.measured_variance == pytest.approx(0.3 ** 2, rel=0.05)
    start = audio.frames_rendered
    qtbot.waitUntil(lambda: audio.frames_rendered - start > 36000, timeout=10000)
    rms_high = float(np.std(audio.recent_samples(24000)[:, 0]))
    assert rms_high == pytest.approx(1.5 * rms_low, rel=0.05)
    qtbot.waitUntil(lambda: re.fullmatch(r"playing \(running\), underflows: \d+",
                                         tab.stream_label.text()) is not None, timeout=5000)
    with qtbot.waitSignal(tab.stream_changed, timeout=10000,
                          check_params_cb=lambda s: s == "stopped"):
        tab.start_button.click()
    assert not audio.running and tab.start_button.text() == "Start"


def test_the_request_can_be_given_as_sigma_or_rho(make_studio, qtbot):
    window = make_studio(tab=WAVES)
    tab = waves_tab(window)
    tab.findChild(QAbstractButton, "unit-sigma").click()
    assert tab.model.request_unit is RequestUnit.SIGMA
    assert tab.request_x.value() == pytest.approx(0.2)           # σ = 2α of α_x = 0.10
    assert tab.axis_labels[0].text().startswith("σ_x")
    tab.request_y.spin.setValue(0.16)
    assert tab.model.request.alpha_y == pytest.approx(0.08)
    tab.findChild(QAbstractButton, "unit-rho").click()
    assert tab.request_y.value() == pytest.approx(0.16 / np.sqrt(10), abs=1e-4)  # ρ = σ/√(2n)
    tab.request_x.spin.setValue(0.05)
    assert tab.model.request.alpha_x == pytest.approx(0.05 * np.sqrt(10) / 2)
    assert "α = 0.0791" in tab.derived_label.text()
    tab.terms.setValue(3)                                         # α stays, ρ follows n
    qtbot.waitUntil(lambda: tab.model.plan.x.terms == 3, timeout=20000)
    assert tab.model.request.alpha_x == pytest.approx(0.05 * np.sqrt(10) / 2)
    assert tab.request_x.value() == pytest.approx(2 * tab.model.request.alpha_x / np.sqrt(6),
                                                  abs=1e-4)


def test_the_actuator_comes_from_the_profile(make_studio, qtbot):
    from resources import resource_path

    window = make_studio(profile=resource_path("profiles", "ripple-tank.toml"), tab=WAVES)
    tab = waves_tab(window)
    assert tab.actuator_combo.currentText() == "tank"
    assert (tab.char_start.value(), tab.char_stop.value()) == (15.0, 30.0)
    tab.actuator_combo.setCurrentText("small")                    # still the user's choice
    assert tab.model.actuator.key == "small" and tab.char_start.value() == 150.0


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
    assert [tab.output_combo.itemData(i) for i in range(tab.output_combo.count())] == ["profile"]
    assert tab.output_combo.itemText(0) == "Simulated sink (virtual ripple tank)"


def test_wav_export_presets_and_a_bad_preset_in_the_notifications(make_studio, qtbot, tmp_path):
    window = make_studio(tab=WAVES)
    tab = waves_tab(window)
    tab.request_y.spin.setValue(0.07)
    tab.model.save_preset(tmp_path / "p.json")
    tab.request_y.spin.setValue(0.02)
    assert tab.model.load_preset(tmp_path / "p.json")
    assert tab.request_y.value() == pytest.approx(0.07)
    task = tab.model.export_wav(tmp_path / "out.wav", 0.5)
    qtbot.waitUntil(lambda: task.state == "done", timeout=10000)
    from scipy.io import wavfile
    rate, audio = wavfile.read(tmp_path / "out.wav")
    assert rate == 48000 and audio.shape == (24000, 2)
    (tmp_path / "bad.json").write_text('{"format": 1, "alpha_x": -1}')
    assert not tab.model.load_preset(tmp_path / "bad.json")
    assert tab.request_y.value() == pytest.approx(0.07)           # the tab is left as it was
    [error] = errors(window)
    assert str(tmp_path / "bad.json") in error and "alpha_x" in error
    assert "alpha_x" in tab.status_label.text()


def test_characterise_writes_the_gain_table(make_studio, qtbot):
    from processing.waves.actuators import load_actuator
    from resources import resource_path

    window = make_studio(profile=resource_path("profiles", "ripple-tank.toml"), tab=WAVES)
    tab = waves_tab(window)
    tab.char_start.setValue(18.0)
    tab.char_stop.setValue(22.0)
    tab.char_button.click()
    assert tab.char_button.text() == "Cancel"
    qtbot.waitUntil(lambda: tab.model.characterisation_state in (
        CharacterisationState.DONE, CharacterisationState.FAILED), timeout=60000)
    assert tab.model.characterisation_state is CharacterisationState.DONE, errors(window)
    target = tab.model.characterisation_target()
    written = load_actuator(target)
    truth = written.simulation
    for f in (18.0, 19.0, 20.0, 21.0, 22.0):
        assert written.gain(f) == pytest.approx(float(truth.gain(f)), rel=0.04)
    assert tab.char_label.text() == f"G(f) written to {target}"
    assert tab.char_button.text() == "Characterise"
    infos = [n.message for n in tab.context.notifier.history if n.level == "info"]
    assert f"actuator gain table written to {target}" in infos


def test_a_failed_characterisation_reaches_the_notification_panel(make_studio, qtbot,
                                                                  small_rig_profile):
    window = make_studio(profile=small_rig_profile(160, 120), tab=WAVES)
    tab = waves_tab(window)                      # the FIRS rig's camera sees no laser spot
    tab.char_stop.setValue(tab.char_start.value())
    tab.char_button.click()
    qtbot.waitUntil(lambda: tab.model.characterisation_state is CharacterisationState.FAILED,
                    timeout=60000)
    [error] = errors(window)
    assert "camera geometry" in error and "ripple-tank.toml" in error
    assert tab.char_label.text() == "failed (see the notifications)"


@pytest.mark.parametrize("size", [(1400, 900), (1280, 800)])
def test_every_control_is_in_view_at_the_default_window_sizes(make_studio, qtbot, size):
    window = make_studio(tab=WAVES)
    window.resize(*size)
    tab = waves_tab(window)
    tab.model.set_alpha(0.2)               # the headroom verdict, its button and a warning show
    qtbot.waitUntil(lambda: not tab.context.tasks.active, timeout=20000)
    qtbot.waitUntil(lambda: window.size().toTuple() == size, timeout=5000)
    assert tab.achievable_button.isVisible() and tab.warning_label.text()
    kinds = (QAbstractButton, QComboBox, QAbstractSpinBox, QSlider, QLabel)
    shown = [w for w in tab.findChildren(QWidget) if isinstance(w, kinds) and w.isVisible()]
    for name in ("start_button", "default_button", "warning_label", "headroom_label",
                 "achievable_button", "char_button", "verdict_label", "output_message"):
        assert getattr(tab, name) in shown, name
    hidden = [w for w in shown if w.visibleRegion().boundingRect() != w.rect()]
    assert not hidden, [(type(w).__name__, w.objectName(), getattr(w, "text", str)())
                        for w in hidden]
    cut = [w for w in shown if isinstance(w, QLabel) and w.wordWrap()
           and w.heightForWidth(w.width()) > w.height()]
    assert not cut, [w.text() for w in cut]
    assert tab.model.stream_state is StreamState.STOPPED


def test_the_request_and_its_unit_are_restored_with_the_studio(make_studio, qtbot):
    first = waves_tab(make_studio(tab=WAVES, connect=False))
    first.model.set_alpha(0.123, 0.045)
    first.findChild(QAbstractButton, "unit-rho").click()
    first.window().close()
    second = waves_tab(make_studio(tab=WAVES, connect=False))
    assert second.model.request_unit is RequestUnit.RHO
    assert (second.model.request.alpha_x, second.model.request.alpha_y) == (0.123, 0.045)
    assert second.request_x.value() == pytest.approx(2 * 0.123 / np.sqrt(10), abs=1e-4)
    assert not errors(second.window())
