"""The wizard's capture page says what its image waits for: after *Mount target* the virtual
rig prepares the target's view (seconds at 320×240, minutes at 640×480 on a loaded machine)
before the first frame, and the page says so, with progress, over the black image."""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

import tomli_w


def test_after_mount_target_the_capture_page_says_the_rig_prepares_the_view(
        qtbot, make_studio, small_rig_profile):
    from widgets.calibration.tab import CalibrationTab

    # a camera seed of its own: the scene (and so its renderer) is new in this process, so
    # the view at 0° is precomputed here, not found in the cache of an earlier test
    path = Path(small_rig_profile(320, 240))
    data = tomllib.loads(path.read_text())
    data["camera"]["seed"] = 4711
    path.write_text(tomli_w.dumps(data))
    window = make_studio(profile=str(path), tab=0)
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
