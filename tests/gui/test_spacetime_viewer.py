"""The Space-time viewer tab: live stack and detection during a sweep, opened sessions scrubbed
with the t slider (views and Camera page), live parameters, bad and damaged input reported in
the tab and in the notification panel, the 3D view, and the camera shared with other tabs."""
from __future__ import annotations

import pickle
import tomllib

import numpy as np
import pytest
import tomli_w

from devices.workflows.spacetime import LiveView, SpaceTimeState
from processing.io.session import SessionWriter, open_session
from processing.spacetime import detect_surface
from processing.spacetime.synthetic import iter_frames, true_depth
from resources import VIRTUAL_PROFILE
from tests.calibrations import write_orthographic_calibration

WIDTH, HEIGHT, FRAMES = 64, 48, 40


@pytest.fixture
def sweep_studio(make_studio, tmp_path):
    data = tomllib.loads(VIRTUAL_PROFILE.read_text())
    data["camera"].update(width=160, height=120)
    data["sheet_projector"].update(sheet_count=48)     # the whole volume in 48 sheets
    data["turntable"].update(speed_deg_per_s=720.0)
    path = tmp_path / "small.toml"
    path.write_text(tomli_w.dumps(data))
    return make_studio(profile=str(path), tab=1)


@pytest.fixture
def tab(make_studio):
    from widgets.spacetime.tab import SpaceTimeTab
    return make_studio(connect=False, tab=1).findChild(SpaceTimeTab)


def errors(tab) -> list[str]:
    """The error notifications the studio has posted so far."""
    return [n.message for n in tab.context.notifier.history if n.level == "error"]


def write_calibration(path, width=WIDTH, height=HEIGHT):
    return str(write_orthographic_calibration(path, width, height))


def write_session(path, *, dark=False, frames=FRAMES):
    depth = true_depth((HEIGHT, WIDTH), FRAMES, kind="sphere")
    writer = SessionWriter.create(path, profile={}, plan={"name": "sweep", "params": {}},
                                  capacity=max(frames, 1))
    for t, frame in enumerate(iter_frames(depth, FRAMES, seed=3)):
        if t >= frames:
            break
        writer.append_frame(np.zeros_like(frame) if dark else frame, step_index=t,
                            metadata={"sheet": t, "angle_rad": 0.0, "laser_on": True})
    writer.finish(frames)
    writer.close()
    return depth


def open_and_wait(qtbot, tab, folder):
    job = tab.open_session(str(folder))
    qtbot.waitUntil(lambda: not job.running and tab.model.state is not SpaceTimeState.LOADING,
                    timeout=30000)
    return job


def choose_and_wait(qtbot, tab, path):
    job = tab.choose_calibration(path)
    qtbot.waitUntil(lambda: not job.running, timeout=10000)
    qtbot.wait(20)                     # the calibration's signal crosses to the GUI thread


def test_a_sweep_fills_the_stack_and_the_depth_map_live_and_matches_the_batch(qtbot,
                                                                               sweep_studio):
    from widgets.spacetime.tab import SpaceTimeTab
    tab = sweep_studio.findChild(SpaceTimeTab)
    model = tab.model
    tab.sweep_box.sheets_spin.setValue(48)
    history = []
    tab.refresh_timer.timeout.connect(lambda: history.append(
        (tab.views.shown_frames, tab.views.shown_points,
         None if tab.views.slice_image is None else tab.views.slice_image.shape[0])))
    job = tab.start_sweep()
    with qtbot.waitSignal(job.finished, timeout=90000):
        pass
    qtbot.waitUntil(lambda: model.state is SpaceTimeState.READY, timeout=20000)
    tab.refresh(force=True)
    frames = [h[0] for h in history]
    points = [h[1] for h in history]
    rows = [h[2] for h in history if h[2] is not None]
    assert frames == sorted(frames) and rows == sorted(rows)      # grows, never shrinks
    assert len({f for f in frames if 0 < f < 48}) >= 2           # seen while frames arrived
    assert any(0 < p for p, f in zip(points, frames) if f < 48)   # points while sweeping
    assert tab.views.slice_image.shape == (48, 160)
    # the session holds every frame and the batch detection on them equals the live result
    folder = tab.sweep_box.session_label.text().split("recording into ")[1].split(" —")[0]
    assert folder == str(model.sweep.session)
    stored = open_session(folder).read_frames(0, 48)
    np.testing.assert_array_equal(model.stack.data, stored)
    batch = detect_surface(stored, tab.params_panel.params())
    np.testing.assert_array_equal(model.depth, batch.depth)
    assert batch.points > 500 and tab.views.shown_points == batch.points
    assert f"{batch.points} surface points" in tab.status_label.text()
    assert errors(tab) == []


def test_an_opened_session_is_scrubbed_and_redetected_with_new_parameters(qtbot, tab,
                                                                           tmp_path):
    truth = write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    model = tab.model
    assert model.stack.count == FRAMES
    finite = np.isfinite(model.depth)
    assert finite.mean() > 0.3
    error = np.abs(model.depth[finite] - truth[finite])                # true sub-frame depth
    assert np.median(error) < 0.1 and np.percentile(error, 95) < 0.3
    tab.t_slider.setValue(10)
    assert tab.current_t() == 10
    np.testing.assert_array_equal(tab.views.shown_frame, model.stack.data[10])
    shown = tab.views.frame_item.image            # drawn as 8 bits: 0 … white level → 0 … 255
    white = tab.views._white
    expected = np.clip(np.rint(model.stack.data[10] * (255.0 / white)), 0, 255)
    assert shown.dtype == np.uint8 and np.abs(shown - expected).max() <= 1
    # points drawn on the frame are those whose depth is within half a frame of t = 10
    near = finite & (np.abs(np.where(finite, model.depth, -9) - 10) <= 0.5)
    assert len(tab.views.frame_points.data) == near.sum()
    tab.views.set_cursor(v=HEIGHT // 2)
    row = model.depth[HEIGHT // 2]
    assert len(tab.views.slice_points.data) == np.isfinite(row).sum()
    # a parameter change re-detects in the background (debounced) and the overlay follows
    before = int(finite.sum())
    tab.params_panel.n_min.setValue(100000)
    qtbot.waitUntil(lambda: model.state is SpaceTimeState.READY and not np.isfinite(
        model.depth).any(), timeout=20000)
    assert tab.views.shown_points == 0 and before > 0
    assert "no surface found" in tab.status_label.text()


def test_the_camera_page_shows_the_frame_at_the_t_cursor(qtbot, tab, tmp_path):
    write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    tab.pages.setCurrentWidget(tab.view)
    for t in (27, 5):
        tab.t_slider.setValue(t)
        qtbot.waitUntil(lambda: tab.view.shown_index == t, timeout=5000)
        np.testing.assert_array_equal(tab.view.image_item.image, tab.model.stack.data[t])
        assert tab.view.caption.text().startswith(f"frame {t}: 64×48, sheet {t}")
        assert tab.t_label.text() == f"t: {t} / {FRAMES - 1}"


@pytest.mark.parametrize("case", ["empty", "dark", "not_a_session"])
def test_bad_sessions_get_a_clear_message(qtbot, tab, tmp_path, case):
    folder = tmp_path / "s"
    if case == "empty":
        write_session(folder, frames=0)
    elif case == "dark":
        write_session(folder, dark=True)
    else:
        folder.mkdir()
    open_and_wait(qtbot, tab, folder)
    text = tab.status_label.text()
    expected = {"empty": "has no frames", "dark": "all dark", "not_a_session": str(folder)}[case]
    assert expected in text
    if case == "dark":
        assert tab.views.shown_points == 0 and errors(tab) == []
    else:
        assert errors(tab) == [text]                  # and in the notification panel, once


@pytest.mark.parametrize("damage", ["missing", "corrupt"])
def test_a_damaged_session_is_refused_and_the_previous_one_stays_on_screen(qtbot, tab,
                                                                            tmp_path, damage):
    write_session(tmp_path / "good")
    open_and_wait(qtbot, tab, tmp_path / "good")
    tab.t_slider.setValue(12)
    shown = tab.views.shown_frame.copy()
    label = tab.sweep_box.session_label.text()
    write_session(tmp_path / "bad")
    chunk = open_session(tmp_path / "bad").chunk_path(33)
    if damage == "missing":
        chunk.unlink()
    else:
        chunk.write_bytes(chunk.read_bytes()[:-7] + b"garbage")
    open_and_wait(qtbot, tab, tmp_path / "bad")
    (error,) = errors(tab)
    assert "frame 33" in error and str(tmp_path / "bad") in error
    assert tab.status_label.text() == error
    assert label == tab.sweep_box.session_label.text() and "good" in label
    assert tab.model.sweep.session == tmp_path / "good" and tab.current_t() == 12
    np.testing.assert_array_equal(tab.views.shown_frame, shown)


def test_calibration_checks(qtbot, tab, tmp_path):
    write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    label = tab.session_box.calibration_label
    assert "no calibration chosen" in label.text()
    choose_and_wait(qtbot, tab, write_calibration(tmp_path / "other.npz", width=32, height=24))
    assert "32×24" in label.text() and "64×48" in label.text()
    assert label.text() == tab.points_page.label.text()
    choose_and_wait(qtbot, tab, write_calibration(tmp_path / "good.npz"))
    assert label.text() == "calibration good.npz"
    assert tab.context.studio.calibration.name == "good.npz" and errors(tab) == []


@pytest.mark.parametrize("kind", ["truncated", "bit-flipped", "empty", "text", "pickled"])
def test_a_damaged_calibration_file_leaves_the_tab_as_it_was(qtbot, tab, tmp_path, kind):
    good = write_calibration(tmp_path / "good.npz")
    choose_and_wait(qtbot, tab, good)
    current = tab.context.studio.calibration
    data = (tmp_path / "good.npz").read_bytes()
    bad = tmp_path / "bad.npz"
    bad.write_bytes({"truncated": data[:len(data) // 3],
                     "bit-flipped": bytes(b ^ 0xFF if i % 500 == 250 else b
                                          for i, b in enumerate(data)),
                     "empty": b"", "text": b"not a calibration\nat all\n",
                     "pickled": pickle.dumps({"ray_origin": [1, 2, 3]})}[kind])
    choose_and_wait(qtbot, tab, str(bad))
    assert tab.context.studio.calibration is current              # the previous one stays
    (error,) = errors(tab)
    assert str(bad) in error and "\n" not in error
    label = tab.session_box.calibration_label.text()
    assert str(bad) in label and label.endswith("still using good.npz")


@pytest.mark.xvfb
def test_the_3d_view_shows_the_triangulated_points_built_off_the_gui_thread(qtbot, tab,
                                                                              tmp_path):
    write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    choose_and_wait(qtbot, tab, write_calibration(tmp_path / "good.npz"))
    tab.pages.setCurrentWidget(tab.points_page)
    qtbot.waitUntil(lambda: tab.points_page.drawn is not None, timeout=30000)
    assert tab.points_page.drawn is tab.model.points
    assert len(tab.model.points) == np.isfinite(tab.model.depth).sum()
    assert tab.points_page.view3d.renderer.actors
    assert "triangulated points" in tab.points_page.label.text()
    names = {t.name: t.state for t in tab.context.tasks.tasks}    # both ran as tasks
    assert names["Triangulate surface points"] == names["Build 3D point cloud"] == "done"


def test_during_a_sweep_the_display_slows_to_its_budget_of_the_gui_thread():
    from widgets.spacetime.live_view import (DISPLAY_BUDGET, DISPLAY_INTERVAL_MS,
                                             MAX_INTERVAL_MS, DisplayPacer)
    pacer = DisplayPacer()
    for _ in range(20):
        interval = pacer.interval_ms(0.030, recording=True)        # 30 ms to draw the views
    assert abs(interval - 1000 * 0.030 / DISPLAY_BUDGET) < 5
    for _ in range(20):
        interval = pacer.interval_ms(1.0, recording=True)
    assert interval == MAX_INTERVAL_MS
    assert pacer.interval_ms(0.030, recording=False) == DISPLAY_INTERVAL_MS   # browsing


def test_live_view_takes_the_camera_from_the_calibration_tab_cleanly(qtbot, sweep_studio):
    """*Live view* while the calibration tab's live grid streams: the camera changes hands (no
    "already streaming"), the grid's view stops; when that tab takes it back, the button pops
    up and the status says who took the camera."""
    from widgets.calibration.tab import CalibrationTab
    from widgets.spacetime.tab import SpaceTimeTab
    tab = sweep_studio.findChild(SpaceTimeTab)
    calibration = sweep_studio.findChild(CalibrationTab).model
    context = tab.context
    streams = context.studio.streams
    assert calibration.start_live_grid()
    qtbot.waitUntil(lambda: calibration.live.get()[0] >= 2, timeout=20000)
    assert streams.live_owner() == "Scanner calibration"
    tab.sweep_box.live_button.setChecked(True)
    qtbot.waitUntil(lambda: tab.view.shown_index >= 3, timeout=20000)
    assert streams.live_owner() == tab.title and tab.model.live is LiveView.ON
    assert not calibration.live_running
    stopped_at = calibration.live.get()[0]
    qtbot.wait(200)
    assert calibration.live.get()[0] == stopped_at                # the grid's view stopped
    assert errors(tab) == []
    assert not any("already streaming" in n.message for n in context.notifier.history)
    assert calibration.start_live_grid()                          # the calibration tab again
    qtbot.waitUntil(lambda: not tab.sweep_box.live_button.isChecked(), timeout=20000)
    assert tab.model.live is LiveView.OFF
    assert "Scanner calibration took the camera" in tab.status_label.text()
    qtbot.waitUntil(lambda: calibration.live.get()[0] > stopped_at, timeout=20000)
    calibration.stop_live_grid()
    camera = context.devices.manager.device("camera")
    qtbot.waitUntil(lambda: not camera.streaming, timeout=5000)
    assert errors(tab) == []
