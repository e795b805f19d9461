"""Image sequences made into sessions: frames bit-exact, order, sidecar, channels, RAW, refusals."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from processing.io.image_import import (ImageImportError, import_images, natural_key,
                                        read_image)
from processing.io.session import open_session
from processing.mesh.surface import session_orientations
from tests.devices.cameras.test_raw_folder import bayer_planes, write_bayer_dng

V, U = 24, 32


def random_frames(count: int, dtype=np.uint16, seed: int = 0) -> list[np.ndarray]:
    high = np.iinfo(dtype).max
    rng = np.random.default_rng(seed)
    return [rng.integers(0, high, (V, U), dtype=dtype, endpoint=True) for _ in range(count)]


def write_tiffs(folder: Path, frames: list[np.ndarray], name: str = "img{}.tif") -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, frame in enumerate(frames):
        paths.append(folder / name.format(index))
        tifffile.imwrite(paths[-1], frame)
    return paths


def session_frames(path: Path) -> list[np.ndarray]:
    reader = open_session(path)
    return [reader.read_frame(i) for i in range(reader.frames_written)]


def leftovers(folder: Path) -> list[str]:
    """Entries of ``folder`` other than the inputs: a half-made session would show here."""
    return sorted(p.name for p in folder.iterdir() if p.name not in ("in", "side.csv"))


def test_a_folder_of_16_bit_tiffs_becomes_a_session_equal_bit_for_bit(tmp_path):
    frames = random_frames(12)
    write_tiffs(tmp_path / "in", frames)            # img0 … img11: natural order, not img1, img10
    result = import_images([tmp_path / "in"], tmp_path / "s", sheets=6)
    assert (result.frames, result.shape, result.dtype, result.sweeps) == (12, (V, U), "uint16", 2)
    stored = session_frames(tmp_path / "s")
    assert all(a.dtype == np.uint16 and np.array_equal(a, b) for a, b in zip(stored, frames))
    reader = open_session(tmp_path / "s")
    assert reader.complete and reader.verify().ok
    meta = [r["metadata"] for r in reader.frame_records]
    assert [m["sheet"] for m in meta] == [i % 6 for i in range(12)]
    assert [m["angle_deg"] for m in meta] == [0.0] * 6 + [180.0] * 6
    assert meta[10]["source_file"].endswith("img10.tif")
    assert "imported from" in reader.plan["note"] and reader.plan["name"] == "import"
    orientations = session_orientations(reader.frame_records)     # like a recorded scan
    assert [len(o.frames) for o in orientations] == [6, 6]
    assert leftovers(tmp_path) == ["s"]


def test_8_bit_png_is_stored_exactly_and_jpeg_as_decoded(tmp_path):
    frames = random_frames(4, np.uint8, seed=1)
    (tmp_path / "png").mkdir()
    (tmp_path / "jpg").mkdir()
    for index, frame in enumerate(frames):
        cv2.imwrite(str(tmp_path / "png" / f"f{index}.png"), frame)
        cv2.imwrite(str(tmp_path / "jpg" / f"f{index}.jpg"), frame)
    import_images([tmp_path / "png"], tmp_path / "s_png")
    assert all(a.dtype == np.uint8 and np.array_equal(a, b)
               for a, b in zip(session_frames(tmp_path / "s_png"), frames))
    import_images(sorted((tmp_path / "jpg").iterdir()), tmp_path / "s_jpg")
    decoded = [cv2.imread(str(tmp_path / "jpg" / f"f{i}.jpg"), cv2.IMREAD_UNCHANGED)
               for i in range(4)]
    assert all(np.array_equal(a, b) for a, b in zip(session_frames(tmp_path / "s_jpg"), decoded))


def test_colour_channels_follow_rgb_not_opencvs_bgr(tmp_path):
    red, green, blue = (np.full((V, U), value, np.uint16) for value in (1000, 20000, 40000))
    rgb = np.stack([red, green, blue], axis=-1)
    tifffile.imwrite(tmp_path / "c.tif", rgb, photometric="rgb")
    cv2.imwrite(str(tmp_path / "c.png"), rgb[..., ::-1])            # OpenCV writes BGR
    for path in (tmp_path / "c.tif", tmp_path / "c.png"):
        assert np.array_equal(read_image(path, "r")[0], red)
        assert np.array_equal(read_image(path, "g")[0], green)
        assert np.array_equal(read_image(path, "b")[0], blue)
        luminance = read_image(path, "gray")[0]
        assert abs(int(luminance[0, 0]) - round(0.299 * 1000 + 0.587 * 20000 + 0.114 * 40000)) <= 1
    with pytest.raises(ImageImportError, match=r"g\.tif: a grayscale image has no channel 'r'"):
        tifffile.imwrite(tmp_path / "g.tif", red)
        read_image(tmp_path / "g.tif", "r")


def test_a_sidecar_sets_order_sheet_angle_and_exposure(tmp_path):
    frames = random_frames(6, seed=2)
    write_tiffs(tmp_path / "in", frames, "shot_{}.tif")
    rows = [(5, 0, 90.0, 0.01), (4, 1, 90.0, 0.02), (3, 2, 90.0, 0.03),
            (0, 0, 0.0, 0.04), (1, 1, 0.0, 0.05), (2, 2, 0.0, 0.06)]
    (tmp_path / "side.csv").write_text("file,sheet,angle_deg,exposure_s\n" + "".join(
        f"shot_{f}.tif,{s},{a},{e}\n" for f, s, a, e in rows))
    import_images([tmp_path / "in"], tmp_path / "s", sidecar=tmp_path / "side.csv")
    reader = open_session(tmp_path / "s")
    stored = session_frames(tmp_path / "s")
    for index, (file, sheet, angle, exposure) in enumerate(rows):
        meta = reader.frame_records[index]["metadata"]
        assert np.array_equal(stored[index], frames[file])
        assert (meta["sheet"], meta["exposure_s"]) == (sheet, exposure)
        assert meta["angle_rad"] == pytest.approx(math.radians(angle))
    first = session_orientations(reader.frame_records)[0]
    assert list(first.frames) == [0, 1, 2] and list(first.sheets) == [0, 1, 2]


def test_angles_split_the_frames_into_sweeps(tmp_path):
    write_tiffs(tmp_path / "in", random_frames(9, seed=3))
    result = import_images([tmp_path / "in"], tmp_path / "s", angles_deg=[0, 45, 90])
    assert (result.sweeps, result.sheet_count, result.angles_deg) == (3, 3, [0.0, 45.0, 90.0])
    meta = [r["metadata"] for r in open_session(tmp_path / "s").frame_records]
    assert [m["angle_deg"] for m in meta] == [0.0] * 3 + [45.0] * 3 + [90.0] * 3


def test_raw_files_are_decoded_linear_half_size_with_their_exif_exposure(tmp_path):
    (tmp_path / "in").mkdir()
    planes = [bayer_planes(32, 48, offset=50 * i) for i in range(3)]
    for index, plane in enumerate(planes):
        write_bayer_dng(tmp_path / "in" / f"IMG_{index:04d}.dng", plane, exposure_s=0.004)
    import_images([tmp_path / "in"], tmp_path / "gray")
    import_images([tmp_path / "in"], tmp_path / "red", channel="r")
    for index, plane in enumerate(planes):
        total = plane["R"] + plane["G1"] + plane["G2"] + plane["B"]
        assert np.array_equal(session_frames(tmp_path / "gray")[index],
                              np.floor(total / 4 + 0.5).astype(np.uint16))
        assert np.array_equal(session_frames(tmp_path / "red")[index], plane["R"])
    meta = open_session(tmp_path / "gray").frame_records[0]["metadata"]
    assert meta["exposure_s"] == pytest.approx(0.004)


def test_natural_order_puts_img2_before_img10():
    names = ["img10.tif", "img2.tif", "IMG1.tif", "img2b.tif"]
    assert sorted(names, key=natural_key) == ["IMG1.tif", "img2.tif", "img2b.tif", "img10.tif"]


def _mixed_sizes(folder: Path) -> str:
    write_tiffs(folder, random_frames(4))
    tifffile.imwrite(folder / "img2.tif", np.zeros((V + 2, U), np.uint16))
    return r"img2\.tif: 32×26 px, but img0\.tif is 32×24"


def _unreadable(folder: Path) -> str:
    write_tiffs(folder, random_frames(4))
    (folder / "img3.tif").write_bytes(b"II*\x00 not really a tiff")
    return r"img3\.tif: not a readable TIFF"


def _non_image(folder: Path) -> str:
    write_tiffs(folder, random_frames(4))
    (folder / "notes.txt").write_text("bench log")
    return r"notes\.txt: not an image file"


def _mixed_depths(folder: Path) -> str:
    write_tiffs(folder, random_frames(4))
    cv2.imwrite(str(folder / "img9.png"), np.zeros((V, U), np.uint8))
    return r"img9\.png: uint8 pixels, but img0\.tif has uint16"


def _float_tiff(folder: Path) -> str:
    write_tiffs(folder, [f.astype(np.float32) for f in random_frames(4)])
    return r"img0\.tif: pixels of dtype float32"


def _short_sidecar(folder: Path) -> str:
    write_tiffs(folder, random_frames(4))
    (folder.parent / "side.csv").write_text("file\nimg0.tif\nimg1.tif\nimg2.tif\n")
    return r"side\.csv: 3 rows for 4 images; no row for img3\.tif"


def _sidecar_names_missing(folder: Path) -> str:
    write_tiffs(folder, random_frames(3))
    (folder.parent / "side.csv").write_text("file\nimg0.tif\nimg1.tif\nimg7.tif\n")
    return r"side\.csv line 4: names 'img7\.tif', which does not exist"


def _sidecar_bad_value(folder: Path) -> str:
    write_tiffs(folder, random_frames(3))
    (folder.parent / "side.csv").write_text("file,sheet\nimg0.tif,0\nimg1.tif,1.5\nimg2.tif,2\n")
    return r"side\.csv line 3: column 'sheet' is '1\.5'; a sheet index is an integer"


def _uneven_sheets(folder: Path) -> str:
    write_tiffs(folder, random_frames(7))
    return r"7 images are not a whole number of 3-frame sweeps"


@pytest.mark.parametrize("make", [_mixed_sizes, _unreadable, _non_image, _mixed_depths,
                                  _float_tiff, _short_sidecar, _sidecar_names_missing,
                                  _sidecar_bad_value, _uneven_sheets])
def test_bad_input_is_one_line_naming_the_file_and_leaves_no_session(tmp_path, make):
    expected = make(tmp_path / "in")
    sidecar = tmp_path / "side.csv" if (tmp_path / "side.csv").exists() else None
    sheets = 3 if make is _uneven_sheets else None
    with pytest.raises(ImageImportError, match=expected) as caught:
        import_images([tmp_path / "in"], tmp_path / "s", sidecar=sidecar, sheets=sheets)
    assert "\n" not in str(caught.value)
    assert leftovers(tmp_path) == []


def test_an_existing_out_is_refused_and_left_alone(tmp_path):
    write_tiffs(tmp_path / "in", random_frames(3))
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "mine.txt").write_text("keep")
    with pytest.raises(ImageImportError, match=r"s: already exists"):
        import_images([tmp_path / "in"], tmp_path / "s")
    assert [p.name for p in (tmp_path / "s").iterdir()] == ["mine.txt"]


def test_a_failure_while_writing_removes_the_partial_session(tmp_path, monkeypatch):
    from processing.io import image_import

    write_tiffs(tmp_path / "in", random_frames(5))
    calls = []

    def failing_read(path, channel="gray"):        # the write pass re-reads: fail half way
        calls.append(path)
        if len(calls) > 3:
            raise ImageImportError(f"{path}: vanished")
        return read_image(path, channel)

    monkeypatch.setattr(image_import, "KEEP_BYTES", 0)            # force the re-read
    plan = image_import.plan_import([tmp_path / "in"])
    monkeypatch.setattr(image_import, "read_image", failing_read)
    with pytest.raises(ImageImportError, match="vanished"):
        image_import.write_imported_session(plan, tmp_path / "s")
    assert leftovers(tmp_path) == []
