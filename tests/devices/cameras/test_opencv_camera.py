"""OpenCV camera, run for real on a motion-JPEG video file written with cv2.VideoWriter."""
from __future__ import annotations

import threading

import cv2
import numpy as np
import pytest

from devices.cameras.opencv_camera import OpenCVCamera, capture_source
from devices.errors import DeviceDisconnected, DeviceNotConnected, DeviceProtocolError

ROWS, COLS, FRAMES = 48, 64, 6


def frame_level(i: int) -> int:
    return 20 + 40 * i


@pytest.fixture
def video(tmp_path):
    """Six frames: uniform gray level 20 + 40 i, with a red 16×16 square at the top left."""
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (COLS, ROWS))
    assert writer.isOpened()
    for i in range(FRAMES):
        image = np.full((ROWS, COLS, 3), frame_level(i), np.uint8)
        image[:16, :16] = (0, 0, 255)              # BGR red
        writer.write(image)
    writer.release()
    return path


def test_capture_source_maps_indices_and_paths():
    assert capture_source("0") == 0 and capture_source(" 2 ") == 2 and capture_source("") == 0
    assert capture_source("/tmp/clip.avi") == "/tmp/clip.avi"
    assert capture_source("rtsp://cam/1") == "rtsp://cam/1"


def test_frames_are_grayscale_uint16_in_order(video):
    with OpenCVCamera(str(video)) as camera:
        assert camera.sensor_shape == (ROWS, COLS)
        frames = [camera.snap() for _ in range(FRAMES)]
    for i, frame in enumerate(frames):
        assert frame.image.shape == (ROWS, COLS) and frame.image.dtype == np.uint16
        assert frame.meta.frame_index == i and frame.meta.extra["bit_depth"] == 8
        assert np.median(frame.image[24:, 24:]) == pytest.approx(frame_level(i), abs=3)
        red_as_gray = 0.299 * 255                   # ITU-R 601 luma of pure red
        assert np.median(frame.image[2:14, 2:14]) == pytest.approx(red_as_gray, abs=6)


def test_color_frames_are_rgb_uint8(video):
    with OpenCVCamera(str(video), color=True) as camera:
        image = camera.snap().image
    assert image.shape == (ROWS, COLS, 3) and image.dtype == np.uint8
    np.testing.assert_allclose(np.median(image[2:14, 2:14], axis=(0, 1)), [255, 0, 0], atol=8)


def test_roi_crops_frames(video):
    with OpenCVCamera(str(video)) as camera:
        camera.set_roi((8, 4, 20, 10))
        frame = camera.snap()
        assert camera.roi == (8, 4, 20, 10)
        with pytest.raises(ValueError, match="does not fit"):
            camera.set_roi((50, 0, 20, 10))
    assert frame.image.shape == (10, 20) and frame.meta.roi == (8, 4, 20, 10)
    assert np.median(frame.image[:, 10:]) == pytest.approx(frame_level(0), abs=3)


def test_a_video_file_refuses_a_manual_exposure(video):
    with OpenCVCamera(str(video)) as camera:
        with pytest.raises(DeviceProtocolError, match="does not accept a manual exposure"):
            camera.set_exposure(0.01)
        assert camera.exposure_s == 0.0


def test_the_end_of_the_video_is_a_disconnect(video):
    with OpenCVCamera(str(video)) as camera:
        for _ in range(FRAMES):
            camera.snap()
        with pytest.raises(DeviceDisconnected, match="delivered no frame"):
            camera.snap()


def test_stream_delivers_every_frame_then_reports_the_end(video):
    frames, errors, ended = [], [], threading.Event()

    def on_error(error):
        errors.append(error)
        ended.set()

    with OpenCVCamera(str(video)) as camera:
        camera.start_stream(frames.append, on_error=on_error)
        assert ended.wait(5.0)
        camera.stop_stream()
        assert not camera.streaming
    assert [f.meta.frame_index for f in frames] == list(range(FRAMES))
    assert len(errors) == 1 and isinstance(errors[0], DeviceDisconnected)


@pytest.mark.parametrize("url", ["/nonexistent/camera.avi", "97"])
def test_a_missing_device_fails_to_connect_naming_it(url):
    camera = OpenCVCamera(url)
    with pytest.raises(DeviceNotConnected, match=f"cannot open video source '{url}'"):
        camera.connect()
    assert not camera.connected
    with pytest.raises(DeviceNotConnected):
        camera.snap()


def test_unknown_settings_are_rejected():
    with pytest.raises(ValueError, match="unknown setting"):
        OpenCVCamera("0", exposure=0.1)
