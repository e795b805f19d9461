"""Simulated camera: frames, metadata, determinism, pattern that follows the scene, speed."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from devices.errors import DeviceNotConnected
from devices.sim.camera import SimCamera, black_level
from devices.sim.scene import get_scene

ROWS, COLS = 480, 640



@pytest.fixture
def camera():
    cam = SimCamera("sim://rig", width=COLS, height=ROWS)
    cam.connect()
    yield cam
    cam.close()


def test_snap_gives_a_12_bit_uint16_frame_with_metadata(camera):
    first, second = camera.snap(), camera.snap()
    assert first.image.shape == (ROWS, COLS) and first.image.dtype == np.uint16
    assert first.image.max() <= 4095
    assert (first.meta.frame_index, second.meta.frame_index) == (0, 1)
    assert second.meta.timestamp_s >= first.meta.timestamp_s
    assert first.meta.exposure_s == 0.01 and first.meta.roi is None
    assert first.meta.extra == {"sheet": 0.0, "turntable_angle_rad": 0.0, "laser_on": False,
                                "frame_seed": 0, "bit_depth": 12}


def test_14_bit_frames_use_the_14_bit_range():
    cam = SimCamera("sim://rig", bit_depth=14)
    with cam:
        get_scene("sim://rig").set_laser(True)
        image = cam.snap().image
    assert 4095 < image.max() <= 16383
    assert np.median(image) > black_level(14)


@pytest.mark.parametrize("settings, message", [
    ({"bit_depth": 10}, "bit_depth"), ({"width": 0}, "width"),
    ({"exposure_s": -1}, "exposure_s"), ({"roi": [600, 0, 100, 10]}, "roi"),
    ({"exposure": 0.1}, "unknown setting"), ({"fps": 0}, "fps")])
def test_bad_settings_are_rejected_naming_them(settings, message):
    with pytest.raises(ValueError, match=message):
        SimCamera("sim://rig", **settings)


def test_snap_needs_a_connection_and_a_sim_url():
    with pytest.raises(DeviceNotConnected):
        SimCamera("sim://rig").snap()
    with pytest.raises(DeviceNotConnected, match="/dev/video0"):
        SimCamera("/dev/video0").connect()


def test_same_scene_seed_and_frame_index_give_identical_frames():
    scene = get_scene("sim://rig")
    scene.set_laser(True)
    scene.set_sheet(77.0, 0.0)
    a, b = SimCamera("sim://rig", seed=5), SimCamera("sim://rig", seed=5)
    with a, b:
        frames_a = [a.snap().image for _ in range(3)]
        frames_b = [b.snap().image for _ in range(3)]
    for image_a, image_b in zip(frames_a, frames_b):
        np.testing.assert_array_equal(image_a, image_b)
    assert not np.array_equal(frames_a[0], frames_a[1])     # noise differs frame to frame


def test_set_frame_seed_reproduces_a_later_frame(camera):
    frames = [camera.snap() for _ in range(4)]
    camera.set_frame_seed(2)
    again = camera.snap()
    np.testing.assert_array_equal(again.image, frames[2].image)
    assert again.meta.frame_index == 4 and again.meta.extra["frame_seed"] == 2
    assert camera.snap().meta.extra["frame_seed"] == 3


def test_a_different_settings_seed_changes_the_noise():
    a, b = SimCamera("sim://rig", seed=1), SimCamera("sim://rig", seed=2)
    with a, b:
        assert not np.array_equal(a.snap().image, b.snap().image)


def expected_sheet_column(sheet: float, sheet_count: int, row: int) -> float:
    """The pattern's documented sheet stripe: 0.1 + 0.8 t / count across, curved by row."""
    return COLS * (0.1 + 0.8 * sheet / sheet_count + 0.08 * (row / ROWS - 0.5) ** 2)


@pytest.mark.parametrize("sheet", [0.0, 100.0, 255.0])
def test_the_sheet_stripe_follows_the_sheet_index_when_the_laser_is_on(camera, sheet):
    scene = get_scene("sim://rig")
    scene.set_sheet(sheet, 0.0)
    scene.set_laser(True)
    image = camera.snap().image.astype(float)
    for row in (0, 40, ROWS - 1):       # rows above and below the object
        assert np.argmax(image[row]) == pytest.approx(expected_sheet_column(sheet, 256, row), abs=1)
        assert image[row].max() > 2000
    scene.set_laser(False)
    dark = camera.snap().image
    assert dark[0].max() < 500


def dark_object_centre_column(image: np.ndarray) -> float:
    row = image[int(0.55 * ROWS)].astype(float)
    return float(np.mean(np.flatnonzero(row < black_level(12) + 30)))


@pytest.mark.parametrize("angle", [0.0, math.pi / 2, -math.pi / 3])
def test_the_dark_object_moves_with_the_turntable(camera, angle):
    scene = get_scene("sim://rig")
    scene.start_turntable_move(angle, 1e6)
    time.sleep(0.001)
    frame = camera.snap()
    assert frame.meta.extra["turntable_angle_rad"] == pytest.approx(angle)
    expected = COLS * (0.5 + 0.12 * math.sin(angle))
    assert dark_object_centre_column(frame.image) == pytest.approx(expected, abs=2)


def test_the_object_hides_the_sheet_where_it_stands(camera):
    scene = get_scene("sim://rig")
    scene.set_laser(True)
    sheet = 256 * 0.5 / 0.8                 # stripe through the middle of the image
    scene.set_sheet(sheet, 0.0)
    image = camera.snap().image
    for row, is_on_object in ((int(0.55 * ROWS), True), (10, False)):
        column = round(expected_sheet_column(sheet, 256, row))
        peak = image[row, column - 3:column + 4].max()
        assert (peak < black_level(12) + 30) if is_on_object else (peak > 2000)


def test_signal_is_proportional_to_exposure(camera):
    get_scene("sim://rig").set_laser(True)
    camera.set_exposure(0.004)
    short = camera.snap().image.astype(float) - black_level(12)
    camera.set_exposure(0.008)
    long = camera.snap().image.astype(float) - black_level(12)
    assert long.mean() / short.mean() == pytest.approx(2.0, rel=0.02)


def test_roi_frame_is_the_crop_of_the_full_frame(camera):
    get_scene("sim://rig").set_laser(True)
    full = camera.snap()
    camera.set_roi((100, 50, 64, 32))
    camera.set_frame_seed(0)
    cropped = camera.snap()
    assert cropped.meta.roi == (100, 50, 64, 32)
    np.testing.assert_array_equal(cropped.image, full.image[50:82, 100:164])
    camera.set_roi(None)
    assert camera.snap().image.shape == (ROWS, COLS)
    with pytest.raises(ValueError, match="does not fit"):
        camera.set_roi((0, 0, COLS + 1, 10))


def test_renders_at_least_30_frames_per_second_at_640x480(camera):
    get_scene("sim://rig").set_laser(True)
    camera.snap()
    start = time.perf_counter()
    for _ in range(30):
        camera.snap()
    elapsed = time.perf_counter() - start
    assert elapsed < 1.0, f"30 frames took {elapsed:.3f} s"


def test_streaming_delivers_frames_at_the_fps_setting_until_stopped():
    cam = SimCamera("sim://rig", width=160, height=120, fps=50)
    frames, got_ten = [], threading.Event()

    def on_frame(frame):
        frames.append(frame)
        if len(frames) == 10:
            got_ten.set()

    with cam:
        start = time.monotonic()
        cam.start_stream(on_frame)
        assert cam.streaming
        with pytest.raises(RuntimeError, match="already streaming"):
            cam.start_stream(on_frame)
        assert got_ten.wait(5.0)
        elapsed = time.monotonic() - start
        cam.stop_stream()
        assert not cam.streaming
        count = len(frames)
        time.sleep(0.05)
        assert len(frames) == count                   # nothing after stop_stream
    assert elapsed >= 9 / 50 * 0.9                    # not faster than 50 frames/s
    assert [f.meta.frame_index for f in frames] == list(range(count))
