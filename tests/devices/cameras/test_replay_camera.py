"""The replay camera against a real recorded session (Zarr store on disk)."""
import threading
import time

import numpy as np
import pytest

from devices.cameras.replay_camera import ReplayCamera
from devices.errors import DeviceNotConnected, DeviceTimeout
from processing.io.session import SessionWriter


def record(path, count=6, shape=(12, 16)):
    rng = np.random.default_rng(3)
    images = [rng.integers(0, 4096, size=shape, dtype=np.uint16) for _ in range(count)]
    writer = SessionWriter.create(path, profile={"profile": {"name": "t"}},
                                  plan={"name": "count", "params": {"n": count}}, capacity=count)
    for index, image in enumerate(images):
        writer.append_frame(image, step_index=index, metadata={"sheet": index})
    writer.finish(count)
    writer.close()
    return images


def test_frames_replay_in_order_at_the_frame_rate(tmp_path):
    images = record(tmp_path / "s")
    with ReplayCamera(str(tmp_path / "s"), fps=50.0) as camera:
        assert camera.sensor_shape == (12, 16)
        started = time.monotonic()
        frames = [camera.snap() for _ in range(6)]
        elapsed = time.monotonic() - started
        for index, (frame, image) in enumerate(zip(frames, images)):
            np.testing.assert_array_equal(frame.image, image)
            assert frame.meta.frame_index == index and frame.meta.extra["source_frame"] == index
        assert elapsed >= 5 / 50.0 * 0.95              # paced: 6 frames take 5 periods
        with pytest.raises(DeviceTimeout, match="all 6 frames"):
            camera.snap()


def test_loop_roi_and_stream(tmp_path):
    images = record(tmp_path / "s")
    with ReplayCamera(str(tmp_path / "s"), fps=0.0, loop=True, first_frame=4) as camera:
        camera.set_roi((2, 3, 5, 4))
        got = [camera.snap() for _ in range(3)]
        np.testing.assert_array_equal(got[0].image, images[4][3:7, 2:7])
        np.testing.assert_array_equal(got[2].image, images[4][3:7, 2:7])   # wrapped around
        with pytest.raises(ValueError, match="fps > 0"):
            camera.start_stream(lambda frame: None)
    with ReplayCamera(str(tmp_path / "s"), fps=200.0, loop=True) as camera:
        seen, done = [], threading.Event()

        def on_frame(frame):
            seen.append(frame.meta.extra["source_frame"])
            if len(seen) >= 8:
                done.set()

        camera.start_stream(on_frame)
        assert done.wait(5.0)
        camera.stop_stream()
        assert seen[:8] == [0, 1, 2, 3, 4, 5, 0, 1]


def test_bad_sessions_name_the_folder(tmp_path):
    with pytest.raises(DeviceNotConnected, match="not a readable session"):
        ReplayCamera(str(tmp_path / "nothing")).connect()
    record(tmp_path / "s", count=3)
    with pytest.raises(DeviceNotConnected, match="first_frame 5"):
        ReplayCamera(str(tmp_path / "s"), first_frame=5).connect()
    with pytest.raises(ValueError, match="fps"):
        ReplayCamera(str(tmp_path / "s"), fps=-1)


def test_a_consumer_later_than_the_buffer_loses_frames_like_a_real_camera(tmp_path):
    record(tmp_path / "s", count=40)
    with ReplayCamera(str(tmp_path / "s"), fps=100.0, buffer_frames=2) as camera:
        assert camera.snap().meta.extra["source_frame"] == 0
        time.sleep(0.03)                       # 3 frames exposed meanwhile: within the buffer
        assert [camera.snap().meta.extra["source_frame"] for _ in range(3)] == [1, 2, 3]
        assert camera.dropped == 0
        time.sleep(0.12)                       # ~12 frames exposed: the buffer holds 2
        late = camera.snap().meta.extra["source_frame"]
        assert 8 <= camera.dropped <= 11 and late == 4 + camera.dropped
        assert camera.state()["dropped"] == camera.dropped
