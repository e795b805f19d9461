"""Volume files read back: OME-Zarr with the ome-zarr reader, TIFF stack, VTI; parameters."""
import numpy as np
import pytest

from processing.volume.formats import read_ome_zarr, write_ome_zarr, write_tiff_stack, write_vti
from processing.volume.params import (VolumeError, VolumeParams, default_volume_params_path,
                                      load_volume_params, to_toml)


@pytest.fixture
def volume():
    return np.random.default_rng(1).random((6, 8, 10)).astype(np.float32)


def test_ome_zarr_opens_with_the_ome_zarr_reader(tmp_path, volume):
    from ome_zarr.io import parse_url
    from ome_zarr.reader import Reader

    path = write_ome_zarr(tmp_path / "v.ome.zarr", volume, (1.0, 2.0, 3.0), 0.1)
    node = list(Reader(parse_url(str(path)))())[0]
    assert [a["name"] for a in node.metadata["axes"]] == ["z", "y", "x"]
    assert {a["unit"] for a in node.metadata["axes"]} == {"millimeter"}
    level0, level1 = node.metadata["coordinateTransformations"]
    assert level0[0]["scale"] == [0.1] * 3 and level0[1]["translation"] == [3.0, 2.0, 1.0]
    assert level1[0]["scale"] == [0.2] * 3
    assert level1[1]["translation"] == pytest.approx([3.05, 2.05, 1.05])
    assert [tuple(d.shape) for d in node.data] == [(6, 8, 10), (3, 4, 5)]
    assert np.array_equal(np.asarray(node.data[0]), volume)
    assert np.allclose(np.asarray(node.data[1])[0, 0, 0], volume[:2, :2, :2].mean())
    array, origin, voxel = read_ome_zarr(path)
    assert np.array_equal(array, volume) and origin == (1.0, 2.0, 3.0) and voxel == 0.1


def test_ome_zarr_overwrite_and_bad_file(tmp_path, volume):
    path = tmp_path / "v.ome.zarr"
    write_ome_zarr(path, volume, (0, 0, 0), 0.1)
    write_ome_zarr(path, volume * 0, (0, 0, 0), 0.2)
    assert read_ome_zarr(path)[2] == 0.2 and read_ome_zarr(path)[0].max() == 0
    assert [p.name for p in tmp_path.iterdir()] == ["v.ome.zarr"]      # no temporaries left
    (tmp_path / "junk.zarr").mkdir()
    with pytest.raises(VolumeError, match="junk.zarr"):
        read_ome_zarr(tmp_path / "junk.zarr")


def test_tiff_stack_carries_the_voxel_size(tmp_path, volume):
    import tifffile

    path = write_tiff_stack(tmp_path / "v.tif", volume, (1.0, 2.0, 3.0), 0.25)
    with tifffile.TiffFile(path) as tif:
        assert np.array_equal(tif.asarray(), volume)
        assert tif.imagej_metadata["spacing"] == 0.25 and tif.imagej_metadata["unit"] == "mm"
        numerator, denominator = tif.pages[0].tags["XResolution"].value
        assert numerator / denominator == pytest.approx(4.0)


def test_vti_has_origin_and_spacing(tmp_path, volume):
    import pyvista as pv

    image = pv.read(write_vti(tmp_path / "v.vti", volume, (1.0, 2.0, 3.0), 0.25))
    assert image.origin == (1.0, 2.0, 3.0) and image.spacing == (0.25,) * 3
    assert image.dimensions == (10, 8, 6)
    assert np.array_equal(np.asarray(image.point_data["occupancy"]).reshape(6, 8, 10), volume)


def test_default_preset_is_the_seed_defaults(tmp_path):
    assert load_volume_params(default_volume_params_path()) == VolumeParams()
    params = VolumeParams(min_region_px=50, downsample=2)
    (tmp_path / "p.toml").write_text(to_toml(params))
    assert load_volume_params(tmp_path / "p.toml") == params
    assert VolumeParams().threshold_fraction == 0.5 and VolumeParams().min_region_px == 200
    assert VolumeParams().horizontal_min_height_px == 5


@pytest.mark.parametrize("text, message", [
    ("[volume]\nmin_regions = 3\n", "unknown volume parameter.*'min_regions'"),
    ("[volume]\nthreshold_fraction = 1.5\n", "threshold_fraction must be"),
    ("[volume]\nreference_median_px = 4\n", "reference_median_px must be an odd"),
    ("[volume\n", "not a valid volume parameter file"),
])
def test_bad_parameter_file(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(VolumeError, match=message) as info:
        load_volume_params(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
