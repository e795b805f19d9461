"""Space-time tab: a sweep runs off the GUI thread into a session and its frames are shown."""
from __future__ import annotations


import numpy as np
import pytest

from processing.io.session import open_session


@pytest.fixture
def small_studio(make_studio, small_rig_profile):
    return make_studio(profile=small_rig_profile(160, 120), tab=1)


def spacetime_tab(window):
    from widgets.spacetime.tab import SpaceTimeTab
    return window.findChild(SpaceTimeTab)


def test_a_sweep_records_a_session_and_the_view_shows_its_frames(qtbot, small_studio):
    tab = spacetime_tab(small_studio)
    tab.sheets_spin.setValue(12)
    plan = tab.start_sweep()
    assert not tab.start_button.isEnabled() and tab.stop_button.isEnabled()
    with qtbot.waitSignal(plan.task.finished, timeout=60000):
        pass
    qtbot.waitUntil(lambda: tab.view.shown_index == 11, timeout=5000)
    assert tab.start_button.isEnabled()
    shown = tab.view.image_item.image
    assert shown.shape == (120, 160)
    folder = tab.session_label.text().split("recording into ")[1].split(" —")[0]
    reader = open_session(folder)
    assert reader.complete and reader.frames_written == 12
    np.testing.assert_array_equal(reader.read_frame(11), shown)
    assert reader.plan["scene"]["object"] == "sphere"


def test_mounting_an_object_changes_the_rig_scene(qtbot, small_studio):
    tab = spacetime_tab(small_studio)
    tab.object_combo.setCurrentText("goblet")
    tab.mode_combo.setCurrentText("volume")
    tab.size_spin.setValue(30.0)
    tab.mount_object()
    qtbot.waitUntil(lambda: tab.object_status.text().startswith("mounted"), timeout=20000)
    setup = tab._rig_scene().setup()
    assert (setup.object, setup.mode, setup.size_mm) == ("goblet", "volume", 30.0)


def test_live_view_streams_frames_and_stops(qtbot, small_studio):
    tab = spacetime_tab(small_studio)
    tab.live_button.setChecked(True)
    qtbot.waitUntil(lambda: tab.view.shown_index >= 3, timeout=30000)
    tab.live_button.setChecked(False)
    camera = small_studio.context.devices.manager.device("camera")
    qtbot.waitUntil(lambda: not camera.streaming, timeout=5000)


def test_a_gui_sweep_stores_the_mounted_object_so_resume_rebuilds_it(qtbot, small_studio):
    import os
    from pathlib import Path

    from devices.profile import parse_profile

    tab = spacetime_tab(small_studio)
    tab.object_combo.setCurrentText("cylinder")
    tab.size_spin.setValue(25.0)
    tab.mount_object()
    qtbot.waitUntil(lambda: tab.object_status.text().startswith("mounted"), timeout=20000)
    tab.sheets_spin.setValue(4)
    plan = tab.start_sweep()
    with qtbot.waitSignal(plan.task.finished, timeout=60000):
        pass
    folder = Path(tab.session_label.text().split("recording into ")[1].split(" —")[0])
    assert folder.parent == Path(os.environ["LTSTUDIO_SESSIONS_DIR"])
    assert folder.name.startswith("sweep-")
    reader = open_session(folder)
    camera = parse_profile(reader.attributes["profile"]).roles["camera"]
    assert (camera.settings["object"], camera.settings["size_mm"]) == ("cylinder", 25.0)
    assert camera.settings["width"] == 160
