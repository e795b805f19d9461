"""Simulated camera: frames, metadata, determinism, physical frames that follow the scene."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from devices.errors import DeviceNotConnected
from devices.sim.camera import SimCamera, black_level
from devices.sim.scene import get_scene
from devices.sim.sheet_projector import SimSheetProjector

ROWS, COLS = 120, 160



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
    assert first.meta.extra == {"sheet": 0.0, "turntable_angle_rad": 0.0,
                                "galvo_angle_rad": 0.0, "laser_on": False, "frame_seed": 0,
                                "bit_depth": 12, "object": "sphere"}


def test_14_bit_frames_use_the_14_bit_range():
    cam = SimCamera("sim://rig", width=COLS, height=ROWS, bit_depth=14)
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
    a = SimCamera("sim://rig", width=COLS, height=ROWS, seed=5)
    b = SimCamera("sim://rig", width=COLS, height=ROWS, seed=5)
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
    a = SimCamera("sim://rig", width=COLS, height=ROWS, seed=1)
    b = SimCamera("sim://rig", width=COLS, height=ROWS, seed=2)
    with a, b:
        assert not np.array_equal(a.snap().image, b.snap().image)


def test_the_sheet_follows_the_galvo_angle_when_the_laser_is_on():
    """The lit region of the liquid moves back as the galvo turns (seed §3.4.4)."""
    cam = SimCamera("sim://rig", width=160, height=120)
    projector = SimSheetProjector("sim://rig", sheet_count=256)
    with cam, projector:
        projector.set_laser(True)
        centres = []
        for sheet in (40, 128, 220):
            projector.set_sheet(sheet)
            row = cam.snap().image[10].astype(float)          # above the object
            lit = np.flatnonzero(row > black_level(12) + 200)
            centres.append(lit.mean())
        projector.set_laser(False)
        dark = cam.snap().image
    assert centres[0] != centres[1] != centres[2]
    assert dark.max() < black_level(12) + 30


def silhouette_width(image: np.ndarray) -> int:
    row = image[int(0.55 * image.shape[0])].astype(float)
    background = np.median(row[:8])             # the image edge sees the dim tank background
    return int(np.sum(row > background * 1.5))


def test_the_mounted_object_turns_with_the_turntable():
    """A die seen face-on and across its diagonal under room light has different widths."""
    cam = SimCamera("sim://rig", width=160, height=120, object="die", size_mm=40.0)
    with cam:
        scene = get_scene("sim://rig")
        scene.set_light_source("room")
        face_on = cam.snap()
        scene.finish_turntable_move(scene.start_turntable_move(math.pi / 4, 1e6))
        diagonal = cam.snap()
    assert diagonal.meta.extra["turntable_angle_rad"] == pytest.approx(math.pi / 4)
    ratio = silhouette_width(diagonal.image) / silhouette_width(face_on.image)
    assert ratio == pytest.approx(math.sqrt(2), rel=0.12)


def test_scene_settings_reach_the_scene_and_bad_ones_are_refused():
    cam = SimCamera("sim://rig", width=64, height=48, object="cylinder", size_mm=30.0,
                    mode="volume", artifacts=["particles"], seed=3)
    with cam:
        setup = get_scene("sim://rig").setup()
    assert (setup.object, setup.size_mm, setup.mode, setup.artifacts, setup.seed) == (
        "cylinder", 30.0, "volume", ("particles",), 3)
    with pytest.raises(ValueError, match="mode"):
        SimCamera("sim://rig", mode="sideways")
    with pytest.raises(ValueError, match="target"):
        SimCamera("sim://rig", target="bunny")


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
    camera.set_roi((60, 50, 64, 32))
    camera.set_frame_seed(0)
    cropped = camera.snap()
    assert cropped.meta.roi == (60, 50, 64, 32)
    np.testing.assert_array_equal(cropped.image, full.image[50:82, 60:124])
    camera.set_roi(None)
    assert camera.snap().image.shape == (ROWS, COLS)
    with pytest.raises(ValueError, match="does not fit"):
        camera.set_roi((0, 0, COLS + 1, 10))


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
        time.sleep(0.05)                              # time passes: no frame may follow
        assert len(frames) == count                   # nothing after stop_stream
    assert elapsed >= 9 / 50 * 0.9                    # not faster than 50 frames/s
    assert [f.meta.frame_index for f in frames] == list(range(count))
