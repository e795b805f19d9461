"""RAW-folder camera, decoding real DNG files (written here with tifffile) through LibRaw."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rawpy
import tifffile

from devices.cameras.raw_folder import RawFolderCamera, decode_raw_half_size
from devices.errors import DeviceNotConnected, DeviceProtocolError, DeviceTimeout

BLACK, WHITE = 512, 16383
POLL_S = 0.02


def bayer_planes(rows: int, cols: int, offset: int = 0) -> dict[str, np.ndarray]:
    """Distinct, position-dependent signals (above black) for the four RGGB photosites.

    LibRaw refuses images narrower or lower than 22 pixels, so keep ``rows, cols`` ≥ 22.
    """
    v, u = np.mgrid[0:rows // 2, 0:cols // 2]
    base = 10 * u + 100 * v + offset
    return {"R": 1000 + base, "G1": 2000 + base, "G2": 2200 + base, "B": 3000 + 2 * base}


def write_bayer_dng(path: Path, planes: dict[str, np.ndarray], exposure_s: float = 0.02) -> Path:
    """A minimal uncompressed RGGB DNG: CFA photometric, black/white levels, colour matrix."""
    rows, cols = 2 * planes["R"].shape[0], 2 * planes["R"].shape[1]
    cfa = np.empty((rows, cols), np.uint16)
    cfa[0::2, 0::2], cfa[0::2, 1::2] = BLACK + planes["R"], BLACK + planes["G1"]
    cfa[1::2, 0::2], cfa[1::2, 1::2] = BLACK + planes["G2"], BLACK + planes["B"]
    identity = (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1)
    tags = [(271, "s", 0, "LTS", True), (272, "s", 0, "test sensor", True),
            (33421, "H", 2, (2, 2), True),                    # CFARepeatPatternDim
            (33422, "B", 4, (0, 1, 1, 2), True),              # CFAPattern: R G / G B
            (33434, "2I", 1, (round(exposure_s * 1000), 1000), True),   # ExposureTime
            (50706, "B", 4, (1, 4, 0, 0), True),              # DNGVersion
            (50707, "B", 4, (1, 1, 0, 0), True),              # DNGBackwardVersion
            (50708, "s", 0, "LTS test sensor", True),         # UniqueCameraModel
            (50714, "H", 1, (BLACK,), True), (50717, "H", 1, (WHITE,), True),
            (50721, "2i", 9, identity, True),                 # ColorMatrix1
            (50728, "2I", 3, (1, 1, 1, 1, 1, 1), True),       # AsShotNeutral
            (50778, "H", 1, (21,), True)]                     # CalibrationIlluminant1: D65
    tifffile.imwrite(path, cfa, photometric=32803, compression=None, subfiletype=0,
                     extratags=tags)
    return path


def expected_half_size(planes: dict[str, np.ndarray]) -> np.ndarray:
    total = planes["R"] + planes["G1"] + planes["G2"] + planes["B"]
    return np.floor(total / 4 + 0.5).astype(np.uint16)


def test_libraw_reads_the_handmade_dng_with_its_pattern_and_levels(tmp_path):
    path = write_bayer_dng(tmp_path / "a.dng", bayer_planes(32, 48))
    with rawpy.imread(str(path)) as raw:
        assert raw.raw_type == rawpy.RawType.Flat
        assert raw.raw_image_visible.shape == (32, 48)
        assert raw.black_level_per_channel == [BLACK] * 4
        assert raw.white_level == WHITE
        assert raw.color_desc == b"RGBG"
        np.testing.assert_array_equal(raw.raw_pattern, [[0, 1], [3, 2]])
        assert raw.raw_image_visible[0, 0] == BLACK + 1000


def test_half_size_decoding_is_the_black_subtracted_mean_of_each_cfa_block(tmp_path):
    planes = bayer_planes(32, 48)
    image, info = decode_raw_half_size(write_bayer_dng(tmp_path / "a.dng", planes, 0.004))
    assert image.dtype == np.uint16 and image.shape == (16, 24)
    np.testing.assert_array_equal(image, expected_half_size(planes))
    assert info["cfa_pattern"] == "RGGB"
    assert info["black_levels"] == [BLACK] * 4 and info["white_level"] == WHITE
    assert info["raw_shape"] == [32, 48]
    assert info["exposure_s"] == pytest.approx(0.004)


@pytest.fixture
def folder(tmp_path):
    path = tmp_path / "incoming"
    path.mkdir()
    return path


@pytest.fixture
def camera(folder):
    device = RawFolderCamera(str(folder), poll_interval_s=POLL_S)
    device.connect()
    yield device
    device.close()


def test_snap_decodes_the_next_new_file_and_ignores_old_and_other_files(folder):
    write_bayer_dng(folder / "IMG_0001.dng", bayer_planes(24, 24))    # there before connect
    with RawFolderCamera(str(folder), poll_interval_s=POLL_S) as camera:
        (folder / "preview.jpg").write_bytes(b"not a raw")
        planes = bayer_planes(24, 36, offset=7)
        write_bayer_dng(folder / "IMG_0002.DNG", planes, exposure_s=0.125)
        frame = camera.snap(timeout_s=5.0)
        with pytest.raises(DeviceTimeout):
            camera.snap(timeout_s=10 * POLL_S)
    np.testing.assert_array_equal(frame.image, expected_half_size(planes))
    assert frame.meta.frame_index == 0
    assert frame.meta.exposure_s == pytest.approx(0.125)
    assert frame.meta.extra["file"].endswith("IMG_0002.DNG")
    assert frame.meta.timestamp_s == pytest.approx((folder / "IMG_0002.DNG").stat().st_mtime)
    assert camera.sensor_shape == (12, 18) and camera.exposure_s == pytest.approx(0.125)


def test_files_are_taken_in_order_and_none_is_dropped(camera, folder):
    for i in range(3):
        write_bayer_dng(folder / f"IMG_{i:04d}.dng", bayer_planes(24, 24, offset=i))
    frames = [camera.snap(timeout_s=5.0) for _ in range(3)]
    names = [Path(f.meta.extra["file"]).name for f in frames]
    assert names == [f"IMG_{i:04d}.dng" for i in range(3)]
    assert [f.meta.frame_index for f in frames] == [0, 1, 2]


def test_a_file_still_being_written_is_taken_only_when_complete(camera, folder):
    planes = bayer_planes(64, 64)
    data = write_bayer_dng(folder.parent / "staging.dng", planes).read_bytes()
    target = folder / "IMG_0100.dng"
    with target.open("wb") as out:
        for start in range(0, len(data), 512):           # writes far faster than the polls
            out.write(data[start:start + 512])
            out.flush()
            time.sleep(POLL_S / 8)                   # a slow writer: polls see partial files
    frame = camera.snap(timeout_s=5.0)
    np.testing.assert_array_equal(frame.image, expected_half_size(planes))


def test_timeout_names_the_folder(camera, folder):
    with pytest.raises(DeviceTimeout, match=str(folder)):
        camera.snap(timeout_s=0.1)


def test_a_corrupt_file_names_the_file_and_librarys_reason(camera, folder):
    (folder / "IMG_0005.nef").write_bytes(b"II*\x00" + b"garbage" * 50)
    with pytest.raises(DeviceProtocolError, match=r"IMG_0005\.nef.*Unsupported file format"):
        camera.snap(timeout_s=5.0)


def test_stream_reports_a_corrupt_file_and_goes_on_with_the_next(camera, folder):
    frames, errors, got_frame, got_error = [], [], threading.Event(), threading.Event()

    def on_frame(frame):
        frames.append(frame)
        got_frame.set()

    def on_error(error):
        errors.append(error)
        got_error.set()

    camera.start_stream(on_frame, on_error=on_error)
    (folder / "IMG_0001.dng").write_bytes(b"II*\x00" + b"\x00" * 300)
    assert got_error.wait(5.0), "the corrupt file was not reported"
    write_bayer_dng(folder / "IMG_0002.dng", bayer_planes(24, 24))
    assert got_frame.wait(5.0)
    camera.stop_stream()
    assert [Path(f.meta.extra["file"]).name for f in frames] == ["IMG_0002.dng"]
    assert len(errors) == 1 and "IMG_0001.dng" in str(errors[0])
    assert camera.state()["last_error"] == str(errors[0])


def test_roi_crops_the_half_size_image(folder):
    with RawFolderCamera(str(folder), poll_interval_s=POLL_S, width=16, height=12) as camera:
        camera.set_roi((2, 1, 4, 3))
        planes = bayer_planes(24, 32)
        write_bayer_dng(folder / "IMG_0001.dng", planes)
        frame = camera.snap(timeout_s=5.0)
    np.testing.assert_array_equal(frame.image, expected_half_size(planes)[1:4, 2:6])
    assert frame.meta.roi == (2, 1, 4, 3)


def test_exposure_is_set_on_the_camera_body(camera):
    with pytest.raises(DeviceProtocolError, match="camera body"):
        camera.set_exposure(0.01)


def test_a_missing_folder_fails_to_connect_naming_it(tmp_path):
    missing = tmp_path / "not-there"
    camera = RawFolderCamera(str(missing))
    with pytest.raises(DeviceNotConnected, match="not-there"):
        camera.connect()
    assert not camera.connected
