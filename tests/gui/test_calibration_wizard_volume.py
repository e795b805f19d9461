"""The calibration wizard's scan-mode choice (issue 13): the target page's mode drives the
model (the defaults of `ltstudio simulate calibration --mode`), a volume-mode run on the virtual
rig ends on a results page that names the mode, and the choice is kept with the tab's settings.
(The model's own volume tests, without Qt: tests/devices/workflows/test_calibration_volume.py.)"""
from __future__ import annotations

import pytest

from processing.calibration.calibration_file import load_calibration


def calibration_tab(window):
    from widgets.calibration.tab import CalibrationTab
    return window.findChild(CalibrationTab)


def test_the_mode_choice_drives_the_model_and_is_restored(qtbot, make_studio):
    first = calibration_tab(make_studio(connect=False))
    page, model = first.target_page, first.model
    assert page.mode_combo.currentText() == "surface" and page.exposure_spin.value() == 0.0
    page.mode_combo.setCurrentText("volume")
    assert (model.settings.mode, model.settings.orientations_deg, model.settings.exposure_s) \
        == ("volume", [340.0, 320.0, 160.0, 140.0], 0.02)
    assert page.orientations_edit.text() == "340,320,160,140"
    assert page.exposure_spin.value() == pytest.approx(20.0)
    # no virtual rig connected: a bench, the page says what to set up
    assert "side wall" in page.mode_label.text() and "index-matched" in page.mode_label.text()
    page.mode_combo.setCurrentText("surface")
    assert (model.settings.orientations_deg, model.settings.exposure_s) == ([0.0, 180.0], None)
    assert page.exposure_spin.text() == "the camera's" and "front wall" in page.mode_label.text()
    page.mode_combo.setCurrentText("volume")
    page.orientations_edit.setText("340,320,160")               # the user's own, kept
    page.exposure_spin.setValue(25.0)
    first.window().close()

    again = calibration_tab(make_studio(connect=False))
    page, settings = again.target_page, again.model.settings
    assert page.mode_combo.currentText() == "volume"
    assert page.orientations_edit.text() == "340,320,160"
    assert page.exposure_spin.value() == pytest.approx(25.0)
    assert (settings.mode, settings.orientations_deg, settings.exposure_s) == \
        ("volume", [340.0, 320.0, 160.0], pytest.approx(0.025))


def test_a_volume_mode_run_ends_on_results_that_name_the_mode(qtbot, make_studio,
                                                              small_rig_profile, tmp_path):
    """Mode → mount → capture → results at 160 × 120, 6 sheets per orientation."""
    tab = calibration_tab(make_studio(profile=small_rig_profile(160, 120), tab=0))
    page = tab.target_page
    assert "virtual rig" in page.mode_label.text()
    page.mode_combo.setCurrentText("volume")
    page.sheets_spin.setValue(6)
    page.mount_button.click()
    qtbot.waitUntil(lambda: "mounted" in tab.status.text(), timeout=30000)
    assert "volume mode" in tab.status.text()
    assert tab.context.studio.virtual_rig.setup().mode == "volume"
    assert page.mode_combo.isEnabled()                           # live, not busy
    tab.stack.setCurrentIndex(1)
    tab.capture_page.capture_button.click()
    assert not page.mode_combo.isEnabled()                       # busy: the mode stays
    qtbot.waitUntil(lambda: tab.model.report is not None or "c00000" in tab.status.text(),
                    timeout=150000)
    assert tab.stack.currentIndex() == 2, tab.status.text()
    results = tab.results_page
    assert results.title().startswith("3 · Results: a volume-mode calibration (projector "
                                      "through the side wall")
    text = results.results_label.text()
    assert "mode " not in text                  # named in the title, not repeated below
    assert "orientations_deg" not in text and tab.model.report["orientations_deg"] == \
        pytest.approx([340.0, 320.0, 160.0, 140.0])
    assert not results.to_validation_button.isEnabled()          # a surface check
    assert results.accept_button.isEnabled()
    out = tmp_path / "volume.npz"
    results.path_edit.setText(str(out))
    with qtbot.waitSignal(tab.calibration_saved, timeout=30000):
        results.accept_button.click()
    assert load_calibration(out).metadata["mode"] == "volume"
