"""The views say what their image waits for: after *Mount target* (or *Live view*, or a sweep
at a new angle) the virtual rig prepares the turntable angle's view (seconds at 320×240,
minutes at 640×480 on a loaded machine) before the first frame, and the view says so, with
progress, over the black image."""
from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest
import tomli_w

from devices.sim.scene import reset_scenes


@pytest.fixture
def fresh_rig_profile(small_rig_profile):
    """The small rig at 320×240 with a camera seed of its own: its scenes (and so their
    renderers) are new in this process, so a view is precomputed here, not found in the
    cache of an earlier test; the scene itself is new too (its turntable at 0°), and the one
    this test turns is not left to the next."""
    reset_scenes()

    def factory(seed: int) -> str:
        path = Path(small_rig_profile(320, 240))
        data = tomllib.loads(path.read_text())
        data["camera"]["seed"] = seed
        path.write_text(tomli_w.dumps(data))
        return str(path)

    yield factory
    reset_scenes()


def test_after_mount_target_the_capture_page_says_the_rig_prepares_the_view(
        qtbot, make_studio, fresh_rig_profile):
    from widgets.calibration.tab import CalibrationTab

    window = make_studio(profile=fresh_rig_profile(4711), tab=0)
    tab = window.findChild(CalibrationTab)
    view = tab.capture_page.view
    tab.target_page.target_combo.setCurrentText("dots")
    tab.mount_target()
    qtbot.waitUntil(lambda: "preparing" in view.waiting_text or view.shown_index >= 0,
                    timeout=60000)
    assert view.shown_index == -1, "the first frame came before the page said anything"
    text = view.waiting_text
    match = re.fullmatch(r"waiting for the camera: the virtual rig is preparing the 0° view "
                         r"\((\d+) %\)", text)
    assert match and 0 <= int(match.group(1)) <= 100, text
    assert tab.stack.currentIndex() == 1                      # on the capture page
    assert view.waiting_label.geometry().intersects(view._plot.viewport().rect())
    # the first frame comes: the text goes with the wait
    qtbot.waitUntil(lambda: view.shown_index >= 0, timeout=120000)
    qtbot.waitUntil(lambda: view.waiting_text == "", timeout=5000)
    tab.stop_live_grid()
    camera = tab.context.devices.manager.device("camera")
    qtbot.waitUntil(lambda: not camera.streaming, timeout=10000)


def test_the_space_time_tab_says_what_the_live_view_and_a_sweep_wait_for(
        qtbot, make_studio, fresh_rig_profile):
    from widgets.spacetime.tab import SpaceTimeTab

    window = make_studio(profile=fresh_rig_profile(4712), tab=1)
    tab = window.findChild(SpaceTimeTab)
    view = tab.view
    tab.pages.setCurrentWidget(view)                         # the Camera page
    tab.sweep_box.live_button.click()
    qtbot.waitUntil(lambda: "preparing" in view.waiting_text or view.shown_index > 0,
                    timeout=60000)
    assert view.shown_index <= 0, "the first live frame came before the view said anything"
    assert re.fullmatch(r"waiting for the camera: the virtual rig is preparing the 0° view "
                        r"\(\d+ %\)", view.waiting_text), view.waiting_text
    qtbot.waitUntil(lambda: view.shown_index > 0 and view.waiting_text == "", timeout=120000)
    # a sweep at an angle not prepared yet: the status line and the view say so
    tab.sweep_box.sheets_spin.setValue(4)
    tab.sweep_box.angle_spin.setValue(163.0)
    assert tab.start_sweep() is not None
    qtbot.waitUntil(lambda: "preparing the 163° view" in tab.status_label.text(),
                    timeout=60000)
    status = tab.status_label.text()
    assert re.fullmatch(r"step \d+ of \d+: capture.* — the virtual rig is preparing the 163° "
                        r"view \(\d+ %\)", status), status
    qtbot.waitUntil(lambda: tab.model.stack is not None and tab.model.stack.count == 4,
                    timeout=120000)
    qtbot.waitUntil(lambda: "preparing" not in tab.status_label.text()
                    and view.waiting_text == "", timeout=10000)
    assert math.isclose(tab.context.devices.manager.device("turntable").angle_rad,
                        math.radians(163.0), abs_tol=1e-6)
