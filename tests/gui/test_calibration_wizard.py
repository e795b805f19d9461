"""The scanner calibration wizard on the virtual rig: target → capture → fit → results → save,
judged against the rig's ground truth; and its one-line reasons for bad captures."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest
import tomli_w

from processing.calibration.calibration_file import load_calibration
from resources import VIRTUAL_PROFILE


@pytest.fixture
def rig_studio(make_studio, tmp_path):
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=320, height=240)
    data["turntable"].update(speed_deg_per_s=720.0)
    path = tmp_path / "small.toml"
    path.write_text(tomli_w.dumps(data))
    return make_studio(profile=str(path), tab=0)


def calibration_tab(window):
    from widgets.calibration.tab import CalibrationTab
    return window.findChild(CalibrationTab)


def test_the_wizard_calibrates_the_virtual_rig_and_saves_a_calibration(qtbot, rig_studio,
                                                                       tmp_path):
    tab = calibration_tab(rig_studio)
    tab.target_combo.setCurrentText("dots")
    tab.mount_target()
    qtbot.waitUntil(lambda: "mounted" in tab.status.text(), timeout=10000)
    tab.to_capture_button.click()
    assert tab.stack.currentIndex() == 1
    tab.capture_button.click()
    qtbot.waitUntil(lambda: tab._report is not None or "c00000" in tab.status.text(),
                    timeout=120000)
    assert tab.stack.currentIndex() == 2, tab.status.text()
    assert "grid" in tab.detection_label.text()
    assert len(tab.grid_item.data) == 42            # the 7 × 6 dots drawn on the image
    report = tab._report
    truth = report["ground_truth"]
    assert report["sheets"] >= 10
    assert truth["ray_error_mm"] <= 0.05
    assert truth["triangulation_error_mm"] <= 0.05
    assert truth["baseline"]["triangulation_error_mm"] >= 5 * truth["triangulation_error_mm"]
    out = tmp_path / "calib.npz"
    tab.path_edit.setText(str(out))
    with qtbot.waitSignal(tab.calibration_saved, timeout=20000):
        tab.accept_button.click()
    saved = load_calibration(out, expected_resolution=(320, 240))
    np.testing.assert_array_equal(saved.rays.direction, tab._fit.calibration.rays.direction)
    assert saved.sheets.name == report["model"]
    tab.reject_button.click()
    assert tab.stack.currentIndex() == 1


def test_a_target_that_is_not_mounted_is_reported_with_what_to_do(qtbot, rig_studio):
    tab = calibration_tab(rig_studio)          # the sphere is mounted, not the target
    tab.orientations_edit.setText("0,180")
    tab.sheets_spin.setValue(4)
    tab.stack.setCurrentIndex(1)
    with qtbot.waitSignal(tab.fit_failed, timeout=120000) as blocker:
        tab.capture_button.click()
    message = blocker.args[0]
    assert "target not found" in message and "\n" not in message
    assert "c00000" in tab.status.text()


def test_a_single_orientation_is_refused_before_capturing(qtbot, rig_studio):
    tab = calibration_tab(rig_studio)
    tab.orientations_edit.setText("0")
    assert tab.start_capture() is None
    assert "at least two orientations" in tab.status.text()
