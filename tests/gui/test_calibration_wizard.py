"""The scanner calibration wizard on the virtual rig: target → capture → fit → results → save,
judged against the rig's ground truth; and its one-line reasons for bad captures. (The
workflow's own tests, without Qt, are in tests/devices/workflows/test_calibration.py.)"""
from __future__ import annotations

import types

import numpy as np
import pytest

from devices.workflows.calibration import CalibrationState
from processing.calibration.calibration_file import load_calibration


@pytest.fixture
def rig_studio(make_studio, small_rig_profile):
    return make_studio(profile=small_rig_profile(320, 240), tab=0)


def calibration_tab(window):
    from widgets.calibration.tab import CalibrationTab
    return window.findChild(CalibrationTab)


def test_the_wizard_calibrates_the_virtual_rig_and_saves_a_calibration(qtbot, rig_studio,
                                                                       tmp_path):
    tab = calibration_tab(rig_studio)
    target = tab.target_page
    target.target_combo.setCurrentText("dots")
    target.mount_button.click()
    qtbot.waitUntil(lambda: "mounted" in tab.status.text(), timeout=10000)
    target.to_capture_button.click()
    assert tab.stack.currentIndex() == 1
    tab.capture_page.capture_button.click()
    assert tab.capture_page.cancel_button.isEnabled()
    qtbot.waitUntil(lambda: tab.model.report is not None or "c00000" in tab.status.text(),
                    timeout=120000)
    assert tab.stack.currentIndex() == 2, tab.status.text()
    assert "grid" in tab.capture_page.detection_label.text()
    assert len(tab.capture_page.grid_item.data) == 42            # the 7 × 6 dots drawn
    report = tab.model.report
    truth = report["ground_truth"]
    assert report["sheets"] >= 10
    assert truth["ray_error_mm"] <= 0.05
    assert truth["triangulation_error_mm"] <= 0.05
    assert truth["baseline"]["triangulation_error_mm"] >= 5 * truth["triangulation_error_mm"]
    assert "triangulation error" in tab.results_page.results_label.text()
    out = tmp_path / "calib.npz"
    results = tab.results_page
    results.path_edit.setText(str(out))
    with qtbot.waitSignal(tab.calibration_saved, timeout=20000):
        results.accept_button.click()
    saved = load_calibration(out, expected_resolution=(320, 240))
    np.testing.assert_array_equal(saved.rays.direction, tab.model.fit.calibration.rays.direction)
    assert saved.sheets.name == report["model"]
    assert tab.context.studio.calibration.path == out      # the studio's calibration now
    results.reject_button.click()
    assert tab.model.state is CalibrationState.SETUP


def test_a_target_that_is_not_mounted_is_reported_with_what_to_do(qtbot, rig_studio):
    tab = calibration_tab(rig_studio)          # the sphere is mounted, not the target
    tab.target_page.orientations_edit.setText("0,180")
    tab.target_page.sheets_spin.setValue(4)
    tab.stack.setCurrentIndex(1)
    with qtbot.waitSignal(tab.fit_failed, timeout=120000) as blocker:
        tab.capture_page.capture_button.click()
    message = blocker.args[0]
    assert "target not found" in message and "\n" not in message
    assert "c00000" in tab.status.text()
    panel = rig_studio.notification_panel       # errors reach the notification panel too
    qtbot.waitUntil(lambda: any("target not found" in panel.list.topLevelItem(i).text(2)
                                for i in range(panel.list.topLevelItemCount())), timeout=5000)


def test_a_single_orientation_is_refused_before_capturing(qtbot, rig_studio):
    tab = calibration_tab(rig_studio)
    tab.target_page.orientations_edit.setText("0")
    assert tab.start_capture() is None
    assert "at least two orientations" in tab.status.text()


def test_mounting_shows_the_live_grid_and_why_it_is_not_found(qtbot, rig_studio):
    tab = calibration_tab(rig_studio)
    tab.target_page.target_combo.setCurrentText("dots")
    with qtbot.waitSignal(tab.grid_shown, timeout=30000) as blocker:
        tab.mount_target()
    assert blocker.args[0] == "grid found: 42 points"          # the rig's 7 × 6 dots
    assert tab.live_grid_running and tab.stack.currentIndex() == 1
    assert len(tab.capture_page.grid_item.data) == 42
    index, frame = tab.model.live.get()
    assert not frame.meta.extra["laser_on"]                    # room light, laser off
    # the live image goes dark (light off): the status says why the grid is not found
    light = tab.context.devices.manager.device("light_selector")
    light.select(None)
    qtbot.waitUntil(lambda: "too dark" in tab.capture_page.detection_label.text(),
                    timeout=30000)
    assert len(tab.capture_page.grid_item.data) == 0
    # a result for an older source is dropped
    shown = tab.capture_page.detection_label.text()
    stale = types.SimpleNamespace(found=True, points=np.zeros((1, 1, 2)), reason="")
    tab.model.grid_result(stale, tab.model.source_generation - 1)
    qtbot.wait(50)
    assert tab.capture_page.detection_label.text() == shown
    tab.stop_live_grid()
    camera = tab.context.devices.manager.device("camera")
    qtbot.waitUntil(lambda: not camera.streaming, timeout=10000)


def test_an_interrupted_capture_resumes_and_the_calibration_validates_on_the_sphere(
        qtbot, rig_studio):
    from processing.io.session import open_session

    tab = calibration_tab(rig_studio)
    target, capture = tab.target_page, tab.capture_page
    target.target_combo.setCurrentText("dots")
    target.orientations_edit.setText("0,180")      # not what an earlier test left in the settings
    target.sheets_spin.setValue(12)
    target.auto_range_check.setChecked(True)
    tab.mount_target()
    qtbot.waitUntil(lambda: tab.live_grid_running, timeout=10000)
    stopped = []
    tab.capture_stopped.connect(stopped.append)
    capture.capture_button.click()
    run = tab.model.run
    # pause once the captures (after the probe's 34 frames) have stored 4 frames
    qtbot.waitUntil(lambda: run.latest_frame.get()[0] >= 37, timeout=90000)
    run.pause()
    qtbot.waitUntil(lambda: run.paused, timeout=5000)
    capture.cancel_button.click()
    qtbot.waitUntil(lambda: bool(stopped), timeout=20000)
    assert capture.resume_button.isEnabled()
    session = tab.model.session
    partial = open_session(session)
    assert not partial.complete and partial.frames_written >= 38
    frames_before = partial.frames_written
    with qtbot.waitSignal(tab.fit_done, timeout=120000):
        capture.resume_button.click()
    done = open_session(session)
    assert done.complete
    planned = 2 * (1 + 16) + 2 * (1 + target.sheets_spin.value())
    assert done.frames_written == planned          # nothing captured twice, nothing missing
    assert [r["frame"] for r in done.frame_records] == list(range(planned))
    assert frames_before < planned
    truth = tab.model.report["ground_truth"]
    assert truth["triangulation_error_mm"] <= 0.05
    tab.results_page.to_validation_button.click()
    assert tab.stack.currentIndex() == 3
    with qtbot.waitSignal(tab.validation_done, timeout=120000) as blocker:
        tab.validation_page.validate_button.click()
    report = blocker.args[0]
    assert report["true_radius_mm"] == 20.0
    assert abs(report["radius_error_mm"]) <= 0.1 and report["rms_mm"] <= 0.4
    assert "radius" in tab.validation_page.label.text()
    validation = open_session(report["session"])
    assert validation.path.name.startswith("validation-")      # in the sessions folder


def test_a_calibration_accepted_in_the_wizard_is_the_space_time_viewers(qtbot, rig_studio,
                                                                        tmp_path):
    """One owner of the current calibration: the wizard's accepted file reaches the viewer
    (which used to say "no calibration chosen"), and the viewer triangulates with it."""
    from widgets.spacetime.tab import SpaceTimeTab

    tab = calibration_tab(rig_studio)
    viewer = rig_studio.findChild(SpaceTimeTab)
    assert "no calibration" in viewer.session_box.calibration_label.text()
    tab.target_page.target_combo.setCurrentText("dots")
    tab.target_page.sheets_spin.setValue(8)
    tab.mount_target()
    qtbot.waitUntil(lambda: tab.live_grid_running, timeout=10000)
    with qtbot.waitSignal(tab.fit_done, timeout=180000):
        tab.capture_page.capture_button.click()
    out = tmp_path / "shared.npz"
    tab.results_page.path_edit.setText(str(out))
    with qtbot.waitSignal(tab.calibration_saved, timeout=20000):
        tab.results_page.accept_button.click()
    qtbot.waitUntil(lambda: "shared.npz" in viewer.session_box.calibration_label.text(),
                    timeout=10000)
    assert viewer.model.studio.calibration.path == out
    assert viewer.model.calibration_usable()          # no stack yet: nothing to mismatch
