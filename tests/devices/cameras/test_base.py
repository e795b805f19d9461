"""The settings every camera shares (`devices.cameras.base`), and each camera's own limits.

The five cameras take their exposure/ROI getters and setters from `CameraSettings`; what must
still differ between them is checked here on the real plugins (no device needed: the limits
are checked before anything is sent)."""
from __future__ import annotations

import numpy as np
import pytest

from devices.cameras.base import crop_to_roi
from devices.cameras.opencv_camera import OpenCVCamera
from devices.cameras.raw_folder import RawFolderCamera
from devices.cameras.replay_camera import ReplayCamera
from devices.errors import DeviceNotConnected, DeviceProtocolError
from devices.sim.camera import SimCamera
from devices.sim.ripple_tank import SimSpotCamera


def test_crop_to_roi_is_the_contiguous_window_x_y_width_height():
    image = np.arange(6 * 8).reshape(6, 8)
    cropped = crop_to_roi(image[:, ::-1], (2, 1, 3, 4))
    assert cropped.flags.c_contiguous
    np.testing.assert_array_equal(cropped, image[1:5, ::-1][:, 2:5])
    assert crop_to_roi(image, None) is image


@pytest.mark.parametrize("camera, accepted, refused", [
    (SimCamera(width=32, height=24), [1e-6, 60.0], [0.0, 60.5, float("nan")]),
    (SimSpotCamera(width=32, height=24), [0.001, 1.0], [0.0009, 1.01]),
    (ReplayCamera("unused"), [1e-6, 1e3], [0.0, -1.0, float("inf")]),
])
def test_each_camera_keeps_its_own_exposure_limits(camera, accepted, refused):
    for value in accepted:
        camera.set_exposure(value)
        assert camera.exposure_s == value
    for value in refused:
        with pytest.raises(ValueError, match="exposure_s"):
            camera.set_exposure(value)
    assert camera.exposure_s == accepted[-1]          # a refused value changes nothing


def test_a_dslr_exposure_is_set_on_the_body_and_an_unopened_webcam_takes_none():
    with pytest.raises(DeviceProtocolError, match="camera body"):
        RawFolderCamera("unused").set_exposure(0.01)
    webcam = OpenCVCamera("unused.avi")
    with pytest.raises(DeviceNotConnected):
        webcam.set_exposure(0.01)
    with pytest.raises(DeviceNotConnected):
        webcam.set_roi((0, 0, 1, 1))
    assert webcam.exposure_s == 0.0 and webcam.roi is None


def test_roi_is_checked_against_the_sensor_and_the_dslr_needs_its_size_first():
    camera = SimCamera(width=32, height=24, roi=[4, 2, 8, 6])
    assert camera.roi == (4, 2, 8, 6) and camera.state()["roi"] == [4, 2, 8, 6]
    with pytest.raises(ValueError, match="32×24"):
        camera.set_roi((30, 0, 3, 1))
    assert camera.roi == (4, 2, 8, 6)
    with pytest.raises(ValueError, match="image size unknown"):
        RawFolderCamera("unused").set_roi((0, 0, 2, 2))
    sized = RawFolderCamera("unused", width=16, height=12)
    sized.set_roi((0, 0, 16, 12))
    assert sized.sensor_shape == (12, 16) and sized.roi == (0, 0, 16, 12)
