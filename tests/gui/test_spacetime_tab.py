"""Space-time tab: a sweep runs off the GUI thread into a session and its frames are shown."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from devices.profile import parse_profile
from devices.workflows.spacetime import SpaceTimeState
from processing.io.session import open_session


@pytest.fixture
def small_studio(make_studio, small_rig_profile):
    return make_studio(profile=small_rig_profile(160, 120), tab=1)


def spacetime_tab(window):
    from widgets.spacetime.tab import SpaceTimeTab
    return window.findChild(SpaceTimeTab)


def mount(qtbot, tab, shape: str, size_mm: float, mode: str = "surface") -> None:
    box = tab.object_box
    box.object_combo.setCurrentText(shape)
    box.mode_combo.setCurrentText(mode)
    box.size_spin.setValue(size_mm)
    box.mount_button.click()
    qtbot.waitUntil(lambda: box.object_status.text().startswith("mounted"), timeout=20000)


def test_a_sweep_records_a_session_and_the_view_shows_its_frames(qtbot, small_studio):
    tab = spacetime_tab(small_studio)
    box = tab.sweep_box
    box.sheets_spin.setValue(12)
    job = tab.start_sweep()
    assert not box.start_button.isEnabled() and box.stop_button.isEnabled()
    with qtbot.waitSignal(job.finished, timeout=60000):
        pass
    qtbot.waitUntil(lambda: tab.model.state is SpaceTimeState.READY, timeout=10000)
    qtbot.waitUntil(lambda: tab.view.shown_index == 11, timeout=5000)
    assert box.start_button.isEnabled() and not box.stop_button.isEnabled()
    shown = tab.view.image_item.image
    assert shown.shape == (120, 160)
    reader = open_session(tab.model.sweep.session)
    assert reader.complete and reader.frames_written == 12
    np.testing.assert_array_equal(reader.read_frame(11), shown)
    assert reader.plan["scene"]["object"] == "sphere"
    assert box.session_label.text() == f"recording into {reader.path} — completed"


def test_mounting_an_object_changes_the_rig_scene(qtbot, small_studio):
    tab = spacetime_tab(small_studio)
    mount(qtbot, tab, "goblet", 30.0, "volume")
    setup = tab.context.studio.virtual_rig.setup()
    assert (setup.object, setup.mode, setup.size_mm) == ("goblet", "volume", 30.0)


def test_live_view_streams_frames_and_stops(qtbot, small_studio):
    tab = spacetime_tab(small_studio)
    tab.sweep_box.live_button.setChecked(True)
    qtbot.waitUntil(lambda: tab.view.shown_index >= 3, timeout=30000)
    tab.sweep_box.live_button.setChecked(False)
    camera = small_studio.context.devices.manager.device("camera")
    qtbot.waitUntil(lambda: not camera.streaming, timeout=5000)


def test_a_sweep_stops_the_live_view_and_pops_its_button_up(qtbot, small_studio):
    tab = spacetime_tab(small_studio)
    button = tab.sweep_box.live_button
    button.setChecked(True)
    qtbot.waitUntil(lambda: tab.view.shown_index >= 1, timeout=30000)
    tab.sweep_box.sheets_spin.setValue(4)
    job = tab.start_sweep()
    assert not button.isChecked() and not button.isEnabled()
    with qtbot.waitSignal(job.finished, timeout=60000):
        pass
    qtbot.waitUntil(lambda: tab.model.state is SpaceTimeState.READY, timeout=10000)
    assert button.isEnabled() and not button.isChecked()
    assert tab.context.studio.streams.live_owner() is None


def test_a_gui_sweep_stores_the_mounted_object_so_resume_rebuilds_it(qtbot, small_studio):
    tab = spacetime_tab(small_studio)
    mount(qtbot, tab, "cylinder", 25.0)
    tab.sweep_box.sheets_spin.setValue(4)
    job = tab.start_sweep()
    with qtbot.waitSignal(job.finished, timeout=60000):
        pass
    folder = tab.model.sweep.session
    assert folder.parent == Path(os.environ["LTSTUDIO_SESSIONS_DIR"])
    assert folder.name.startswith("sweep-")
    reader = open_session(folder)
    camera = parse_profile(reader.attributes["profile"]).roles["camera"]
    assert (camera.settings["object"], camera.settings["size_mm"]) == ("cylinder", 25.0)
    assert camera.settings["width"] == 160
