"""The Space-time viewer: live stack and detection during a sweep, opened sessions, live
parameters, bad input, and the 3D view of triangulated points."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest
import tomli_w

from processing.calibration.calibration_file import ScannerCalibration, save_calibration
from processing.calibration.rays import RayField
from processing.calibration.sheets import SheetModel
from processing.io.session import SessionWriter, open_session
from processing.spacetime import detect_surface
from processing.spacetime.synthetic import iter_frames, true_depth
from resources import VIRTUAL_PROFILE

WIDTH, HEIGHT, FRAMES = 64, 48, 40


@pytest.fixture(autouse=True)
def fresh_settings():
    """Each test starts from the default detection parameters (settings are per session)."""
    from widgets.common.context import studio_settings
    settings = studio_settings()
    settings.clear()
    settings.sync()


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


def write_calibration(path, width=WIDTH, height=HEIGHT):
    """Orthographic rays from (0.1 u, 0.1 v, 0) along +z, planar sheets z = 0.5 t mm."""
    v, u = np.mgrid[0:height, 0:width].astype(float)
    origin = np.stack([0.1 * u, 0.1 * v, np.zeros_like(u)], axis=-1)
    direction = np.zeros_like(origin)
    direction[..., 2] = 1.0
    rays = RayField(origin, direction, np.zeros((height, width)),
                    np.full((height, width), 2, np.int64))
    sheets = SheetModel(np.array([[0, 0]]), np.array([[0.5, 0.0]]), "plane-t1")
    save_calibration(path, ScannerCalibration(rays, sheets,
                                              np.array([[-1.0, -1.0, -1.0], [50, 50, 50]]),
                                              {"target": "synthetic"}))
    return str(path)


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
    task = tab.open_session(str(folder), start=False)
    with qtbot.waitSignal(task.finished, timeout=30000):
        task.start()
    return task


def test_a_sweep_fills_the_stack_and_the_depth_map_live_and_matches_the_batch(qtbot,
                                                                               sweep_studio):
    from widgets.spacetime.tab import SpaceTimeTab
    tab = sweep_studio.findChild(SpaceTimeTab)
    tab.sheets_spin.setValue(48)
    history = []
    tab.refresh_timer.timeout.connect(lambda: history.append(
        (tab.views.shown_frames, tab.views.shown_points,
         None if tab.views.slice_image is None else tab.views.slice_image.shape[0])))
    plan = tab.start_sweep()
    with qtbot.waitSignal(plan.task.finished, timeout=90000):
        pass
    qtbot.waitUntil(lambda: tab._depth is not None, timeout=20000)
    tab.refresh(force=True)
    frames = [h[0] for h in history]
    points = [h[1] for h in history]
    rows = [h[2] for h in history if h[2] is not None]
    assert frames == sorted(frames) and rows == sorted(rows)      # grows, never shrinks
    assert len({f for f in frames if 0 < f < 48}) >= 2           # seen while frames arrived
    assert any(0 < p for p, f in zip(points, frames) if f < 48)   # points while sweeping
    assert tab.views.slice_image.shape == (48, 160)
    # the session holds every frame and the batch detection on them equals the live result
    folder = tab.session_label.text().split("recording into ")[1].split(" —")[0]
    reader = open_session(folder)
    stored = np.stack([reader.read_frame(i) for i in range(48)])
    np.testing.assert_array_equal(tab._stack.data, stored)
    batch = detect_surface(stored, tab.params_panel.params())
    np.testing.assert_array_equal(tab._depth, batch.depth)
    assert batch.points > 500 and tab.views.shown_points == batch.points
    assert f"{batch.points} surface points" in tab.status_label.text()


def test_an_opened_session_is_scrubbed_and_redetected_with_new_parameters(qtbot, tab,
                                                                           tmp_path):
    truth = write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    assert tab._stack.count == FRAMES
    finite = np.isfinite(tab._depth)
    assert finite.mean() > 0.3
    error = np.abs(tab._depth[finite] - truth[finite])                # true sub-frame depth
    assert np.median(error) < 0.1 and np.percentile(error, 95) < 0.3
    tab.t_slider.setValue(10)
    assert tab.current_t() == 10
    np.testing.assert_array_equal(tab.views.shown_frame, tab._stack.data[10])
    shown = tab.views.frame_item.image            # drawn as 8 bits: 0 … white level → 0 … 255
    white = tab.views._white
    expected = np.clip(np.rint(tab._stack.data[10] * (255.0 / white)), 0, 255)
    assert shown.dtype == np.uint8 and np.abs(shown - expected).max() <= 1
    # points drawn on the frame are those whose depth is within half a frame of t = 10
    near = finite & (np.abs(np.where(finite, tab._depth, -9) - 10) <= 0.5)
    assert len(tab.views.frame_points.data) == near.sum()
    tab.views.set_cursor(v=HEIGHT // 2)
    row = tab._depth[HEIGHT // 2]
    assert len(tab.views.slice_points.data) == np.isfinite(row).sum()
    # a parameter change re-detects in the background (debounced) and the overlay follows
    before = int(finite.sum())
    tab.params_panel.n_min.setValue(100000)
    qtbot.waitUntil(lambda: tab._depth is not None and not np.isfinite(tab._depth).any(),
                    timeout=20000)
    assert tab.views.shown_points == 0 and before > 0
    assert "no surface found" in tab.status_label.text()


def test_stale_redetections_are_cancelled_and_the_newest_wins(qtbot, tab, tmp_path):
    write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    first = tab.params_panel.params().with_changes(theta_t=-1e5)     # finds nothing
    tab.redetect(first)
    stale = tab._detect_task
    newest = tab.params_panel.params()
    tab.redetect(newest)
    qtbot.waitUntil(lambda: tab._detect_task is None, timeout=20000)
    assert stale.state in ("cancelled", "completed")
    np.testing.assert_array_equal(tab._depth, detect_surface(tab._stack.data, newest).depth)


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
        assert tab.views.shown_points == 0


def test_calibration_checks(qtbot, tab, tmp_path):
    write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    assert "no calibration chosen" in tab.calibration_label.text()
    tab.set_calibration(write_calibration(tmp_path / "other.npz", width=32, height=24))
    assert "32×24" in tab.calibration_label.text() and "64×48" in tab.calibration_label.text()
    (tmp_path / "junk.npz").write_bytes(b"not a calibration")
    tab.set_calibration(str(tmp_path / "junk.npz"))
    assert "calibration unusable" in tab.calibration_label.text()
    tab.set_calibration(write_calibration(tmp_path / "good.npz"))
    assert tab.calibration_label.text() == "calibration good.npz"


def test_triangulated_points_are_the_true_surface(qtbot, tab, tmp_path):
    from widgets.spacetime.session_loader import triangulate_depth
    truth = write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    path = write_calibration(tmp_path / "good.npz")
    points = triangulate_depth(path, tab._depth, tab._sweep.sheets, 0.0)
    finite = np.isfinite(tab._depth)
    v, u = np.nonzero(finite)
    assert len(points) == finite.sum()
    np.testing.assert_allclose(points[:, 0], 0.1 * u, atol=1e-6)
    np.testing.assert_allclose(points[:, 1], 0.1 * v, atol=1e-6)
    np.testing.assert_allclose(points[:, 2], 0.5 * tab._depth[v, u], atol=1e-4)
    assert np.median(np.abs(points[:, 2] - 0.5 * truth[v, u])) < 0.05


@pytest.mark.xvfb
def test_the_3d_view_shows_the_triangulated_points(qtbot, tab, tmp_path):
    write_session(tmp_path / "s")
    open_and_wait(qtbot, tab, tmp_path / "s")
    tab.set_calibration(write_calibration(tmp_path / "good.npz"))
    tab.pages.setCurrentWidget(tab.view3d_page)
    qtbot.waitUntil(lambda: tab._points3d is not None, timeout=30000)
    assert len(tab._points3d) == np.isfinite(tab._depth).sum()
    assert tab.view3d.renderer.actors
    assert "triangulated points" in tab.view3d_label.text()


def test_during_a_sweep_the_display_slows_to_its_budget_of_the_gui_thread(tab):
    from widgets.spacetime.live_view import DISPLAY_BUDGET, DISPLAY_INTERVAL_MS, MAX_INTERVAL_MS
    tab._plan = object()                       # as while a sweep records
    try:
        for _ in range(20):
            tab._pace_display(0.030)           # 30 ms to draw the views
        expected = 1000 * 0.030 / DISPLAY_BUDGET
        assert abs(tab.refresh_timer.interval() - expected) < 5
        for _ in range(20):
            tab._pace_display(1.0)
        assert tab.refresh_timer.interval() == MAX_INTERVAL_MS
    finally:
        tab._plan = None
    tab._pace_display(0.030)                   # browsing a finished session: normal rate
    assert tab.refresh_timer.interval() == DISPLAY_INTERVAL_MS
